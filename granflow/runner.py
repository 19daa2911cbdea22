"""Run a run directory's deck on its engine: progress, failure detection, provenance, resume.

``run(run_dir)`` starts the engine (under MPI when ``np > 1``), follows its thermo output
to drive a progress bar with ETA, keeps the engine log, and writes ``run.json``
atomically at start (state "running") and at the end ("completed", "failed" or
"interrupted"). A failed run's report quotes the engine lines that matter (ERROR lines,
lost atoms, a non-zero exit, a run that stopped short of its last step).

A run that was killed resumes from its newest restart file (``restart_every`` > 0): the
deck is rendered again in resume mode (``read_restart``, ``run N upto``) and the dump is
cut back to the restart's timestep so no frame appears twice. Only restart files named as
the decks write them (``restart.<step>.<engine>``, regular files) are considered. The
experiment is read from the run directory's copy (``experiment.toml``) when params.json
names one. ``--resume`` of a completed run does nothing.

One process per run directory: a run or resume holds :mod:`granflow.rundir_lock` for its
whole length (its engine inherits the lock) and a second one is refused.

``run.json`` keeps every attempt (``attempts``); its top-level fields describe the
latest. ``command_shell`` is the command line that reruns the engine when pasted into a
shell (with the environment granflow added, also in ``env``); ``deck_sha256`` is the
deck that ran, and ``deck_edited`` says whether ``in.<engine>`` differs from the deck
``granflow new`` wrote (params.json's ``deck_sha256``).
"""

from __future__ import annotations

import datetime as _dt
import hashlib
import json
import os
import re
import signal
import stat
import subprocess
import sys
import time
from collections import deque
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

from tqdm import tqdm

from granflow.decks import params as params_mod
from granflow.decks import templater
from granflow.decks.engines import ENGINES
from granflow.engine_paths import engine_command, engine_env_added, shell_command
from granflow.io import atomic_write_text
from granflow.run_checks import run_checks

RUN_FILE = "run.json"
_STEP_LINE = re.compile(r"^\s*(\d+)\s+[-+0-9.eE]+")
_VERSION = {
    "lammps": re.compile(r"^(LAMMPS \(.*\))"),
    "liggghts": re.compile(r"^(LIGGGHTS \(.*?\))"),
}
#: A deck that ends on a criterion of its own (the avalanche: everything stopped) says so
#: with this line; the run is then complete short of its planned steps.
_DECK_STOP = re.compile(r"^granflow stop: step (\d+)")
_ERROR = re.compile(r"ERROR|Lost atoms|Segmentation fault|MPI_ABORT|MPI_Abort|exited on signal")
#: The restart files the decks write (``restart N restart/restart.*.<engine>``): any other
#: name would reach ``read_restart`` verbatim, where a newline ends the command.
RESTART_NAME = {e: re.compile(rf"restart\.([0-9]{{1,18}})\.{e}") for e in ENGINES}
#: The fields of one entry of run.json's ``attempts``.
ATTEMPT_FIELDS = ("started", "ended", "state", "resumed_from_step", "np", "command",
                  "exit_code", "log")


class RunError(RuntimeError):
    """The engine failed; the message quotes the log lines that say why."""

    def __init__(self, message: str, record: dict[str, Any]):
        super().__init__(message)
        self.record = record


@dataclass
class _Follow:
    """What the runner learns from the engine's output as it goes."""

    version: str = ""
    last_step: int | None = None
    stopped_at: int | None = None  # the deck's own end (``granflow stop: step N``)
    errors: list[str] = field(default_factory=list)
    warnings: list[str] = field(default_factory=list)
    tail: deque = field(default_factory=lambda: deque(maxlen=40))

    def feed(self, line: str, engine: str) -> int | None:
        self.tail.append(line)
        if not self.version:
            m = _VERSION[engine].match(line)
            if m:
                self.version = m.group(1)
        if _ERROR.search(line):
            self.errors.append(line.strip())
        elif line.startswith("WARNING") and len(self.warnings) < 50:
            self.warnings.append(line.strip())
        stop = _DECK_STOP.match(line)
        if stop:
            self.stopped_at = int(stop.group(1))
        m = _STEP_LINE.match(line)
        if m:
            self.last_step = int(m.group(1))
            return self.last_step
        return None


def _now() -> str:
    return _dt.datetime.now(_dt.timezone.utc).isoformat(timespec="milliseconds")


def _warn(text: str) -> None:
    print(f"granflow: warning: {text}", file=sys.stderr, flush=True)


def file_sha256(path: Path) -> str:
    h = hashlib.sha256()
    with path.open("rb") as fh:
        for block in iter(lambda: fh.read(1 << 20), b""):
            h.update(block)
    return h.hexdigest()


def read_run(run_dir: str | Path) -> dict[str, Any] | None:
    path = Path(run_dir) / RUN_FILE
    return json.loads(path.read_text()) if path.is_file() else None


def _restart_step(f: Path, engine: str) -> tuple[int | None, str]:
    """The timestep of a restart file, or None and why it is not one granflow reads."""
    m = RESTART_NAME[engine].fullmatch(f.name)
    if m is None:
        return None, f"not named restart.<step>.{engine}"
    if not stat.S_ISREG(f.lstat().st_mode):
        return None, "not a regular file"
    return int(m.group(1)), ""


def latest_restart(run_dir: Path, engine: str,
                   warnings: list[str] | None = None) -> tuple[Path, int] | None:
    """The newest restart file and its timestep, or None. Files named otherwise than the
    decks name them, symbolic links and anything not a regular file are left out, each
    with a line in ``warnings``."""
    warnings = warnings if warnings is not None else []
    folder = Path(run_dir) / templater.RESTART_DIR
    if folder.is_symlink() or not folder.is_dir():
        if folder.is_symlink():
            warnings.append(f"{folder}: a symbolic link; its restart files are ignored")
        return None
    best = None
    for f in sorted(folder.iterdir()):
        step, why = _restart_step(f, engine)
        if step is None:
            warnings.append(f"{templater.RESTART_DIR}/{f.name!r} ignored: {why}")
        elif best is None or step > best[1]:
            best = (f, step)
    return best


#: Suffix of the frames a resumed binary dump kept, while the engine rewrites the dump.
DUMP_PART = ".before-resume"


def truncate_dump(path: Path, timestep: int) -> None:
    """Cut a dump (text or binary) before its first frame at or after ``timestep`` (the
    resumed run writes that frame again); a frame cut short by the kill goes with it.

    LAMMPS ignores ``dump_modify append yes`` for a binary dump and rewrites the file, so
    a binary dump's kept frames are moved aside to ``<dump>.before-resume`` and put back
    in front by :func:`join_resumed_dump` once the engine stops. A gzip dump cannot be
    cut in place and is refused before the engine starts.
    """
    from granflow.postproc.dump import dump_format, truncate_frames

    join_resumed_dump(path)  # a join an earlier runner did not get to
    if not path.is_file():
        return
    try:
        truncate_frames(path, timestep)
    except ValueError as exc:  # gzip
        raise RunError(f"{path}: cannot resume: {exc}", {}) from None
    if dump_format(path).startswith("binary"):
        os.replace(path, path.with_name(path.name + DUMP_PART))


def join_resumed_dump(path: Path) -> None:
    """Put the frames :func:`truncate_dump` moved aside back in front of the dump the
    resumed engine wrote (binary frames are self-contained, so the files concatenate)."""
    import shutil

    part = path.with_name(path.name + DUMP_PART)
    if not part.is_file():
        return
    if path.is_file():
        tmp = path.with_name(f".{path.name}.joining")
        with tmp.open("wb") as out:
            for src in (part, path):
                with src.open("rb") as fh:
                    shutil.copyfileobj(fh, out, 1 << 24)
            out.flush()
            os.fsync(out.fileno())
        os.replace(tmp, path)
        part.unlink()
    else:
        os.replace(part, path)


def run_experiment(run_dir: Path, rec: dict[str, Any]) -> str | params_mod.Experiment:
    """The experiment a run directory was made from: its copy of the experiment file
    (params.json's ``experiment_file``) under the recorded name, else the name itself."""
    name = rec["experiment"]
    file = rec.get("experiment_file")
    if not file:
        return name  # a run directory of an older granflow: a built-in experiment
    path = run_dir / file
    if Path(file).name != file or not path.is_file() or path.is_symlink():
        raise RunError(f"{run_dir}: params.json names the experiment file {file!r}, which is "
                       "not a regular file in the run directory", {})
    return params_mod.load_experiment(path, name=name)


def _resume_deck(run_dir: Path, rec: dict[str, Any]) -> tuple[str, int]:
    engine = rec["engine"]
    warnings: list[str] = []
    found = latest_restart(run_dir, engine, warnings)
    for w in warnings:
        _warn(w)
    if found is None:
        raise RunError(
            f"{run_dir}: nothing to resume from: no restart file in {templater.RESTART_DIR}/ "
            "(create the run with restart_every > 0)", {}
        )
    restart, step = found
    p = params_mod.resolve(run_experiment(run_dir, rec), rec.get("overrides", {}), engine=engine)
    if p.values != rec["values"]:
        raise RunError(f"{run_dir}: the experiment file changed since this run was created; "
                       "cannot resume it with the same parameters", {})
    text = templater.render(p, engine, restart_file=str(restart.relative_to(run_dir)),
                           restart_step=step)
    name = f"{rec['deck']}.resume"
    atomic_write_text(run_dir / name, text)
    truncate_dump(run_dir / rec["run"]["dump_file"], step)
    return name, step


def _already_completed(run_dir: Path, resume: bool) -> dict[str, Any] | None:
    """The record of a completed run (``--resume``: nothing to do); refuse a plain rerun."""
    previous = read_run(run_dir)
    if not previous or previous.get("state") != "completed":
        return None
    if not resume:
        raise RunError(f"{run_dir}: already completed (run.json); make a new run directory", previous)
    print(f"granflow: {run_dir}: already completed; --resume has nothing to do (nothing changed)",
          file=sys.stderr, flush=True)
    return previous


def _history(previous: dict[str, Any] | None) -> list[dict[str, Any]]:
    """The attempts before this one (an older run.json's fields make its one attempt)."""
    if not previous:
        return []
    attempts = previous.get("attempts")
    if not isinstance(attempts, list):
        attempts = [{k: previous.get(k) for k in ATTEMPT_FIELDS}]
    attempts = [dict(a) for a in attempts]
    for a in attempts:  # this process holds the lock: one still 'running' died unrecorded
        if a.get("state") == "running":
            a.update(state="interrupted", note="its process ended without a record (killed hard?)")
    return attempts


def _deck_provenance(run_dir: Path, rec: dict[str, Any], deck: str) -> dict[str, Any]:
    """``deck_sha256`` of the deck that runs; ``deck_edited``: whether ``in.<engine>``
    differs from what ``granflow new`` wrote (None when params.json has no sha256)."""
    out: dict[str, Any] = {"deck_sha256": file_sha256(run_dir / deck), "deck_edited": None}
    expected = rec.get("deck_sha256")
    if expected:
        original = run_dir / rec["deck"]
        actual = out["deck_sha256"] if deck == rec["deck"] else file_sha256(original)
        out["deck_edited"] = actual != expected
        if out["deck_edited"]:
            out["deck_sha256_at_new"] = expected
            how = ("running it as is" if deck == rec["deck"] else
                   f"the resume deck {deck} is rendered from params.json, without those edits")
            _warn(f"{original} was edited after `granflow new` (sha256 differs); {how}")
    return out


def _start_record(run_dir: Path, rec: dict[str, Any], *, deck: str, log: str, np: int,
                  resumed_from: int | None) -> dict[str, Any]:
    """run.json at the start of an attempt (state 'running'), the history included."""
    engine = rec["engine"]
    # The engine's own log is off: stdout and stderr together are the log (MPI aborts included).
    cmd = engine_command(engine, deck, "none", np)
    added = engine_env_added(engine)
    record: dict[str, Any] = {
        "state": "running",
        "engine": engine,
        "engine_version": "",
        "command": cmd,
        "env": added,
        "command_shell": shell_command(cmd, added),
        "np": np,
        "deck": deck,
        **_deck_provenance(run_dir, rec, deck),
        "log": log,
        "experiment": rec["experiment"],
        "parameters": rec["values"],
        "derived": rec["derived"],
        "seed": rec["values"].get("seed"),
        "steps": rec["run"]["steps"],
        "resumed_from_step": resumed_from,
        "started": _now(),
        "host": os.uname().nodename,
        "granflow_version": rec.get("granflow_version"),
        "pid": os.getpid(),
    }
    record["attempts"] = _history(read_run(run_dir)) + [_attempt(record)]
    return record


def _attempt(record: dict[str, Any]) -> dict[str, Any]:
    return {k: record.get(k) for k in ATTEMPT_FIELDS}


def _write_record(run_dir: Path, record: dict[str, Any]) -> None:
    record["attempts"][-1] = _attempt(record)
    atomic_write_text(run_dir / RUN_FILE, json.dumps(record, indent=2) + "\n")


def _problems(run_dir: Path, rec: dict[str, Any], record: dict[str, Any], follow: _Follow,
              code: int | None, crash: Exception | None, resumed_from: int | None) -> list[str]:
    """What went wrong with a run that was not interrupted (empty: it completed)."""
    steps = rec["run"]["steps"]
    problems = list(follow.errors)
    if crash is not None:
        problems.append(f"granflow runner error: {crash!r}")
    if code != 0:
        problems.append(f"engine exited with status {code}")
    if follow.stopped_at is None and (follow.last_step is None or follow.last_step < steps):
        problems.append(f"run stopped at step {follow.last_step} of {steps}")
    if not problems:  # the engine finished: did it do what the parameters asked?
        found, figures = run_checks(run_dir, rec, resumed_from)
        problems += found
        if figures:
            record["checks"] = figures
    return problems


def run(run_dir: str | Path, *, np: int = 1, resume: bool = False,
        progress: bool | None = None) -> dict[str, Any]:
    """Run the deck of ``run_dir`` and return the ``run.json`` record; raise RunError on
    failure, :class:`granflow.rundir_lock.RunDirBusy` (a RunError) when another process
    holds the directory. ``resume`` of a completed run returns its record untouched."""
    from granflow.rundir_lock import hold

    run_dir = Path(run_dir).resolve()
    rec = templater.load_run(run_dir)
    done = _already_completed(run_dir, resume)
    if done is not None:
        return done
    with hold(run_dir, "run --resume" if resume else "run") as lock:
        done = _already_completed(run_dir, resume)  # it may have ended meanwhile
        if done is not None:
            return done
        return _run_held(run_dir, rec, lock, np=np, resume=resume, progress=progress)


def _run_held(run_dir: Path, rec: dict[str, Any], lock: Any, *, np: int, resume: bool,
              progress: bool | None) -> dict[str, Any]:
    engine, steps = rec["engine"], rec["run"]["steps"]
    resumed_from = None
    deck = rec["deck"]
    if resume:
        deck, resumed_from = _resume_deck(run_dir, rec)
    (run_dir / templater.RESTART_DIR).mkdir(exist_ok=True)
    log = f"log.{engine}" if resumed_from is None else f"log.{engine}.resume{resumed_from}"
    record = _start_record(run_dir, rec, deck=deck, log=log, np=np, resumed_from=resumed_from)
    cmd = record["command"]
    _write_record(run_dir, record)
    follow = _Follow()
    t0 = time.monotonic()
    bar = tqdm(total=steps, initial=resumed_from or 0, unit="step",
               disable=None if progress is None else not progress,
               desc=f"{rec['experiment']} [{engine}]", dynamic_ncols=True, leave=False)
    # The engine inherits the lock: killed hard, this runner leaves the directory busy
    # for as long as its engine still writes there.
    proc = subprocess.Popen(cmd, cwd=run_dir, env={**os.environ, **record["env"]},
                            stdout=subprocess.PIPE, stderr=subprocess.STDOUT, text=True,
                            bufsize=1, encoding="utf-8", errors="replace",  # LIGGGHTS: junk bytes
                            start_new_session=True, pass_fds=(lock.fd,))
    lock.note(engine_pid=proc.pid)
    # Ctrl-C or a kill (a scheduler's cancel) stops the engine; the record is still written.
    stop: list[int] = []

    def _on_signal(signum: int, _frame: Any) -> None:
        stop.append(signum)
        try:
            os.killpg(proc.pid, signal.SIGTERM)
        except ProcessLookupError:
            pass

    handlers = {sig: signal.signal(sig, _on_signal) for sig in (signal.SIGINT, signal.SIGTERM)}
    code, crash = None, None
    try:
        with (run_dir / log).open("w", buffering=1) as out:  # line-buffered: tail -f works
            for line in proc.stdout:
                out.write(line)
                step = follow.feed(line, engine)
                if step is not None and step > bar.n:
                    bar.update(step - bar.n)
        code = proc.wait()
    except Exception as exc:  # the runner itself broke: still leave a true record
        crash = exc
    finally:
        for sig, handler in handlers.items():
            signal.signal(sig, handler)
        bar.close()
        if proc.poll() is None:
            os.killpg(proc.pid, signal.SIGKILL)
            proc.wait()
        if resumed_from is not None:
            join_resumed_dump(run_dir / rec["run"]["dump_file"])
    state = "interrupted"
    problems = follow.errors + ([f"granflow runner error: {crash!r}"] if crash else [])
    if not stop:
        problems = _problems(run_dir, rec, record, follow, code, crash, resumed_from)
        state = "failed" if problems else "completed"
    record.update(
        state=state,
        exit_code=code,
        engine_version=follow.version,
        last_step=follow.last_step,
        stopped_at_step=follow.stopped_at,
        ended=_now(),
        wall_time_s=round(time.monotonic() - t0, 3),
        warnings=follow.warnings,
        errors=problems,
    )
    if state == "failed" and not follow.errors:
        record["log_tail"] = list(follow.tail)[-15:]
    _write_record(run_dir, record)
    if state == "interrupted":
        raise KeyboardInterrupt(f"{run_dir}: interrupted by signal {stop[0]} at step {follow.last_step}")
    if state == "failed":
        detail = "\n  ".join(problems + (record.get("log_tail") or []))
        raise RunError(f"{engine} run in {run_dir} failed:\n  {detail}", record)
    return record


def ensure_run(experiment: str, overrides: dict[str, Any], engine: str, run_dir: str | Path,
               *, np: int = 1, progress: bool | None = None) -> Path:
    """``run_dir`` holding a completed run of ``experiment``: reused if it has one, else
    (re)created from the parameters and run. For scripts that rebuild a table."""
    run_dir = Path(run_dir)
    previous = read_run(run_dir) if run_dir.exists() else None
    if previous and previous.get("state") == "completed":
        return run_dir
    p = params_mod.resolve(experiment, overrides, engine=engine)
    templater.write_run_dir(p, engine, run_dir, force=True)
    t0 = time.monotonic()
    run(run_dir, np=np, progress=progress)
    print(f"  {engine} {run_dir.name}: {time.monotonic() - t0:.0f} s", flush=True)
    return run_dir
