"""Per-run state of a campaign, from run.json and (for Slurm launches) from Slurm.

States, and what ``granflow launch`` does with each:

=============  ==========================================================  ===========
state          meaning                                                     launch
=============  ==========================================================  ===========
pending        never run (no run.json)                                     runs it
queued         its Slurm task waits (PENDING, ...)                         leaves it
running        its Slurm task runs, or a process holds its run directory   leaves it
               (``.granflow.lock``), or its local ``granflow run`` is alive
done           run.json says completed                                     leaves it
interrupted    run.json says interrupted (Ctrl-C, kill), or says running   resumes it
               but its process is gone
cancelled      its Slurm task was cancelled (scancel) before it finished    resumes it
failed         run.json says failed (reason: its ERROR lines), or the      only with
               Slurm task ended FAILED / TIMEOUT / OUT_OF_MEMORY / ...     --retry-failed
=============  ==========================================================  ===========

"Resumes" means ``granflow run --resume`` when the run has restart files, else a fresh
run after removing what the previous attempt wrote (everything in the run directory but
its inputs: params.json, the deck, the experiment file, the lock file). A completed run,
or one whose directory a process holds, is never touched.

Slurm is asked only about the tasks a point was last submitted to (recorded in
campaign.json): ``squeue -h -t all -j JOBID --array -o "%i %T %r"``, then
``scontrol -o show job JOBID_TASK`` for the exit code of a task that did not complete.
Final task states are cached in campaign.json, so a cancelled task still shows
CANCELLED after slurmctld has forgotten the job (MinJobAge); where Slurm accounting works
(``sacct``), a task squeue forgot before any status looked is read from it
(:func:`granflow.campaign.slurm.job_states`).
"""

from __future__ import annotations

import json
import os
import shutil
import time
from collections import Counter
from dataclasses import asdict, dataclass, field
from pathlib import Path
from typing import Any, Iterable

from granflow import runner
from granflow.core import lock as rundir_lock
from granflow.core import rundir
from granflow.core.rundir import RunDir

from . import slurm as slurm_mod
from . import sweep as sweep_mod
from .sweep import CampaignError

LAUNCH_LOCK = ".launch.lock"
STATES = ("pending", "queued", "running", "interrupted", "cancelled", "failed", "done")
TAIL_LINES = 10


@dataclass
class RunStatus:
    name: str
    run_dir: str  # relative to the campaign directory
    values: dict[str, Any]
    state: str
    reason: str = ""
    run_state: str | None = None  # run.json's state
    launch: str = ""  # "local" | "slurm" | ""
    slurm_task: str = ""  # JOBID_TASK of the last submission
    slurm_state: str = ""
    slurm_reason: str = ""
    exit_code: str = ""
    errors: list[str] = field(default_factory=list)
    log_tail: list[str] = field(default_factory=list)
    log: str = ""  # the file the tail comes from, relative to the campaign
    wall_time_s: float | None = None
    last_step: int | None = None
    steps: int | None = None
    resumable: bool = False  # interrupted, with restart files to continue from
    action: str = "skip"  # for launch: run | resume | skip
    note: str = ""  # why launch skips it

    def as_dict(self) -> dict[str, Any]:
        return asdict(self)


def _tail(path: Path, n: int = TAIL_LINES) -> list[str]:
    try:
        with path.open("rb") as fh:
            fh.seek(0, os.SEEK_END)
            size = fh.tell()
            fh.seek(max(0, size - 16384))
            data = fh.read().decode("utf-8", "replace")
    except OSError:
        return []
    lines = [ln.rstrip() for ln in data.splitlines() if ln.strip()]
    return lines[-n:]


def _process_alive(rec: dict[str, Any]) -> bool:
    """Is the ``granflow run`` that wrote this 'running' record still alive (this host)?"""
    pid = rec.get("pid")
    if not isinstance(pid, int) or rec.get("host") != os.uname().nodename:
        return False
    try:
        os.kill(pid, 0)
    except ProcessLookupError:
        return False
    except PermissionError:
        return True
    try:  # a recycled pid belongs to some other program
        cmdline = Path(f"/proc/{pid}/cmdline").read_bytes()
    except OSError:
        return True
    return b"granflow" in cmdline


def _read_run(run_dir: Path) -> tuple[dict[str, Any] | None, str]:
    try:
        return RunDir(run_dir).record(), ""
    except (OSError, json.JSONDecodeError) as exc:
        return None, f"run.json unreadable: {exc}"


def slurm_task_states(campaign_dir: Path, campaign: dict[str, Any], *, strict: bool,
                      warnings: list[str]) -> dict[tuple[str, int], slurm_mod.TaskState]:
    """{(job_id, task): state} for the jobs the points were last submitted to."""
    wanted = {p["launch"]["job_id"] for p in campaign["points"]
              if (p.get("launch") or {}).get("kind") == "slurm"}
    out: dict[tuple[str, int], slurm_mod.TaskState] = {}
    new_final: dict[str, dict[str, dict[str, str]]] = {}
    for job in campaign.get("jobs", []):
        if job["job_id"] not in wanted:
            continue
        try:
            states = slurm_mod.job_states(job)
        except slurm_mod.SlurmError as exc:
            if strict:
                raise
            warnings.append(f"Slurm not reachable, states from run.json only: {exc}")
            return {}
        for task, st in states.items():
            out[(job["job_id"], task)] = st
            if st.state not in slurm_mod.ACTIVE and str(task) not in (job.get("final") or {}):
                new_final.setdefault(job["job_id"], {})[str(task)] = {
                    "state": st.state, "reason": st.reason, "exit_code": st.exit_code,
                    "stdout": st.stdout}
    if new_final:
        def cache(data: dict[str, Any]) -> None:
            for job in data.get("jobs", []):
                job.setdefault("final", {}).update(new_final.get(job["job_id"], {}))
        try:
            sweep_mod.update_campaign(campaign_dir, cache)
        except OSError as exc:  # a read-only campaign still shows its status
            warnings.append(f"could not cache the final Slurm states: {exc}")
    return out


def _has_restart(run_dir: Path, engine: str) -> bool:
    return runner.latest_restart(run_dir, engine) is not None


def classify(campaign_dir: Path, campaign: dict[str, Any], point: dict[str, Any],
             task: slurm_mod.TaskState | None) -> RunStatus:
    run_dir = campaign_dir / point["run_dir"]
    launch = (point.get("launch") or {}).get("kind", "")
    st = RunStatus(point["name"], point["run_dir"], point.get("values", {}), "pending",
                   launch=launch)
    rec, note = _read_run(run_dir)
    if note:
        st.note = note
    if task is not None:
        st.slurm_task, st.slurm_state, st.slurm_reason = task.id, task.state, task.reason
        st.exit_code = task.exit_code
    if rec:
        st.run_state = rec.get("state")
        st.errors = list(rec.get("errors") or [])
        st.wall_time_s = rec.get("wall_time_s")
        st.last_step, st.steps = rec.get("last_step"), rec.get("steps")
    rstate = st.run_state
    if rstate == "completed":
        st.state = "done"
    elif task is not None and task.state in slurm_mod.ACTIVE:
        st.state = "queued" if task.state in slurm_mod.QUEUED else "running"
        st.reason = task.state + (f" ({task.reason})" if task.reason not in ("", "None") else "")
    elif (busy := rundir_lock.holder(run_dir)) is not None:  # a process holds its lock
        st.state = "running"
        st.reason = rundir_lock.holder_text(busy)
    elif rstate == "running" and _process_alive(rec):
        st.state = "running"
        st.reason = f"granflow run pid {rec['pid']} on {rec.get('host')}"
    elif task is not None and task.state in slurm_mod.FAILED:
        st.state = "cancelled" if task.state == "CANCELLED" else "failed"
        st.reason = task.state + (f" (exit {task.exit_code})" if task.exit_code else "")
        if rstate == "failed" and st.errors:
            st.reason += f": {st.errors[0]}"
    elif rstate == "failed":
        st.state = "failed"
        st.reason = st.errors[0] if st.errors else "run.json says failed"
    elif rstate == "interrupted":
        st.state = "interrupted"
        st.reason = f"at step {st.last_step} of {st.steps}"
    elif rstate == "running":
        if rec.get("host") != os.uname().nodename and task is None:
            st.state = "running"  # another machine, and no Slurm task says it has ended
            st.reason = f"run.json says running on {rec.get('host')} (not checked from here)"
        else:
            st.state = "interrupted"
            st.reason = "run.json says running but its process is gone (killed hard?)"
    elif task is not None and task.state == "COMPLETED":
        st.state = "failed"  # the task ended without a record: the script itself failed
        st.reason = "Slurm task COMPLETED but the run left no run.json"
    # the log tail: the engine's log, else the Slurm task's output
    candidates = [run_dir / rec["log"]] if rec and rec.get("log") else []
    if task is not None:
        candidates.append(Path(task.stdout) if task.stdout
                          else campaign_dir / slurm_mod.SLURM_DIR / f"{task.id}.out")
    if st.state in ("failed", "cancelled", "interrupted", "running"):
        for cand in candidates:
            if cand.is_file():
                st.log_tail = _tail(cand)
                st.log = os.path.relpath(cand, campaign_dir)
                break
    # what launch would do
    st.resumable = rstate in ("interrupted", "running") and _has_restart(run_dir, campaign["engine"])
    if st.state in ("pending", "interrupted", "cancelled"):
        st.action = "resume" if st.resumable else "run"
    elif st.state == "failed":
        st.note = "failed: launch again with --retry-failed"
    elif st.state in ("queued", "running"):
        st.note = st.state
    return st


def statuses(campaign_dir: str | Path, campaign: dict[str, Any] | None = None, *,
             slurm: bool = True, strict: bool = False,
             warnings: list[str] | None = None) -> list[RunStatus]:
    """The state of every point of the campaign, in campaign order."""
    campaign_dir = Path(campaign_dir).resolve()
    campaign = campaign or sweep_mod.load_campaign(campaign_dir)
    warnings = warnings if warnings is not None else []
    tasks = slurm_task_states(campaign_dir, campaign, strict=strict, warnings=warnings) if slurm else {}
    out = []
    for point in campaign["points"]:
        launch = point.get("launch") or {}
        task = tasks.get((launch.get("job_id"), launch.get("task"))) if launch.get("kind") == "slurm" else None
        out.append(classify(campaign_dir, campaign, point, task))
    return out


def select(sts: Iterable[RunStatus], *, retry_failed: bool = False) -> tuple[list[RunStatus], dict[str, str]]:
    """The points a launch runs, and why it leaves each other one."""
    todo, skipped = [], {}
    for st in sts:
        if st.state == "failed" and retry_failed:  # a TIMEOUT with restart files continues
            st.action = "resume" if st.resumable else "run"
        if st.action in ("run", "resume"):
            todo.append(st)
        else:
            skipped[st.name] = st.note or st.state
    return todo, skipped


def clean_outputs(campaign_dir: Path, campaign: dict[str, Any], name: str) -> list[str]:
    """Remove what a previous attempt wrote in a point's run directory (all but its inputs)."""
    point = sweep_mod.point_by_name(campaign)[name]
    run_dir = campaign_dir / point["run_dir"]
    rec, _ = _read_run(run_dir)
    if rec and rec.get("state") == "completed":
        raise CampaignError(f"{run_dir}: completed; refusing to clean it")
    busy = rundir_lock.holder(run_dir)
    if busy is not None:
        raise CampaignError(f"{run_dir}: refusing to clean it: {rundir_lock.describe(busy)}")
    params = RunDir(run_dir).params()
    keep = set(point.get("inputs") or []) | {rundir.PARAMS_FILE, params["deck"],
                                             rundir.LOCK_FILE}
    if params.get("experiment_file"):
        keep.add(params["experiment_file"])
    removed = []
    for entry in sorted(run_dir.iterdir()):
        if entry.name in keep:
            continue
        if entry.is_dir() and not entry.is_symlink():
            shutil.rmtree(entry)
        else:
            entry.unlink()
        removed.append(entry.name)
    return removed


def counts(sts: Iterable[RunStatus]) -> Counter:
    return Counter(st.state for st in sts)


def summary_line(sts: list[RunStatus]) -> str:
    c = counts(sts)
    parts = [f"{c[s]} {s}" for s in STATES if c[s]]
    return f"{len(sts)} points: " + (", ".join(parts) if parts else "none")


def report(campaign_dir: str | Path) -> dict[str, Any]:
    """Everything ``granflow status --json`` prints."""
    campaign_dir = Path(campaign_dir).resolve()
    campaign = sweep_mod.load_campaign(campaign_dir)
    warnings: list[str] = []
    sts = statuses(campaign_dir, campaign, warnings=warnings)
    return {
        "campaign": str(campaign_dir),
        "experiment": campaign["experiment"],
        "engine": campaign["engine"],
        "counts": {s: counts(sts)[s] for s in STATES},
        "jobs": [j["job_id"] for j in campaign.get("jobs", [])],
        "warnings": warnings,
        "runs": [st.as_dict() for st in sts],
    }


def format_report(rep: dict[str, Any], *, tail: int = 5) -> str:
    runs = rep["runs"]
    lines = [f"campaign {rep['campaign']}: {rep['experiment']} on {rep['engine']}, "
             + summary_line([RunStatus(**r) for r in runs])]
    lines += [f"warning: {w}" for w in rep["warnings"]]
    width = max([len(r["name"]) for r in runs] + [3])
    lines.append(f"  {'run':{width}s}  {'state':11s}  {'slurm':22s}  detail")
    for r in runs:
        slurm = f"{r['slurm_task']} {r['slurm_state']}".strip()
        detail = r["reason"]
        if r["state"] == "done" and r["wall_time_s"] is not None:
            detail = f"{r['last_step']} steps in {r['wall_time_s']:.1f} s"
        lines.append(f"  {r['name']:{width}s}  {r['state']:11s}  {slurm:22s}  {detail}")
        if r["state"] in ("failed", "cancelled") and r["log_tail"]:
            lines.append(f"      {r['log']}:")
            lines += [f"      | {ln}" for ln in r["log_tail"][-tail:]]
    return "\n".join(lines)


def wait(campaign_dir: str | Path, names: Iterable[str] | None = None, *, poll: float = 2.0,
         timeout: float | None = None, progress: bool | None = None) -> list[RunStatus]:
    """Wait until none of ``names`` (default: all points) is queued or running: a tqdm bar
    on a terminal, plain lines where stdout is not one (every tenth, at least every 60 s)."""
    from tqdm import tqdm

    campaign_dir = Path(campaign_dir).resolve()
    names = set(names) if names is not None else None
    t0 = time.monotonic()
    bar = None
    plain = None
    c: Counter = Counter()
    try:
        while True:
            sts = [s for s in statuses(campaign_dir) if names is None or s.name in names]
            c = counts(sts)
            finished = len(sts) - c["queued"] - c["running"]
            if bar is None:
                bar = tqdm(total=len(sts), unit="run", desc=f"campaign {campaign_dir.name}",
                           disable=None if progress is None else not progress, dynamic_ncols=True)
                if runner.plain_progress_wanted(progress):
                    plain = runner.PlainProgress(
                        len(sts), label=f"campaign {campaign_dir.name}", unit="run",
                        initial=finished, detail=lambda _n: (
                            f", {c['running']} running, {c['queued']} queued, "
                            f"{c['failed'] + c['cancelled']} failed or cancelled"))
            elif plain is not None:
                plain.update(finished)
                plain.tick()
            bar.n = finished
            bar.set_postfix(queued=c["queued"], running=c["running"], failed=c["failed"], refresh=False)
            bar.refresh()
            if not c["queued"] and not c["running"]:
                return sts
            if timeout is not None and time.monotonic() - t0 > timeout:
                raise TimeoutError(f"{campaign_dir}: still {c['queued']} queued, {c['running']} "
                                   f"running after {timeout:g} s")
            time.sleep(poll)
    finally:
        if bar is not None:
            bar.close()
