"""Shared fixtures: the real engines, and the granflow command as users run it."""

from __future__ import annotations

import shutil
import subprocess
import sys
from pathlib import Path

import pytest

from granflow.engine_paths import available

ENGINES = ["lammps", "liggghts"]

needs_liggghts = pytest.mark.skipif(not available("liggghts"),
                                    reason="LIGGGHTS not installed (apt-get install -y liggghts)")


def engine_param(engine: str):
    """A pytest param for an engine, skipped (with its reason) where it is missing."""
    marks = [pytest.mark.liggghts, needs_liggghts] if engine == "liggghts" else []
    return pytest.param(engine, marks=marks, id=engine)


ENGINE_PARAMS = [engine_param(e) for e in ENGINES]


def granflow_exe() -> str:
    """The console command installed beside this interpreter (the venv's), else on PATH."""
    beside = Path(sys.executable).with_name("granflow")
    return str(beside) if beside.is_file() else (shutil.which("granflow") or "granflow")


def granflow(*args: str, check: bool = False, timeout: float = 600) -> subprocess.CompletedProcess:
    """Run the installed console command in a fresh process."""
    return subprocess.run([granflow_exe(), *args], capture_output=True, text=True, check=check,
                          timeout=timeout)
