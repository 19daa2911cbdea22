"""Slurm: the sbatch / squeue / scontrol / scancel wrappers and the job-array script.

One submission = one job array: task ``i`` runs the ``i``-th line of a list file
(``slurm/array-K.list``: a run directory relative to the campaign, then ``--resume`` when
the run continues from its restart files) as ``granflow run DIR --np $SLURM_NTASKS -q``.
The job id and the task -> point map are recorded in campaign.json (atomically).

Facts this relies on (Slurm 22.05, measured on a single-node cluster, see
cluster/README.md): a job array has no overall state, each task has its own;
``squeue -h -t all -j ID --array -o "%i %T %r"`` lists every task, pending ones included,
finished ones for MinJobAge seconds (300 by default), and prints nothing (or fails with
"Invalid job id") once the job is forgotten; ``scontrol -o show job ID_TASK`` gives the
exit code; ``sacct`` needs accounting, which a small cluster may not have, so it is not used.
"""

from __future__ import annotations

import os
import shlex
import shutil
import subprocess
import sys
from dataclasses import dataclass
from pathlib import Path
from typing import Any

from granflow.io import atomic_write_text

from . import sweep as sweep_mod
from .sweep import CampaignError

SLURM_DIR = "slurm"
#: Task states in which the task still holds (or waits for) resources.
ACTIVE = frozenset({
    "PENDING", "CONFIGURING", "RUNNING", "COMPLETING", "SUSPENDED", "REQUEUED",
    "REQUEUE_HOLD", "REQUEUE_FED", "RESIZING", "SIGNALING", "STAGE_OUT", "STOPPED",
    "RESV_DEL_HOLD", "SPECIAL_EXIT",
})
QUEUED = frozenset({"PENDING", "REQUEUED", "REQUEUE_HOLD", "REQUEUE_FED", "RESV_DEL_HOLD",
                    "SPECIAL_EXIT", "SUSPENDED", "STOPPED"})
#: Final states that mean the task did not finish its run.
FAILED = frozenset({"FAILED", "TIMEOUT", "CANCELLED", "OUT_OF_MEMORY", "NODE_FAIL",
                    "BOOT_FAIL", "DEADLINE", "PREEMPTED"})


class SlurmError(RuntimeError):
    """A Slurm command failed or Slurm is not reachable; the message quotes it."""


@dataclass(frozen=True)
class TaskState:
    job_id: str
    task: int
    state: str  # squeue's %T, e.g. PENDING, RUNNING, COMPLETED, FAILED, CANCELLED
    reason: str = ""
    exit_code: str = ""  # scontrol's ExitCode, e.g. "2:0"
    stdout: str = ""

    @property
    def id(self) -> str:
        return f"{self.job_id}_{self.task}"


def _run(cmd: list[str], *, timeout: float = 30, check: bool = True) -> subprocess.CompletedProcess:
    exe = shutil.which(cmd[0])
    if exe is None:
        raise SlurmError(f"{cmd[0]} not found: Slurm's client commands are not installed "
                         "(apt-get install slurm-client, or cluster/local_slurm.sh)")
    try:
        proc = subprocess.run([exe, *cmd[1:]], capture_output=True, text=True, timeout=timeout)
    except subprocess.TimeoutExpired:
        raise SlurmError(f"{shlex.join(cmd)}: no answer in {timeout:g} s (is slurmctld up? "
                         f"SLURM_CONF={os.environ.get('SLURM_CONF', '')!r})") from None
    if check and proc.returncode != 0:
        msg = (proc.stderr or proc.stdout).strip().splitlines()
        raise SlurmError(f"{shlex.join(cmd)}: exit {proc.returncode}: {' / '.join(msg[-3:])}")
    return proc


def sbatch(script: Path, *, cwd: Path) -> str:
    """Submit ``script``; the job id."""
    out = _run(["sbatch", "--parsable", str(script)], timeout=60).stdout.strip()
    job_id = out.split(";")[0].strip()
    if not job_id.isdigit():
        raise SlurmError(f"sbatch {script}: unexpected answer {out!r}")
    return job_id


def _task_of(ident: str, job_id: str) -> int | None:
    head, sep, tail = ident.partition("_")
    if head != job_id or not sep or not tail.isdigit():
        return None
    return int(tail)


def squeue_tasks(job_id: str) -> dict[int, TaskState]:
    """Every task of job array ``job_id`` that slurmctld still knows: {task: state}."""
    proc = _run(["squeue", "-h", "-t", "all", "-j", job_id, "--array", "-o", "%i %T %r"],
                check=False)
    if proc.returncode != 0:
        if "Invalid job id" in proc.stderr:
            return {}
        msg = proc.stderr.strip() or proc.stdout.strip()
        raise SlurmError(f"squeue -j {job_id}: exit {proc.returncode}: {msg}")
    out: dict[int, TaskState] = {}
    for line in proc.stdout.splitlines():
        parts = line.split(None, 2)
        if len(parts) < 2:
            continue
        task = _task_of(parts[0], job_id)
        if task is not None:
            out[task] = TaskState(job_id, task, parts[1], parts[2] if len(parts) > 2 else "")
    return out


def scontrol_show(ident: str) -> dict[str, str] | None:
    """``scontrol -o show job ID`` as a dict, or None if slurmctld no longer knows it."""
    proc = _run(["scontrol", "-o", "show", "job", ident], check=False)
    if proc.returncode != 0:
        if "Invalid job id" in proc.stderr:
            return None
        raise SlurmError(f"scontrol show job {ident}: {proc.stderr.strip()}")
    fields: dict[str, str] = {}
    for line in proc.stdout.splitlines()[:1]:
        for tok in line.split():
            key, sep, value = tok.partition("=")
            if sep and key not in fields:
                fields[key] = value
    return fields


def task_details(state: TaskState) -> TaskState:
    """Add the exit code and output file (scontrol) to a finished task's state."""
    info = scontrol_show(state.id)
    if not info:
        return state
    return TaskState(state.job_id, state.task, info.get("JobState", state.state),
                     info.get("Reason", state.reason) if state.reason in ("", "None")
                     else state.reason, info.get("ExitCode", ""), info.get("StdOut", ""))


def scancel(ident: str, *, signal: str | None = None) -> None:
    cmd = ["scancel", *([f"--signal={signal}"] if signal else []), ident]
    _run(cmd)


def job_states(job: dict[str, Any]) -> dict[int, TaskState]:
    """States of one recorded job's tasks: live from Slurm, else the cached final ones."""
    cached = {int(k): TaskState(job["job_id"], int(k), c["state"], c.get("reason", ""),
                                c.get("exit_code", ""), c.get("stdout", ""))
              for k, c in (job.get("final") or {}).items()}
    out = dict(cached)
    for task, st in squeue_tasks(job["job_id"]).items():
        if st.state in ACTIVE or task not in cached:  # a requeued task is live again
            out[task] = task_details(st) if st.state in FAILED else st
    return out


# --- the job-array script ----------------------------------------------------------------

def granflow_command() -> list[str]:
    beside = Path(sys.executable).with_name("granflow")
    if beside.is_file():
        return [str(beside)]
    found = shutil.which("granflow")
    return [found] if found else [sys.executable, "-m", "granflow.cli"]


def write_array(campaign_dir: Path, index: int, lines: list[str], *, ntasks: int,
                partition: str | None, time: str | None, throttle: int | None,
                job_name: str) -> tuple[Path, Path]:
    """Write ``slurm/array-K.sh`` and its list ``slurm/array-K.list``; both paths."""
    sdir = campaign_dir / SLURM_DIR
    sdir.mkdir(exist_ok=True)
    listing = sdir / f"array-{index}.list"
    script = sdir / f"array-{index}.sh"
    atomic_write_text(listing, "".join(f"{line}\n" for line in lines))
    array = f"0-{len(lines) - 1}" + (f"%{throttle}" if throttle else "")
    directives = [
        f"--job-name={job_name}",
        f"--array={array}",
        f"--ntasks={ntasks}",
        f"--output={sdir}/%A_%a.out",
        "--open-mode=append",
    ]
    if partition:
        directives.append(f"--partition={partition}")
    if time:
        directives.append(f"--time={time}")
    granflow = shlex.join(granflow_command())
    text = "\n".join([
        "#!/bin/bash",
        *(f"#SBATCH {d}" for d in directives),
        f"# granflow campaign {campaign_dir}: job array {index}, one task per line of",
        f"# {listing.name} (a run directory, then --resume when it continues a killed run).",
        f"cd {shlex.quote(str(campaign_dir))} || exit 1",
        f'line=$(sed -n "$((SLURM_ARRAY_TASK_ID + 1))p" {shlex.quote(str(listing))})',
        'read -r run_dir flags <<<"$line"',
        'if [ -z "$run_dir" ]; then',
        '  echo "granflow: task $SLURM_ARRAY_TASK_ID: no line in the run list" >&2; exit 1',
        "fi",
        'echo "granflow task ${SLURM_ARRAY_JOB_ID}_${SLURM_ARRAY_TASK_ID}: $run_dir $flags'
        ' on $(hostname), $SLURM_NTASKS ranks, $(date -u +%FT%TZ)"',
        "# shellcheck disable=SC2086",
        f'exec {granflow} run "$run_dir" --np "${{SLURM_NTASKS:-1}}" -q $flags',
        "",
    ])
    atomic_write_text(script, text)
    script.chmod(0o755)
    return script, listing


@dataclass
class Submission:
    job_id: str | None
    points: list[str]
    script: Path | None
    skipped: dict[str, str]  # name -> why it was not submitted


def submit(campaign_dir: str | Path, *, ntasks: int | None = None, partition: str | None = None,
           time: str | None = None, retry_failed: bool = False,
           throttle: int | None = None) -> Submission:
    """Submit the campaign's pending points as one job array; record it in campaign.json."""
    from . import status as status_mod

    campaign_dir = Path(campaign_dir).resolve()
    with sweep_mod.locked(campaign_dir, status_mod.LAUNCH_LOCK, blocking=False) as free:
        if not free:
            raise CampaignError(f"{campaign_dir}: a local launch is running on this campaign")
        campaign = sweep_mod.load_campaign(campaign_dir)
        # strict: with Slurm unreachable, a queued task could be submitted twice
        statuses = status_mod.statuses(campaign_dir, campaign, slurm=True, strict=True)
        todo, skipped = status_mod.select(statuses, retry_failed=retry_failed)
        if not todo:
            return Submission(None, [], None, skipped)
        ntasks = ntasks or int(campaign.get("np", 1))
        lines = []
        for st in todo:
            if st.action == "run":
                status_mod.clean_outputs(campaign_dir, campaign, st.name)
            lines.append(st.run_dir + (" --resume" if st.action == "resume" else ""))
        index = len(campaign.get("jobs", [])) + 1
        job_name = "gf-" + sweep_mod.format_value(campaign_dir.name)[:40]
        script, listing = write_array(campaign_dir, index, lines, ntasks=ntasks,
                                      partition=partition, time=time, throttle=throttle,
                                      job_name=job_name)
        job_id = sbatch(script, cwd=campaign_dir)
        names = [st.name for st in todo]

        def record(data: dict[str, Any]) -> None:
            data.setdefault("jobs", []).append({
                "job_id": job_id, "index": index, "submitted": sweep_mod.now(),
                "script": str(script.relative_to(campaign_dir)),
                "list": str(listing.relative_to(campaign_dir)),
                "tasks": names, "ntasks": ntasks, "partition": partition, "time": time,
                "retry_failed": retry_failed, "final": {},
            })
            by_name = sweep_mod.point_by_name(data)
            for i, name in enumerate(names):
                by_name[name]["launch"] = {"kind": "slurm", "job_id": job_id, "task": i,
                                           "at": sweep_mod.now()}

        sweep_mod.update_campaign(campaign_dir, record)
    return Submission(job_id, names, script, skipped)
