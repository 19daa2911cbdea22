"""Errors and preconditions of the analyses, importable without numpy/scipy (the CLI
catches the errors), the provenance every analysis record starts with, and the writer of a
run's ``analysis/`` folder."""

from granflow.core.errors import GranflowError
from granflow.core.rundir import ANALYSIS_DIR, RunDir


class AnalysisError(GranflowError, ValueError):
    """The run cannot be analysed as asked (not finished, no steady state, ...)."""


def load_finished_run(run_dir, experiment: str) -> tuple[dict, dict]:
    """(params.json record, run.json record) of a completed run of ``experiment``;
    AnalysisError naming the run otherwise."""
    rd = RunDir(run_dir)
    rec = rd.params()
    if rec["experiment"] != experiment:
        raise AnalysisError(f"{run_dir}: experiment {rec['experiment']}, not {experiment}")
    run = rd.record() or {}
    if run.get("state") != "completed":
        raise AnalysisError(f"{run_dir}: run state is {run.get('state', 'not started')!r}, "
                            "not 'completed'")
    return rec, run


#: The run.json fields an analysis record keeps.
RUN_FIELDS = ("state", "steps", "last_step", "stopped_at_step", "wall_time_s", "np", "started",
              "ended")


def provenance(rec: dict, run: dict) -> dict:
    """What every analysis record starts with: the experiment, engine and its version,
    the parameters and seed, the derived values and the run's state and timing."""
    v = rec["values"]
    return {
        "experiment": rec["experiment"],
        "engine": rec["engine"],
        "engine_version": run.get("engine_version"),
        "granflow_version": rec.get("granflow_version"),
        "parameters": v,
        "seed": v.get("seed"),
        "derived": rec["derived"],
        "run": {k: run.get(k) for k in RUN_FIELDS},
    }




def write_outputs(run_dir, record: dict, tables: dict, figures=None):
    """Write ``run_dir/analysis/``: ``analysis.json`` (``record``), one CSV per entry of
    ``tables`` (file name -> columns, :func:`granflow.core.io.columns_csv`), each atomically, then
    ``figures(out_dir)`` if given; returns the folder."""
    import json

    from granflow.core.io import atomic_write_text, columns_csv

    out = RunDir(run_dir).analysis_dir
    out.mkdir(exist_ok=True)
    atomic_write_text(out / "analysis.json", json.dumps(record, indent=2, default=float) + "\n")
    for name, columns in tables.items():
        atomic_write_text(out / name, columns_csv(columns))
    if figures is not None:
        figures(out)
    return out
