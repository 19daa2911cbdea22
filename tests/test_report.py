"""Campaign-level SSH numbers on synthetic records with a known answer (§5.1.6, §6.3.3)."""

from __future__ import annotations

import math

import pytest

from granflow.analyzers import ssh_equation
from granflow.postproc.report import build_report

MU_I, MU_W = math.tan(math.radians(31.4)), math.tan(math.radians(22.8))  # steel/plexiglas


def _record(W_d: float, phi: float, mu_wall: float = 0.8, Q: float = 1000.0) -> dict:
    h_over_W = (math.tan(math.radians(phi)) - MU_I) / MU_W  # exactly on the SSH line
    return {"engine": "lammps", "N": 1000, "run_dir": f"W{W_d}-phi{phi}",
            "parameters": {"d": 0.008, "W": W_d * 0.008, "phi": phi, "mu_wall": mu_wall},
            "flowing_thickness": {"h_d": h_over_W * W_d, "h_over_W": h_over_W},
            "flow_rate": {"Q_particles_per_s": Q * W_d**3.8}}


def test_report_recovers_the_ssh_line_xi_and_the_width_exponent():
    recs = [_record(w, phi) for w in (4, 6, 8) for phi in (40.0, 45.0)]
    bagnold = _record(20, 20.0, mu_wall=0.0)  # frictionless walls: left out of the fit
    bagnold["flowing_thickness"] = {"h_d": 18.0, "h_over_W": 0.9}
    recs.append(bagnold)
    rep = build_report(recs)
    s = rep["ssh_equation"]
    assert s["mu_i"] == pytest.approx(MU_I, rel=1e-9) and s["mu_w"] == pytest.approx(MU_W, rel=1e-9)
    assert s["n"] == 6 and s["angle_i_deg"] == pytest.approx(31.4)
    for row in rep["runs"]:
        assert row["xi"] == pytest.approx(MU_W * row["h_over_W"] / MU_I)
    assert rep["runs"][-1]["regime"] == "intermediate"  # ξ = μ_w 0.9/μ_i ≈ 0.62
    law = rep["Q_vs_W_power_law"]["45"]
    assert law["exponent"] == pytest.approx(3.8) and law["n"] == 3


def test_report_needs_three_runs_with_wall_friction():
    rep = build_report([_record(5, 45.0), _record(5, 50.0)])
    assert rep["ssh_equation"] is None and "needs >= 3 runs" in rep["ssh_equation_note"]


def test_campaign_fit_over_collected_rows():
    rows = []
    for r in (_record(w, phi) for w in (4, 8) for phi in (40.0, 50.0)):
        rows.append({"run": r["run_dir"], "tan_phi": math.tan(math.radians(r["parameters"]["phi"])),
                     "mu_G_P": 0.8, "h_over_W": r["flowing_thickness"]["h_over_W"]})
    fit = ssh_equation(rows)
    assert fit["mu_i"] == pytest.approx(MU_I) and fit["mu_w"] == pytest.approx(MU_W)
    assert set(fit["xi"]) == {r["run"] for r in rows}
