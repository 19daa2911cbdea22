"""The engine guard of the fast test lane (``pytest -m "not engine"``).

A test not marked ``engine`` must not start LAMMPS, LIGGGHTS, MPI or Slurm. tests/conftest.py
calls :func:`install` in the pytest process for each phase of such a test, and puts this
folder on PYTHONPATH with GRANFLOW_TEST_ENGINE_GUARD naming a record file: every Python
child then imports this module as ``sitecustomize`` and guards itself the same way, so a
``granflow run`` or ``granflow validate`` started as a command, or a ``granflow launch``
that starts ``granflow run`` that starts ``lmp``, is seen too. A refused start raises
:class:`EngineStartRefused` and appends one line to the record file; conftest.py fails the
test on either, even where the code under test catches the exception.
"""

from __future__ import annotations

import os
import shlex
import sys

#: Basenames of the programs that start an engine, MPI ranks or Slurm jobs.
ENGINE_EXES = frozenset({
    "lmp", "liggghts", "mpiexec", "mpiexec.hydra", "mpirun", "mpirun.openmpi", "orterun",
    "srun", "sbatch", "salloc",
})
#: Programs that run the command after them (their own options and VAR=value skipped).
WRAPPERS = frozenset({"env", "nice", "nohup", "setsid", "stdbuf", "time", "timeout"})
SHELLS = frozenset({"sh", "bash", "dash", "zsh"})
RECORD_VAR = "GRANFLOW_TEST_ENGINE_GUARD"


class EngineStartRefused(RuntimeError):
    """A test not marked ``engine`` tried to start an engine."""


def _tokens(cmd: object) -> list[str]:
    if isinstance(cmd, (str, bytes, os.PathLike)):
        return [os.fsdecode(cmd)]
    try:
        return [os.fsdecode(a) for a in cmd]  # type: ignore[union-attr]
    except TypeError:
        return []


def _split(line: str) -> list[str]:
    try:
        return shlex.split(line)
    except ValueError:
        return line.split()


def engine_in(cmd: object, *, shell: bool = False, executable: object = None) -> str | None:
    """The engine program ``cmd`` (an argv, or a shell line) starts, else None."""
    if executable is not None and os.path.basename(os.fsdecode(executable)) in ENGINE_EXES:
        return os.fsdecode(executable)
    argv = _tokens(cmd)
    if shell:
        argv = [t for a in argv for t in _split(a)]
        return next((t for t in argv if os.path.basename(t) in ENGINE_EXES), None)
    while argv:
        name = os.path.basename(argv[0])
        if name in ENGINE_EXES:
            return argv[0]
        if name in SHELLS and "-c" in argv[1:-1]:
            return engine_in(argv[argv.index("-c", 1) + 1], shell=True)
        if name not in WRAPPERS:
            return None
        # The command a wrapper runs follows its options (and their values), env's
        # VAR=value, timeout's duration: the first token naming an engine or a shell.
        rest = [i for i, t in enumerate(argv) if i and os.path.basename(t) in ENGINE_EXES | SHELLS]
        if not rest:
            return None
        argv = argv[rest[0]:]
    return None


def guarded_env(env: dict | None, record: str, folder: str) -> dict | None:
    """``env`` (a child's explicit environment) with the guard passed on (a record file it
    names already is kept); None stays None."""
    if env is None:
        return None
    env = dict(env)
    env.setdefault(RECORD_VAR, record)
    paths = [p for p in env.get("PYTHONPATH", "").split(os.pathsep) if p and p != folder]
    env["PYTHONPATH"] = os.pathsep.join([folder, *paths])
    return env


def install(record: str) -> list:
    """Guard this process; returns [(object, name, original), ...] for :func:`uninstall`."""
    import functools
    import inspect
    import subprocess

    folder = os.path.dirname(os.path.abspath(__file__))

    def refuse(what: str, cmd: object) -> None:
        line = " ".join(_tokens(cmd)) if not isinstance(cmd, str) else cmd
        text = f"pid {os.getpid()} ({' '.join(sys.argv)[:200]}) started {what}: {line[:300]}"
        try:
            with open(record, "a") as f:
                f.write(text.replace("\n", " ") + "\n")
        except OSError:
            pass
        raise EngineStartRefused(f"this test is not marked engine but started {what} "
                                 f"(mark it @pytest.mark.engine): {line[:300]}")

    saved = []
    popen_init = subprocess.Popen.__init__
    signature = inspect.signature(popen_init)

    @functools.wraps(popen_init)  # a guard installed over this one binds the real signature
    def init(self, *args, **kwargs):
        bound = signature.bind(self, *args, **kwargs)
        a = bound.arguments
        found = engine_in(a.get("args"), shell=bool(a.get("shell")), executable=a.get("executable"))
        if found:
            refuse(found, a.get("args"))
        if a.get("env") is not None:
            a["env"] = guarded_env(a["env"], record, folder)
        popen_init(*bound.args, **bound.kwargs)

    saved.append((subprocess.Popen, "__init__", popen_init))
    subprocess.Popen.__init__ = init

    def wrap(name: str, argv_at: int, shell: bool = False):
        orig = getattr(os, name, None)
        if orig is None:
            return

        @functools.wraps(orig)
        def guarded(*args, **kwargs):
            cmd = args[argv_at] if len(args) > argv_at else None
            found = engine_in(cmd, shell=shell) or (
                None if shell else engine_in(args[0:1]) if args else None)
            if found:
                refuse(found, cmd if cmd is not None else args[0])
            return orig(*args, **kwargs)

        saved.append((os, name, orig))
        setattr(os, name, guarded)

    for name in ("posix_spawn", "posix_spawnp", "execv", "execve"):
        wrap(name, 1)  # (path, argv, ...): argv[0] or the path
    wrap("system", 0, shell=True)
    return saved


def uninstall(saved: list) -> None:
    for obj, name, orig in reversed(saved):
        setattr(obj, name, orig)


def _chain_next_sitecustomize() -> None:
    """Run the sitecustomize this one shadows, if the interpreter has one."""
    import importlib.machinery
    import importlib.util

    here = os.path.dirname(os.path.abspath(__file__))
    rest = [p for p in sys.path if os.path.abspath(p or os.curdir) != here]
    spec = importlib.machinery.PathFinder.find_spec("sitecustomize", rest)
    if spec is not None and spec.loader is not None:
        module = importlib.util.module_from_spec(spec)
        spec.loader.exec_module(module)


if __name__ == "sitecustomize":
    if os.environ.get(RECORD_VAR):
        install(os.environ[RECORD_VAR])
    _chain_next_sitecustomize()
