"""The engines, one object each: what granflow knows about LAMMPS and about LIGGGHTS.

An :class:`Engine` knows how to find its executable and its MPI launcher, the environment
it starts in, how it prints its version, which dump format it writes by default and what
its dump columns mean. Nothing else in granflow branches on an engine's name for these.

- LAMMPS: the PyPI wheel's ``lmp`` inside the ``lammps`` package; it links to
  ``libmpi.so.12`` from the ``mpich`` wheel, whose directory must be on LD_LIBRARY_PATH;
  ``mpiexec`` comes with the mpich wheel (the venv's ``bin``). Its binary ``dump custom``
  names its columns, so binary is the default dump (about 10x faster to read).
- LIGGGHTS 3.8: Debian's ``liggghts`` on PATH, with Debian OpenMPI's ``mpirun``
  (``--allow-run-as-root`` as root). Its binary dump carries no column names: text dumps.

A site chooses its own build and launcher (``--lmp``, ``--liggghts``, ``--mpirun``, the
``GRANFLOW_*`` variables, ``granflow.toml``: :mod:`granflow.config`): :func:`configured`
returns the engine object with them, and :meth:`Engine.provenance` says which ran and
where each came from. Inside a Slurm allocation (``SLURM_JOB_ID`` set, ``srun`` on PATH)
the built-in launcher is ``srun -n NP`` (``--mpi=pmi2`` for the wheel's MPICH, which speaks
PMI-2; Debian's LIGGGHTS keeps OpenMPI's ``mpirun``, which reads the allocation, since its
OpenMPI needs PMIx under srun), and one rank runs without a launcher, as outside.

Before a run, :meth:`Engine.missing_styles` compares the styles a deck names (atom, pair,
fix, compute, dump, region, ... and LIGGGHTS's contact models) with those the executable's
``-h`` lists; the ``-h`` text is cached per executable (path, mtime, size).

The contact-model syntax of each engine's decks is the decks' business
(:mod:`granflow.decks.engines`); this module is below the decks and knows no parameters.
"""

from __future__ import annotations

import dataclasses
import hashlib
import importlib.util
import json
import os
import re
import shlex
import shutil
import subprocess
import sys
from dataclasses import dataclass
from importlib import metadata
from pathlib import Path
from typing import TYPE_CHECKING, Any, Mapping

from granflow import config as config_mod
from granflow.core.errors import GranflowError, UsageError
from granflow.core.io import atomic_write_text

if TYPE_CHECKING:  # numpy only for annotations: the CLI starts without it
    import numpy as np

#: The engines granflow runs, by name.
ENGINES = ("lammps", "liggghts")


class EngineNotFound(GranflowError, RuntimeError):
    """The engine asked for is not installed; the message says how to install it."""


def shell_command(cmd: list[str], added: Mapping[str, str]) -> str:
    """``cmd`` as one shell line that runs as is when pasted: ``env VAR=... argv...``."""
    argv = shlex.join(cmd)
    if not added:
        return argv
    return "env " + " ".join(shlex.quote(f"{k}={v}") for k, v in added.items()) + " " + argv


@dataclass(frozen=True)
class Engine:
    """One engine. Subclasses say where it lives; the fields say how it talks."""

    name: str
    label: str
    #: the line of its output (log or ``-h``) that carries its version
    banner: re.Pattern[str]
    help_version: re.Pattern[str]
    #: ``dump_format`` when a run does not choose one
    default_dump_format: str
    #: whether its binary ``dump custom`` names its columns (the analyses need names)
    binary_dump_names_columns: bool
    #: a site's executable (``--lmp``, ``GRANFLOW_LMP``, config), None: the built-in one
    site_executable: str | None = None
    executable_from: str = "default"
    #: a site's MPI launcher as argv (``--mpirun``, ...), None: the built-in one
    site_launcher: tuple[str, ...] | None = None
    launcher_text: str | None = None
    launcher_from: str = "default"
    #: how run.json names the built-in executable's origin
    builtin_from: str = "default"

    # --- where it is and how it starts -------------------------------------------------
    def executable(self) -> Path:
        """The executable that runs: the site's choice, else the built-in one."""
        if self.site_executable is not None:
            return Path(self.site_executable)
        return self.builtin_executable()

    def builtin_executable(self) -> Path:
        raise NotImplementedError

    def env_added(self) -> dict[str, str]:
        """The variables granflow sets (or changes) in the environment the engine starts in."""
        return {}

    def env(self) -> dict[str, str]:
        return {**os.environ, **self.env_added()}

    def launcher(self, np: int) -> list[str]:
        """The MPI launcher's argv for ``np`` ranks (empty for one rank, unless a site
        launcher was chosen: that one is used for every rank count)."""
        return self.launch(np)[0]

    def launch(self, np: int) -> tuple[list[str], str]:
        """(the launcher's argv for ``np`` ranks, where that choice came from)."""
        if self.site_launcher is not None:
            words = list(self.site_launcher)
            if any("{np}" in w for w in words):
                return [w.replace("{np}", str(np)) for w in words], self.launcher_from
            return [*words, "-n", str(np)], self.launcher_from
        job = slurm_allocation()
        if np <= 1:
            return [], "default (one rank: no launcher)"
        if job is not None:
            argv, why = self.allocation_launcher(np)
            return argv, f"default inside Slurm job {job[0]} (SLURM_JOB_ID): {why}"
        return self.builtin_launcher(np), "default"

    def builtin_launcher(self, np: int) -> list[str]:
        raise NotImplementedError

    def allocation_launcher(self, np: int) -> tuple[list[str], str]:
        """The built-in launcher inside a Slurm allocation, and why it is that one."""
        return [srun_path(), "-n", str(np)], "srun"

    def with_site(self, *, executable: tuple[Path, str] | None = None,
                  launcher: tuple[list[str], str, str] | None = None) -> "Engine":
        """This engine with a site's executable (path, where from) and launcher (argv, text,
        where from), as :mod:`granflow.config` resolves them."""
        changes: dict[str, Any] = {}
        if executable is not None:
            changes.update(site_executable=str(executable[0]), executable_from=executable[1])
        if launcher is not None:
            changes.update(site_launcher=tuple(launcher[0]), launcher_text=launcher[1],
                           launcher_from=launcher[2])
        return dataclasses.replace(self, **changes) if changes else self

    def provenance(self, np: int) -> dict[str, Any]:
        """run.json's ``engine_executable`` and ``launcher``: what runs and where each came from."""
        try:
            exe: str | None = str(self.executable())
        except EngineNotFound:
            exe = None
        argv, launcher_from = self.launch(np)
        exe_from = self.executable_from if self.site_executable is not None else self.builtin_from
        return {"engine_executable": {"path": exe, "from": exe_from},
                "launcher": {"argv": argv, "command": self.launcher_text, "from": launcher_from}}

    def command(self, deck: str, log: str, np: int = 1) -> list[str]:
        """argv that runs ``deck`` with ``np`` MPI ranks, logging to ``log``."""
        return [*self.launcher(np), str(self.executable()), "-in", deck, "-log", log]

    def available(self) -> bool:
        try:
            self.executable()
            self.env_added()
            return True
        except EngineNotFound:
            return False

    # --- which styles it has -----------------------------------------------------------
    def help_text(self) -> str | None:
        """What ``EXE -h`` prints, cached per executable (path, mtime, size); None when it
        cannot be run or fails."""
        return _help_text(self.executable(), self.env())

    def installed_styles(self) -> dict[str, set[str]] | None:
        """{category: styles} from ``-h`` (``pair``, ``fix``, ..., and for LIGGGHTS
        ``normal models for pair gran`` ...); None when ``-h`` lists none."""
        text = self.help_text()
        return parse_help_styles(text) if text is not None else None

    def missing_styles(self, deck_text: str, deck_name: str = "deck") -> list[str] | None:
        """One ``ERROR: Unrecognized ...`` line per style the deck needs and the executable
        lacks ([] : it has them all; None: its ``-h`` lists no styles, nothing checked)."""
        have = self.installed_styles()
        if have is None:
            return None
        exe = self.executable()
        out = []
        for category, style, line in deck_styles(deck_text, liggghts=self.name == "liggghts"):
            if category in have and style not in have[category]:
                out.append(f"ERROR: Unrecognized {_style_label(category, style)} ({deck_name} "
                           f"line {line}): {exe} does not have it (its -h does not list it)")
        return list(dict.fromkeys(out))

    # --- what it says ------------------------------------------------------------------
    def version_in(self, line: str) -> str | None:
        """The version banner if ``line`` of a run's output is it."""
        m = self.banner.match(line)
        return m.group(1) if m else None

    def version(self) -> str | None:
        """The version ``-h`` prints, or None when the engine is not installed."""
        try:
            cmd = [str(self.executable()), "-h"]
            out = subprocess.run(cmd, env=self.env(), capture_output=True, text=True,
                                 errors="replace", timeout=30, stdin=subprocess.DEVNULL).stdout
        except (EngineNotFound, OSError, subprocess.SubprocessError):
            return None
        for line in out.splitlines():
            m = self.help_version.search(line.strip())
            if m:
                return m.group(1).strip()
        return "version not printed"

    # --- what its dump columns mean ----------------------------------------------------
    def wall_contacts(self, frame: Any, wall: str) -> tuple[np.ndarray, list[np.ndarray]]:
        """(mask of the grains touching side wall ``wall``, [F_x, F_y, F_z] on them) from a
        frame of a deck that stores the wall's contact force per grain."""
        raise NotImplementedError

    def wall_force_columns(self, wall: str) -> list[str]:
        """The dump columns :meth:`wall_contacts` reads for side wall ``wall``."""
        raise NotImplementedError


def _mpich_lib_dir() -> Path | None:
    try:
        files = metadata.files("mpich") or []
    except metadata.PackageNotFoundError:
        return None
    for f in files:
        if f.name.startswith("libmpi.so"):
            return Path(f.locate()).resolve().parent
    return None


class Lammps(Engine):
    def builtin_executable(self) -> Path:
        spec = importlib.util.find_spec("lammps")
        if spec is None or not spec.submodule_search_locations:
            raise EngineNotFound("LAMMPS is not installed: pip install lammps mpich")
        exe = Path(list(spec.submodule_search_locations)[0]) / "lmp"
        if not exe.is_file():
            raise EngineNotFound(f"the lammps wheel has no lmp executable at {exe}")
        return exe

    def env_added(self) -> dict[str, str]:
        added = {} if "OMP_NUM_THREADS" in os.environ else {"OMP_NUM_THREADS": "1"}
        if self.site_executable is not None:  # its own MPI: the wheel's libmpi must not shadow it
            return added
        lib = _mpich_lib_dir()
        if lib is None:
            raise EngineNotFound("the mpich wheel is missing (LAMMPS needs libmpi.so.12): "
                                 "pip install mpich")
        return {"LD_LIBRARY_PATH": os.pathsep.join(
            p for p in (str(lib), os.environ.get("LD_LIBRARY_PATH", "")) if p), **added}

    def builtin_launcher(self, np: int) -> list[str]:
        if self.site_executable is not None:  # a site build: the mpiexec on PATH
            return [shutil.which("mpiexec") or "mpiexec", "-n", str(np)]
        mpiexec = Path(sys.executable).parent / "mpiexec"
        if not mpiexec.is_file():
            mpiexec = Path(shutil.which("mpiexec") or "mpiexec")
        return [str(mpiexec), "-n", str(np)]

    def allocation_launcher(self, np: int) -> tuple[list[str], str]:
        if self.site_executable is not None:
            return super().allocation_launcher(np)
        # the wheel's MPICH speaks PMI-2; the site's default MPI plugin may be another
        return [srun_path(), "--mpi=pmi2", "-n", str(np)], "srun, PMI-2 for the wheel's MPICH"

    def command(self, deck: str, log: str, np: int = 1) -> list[str]:
        return super().command(deck, log, np) + ["-nocite"]

    # ``fix wall/gran ... store_force yes`` (decks/templates/lammps/ssh_periodic.in.j2):
    # f_<wall>[1] is 1 for a grain touching the wall, [2..4] the force on it.
    def wall_force_columns(self, wall: str) -> list[str]:
        return [f"f_{wall}[{k}]" for k in (1, 2, 3, 4)]

    def wall_contacts(self, frame: Any, wall: str) -> tuple[np.ndarray, list[np.ndarray]]:
        touch, *force = (frame[c] for c in self.wall_force_columns(wall))
        return touch > 0, force


class Liggghts(Engine):
    def builtin_executable(self) -> Path:
        exe = shutil.which("liggghts")
        if exe is None:
            raise EngineNotFound("LIGGGHTS is not installed: apt-get install -y "
                                 "--no-install-recommends liggghts openmpi-bin")
        return Path(exe)

    def builtin_launcher(self, np: int, *, oversubscribe: bool = True) -> list[str]:
        mpirun = shutil.which("mpirun.openmpi") or shutil.which("mpirun")
        if mpirun is None:
            raise EngineNotFound("mpirun (OpenMPI) not found for LIGGGHTS with --np > 1")
        extra = ["--allow-run-as-root"] if os.geteuid() == 0 else []
        extra += ["--oversubscribe"] if oversubscribe else []
        return [mpirun, *extra, "-np", str(np)]

    def allocation_launcher(self, np: int) -> tuple[list[str], str]:
        if self.site_executable is not None:
            return super().allocation_launcher(np)
        # Debian's OpenMPI needs PMIx under srun; its mpirun reads the allocation itself
        return (self.builtin_launcher(np, oversubscribe=False),
                "OpenMPI's mpirun (reads the allocation; Debian's OpenMPI needs PMIx under srun)")

    # ``fix wall/gran ... store_force yes`` in LIGGGHTS 3.8 adds f_force_<wall>[1..3], the
    # force on each grain, zero for grains not touching the wall.
    def wall_force_columns(self, wall: str) -> list[str]:
        return [f"f_force_{wall}[{k}]" for k in (1, 2, 3)]

    def wall_contacts(self, frame: Any, wall: str) -> tuple[np.ndarray, list[np.ndarray]]:
        force = [frame[c] for c in self.wall_force_columns(wall)]
        return (force[0] != 0) | (force[1] != 0) | (force[2] != 0), force


LAMMPS = Lammps(
    name="lammps", label="LAMMPS",
    banner=re.compile(r"^(LAMMPS \(.*\))"),
    help_version=re.compile(r"Massively Parallel Simulator - (.+)$"),
    default_dump_format="binary", binary_dump_names_columns=True,
    builtin_from="default: the lammps wheel's lmp")
LIGGGHTS = Liggghts(
    name="liggghts", label="LIGGGHTS",
    banner=re.compile(r"^(LIGGGHTS \(.*?\))"),
    help_version=re.compile(r"^LIGGGHTS \(Version (.+?)[,)]"),
    default_dump_format="text", binary_dump_names_columns=False,
    builtin_from="default: liggghts on PATH")
_BY_NAME = {e.name: e for e in (LAMMPS, LIGGGHTS)}


def engine(name: str | Engine) -> Engine:
    """The engine called ``name``; a ValueError naming the known ones otherwise."""
    if isinstance(name, Engine):
        return name
    try:
        return _BY_NAME[name]
    except (KeyError, TypeError):
        raise ValueError(f"engine = {name!r}: must be one of {', '.join(ENGINES)}") from None


# The functions the rest of granflow has always called, now the engine objects' methods.
def engine_env_added(name: str) -> dict[str, str]:
    return engine(name).env_added()


def engine_env(name: str) -> dict[str, str]:
    return engine(name).env()


def engine_command(name: str, deck: str, log: str, np: int = 1) -> list[str]:
    return engine(name).command(deck, log, np)


def available(name: str) -> bool:
    return engine(name).available()


# --- a site's executable and launcher ----------------------------------------------------

def configured(name: str | Engine, *, lmp: str | None = None, liggghts: str | None = None,
               mpirun: str | None = None, campaign_dir: str | Path | None = None) -> Engine:
    """The engine ``name`` with the executable and launcher a site chose: the options given
    here (``--lmp``/``--liggghts``, ``--mpirun``), else GRANFLOW_LMP/GRANFLOW_LIGGGHTS/
    GRANFLOW_MPIRUN, else ``campaign_dir``'s granflow.toml, else the user's config, else the
    built-in ones. Every value is checked first (:class:`granflow.config.ConfigError`)."""
    eng = engine(name)
    options = {"lammps": lmp, "liggghts": liggghts}
    for other, value in options.items():
        if value is not None and other != eng.name:
            opt = config_mod.EXECUTABLE_KEYS[other][1]
            raise UsageError(f"{opt} {value!r}: this run's engine is {eng.name}, not {other} "
                             f"(use {config_mod.EXECUTABLE_KEYS[eng.name][1]})")
    exe = config_mod.executable_setting(eng.name, option=options[eng.name],
                                        campaign_dir=campaign_dir)
    launcher = config_mod.launcher_setting(option=mpirun, campaign_dir=campaign_dir)
    return eng.with_site(executable=exe, launcher=launcher)


def srun_path() -> str:
    return shutil.which("srun") or "srun"


def slurm_allocation(env: Mapping[str, str] | None = None) -> tuple[str, int | None] | None:
    """(job id, its task count or None) inside a Slurm allocation with srun on PATH, else
    None. The task count is SLURM_NTASKS, else SLURM_NPROCS, when set."""
    env = os.environ if env is None else env
    job = env.get("SLURM_JOB_ID")
    if not job or shutil.which("srun", path=env.get("PATH")) is None:
        return None
    return job, allocation_tasks(env)


def allocation_tasks(env: Mapping[str, str] | None = None) -> int | None:
    env = os.environ if env is None else env
    for var in ("SLURM_NTASKS", "SLURM_NPROCS"):
        text = env.get(var, "").strip()
        if text.isdigit() and int(text) > 0:
            return int(text)
    return None


def check_allocation(np: int, env: Mapping[str, str] | None = None) -> None:
    """Refuse ``np`` ranks beyond the Slurm allocation's tasks (never oversubscribe)."""
    env = os.environ if env is None else env
    if not env.get("SLURM_JOB_ID"):
        return
    tasks = allocation_tasks(env)
    if tasks is not None and np > tasks:
        var = "SLURM_NTASKS" if env.get("SLURM_NTASKS", "").strip().isdigit() else "SLURM_NPROCS"
        raise UsageError(f"--np {np}: more ranks than the {tasks} task(s) of Slurm job "
                         f"{env['SLURM_JOB_ID']} ({var}={tasks}); refusing to oversubscribe the "
                         f"allocation: run with --np {tasks} or less, or ask Slurm for "
                         f"--ntasks={np}")


# --- the styles a build has and a deck needs ---------------------------------------------

_HELP_MEMO: dict[tuple[str, int, int], str | None] = {}


def _cache_dir() -> Path:
    base = os.environ.get("XDG_CACHE_HOME") or ""
    root = Path(base) if base and Path(base).is_absolute() else Path.home() / ".cache"
    return root / "granflow" / "engine-help"


def _help_text(exe: Path, env: Mapping[str, str]) -> str | None:
    """``exe -h``'s output, cached in memory and on disk by (real path, mtime, size)."""
    try:
        real = Path(exe).resolve()
        st = real.stat()
    except OSError:
        return None
    key = (str(real), st.st_mtime_ns, st.st_size)
    if key in _HELP_MEMO:
        return _HELP_MEMO[key]
    cache = _cache_dir() / (hashlib.sha256(str(real).encode()).hexdigest()[:32] + ".json")
    try:
        hit = json.loads(cache.read_text())
        if [hit.get("path"), hit.get("mtime_ns"), hit.get("size")] == list(key):
            _HELP_MEMO[key] = hit.get("help")
            return _HELP_MEMO[key]
    except (OSError, ValueError, AttributeError):
        pass
    try:
        proc = subprocess.run([str(exe), "-h"], env=dict(env), capture_output=True, text=True,
                              errors="replace", timeout=60, stdin=subprocess.DEVNULL)
        text = proc.stdout if proc.stdout.strip() else None  # LIGGGHTS's -h exits 1
    except (OSError, subprocess.SubprocessError):
        text = None
    _HELP_MEMO[key] = text
    if text is not None and parse_help_styles(text) is not None:  # a failure is not kept
        try:
            cache.parent.mkdir(parents=True, exist_ok=True)
            atomic_write_text(cache, json.dumps({"path": key[0], "mtime_ns": key[1],
                                                 "size": key[2], "help": text}))
        except OSError:
            pass  # a read-only home: asked again next time
    return text


_HEADER = re.compile(r"^\* (.+?)\s*:?\s*$")


def parse_help_styles(text: str) -> dict[str, set[str]] | None:
    """The style lists of LAMMPS's or LIGGGHTS's ``-h``: {category: names}, the category
    being the header less its ``styles`` (``atom``, ``pair``, ``fix``, ...; LIGGGHTS also
    ``normal models for pair gran``, ...). None when there is no list."""
    out: dict[str, set[str]] = {}
    current: set[str] | None = None
    for line in text.splitlines():
        m = _HEADER.match(line.rstrip())
        if m:
            name = m.group(1).strip().lower()
            name = name[:-len(" styles")] if name.endswith(" styles") else name
            current = out.setdefault(name, set())
            continue
        if current is not None:
            current.update(line.split())
    return out or None


#: deck command -> the -h category its style is listed in (the style is the first word
#: after the command, or after ``ID group`` for fix/compute/dump, after ``ID`` for region)
_STYLE_COMMANDS = {"atom_style": "atom", "pair_style": "pair", "bond_style": "bond",
                   "angle_style": "angle", "dihedral_style": "dihedral",
                   "improper_style": "improper", "kspace_style": "kspace",
                   "run_style": "integrate", "min_style": "minimize"}
_ID_GROUP_COMMANDS = {"fix": "fix", "compute": "compute", "dump": "dump"}
#: LIGGGHTS's contact-model keywords (pair_style gran, fix wall/gran) -> their -h category
_LIGGGHTS_MODELS = {"model": "normal models for pair gran",
                    "tangential": "tangential models for pair gran",
                    "cohesion": "cohesion models for pair gran",
                    "rolling_friction": "rolling models for pair gran",
                    "surface": "surface models for pair gran"}
_NOT_A_STYLE = frozenset({"none", "off"})


def _style_label(category: str, style: str) -> str:
    if category.endswith(" models for pair gran"):
        kind = category.split()[0]
        return f"{kind} model '{style}' for pair gran"
    return f"{category} style '{style}'"


def _strip_comment(line: str) -> str:
    quote = None
    for i, ch in enumerate(line):
        if quote:
            if ch == quote:
                quote = None
        elif ch in "'\"":
            quote = ch
        elif ch == "#":
            return line[:i]
    return line


def _deck_lines(text: str):
    """(line number, words) of each command of a LAMMPS-syntax deck (``&`` continuations
    joined, comments removed)."""
    pending, start = "", 0
    for n, raw in enumerate(text.splitlines(), 1):
        line = _strip_comment(raw).rstrip()
        if not pending:
            start = n
        if line.endswith("&"):
            pending += line[:-1] + " "
            continue
        line, pending = pending + line, ""
        try:
            words = shlex.split(line, posix=True)
        except ValueError:
            words = line.split()
        if words:
            yield start, words


def _checkable(word: str) -> bool:
    return bool(word) and "$" not in word and not word.startswith("v_") and word not in _NOT_A_STYLE


def deck_styles(text: str, *, liggghts: bool = False) -> list[tuple[str, str, int]]:
    """(category, style, line) of every style a deck names: atom, pair (and a hybrid's
    sub-styles from its pair_coeff lines), bond..., fix, compute, dump, region, run and
    min styles; for LIGGGHTS also the contact models of pair_style gran and fix wall/gran
    (model, tangential, cohesion, rolling_friction, surface). Styles written with a
    variable are left out."""
    out: list[tuple[str, str, int]] = []
    hybrid = False
    for n, words in _deck_lines(text):
        cmd, args = words[0], words[1:]
        style = None
        if cmd in _STYLE_COMMANDS and args:
            style = (_STYLE_COMMANDS[cmd], args[0])
            if cmd == "pair_style":
                hybrid = args[0].startswith("hybrid")
        elif cmd in _ID_GROUP_COMMANDS and len(args) >= 3:
            style = (_ID_GROUP_COMMANDS[cmd], args[2])
        elif cmd == "region" and len(args) >= 2 and args[1] != "delete":
            style = ("region", args[1])
        elif cmd == "pair_coeff" and hybrid and len(args) >= 3:
            sub = args[2]
            if not re.fullmatch(r"[-+0-9.eE*]+|NULL", sub):
                style = ("pair", sub)
        if style is None:
            continue
        if _checkable(style[1]):
            out.append((style[0], style[1], n))
        if liggghts and (cmd == "pair_style" and args[0].startswith("gran") or
                         cmd == "fix" and len(args) >= 3 and args[2].startswith("wall/gran")):
            for i, word in enumerate(args[:-1]):
                if word in _LIGGGHTS_MODELS and _checkable(args[i + 1]):
                    out.append((_LIGGGHTS_MODELS[word], args[i + 1], n))
    return out
