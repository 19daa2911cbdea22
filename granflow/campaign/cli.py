"""The campaign subcommands of ``granflow``: sweep, launch, status, collect.

``granflow.cli.build_parser`` calls :func:`register` with its subparsers.
"""

from __future__ import annotations

import argparse
import functools
import json
import sys
from typing import Callable

from granflow.core.errors import UsageError

from .sweep import CampaignError


def _guard(func: Callable[[argparse.Namespace], int]) -> Callable[[argparse.Namespace], int]:
    """A campaign wait that times out ends as one `granflow: error:` line (exit 2), as every
    GranflowError does in granflow.cli.main."""
    @functools.wraps(func)
    def wrapper(args: argparse.Namespace) -> int:
        try:
            return func(args)
        except TimeoutError as exc:
            print(f"granflow: error: {exc}", file=sys.stderr)
            return 2
    return wrapper


@_guard
def cmd_sweep(args: argparse.Namespace) -> int:
    from granflow import sweeps as examples

    from .sweep import make_campaign

    if args.list:
        for name in examples.names():
            print(name)
        return 0
    if (args.sweep is None) == (args.example is None):
        raise UsageError("give a sweep file or --example NAME (granflow sweep --list)")
    if args.output is None:
        raise UsageError("-o/--output CAMPAIGN_DIR is required")
    if args.example is not None:
        try:
            args.sweep = str(examples.path(args.example))
        except KeyError as exc:
            raise CampaignError(exc.args[0]) from None
    res = make_campaign(args.sweep, args.output)
    total = len(res.added) + len(res.existing)
    print(f"campaign {res.campaign_dir}: {total} points in {args.sweep}: {len(res.added)} new, "
          f"{len(res.existing)} already there (left as they are)")
    for name in res.added:
        print(f"  + runs/{name}")
    if res.not_in_sweep:
        print(f"  ({len(res.not_in_sweep)} earlier points not in this sweep file are kept)")
    return 0


#: launch options that only a Slurm submission takes
_SLURM_ONLY = ("partition", "time", "ntasks", "account", "qos", "mem", "constraint", "gres",
               "sbatch_arg", "wait")


@_guard
def cmd_launch(args: argparse.Namespace) -> int:
    if args.slurm:
        return _launch_slurm(args)
    from .launch_local import launch_local

    given = [n for n in _SLURM_ONLY if getattr(args, n) not in (None, False, [])]
    if given:
        raise UsageError(f"--{given[0].replace('_', '-')} applies to --slurm, not --local")
    res = launch_local(args.campaign, jobs=args.jobs, np=args.np, retry_failed=args.retry_failed,
                       progress=False if args.quiet else None, lmp=args.lmp,
                       liggghts=args.liggghts, mpirun=args.mpirun)
    failed_skipped = [n for n, why in res.skipped.items() if why.startswith("failed")]
    print(f"campaign {args.campaign}: ran {len(res.started)} ({len(res.completed)} completed, "
          f"{len(res.failed)} failed, {len(res.interrupted)} interrupted); "
          f"{res.done} of {res.total} points done")
    if failed_skipped:
        print(f"  {len(failed_skipped)} failed point(s) left alone: launch with --retry-failed")
    if res.signal is not None:
        print(f"granflow: launch stopped by signal {res.signal}; the runs it stopped wrote "
              "'interrupted': launch again to finish the campaign", file=sys.stderr)
        return 128 + res.signal
    return 1 if res.failed else 0


def _launch_slurm(args: argparse.Namespace) -> int:
    from . import status as status_mod
    from .launch_slurm import submit

    sub = submit(args.campaign, ntasks=args.ntasks or args.np, partition=args.partition,
                 time=args.time, retry_failed=args.retry_failed, throttle=args.jobs,
                 account=args.account, qos=args.qos, mem=args.mem, constraint=args.constraint,
                 gres=args.gres, sbatch_args=args.sbatch_arg or (), lmp=args.lmp,
                 liggghts=args.liggghts, mpirun=args.mpirun)
    for w in sub.warnings:
        print(f"granflow: warning: {w}", file=sys.stderr)
    if sub.job_id is None:
        print(f"campaign {args.campaign}: nothing to submit "
              f"({', '.join(sorted(set(sub.skipped.values()))) or 'no points'})")
    else:
        print(f"campaign {args.campaign}: submitted job array {sub.job_id} "
              f"({len(sub.points)} tasks, script {sub.script})")
        for i, name in enumerate(sub.points):
            print(f"  {sub.job_id}_{i}  runs/{name}  (log slurm/{name}.{sub.job_id}_{i}.out)")
    if args.wait:
        names = sub.points or None
        try:
            sts = status_mod.wait(args.campaign, names, poll=args.poll,
                                  progress=False if args.quiet else None)
        except KeyboardInterrupt:
            print(f"granflow: stopped waiting; the Slurm tasks go on (granflow status "
                  f"{args.campaign})", file=sys.stderr)
            return 130
        c = status_mod.counts(sts)
        print(f"campaign {args.campaign}: " + status_mod.summary_line(sts))
        return 1 if c["failed"] or c["cancelled"] else 0
    return 0


@_guard
def cmd_status(args: argparse.Namespace) -> int:
    from . import status as status_mod

    rep = status_mod.report(args.campaign)
    if args.json:
        print(json.dumps(rep, indent=2))
    else:
        print(status_mod.format_report(rep, tail=args.tail))
    return 0


@_guard
def cmd_collect(args: argparse.Namespace) -> int:
    from .collect import collect

    res = collect(args.campaign, jobs=args.jobs)
    for note in res.notes:
        print(f"granflow: note: {note}", file=sys.stderr)
    print(f"campaign {args.campaign}: {len(res.rows)} finished run(s) tabulated"
          + (f", {len(res.unfinished)} not finished (left out)" if res.unfinished else "")
          + f": {', '.join(str(p) for p in res.written)}")
    for name, err in res.errors.items():
        print(f"  analysis failed for {name}: {err}", file=sys.stderr)
    if res.fits is not None:
        print(f"  campaign fit: {json.dumps(res.fits, default=float)}")
    return 1 if res.errors else 0


def register(sub: argparse._SubParsersAction) -> None:
    """Add the campaign subcommands to granflow's subparsers."""
    s = sub.add_parser("sweep", help="write a campaign: one run directory per point of a sweep file",
                       description="Expand SWEEP.toml (experiment, engine, [base], [axes], mode, np) "
                       "into CAMPAIGN/runs/<point>/ and CAMPAIGN/campaign.json. Every point is "
                       "validated first; running it again adds only the missing points.")
    s.add_argument("sweep", nargs="?", help="the sweep file (TOML)")
    s.add_argument("--example", metavar="NAME",
                   help="an example sweep shipped with granflow instead of a file (see --list)")
    s.add_argument("--list", action="store_true", help="list the example sweeps and stop")
    s.add_argument("-o", "--output", metavar="CAMPAIGN_DIR",
                   help="campaign directory (created, or extended)")
    s.set_defaults(func=cmd_sweep)

    s = sub.add_parser("launch", help="run a campaign's pending points, locally or on Slurm",
                       description="Run what is pending: points never run, interrupted or "
                       "cancelled ones (resumed from their restart files when they have some); "
                       "failed ones only with --retry-failed; never a completed one.")
    s.add_argument("campaign", metavar="CAMPAIGN_DIR")
    where = s.add_mutually_exclusive_group(required=True)
    where.add_argument("--local", action="store_true", help="run here, JOBS at a time")
    where.add_argument("--slurm", action="store_true", help="submit one Slurm job array")
    s.add_argument("-j", "--jobs", type=int, default=None,
                   help="local: concurrent runs (default: CPUs / np); Slurm: array throttle %%J")
    s.add_argument("--np", type=int, default=None, help="MPI ranks per run (default: the sweep's np)")
    s.add_argument("--retry-failed", action="store_true", help="also rerun the failed points")
    s.add_argument("--partition", help="Slurm partition")
    s.add_argument("--time", help="Slurm time limit per task (e.g. 1:00:00)")
    s.add_argument("--ntasks", type=int, default=None,
                   help="Slurm tasks (MPI ranks) per run (default: --np, else the sweep's np)")
    s.add_argument("--account", help="Slurm account (sbatch --account)")
    s.add_argument("--qos", help="Slurm quality of service (sbatch --qos)")
    s.add_argument("--mem", help="Slurm memory per node, e.g. 4G (sbatch --mem)")
    s.add_argument("--constraint", help="Slurm node features (sbatch --constraint)")
    s.add_argument("--gres", help="Slurm generic resources, e.g. gpu:1 (sbatch --gres)")
    s.add_argument("--sbatch-arg", action="append", metavar="'--OPT=VALUE'",
                   help="any other sbatch option, one per use (repeatable): one #SBATCH line "
                   "each, e.g. --sbatch-arg=--exclusive --sbatch-arg='--comment=a b'")
    s.add_argument("--lmp", metavar="PATH", help="the LAMMPS executable of every run "
                   "(default: $GRANFLOW_LMP, CAMPAIGN/granflow.toml, the user config, the wheel's)")
    s.add_argument("--liggghts", metavar="PATH", help="the LIGGGHTS executable of every run")
    s.add_argument("--mpirun", metavar="'CMD'", help="the MPI launcher of every run, e.g. "
                   "'srun --mpi=pmix' (default: $GRANFLOW_MPIRUN, the config files, srun "
                   "inside a Slurm job, else mpiexec)")
    s.add_argument("--wait", action="store_true",
                   help="Slurm: wait until the submitted tasks have finished")
    s.add_argument("--poll", type=float, default=2.0, help="seconds between checks with --wait")
    s.add_argument("-q", "--quiet", action="store_true", help="no progress bar")
    s.set_defaults(func=cmd_launch)

    s = sub.add_parser("status", help="state of every run of a campaign (run.json and Slurm)")
    s.add_argument("campaign", metavar="CAMPAIGN_DIR")
    s.add_argument("--json", action="store_true", help="print one JSON object")
    s.add_argument("--tail", type=int, default=5, help="log lines shown for a failed run")
    s.set_defaults(func=cmd_status)

    s = sub.add_parser("collect", help="analyze the finished runs: results.csv (+ .parquet)")
    s.add_argument("campaign", metavar="CAMPAIGN_DIR")
    s.add_argument("-j", "--jobs", type=int, default=None, help="analysis processes (default: CPUs)")
    s.set_defaults(func=cmd_collect)
