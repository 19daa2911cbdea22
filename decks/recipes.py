"""Per-experiment geometry and run length: what a deck needs beyond the parameters.

One pure function per template, ``Params -> dict`` merged into the template context.
Templates hold the engine syntax; these functions hold the arithmetic (where grains start,
how many steps cover the event), so both engines get the same numbers.
"""

from __future__ import annotations

import math
from typing import Any, Callable

from .params import Params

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


RECIPES: dict[str, Recipe] = {
    "binary_collision": binary_collision,
    "newton_column": newton_column,
}
