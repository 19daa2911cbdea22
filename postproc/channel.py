"""Analyses of the open inclined channel (thesis §5.2.1, §5.3): pure functions, arrays in,
numbers out.

Axes are the channel's (base-attached, as the templates tilt gravity, not the geometry):
X along the flow, Y normal to the base (base at Y = 0), positions in metres, velocities
in m/s, angles in degrees. θ is the channel's inclination, φ the free surface's, both
from the horizontal.

Sign convention (ours; the thesis writes φ1 = ⟨arctan(V_Y/V_X)⟩ in "coordinates attached
to the base" without signs). The static heap is thickest upstream, so the free surface
falls faster than the base and a grain flowing parallel to it moves towards the base:
its direction makes the angle α = arctan(V_Y/V_X) < 0 with the base, and φ = θ − α
(φ > θ). A rotation of axes adds the same angle to every direction, so φ1 and φ2 are the
same whether V is taken in base or lab axes; φ3 = arctan(⟨V_Y/V_X⟩), a mean of ratios,
is not: we take the ratio in base axes, as the thesis's wording says.

Contents:

* :func:`phi_estimators` — φ1, φ2, φ3 from grain velocities (§5.2.1);
* :func:`free_surface_profile`, :func:`phi_from_surface` — H(x) and φ from its slope;
* :func:`profiles_along_x`, :func:`max_relative_deviation` — uniformity along the flow;
* :func:`fit_bcre`, :func:`bcre_residual`, :func:`heap_area_from_counts`,
  :func:`heap_angle_from_area`, :func:`gamma_vs_h`, :func:`net_inflow` — heap growth (§5.3);
* :func:`fit_power_law` — Q_tot ∝ W^α at fixed φ (§5.2.4);
* :func:`equivalence_ratio` — Q_per/Q_open (§5.2.3, 9400/9000 at W = 5d, φ = 59°);
* :func:`surface_height_field`, :func:`delta_H`, :func:`wave_speeds` — traffic waves (§5.3.6);
* streaming variants, bit for bit equal to the functions on the frames concatenated, in
  memory flat in the number of frames: :class:`StreamingPhi`, :class:`StreamingSurfaceProfile`,
  :class:`StreamingAlongX`, and their pieces :class:`ExactPercentile` (:func:`exact_percentile`)
  and :class:`PairwiseSum` (numpy's summation order).
"""

from __future__ import annotations

import math
from collections.abc import Sequence
from dataclasses import dataclass

import numpy as np
from scipy.optimize import curve_fit, minimize_scalar
from scipy.signal import savgol_filter

from .fits import _linfit, flowing_thickness, free_surface, power_law, PowerLaw
from .profiles import binned_mean, packing_fraction_profile

__all__ = [
    "phi_estimators",
    "SurfaceProfile",
    "free_surface_profile",
    "SurfaceAngle",
    "phi_from_surface",
    "AlongX",
    "profiles_along_x",
    "max_relative_deviation",
    "BcreFit",
    "bcre_model",
    "fit_bcre",
    "bcre_residual",
    "heap_area_from_counts",
    "heap_angle_from_area",
    "LinearFit",
    "gamma_vs_h",
    "NetInflow",
    "net_inflow",
    "fit_power_law",
    "Ratio",
    "equivalence_ratio",
    "HeightField",
    "surface_height_field",
    "delta_H",
    "WaveSpeeds",
    "wave_speeds",
    "PairwiseSum",
    "ExactPercentile",
    "exact_percentile",
    "StreamingPhi",
    "StreamingSurfaceProfile",
    "StreamingAlongX",
]

# phi_estimators: default threshold of a "flowing" grain, as a fraction of the 99th
# percentile of the speeds (ours: the thesis does not say which grains it averages; the
# creeping heap, ~0.2 % of the surface speed, has random directions and must be left out).
# The 99th percentile stays in the flowing layer while it holds more than 1 % of the
# grains (a 90th would fall into the heap of a thin layer over a deep heap).
FLOWING_FRACTION = 0.1
FLOWING_PERCENTILE = 99.0
# phi2's cell size, thesis §5.2.1 ("cases virtuelles de taille 1.5d").
PHI2_CELL = 1.5


def _arrays(*arrays, names: str) -> list[np.ndarray]:
    out = [np.asarray(a, dtype=float).ravel() for a in arrays]
    sizes = {a.size for a in out}
    if len(sizes) != 1:
        raise ValueError(f"{names} must have the same length, got {[a.size for a in out]}")
    return out


def _edges(values: np.ndarray, bins, name: str) -> np.ndarray:
    if np.ndim(bins) == 0:
        n = int(bins)
        if n < 1:
            raise ValueError(f"{name}: bins = {bins!r} must be ≥ 1")
        return np.linspace(values.min(), values.max() + 1e-12 * max(1.0, abs(values.max())), n + 1)
    edges = np.asarray(bins, dtype=float)
    if edges.ndim != 1 or edges.size < 2 or np.any(np.diff(edges) <= 0):
        raise ValueError(f"{name}: bin edges must be strictly increasing (≥ 2 values)")
    return edges


# --------------------------------------------------------------------------------------
# free-surface angle from velocities (§5.2.1)
# --------------------------------------------------------------------------------------


def phi_estimators(x, y, vx, vy, *, d: float, theta: float, v_min: float | None = None,
                   z=None, min_cell_count: int = 1) -> dict:
    """The three estimators of the free-surface angle φ of thesis §5.2.1, in degrees.

    With α = arctan(V_Y/V_X) the direction of a velocity relative to the base and
    φ = θ − α (module doc for the sign):

    - φ1 = θ − (1/N) Σ_i arctan(V_Y^i/V_X^i), the mean over flowing grains;
    - φ2 = θ − mean over cells of arctan(⟨V_Y⟩/⟨V_X⟩), cells of 1.5 d in (X, Y) (and Z
      when ``z`` is given), ⟨·⟩ the mean over the grains in the cell, cells holding at
      least ``min_cell_count`` flowing grains counted equally;
    - φ3 = θ − arctan((1/N) Σ_i V_Y^i/V_X^i).

    Concatenate several frames' grains to average "sur plusieurs instants" (φ2's cell
    means then are time averages, weighted by occupation). Flowing grains: speed ≥
    ``v_min`` and V_X > 0; ``v_min`` defaults to 0.1 × the 99th percentile of the speeds
    (ours; the thesis does not say). The thesis finds the three within 1°.

    Returns ``{"phi1", "phi2", "phi3", "spread" (max − min), "alpha1" (mean α, degrees),
    "n_grains", "n_cells", "v_min"}``.
    """
    x, y, vx, vy = _arrays(x, y, vx, vy, names="x, y, vx, vy")
    if not d > 0:
        raise ValueError(f"phi_estimators: d = {d!r} must be > 0")
    speed = np.hypot(vx, vy)
    if v_min is None:
        v_min = FLOWING_FRACTION * float(np.percentile(speed, FLOWING_PERCENTILE)) if speed.size else 0.0
    flowing = (speed >= v_min) & (vx > 0) & np.isfinite(speed)
    n = int(np.count_nonzero(flowing))
    if n == 0:
        raise ValueError(f"phi_estimators: no flowing grain (speed ≥ v_min = {v_min:.3g} m/s and V_X > 0)")
    x, y, vx, vy = x[flowing], y[flowing], vx[flowing], vy[flowing]
    alpha1 = float(np.degrees(np.mean(np.arctan(vy / vx))))
    phi3 = theta - float(np.degrees(np.arctan(np.mean(vy / vx))))

    cell = PHI2_CELL * d
    coords = [x, y] if z is None else [x, y, _arrays(z, names="z")[0][flowing]]
    keys = np.stack([np.floor(c / cell).astype(np.int64) for c in coords], axis=1)
    _, inverse, counts = np.unique(keys, axis=0, return_inverse=True, return_counts=True)
    inverse = inverse.ravel()
    sx = np.bincount(inverse, weights=vx)
    sy = np.bincount(inverse, weights=vy)
    ok = (counts >= min_cell_count) & (sx > 0)
    if not np.any(ok):
        raise ValueError(f"phi_estimators: no 1.5d cell holds {min_cell_count} flowing grains")
    phi2 = theta - float(np.degrees(np.mean(np.arctan(sy[ok] / sx[ok]))))
    phi1 = theta - alpha1
    values = (phi1, phi2, phi3)
    return {"phi1": phi1, "phi2": phi2, "phi3": phi3, "spread": max(values) - min(values),
            "alpha1": alpha1, "n_grains": n, "n_cells": int(np.count_nonzero(ok)), "v_min": float(v_min)}


# --------------------------------------------------------------------------------------
# free-surface profile H(x) and φ from its slope
# --------------------------------------------------------------------------------------


@dataclass(frozen=True)
class SurfaceProfile:
    """H(x): free-surface height above the base per X bin (NaN where it cannot be found)."""

    x_centres: np.ndarray
    H: np.ndarray
    count: np.ndarray  # grains per bin
    method: str


def _surface_height(y: np.ndarray, radius: np.ndarray, dy: float, fraction: float,
                    method: str) -> float:
    if y.size == 0:
        return float("nan")
    if method == "top":
        return float(np.max(y + radius))
    lo = float(np.min(y - radius))
    hi = float(np.max(y + radius)) + 2 * dy
    edges = np.arange(lo, hi + dy, dy)
    # relative volume per slab: the cross-section cancels in the half-plateau criterion
    nu = packing_fraction_profile(y, radius, edges, 1.0)
    centres = 0.5 * (edges[:-1] + edges[1:])
    try:
        return free_surface(centres, nu, fraction)
    except ValueError:
        return float("nan")


def free_surface_profile(x, y, *, d: float, bins, radius=None, dy: float | None = None,
                         fraction: float = 0.5, method: str = "packing",
                         min_count: int = 10) -> SurfaceProfile:
    """Free-surface height H(x) in X bins (``bins``: a count over the data's range, or edges).

    ``method="packing"`` (default): in each bin the relative packing profile along Y
    (each sphere's exact volume share in slabs of ``dy``, default d/4,
    :func:`profiles.packing_fraction_profile`) and H = the highest Y where it falls below
    ``fraction`` (½) of its dense plateau (:func:`fits.free_surface`, the periodic
    analysis's definition). With uniform grains below a flat surface at Y_s this is Y_s.
    ``method="top"``: the top Y + R of the highest grain in the bin (simple, but follows
    every saltating grain). ``radius`` defaults to d/2. Bins with fewer than ``min_count``
    grains give NaN. Grains of several frames may be concatenated (time-averaged profile).
    """
    x, y = _arrays(x, y, names="x, y")
    if method not in ("packing", "top"):
        raise ValueError(f"free_surface_profile: method = {method!r} must be 'packing' or 'top'")
    r = np.broadcast_to(np.asarray(d / 2 if radius is None else radius, dtype=float), x.shape)
    dy = d / 4 if dy is None else float(dy)
    edges = _edges(x, bins, "free_surface_profile")
    k = np.searchsorted(edges, x, side="right") - 1
    nb = edges.size - 1
    H = np.full(nb, np.nan)
    count = np.zeros(nb, dtype=int)
    for b in range(nb):
        sel = k == b
        count[b] = int(np.count_nonzero(sel))
        if count[b] >= min_count:
            H[b] = _surface_height(y[sel], r[sel], dy, fraction, method)
    return SurfaceProfile(x_centres=0.5 * (edges[:-1] + edges[1:]), H=H, count=count, method=method)


@dataclass(frozen=True)
class SurfaceAngle:
    """φ from the slope of H(x): φ = θ − arctan(dH/dX), with one standard error."""

    phi: float
    phi_err: float
    slope: float
    slope_err: float
    intercept: float
    n: int


def phi_from_surface(x_centres, H, theta: float) -> SurfaceAngle:
    """Free-surface angle from a straight-line fit H = a + b X (NaN bins dropped).

    In base axes the surface's slope is b = dH/dX = −tan(φ − θ), so φ = θ − arctan b
    (degrees) and σ_φ = σ_b/(1 + b²) (radians → degrees); σ_b is the fit's standard error
    scaled by the residuals (needs ≥ 3 bins for an error).
    """
    x, H = _arrays(x_centres, H, names="x_centres, H")
    ok = np.isfinite(x) & np.isfinite(H)
    if np.count_nonzero(ok) < 2:
        raise ValueError("phi_from_surface needs at least 2 bins with a surface height")
    b, a, b_err, _, _ = _linfit(x[ok], H[ok])
    return SurfaceAngle(phi=theta - math.degrees(math.atan(b)),
                        phi_err=math.degrees(b_err / (1 + b * b)), slope=b, slope_err=b_err,
                        intercept=a, n=int(np.count_nonzero(ok)))


# --------------------------------------------------------------------------------------
# uniformity along the flow
# --------------------------------------------------------------------------------------


@dataclass(frozen=True)
class AlongX:
    """Per X window: free surface ``H``, flowing thickness ``h`` (tangent method, §5.1.2),
    the base of the flowing layer ``y_base`` = H − h, and ``v_surf`` = the mean V_X of the
    grains whose centres lie within one diameter below H (the surface layer a side camera
    follows)."""

    x_centres: np.ndarray
    H: np.ndarray
    h: np.ndarray
    y_base: np.ndarray
    v_surf: np.ndarray
    count: np.ndarray

    def nonuniformity(self, name: str = "h") -> float:
        """max |q − ⟨q⟩| / |⟨q⟩| over the windows for q = ``name`` (h, v_surf, H)."""
        return max_relative_deviation(getattr(self, name))


def max_relative_deviation(values) -> float:
    """max_i |q_i − ⟨q⟩| / |⟨q⟩| over the finite values (the non-uniformity along X)."""
    q = np.asarray(values, dtype=float)
    q = q[np.isfinite(q)]
    if q.size == 0:
        raise ValueError("max_relative_deviation: no finite value")
    mean = float(np.mean(q))
    if mean == 0:
        raise ValueError("max_relative_deviation: the mean is zero")
    return float(np.max(np.abs(q - mean)) / abs(mean))


def profiles_along_x(x, y, vx, *, d: float, x_edges, radius=None, dy: float | None = None,
                     slope_fraction: float = 0.7, window: int = 7,
                     min_count: int = 50) -> AlongX:
    """The flowing layer at several X positions: H, h, V_X at the surface per window.

    In each window [x_edges[k], x_edges[k+1]): H by :func:`free_surface_profile`'s packing
    method, V_X(Y) as per-slab means over slabs of ``dy`` (default d/2) and h = H − y_base
    by :func:`fits.flowing_thickness` (tangent method; ``window`` points for the local
    slope, 7 suits d/2 slabs); v_surf = mean V_X of the centres in [H − d, H). Pass several frames'
    grains of the steady state concatenated (time averages). A window whose profile has no
    surface or no rising V_X raises ValueError naming the window.
    """
    x, y, vx = _arrays(x, y, vx, names="x, y, vx")
    r = np.broadcast_to(np.asarray(d / 2 if radius is None else radius, dtype=float), x.shape)
    dy = d / 2 if dy is None else float(dy)
    edges = _edges(x, x_edges, "profiles_along_x")
    nb = edges.size - 1
    out = {k: np.full(nb, np.nan) for k in ("H", "h", "y_base", "v_surf")}
    count = np.zeros(nb, dtype=int)
    k = np.searchsorted(edges, x, side="right") - 1
    for b in range(nb):
        sel = k == b
        count[b] = int(np.count_nonzero(sel))
        where = f"profiles_along_x: window {b} (x ∈ [{edges[b]:.4g}, {edges[b + 1]:.4g}) m)"
        if count[b] < min_count:
            raise ValueError(f"{where} holds {count[b]} grains, fewer than min_count = {min_count}")
        H = _surface_height(y[sel], r[sel], d / 4, 0.5, "packing")
        if not np.isfinite(H):
            raise ValueError(f"{where}: no free surface (the packing never falls to half its plateau)")
        y_edges = np.arange(0.0, float(np.max(y[sel])) + dy, dy)
        vmean, n = binned_mean(y[sel], vx[sel], y_edges)
        yc = 0.5 * (y_edges[:-1] + y_edges[1:])
        keep = n > 0
        try:
            layer = flowing_thickness(yc[keep], vmean[keep], H, slope_fraction=slope_fraction, window=window)
        except ValueError as exc:
            raise ValueError(f"{where}: {exc}") from exc
        out["H"][b], out["h"][b], out["y_base"][b] = H, layer.h, layer.y_base
        top = sel & (y >= H - d) & (y < H)
        out["v_surf"][b] = float(np.mean(vx[top])) if np.any(top) else float("nan")
    return AlongX(x_centres=0.5 * (edges[:-1] + edges[1:]), count=count, **out)


# --------------------------------------------------------------------------------------
# heap growth, BCRE-type model (§5.3)
# --------------------------------------------------------------------------------------


@dataclass(frozen=True)
class BcreFit:
    """A_t = A_inf (1 − exp(−(t − t0)/tau)) for t ≥ t0 (0 before), γ = 1/τ (thesis eq. 5.5).

    Errors are one standard error from the fit's covariance, scaled by the residuals;
    ``gamma_err`` = tau_err/τ². ``t0_err`` is 0 when t0 was fixed. ``residual_rms`` is the
    RMS of A − model over the fitted points.
    """

    A_inf: float
    tau: float
    gamma: float
    A_inf_err: float
    tau_err: float
    gamma_err: float
    residual_rms: float
    t0: float
    t0_err: float
    t0_fitted: bool
    n: int


def bcre_model(t, A_inf, tau, t0=0.0):
    """A_inf (1 − exp(−(t − t0)/τ)) for t ≥ t0, 0 before."""
    s = np.maximum(np.asarray(t, dtype=float) - t0, 0.0)
    return A_inf * -np.expm1(-s / tau)


def fit_bcre(t, A, *, t0: float | None = 0.0) -> BcreFit:
    """Fit the heap area A(t) with A_inf (1 − e^{−(t−t0)/τ}) (thesis §5.3.3–5.3.4, eq. 5.5).

    ``t0`` a number: fixed (the time the front reaches the end, or 0), and only points with
    t ≥ t0 are fitted, for (A_inf, τ). ``t0=None``: fitted too, over all points, the model
    being 0 before t0 (so a flat start before the heap grows is allowed). Least squares by
    scipy.optimize.curve_fit (trust-region, A_inf > 0, τ > 0), starting from A_inf = the
    mean of the last 10 % of A, τ from the time A reaches (1 − 1/e) of it.
    """
    t, A = _arrays(t, A, names="t, A")
    ok = np.isfinite(t) & np.isfinite(A)
    t, A = t[ok], A[ok]
    order = np.argsort(t)
    t, A = t[order], A[order]
    if t0 is not None:
        keep = t >= t0
        t, A = t[keep], A[keep]
    npar = 2 if t0 is not None else 3
    if t.size < npar + 1:
        raise ValueError(f"fit_bcre needs at least {npar + 1} points (after t ≥ t0), got {t.size}")
    tail = max(1, t.size // 10)
    a_guess = float(np.mean(A[-tail:]))
    if not a_guess > 0:
        raise ValueError("fit_bcre: the area at late times is not positive (no heap?)")
    start = float(t[0]) if t0 is None else float(t0)
    if t0 is None:
        above = np.flatnonzero(A > 0.02 * a_guess)
        start = float(t[above[0]]) if above.size else float(t[0])
    reach = np.flatnonzero(A >= (1 - math.exp(-1)) * a_guess)
    tau_guess = max(float(t[reach[0]]) - start if reach.size else 0.0, (t[-1] - t[0]) / 10)
    scale_t = max(float(t[-1] - t[0]), 1e-300)
    if t0 is None:
        def model(tt, a, tau, t00):
            return bcre_model(tt, a, tau, t00)
        p0 = [a_guess, tau_guess, start]
        bounds = ([0, 1e-9 * scale_t, t[0] - scale_t], [np.inf, np.inf, t[-1]])
    else:
        def model(tt, a, tau):
            return bcre_model(tt, a, tau, t0)
        p0 = [a_guess, tau_guess]
        bounds = ([0, 1e-9 * scale_t], [np.inf, np.inf])
    popt, pcov = curve_fit(model, t, A, p0=p0, bounds=bounds, method="trf",
                           x_scale="jac", xtol=1e-15, ftol=1e-15, gtol=1e-15, max_nfev=20000)
    err = np.sqrt(np.clip(np.diag(pcov), 0, np.inf)) if np.all(np.isfinite(pcov)) else np.full(npar, np.nan)
    resid = A - model(t, *popt)
    a_inf, tau = float(popt[0]), float(popt[1])
    t0_val = float(popt[2]) if t0 is None else float(t0)
    return BcreFit(A_inf=a_inf, tau=tau, gamma=1 / tau, A_inf_err=float(err[0]), tau_err=float(err[1]),
                   gamma_err=float(err[1]) / tau**2, residual_rms=float(np.sqrt(np.mean(resid**2))),
                   t0=t0_val, t0_err=float(err[2]) if t0 is None else 0.0, t0_fitted=t0 is None,
                   n=int(t.size))


def bcre_residual(t, A, fit: BcreFit) -> tuple[np.ndarray, np.ndarray]:
    """(t − t0, (A_inf − A)/A_inf) for t ≥ t0: a straight line of slope −1/τ on a semi-log
    plot if the model holds (Fig. 5.29 inset). Values ≤ 0 (noise above A_inf) are kept;
    drop them before taking the log."""
    t, A = _arrays(t, A, names="t, A")
    keep = t >= fit.t0
    return t[keep] - fit.t0, (fit.A_inf - A[keep]) / fit.A_inf


def heap_area_from_counts(n_channel, *, n_flowing, d: float, nu: float, W: float) -> np.ndarray:
    """Lateral heap area A_t = (N − N_flow) V_grain / (ν W), V_grain = π d³/6 (thesis §5.3.1).

    Assumptions: the heap spans the whole width W with a uniform packing fraction ν (e.g.
    the heap's ν0 from the packing profile, 0.63 in §6.1.1); N_flow (scalar or per
    sample) is the grains in the flowing layer and in flight (from the inlet jet), which
    the thesis neglects (L ≫ h, Fig. 5.27) and we subtract; monodisperse grains. The
    area is in the (X, Y) plane, as the thesis's side view.
    """
    n = np.asarray(n_channel, dtype=float)
    for name, v in (("d", d), ("nu", nu), ("W", W)):
        if not v > 0:
            raise ValueError(f"heap_area_from_counts: {name} = {v!r} must be > 0")
    if not 0 < nu < 1:
        raise ValueError(f"heap_area_from_counts: nu = {nu!r} must lie in (0, 1)")
    return (n - np.asarray(n_flowing, dtype=float)) * (math.pi * d**3 / 6) / (nu * W)


def heap_angle_from_area(A, L: float, theta: float) -> np.ndarray:
    """φ_t = θ + arctan(2 A_t / L²) in degrees (thesis eq. 5.1: A_t = (L²/2) tan(φ_t − θ))."""
    return theta + np.degrees(np.arctan(2 * np.asarray(A, dtype=float) / (L * L)))


@dataclass(frozen=True)
class LinearFit:
    """y = slope·x + intercept (intercept 0 and its error 0 when forced through the origin)."""

    slope: float
    slope_err: float
    intercept: float
    intercept_err: float
    n: int


def gamma_vs_h(gammas, hs, gamma_errs=None, *, through_origin: bool = True) -> LinearFit:
    """Slope of the exchange rate γ = 1/τ against the flowing thickness h (§5.3.5: γ ∝ h,
    slope independent of W).

    ``through_origin=True`` (the thesis's proportionality): slope = Σ w γ h / Σ w h²,
    σ² = s²/Σ w h² with s² = Σ w (γ − slope·h)²/(n − 1) (weights w = 1/σ_γ² when
    ``gamma_errs`` are given, else 1; s² keeps the error honest when the errors are off).
    Otherwise an ordinary straight line (fits._linfit).
    """
    g, h = _arrays(gammas, hs, names="gammas, hs")
    w = np.ones_like(g) if gamma_errs is None else 1 / np.asarray(gamma_errs, dtype=float).ravel() ** 2
    if g.size < 2:
        raise ValueError("gamma_vs_h needs at least 2 runs")
    if not through_origin:
        a, b, a_err, b_err, _ = _linfit(h, g, np.sqrt(w))
        return LinearFit(a, a_err, b, b_err, int(g.size))
    shh = float(np.sum(w * h * h))
    if shh <= 0:
        raise ValueError("gamma_vs_h: all h are zero")
    slope = float(np.sum(w * g * h) / shh)
    s2 = float(np.sum(w * (g - slope * h) ** 2) / (g.size - 1))
    return LinearFit(slope, math.sqrt(s2 / shh), 0.0, 0.0, int(g.size))


@dataclass(frozen=True)
class NetInflow:
    """Q_in, Q_out and Q_SSH = Q_in − Q_out (grains/s) at the sample times (§5.3.2, Fig. 5.28)."""

    t: np.ndarray
    Q_in: np.ndarray
    Q_out: np.ndarray
    Q_ssh: np.ndarray
    window: int


def net_inflow(t, n_in, n_out, *, window: int = 11) -> NetInflow:
    """Rates from cumulative counts of inserted and removed grains, by a smoothed derivative.

    Q(t_k) is the slope of the least-squares line through the ``window`` (odd) samples
    centred on t_k (Savitzky–Golay of order 1, scipy.signal.savgol_filter; at the ends
    the first and last windows' lines): exact for counts linear in t; integer counts
    (floor errors in [0, 1)) move it by at most 1.5/(window·Δt) grains/s; smooth
    curvature by n'''·Δt²·(3 window² − 7)/120 at leading order. Needs uniformly spaced t
    (the run-time series is).
    """
    t, n_in, n_out = _arrays(t, n_in, n_out, names="t, n_in, n_out")
    if window < 3 or window % 2 == 0:
        raise ValueError(f"net_inflow: window = {window} must be an odd number ≥ 3")
    if t.size < window:
        raise ValueError(f"net_inflow: {t.size} samples, fewer than window = {window}")
    dt = np.diff(t)
    if not np.all(dt > 0) or np.ptp(dt) > 1e-6 * dt.mean():
        raise ValueError("net_inflow: t must be uniformly spaced and increasing")
    step = float(dt.mean())

    def rate(n):
        return savgol_filter(n, window, 1, deriv=1, delta=step, mode="interp")

    q_in, q_out = rate(n_in), rate(n_out)
    return NetInflow(t=t, Q_in=q_in, Q_out=q_out, Q_ssh=q_in - q_out, window=window)


# --------------------------------------------------------------------------------------
# flow rate vs width, open-vs-periodic equivalence
# --------------------------------------------------------------------------------------


def fit_power_law(W, Q) -> PowerLaw:
    """Q_tot = C W^α at fixed φ by log-log least squares (thesis §5.2.4: α ≈ 3.7–3.9 in
    simulation, 2 with sand); :func:`fits.power_law`, exponent_err one standard error."""
    return power_law(W, Q)


@dataclass(frozen=True)
class Ratio:
    value: float
    err: float


def equivalence_ratio(Q_open: float, Q_per: float, errors: tuple[float, float] = (0.0, 0.0)) -> Ratio:
    """Q_per/Q_open with σ = r √((σ_open/Q_open)² + (σ_per/Q_per)²) (independent errors).

    Thesis §5.2.3: Q_open = 9000 part/s gives φ = 59° ± 1°, the periodic cell at 59° gives
    9400 (8800 at 58°, 10 100 at 60°): r = 1.044. ``errors`` = (σ_open, σ_per).
    """
    if not (Q_open > 0 and Q_per > 0):
        raise ValueError(f"equivalence_ratio: flow rates must be > 0, got {Q_open!r}, {Q_per!r}")
    s_open, s_per = errors
    r = Q_per / Q_open
    return Ratio(r, r * math.hypot(s_open / Q_open, s_per / Q_per))


# --------------------------------------------------------------------------------------
# traffic waves (§5.3.6)
# --------------------------------------------------------------------------------------


@dataclass(frozen=True)
class HeightField:
    """H(x, t): ``H[j, i]`` the surface height at time t[j] in the X bin centred on x[i]."""

    x: np.ndarray
    t: np.ndarray
    H: np.ndarray


def surface_height_field(times: Sequence[float], xs: Sequence, ys: Sequence, *, d: float,
                         x_edges, radius=None, method: str = "packing", min_count: int = 10) -> HeightField:
    """H(x, t) from one frame per time: ``xs[j]``, ``ys[j]`` the grains' X and Y at times[j]
    (:func:`free_surface_profile` per frame, on the common ``x_edges``)."""
    if not (len(times) == len(xs) == len(ys)):
        raise ValueError("surface_height_field: times, xs and ys must have one entry per frame")
    if np.ndim(x_edges) != 1:
        raise ValueError("surface_height_field: x_edges must be an array of bin edges (shared by all frames)")
    edges = _edges(np.asarray(x_edges, dtype=float), x_edges, "surface_height_field")
    rows = []
    for x, y in zip(xs, ys):
        p = free_surface_profile(x, y, d=d, bins=edges, radius=radius, method=method, min_count=min_count)
        rows.append(p.H)
    return HeightField(x=0.5 * (edges[:-1] + edges[1:]), t=np.asarray(times, dtype=float),
                       H=np.array(rows).reshape(len(times), edges.size - 1))


def delta_H(H) -> np.ndarray:
    """δH(x, t) = H(x, t) − ⟨H(x)⟩_t (thesis §5.3.6); rows are times, NaN ignored in the mean."""
    H = np.asarray(H, dtype=float)
    return H - np.nanmean(H, axis=0, keepdims=True)


@dataclass(frozen=True)
class WaveSpeeds:
    """Speeds of the two families of structures in δH(x, t) (m/s, + downstream).

    ``v_surf`` > 0 (thin near-vertical lines: surface features carried by the flow) and
    ``v_up`` < 0 (wide oblique bands travelling upstream), each the maximum of the
    semblance S(c); ``*_width`` the half width at half maximum of that peak (the speed
    resolution); ``speeds``/``semblance`` the scanned curve (for a plot).
    """

    v_surf: float
    v_up: float
    semblance_surf: float
    semblance_up: float
    v_surf_width: float
    v_up_width: float
    speeds: np.ndarray
    semblance: np.ndarray


def _semblance(field: np.ndarray, x: np.ndarray, t: np.ndarray, c: float, min_frames: int) -> float:
    """S(c) = Σ_ξ (Σ_j u_j)² / Σ_ξ (n_ξ Σ_j u_j²), u_j = δH(ξ + c t_j, t_j) (linear interpolation),
    over the lines ξ = x − c t crossing at least ``min_frames`` frames: 1 when δH is a
    pattern travelling at c, ≈ 1/n for uncorrelated values."""
    dx = x[1] - x[0]
    tt = t - t[0]
    shift = c * tt
    xi = np.arange(x[0] - max(shift.max(), 0.0), x[-1] - min(shift.min(), 0.0) + dx, dx)
    pos = (xi[None, :] + shift[:, None] - x[0]) / dx  # fractional index, (nt, nxi)
    i0 = np.floor(pos).astype(np.int64)
    frac = pos - i0
    inside = (i0 >= 0) & (i0 < x.size - 1)
    i0c = np.clip(i0, 0, x.size - 2)
    rows = np.arange(t.size)[:, None]
    u = (1 - frac) * field[rows, i0c] + frac * field[rows, i0c + 1]
    valid = inside & np.isfinite(u)
    u = np.where(valid, u, 0.0)
    n = valid.sum(axis=0)
    use = n >= min_frames
    if not np.any(use):
        return float("nan")
    num = (u[:, use].sum(axis=0) ** 2).sum()
    den = (n[use] * (u[:, use] ** 2).sum(axis=0)).sum()
    return float(num / den) if den > 0 else float("nan")


def wave_speeds(dH, x, t, *, v_max: float | None = None, v_min: float | None = None,
                n_speeds: int = 400, min_frames: int | None = None) -> WaveSpeeds:
    """Estimate v_surf and v_up from δH(x, t) by a slant stack (a Radon transform over slopes).

    For a trial speed c, the field is read along the lines x = ξ + c t and the semblance
    S(c) (:func:`_semblance`) measures how constant δH is along them; a pattern
    travelling at c0 gives S(c0) = 1 and, since S is even about c0 for a wave train,
    an unbiased peak. The speeds are scanned on a logarithmic grid of ``n_speeds`` per
    sign between ``v_min`` (default: one X bin over the whole record, slower is
    indistinguishable from still) and ``v_max`` (default: the X span crossed in
    ``min_frames`` frames, so that every line is seen in at least that many frames,
    default max(8, nt/10)); the best grid point of each sign is refined by a bounded
    scalar maximisation. A strictly periodic pattern of wavelength λ also aligns at
    c0 + m λ/Δt: keep v_max below λ/Δt (irregular surface features do not alias).

    ``dH`` is (nt, nx) with rows at times ``t`` (uniform spacing not needed) and columns at
    uniformly spaced ``x``; NaN cells are skipped.
    """
    field = np.asarray(dH, dtype=float)
    x = np.asarray(x, dtype=float).ravel()
    t = np.asarray(t, dtype=float).ravel()
    if field.shape != (t.size, x.size):
        raise ValueError(f"wave_speeds: dH has shape {field.shape}, expected (len(t), len(x)) = {(t.size, x.size)}")
    if x.size < 3 or t.size < 3:
        raise ValueError("wave_speeds needs at least 3 positions and 3 times")
    dx = np.diff(x)
    if np.ptp(dx) > 1e-6 * abs(dx.mean()) or dx.mean() <= 0:
        raise ValueError("wave_speeds: x must be uniformly spaced and increasing")
    if np.any(np.diff(t) <= 0):
        raise ValueError("wave_speeds: t must be increasing")
    span_x, span_t = float(x[-1] - x[0]), float(t[-1] - t[0])
    dt = span_t / (t.size - 1)
    if min_frames is None:
        min_frames = max(8, t.size // 10)
    v_max = span_x / (min_frames * dt) if v_max is None else float(v_max)
    v_min = float(dx.mean()) / span_t if v_min is None else float(v_min)
    if not 0 < v_min < v_max:
        raise ValueError(f"wave_speeds: need 0 < v_min ({v_min:.3g}) < v_max ({v_max:.3g}) m/s")
    mags = np.geomspace(v_min, v_max, n_speeds)
    speeds = np.concatenate([-mags[::-1], mags])
    if t.size < min_frames:
        raise ValueError(f"wave_speeds: {t.size} frames, fewer than min_frames = {min_frames}")
    S = np.array([_semblance(field, x, t, c, min_frames) for c in speeds])
    for sign, name in ((1, "downstream"), (-1, "upstream")):
        if not np.any(np.isfinite(S[np.sign(speeds) == sign])):
            raise ValueError(f"wave_speeds: no {name} line crosses {min_frames} frames with data "
                             "(δH all NaN, or too few frames)")

    def best(sign: int) -> tuple[float, float, float]:
        side = np.flatnonzero(np.sign(speeds) == sign)
        s_side = np.where(np.isfinite(S[side]), S[side], -np.inf)
        k = int(np.argmax(s_side))
        j = side[k]
        lo = speeds[side[max(k - 1, 0)]]
        hi = speeds[side[min(k + 1, side.size - 1)]]
        res = minimize_scalar(lambda c: -_semblance(field, x, t, c, min_frames),
                              bounds=(min(lo, hi), max(lo, hi)), method="bounded",
                              options={"xatol": 1e-6 * abs(speeds[j])})
        c_best, s_best = (float(res.x), float(-res.fun)) if -res.fun >= S[j] else (float(speeds[j]), float(S[j]))
        # half width at half maximum on the grid, around the peak
        half = 0.5 * s_best
        a = k
        while a > 0 and s_side[a - 1] >= half:
            a -= 1
        b = k
        while b < side.size - 1 and s_side[b + 1] >= half:
            b += 1
        width = 0.5 * abs(speeds[side[b]] - speeds[side[a]])
        return c_best, s_best, float(width)

    v_up, s_up, w_up = best(-1)
    v_surf, s_surf, w_surf = best(+1)
    return WaveSpeeds(v_surf=v_surf, v_up=v_up, semblance_surf=s_surf, semblance_up=s_up,
                      v_surf_width=w_surf, v_up_width=w_up, speeds=speeds, semblance=S)


# --------------------------------------------------------------------------------------
# streaming variants: the same numbers from frames fed one at a time, in bounded memory
# --------------------------------------------------------------------------------------
#
# Each streaming class equals its whole-array function above BIT FOR BIT on the frames'
# grains concatenated in feeding order, holding per-bin/per-cell accumulators only (not
# the grains). To match numpy's rounding they reproduce its summation orders: bincount's
# (and np.add.at's) sequential per-slab sums, packing_fraction_profile's chunked sums,
# and np.add.reduce's pairwise tree (:class:`PairwiseSum`, which needs the count first:
# hence the extra passes). Protocol: ``passes``; for p in range(passes): ``add(p, ...)``
# for every frame, then ``end_pass(p)``; then ``result()``.

_PW_BLOCK = 128  # numpy's PW_BLOCKSIZE (pairwise summation leaves)


def _pairwise_leaf(a: np.ndarray) -> float:
    """numpy's pairwise_sum on a leaf of ≤ 128 values (8 lanes, then the rest in order)."""
    n = a.size
    if n < 8:
        res = 0.0
        for v in a.tolist():
            res += v
        return res
    r = a[:8].copy()
    m = n - n % 8
    for i in range(8, m, 8):
        r += a[i:i + 8]
    res = float(((r[0] + r[1]) + (r[2] + r[3])) + ((r[4] + r[5]) + (r[6] + r[7])))
    for v in a[m:].tolist():
        res += v
    return res


def _pairwise_tree(n: int):
    """Generator: asks (yields) for the sizes of numpy's pairwise leaves in order, receives
    each leaf's values, returns the sum combined as numpy's recursion does."""
    if n <= _PW_BLOCK:
        a = yield n
        return _pairwise_leaf(a)
    n2 = n // 2
    n2 -= n2 % 8
    left = yield from _pairwise_tree(n2)
    right = yield from _pairwise_tree(n - n2)
    return left + right


class PairwiseSum:
    """``np.add.reduce`` (hence ``np.sum``, ``np.mean``'s sum) of ``n`` float64 values fed in
    order, in pieces, bit for bit: numpy sums a contiguous array by a pairwise tree fixed by
    n, so n must be known before the first value (count in an earlier pass). Memory: one
    leaf (≤ 128 values) plus the piece being fed."""

    def __init__(self, n: int) -> None:
        self.n, self.fed = int(n), 0
        self._buf = np.zeros(0)
        self._sum: float | None = 0.0 if self.n == 0 else None
        if self.n:
            self._gen = _pairwise_tree(self.n)
            self._need = next(self._gen)

    def add(self, values) -> None:
        v = np.asarray(values, dtype=float).ravel()
        self.fed += v.size
        if self.fed > self.n:
            raise ValueError(f"PairwiseSum: {self.fed} values fed, more than n = {self.n}")
        buf = np.concatenate([self._buf, v]) if self._buf.size else v
        at = 0
        while self._sum is None and buf.size - at >= self._need:
            leaf = buf[at:at + self._need]
            at += self._need
            try:
                self._need = self._gen.send(leaf)
            except StopIteration as stop:
                self._sum = float(stop.value)
        self._buf = buf[at:].copy()

    @property
    def value(self) -> float:
        if self._sum is None:
            raise ValueError(f"PairwiseSum: {self.fed} of {self.n} values fed")
        return self._sum

    def mean(self) -> np.float64:
        """np.mean's value: the sum divided by n (NaN for n = 0, as np.mean warns)."""
        with np.errstate(invalid="ignore", divide="ignore"):
            return np.float64(self.value) / self.n if self.n else np.float64(np.nan)


def _order_keys(v: np.ndarray) -> np.ndarray:
    """uint64 keys in the order of the float64 values (no NaN): sign flipped for ≥ 0,
    all bits flipped for < 0."""
    b = np.ascontiguousarray(v, dtype=np.float64).view(np.uint64)
    neg = (b >> np.uint64(63)).astype(bool)
    return np.where(neg, ~b, b | np.uint64(1 << 63))


class ExactPercentile:
    """``np.percentile(values, q)`` (method "linear") of values streamed in three passes,
    bit for bit, in bounded memory.

    The float64 values are mapped to integers in the same order (their bits, sign
    adjusted). Pass 0 counts them by the top 16 bits of that key (65 536 bins); the ranks
    numpy's linear interpolation needs (⌊(n − 1) q⌋ and the next) fall in known bins;
    pass 1 counts the values of those bins by the next 16 bits; pass 2 keeps the distinct
    values (with their counts: ties cost nothing) sharing the rank's 32-bit prefix, a
    range of relative width ~1e-6, and picks the ranks exactly; the result is
    interpolated as numpy does (``_lerp``). A NaN anywhere gives NaN, as numpy."""

    passes = 3
    _B = 16

    def __init__(self, q: float) -> None:
        self.q = float(np.true_divide(q, 100))
        if not 0 <= self.q <= 1:
            raise ValueError(f"ExactPercentile: q = {q!r} must lie in [0, 100]")
        self.n = 0
        self.n_nan = 0
        self._counts = np.zeros(1 << self._B, dtype=np.int64)
        self._targets: list[list] = []  # per rank: [prefix, prefix bits, rank within prefix]
        self._level2: dict[int, np.ndarray] = {}
        self._cands: dict[int, tuple[np.ndarray, np.ndarray]] = {}
        self._value: float | None = None

    def _keys(self, values) -> np.ndarray:
        v = np.asarray(values, dtype=float).ravel()
        return _order_keys(v[~np.isnan(v)])

    def add(self, pass_index: int, values) -> None:
        if pass_index == 0:
            v = np.asarray(values, dtype=float).ravel()
            self.n += v.size
            nan = np.isnan(v)
            self.n_nan += int(np.count_nonzero(nan))
            k = _order_keys(v[~nan])
            self._counts += np.bincount((k >> np.uint64(64 - self._B)).astype(np.int64),
                                        minlength=1 << self._B)
        elif self.n_nan or not self._targets:
            return
        elif pass_index == 1:
            k = self._keys(values)
            top = k >> np.uint64(64 - self._B)
            for prefix in self._level2:
                sel = top == np.uint64(prefix)
                if np.any(sel):
                    nxt = ((k[sel] >> np.uint64(64 - 2 * self._B)) & np.uint64((1 << self._B) - 1))
                    self._level2[prefix] += np.bincount(nxt.astype(np.int64), minlength=1 << self._B)
        elif pass_index == 2:
            v = np.asarray(values, dtype=float).ravel()
            v = v[~np.isnan(v)]
            k = _order_keys(v)
            top = k >> np.uint64(64 - 2 * self._B)
            for prefix, (vals, cnt) in self._cands.items():
                sel = top == np.uint64(prefix)
                if np.any(sel):
                    u, c = np.unique(v[sel], return_counts=True)
                    allv, inv = np.unique(np.concatenate([vals, u]), return_inverse=True)
                    allc = np.zeros(allv.size, dtype=np.int64)
                    np.add.at(allc, inv.ravel(), np.concatenate([cnt, c]))
                    self._cands[prefix] = (allv, allc)

    @staticmethod
    def _locate(counts: np.ndarray, rank: int) -> tuple[int, int]:
        cum = np.cumsum(counts)
        b = int(np.searchsorted(cum, rank, side="right"))
        return b, rank - (int(cum[b - 1]) if b else 0)

    def end_pass(self, pass_index: int) -> None:
        valid = self.n - self.n_nan
        if self.n_nan or valid == 0:
            if pass_index == self.passes - 1:
                self._value = float("nan")
            return
        if pass_index == 0:
            virtual = (valid - 1) * self.q
            prev = math.floor(virtual)
            if virtual >= valid - 1:
                ranks = [valid - 1, valid - 1]
            elif virtual < 0:
                ranks = [0, 0]
            else:
                ranks = [prev, prev + 1]
            self._gamma = virtual - prev if virtual < valid - 1 else 0.0
            for r in ranks:
                b, within = self._locate(self._counts, r)
                self._targets.append([b, within])
                self._level2.setdefault(b, np.zeros(1 << self._B, dtype=np.int64))
            del self._counts
        elif pass_index == 1:
            for t in self._targets:
                b2, within = self._locate(self._level2[t[0]], t[1])
                t[0], t[1] = (t[0] << self._B) | b2, within
                self._cands.setdefault(t[0], (np.zeros(0), np.zeros(0, dtype=np.int64)))
            self._level2.clear()
        elif pass_index == 2:
            picked = []
            for prefix, within in self._targets:
                vals, cnt = self._cands[prefix]
                picked.append(vals[int(np.searchsorted(np.cumsum(cnt), within, side="right"))])
            a, b = np.float64(picked[0]), np.float64(picked[1])
            t = np.float64(self._gamma)
            diff = b - a
            self._value = float(b - diff * (1 - t) if t >= 0.5 else a + diff * t)
            self._cands.clear()

    @property
    def value(self) -> float:
        if self._value is None:
            raise ValueError("ExactPercentile: not all passes done")
        return self._value


def exact_percentile(chunks, q: float) -> float:
    """np.percentile(np.concatenate(chunks), q) by :class:`ExactPercentile` over the chunks
    (a sequence, read three times), bit for bit."""
    p = ExactPercentile(q)
    for k in range(p.passes):
        for c in chunks:
            p.add(k, c)
        p.end_pass(k)
    return p.value


class _PackedSurfaces:
    """:func:`_surface_height`'s "packing" free surface of each of ``nb`` groups of grains
    (X bins), streamed in three passes: 0 the count and the range of y ∓ R (the slabs),
    1 the largest number of slabs a grain touches (packing_fraction_profile's chunk),
    2 the volume shares, summed in packing_fraction_profile's order."""

    passes = 3

    def __init__(self, nb: int, dy: float, fraction: float) -> None:
        self.nb, self.dy, self.fraction = nb, float(dy), float(fraction)
        self.count = np.zeros(nb, dtype=int)
        self.lo = np.full(nb, np.inf)
        self.hi = np.full(nb, -np.inf)
        self.span = np.ones(nb, dtype=np.int64)
        self.H = np.full(nb, np.nan)

    def _first_last(self, b: int, y: np.ndarray, r: np.ndarray):
        from .profiles import _searchsorted

        edges, nslab = self.edges[b], self.edges[b].size - 1
        bottom = y - r
        first = np.clip(_searchsorted(edges, bottom, "right") - 1, 0, nslab - 1)
        last = np.clip(_searchsorted(edges, y + r, "left") - 1, 0, nslab - 1)
        return edges, nslab, bottom, first, last

    def add(self, pass_index: int, b: int, y: np.ndarray, r: np.ndarray) -> None:
        if y.size == 0:
            return
        if pass_index == 0:
            self.count[b] += y.size
            self.lo[b] = min(self.lo[b], float(np.min(y - r)))
            self.hi[b] = max(self.hi[b], float(np.max(y + r)))
        elif pass_index == 1:
            _, _, _, first, last = self._first_last(b, y, r)
            self.span[b] = max(self.span[b], int(np.max(last - first) + 1))
        else:
            from .profiles import _BELOW

            edges, nslab, bottom, first, last = self._first_last(b, y, r)
            span = int(max(np.max(last - first) + 1, 1))
            k = np.minimum(first[:, None] + np.arange(span + 1), nslab)
            rr = r[:, None]
            measure = _BELOW[3](np.clip(edges[k] - bottom[:, None], 0.0, 2.0 * rr), rr)
            share = np.diff(measure, axis=1)
            slab = np.minimum(k[:, :-1], nslab - 1)
            # packing_fraction_profile adds bincount(chunk) to the total chunk by chunk:
            # a chunk's own sum is sequential (np.add.at), then added to the total.
            at = 0
            while at < y.size:
                room = self.chunk[b] - self.in_chunk[b]
                part = slice(at, at + room)
                np.add.at(self.cur[b], slab[part].ravel(), share[part].ravel())
                took = min(room, y.size - at)
                at += took
                self.in_chunk[b] += took
                if self.in_chunk[b] == self.chunk[b]:
                    self.total[b] += self.cur[b]
                    self.cur[b][:] = 0.0
                    self.in_chunk[b] = 0

    def end_pass(self, pass_index: int) -> None:
        from .profiles import _CHUNK_PAIRS

        if pass_index == 0:
            dy = self.dy
            self.edges = [np.arange(self.lo[b], self.hi[b] + 2 * dy + dy, dy) if self.count[b] else None
                          for b in range(self.nb)]
        elif pass_index == 1:
            self.chunk = [max(1, _CHUNK_PAIRS // (int(s) + 1)) for s in self.span]
            self.in_chunk = [0] * self.nb
            self.total = [None if e is None else np.zeros(e.size - 1) for e in self.edges]
            self.cur = [None if e is None else np.zeros(e.size - 1) for e in self.edges]
        else:
            for b in range(self.nb):
                if self.count[b] == 0:
                    continue
                if self.in_chunk[b]:
                    self.total[b] += self.cur[b]
                edges = self.edges[b]
                nu = self.total[b] / (1.0 * np.diff(edges))
                try:
                    self.H[b] = free_surface(0.5 * (edges[:-1] + edges[1:]), nu, self.fraction)
                except ValueError:
                    self.H[b] = float("nan")
            del self.total, self.cur


def _bin_of(x: np.ndarray, edges: np.ndarray) -> np.ndarray:
    return np.searchsorted(edges, x, side="right") - 1


class StreamingSurfaceProfile:
    """:func:`free_surface_profile` (method "packing") of grains fed frame by frame, in
    three passes (:class:`_PackedSurfaces`); ``result()`` is the SurfaceProfile the
    function gives on the frames concatenated. ``bins``: the X edges."""

    passes = 3

    def __init__(self, *, d: float, bins, dy: float | None = None, fraction: float = 0.5,
                 min_count: int = 10) -> None:
        self.d = d
        self.edges = np.asarray(bins, dtype=float)
        _edges(self.edges, self.edges, "free_surface_profile")
        self.min_count = min_count
        self.surf = _PackedSurfaces(self.edges.size - 1, d / 4 if dy is None else float(dy), fraction)

    def add(self, pass_index: int, x, y, radius=None) -> None:
        x, y = _arrays(x, y, names="x, y")
        r = np.broadcast_to(np.asarray(self.d / 2 if radius is None else radius, dtype=float), x.shape)
        k = _bin_of(x, self.edges)
        for b in range(self.surf.nb):
            sel = k == b
            self.surf.add(pass_index, b, y[sel], r[sel])

    def end_pass(self, pass_index: int) -> None:
        self.surf.end_pass(pass_index)

    def result(self) -> SurfaceProfile:
        s = self.surf
        H = np.where(s.count >= self.min_count, s.H, np.nan)
        return SurfaceProfile(x_centres=0.5 * (self.edges[:-1] + self.edges[1:]), H=H,
                              count=s.count.copy(), method="packing")


class StreamingAlongX:
    """:func:`profiles_along_x` of grains fed frame by frame, in five passes: 0–2 each
    window's free surface (:class:`_PackedSurfaces`; pass 0 also the top centre, pass 1
    the per-slab sums of V_X, in bincount's order); after pass 2 h and y_base (the same
    ValueErrors as the function, window by window); 3 the count and 4 the pairwise sum
    of the V_X of the surface layer [H − d, H) (np.mean's order needs the count).
    ``partial()`` after pass 2 gives H, h, y_base (v_surf NaN); ``result()`` after pass 4."""

    passes = 5

    def __init__(self, *, d: float, x_edges, dy: float | None = None, slope_fraction: float = 0.7,
                 window: int = 7, min_count: int = 50) -> None:
        self.d = d
        self.edges = _edges(np.asarray(x_edges, dtype=float), x_edges, "profiles_along_x")
        self.nb = nb = self.edges.size - 1
        self.dy = d / 2 if dy is None else float(dy)
        self.slope_fraction, self.window, self.min_count = slope_fraction, window, min_count
        self.surf = _PackedSurfaces(nb, d / 4, 0.5)
        self.ymax = np.full(nb, -np.inf)
        self.out = {k: np.full(nb, np.nan) for k in ("H", "h", "y_base", "v_surf")}
        self.n_top = np.zeros(nb, dtype=int)

    def add(self, pass_index: int, x, y, vx, radius=None) -> None:
        x, y, vx = _arrays(x, y, vx, names="x, y, vx")
        r = np.broadcast_to(np.asarray(self.d / 2 if radius is None else radius, dtype=float), x.shape)
        k = _bin_of(x, self.edges)
        for b in range(self.nb):
            sel = k == b
            if not np.any(sel):
                continue
            yb = y[sel]
            if pass_index <= 2:
                self.surf.add(pass_index, b, yb, r[sel])
            if pass_index == 0:
                self.ymax[b] = max(self.ymax[b], float(np.max(yb)))
            elif pass_index == 1:
                from .profiles import _slab_index

                s = _slab_index(yb, self.y_edges[b])
                inside = s >= 0
                np.add.at(self.vsum[b], s[inside], vx[sel][inside])
                np.add.at(self.vcount[b], s[inside], 1.0)
            elif pass_index >= 3:
                H = self.out["H"][b]
                top = (yb >= H - self.d) & (yb < H)
                if pass_index == 3:
                    self.n_top[b] += int(np.count_nonzero(top))
                else:
                    self.top_sum[b].add(vx[sel][top])

    def end_pass(self, pass_index: int) -> None:
        if pass_index <= 2:
            self.surf.end_pass(pass_index)
        if pass_index == 0:
            self.y_edges = [np.arange(0.0, self.ymax[b] + self.dy, self.dy) for b in range(self.nb)]
            self.vsum = [np.zeros(max(e.size - 1, 0)) for e in self.y_edges]
            self.vcount = [np.zeros(max(e.size - 1, 0)) for e in self.y_edges]
        elif pass_index == 2:
            from .profiles import _divide

            edges, out = self.edges, self.out
            for b in range(self.nb):
                count = int(self.surf.count[b])
                where = f"profiles_along_x: window {b} (x ∈ [{edges[b]:.4g}, {edges[b + 1]:.4g}) m)"
                if count < self.min_count:
                    raise ValueError(f"{where} holds {count} grains, fewer than min_count = {self.min_count}")
                H = self.surf.H[b]
                if not np.isfinite(H):
                    raise ValueError(f"{where}: no free surface (the packing never falls to half its plateau)")
                vmean, n = _divide(self.vsum[b], self.vcount[b]), self.vcount[b]
                ye = self.y_edges[b]
                yc = 0.5 * (ye[:-1] + ye[1:])
                keep = n > 0
                try:
                    layer = flowing_thickness(yc[keep], vmean[keep], H, slope_fraction=self.slope_fraction,
                                              window=self.window)
                except ValueError as exc:
                    raise ValueError(f"{where}: {exc}") from exc
                out["H"][b], out["h"][b], out["y_base"][b] = H, layer.h, layer.y_base
            del self.vsum, self.vcount
        elif pass_index == 3:
            self.top_sum = [PairwiseSum(n) for n in self.n_top]
        elif pass_index == 4:
            for b in range(self.nb):
                self.out["v_surf"][b] = float(self.top_sum[b].mean()) if self.n_top[b] else float("nan")
            del self.top_sum

    def partial(self) -> AlongX:
        return AlongX(x_centres=0.5 * (self.edges[:-1] + self.edges[1:]), count=self.surf.count.copy(),
                      **{k: v.copy() for k, v in self.out.items()})

    def result(self) -> AlongX:
        return self.partial()


class StreamingPhi:
    """:func:`phi_estimators` of grains fed frame by frame, in five passes: 0–2 the
    default threshold's percentile (:class:`ExactPercentile`; skipped when ``v_min`` is
    given: the passes still run, empty), 3 the flowing grains' count and φ2's per-cell
    sums (in bincount's order, the cells sorted as np.unique sorts them), 4 the pairwise
    sums of arctan(V_Y/V_X) and V_Y/V_X (np.mean's order). ``v_min`` is known after
    pass 2; ``result()`` after pass 4 is the function's dict, bit for bit."""

    passes = 5

    def __init__(self, *, d: float, theta: float, v_min: float | None = None,
                 min_cell_count: int = 1) -> None:
        if not d > 0:
            raise ValueError(f"phi_estimators: d = {d!r} must be > 0")
        self.d, self.theta, self.min_cell_count = d, theta, min_cell_count
        self.v_min = v_min
        self._pct = ExactPercentile(FLOWING_PERCENTILE) if v_min is None else None
        self.n_speeds = 0
        self.n = 0
        self._slot: dict[tuple, int] = {}
        self._sx = np.zeros(0)
        self._sy = np.zeros(0)
        self._cnt = np.zeros(0, dtype=np.int64)

    def add(self, pass_index: int, x, y, vx, vy, z=None) -> None:
        x, y, vx, vy = _arrays(x, y, vx, vy, names="x, y, vx, vy")
        speed = np.hypot(vx, vy)
        if pass_index <= 2:
            self.n_speeds += speed.size if pass_index == 0 else 0
            if self._pct is not None:
                self._pct.add(pass_index, speed)
            return
        flowing = (speed >= self.v_min) & (vx > 0) & np.isfinite(speed)
        x, y, vx, vy = x[flowing], y[flowing], vx[flowing], vy[flowing]
        if pass_index == 3:
            self.n += x.size
            cell = PHI2_CELL * self.d
            coords = [x, y] if z is None else [x, y, _arrays(z, names="z")[0][flowing]]
            keys = np.stack([np.floor(c / cell).astype(np.int64) for c in coords], axis=1)
            if keys.shape[0] == 0:
                return
            uk, inv = np.unique(keys, axis=0, return_inverse=True)
            slots = np.empty(uk.shape[0], dtype=np.int64)
            for i, row in enumerate(map(tuple, uk.tolist())):
                s = self._slot.get(row)
                if s is None:
                    s = self._slot[row] = len(self._slot)
                slots[i] = s
            grow = len(self._slot) - self._sx.size
            if grow:
                self._sx = np.concatenate([self._sx, np.zeros(grow)])
                self._sy = np.concatenate([self._sy, np.zeros(grow)])
                self._cnt = np.concatenate([self._cnt, np.zeros(grow, dtype=np.int64)])
            idx = slots[inv.ravel()]
            np.add.at(self._sx, idx, vx)
            np.add.at(self._sy, idx, vy)
            np.add.at(self._cnt, idx, 1)
        else:
            self._a1.add(np.arctan(vy / vx))
            self._a3.add(vy / vx)

    def end_pass(self, pass_index: int) -> None:
        if pass_index <= 2 and self._pct is not None:
            self._pct.end_pass(pass_index)
            if pass_index == 2:
                self.v_min = FLOWING_FRACTION * float(self._pct.value) if self.n_speeds else 0.0
        elif pass_index == 3:
            if self.n == 0:
                raise ValueError(f"phi_estimators: no flowing grain (speed ≥ v_min = {self.v_min:.3g} m/s "
                                 "and V_X > 0)")
            order = [self._slot[k] for k in sorted(self._slot)]
            sx, sy, cnt = self._sx[order], self._sy[order], self._cnt[order]
            ok = (cnt >= self.min_cell_count) & (sx > 0)
            if not np.any(ok):
                raise ValueError(f"phi_estimators: no 1.5d cell holds {self.min_cell_count} flowing grains")
            self.phi2 = self.theta - float(np.degrees(np.mean(np.arctan(sy[ok] / sx[ok]))))
            self.n_cells = int(np.count_nonzero(ok))
            self._a1, self._a3 = PairwiseSum(self.n), PairwiseSum(self.n)
        elif pass_index == 4:
            alpha1 = float(np.degrees(self._a1.mean()))
            phi3 = self.theta - float(np.degrees(np.arctan(self._a3.mean())))
            phi1 = self.theta - alpha1
            values = (phi1, self.phi2, phi3)
            self._result = {"phi1": phi1, "phi2": self.phi2, "phi3": phi3,
                            "spread": max(values) - min(values), "alpha1": alpha1, "n_grains": self.n,
                            "n_cells": self.n_cells, "v_min": float(self.v_min)}

    def result(self) -> dict:
        return dict(self._result)
