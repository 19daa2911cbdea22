"""The validation measurements on synthetic signals with a known answer."""

from __future__ import annotations

import numpy as np
import pytest
from scipy import special

from granflow.validation import measure


def test_arrival_fraction_is_airy_zero_over_peak():
    assert measure.ARRIVAL_FRACTION == pytest.approx(0.35502805 / 0.53565666, rel=1e-6)


def test_collision_measure_on_analytic_trajectory():
    """A sampled damped half-oscillation gives back its t_c and e_n."""
    k, g, m, v0, dt = 4e4, 1.0, 8e-5, 1.0, 1e-8
    b, w = g / (2 * m), np.sqrt(k / m - (g / (2 * m)) ** 2)
    t_c, e = np.pi / w, np.exp(-g / (2 * m) * np.pi / w)
    t = np.arange(-2e-5, 2.5e-4, dt) + 0.3 * dt  # contact starts between samples
    tau = np.clip(t, 0, t_c)
    delta = v0 / w * np.exp(-b * tau) * np.sin(w * tau)
    v = v0 * np.exp(-b * tau) * (np.cos(w * tau) - b / w * np.sin(w * tau))
    delta = np.where(t < 0, v0 * t, np.where(t > t_c, -e * v0 * (t - t_c), delta))
    col = measure.collision_times_and_restitution(t, delta, v)
    assert col.t_c == pytest.approx(t_c, rel=1e-6)
    assert col.e_n == pytest.approx(e, rel=1e-9)


def test_collision_measure_refuses_incomplete_samples():
    t = np.linspace(0, 1, 11)
    with pytest.raises(ValueError, match="never touched"):
        measure.collision_times_and_restitution(t, -np.ones(11), np.ones(11))
    with pytest.raises(ValueError, match="still in contact"):
        measure.collision_times_and_restitution(t, t - 0.5, np.ones(11))


def test_pulse_speed_on_dispersive_airy_fronts():
    """Fronts v_j(t) = Ai(−(t − x_j/c)/τ_j), τ_j ∝ j^(1/3): the fit returns c exactly."""
    c, d, n = 126.5, 0.008, 100
    x = np.arange(n) * d
    t = np.linspace(0, 1.3 * x[-1] / c + 1e-3, 20000)
    j = np.arange(1, n + 1)
    tau = 2e-5 * j ** (1 / 3)
    arg = -(t[:, None] - x[None, :] / c - 1e-4) / tau[None, :]
    v = special.airy(np.clip(arg, -1.0188, None))[0]  # the front and its first peak
    pulse = measure.pulse_speed(x, t, v)
    assert pulse.c == pytest.approx(c, rel=1e-4)
    # A straight-line fit of the peak times alone would be biased by the j^(1/3) spreading.
    peaks = t[np.argmax(v, axis=0)]
    naive = np.polyfit(peaks[5:-5], x[5:-5], 1)[0]
    assert abs(naive / c - 1) > 0.005
