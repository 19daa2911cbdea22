"""Parameter files: one TOML per experiment, keys named after the thesis's symbols.

An experiment file (``decks/experiments/NAME.toml``) has an ``[experiment]`` table
(description, template, thesis section, dimension, per-experiment limits) and a
``[parameters]`` table of defaults from the thesis. ``--set key=value`` overrides take the
same keys. Every value is checked here, before any engine starts; the first broken rule
raises :class:`ParameterError` with one line naming the key, the value and the rule.

Lengths are metres or grain diameters (``"5d"``); angles are degrees; ``dt`` may be given
as a fraction of the collision time (``"tc/50"``). Derived quantities (m_eff, t_c, e_n,
dt/t_c, mg/k_n, sound speed c, ...) are computed once in :func:`resolve` and recorded
with every run.
"""

from __future__ import annotations

import math
import re
import sys
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any, Mapping

if sys.version_info >= (3, 11):
    import tomllib
else:  # pragma: no cover
    import tomli as tomllib

from . import contact
from .tuning import lammps_pair_style

EXPERIMENTS_DIR = Path(__file__).parent / "experiments"
#: Default time step as a fraction of the grain–grain collision time (issue 2).
DEFAULT_DT_FRACTION = 50.0
#: Largest accepted time step, as a fraction of t_c.
MAX_DT_FRACTION = 10.0
#: Explicit-integration limit of a tangential dashpot on a history contact (engine notes).
MAX_TANGENTIAL_STABILITY = 2.0


class ParameterError(ValueError):
    """A parameter broke a rule; the message is one line naming key, value and rule."""


@dataclass(frozen=True)
class Spec:
    """One known key: its kind, SI unit and the rule it must obey."""

    kind: str  # float | int | length | angle | choice | bool | timestep
    unit: str
    doc: str
    low: float | None = None  # bound
    low_open: bool = False  # True: value must be > low, else >= low
    high: float | None = None
    high_open: bool = False
    choices: tuple[str, ...] = ()


def _pos(unit: str, doc: str, kind: str = "float") -> Spec:
    return Spec(kind, unit, doc, low=0.0, low_open=True)


def _nonneg(unit: str, doc: str, kind: str = "float") -> Spec:
    return Spec(kind, unit, doc, low=0.0)


#: Every key any experiment may use. An experiment uses the keys its file lists.
SPECS: dict[str, Spec] = {
    # grains
    "d": _pos("m", "grain diameter", "length"),
    "m": _pos("kg", "grain mass (give m or density)"),
    "density": _pos("kg/m^3", "grain density, 3D per volume, 2D per area (give m or density)"),
    # contact model (§2.2.4–2.2.6)
    "kn": _pos("N/m", "normal spring stiffness k_n"),
    "kt": _nonneg("N/m", "tangential spring stiffness k_t (default 2/7 k_n, Silbert 2001)"),
    "gamma_n": _nonneg("kg/s", "absolute normal damping γ_n (give gamma_n or e_n)"),
    "e_n": Spec("float", "", "normal restitution e_n (sets gamma_n)", 0.0, True, 1.0, False),
    "gamma_t": _nonneg("kg/s", "tangential damping γ_t (regularized Coulomb slope)"),
    "tangential": Spec("choice", "", "tangential model", choices=("coulomb", "spring")),
    "mu": _nonneg("", "grain–grain friction μ_G/G"),
    "mu_wall": _nonneg("", "grain–wall friction μ_G/P"),
    "dt": Spec("timestep", "s", "time step (seconds, or 'tc/N')", 0.0, True),
    "g": _nonneg("m/s^2", "gravity"),
    "seed": Spec("int", "", "random seed", 1.0),
    # run control
    "dump_every": Spec("int", "steps", "dump interval", 1.0),
    "thermo_every": Spec("int", "steps", "thermo (progress) interval", 1.0),
    "restart_every": Spec("int", "steps", "restart-file interval (0: none)", 0.0),
    "dump_format": Spec("choice", "", "dump file format: binary (LAMMPS default: dump.atoms.bin, "
                        "doubles, ~10x faster to read) or text (LIGGGHTS default: dump.atoms)",
                        choices=("binary", "text")),
    "t_end": _pos("s", "simulated time"),
    "t_settle": _nonneg("s", "simulated time a start-up block is left to settle before the run"),
    "pair_fast": Spec("bool", "", "LAMMPS: emit the faster gran/hooke where it is the same law "
                      "(one grain mass, coulomb, decks/tuning.py); false: always granular"),
    # validation experiments
    "v0": _pos("m/s", "impact speed"),
    "N": Spec("int", "", "number of grains", 1.0),
    "partner": Spec("choice", "", "collision partner", choices=("grain", "wall")),
    # geometry
    "W": Spec("length", "m", "channel width between side walls"),
    "L": Spec("length", "m", "cell or channel length along the flow"),
    "phi": Spec("angle", "deg", "inclination", 0.0, False, 90.0, True),
    # periodic SSH cell (§5.2.2)
    "base": Spec("choice", "", "base: fixed grains every 1.25 d, or a flat frictional floor",
                 choices=("rough", "smooth")),
    "rotation": Spec("bool", "", "grains rotate (false: blocked rotation, §6.2.3)"),
    "init": Spec("choice", "", "initial procedure (§5.2.2)",
                 choices=("lattice_rest", "lattice_velocity", "settle_tilt")),
    "dump_dt": _pos("s", "simulated time between dump frames"),
    "series_dt": _pos("s", "simulated time between time-series samples (KE, flow rate)"),
    "steady_tol": Spec("float", "", "analysis: relative tolerance of the steady-state test "
                       "(default 0.05)", 0.0, True, 1.0, True),
    # 2D supported (Leidenfrost) flows (thesis ch. 7)
    "h0": _pos("m", "initial plug thickness: round(h0 L/d^2) grains, h0/d layers once compacted",
               "length"),
    "polydispersity": Spec("float", "", "half-width of the uniform size spread, d(1 ± p)",
                           0.0, False, 0.5, True),
    "size_classes": Spec("int", "", "number of discrete grain sizes spanning d(1 ± p)", 1.0),
    "nu_c": Spec("float", "", "packing fraction defining the basal-layer top h_c (§7.2.3)",
                 0.0, True, 1.0, True),
    # 2D long-runout avalanche (§7.4.3) and the open supported channel (§7.1)
    "drop_height": _pos("m", "avalanche: height of the slope's top above the horizontal plane "
                        "(the thesis's release height, 1800 d)", "length"),
    "v_stop": _pos("m/s", "stop criterion: the run ends when the rms grain speed "
                   "sqrt(2 E_c/(N m)) falls below this"),
    "stop_check_dt": _pos("s", "simulated time between two checks of the stop criterion"),
    "front_frac": Spec("float", "", "analysis: the jam front is where the x-binned mean V_x "
                       "first drops below this fraction of V0", 0.0, True, 1.0, True),
    # open inclined channel (§5.2.1, §5.3)
    "theta": Spec("angle", "deg", "channel inclination θ (gravity tilted by θ)", 0.0, False, 90.0, True),
    "Q": _pos("1/s", "inflow rate, grains per second (one grain every insert_every steps)"),
    "v_jet": _pos("m/s", "jet speed, normal to the base (downwards)"),
    "jet_length": _pos("m", "jet length along the flow, from x = d", "length"),
    "jet_height": _pos("m", "height of the jet's insertion slab above the base", "length"),
    "H": _pos("m", "side-wall and back-wall height", "length"),
    "t_inflow": _pos("s", "the inflow stops at this time (relaxation: the heap erodes); "
                     "default: never"),
    "q_tolerance": Spec("float", "", "largest shortfall of the achieved inflow rate, as a "
                        "fraction of Q, before the run is failed", 0.0, True, 1.0, True),
}

#: Pairs of which a parameter set gives exactly one.
EXCLUSIVE = (("m", "density"), ("gamma_n", "e_n"))
#: Run-control keys every experiment accepts.
RUN_CONTROL = ("dump_every", "thermo_every", "restart_every", "t_end", "pair_fast",
               "dump_format")
#: Lengths that must hold at least one grain diameter.
AT_LEAST_ONE_GRAIN = ("W", "L")


@dataclass(frozen=True)
class Experiment:
    """An experiment as read from its TOML file."""

    name: str
    description: str
    template: str
    recipe: str
    section: str
    dimension: int
    defaults: dict[str, Any]
    limits: dict[str, dict[str, float]]
    path: Path
    #: Keys accepted without a default (``optional = [...]`` in [experiment]): unset means
    #: the feature is off (e.g. ``t_inflow``: the inflow never stops).
    optional: tuple[str, ...] = ()

    @property
    def keys(self) -> list[str]:
        """The keys this experiment accepts: its defaults and their exclusive partners."""
        keys = set(self.defaults) | set(RUN_CONTROL) | set(self.optional)
        for a, b in EXCLUSIVE:
            if a in keys or b in keys:
                keys |= {a, b}
        if "kn" in keys:
            keys |= {"kt", "dt"}  # dt defaults to t_c/50 (DEFAULT_DT_FRACTION)
        return sorted(keys)


@dataclass(frozen=True)
class Params:
    """A resolved, validated parameter set: SI values plus derived quantities."""

    experiment: Experiment
    values: dict[str, Any]
    derived: dict[str, float]
    given: dict[str, str] = field(default_factory=dict)  # key -> value as written
    overrides: dict[str, Any] = field(default_factory=dict)  # the --set values, raw

    def __getitem__(self, key: str) -> Any:
        if key in self.values:
            return self.values[key]
        return self.derived[key]

    def as_record(self) -> dict[str, Any]:
        """JSON-ready record: experiment, values with units, derived, user-given strings."""
        return {
            "experiment": self.experiment.name,
            "description": self.experiment.description,
            "thesis_section": self.experiment.section,
            "dimension": self.experiment.dimension,
            "values": self.values,
            "units": {k: SPECS[k].unit for k in self.values if k in SPECS},
            "derived": self.derived,
            "derived_units": DERIVED_UNITS,
            "given": self.given,
            "overrides": self.overrides,
        }


DERIVED_UNITS = {
    "m": "kg", "m_eff": "kg", "m_eff_wall": "kg", "gamma_n": "kg/s", "gamma_c": "kg/s",
    "e_n": "", "e_n_wall": "", "t_c": "s", "t_c_wall": "s", "dt": "s", "dt_over_tc": "",
    "deformation_d": "d", "sound_speed": "m/s", "kt": "N/m", "tangential_stability": "",
    "dt_requested": "s", "insert_every": "steps",
    "lammps_pair_style": "",
}


def list_experiments() -> list[str]:
    return sorted(p.stem for p in EXPERIMENTS_DIR.glob("*.toml"))


def load_experiment(name_or_path: str | Path) -> Experiment:
    """Read an experiment by name (``decks/experiments/NAME.toml``) or by file path."""
    path = Path(name_or_path)
    if not path.suffix == ".toml":
        path = EXPERIMENTS_DIR / f"{name_or_path}.toml"
        if not path.is_file():
            raise ParameterError(
                f"unknown experiment '{name_or_path}'; known: {', '.join(list_experiments())}"
            )
    elif not path.is_file():
        raise ParameterError(f"experiment file {path} does not exist")
    try:
        data = tomllib.loads(path.read_text())
    except tomllib.TOMLDecodeError as exc:
        raise ParameterError(f"{path}: not valid TOML: {exc}") from None
    meta = data.get("experiment", {})
    defaults = data.get("parameters", {})
    for key in [*defaults, *meta.get("optional", ())]:
        if key not in SPECS:
            raise ParameterError(f"{path.name}: unknown key '{key}' in [parameters] or optional")
    return Experiment(
        name=path.stem,
        description=meta.get("description", ""),
        template=meta.get("template", path.stem.replace("-", "_")),
        recipe=meta.get("recipe", path.stem.replace("-", "_")),
        section=meta.get("section", ""),
        dimension=int(meta.get("dimension", 3)),
        defaults=dict(defaults),
        limits=dict(data.get("limits", {})),
        path=path,
        optional=tuple(meta.get("optional", ())),
    )


def parse_assignment(text: str) -> tuple[str, Any]:
    """``key=value`` from the command line; the value is read as TOML when it parses."""
    if "=" not in text:
        raise ParameterError(f"--set {text!r}: expected key=value")
    key, raw = (s.strip() for s in text.split("=", 1))
    try:
        value = tomllib.loads(f"v = {raw}")["v"]
    except tomllib.TOMLDecodeError:
        value = raw
    return key, value


_DIAMETERS = re.compile(r"^\s*([-+0-9.eE]+)\s*d\s*$")
_TC_FRACTION = re.compile(r"^\s*t_?c\s*/\s*([-+0-9.eE]+)\s*$")


def _number(key: str, value: Any) -> float:
    if isinstance(value, bool) or not isinstance(value, (int, float)):
        try:
            return float(value)
        except (TypeError, ValueError):
            raise ParameterError(f"{key} = {value!r}: must be a number") from None
    return float(value)


def _fmt(x: float) -> str:
    return f"{x:.4g}"


def _check_bounds(key: str, x: float, spec: Spec, shown: str, limits: Mapping[str, float]) -> None:
    unit = f" {spec.unit}" if spec.unit and not shown.endswith("d") else ""
    if not math.isfinite(x):
        raise ParameterError(f"{key} = {shown}: must be a finite number")
    if spec.low is not None:
        if spec.low_open and x <= spec.low:
            raise ParameterError(f"{key} = {shown}{unit}: {key} must be > {_fmt(spec.low)}")
        if not spec.low_open and x < spec.low:
            raise ParameterError(f"{key} = {shown}{unit}: {key} must be >= {_fmt(spec.low)}")
    if spec.high is not None:
        if spec.high_open and x >= spec.high:
            raise ParameterError(f"{key} = {shown}{unit}: {key} must be < {_fmt(spec.high)}")
        if not spec.high_open and x > spec.high:
            raise ParameterError(f"{key} = {shown}{unit}: {key} must be <= {_fmt(spec.high)}")
    if "min" in limits and x < limits["min"]:
        raise ParameterError(f"{key} = {shown}: {key} must be >= {_fmt(limits['min'])} here")
    if "max" in limits and x > limits["max"]:
        raise ParameterError(f"{key} = {shown}: {key} must be <= {_fmt(limits['max'])} here")


def _convert(key: str, value: Any, d: float | None, limits: Mapping[str, float]) -> Any:
    """One value to SI, checked against its spec. ``dt`` is handled in :func:`resolve`."""
    spec = SPECS[key]
    if spec.kind == "choice":
        if value not in spec.choices:
            raise ParameterError(f"{key} = {value!r}: must be one of {', '.join(spec.choices)}")
        return value
    if spec.kind == "bool":
        if not isinstance(value, bool):
            raise ParameterError(f"{key} = {value!r}: must be true or false")
        return value
    if spec.kind == "length" and isinstance(value, str) and _DIAMETERS.match(value):
        if d is None:
            raise ParameterError(f"{key} = {value!r}: lengths in d need the grain diameter d")
        n = float(_DIAMETERS.match(value).group(1))
        _check_bounds(key, n * d, spec, value, limits)
        return n * d
    x = _number(key, value)
    if spec.kind == "int":
        if x != int(x):
            raise ParameterError(f"{key} = {value!r}: must be an integer")
        _check_bounds(key, x, spec, str(value), limits)
        return int(x)
    _check_bounds(key, x, spec, str(value), limits)
    return x


def resolve(
    experiment: str | Path | Experiment,
    overrides: Mapping[str, Any] | None = None,
    *,
    engine: str = "lammps",
) -> Params:
    """Merge an experiment's defaults with overrides, validate, and derive.

    Raises :class:`ParameterError` on the first broken rule, before anything is written.
    """
    exp = experiment if isinstance(experiment, Experiment) else load_experiment(experiment)
    overrides = dict(overrides or {})
    allowed = set(exp.keys)
    for key in overrides:
        if key not in allowed:
            known = ", ".join(exp.keys)
            raise ParameterError(f"unknown key '{key}' for experiment {exp.name}; known: {known}")
    for a, b in EXCLUSIVE:
        if a in overrides and b in overrides:
            raise ParameterError(f"{a} and {b} both given: give one ({a} sets {b})")
        if a in exp.defaults and b in exp.defaults:
            raise ParameterError(f"{exp.path.name}: {a} and {b} both given: give one")
    merged = dict(exp.defaults)
    for a, b in EXCLUSIVE:  # an override of one of a pair replaces the default of the other
        if a in overrides:
            merged.pop(b, None)
        if b in overrides:
            merged.pop(a, None)
    merged.update(overrides)
    given = {k: str(v) for k, v in merged.items()}

    values: dict[str, Any] = {}
    if "d" in merged:
        values["d"] = _convert("d", merged["d"], None, exp.limits.get("d", {}))
    d = values.get("d")
    for key, raw in merged.items():
        if key in ("d", "dt"):
            continue
        values[key] = _convert(key, raw, d, exp.limits.get(key, {}))
    for key in AT_LEAST_ONE_GRAIN:
        if key in values and d is not None and values[key] < d:
            raise ParameterError(
                f"{key} = {given[key]} = {values[key] / d:.3g}d is below one grain diameter"
            )
    if values.get("dump_format") == "binary" and engine == "liggghts":
        raise ParameterError(
            "dump_format = 'binary': LIGGGHTS 3.8 binary dumps carry no column names, so the "
            "analyses cannot read them; use dump_format = 'text' with engine liggghts")
    derived = _derive(exp, values, merged.get("dt"), engine)
    return Params(exp, values, derived, given, overrides)


def _derive(exp: Experiment, v: dict[str, Any], dt_raw: Any, engine: str) -> dict[str, float]:
    """Derived contact quantities, with the rules that involve several keys."""
    out: dict[str, float] = {}
    if "kn" not in v or "d" not in v:
        return out
    d, kn = v["d"], v["kn"]
    if "m" in v:
        m = v["m"]
    elif exp.dimension == 2:
        m = contact.disc_mass(d, v["density"])
    else:
        m = contact.sphere_mass(d, v["density"])
    m_eff, m_wall = contact.effective_mass(m, m), contact.effective_mass(m)
    gamma_c = contact.critical_damping(kn, m_eff)
    if "e_n" in v:
        gamma_n = contact.damping_for_restitution(kn, v["e_n"], m_eff)
    else:
        gamma_n = v.get("gamma_n", 0.0)
        if gamma_n >= gamma_c:
            raise ParameterError(
                f"gamma_n = {_fmt(gamma_n)} kg/s makes the contact overdamped: it must be < "
                f"2 sqrt(kn m_eff) = {_fmt(gamma_c)} kg/s (no rebound, no wave)"
            )
    t_c = contact.collision_time(kn, gamma_n, m_eff)
    # A grain on a wall (m_eff = m) is less damped than a pair, so it is never overdamped here.
    t_c_wall = contact.collision_time(kn, gamma_n, m_wall)
    out.update(
        m=m, m_eff=m_eff, m_eff_wall=m_wall, gamma_n=gamma_n, gamma_c=gamma_c, t_c=t_c,
        e_n=contact.restitution(kn, gamma_n, m_eff),
        t_c_wall=t_c_wall, e_n_wall=contact.restitution(kn, gamma_n, m_wall),
        sound_speed=contact.sound_speed(d, kn, m),
        deformation_d=m * v.get("g", 9.81) / kn / d,
    )
    # time step
    if dt_raw is None:
        dt_raw = f"tc/{DEFAULT_DT_FRACTION:g}"
    match = _TC_FRACTION.match(dt_raw) if isinstance(dt_raw, str) else None
    if match:
        frac = float(match.group(1))
        if frac <= 0:
            raise ParameterError(f"dt = {dt_raw!r}: the divisor of tc must be > 0")
        dt = t_c / frac
    else:
        dt = _number("dt", dt_raw)
        if dt <= 0:
            raise ParameterError(f"dt = {dt_raw} s: dt must be > 0")
    if dt > t_c / MAX_DT_FRACTION:
        raise ParameterError(
            f"dt = {dt:.3g} s exceeds t_c/{MAX_DT_FRACTION:g} = {t_c / MAX_DT_FRACTION:.3g} s"
        )
    if "Q" in v:
        # The inflow inserts one grain every M steps: dt is lowered (by < 1/M) so that the
        # scheduled rate 1/(M dt) is exactly Q in both engines.
        every = math.ceil(1.0 / (v["Q"] * dt) * (1 - 1e-12))
        out.update(dt_requested=dt, insert_every=every)
        dt = 1.0 / (v["Q"] * every)
    out.update(dt=dt, dt_over_tc=dt / t_c)
    # tangential model
    kt = v.get("kt")
    out["kt"] = (2.0 / 7.0) * kn if kt is None else kt
    gamma_t = v.get("gamma_t", 0.0)
    if v.get("tangential") == "spring":
        stab = contact.tangential_stability(gamma_t, dt, m_eff)
        out["tangential_stability"] = stab
        if stab > MAX_TANGENTIAL_STABILITY:
            raise ParameterError(
                f"gamma_t = {_fmt(gamma_t)} kg/s with tangential = 'spring': gamma_t·dt/m_t = "
                f"{stab:.3g} exceeds the explicit limit {MAX_TANGENTIAL_STABILITY:g} "
                f"(m_t = 2/7 m_eff); lower gamma_t or dt, or use tangential = 'coulomb'"
            )
        if out["kt"] <= 0:
            raise ParameterError("kt = 0 N/m: tangential = 'spring' needs kt > 0")
    # The style LAMMPS decks get (recorded in params.json; LIGGGHTS has one, hooke/stiffness).
    out["lammps_pair_style"] = lammps_pair_style(v, gamma_n)
    if engine == "lammps" and gamma_t > 0 and gamma_n == 0:
        raise ParameterError(
            f"gamma_t = {_fmt(gamma_t)} kg/s with gamma_n = 0: LAMMPS sets tangential damping "
            "as a multiple of gamma_n, so gamma_t > 0 needs gamma_n > 0 (or run LIGGGHTS)"
        )
    return out
