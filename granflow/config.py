"""Site settings: the engine executables and MPI launcher a run uses, and Slurm defaults.

Each setting is looked up, highest first, in: a command-line option (``--lmp``,
``--liggghts``, ``--mpirun``), the environment (``GRANFLOW_LMP``, ``GRANFLOW_LIGGGHTS``,
``GRANFLOW_MPIRUN``), the campaign's ``CAMPAIGN/granflow.toml``, the user's
``$XDG_CONFIG_HOME/granflow/config.toml`` (``~/.config/granflow/config.toml``), then the
built-in default. A :class:`Setting` keeps where its value came from, for run.json.

The files are TOML::

    [engines]
    lmp = "/opt/lammps/bin/lmp"       # a path (relative: to this file's folder) or a name on PATH
    liggghts = "liggghts"
    mpirun = "srun --mpi=pmix"        # split with shlex; "-n NP" appended unless it says {np}

    [slurm]                           # defaults of `granflow launch --slurm` (options win)
    account = "proj42"
    qos = "normal"
    partition = "compute"
    time = "2:00:00"
    mem = "4G"
    constraint = "skylake"
    gres = "gpu:1"
    sbatch_args = ["--exclusive", "--comment=granflow"]
    preamble = ["module load lammps/2Aug2023", "source /opt/site/env.sh"]

Every value is checked (its type, no newline or control character, an executable that
exists and may be run, a launcher whose first word is one) before anything starts; an
error is one line naming the option, variable or file key, the value and the rule.

This module is at the bottom of granflow's layers (it imports only :mod:`granflow.core`):
:mod:`granflow.engines` uses it.
"""

from __future__ import annotations

import os
import re
import shlex
import shutil
import sys
from dataclasses import dataclass
from pathlib import Path
from typing import Any, Mapping

if sys.version_info >= (3, 11):
    import tomllib
else:  # pragma: no cover
    import tomli as tomllib

from granflow.core.errors import UsageError

#: The campaign's own settings file, beside its campaign.json.
CAMPAIGN_CONFIG = "granflow.toml"
#: The files that make a folder a campaign (granflow.campaign.sweep: CAMPAIGN_FILE, RUNS_DIR).
_CAMPAIGN_FILE, _RUNS_DIR = "campaign.json", "runs"
#: Engine name -> (config key, option, environment variable) of its executable.
EXECUTABLE_KEYS = {"lammps": ("lmp", "--lmp", "GRANFLOW_LMP"),
                   "liggghts": ("liggghts", "--liggghts", "GRANFLOW_LIGGGHTS")}
LAUNCHER_KEY = ("mpirun", "--mpirun", "GRANFLOW_MPIRUN")
ENV_VARS = tuple(v for _, _, v in (*EXECUTABLE_KEYS.values(), LAUNCHER_KEY))
#: section -> key -> kind ("str", or "list" of strings)
SCHEMA: dict[str, dict[str, str]] = {
    "engines": {"lmp": "str", "liggghts": "str", "mpirun": "str"},
    "slurm": {"account": "str", "qos": "str", "partition": "str", "time": "str", "mem": "str",
              "constraint": "str", "gres": "str", "sbatch_args": "list", "preamble": "list"},
}
_CONTROL = re.compile(r"[\x00-\x1f\x7f]")


class ConfigError(UsageError):
    """A setting (option, environment variable or config-file key) is not valid."""


@dataclass(frozen=True)
class Setting:
    """One setting's value and where it came from."""

    value: Any
    #: ``--lmp``, ``GRANFLOW_LMP``, ``/path/granflow.toml [engines] lmp``
    source: str
    #: the folder a relative path is relative to (cwd for options and variables)
    base: Path
    #: how an error names it: ``--lmp '/x'``, ``GRANFLOW_LMP='/x'``, ``FILE: [engines] lmp = '/x'``
    where: str


def user_config_path(env: Mapping[str, str] | None = None) -> Path:
    env = os.environ if env is None else env
    base = env.get("XDG_CONFIG_HOME") or ""
    root = Path(base) if base and Path(base).is_absolute() else Path.home() / ".config"
    return root / "granflow" / "config.toml"


def campaign_config_path(campaign_dir: str | Path) -> Path:
    return Path(campaign_dir) / CAMPAIGN_CONFIG


def campaign_of(run_dir: str | Path) -> Path | None:
    """The campaign a run directory belongs to (``CAMPAIGN/runs/NAME``), else None."""
    run_dir = Path(run_dir).resolve()
    camp = run_dir.parent.parent
    if run_dir.parent.name == _RUNS_DIR and (camp / _CAMPAIGN_FILE).is_file():
        return camp
    return None


def _clean_text(value: str, where: str) -> str:
    if _CONTROL.search(value):
        raise ConfigError(f"{where}: has a newline or control character (must be one line)")
    if not value.strip():
        raise ConfigError(f"{where}: is empty")
    return value


def load(path: str | Path) -> dict[str, dict[str, Any]]:
    """A config file's settings, checked against :data:`SCHEMA` ({} when it does not exist)."""
    path = Path(path)
    try:
        data = tomllib.loads(path.read_text(encoding="utf-8"))
    except FileNotFoundError:
        return {}
    except (OSError, UnicodeDecodeError) as exc:
        raise ConfigError(f"{path}: cannot read it: {exc}") from None
    except tomllib.TOMLDecodeError as exc:
        raise ConfigError(f"{path}: not valid TOML: {exc}") from None
    out: dict[str, dict[str, Any]] = {}
    for section, table in data.items():
        if section not in SCHEMA:
            raise ConfigError(f"{path}: unknown section [{section}] (known: "
                              f"{', '.join(f'[{s}]' for s in SCHEMA)})")
        if not isinstance(table, dict):
            raise ConfigError(f"{path}: {section} must be a table ([{section}])")
        for key, value in table.items():
            kind = SCHEMA[section].get(key)
            where = f"{path}: [{section}] {key}"
            if kind is None:
                raise ConfigError(f"{where}: unknown key (known in [{section}]: "
                                  f"{', '.join(SCHEMA[section])})")
            if kind == "str":
                if not isinstance(value, str):
                    raise ConfigError(f"{where} = {value!r}: must be a string")
                _clean_text(value, f"{where} = {value!r}")
            else:
                if not isinstance(value, list) or not all(isinstance(v, str) for v in value):
                    raise ConfigError(f"{where} = {value!r}: must be a list of strings")
                for v in value:
                    _clean_text(v, f"{where}: {v!r}")
            out.setdefault(section, {})[key] = value
    return out


def files(campaign_dir: str | Path | None = None) -> list[Path]:
    """The config files that apply, highest precedence first (existing or not)."""
    found = [campaign_config_path(campaign_dir)] if campaign_dir is not None else []
    return found + [user_config_path()]


def setting(section: str, key: str, *, option: Any = None, option_name: str | None = None,
            env_var: str | None = None, campaign_dir: str | Path | None = None,
            env: Mapping[str, str] | None = None) -> Setting | None:
    """The value of ``[section] key``: option > environment > campaign file > user file."""
    env = os.environ if env is None else env
    cwd = Path.cwd()
    if option is not None:
        if isinstance(option, str):
            _clean_text(option, f"{option_name} {option!r}")
        name = option_name or key
        return Setting(option, name, cwd, f"{name} {option!r}")
    if env_var and env.get(env_var):
        value = env[env_var]
        _clean_text(value, f"{env_var}={value!r}")
        return Setting(value, env_var, cwd, f"{env_var}={value!r}")
    for path in files(campaign_dir):
        data = load(path)
        if key in data.get(section, {}):
            value = data[section][key]
            return Setting(value, f"{path} [{section}] {key}", path.parent.resolve(),
                           f"{path}: [{section}] {key} = {value!r}")
    return None


# --- engine executables and the MPI launcher ---------------------------------------------

_RULE_EXE = "must be an executable file: a path, or a name on PATH"


def find_executable(value: str, base: Path, where: str, rule: str = _RULE_EXE) -> Path:
    """``value`` as an absolute path to an executable file, or a ConfigError naming ``where``."""
    value = os.path.expanduser(value)
    if "/" not in value:
        found = shutil.which(value)
        if found is None:
            raise ConfigError(f"{where}: not found on PATH ({rule})")
        return Path(found).absolute()
    path = Path(value)
    path = Path(os.path.normpath(path if path.is_absolute() else base / path))
    if not path.exists():
        raise ConfigError(f"{where}: no such file ({rule})")
    if not path.is_file():
        raise ConfigError(f"{where}: not a file ({rule})")
    if not os.access(path, os.X_OK):
        raise ConfigError(f"{where}: not executable, no x permission ({rule})")
    return path


def executable_setting(engine: str, *, option: str | None = None,
                       campaign_dir: str | Path | None = None) -> tuple[Path, str] | None:
    """The executable chosen for ``engine`` and where from, checked; None: the built-in one."""
    key, opt, var = EXECUTABLE_KEYS[engine]
    s = setting("engines", key, option=option, option_name=opt, env_var=var,
                campaign_dir=campaign_dir)
    if s is None:
        return None
    return find_executable(s.value, s.base, s.where), s.source


def parse_launcher(value: str, where: str, base: Path | None = None) -> list[str]:
    """An MPI launcher string as argv (shlex, never a shell); its first word must be found
    (a relative path is made absolute, against ``base``; a name on PATH stays a name)."""
    _clean_text(value, where)
    try:
        argv = shlex.split(value)
    except ValueError as exc:
        raise ConfigError(f"{where}: cannot split it ({exc}; it is split like a shell line, "
                          "with shlex, and never run through a shell)") from None
    if not argv:
        raise ConfigError(f"{where}: is empty")
    if argv[0].startswith("-"):
        raise ConfigError(f"{where}: must start with the launcher program "
                          "(e.g. \"srun --mpi=pmix\")")
    exe = find_executable(argv[0], base or Path.cwd(), where,
                          rule="its first word must be an executable: a path, or a name on PATH")
    if "/" in argv[0]:
        argv[0] = str(exe)
    for word in argv:
        if "{" in word.replace("{np}", ""):
            raise ConfigError(f"{where}: only {{np}} may be written in braces (the rank count)")
    return argv


def launcher_setting(*, option: str | None = None,
                     campaign_dir: str | Path | None = None) -> tuple[list[str], str, str] | None:
    """The MPI launcher chosen (argv, the string as given, where from), checked; None: built-in."""
    key, opt, var = LAUNCHER_KEY
    s = setting("engines", key, option=option, option_name=opt, env_var=var,
                campaign_dir=campaign_dir)
    if s is None:
        return None
    return parse_launcher(s.value, s.where, s.base), s.value, s.source


# --- Slurm -------------------------------------------------------------------------------

def slurm_settings(campaign_dir: str | Path | None = None) -> dict[str, Setting]:
    """The ``[slurm]`` keys set by the campaign's file or the user's (campaign first)."""
    out: dict[str, Setting] = {}
    for key in SCHEMA["slurm"]:
        s = setting("slurm", key, campaign_dir=campaign_dir)
        if s is not None:
            out[key] = s
    return out
