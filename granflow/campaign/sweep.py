"""Sweep files: one TOML file -> one run directory per parameter point + ``campaign.json``.

A sweep file::

    experiment = "newton-column"      # as for `granflow new`
    engine = "lammps"                 # default lammps
    mode = "product"                  # every combination of the axes (default), or "zip"
    np = 1                            # MPI ranks per run (launch --np/--ntasks overrides)

    [base]                            # the same keys and values as `--set`
    t_end = 2e-3

    [axes]                            # one list per swept key, in the order of the name
    e_n = [0.5, 0.7, 0.9]
    N = { start = 40, stop = 100, step = 20 }     # 40, 60, 80, 100 (stop included)
    v0 = { start = 0.1, stop = 1.0, num = 4 }     # 4 values, both ends included

Every point is resolved (decks.params.resolve) and its deck rendered before anything is
written; the first broken rule raises :class:`SweepError` naming the point and the rule.
A sweep has at most MAX_POINTS points: each range's length and the product of the axes are
computed before any value is made. ``experiment`` follows the experiment-name rule
(decks.params.check_name); axis values follow the value rules of decks.params (a boolean
is never a number).
Each point's run directory is ``CAMPAIGN/runs/<name>``, the name made of its axis values
(``e_n=0.7__N=40``): stable, readable, unique and safe as a file name. Running the sweep
again on the same campaign adds only the missing points; an existing point directory is
never touched (a point whose parameters changed is refused).
"""

from __future__ import annotations

import contextlib
import datetime as _dt
import fcntl
import hashlib
import itertools
import json
import math
import os
import re
import sys
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any, Callable, Iterator

from granflow.core.errors import GranflowError
from granflow.core.rundir import RunDir

if sys.version_info >= (3, 11):
    import tomllib
else:  # pragma: no cover
    import tomli as tomllib

from granflow.core.io import atomic_write_text
from granflow.decks import params as params_mod
from granflow.decks import templater

CAMPAIGN_FILE = "campaign.json"
RUNS_DIR = "runs"
LOCK_FILE = ".campaign.lock"
FORMAT = 1
SWEEP_KEYS = ("experiment", "engine", "mode", "np", "description", "base", "axes")
MODES = ("product", "zip")
#: Characters allowed in a run directory name; anything else in a value becomes "_".
_UNSAFE = re.compile(r"[^A-Za-z0-9._+-]")
#: Range values are rounded to this many significant digits (linspace noise: 0.30000000000000004).
_RANGE_DIGITS = 12
#: Points in one sweep: each is resolved, rendered and written as a run directory.
MAX_POINTS = 10_000
POINTS_RULE = f"a sweep has at most {MAX_POINTS} points (each becomes a run directory)"
#: MPI ranks per run.
MAX_NP = 65536


class SweepError(params_mod.ParameterError):
    """A sweep file that cannot be expanded, or a point that breaks a parameter rule."""


class CampaignError(GranflowError, RuntimeError):
    """A campaign directory that cannot be used as asked; the message says why."""


def now() -> str:
    return _dt.datetime.now(_dt.timezone.utc).isoformat(timespec="seconds")


@dataclass
class Sweep:
    path: Path
    text: str
    experiment: str
    engine: str
    base: dict[str, Any]
    axes: dict[str, list[Any]]  # expanded, in file order
    mode: str = "product"
    np: int = 1
    description: str = ""


@dataclass
class Point:
    name: str
    values: dict[str, Any]  # the axis values of this point
    overrides: dict[str, Any]  # base + values: what resolve() gets
    params: params_mod.Params | None = field(default=None, repr=False)

    @property
    def run_dir(self) -> str:
        return f"{RUNS_DIR}/{self.name}"


# --- reading the sweep file --------------------------------------------------------------

def _round(x: float) -> float:
    return float(f"{x:.{_RANGE_DIGITS}g}")


def _is_int_key(key: str) -> bool:
    spec = params_mod.SPECS.get(key)
    return spec is not None and spec.kind == "int"


def _check_axis_value(where: str, key: str, v: Any) -> None:
    """A listed axis value: a number, string or boolean of the key's kind (a boolean only for
    a true/false key), finite."""
    spec = params_mod.SPECS.get(key)
    if isinstance(v, bool):
        if spec is not None and spec.kind != "bool":
            takes = "one of " + ", ".join(spec.choices) if spec.kind == "choice" else "a number"
            raise SweepError(f"{where}: {str(v).lower()} is a boolean; {key} takes {takes}")
    elif isinstance(v, float) and not math.isfinite(v):
        raise SweepError(f"{where}: {v!r} is not a finite number")
    elif not isinstance(v, (int, float, str)):
        raise SweepError(f"{where}: values must be numbers or strings, got {v!r}")


def expand_axis(key: str, spec: Any) -> list[Any]:
    """The values of one axis: a list as given, or a range table.

    Rules: at most MAX_POINTS values (a range's count is computed before its values); range
    bounds are finite numbers, never booleans; listed values pass :func:`_check_axis_value`.
    """
    where = f"[axes] {key}"
    if isinstance(spec, list):
        if not spec:
            raise SweepError(f"{where}: empty list")
        if len(spec) > MAX_POINTS:
            raise SweepError(f"{where}: {len(spec)} values; {POINTS_RULE}")
        for v in spec:
            _check_axis_value(where, key, v)
        return list(spec)
    if not isinstance(spec, dict):
        raise SweepError(f"{where} = {spec!r}: give a list, or a range {{start, stop, num}} "
                         "or {start, stop, step}")
    unknown = set(spec) - {"start", "stop", "num", "step"}
    if unknown or not {"start", "stop"} <= set(spec) or ("num" in spec) == ("step" in spec):
        raise SweepError(f"{where} = {spec!r}: a range is {{start, stop, num}} or "
                         "{start, stop, step} (stop included)")
    start, stop = spec["start"], spec["stop"]
    for name in ("start", "stop", "num", "step"):
        v = spec.get(name, 0)
        if isinstance(v, bool) or not isinstance(v, (int, float)) or not math.isfinite(v):
            raise SweepError(f"{where}: {name} = {v!r} must be a finite number")
    if "num" in spec:
        num = spec["num"]
        if not isinstance(num, int) or num < 1:
            raise SweepError(f"{where}: num = {num!r} must be an integer >= 1")
        if num > MAX_POINTS:
            raise SweepError(f"{where}: num = {num}; {POINTS_RULE}")
        if num == 1:
            values = [float(start)]
        else:
            values = [_round(start + (stop - start) * i / (num - 1)) for i in range(num)]
    else:
        step = spec["step"]
        if step == 0 or (stop - start) * step < 0:
            raise SweepError(f"{where}: step = {step!r} does not lead from {start!r} to {stop!r}")
        count = (stop - start) / step + 1e-9 + 1  # float: never materialised before the cap
        if not count <= MAX_POINTS + 1:
            raise SweepError(f"{where}: {{start = {start!r}, stop = {stop!r}, step = {step!r}}} "
                             f"makes {count:.3g} values; {POINTS_RULE}")
        n = int(math.floor((stop - start) / step + 1e-9)) + 1
        if n > MAX_POINTS:
            raise SweepError(f"{where}: {n} values; {POINTS_RULE}")
        values = [_round(start + i * step) for i in range(n)]
    all_int = all(isinstance(v, int) for v in (start, stop, spec.get("step", 0)))
    if (all_int and "step" in spec) or _is_int_key(key):
        if all(float(v).is_integer() for v in values):
            values = [int(v) for v in values]
    return values


def load_sweep(path: str | Path) -> Sweep:
    """Read and expand a sweep file (structure only; points are checked by :func:`plan`)."""
    path = Path(path)
    shown = params_mod.show_path(path)
    if path.is_dir():
        raise SweepError(f"{shown}: is a directory, not a sweep file")
    if not path.is_file():
        raise SweepError(f"sweep file {shown} does not exist")
    try:
        raw = path.read_bytes()
        text = raw.decode("utf-8")
    except OSError as exc:
        raise SweepError(f"{shown}: cannot be read ({exc.strerror or exc})") from None
    except UnicodeDecodeError as exc:
        raise SweepError(f"{shown}: not UTF-8 text (byte 0x{raw[exc.start]:02x} at offset "
                         f"{exc.start})") from None
    try:
        data = tomllib.loads(text)
    except tomllib.TOMLDecodeError as exc:
        raise SweepError(f"{shown}: not valid TOML: {' '.join(str(exc).split())}") from None
    unknown = [k for k in data if k not in SWEEP_KEYS]
    if unknown:
        raise SweepError(f"{path.name}: unknown key(s) {', '.join(unknown)}; "
                         f"a sweep file has {', '.join(SWEEP_KEYS)}")
    if "experiment" not in data:
        raise SweepError(f"{path.name}: no 'experiment' (e.g. experiment = \"newton-column\")")
    experiment = data["experiment"]
    if not isinstance(experiment, str):
        raise SweepError(f"{path.name}: experiment = {experiment!r}: must be a name or a .toml "
                         "path")
    try:  # the experiment-name rule: the name reaches every point's deck
        params_mod.check_name(Path(experiment).stem if experiment.endswith(".toml") else experiment,
                              "experiment")
    except params_mod.ParameterError as exc:
        raise SweepError(f"{path.name}: {exc}") from None
    engine = data.get("engine", "lammps")
    from granflow.decks.engines import ENGINES
    if not isinstance(engine, str) or engine not in ENGINES:
        raise SweepError(f"{path.name}: engine = {engine!r}: must be one of {', '.join(ENGINES)}")
    mode = data.get("mode", "product")
    if not isinstance(mode, str) or mode not in MODES:
        raise SweepError(f"{path.name}: mode = {mode!r}: must be one of {', '.join(MODES)}")
    np_ = data.get("np", 1)
    if isinstance(np_, bool) or not isinstance(np_, int) or not 1 <= np_ <= MAX_NP:
        raise SweepError(f"{path.name}: np = {np_!r}: must be an integer in 1..{MAX_NP}")
    description = data.get("description", "")
    if not isinstance(description, str):
        raise SweepError(f"{path.name}: description = {description!r}: must be text")
    base, axes_raw = data.get("base", {}), data.get("axes", {})
    if not isinstance(base, dict) or not isinstance(axes_raw, dict):
        raise SweepError(f"{path.name}: [base] and [axes] must be tables")
    both = sorted(set(base) & set(axes_raw))
    if both:
        raise SweepError(f"{path.name}: {', '.join(both)} both in [base] and [axes]: give one")
    for key, value in base.items():
        _check_axis_value(f"[base] {key}", key, value)
    axes = {key: expand_axis(key, spec) for key, spec in axes_raw.items()}
    if mode == "zip" and len({len(v) for v in axes.values()}) > 1:
        lengths = ", ".join(f"{k}: {len(v)}" for k, v in axes.items())
        raise SweepError(f"{path.name}: mode = \"zip\" needs axes of one length ({lengths})")
    total = math.prod(len(v) for v in axes.values()) if mode == "product" else \
        max((len(v) for v in axes.values()), default=1)
    if total > MAX_POINTS:
        lengths = " x ".join(f"{k}: {len(v)}" for k, v in axes.items())
        raise SweepError(f"{path.name}: {total} points ({lengths}); {POINTS_RULE}")
    return Sweep(path=path, text=text, experiment=experiment, engine=engine,
                 base=dict(base), axes=axes, mode=mode, np=np_, description=description)


# --- points and their names --------------------------------------------------------------

def format_value(value: Any) -> str:
    """A value as it appears in a run directory name."""
    if isinstance(value, bool):
        text = "true" if value else "false"
    elif isinstance(value, int):
        text = str(value)
    elif isinstance(value, float):
        text = f"{value:.{_RANGE_DIGITS}g}"
    else:
        text = str(value)
    return _UNSAFE.sub("_", text) or "_"


def point_name(values: dict[str, Any]) -> str:
    """``key=value__key=value`` in axis order; ``base`` for a sweep without axes."""
    if not values:
        return "base"
    return "__".join(f"{k}={format_value(v)}" for k, v in values.items())


def points(sweep: Sweep) -> list[Point]:
    """Every point of the sweep, in order (product: the last axis varies fastest)."""
    keys = list(sweep.axes)
    if not keys:
        combos: Iterator[tuple] = iter([()])
    elif sweep.mode == "zip":
        combos = zip(*(sweep.axes[k] for k in keys))
    else:
        combos = itertools.product(*(sweep.axes[k] for k in keys))
    out: list[Point] = []
    seen: dict[str, dict[str, Any]] = {}
    for combo in combos:
        values = dict(zip(keys, combo))
        name = point_name(values)
        if name in seen:
            raise SweepError(f"{sweep.path.name}: points {seen[name]} and {values} have the same "
                             f"run directory name '{name}' (repeated or indistinguishable values)")
        seen[name] = values
        out.append(Point(name=name, values=values, overrides={**sweep.base, **values}))
    return out


def plan(sweep: Sweep) -> list[Point]:
    """All points, each resolved and its deck rendered: nothing is written here."""
    pts = points(sweep)
    exp = params_mod.load_experiment(sweep.experiment)
    for i, pt in enumerate(pts, 1):
        try:
            p = params_mod.resolve(exp, pt.overrides, engine=sweep.engine)
            templater.render(p, sweep.engine)
        except params_mod.ParameterError as exc:
            raise SweepError(f"{sweep.path.name}: point {i} of {len(pts)} ({pt.name}): {exc}") from None
        pt.params = p
    return pts


# --- the campaign directory --------------------------------------------------------------

@contextlib.contextmanager
def locked(campaign_dir: str | Path, name: str = LOCK_FILE, *, blocking: bool = True) -> Iterator[bool]:
    """An exclusive flock on ``campaign_dir/name``; yields False if non-blocking and held."""
    path = Path(campaign_dir) / name
    fd = os.open(path, os.O_RDWR | os.O_CREAT, 0o644)
    try:
        try:
            fcntl.flock(fd, fcntl.LOCK_EX | (0 if blocking else fcntl.LOCK_NB))
        except BlockingIOError:
            yield False
            return
        yield True
    finally:
        os.close(fd)


def load_campaign(campaign_dir: str | Path) -> dict[str, Any]:
    path = Path(campaign_dir) / CAMPAIGN_FILE
    if not path.is_file():
        raise CampaignError(f"{campaign_dir} is not a campaign directory (no {CAMPAIGN_FILE}; "
                            "make one with `granflow sweep SWEEP.toml -o DIR`)")
    return json.loads(path.read_text())


def save_campaign(campaign_dir: str | Path, data: dict[str, Any]) -> None:
    data["updated"] = now()
    atomic_write_text(Path(campaign_dir) / CAMPAIGN_FILE, json.dumps(data, indent=2) + "\n")


def update_campaign(campaign_dir: str | Path, change: Callable[[dict[str, Any]], Any]) -> Any:
    """Read, change and write campaign.json under the campaign lock (atomic rename)."""
    with locked(campaign_dir):
        data = load_campaign(campaign_dir)
        result = change(data)
        save_campaign(campaign_dir, data)
    return result


def point_by_name(campaign: dict[str, Any]) -> dict[str, dict[str, Any]]:
    return {p["name"]: p for p in campaign["points"]}


@dataclass
class SweepResult:
    campaign_dir: Path
    added: list[str]
    existing: list[str]
    not_in_sweep: list[str]  # points of the campaign that this sweep file no longer lists


def _json_equal(a: Any, b: Any) -> bool:
    return json.dumps(a, sort_keys=True) == json.dumps(b, sort_keys=True)


def make_campaign(sweep_path: str | Path, out: str | Path) -> SweepResult:
    """Write the missing points of a sweep into ``out`` and record them in campaign.json."""
    sweep = load_sweep(sweep_path)
    pts = plan(sweep)  # raises before anything is written
    out = Path(out)
    cfile = out / CAMPAIGN_FILE
    if out.exists() and not out.is_dir():
        raise CampaignError(f"{out} exists and is not a directory")
    if out.is_dir() and not cfile.is_file() and any(out.iterdir()):
        raise CampaignError(f"{out} is not empty and has no {CAMPAIGN_FILE}: not a campaign "
                            "directory; give a new or empty one")
    old = json.loads(cfile.read_text()) if cfile.is_file() else None
    if old is not None:
        for key in ("experiment", "engine"):
            if old[key] != getattr(sweep, key):
                raise CampaignError(f"{out}: the campaign's {key} is {old[key]!r}, the sweep "
                                    f"file's {getattr(sweep, key)!r}; use a new campaign directory")
    # Existing point directories must hold exactly the point's parameters.
    new, existing = [], []
    for pt in pts:
        run_dir = out / pt.run_dir
        if not run_dir.exists():
            new.append(pt)
            continue
        try:
            rec = RunDir(run_dir).params()
        except (FileNotFoundError, json.JSONDecodeError) as exc:
            raise CampaignError(f"{run_dir} exists but is not a run directory ({exc}); "
                                "move it away and sweep again") from None
        if not _json_equal(rec.get("overrides", {}), pt.overrides):
            raise CampaignError(
                f"point {pt.name}: {run_dir} was written with other parameters "
                f"({rec.get('overrides')} != {pt.overrides}); a finished point is never "
                "overwritten: use a new campaign directory")
        existing.append(pt)
    out.mkdir(parents=True, exist_ok=True)
    (out / RUNS_DIR).mkdir(exist_ok=True)
    with locked(out):
        for pt in new:
            assert pt.params is not None
            templater.write_run_dir(pt.params, sweep.engine, out / pt.run_dir)
        data = json.loads(cfile.read_text()) if cfile.is_file() else {
            "format": FORMAT,
            "experiment": sweep.experiment,
            "engine": sweep.engine,
            "created": now(),
            "granflow_version": templater.granflow_version(),
            "points": [],
            "jobs": [],
            "history": [],
        }
        by_name = point_by_name(data)
        for pt in pts:
            if pt.name in by_name:
                continue
            run_dir = out / pt.run_dir
            entry = {"name": pt.name, "run_dir": pt.run_dir, "values": pt.values,
                     "overrides": pt.overrides, "inputs": sorted(os.listdir(run_dir)),
                     "added": now()}
            data["points"].append(entry)
            by_name[pt.name] = entry
        data.update(
            description=sweep.description, mode=sweep.mode, np=sweep.np, base=sweep.base,
            axes=sweep.axes,
            sweep={"file": str(sweep.path.resolve()), "text": sweep.text,
                   "sha256": hashlib.sha256(sweep.text.encode()).hexdigest()},
        )
        data["history"].append({"at": now(), "sweep_file": str(sweep.path.resolve()),
                                "added": [pt.name for pt in new]})
        save_campaign(out, data)
    listed = {pt.name for pt in pts}
    return SweepResult(out, [pt.name for pt in new], [pt.name for pt in existing],
                       [p["name"] for p in data["points"] if p["name"] not in listed])
