"""The open inclined channel (thesis §5.2.1, §5.3) on both engines: a heap grows and saturates.

One small channel per engine (W = 4d, L = 24d, θ = 45°, Q = 4000 grains/s, soft k_n at the
thesis's e_n = 0.40), run once per session and shared by the tests of that engine.
"""

from __future__ import annotations

import json

import pytest

from conftest import ENGINE_PARAMS, SLOW_ENGINE_PARAMS, granflow, needs_liggghts
from granflow.decks import params, templater
from granflow.decks.params import ParameterError
from granflow.postproc import ssh_open
from granflow import runner
from granflow.runner import RunError, run

SMALL = {"W": "4d", "L": "24d", "H": "30d", "jet_height": "22d", "jet_length": "6d", "Q": 4000.0,
         "theta": 45.0, "t_end": 2.0, "dump_dt": 0.05, "series_dt": 0.01, "steady_tol": 0.1}


_RUNS: dict[str, tuple] = {}


def _small_channel(engine: str, tmp_path_factory) -> tuple:
    """The small channel's run and analysis on ``engine``, once per session."""
    if engine not in _RUNS:
        out = runner.ensure_run("ssh-open", SMALL, engine, tmp_path_factory.mktemp(f"open-{engine}") / "run",
                                progress=False)
        a = ssh_open.analyze_run(out)
        ssh_open.write_analysis(a, out)
        _RUNS[engine] = (engine, out, a)
    return _RUNS[engine]


@pytest.fixture(scope="module", params=SLOW_ENGINE_PARAMS)  # the small channel: ~50 s
def small_channel(request, tmp_path_factory):
    return _small_channel(request.param, tmp_path_factory)


def test_bad_jet_is_refused_before_any_engine(tmp_path):
    # 9000 grains/s through a 2d x 3d jet at 1 m/s would be a jet denser than 0.3.
    bad = {"W": "4d", "jet_length": "2d", "v_jet": 1.0}
    with pytest.raises(ParameterError, match=r"Q = 9000.*packing fraction"):
        templater.write_run_dir(params.resolve("ssh-open", bad), "lammps", tmp_path / "x")
    assert not (tmp_path / "x").exists()
    r = granflow("new", "ssh-open", "-o", str(tmp_path / "y"), "--set", "jet_length=30d", "--set", "L=20d")
    assert r.returncode != 0 and "jet_length" in r.stderr and not (tmp_path / "y").exists()


def test_insertion_period_makes_q_exact():
    p = params.resolve("ssh-open", {"Q": 7000.0})
    every, dt = p.derived["insert_every"], p.derived["dt"]
    assert every * dt * 7000.0 == pytest.approx(1.0, rel=1e-12)
    assert dt <= p.derived["dt_requested"] and dt > p.derived["dt_requested"] * (1 - 1 / every)


def test_meshes_written_beside_the_deck(tmp_path):
    out = templater.write_run_dir(params.resolve("ssh-open", SMALL, engine="liggghts"), "liggghts",
                                  tmp_path / "run")
    from granflow.wall_meshes import validate_stl

    deck = (out / "in.liggghts").read_text()
    for name in ("floor", "back", "side_lo", "side_hi", "outlet"):
        assert f"file {name}.stl" in deck
        validate_stl(out / f"{name}.stl", name=name)


def test_inflow_achieved_and_heap_saturates(small_channel):
    engine, out, a = small_channel
    r = a.record
    # One grain every M steps, none refused: the achieved rate is the requested one to
    # the counting resolution (a few grains over ~8000).
    assert r["inflow"]["Q_achieved_rel"] == pytest.approx(1.0, abs=0.01)
    checks = json.loads((out / "run.json").read_text())["checks"]
    assert checks["Q_achieved"] == pytest.approx(r["inflow"]["Q_achieved"], rel=1e-12)
    # N(t) rises well past its value when the front reaches the outlet, then a plateau
    # (the steady window, found on N(t) to 10 %) where Q_out balances Q_in.
    t, n = a.series["time_s"], a.series["N_channel"]
    at_front = n[t <= r["front_at_outlet_s"]].max()
    assert at_front < 0.7 * r["N_steady"]
    assert r["steady_window"]["t_start_s"] > r["front_at_outlet_s"]
    assert r["inflow"]["Q_out_over_Q_in"] == pytest.approx(1.0, abs=0.1)


def test_free_surface_steeper_than_channel(small_channel):
    engine, out, a = small_channel
    p, theta = a.record["phi"], SMALL["theta"]
    # A static heap under the flow: every estimator finds phi above theta by degrees, and
    # they agree within 3° (thesis: 1° on 50 000 grains; here ~900 flowing grains over 30
    # frames, and phi3, a mean of ratios V_Y/V_X, weighs the slow grains most).
    for k in ("phi1", "phi2", "phi3"):
        assert p[k] > theta + 3.0, (k, p[k])
    assert p["spread"] < 3.0
    assert abs(p["from_surface"] - p["phi2"]) < 3.0 + 3 * p["from_surface_err"]


def test_flowing_layer_uniform_along_x(small_channel):
    engine, out, a = small_channel
    fl = a.record["flowing_layer"]
    # Three windows of 3d along the uniform part: h within 35 % of its mean (h is ~10 d,
    # from tangents on d/2 slabs over ~30 frames), the surface speed within 25 %. Under the
    # flowing layer a static heap, thickest upstream (§5.1.1: it thins towards the outlet).
    assert fl["h_mean_d"] > 2.0
    assert fl["H_d"][0] - fl["h_d"][0] > 2.0
    assert fl["h_max_rel_dev"] < 0.35
    assert fl["v_surface_max_rel_dev"] < 0.25


def test_bcre_fit_of_the_run(small_channel):
    engine, out, a = small_channel
    fit = a.record["heap"]["bcre_fit"]
    assert fit is not None
    assert fit["A_inf_m2"] > 0 and 0 < fit["tau_s"] < SMALL["t_end"]
    assert fit["residual_rms_rel"] < 0.1
    assert (out / "analysis" / "analysis.json").is_file()


@pytest.mark.engine
def test_congested_jet_fails_the_run(tmp_path):
    # A jet inside the pile (1d above a nearly flat channel): insertions are refused as the
    # grains pile up under it, and the runner must say so instead of finishing quietly.
    p = params.resolve("ssh-open", {"W": "3d", "L": "12d", "H": "10d", "jet_height": "1d",
                                    "jet_length": "8d", "theta": 5.0, "Q": 3000.0, "v_jet": 4.0,
                                    "t_end": 0.4})
    out = templater.write_run_dir(p, "lammps", tmp_path / "run")
    with pytest.raises(RunError, match=r"inflow: achieved Q = .* below the requested Q = 3000"):
        run(out, progress=False)
    assert json.loads((out / "run.json").read_text())["state"] == "failed"


@pytest.mark.engine
@pytest.mark.slow
@pytest.mark.liggghts
@needs_liggghts
def test_engines_agree_on_the_heap(tmp_path_factory):
    # The same parameter file on both engines: the same physics to within the run-to-run
    # scatter of a small random-inflow channel (different random jets): phi within 3°,
    # grains in the channel within 10 %, h within 25 %.
    a, b = (_small_channel(e, tmp_path_factory)[2].record for e in ("lammps", "liggghts"))
    assert abs(a["phi"]["phi1"] - b["phi"]["phi1"]) < 3.0
    assert b["N_steady"] == pytest.approx(a["N_steady"], rel=0.10)
    assert b["flowing_layer"]["h_mean_d"] == pytest.approx(a["flowing_layer"]["h_mean_d"], rel=0.25)


@pytest.mark.parametrize("engine", ENGINE_PARAMS)
def test_interrupted_run_resumes_with_exact_counts(tmp_path, engine):
    # The engines keep neither the inserted nor the removed count in their restart files;
    # the inserted count comes from atom ids and the removal counter is carried over, so a
    # resumed run still inserts exactly Q t_end grains and loses none.
    import signal
    import subprocess
    import time

    from conftest import granflow_exe

    p = params.resolve("ssh-open", {**SMALL, "t_end": 0.5, "restart_every": 20000}, engine=engine)
    out = templater.write_run_dir(p, engine, tmp_path / "run")
    proc = subprocess.Popen([granflow_exe(), "run", "-q", str(out)], stdout=subprocess.PIPE,
                            stderr=subprocess.PIPE, text=True)
    deadline = time.monotonic() + 300
    while not list((out / "restart").glob("restart.*")) and time.monotonic() < deadline and proc.poll() is None:
        time.sleep(0.05)
    proc.send_signal(signal.SIGINT)
    proc.communicate(timeout=60)
    if json.loads((out / "run.json").read_text())["state"] == "completed":
        pytest.skip("the run finished before it could be interrupted")
    assert granflow("run", "-q", "--resume", str(out)).returncode == 0
    rec = json.loads((out / "run.json").read_text())
    assert rec["state"] == "completed" and rec["resumed_from_step"] > 0
    assert rec["checks"]["n_inserted"] == round(SMALL["Q"] * 0.5)
    assert rec["checks"]["n_unaccounted"] == 0


#: A small channel started from a pre-built heap: settled 0.3 s normal to the base, then tilted.
HEAP = {**SMALL, "heap_angle": 60.0, "t_settle": 0.3, "t_end": 0.5}


@pytest.mark.parametrize("bad, match", [
    ({"heap_angle": 40.0}, r"heap_angle = 40.*steeper than the channel \(theta = 45"),
    ({"heap_angle": 85.0}, r"heap_angle = 85.*2 d under the jet \(jet_height = 22d\)"),
    ({"heap_angle": 60.0, "t_settle": 2.0}, r"t_settle = 2.*before the inflow does"),
    ({"t_settle": 0.2}, r"t_settle = 0.2: only a pre-built heap settles"),
])
def test_bad_heap_is_refused_before_any_engine(tmp_path, bad, match):
    with pytest.raises(ParameterError, match=match):
        templater.write_run_dir(params.resolve("ssh-open", {**SMALL, **bad}), "lammps", tmp_path / "x")
    assert not (tmp_path / "x").exists()


def test_heap_sites_lie_inside_the_channel_under_the_plane():
    # The recipe's count is the engines' (test below); here, its geometry: every site of the
    # block between the walls, short of the outlet, and the plane's normal pointing down
    # into the heap at heap_angle − θ from the base normal.
    import math

    from granflow.decks import recipes

    p = params.resolve("ssh-open", HEAP)
    d, L, W = p["d"], p["L"], p["W"]
    heap = recipes.open_heap(p, floor_top=0.5 * d, jet_y0=p["jet_height"])
    x0, x1, y0, y1, z0, z1 = heap["block"]
    assert x0 == 0.0 and x1 < L and z0 > 0 and z1 < W and y0 >= 0.5 * d
    nx, ny, _ = heap["plane_normal"]
    assert math.degrees(math.atan2(-nx, -ny)) == pytest.approx(60.0 - 45.0)
    assert heap["top"] / d == pytest.approx(1.0 + 0.5 * 1.02 - 0.5 + 24 * math.tan(math.radians(15)), rel=1e-9)
    assert 0 < heap["n_heap"] < (x1 / heap["spacing"] + 1) * (y1 / heap["spacing"] + 1) * 4


@pytest.mark.engine
@pytest.mark.parametrize("engine", ENGINE_PARAMS)
def test_prebuilt_heap_settles_then_the_inflow_starts(tmp_path, engine):
    # Each engine fills exactly the lattice sites the recipe counts; the heap settles with
    # the inflow off (no grain inserted, its kinetic energy at the tilt below 1 % of m g d
    # a grain: v_rms < 0.03 m/s, where a falling grain has ~0.3 m/s); after the tilt the
    # jet runs at the requested Q (the inflow check fits the rate from the tilt on) and
    # the heap's grains flow downhill (Σ v_x > 0).
    import numpy as np

    from granflow.decks import recipes
    from granflow.postproc.series import read_series

    p = params.resolve("ssh-open", HEAP, engine=engine)
    n_heap = recipes.open_heap(p, floor_top=0.5 * p["d"], jet_y0=p["jet_height"])["n_heap"]
    out = templater.write_run_dir(p, engine, tmp_path / "run")
    run(out, progress=False)
    s = read_series(out, p["dt"])
    t_tilt = p.derived["t_inflow_start"]
    settling = s.time < t_tilt - 1e-9
    assert s["n_channel"][0] == n_heap and s["n_in"][0] == n_heap
    assert np.all(s["n_in"][settling] == n_heap)
    k = int(np.searchsorted(s.time, t_tilt - 1e-9))
    assert s["ke"][k] < 0.01 * n_heap * p["m"] * 9.81 * p["d"]
    rec = json.loads((out / "run.json").read_text())
    assert rec["checks"]["n_heap_built"] == n_heap
    assert rec["checks"]["Q_achieved"] == pytest.approx(SMALL["Q"], rel=0.05)
    assert rec["checks"]["n_unaccounted"] == 0
    assert s["vxsum"][-1] > 0
