"""Run a run directory's deck on its engine: progress, failure detection, provenance, resume.

``run(run_dir)`` starts the engine (under MPI when ``np > 1``), follows its thermo output
to drive a progress bar with ETA, keeps the engine log, and writes ``run.json``
atomically at start (state "running") and at the end ("completed", "failed" or
"interrupted"). A failed run's report quotes the engine lines that matter (ERROR lines,
lost atoms, a non-zero exit, a run that stopped short of its last step).

A run that was killed resumes from its newest restart file (``restart_every`` > 0): the
deck is rendered again in resume mode (``read_restart``, ``run N upto``) and the dump is
cut back to the restart's timestep so no frame appears twice.
"""

from __future__ import annotations

import datetime as _dt
import json
import os
import re
import signal
import subprocess
import time
from collections import deque
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

from tqdm import tqdm

from granflow.decks import params as params_mod
from granflow.decks import templater
from granflow.engine_paths import engine_command, engine_env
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
    return _dt.datetime.now(_dt.timezone.utc).isoformat(timespec="seconds")


def read_run(run_dir: str | Path) -> dict[str, Any] | None:
    path = Path(run_dir) / RUN_FILE
    return json.loads(path.read_text()) if path.is_file() else None


def latest_restart(run_dir: Path, engine: str) -> tuple[Path, int] | None:
    """The newest restart file and its timestep, or None."""
    best = None
    for f in (run_dir / templater.RESTART_DIR).glob(f"restart.*.{engine}"):
        try:
            step = int(f.name.split(".")[1])
        except (IndexError, ValueError):
            continue
        if best is None or step > best[1]:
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


def _resume_deck(run_dir: Path, rec: dict[str, Any]) -> tuple[str, int]:
    engine = rec["engine"]
    found = latest_restart(run_dir, engine)
    if found is None:
        raise RunError(
            f"{run_dir}: nothing to resume from: no restart file in {templater.RESTART_DIR}/ "
            "(create the run with restart_every > 0)", {}
        )
    restart, step = found
    p = params_mod.resolve(rec["experiment"], rec.get("overrides", {}), engine=engine)
    if p.values != rec["values"]:
        raise RunError(f"{run_dir}: the experiment file changed since this run was created; "
                       "cannot resume it with the same parameters", {})
    text = templater.render(p, engine, restart_file=str(restart.relative_to(run_dir)),
                           restart_step=step)
    name = f"{rec['deck']}.resume"
    atomic_write_text(run_dir / name, text)
    truncate_dump(run_dir / rec["run"]["dump_file"], step)
    return name, step


def run(run_dir: str | Path, *, np: int = 1, resume: bool = False,
        progress: bool | None = None) -> dict[str, Any]:
    """Run the deck of ``run_dir`` and return the ``run.json`` record; raise RunError on failure."""
    run_dir = Path(run_dir).resolve()
    rec = templater.load_run(run_dir)
    engine, steps = rec["engine"], rec["run"]["steps"]
    previous = read_run(run_dir)
    if previous and previous.get("state") == "completed" and not resume:
        raise RunError(f"{run_dir}: already completed (run.json); make a new run directory", previous)
    resumed_from = None
    deck = rec["deck"]
    if resume:
        deck, resumed_from = _resume_deck(run_dir, rec)
    (run_dir / templater.RESTART_DIR).mkdir(exist_ok=True)
    log = f"log.{engine}" if resumed_from is None else f"log.{engine}.resume{resumed_from}"
    # The engine's own log is off: stdout and stderr together are the log (MPI aborts included).
    cmd = engine_command(engine, deck, "none", np)
    record: dict[str, Any] = {
        "state": "running",
        "engine": engine,
        "engine_version": "",
        "command": cmd,
        "np": np,
        "deck": deck,
        "log": log,
        "experiment": rec["experiment"],
        "parameters": rec["values"],
        "derived": rec["derived"],
        "seed": rec["values"].get("seed"),
        "steps": steps,
        "resumed_from_step": resumed_from,
        "started": _now(),
        "host": os.uname().nodename,
        "granflow_version": rec.get("granflow_version"),
        "pid": os.getpid(),
    }
    atomic_write_text(run_dir / RUN_FILE, json.dumps(record, indent=2) + "\n")
    follow = _Follow()
    t0 = time.monotonic()
    bar = tqdm(total=steps, initial=resumed_from or 0, unit="step",
               disable=None if progress is None else not progress,
               desc=f"{rec['experiment']} [{engine}]", dynamic_ncols=True, leave=False)
    proc = subprocess.Popen(cmd, cwd=run_dir, env=engine_env(engine), stdout=subprocess.PIPE,
                            stderr=subprocess.STDOUT, text=True, bufsize=1,
                            encoding="utf-8", errors="replace",  # LIGGGHTS can print junk bytes
                            start_new_session=True)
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
    state = "interrupted" if stop else "completed"
    problems = list(follow.errors)
    if crash is not None:
        problems.append(f"granflow runner error: {crash!r}")
    if state == "completed":
        if code != 0:
            problems.append(f"engine exited with status {code}")
        if follow.stopped_at is None and (follow.last_step is None or follow.last_step < steps):
            problems.append(f"run stopped at step {follow.last_step} of {steps}")
        if not problems:  # the engine finished: did it do what the parameters asked?
            found, figures = run_checks(run_dir, rec, resumed_from)
            problems += found
            if figures:
                record["checks"] = figures
        if problems:
            state = "failed"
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
    atomic_write_text(run_dir / RUN_FILE, json.dumps(record, indent=2) + "\n")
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
