"""The contact model mapped onto each engine's syntax (see the table in decks/README.md).

Returns plain numbers for the templates; the templates hold the engine syntax. The thesis's
model is a Hooke spring with ABSOLUTE damping γ_n (kg/s) and either a regularized Coulomb
tangential law F_t = −min(γ_t |v_s|, μ|F_n|) or a Cundall spring F_t = −min(k_t |u_t|, μ|F_n|).

- LAMMPS ``pair_style granular``: ``hooke KN GAMMA_N`` with ``damping velocity`` makes the
  damping absolute (the default ``viscoelastic`` scales it by the overlap). Its tangential
  damping is given as a ratio to the normal one: x_γt = γ_t/γ_n.
- LIGGGHTS 3.8 ``model hooke/stiffness`` with ``absolute_damping on`` reads k_n, k_t,
  γ_n, γ_t from ``fix property/global`` entries named kn, kt, gamman_abs, gammat_abs.
"""

from __future__ import annotations

from typing import Any

from .params import Params

ENGINES = ("lammps", "liggghts")
#: Atom types: grains are type 1; LIGGGHTS walls need a type of their own for their material.
GRAIN_TYPE, WALL_TYPE = 1, 2


def contact_context(p: Params, engine: str) -> dict[str, Any]:
    """Numbers the contact-model include of each engine needs."""
    if engine not in ENGINES:
        raise ValueError(f"engine = {engine!r}: must be one of {', '.join(ENGINES)}")
    gamma_n = p.derived["gamma_n"]
    gamma_t = p.values.get("gamma_t", 0.0)
    ctx = {
        "kn": p["kn"],
        "kt": p.derived["kt"],
        "gamma_n": gamma_n,
        "gamma_t": gamma_t,
        "mu": p.values.get("mu", 0.0),
        "mu_wall": p.values.get("mu_wall", p.values.get("mu", 0.0)),
        "history": p.values.get("tangential", "coulomb") == "spring",
        "grain_type": GRAIN_TYPE,
        "wall_type": WALL_TYPE,
    }
    if engine == "lammps":
        ctx["xgammat"] = gamma_t / gamma_n if gamma_n > 0 else 0.0
    return ctx
