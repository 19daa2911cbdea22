"""Campaigns on a real Slurm: a single-node cluster on loopback (cluster/local_slurm.sh).

The cluster comes up once per session (about a second once the packages are there) and
its daemons are stopped by PID at the end. Skipped, with the reason, when not root (the
test cluster's slurmd runs the jobs as root) or when the Slurm packages are missing and
cannot be installed; CI (.ci/run) installs them, so there these tests run.
"""

from __future__ import annotations

import json
import os
import re
import shutil
import subprocess
import tempfile
import time
from pathlib import Path

import pytest

from conftest import granflow

pytestmark = [pytest.mark.engine, pytest.mark.slow]  # a Slurm cluster running engine jobs

REPO = Path(__file__).resolve().parents[1]
SCRIPT = REPO / "cluster" / "local_slurm.sh"


@pytest.fixture(scope="session")
def slurm_cluster():
    if os.geteuid() != 0:
        pytest.skip("Slurm tests need root: cluster/local_slurm.sh runs slurmd, which starts "
                    "the jobs, as root (CI runs as root)")
    base = Path(tempfile.mkdtemp(prefix="gf-slurm-"))  # short: the munge socket path is limited
    r = subprocess.run([str(SCRIPT), str(base)], capture_output=True, text=True, timeout=600)
    if r.returncode == 3:
        shutil.rmtree(base, ignore_errors=True)
        pytest.skip(f"Slurm packages missing and not installable: {r.stderr.strip()}")
    if r.returncode != 0:
        subprocess.run([str(SCRIPT), "stop", str(base)], capture_output=True, timeout=120)
        pytest.fail(f"cluster/local_slurm.sh failed (exit {r.returncode}):\n{r.stderr}")
    m = re.search(r"^export SLURM_CONF=(\S+)$", r.stdout, re.M)
    assert m, r.stdout
    old = os.environ.get("SLURM_CONF")
    os.environ["SLURM_CONF"] = m.group(1)
    try:
        yield base
    finally:
        pids = [int(p.read_text()) for p in (base / "pids").glob("*.pid")]
        subprocess.run([str(SCRIPT), "stop", str(base)], capture_output=True, timeout=120)
        if old is None:
            os.environ.pop("SLURM_CONF", None)
        else:
            os.environ["SLURM_CONF"] = old
        alive = [p for p in pids if Path(f"/proc/{p}").exists()]
        shutil.rmtree(base, ignore_errors=True)
        assert not alive, f"daemons still running after local_slurm.sh stop: {alive}"


def sweep(tmp_path: Path, text: str) -> Path:
    sw = tmp_path / "sweep.toml"
    sw.write_text(text)
    out = tmp_path / "camp"
    r = granflow("sweep", str(sw), "-o", str(out))
    assert r.returncode == 0, r.stderr
    return out


def campaign(out: Path) -> dict:
    return json.loads((out / "campaign.json").read_text())


def status(out: Path) -> dict:
    r = granflow("status", str(out), "--json")
    assert r.returncode == 0, r.stderr
    return {run["name"]: run for run in json.loads(r.stdout)["runs"]}


def run_json(out: Path, name: str) -> dict:
    return json.loads((out / "runs" / name / "run.json").read_text())


def test_job_array_of_two_rank_runs_then_collect(slurm_cluster, tmp_path):
    out = sweep(tmp_path, 'experiment = "newton-column"\nnp = 2\n[base]\nN = 30\n'
                          '[axes]\ne_n = [0.5, 0.7, 0.9]\n')
    t0 = time.monotonic()
    r = granflow("launch", str(out), "--slurm", "--wait", "--poll", "0.5", "-q", timeout=120)
    assert r.returncode == 0, r.stdout + r.stderr
    wall = time.monotonic() - t0
    jobs = campaign(out)["jobs"]
    assert len(jobs) == 1 and jobs[0]["ntasks"] == 2 and len(jobs[0]["tasks"]) == 3
    job = jobs[0]["job_id"]
    assert f"submitted job array {job} (3 tasks" in r.stdout and "3 points: 3 done" in r.stdout
    script = (out / jobs[0]["script"]).read_text()
    assert "#SBATCH --array=0-2" in script and "#SBATCH --ntasks=2" in script
    assert '--np "${SLURM_NTASKS:-1}"' in script
    sts = status(out)
    for i, name in enumerate(jobs[0]["tasks"]):
        assert sts[name]["state"] == "done"
        assert sts[name]["slurm_task"] == f"{job}_{i}" and sts[name]["slurm_state"] == "COMPLETED"
        rec = run_json(out, name)
        assert rec["np"] == 2 and "on 2 procs" in (out / "runs" / name / "log.lammps").read_text()
        assert "2 ranks" in (out / "slurm" / f"{job}_{i}.out").read_text()
    assert wall < 60
    r = granflow("collect", str(out))
    assert r.returncode == 0, r.stderr
    lines = (out / "results.csv").read_text().splitlines()
    header = lines[0].split(",")
    assert len(lines) == 4 and header[:2] == ["run", "e_n"] and "c_measured" in header
    for line in lines[1:]:
        row = dict(zip(header, line.split(",")))
        assert abs(float(row["c_measured"]) / float(row["c_analytic"]) - 1) < 0.03
        assert row["np"] == "2"
    r = granflow("launch", str(out), "--slurm")
    assert r.returncode == 0 and "nothing to submit" in r.stdout
    assert len(campaign(out)["jobs"]) == 1


def test_failed_task_shows_its_error_and_retry_resubmits_only_it(slurm_cluster, tmp_path):
    out = sweep(tmp_path, 'experiment = "newton-column"\n[base]\nN = 30\n'
                          '[axes]\ne_n = [0.6, 0.8]\n')
    bad = "e_n=0.8"
    deck = out / "runs" / bad / "in.lammps"
    good = deck.read_text()
    deck.write_text(good.replace("nve/sphere", "nve/sphere_typo"))  # corrupted after sweep
    r = granflow("launch", str(out), "--slurm", "--wait", "--poll", "0.5", "-q", timeout=120)
    assert r.returncode == 1 and "1 failed" in r.stdout, r.stdout + r.stderr
    job = campaign(out)["jobs"][0]["job_id"]
    sts = status(out)
    assert sts["e_n=0.6"]["state"] == "done"
    failed = sts[bad]
    assert failed["state"] == "failed" and failed["slurm_state"] == "FAILED"
    assert failed["slurm_task"] == f"{job}_1" and failed["exit_code"] == "2:0"
    assert "ERROR: Unrecognized fix style 'nve/sphere_typo'" in failed["reason"]
    assert any("nve/sphere_typo" in line for line in failed["log_tail"])
    text = granflow("status", str(out)).stdout
    assert re.search(rf"{bad}\s+failed\s+{job}_1 FAILED\s+FAILED \(exit 2:0\): ERROR: "
                     r"Unrecognized fix style 'nve/sphere_typo'", text), text
    assert "| ERROR: Unrecognized fix style" in text  # the log tail

    done = (out / "runs" / "e_n=0.6" / "run.json").read_bytes()
    r = granflow("launch", str(out), "--slurm")  # failed points wait for --retry-failed
    assert r.returncode == 0 and "nothing to submit" in r.stdout
    deck.write_text(good)
    r = granflow("launch", str(out), "--slurm", "--retry-failed", "--wait", "--poll", "0.5", "-q",
                 timeout=120)
    assert r.returncode == 0, r.stdout + r.stderr
    jobs = campaign(out)["jobs"]
    assert len(jobs) == 2 and jobs[1]["tasks"] == [bad] and jobs[1]["retry_failed"]
    assert (out / jobs[1]["list"]).read_text() == f"runs/{bad}\n"
    assert "#SBATCH --array=0-0" in (out / jobs[1]["script"]).read_text()
    sts = status(out)
    assert sts[bad]["state"] == "done" and sts[bad]["slurm_task"] == f"{jobs[1]['job_id']}_0"
    assert (out / "runs" / "e_n=0.6" / "run.json").read_bytes() == done


def test_cancelled_tasks_show_cancelled(slurm_cluster, tmp_path):
    """Two long runs of 2 ranks on a 2-CPU node: one runs, one waits; scancel both."""
    out = sweep(tmp_path, 'experiment = "newton-column"\nnp = 2\n[base]\nN = 30\n'
                          'dump_every = 10000\nrestart_every = 20000\n[axes]\nt_end = [5.0, 6.0]\n')
    r = granflow("launch", str(out), "--slurm")
    assert r.returncode == 0, r.stderr
    job = campaign(out)["jobs"][0]["job_id"]
    running, waiting = "t_end=5", "t_end=6"
    restart = out / "runs" / running / "restart" / "restart.20000.lammps"
    deadline = time.monotonic() + 60
    while time.monotonic() < deadline:
        sts = status(out)
        if sts[running]["state"] == "running" and restart.exists():
            break
        time.sleep(0.2)
    assert sts[running]["slurm_state"] == "RUNNING" and sts[waiting]["state"] == "queued"
    assert sts[waiting]["slurm_state"] == "PENDING"
    subprocess.run(["scancel", f"{job}_1"], check=True)  # the pending one
    subprocess.run(["scancel", f"{job}_0"], check=True)  # the running one
    deadline = time.monotonic() + 30
    while time.monotonic() < deadline:
        sts = status(out)
        if all(s["state"] == "cancelled" for s in sts.values()) and \
                run_json(out, running)["state"] != "running":
            break
        time.sleep(0.2)
    for name in (running, waiting):
        assert sts[name]["state"] == "cancelled" and sts[name]["slurm_state"] == "CANCELLED"
    assert run_json(out, running)["state"] == "interrupted"  # SIGTERM reached granflow run
    assert not (out / "runs" / waiting / "run.json").exists()  # never started
    # what a plain launch would do: continue the one with restart files, start the other
    assert sts[running]["action"] == "resume" and sts[waiting]["action"] == "run"
    text = granflow("status", str(out)).stdout
    assert text.count("CANCELLED") >= 2 and re.search(rf"{running}\s+cancelled\s+{job}_0 CANCELLED", text)
    final = campaign(out)["jobs"][0]["final"]  # cached for when slurmctld forgets the job
    assert final["0"]["state"] == final["1"]["state"] == "CANCELLED"
