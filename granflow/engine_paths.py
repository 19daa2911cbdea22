"""Where each engine lives and how to start it (one rank or MPI).

- LAMMPS: the PyPI wheel's ``lmp`` inside the ``lammps`` package; it links to
  ``libmpi.so.12`` from the ``mpich`` wheel, whose directory must be on LD_LIBRARY_PATH.
  ``mpiexec`` comes with the mpich wheel (the venv's ``bin``).
- LIGGGHTS: Debian's ``liggghts`` on PATH, with Debian OpenMPI's ``mpirun``.
"""

from __future__ import annotations

import importlib.util
import os
import shlex
import shutil
import sys
from importlib import metadata
from pathlib import Path

from granflow.decks.engines import ENGINES


class EngineNotFound(RuntimeError):
    """The engine asked for is not installed; the message says how to install it."""


def _mpich_lib_dir() -> Path | None:
    try:
        files = metadata.files("mpich") or []
    except metadata.PackageNotFoundError:
        return None
    for f in files:
        if f.name.startswith("libmpi.so"):
            return Path(f.locate()).resolve().parent
    return None


def lammps_executable() -> Path:
    spec = importlib.util.find_spec("lammps")
    if spec is None or not spec.submodule_search_locations:
        raise EngineNotFound("LAMMPS is not installed: pip install lammps mpich")
    exe = Path(list(spec.submodule_search_locations)[0]) / "lmp"
    if not exe.is_file():
        raise EngineNotFound(f"the lammps wheel has no lmp executable at {exe}")
    return exe


def _bin_dir() -> Path:
    return Path(sys.executable).parent


def engine_env_added(engine: str) -> dict[str, str]:
    """The variables granflow sets (or changes) in the environment ``engine`` starts in."""
    added: dict[str, str] = {}
    if engine == "lammps":
        lib = _mpich_lib_dir()
        if lib is None:
            raise EngineNotFound("the mpich wheel is missing (LAMMPS needs libmpi.so.12): pip install mpich")
        added["LD_LIBRARY_PATH"] = os.pathsep.join(
            p for p in (str(lib), os.environ.get("LD_LIBRARY_PATH", "")) if p
        )
        if "OMP_NUM_THREADS" not in os.environ:
            added["OMP_NUM_THREADS"] = "1"
    return added


def engine_env(engine: str) -> dict[str, str]:
    """The environment to start ``engine`` in."""
    return {**os.environ, **engine_env_added(engine)}


def shell_command(cmd: list[str], added: dict[str, str]) -> str:
    """``cmd`` as one shell line that runs as is when pasted: ``env VAR=... argv...``."""
    argv = shlex.join(cmd)
    if not added:
        return argv
    return "env " + " ".join(shlex.quote(f"{k}={v}") for k, v in added.items()) + " " + argv


def engine_command(engine: str, deck: str, log: str, np: int = 1) -> list[str]:
    """argv that runs ``deck`` with ``np`` MPI ranks, logging to ``log``."""
    if engine == "lammps":
        cmd = [str(lammps_executable()), "-in", deck, "-log", log, "-nocite"]
        if np > 1:
            mpiexec = _bin_dir() / "mpiexec"
            if not mpiexec.is_file():
                mpiexec = Path(shutil.which("mpiexec") or "mpiexec")
            cmd = [str(mpiexec), "-n", str(np)] + cmd
        return cmd
    if engine == "liggghts":
        exe = shutil.which("liggghts")
        if exe is None:
            raise EngineNotFound("LIGGGHTS is not installed: apt-get install -y liggghts")
        cmd = [exe, "-in", deck, "-log", log]
        if np > 1:
            mpirun = shutil.which("mpirun.openmpi") or shutil.which("mpirun")
            if mpirun is None:
                raise EngineNotFound("mpirun (OpenMPI) not found for LIGGGHTS with --np > 1")
            extra = ["--allow-run-as-root"] if os.geteuid() == 0 else []
            cmd = [mpirun, *extra, "--oversubscribe", "-np", str(np)] + cmd
        return cmd
    raise ValueError(f"engine = {engine!r}: must be one of {', '.join(ENGINES)}")


def available(engine: str) -> bool:
    try:
        engine_command(engine, "x", "x")
        if engine == "lammps":
            engine_env(engine)
        return True
    except EngineNotFound:
        return False
