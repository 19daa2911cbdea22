"""The runner on real engines: failures reported, provenance recorded, killed runs resumed."""

from __future__ import annotations

import json
import signal
import subprocess
import time

import numpy as np
import pytest

from granflow.core import rundir
from granflow.core.rundir import RunDir
from granflow import runner
from granflow.decks import params as P
from granflow.decks import templater
from granflow.postproc.dump import iter_frames

from conftest import ENGINE_PARAMS, granflow, granflow_exe


@pytest.mark.parametrize("engine", ENGINE_PARAMS)
def test_engine_error_is_reported_with_its_line(tmp_path, engine):
    run_dir = templater.write_run_dir(P.resolve("binary-collision", engine=engine), engine, tmp_path / "r")
    deck = run_dir / rundir.deck_name(engine)
    deck.write_text(deck.read_text().replace("fix             integrate all nve/sphere",
                                             "fix             integrate all nve/sphere_typo"))
    with pytest.raises(runner.RunError) as exc:
        runner.run(run_dir, progress=False)
    assert "ERROR" in str(exc.value) and "nve/sphere_typo" in str(exc.value)
    rec = json.loads((run_dir / "run.json").read_text())
    assert rec["state"] == "failed"
    assert any("ERROR" in e for e in rec["errors"])
    r = granflow("run", "-q", str(run_dir))
    assert r.returncode == 2 and "failed" in r.stderr and "ERROR" in r.stderr


@pytest.mark.parametrize("engine", ENGINE_PARAMS)
def test_run_json_records_provenance(tmp_path, engine):
    p = P.resolve("binary-collision", engine=engine)
    run_dir = templater.write_run_dir(p, engine, tmp_path / "r")
    rec = runner.run(run_dir, progress=False)
    on_disk = json.loads((run_dir / "run.json").read_text())
    assert on_disk == rec
    assert rec["state"] == "completed" and rec["exit_code"] == 0
    assert rec["engine_version"].startswith({"lammps": "LAMMPS (", "liggghts": "LIGGGHTS ("}[engine])
    assert rec["last_step"] == rec["steps"] == json.loads((run_dir / "params.json").read_text())["run"]["steps"]
    assert rec["parameters"]["kn"] == 40000.0 and rec["command"][0].endswith(("lmp", "liggghts"))
    assert rec["wall_time_s"] > 0 and rec["started"] <= rec["ended"]
    with pytest.raises(runner.RunError, match="already completed"):
        runner.run(run_dir, progress=False)


@pytest.mark.parametrize("engine", ENGINE_PARAMS)
def test_killed_run_resumes_to_the_same_end(tmp_path, engine):
    """Ctrl-C mid-run, then --resume: no duplicated frame, same final state as one straight run."""
    sets = {"N": 200, "restart_every": 5000, "t_end": 0.01, "dump_every": 5000}
    argv = [x for k, v in sets.items() for x in ("--set", f"{k}={v}")]
    for name in ("killed", "straight"):
        assert granflow("new", "newton-column", "-o", str(tmp_path / name), "--engine", engine,
                        *argv).returncode == 0
    killed, straight = tmp_path / "killed", tmp_path / "straight"
    proc = subprocess.Popen([granflow_exe(), "run", "-q", str(killed)],
                            stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True)
    marker = killed / "restart" / f"restart.20000.{engine}"
    deadline = time.monotonic() + 120
    while not marker.exists() and time.monotonic() < deadline and proc.poll() is None:
        time.sleep(0.02)
    proc.send_signal(signal.SIGINT)
    _, err = proc.communicate(timeout=60)
    rec = json.loads((killed / "run.json").read_text())
    if rec["state"] == "completed":
        pytest.skip("the run finished before it could be interrupted")
    assert proc.returncode == 130 and "--resume" in err
    assert rec["state"] == "interrupted" and rec["last_step"] < rec["steps"]
    assert granflow("run", "-q", "--resume", str(killed)).returncode == 0
    assert granflow("run", "-q", str(straight)).returncode == 0
    a = list(iter_frames(RunDir(killed).dump(), sort_by_id=True))
    b = list(iter_frames(RunDir(straight).dump(), sort_by_id=True))
    steps = [f.timestep for f in a]
    assert steps == sorted(set(steps)) == [f.timestep for f in b]
    np.testing.assert_allclose(a[-1]["x"], b[-1]["x"], rtol=0, atol=1e-12)
    # Restart rebuilds neighbour lists, which reorders force sums: equal to round-off (v0 = 0.5 m/s).
    np.testing.assert_allclose(a[-1]["vx"], b[-1]["vx"], rtol=1e-9, atol=1e-8)
    assert json.loads((killed / "run.json").read_text())["resumed_from_step"] >= 20000


def test_resume_without_restart_files_is_refused(tmp_path):
    run_dir = templater.write_run_dir(P.resolve("binary-collision"), "lammps", tmp_path / "r")
    r = granflow("run", "--resume", str(run_dir))
    assert r.returncode == 2 and "nothing to resume from" in r.stderr


@pytest.mark.parametrize("engine", ENGINE_PARAMS)
def test_two_mpi_ranks_give_the_same_pulse(tmp_path, engine):
    """--np 2 splits the Newton column between ranks; the measured c must not change."""
    from granflow.validation import checks

    one, p = checks.measure_column({}, engine, tmp_path / "np1", "np1")
    run_dir = templater.write_run_dir(p, engine, tmp_path / "np2")
    rec = runner.run(run_dir, np=2, progress=False)
    assert rec["np"] == 2 and "2 procs" in (run_dir / f"log.{engine}").read_text()
    frames = list(iter_frames(RunDir(run_dir).dump(), sort_by_id=True))
    t = np.array([f.timestep for f in frames]) * p["dt"]
    v = np.stack([f["vx"] for f in frames])
    from granflow.validation import measure
    two = measure.pulse_speed(frames[0]["x"][1:], t, v[:, 1:])
    assert two.c == pytest.approx(one.c, rel=1e-9)


@pytest.mark.engine
def test_ensure_run_reuses_a_completed_run(tmp_path):
    run_dir = runner.ensure_run("binary-collision", {"v0": 0.3}, "lammps", tmp_path / "r")
    first = (run_dir / "run.json").read_text()
    assert json.loads(first)["state"] == "completed"
    assert runner.ensure_run("binary-collision", {"v0": 0.3}, "lammps", run_dir) == run_dir
    assert (run_dir / "run.json").read_text() == first  # not run again
    # other parameters or another engine: refused, naming the difference, and left alone
    with pytest.raises(runner.RunError, match=r"v0 = 0.3 there, 0.5 asked"):
        runner.ensure_run("binary-collision", {"v0": 0.5}, "lammps", run_dir)
    with pytest.raises(runner.RunError, match=r"engine = 'lammps' there, 'liggghts' asked"):
        runner.ensure_run("binary-collision", {"v0": 0.3}, "liggghts", run_dir)
    assert (run_dir / "run.json").read_text() == first
