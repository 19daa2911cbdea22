"""Annex B's friction depth and effective friction (postproc/friction_depth.py) against its
own closed forms (eqs. 11, 12) and a profile built to satisfy eq. 7."""

from __future__ import annotations

import numpy as np
import pytest

from granflow.postproc import friction_depth as fd


def test_numeric_friction_depth_matches_eq11_for_an_exponential_profile():
    ell, mu_tau = 0.05, 0.3
    s = np.linspace(0.0, 0.3, 6001)
    nu = 0.6 * (1.0 - np.exp(-s / ell))
    num = fd.friction_depth(s, nu, np.full_like(s, mu_tau))
    exact = fd.friction_depth_exponential(s[1:], mu_tau, ell)
    # trapezoid error ~ (Δs)² ν''/12 relative: below 1e-5 at 6000 intervals
    assert num[200:] == pytest.approx(exact[199:], rel=1e-4)


def test_eq11_expands_as_eq12_near_the_surface():
    # σ_μ = (2/3) μ_τ s [1 + x/12 − x²/180 + O(x³)], x = s/ℓ; the annex quotes < 0.5 % at x ≤ 5
    ell, mu_tau = 1.0, 0.5
    for x in (0.05, 0.5, 2.0, 5.0):
        series = 2.0 / 3.0 * mu_tau * x * (1 + x / 12 - x**2 / 180)
        exact = float(fd.friction_depth_exponential(np.array([x]), mu_tau, ell)[0])
        assert exact == pytest.approx(series, rel=5e-3)


def test_compare_recovers_zero_difference_on_fields_that_obey_eq7():
    W, tan_phi = 0.04, 0.9
    y = np.linspace(0.0, 0.12, 481)           # heights; free surface at 0.12
    s = 0.12 - y
    nu = 0.6 * (1 - np.exp(-s / 0.02))
    mu_tau = 0.25 + 0.5 * s                   # varies with depth
    order = np.argsort(s)
    sig = fd.friction_depth(s[order], nu[order], mu_tau[order])
    mu_eff = np.empty_like(y)
    mu_eff[order] = tan_phi - sig / W
    syy = 1000.0 * s
    c = fd.compare(y, nu, mu_eff, syy, 0.8 * syy, mu_tau, y_surface=0.12, y_bottom=0.02,
                   tan_phi=tan_phi, W=W)
    assert c.rms < 1e-12 and c.summary()["isotropy_mean"] == pytest.approx(0.8)
    # with μ_eff shifted by 0.05 the comparison says so
    shifted = fd.compare(y, nu, mu_eff + 0.05, syy, syy, mu_tau, y_surface=0.12, y_bottom=0.02,
                         tan_phi=tan_phi, W=W)
    assert shifted.mean == pytest.approx(0.05, abs=1e-9)


def test_bad_profiles_are_refused():
    with pytest.raises(ValueError, match="increase"):
        fd.friction_depth(np.array([0.0, 0.2, 0.1]), np.ones(3), np.ones(3))
    with pytest.raises(ValueError, match="W"):
        fd.effective_friction(0.5, np.ones(2), 0.0)
    with pytest.raises(ValueError, match="fewer than 3"):
        fd.compare(np.array([0.0, 1.0]), np.ones(2), np.ones(2), np.ones(2), np.ones(2), np.ones(2),
                   y_surface=1.0, y_bottom=0.0, tan_phi=0.5, W=1.0)
