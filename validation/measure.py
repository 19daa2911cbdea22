"""Measurements on validation runs: pure functions, arrays in, numbers out.

- :func:`collision_times_and_restitution`: a binary collision's contact duration t_c and
  restitution e_n from sampled overlaps and velocities (thesis §2.2.6).
- :func:`pulse_speed`: the Newton-column pulse speed from each grain's velocity history
  (thesis §2.3.1), to compare with c = d sqrt(k_n/m).

Why the fraction ``ARRIVAL_FRACTION`` of each grain's own peak: in a chain of equal
masses joined by linear springs the front of the pulse has the Airy shape
v_j(t) ≈ A_j Ai(−(t − x_j/c)/τ_j) with a width τ_j ∝ j^{1/3} that grows along the chain
(dispersion). Timing the peak, or any other fixed fraction, picks up a delay ∝ j^{1/3}
that biases the fitted slope. The one point that travels exactly at c is the argument
zero of Ai, where v_j/max v_j = Ai(0)/max Ai = 0.6628: the arrival of that fraction of
each grain's own peak is therefore unbiased at leading order.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np
from scipy import optimize, special


def _airy_fraction() -> float:
    peak = optimize.minimize_scalar(lambda x: -special.airy(x)[0], bounds=(-2, 0), method="bounded")
    return float(special.airy(0.0)[0] / special.airy(peak.x)[0])


#: v/v_max at the point of an Airy front that moves at the long-wave sound speed.
ARRIVAL_FRACTION = _airy_fraction()


@dataclass(frozen=True)
class Collision:
    t_c: float  # s, from the first to the last sample of positive overlap, interpolated
    e_n: float  # |normal relative velocity after| / |before|
    n_contact_samples: int


def _crossing(t: np.ndarray, y: np.ndarray, k: int) -> float:
    """Time where y crosses zero between samples k−1 and k (linear interpolation)."""
    y0, y1 = y[k - 1], y[k]
    return float(t[k - 1] + (t[k] - t[k - 1]) * (-y0) / (y1 - y0))


def collision_times_and_restitution(t: np.ndarray, overlap: np.ndarray,
                                    v_rel: np.ndarray) -> Collision:
    """t_c and e_n of one collision.

    ``overlap`` δ(t) = R_i + R_j − r_ij at times ``t``; ``v_rel`` the normal approach
    velocity. The samples must start before contact and end after separation.
    """
    t, overlap, v_rel = map(np.asarray, (t, overlap, v_rel))
    inside = overlap > 0
    if not inside.any():
        raise ValueError("the grains never touched")
    k_in = int(np.argmax(inside))
    if k_in == 0:
        raise ValueError("the grains overlap at the first sample; start them apart")
    after = np.flatnonzero(~inside[k_in:])
    if after.size == 0:
        raise ValueError("the grains are still in contact at the last sample; run longer")
    k_out = k_in + int(after[0])
    t_c = _crossing(t, overlap, k_out) - _crossing(t, overlap, k_in)
    return Collision(t_c=t_c, e_n=float(abs(v_rel[-1] / v_rel[0])), n_contact_samples=k_out - k_in)


def arrival_times(t: np.ndarray, v: np.ndarray, fraction: float = ARRIVAL_FRACTION) -> np.ndarray:
    """Per grain (columns of ``v``), the first time v reaches ``fraction`` of its own peak.

    Linear interpolation between samples; NaN for a grain that never moves.
    """
    t, v = np.asarray(t, float), np.asarray(v, float)
    out = np.full(v.shape[1], np.nan)
    for j in range(v.shape[1]):
        vj = v[:, j]
        peak = vj.max()
        if peak <= 0:
            continue
        level = fraction * peak
        k = int(np.argmax(vj >= level))
        if k == 0:
            out[j] = t[0]
            continue
        out[j] = t[k - 1] + (t[k] - t[k - 1]) * (level - vj[k - 1]) / (vj[k] - vj[k - 1])
    return out


@dataclass(frozen=True)
class Pulse:
    c: float  # m/s, fitted pulse speed
    c_stderr: float
    n_grains: int  # grains in the fit
    max_residual: float  # s, largest arrival-time misfit
    spreading: float  # s, coefficient b of the j^(1/3) term


def pulse_speed(x: np.ndarray, t: np.ndarray, v: np.ndarray, *, skip_start: int = 5,
                skip_end: int = 5) -> Pulse:
    """Pulse speed from a Newton column: t_j = t0 + x_j/c + b·j^(1/3), least squares.

    ``x`` initial positions of the chain grains (struck end first, spacing d), ``v`` their
    velocity histories (samples × grains). Arrival times are :func:`arrival_times` at
    ``ARRIVAL_FRACTION``. The j^(1/3) term absorbs what is left of the front's dispersive
    broadening (its width grows as j^(1/3)); with damping the front also spreads
    diffusively, which that term absorbs in part. Measured on both engines, this estimator
    stays within 1.1 % of d sqrt(k_n/m) for e_n from 0.4 to 1 over a 100-grain chain,
    where a plain straight-line fit of the same times is off by 4 % (peak times: 2 %).
    The first ``skip_start`` grains (near field of the impact) and the last ``skip_end``
    (reflection at the free end) are left out.
    """
    x = np.asarray(x, float)
    arrive = arrival_times(t, v)
    sel = slice(skip_start, len(x) - skip_end)
    xs, ts = x[sel], arrive[sel]
    if xs.size < 10 or np.isnan(ts).any():
        raise ValueError("too few grains reached by the pulse to fit its speed (need >= 10)")
    spacing = np.median(np.diff(x))
    j = np.round((xs - x[0]) / spacing) + 1.0
    design = np.column_stack([np.ones_like(xs), xs, j ** (1.0 / 3.0)])
    coef, *_ = np.linalg.lstsq(design, ts, rcond=None)
    res = ts - design @ coef
    dof = xs.size - design.shape[1]
    cov = (res @ res / dof) * np.linalg.inv(design.T @ design)
    slowness = coef[1]
    return Pulse(c=float(1.0 / slowness), c_stderr=float(np.sqrt(cov[1, 1]) / slowness**2),
                 n_grains=int(xs.size), max_residual=float(np.max(np.abs(res))),
                 spreading=float(coef[2]))
