"""Tests of granflow.postproc.fits on synthetic profiles and runs with known answers.

Lengths in grain diameters (d = 1) unless stated.
"""

from __future__ import annotations

import numpy as np
import pytest
from scipy import stats

from granflow.postproc import fits as F
from granflow.postproc.fits import (
    XI_BAGNOLD_MAX,
    XI_SSH_MIN,
    exponential_fit,
    fit_packing_profile,
    fit_ssh_equation,
    flow_rate,
    flow_regime,
    flowing_thickness,
    free_surface,
    linearised_packing,
    local_slope,
    mass_holdup,
    packing_model,
    power_law,
    xi_number,
)

# --------------------------------------------------------------------------------------
# free surface
# --------------------------------------------------------------------------------------


def tanh_packing(y, y_s, plateau=0.6, width=1.0):
    """A plateau falling to 0 through plateau/2 at y_s, with base and layering features."""
    nu = plateau * 0.5 * (1 - np.tanh((y - y_s) / width))
    nu = nu * (1 + 0.03 * np.cos(2 * np.pi * y / 0.96) * (y < y_s - 5))  # layering ±3 %
    return np.where(y < 0.5, 0.2, nu)  # a dilute slab at the base


def test_free_surface_at_half_the_plateau():
    y = np.arange(0.05, 40.0, 0.1)
    y_s = 27.3
    # The crossing is at the tanh's inflection point, where linear interpolation errs by
    # O(Δ³): far below 1e-3 for Δ = 0.1. The median over the dense part differs from the
    # plateau through the ±3 % layering and the rounded shoulder (we measure an offset
    # of 0.002 d in the crossing); 0.01 d is 1/10 of a slab.
    assert free_surface(y, tanh_packing(y, y_s)) == pytest.approx(y_s, abs=0.01)
    # fraction = 1/4: ν = 0.15 where tanh u = 1/2, u = artanh(1/2) (curvature there:
    # the linear interpolation error is ≈ Δ²|ν''|/(8|ν'|) ≈ 1e-3).
    expected = y_s + np.arctanh(0.5)
    assert free_surface(y, tanh_packing(y, y_s), fraction=0.25) == pytest.approx(expected, abs=0.01)


def test_free_surface_ignores_empty_slabs_and_needs_the_top():
    y = np.arange(0.05, 40.0, 0.1)
    nu = tanh_packing(y, 20.0)
    nu[50] = np.nan
    assert free_surface(y, nu) == pytest.approx(20.0, abs=0.01)
    with pytest.raises(ValueError, match="top of the profile"):
        free_surface(y[y < 15], nu[y < 15])


def test_free_surface_of_the_thesis_heap_profile():
    # For ν0 (1 − e^{(y − y0)/λ}) the crossing of ν0/2 is y0 − λ ln 2; the plateau here is
    # the median over ν > 0.8 max, slightly below ν0 (the profile never flattens), which
    # moves the crossing by ≈ +0.3 d. A documented property, asserted to 0.5 d.
    y = np.arange(0.25, 140.0, 0.5)
    nu = np.clip(packing_model(y, 0.631, 122.4, 18.2), 0.0, None)
    assert free_surface(y, nu) == pytest.approx(122.4 - 18.2 * np.log(2), abs=0.5)


# --------------------------------------------------------------------------------------
# flowing layer
# --------------------------------------------------------------------------------------


def bagnold(y, H, Vs=1.0):
    u = np.clip(y / H, 0.0, 1.0)
    return Vs * (1 - (1 - u) ** 1.5)


def ssh_profile(y, y_b=30.0, h0=20.0, ell=2.5, rate=1.0):
    """Linear over h0 below the surface y_b + h0, tangent extending to V = 0 at y_b;
    joined with continuous slope (at y_b + ℓ) to the creep (γ̇ℓ/e) exp((y − y_b)/ℓ);
    a gaseous layer at constant speed above the surface."""
    y_s = y_b + h0
    v = np.where(y >= y_b + ell, rate * (y - y_b), rate * ell * np.exp((y - y_b - ell) / ell))
    return np.where(y > y_s, rate * h0, v)


@pytest.mark.parametrize("dy", [0.5, 0.25])
def test_bagnold_profile_is_sheared_over_its_whole_depth(dy):
    # The steepest tangent of V_s(1 − (1 − y/H)^{3/2}) is at the base, so h = H. The 0.7
    # threshold fits a secant over the lower half, 1.4 % (0.3 d) too deep: within one
    # bin of 0.5 d, as documented; we assert the bias's sign and size too.
    H = 20.0
    y = np.arange(dy / 2, H + 5, dy)
    res = flowing_thickness(y, bagnold(y, H), H)
    assert abs(res.h - H) < 0.5
    assert 0.0 < res.h / H - 1 < 0.02
    assert np.isnan(res.creep_length)  # no points below y_base


@pytest.mark.parametrize("dy", [0.5, 0.1])
def test_ssh_profile_gives_back_thickness_and_creep_length(dy):
    h0, ell = 20.0, 2.5
    y = np.arange(dy / 2, 55.0, dy)
    res = flowing_thickness(y, ssh_profile(y, h0=h0, ell=ell), 30.0 + h0)
    # The fit reaches 0.36 ℓ into the curved junction: h is ≈ 0.005 ℓ = 0.013 d too
    # large (0.07 %). The creep below y_base is exactly exponential here: ℓ to 1e-6.
    assert res.h == pytest.approx(h0, rel=0.002)
    assert res.creep_length == pytest.approx(ell, rel=1e-6)
    # A = γ̇ℓ/e at y_b; y_base sits 0.013 d higher, so A is lower by e^{−0.013/ℓ}.
    assert res.creep_amplitude == pytest.approx(ell / np.e, rel=0.01)
    assert res.slope == pytest.approx(1.0, rel=0.002)
    lo, hi = res.fit_range
    assert 30.0 < lo < 32.5 < 49.0 < hi < 50.0


def test_ssh_profile_with_noise():
    # 1 % multiplicative noise on V_x in d/2 bins (pessimistic for a time average over
    # many frames). Over 20 noise draws with window = 9 points (4.5 d): h within 1 %
    # and ℓ within 5 % in every draw (over 200 draws we measured a scatter of 0.17 % and
    # 0.6 %, worst cases 0.5 % and 1.6 %).
    h0, ell = 20.0, 2.5
    y = np.arange(0.25, 55.0, 0.5)
    v = ssh_profile(y, h0=h0, ell=ell)
    for seed in range(20):
        noisy = v * (1 + 0.01 * np.random.default_rng(seed).normal(size=y.size))
        res = flowing_thickness(y, noisy, 50.0, window=9)
        assert res.h == pytest.approx(h0, rel=0.01)
        assert res.creep_length == pytest.approx(ell, rel=0.05)


def test_flowing_thickness_errors():
    y = np.linspace(0, 10, 21)
    with pytest.raises(ValueError, match="does not increase"):
        flowing_thickness(y, -y, 8.0)
    with pytest.raises(ValueError, match="below y_surface"):
        flowing_thickness(y, y, -1.0)


def test_local_slope():
    y = np.arange(10.0)
    np.testing.assert_allclose(local_slope(y, y**2, 3), np.gradient(y**2))
    # A line over uneven spacing: exact for any window.
    yu = np.cumsum(np.random.default_rng(0).uniform(0.5, 1.5, 30))
    np.testing.assert_allclose(local_slope(yu, 3 * yu - 1, 7), 3.0, rtol=1e-12)
    with pytest.raises(ValueError):
        local_slope(y, y, 4)


# --------------------------------------------------------------------------------------
# packing-fraction profile
# --------------------------------------------------------------------------------------

NU0, Y0, LAM = 0.631, 122.4, 18.2  # the thesis's reference run (§6.1.2), in d
SIGMA_NU = 0.005


def noisy_packing(seed):
    y = np.arange(40.0, 118.0, 0.5)
    rng = np.random.default_rng(seed)
    return y, packing_model(y, NU0, Y0, LAM) + SIGMA_NU * rng.normal(size=y.size)


def test_packing_fit_recovers_the_reference_run():
    y, nu = noisy_packing(0)
    fit = fit_packing_profile(y, nu, 40.0, 118.0)
    assert abs(fit.nu0 - NU0) < 2 * fit.nu0_err
    assert abs(fit.y0 - Y0) < 2 * fit.y0_err
    assert abs(fit.lam - LAM) < 2 * fit.lam_err
    # The rms residual estimates the noise: 156 points, relative error ≈ 1/√(2·153) ≈ 6 %.
    assert fit.residual_rms == pytest.approx(SIGMA_NU, rel=0.2)


def test_packing_fit_errors_are_honest():
    # Over 100 noise draws, each parameter should fall within 2σ about 95 % of the time;
    # the binomial spread of that fraction is ±2.2 %, so ≥ 85 % is a 4σ-safe bound that
    # still fails if the errors were underestimated by ~1.5×.
    hits = np.zeros(3)
    for seed in range(100):
        y, nu = noisy_packing(seed)
        f = fit_packing_profile(y, nu, 40.0, 118.0)
        hits += [abs(f.nu0 - NU0) < 2 * f.nu0_err, abs(f.y0 - Y0) < 2 * f.y0_err,
                 abs(f.lam - LAM) < 2 * f.lam_err]
    assert np.all(hits >= 85), hits


def test_linearised_packing_is_a_straight_line():
    y = np.linspace(40, 120, 81)
    z = linearised_packing(y, packing_model(y, NU0, Y0, LAM), NU0)
    slope, intercept = np.polyfit(y, z, 1)
    assert slope == pytest.approx(1 / LAM, rel=1e-10)
    assert -intercept / slope == pytest.approx(Y0, rel=1e-10)
    assert np.isnan(linearised_packing([0.0], [0.7], NU0)[0])


def test_packing_fit_needs_points():
    with pytest.raises(ValueError):
        fit_packing_profile([1.0, 2.0], [0.5, 0.4], 0.0, 3.0)


# --------------------------------------------------------------------------------------
# flow rate and hold-up
# --------------------------------------------------------------------------------------


def test_flow_rate_equals_counted_crossings():
    # Independent check of Q = Σ v_x / L: move grains at constant speeds in a periodic
    # cell and count their crossings of the plane x = 0 over a time T. The count is
    # exact to ±1 crossing per grain, so rates agree to n/T relative to Σ v/L.
    rng = np.random.default_rng(3)
    L, n, T = 25.0, 400, 500.0
    v = rng.uniform(-0.5, 4.0, n)  # a few grains go backwards
    x0 = rng.uniform(0, L, n)
    crossings = np.floor((x0 + v * T) / L) - np.floor(x0 / L)  # signed plane crossings
    counted = crossings.sum() / T
    q = flow_rate(v, L)
    assert q.particles_per_s == pytest.approx(counted, abs=n / T)
    assert q.particles_per_s == pytest.approx(v.sum() / L, rel=1e-14)


def test_flow_rate_units_and_frames():
    m, L, W = 0.16e-3, 0.2, 0.16  # kg, m, m (d = 8 mm: L = 25 d, W = 20 d)
    frames = np.array([[1.0, 2.0, 3.0], [3.0, 2.0, 3.0]])  # two frames of 3 grains
    q = flow_rate(frames, L, mass=m, width=W)
    assert q.n_frames == 2
    assert q.particles_per_s == pytest.approx((6.0 + 8.0) / 2 / L)
    assert q.kg_per_s == pytest.approx(q.particles_per_s * m)
    assert q.kg_per_s_per_m == pytest.approx(q.kg_per_s / W)
    # Per-grain masses (polydisperse): Σ m_i v_i / L.
    q = flow_rate([1.0, 2.0], 1.0, mass=[1.0, 3.0])
    assert q.kg_per_s == pytest.approx(7.0)
    assert np.isnan(flow_rate([1.0], 1.0).kg_per_s)
    # The thesis's reference run: 60 000 grains of 0.16 g over 25 d × 20 d of base.
    assert mass_holdup(60_000, m, L, W) == pytest.approx(60_000 * m / (L * W))


# --------------------------------------------------------------------------------------
# SSH equation, ξ, power law, exponential
# --------------------------------------------------------------------------------------


def test_ssh_fit_recovers_frictions_and_matches_scipy():
    # Steel/plexiglas numbers of §5.1.6: μ_i = tan 31.4°, μ_w = tan 22.8°.
    mu_i, mu_w = np.tan(np.radians(31.4)), np.tan(np.radians(22.8))
    rng = np.random.default_rng(2)
    x = rng.uniform(0.5, 4.0, 12)
    t = mu_i + mu_w * x + 0.02 * rng.normal(size=x.size)
    fit = fit_ssh_equation(t, x)
    ref = stats.linregress(x, t)  # independent implementation of the same OLS
    assert fit.mu_w == pytest.approx(ref.slope, rel=1e-12)
    assert fit.mu_i == pytest.approx(ref.intercept, rel=1e-12)
    assert fit.mu_w_err == pytest.approx(ref.stderr, rel=1e-10)
    assert fit.mu_i_err == pytest.approx(ref.intercept_stderr, rel=1e-10)
    assert fit.r2 == pytest.approx(ref.rvalue**2, rel=1e-12)
    assert fit.n == 12
    assert abs(fit.mu_i - mu_i) < 2 * fit.mu_i_err and abs(fit.mu_w - mu_w) < 2 * fit.mu_w_err


def test_ssh_fit_needs_three_runs():
    with pytest.raises(ValueError, match="at least 3 runs"):
        fit_ssh_equation([1.0, 1.2], [0.5, 1.0])
    with pytest.raises(ValueError, match="got 2"):
        fit_ssh_equation([1.0, 1.2, np.nan], [0.5, 1.0, 2.0])


def test_xi_and_regimes():
    assert xi_number(0.5, 10.0, 0.8, 5.0) == pytest.approx(0.5 * 10 / (0.8 * 5))
    assert (XI_BAGNOLD_MAX, XI_SSH_MIN) == (0.3, 3.0)
    assert flow_regime(0.01) == "Bagnold"
    assert flow_regime(0.29) == "Bagnold"
    assert flow_regime(0.3) == "intermediate"
    assert flow_regime(1.0) == "intermediate"
    assert flow_regime(3.0) == "intermediate"
    assert flow_regime(3.01) == "SSH"
    # The frictionless-wall run of §6.3 (μ_w = 0) is Bagnold whatever h.
    assert flow_regime(xi_number(0.0, 40.0, 0.8, 20.0)) == "Bagnold"
    with pytest.raises(ValueError):
        flow_regime(float("nan"))


def test_power_law_exact_and_noisy():
    W = np.array([5.0, 7.5, 10.0, 15.0, 20.0])
    fit = power_law(W, 2.0 * W**3.8)
    assert fit.exponent == pytest.approx(3.8, rel=1e-12)
    assert fit.prefactor == pytest.approx(2.0, rel=1e-10)
    assert fit.exponent_err < 1e-10
    rng = np.random.default_rng(4)
    y = 2.0 * W**3.8 * np.exp(0.05 * rng.normal(size=W.size))
    fit = power_law(W, y)
    assert abs(fit.exponent - 3.8) < 3 * fit.exponent_err
    with pytest.raises(ValueError):
        power_law([1.0, -1.0], [1.0, 1.0])


def test_exponential_fit():
    x = np.linspace(-10.0, 0.0, 30)
    fit = exponential_fit(x, 0.7 * np.exp(x / 2.2))
    assert fit.length == pytest.approx(2.2, rel=1e-12)
    assert fit.amplitude == pytest.approx(0.7, rel=1e-12)
    assert fit.n == 30
    fit_w = exponential_fit(x, 0.7 * np.exp(x / 2.2), weighted=True)
    assert fit_w.length == pytest.approx(2.2, rel=1e-12)
    with pytest.raises(ValueError):
        exponential_fit([0.0, 1.0], [1.0, 0.0])


def test_linfit_standard_errors_follow_the_textbook():
    # y = a x + b with residual variance s²: err(a)² = s²/Sxx, err(b)² = s²(1/n + x̄²/Sxx).
    x = np.array([0.0, 1.0, 2.0, 3.0])
    y = np.array([0.1, 0.9, 2.1, 2.9])
    a, b, a_err, b_err, r2 = F._linfit(x, y)
    res = y - a * x - b
    s2 = (res**2).sum() / 2
    assert a_err == pytest.approx(np.sqrt(s2 / 5.0))
    assert b_err == pytest.approx(np.sqrt(s2 * (1 / 4 + 1.5**2 / 5.0)))
