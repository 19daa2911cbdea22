"""Tests of granflow.postproc.steady on synthetic time series with known plateaus."""

from __future__ import annotations

import numpy as np
import pytest
from scipy.signal import lfilter

from granflow.postproc.steady import SteadyWindow, steady_window

TAU = 1.0


def saturating(T, n=4001, noise=0.01, seed=0):
    t = np.linspace(0.0, T, n)
    rng = np.random.default_rng(seed)
    return t, 1.0 - np.exp(-t / TAU) + noise * rng.normal(size=n)


@pytest.mark.parametrize("T", [10.0, 20.0, 80.0, 200.0])
def test_saturating_exponential_starts_a_few_tau_in(T):
    # 1 − e^{−t/τ} is within 5 % of its plateau from t = τ ln 20 = 3.0 τ. With the
    # leading-block rule the detected start sits near there whatever the run length
    # (we measure 2.7–2.9 τ); the window mean is then the plateau to better than 1 %.
    t, s = saturating(T)
    w = steady_window(t, s)
    assert isinstance(w, SteadyWindow)
    assert 2.0 * TAU <= w.t_start <= 4.0 * TAU
    assert w.t_end == t[-1]
    assert w.mean == pytest.approx(1.0, rel=0.01)
    assert abs(w.drift) <= 0.05 * abs(w.mean)
    # The criterion names the rule and the numbers.
    assert f"{w.t_start:.6g}" in w.criterion and "block means" in w.criterion
    assert "5.0%" in w.criterion and "drift" in w.criterion


def test_without_leading_blocks_the_start_creeps_earlier_in_long_runs():
    # The plain 4-block + drift rule is diluted by a long window: documented reason for
    # rule 4. With T = 200 τ it accepts the whole series, transient included.
    t, s = saturating(200.0)
    assert steady_window(t, s, leading_blocks=False).t_start < 0.5 * TAU
    assert steady_window(t, s).t_start > 2.0 * TAU


def test_correlated_noise_still_gives_a_plateau():
    # Kinetic energy in DEM is correlated over many frames: AR(1) noise with a
    # correlation time of 100 samples and 5 % amplitude must not hide the plateau.
    t = np.linspace(0.0, 40.0, 20001)
    e = lfilter([1.0], [1.0, -0.99], np.random.default_rng(2).normal(size=t.size))
    s = 1.0 - np.exp(-t / TAU) + 0.05 * e / e.std()
    w = steady_window(t, s)
    assert w is not None and 1.5 * TAU <= w.t_start <= 6.0 * TAU


def test_linear_ramp_has_no_plateau():
    t = np.linspace(0.0, 20.0, 2001)
    assert steady_window(t, 1.0 + t) is None
    noisy = 1.0 + t + 0.1 * np.random.default_rng(1).normal(size=t.size)
    assert steady_window(t, noisy) is None


def test_constant_is_steady_throughout():
    t = np.linspace(0.0, 20.0, 2001)
    w = steady_window(t, np.full(t.size, 3.0))
    assert (w.t_start, w.t_end, w.mean, w.std, w.drift) == (0.0, 20.0, 3.0, 0.0, 0.0)
    # A noisy constant too: 1 % noise is far inside the 5 % tolerance.
    s = 3.0 * (1 + 0.01 * np.random.default_rng(3).normal(size=t.size))
    w = steady_window(t, s)
    assert w.t_start == 0.0
    assert w.std == pytest.approx(0.03, rel=0.1)  # 2001 samples: ±1.6 % on a std


def test_still_rising_at_the_end_is_none():
    # Saturation only in the last 10 % of the series: shorter than min_fraction = 20 %.
    t = np.linspace(0.0, 10.0, 1001)
    s = np.minimum(t, 9.0) + 1.0
    assert steady_window(t, s) is None
    assert steady_window(t, s, min_fraction=0.05) is not None


def test_rel_tol_controls_the_start():
    t, s = saturating(20.0, noise=0.0)
    loose = steady_window(t, s, rel_tol=0.10)
    tight = steady_window(t, s, rel_tol=0.01)
    # Within 10 %: from ≈ τ ln 10 = 2.3 τ; within 1 %: from ≈ τ ln 100 = 4.6 τ.
    assert loose.t_start < tight.t_start
    assert tight.t_start == pytest.approx(np.log(100.0), abs=0.5)
    assert loose.t_start == pytest.approx(np.log(10.0), abs=0.5)


def test_bad_input():
    t = np.linspace(0, 1, 100)
    with pytest.raises(ValueError):
        steady_window(t, np.ones(99))
    with pytest.raises(ValueError):
        steady_window(t[::-1], np.ones(100))
    with pytest.raises(ValueError):
        steady_window(t, np.where(t > 0.5, np.nan, 1.0))
    with pytest.raises(ValueError):
        steady_window(t[:4], np.ones(4))
