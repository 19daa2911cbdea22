"""Per-experiment geometry and run length: what a deck needs beyond the parameters.

One pure function per template, ``Params -> dict`` merged into the template context.
Templates hold the engine syntax; these functions hold the arithmetic (where grains start,
how many steps cover the event), so both engines get the same numbers.

Every count is bounded before anything is allocated: steps and intervals fit the engines'
32-bit ints (:func:`_steps`, :func:`_every`), grains written into the deck one by one are at
most ``MAX_LISTED_GRAINS`` and grains in a run at most ``MAX_GRAINS`` (:func:`_grains`); each
recipe's plan then passes :func:`decks.params.check_plan` (the ``RECIPES`` entries call it).
"""

from __future__ import annotations

import functools
import math
from typing import Any, Callable

from granflow.core.rundir import CONTACT_FILE, SERIES_FILE

from .params import (GRAINS_RULE, HEAP_SETTLE_S, LISTED_RULE, MAX_GRAINS, MAX_INT,
                     MAX_LISTED_GRAINS, ParameterError, Params, _next_prime, check_plan)

Recipe = Callable[[Params], dict[str, Any]]


def _steps(t: float, dt: float, key: str = "t_end") -> int:
    """ceil(t/dt), at least 1. Rule: at most 2^31 - 1 (``run N`` takes a 32-bit int)."""
    ratio = t / dt
    if not ratio <= MAX_INT:
        raise ParameterError(
            f"{key} = {t:.4g} s with dt = {dt:.4g} s: {ratio:.3g} steps; LAMMPS and LIGGGHTS run "
            f"at most {MAX_INT} steps (run N takes a 32-bit int): lower {key} or raise dt")
    return max(1, math.ceil(ratio))


def _every(t: float, dt: float, key: str, unit: int = 1) -> int:
    """Steps between two events ``t`` apart, a multiple of ``unit`` (at least one unit).
    Rule: at most 2^31 - 1 (the engines read intervals as 32-bit ints)."""
    ratio = t / dt / unit
    if not (math.isfinite(ratio) and round(ratio) * unit <= MAX_INT):
        raise ParameterError(
            f"{key} = {t:.4g} s with dt = {dt:.4g} s: {t / dt:.3g} steps between two events; "
            f"the engines read intervals as 32-bit ints (at most {MAX_INT} steps): lower {key}")
    return max(1, round(ratio)) * unit


def _total(steps: int, what: str) -> int:
    """A run's total step count. Rule: at most 2^31 - 1 (``run N upto`` counts from 0)."""
    if steps > MAX_INT:
        raise ParameterError(f"{what}: {steps} steps in all; LAMMPS and LIGGGHTS run at most "
                             f"{MAX_INT} steps (run N takes a 32-bit int)")
    return steps


def _grains(n: float, what: str, *, listed: bool = True) -> None:
    """Refuse ``n`` grains before any list of them is made: written into the deck one by one
    (``listed``) at most MAX_LISTED_GRAINS, else at most MAX_GRAINS."""
    limit, rule = (MAX_LISTED_GRAINS, LISTED_RULE) if listed else (MAX_GRAINS, GRAINS_RULE)
    if not n <= limit:
        raise ParameterError(f"{what}: {n:.4g} grains; at most {limit:g} ({rule})")


def _need(p: Params, key: str, why: str) -> Any:
    """``p[key]`` for a key a variant needs (``why``); missing: a ParameterError."""
    if key not in p.values:
        raise ParameterError(f"experiment {p.experiment.name}: {why} needs {key}; give it "
                             "(--set or [parameters])")
    return p.values[key]


def binary_collision(p: Params) -> dict[str, Any]:
    """Two grains head-on (or one on a wall) along x at relative speed v0, no gravity.

    They start 0.1·v0·t_c apart, so contact begins after 0.1 t_c; the run lasts until
    0.6 t_c after the analytic end of contact, leaving a free flight to read e_n from.
    """
    d, v0, dt = p["d"], p["v0"], p["dt"]
    wall = p.values.get("partner", "grain") == "wall"
    t_c = p["t_c_wall"] if wall else p["t_c"]
    gap = 0.1 * v0 * t_c
    if wall:  # wall plane at x = 0, grain approaching from +x
        atoms = [(d / 2 + gap, -v0)]
    else:
        atoms = [(-(d + gap) / 2, v0 / 2), ((d + gap) / 2, -v0 / 2)]
    t_end = p.values.get("t_end", 1.7 * t_c)
    return {
        "atoms": atoms,
        "wall": wall,
        "box": (-10 * d, 10 * d, -2 * d, 2 * d, -2 * d, 2 * d),
        "steps": _steps(t_end, dt),
        "dump_every": p.values.get("dump_every", 1),
        "t_contact": t_c,
    }


def newton_column(p: Params) -> dict[str, Any]:
    """N touching grains on the x axis (centres at x = i·d), struck at x = 0 by one more.

    The run covers the pulse's travel to the far end, (N + 4)·d/c, with 25 % margin; the
    dump samples each grain-to-grain transit d/c about 40 times.
    """
    d, v0, dt, n = p["d"], p["v0"], p["dt"], p["N"]
    _grains(n + 1, f"N = {p.given['N']}")
    transit = d / p["sound_speed"]
    gap = 0.05 * v0 * transit
    t_end = p.values.get("t_end", gap / v0 + 1.25 * (n + 4) * transit)
    steps = _steps(t_end, dt)
    per_frame = transit / dt / 40  # the transit d/c sampled ~40 times
    if "dump_every" not in p.values and not per_frame <= MAX_INT:
        raise ParameterError(f"dt = {dt:.4g} s: the transit time d/c = {transit:.4g} s is "
                             f"{per_frame:.3g} steps a dump frame, more than the engines' 32-bit "
                             "interval: raise dt or give dump_every")
    dump_every = p.values.get("dump_every", max(1, round(per_frame)))
    atoms = [(-d - gap, v0)] + [(i * d, 0.0) for i in range(n)]
    return {
        "atoms": atoms,
        "wall": False,
        "box": (-3 * d, (n + 6) * d, -2 * d, 2 * d, -2 * d, 2 * d),
        "steps": steps,
        "dump_every": dump_every,
        "transit": transit,
    }


#: Lattice spacing of the benchmark block, in grain diameters (the gap lets grains settle).
BENCH_LATTICE = 1.05
#: Largest random displacement of a lattice site along each axis, as a fraction of the gap
#: a − d. It breaks the lattice's symmetry (unperturbed, every grain keeps its y for ever
#: and the block stays a stack of independent 2D planes); below 0.5 no two grains overlap.
BENCH_JITTER = 0.4
#: Empty height above the block, in grain diameters, so no grain reaches the box top.
BENCH_HEADROOM = 10.0


def bench_box(p: Params) -> dict[str, Any]:
    """A dense block of grains on a simple cubic lattice, for throughput (bench/run_bench.py).

    The cell is periodic along x (length L), with a flat base at z = 0 and flat side walls
    at y = 0 and y = W; gravity g is tilted by phi towards +x. The lattice spacing
    ``a = L / nx`` is the nearest to BENCH_LATTICE·d from above that repeats across the
    periodic length; ``ny`` rows fit between the side walls with the same clearance
    (a − d)/2 as between grains, centred; ``nz`` whole layers give the count nearest N.
    The lattice origin puts every site half a spacing inside the fill region, so no site
    lies on a region or box edge; each grain is then displaced at random (``seed``) by up
    to BENCH_JITTER·(a − d) along each axis, which leaves every gap open.

    The deck first lets the block collapse and settle for ``t_settle`` (``settle_steps``;
    0: no settling run) and writes the settled state to
    ``restart/restart.<settle_steps>.<engine>``, then runs ``t_end`` more
    (``timed_steps``); the benchmark times that last run only, resumed from the restart.
    """
    d, dt, L, W = p["d"], p["dt"], p["L"], p["W"]
    phi = math.radians(p.values.get("phi", 0.0))
    nx = max(1, math.floor(L / (BENCH_LATTICE * d) * (1 + 1e-12)))
    a = L / nx
    ny = math.floor(W / a * (1 + 1e-12))
    if ny < 1:
        raise ParameterError(f"W = {p.given['W']}: narrower than one lattice spacing ({a:.4g} m)")
    nz = max(1, round(p["N"] / (nx * ny)))
    _grains(nx * ny * nz, f"N = {p.given['N']}, L = {p.given['L']}, W = {p.given['W']}: the "
            f"lattice {nx} x {ny} x {nz}", listed=False)
    y0 = (W - (ny - 1) * a) / 2  # first row's centre
    height = nz * a
    t_settle = p.values.get("t_settle", 0.0)
    settle_steps = _steps(t_settle, dt, "t_settle") if t_settle > 0 else 0
    timed = _steps(p.values.get("t_end", 0.02), dt)
    steps = _total(settle_steps + timed, "t_settle + t_end")
    return {
        "wall": True,
        "box": (0.0, L, 0.0, W, 0.0, height + BENCH_HEADROOM * d),
        "spacing": a,
        "origin": (0.5, (y0 / a) % 1.0, 0.5),
        "fill": (0.0, L, y0 - a / 2, y0 + (ny - 0.5) * a, 0.0, height),
        "lattice": (nx, ny, nz),
        "jitter": BENCH_JITTER * (a - d),
        "natoms": nx * ny * nz,
        "gravity_vector": (math.sin(phi), 0.0, -math.cos(phi)),
        "settle_steps": settle_steps,
        "timed_steps": timed,
        "steps": steps,
        "dump_every": p.values.get("dump_every", steps),
        "thermo_every": p.values.get("thermo_every", max(1, timed // 20)),
    }

#: The dump columns of each template, written once here for both engines. ("wall", NAME)
#: stands for the contact force side wall NAME stores per grain, whose columns are the
#: engine's (granflow.engines.Engine.wall_force_columns); the analyses read them through
#: the same engine object (Engine.wall_contacts).
_MOVING_3D = ("id", "type", "x", "y", "z", "vx", "vy", "vz", "omegax", "omegay", "omegaz", "radius")
_MOVING_2D = ("id", "type", "x", "y", "vx", "vy", "omegaz", "radius", "mass")
DUMP_COLUMNS: dict[str, tuple] = {
    "axis_grains": ("id", "type", "x", "y", "z", "vx", "vy", "vz"),
    "bench_box": _MOVING_3D,
    "ssh_periodic": (*_MOVING_3D, "c_nc", ("wall", "side_lo"), ("wall", "side_hi")),
    "ssh_open": (*_MOVING_3D, "c_nc"),
    "supported_periodic": _MOVING_2D,
    "supported_open": _MOVING_2D,
    "avalanche": _MOVING_2D,
    # drum (Annex A): the rotation phase; postproc/drum.py reads these
    "drum": ("id", "type", "radius", "x", "y", "z", "vx", "vy", "vz"),
}


RECIPES: dict[str, Recipe] = {
    "binary_collision": binary_collision,
    "newton_column": newton_column,
    "bench_box": bench_box,
}


#: Time series (kinetic energies, Σ v_x) written by the flow experiments; a resumed run
#: writes ``series.<step>.dat`` beside it (granflow.core.rundir.series_name).


def output_plan(p: Params, dt: float, steps: int, *, dump_frames: int, series_samples: int,
                thermo_lines: int) -> dict[str, Any]:
    """When a flow deck writes: a dump frame every ``dump_dt`` (default t_end/dump_frames),
    a series sample every ``series_dt`` (default t_end/series_samples), a progress line
    ``thermo_lines`` times a run; ``dump_every``/``thermo_every`` in steps override."""
    dump_every = _every(p.values.get("dump_dt", p["t_end"] / dump_frames), dt, "dump_dt")
    series_every = _every(p.values.get("series_dt", p["t_end"] / series_samples), dt, "series_dt")
    return {
        "dump_every": p.values.get("dump_every", dump_every),
        "series_every": series_every,
        "series_file": SERIES_FILE,
        "thermo_every": p.values.get("thermo_every", max(1, steps // thermo_lines)),
    }
#: Start lattice spacing of the periodic SSH cell, in d; sites are jittered (a plain cubic
#: lattice keeps exact rows and never relaxes into a 3D packing).
SSH_LATTICE, SSH_JITTER = 1.1, 0.1
#: Rough base: fixed grains of diameter d every 1.25 d (thesis §6.2.2).
BASE_SPACING = 1.25


def ssh_periodic(p: Params) -> dict[str, Any]:
    """The periodic SSH cell of §5.2.2 in the thesis's axes.

    x along the flow (periodic, length L), y normal to the base (base at y = 0), z across
    the channel between side walls at z = 0 and z = W; gravity g (sin φ, −cos φ, 0).
    The rough base is a square grid of fixed grains centred at y = 0 with spacing as close
    to 1.25 d as tiles L and W; a flat floor at y = −d/2 backs it. The smooth base is a
    flat frictional floor at y = 0 (friction μ). N grains start on a jittered simple cubic
    lattice above the base: at rest (``lattice_rest``), moving at v0 along x
    (``lattice_velocity``), or left to settle for t_settle under vertical gravity before
    the tilt (``settle_tilt``).
    """
    d, dt, L, W = p["d"], p["dt"], p["L"], p["W"]
    g, phi = p.values.get("g", 9.81), math.radians(p["phi"])
    nx = max(1, math.floor(L / (SSH_LATTICE * d) * (1 + 1e-12)))
    a = L / nx
    if a < d:
        raise ParameterError(f"L = {p.given['L']}: shorter than one grain diameter")
    nz = math.floor((W - d) / a * (1 + 1e-12)) + 1
    z0 = (W - (nz - 1) * a) / 2
    ny = max(1, math.ceil(p["N"] / (nx * nz)))
    _grains(nx * ny * nz, f"N = {p.given['N']}, L = {p.given['L']}, W = {p.given['W']}: the "
            f"lattice {nx} x {ny} x {nz}", listed=False)
    rough = p.values.get("base", "rough") == "rough"
    y_start = (1.0 if rough else 0.5) * d + 0.5 * a
    top = y_start + ny * a
    base = []
    if rough:
        bx = max(1, round(L / (BASE_SPACING * d)))
        bz = max(1, round(W / (BASE_SPACING * d)))
        _grains(bx * bz, f"L = {p.given['L']}, W = {p.given['W']}: the rough base ({bx} x {bz})")
        base = [((i + 0.5) * L / bx, 0.0, (k + 0.5) * W / bz) for i in range(bx) for k in range(bz)]
    init = p.values.get("init", "lattice_rest")
    if init == "lattice_velocity":
        _need(p, "v0", "init = 'lattice_velocity'")
    settle = (_steps(_need(p, "t_settle", "init = 'settle_tilt'"), dt, "t_settle")
              if init == "settle_tilt" else 0)
    flow = _steps(p["t_end"], dt)
    steps = _total(settle + flow, "t_settle + t_end")
    return {
        **output_plan(p, dt, steps, dump_frames=50, series_samples=500, thermo_lines=200),
        "materials": ("grain", "grain", "wall", "base"),  # flow, base grains, side walls, floor
        "wall": True,
        "rough": rough,
        "box": (0.0, L, -d, 2.0 * top + 20 * d, 0.0, W),
        "spacing": a,
        "origin": (0.5, 0.5, (z0 / a) % 1.0),
        "fill": (0.0, L, y_start - 0.5 * a, top - 0.5 * a, z0 - 0.5 * a, z0 + (nz - 0.5) * a),
        "lattice": (nx, ny, nz),
        "n_flow": nx * ny * nz,
        "jitter": SSH_JITTER * (a - d) / 2,
        "base_grains": base,
        "gravity_tilted": (math.sin(phi), -math.cos(phi), 0.0),  # unit vectors
        "gravity_vertical": (0.0, -1.0, 0.0),
        "g": g,
        "init": init,
        "settle_steps": settle,
        "flow_steps": flow,
        "steps": steps,
        "rotation": p.values.get("rotation", True),
        # every grain-grain contact, at the atom dump's frames (postproc/contacts.py)
        "contact_dump": p.values.get("contact_dump", False),
        "contact_file": CONTACT_FILE,
    }


RECIPES["ssh_periodic"] = ssh_periodic


#: Supported flows (thesis ch. 7): start-lattice spacing, as a multiple of the LARGEST
#: diameter, so no two grains of any sizes overlap at t = 0.
SUPPORTED_LATTICE = 1.02
#: Largest random displacement of a lattice site along each axis, as a fraction of the
#: narrowest gap (a − d_max)/2: every gap stays open.
SUPPORTED_JITTER = 0.5
#: Neighbour skin, in mean diameters, and at least 4 v0 dt: no pair closes by more than
#: half the skin in one step (relative speeds up to 2 v0) between neighbour checks.
SUPPORTED_SKIN_D = 0.3
#: Empty height kept above the start lattice; the top face is shrink-wrapped with this
#: minimum (boundary ``fm``), so grains thrown higher (gaseous regime) are never lost.
SUPPORTED_HEADROOM_D = 20.0


def size_classes(d: float, polydispersity: float, k: int) -> list[float]:
    """``k`` diameters evenly spaced over d (1 − p) .. d (1 + p); their mean is d.

    One class (``k = 1`` or ``p = 0``) is the monodisperse cell.
    """
    if k == 1 or polydispersity == 0:
        return [d]
    return [d * (1.0 + polydispersity * (2.0 * i / (k - 1) - 1.0)) for i in range(k)]


def incommensurate_columns(nx_max: int, nb: int) -> int:
    """Grains of the supported cell's lowest start row over nb base grains: the most, at most
    ``nx_max``, whose pitch is incommensurate with the base's. Column j sits at phase
    frac((j + ½) nb/nx) of a base pitch; nb/nx in lowest terms p/q visits q phases, one
    column to the next stepping by frac(nb/nx). Required: q ≥ 5 and a step in [¼, ¾], so
    neighbouring columns land far apart in phase and the bottom row meets crests and
    hollows alike (e.g. L = 25 d: 14 columns over 20 base grains, 10/7; L = 100 d: 63 over
    80). Falls back to ``nx_max`` when no count qualifies (tiny cells)."""
    for nx in range(nx_max, 0, -1):
        q = nx // math.gcd(nb, nx)
        step = (nb / nx) % 1.0
        if q >= 5 and 0.25 <= step <= 0.75:
            return nx
    return nx_max


def supported_periodic(p: Params) -> dict[str, Any]:
    """The 2D periodic cell of the supported regime (thesis §7.2.1).

    x along the flow (periodic, length L), y up, 2D (z periodic, one grain thick). The
    rough base is ``round(L / 1.25 d)`` fixed grains of diameter d centred on y = 0,
    spaced as close to 5/4 d as tiles L; a flat floor at y = −d/2 backs it (no grain
    reaches it through a 0.25 d gap; it only keeps a grain from being lost).

    N = round(h0 L / d²) grains, in ``size_classes`` equal groups of diameters
    d (1 ± polydispersity) (atom types 1..K), shuffled with ``seed``: the lowest row, just
    clear of the base, holds :func:`incommensurate_columns` grains at a pitch INCOMMENSURATE
    with the base's (the square lattice's pitch, as close to 1.25 d as tiles L, would drop
    every column onto the same spot of the base, all in hollows or all on crests); the rest
    fill a square lattice of spacing a ≥ SUPPORTED_LATTICE × the largest diameter that
    tiles L (nx = floor(L / a_min) columns, rows from one spacing above the lowest, the
    last one partial); each site jittered by up to SUPPORTED_JITTER of the narrowest gap
    (along x and y separately). All grains move at v0 along x at t = 0. One areal density σ for all
    sizes, set so that the mean mass is m. The grain positions and types are written
    into the deck one by one, so both engines start from the same configuration.

    The time step must stay below t_c/10 of the SMALLEST pair (the derived t_c is the
    mean pair's), and that pair must not be overdamped.
    """
    import numpy as np  # local: the other recipes do not need numpy

    from . import contact

    d, dt, L, h0 = p["d"], p["dt"], p["L"], p["h0"]
    m, kn, gamma_n = p["m"], p["kn"], p.derived["gamma_n"]
    poly = p.values.get("polydispersity", 0.0)
    k = p.values.get("size_classes", 1)
    diam = size_classes(d, poly, k)
    k = len(diam)
    n = max(1, round(h0 * L / d**2))
    _grains(n, f"h0 = {p.given['h0']}, L = {p.given['L']}: round(h0 L/d^2)")
    d_max, d_min = max(diam), min(diam)
    nx = math.floor(L / (SUPPORTED_LATTICE * d_max) * (1 + 1e-12))
    if nx < 1:
        raise ParameterError(f"L = {p.given['L']}: shorter than one start-lattice spacing "
                             f"({SUPPORTED_LATTICE * d_max:.4g} m)")
    a = L / nx
    nb = max(1, round(L / (BASE_SPACING * d)))
    n_low = min(n, incommensurate_columns(nx, nb))  # the lowest row
    a_low = L / incommensurate_columns(nx, nb)
    ny = 1 + math.ceil((n - n_low) / nx)
    counts = [n // k + (1 if i < n % k else 0) for i in range(k)]
    rng = np.random.default_rng(p.values.get("seed", 1))
    types = rng.permutation(np.repeat(np.arange(1, k + 1), counts))
    jitter = SUPPORTED_JITTER * (a - d_max) / 2
    site = np.arange(n - n_low)
    y_first = 0.5 * d + 0.5 * a  # lowest row: a/2 above the base grains' tops
    x = np.concatenate([
        (np.arange(n_low) + 0.5) * a_low + rng.uniform(-1, 1, n_low) * SUPPORTED_JITTER * (a_low - d_max) / 2,
        (site % nx + 0.5) * a + rng.uniform(-jitter, jitter, n - n_low)])
    y = np.concatenate([np.full(n_low, y_first), y_first + (1 + site // nx) * a]) + \
        rng.uniform(-jitter, jitter, n)
    x = np.mod(x, L)
    if p.values.get("start", "lattice") == "random":
        sizes = np.asarray(diam)[types - 1]
        x, y = random_loose_start(sizes, L, 0.5 * d + 0.5 * d_max + SUPPORTED_RANDOM_GAP * d, rng)
        ny = math.ceil((float(y.max()) - y_first) / a) + 1
    area = np.pi / 4 * np.array(diam) ** 2
    sigma = n * m / float(np.dot(counts, area))  # areal density, kg/m^2: mean mass = m
    masses = sigma * area
    # Contact checks on the smallest pair (largest damping rate, shortest t_c).
    m_eff_min = masses.min() / 2
    if gamma_n >= 2 * math.sqrt(kn * m_eff_min):
        raise ParameterError(
            f"gamma_n = {gamma_n:.4g} kg/s overdamps the smallest pair (d = {d_min:.4g} m): "
            f"it must be < {2 * math.sqrt(kn * m_eff_min):.4g} kg/s")
    t_c_min = contact.collision_time(kn, gamma_n, m_eff_min)
    if dt > t_c_min / 10.0:
        raise ParameterError(f"dt = {dt:.3g} s exceeds t_c/10 = {t_c_min / 10:.3g} s of the "
                             f"smallest pair (d = {d_min:.4g} m)")
    _grains(n + nb, f"L = {p.given['L']}: {n} flowing and {nb} base grains")
    base_x = [(i + 0.5) * L / nb for i in range(nb)]
    top = y_first + (ny - 1) * a + 0.5 * a
    steps = _steps(p["t_end"], dt)
    base_type = k + 1
    return {
        **output_plan(p, dt, steps, dump_frames=100, series_samples=1000, thermo_lines=100),
        # types 1..K flowing size classes, K+1 base grains, K+2 the floor (LIGGGHTS wall)
        "materials": ("grain",) * (k + 1) + ("base",),
        "n_atom_types": k + 1,
        "classes": [{"type": i + 1, "d": diam[i], "m": float(masses[i]), "count": counts[i]}
                    for i in range(k)],
        "flow_types": list(range(1, k + 1)),
        "base_type_id": base_type,
        "floor_type": k + 2,
        "areal_density": sigma,
        "grains": [(int(t), float(xi), float(yi)) for t, xi, yi in zip(types, x, y)],
        "n_flow": n,
        "lattice": (nx, ny),
        "spacing": a,
        "lowest_row": (n_low, a_low),
        "base_columns": nb,
        "base_x": base_x,
        "base_d": d,
        "base_m": m,
        "floor_y": -0.5 * d,
        "box": (0.0, L, -d, top + SUPPORTED_HEADROOM_D * d, -0.5 * d, 0.5 * d),
        "skin": max(SUPPORTED_SKIN_D * d, 4.0 * p["v0"] * dt),
        "t_c_min": t_c_min,
        "steps": steps,
    }


RECIPES["supported_periodic"] = supported_periodic

#: ``start = "random"``: the 2D packing fraction of the random start, below random sequential
#: addition's jamming (≈ 0.547), and the gap (in d) left above the base grains' tops.
SUPPORTED_RANDOM_FILL = 0.45
SUPPORTED_RANDOM_GAP = 0.05
#: Random sequential addition gives up after this many tries for one grain.
SUPPORTED_RANDOM_TRIES = 20000


def random_loose_start(sizes, L: float, y_low: float, rng) -> tuple[Any, Any]:
    """Discs of diameters ``sizes`` placed one by one (largest first) at uniformly random
    positions in a band x ∈ [0, L) (periodic) × [y_low, y_low + H], each kept only if it
    overlaps no disc already placed (random sequential addition); H = Σ(π d²/4) /
    (SUPPORTED_RANDOM_FILL L). Returns (x, y) in the order of ``sizes``. A loose, isotropic
    start with no lattice in step or out of step with the base."""
    import numpy as np

    sizes = np.asarray(sizes, dtype=float)
    height = float(np.sum(np.pi / 4 * sizes**2)) / (SUPPORTED_RANDOM_FILL * L)
    x, y = np.full(sizes.size, np.nan), np.full(sizes.size, np.nan)
    placed: list[int] = []
    for i in np.argsort(-sizes, kind="stable"):
        r = 0.5 * sizes[i]
        for _ in range(SUPPORTED_RANDOM_TRIES):
            xi = rng.uniform(0.0, L)
            yi = rng.uniform(y_low + r, y_low + height - r)
            if placed:
                dx = np.abs(x[placed] - xi)
                dx = np.minimum(dx, L - dx)
                if np.any(dx**2 + (y[placed] - yi) ** 2 < (0.5 * sizes[placed] + r) ** 2):
                    continue
            x[i], y[i] = xi, yi
            placed.append(int(i))
            break
        else:
            raise ParameterError(f"start = random: no room for grain {len(placed) + 1} of {sizes.size} "
                                 f"after {SUPPORTED_RANDOM_TRIES} tries (packing fraction "
                                 f"{SUPPORTED_RANDOM_FILL}); use start = lattice")
    return x, y


#: Open channel (§5.2.1): thickness of the jet's insertion slab, in grain diameters.
JET_THICKNESS_D = 2.0
#: Largest packing fraction of grains in the jet, Q V_grain / (v_jet · jet area): above it
#: the engines cannot place grains without overlaps and silently insert fewer.
JET_MAX_PACKING = 0.3
#: Empty height kept above the walls and the jet, in grain diameters.
OPEN_HEADROOM_D = 5.0
#: Pre-built heap (``heap_angle``): simple cubic lattice spacing in d, and the sites' jitter
#: as a fraction of the gap a − d. The lattice (packing 0.49) compacts to a heap's ≈ 0.6 in
#: the first ≈ 0.2 s, so its surface angle above θ shrinks by about that ratio.
HEAP_LATTICE, HEAP_JITTER = 1.02, 0.9
#: Clearance between the heap's top and the jet's slab, in grain diameters.
HEAP_JET_CLEARANCE_D = 2.0
#: LAMMPS decks with a pre-built heap re-balance the ranks' x cuts every this many steps.
HEAP_BALANCE_EVERY = 2000


def rough_base(p: Params) -> bool:
    return p.values.get("base", "rough") == "rough"


def open_heap(p: Params, *, floor_top: float, jet_y0: float) -> dict[str, Any] | None:
    """The pre-built static heap of an open channel (``heap_angle`` set; None otherwise).

    Sites of a simple cubic lattice of spacing a = HEAP_LATTICE d (origin ½ a on every axis
    but z, centred between the side walls) with x in (0, L), y above ``floor_top`` and
    under the plane y = floor_top + a/2 + (L − x) tan(heap_angle − θ) in the channel's
    axes, i.e. a free surface at heap_angle to the horizontal that meets the base at the
    outlet; every site then moves by a uniform random jitter of ±HEAP_JITTER (a − d)/2 per
    axis (no overlaps). The run's first ``t_settle`` seconds (default HEAP_SETTLE_S) it
    settles under gravity normal to the base, inflow off; then the channel tilts by θ and
    the inflow starts (``t_inflow`` and ``t_end`` count on the same clock). The thesis grew
    its heaps from an empty channel (§5.2.1); the built heap only shortens the growth
    transient, τ ∝ L² (§5.3). Returns the lattice
    and region numbers for the decks and ``n_heap``, the sites the engines fill.
    """
    import numpy as np

    if "heap_angle" not in p.values:
        return None
    d, L, W = p["d"], p["L"], p["W"]
    theta, angle = p["theta"], p["heap_angle"]
    if angle <= theta:
        raise ParameterError(f"heap_angle = {p.given.get('heap_angle', angle)}: the heap's surface "
                             f"must be steeper than the channel (theta = {p.given.get('theta', theta)})")
    a = HEAP_LATTICE * d
    slope = math.tan(math.radians(angle - theta))
    y0 = floor_top + 0.5 * a  # surface height at the outlet
    top = y0 + L * slope
    if top > jet_y0 - HEAP_JET_CLEARANCE_D * d:  # (the walls always reach above the jet)
        raise ParameterError(
            f"heap_angle = {p.given.get('heap_angle', angle)}: the heap's top at the back wall "
            f"({top / d:.1f} d above the base) must stay {HEAP_JET_CLEARANCE_D:g} d under the jet "
            f"(jet_height = {p.given['jet_height']}): lower heap_angle or raise jet_height")
    nz = math.floor((W - d) / a * (1 + 1e-12)) + 1
    z0 = (W - (nz - 1) * a) / 2
    # The engines' lattice sites inside the block and under the plane, counted here.
    xs = (np.arange(math.floor(L / a) + 1) + 0.5) * a
    xs = xs[xs < L - 0.5 * a]
    ys = (np.arange(math.ceil(top / a) + 1) + 0.5) * a
    ys = ys[ys > floor_top + 0.5 * a]
    under = ys[None, :] <= (y0 + (L - xs) * slope)[:, None]
    n_heap = int(under.sum()) * nz
    _grains(n_heap, f"heap_angle = {p.given.get('heap_angle', angle)}, L = {p.given['L']}: the "
            "pre-built heap", listed=False)
    normal = (-math.sin(math.radians(angle - theta)), -math.cos(math.radians(angle - theta)), 0.0)
    return {
        "spacing": a,
        "origin": (0.5, 0.5, (z0 / a) % 1.0),
        "block": (0.0, L - 0.5 * a, floor_top + 0.5 * a, top + 0.5 * a, z0 - 0.5 * a, z0 + (nz - 0.5) * a),
        "plane_point": (L, y0, 0.0),
        "plane_normal": normal,  # points into the heap (LAMMPS/LIGGGHTS region plane)
        "jitter": HEAP_JITTER * (a - d) / 2,
        "n_heap": n_heap,
        "angle": angle,
        "top": top,
    }
#: Grains whose centre passes the outlet x = L are removed: LAMMPS every OUTLET_EVERY steps
#: (fix evaporate), LIGGGHTS as they cross the outlet face (fix massflow/mesh).
OUTLET_EVERY = 10


def ssh_open(p: Params) -> dict[str, Any]:
    """The open inclined channel of §5.2.1 in the channel's own axes.

    x along the flow from the back wall (x = 0) to the open outlet (x = L), y normal to the
    base (rough base: fixed grains of diameter d centred on y = 0 every ≈ 1.25 d, a floor at
    y = −d/2 behind them; smooth: a frictional floor at y = 0), z across between the side
    walls at z = 0 and z = W; gravity g (sin θ, −cos θ, 0) tilts the channel by θ.

    Inflow (§1.1.1 case a, §5.2.1): one grain every ``insert_every`` = M steps (dt is lowered
    so that 1/(M dt) = Q exactly, see params), placed at random without overlap in the jet
    slab x ∈ [d, d + jet_length], z ∈ [d/2, W − d/2], y ∈ [jet_height, jet_height + 2 d],
    moving at v_jet along −y (normal to the base). The rate is set by the jet, not by the
    flow in the channel, as long as the jet is dilute: its packing fraction
    ν_jet = Q V_grain / (v_jet · jet_length · (W − d)) must stay ≤ JET_MAX_PACKING.
    Outflow: grains whose centre passes x = L are removed and counted (m_out(t)).
    ``t_inflow`` stops the inflow (relaxation of the heap).
    """
    from granflow.wall_meshes.channel import rectangle

    d, dt, L, W, m = p["d"], p["dt"], p["L"], p["W"], p["m"]
    g, theta = p.values.get("g", 9.81), math.radians(p["theta"])
    Q, v_jet, jet_length = p["Q"], p["v_jet"], p["jet_length"]
    jet_y0 = p["jet_height"]
    jet_y1 = jet_y0 + JET_THICKNESS_D * d
    wall_h = p["H"]
    if W < 2 * d:
        raise ParameterError(f"W = {p.given['W']}: the jet needs W ≥ 2d (grains fully between the walls)")
    if d + jet_length > L:
        raise ParameterError(f"jet_length = {p.given['jet_length']}: the jet (from x = d) must end "
                             f"inside the channel (L = {p.given['L']})")
    nu_jet = Q * (math.pi / 6 * d**3) / (v_jet * jet_length * (W - d))
    if nu_jet > JET_MAX_PACKING:
        raise ParameterError(
            f"Q = {p.given['Q']}: the jet would hold a packing fraction Q V_grain/(v_jet jet_length "
            f"(W − d)) = {nu_jet:.3g} > {JET_MAX_PACKING}; the engines would insert fewer grains "
            "than asked. Raise v_jet or jet_length, or lower Q")
    rough = rough_base(p)
    floor_y = -0.5 * d if rough else 0.0
    top = max(wall_h, jet_y1) + OPEN_HEADROOM_D * d
    base = []
    steps = _steps(p["t_end"], dt)
    every = p["insert_every"]
    t_inflow = p.values.get("t_inflow")
    inflow_steps = (steps if t_inflow is None
                    else min(steps, _steps(min(t_inflow, p["t_end"]), dt, "t_inflow")))
    heap = open_heap(p, floor_top=0.5 * d if rough else 0.0, jet_y0=jet_y0)
    if "t_settle" in p.values and not heap:
        raise ParameterError(f"t_settle = {p.given.get('t_settle')}: only a pre-built heap settles "
                             "(set heap_angle, or leave t_settle out)")
    settle_steps = round(p["t_inflow_start"] / dt) if heap else 0  # params: t_settle in steps
    if settle_steps >= inflow_steps:
        raise ParameterError(f"t_settle = {p.given.get('t_settle', HEAP_SETTLE_S)} s: the heap's settling "
                             "must end before the inflow does (t_inflow, t_end); the clock counts it")
    n_insert = (inflow_steps - settle_steps) // every
    _grains(n_insert, f"Q = {p.given['Q']} over t_end = {p.given['t_end']}: grains inserted",
            listed=False)
    if rough:
        bx = max(1, round(L / (BASE_SPACING * d)))
        bz = max(1, round(W / (BASE_SPACING * d)))
        _grains(bx * bz, f"L = {p.given['L']}, W = {p.given['W']}: the rough base ({bx} x {bz})")
        base = [((i + 0.5) * L / bx, 0.0, (k + 0.5) * W / bz) for i in range(bx) for k in range(bz)]
    wall_top = top - 0.5 * OPEN_HEADROOM_D * d  # walls reach above the jet, inside the box
    h = wall_top - floor_y
    meshes = {  # LIGGGHTS walls and outlet; LAMMPS uses the same planes as wall/gran fixes
        "floor": rectangle((0.0, floor_y, 0.0), (0.0, 0.0, W), (L, 0.0, 0.0)),
        "back": rectangle((0.0, floor_y, 0.0), (0.0, h, 0.0), (0.0, 0.0, W)),
        "side_lo": rectangle((0.0, floor_y, 0.0), (L, 0.0, 0.0), (0.0, h, 0.0)),
        "side_hi": rectangle((0.0, floor_y, W), (0.0, h, 0.0), (L, 0.0, 0.0)),
        "outlet": rectangle((L, floor_y, 0.0), (0.0, 0.0, W), (0.0, h, 0.0), element_size=max(h, W)),
    }
    outputs = output_plan(p, dt, steps, dump_frames=50, series_samples=1000, thermo_lines=200)
    series_every = outputs["series_every"]
    # Restart steps on series samples: a resumed run's outflow count (which LAMMPS's fix
    # evaporate starts again from zero) is carried over exactly (postproc.series).
    restart_every = -(-p.values.get("restart_every", 0) // series_every) * series_every
    return {
        **outputs,
        "restart_every": restart_every,
        "materials": ("grain", "grain", "wall", "base"),  # flow, base grains, walls, floor
        "wall": True,
        "rough": rough,
        "box": (-d, L + 2 * d, floor_y - d, top, 0.0, W),
        "base_grains": base,
        "heap": heap,
        "floor_y": floor_y,
        "jet": (d, d + jet_length, jet_y0, jet_y1, 0.5 * d, W - 0.5 * d),
        "jet_packing": nu_jet,
        "v_jet": v_jet,
        "insert_every": every,
        "n_insert": max(1, n_insert),
        "inflow_steps": inflow_steps,
        "settle_steps": settle_steps,
        "balance_every": HEAP_BALANCE_EVERY,
        "outlet_x": L,
        "outlet_every": OUTLET_EVERY,
        "meshes": meshes,
        "mesh_files": {name: f"{name}.stl" for name in meshes},
        "molecule_file": "grain.mol",
        "grain_density": m / (math.pi * d**3 / 6),
        "gravity_tilted": (math.sin(theta), -math.cos(theta), 0.0),
        "g": g,
        "steps": steps,
        "rotation": p.values.get("rotation", True),
    }


RECIPES["ssh_open"] = ssh_open


# --------------------------------------------------------------------------------------
# 2D long-runout avalanche (thesis §7.4.3) and the open supported channel (§7.1)
# --------------------------------------------------------------------------------------


def _size_mix(p: Params, n: int, rng: Any) -> dict[str, Any]:
    """The polydisperse mix of the 2D experiments (as :func:`supported_periodic`): ``n``
    grains in ``size_classes`` equal groups spanning d (1 ± polydispersity), types
    shuffled with ``rng``, one areal density σ with mean mass m; refuses a dt above t_c/10
    of the SMALLEST pair or an overdamped smallest pair."""
    import numpy as np

    from . import contact

    d, dt, m, kn, gamma_n = p["d"], p["dt"], p["m"], p["kn"], p.derived["gamma_n"]
    diam = size_classes(d, p.values.get("polydispersity", 0.0), p.values.get("size_classes", 1))
    k = len(diam)
    counts = [n // k + (1 if i < n % k else 0) for i in range(k)]
    types = rng.permutation(np.repeat(np.arange(1, k + 1), counts))
    area = np.pi / 4 * np.array(diam) ** 2
    sigma = n * m / float(np.dot(counts, area))
    masses = sigma * area
    m_eff_min = masses.min() / 2
    if gamma_n >= 2 * math.sqrt(kn * m_eff_min):
        raise ParameterError(
            f"gamma_n = {gamma_n:.4g} kg/s overdamps the smallest pair (d = {min(diam):.4g} m): "
            f"it must be < {2 * math.sqrt(kn * m_eff_min):.4g} kg/s")
    t_c_min = contact.collision_time(kn, gamma_n, m_eff_min)
    if dt > t_c_min / 10.0:
        raise ParameterError(f"dt = {dt:.3g} s exceeds t_c/10 = {t_c_min / 10:.3g} s of the "
                             f"smallest pair (d = {min(diam):.4g} m)")
    return {
        "diam": diam, "counts": counts, "types": types, "sigma": sigma, "masses": masses,
        "t_c_min": t_c_min,
        "classes": [{"type": i + 1, "d": diam[i], "m": float(masses[i]), "count": counts[i]}
                    for i in range(k)],
        "flow_types": list(range(1, k + 1)),
    }


def _nested_every(p: Params, dt: float, key: str, default_t: float, unit: int) -> int:
    """Steps between two events of ``key`` (a time), rounded to a multiple of ``unit``."""
    return _every(p.values.get(key, default_t), dt, key, unit)


def _no_restart(p: Params, why: str) -> None:
    """Refuse ``restart_every`` > 0 for a deck that cannot resume (``why``)."""
    if p.values.get("restart_every", 0) > 0:
        raise ParameterError(f"restart_every = {p.values['restart_every']}: experiment "
                             f"{p.experiment.name} cannot resume ({why}); leave it 0")


#: A grain's point companion (``inertia``): mass, small enough to leave the body's motion
#: as the grain's to round-off.
RIGID_COMPANION_MASS = 1e-12
#: The rigid bodies' file beside the deck (``fix rigid ... infile``).
RIGID_INFILE = "bodies.rigid"


def rigid_inertia(p: Params, mix: dict[str, Any], x: Any, y: Any, *, n_base: int,
                  point_type: int) -> dict[str, Any] | None:
    """Grains with the moment of inertia I = ``inertia`` × m R² (None: unset, nve/sphere's
    solid sphere, 0.4). Neither engine's nve/sphere takes another inertia and LAMMPS's fix
    rigid/small refuses one-particle bodies, so each grain i (atom id i) becomes a fix
    rigid body with a point companion (atom id N + n_base + i: diameter 0, mass
    RIGID_COMPANION_MASS, excluded from every pair) at its centre; the body file gives
    each body the grain's mass and centre and I about every axis (only I_zz acts in 2D).
    The thesis's avalanches use I = (2/5) m d² = 1.6 m R² (§7.4.3)."""
    if "inertia" not in p.values:
        return None
    k = p["inertia"]
    n = len(x)
    mass = [float(mix["masses"][t - 1]) for t in mix["types"]]
    radius = [0.5 * float(mix["diam"][t - 1]) for t in mix["types"]]
    lines = [f"{n}"] + [
        f"{i + 1} {mass[i]!r} {float(x[i])!r} {float(y[i])!r} 0.0 " + " ".join([repr(k * mass[i] * radius[i] ** 2)] * 3)
        + " 0 0 0" + " 0" * 9
        for i in range(n)]
    return {
        "inertia": k,
        "point_type": point_type,
        "companion_mass": RIGID_COMPANION_MASS,
        "first_companion_id": n + n_base + 1,
        # body of atom id: the grain's own id, or its companion's id − N − n_base
        "body_formula": f"(id<={n})*id+(id>{n + n_base})*(id-{n + n_base})",
        "infile": RIGID_INFILE,
        "infile_text": "\n".join(lines) + "\n",
    }


#: Avalanche start lattice: clearance between the lowest grains and the slope's grain
#: line, in lattice spacings (beyond the base grains' radius).
AVALANCHE_CLEARANCE = 1.0


def avalanche(p: Params) -> dict[str, Any]:
    """A 2D mass released on a rough slope that ends on a rough horizontal plane (§7.4.3).

    x downstream, y up, 2D. The slope (inclination ``phi``) runs from (0, H) down to
    (X_s, 0), X_s = H / tan φ, H = ``drop_height``; the plane from X_s to X_s + L. Both are
    lines of fixed grains of diameter d, about 1.25 d apart (as close as tiles each
    segment; the corner grain belongs to the plane); a flat floor at y = −d/2 backs the
    plane and a flat frictional wall (μ) at x = 0 closes the slope's top.

    N grains (the :func:`_size_mix` of the supported cell) start at rest on a square lattice
    of spacing a = SUPPORTED_LATTICE × the largest diameter, ``nx = ceil(sqrt(N))`` columns
    from the back wall downstream, each column stacked from just above the slope
    (AVALANCHE_CLEARANCE × a beyond the base grains' radius, normal to the slope), filled
    row by row; sites jittered by up to SUPPORTED_JITTER of the narrowest gap.

    Stop criterion: every ``stop_check_dt`` (from t = stop_check_dt on) the deck computes
    the rms speed v_rms = sqrt(2 E_c/(N m)) of the grains in the box and ends the run when
    v_rms < ``v_stop``; ``t_end`` is the longest run. Dump frames and series samples fall
    on every check (the stop step is always in the dump).
    """
    import numpy as np

    _no_restart(p, "its deck runs in stop-check chunks; runs are minutes long")
    d, dt, L = p["d"], p["dt"], p["L"]
    H, phi = p["drop_height"], math.radians(p["phi"])
    n = p["N"]
    if not phi > 0:
        raise ParameterError(f"phi = {p.given['phi']}: the avalanche slope needs 0 < phi < 90")
    _grains(n, f"N = {p.given['N']}")
    # Base counts before any list: the slope's length H/sin(phi), the plane's L.
    ns = max(1, round(H / math.sin(phi) / (BASE_SPACING * d)))
    npl = max(1, round(L / (BASE_SPACING * d)))
    _grains(n + ns + npl + 1, f"drop_height = {p.given['drop_height']}, phi = {p.given['phi']}, "
            f"L = {p.given['L']}: {n} grains and {ns + npl + 1} base grains")
    rng = np.random.default_rng(p.values.get("seed", 1))
    mix = _size_mix(p, n, rng)
    d_max = max(mix["diam"])
    a = SUPPORTED_LATTICE * d_max
    tan, cos = math.tan(phi), math.cos(phi)
    x_s = H / tan
    nx = math.ceil(math.sqrt(n))
    ny = math.ceil(n / nx)
    x_back = 0.0
    width = nx * a
    if width > 0.8 * x_s:
        raise ParameterError(
            f"N = {n}: the start block ({nx} columns, {width / d:.0f} d wide) does not fit on the "
            f"slope ({x_s / d:.0f} d long horizontally); raise drop_height or lower N or phi")
    jitter = SUPPORTED_JITTER * (a - d_max) / 2
    site = np.arange(n)
    col, row = site % nx, site // nx
    xc = x_back + (col + 0.5) * a  # column centres: a/2 > d_max/2 + jitter off the wall
    y0 = H - xc * tan + (0.5 * d + AVALANCHE_CLEARANCE * a) / cos
    x = xc + rng.uniform(-jitter, jitter, n)
    y = y0 + row * a + rng.uniform(-jitter, jitter, n)
    # Base: the slope from (0, H) to the corner (exclusive), the plane from the corner on.
    slope = [(x_s * i / ns, H * (1 - i / ns)) for i in range(ns)]
    plane = [(x_s + L * j / npl, 0.0) for j in range(npl + 1)]
    top = float(y.max()) + a
    series_every = _every(p.values.get("series_dt", 0.005), dt, "series_dt")
    dump_every = _nested_every(p, dt, "dump_dt", 0.05, series_every)
    check_every = _nested_every(p, dt, "stop_check_dt", 0.05, dump_every)
    _steps(p["t_end"], dt)
    n_checks = max(1, math.ceil(p["t_end"] / dt / check_every))
    steps = _total(n_checks * check_every, "t_end rounded up to whole stop checks")
    k = len(mix["diam"])
    base_type = k + 1
    rigid = rigid_inertia(p, mix, x, y, n_base=len(slope) + len(plane), point_type=k + 2)
    return {
        "rigid": rigid,
        # types 1..K grains, K+1 base grains, K+2 the floor and the back wall (LIGGGHTS walls)
        "materials": ("grain",) * (k + 1) + ("base",),
        "n_atom_types": k + 1 + (1 if rigid else 0),  # (+ the companions' point type)
        "classes": mix["classes"],
        "flow_types": mix["flow_types"],
        "base_type_id": base_type,
        "floor_type": k + 2,
        "areal_density": mix["sigma"],
        "grains": [(int(t), float(xi), float(yi)) for t, xi, yi in zip(mix["types"], x, y)],
        "n_flow": n,
        "lattice": (nx, ny),
        "spacing": a,
        "base": slope + plane,
        "n_slope": len(slope),
        "n_plane": len(plane),
        "x_corner": x_s,
        "x_end": x_s + L,
        "base_d": d,
        "base_m": p["m"],
        "floor_y": -0.5 * d,
        "back_x": x_back,
        "end_x": x_s + L + 0.5 * d,  # a flat wall just beyond the plane's last base grain
        "box": (x_back - 2 * d, x_s + L + 2 * d, -2 * d, top + 5 * d, -0.5 * d, 0.5 * d),
        "skin": SUPPORTED_SKIN_D * d,
        "t_c_min": mix["t_c_min"],
        "v_stop": p["v_stop"],
        "ke_stop": 0.5 * n * p["m"] * p["v_stop"] ** 2,
        "check_every": check_every,
        "n_checks": n_checks,
        "steps": steps,
        "dump_every": dump_every,
        "series_every": series_every,
        "series_file": SERIES_FILE,
        "thermo_every": p.values.get("thermo_every", check_every),
    }


RECIPES["avalanche"] = avalanche


#: Grains are removed (and counted) once their centre is this many d beyond the base's end.
OPEN_EXIT_D = 4.0
#: Inserted columns of the open supported channel: each is a block of ~25 deck lines and a
#: ``run`` (the thesis's longest runs need ~3*10^4).
MAX_COLUMNS = 10**5


def supported_open(p: Params) -> dict[str, Any]:
    """The open horizontal 2D channel of §7.1.1: a plug injected at V0 over a rough base.

    x along the channel, y up, 2D. The base: fixed grains of diameter d about 1.25 d apart
    on y = 0 from x = 0.625 d to L (as close to 5/4 d as tiles L), backed by a floor at
    y = −d/2 (which also runs on beyond L: grains that leave the base fall onto it); a flat
    frictional wall (μ) at x = 0 closes the inlet. Feeding: every ``insert_every`` steps
    (the time a/V0 a column takes to clear its own width a) a column of
    ``n_col = round(h0 a / d²)`` grains is created at x = a/2, rows a apart from just above
    the base, jittered, all moving at V0 along x — the flux h0 V0 / d² grains/s of the
    periodic cell's convention (N = h0 L / d², h0/d layers once compacted). The sizes of
    each column are drawn from the :func:`_size_mix` proportions (``seed``). A column is
    skipped (and counted) while a grain centre lies closer to the column's sites than the
    largest diameter (x < a/2 + jitter + d_max): a jam that has climbed back to the inlet
    plugs it (§7.1.1), and a column that has not yet cleared its width delays the next. Grains whose
    centre passes L + OPEN_EXIT_D d are deleted and counted (``delete_atoms``).
    """
    import numpy as np

    _no_restart(p, "its deck is one chunk per inserted column")
    d, dt, L, h0, v0 = p["d"], p["dt"], p["L"], p["h0"], p["v0"]
    rng = np.random.default_rng(p.values.get("seed", 1))
    k = len(size_classes(d, p.values.get("polydispersity", 0.0), p.values.get("size_classes", 1)))
    mix = _size_mix(p, k, rng)  # sizes, masses (equal proportions), the step checks
    d_max = max(mix["diam"])
    a = SUPPORTED_LATTICE * d_max
    n_col = max(1, round(h0 * a / d**2))
    # ceil: a column at V0 travels >= a before the next, more than the d_max + 2 jitter
    # the inlet test asks, so a free-flowing inlet never skips
    per_column = a / (v0 * dt)
    if not per_column <= MAX_INT:
        raise ParameterError(f"v0 = {p.given['v0']}: a column every {per_column:.3g} steps; the "
                             f"engines' intervals are 32-bit ints (at most {MAX_INT}): raise v0")
    insert_every = max(1, math.ceil(per_column * (1 - 1e-12)))
    _steps(p["t_end"], dt)
    n_insert = max(1, math.ceil(p["t_end"] / dt / insert_every))
    if n_insert > MAX_COLUMNS:
        raise ParameterError(
            f"t_end = {p.given['t_end']}: {n_insert} inserted columns; at most {MAX_COLUMNS} "
            "(granflow's limit: each column is a block of the deck); lower t_end or raise v0")
    steps = _total(n_insert * insert_every, "t_end rounded up to whole columns")
    # Equal proportions of the K sizes over the run: shuffle a long balanced sequence.
    total = n_col * n_insert
    nb = max(1, round(L / (BASE_SPACING * d)))
    _grains(total + nb, f"h0 = {p.given['h0']}, t_end = {p.given['t_end']}: {n_insert} columns "
            f"of {n_col} grains and {nb} base grains")
    seq = rng.permutation(np.resize(np.arange(1, k + 1), total))
    jitter = SUPPORTED_JITTER * (a - d_max) / 2
    y_first = 0.5 * d + 0.5 * a
    columns = []
    for i in range(n_insert):
        xs = 0.5 * a + rng.uniform(-jitter, jitter, n_col)
        ys = y_first + np.arange(n_col) * a + rng.uniform(-jitter, jitter, n_col)
        columns.append([(int(t), float(x), float(y))
                        for t, x, y in zip(seq[i * n_col:(i + 1) * n_col], xs, ys)])
    base_x = [(j + 0.5) * L / nb for j in range(nb)]
    top = y_first + n_col * a
    series_every = _every(p.values.get("series_dt", 0.005), dt, "series_dt")
    dump_every = _every(p.values.get("dump_dt", 0.02), dt, "dump_dt")
    base_type = k + 1
    areal = mix["sigma"]
    return {
        "materials": ("grain",) * (k + 1) + ("base",),
        "n_atom_types": k + 1,
        "classes": mix["classes"],
        "flow_types": mix["flow_types"],
        "base_type_id": base_type,
        "floor_type": k + 2,
        "areal_density": areal,
        "columns": columns,
        "n_col": n_col,
        "n_insert": n_insert,
        "insert_every": insert_every,
        "inflow_rate": n_col / (insert_every * dt),
        "spacing": a,
        "base_x": base_x,
        "base_d": d,
        "base_m": p["m"],
        "floor_y": -0.5 * d,
        "back_x": 0.0,
        # no centre closer to a new site than the largest diameter: x < a/2 + jitter + d_max
        "inlet": (-d, 0.5 * a + jitter + d_max, -d, top + a),
        "exit_x": L + OPEN_EXIT_D * d,
        # fm: grains thrown high are never lost; x fixed: beyond exit_x they are deleted first
        "box": (-2 * d, L + (OPEN_EXIT_D + 8) * d, -2 * d, top + 20 * d, -0.5 * d, 0.5 * d),
        "skin": max(SUPPORTED_SKIN_D * d, 4.0 * v0 * dt),
        "t_c_min": mix["t_c_min"],
        "steps": steps,
        "dump_every": p.values.get("dump_every", dump_every),
        "series_every": series_every,
        "series_file": SERIES_FILE,
        "thermo_every": p.values.get("thermo_every", max(insert_every, steps // 100 // insert_every * insert_every)),
    }


RECIPES["supported_open"] = supported_open


# --------------------------------------------------------------------------------------
# two species of grains and a wall, one pair's collision (Annex A; validation/pairs.py)
# --------------------------------------------------------------------------------------


def binary_pairs(p: Params) -> dict[str, Any]:
    """One head-on collision along x of the pair ``pair`` of two species (decks/contact.py):
    SS, SL, LL two grains (types 1 small, 2 large), SW, LW one grain on the wall plane x = 0.

    No gravity. Two grains approach at relative speed v0 with zero total momentum
    (v_i = v0 m_j/(m_i + m_j), v_j = −v0 m_i/(m_i + m_j)), their surfaces 0.1·v0·t_c apart
    around x = 0, so contact begins after 0.1 t_c (t_c of this pair); a grain on the wall
    approaches at v0. The run lasts until 0.6 t_c after the analytic end of contact.
    Each grain is ``(type, radius, x, vx)``; the colliding grains are atoms 1 (and 2).
    """
    from . import contact

    _no_restart(p, "a collision lasts a few thousand steps")
    name, v0, dt = p["pair"], p["v0"], p["dt"]
    row = {r.name: r for r in contact.species_pairs(p.values)}[name]
    radius = {contact.SMALL: p["r_small"], contact.LARGE: p["r_large"]}
    mass = {contact.SMALL: p["m_small"], contact.LARGE: p["m_large"]}
    gap = 0.1 * v0 * row.t_c
    r_i = radius[row.i]
    if row.wall:  # wall plane at x = 0, the grain approaching from +x
        atoms = [(row.i, r_i, r_i + gap, -v0)]
    else:
        r_j, m_i, m_j = radius[row.j], mass[row.i], mass[row.j]
        atoms = [(row.i, r_i, -(r_i + gap / 2), v0 * m_j / (m_i + m_j)),
                 (row.j, r_j, r_j + gap / 2, -v0 * m_i / (m_i + m_j))]
    big = 2 * p["r_large"]
    if all(a[0] != contact.SMALL for a in atoms):
        # LIGGGHTS refuses a granular run without any grain of type 1 ("Atom types must
        # start from 1"): a small grain at rest far from the collision, last (never touched).
        atoms.append((contact.SMALL, p["r_small"], 8 * big, 0.0))
    return {
        "atoms": atoms,
        "wall": row.wall,
        "box": (-10 * big, 10 * big, -2 * big, 2 * big, -2 * big, 2 * big),
        "steps": _steps(p.values.get("t_end", 1.7 * row.t_c), dt),
        "dump_every": p.values.get("dump_every", 1),
        "t_contact": row.t_c,
    }


RECIPES["binary_pairs"] = binary_pairs
DUMP_COLUMNS["binary_pairs"] = ("id", "type", "radius", "x", "y", "z", "vx", "vy", "vz")


# --------------------------------------------------------------------------------------
# Rotating drum, axial segregation of a binary mixture (thesis Annex A)
# --------------------------------------------------------------------------------------

#: Empty margin of the drum's box beyond the drum wall and the end walls, in large radii.
DRUM_BOX_MARGIN = 2.0
#: The drum wall mesh follows the circle to this fraction of r_small (facet sagitta).
DRUM_MESH_TOLERANCE = 0.02
#: Side facets of the drum mesh: length along z over width around.
DRUM_FACET_ASPECT = 4.0
#: LIGGGHTS drum: the seeds of the particle templates and distributions (primes; the
#: insertions take ``seed`` and the next prime, which must differ from these).
DRUM_FIXED_SEEDS = (122949823, 141650939, 160481183, 179424673)
#: The settled state's file in a drum run directory, and the copy a restarted run reads.
DRUM_START_FILE = "start.data"


def _pour_rate(n: int, batches: int, interval: float) -> float:
    """Grains per second that put ceil(n/batches) + 0.001 grains in each pour ``interval``."""
    return (math.ceil(n / batches) + 1e-3) / interval if batches else 0.0


def drum(p: Params) -> dict[str, Any]:
    """The rotating drum of Annex A: small (type 1) and large (type 2) grains in a closed
    cylinder of radius R and length l, axis along z through x = y = 0, gravity along −y.

    Filling (the paper's "randomly pouring grains from above all the way along the drum
    axis"): ``batches`` batches (decks/drum_geometry.py, pour_plan), each N_S/K small and
    N_L/K large grains created at random without overlaps in the drum above the expected
    bed (centres clear of every wall), at rest, then ``pour_every`` steps to fall; then
    ``settle_steps`` of settling; the settled state is written to ``settled.data``. Then
    the drum turns at Ω = 2π f about +z (the wall, the end walls included, moves at R Ω,
    counterclockwise seen from +z) for ``rotation_steps``; the main dump covers this phase
    only, from its first step (the rotation start). With ``start_from`` the run reads a
    copy of a settled state (``start.data``) and turns from step 0.

    Walls: LAMMPS a region wall (the closed cylinder region, turned through its ``rotate``
    angle 2π f (step − n0) dt, one wall fix per species: each takes one coefficient set);
    LIGGGHTS the closed cylinder mesh ``drum.stl`` (wall_meshes/drum.py, type 3) turned by
    ``move/mesh rotate`` with period 1/f. The per-pair coefficients (grain pairs and each
    species' wall row) are decks/contact.py's species_pairs.

    ``drum_wall = "rough"`` (decks/drum_geometry.py): one layer of small grains glued on
    the cylinder (drum_geometry.wall_grains), type 3 (the wall's type: a grain touching one
    takes its species' grain-wall row, μ_SW or μ_LW with the wall's k_n, γ_n; absolute
    damping makes the force law independent of the glued grain's mass), group ``wallg``,
    outside the time integration and gravity, no contacts among themselves (``neigh_modify
    exclude type 3 3``), turned rigidly by ``fix move rotate`` about the drum's axis with
    period 1/f from the rotation start (both engines); the smooth cylinder and end walls
    stay behind them.
    """
    from granflow.wall_meshes.drum import drum_mesh, facets_for

    from .drum_geometry import SETTLED_FILE, WALL_GRAIN_TYPE, pour_plan, split, wall_grains

    v, dv = p.values, p.derived
    radius, length, f = v["drum_radius"], v["drum_length"], v["rotation_rate"]
    r_s, r_l = v["r_small"], v["r_large"]
    dt = p["dt"]
    n_s, n_l = dv["n_small"], dv["n_large"]
    _grains(n_s + n_l, f"fill_fraction = {p.given['fill_fraction']} of the drum "
            f"(R = {p.given['drum_radius']}, l = {p.given['drum_length']})", listed=False)
    _no_restart(p, "a drum restarts from its settled state instead (start_from)")
    start = bool(v.get("start_from"))
    seeds = (v["seed"], _next_prime(v["seed"] + 1))
    if set(seeds) & set(DRUM_FIXED_SEEDS):
        raise ParameterError(f"seed = {p.given['seed']}: the drum's LIGGGHTS deck uses "
                             f"{', '.join(map(str, DRUM_FIXED_SEEDS))} itself; give another")
    batches = []
    pour: dict[str, Any] = {}
    if not start:
        try:
            pour = pour_plan(v)
        except ValueError as exc:
            raise ParameterError(str(exc)) from None
        k = dv["batches"]
        batches = [{"small": a, "large": b} for a, b in zip(split(n_s, k), split(n_l, k))]
    rough = v.get("drum_wall", "smooth") == "rough"
    glued = wall_grains(radius, length, r_s) if rough and not start else []
    if rough:  # a settled state (start_from) holds its glued grains already
        n_wall = len(wall_grains(radius, length, r_s))
        _grains(n_wall, f"drum_wall = rough (R = {p.given['drum_radius']}, l = "
                f"{p.given['drum_length']})")
    n0, rot = dv["rotation_start_step"], dv["rotation_steps"]
    _steps(v["t_end"], dt)
    steps = _total(n0 + rot, "the pour, t_settle and t_end")
    _every(v.get("dump_dt", v["t_end"] / 50), dt, "dump_dt")  # the 32-bit rule
    dump_every = dv["dump_every"]  # drum_geometry.schedule: the rotation starts on a dump step
    m = DRUM_BOX_MARGIN * r_l
    n_theta = facets_for(radius, DRUM_MESH_TOLERANCE * r_s)
    # side facets DRUM_FACET_ASPECT times longer along z than around: a straight wall along
    # z needs no more, and LIGGGHTS checks each grain against fewer elements
    n_z = max(1, round(length / (DRUM_FACET_ASPECT * 2 * math.pi * radius / n_theta)))
    box = (-radius - m, radius + m, -radius - m, radius + m, -m, length + m)
    return {
        "box": box,
        "n_small": n_s, "n_large": n_l, "natoms": n_s + n_l,
        "batches": batches,
        "pour_every": dv["pour_every"],
        "pour": pour,
        # LIGGGHTS insert/rate/region inserts rate·insert_every·dt grains a time, rounded at
        # random: ceil(n/K) + 0.001 never falls short; nparticles caps the total at n
        "rate_large": _pour_rate(n_l, len(batches), dv["pour_every"] * dt),
        "rate_small": _pour_rate(n_s, len(batches), dv["pour_every"] * dt),
        # create_atoms overlap distances (centre to centre, any existing grain): a new
        # grain of radius r clears every grain, the largest included, by 2 %
        "overlap_small": 1.02 * (r_s + r_l), "overlap_large": 1.02 * 2 * r_l,
        "settle_steps": dv["settle_steps"],
        "rotation_start_step": n0,
        "rotation_steps": rot,
        "omega": 2 * math.pi * f,
        "period": 1.0 / f,
        "wall_speed": 2 * math.pi * f * radius,
        # LIGGGHTS: one prime seed per insertion fix (it refuses a seed used twice)
        "seeds": seeds,
        "fixed_seeds": DRUM_FIXED_SEEDS,
        "start": start,
        "start_file": DRUM_START_FILE if start else None,
        "copied_files": {DRUM_START_FILE: v["start_from"]} if start else {},
        "settled_file": SETTLED_FILE,
        "g": v.get("g", 9.81),
        "steps": steps,
        "dump_every": dump_every,
        "thermo_every": v.get("thermo_every", max(1, steps // 200)),
        "skin": max(0.2 * r_s, 4.0 * 2 * math.pi * f * radius * dt),
        "meshes": {"drum": drum_mesh(radius, length, n_theta=n_theta, n_z=n_z)},
        "mesh_files": {"drum": "drum.stl"},
        "mesh_facets": n_theta,
        "rough": rough,
        "wall_grains": glued,
        "n_wall": n_wall if rough else 0,
        "wall_type": WALL_GRAIN_TYPE,
    }


RECIPES["drum"] = drum


def _checked(recipe: Recipe) -> Recipe:
    """``recipe`` whose plan passes :func:`decks.params.check_plan` (engine integer ranges,
    box size, grain counts) before any template sees it."""
    @functools.wraps(recipe)
    def run(p: Params) -> dict[str, Any]:
        plan = recipe(p)
        check_plan(plan, p)
        return plan
    return run


for _name, _recipe in list(RECIPES.items()):
    RECIPES[_name] = _checked(_recipe)
