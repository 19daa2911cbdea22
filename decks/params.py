"""Parameter files: one TOML per experiment, keys named after the thesis's symbols.

An experiment file (``decks/experiments/NAME.toml``) has an ``[experiment]`` table
(description, template, recipe, thesis section, dimension, optional keys), a
``[parameters]`` table of defaults from the thesis and an optional ``[limits]`` table
(``KEY = {min = .., max = ..}``). ``--set key=value`` overrides take the same keys. Every
value is checked here, before any engine starts; the first broken rule raises
:class:`ParameterError` with one line naming the key (or the file), the value and the rule.

Lengths are metres, a number with a unit (``"8 mm"``, ``"0.8cm"``, ``"8e-3 m"``,
``"5 um"``) or grain diameters (``"5d"``); times are seconds or a number with a unit
(``"2e-7 s"``, ``"0.2 us"``, ``"3 ms"``), and ``dt`` may be a fraction of the collision
time (``"tc/50"``); angles are degrees. Numbers are plain decimals (no ``nan``, ``inf``,
``1_000``, ``0x10``); booleans are never numbers. Derived quantities (m_eff, t_c, e_n,
dt/t_c, mg/k_n, sound speed c, ...) are computed once in :func:`resolve` and recorded
with every run; the recipes (decks/recipes.py) check every integer they hand an engine
with :func:`check_plan`. See decks/README.md, "Units and bounds".
"""

from __future__ import annotations

import functools
import math
import re
import sys
import unicodedata
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any, Mapping, Sequence

from granflow.core.errors import GranflowError
from granflow.engines import engine as get_engine

if sys.version_info >= (3, 11):
    import tomllib
else:  # pragma: no cover
    import tomli as tomllib

from . import contact
from .tuning import lammps_pair_style

EXPERIMENTS_DIR = Path(__file__).parent / "experiments"
TEMPLATES_DIR = Path(__file__).parent / "templates"
#: Default time step as a fraction of the grain–grain collision time (what it changes against
#: the thesis's t_c/730: validation/dt_comparison.md).
DEFAULT_DT_FRACTION = 50.0
#: Largest accepted time step, as a fraction of t_c.
MAX_DT_FRACTION = 10.0
#: Explicit-integration limit of a tangential dashpot on a history contact, γ_t dt/m_t
#: (docs/engines.md: above it LIGGGHTS blows up and LAMMPS loses the friction).
MAX_TANGENTIAL_STABILITY = 2.0

# --- what the engines accept, and granflow's own caps ------------------------------------
#: LAMMPS and LIGGGHTS read step counts, intervals (dump, thermo, restart, fix ave/time,
#: insertion) and seeds as 32-bit ints; ``run N [upto]`` needs N <= 2^31 - 1 (run.cpp,
#: "Invalid run command N value"; checked on both engines).
MAX_INT = 2**31 - 1
#: Seeds: LIGGGHTS adds the MPI rank and +12 (insertion regions), the LAMMPS open-channel
#: deck passes seed + 1 to fix deposit; 2^30 leaves room for every offset.
MAX_SEED = 2**30
#: LIGGGHTS's random generators (displace_atoms, insertion fixes) need a prime above this.
LIGGGHTS_MIN_SEED = 10000
#: Grains in one run (lattice fills, base grains, grains inserted over the run).
MAX_GRAINS = 10**7
GRAINS_RULE = ("granflow's limit: the engines need ~1-2 kB a grain with its neighbour "
               "lists, 10^7 grains take 10-20 GB")
#: Grains a recipe writes into the deck one line each (``create_atoms ... single``).
MAX_LISTED_GRAINS = 2 * 10**6
LISTED_RULE = ("granflow's limit on grains written one by one into the deck: ~70 bytes a "
               "line, 2*10^6 grains make a 140 MB deck (the thesis's largest run is 1.6*10^6)")
#: Longest length (W, L, H, h0, drop_height, jet_*), in grain diameters.
MAX_LENGTH_D = 10**5
#: Open channel with a pre-built heap (``heap_angle``): default ``t_settle``, the time it
#: settles under gravity normal to the base before the tilt and the inflow (a 13 d tall
#: heap comes to rest in 0.4 s; under the tilted gravity the loose lattice flows instead).
HEAP_SETTLE_S = 0.5
#: Simulation box, in d^3 (2D boxes are one d thick, so in d^2): both engines bin the
#: whole box for the neighbour search, ~50 bytes per d^3 (3D) or ~26 per d^2 (2D).
MAX_BOX_CELLS = 10**8
#: Every number's magnitude (0 aside): keeps products and quotients of a few inputs finite.
MAX_MAGNITUDE = 1e100
#: Discrete grain sizes (the decks write (K + 2)^2 per-type-pair coefficients).
MAX_SIZE_CLASSES = 100


class ParameterError(GranflowError, ValueError):
    """A parameter broke a rule; the message is one line naming key, value and rule."""


@dataclass(frozen=True)
class Spec:
    """One known key: its kind, SI unit and the rule it must obey."""

    kind: str  # float | int | length | time | timestep | angle | choice | bool | path
    unit: str
    doc: str
    low: float | None = None  # bound
    low_open: bool = False  # True: value must be > low, else >= low
    high: float | None = None
    high_open: bool = False
    choices: tuple[str, ...] = ()
    #: Why the upper bound (shown with the error).
    rule: str = ""


_INT_RULE = "LAMMPS and LIGGGHTS read it as a 32-bit int"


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
    "dt": Spec("timestep", "s", "time step (seconds, a time with a unit, or 'tc/N')", 0.0, True),
    "g": _nonneg("m/s^2", "gravity"),
    "seed": Spec("int", "", "random seed (LIGGGHTS decks: a prime > 10000)", 1.0, high=MAX_SEED,
                 rule="LAMMPS and LIGGGHTS take 32-bit seeds and add offsets to them: MPI rank, "
                 "+1, +12"),
    # run control
    "dump_every": Spec("int", "steps", "dump interval", 1.0, high=MAX_INT, rule=_INT_RULE),
    "thermo_every": Spec("int", "steps", "thermo (progress) interval", 1.0, high=MAX_INT,
                         rule=_INT_RULE),
    "restart_every": Spec("int", "steps", "restart-file interval (0: none)", 0.0, high=MAX_INT,
                          rule=_INT_RULE),
    "dump_format": Spec("choice", "", "dump file format: binary (LAMMPS default: dump.atoms.bin, "
                        "doubles, ~10x faster to read) or text (LIGGGHTS default: dump.atoms)",
                        choices=("binary", "text")),
    "t_end": _pos("s", "simulated time", "time"),
    "t_settle": _nonneg("s", "simulated time a start-up block is left to settle before the run",
                        "time"),
    "pair_fast": Spec("bool", "", "LAMMPS: emit the faster gran/hooke where it is the same law "
                      "(one grain mass, coulomb, decks/tuning.py); false: always granular"),
    # validation experiments
    "v0": _pos("m/s", "impact speed"),
    "N": Spec("int", "", "number of grains", 1.0, high=MAX_GRAINS, rule=GRAINS_RULE),
    "partner": Spec("choice", "", "collision partner", choices=("grain", "wall")),
    # geometry
    "W": Spec("length", "m", "channel width between side walls"),
    "L": Spec("length", "m", "cell or channel length along the flow"),
    "phi": Spec("angle", "deg", "inclination", 0.0, False, 90.0, True),
    # periodic SSH cell (§5.2.2)
    "base": Spec("choice", "", "base: fixed grains every 1.25 d, or a flat frictional floor",
                 choices=("rough", "smooth")),
    "rotation": Spec("bool", "", "grains rotate (false: blocked rotation, §6.2.3)"),
    "contact_dump": Spec("bool", "", "also dump every grain-grain contact (force, branch vector) "
                         "to contacts.dump at the atom dump's frames"),
    "init": Spec("choice", "", "initial procedure (§5.2.2)",
                 choices=("lattice_rest", "lattice_velocity", "settle_tilt")),
    "dump_dt": _pos("s", "simulated time between dump frames", "time"),
    "series_dt": _pos("s", "simulated time between time-series samples (KE, flow rate)", "time"),
    "steady_tol": Spec("float", "", "analysis: relative tolerance of the steady-state test "
                       "(default 0.05)", 0.0, True, 1.0, True),
    # 2D supported (Leidenfrost) flows (thesis ch. 7)
    "h0": _pos("m", "initial plug thickness: round(h0 L/d^2) grains, h0/d layers once compacted",
               "length"),
    "start": Spec("choice", "", "start configuration of the supported cell: a square lattice whose "
                  "lowest row is out of step with the base, or grains placed at random (random "
                  "sequential addition at a 2D packing fraction of 0.45)", choices=("lattice", "random")),
    "polydispersity": Spec("float", "", "half-width of the uniform size spread, d(1 ± p)",
                           0.0, False, 0.5, True),
    "size_classes": Spec("int", "", "number of discrete grain sizes spanning d(1 ± p)", 1.0,
                         high=MAX_SIZE_CLASSES, rule="granflow's limit: the decks write "
                         "(K + 2)^2 per-type-pair coefficients"),
    "nu_c": Spec("float", "", "packing fraction defining the basal-layer top h_c (§7.2.3)",
                 0.0, True, 1.0, True),
    # 2D long-runout avalanche (§7.4.3) and the open supported channel (§7.1)
    "drop_height": _pos("m", "avalanche: height of the slope's top above the horizontal plane "
                        "(the thesis's release height, 1800 d)", "length"),
    "inertia": Spec("float", "", "avalanche, LAMMPS: each grain's moment of inertia as I/(m R^2), "
                    "integrated as a rigid body (the thesis's (2/5) m d^2 is 1.6; default: "
                    "nve/sphere's solid sphere, 0.4)", 0.0, True, 100.0, False,
                    rule="granflow's bound: 100 m R^2 (a ring is 1)"),
    "v_stop": _pos("m/s", "stop criterion: the run ends when the rms grain speed "
                   "sqrt(2 E_c/(N m)) falls below this"),
    "stop_check_dt": _pos("s", "simulated time between two checks of the stop criterion", "time"),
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
                     "default: never", "time"),
    "heap_angle": Spec("angle", "deg", "the channel starts with a pre-built static heap: a "
                       "jittered cubic lattice under a plane at this angle to the horizontal, "
                       "reaching the base at the outlet (default: an empty channel)",
                       0.0, True, 90.0, True),
    "q_tolerance": Spec("float", "", "largest shortfall of the achieved inflow rate, as a "
                        "fraction of Q, before the run is failed", 0.0, True, 1.0, True),
}

#: Binary mixtures (thesis Annex A): the species keys shared with the per-pair contact law
#: (decks/contact.py, species_pairs), added only where not already defined above.
_SPECIES_SPECS: dict[str, Spec] = {
    "r_small": _pos("m", "radius R_S of the small grains (type 1)", "length"),
    "r_large": _pos("m", "radius R_L of the large grains (type 2), at least r_small", "length"),
    "contact_law": Spec("choice", "", "per-pair normalisation of k_n, gamma_n (Annex A): "
                        "constant_e (k0 2R_eff/R0, e_n the same for every pair) or printed "
                        "(k0 R0/R_eff, as the annex prints it)",
                        choices=("constant_e", "printed")),
    "r0": _pos("m", "reference radius R_0 of the per-pair law", "length"),
    "k0": _pos("N/m", "reference normal stiffness k_0 of the per-pair law"),
    "gamma0": _nonneg("kg/s", "reference normal damping gamma_0 of the per-pair law"),
    "mu_ss": _nonneg("", "friction small-small"),
    "mu_ll": _nonneg("", "friction large-large"),
    "mu_sl": _nonneg("", "friction small-large"),
    "mu_sw": _nonneg("", "friction small-wall (drum wall and end walls)"),
    "mu_lw": _nonneg("", "friction large-wall (drum wall and end walls)"),
}
#: The rotating drum (Annex A; recipe decks/recipes.py drum).
_DRUM_SPECS: dict[str, Spec] = {
    "drum_radius": _pos("m", "drum radius R (axis along z through x = y = 0)", "length"),
    "drum_length": Spec("length", "m", "drum length l between the flat end walls (z = 0..l), "
                        "at least 4 r_large (recipe rule)", 0.0, True),
    "fill_fraction": Spec("float", "", "fraction of the drum volume the settled packing fills "
                          "(the paper: 0.2-0.5)", 0.0, True, 0.6, False,
                          rule="granflow's limit: above 0.6 the loose pour does not fit in "
                          "the drum before it settles"),
    "rotation_rate": _pos("rev/s", "drum rotation rate f (Omega = 2 pi f), about +z"),
    "t_pour": _pos("s", "simulated time each poured batch falls before the next one", "time"),
    "drum_wall": Spec("choice", "", "the drum wall: smooth (Annex A's flat wall with friction "
                      "mu_sw, mu_lw; the bed slips on it) or rough (one layer of small grains "
                      "glued on the cylinder, turning with it); the end walls stay smooth",
                      choices=("smooth", "rough")),
    "start_from": Spec("path", "", "a drum run's settled state (settled.data, written after "
                       "the settle phase): the run skips filling and settling"),
}
for _key, _spec in {**_SPECIES_SPECS, **_DRUM_SPECS}.items():
    SPECS.setdefault(_key, _spec)
#: The pair validation (experiment binary-pairs, validation/pairs.py).
SPECS.setdefault("pair", Spec("choice", "", "binary-pairs: the colliding pair (S small, L large, "
                              "W the wall)", choices=tuple(contact.PAIR_NAMES.values())))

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
    "dt_requested": "s", "insert_every": "steps", "t_inflow_start": "s",
    "lammps_pair_style": "", "lammps_pair_style_why": "",
}


@dataclass(frozen=True)
class RecipeInfo:
    """What a recipe (decks/recipes.py) builds: its template, dimension and the keys its
    recipe and template read without a default (``m|density``: one of the two)."""

    template: str
    dimension: int
    required: tuple[str, ...]


_CONTACT = ("d", "kn", "m|density")
#: Every recipe, with its template: an experiment file names one of these pairs.
RECIPE_INFO: dict[str, RecipeInfo] = {
    "binary_collision": RecipeInfo("axis_grains", 3, (*_CONTACT, "v0")),
    "newton_column": RecipeInfo("axis_grains", 3, (*_CONTACT, "v0", "N")),
    "bench_box": RecipeInfo("bench_box", 3, (*_CONTACT, "g", "L", "W", "N", "seed")),
    "ssh_periodic": RecipeInfo("ssh_periodic", 3,
                               (*_CONTACT, "phi", "W", "L", "N", "t_end", "seed")),
    "ssh_open": RecipeInfo("ssh_open", 3, (*_CONTACT, "theta", "W", "L", "H", "Q", "v_jet",
                                           "jet_length", "jet_height", "t_end", "seed")),
    "supported_periodic": RecipeInfo("supported_periodic", 2,
                                     (*_CONTACT, "g", "L", "h0", "v0", "t_end")),
    "avalanche": RecipeInfo("avalanche", 2, (*_CONTACT, "g", "drop_height", "N", "phi", "L",
                                             "v_stop", "t_end")),
    "supported_open": RecipeInfo("supported_open", 2, (*_CONTACT, "g", "L", "h0", "v0", "t_end")),
    "binary_pairs": RecipeInfo("binary_pairs", 3, ("r_small", "r_large", "density", "r0", "k0",
                                                   "gamma0", "gamma_t", "mu_ss", "mu_ll", "mu_sl",
                                                   "mu_sw", "mu_lw", "v0", "pair")),
    "drum": RecipeInfo("drum", 3, ("r_small", "r_large", "density", "r0", "k0", "gamma0",
                                   "gamma_t", "mu_ss", "mu_ll", "mu_sl", "mu_sw", "mu_lw",
                                   "drum_radius", "drum_length", "fill_fraction",
                                   "rotation_rate", "t_settle", "t_end", "seed")),
}

#: An experiment's name (its file's stem): it is written into the engine deck, and LAMMPS
#: and LIGGGHTS execute ``shell`` lines, expand ``$x`` and continue lines on ``&``.
NAME_RULE = re.compile(r"[A-Za-z0-9][A-Za-z0-9_.-]{0,63}")
#: A template or recipe name in [experiment].
WORD_RULE = re.compile(r"[a-z0-9_]+")
#: A ``--set`` key.
KEY_RULE = re.compile(r"[A-Za-z_][A-Za-z0-9_]*")
#: The tables and [experiment] fields an experiment file may have.
FILE_TABLES = ("experiment", "parameters", "limits")
EXPERIMENT_FIELDS = ("description", "section", "template", "recipe", "dimension", "optional")
#: Largest experiment file read (they are a few kB).
MAX_FILE_BYTES = 1 << 20


def list_experiments() -> list[str]:
    return sorted(p.stem for p in EXPERIMENTS_DIR.glob("*.toml"))


def _control(text: str) -> bool:
    """Whether ``text`` holds a control or line/paragraph-separator character."""
    return any(unicodedata.category(c) in ("Cc", "Cf", "Zl", "Zp") for c in text)


def show_path(path: Path | str) -> str:
    """A path as it may appear in a one-line message (quoted when it holds odd characters)."""
    text = str(path)
    return text if text.isprintable() and text.strip() == text else repr(text)


def check_name(name: Any, what: str = "experiment name") -> str:
    """Rule: an experiment name matches ``^[A-Za-z0-9][A-Za-z0-9_.-]{0,63}$``.

    It reaches the engine deck; no space, newline, ``&``, ``$``, ``{``, ``#``, ``;`` or
    quote can, because the engines run ``shell`` lines and expand variables.
    """
    if not isinstance(name, str) or not NAME_RULE.fullmatch(name):
        raise ParameterError(
            f"{what} {name!r}: must be 1-64 letters, digits, '_', '.' or '-', starting with a "
            "letter or digit (the name is written into the engine deck)")
    return name


def _read_toml(path: Path, what: str = "experiment file") -> dict[str, Any]:
    """A TOML file as a dict; each way it can be unreadable is one ParameterError line."""
    shown = show_path(path)
    if path.is_dir():
        raise ParameterError(f"{shown}: is a directory, not an {what}")
    if not path.is_file():
        raise ParameterError(f"{what} {shown} does not exist")
    try:
        with path.open("rb") as fh:
            raw = fh.read(MAX_FILE_BYTES + 1)
    except OSError as exc:
        raise ParameterError(f"{shown}: cannot be read ({exc.strerror or exc})") from None
    if len(raw) > MAX_FILE_BYTES:
        raise ParameterError(f"{shown}: larger than {MAX_FILE_BYTES >> 20} MiB; an {what} is "
                             "a few kB of TOML")
    try:
        text = raw.decode("utf-8")
    except UnicodeDecodeError as exc:
        raise ParameterError(f"{shown}: not UTF-8 text (byte 0x{raw[exc.start]:02x} at offset "
                             f"{exc.start})") from None
    try:
        return tomllib.loads(text)
    except tomllib.TOMLDecodeError as exc:
        msg = " ".join(str(exc).split())
        raise ParameterError(f"{shown}: not valid TOML: {msg}") from None


def _is_number(x: Any) -> bool:
    return isinstance(x, (int, float)) and not isinstance(x, bool)


def _check_file(path: Path, data: dict[str, Any]) -> tuple[dict, dict, dict]:
    """The structure of an experiment file: its tables, fields and value types."""
    f = show_path(path.name)
    unknown = [k for k in data if k not in FILE_TABLES]
    if unknown:
        raise ParameterError(f"{f}: unknown table or key {unknown[0]!r}; an experiment file has "
                             f"{', '.join(f'[{t}]' for t in FILE_TABLES)}")
    for table in ("experiment", "parameters"):
        if table not in data:
            raise ParameterError(f"{f}: no [{table}] table")
    for table in FILE_TABLES:
        if table in data and not isinstance(data[table], dict):
            raise ParameterError(f"{f}: {table} = {data[table]!r}: must be a table [{table}]")
    meta, defaults, limits = data["experiment"], data["parameters"], data.get("limits", {})
    for key, value in meta.items():
        if key not in EXPERIMENT_FIELDS:
            raise ParameterError(f"{f}: unknown field {key!r} in [experiment]; known: "
                                 f"{', '.join(EXPERIMENT_FIELDS)}")
        if key in ("description", "section", "template", "recipe") and (
                not isinstance(value, str) or _control(value)):
            raise ParameterError(f"{f}: [experiment] {key} = {value!r}: must be one line of text")
    optional = meta.get("optional", [])
    if not isinstance(optional, list) or not all(isinstance(k, str) for k in optional):
        raise ParameterError(f"{f}: [experiment] optional = {optional!r}: must be a list of keys")
    for key in [*defaults, *optional]:
        if key not in SPECS:
            raise ParameterError(f"{f}: unknown key {key!r} in [parameters] or optional")
    for key, value in defaults.items():
        if isinstance(value, str):
            if _control(value):
                raise ParameterError(f"{f}: [parameters] {key} = {value!r}: control characters "
                                     "are not allowed")
        elif not isinstance(value, (bool, int, float)):
            raise ParameterError(f"{f}: [parameters] {key} = {value!r}: must be a number, a "
                                 f"string or a boolean, not a {type(value).__name__}")
    for key, lim in limits.items():
        if key not in SPECS or SPECS[key].kind in ("choice", "bool"):
            raise ParameterError(f"{f}: [limits] {key!r}: not a numeric key")
        if (not isinstance(lim, dict) or not lim or set(lim) - {"min", "max"}
                or not all(_is_number(v) and math.isfinite(v) for v in lim.values())):
            raise ParameterError(f"{f}: [limits] {key} = {lim!r}: must be a table "
                                 "{min = NUMBER, max = NUMBER} (either or both)")
        if "min" in lim and "max" in lim and lim["min"] > lim["max"]:
            raise ParameterError(f"{f}: [limits] {key}: min = {lim['min']} > max = {lim['max']}")
    return meta, defaults, limits


def load_experiment(name_or_path: str | Path, *, name: str | None = None) -> Experiment:
    """Read an experiment by name (``decks/experiments/NAME.toml``) or by file path.

    ``name``: the experiment's name when it is not the file's stem (a run directory's copy
    ``experiment.toml``); it then sets the default recipe and passes the same name rule.

    Rules (each broken one is a ``FILE: rule`` line): a path ends in ``.toml`` and is a
    readable UTF-8 TOML file; its stem is the experiment name (:func:`check_name`); it has
    [experiment] and [parameters] tables and maybe [limits] (``KEY = {min, max}``, numbers);
    ``recipe`` and ``template`` are words (``^[a-z0-9_]+$``) naming a recipe of
    :data:`RECIPE_INFO` and its template; ``dimension`` is that recipe's (2 or 3).
    """
    if isinstance(name_or_path, str) and not name_or_path.endswith(".toml"):
        check_name(name_or_path, "experiment")
        path = EXPERIMENTS_DIR / f"{name_or_path}.toml"
        if not path.is_file():
            raise ParameterError(
                f"unknown experiment '{name_or_path}'; known: {', '.join(list_experiments())}"
            )
    elif isinstance(name_or_path, (str, Path)):
        path = Path(name_or_path)
        if path.suffix != ".toml":
            raise ParameterError(f"{show_path(path)}: an experiment file name ends in .toml")
    else:
        raise ParameterError(f"experiment {name_or_path!r}: give a name or a .toml path")
    stem = check_name(path.stem if name is None else name, f"{show_path(path)}: experiment name")
    meta, defaults, limits = _check_file(path, _read_toml(path))
    f = path.name
    recipe = meta.get("recipe", stem.replace("-", "_"))
    if not WORD_RULE.fullmatch(recipe):
        raise ParameterError(f"{f}: recipe = {recipe!r}: must match ^[a-z0-9_]+$")
    if recipe not in RECIPE_INFO:
        raise ParameterError(f"{f}: no recipe {recipe!r} (give recipe = one of "
                             f"{', '.join(RECIPE_INFO)})")
    info = RECIPE_INFO[recipe]
    template = meta.get("template", info.template)
    if not WORD_RULE.fullmatch(template):
        raise ParameterError(f"{f}: template = {template!r}: must match ^[a-z0-9_]+$")
    if template != info.template:
        known = sorted(i.template for i in RECIPE_INFO.values())
        what = "goes with" if template in known else "is not a template; known: " + \
            ", ".join(dict.fromkeys(known)) + ";"
        raise ParameterError(f"{f}: template = {template!r} {what} recipe {recipe!r} needs "
                             f"template {info.template!r}")
    dimension = meta.get("dimension", info.dimension)
    if not (isinstance(dimension, int) and not isinstance(dimension, bool)
            and dimension in (2, 3)):
        raise ParameterError(f"{f}: dimension = {dimension!r}: must be 2 or 3")
    if dimension != info.dimension:
        raise ParameterError(f"{f}: dimension = {dimension}: recipe {recipe!r} builds a "
                             f"{info.dimension}D deck")
    return Experiment(
        name=stem,
        description=meta.get("description", ""),
        template=template,
        recipe=recipe,
        section=meta.get("section", ""),
        dimension=dimension,
        defaults=dict(defaults),
        limits={k: dict(v) for k, v in limits.items()},
        path=path,
        optional=tuple(meta.get("optional", ())),
    )


# --- values as written -------------------------------------------------------------------

#: A plain decimal number: no nan/inf, no '_', no hex, no trailing text.
_NUM = r"[+-]?(?:\d+(?:\.\d*)?|\.\d+)(?:[eE][+-]?\d+)?"
_NUMBER = re.compile(rf" *({_NUM}) *")
_INTEGER = re.compile(r" *([+-]?\d+) *")
_QUANTITY = re.compile(rf" *({_NUM}) *([^\s\d.+-][^\s]*) *")
_TC_FRACTION = re.compile(rf" *t_?c */ *({_NUM}) *")
_MICRO = ("u", "\u00b5", "\u03bc")  # u, micro sign, Greek mu
LENGTH_UNITS = {"m": 1.0, "cm": 1e-2, "mm": 1e-3, **{f"{u}m": 1e-6 for u in _MICRO}}
TIME_UNITS = {"s": 1.0, "ms": 1e-3, **{f"{u}s": 1e-6 for u in _MICRO}, "ns": 1e-9}
FORMS = {
    "length": "a number in m (0.008), or with a unit: '8 mm', '0.8 cm', '8e-3 m', '5 um', "
              "or grain diameters: '5d'",
    "time": "a number in s (2e-7), or with a unit: '2e-7 s', '0.2 us', '0.2 µs', '3 ms', '5 ns'",
    "timestep": "a number in s (2e-7), or with a unit: '2e-7 s', '0.2 us', '3 ms', "
                "or a fraction of the collision time: 'tc/50'",
}


def _read_value(raw: str) -> Any:
    """A ``--set`` value: true/false, a plain decimal (int or float), a quoted TOML string,
    else the text itself (``5d``, ``tc/50``, ``coulomb``; checked by :func:`resolve`)."""
    if raw in ("true", "false"):
        return raw == "true"
    try:
        if _INTEGER.fullmatch(raw):
            return int(raw)
        if _NUMBER.fullmatch(raw):
            return float(raw)
    except ValueError:  # an integer of thousands of digits: resolve refuses the text
        return raw
    if len(raw) >= 2 and raw[0] == raw[-1] and raw[0] in "'\"":
        try:
            value = tomllib.loads(f"v = {raw}")["v"]
        except tomllib.TOMLDecodeError:
            return raw
        return value if isinstance(value, str) else raw
    return raw


def parse_assignment(text: str) -> tuple[str, Any]:
    """``key=value`` from the command line.

    Rules: no control characters (newline, CR, NUL, tab, ...) anywhere; the key matches
    ``^[A-Za-z_][A-Za-z0-9_]*$``; the value is not empty. The value is read by
    :func:`_read_value` (no TOML oddities: ``1_000``, ``0x10``, ``nan`` stay text).
    """
    if not isinstance(text, str):
        raise ParameterError(f"--set {text!r}: expected key=value text")
    if _control(text):
        raise ParameterError(f"--set {text!r}: control characters (newline, CR, NUL, tab, ...) "
                             "are not allowed in a key or value")
    if "=" not in text:
        raise ParameterError(f"--set {text!r}: expected key=value")
    key, raw = (s.strip(" ") for s in text.split("=", 1))
    if not KEY_RULE.fullmatch(key):
        raise ParameterError(f"--set {text!r}: the key {key!r} must match ^[A-Za-z_][A-Za-z0-9_]*$")
    if not raw:
        raise ParameterError(f"--set {text!r}: no value after '='")
    return key, _read_value(raw)


def parse_overrides(items: Sequence[str] | None) -> dict[str, Any]:
    """``--set`` items as a dict (each by :func:`parse_assignment`); a key given twice is
    refused, naming it (the last one would silently win)."""
    if isinstance(items, str):
        items = [items]
    out: dict[str, Any] = {}
    first: dict[str, str] = {}
    for item in items or []:
        key, value = parse_assignment(item)
        if key in out:
            raise ParameterError(f"--set {key}: given twice ({first[key]!r}, then {item!r}); "
                                 "give each key once")
        out[key], first[key] = value, item
    return out


def _fmt(x: float) -> str:
    return f"{x:.4g}"


def _fmt_bound(x: float, spec: Spec) -> str:
    return str(int(x)) if spec.kind == "int" else _fmt(x)


def _number(key: str, value: Any, spec: Spec | None = None, d: float | None = None) -> float:
    """One value as an SI float, by the grammar of its kind; never a bool, NaN or inf.

    ``length``, ``time`` and ``timestep`` kinds take a unit (:data:`LENGTH_UNITS`, ``d``,
    :data:`TIME_UNITS`); every magnitude lies in [1e-100, 1e100] or is 0.
    """
    kind = spec.kind if spec else "float"
    unit = spec.unit if spec and spec.unit else ""
    forms = FORMS.get(kind, f"a number{f' in {unit}' if unit else ''}" +
                      (" (degrees)" if kind == "angle" else ""))
    if isinstance(value, bool):
        raise ParameterError(f"{key} = {str(value).lower()}: a boolean is not a number; "
                             f"{key} must be {forms}")
    if isinstance(value, int):
        if abs(value) > MAX_MAGNITUDE:  # an int beyond float range: no float(), no str()
            digits = math.floor(math.log10(abs(value)))
            raise ParameterError(f"{key} = {'-' if value < 0 else ''}1e+{digits} (about): too "
                                 f"large; granflow takes magnitudes up to {MAX_MAGNITUDE:g}")
        x = float(value)
    elif isinstance(value, float):
        x = value
    elif isinstance(value, str):
        if _control(value):
            raise ParameterError(f"{key} = {value!r}: control characters are not allowed")
        plain = _NUMBER.fullmatch(value)
        quantity = None if plain else _QUANTITY.fullmatch(value)
        units = {"length": {**LENGTH_UNITS, "d": None}, "time": TIME_UNITS,
                 "timestep": TIME_UNITS}.get(kind, {})
        if plain:
            x = float(plain.group(1))
        elif quantity and quantity.group(2) in units:
            factor = units[quantity.group(2)]
            if factor is None:  # grain diameters
                if d is None:
                    raise ParameterError(f"{key} = {value!r}: lengths in d need the grain "
                                         "diameter d")
                factor = d
            x = float(quantity.group(1)) * factor
        else:
            raise ParameterError(f"{key} = {value!r}: must be {forms}")
    else:
        raise ParameterError(f"{key} = {value!r}: must be {forms}, not a {type(value).__name__}")
    if not math.isfinite(x):
        raise ParameterError(f"{key} = {value!r}: must be a finite number")
    if x != 0 and not 1 / MAX_MAGNITUDE <= abs(x) <= MAX_MAGNITUDE:
        shown_unit = f" {unit}" if isinstance(value, (int, float)) and unit else ""
        raise ParameterError(f"{key} = {value!r}{shown_unit}: "
                             f"magnitude outside [{1 / MAX_MAGNITUDE:g}, {MAX_MAGNITUDE:g}] "
                             "(granflow's limit: keeps every derived quantity a finite double)")
    return x


def _check_bounds(key: str, x: float, spec: Spec, shown: str, limits: Mapping[str, float]) -> None:
    unit = f" {spec.unit}" if spec.unit and _NUMBER.fullmatch(shown) else ""
    why = f" ({spec.rule})" if spec.rule else ""
    if not math.isfinite(x):
        raise ParameterError(f"{key} = {shown}: must be a finite number")
    head = f"{key} = {shown}{unit}: {key} must be"
    if spec.low is not None:
        if spec.low_open and x <= spec.low:
            raise ParameterError(f"{head} > {_fmt_bound(spec.low, spec)}")
        if not spec.low_open and x < spec.low:
            raise ParameterError(f"{head} >= {_fmt_bound(spec.low, spec)}")
    if spec.high is not None:
        if spec.high_open and x >= spec.high:
            raise ParameterError(f"{head} < {_fmt_bound(spec.high, spec)}{why}")
        if not spec.high_open and x > spec.high:
            raise ParameterError(f"{head} <= {_fmt_bound(spec.high, spec)}{why}")
    if "min" in limits and x < limits["min"]:
        raise ParameterError(f"{key} = {shown}: {key} must be >= {_fmt(limits['min'])} here")
    if "max" in limits and x > limits["max"]:
        raise ParameterError(f"{key} = {shown}: {key} must be <= {_fmt(limits['max'])} here")


def _existing_file(key: str, value: Any) -> str:
    """A ``path`` value: one line of text naming an existing regular file, made absolute
    (a run directory records where its input came from; the deck reads a copy)."""
    if not isinstance(value, str) or not value.strip() or _control(value):
        raise ParameterError(f"{key} = {value!r}: must be the path of a file, one line of text")
    path = Path(value).expanduser()
    if not path.is_file():
        raise ParameterError(f"{key} = {show_path(value)}: no such file")
    return str(path.resolve())


def _convert(key: str, value: Any, d: float | None, limits: Mapping[str, float]) -> Any:
    """One value to SI, checked against its spec. ``dt`` is handled in :func:`resolve`.

    Rules: a choice is one of its strings; a bool is true/false; a number is never a bool;
    an int is a whole number; a length other than d is at most MAX_LENGTH_D grain diameters.
    """
    spec = SPECS[key]
    if spec.kind == "path":
        return _existing_file(key, value)
    if spec.kind == "choice":
        if not isinstance(value, str) or value not in spec.choices:
            raise ParameterError(f"{key} = {value!r}: must be one of {', '.join(spec.choices)}")
        return value
    if spec.kind == "bool":
        if not isinstance(value, bool):
            raise ParameterError(f"{key} = {value!r}: must be true or false")
        return value
    shown = str(value) if not isinstance(value, str) else value.strip(" ")
    if spec.kind == "int":
        if isinstance(value, str) and not _control(value) and _NUMBER.fullmatch(value) is None:
            raise ParameterError(f"{key} = {value!r}: must be an integer")
        x = _number(key, value, spec, d)
        if x != int(x):
            raise ParameterError(f"{key} = {value!r}: must be an integer")
        _check_bounds(key, x, spec, shown, limits)
        return int(x)
    x = _number(key, value, spec, d)
    _check_bounds(key, x, spec, shown, limits)
    if spec.kind == "length" and key != "d" and d is not None and x > MAX_LENGTH_D * d:
        raise ParameterError(f"{key} = {shown}: {x / d:.3g} d; at most {MAX_LENGTH_D:g} grain "
                             "diameters (granflow's limit: the engines bin the box in cells "
                             "of ~d/2)")
    return x


def _is_prime(n: int) -> bool:
    if n < 2:
        return False
    if n % 2 == 0:
        return n == 2
    return all(n % k for k in range(3, math.isqrt(n) + 1, 2))


def _next_prime(n: int) -> int:
    while not _is_prime(n):
        n += 1
    return n


@functools.cache
def liggghts_seed_templates() -> frozenset[str]:
    """Templates whose LIGGGHTS deck hands ``seed`` to the engine (displace_atoms random,
    insertion fixes): LIGGGHTS refuses any seed there but a prime > 10000."""
    return frozenset(t.name.split(".")[0] for t in (TEMPLATES_DIR / "liggghts").glob("*.in.j2")
                     if re.search(r"\{\{\s*seed\b", t.read_text()))


def _check_required(exp: Experiment, merged: Mapping[str, Any]) -> None:
    info = RECIPE_INFO.get(exp.recipe)
    for key in info.required if info else ():
        alternatives = key.split("|")
        if not any(k in merged for k in alternatives):
            what = " or ".join(alternatives)
            raise ParameterError(f"{show_path(exp.path.name)}: experiment {exp.name} (recipe "
                                 f"{exp.recipe}) needs {what} ({SPECS[alternatives[0]].doc}); "
                                 "add it to [parameters]")


def resolve(
    experiment: str | Path | Experiment,
    overrides: Mapping[str, Any] | None = None,
    *,
    engine: str = "lammps",
) -> Params:
    """Merge an experiment's defaults with overrides, validate, and derive.

    Raises :class:`ParameterError` on the first broken rule, before anything is written; a
    broken default names its file.
    """
    exp = experiment if isinstance(experiment, Experiment) else load_experiment(experiment)
    overrides = dict(overrides or {})
    allowed = set(exp.keys)
    for key in overrides:
        if key not in allowed:
            known = ", ".join(exp.keys)
            raise ParameterError(f"unknown key {key!r} for experiment {exp.name}; known: {known}")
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
    _check_required(exp, merged)
    given = {k: str(v) for k, v in merged.items()}

    values: dict[str, Any] = {}
    order = ["d"] * ("d" in merged) + [k for k in merged if k not in ("d", "dt")]
    for key in order:
        try:
            values[key] = _convert(key, merged[key], values.get("d"), exp.limits.get(key, {}))
        except ParameterError as exc:
            if key in overrides:
                raise
            raise ParameterError(f"{show_path(exp.path.name)}: {exc}") from None
    d = values.get("d")
    for key in AT_LEAST_ONE_GRAIN:
        if key in values and d is not None and values[key] < d:
            raise ParameterError(
                f"{key} = {given[key]} = {values[key] / d:.3g}d is below one grain diameter"
            )
    if values.get("dump_format") == "binary" and not get_engine(engine).binary_dump_names_columns:
        raise ParameterError(
            f"dump_format = 'binary': {get_engine(engine).label} binary dumps carry no column "
            f"names, so the analyses cannot read them; use dump_format = 'text' with engine "
            f"{engine}")
    seed = values.get("seed")
    if (engine == "liggghts" and seed is not None and exp.template in liggghts_seed_templates()
            and not (seed > LIGGGHTS_MIN_SEED and _is_prime(seed))):
        raise ParameterError(
            f"seed = {given['seed']}: LIGGGHTS's random generators need a prime > "
            f"{LIGGGHTS_MIN_SEED} (it refuses others at run time); e.g. "
            f"{_next_prime(max(seed, LIGGGHTS_MIN_SEED + 1))}")
    if "inertia" in values and engine != "lammps":
        raise ParameterError(
            f"inertia = {given['inertia']}: a moment of inertia other than the solid sphere's "
            "needs LAMMPS (fix rigid with a point companion per grain, docs/engines.md); "
            f"{get_engine(engine).label} integrates grains with nve/sphere only here")
    if "dt" in merged and merged["dt"] is None:  # None would read as "not given"
        _number("dt", None, SPECS["dt"])
    derived = _derive(exp, values, merged.get("dt"), engine, given)
    return Params(exp, values, derived, given, overrides)


#: Inputs of the contact quantities: an overflowing derived value blames the most extreme.
_CONTACT_INPUTS = ("kn", "m", "density", "d", "gamma_n", "e_n", "g", "kt", "gamma_t", "Q", "v0")
#: Derived quantities that must be finite and > 0.
_POSITIVE = ("m", "m_eff", "m_eff_wall", "gamma_c", "t_c", "t_c_wall", "dt", "dt_over_tc",
             "sound_speed", "e_n", "e_n_wall")


def _overflow(name: str, x: float, v: Mapping[str, Any],
              given: Mapping[str, str]) -> ParameterError:
    """The error for a derived quantity out of floating-point range, naming the input with
    the most extreme magnitude (the likely cause)."""
    keys = [k for k in _CONTACT_INPUTS if _is_number(v.get(k)) and v[k] != 0]
    key = max(keys, key=lambda k: abs(math.log10(abs(v[k]))), default="kn")
    numeric = _NUMBER.fullmatch(given.get(key, ""))
    unit = f" {SPECS[key].unit}" if SPECS[key].unit and numeric else ""
    inputs = ", ".join(f"{k} = {given[k]}" for k in keys if k != key)
    return ParameterError(
        f"{key} = {given.get(key, '?')}{unit}: the derived {name} = {x:.4g} is not a finite "
        f"positive number (floating-point over/underflow with {inputs}); give {key} a "
        "physical value")


def _derive(exp: Experiment, v: dict[str, Any], dt_raw: Any, engine: str,
            given: Mapping[str, str] | None = None) -> dict[str, float]:
    """Derived contact quantities, with the rules that involve several keys.

    Every derived quantity must be finite (and those of :data:`_POSITIVE` > 0): one that
    over- or underflows is refused, naming the input most likely at fault.
    """
    given = given if given is not None else {k: str(x) for k, x in v.items()}
    out: dict[str, float] = {}
    if "k0" in v and "r_small" in v:  # a binary mixture (Annex A): per-pair contacts
        from .species import DEFAULT_DT, derive_species

        try:
            out = derive_species(v)
        except contact.OverdampedPair as exc:  # names the pair and its critical damping
            raise ParameterError(f"{exc}; lower gamma0 or raise k0") from None
        except ValueError as exc:  # a species or drum rule, one line naming the key
            raise ParameterError(str(exc)) from None
        dt = _dt(DEFAULT_DT if dt_raw is None else dt_raw, out["t_c"])
        if dt > out["t_c"] / MAX_DT_FRACTION:
            raise ParameterError(f"dt = {dt:.3g} s exceeds t_c/{MAX_DT_FRACTION:g} = "
                                 f"{out['t_c'] / MAX_DT_FRACTION:.3g} s of the shortest pair")
        out.update(dt=dt, dt_over_tc=dt / out["t_c"])
        if exp.recipe == "drum":  # grain counts, schedule, the settled state it starts from
            from .drum_geometry import drum_derived

            try:
                out.update(drum_derived(v, dt, engine))
            except ValueError as exc:
                raise ParameterError(str(exc)) from None
        _species_engine_rules(out, v, engine)
        for name, x in out.items():
            if isinstance(x, float) and (not math.isfinite(x) or (name in _POSITIVE and x <= 0)):
                raise _overflow(name, x, v, given)
        return out
    if "kn" not in v or "d" not in v:
        return out

    def ok(name: str, x: float) -> float:
        if not math.isfinite(x) or (name in _POSITIVE and x <= 0):
            raise _overflow(name, x, v, given)
        return x

    try:
        _derive_into(out, exp, v, dt_raw, engine, ok)
    except ParameterError:
        raise
    except (ArithmeticError, ValueError) as exc:  # a safety net: the checks come first
        raise _overflow(f"contact quantities ({exc})", math.nan, v, given) from None
    for name, x in out.items():
        if isinstance(x, float):
            ok(name, x)
    return out


#: Why LAMMPS decks of two species use ``pair_style granular`` (recorded in params.json).
SPECIES_PAIR_STYLE_WHY = ("per-type-pair coefficients: gran/hooke takes one k_n, gamma_n, "
                          "gamma_t, mu for every pair, so granular with one pair_coeff per pair")


def _species_engine_rules(out: dict[str, Any], v: Mapping[str, Any], engine: str) -> None:
    """Two species: the LAMMPS pair style (always ``granular``, recorded with the reason)
    and its rule that γ_t > 0 needs γ_n > 0 (LAMMPS gives γ_t as a multiple of γ_n)."""
    out.update(lammps_pair_style="granular", lammps_pair_style_why=SPECIES_PAIR_STYLE_WHY)
    if engine == "lammps" and v.get("gamma_t", 0.0) > 0 and v.get("gamma0") == 0:
        raise ParameterError(
            f"gamma_t = {_fmt(v['gamma_t'])} kg/s with gamma0 = 0: LAMMPS sets tangential "
            "damping as a multiple of gamma_n, so gamma_t > 0 needs gamma0 > 0 (or run LIGGGHTS)")


def _dt(dt_raw: Any, t_c: float) -> float:
    """The time step: seconds, a time with a unit, or ``tc/N`` (N a finite number > 0)."""
    if dt_raw is None:
        dt_raw = f"tc/{DEFAULT_DT_FRACTION:g}"
    text = isinstance(dt_raw, str) and not _control(dt_raw)
    match = _TC_FRACTION.fullmatch(dt_raw) if text else None
    if match:
        frac = float(match.group(1))
        if not (math.isfinite(frac) and frac > 0):
            raise ParameterError(f"dt = {dt_raw!r}: the divisor of tc must be > 0 and finite")
        if not frac <= MAX_MAGNITUDE:
            raise ParameterError(f"dt = {dt_raw!r}: the divisor of tc must be <= {MAX_MAGNITUDE:g}")
        return t_c / frac
    dt = _number("dt", dt_raw, SPECS["dt"])
    if dt <= 0:
        raise ParameterError(f"dt = {dt_raw} s: dt must be > 0")
    return dt


def _derive_into(out: dict[str, float], exp: Experiment, v: dict[str, Any], dt_raw: Any,
                 engine: str, ok: Any) -> None:
    d, kn = v["d"], v["kn"]
    if "m" in v:
        m = v["m"]
    elif exp.dimension == 2:
        m = contact.disc_mass(d, v["density"])
    else:
        m = contact.sphere_mass(d, v["density"])
    ok("m", m)
    m_eff, m_wall = ok("m_eff", contact.effective_mass(m, m)), contact.effective_mass(m)
    ok("kn/m_eff", kn / m_eff)
    gamma_c = ok("gamma_c", contact.critical_damping(kn, m_eff))
    if "e_n" in v:
        gamma_n = ok("gamma_n", contact.damping_for_restitution(kn, v["e_n"], m_eff))
    else:
        gamma_n = v.get("gamma_n", 0.0)
        if gamma_n >= gamma_c:
            raise ParameterError(
                f"gamma_n = {_fmt(gamma_n)} kg/s makes the contact overdamped: it must be < "
                f"2 sqrt(kn m_eff) = {_fmt(gamma_c)} kg/s (no rebound, no wave)"
            )
    t_c = ok("t_c", contact.collision_time(kn, gamma_n, m_eff))
    # A grain on a wall (m_eff = m) is less damped than a pair, so it is never overdamped here.
    t_c_wall = contact.collision_time(kn, gamma_n, m_wall)
    out.update(
        m=m, m_eff=m_eff, m_eff_wall=m_wall, gamma_n=gamma_n, gamma_c=gamma_c, t_c=t_c,
        e_n=contact.restitution(kn, gamma_n, m_eff),
        t_c_wall=t_c_wall, e_n_wall=contact.restitution(kn, gamma_n, m_wall),
        sound_speed=contact.sound_speed(d, kn, m),
        deformation_d=m * v.get("g", 9.81) / kn / d,
    )
    dt = ok("dt", _dt(dt_raw, t_c))
    if dt > t_c / MAX_DT_FRACTION:
        raise ParameterError(
            f"dt = {dt:.3g} s exceeds t_c/{MAX_DT_FRACTION:g} = {t_c / MAX_DT_FRACTION:.3g} s"
        )
    if "Q" in v:
        # The inflow inserts one grain every M steps: dt is lowered (by < 1/M) so that the
        # scheduled rate 1/(M dt) is exactly Q in both engines.
        per_grain = 1.0 / (v["Q"] * dt) if v["Q"] * dt > 0 else math.inf
        if not per_grain <= MAX_INT:
            raise ParameterError(
                f"Q = {v['Q']:.4g} 1/s with dt = {dt:.4g} s: one grain every {per_grain:.3g} "
                f"steps; the engines' insertion interval is a 32-bit int (at most {MAX_INT} "
                "steps): raise Q")
        every = math.ceil(per_grain * (1 - 1e-12))
        out.update(dt_requested=dt, insert_every=every)
        dt = ok("dt", 1.0 / (v["Q"] * every))
        if "heap_angle" in v:  # a pre-built heap settles first; the inflow starts after it
            settle = max(1, math.ceil(v.get("t_settle", HEAP_SETTLE_S) / dt - 1e-9))
            out["t_inflow_start"] = settle * dt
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


# --- the run plan a recipe hands the templates -------------------------------------------

#: Integers of a recipe's plan and their least value; each must also be <= MAX_INT (the
#: engines read them as 32-bit ints) and, for the step counts, the run fits ``run N``.
PLAN_INTEGERS: dict[str, int] = {
    "steps": 1, "settle_steps": 0, "timed_steps": 1, "flow_steps": 1, "inflow_steps": 0,
    "dump_every": 1, "thermo_every": 1, "restart_every": 0, "series_every": 1,
    "insert_every": 1, "check_every": 1, "n_checks": 1, "n_insert": 1, "outlet_every": 1,
    "natoms": 1, "n_flow": 1, "n_col": 1, "n_atom_types": 1,
}
#: The inputs that set each plan integer (for the error message).
PLAN_INPUTS = {
    "steps": "t_end (and t_settle) or dt", "settle_steps": "t_settle or dt",
    "timed_steps": "t_end or dt", "flow_steps": "t_end or dt", "inflow_steps": "t_inflow or dt",
    "dump_every": "dump_dt or dump_every", "thermo_every": "thermo_every",
    "restart_every": "restart_every", "series_every": "series_dt",
    "insert_every": "Q or v0", "check_every": "stop_check_dt", "n_checks": "t_end",
    "n_insert": "t_end, t_inflow or Q", "natoms": "N, L or W", "n_flow": "N, L, W or h0",
}


def check_plan(plan: Mapping[str, Any], p: Params) -> None:
    """Rules on a recipe's plan before any template sees it (the recipes call it).

    Every integer of :data:`PLAN_INTEGERS` is an int (not a bool) within
    [least, 2^31 - 1] (LAMMPS and LIGGGHTS read 32-bit ints, ``run N`` included); the
    lattice counts are ints; the box is finite and holds at most MAX_BOX_CELLS cells of d^3
    (the engines bin it for the neighbour search); the grains a deck creates are at most
    MAX_GRAINS.
    """
    name = p.experiment.name
    for key, least in PLAN_INTEGERS.items():
        if key not in plan:
            continue
        x = plan[key]
        if isinstance(x, bool) or not isinstance(x, int):
            raise ParameterError(f"experiment {name}: the plan's {key} = {x!r} is not an integer "
                                 f"(set by {PLAN_INPUTS.get(key, 'the recipe')})")
        if not least <= x <= MAX_INT:
            raise ParameterError(
                f"experiment {name}: {key} = {x:.4g} (set by {PLAN_INPUTS.get(key, 'the recipe')}) "
                f"must be in {least}..{MAX_INT}: LAMMPS and LIGGGHTS read it as a 32-bit int")
    for n in plan.get("lattice", ()):
        if isinstance(n, bool) or not isinstance(n, int) or not 1 <= n <= MAX_GRAINS:
            raise ParameterError(f"experiment {name}: lattice {plan['lattice']}: each count must "
                                 f"be an integer in 1..{MAX_GRAINS}")
    for key in ("natoms", "n_flow"):
        if key in plan and plan[key] > MAX_GRAINS:
            raise ParameterError(f"experiment {name}: {plan[key]:.4g} grains (set by "
                                 f"{PLAN_INPUTS[key]}); at most {MAX_GRAINS:g} ({GRAINS_RULE})")
    box = plan.get("box")
    if box is not None:
        if not all(_is_number(b) and math.isfinite(b) for b in box):
            raise ParameterError(f"experiment {name}: the box {box} is not finite")
        x0, x1, y0, y1, z0, z1 = box
        cells = (x1 - x0) * (y1 - y0) * (z1 - z0) / p["d"] ** 3
        if not cells <= MAX_BOX_CELLS:
            unit = "d^2 (2D)" if p.experiment.dimension == 2 else "d^3"
            raise ParameterError(
                f"experiment {name}: the simulation box is {cells:.3g} {unit}; at most "
                f"{MAX_BOX_CELLS:g} (granflow's limit: both engines bin the whole box for the "
                "neighbour search, ~50 bytes per d^3); shorten L, W, H, drop_height or raise phi")
