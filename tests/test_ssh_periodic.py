"""Periodic SSH cell on both engines, from the same parameter file (thesis §5.2.2, §6.3).

Two small cells (1200 grains, W = 5d, L = 10d, k_n softened to 4000 N/m at the thesis e_n = 0.40 — measured
to keep the flowing layer's shape and h, docs/engines.md — at dt = t_c/50):

- side-wall friction μ_G/P = 0.8 at φ = 40°: the flow localises in a surface layer over a
  creeping heap (SSH regime, ξ ≫ 1);
- frictionless walls μ_G/P = 0 at φ = 18°: the whole depth shears, Bagnold-like, at a
  near-constant packing fraction (§6.3: "no static heap at any depth").

Each run simulates 2.5 s (about 20 s of wall time on 2 ranks).
"""

from __future__ import annotations

import json

import numpy as np
import pytest

from granflow import runner
from granflow.decks import params as P
from granflow.decks import templater
from granflow.postproc import ssh_periodic as ssh

from conftest import SLOW_ENGINE_PARAMS, granflow

SMALL_CELL = {"kn": 4000.0, "e_n": 0.4, "N": 1200, "t_end": 2.5, "dump_dt": 0.02}
CASES = {
    "walls": {"mu_wall": 0.8, "phi": 40.0},
    "frictionless": {"mu_wall": 0.0, "phi": 18.0},
}
#: A 1200-grain cell's E_c and Q fluctuate by ~10 %: the plateau test needs 15 % there.
STEADY_TOL = 0.15


@pytest.fixture(scope="module", params=SLOW_ENGINE_PARAMS)  # two 1200-grain runs: ~1 min
def runs(request, tmp_path_factory):
    engine = request.param
    base = tmp_path_factory.mktemp(f"ssh-{engine}")
    out = {}
    for name, case in CASES.items():
        out[name] = runner.ensure_run("ssh-periodic", {**SMALL_CELL, **case}, engine, base / name,
                                      np=2, progress=False)
    return engine, out


def test_side_wall_friction_localises_the_flow(runs):
    engine, dirs = runs
    a = ssh.analyze_run(dirs["walls"], steady_tol=STEADY_TOL)
    r = a.record
    assert not r["steady_window"]["criterion"].startswith("given")
    depth = r["free_surface_d"]
    h = r["flowing_thickness"]["h_d"]
    # Velocity at half depth is a few % of the surface velocity (creep), not a shear flow.
    assert r["localisation_ratio"] < 0.05, r["localisation_ratio"]
    # h (tangent method) is well below the pile depth: the thesis's h ≈ 5-6 d here.
    assert 2.0 < h < 0.4 * depth, (h, depth)
    # Below the flowing layer V_x decays exponentially over a few d (2-3 d, docs/engines.md).
    ell = r["flowing_thickness"]["creep_length_d"]
    assert ell is not None and 0.5 < ell < 8.0, ell
    # The heap is dense, with ~4-6 contacts per grain (thesis ≈ 6 at k_n = 4e4).
    assert 3.5 < r["contacts_per_grain_heap"] < 7.0
    assert 0.55 < r["packing_fit"]["nu0"] < 0.66


def test_frictionless_walls_shear_the_whole_depth(runs):
    """§6.3: without wall friction there is no static heap at any depth. This 21 d deep
    cell is near its stopping angle at 14–18° and flows intermittently there (E_c varies
    by 2× over 0.1 s on both engines and both LAMMPS styles; at 14–15° it may come to rest),
    so the profile is averaged over the last half of the run at 18°, where it keeps flowing."""
    engine, dirs = runs
    t_end = SMALL_CELL["t_end"]
    r = ssh.analyze_run(dirs["frictionless"], window=(t_end / 2, t_end)).record
    depth = r["free_surface_d"]
    assert r["localisation_ratio"] > 0.5, r["localisation_ratio"]
    # Bagnold-like: the steepest shear sits at the base, so the tangent reaches it.
    assert r["flowing_thickness"]["h_d"] > 0.8 * depth
    # Near-constant packing fraction through the depth (2 d above the base to 3 d below the surface).
    nu = r["packing_interior"]
    assert nu["std"] < 0.02 and 0.52 < nu["mean"] < 0.64, nu


def test_analyze_command_writes_results_and_figures(runs):
    engine, dirs = runs
    r = granflow("analyze", str(dirs["walls"]), "--steady-tol", str(STEADY_TOL))
    assert r.returncode == 0, r.stderr
    out = dirs["walls"] / "analysis"
    for name in ("analysis.json", "profiles.csv", "packing_fine.csv", "profiles_z.csv",
                 "profiles.png", "packing_semilog.png", "series.png"):
        assert (out / name).stat().st_size > 0, name
    rec = json.loads((out / "analysis.json").read_text())
    assert rec["engine"] == engine and rec["engine_version"]
    assert rec["parameters"]["mu_wall"] == 0.8 and rec["seed"] == 20011
    header = (out / "profiles.csv").read_text().splitlines()[0].split(",")
    for col in ("y_d", "nu", "vx", "Tx", "Ty", "Tz", "n_c", "omegaz", "vorticity", "p_wall",
                "p_hydrostatic", "mu_star"):
        assert col in header


def test_wall_stresses_follow_the_thesis(runs):
    """§6.1.6: μ* = |⟨F_t⟩|/|⟨F_n⟩| is bounded by μ_G/P (Coulomb, per contact), high where
    the wall contacts slide (the flowing layer) and drops in the heap. Measured here:
    ≈ 0.35 in the flowing layer and ≈ 0.1 in the deep heap at μ_G/P = 0.8 (the thesis
    reports μ* ≈ μ_G/P in the flow: in this small cell the wall contacts of the flowing
    layer are short collisions whose tangential forces are not all along −x)."""
    engine, dirs = runs
    a = ssh.analyze_run(dirs["walls"], steady_tol=STEADY_TOL)
    p, r = a.profiles_y, a.record
    y_s, h = r["free_surface_d"], r["flowing_thickness"]["h_d"]
    flowing = (p["y_d"] > y_s - h) & (p["y_d"] < y_s - 1) & (p["wall_contacts"] > 1)
    heap = (p["y_d"] > 2) & (p["y_d"] < y_s - h - 8) & (p["wall_contacts"] > 1)  # deep heap
    # Ratio of means over each region: slabs weighted by their normal load.
    mu_flow = float(np.average(p["mu_star"][flowing], weights=p["p_wall"][flowing]))
    mu_heap = float(np.average(p["mu_star"][heap], weights=p["p_wall"][heap]))
    sampled = p["wall_contacts"] > 1
    # 5 % above μ_G/P for the dashpot part of F_n, which the Coulomb cap does not see.
    assert float(np.nanmax(p["mu_star"][sampled])) <= 0.8 * 1.05
    assert 0.25 < mu_flow <= 0.84, mu_flow
    assert mu_heap < 0.5 * mu_flow, (mu_heap, mu_flow)
    # The wall pressure grows with depth like the hydrostatic pressure (same order).
    deep = heap & (p["p_hydrostatic"] > 0)
    ratio = p["p_wall"][deep] / p["p_hydrostatic"][deep]
    assert 0.1 < float(ratio.mean()) < 3.0


def test_analysis_refuses_an_unfinished_run(tmp_path):
    p = P.resolve("ssh-periodic", SMALL_CELL)
    run_dir = templater.write_run_dir(p, "lammps", tmp_path / "r")
    r = granflow("analyze", str(run_dir))
    assert r.returncode == 2 and "not 'completed'" in r.stderr
