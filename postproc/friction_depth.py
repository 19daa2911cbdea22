"""Annex B of the thesis (Louge, Valance, Taberlet, Richard & Delannay, Powders and Grains
2005): the SSH force balance refined with the packing-fraction profile.

With s the depth below the free surface, ν(s) the packing fraction and μ_τ(s) the ratio of
shear to normal stress at the side walls, and assuming an isotropic normal stress
(τ_zz = τ_ss), no vertical support by the walls (no Janssen effect) and ν, τ_xs functions
of s only, the momentum balance gives the effective friction on planes of constant s

    μ_eff(s) ≡ −τ_xs/τ_ss = tan φ − σ_μ(s)/W                                   (eq. 7)

with the "friction depth"

    σ_μ(s) = 2 ∫_0^s μ_τ(ζ) [∫_0^ζ ν dθ] dζ / ∫_0^s ν dθ                         (eq. 8)

(the ballistic layer s < 0 left out, as the annex does). For a constant μ_τ and
ν = ν0 + (ν_s − ν0)(1 − e^{−s/ℓ}) with ν0 = 0 (eq. 11):

    σ_μ = s μ_τ [1 − 2(ℓ/s) + 2(ℓ/s)²(1 − e^{−s/ℓ})] / [1 − (ℓ/s)(1 − e^{−s/ℓ})].

The coarse-grained fields measure every term: μ_eff (σ_xy/σ_yy), ν, the wall ratio
μ_τ (the side walls' |ΣF_t|/ΣF_n per slab), and the assumption τ_zz = τ_ss (σ_zz/σ_yy).
:func:`compare` sets the annex's prediction beside the measured μ_eff.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np
from scipy.integrate import cumulative_trapezoid

__all__ = ["friction_depth", "friction_depth_exponential", "effective_friction", "AnnexBComparison",
           "compare"]


def friction_depth(s, nu, mu_tau) -> np.ndarray:
    """σ_μ(s) of eq. 8 by the trapezoid rule on the depths ``s`` (increasing from the free
    surface s = s[0]); ``nu`` and ``mu_tau`` at those depths. NaN where ∫ν = 0."""
    s = np.asarray(s, dtype=float)
    nu = np.asarray(nu, dtype=float)
    mu_tau = np.asarray(mu_tau, dtype=float)
    if s.ndim != 1 or s.size < 2 or nu.shape != s.shape or mu_tau.shape != s.shape:
        raise ValueError("s, nu and mu_tau must be 1-D arrays of one length (>= 2)")
    if np.any(np.diff(s) <= 0):
        raise ValueError("s must increase (depth below the free surface)")
    weight = cumulative_trapezoid(nu, s, initial=0.0)            # ∫_0^s ν
    top = cumulative_trapezoid(mu_tau * weight, s, initial=0.0)  # ∫_0^s μ_τ ∫ν
    with np.errstate(invalid="ignore", divide="ignore"):
        return np.where(weight > 0, 2.0 * top / np.where(weight > 0, weight, 1.0), np.nan)


def friction_depth_exponential(s, mu_tau: float, ell: float) -> np.ndarray:
    """σ_μ of eq. 11: constant μ_τ, ν ∝ 1 − e^{−s/ℓ} (ν0 = 0); s > 0."""
    x = np.asarray(s, dtype=float) / ell
    if np.any(x <= 0):
        raise ValueError("s must be positive")
    q = (1.0 - np.exp(-x)) / x           # (ℓ/s)(1 − e^{−s/ℓ})
    return np.asarray(s, dtype=float) * mu_tau * (1.0 - 2.0 / x + 2.0 * q / x) / (1.0 - q)


def effective_friction(tan_phi: float, sigma_mu, W: float) -> np.ndarray:
    """μ_eff = tan φ − σ_μ/W (eq. 7)."""
    if not W > 0:
        raise ValueError(f"W = {W!r}: must be positive")
    return tan_phi - np.asarray(sigma_mu, dtype=float) / W


@dataclass(frozen=True)
class AnnexBComparison:
    """Measured and predicted μ_eff at the depths ``s`` (m) of the dense part; ``isotropy``
    σ_zz/σ_yy there (the annex assumes 1); ``rms`` and ``mean`` of (measured − predicted)."""

    s: np.ndarray
    mu_measured: np.ndarray
    mu_predicted: np.ndarray
    mu_tau: np.ndarray
    isotropy: np.ndarray
    rms: float
    mean: float

    def summary(self) -> dict[str, float]:
        ok = np.isfinite(self.isotropy)
        return {"points": int(self.s.size), "rms_difference": self.rms, "mean_difference": self.mean,
                "isotropy_mean": float(np.mean(self.isotropy[ok])) if ok.any() else float("nan"),
                "isotropy_min": float(np.min(self.isotropy[ok])) if ok.any() else float("nan"),
                "isotropy_max": float(np.max(self.isotropy[ok])) if ok.any() else float("nan"),
                "mu_tau_mean": float(np.nanmean(self.mu_tau)) if self.mu_tau.size else float("nan")}


def compare(y, nu, mu_measured, sigma_yy, sigma_zz, mu_tau, *, y_surface: float, y_bottom: float,
            tan_phi: float, W: float) -> AnnexBComparison:
    """Annex B's μ_eff (eqs. 7–8, with the measured ν(y) and wall ratio μ_τ(y)) against the
    measured μ_eff = σ_xy/σ_yy, on the profile heights ``y`` (increasing) from the free
    surface ``y_surface`` down to ``y_bottom``; depth s = y_surface − y. The integrals start
    at the free surface (the ballistic layer left out, as in the annex)."""
    y = np.asarray(y, dtype=float)
    keep = (y <= y_surface) & (y >= y_bottom)
    if np.count_nonzero(keep) < 3:
        raise ValueError("fewer than 3 profile points between the free surface and the bottom")
    order = np.argsort(-y[keep])                      # from the surface down
    pick = lambda a: np.asarray(a, dtype=float)[keep][order]  # noqa: E731
    s = y_surface - pick(y)
    nu_s, mt = pick(nu), pick(mu_tau)
    mt = np.where(np.isfinite(mt), mt, 0.0)           # no wall contact in a slab: no wall shear
    if s[0] > 0:                                      # start the integrals at the surface itself
        s = np.concatenate([[0.0], s])
        nu_s, mt = np.concatenate([[0.0], nu_s]), np.concatenate([[mt[0]], mt])
        sl = slice(1, None)
    else:
        sl = slice(None)
    pred = effective_friction(tan_phi, friction_depth(s, nu_s, mt), W)[sl]
    meas = pick(mu_measured)
    with np.errstate(invalid="ignore", divide="ignore"):
        iso = pick(sigma_zz) / pick(sigma_yy)
    diff = meas - pred
    ok = np.isfinite(diff)
    return AnnexBComparison(s[sl], meas, pred, mt[sl], iso,
                            float(np.sqrt(np.mean(diff[ok] ** 2))) if ok.any() else float("nan"),
                            float(np.mean(diff[ok])) if ok.any() else float("nan"))
