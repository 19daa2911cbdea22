"""The open horizontal 2D channel fed by a plug (thesis §7.1) on both engines, and the
jam-front analysis.

Real runs (L = 150 d, h0 = 10 d, the thesis's grains and contact model):

- V0 = 2 m/s for 1.2 s (≈ 25-35 s of wall time): a dense flow that stops — a jam front
  forms downstream and climbs back towards the inlet (§7.1.2: "les grains s'arrêtent et
  forment un bouchon qui remonte dans le canal"). 2 m/s is the thesis's dense 4–6 m/s at
  L = 1250 d scaled by sqrt(150/1250): a plug stops after V0²/(2 μ_eff g), so the same stop
  position per channel length needs V0 ∝ sqrt(L).
- V0 = 16 m/s for 0.25 s (≈ 10 s): the grains cross the 0.6 m channel in 0.04 s at nearly
  V0 and leave; no jam forms.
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
from granflow.postproc import supported_open as J

from conftest import SLOW_ENGINE_PARAMS, granflow

CASES = {"dense": {"v0": 2.0, "t_end": 1.2}, "fast": {"v0": 16.0, "t_end": 0.25}}


@pytest.fixture(scope="module", params=SLOW_ENGINE_PARAMS)  # its runs: ~17 s
def runs(request, tmp_path_factory):
    engine = request.param
    base = tmp_path_factory.mktemp(f"supported-open-{engine}")
    out = {}
    for name, case in CASES.items():
        out[name] = runner.ensure_run("supported-open", case, engine, base / name, np=1, progress=False)
    return engine, out


# ---------------------------------------------------------------- real runs


def test_dense_plug_forms_a_jam_front_that_climbs_upstream(runs):
    engine, dirs = runs
    a = J.analyze_run(dirs["dense"])
    r, f = a.record, a.record["front"]
    assert r["regime"] == "jammed", f
    assert f["detected"] and 0.3 < f["t_first_s"] < 1.0, f
    # It first appears in the downstream part of the channel and climbs at least 30 d.
    assert f["x_down_d"] > 50 and f["x_down_d"] - f["x_up_d"] > 30, f
    # x_f decreases: a negative speed, well resolved, slower than the incoming plug
    # (a kinematic shock moves at q_in / (jam mass per length − flow mass per length),
    # which exceeds V0 only if the jam is barely denser or thicker than the plug).
    sp, err = f["speed_m_per_s"], f["speed_err_m_per_s"]
    assert -2.0 < sp < 0 and abs(sp) > 3 * err, f
    fr = a.front
    after = (fr["t_s"] >= f["t_down_s"]) & np.isfinite(fr["x_f_d"])
    x_late = fr["x_f_d"][after]
    assert x_late[-1] < x_late[0] - 30
    # The flow behind the front is dense (no dilute basal layer).
    assert r["downstream_state"]["regime"] == "dense", r["downstream_state"]


def test_fast_plug_flows_through_without_a_jam(runs):
    engine, dirs = runs
    a = J.analyze_run(dirs["fast"])
    r = a.record
    assert r["regime"] == "flowing" and not r["front"]["detected"], r["front"]
    assert np.all(np.isnan(a.front["x_f_d"]))
    assert r["counts"]["skipped_insertions"] == 0
    assert r["counts"]["removed_at_exit"] > r["counts"]["present_final"]


@pytest.mark.parametrize("case", list(CASES))
def test_every_grain_is_accounted_for(runs, case):
    """inserted = present + removed at the exit, at every series sample (none lost)."""
    engine, dirs = runs
    r = J.analyze_run(dirs[case])
    c = r.record["counts"]
    assert c["all_accounted_for"] and c["balance_max_abs"] == 0, c
    assert c["inserted"] == c["present_final"] + c["removed_at_exit"]
    assert np.all(r.series["balance"] == 0)
    # With no skipped column the inflow is exactly n_col per insert_every steps: columns
    # at steps 0, P, 2P, ... up to the last series sample.
    plan = templater.run_plan(P.resolve("supported-open", CASES[case]))
    if c["skipped_insertions"] == 0:
        last = round(r.series["t_s"][-1] / r.record["derived"]["dt"])
        assert c["inserted"] == plan["n_col"] * (last // plan["insert_every"] + 1)


def test_granflow_analyze_writes_the_front(runs):
    engine, dirs = runs
    res = granflow("analyze", str(dirs["dense"]))
    assert res.returncode == 0, res.stderr
    assert "jammed" in res.stdout
    out = dirs["dense"] / "analysis"
    rec = json.loads((out / "analysis.json").read_text())
    assert rec["engine"] == engine and rec["regime"] == "jammed"
    for name in ("front.png", "front.csv", "counts.csv"):
        assert (out / name).stat().st_size > 0, name


# ---------------------------------------------------------------- decks (no engine)


def test_both_engines_insert_the_same_columns():
    decks = {e: templater.render(P.resolve("supported-open", CASES["fast"], engine=e), e)
             for e in ("lammps", "liggghts")}
    a, b = (re.findall(r'"create_atoms ([^"]*)"', decks[e]) for e in decks)
    plan = templater.run_plan(P.resolve("supported-open", CASES["fast"]))
    assert a == b and len(a) == plan["n_col"] * plan["n_insert"]
    types = [int(s.split()[0]) for s in a]
    counts = [types.count(t) for t in range(1, 6)]
    assert max(counts) - min(counts) <= 1  # equal proportions of the 5 sizes
    for e, deck in decks.items():
        assert deck.count("delete_atoms    region exit") == plan["n_insert"], e
        assert "lost error" in deck


def test_inflow_is_the_plug_flux():
    """n_col per a/V0: h0 V0 / d² grains/s within the rounding of n_col (to whole grains)
    and of the period (up to a whole step)."""
    p = P.resolve("supported-open", CASES["fast"])
    plan = templater.run_plan(p)
    nominal = p["h0"] * p["v0"] / p["d"] ** 2
    a = plan["spacing"]
    exact = (p["h0"] * a / p["d"] ** 2) / (a / p["v0"])
    assert exact == pytest.approx(nominal)
    rounding = 0.5 / plan["n_col"] + 1.0 / plan["insert_every"]
    assert abs(plan["inflow_rate"] / nominal - 1) <= rounding


@pytest.mark.parametrize("override, match", [
    ({"v0": 0.0}, "v0 must be > 0"),
    ({"front_frac": 1.0}, "front_frac must be < 1"),
    ({"dt": 4e-5}, "smallest pair"),
    ({"restart_every": 1000}, "cannot resume"),
])
def test_bad_parameters_are_refused(override, match, tmp_path):
    with pytest.raises(P.ParameterError, match=match):
        templater.write_run_dir(P.resolve("supported-open", override), "lammps", tmp_path / "r")
    assert not (tmp_path / "r").exists()


# ---------------------------------------------------------------- synthetic arrays


def test_binned_velocity_and_front_position_exact():
    edges = np.arange(0.0, 8.0, 1.0)  # 7 bins
    x = np.repeat(np.arange(7) + 0.5, 3)
    v_bins = np.array([2.0, 2.0, 0.1, 2.0, 0.1, 0.1, 0.3])
    mean, n = J.binned_velocity(x, np.repeat(v_bins, 3), edges)
    assert mean == pytest.approx(v_bins) and np.all(n == 3)
    centres = edges[:-1] + 0.5
    # slow (< 0.2 x 2 = 0.4) = bins 2, 4, 5, 6: the first run of 2 starts at bin 4.
    assert J.front_position(centres, mean, 2.0, 0.2, run=2) == 4.5
    assert J.front_position(centres, mean, 2.0, 0.2, run=1) == 2.5
    assert math.isnan(J.front_position(centres, np.full(7, 2.0), 2.0))
    mean2, _ = J.binned_velocity(x[:2], np.zeros(2), edges)  # 2 grains < MIN_COUNT
    assert np.all(np.isnan(mean2))


def test_front_motion_speed_and_regimes_exact():
    t = np.arange(9) * 0.1
    x = np.array([np.nan, np.nan, 100.0, 110.0, 90.0, 70.0, 50.0, 30.0, 30.0])
    m = J.front_motion(t, x)
    assert m.t_first == pytest.approx(0.2) and m.x_down == 110.0 and m.t_down == pytest.approx(0.3)
    assert m.x_up == 30.0 and m.t_up == pytest.approx(0.7) and m.n == 5
    assert m.speed == pytest.approx(-200.0) and m.speed_err == pytest.approx(0.0, abs=1e-9)
    assert J.classify_channel(m, bin_width=5.0) == "jammed"
    still = J.front_motion(t, np.where(np.isfinite(x), 100.0, np.nan))
    assert J.classify_channel(still, bin_width=5.0) == "front"
    none = J.front_motion(t, np.full(9, np.nan))
    assert none.t_first is None and J.classify_channel(none, 5.0) == "flowing"
