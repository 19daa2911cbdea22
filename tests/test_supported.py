"""2D periodic supported flows on both engines, from the same parameter file (thesis §7.2–7.3).

The thesis's periodic cell (L = 25d, h0 = 30d: 750 grains of ±20 % in size, k_n = 4000 N/m,
γ_n = 0.04 kg/s, γ_t = 5 kg/s, dt = 15 µs, μ_micro = 0.5), two initial speeds:

- V0 = 16 m/s, 1 s: the supported regime (fig. 7.7b) — a dilute basal layer under a dense
  plug that slides like a block, V_x(t) and E_c(D) linear (§7.3.1);
- V0 = 1 m/s, 0.4 s: dense from the base up (fig. 7.7a); the flow stops;
- h0 = 5d, V0 = 100 m/s, 0.3 s (125 grains, k_n raised to 156 250 N/m): gaseous, no dense
  plug (fig. 7.7c).

About 20-40 s of wall time per engine on 2 ranks.
"""

from __future__ import annotations

import json
import re

import numpy as np
import pytest

from granflow import runner
from granflow.decks import params as P
from granflow.decks import templater
from granflow.postproc import supported_periodic as S

from conftest import ENGINE_PARAMS, granflow

CASES = {
    "supported": {"v0": 16.0, "t_end": 1.0},
    "dense": {"v0": 1.0, "t_end": 0.4},
    # At the default kn = 4000 N/m a grain at 100 m/s can compress a contact by up to
    # v0 sqrt(m/kn) = 5 d: one went through the base and was lost (the decks stop on a lost
    # grain). kn is raised so that v0 sqrt(m/kn) = 0.8 d, as in the supported case (16 m/s
    # at 4000 N/m), with the same e_n and dt = t_c/50.
    "gaseous": {"v0": 100.0, "h0": "5d", "t_end": 0.3, "kn": 156250.0, "e_n": 0.895,
                "dt": "tc/50"},
}
#: μ_eff band for the supported run: the thesis's 0.35–0.45 (μ_micro in 0.1–1, V0 = 10 m/s,
#: §7.3.2) widened by 0.05 each side for this cell: 750 grains fitted over ≈ 0.8 s, i.e.
#: about 4 periods of the plug's bounce on its basal layer (≈ 0.2 s, which modulates the
#: local deceleration by ±50 %), and one seed. Measured here: 0.41–0.44 (both engines,
#: both estimators, windows 0.15–1.0 s).
MU_BAND = (0.30, 0.50)


@pytest.fixture(scope="module", params=ENGINE_PARAMS)
def runs(request, tmp_path_factory):
    engine = request.param
    base = tmp_path_factory.mktemp(f"supported-{engine}")
    out = {}
    for name, case in CASES.items():
        out[name] = runner.ensure_run("supported-periodic", case, engine, base / name, np=2, progress=False)
    return engine, out


def test_supported_regime_slides_like_a_block(runs):
    engine, dirs = runs
    a = S.analyze_run(dirs["supported"])
    r = a.record
    assert r["N"] == 750
    assert r["regime"] == "supported", r["regime_frame_counts"]
    w = r["supported_window"]
    # The basal layer forms while the start lattice lands (within ~0.1 s) and lasts.
    assert w["t_start_s"] < 0.15 and w["t_end_s"] > 0.95, w
    # A dilute basal layer several d thick under a dense plug at ν ≈ 0.8.
    hc = r["h_c_in_window_d"]
    assert hc["median"] > 4.0, hc
    at = r["profiles_at"]
    assert at["regime"] == "supported"
    assert 0.76 < at["nu_plug"] < 0.85, at
    prof = a.profiles
    y = prof["y_d"]
    basal = (y > 1) & (y < 0.5 * at["h_c_d"])
    plug = y > at["h_c_d"] + 2
    assert np.nanmax(prof["nu"][basal]) < 0.75
    # The basal layer is agitated (T_x high), the plug is not; V_x slips at the base.
    assert np.nanmean(prof["T_x"][basal]) > 5 * np.nanmean(prof["T_x"][plug & (prof["count_per_frame"] > 5)])
    assert at["V_x_slip_m_per_s"] > 1.0
    # Sliding block: linear V_x(t) and E_c(D), μ_eff in the band.
    f = r["fit"]
    assert f["linear"], f["linearity_criterion"]
    assert MU_BAND[0] < f["mu_eff"] < MU_BAND[1], f
    assert MU_BAND[0] < f["mu_from_velocity"] < MU_BAND[1], f
    assert f["mu_eff_err"] < 0.08
    assert abs(f["mu_eff"] - f["mu_from_velocity"]) < 0.05
    assert f["energy_line"]["r2"] > 0.98 and f["velocity_line"]["r2"] > 0.98


def test_slow_plug_stays_dense_and_stops(runs):
    engine, dirs = runs
    a = S.analyze_run(dirs["dense"])
    r = a.record
    assert r["regime"] == "dense", r["regime_frame_counts"]
    fr = a.frames
    late = fr["t_s"] > 0.1
    assert np.all(fr["regime"][late] == 0)
    assert np.nanmax(fr["h_c_d"][late]) <= S.H_DENSE_D
    assert np.nanmin(fr["nu_plug"][late]) > 0.78
    # With no basal layer the plug stops within a few tenths of a second (§7.2.3).
    assert abs(r["final"]["V_x_m_per_s"]) < 0.1


def test_thin_fast_layer_is_gaseous(runs):
    engine, dirs = runs
    r = S.analyze_run(dirs["gaseous"]).record
    assert r["regime"] == "gaseous", r["regime_frame_counts"]
    assert r["regime_frame_counts"]["gaseous"] >= 0.9 * sum(r["regime_frame_counts"].values())
    assert r["fit"] is None and r["supported_window"] is None


def test_granflow_analyze_writes_the_record_and_figures(runs):
    engine, dirs = runs
    run_dir = dirs["supported"]
    res = granflow("analyze", str(run_dir))
    assert res.returncode == 0, res.stderr
    assert "mu_eff" in res.stdout
    out = run_dir / "analysis"
    rec = json.loads((out / "analysis.json").read_text())
    assert rec["engine"] == engine and rec["engine_version"]
    assert rec["seed"] == 20011 and rec["parameters"]["v0"] == 16.0
    assert rec["fit"]["window"]["t_end_s"] > rec["fit"]["window"]["t_start_s"]
    for name in ("h_c.png", "V_x.png", "E_c_D.png", "profiles.png", "nu_map.png",
                 "profiles.csv", "series.csv", "frames.csv"):
        assert (out / name).stat().st_size > 0, name
    header = (out / "profiles.csv").read_text().splitlines()[0].split(",")
    assert {"y_d", "nu", "V_x", "T_x", "psi6"} <= set(header)


# ---------------------------------------------------------------- decks (no engine)


def _atoms(deck: str) -> list[str]:
    return re.findall(r"^create_atoms\s+(.*)$", deck, flags=re.M)


def test_both_engines_start_from_the_same_grains():
    decks = {e: templater.render(P.resolve("supported-periodic", engine=e), e)
             for e in ("lammps", "liggghts")}
    a, b = _atoms(decks["lammps"]), _atoms(decks["liggghts"])
    assert a == b and len(a) == 750 + 20
    types = [int(line.split()[0]) for line in a[:750]]
    assert [types.count(t) for t in range(1, 6)] == [150] * 5
    for e, deck in decks.items():
        assert "dimension       2" in deck and "enforce2d" in deck
        # sphere inertia (2/5) m R^2 in both: no `disc` keyword on the integrator
        assert re.search(r"^fix\s+integrate\s+flow\s+nve/sphere\s*$", deck, flags=re.M), e


def test_recipe_masses_and_sizes():
    p = P.resolve("supported-periodic")
    from granflow.decks.recipes import supported_periodic

    plan = supported_periodic(p)
    diam = [c["d"] for c in plan["classes"]]
    assert diam == pytest.approx([0.0032, 0.0036, 0.004, 0.0044, 0.0048])
    masses = np.array([c["m"] for c in plan["classes"]])
    counts = np.array([c["count"] for c in plan["classes"]])
    assert np.dot(masses, counts) / counts.sum() == pytest.approx(1.6e-4)
    assert masses / np.array(diam) ** 2 == pytest.approx(masses[0] / diam[0] ** 2)
    # No two start sites closer than the largest diameter; all above the base's tops.
    xy = np.array([(x, y) for _, x, y in plan["grains"]])
    dx = xy[:, None, 0] - xy[None, :, 0]
    dx -= p["L"] * np.round(dx / p["L"])
    dist = np.hypot(dx, xy[:, None, 1] - xy[None, :, 1]) + np.eye(len(xy))
    assert dist.min() > 0.0048
    assert xy[:, 1].min() > 0.5 * 0.004 + 0.5 * 0.0048


def test_random_start_places_every_grain_without_overlap_at_the_loose_fill():
    from granflow.decks.recipes import SUPPORTED_RANDOM_FILL, supported_periodic

    p = P.resolve("supported-periodic", {"start": "random"})
    plan = supported_periodic(p)
    lattice = supported_periodic(P.resolve("supported-periodic"))
    assert len(plan["grains"]) == 750 and plan["classes"] == lattice["classes"]
    types = np.array([t for t, _, _ in plan["grains"]])
    diam = np.array([c["d"] for c in plan["classes"]])[types - 1]
    xy = np.array([(x, y) for _, x, y in plan["grains"]])
    assert np.all((xy[:, 0] >= 0) & (xy[:, 0] < p["L"]))
    dx = xy[:, None, 0] - xy[None, :, 0]
    dx -= p["L"] * np.round(dx / p["L"])
    gap = np.hypot(dx, xy[:, None, 1] - xy[None, :, 1]) - 0.5 * (diam[:, None] + diam[None, :])
    np.fill_diagonal(gap, np.inf)
    assert gap.min() >= 0.0                                   # no overlap, periodic in x
    assert np.all(xy[:, 1] - 0.5 * diam > 0.5 * 0.004)       # clear of the base grains' tops
    band = (xy[:, 1] + 0.5 * diam).max() - (xy[:, 1] - 0.5 * diam).min()
    fill = np.sum(np.pi / 4 * diam**2) / (band * p["L"])
    # the band they fill is at most H = area / (fill L), so the fill over it is at least the target
    assert SUPPORTED_RANDOM_FILL <= fill < SUPPORTED_RANDOM_FILL * 1.05
    assert plan["box"][3] > xy[:, 1].max()                   # the box holds them
    a = _atoms(templater.render(p, "lammps"))
    assert a == _atoms(templater.render(P.resolve("supported-periodic", {"start": "random"},
                                                  engine="liggghts"), "liggghts"))


@pytest.mark.parametrize("override, match", [
    ({"start": "loose"}, "start = 'loose': must be one of lattice, random"),
    ({"polydispersity": 0.5}, "polydispersity must be < 0.5"),
    ({"size_classes": 0}, "size_classes must be >= 1"),
    ({"nu_c": 1.0}, "nu_c must be < 1"),
    ({"h0": "0d"}, "h0 must be > 0"),
])
def test_bad_parameters_are_refused(override, match):
    with pytest.raises(P.ParameterError, match=match):
        P.resolve("supported-periodic", override)


def test_time_step_is_checked_on_the_smallest_pair(tmp_path):
    """dt = 40 µs is below t_c/10 of the mean pair (44 µs) but not of the smallest (35 µs)."""
    p = P.resolve("supported-periodic", {"dt": 4e-5})
    with pytest.raises(P.ParameterError, match="smallest pair"):
        templater.write_run_dir(p, "lammps", tmp_path / "run")
    assert not (tmp_path / "run").exists()
    res = granflow("new", "supported-periodic", "-o", str(tmp_path / "cli"), "--set", "dt=4e-5")
    assert res.returncode == 2 and "smallest pair" in res.stderr
