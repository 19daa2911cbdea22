"""Speed choices that leave the physics unchanged: the LAMMPS pair style, neighbour lists,
communication and the MPI domain layout. Pure functions; measured in bench/ (bench/README.md).

LAMMPS pair style (see decks/README.md, "Which LAMMPS style"):

- ``pair_style granular`` (hooke, ``damping velocity``, ``linear_nohistory``) takes the
  thesis's ABSOLUTE damping γ_n, γ_t (kg/s) for any pair of grains;
- ``pair_style gran/hooke`` (≈ 1.5× faster, docs/performance.md) takes damping PER UNIT
  EFFECTIVE MASS: its forces are F_n = k_n δ − m_eff γ_n' v_n and F_t = −min(m_eff γ_t' |v_s|, μ|F_n|),
  with m_eff = m_i m_j/(m_i + m_j) (a grain in a ``fix freeze`` group counts as infinitely
  heavy, m_eff = the other's mass). With γ' = γ/m_eff it is the thesis's law exactly
  when m_eff is the same for every contact, i.e. for grains of ONE mass (no fix freeze:
  the rough bases are non-integrated grains of the same mass, so their pairs have
  m_eff = m/2 too); walls (``fix wall/gran hooke``) have m_eff = m, so γ' = γ/m there.

The two styles differ in one more place: ``granular`` applies a pair's tangential force
at the contact point (torque lever arm R − δ/2), ``gran/hooke`` at R, which is the thesis's
M = R_i F ∧ n (§2.2.6). The difference is a relative δ/d of the torques (≈ 10⁻³ at the
thesis's k_n, ≈ 5·10⁻³ in impacts at a softened k_n = 4000 N/m); with rotation blocked the
two give the same trajectories to round-off (tests/test_fast_deck.py), with rotation the
averaged flow agrees within its errors (validation/dt_comparison.md, tc50-granular).

Not exact, so never emitted: ``gran/hooke/history`` for the Cundall spring (its history
update and slip rescaling are the classic ones, not ``linear_history``'s; docs/engines.md:
both lose the friction at the thesis's γ_t), and ``gran/hooke`` with several grain masses
(polydisperse cells: m_eff varies by pair, an absolute γ cannot be written per unit m_eff).
"""

from __future__ import annotations

from typing import Any, Mapping

#: The two LAMMPS pair styles the templater emits.
GRANULAR, GRAN_HOOKE = "granular", "gran/hooke"


def monodisperse(values: Mapping[str, Any]) -> bool:
    """Whether every grain has the one diameter d and mass m (no size classes in use)."""
    return values.get("polydispersity", 0.0) == 0.0 or values.get("size_classes", 1) == 1


def lammps_pair_style(values: Mapping[str, Any], gamma_n: float) -> str:
    """The fastest LAMMPS pair style that gives the thesis's contact law for ``values``.

    ``gran/hooke`` when all of: ``pair_fast`` (default true), one grain mass
    (:func:`monodisperse`), the regularized-Coulomb tangential law (no history) and
    γ_n > 0 (the wall fix stores γ_t as the ratio γ_t/γ_n); otherwise ``granular``.
    """
    fast = (
        values.get("pair_fast", True)
        and monodisperse(values)
        and values.get("tangential", "coulomb") == "coulomb"
        and gamma_n > 0.0
    )
    return GRAN_HOOKE if fast else GRANULAR


def per_unit_mass(gamma: float, m_i: float, m_j: float | None = None) -> float:
    """γ/m_eff: ``gran/hooke``'s damping for an absolute γ (kg/s) on a pair (or a wall).

    m_eff is formed as LAMMPS forms it, m_i m_j/(m_i + m_j) (m_i for a wall), so that
    LAMMPS's m_eff·γ' gives γ back to within an ulp or two.
    """
    m_eff = m_i if m_j is None else m_i * m_j / (m_i + m_j)
    return gamma / m_eff


# --------------------------------------------------------------------------------------
# neighbour lists, communication, domain layout (both engines)
# --------------------------------------------------------------------------------------

#: Neighbour skin in grain diameters. Measured on bench-box (5940 grains, 1 rank, CPU time
#: of 3 x 3000 steps, docs/performance.md): 0.05, 0.1 and 0.2 d within the ±5 % noise of
#: each other on both engines, none measurably faster (0.5 d: 5-30 % slower, docs/engines.md).
SKIN_D = 0.1
#: Rebuild check every step, rebuild only when a grain moved by half the skin: never a
#: missed contact at any dt, and checking costs < 2 % of the loop ("Neigh").
NEIGH_MODIFY = "delay 0 every 1 check yes"
AXES = "xyz"


def neighbour_skin(d: float, minimum: float = 0.0) -> float:
    """The neighbour skin: SKIN_D·d, or ``minimum`` where a recipe needs more."""
    return max(SKIN_D * d, minimum)


def processors_grid(depth_axis: str, dimension: int = 3) -> str:
    """The ``processors`` grid: MPI ranks split along every axis but the flow depth.

    The depth (normal to the base) is where the grains are unevenly spread (dense heap,
    dilute top, empty box above): a split there leaves a rank with the empty part. Along
    the flow (periodic, uniform) and between the side walls the load is even; LAMMPS and
    LIGGGHTS then pick, among the allowed grids, the one with the least cut area (for
    2 ranks in a cell longer than wide: the flow direction). In 2D z is one cell thick.
    """
    if depth_axis not in AXES:
        raise ValueError(f"depth_axis = {depth_axis!r}: must be one of x, y, z")
    grid = ["1" if (a == depth_axis or (dimension == 2 and a == "z")) else "*" for a in AXES]
    return " ".join(grid)


def layout_context(d: float) -> dict[str, Any]:
    """What the templates' neighbour and processors lines need (see the module docstring)."""
    return {"neighbor_skin": neighbour_skin(d), "neigh_modify": NEIGH_MODIFY,
            "processors_grid": processors_grid}
