"""The thesis's contact model as numbers: collision time, restitution, sound speed.

Linear spring–dashpot with ABSOLUTE damping (thesis §2.2.4–2.2.6, docs/formulas.md §1)::

    F_n = k_n δ − γ_n dδ/dt                     (γ_n in kg/s, not per unit mass)
    t_c = π / sqrt(k_n/m_eff − (γ_n/(2 m_eff))²)
    e_n = exp(−γ_n t_c / (2 m_eff))

Pure functions only: arrays or floats in, floats out.
"""

from __future__ import annotations

import math

PI = math.pi


def effective_mass(m_i: float, m_j: float | None = None) -> float:
    """m_eff = m_i m_j/(m_i + m_j); a wall (``m_j=None``) has infinite mass, so m_eff = m_i."""
    if m_j is None or math.isinf(m_j):
        return m_i
    return m_i * m_j / (m_i + m_j)


def critical_damping(kn: float, m_eff: float) -> float:
    """γ_c = 2 sqrt(k_n m_eff): at or above it the contact is overdamped (no rebound)."""
    return 2.0 * math.sqrt(kn * m_eff)


def collision_time(kn: float, gamma_n: float, m_eff: float) -> float:
    """t_c = π / sqrt(k_n/m_eff − (γ_n/2m_eff)²) (§2.2.6); raises ValueError if overdamped."""
    omega2 = kn / m_eff - (gamma_n / (2.0 * m_eff)) ** 2
    if omega2 <= 0.0:
        raise ValueError("overdamped contact: gamma_n >= 2 sqrt(kn m_eff)")
    return PI / math.sqrt(omega2)


def restitution(kn: float, gamma_n: float, m_eff: float) -> float:
    """e_n = exp(−γ_n t_c/(2 m_eff)) (§2.2.6)."""
    return math.exp(-gamma_n * collision_time(kn, gamma_n, m_eff) / (2.0 * m_eff))


def damping_for_restitution(kn: float, e_n: float, m_eff: float) -> float:
    """Inverse of :func:`restitution`: the γ_n (kg/s) that gives e_n for this pair.

    With a = −ln(e_n)/π, the damping rate b = γ_n/(2 m_eff) solves b/sqrt(ω0² − b²) = a,
    so b = a ω0 / sqrt(1 + a²) with ω0² = k_n/m_eff.
    """
    if not 0.0 < e_n <= 1.0:
        raise ValueError("e_n must be in (0, 1]")
    a = -math.log(e_n) / PI
    return 2.0 * m_eff * a * math.sqrt(kn / m_eff) / math.sqrt(1.0 + a * a)


def sound_speed(d: float, kn: float, m: float) -> float:
    """Newton-column pulse speed c = d sqrt(k_n/m) (§2.3.1), the long-wave limit of a chain."""
    return d * math.sqrt(kn / m)


def sphere_mass(d: float, density: float) -> float:
    """m = ρ π d³/6."""
    return density * PI * d**3 / 6.0


def disc_mass(d: float, areal_density: float) -> float:
    """2D grain: m = σ π d²/4 with σ in kg/m²."""
    return areal_density * PI * d**2 / 4.0


def tangential_stability(gamma_t: float, dt: float, m_eff: float) -> float:
    """γ_t·dt/m_t with m_t = (2/7) m_eff: the explicit-integration number of a tangential
    dashpot on a history (spring) contact; the integrator is stable for it ≲ 2."""
    return gamma_t * dt / ((2.0 / 7.0) * m_eff)


def annex_a_pair(r_i: float, r_j: float, r0: float, k0: float, gamma0: float) -> tuple[float, float]:
    """Per-pair (k_n, γ_n) for polydisperse grains (thesis Annex A).

    The annex writes k_n = k0 R0/R_eff and γ_n = γ0 R_eff²/R0² with 1/R_eff = 1/R_i + 1/R_j,
    and states the aim: keep e_n the same for every pair of species. That aim needs the
    damping ratio γ_n/sqrt(k_n m_eff) to be independent of size; with m_eff ∝ R³ and
    γ_n ∝ R² it holds only for k_n ∝ R_eff (k_n ∝ 1/R_eff makes the ratio grow ∝ R, so big
    grains would be twice as dissipative at R_L = 2R_S). We therefore read the annex's
    stiffness law as k_n = k0 R_eff/R0 (a transcription slip) and keep its damping law; both
    reduce to (k0, γ0) for the pair whose R_eff equals R0. See decks/README.md.
    """
    r_eff = 1.0 / (1.0 / r_i + 1.0 / r_j)
    return k0 * r_eff / r0, gamma0 * (r_eff / r0) ** 2
