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

One process per run directory: a run or resume holds :mod:`granflow.core.lock` for its
whole length (its engine inherits the lock) and a second one is refused.

``run.json`` keeps every attempt (``attempts``); its top-level fields describe the
latest. ``command_shell`` is the command line that reruns the engine when pasted into a
shell (with the environment granflow added, also in ``env``); ``deck_sha256`` is the
deck that ran, and ``deck_edited`` says whether ``in.<engine>`` differs from the deck
``granflow new`` wrote (params.json's ``deck_sha256``).

The executable and the MPI launcher are the site's choice where it made one
(:func:`granflow.engines.configured`: ``--lmp``/``--liggghts``/``--mpirun``, the
``GRANFLOW_*`` variables, the campaign's ``granflow.toml``, the user's config), checked
before anything starts; run.json records them and where each came from
(``engine_executable``, ``launcher``). Before the engine starts, the deck's styles are
checked against the executable's ``-h``: a missing one fails the run with one
``ERROR: Unrecognized ...`` line per style and the engine is never started (a resume so
refused leaves run.json as it was). Inside a Slurm allocation ``--np`` may not exceed its
tasks (refused, not clamped). An engine that reports fewer MPI ranks than ``--np`` (the
launcher started separate one-rank engines: its MPI is not the engine's) is stopped.

Progress: a tqdm bar on a terminal; where stdout is not a terminal (a Slurm job's log, a
pipe, a file) plain lines instead (:class:`PlainProgress`: percent, simulated time, ETA),
at every tenth of the run and at least every 60 s (``GRANFLOW_PROGRESS_INTERVAL``).
"""

from __future__ import annotations

import datetime as _dt
import hashlib
import json
import os
import re
import shlex
import signal
import subprocess
import sys
import threading
import time
from collections import deque
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

from tqdm import tqdm

from granflow.core.errors import GranflowError
from granflow.core.io import atomic_write_text
from granflow.core.rundir import DUMP_PART, RESTART_DIR, RUN_FILE, RunDir, log_name
from granflow.decks import params as params_mod
from granflow.decks import templater
from granflow import config as config_mod
from granflow.engines import Engine, check_allocation, configured
from granflow.engines import engine as get_engine
from granflow.engines import shell_command
from granflow.run_checks import run_checks

_STEP_LINE = re.compile(r"^\s*(\d+)\s+[-+0-9.eE]+")
#: A deck that ends on a criterion of its own (the avalanche: everything stopped) says so
#: with this line; the run is then complete short of its planned steps.
_DECK_STOP = re.compile(r"^granflow stop: step (\d+)")
_ERROR = re.compile(r"ERROR|Lost atoms|Segmentation fault|MPI_ABORT|MPI_Abort|exited on signal")
#: LAMMPS and LIGGGHTS print the domain decomposition: its product is the rank count.
_GRID = re.compile(r"^\s*(\d+) by (\d+) by (\d+) MPI processor grid")
#: Seconds between two plain progress lines at most (the environment may say otherwise).
PROGRESS_INTERVAL = 60.0
PROGRESS_INTERVAL_VAR = "GRANFLOW_PROGRESS_INTERVAL"
#: The fields of one entry of run.json's ``attempts``.
ATTEMPT_FIELDS = ("started", "ended", "state", "resumed_from_step", "np", "command",
                  "exit_code", "log")


class RunError(GranflowError, RuntimeError):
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
    np: int = 1
    launcher: list[str] = field(default_factory=list)
    fatal: str = ""  # a reason to stop the engine now

    def feed(self, line: str, engine_name: str) -> int | None:
        self.tail.append(line)
        if not self.version:
            self.version = get_engine(engine_name).version_in(line) or ""
        grid = _GRID.match(line)
        if grid and not self.fatal:
            ranks = int(grid.group(1)) * int(grid.group(2)) * int(grid.group(3))
            if ranks != self.np:
                self.fatal = (
                    f"the engine reports {ranks} MPI rank(s), not the {self.np} of --np: the "
                    f"launcher {shlex.join(self.launcher) or '(none)'} started separate "
                    "engines, its MPI is not the engine's (srun: try --mpirun \"srun "
                    "--mpi=pmi2\" or --mpi=pmix); granflow stopped them")
                self.errors.append(self.fatal)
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


def progress_interval() -> float:
    """Seconds between two plain progress lines at most (GRANFLOW_PROGRESS_INTERVAL)."""
    try:
        value = float(os.environ.get(PROGRESS_INTERVAL_VAR, ""))
    except ValueError:
        return PROGRESS_INTERVAL
    return value if value > 0 else PROGRESS_INTERVAL


def _duration(seconds: float) -> str:
    seconds = max(0, round(seconds))
    if seconds < 60:
        return f"{seconds} s"
    if seconds < 3600:
        return f"{seconds // 60} min {seconds % 60:02d} s"
    return f"{seconds // 3600} h {seconds % 3600 // 60:02d} min"


def plain_progress_wanted(progress: bool | None, stream: Any = None) -> bool:
    """Plain lines when the caller left progress to granflow and ``stream`` (stdout) is not
    a terminal: a Slurm job's log, a pipe, a file."""
    stream = sys.stdout if stream is None else stream
    try:
        tty = stream.isatty()
    except (AttributeError, ValueError):
        tty = False
    return progress is None and not tty


class PlainProgress:
    """Progress as plain lines, for a log with no terminal: one at the start, one each time
    another tenth of ``total`` is done, and one at least every ``interval`` seconds while
    it goes on (:meth:`tick`, or a heartbeat thread). Each line: percent, count, ``detail``
    (e.g. the simulated time), elapsed time and ETA (from the rate since the start)."""

    def __init__(self, total: int, *, label: str, unit: str = "step", initial: int = 0,
                 detail: Any = None, interval: float | None = None, stream: Any = None,
                 fraction: float = 0.1):
        self.total, self.n, self.n0 = max(int(total), 0), initial, initial
        self.label, self.unit, self.detail = label, unit, detail
        self.interval = progress_interval() if interval is None else interval
        self.stream = stream or sys.stdout
        self.fraction = fraction
        self.t0 = self.last = time.monotonic()
        self._mark = self._next_mark(initial)
        self._lock = threading.Lock()
        self._stop = threading.Event()
        self._thread: threading.Thread | None = None
        self._emit()

    def _next_mark(self, n: int) -> float:
        done = n / self.total if self.total else 1.0
        return (int(done / self.fraction + 1e-9) + 1) * self.fraction

    def _emit(self) -> None:
        now = time.monotonic()
        pct = 100.0 * self.n / self.total if self.total else 100.0
        elapsed = now - self.t0
        rate = (self.n - self.n0) / elapsed if elapsed > 0 else 0.0
        if self.n >= self.total:
            eta = "0 s"
        elif rate > 0:
            eta = _duration((self.total - self.n) / rate)
        else:
            eta = "unknown"
        extra = self.detail(self.n) if self.detail else ""
        line = (f"granflow: {self.label}: {pct:3.0f}% ({self.n}/{self.total} {self.unit}s"
                f"{extra}), {_duration(elapsed)} elapsed, ETA {eta}")
        try:
            print(line, file=self.stream, flush=True)
        except (OSError, ValueError):
            pass  # a closed pipe is no reason to stop a run
        self.last = now

    def update(self, n: int) -> None:
        with self._lock:
            self.n = n
            if self.total and n / self.total >= self._mark - 1e-9:
                self._mark = self._next_mark(n)
                self._emit()

    def tick(self) -> None:
        with self._lock:
            if time.monotonic() - self.last >= self.interval:
                self._emit()

    def start_heartbeat(self) -> "PlainProgress":
        def beat() -> None:
            while not self._stop.wait(min(1.0, self.interval)):
                self.tick()
        self._thread = threading.Thread(target=beat, name="granflow-progress", daemon=True)
        self._thread.start()
        return self

    def close(self) -> None:
        self._stop.set()
        if self._thread is not None:
            self._thread.join(timeout=5)


def file_sha256(path: Path) -> str:
    h = hashlib.sha256()
    with path.open("rb") as fh:
        for block in iter(lambda: fh.read(1 << 20), b""):
            h.update(block)
    return h.hexdigest()


def latest_restart(run_dir: Path, engine: str,
                   warnings: list[str] | None = None) -> tuple[Path, int] | None:
    """The newest restart file and its timestep, or None. Files named otherwise than the
    decks name them, symbolic links and anything not a regular file are left out, each
    with a line in ``warnings`` (:meth:`RunDir.restart_files`)."""
    warnings = warnings if warnings is not None else []
    rd = RunDir(run_dir)
    if rd.restart_dir.is_symlink():
        warnings.append(f"{rd.restart_dir}: a symbolic link; its restart files are ignored")
        return None
    found, skipped = rd.restart_files(engine)
    warnings += [f"{RESTART_DIR}/{why} (ignored)" for why in skipped]
    return found[-1] if found else None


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
            f"{run_dir}: nothing to resume from: no restart file in {RESTART_DIR}/ "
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
    truncate_dump(RunDir(run_dir).dump(rec), step)
    return name, step


def _already_completed(run_dir: Path, resume: bool) -> dict[str, Any] | None:
    """The record of a completed run (``--resume``: nothing to do); refuse a plain rerun."""
    previous = RunDir(run_dir).record()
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
                  resumed_from: int | None, eng: Engine | None = None) -> dict[str, Any]:
    """run.json at the start of an attempt (state 'running'), the history included."""
    engine = rec["engine"]
    eng = eng or get_engine(engine)
    # The engine's own log is off: stdout and stderr together are the log (MPI aborts included).
    cmd = eng.command(deck, "none", np)
    added = eng.env_added()
    record: dict[str, Any] = {
        "state": "running",
        "engine": engine,
        "engine_version": "",
        **eng.provenance(np),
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
    if os.environ.get("SLURM_JOB_ID"):
        record["slurm"] = {k.lower()[6:]: os.environ[k] for k in (
            "SLURM_JOB_ID", "SLURM_ARRAY_JOB_ID", "SLURM_ARRAY_TASK_ID", "SLURM_NTASKS",
            "SLURM_JOB_NODELIST") if os.environ.get(k)}
    record["attempts"] = _history(RunDir(run_dir).record()) + [_attempt(record)]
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
        progress: bool | None = None, lmp: str | None = None, liggghts: str | None = None,
        mpirun: str | None = None) -> dict[str, Any]:
    """Run the deck of ``run_dir`` and return the ``run.json`` record; raise RunError on
    failure, :class:`granflow.core.lock.RunDirBusy` (a RunError) when another process
    holds the directory. ``resume`` of a completed run returns its record untouched.

    ``lmp``/``liggghts``/``mpirun``: the executable and MPI launcher, as the options of
    ``granflow run`` give them (the environment and config files are consulted below them,
    the run directory's campaign's granflow.toml included). ``progress``: None, a bar on a
    terminal and plain lines where stdout is not one; True, the bar; False, nothing."""
    from granflow.core.lock import hold

    run_dir = Path(run_dir).resolve()
    rec = RunDir(run_dir).params()
    if np < 1:
        raise RunError(f"--np {np}: must be >= 1", {})
    eng = configured(rec["engine"], lmp=lmp, liggghts=liggghts, mpirun=mpirun,
                     campaign_dir=config_mod.campaign_of(run_dir))
    check_allocation(np)
    eng.launch(np)  # a launcher that cannot be found fails here, before anything starts
    done = _already_completed(run_dir, resume)
    if done is not None:
        return done
    with hold(run_dir, "run --resume" if resume else "run") as lock:
        done = _already_completed(run_dir, resume)  # it may have ended meanwhile
        if done is not None:
            return done
        return _run_held(run_dir, rec, lock, np=np, resume=resume, progress=progress, eng=eng)


def _check_styles(run_dir: Path, rec: dict[str, Any], eng: Engine, *, np: int,
                  resume: bool) -> None:
    """Refuse a deck that needs styles the executable lacks, before the engine starts: a
    fresh run is recorded as failed (its attempt, with the ERROR lines); a refused resume
    leaves run.json as it was (the run stays resumable)."""
    deck = rec["deck"]
    missing = eng.missing_styles((run_dir / deck).read_text(errors="replace"), deck)
    if missing is None:
        _warn(f"{eng.executable()} -h lists no styles: the deck's styles were not checked")
        return
    if not missing:
        return
    record: dict[str, Any] = {}
    if not resume:
        record = _start_record(run_dir, rec, deck=deck, log=log_name(rec["engine"], None), np=np,
                               resumed_from=None, eng=eng)
        record.update(state="failed", exit_code=None, engine_version="", last_step=None,
                      stopped_at_step=None, ended=_now(), wall_time_s=0.0, warnings=[],
                      errors=missing, refused="the executable lacks styles the deck needs; "
                      "the engine was not started")
        # the attempt's log says why there is no engine output (status shows its tail)
        atomic_write_text(run_dir / record["log"], "".join(
            [f"granflow: {eng.executable()} was not started: its -h lacks styles {deck} "
             "needs\n"] + [f"{line}\n" for line in missing]))
        _write_record(run_dir, record)
    detail = "\n  ".join(missing)
    raise RunError(f"{eng.name} run in {run_dir} failed before its engine started (not "
                   f"started: {eng.executable()} lacks what {deck} needs):\n  {detail}", record)


def _run_held(run_dir: Path, rec: dict[str, Any], lock: Any, *, np: int, resume: bool,
              progress: bool | None, eng: Engine | None = None) -> dict[str, Any]:
    engine, steps = rec["engine"], rec["run"]["steps"]
    eng = eng or get_engine(engine)
    _check_styles(run_dir, rec, eng, np=np, resume=resume)
    resumed_from = None
    deck = rec["deck"]
    if resume:
        deck, resumed_from = _resume_deck(run_dir, rec)
    RunDir(run_dir).restart_dir.mkdir(exist_ok=True)
    log = log_name(engine, resumed_from)
    record = _start_record(run_dir, rec, deck=deck, log=log, np=np, resumed_from=resumed_from,
                           eng=eng)
    cmd = record["command"]
    _write_record(run_dir, record)
    follow = _Follow(np=np, launcher=record["launcher"]["argv"])
    t0 = time.monotonic()
    label = f"{rec['experiment']} [{engine}]"
    bar = tqdm(total=steps, initial=resumed_from or 0, unit="step",
               disable=None if progress is None else not progress,
               desc=label, dynamic_ncols=True, leave=False)
    plain = None
    if plain_progress_wanted(progress):
        dt = (rec.get("derived") or {}).get("dt")
        detail = ((lambda n: f", t = {n * dt:.4g} of {steps * dt:.4g} s simulated")
                  if isinstance(dt, (int, float)) and dt > 0 else None)
        plain = PlainProgress(steps, label=f"{run_dir.name}: {label}",
                              initial=resumed_from or 0, detail=detail).start_heartbeat()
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

    stopped_fatal: list[bool] = []

    def stop_engine() -> None:  # not an interruption: the run fails with follow.fatal
        stopped_fatal.append(True)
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
                    if plain is not None:
                        plain.update(step)
                if follow.fatal and not stopped_fatal:
                    stop_engine()
        code = proc.wait()
    except Exception as exc:  # the runner itself broke: still leave a true record
        crash = exc
    finally:
        for sig, handler in handlers.items():
            signal.signal(sig, handler)
        bar.close()
        if plain is not None:
            plain.close()
        if proc.poll() is None:
            os.killpg(proc.pid, signal.SIGKILL)
            proc.wait()
        if resumed_from is not None:
            join_resumed_dump(RunDir(run_dir).dump(rec))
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
    """``run_dir`` holding a completed run of ``experiment``: reused if it has one with the
    same parameters and engine, else (re)created from the parameters and run. A completed
    run with other parameters is refused (RunError naming them), never overwritten. For
    scripts that rebuild a table."""
    run_dir = Path(run_dir)
    previous = RunDir(run_dir).record() if run_dir.exists() else None
    p = params_mod.resolve(experiment, overrides, engine=engine)
    if previous and previous.get("state") == "completed":
        stored = RunDir(run_dir).params()
        theirs = {"engine": previous.get("engine"), **stored.get("values", {})}
        ours = {"engine": engine, **json.loads(json.dumps(p.values, default=str))}
        differ = sorted(k for k in set(theirs) | set(ours) if theirs.get(k) != ours.get(k))
        if differ:
            shown = ", ".join(f"{k} = {theirs.get(k)!r} there, {ours.get(k)!r} asked" for k in differ[:4])
            raise RunError(f"{run_dir} holds a completed run with other parameters ({shown}"
                           f"{', ...' if len(differ) > 4 else ''}): use another directory or remove it",
                           previous)
        return run_dir
    templater.write_run_dir(p, engine, run_dir, force=True)
    t0 = time.monotonic()
    run(run_dir, np=np, progress=progress)
    print(f"  {engine} {run_dir.name}: {time.monotonic() - t0:.0f} s", flush=True)
    return run_dir
