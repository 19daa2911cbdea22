"""One process per run directory: an exclusive ``flock`` on ``RUN_DIR/.granflow.lock``.

``granflow run`` (and ``--resume``) holds the lock for its whole run; its engine inherits
the lock's file descriptor, so a runner killed hard (SIGKILL) keeps the directory busy
until its engine has stopped too. The kernel drops the lock when the last holder exits,
so a lock left by a dead process never blocks. The file holds one JSON line naming the
holder (pid, host, purpose, since, and the engine's pid once it runs); it is trusted only
while the lock is held. The holder removes the file when it is done (a finished run
directory has none); one left by a killed process is simply taken over.

:func:`assert_idle` is for readers (``granflow analyze``, ``new --force``): it probes with
a shared lock and never creates the file.
"""

from __future__ import annotations

import datetime as _dt
import fcntl
import json
import os
import time
from contextlib import contextmanager
from pathlib import Path
from typing import Any, Iterator

from granflow.core.errors import GranflowError

LOCK_FILE = ".granflow.lock"
#: How long an acquire retries a held lock (it may be a prober's brief shared lock), and
#: a prober waits for a holder's line (written just after the lock is taken).
_SETTLE_S = 0.2


class RunDirBusy(GranflowError):
    """Another process holds the run directory; ``holder`` is its lock line (may be {})."""

    def __init__(self, run_dir: str | Path, holder: dict[str, Any], purpose: str):
        super().__init__(f"{run_dir}: cannot {purpose}: {describe(holder)}")
        self.run_dir = Path(run_dir)
        self.holder = holder


def holder_text(holder: dict[str, Any]) -> str:
    """Who holds a run directory, in a few words."""
    if not holder:
        return f"a process that holds {LOCK_FILE}"
    text = (f"`granflow {holder.get('purpose', '?')}` pid {holder.get('pid')} on "
            f"{holder.get('host')} since {holder.get('since')}")
    if holder.get("engine_pid"):
        text += f" (engine pid {holder['engine_pid']})"
    return text


def describe(holder: dict[str, Any]) -> str:
    """One line naming who holds a run directory and what to do."""
    return f"in use by {holder_text(holder)}; wait for it to end or stop it"


def _read_line(fd: int) -> dict[str, Any]:
    try:
        data = os.pread(fd, 4096, 0).decode("utf-8", "replace").strip()
        out = json.loads(data) if data else {}
    except (OSError, ValueError):
        return {}
    return out if isinstance(out, dict) else {}


def _write_line(fd: int, line: dict[str, Any]) -> None:
    os.ftruncate(fd, 0)
    os.pwrite(fd, (json.dumps(line) + "\n").encode(), 0)


def _try_flock(fd: int, how: int) -> bool:
    try:
        fcntl.flock(fd, how | fcntl.LOCK_NB)
    except BlockingIOError:
        return False
    return True


def _is_current(fd: int, path: Path) -> bool:
    """Is ``fd`` still the file at ``path`` (not one a releasing holder removed)?"""
    try:
        st = os.stat(path, follow_symlinks=False)
    except FileNotFoundError:
        return False
    own = os.fstat(fd)
    return (st.st_dev, st.st_ino) == (own.st_dev, own.st_ino)


def _open(path: Path, create: bool) -> int | None:
    """The lock file (created with the user's umask), or None when ``create`` is false
    and there is none."""
    flags = os.O_CLOEXEC | os.O_NOFOLLOW
    if create:
        return os.open(path, flags | os.O_RDWR | os.O_CREAT, 0o666)
    try:
        return os.open(path, flags | os.O_RDONLY)
    except FileNotFoundError:
        return None


def holder(run_dir: str | Path) -> dict[str, Any] | None:
    """The lock line of the process holding ``run_dir``, or None when it is idle."""
    path = Path(run_dir) / LOCK_FILE
    deadline = time.monotonic() + _SETTLE_S
    while True:
        fd = _open(path, create=False)
        if fd is None:
            return None
        try:
            if _try_flock(fd, fcntl.LOCK_SH):
                if _is_current(fd, path):
                    return None
                continue  # removed by its holder as we opened it: look again
            line = _read_line(fd)
            if line or time.monotonic() > deadline:
                return line
        finally:
            os.close(fd)
        time.sleep(0.01)  # a holder that has yet to write its line, or another prober


def is_locked(run_dir: str | Path) -> bool:
    return holder(run_dir) is not None


def assert_idle(run_dir: str | Path, purpose: str = "use it") -> None:
    """Raise :class:`RunDirBusy` when a process holds ``run_dir`` (creates nothing);
    ``purpose`` completes "cannot ...": "analyze it", "replace it"."""
    found = holder(run_dir)
    if found is not None:
        raise RunDirBusy(run_dir, found, purpose)


class RunDirLock:
    """A held lock: its descriptor (for ``pass_fds``) and its line."""

    def __init__(self, fd: int, line: dict[str, Any]):
        self.fd = fd
        self.line = line

    def note(self, **fields: Any) -> None:
        """Add fields (``engine_pid=...``) to the holder's line."""
        self.line.update(fields)
        _write_line(self.fd, self.line)


def _now() -> str:
    return _dt.datetime.now(_dt.timezone.utc).isoformat(timespec="seconds")


def _acquire(path: Path) -> int | None:
    """An fd holding the exclusive lock on ``path``, or None when another process has it."""
    deadline = time.monotonic() + _SETTLE_S
    while True:
        fd = _open(path, create=True)
        assert fd is not None
        if _try_flock(fd, fcntl.LOCK_EX):
            if _is_current(fd, path):
                return fd
            os.close(fd)  # its holder removed it as we opened it: take the new one
            continue
        os.close(fd)
        if time.monotonic() > deadline:
            return None
        time.sleep(0.01)  # perhaps only a prober's brief shared lock


@contextmanager
def hold(run_dir: str | Path, purpose: str) -> Iterator[RunDirLock]:
    """Hold ``run_dir`` exclusively for ``purpose`` ("run", "run --resume"); raise
    :class:`RunDirBusy` naming the holder when another process has it."""
    run_dir = Path(run_dir)
    path = run_dir / LOCK_FILE
    fd = _acquire(path)
    if fd is None:
        raise RunDirBusy(run_dir, holder(run_dir) or {}, purpose)
    try:
        lock = RunDirLock(fd, {"pid": os.getpid(), "host": os.uname().nodename,
                               "purpose": purpose, "since": _now()})
        _write_line(fd, lock.line)
        yield lock
    finally:
        try:
            os.unlink(path)  # still locked: a newcomer that opened it sees it is gone
        finally:
            os.close(fd)
