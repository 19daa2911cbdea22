"""Pure analyses of supported flows (postproc/supported.py) on synthetic data with known answers."""

from __future__ import annotations

import math

import numpy as np
import pytest

from granflow.postproc import supported_periodic as S

D = 0.004
G = 9.81
M = 1.6e-4


# ---------------------------------------------------------------- sliding block


def _block(mu: float, v0: float = 12.0, t1: float = 1.5, n: int = 1501):
    t = np.linspace(0.0, t1, n)
    v = v0 - mu * G * t
    return t, v


def test_sliding_block_gives_mu_back_exactly():
    mu = 0.4
    t, v = _block(mu)
    n = 750
    s = S.sliding_series(t, v * n, 0.5 * M * v**2 * n, n)
    # D is the exact integral for a linear V (the trapezoid rule is exact there)
    np.testing.assert_allclose(s.D, 12.0 * t - 0.5 * mu * G * t**2, rtol=0, atol=1e-12)
    f = S.sliding_block_fit(s.t, s.vx, s.D, s.ec, M, G)
    assert f.mu_energy == pytest.approx(mu, rel=1e-9)
    assert f.mu_velocity == pytest.approx(mu, rel=1e-9)
    assert f.mu_energy_err < 1e-9 and f.mu_velocity_err < 1e-9
    assert f.linear, f.criterion
    assert f.mu_energy_halves == pytest.approx((mu, mu), rel=1e-9)


def test_sliding_block_window_and_units():
    """The fit uses only the window; μ is the slope of E_c/(m g d) vs D/d."""
    t, v = _block(0.3)
    v = np.where(t < 0.5, 12.0 - 0.9 * G * t, v + (0.3 - 0.9) * G * 0.5)  # steeper start
    dist = S.travelled_distance(t, v)
    ec = 0.5 * M * v**2
    f = S.sliding_block_fit(t, v, dist, ec, M, G, window=(0.5, 1.5))
    assert f.t_start == pytest.approx(0.5) and f.t_end == pytest.approx(1.5)
    assert f.mu_velocity == pytest.approx(0.3, rel=1e-9)
    assert f.mu_energy == pytest.approx(0.3, rel=1e-6)
    sel = t >= 0.5
    slope = np.polyfit(dist[sel] / D, ec[sel] / (M * G * D), 1)[0]
    assert -slope == pytest.approx(f.mu_energy, rel=1e-6)
    whole = S.sliding_block_fit(t, v, dist, ec, M, G)
    assert not whole.linear  # the kink at t = 0.5 s fails the halves test


def test_viscous_decay_is_not_linear():
    """V = V0 exp(−t/τ) (a dense flow's non-linear stop) fails the linearity check."""
    t = np.linspace(0, 1.0, 500)
    v = 5.0 * np.exp(-t / 0.3)
    f = S.sliding_block_fit(t, v, S.travelled_distance(t, v), 0.5 * M * v**2, M, G)
    assert not f.linear


def test_noisy_block_error_covers_the_truth():
    """Correlated noise: the AR(1)-inflated error is larger than the naive one."""
    rng = np.random.default_rng(3)
    t, v = _block(0.42, n=2000)
    noise = np.zeros(t.size)
    for i in range(1, t.size):  # AR(1) noise with rho = 0.95
        noise[i] = 0.95 * noise[i - 1] + rng.normal(0, 0.01)
    fit = S.linear_fit(t, v + noise)
    assert fit.rho1 > 0.8
    assert fit.slope_err > 3 * fit.slope_err_naive
    assert abs(-fit.slope / G - 0.42) < 4 * fit.slope_err / G


def test_linear_fit_needs_points():
    with pytest.raises(ValueError):
        S.linear_fit([1, 2], [1, 2])
    with pytest.raises(ValueError):
        S.linear_fit([1, 1, 1], [1, 2, 3])


# ---------------------------------------------------------------- packing fraction, h_c, regime


def _lattice(rows_y, spacing_x, L, r):
    xs, ys = [], []
    for y, a in zip(rows_y, spacing_x):
        n = round(L / a)
        xs.append((np.arange(n) + 0.5) * L / n)
        ys.append(np.full(n, y))
    return np.concatenate(xs), np.concatenate(ys), np.full(sum(len(x) for x in xs), r)


def test_strip_packing_of_a_square_lattice():
    """Rows of touching discs every d: each d-strip centred on a row holds π/4."""
    L = 25 * D
    x, y, r = _lattice([(k + 0.5) * D for k in range(10)], [D] * 10, L, D / 2)
    edges = np.arange(0, 12) * D
    nu = S.strip_packing(y, r, L, edges)
    np.testing.assert_allclose(nu[:10], np.pi / 4, rtol=1e-8)  # arccos rounding
    assert nu[10] == 0


def test_basal_thickness_interpolates_the_crossing():
    y = (np.arange(20) + 0.5) * D
    nu = np.clip(0.2 + 0.05 * y / D, 0, 0.8)  # crosses 0.75 at y = 11 d
    assert S.basal_thickness(y, nu, 0.75) == pytest.approx(11 * D, rel=1e-12)
    assert S.basal_thickness(y, nu, 0.70) == pytest.approx(10 * D, rel=1e-12)
    assert S.basal_thickness(y, np.full(20, 0.8)) == pytest.approx(y[0])
    assert math.isnan(S.basal_thickness(y, np.full(20, 0.5)))


def test_two_layer_profile_gives_h_c_and_supported():
    """A dilute layer (rows of discs 2d apart, ν = π/8) 6 d thick under a dense plug
    (hexagonal rows, ν = π/(2√3) ≈ 0.907): h_c falls between the layers."""
    L = 24 * D
    r = D / 2
    dilute = [(k + 0.5) * D for k in range(6)]
    dense = [6 * D + 0.5 * D + k * D * math.sqrt(3) / 2 for k in range(20)]
    x, y, rr = _lattice(dilute + dense, [2 * D] * 6 + [D] * 20, L, r)
    edges = np.arange(0, 26) * D
    yc = 0.5 * (edges[1:] + edges[:-1])
    nu = S.strip_packing(y, rr, L, edges)
    assert nu[2] == pytest.approx(np.pi / 8, rel=1e-12)
    h_c = S.basal_thickness(yc, nu)
    assert 5.5 * D < h_c < 7.0 * D
    reg = S.classify_profile(yc, nu, d=D)
    assert reg.name == "supported"
    assert reg.plug >= 15 * D
    assert 0.85 < reg.nu_plug < 0.95


def test_classify_dense_and_gaseous():
    y = (np.arange(30) + 0.5) * D
    dense = np.where(y < D, 0.4, 0.8)
    r = S.classify_profile(y, dense, d=D)
    assert r.name == "dense" and r.h_c < 2.5 * D
    gas = np.full(30, 0.2)
    assert S.classify_profile(y, gas, d=D).name == "gaseous"
    thin = np.where((y > 10 * D) & (y < 12 * D), 0.8, 0.2)  # 2 d of dense: no plug
    assert S.classify_profile(y, thin, d=D).name == "gaseous"
    # nu_c is configurable: with nu_c = 0.65 a 0.7 plug counts as dense
    mid = np.where(y < 5 * D, 0.3, 0.7)
    assert S.classify_profile(y, mid, d=D).name == "gaseous"
    assert S.classify_profile(y, mid, d=D, nu_c=0.65).name == "supported"


# ---------------------------------------------------------------- windows


def test_supported_window_bridges_flickers_and_finds_t_star():
    t = np.arange(20) * 0.1
    reg = (["gaseous"] * 2 + ["supported"] * 5 + ["dense"] + ["supported"] * 6
           + ["dense"] * 6)
    w = S.supported_window(t, reg)
    assert w.t_start == pytest.approx(0.2) and w.t_end == pytest.approx(1.3)
    assert w.frames == 11
    assert w.t_star == pytest.approx(1.4)
    assert S.supported_window(t, ["dense"] * 20) is None
    w2 = S.supported_window(t, reg, max_gap=0)
    assert w2.t_start == pytest.approx(0.8) and w2.t_end == pytest.approx(1.3)
    running = S.supported_window(t, ["dense"] * 5 + ["supported"] * 15)
    assert running.t_star is None


def test_landing_time_is_the_first_minimum_of_the_height():
    t = np.linspace(0, 1, 501)
    y = 20 + 3 * np.cos(2 * np.pi * t / 0.4)  # minimum at t = 0.2
    assert S.landing_time(t, y) == pytest.approx(0.2, abs=0.005)
    assert S.landing_time(t, 20 + t) == 0.0


# ---------------------------------------------------------------- hexatic order


def _triangular(nx, ny, a):
    pts = []
    for j in range(ny):
        for i in range(nx):
            pts.append(((i + 0.5 * (j % 2)) * a, j * a * math.sqrt(3) / 2))
    return np.array(pts)


@pytest.mark.parametrize("backend", ["numpy", "freud"])
def test_psi6_of_lattices(backend):
    if backend == "freud":
        pytest.importorskip("freud")
    a = D
    p = _triangular(20, 10, a)
    psi, z = S.hexatic_order(p[:, 0], p[:, 1], D / 2, L=20 * a, backend=backend)
    tol = 1e-6 if backend == "freud" else 1e-9  # freud: single precision
    np.testing.assert_allclose(np.abs(psi), 1.0, atol=tol)
    assert set(np.unique(z)) <= {3, 4, 6} and np.median(z) == 6
    xs, ys = np.meshgrid((np.arange(20) + 0.5) * a, np.arange(8) * a)
    psi_sq, z_sq = S.hexatic_order(xs.ravel(), ys.ravel(), D / 2, L=20 * a, backend=backend)
    np.testing.assert_allclose(np.abs(psi_sq[z_sq == 4]), 0.0, atol=tol)


def test_psi6_backends_agree_on_a_random_packing():
    pytest.importorskip("freud")
    rng = np.random.default_rng(1)
    p = _triangular(25, 12, D) + rng.normal(0, 0.05 * D, (300, 2))
    r = D / 2 * rng.uniform(0.8, 1.2, 300)
    a, za = S.hexatic_order(p[:, 0], p[:, 1], r, L=25 * D, backend="numpy")
    b, zb = S.hexatic_order(p[:, 0], p[:, 1], r, L=25 * D, backend="freud")
    np.testing.assert_array_equal(za, zb)
    np.testing.assert_allclose(a, b, atol=1e-4)  # freud computes in single precision
    assert 0.3 < np.abs(a).mean() < 1.0
