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
import sys
import traceback
from pathlib import Path
from typing import Sequence

from granflow.core import rundir
from granflow.core.errors import GranflowError, UsageError
from granflow.core.rundir import RunDir
from granflow.decks import params as params_mod
from granflow.engines import ENGINES, EngineNotFound, available
from granflow.engines import engine as get_engine


def _overrides(items: Sequence[str] | None) -> dict:
    """``--set`` items as a dict: control characters and repeated keys are refused."""
    return params_mod.parse_overrides(items)


class _VersionAction(argparse.Action):
    """``--version``: granflow's version and, where found, each engine's."""

    def __init__(self, option_strings: Sequence[str], dest: str = argparse.SUPPRESS,
                 **kwargs: object) -> None:
        super().__init__(option_strings, dest, nargs=0, default=argparse.SUPPRESS, **kwargs)

    def __call__(self, parser: argparse.ArgumentParser, *_: object) -> None:
        from granflow import __version__

        print(f"granflow {__version__}")
        for engine in ENGINES:
            print(f"  {engine:9s} {get_engine(engine).version() or 'not found'}")
        parser.exit()


def cmd_experiments(args: argparse.Namespace) -> int:
    from granflow.experiments import unit

    rows = []
    for name in params_mod.list_experiments():
        u, exp = unit(name), params_mod.load_experiment(name)
        collect, fit = u.campaign()
        has = [label for label, ok in (("analyze", u.has_analysis), ("checks", u.has_checks),
                                       ("collect", collect), ("campaign fit", fit),
                                       (f"report ({u.report})", u.report),
                                       (f"make {u.make_target}", u.make_target)) if ok]
        rows.append({"name": name, "section": exp.section, "description": exp.description,
                     "role": u.role, "engines": list(u.engines()), "has": has})
    if args.json:
        print(json.dumps(rows, indent=2))
        return 0
    for r in rows:
        print(f"{r['name']:20s} {r['section']:16s} {r['description']}")
        print(f"{'':20s} {r['role']}: {', '.join(r['engines'])}; {', '.join(r['has']) or 'run only'}")
    return 0


def cmd_new(args: argparse.Namespace) -> int:
    from granflow import api  # one code path: the API's new (the same checks and errors)

    overrides = _overrides(args.set)
    run = api.new_from(args.experiment, args.output, engine=args.engine, force=args.force,
                       params=overrides)
    out, d = run.path, run.params.get("derived") or {}
    print(f"wrote {out}/ ({', '.join(sorted(f.name for f in out.iterdir()))})")
    if d:
        print(f"  t_c = {d['t_c']:.4g} s, e_n = {d['e_n']:.4f}, dt = {d['dt']:.4g} s "
              f"(t_c/{1 / d['dt_over_tc']:.0f}), c = {d['sound_speed']:.4g} m/s, "
              f"mg/kn = {d['deformation_d']:.2g} d")
        if "insert_every" in d:
            print(f"  inflow: one grain every {d['insert_every']} steps (dt lowered from "
                  f"{d['dt_requested']:.4g} s so that the rate is exactly Q)")
        default_en = params_mod.resolve(args.experiment, engine=args.engine).derived.get("e_n")
        if default_en and abs(d["e_n"] - default_en) > 0.1 and "e_n" not in overrides:
            print(f"  note: e_n = {d['e_n']:.3g}, not the experiment's {default_en:.3g}: gamma_n is "
                  "absolute (kg/s), so changing kn or m changes e_n; --set e_n=... keeps it")
    return 0


def cmd_run(args: argparse.Namespace) -> int:
    from granflow import api

    rec = api.Run(args.run_dir).run(np=args.np, resume=args.resume,
                                    progress=False if args.quiet else None, lmp=args.lmp,
                                    liggghts=args.liggghts, mpirun=args.mpirun)
    print(f"{rec['state']}: {rec['engine_version']}, {rec['last_step']} steps in "
          f"{rec['wall_time_s']:.1f} s; see {Path(args.run_dir) / rundir.RUN_FILE}")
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


def _interval(flag: str, text: str | None, names: str, unit: str) -> tuple[float, float] | None:
    """``A:B`` given to ``flag`` as two numbers with 0 <= A < B (None when not given)."""
    if not text:
        return None
    a_name, b_name = names.split(":")
    try:
        a, b = (float(x) for x in text.split(":"))
    except ValueError:
        raise UsageError(f"{flag} {text!r}: expected {names} in {unit}") from None
    if not b > a >= 0:
        raise UsageError(f"{flag} {text!r}: needs 0 <= {a_name} < {b_name}")
    return a, b


def _window(text: str | None) -> tuple[float, float] | None:
    return _interval("--window", text, "T0:T1", "seconds")


def _region(text: str | None) -> tuple[float, float] | None:
    return _interval("--region", text, "X0:X1", "grain diameters")


def cmd_analyze(args: argparse.Namespace) -> int:
    from granflow import api

    given = {"window": _window(args.window), "steady_tol": args.steady_tol,
             "region": _region(args.region), "windows": args.windows}
    run = api.Run(args.run_dir)
    a = run.analyze(write=True, plots=not args.no_plots,
                    **{k: v for k, v in given.items() if v is not None})
    print(f"{args.run_dir}: {a.summary()}\n  wrote {run.path / 'analysis'}/")
    return 0


def cmd_report(args: argparse.Namespace) -> int:
    from granflow import api

    if len(args.run_dirs) == 1 and (Path(args.run_dirs[0]) / "campaign.json").is_file():
        res = api.report(args.run_dirs[0])
        print(f"wrote {res.markdown} and {res.html.name}")
        return 0
    res = api.report(args.run_dirs, args.output)
    if "trends" in res:  # avalanche runs: α, β, <v>_max, L_max vs N (figs. 7.17-7.19)
        for r in res["rows"]:
            print(f"  N = {r['N']}: alpha = {r['alpha']:.3f}, beta = {r['beta']:.3f}, "
                  f"<v>_max = {r['v_mean_max_m_per_s']:.3g} m/s, L_max = {r['L_max_d']:.0f} d")
        print(f"wrote {args.output}/runout.csv, runout.json, alpha_beta_vs_N.png, report.md, report.html")
        return 0
    s = res.get("ssh_equation")
    if s:
        print(f"SSH equation over {s['n']} runs: mu_i = {s['mu_i']:.3f} ± {s['mu_i_err']:.3f}, "
              f"mu_w = {s['mu_w']:.3f} ± {s['mu_w_err']:.3f}")
    for r in res["runs"]:
        extra = f", xi = {r['xi']:.2f} ({r['regime']})" if "xi" in r else ""
        print(f"  {r['run']}: W = {r['W_d']:.3g}d, phi = {r['phi_deg']:g}, h/W = {r['h_over_W']:.3f}{extra}")
    print(f"wrote {args.output}/report.md, report.html")
    return 0


def cmd_export(args: argparse.Namespace) -> int:
    from granflow.postproc.export import export

    done = export(args.inputs, args.output, meshes=args.mesh or (), jobs=args.jobs,
                  force=args.force, progress=False if args.quiet else None, dt=args.dt,
                  columns=args.columns.split() if args.columns else None,
                  compress=args.compress)
    for e in done:
        lo, hi = e.atoms
        atoms = f"{lo}" if lo == hi else f"{lo}-{hi}"
        extra = [f for f in e.files if not f.startswith("frame_") and f != "grains.pvd"]
        when = {"time": "the dump's times", "dt": "timestep x dt"}.get(e.time_source, "timesteps")
        print(f"wrote {e.out}/: {e.frames} frame{'s' * (e.frames != 1)} of {atoms} grains "
              f"(grains.pvd, times: {when})"
              + (f"; {', '.join(extra)}" if extra else ""))
    return 0


def cmd_cg(args: argparse.Namespace) -> int:
    """Coarse-grained fields, stresses, momentum balance and μ(I) of a run or a dump pair."""
    from granflow.postproc import cg
    from granflow.postproc.coarse_grain import Kernel

    window = _window(args.window)
    if args.yz and args.atoms:
        raise UsageError("cg --yz: give a run directory (the walls' positions come from its parameters)")
    try:
        if args.atoms:
            need = [o for o in ("engine", "area", "gravity", "d", "output") if getattr(args, o) is None]
            if need:
                raise UsageError(f"cg --atoms: give {', '.join('--' + o for o in need)} too (a dump "
                                 "pair outside a granflow run has no parameters to read them from)")
            g = [float(x) for x in args.gravity.split(",")]
            if len(g) != 3:
                raise UsageError(f"--gravity {args.gravity!r}: three components gx,gy,gz in m/s²")
            axes = "xyz"
            if args.axis not in axes or args.flow_axis not in axes or args.axis == args.flow_axis:
                raise UsageError(f"--axis {args.axis} --flow-axis {args.flow_axis}: two different axes of x, y, z")
            d = float(args.d)
            setup = cg.CGSetup(area=float(args.area), gravity=tuple(g), d=d,
                               rho_p=float(args.density) if args.density else float("nan"),
                               kernel=Kernel(args.kernel, cg.parse_length(args.width, d)),
                               step=None if args.step is None else cg.parse_length(args.step, d),
                               axis=axes.index(args.axis), flow_axis=axes.index(args.flow_axis))
            result = cg.coarse_grain_dumps(args.atoms, args.contacts, engine=args.engine, setup=setup,
                                           dt=args.dt, window=window, n_blocks=args.blocks)
            out = Path(args.output)
        else:
            if not args.run_dir:
                raise UsageError("cg: give a run directory (or --atoms DUMP --contacts LOCAL_DUMP ...)")
            from granflow.core.lock import assert_idle

            assert_idle(args.run_dir, purpose="coarse-grain it")
            result = cg.coarse_grain_run(args.run_dir, width=args.width, kernel=args.kernel,
                                         step=args.step, window=window, n_blocks=args.blocks)
            out = RunDir(args.run_dir).analysis_dir
        yz = (cg.coarse_grain_yz_run(args.run_dir, width=args.width, kernel=args.kernel, step=args.step,
                                     window=tuple(result.record["window_s"]), n_blocks=args.blocks)
              if args.yz else None)
    except ValueError as exc:
        raise UsageError(str(exc)) from None
    paths = cg.write_cg(result, out, plots=not args.no_plots)
    if yz is not None:
        paths += cg.write_cg_yz(yz, out, plots=not args.no_plots)
    if args.json:
        print(json.dumps(result.json_summary(), indent=2, default=float))
    else:
        print(f"{args.run_dir or args.atoms}: {result.summary()}\n  wrote {', '.join(p.name for p in paths)} in {out}/")
    return 0


def build_parser() -> argparse.ArgumentParser:
    ap = argparse.ArgumentParser(prog="granflow", description=__doc__,
                                 formatter_class=argparse.RawDescriptionHelpFormatter)
    ap.add_argument("--version", action=_VersionAction,
                    help="granflow's version and each engine's, where found")
    sub = ap.add_subparsers(dest="command", required=True, metavar="COMMAND")

    s = sub.add_parser("experiments", help="list the experiments and what each has (engines, "
                       "analysis, checks, campaign rows and fit, report, make target)")
    s.add_argument("--json", action="store_true", help="one JSON list")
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
    s.add_argument("-q", "--quiet", action="store_true",
                   help="no progress (a bar on a terminal, else plain lines on stdout)")
    s.add_argument("--lmp", metavar="PATH", help="the LAMMPS executable (default: "
                   "$GRANFLOW_LMP, granflow.toml, ~/.config/granflow/config.toml, the wheel's)")
    s.add_argument("--liggghts", metavar="PATH", help="the LIGGGHTS executable (default: "
                   "$GRANFLOW_LIGGGHTS, the config files, liggghts on PATH)")
    s.add_argument("--mpirun", metavar="'CMD'", help="the MPI launcher, e.g. 'srun --mpi=pmix' "
                   "(split with shlex; '-n NP' appended unless it says {np}; default: "
                   "$GRANFLOW_MPIRUN, the config files, srun in a Slurm job, else mpiexec)")
    s.set_defaults(func=cmd_run)

    s = sub.add_parser("validate", help="analytic checks of the contact model on real engines")
    s.add_argument("checks", nargs="*", help="checks to run (default: all but pairs, the "
                   "two-species check: granflow validate pairs [--set r_large=...])")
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
    s.add_argument("--region", metavar="X0:X1", help="ssh-open: measure the channel from x = X0 "
                   "to X1 (in d; default: all of it past the jet's transition zone, short of the "
                   "outlet zone)")
    s.add_argument("--windows", type=int, default=None, metavar="N",
                   help="ssh-open: windows along x for the flowing layer's uniformity (default 3)")
    s.add_argument("--no-plots", action="store_true")
    s.set_defaults(func=cmd_analyze)

    s = sub.add_parser("cg", help="coarse-grained fields, stresses, momentum balance and mu(I) "
                       "of a run with contact_dump = true (or any atom + contact dump pair)")
    s.add_argument("run_dir", nargs="?")
    s.add_argument("--width", default="0.5d", help="kernel standard deviation w (default 0.5d; m, mm or d)")
    s.add_argument("--kernel", choices=("lucy", "gaussian"), default="lucy")
    s.add_argument("--step", default=None, help="slab width (default w/2)")
    s.add_argument("--window", metavar="T0:T1", help="time window (s; default: the steady window, "
                   "else the second half of the frames)")
    s.add_argument("--blocks", type=int, default=5, help="blocks of the window for the errors (default 5)")
    s.add_argument("--json", action="store_true", help="print the record as JSON")
    s.add_argument("--no-plots", action="store_true")
    s.add_argument("--yz", action="store_true", help="also the (y, z) fields between the side walls: "
                   "analysis/cg_yz.csv (a run directory only)")
    s.add_argument("--atoms", help="an atom dump (columns id x y z vx vy vz, mass or radius) instead of a run")
    s.add_argument("--contacts", help="its contact (local) dump, same timesteps")
    s.add_argument("--engine", choices=tuple(ENGINES), help="the engine that wrote --contacts")
    s.add_argument("--area", type=float, help="cross-section the profile averages over (m²)")
    s.add_argument("--gravity", help="gx,gy,gz (m/s²)")
    s.add_argument("--d", help="grain diameter (m)")
    s.add_argument("--density", help="grain material density (kg/m³; masses from radius if no mass column)")
    s.add_argument("--axis", default="y", help="profile axis (default y)")
    s.add_argument("--flow-axis", default="x", help="flow axis: the shear stress is sigma_(flow, axis) (default x)")
    s.add_argument("--dt", type=float, help="timestep (s) when the dump has no TIME item")
    s.add_argument("-o", "--output", help="output folder (with --atoms)")
    s.set_defaults(func=cmd_cg)

    s = sub.add_parser("export", help="any LAMMPS/LIGGGHTS dump (text, gzip, binary) or run "
                       "directory as a ParaView time series (VTK)",
                       description="Write one .vtu per frame and a grains.pvd time index. "
                       "Dump files given together are one series (e.g. dump*.liggghts); each "
                       "run directory is its own, with its walls (walls.vtu, wall_*.vtu) and "
                       "fixed base grains (base.vtu).")
    s.add_argument("inputs", nargs="+", metavar="DUMP_OR_RUN_DIR")
    s.add_argument("--vtk", action="store_true", default=True, help="VTK .vtu + .pvd (the default)")
    s.add_argument("-o", "--output", help="output folder (default: RUN_DIR/vtk, or vtk/ beside "
                   "the dump; with several series, one subfolder each)")
    s.add_argument("--mesh", action="append", metavar="STL", help="a wall mesh (STL) to write "
                   "as wall_NAME.vtu; repeatable")
    s.add_argument("-j", "--jobs", type=int, default=None, metavar="N",
                   help="worker processes (default: the CPUs this process may use, for "
                   "32 MB of dump or more; below, none)")
    s.add_argument("--force", action="store_true",
                   help="replace an earlier export in the output folder")
    s.add_argument("--dt", type=float, help="timestep length: the .pvd times are timestep x DT "
                   "where the dump has no times")
    s.add_argument("--columns", metavar="'id type x ...'",
                   help="column names of a LIGGGHTS binary dump (it stores none)")
    s.add_argument("--compress", action="store_true", help="zlib-compress the .vtu arrays")
    s.add_argument("-q", "--quiet", action="store_true", help="no progress bar or lines")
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

    from granflow.campaign.cli import \
        register as register_campaign  # sweep, launch, status, collect

    register_campaign(sub)
    return ap


def _one_line(exc: BaseException) -> str:
    text = str(exc) or type(exc).__name__
    return text if "\n" not in text.strip() else text.strip().replace("\n", "\n  ")


def main(argv: Sequence[str] | None = None) -> int:
    args = build_parser().parse_args(argv)
    try:
        return args.func(args)
    except (GranflowError, OSError) as exc:  # every error a user can act on
        print(f"granflow: error: {_one_line(exc)}", file=sys.stderr)
        return 2
    except KeyboardInterrupt:
        hint = {"run": "; `granflow run DIR --resume` continues from the last restart",
                "launch": "; launch again to finish the campaign"}.get(args.command, "")
        print(f"granflow: interrupted{hint}", file=sys.stderr)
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
