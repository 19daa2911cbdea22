"""User-facing outputs: ParaView time series of a run, and a campaign's report page."""

from __future__ import annotations

import meshio
import numpy as np
import pytest

from granflow.core.rundir import RunDir
from granflow import runner
from granflow.decks import params as P
from granflow.decks import templater
from granflow.postproc.dump import read_frames

from conftest import granflow

pytestmark = pytest.mark.engine  # every test runs LAMMPS (runner or granflow launch)


def test_export_vtk_matches_the_dump(tmp_path):
    p = P.resolve("binary-collision", {"partner": "wall", "dump_every": 100})
    run_dir = templater.write_run_dir(p, "lammps", tmp_path / "r")
    runner.run(run_dir, progress=False)
    r = granflow("export", str(run_dir), "--vtk")
    assert r.returncode == 0, r.stderr
    frames = read_frames(RunDir(run_dir).dump(), sort_by_id=True)
    vtus = sorted((run_dir / "vtk").glob("frame_*.vtu"))
    assert len(vtus) == len(frames) > 2
    last = meshio.read(vtus[-1])
    np.testing.assert_allclose(last.points[:, 0], frames[-1]["x"])
    np.testing.assert_allclose(last.point_data["velocity"][:, 0], frames[-1]["vx"])
    pvd = (run_dir / "vtk" / "grains.pvd").read_text()
    assert pvd.count("<DataSet") == len(frames) and vtus[-1].name in pvd
    walls = meshio.read(run_dir / "vtk" / "walls.vtu")
    assert walls.cells[0].type == "quad" and np.allclose(walls.points[:, 0], 0.0)  # the x = 0 wall


SWEEP = """
experiment = "newton-column"
engine = "lammps"
description = "pulse speed against restitution"
[base]
N = 30
[axes]
e_n = [0.5, 0.9]
v0 = [0.5, 1.0]
"""


def test_campaign_report_page(tmp_path):
    sw = tmp_path / "s.toml"
    sw.write_text(SWEEP)
    camp = tmp_path / "camp"
    assert granflow("sweep", str(sw), "-o", str(camp)).returncode == 0
    assert granflow("launch", str(camp), "--local", "-j", "2", "-q").returncode == 0
    r = granflow("report", str(camp))
    assert r.returncode == 0, r.stderr
    page = (camp / "report" / "report.md").read_text()
    assert "newton-column on lammps" in page and "N = 30" in page
    assert "![c_measured vs e_n](c_measured_vs_e_n.png)" in page
    assert (camp / "report" / "c_measured_vs_e_n.png").stat().st_size > 1000
    assert sum(line.startswith("| e_n=") for line in page.splitlines()) == 4  # a row per run
