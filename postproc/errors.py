"""Errors of the analyses, importable without numpy/scipy (the CLI catches them)."""


class AnalysisError(ValueError):
    """The run cannot be analysed as asked (not finished, no steady state, ...)."""


def load_finished_run(run_dir, experiment: str) -> tuple[dict, dict]:
    """(params.json record, run.json record) of a completed run of ``experiment``;
    AnalysisError naming the run otherwise."""
    from granflow.decks.templater import load_run
    from granflow.runner import read_run

    rec = load_run(run_dir)
    if rec["experiment"] != experiment:
        raise AnalysisError(f"{run_dir}: experiment {rec['experiment']}, not {experiment}")
    run = read_run(run_dir) or {}
    if run.get("state") != "completed":
        raise AnalysisError(f"{run_dir}: run state is {run.get('state', 'not started')!r}, "
                            "not 'completed'")
    return rec, run
