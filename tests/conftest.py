"""Shared fixtures: the real engines, and the granflow command as users run it.

Two lanes: ``pytest -m "not engine"`` (``make test-fast``) runs every test that needs no
engine; a test that starts LAMMPS, LIGGGHTS, MPI or Slurm, directly, through granflow's
runner, a ``granflow run/validate/launch`` command or a fixture, is marked ``engine``
(and ``liggghts`` where it needs LIGGGHTS; ``slow`` where it takes more than ~10 s). The
engine guard below fails a test not marked ``engine`` that starts one, in this process or
in any Python child (tests/engine_guard/sitecustomize.py).
"""

from __future__ import annotations

import atexit
import contextlib
import importlib.util
import os
import shutil
import subprocess
import sys
import tempfile
from pathlib import Path

import pytest

from granflow.engines import available

ENGINES = ["lammps", "liggghts"]

needs_liggghts = pytest.mark.skipif(not available("liggghts"),
                                    reason="LIGGGHTS not installed (apt-get install -y liggghts)")


def engine_param(engine: str, *marks):
    """A pytest param for a test or fixture that runs ``engine``: marked ``engine`` (and
    ``liggghts``, skipped with its reason where it is missing) and ``marks``."""
    marks = [pytest.mark.engine, *marks]
    if engine == "liggghts":
        marks += [pytest.mark.liggghts, needs_liggghts]
    return pytest.param(engine, marks=marks, id=engine)


ENGINE_PARAMS = [engine_param(e) for e in ENGINES]
#: For a module fixture whose runs take more than ~10 s: every test using it is ``slow``.
SLOW_ENGINE_PARAMS = [engine_param(e, pytest.mark.slow) for e in ENGINES]


def granflow_exe() -> str:
    """The console command installed beside this interpreter (the venv's), else on PATH."""
    beside = Path(sys.executable).with_name("granflow")
    return str(beside) if beside.is_file() else (shutil.which("granflow") or "granflow")


def granflow(*args: str, check: bool = False, timeout: float = 600) -> subprocess.CompletedProcess:
    """Run the installed console command in a fresh process."""
    return subprocess.run([granflow_exe(), *args], capture_output=True, text=True, check=check,
                          timeout=timeout)


# --- the engine guard -------------------------------------------------------------------

_GUARD_DIR = Path(__file__).resolve().parent / "engine_guard"
_spec = importlib.util.spec_from_file_location("granflow_test_engine_guard",
                                               _GUARD_DIR / "sitecustomize.py")
guard = importlib.util.module_from_spec(_spec)
_spec.loader.exec_module(guard)
_RECORD = Path(tempfile.mkdtemp(prefix="gf-engine-guard-")) / "started.txt"
atexit.register(shutil.rmtree, _RECORD.parent, True)


@contextlib.contextmanager
def _no_engine(item: pytest.Item, phase: str):
    """Fail ``item``'s ``phase`` if it started an engine here or in a Python child."""
    if item.get_closest_marker("engine") is not None:
        yield
        return
    _RECORD.write_text("")
    old = {k: os.environ.get(k) for k in (guard.RECORD_VAR, "PYTHONPATH")}
    env = guard.guarded_env({k: v for k, v in os.environ.items() if k != guard.RECORD_VAR},
                            str(_RECORD), str(_GUARD_DIR))
    os.environ.update({k: env[k] for k in old})
    saved = guard.install(str(_RECORD))
    try:
        yield
    finally:
        guard.uninstall(saved)
        for k, v in old.items():
            if v is None:
                os.environ.pop(k, None)
            else:
                os.environ[k] = v
        started = [line for line in _RECORD.read_text().splitlines() if line]
        if started:
            pytest.fail(f"{item.nodeid} is not marked engine but its {phase} started an engine "
                        "(mark it @pytest.mark.engine):\n  " + "\n  ".join(dict.fromkeys(started)),
                        pytrace=False)


def pytest_collection_modifyitems(items):
    """A test that needs LIGGGHTS starts it: ``liggghts`` implies ``engine``."""
    for item in items:
        if item.get_closest_marker("liggghts") and not item.get_closest_marker("engine"):
            item.add_marker(pytest.mark.engine)


@pytest.hookimpl(wrapper=True)
def pytest_runtest_setup(item):
    with _no_engine(item, "setup"):
        return (yield)


@pytest.hookimpl(wrapper=True)
def pytest_runtest_call(item):
    with _no_engine(item, "call"):
        return (yield)


@pytest.hookimpl(wrapper=True)
def pytest_runtest_teardown(item, nextitem):
    with _no_engine(item, "teardown"):
        return (yield)
