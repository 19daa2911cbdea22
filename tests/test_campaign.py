"""Campaigns on the real engine: sweep files, local launching, kill and relaunch, collect."""

from __future__ import annotations

import csv
import json
import signal
import subprocess
import time
from pathlib import Path

import pytest

from granflow.core.rundir import RunDir
from granflow.campaign import sweep as S
from granflow.campaign import status as ST
from granflow.postproc.dump import iter_frames

from conftest import granflow, granflow_exe

TINY_COLUMN = """
experiment = "newton-column"
engine = "lammps"
np = 1

[base]
v0 = 0.5

[axes]
e_n = {e_n}
N = [30, 40]
"""


def write_sweep(path: Path, text: str) -> Path:
    path.write_text(text)
    return path


def campaign_json(cdir: Path) -> dict:
    return json.loads((cdir / "campaign.json").read_text())


def run_json(cdir: Path, name: str) -> dict:
    return json.loads((cdir / "runs" / name / "run.json").read_text())


# --- sweep files, no engine --------------------------------------------------------------

def test_axes_ranges_and_names(tmp_path):
    assert S.expand_axis("N", {"start": 40, "stop": 100, "step": 30}) == [40, 70, 100]
    assert S.expand_axis("e_n", {"start": 0.5, "stop": 0.9, "num": 5}) == [0.5, 0.6, 0.7, 0.8, 0.9]
    assert S.expand_axis("v0", {"start": 0.1, "stop": 0.3, "step": 0.1}) == [0.1, 0.2, 0.3]
    assert S.expand_axis("N", {"start": 30, "stop": 50, "num": 3}) == [30, 40, 50]
    assert all(isinstance(n, int) for n in S.expand_axis("N", {"start": 30, "stop": 50, "num": 3}))
    with pytest.raises(S.SweepError, match="start, stop, num"):
        S.expand_axis("N", {"start": 1, "stop": 2})
    with pytest.raises(S.SweepError, match="does not lead"):
        S.expand_axis("v0", {"start": 1.0, "stop": 0.5, "step": 0.1})
    assert S.point_name({"e_n": 0.7, "N": 40}) == "e_n=0.7__N=40"
    assert S.point_name({"W": "5d", "dt": "tc/50", "mu": 0.0}) == "W=5d__dt=tc_50__mu=0"
    assert S.point_name({"kn": 4e4, "gamma_n": 1e-05}) == "kn=40000__gamma_n=1e-05"

    sw = write_sweep(tmp_path / "zip.toml", 'experiment = "newton-column"\nmode = "zip"\n'
                     '[axes]\nN = [30, 40, 50]\nv0 = [0.5, 1.0, 2.0]\n')
    pts = S.plan(S.load_sweep(sw))
    assert [p.name for p in pts] == ["N=30__v0=0.5", "N=40__v0=1", "N=50__v0=2"]
    sw.write_text('experiment = "newton-column"\nmode = "zip"\n[axes]\nN = [30, 40]\nv0 = [0.5]\n')
    with pytest.raises(S.SweepError, match="one length"):
        S.load_sweep(sw)
    sw.write_text('experiment = "newton-column"\n[axes]\nv0 = [1, 1.0]\n')
    with pytest.raises(S.SweepError, match="same run directory name 'v0=1'"):
        S.plan(S.load_sweep(sw))


def test_a_bad_point_is_named_and_nothing_is_written(tmp_path):
    sw = write_sweep(tmp_path / "bad.toml", TINY_COLUMN.format(e_n="[0.6, 1.5]"))
    out = tmp_path / "camp"
    r = granflow("sweep", str(sw), "-o", str(out))
    assert r.returncode == 2
    assert "point 3 of 4 (e_n=1.5__N=30)" in r.stderr and "e_n must be <= 1" in r.stderr
    assert not out.exists()
    sw.write_text(TINY_COLUMN.format(e_n="[0.6]").replace("N = [30, 40]", "N = [20, 30]"))
    r = granflow("sweep", str(sw), "-o", str(out))
    assert r.returncode == 2 and "(e_n=0.6__N=20)" in r.stderr and "N must be >= 30 here" in r.stderr
    assert not out.exists()
    sw.write_text(TINY_COLUMN.format(e_n="[0.6]").replace("[axes]", "typo = 1\n[axes]"))
    r = granflow("sweep", str(sw), "-o", str(out))  # in [base]: a parameter rule
    assert r.returncode == 2 and "(e_n=0.6__N=30): unknown key 'typo'" in r.stderr
    sw.write_text("typo = 1\n" + TINY_COLUMN.format(e_n="[0.6]"))
    r = granflow("sweep", str(sw), "-o", str(out))  # at the top: a sweep-file rule
    assert r.returncode == 2 and "unknown key(s) typo" in r.stderr
    assert not out.exists()


def test_sweep_again_adds_only_missing_points(tmp_path):
    sw = write_sweep(tmp_path / "s.toml", TINY_COLUMN.format(e_n="[0.6, 0.9]"))
    out = tmp_path / "camp"
    r = granflow("sweep", str(sw), "-o", str(out))
    assert r.returncode == 0, r.stderr
    names = ["e_n=0.6__N=30", "e_n=0.6__N=40", "e_n=0.9__N=30", "e_n=0.9__N=40"]
    data = campaign_json(out)
    assert [p["name"] for p in data["points"]] == names
    assert [p["run_dir"] for p in data["points"]] == [f"runs/{n}" for n in names]
    assert data["sweep"]["text"] == sw.read_text() and data["experiment"] == "newton-column"
    assert sorted(p.name for p in (out / "runs").iterdir()) == sorted(names)
    params = json.loads((out / "runs" / names[0] / "params.json").read_text())
    assert params["overrides"] == {"v0": 0.5, "e_n": 0.6, "N": 30}
    stamps = {n: (out / "runs" / n / "params.json").stat().st_mtime_ns for n in names}

    r = granflow("sweep", str(sw), "-o", str(out))  # the same file again: nothing new
    assert r.returncode == 0 and "0 new, 4 already there" in r.stdout
    assert len(campaign_json(out)["points"]) == 4

    sw.write_text(TINY_COLUMN.format(e_n="[0.6, 0.9, 0.75]"))  # one more e_n: two new points
    r = granflow("sweep", str(sw), "-o", str(out))
    assert r.returncode == 0 and "2 new, 4 already there" in r.stdout
    assert [p["name"] for p in campaign_json(out)["points"]] == names + ["e_n=0.75__N=30",
                                                                         "e_n=0.75__N=40"]
    assert {n: (out / "runs" / n / "params.json").stat().st_mtime_ns for n in names} == stamps

    sw.write_text(TINY_COLUMN.format(e_n="[0.6]").replace("v0 = 0.5", "v0 = 0.7"))
    r = granflow("sweep", str(sw), "-o", str(out))  # same names, other parameters: refused
    assert r.returncode == 2 and "never overwritten" in r.stderr
    assert {n: (out / "runs" / n / "params.json").stat().st_mtime_ns for n in names} == stamps


# --- local launching on LAMMPS -----------------------------------------------------------

@pytest.mark.engine
def test_local_campaign_runs_and_collects(tmp_path):
    sw = write_sweep(tmp_path / "s.toml", TINY_COLUMN.format(e_n="[0.6, 0.9]"))
    out = tmp_path / "camp"
    assert granflow("sweep", str(sw), "-o", str(out)).returncode == 0
    t0 = time.monotonic()
    r = granflow("launch", str(out), "--local", "-j", "2")
    wall = time.monotonic() - t0
    assert r.returncode == 0, r.stdout + r.stderr
    assert "ran 4 (4 completed" in r.stdout and "4 of 4 points done" in r.stdout
    starts = []
    for p in campaign_json(out)["points"]:
        rec = run_json(out, p["name"])
        assert rec["state"] == "completed" and rec["np"] == 1 and rec["last_step"] == rec["steps"]
        starts.append(rec["started"])
    assert wall < 60

    rep = json.loads(granflow("status", str(out), "--json").stdout)
    assert rep["counts"]["done"] == 4 and {r["state"] for r in rep["runs"]} == {"done"}

    r = granflow("launch", str(out), "--local", "-j", "2")  # nothing left to do
    assert r.returncode == 0 and "ran 0" in r.stdout
    assert [run_json(out, p["name"])["started"] for p in campaign_json(out)["points"]] == starts

    r = granflow("collect", str(out), "-j", "2")
    assert r.returncode == 0, r.stderr
    rows = list(csv.DictReader((out / "results.csv").open()))
    assert [row["run"] for row in rows] == [p["name"] for p in campaign_json(out)["points"]]
    assert {"e_n", "N", "c_measured", "c_analytic", "c_rel_error"} <= set(rows[0])
    for row in rows:
        c, c0 = float(row["c_measured"]), float(row["c_analytic"])
        assert c0 == pytest.approx(0.008 * (40000 / 1.6e-4) ** 0.5)
        assert abs(c / c0 - 1) < 0.03, row  # 30-40 grains: within 3 % of d sqrt(kn/m)
    try:
        import pyarrow  # noqa: F401
        assert (out / "results.parquet").is_file()
    except ImportError:
        assert "pyarrow is not installed" in r.stderr


@pytest.mark.engine
def test_collect_applies_a_campaign_fit(tmp_path, monkeypatch):
    from granflow import analyzers
    from granflow.campaign.collect import collect

    sw = write_sweep(tmp_path / "s.toml", TINY_COLUMN.format(e_n="[0.6]").replace("[30, 40]", "[30]"))
    out = tmp_path / "camp"
    assert granflow("sweep", str(sw), "-o", str(out)).returncode == 0
    assert granflow("launch", str(out), "--local").returncode == 0
    assert "newton-column" not in analyzers.CAMPAIGN_FITS  # the hook, exercised with a test fit
    monkeypatch.setitem(analyzers.CAMPAIGN_FITS, "newton-column",
                        lambda rows: {"mean_c": sum(r["c_measured"] for r in rows) / len(rows)})
    res = collect(out, jobs=1)
    fits = json.loads((out / "fits.json").read_text())
    assert fits == res.fits and fits["mean_c"] == pytest.approx(res.rows[0]["c_measured"])


# Two short runs, then two long ones (~5 s each): the launch is killed while the long ones run.
KILL_SWEEP = """
experiment = "newton-column"
[base]
N = 30
dump_every = 2000
[axes]
t_end = [0.003, 0.06]
restart_every = [0, 20000]
"""


@pytest.mark.engine
def test_killed_launch_relaunches_without_rerunning_completed_points(tmp_path):
    """SIGTERM to the launcher mid-way: its runs write 'interrupted'; a second launch
    resumes the one with restart files, reruns the other from scratch, touches nothing done."""
    sw = write_sweep(tmp_path / "k.toml", KILL_SWEEP)
    out = tmp_path / "camp"
    assert granflow("sweep", str(sw), "-o", str(out)).returncode == 0
    first = ["t_end=0.003__restart_every=0", "t_end=0.003__restart_every=20000"]
    second = ["t_end=0.06__restart_every=0", "t_end=0.06__restart_every=20000"]
    proc = subprocess.Popen([granflow_exe(), "launch", str(out), "--local", "-j", "2"],
                            stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True)

    def state(name):
        try:
            return run_json(out, name)["state"]
        except (OSError, ValueError):
            return None

    marker = out / "runs" / second[1] / "restart" / "restart.20000.lammps"
    deadline = time.monotonic() + 120
    while time.monotonic() < deadline and proc.poll() is None:
        if (all(state(n) == "completed" for n in first) and marker.exists()
                and state(second[0]) == "running"):
            break
        time.sleep(0.02)
    proc.send_signal(signal.SIGTERM)
    stdout, stderr = proc.communicate(timeout=60)
    if all(state(n) == "completed" for n in first + second):
        pytest.skip("the campaign finished before it could be interrupted")
    assert proc.returncode == 128 + signal.SIGTERM, stdout + stderr
    assert "launch again" in stderr
    assert [state(n) for n in second] == ["interrupted", "interrupted"]
    done = {n: ((out / "runs" / n / "run.json").read_bytes(),
                (out / "runs" / n / "run.json").stat().st_mtime_ns,
                RunDir(out / "runs" / n).dump().stat().st_mtime_ns) for n in first}
    rep = json.loads(granflow("status", str(out), "--json").stdout)
    assert [r["state"] for r in rep["runs"]] == ["done", "done", "interrupted", "interrupted"]

    r = granflow("launch", str(out), "--local", "-j", "2")
    assert r.returncode == 0, r.stdout + r.stderr
    assert "ran 2 (2 completed" in r.stdout and "4 of 4 points done" in r.stdout
    for n in first:  # untouched
        f = out / "runs" / n
        assert ((f / "run.json").read_bytes(), (f / "run.json").stat().st_mtime_ns,
                RunDir(f).dump().stat().st_mtime_ns) == done[n]
    scratch, resumed = run_json(out, second[0]), run_json(out, second[1])
    assert scratch["state"] == resumed["state"] == "completed"
    assert scratch["resumed_from_step"] is None  # no restart files: rerun from the start
    assert resumed["resumed_from_step"] >= 20000  # continued from its restart file
    for n in first + second:  # every dump whole: each frame once, in order, to the last step
        rec = run_json(out, n)
        steps = [f.timestep for f in iter_frames(RunDir(out / "runs" / n).dump())]
        assert steps == sorted(set(steps)) and steps[-1] == rec["steps"] - rec["steps"] % 2000


@pytest.mark.engine
def test_failed_point_is_retried_only_when_asked(tmp_path):
    sw = write_sweep(tmp_path / "s.toml", TINY_COLUMN.format(e_n="[0.6]"))
    out = tmp_path / "camp"
    assert granflow("sweep", str(sw), "-o", str(out)).returncode == 0
    deck = out / "runs" / "e_n=0.6__N=40" / "in.lammps"
    good = deck.read_text()
    deck.write_text(good.replace("nve/sphere", "nve/sphere_typo"))
    r = granflow("launch", str(out), "--local")
    assert r.returncode == 1 and "FAILED" in r.stdout and "nve/sphere_typo" in r.stdout
    r = granflow("status", str(out))
    assert "failed" in r.stdout and "ERROR" in r.stdout and "nve/sphere_typo" in r.stdout
    before = (out / "runs" / "e_n=0.6__N=30" / "run.json").read_bytes()
    r = granflow("launch", str(out), "--local")
    assert r.returncode == 0 and "ran 0" in r.stdout and "--retry-failed" in r.stdout
    deck.write_text(good)
    r = granflow("launch", str(out), "--local", "--retry-failed")
    assert r.returncode == 0 and "ran 1 (1 completed" in r.stdout, r.stdout + r.stderr
    assert run_json(out, "e_n=0.6__N=40")["state"] == "completed"
    assert (out / "runs" / "e_n=0.6__N=30" / "run.json").read_bytes() == before
    assert sorted(p.name for p in (out / "runs" / "e_n=0.6__N=40").iterdir()) == [
        RunDir(out / "runs" / "e_n=0.6__N=40").dump().name, "experiment.toml", "in.lammps",
        "log.lammps", "params.json", "restart", "run.json"]
    assert [s.state for s in ST.statuses(out)] == ["done", "done"]
