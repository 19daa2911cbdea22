"""The engine guard itself (tests/engine_guard/sitecustomize.py): what it counts as an
engine start, and that it refuses one in this process and two processes down."""

from __future__ import annotations

import os
import subprocess
import sys
from pathlib import Path

import pytest

from conftest import _GUARD_DIR, guard


@pytest.mark.parametrize("cmd, shell, found", [
    (["/venv/lib/python3.11/site-packages/lammps/lmp", "-in", "in.deck"], False, True),
    (["/usr/bin/liggghts", "-in", "x"], False, True),
    (["/venv/bin/mpiexec", "-n", "2", "lmp"], False, True),
    (["mpirun.openmpi", "--allow-run-as-root", "-np", "2", "liggghts"], False, True),
    (["sbatch", "--parsable", "job.sh"], False, True),
    (["env", "LD_LIBRARY_PATH=/x", "OMP_NUM_THREADS=1", "/a/lmp", "-h"], False, True),
    (["timeout", "-s", "KILL", "30", "srun", "lmp"], False, True),
    (["bash", "-c", "cd run && lmp -in in.deck"], False, True),
    ("cd run && liggghts -in in.deck", True, True),
    (["gzip", "-dc", "--", "dump.lmp"], False, False),
    (["git", "rev-parse", "HEAD"], False, False),
    ([sys.executable, "-c", "print('lmp')"], False, False),
    (["cc", "-O2", "-shared", "-o", "k.so", "k.c"], False, False),
    ("gzip -1 -c dump > dump.gz", True, False),
])
def test_what_counts_as_an_engine_start(cmd, shell, found):
    assert (guard.engine_in(cmd, shell=shell) is not None) is found


def _fake_lmp(tmp_path: Path) -> Path:
    exe = tmp_path / "lmp"
    exe.write_text("#!/bin/sh\nexit 0\n")
    exe.chmod(0o755)
    return exe


def test_an_engine_start_in_this_process_is_refused(tmp_path):
    record = tmp_path / "record.txt"
    saved = guard.install(str(record))  # inside the lane's own guard: this one refuses first
    try:
        with pytest.raises(guard.EngineStartRefused, match="mark it"):
            subprocess.run([str(_fake_lmp(tmp_path)), "-h"], capture_output=True)
        with pytest.raises(guard.EngineStartRefused):
            os.system(f"{_fake_lmp(tmp_path)} -h")
    finally:
        guard.uninstall(saved)
    assert "lmp -h" in record.read_text()


def test_an_engine_start_two_processes_down_is_refused(tmp_path):
    """A Python child that starts a Python child that starts ``lmp`` (as ``granflow launch``
    starts ``granflow run`` starts the engine): the grandchild is refused and recorded."""
    lmp = _fake_lmp(tmp_path)
    record = tmp_path / "record.txt"
    env = {k: v for k, v in os.environ.items() if k != guard.RECORD_VAR}  # not the lane's record
    env = guard.guarded_env(env, str(record), str(_GUARD_DIR))
    grandchild = f"import subprocess; subprocess.run([{str(lmp)!r}, '-h'], check=True)"
    child = f"import subprocess, sys; sys.exit(subprocess.run([sys.executable, '-c', {grandchild!r}]).returncode)"
    proc = subprocess.run([sys.executable, "-c", child], env=env, capture_output=True, text=True,
                          timeout=60)
    assert proc.returncode != 0 and "EngineStartRefused" in proc.stderr, proc.stderr
    assert f"{lmp} -h" in record.read_text()
