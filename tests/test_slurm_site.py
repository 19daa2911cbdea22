"""Slurm as sites need it, on the single-node cluster of cluster/local_slurm.sh: sbatch
options passed through to the job (seen in ``scontrol show job``), the config's preamble,
per-run task logs, srun inside the allocation, the allocation's task count, a launcher
whose MPI is not the engine's, and ``sacct`` where there is no accounting.

The cluster has no accounting (no slurmdbd), so ``--account`` is stored as given and
``--qos`` not at all; its one node has the feature ``granflow`` and its real memory, so
``--constraint=granflow`` and ``--mem=100M`` run and an unknown feature or any ``--gres``
is refused at submission.
"""

from __future__ import annotations

import json
import os
import re
import subprocess
import time
from pathlib import Path

import pytest

from granflow.campaign import slurm as S

from conftest import granflow, granflow_exe, needs_liggghts
from test_slurm import campaign, run_json, slurm_cluster, sweep  # noqa: F401 (a fixture)

pytestmark = [pytest.mark.engine, pytest.mark.slow]


def scontrol(ident: str) -> dict[str, str]:
    info = S.scontrol_show(ident)
    assert info is not None, ident
    return info


def test_site_options_preamble_and_named_logs(slurm_cluster, tmp_path):  # noqa: F811
    out = sweep(tmp_path, 'experiment = "binary-collision"\nnp = 2\n[axes]\ne_n = [0.5, 0.7]\n')
    (out / "granflow.toml").write_text(
        '[slurm]\npreamble = ["echo preamble: $SLURM_JOB_ID", "export GF_SITE_MARK=loaded"]\n'
        'sbatch_args = ["--comment=from the campaign config"]\n')
    t0 = time.monotonic()
    r = granflow("launch", str(out), "--slurm", "-j", "1", "--mem", "100M", "--constraint",
                 "granflow", "--account", "proj1", "--sbatch-arg=--comment=granflow site test",
                 "--sbatch-arg=--mail-type=NONE", "--wait", "--poll", "0.5", timeout=180)
    wall = time.monotonic() - t0
    assert r.returncode == 0, r.stdout + r.stderr
    job = campaign(out)["jobs"][0]
    jid = job["job_id"]
    script = (out / job["script"]).read_text()
    assert "#SBATCH --array=0-1%1" in script and "#SBATCH --mem=100M" in script
    assert "#SBATCH '--comment=granflow site test'" in script
    for i, name in enumerate(job["tasks"]):
        info = scontrol(f"{jid}_{i}")
        assert info["MinMemoryNode"] == "100M" and info["Features"] == "granflow"
        assert info["Account"] == "proj1" and info["JobState"] == "COMPLETED"
        assert info["ArrayTaskThrottle"] == "1"
        # the options' --comment comes after the config's: the later #SBATCH line wins
        text = subprocess.run(["scontrol", "-o", "show", "job", f"{jid}_{i}"], capture_output=True,
                              text=True).stdout
        assert "Comment=granflow site test " in text
        link = out / "slurm" / f"{name}.{jid}_{i}.out"
        assert link.is_symlink() and os.readlink(link) == f"{jid}_{i}.out"
        log = link.read_text()
        assert re.search(r"^preamble: \d+$", log, re.M), log
        assert log.index("preamble:") < log.index("granflow task")
        pct = re.findall(rf"^granflow: {re.escape(name)}: binary-collision \[lammps\]: +(\d+)% ", log, re.M)
        assert pct[0] == "0" and pct[-1] == "100", log  # progress lines in the job's log
        rec = run_json(out, name)
        assert rec["launcher"]["argv"][1:] == ["--mpi=pmi2", "-n", "2"]
        assert rec["launcher"]["argv"][0].endswith("srun")
        assert rec["launcher"]["from"].startswith("default inside Slurm job ")
        assert rec["slurm"]["array_job_id"] == jid and rec["slurm"]["ntasks"] == "2"
        assert "on 2 procs" in (out / "runs" / name / "log.lammps").read_text()
    assert job["site"]["sbatch"][-1] == "--mail-type=NONE" and job["site"]["preamble"][1] == \
        "export GF_SITE_MARK=loaded"
    assert "(log slurm/e_n=0.5." in r.stdout
    # --wait without a terminal: plain campaign lines
    assert re.search(r"^granflow: campaign camp: 100% \(2/2 runs", r.stdout, re.M), r.stdout
    assert wall < 90


def test_refused_at_submission_or_before(slurm_cluster, tmp_path):  # noqa: F811
    out = sweep(tmp_path, 'experiment = "binary-collision"\n[axes]\ne_n = [0.6]\n')
    for args, pattern in [(["--constraint", "no-such-feature"], r"Invalid feature specification"),
                          (["--gres", "gpu:1"], r"Invalid generic resource"),
                          (["--lmp", "/no/such/lmp"], r"--lmp '/no/such/lmp': no such file"),
                          (["--mpirun", "no-such-srun"], r"--mpirun 'no-such-srun': not found")]:
        r = granflow("launch", str(out), "--slurm", *args)
        assert r.returncode == 2 and re.search(pattern, r.stderr), r.stderr
        assert len(r.stderr.strip().splitlines()) == 1, r.stderr
    assert not campaign(out).get("jobs")  # nothing was recorded as submitted
    assert S.accounting_available() is False  # no slurmdbd here: status keeps to squeue


def _sbatch_wait(tmp_path: Path, ntasks: int, command: str) -> str:
    log = tmp_path / f"job-{time.monotonic_ns()}.out"
    jid = subprocess.run(["sbatch", "--parsable", f"--ntasks={ntasks}", "-o", str(log), "--wrap",
                          command], capture_output=True, text=True, check=True).stdout.strip()
    deadline = time.monotonic() + 60
    while time.monotonic() < deadline:
        state = scontrol(jid)["JobState"]
        if state not in S.ACTIVE:
            break
        time.sleep(0.3)
    return log.read_text()


def test_inside_an_allocation(slurm_cluster, tmp_path):  # noqa: F811
    """In a job of 1 task, --np 2 is refused (never oversubscribed); with 2 tasks granflow
    runs srun; a site launcher of the wrong MPI plugin (one-rank engines) is stopped."""
    run_dir = tmp_path / "r"
    assert granflow("new", "binary-collision", "-o", str(run_dir)).returncode == 0
    text = _sbatch_wait(tmp_path, 1, f"{granflow_exe()} run {run_dir} --np 2")
    assert re.search(r"granflow: error: --np 2: more ranks than the 1 task\(s\) of Slurm job \d+ "
                     r"\(SLURM_NTASKS=1\); refusing to oversubscribe", text), text
    assert not (run_dir / "run.json").exists()
    text = _sbatch_wait(tmp_path, 2, f"{granflow_exe()} run {run_dir} --np 2 -q")
    assert "completed:" in text, text
    rec = json.loads((run_dir / "run.json").read_text())
    assert rec["launcher"]["argv"][1:] == ["--mpi=pmi2", "-n", "2"] and rec["np"] == 2
    assert "on 2 procs" in (run_dir / "log.lammps").read_text()
    # srun without PMI for the wheel's MPICH starts two one-rank engines: stopped
    bad = tmp_path / "bad"
    assert granflow("new", "newton-column", "-o", str(bad), "--set", "N=30",
                    "--set", "t_end=0.5").returncode == 0
    text = _sbatch_wait(tmp_path, 2, f"{granflow_exe()} run {bad} --np 2 -q "
                                     "--mpirun 'srun --mpi=none'")
    assert "the engine reports 1 MPI rank(s), not the 2 of --np" in text, text
    rec = json.loads((bad / "run.json").read_text())
    assert rec["state"] == "failed" and rec["launcher"]["from"] == "--mpirun"
    assert rec["launcher"]["argv"][-2:] == ["-n", "2"]


@pytest.mark.liggghts
@needs_liggghts
def test_liggghts_inside_an_allocation_keeps_openmpi_mpirun(slurm_cluster, tmp_path):  # noqa: F811
    run_dir = tmp_path / "lig"
    assert granflow("new", "binary-collision", "-o", str(run_dir), "--engine",
                    "liggghts").returncode == 0
    text = _sbatch_wait(tmp_path, 2, f"{granflow_exe()} run {run_dir} --np 2 -q")
    assert "completed:" in text, text
    launcher = json.loads((run_dir / "run.json").read_text())["launcher"]
    assert "--oversubscribe" not in launcher["argv"] and launcher["argv"][-2:] == ["-np", "2"]
    assert "OpenMPI's mpirun" in launcher["from"]
    assert "on 2 procs" in (run_dir / "log.liggghts").read_text()
