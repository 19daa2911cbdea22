"""Slurm: the sbatch / squeue / scontrol / scancel wrappers and the job-array script.

One submission = one job array: task ``i`` runs the ``i``-th line of a list file
(``slurm/array-K.list``: a run directory relative to the campaign, then ``--resume`` when
the run continues from its restart files) as ``granflow run DIR --np $SLURM_NTASKS``
(no ``-q``: its plain progress lines go to the task's log). The job id and the task ->
point map are recorded in campaign.json (atomically).

The script carries the site's sbatch options (``--account``, ``--qos``, ``--mem``,
``--constraint``, ``--gres``, any ``--sbatch-arg``: one ``#SBATCH`` line each, quoted with
shlex where needed, which sbatch reads back; checked by :func:`sbatch_directive`), the
config's ``[slurm] preamble`` lines (``module load ...``) before the granflow command, and
the launch's ``--lmp``/``--liggghts``/``--mpirun`` and ``GRANFLOW_*`` variables. Each
task's log is ``slurm/JOB_TASK.out``, with a link ``slurm/<run name>.JOB_TASK.out``.

Facts this relies on (Slurm 22.05, measured on a single-node cluster, see
cluster/README.md): a job array has no overall state, each task has its own;
``squeue -h -t all -j ID --array -o "%i %T %r"`` lists every task, pending ones included,
finished ones for MinJobAge seconds (300 by default), and prints nothing (or fails with
"Invalid job id") once the job is forgotten; ``scontrol -o show job ID_TASK`` gives the
exit code. ``sacct`` needs accounting (slurmdbd), which a small cluster may not have: it is
used only where it works (:func:`accounting_available` runs it once per process), for the
tasks squeue has forgotten and no earlier status cached; without it, those stay unknown.
"""

from __future__ import annotations

import os
import re
import shlex
import shutil
import subprocess
import sys
from dataclasses import dataclass
from pathlib import Path
from typing import Any, Mapping, Sequence

from granflow.core.errors import GranflowError
from granflow.core.io import atomic_write_text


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


class SlurmError(GranflowError, RuntimeError):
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


_ACCOUNTING: dict[str, bool] = {}


def accounting_available() -> bool:
    """Whether ``sacct`` works here (Slurm accounting is configured): asked once per
    process and Slurm configuration."""
    key = os.environ.get("SLURM_CONF", "")
    if key not in _ACCOUNTING:
        try:
            proc = _run(["sacct", "-n", "-X", "-P", "-o", "JobID", "-S", "now"], check=False,
                        timeout=20)
            _ACCOUNTING[key] = proc.returncode == 0
        except SlurmError:
            _ACCOUNTING[key] = False
    return _ACCOUNTING[key]


def _expand_tasks(spec: str) -> list[int]:
    """``3``, ``[0-2,5]``, ``[0-9%2]`` (sacct's pending array tasks) as task numbers."""
    spec = spec.strip("[]").split("%")[0]
    out: list[int] = []
    for part in spec.split(","):
        lo, _, hi = part.partition("-")
        if lo.isdigit() and (not hi or hi.isdigit()):
            out += list(range(int(lo), int(hi or lo) + 1))
    return out


def sacct_tasks(job_id: str) -> dict[int, TaskState]:
    """Every task of job array ``job_id`` that accounting knows: {task: state}. sacct's
    states may carry words after the state (``CANCELLED by 0``): only the state is kept."""
    proc = _run(["sacct", "-n", "-X", "-P", "-j", job_id, "-o", "JobID,State,ExitCode,Reason"],
                check=False)
    if proc.returncode != 0:
        return {}
    out: dict[int, TaskState] = {}
    for line in proc.stdout.splitlines():
        parts = line.split("|")
        if len(parts) < 3:
            continue
        head, sep, tail = parts[0].partition("_")
        if head != job_id or not sep:
            continue
        state = (parts[1].split() or [""])[0]
        reason = parts[3] if len(parts) > 3 else ""
        for task in _expand_tasks(tail):
            out[task] = TaskState(job_id, task, state, reason, parts[2])
    return out


def job_states(job: dict[str, Any]) -> dict[int, TaskState]:
    """States of one recorded job's tasks: live from Slurm (squeue; scontrol for a failed
    task's exit code), else the cached final ones, else accounting's (sacct, where it works)."""
    cached = {int(k): TaskState(job["job_id"], int(k), c["state"], c.get("reason", ""),
                                c.get("exit_code", ""), c.get("stdout", ""))
              for k, c in (job.get("final") or {}).items()}
    out = dict(cached)
    for task, st in squeue_tasks(job["job_id"]).items():
        if st.state in ACTIVE or task not in cached:  # a requeued task is live again
            out[task] = task_details(st) if st.state in FAILED else st
    unknown = [t for t in range(len(job.get("tasks") or [])) if t not in out]
    if unknown and accounting_available():  # squeue forgot them before any status looked
        for task, st in sacct_tasks(job["job_id"]).items():
            if task in unknown:
                out[task] = st
    return out


# --- the job-array script ----------------------------------------------------------------

def granflow_command() -> list[str]:
    beside = Path(sys.executable).with_name("granflow")
    if beside.is_file():
        return [str(beside)]
    found = shutil.which("granflow")
    return [found] if found else [sys.executable, "-m", "granflow.cli"]


#: sbatch options granflow writes itself, and what to use instead of --sbatch-arg
_MANAGED = {
    "--array": "granflow sets it (the throttle is -j)", "-a": "granflow sets it (-j: throttle)",
    "--output": "granflow sets it (slurm/JOB_TASK.out)", "-o": "granflow sets it",
    "--open-mode": "granflow sets it", "--job-name": "granflow sets it", "-J": "granflow sets it",
    "--wrap": "granflow writes the script", "--parsable": "granflow sets it",
    "--ntasks": "use --ntasks", "-n": "use --ntasks",
    "--partition": "use --partition", "-p": "use --partition",
    "--time": "use --time", "-t": "use --time",
    "--account": "use --account", "-A": "use --account", "--qos": "use --qos", "-q": "use --qos",
    "--mem": "use --mem", "--constraint": "use --constraint", "-C": "use --constraint",
    "--gres": "use --gres",
}
_CONTROL = re.compile(r"[\x00-\x1f\x7f]")
_MEM = re.compile(r"\d+[KMGT]?", re.I)


def check_text(value: str, where: str) -> str:
    """A value for an ``#SBATCH`` line: one line, no backslash (sbatch drops backslashes
    there), not empty."""
    if not isinstance(value, str) or not value.strip():
        raise SlurmError(f"{where}: must be a non-empty string")
    if _CONTROL.search(value):
        raise SlurmError(f"{where}: has a newline or control character (one #SBATCH line each)")
    if "\\" in value:
        raise SlurmError(f"{where}: has a backslash, which sbatch drops from #SBATCH lines")
    return value


def sbatch_directive(arg: str, where: str, *, managed: bool = True) -> str:
    """One sbatch argument (``--foo=bar``, ``--exclusive``) as the text after ``#SBATCH``,
    shlex-quoted where needed (sbatch reads the quotes back). Options granflow writes
    itself are refused with what to use instead."""
    check_text(arg, where)
    if not arg.startswith("-") or arg in ("-", "--"):
        raise SlurmError(f"{where}: must be one sbatch option, e.g. --comment=text or --exclusive")
    name = arg.split("=", 1)[0] if arg.startswith("--") else arg[:2]
    if managed and name in _MANAGED:
        raise SlurmError(f"{where}: {name} is not accepted here: {_MANAGED[name]}")
    return shlex.quote(arg)


def site_directives(*, account: str | None = None, qos: str | None = None,
                    mem: str | None = None, constraint: str | None = None,
                    gres: str | None = None, sbatch_args: Sequence[str] = (),
                    where: Mapping[str, str] | None = None) -> list[str]:
    """The ``#SBATCH`` texts of a site's options, checked (``where``: how an error names
    each option, default ``--NAME``)."""
    where = dict(where or {})
    out = []
    for name, value in (("account", account), ("qos", qos), ("mem", mem),
                        ("constraint", constraint), ("gres", gres)):
        if value is None:
            continue
        w = where.get(name, f"--{name} {value!r}")
        check_text(value, w)
        if name == "mem" and not _MEM.fullmatch(value.strip()):
            raise SlurmError(f"{w}: must be a size in MB, or with a unit: 500M, 4G, 1T")
        out.append(sbatch_directive(f"--{name}={value.strip()}", w, managed=False))
    for i, arg in enumerate(sbatch_args):
        out.append(sbatch_directive(arg, where.get(f"sbatch_args.{i}", f"--sbatch-arg {arg!r}")))
    return out


def check_preamble(lines: Sequence[str], where: str) -> list[str]:
    for line in lines:
        if not isinstance(line, str) or _CONTROL.search(line):
            raise SlurmError(f"{where}: {line!r}: each preamble line must be one line of text")
    return list(lines)


def write_array(campaign_dir: Path, index: int, lines: list[str], *, ntasks: int,
                partition: str | None, time: str | None, throttle: int | None,
                job_name: str, directives: Sequence[str] = (), preamble: Sequence[str] = (),
                preamble_from: str = "", run_args: Sequence[str] = (),
                exports: Mapping[str, str] | None = None) -> tuple[Path, Path]:
    """Write ``slurm/array-K.sh`` and its list ``slurm/array-K.list``; both paths.
    ``directives``: more ``#SBATCH`` texts (:func:`site_directives`); ``preamble``: shell
    lines run before granflow; ``run_args``: options of each ``granflow run``; ``exports``:
    variables the script sets (GRANFLOW_LMP, ... as the launch saw them)."""
    sdir = campaign_dir / SLURM_DIR
    sdir.mkdir(exist_ok=True)
    listing = sdir / f"array-{index}.list"
    script = sdir / f"array-{index}.sh"
    atomic_write_text(listing, "".join(f"{line}\n" for line in lines))
    array = f"0-{len(lines) - 1}" + (f"%{throttle}" if throttle else "")
    own = [
        shlex.quote(f"--job-name={job_name}"),
        f"--array={array}",
        f"--ntasks={ntasks}",
        shlex.quote(f"--output={sdir}/%A_%a.out"),
        "--open-mode=append",
    ]
    if partition:
        own.append(shlex.quote(f"--partition={partition}"))
    if time:
        own.append(shlex.quote(f"--time={time}"))
    granflow = shlex.join(granflow_command())
    run_opts = (" " + shlex.join(run_args)) if run_args else ""
    setup = [f"export {k}={shlex.quote(v)}" for k, v in (exports or {}).items()]
    if preamble:
        setup += [f"# preamble ({preamble_from or 'config'} [slurm] preamble)", *preamble,
                  "# end of preamble"]
    text = "\n".join([
        "#!/bin/bash",
        *(f"#SBATCH {d}" for d in [*own, *directives]),
        f"# granflow campaign {campaign_dir}: job array {index}, one task per line of",
        f"# {listing.name} (a run directory, then --resume when it continues a killed run).",
        f"cd {shlex.quote(str(campaign_dir))} || exit 1",
        *setup,
        f'line=$(sed -n "$((SLURM_ARRAY_TASK_ID + 1))p" {shlex.quote(str(listing))})',
        'read -r run_dir flags <<<"$line"',
        'if [ -z "$run_dir" ]; then',
        '  echo "granflow: task $SLURM_ARRAY_TASK_ID: no line in the run list" >&2; exit 1',
        "fi",
        'echo "granflow task ${SLURM_ARRAY_JOB_ID}_${SLURM_ARRAY_TASK_ID}: $run_dir $flags'
        ' on $(hostname), $SLURM_NTASKS ranks, $(date -u +%FT%TZ)"',
        "# shellcheck disable=SC2086",
        f'exec {granflow} run "$run_dir" --np "${{SLURM_NTASKS:-1}}"{run_opts} $flags',
        "",
    ])
    atomic_write_text(script, text)
    script.chmod(0o755)
    return script, listing


def link_task_logs(campaign_dir: Path, job_id: str, names: Sequence[str]) -> list[str]:
    """``slurm/<name>.JOB_TASK.out`` -> ``JOB_TASK.out`` for each task (the log named after
    its run); the links that could not be made, as warnings."""
    sdir = campaign_dir / SLURM_DIR
    problems = []
    for i, name in enumerate(names):
        link = sdir / f"{name}.{job_id}_{i}.out"
        try:
            if link.is_symlink() or link.exists():
                link.unlink()
            link.symlink_to(f"{job_id}_{i}.out")
        except OSError as exc:
            problems.append(f"could not link {link.name}: {exc}")
    return problems
