"""2D long-runout avalanche on both engines (thesis §7.4.3) and the runout analysis.

Real runs: 300 grains (the thesis's mix: ±20 % in size, k_n = 4000 N/m, γ_n = 0.04 kg/s,
γ_t = 5 kg/s, dt = 15 µs, μ = 0.5) released at rest from a 100 d high slope at 45° onto an
800 d rough plane, run until v_rms < 1 cm/s (≈ 4.4 s simulated, ≈ 15-30 s of wall time per
engine); the same set-up stopped by the maximum time at 0.3 s. Synthetic arrays check
α, β, L_max and ⟨v⟩_max against exact answers.
"""

from __future__ import annotations

import json
import math
import re

import numpy as np
import pytest

from granflow import runner
from granflow.decks import params as P
from granflow.decks import templater
from granflow.postproc import avalanche as R

from conftest import SLOW_ENGINE_PARAMS, granflow

CASE = {"N": 300, "drop_height": "100d", "L": "800d", "t_end": 8.0}
SHORT = {**CASE, "t_end": 0.3}


@pytest.fixture(scope="module", params=SLOW_ENGINE_PARAMS)  # its two runs: ~18 s
def runs(request, tmp_path_factory):
    engine = request.param
    base = tmp_path_factory.mktemp(f"avalanche-{engine}")
    out = {}
    for name, case in (("full", CASE), ("short", SHORT)):
        out[name] = runner.ensure_run("avalanche", case, engine, base / name, np=1, progress=False)
    return engine, out


# ---------------------------------------------------------------- real runs


def test_the_avalanche_stops_and_every_grain_is_accounted_for(runs):
    engine, dirs = runs
    r = R.analyze_run(dirs["full"]).record
    c, st = r["counts"], r["stop"]
    assert c["initial"] == c["final"] == c["min_in_series"] == 300, c
    assert c["below_base"] == 0 and c["at_far_wall"] == 0, c
    assert c["all_accounted_for"]
    # Stopped by the criterion, well before the maximum time, at a check step.
    assert st["criterion_met"], st
    assert st["v_rms_final_m_per_s"] < 0.01
    assert 1.0 < st["t_s"] < 0.9 * CASE["t_end"], st
    every = templater.run_plan(P.resolve("avalanche", CASE))["check_every"]
    assert round(st["t_s"] / r["derived"]["dt"]) % every == 0
    # The mass accelerated down the slope: <v>_max lies between a tenth of and the
    # free-fall speed from the initial centre of mass, sqrt(2 g y_cm) (energy bound).
    assert 0.1 * r["v_free_fall_m_per_s"] < r["v_mean_max_m_per_s"] < r["v_free_fall_m_per_s"]


def test_alpha_and_beta_lie_between_zero_and_the_slope(runs):
    """0 < β ≤ tan φ: energy balance m g H = W_friction; for a sliding block the friction
    work is μ_eff m g × (horizontal distance) along any path, so β = μ_eff, and a mass that
    slides off the slope from rest needs μ_eff < tan φ. The same bound holds for α here
    (H_max exceeds H only by the block's upper half, L_max exceeds L by the deposit's spread);
    a stray stopped by the far wall only shortens L_max, which makes α larger, so the bound
    is the stricter.
    β > α, not the reverse: L_max − L (the spread of the deposit downstream of its centre of
    mass, hundreds of d for a 300-grain avalanche on e_n = 0.9 grains, plus the block's
    half-width upstream) is far larger than H_max − H (the block's upper half, ≈ 9 d, plus
    the final centre of mass above the lowest grain, ≈ 1 d); the thesis's field data
    (fig. 7.15, Legros 2002) use α because it is the smaller, easier measure."""
    engine, dirs = runs
    r = R.analyze_run(dirs["full"]).record
    tan_phi = math.tan(math.radians(45.0))
    assert 0 < r["beta"] <= tan_phi, r["beta"]
    assert 0 < r["alpha"] <= tan_phi, r["alpha"]
    assert r["alpha"] < r["beta"], (r["alpha"], r["beta"])
    # The centre of mass travels beyond the slope's foot (100 d) onto the plane.
    assert r["cm_final_d"][0] > 100 and r["cm_final_d"][1] < 5, r["cm_final_d"]
    assert r["L_max_d"] > r["L_cm_d"] > 0
    # Without the 1 % farthest strays the front is nearer: α ≤ α_q99, within the same bound.
    assert r["alpha"] <= r["alpha_q99"] <= tan_phi, r["alpha_q99"]
    # A stray that touched the far wall (x_end + d/2) is reported: L_max is then a lower bound.
    assert r["L_max_is_lower_bound"] == (r["x_reach_d"] >= r["x_end_d"] - 1.0)


def test_the_maximum_time_ends_a_run_that_has_not_stopped(runs):
    engine, dirs = runs
    r = R.analyze_run(dirs["short"]).record
    st = r["stop"]
    assert not st["criterion_met"] and st["v_rms_final_m_per_s"] > 0.1, st
    assert st["t_s"] == pytest.approx(0.3, abs=r["parameters"]["stop_check_dt"])
    assert r["counts"]["all_accounted_for"]


def test_granflow_analyze_and_report(runs, tmp_path):
    engine, dirs = runs
    res = granflow("analyze", str(dirs["full"]))
    assert res.returncode == 0, res.stderr
    assert "alpha" in res.stdout and "beta" in res.stdout
    out = dirs["full"] / "analysis"
    rec = json.loads((out / "analysis.json").read_text())
    assert rec["engine"] == engine and rec["engine_version"]
    for name in ("runout.png", "v_mean.png", "series.csv"):
        assert (out / name).stat().st_size > 0, name
    res = granflow("report", str(dirs["full"]), str(dirs["short"]), "-o", str(tmp_path / "rep"))
    assert res.returncode == 0, res.stderr
    table = (tmp_path / "rep" / "runout.csv").read_text().splitlines()
    assert table[0].split(",")[:5] == ["N", "alpha", "beta", "v_mean_max_m_per_s", "L_max_d"]
    assert len(table) == 3
    assert (tmp_path / "rep" / "alpha_beta_vs_N.png").stat().st_size > 0


# ---------------------------------------------------------------- decks (no engine)


def test_both_engines_start_from_the_same_grains():
    decks = {e: templater.render(P.resolve("avalanche", CASE, engine=e), e)
             for e in ("lammps", "liggghts")}
    a, b = (re.findall(r"^create_atoms\s+(.*)$", decks[e], flags=re.M) for e in decks)
    assert a == b
    plan = templater.run_plan(P.resolve("avalanche", CASE))
    assert len(a) == 300 + len(plan["base"])
    for e, deck in decks.items():
        assert "dimension       2" in deck and "enforce2d" in deck
        assert re.search(r"^fix\s+integrate\s+flow\s+nve/sphere\s*$", deck, flags=re.M), e
        assert "lost error" in deck  # a grain is never dropped silently
        assert re.search(r'^if\s+"\$\{vrms\} < 0\.01" then "jump SELF stopped"', deck, flags=re.M), e


def test_start_block_sits_above_the_slope_without_overlaps():
    p = P.resolve("avalanche", CASE)
    plan = templater.run_plan(p)
    d = p["d"]
    xy = np.array([(x, y) for _, x, y in plan["grains"]])
    dist = np.hypot(*(xy[:, None, :] - xy[None, :, :]).transpose(2, 0, 1)) + np.eye(len(xy))
    assert dist.min() > 1.2 * d  # the largest diameter
    # Normal distance to the slope's centre line exceeds d/2 + the largest radius.
    phi = math.radians(45.0)
    normal = (xy[:, 1] - R.base_height(xy[:, 0], p["drop_height"], 45.0)) * math.cos(phi)
    assert normal.min() > 0.5 * d + 0.6 * d
    assert xy[:, 0].min() > 0.6 * d  # clear of the back wall at x = 0
    base = np.array(plan["base"])
    gaps = np.hypot(*np.diff(base, axis=0).T) / d
    assert gaps.min() > 1.2 and gaps.max() < 1.3  # about 1.25 d along slope and plane


@pytest.mark.parametrize("override, match", [
    ({"N": 20000}, "N = 20000: the start block"),
    ({"phi": 90.0}, "phi must be < 90"),
    ({"v_stop": 0.0}, "v_stop must be > 0"),
    ({"drop_height": "0d"}, "drop_height must be > 0"),
    ({"restart_every": 1000}, "cannot resume"),
    ({"inertia": 0.0}, "inertia must be > 0"),
])
def test_bad_parameters_are_refused(override, match, tmp_path):
    with pytest.raises(P.ParameterError, match=match):
        p = P.resolve("avalanche", override)
        templater.write_run_dir(p, "lammps", tmp_path / "run")
    assert not (tmp_path / "run").exists()


def test_another_inertia_is_refused_on_liggghts(tmp_path):
    with pytest.raises(P.ParameterError, match=r"inertia = 1.6: .*needs LAMMPS"):
        P.resolve("avalanche", {"inertia": 1.6}, engine="liggghts")


@pytest.mark.engine
@pytest.mark.parametrize("inertia", [0.4, 1.6])
def test_grains_turn_with_the_inertia_asked_for(tmp_path, inertia):
    # With inertia = k each grain is a rigid body of I = k m R² (the thesis's (2/5) m d² is
    # k = 1.6): the engine's rotational energy of the bodies (compute erotate/rigid, from the
    # bodies' own inertia) equals Σ ½ k m R² ω_z² of the dumped grains at the last frame,
    # to the series' 6 printed digits. (The rigid-body dynamics themselves: a sphere rolling
    # down a 30° wall reaches g sin θ t/(1 + k) to 5e-5, docs/engines.md.)
    p = P.resolve("avalanche", {**SHORT, "N": 50, "inertia": inertia})
    out = templater.write_run_dir(p, "lammps", tmp_path / "run")
    runner.run(out, progress=False)
    from granflow.postproc import dump
    from granflow.postproc.series import read_series

    frames = list(dump.read_frames(next(out.glob("dump.atoms*"))))
    f = frames[-1]
    s = read_series(out, p["dt"])
    assert s.step[-1] == f.timestep and f["id"].size == 50
    e_rot = 0.5 * inertia * np.sum(f["mass"] * f["radius"] ** 2 * f["omegaz"] ** 2)
    assert e_rot > 0 and s["erot"][-1] == pytest.approx(e_rot, rel=1e-5)


# ---------------------------------------------------------------- synthetic arrays


def test_rigid_translation_gives_exact_ratios():
    """A 10 x 4 block translated by (+30, −6): β = 6/30; α = (6 + 3)/(30 + 9)."""
    gx, gy = np.meshgrid(np.arange(10.0), 20.0 + np.arange(4.0))
    x0, y0 = gx.ravel(), gy.ravel()
    r = R.runout_ratios(x0, y0, x0 + 30.0, y0 - 6.0)
    assert r.beta == pytest.approx(6.0 / 30.0, rel=1e-12)
    assert r.H_max == pytest.approx(3.0 + 6.0) and r.L_max == pytest.approx(9.0 + 30.0)
    assert r.alpha == pytest.approx(9.0 / 39.0, rel=1e-12)
    assert r.cm_initial == pytest.approx((4.5, 21.5))


def test_centre_of_mass_is_mass_weighted():
    # Grains of mass 1 and 3: x̄ 0 -> 7.5 (the heavy one goes 0 -> 10, the light 0 -> 0),
    # ȳ 4 -> 0.25 (heavy 4 -> 0, light 4 -> 1); H_max = 4 − 0, L_max = 10 − 0.
    r = R.runout_ratios([0.0, 0.0], [4.0, 4.0], [0.0, 10.0], [1.0, 0.0], mass=[1.0, 3.0])
    assert r.cm_final == pytest.approx((7.5, 0.25))
    assert r.beta == pytest.approx(3.75 / 7.5)
    assert r.alpha == pytest.approx(0.4)


def test_runout_ratios_refuse_mismatched_grains_and_flag_no_travel():
    with pytest.raises(ValueError, match="same grains"):
        R.runout_ratios([0, 1], [1, 1], [2], [0])
    with pytest.raises(ValueError, match="mass must be positive"):
        R.runout_ratios([0], [1], [1], [0], mass=[0.0])
    r = R.runout_ratios([5.0], [1.0], [5.0], [1.0])  # nothing moved: L = 0
    assert math.isnan(r.beta) and math.isnan(r.alpha)


def test_mean_speed_max_and_counts():
    t = np.linspace(0, 2, 21)
    v = 3.0 - np.abs(t - 0.7) * 2
    assert R.mean_speed_max(t, v) == pytest.approx((3.0, 0.7))
    x = np.array([0.0, 50.0, 150.0, 399.0])
    y = np.array([100.0, 49.0, 0.6, 0.6])  # on the slope H = 100, φ = 45°: line y = 100 − x
    assert R.base_height(x, 100.0, 45.0) == pytest.approx([100.0, 50.0, 0.0, 0.0])
    assert R.below_base(x, y, 100.0, 45.0, 1.0) == 1  # 49 < 50 − 0.5
    assert R.at_end(x, 400.0, 1.0) == 1


def test_deposit_front_is_the_quantile():
    x = np.arange(101.0)
    assert R.deposit_front(x) == pytest.approx(99.0)
    assert R.deposit_front(x, 1.0) == 100.0
    with pytest.raises(ValueError):
        R.deposit_front(x, 0.0)


def test_trend_vs_ln_n_is_exact_on_a_log_law():
    n = np.array([200, 800, 3200])
    tr = R.trend_vs_n(n, 0.9 - 0.05 * np.log(n))
    assert tr["slope_per_ln_N"] == pytest.approx(-0.05) and tr["intercept"] == pytest.approx(0.9)
