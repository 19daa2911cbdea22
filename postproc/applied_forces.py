"""The contact forces a step applied, and a check that a contact dump holds them.

Both engines write a contact (local) dump at the END of a step, after the second half
kick of velocity Verlet, and evaluate each contact's force there again from the
velocities of that moment, v(t+Δt). The step itself applied the force evaluated at the
half-step velocities v(t+Δt/2) = v(t+Δt) − (Δt/2) f/m (ω likewise with τ/I). For a
force that depends on velocity this is a different number; the difference is small for
a viscous normal damping, and of the order of the force itself for the thesis's
regularized Coulomb law (§2.2.6) with γ_t Δt/m_t ≫ 1 (γ_t = 5000 kg/s: ≈ 600), where a
stuck contact's sliding velocity changes sign from one step to the next. In a flowing SSH
cell, measured: the dumped forces leave each grain unbalanced by a median 11 m g and give
σ_xy 30–40 % too small; at the half-step velocities the same law balances every grain to
1.6·10⁻¹⁴ m g (LAMMPS, binary dump) and 6·10⁻¹⁰ m g (LIGGGHTS, text at 16 digits).

:func:`grain_residual` is the law-free check: per grain, the dumped total force f_i
(atom dump ``fx fy fz``: what the step applied) against Σ_j F_ij + m_i g + F_i,walls.
:func:`reevaluate_coulomb` gives the applied forces of the history-free Hooke +
regularized Coulomb law (:class:`CoulombLaw`), the law of both engines' decks with
``tangential = "coulomb"``. A history law (Cundall spring) keeps its state between steps
and cannot be re-evaluated from a dump; its dumped forces are close to the applied ones
(only the damping terms differ), which :func:`grain_residual` shows.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from .coarse_grain import atom_rows
from .contacts import ContactFrame

__all__ = ["CoulombLaw", "Reevaluation", "half_step_velocities", "contact_rows", "reevaluate_coulomb",
           "grain_residual", "has_force_columns", "FORCE_COLUMNS"]

#: The lever arms of ω in the sliding velocity (:class:`CoulombLaw`), and each engine's.
LEVERS = ("radius", "contact")
ENGINE_LEVER = {"lammps": "radius", "liggghts": "contact"}
#: Atom-dump columns the re-evaluation reads beside id, v and ω.
FORCE_COLUMNS = ("fx", "fy", "fz", "tqx", "tqy", "tqz")


@dataclass(frozen=True)
class CoulombLaw:
    """Hooke spring, absolute normal damping and the regularized Coulomb tangential force
    (thesis §2.2.4–2.2.6), history-free:

        F_n = k_n δ − γ_n v_n                   (along n = b/|b|, δ = r_i + r_j − |b|)
        F_t = −min(μ |F_n|, γ_t |v_t|) v_t/|v_t|,  v_t = v_r − (v_r·n) n − w × b,
        w = (r_i ω_i + r_j ω_j)/|b|,  v_r = v_i − v_j,  b = x_i − x_j.

    γ_n, γ_t in kg/s (absolute: the same for every pair of masses). This is LAMMPS's
    ``gran/hooke`` (its damping rates are γ/m_eff of the pair) and LIGGGHTS's
    ``hooke/stiffness tangential no_history absolute_damping on``, term by term, except the
    lever arm of ω in w: LAMMPS takes the radii r_i (``lever = "radius"``), LIGGGHTS the
    distances to the contact point r_i − δ/2 (``lever = "contact"``)."""

    kn: float
    gamma_n: float
    gamma_t: float
    mu: float
    lever: str = "radius"

    def __post_init__(self) -> None:
        for name in ("kn", "gamma_n", "gamma_t", "mu"):
            value = getattr(self, name)
            if not (np.isfinite(value) and value >= 0):
                raise ValueError(f"{name} = {value!r}: must be a finite number >= 0")
        if self.lever not in LEVERS:
            raise ValueError(f"lever = {self.lever!r}: must be one of {', '.join(LEVERS)}")

    @classmethod
    def of_engine(cls, engine: str, **coefficients: float) -> "CoulombLaw":
        """The law as ``engine`` ("lammps" or "liggghts") evaluates it."""
        if engine not in ENGINE_LEVER:
            raise ValueError(f"engine = {engine!r}: must be one of {', '.join(ENGINE_LEVER)}")
        return cls(lever=ENGINE_LEVER[engine], **coefficients)


def half_step_velocities(v: np.ndarray, omega: np.ndarray, force: np.ndarray, torque: np.ndarray,
                         mass: np.ndarray, radius: np.ndarray, dt: float, *,
                         rotation: bool = True) -> tuple[np.ndarray, np.ndarray]:
    """(v, ω) at t + Δt/2 from the end-of-step values: v − (Δt/2) f/m, ω − (Δt/2) τ/I with
    I = (2/5) m r² (solid spheres). ``rotation = False`` (blocked rotation: ω is not
    integrated) leaves ω as it is."""
    m = np.asarray(mass, dtype=float).reshape(-1, 1)
    vh = np.asarray(v, dtype=float) - 0.5 * dt * np.asarray(force, dtype=float) / m
    om = np.asarray(omega, dtype=float)
    if not rotation:
        return vh, om
    inertia = 0.4 * m * np.asarray(radius, dtype=float).reshape(-1, 1) ** 2
    return vh, om - 0.5 * dt * np.asarray(torque, dtype=float) / inertia


def contact_rows(ids: np.ndarray, contacts: ContactFrame) -> tuple[np.ndarray, np.ndarray]:
    """The atom rows of each contact's two grains among ``ids`` (−1: a fixed grain absent
    from the atom dump); computed once a frame and handed to the functions below."""
    return atom_rows(ids, contacts.i), atom_rows(ids, contacts.j)


def _at(values: np.ndarray, rows: np.ndarray, missing) -> np.ndarray:
    out = np.asarray(values, dtype=float)[np.clip(rows, 0, None)]
    out[rows < 0] = missing
    return out


def reevaluate_coulomb(contacts: ContactFrame, ids: np.ndarray, v_half: np.ndarray,
                       omega_half: np.ndarray, radius: np.ndarray, law: CoulombLaw, *,
                       fixed_radius: float, rows: tuple[np.ndarray, np.ndarray] | None = None
                       ) -> np.ndarray:
    """(c, 3) force on i from j of every contact, ``law`` at the half-step velocities
    (:func:`half_step_velocities`) of the grains ``ids`` (radii ``radius``). A grain not
    among ``ids`` is a fixed one (the rough base): at rest, radius ``fixed_radius``.
    ``rows``: :func:`contact_rows` of ``ids``, if already at hand.

    Everything is evaluated afresh, the overlap δ too: the dump must hold the branches to
    full precision (δ ~ 10⁻⁵ d is lost in 6 printed digits; granflow's decks write 16).
    Not the dumped normal force with its damping corrected: LAMMPS evaluates a contact
    with a periodic image at the image's half-step velocity (ghost atoms are not updated
    after the second half kick), so that force is no end-of-step one either."""
    ri_, rj_ = contact_rows(ids, contacts) if rows is None else rows
    b = np.asarray(contacts.branch, dtype=float)
    r = np.linalg.norm(b, axis=1)
    n = b / r[:, None]
    vr = _at(v_half, ri_, 0.0) - _at(v_half, rj_, 0.0)
    wi, wj = _at(omega_half, ri_, 0.0), _at(omega_half, rj_, 0.0)
    rad_i, rad_j = _at(radius, ri_, fixed_radius), _at(radius, rj_, fixed_radius)
    vn = np.einsum("ij,ij->i", vr, n)
    overlap = rad_i + rad_j - r
    fn = law.kn * overlap - law.gamma_n * vn
    arm_i, arm_j = (rad_i, rad_j) if law.lever == "radius" else (rad_i - 0.5 * overlap, rad_j - 0.5 * overlap)
    w = (arm_i[:, None] * wi + arm_j[:, None] * wj) / r[:, None]
    vt = vr - vn[:, None] * n - np.cross(w, b)
    speed = np.linalg.norm(vt, axis=1)
    ft = np.minimum(law.mu * np.abs(fn), law.gamma_t * speed)
    with np.errstate(invalid="ignore", divide="ignore"):
        scale = np.where(speed > 0, ft / np.where(speed > 0, speed, 1.0), 0.0)
    return fn[:, None] * n - scale[:, None] * vt


def grain_residual(ids: np.ndarray, total_force: np.ndarray, mass: np.ndarray, gravity,
                   contacts: ContactFrame, contact_force: np.ndarray | None = None,
                   external: np.ndarray | None = None,
                   rows: tuple[np.ndarray, np.ndarray] | None = None) -> np.ndarray:
    """(n, 3) f_i − (Σ_j F_ij + m_i g + F_i,ext) of the grains ``ids``: zero where the
    contact forces (``contact_force``, default the dumped ``contacts.force``) are those the
    step applied. ``total_force`` (n, 3) the atom dump's f; ``external`` (n, 3) the
    per-grain wall forces (zero if None); ``rows``: :func:`contact_rows`, if at hand."""
    f = np.asarray(contacts.force if contact_force is None else contact_force, dtype=float)
    n = len(np.asarray(ids).ravel())
    ri_, rj_ = contact_rows(ids, contacts) if rows is None else rows
    acc = np.zeros((n, 3))
    for rows, sign in ((ri_, 1.0), (rj_, -1.0)):
        ok = rows >= 0
        for k in range(3):
            acc[:, k] += sign * np.bincount(rows[ok], weights=f[ok, k], minlength=n)
    m = np.asarray(mass, dtype=float).reshape(-1, 1)
    ext = 0.0 if external is None else np.asarray(external, dtype=float)
    return np.asarray(total_force, dtype=float) - (acc + m * np.asarray(gravity, dtype=float) + ext)


@dataclass(frozen=True)
class Reevaluation:
    """How to recover a run's applied contact forces: its ``law``, timestep ``dt``, whether
    rotation is integrated, and the radius of the fixed grains absent from the atom dump."""

    law: CoulombLaw
    dt: float
    fixed_radius: float
    rotation: bool = True

    def forces(self, frame, contacts: ContactFrame, mass: np.ndarray, radius: np.ndarray, *,
               rows: tuple[np.ndarray, np.ndarray] | None = None) -> np.ndarray:
        """(c, 3) applied force on i from j of each contact of ``frame`` (atom-dump columns
        v, ω and :data:`FORCE_COLUMNS`); ``rows``: :func:`contact_rows`, if at hand."""
        col = lambda *names: np.column_stack([frame[n] for n in names])  # noqa: E731
        vh, wh = half_step_velocities(col("vx", "vy", "vz"), col("omegax", "omegay", "omegaz"),
                                      col("fx", "fy", "fz"), col("tqx", "tqy", "tqz"), mass, radius,
                                      self.dt, rotation=self.rotation)
        return reevaluate_coulomb(contacts, frame["id"], vh, wh, radius, self.law,
                                  fixed_radius=self.fixed_radius, rows=rows)


def has_force_columns(frame, *, torque: bool = True) -> bool:
    """Whether the atom frame has f (and τ) per grain."""
    need = FORCE_COLUMNS if torque else FORCE_COLUMNS[:3]
    return all(c in frame for c in need)
