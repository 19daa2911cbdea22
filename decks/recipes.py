"""Per-experiment geometry and run length: what a deck needs beyond the parameters.

One pure function per template, ``Params -> dict`` merged into the template context.
Templates hold the engine syntax; these functions hold the arithmetic (where grains start,
how many steps cover the event), so both engines get the same numbers.
"""

from __future__ import annotations

import math
from typing import Any, Callable

from .params import ParameterError, Params

Recipe = Callable[[Params], dict[str, Any]]


def _steps(t: float, dt: float) -> int:
    return max(1, math.ceil(t / dt))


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
    transit = d / p["sound_speed"]
    gap = 0.05 * v0 * transit
    atoms = [(-d - gap, v0)] + [(i * d, 0.0) for i in range(n)]
    t_end = p.values.get("t_end", gap / v0 + 1.25 * (n + 4) * transit)
    return {
        "atoms": atoms,
        "wall": False,
        "box": (-3 * d, (n + 6) * d, -2 * d, 2 * d, -2 * d, 2 * d),
        "steps": _steps(t_end, dt),
        "dump_every": p.values.get("dump_every", max(1, round(transit / dt / 40))),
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
    g, phi = p.values.get("g", 9.81), math.radians(p.values.get("phi", 0.0))
    nx = max(1, math.floor(L / (BENCH_LATTICE * d) * (1 + 1e-12)))
    a = L / nx
    ny = math.floor(W / a * (1 + 1e-12))
    if ny < 1:
        raise ParameterError(f"W = {p.given['W']}: narrower than one lattice spacing ({a:.4g} m)")
    nz = max(1, round(p["N"] / (nx * ny)))
    y0 = (W - (ny - 1) * a) / 2  # first row's centre
    height = nz * a
    t_settle = p.values.get("t_settle", 0.0)
    settle_steps = _steps(t_settle, dt) if t_settle > 0 else 0
    timed = _steps(p.values.get("t_end", 0.02), dt)
    steps = settle_steps + timed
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


RECIPES: dict[str, Recipe] = {
    "binary_collision": binary_collision,
    "newton_column": newton_column,
    "bench_box": bench_box,
}


#: Time series (kinetic energies, Σ v_x) written by the flow experiments; a resumed run
#: writes ``series.<step>.dat`` beside it.
SERIES_FILE = "series.dat"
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
    rough = p.values.get("base", "rough") == "rough"
    y_start = (1.0 if rough else 0.5) * d + 0.5 * a
    top = y_start + ny * a
    base = []
    if rough:
        bx = max(1, round(L / (BASE_SPACING * d)))
        bz = max(1, round(W / (BASE_SPACING * d)))
        base = [((i + 0.5) * L / bx, 0.0, (k + 0.5) * W / bz) for i in range(bx) for k in range(bz)]
    init = p.values.get("init", "lattice_rest")
    settle = _steps(p["t_settle"], dt) if init == "settle_tilt" else 0
    flow = _steps(p["t_end"], dt)
    steps = settle + flow
    dump_every = max(1, round(p.values.get("dump_dt", p["t_end"] / 50) / dt))
    series_every = max(1, round(p.values.get("series_dt", p["t_end"] / 500) / dt))
    return {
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
        "dump_every": p.values.get("dump_every", dump_every),
        "series_every": series_every,
        "series_file": SERIES_FILE,
        "thermo_every": p.values.get("thermo_every", max(1, steps // 200)),
        "rotation": p.values.get("rotation", True),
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


def supported_periodic(p: Params) -> dict[str, Any]:
    """The 2D periodic cell of the supported regime (thesis §7.2.1).

    x along the flow (periodic, length L), y up, 2D (z periodic, one grain thick). The
    rough base is ``round(L / 1.25 d)`` fixed grains of diameter d centred on y = 0,
    spaced as close to 5/4 d as tiles L; a flat floor at y = −d/2 backs it (no grain
    reaches it through a 0.25 d gap; it only keeps a grain from being lost).

    N = round(h0 L / d²) grains, in ``size_classes`` equal groups of diameters
    d (1 ± polydispersity) (atom types 1..K), shuffled with ``seed``, on a square
    lattice of spacing a ≥ SUPPORTED_LATTICE × the largest diameter that tiles L
    (nx = floor(L / a_min) columns, ceil(N / nx) rows, the last one partial, lowest row
    just clear of the base), each site jittered by up to SUPPORTED_JITTER of the
    narrowest gap. All grains move at v0 along x at t = 0. One areal density σ for all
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
    d_max, d_min = max(diam), min(diam)
    nx = math.floor(L / (SUPPORTED_LATTICE * d_max) * (1 + 1e-12))
    if nx < 1:
        raise ParameterError(f"L = {p.given['L']}: shorter than one start-lattice spacing "
                             f"({SUPPORTED_LATTICE * d_max:.4g} m)")
    a = L / nx
    ny = math.ceil(n / nx)
    counts = [n // k + (1 if i < n % k else 0) for i in range(k)]
    rng = np.random.default_rng(p.values.get("seed", 1))
    types = rng.permutation(np.repeat(np.arange(1, k + 1), counts))
    jitter = SUPPORTED_JITTER * (a - d_max) / 2
    site = np.arange(n)
    y_first = 0.5 * d + 0.5 * a  # lowest row: a/2 above the base grains' tops
    x = (site % nx + 0.5) * a + rng.uniform(-jitter, jitter, n)
    y = y_first + (site // nx) * a + rng.uniform(-jitter, jitter, n)
    x = np.mod(x, L)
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
    nb = max(1, round(L / (BASE_SPACING * d)))
    base_x = [(i + 0.5) * L / nb for i in range(nb)]
    top = y_first + (ny - 1) * a + 0.5 * a
    steps = _steps(p["t_end"], dt)
    dump_every = max(1, round(p.values.get("dump_dt", p["t_end"] / 100) / dt))
    series_every = max(1, round(p.values.get("series_dt", p["t_end"] / 1000) / dt))
    base_type = k + 1
    return {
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
        "base_x": base_x,
        "base_d": d,
        "base_m": m,
        "floor_y": -0.5 * d,
        "box": (0.0, L, -d, top + SUPPORTED_HEADROOM_D * d, -0.5 * d, 0.5 * d),
        "skin": max(SUPPORTED_SKIN_D * d, 4.0 * p["v0"] * dt),
        "t_c_min": t_c_min,
        "steps": steps,
        "dump_every": p.values.get("dump_every", dump_every),
        "series_every": series_every,
        "series_file": SERIES_FILE,
        "thermo_every": p.values.get("thermo_every", max(1, steps // 100)),
    }


RECIPES["supported_periodic"] = supported_periodic
