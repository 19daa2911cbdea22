"""The granflow command.

One experiment, end to end: experiments, new, run, analyze, report, export, dump-info;
the contact model's analytic checks: validate; campaigns: sweep, launch, status, collect.
Every error ends as one "granflow: error:" line with exit status 2
(GRANFLOW_DEBUG=1 shows the traceback).
"""

from __future__ import annotations

import argparse
import json
import os
import re
import subprocess
import sys
import traceback
from pathlib import Path
from typing import Sequence

from granflow.decks import params as params_mod
from granflow.decks import templater
from granflow.engine_paths import ENGINES, EngineNotFound, available


def _overrides(items: Sequence[str] | None) -> dict:
    """``--set`` items as a dict: control characters and repeated keys are refused."""
    return params_mod.parse_overrides(items)


#: The line of each engine's ``-h`` output that carries its version.
_ENGINE_VERSION = {
    "lammps": re.compile(r"Massively Parallel Simulator - (.+)$"),
    "liggghts": re.compile(r"^LIGGGHTS \(Version (.+?)[,)]"),
}


def engine_version(engine: str) -> str | None:
    """The version string ``engine -h`` prints, or None when the engine is not installed."""
    from granflow.engine_paths import engine_command, engine_env

    try:
        cmd = engine_command(engine, "none", "none")[:1] + ["-h"]
        out = subprocess.run(cmd, env=engine_env(engine), capture_output=True, text=True,
                             errors="replace", timeout=30, stdin=subprocess.DEVNULL).stdout
    except (EngineNotFound, OSError, subprocess.SubprocessError):
        return None
    for line in out.splitlines():
        m = _ENGINE_VERSION[engine].search(line.strip())
        if m:
            return m.group(1).strip()
    return "version not printed"


class _VersionAction(argparse.Action):
    """``--version``: granflow's version and, where found, each engine's."""

    def __init__(self, option_strings: Sequence[str], dest: str = argparse.SUPPRESS,
                 **kwargs: object) -> None:
        super().__init__(option_strings, dest, nargs=0, default=argparse.SUPPRESS, **kwargs)

    def __call__(self, parser: argparse.ArgumentParser, *_: object) -> None:
        from granflow import __version__

        print(f"granflow {__version__}")
        for engine in ENGINES:
            print(f"  {engine:9s} {engine_version(engine) or 'not found'}")
        parser.exit()


def cmd_experiments(args: argparse.Namespace) -> int:
    for name in params_mod.list_experiments():
        exp = params_mod.load_experiment(name)
        print(f"{name:20s} {exp.section:16s} {exp.description}")
    return 0


def cmd_new(args: argparse.Namespace) -> int:
    p = params_mod.resolve(args.experiment, _overrides(args.set), engine=args.engine)
    out = templater.write_run_dir(p, args.engine, args.output, force=args.force)
    d = p.derived
    print(f"wrote {out}/ ({', '.join(sorted(f.name for f in out.iterdir()))})")
    if d:
        print(f"  t_c = {d['t_c']:.4g} s, e_n = {d['e_n']:.4f}, dt = {d['dt']:.4g} s "
              f"(t_c/{1 / d['dt_over_tc']:.0f}), c = {d['sound_speed']:.4g} m/s, "
              f"mg/kn = {d['deformation_d']:.2g} d")
        if "insert_every" in d:
            print(f"  inflow: one grain every {d['insert_every']} steps (dt lowered from "
                  f"{d['dt_requested']:.4g} s so that the rate is exactly Q)")
        default_en = params_mod.resolve(args.experiment, engine=args.engine).derived.get("e_n")
        if default_en and abs(d["e_n"] - default_en) > 0.1 and "e_n" not in (_overrides(args.set)):
            print(f"  note: e_n = {d['e_n']:.3g}, not the experiment's {default_en:.3g}: gamma_n is "
                  "absolute (kg/s), so changing kn or m changes e_n; --set e_n=... keeps it")
    return 0


def cmd_run(args: argparse.Namespace) -> int:
    from granflow import runner

    rec = runner.run(args.run_dir, np=args.np, resume=args.resume,
                     progress=False if args.quiet else None)
    print(f"{rec['state']}: {rec['engine_version']}, {rec['last_step']} steps in "
          f"{rec['wall_time_s']:.1f} s; see {Path(args.run_dir) / runner.RUN_FILE}")
    return 0


def cmd_validate(args: argparse.Namespace) -> int:
    from granflow.validation import checks

    engines = list(ENGINES) if args.engine == "both" else [args.engine]
    for engine in engines:
        if not available(engine):
            raise EngineNotFound(f"{engine} is not installed (see README: set-up)")
    names = args.checks or list(checks.CHECKS)
    results = checks.run_checks(names, engines, _overrides(args.set), workdir=args.keep)
    if args.json:
        print(json.dumps({"checks": [
            {k: r.as_dict()[k] for k in ("name", "engine", "measured", "expected",
                                         "rel_error", "tolerance", "ok")} for r in results]},
            indent=2))
    else:
        print(f"{'check':24s} {'engine':9s} {'measured':>13s} {'analytic':>13s} "
              f"{'rel.err':>9s} {'tol':>6s}  pass")
        for r in results:
            print(f"{r.name:24s} {r.engine:9s} {r.measured:13.6g} {r.expected:13.6g} "
                  f"{100 * r.rel_error:+8.3f}% {100 * r.tolerance:5.1f}%  "
                  f"{'yes' if r.ok else 'NO'}  {r.unit} {r.detail}")
        if args.production_dt:
            for engine in engines:
                for r in checks.production_dt_errors(engine, _overrides(args.set)):
                    print(f"{r.name:24s} {r.engine:9s} {r.measured:13.6g} {r.expected:13.6g} "
                          f"{100 * r.rel_error:+8.3f}%    (information: production time step)")
        failed = sum(not r.ok for r in results)
        print(f"{len(results) - failed} passed, {failed} failed")
    return 1 if any(not r.ok for r in results) else 0


def cmd_dump_info(args: argparse.Namespace) -> int:
    from granflow.postproc.dump import dump_info

    info = dump_info(args.file)
    if args.json:
        print(json.dumps(info))
    else:
        steps, atoms = info["timesteps"], info["atoms"]
        print(f"{info['path']}: {info['frames']} frames")
        if steps:
            print(f"  timesteps {steps[0]} .. {steps[-1]}")
            print(f"  atoms     {min(atoms)} .. {max(atoms)}")
        print(f"  columns   {' '.join(info['columns'])}")
    return 0


def _window(text: str | None) -> tuple[float, float] | None:
    if not text:
        return None
    try:
        t0, t1 = (float(x) for x in text.split(":"))
    except ValueError:
        raise params_mod.ParameterError(f"--window {text!r}: expected T0:T1 in seconds") from None
    if not t1 > t0 >= 0:
        raise params_mod.ParameterError(f"--window {text!r}: needs 0 <= T0 < T1")
    return t0, t1


#: experiment -> (module of granflow.postproc with analyze_run/write_analysis/summary, the
#: options its analyze_run takes)
ANALYSES = {
    "ssh-periodic": ("ssh", ("window", "steady_tol")),  # §5.2.2, ch. 6
    "ssh-open": ("ssh_open", ("window", "steady_tol")),  # §5.2.1, §5.3
    "supported-periodic": ("supported", ("window",)),  # ch. 7
    "supported-open": ("jam_front", ()),  # §7.1
    "avalanche": ("runout", ()),  # §7.4.3
}


def cmd_analyze(args: argparse.Namespace) -> int:
    import importlib

    from granflow.rundir_lock import assert_idle

    assert_idle(args.run_dir, purpose="analyze it")
    experiment = templater.load_run(args.run_dir)["experiment"]
    if experiment not in ANALYSES:
        raise params_mod.ParameterError(
            f"{args.run_dir}: no analysis for experiment {experiment} (analyses: {', '.join(ANALYSES)}; "
            "validation runs: granflow validate)")
    name, accepted = ANALYSES[experiment]
    given = {"window": _window(args.window), "steady_tol": args.steady_tol}
    for option, value in given.items():
        if value is not None and option not in accepted:
            raise params_mod.ParameterError(
                f"--{option.replace('_', '-')} does not apply to the {experiment} analysis")
    mod = importlib.import_module(f"granflow.postproc.{name}")
    a = mod.analyze_run(args.run_dir, **{k: v for k, v in given.items() if k in accepted})
    out = mod.write_analysis(a, args.run_dir, plots=not args.no_plots)
    print(f"{args.run_dir}: {mod.summary(a)}\n  wrote {out}/")
    return 0


def cmd_report(args: argparse.Namespace) -> int:
    from granflow.postproc.report import write_report

    if len(args.run_dirs) == 1 and (Path(args.run_dirs[0]) / "campaign.json").is_file():
        from granflow.campaign.report import write_campaign_report

        print(f"wrote {write_campaign_report(args.run_dirs[0])}")
        return 0

    if all(templater.load_run(r)["experiment"] == "avalanche" for r in args.run_dirs):
        from granflow.postproc import runout  # α, β, <v>_max, L_max vs N (figs. 7.17-7.19)

        rows = runout.write_report(args.run_dirs, args.output)["rows"]
        for r in rows:
            print(f"  N = {r['N']}: alpha = {r['alpha']:.3f}, beta = {r['beta']:.3f}, "
                  f"<v>_max = {r['v_mean_max_m_per_s']:.3g} m/s, L_max = {r['L_max_d']:.0f} d")
        print(f"wrote {args.output}/runout.csv, runout.json, alpha_beta_vs_N.png")
        return 0
    rep = write_report(args.run_dirs, args.output)
    s = rep.get("ssh_equation")
    if s:
        print(f"SSH equation over {s['n']} runs: mu_i = {s['mu_i']:.3f} ± {s['mu_i_err']:.3f}, "
              f"mu_w = {s['mu_w']:.3f} ± {s['mu_w_err']:.3f}")
    for r in rep["runs"]:
        extra = f", xi = {r['xi']:.2f} ({r['regime']})" if "xi" in r else ""
        print(f"  {r['run']}: W = {r['W_d']:.3g}d, phi = {r['phi_deg']:g}, h/W = {r['h_over_W']:.3f}{extra}")
    print(f"wrote {args.output}/report.md")
    return 0


def cmd_export(args: argparse.Namespace) -> int:
    from granflow.postproc.export import export_vtk

    out = export_vtk(args.run_dir, args.output)
    print(f"wrote {out}/ (open grains.pvd in ParaView; walls.vtu holds the walls)")
    return 0


def build_parser() -> argparse.ArgumentParser:
    ap = argparse.ArgumentParser(prog="granflow", description=__doc__,
                                 formatter_class=argparse.RawDescriptionHelpFormatter)
    ap.add_argument("--version", action=_VersionAction,
                    help="granflow's version and each engine's, where found")
    sub = ap.add_subparsers(dest="command", required=True, metavar="COMMAND")

    s = sub.add_parser("experiments", help="list the experiments")
    s.set_defaults(func=cmd_experiments)

    s = sub.add_parser("new", help="write a run directory (parameters + deck)")
    s.add_argument("experiment", help="experiment name (see `granflow experiments`) or a .toml file")
    s.add_argument("-o", "--output", required=True, help="run directory to create")
    s.add_argument("--engine", choices=ENGINES, default="lammps")
    s.add_argument("--set", action="append", metavar="KEY=VALUE", help="override a parameter")
    s.add_argument("--force", action="store_true", help="replace a non-empty run directory")
    s.set_defaults(func=cmd_new)

    s = sub.add_parser("run", help="run a run directory's deck on its engine")
    s.add_argument("run_dir")
    s.add_argument("--np", type=int, default=1, help="MPI ranks")
    s.add_argument("--resume", action="store_true", help="resume from the newest restart file")
    s.add_argument("-q", "--quiet", action="store_true", help="no progress bar")
    s.set_defaults(func=cmd_run)

    s = sub.add_parser("validate", help="analytic checks of the contact model on real engines")
    s.add_argument("checks", nargs="*", help="checks to run (default: all)")
    s.add_argument("--engine", choices=(*ENGINES, "both"), default="lammps")
    s.add_argument("--set", action="append", metavar="KEY=VALUE", help="override a parameter")
    s.add_argument("--json", action="store_true", help="print one JSON object")
    s.add_argument("--production-dt", action="store_true",
                   help="also report the collision errors at the production step t_c/50")
    s.add_argument("--keep", metavar="DIR", help="keep the validation runs in DIR")
    s.set_defaults(func=cmd_validate)

    s = sub.add_parser("analyze", help="analyse a finished flow run (ssh-periodic, ssh-open, supported-periodic, supported-open, avalanche)")
    s.add_argument("run_dir")
    s.add_argument("--window", metavar="T0:T1", help="average over this time window (s) "
                   "instead of the detected steady window")
    s.add_argument("--steady-tol", type=float, default=None, metavar="FRACTION",
                   help="relative tolerance of the plateau test on E_c and Q (default: the "
                   "run's steady_tol parameter, else 0.05)")
    s.add_argument("--no-plots", action="store_true")
    s.set_defaults(func=cmd_analyze)

    s = sub.add_parser("export", help="write a run's dump as a ParaView time series (VTK)")
    s.add_argument("run_dir")
    s.add_argument("--vtk", action="store_true", default=True, help="VTK .vtu + .pvd (the default)")
    s.add_argument("-o", "--output", help="output folder (default RUN_DIR/vtk)")
    s.set_defaults(func=cmd_export)

    s = sub.add_parser("report", help="SSH equation, ξ and Q(W) over several analysed runs, "
                       "or a campaign's page (report CAMPAIGN_DIR)")
    s.add_argument("run_dirs", nargs="+")
    s.add_argument("-o", "--output", default="report", help="output folder")
    s.set_defaults(func=cmd_report)

    s = sub.add_parser("dump-info", help="frames, timesteps, atom counts and columns of a dump")
    s.add_argument("file")
    s.add_argument("--json", action="store_true")
    s.set_defaults(func=cmd_dump_info)

    from granflow.campaign.cli import register as register_campaign  # sweep, launch, status, collect

    register_campaign(sub)
    return ap


def _one_line(exc: BaseException) -> str:
    text = str(exc) or type(exc).__name__
    return text if "\n" not in text.strip() else text.strip().replace("\n", "\n  ")


def main(argv: Sequence[str] | None = None) -> int:
    args = build_parser().parse_args(argv)
    from granflow.campaign.slurm import SlurmError
    from granflow.campaign.sweep import CampaignError
    from granflow.postproc.dump import DumpError
    from granflow.postproc.errors import AnalysisError
    from granflow.postproc.series import SeriesError
    from granflow.runner import RunError

    try:
        return args.func(args)
    except (params_mod.ParameterError, DumpError, RunError, EngineNotFound, AnalysisError,
            SeriesError, CampaignError, SlurmError, OSError) as exc:
        print(f"granflow: error: {_one_line(exc)}", file=sys.stderr)
        return 2
    except KeyboardInterrupt:
        print("granflow: interrupted; `granflow run DIR --resume` continues from the last restart",
              file=sys.stderr)
        return 130
    except Exception as exc:  # a bug of granflow's: one line, the traceback only on request
        if os.environ.get("GRANFLOW_DEBUG"):
            traceback.print_exc()
        print(f"granflow: internal error ({type(exc).__name__}: {_one_line(exc)}); please "
              "report it with the command line (GRANFLOW_DEBUG=1 shows the traceback)",
              file=sys.stderr)
        return 3


if __name__ == "__main__":
    sys.exit(main())
