"""The applied contact forces (postproc/applied_forces.py): the regularized Coulomb law on
contacts built by hand with known answers, the half-step velocities, the grain residual."""

from __future__ import annotations

import numpy as np
import pytest

from granflow.postproc import applied_forces as af
from granflow.postproc.contacts import ContactFrame

R = 0.004             # grain radius (m)
KN, GN, GT, MU = 4000.0, 1.0, 5000.0, 0.8
DELTA = 1e-5          # overlap (m)


def _pair(branch, i=1, j=2) -> ContactFrame:
    return ContactFrame(0, np.array([i]), np.array([j]), np.zeros((1, 3)), np.array([branch], dtype=float))


def _force(v_i, omega=(0.0, 0.0, 0.0), *, lever="radius", ids=(1, 2), v_j=(0.0, 0.0, 0.0)):
    law = af.CoulombLaw(KN, GN, GT, MU, lever=lever)
    c = _pair((2 * R - DELTA, 0.0, 0.0))
    v = np.array([v_i, v_j], dtype=float)[: len(ids)]
    w = np.array([omega, omega], dtype=float)[: len(ids)]
    return af.reevaluate_coulomb(c, np.array(ids), v, w, np.full(len(ids), R), law, fixed_radius=R)[0]


def test_normal_force_is_spring_plus_absolute_damping():
    # i approaches j (v_n = v_r·n = −0.01 m/s): F_n = k δ + γ_n 0.01 along n = +x
    f = _force((-0.01, 0.0, 0.0))
    assert f == pytest.approx([KN * DELTA + GN * 0.01, 0.0, 0.0], rel=1e-12)


def test_tangential_force_is_viscous_below_the_coulomb_cap_and_capped_above():
    cap = MU * KN * DELTA                      # 0.032 N
    slow = 0.1 * cap / GT                      # γ_t u = cap/10
    assert _force((0.0, slow, 0.0))[1] == pytest.approx(-GT * slow, rel=1e-12)
    assert _force((0.0, 10 * cap / GT, 0.0))[1] == pytest.approx(-cap, rel=1e-12)


def test_rolling_without_sliding_has_no_tangential_force_with_the_radius_lever():
    # v_t = v_r − w × b, w = (r ω_i + r ω_j)/|b|: ω = Ω ẑ on both gives w × b = 2 r Ω ŷ
    omega = 0.3
    f = _force((0.0, 2 * R * omega, 0.0), (0.0, 0.0, omega))
    assert abs(f[1]) < 1e-12 * KN * DELTA
    # the contact-point lever (LIGGGHTS) r − δ/2 leaves a sliding speed δ Ω: viscous (δΩγ_t ≪ cap)
    g = _force((0.0, 2 * R * omega, 0.0), (0.0, 0.0, omega), lever="contact")
    assert g[1] == pytest.approx(-GT * DELTA * omega, rel=1e-9)


def test_a_grain_missing_from_the_dump_is_fixed_at_rest():
    only_i = _force((0.0, 0.0, 0.0), ids=(1,))  # j (id 2) is a base grain: v = 0, radius R
    assert only_i == pytest.approx([KN * DELTA, 0.0, 0.0], rel=1e-12)


def test_half_step_velocities():
    v, w = np.array([[1.0, 0.0, 0.0]]), np.array([[0.0, 2.0, 0.0]])
    f, tq = np.array([[0.0, 0.0, 4.0]]), np.array([[0.0, 0.0, 1e-6]])
    m, dt = np.array([2.0]), 1e-3
    vh, wh = af.half_step_velocities(v, w, f, tq, m, np.array([R]), dt)
    assert vh[0] == pytest.approx([1.0, 0.0, -0.5 * dt * 4.0 / 2.0])
    assert wh[0] == pytest.approx([0.0, 2.0, -0.5 * dt * 1e-6 / (0.4 * 2.0 * R**2)])
    _, w_blocked = af.half_step_velocities(v, w, f, tq, m, np.array([R]), dt, rotation=False)
    assert np.array_equal(w_blocked, w)


def test_grain_residual_is_zero_for_balanced_grains_and_shows_a_wrong_force():
    # grain 1 on grain 2 on a fixed base grain 9 (absent), gravity −y, masses 1 and 2
    g = np.array([0.0, -10.0, 0.0])
    c = ContactFrame(0, np.array([1, 2]), np.array([2, 9]),
                     np.array([[0.0, 10.0, 0.0], [0.0, 30.0, 0.0]]), np.array([[0.0, 2 * R, 0.0]] * 2))
    ids, mass = np.array([1, 2]), np.array([1.0, 2.0])
    total = np.zeros((2, 3))                    # at rest: f = 0 on both
    assert np.abs(af.grain_residual(ids, total, mass, g, c)).max() == 0.0
    wrong = c.force + np.array([[1.0, 0.0, 0.0], [0.0, 0.0, 0.0]])
    r = af.grain_residual(ids, total, mass, g, c, wrong)
    assert r == pytest.approx(np.array([[-1.0, 0.0, 0.0], [1.0, 0.0, 0.0]]))
    ext = np.array([[0.0, 0.0, 0.0], [0.0, 0.0, 5.0]])   # a wall pushes grain 2 along z
    assert af.grain_residual(ids, np.array([[0, 0, 0], [0, 0, 5.0]]), mass, g, c, None, ext) == pytest.approx(np.zeros((2, 3)))


def test_bad_law_coefficients_are_named():
    with pytest.raises(ValueError, match="gamma_t"):
        af.CoulombLaw(KN, GN, -1.0, MU)
    with pytest.raises(ValueError, match="lever"):
        af.CoulombLaw(KN, GN, GT, MU, lever="arm")
    with pytest.raises(ValueError, match="engine"):
        af.CoulombLaw.of_engine("yade", kn=KN, gamma_n=GN, gamma_t=GT, mu=MU)
    assert af.CoulombLaw.of_engine("liggghts", kn=KN, gamma_n=GN, gamma_t=GT, mu=MU).lever == "contact"
