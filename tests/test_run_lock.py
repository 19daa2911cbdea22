"""Run-directory hardening on the real engines: one process per run directory (flock),
resume of a completed run, run.json's history, custom experiment files, restart-file
names, a command line that reruns as is, edited decks, file modes, and the local launcher
after a SIGKILL."""

from __future__ import annotations

import hashlib
import json
import os
import shutil
import signal
import stat
import subprocess
import sys
import time
from pathlib import Path

import pytest

from granflow.core.rundir import RunDir
from granflow.decks import templater
from granflow.postproc.dump import iter_frames

from conftest import ENGINE_PARAMS, granflow, granflow_exe

pytestmark = pytest.mark.engine  # every test runs an engine (granflow run or launch)

EXPERIMENTS = Path(templater.__file__).parent / "experiments"
#: About 1.5 s of LAMMPS on one core: long enough to be caught running.
SLOW = {"N": 30, "t_end": 0.3, "restart_every": 20000, "dump_every": 20000}
#: About 0.1 s (68340 steps, restart files at 20000, 40000, 60000).
QUICK = {"N": 30, "t_end": 0.01, "restart_every": 20000, "dump_every": 2000}


def _sets(values: dict) -> list[str]:
    return [x for k, v in values.items() for x in ("--set", f"{k}={v}")]


def new_run(tmp_path: Path, name: str, engine: str = "lammps", *, experiment: str | Path =
            "newton-column", sets: dict | None = None) -> Path:
    out = tmp_path / name
    r = granflow("new", str(experiment), "-o", str(out), "--engine", engine, *_sets(sets or {}))
    assert r.returncode == 0, r.stderr
    return out


def run_json(run_dir: Path) -> dict:
    return json.loads((run_dir / "run.json").read_text())


def state(run_dir: Path) -> str | None:
    try:
        return run_json(run_dir)["state"]
    except (OSError, ValueError, KeyError):
        return None


def wait_for(cond, timeout: float = 60.0, what: str = "") -> None:
    deadline = time.monotonic() + timeout
    while not cond():
        assert time.monotonic() < deadline, f"timed out waiting for {what}"
        time.sleep(0.01)


def whole_dump(run_dir: Path) -> list[int]:
    """The dump's timesteps: each once, in order, to the last step."""
    steps = [f.timestep for f in iter_frames(RunDir(run_dir).dump())]
    rec = run_json(run_dir)
    every = json.loads((run_dir / "params.json").read_text())["run"]["dump_every"]
    assert steps == sorted(set(steps)) and steps[-1] == rec["steps"] - rec["steps"] % every
    return steps


def snapshot(run_dir: Path) -> dict[str, tuple[int, bytes]]:
    """Every path below ``run_dir`` (and itself): its mtime and its bytes."""
    files = {str(p.relative_to(run_dir)): (p.lstat().st_mtime_ns, p.read_bytes() if p.is_file() else b"")
             for p in sorted(run_dir.rglob("*"))}
    return files | {".": (run_dir.stat().st_mtime_ns, b"")}


HOLDER = """
import sys, time
from granflow.core.lock import hold
with hold(sys.argv[1], "test-holder"):
    print("held", flush=True)
    time.sleep(600)
"""


def start_holder(run_dir: Path) -> subprocess.Popen:
    """A process that holds ``run_dir``'s lock until it is killed."""
    proc = subprocess.Popen([sys.executable, "-c", HOLDER, str(run_dir)], stdout=subprocess.PIPE,
                            text=True)
    assert proc.stdout.readline().strip() == "held"
    return proc


# --- 1. one process per run directory ----------------------------------------------------

def test_second_run_resume_and_analyze_of_a_running_dir_are_refused(tmp_path):
    run_dir = new_run(tmp_path, "r", sets={**SLOW, "N": 80})  # about 3 s, stopped sooner
    first = subprocess.Popen([granflow_exe(), "run", "-q", str(run_dir)], stdout=subprocess.PIPE,
                             stderr=subprocess.PIPE, text=True)
    wait_for(lambda: state(run_dir) == "running", what="the first run to start")
    for argv in (["run", "-q"], ["run", "-q", "--resume"], ["analyze"]):
        r = granflow(*argv, str(run_dir), timeout=60)
        assert r.returncode == 2, (argv, r.stdout, r.stderr)
        assert len(r.stderr.strip().splitlines()) == 1, r.stderr
        assert f"pid {first.pid}" in r.stderr and "in use by `granflow run`" in r.stderr
    from granflow.core.lock import RunDirBusy, assert_idle
    from granflow.core.errors import GranflowError

    with pytest.raises(RunDirBusy, match=f"pid {first.pid}") as exc:
        assert_idle(run_dir)
    assert isinstance(exc.value, GranflowError) and exc.value.holder["pid"] == first.pid
    assert run_json(run_dir)["pid"] == first.pid  # the refused ones wrote nothing
    first.send_signal(signal.SIGINT)  # done with it: stop it, then resume it
    _, err = first.communicate(timeout=120)
    assert_idle(run_dir)  # released
    if first.returncode == 130:
        assert granflow("run", "-q", "--resume", str(run_dir)).returncode == 0
    rec = run_json(run_dir)
    assert rec["state"] == "completed", err
    whole_dump(run_dir)  # the binary dump had one writer at a time


def test_lock_of_a_sigkilled_holder_never_blocks(tmp_path):
    from granflow.core.lock import RunDirBusy, assert_idle, holder

    run_dir = new_run(tmp_path, "r", sets=QUICK)
    proc = start_holder(run_dir)
    with pytest.raises(RunDirBusy, match=f"pid {proc.pid}"):
        assert_idle(run_dir)
    proc.kill()
    proc.wait()
    assert holder(run_dir) is None
    assert granflow("run", "-q", str(run_dir)).returncode == 0


def test_sigkilled_run_resumes_with_every_attempt_in_run_json(tmp_path):
    """SIGKILL to the runner and its engine: the lock goes with them; --resume continues,
    and run.json lists both attempts."""
    from granflow.core.lock import LOCK_FILE, holder

    run_dir = new_run(tmp_path, "r", sets=SLOW)
    proc = subprocess.Popen([granflow_exe(), "run", "-q", str(run_dir)],
                            stdout=subprocess.DEVNULL, stderr=subprocess.DEVNULL)
    marker = run_dir / "restart" / "restart.40000.lammps"
    wait_for(lambda: marker.exists() or proc.poll() is not None, what="a restart file")
    line = json.loads((run_dir / LOCK_FILE).read_text())
    assert line["pid"] == proc.pid and line["purpose"] == "run" and line["engine_pid"] > 0
    os.kill(line["engine_pid"], signal.SIGKILL)
    proc.kill()
    proc.wait()
    if state(run_dir) == "completed":
        pytest.skip("the run finished before it could be killed")
    wait_for(lambda: holder(run_dir) is None, timeout=10, what="the engine to go")
    r = granflow("run", "-q", "--resume", str(run_dir))
    assert r.returncode == 0, r.stderr
    rec = run_json(run_dir)
    first, second = rec["attempts"]
    assert first["state"] == "interrupted" and first["ended"] is None
    assert first["resumed_from_step"] is None
    assert second["state"] == "completed" and second["exit_code"] == 0 and second["np"] == 1
    assert second["resumed_from_step"] == rec["resumed_from_step"] >= 40000
    assert second["started"] == rec["started"] and second["command"] == rec["command"]
    assert first["started"] < second["started"]
    whole_dump(run_dir)


# --- 2. resume of a completed run; the history of attempts -------------------------------

def test_resume_of_a_completed_run_changes_nothing(tmp_path):
    run_dir = new_run(tmp_path, "r", sets=QUICK)
    assert granflow("run", "-q", str(run_dir)).returncode == 0
    before = snapshot(run_dir)
    time.sleep(0.02)
    r = granflow("run", "-q", "--resume", str(run_dir))
    assert r.returncode == 0, r.stderr
    assert "already completed; --resume has nothing to do" in r.stderr
    assert snapshot(run_dir) == before


def test_failed_then_fixed_run_keeps_both_attempts(tmp_path):
    run_dir = new_run(tmp_path, "r", experiment="binary-collision")
    deck = run_dir / "in.lammps"
    good = deck.read_text()
    deck.write_text(good.replace("nve/sphere", "nve/sphere_typo"))
    assert granflow("run", "-q", str(run_dir)).returncode == 2
    deck.write_text(good)
    assert granflow("run", "-q", str(run_dir)).returncode == 0
    rec = run_json(run_dir)
    failed, done = rec["attempts"]
    assert failed["state"] == "failed" and failed["exit_code"] != 0
    assert done["state"] == rec["state"] == "completed" and done["exit_code"] == rec["exit_code"] == 0
    assert failed["ended"] <= done["started"] == rec["started"]


# --- 3. a run made from a user's experiment file -----------------------------------------

def test_run_of_a_custom_experiment_file_resumes(tmp_path):
    """The run directory's copy of the TOML is used: the user's file may be gone."""
    toml = tmp_path / "my-column.toml"
    toml.write_text((EXPERIMENTS / "newton-column.toml").read_text().replace("v0 = 0.5", "v0 = 0.4"))
    run_dir = new_run(tmp_path, "r", experiment=toml, sets=QUICK)
    assert granflow("run", "-q", str(run_dir)).returncode == 0
    toml.unlink()
    (run_dir / "run.json").write_text(json.dumps({**run_json(run_dir), "state": "interrupted"}))
    r = granflow("run", "-q", "--resume", str(run_dir))
    assert r.returncode == 0, r.stderr
    rec = run_json(run_dir)
    assert rec["resumed_from_step"] == 60000 and rec["parameters"]["v0"] == 0.4
    assert "experiment my-column," in (run_dir / "in.lammps.resume").read_text()
    whole_dump(run_dir)


def test_older_run_dir_without_experiment_file_still_resumes(tmp_path):
    run_dir = new_run(tmp_path, "r", sets=QUICK)
    assert granflow("run", "-q", str(run_dir)).returncode == 0
    params = json.loads((run_dir / "params.json").read_text())
    params.pop("experiment_file")
    (run_dir / "params.json").write_text(json.dumps(params))
    (run_dir / "experiment.toml").unlink()
    (run_dir / "run.json").write_text(json.dumps({**run_json(run_dir), "state": "interrupted"}))
    assert granflow("run", "-q", "--resume", str(run_dir)).returncode == 0


# --- 4. restart file names ---------------------------------------------------------------

@pytest.mark.parametrize("engine", ENGINE_PARAMS)
def test_hostile_restart_names_are_ignored(tmp_path, engine):
    run_dir = new_run(tmp_path, "r", engine, sets=QUICK)
    assert granflow("run", "-q", str(run_dir)).returncode == 0
    restart = run_dir / "restart"
    real = restart / f"restart.60000.{engine}"
    # read_restart of this one would succeed, then the deck's next line would be `shell ...`
    shutil.copyfile(real, restart / "restart.99999.x")
    shutil.copyfile(real, restart / f"restart.99999.x\nshell touch PWNED\n.{engine}")
    outside = tmp_path / "outside.restart"
    shutil.copyfile(real, outside)
    (restart / f"restart.99998.{engine}").symlink_to(outside)
    (run_dir / "run.json").write_text(json.dumps({**run_json(run_dir), "state": "interrupted"}))
    r = granflow("run", "-q", "--resume", str(run_dir))
    assert not (run_dir / "PWNED").exists()
    assert r.returncode == 0, r.stderr
    assert run_json(run_dir)["resumed_from_step"] == 60000
    warned = [ln for ln in r.stderr.splitlines() if "ignored" in ln]
    assert len(warned) == 3 and any("\\nshell touch PWNED" in ln for ln in warned)
    assert any(f"restart.99998.{engine}" in ln and "not a regular file" in ln for ln in warned)


# --- 6. the recorded command line reruns as is -------------------------------------------

@pytest.mark.parametrize("engine", ENGINE_PARAMS)
def test_command_shell_runs_in_a_clean_environment(tmp_path, engine):
    run_dir = new_run(tmp_path, "r", engine, experiment="binary-collision")
    assert granflow("run", "-q", str(run_dir)).returncode == 0
    rec = run_json(run_dir)
    assert isinstance(rec["command"], list) and isinstance(rec["env"], dict)
    if engine == "lammps":
        assert "LD_LIBRARY_PATH" in rec["env"] and rec["command_shell"].startswith("env ")
    copy = tmp_path / "copy"
    copy.mkdir()
    for name in ("params.json", rec["deck"]):
        shutil.copyfile(run_dir / name, copy / name)
    r = subprocess.run(["env", "-i", "PATH=/usr/bin:/bin", "bash", "-c", rec["command_shell"]],
                       cwd=copy, capture_output=True, text=True, timeout=120)
    assert r.returncode == 0, r.stdout[-2000:] + r.stderr
    assert "Loop time of" in r.stdout and RunDir(copy).dump().stat().st_size > 0


# --- 7. a deck edited after `granflow new` -----------------------------------------------

def test_edited_deck_runs_with_a_warning_and_is_recorded(tmp_path):
    plain = new_run(tmp_path, "plain", experiment="binary-collision")
    assert granflow("run", "-q", str(plain)).returncode == 0
    rec = run_json(plain)
    params = json.loads((plain / "params.json").read_text())
    assert rec["deck_edited"] is False and rec["deck_sha256"] == params["deck_sha256"]

    run_dir = new_run(tmp_path, "edited", experiment="binary-collision")
    deck = run_dir / "in.lammps"
    deck.write_text(deck.read_text() + "# edited by hand\n")
    r = granflow("run", "-q", str(run_dir))
    assert r.returncode == 0, r.stderr
    assert (f"warning: {deck} was edited after `granflow new` (sha256 differs); running it as is"
            in r.stderr.splitlines()[0])
    rec = run_json(run_dir)
    assert rec["deck_edited"] is True
    assert rec["deck_sha256"] == hashlib.sha256(deck.read_bytes()).hexdigest()
    assert rec["deck_sha256_at_new"] == params["deck_sha256"]


# --- 8. file modes -----------------------------------------------------------------------

def test_lock_file_and_logs_follow_the_umask(tmp_path):
    run_dir = new_run(tmp_path, "r", sets=SLOW)
    proc = subprocess.Popen(["bash", "-c", f"umask 027 && exec {granflow_exe()} run -q {run_dir}"],
                            stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True)
    lock = run_dir / ".granflow.lock"
    wait_for(lambda: lock.exists() or proc.poll() is not None, what="the lock file")
    lock_mode = stat.S_IMODE(lock.stat().st_mode)
    _, err = proc.communicate(timeout=120)
    assert proc.returncode == 0, err
    assert not lock.exists()  # removed by its holder when done

    def mode(name: str) -> int:
        return stat.S_IMODE((run_dir / name).stat().st_mode)

    assert lock_mode == 0o640 and mode("log.lammps") == 0o640
    assert mode("restart") == 0o750 and mode("restart/restart.20000.lammps") == 0o640


# --- 5. the local launcher and run directories held by other processes -------------------

CAMPAIGN = """
experiment = "newton-column"
engine = "lammps"
np = 1
[base]
N = 30
dump_every = 20000
t_end = {t_end}
[axes]
v0 = [0.3, 0.4, 0.5]
"""


def _campaign(tmp_path: Path, t_end: float) -> tuple[Path, list[Path]]:
    sw = tmp_path / "s.toml"
    sw.write_text(CAMPAIGN.format(t_end=t_end))
    out = tmp_path / "camp"
    assert granflow("sweep", str(sw), "-o", str(out)).returncode == 0
    points = json.loads((out / "campaign.json").read_text())["points"]
    return out, [out / p["run_dir"] for p in points]


def _running(dirs: list[Path]) -> int:
    """How many of ``dirs`` a live ``granflow run`` is running now."""
    from granflow.campaign.status import _process_alive

    n = 0
    for d in dirs:
        try:
            rec = run_json(d)
        except (OSError, ValueError):
            continue
        n += rec.get("state") == "running" and _process_alive(rec)
    return n


def _no_overlap(dirs: list[Path]) -> None:
    spans = sorted((a["started"], a["ended"]) for d in dirs for a in run_json(d)["attempts"])
    for (_, end), (start, _) in zip(spans, spans[1:]):
        assert end <= start, spans


def test_relaunch_after_sigkill_keeps_to_the_job_limit(tmp_path):
    """The killed launcher's run goes on (its own session, its lock held): the relaunch
    counts it against -j 1 and starts the next run only once it has finished."""
    out, dirs = _campaign(tmp_path, 0.3)
    first = subprocess.Popen([granflow_exe(), "launch", str(out), "--local", "-j", "1", "-q"],
                             stdout=subprocess.DEVNULL, stderr=subprocess.DEVNULL)
    wait_for(lambda: _running(dirs) == 1, what="the first run")
    first.kill()
    first.wait()
    again = subprocess.Popen([granflow_exe(), "launch", str(out), "--local", "-j", "1", "-q"],
                             stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True)
    most = 0
    while again.poll() is None:
        most = max(most, _running(dirs))
        time.sleep(0.01)
    stdout, stderr = again.communicate()
    assert most == 1, "the relaunch ran beside the orphaned run"
    assert again.returncode == 0, stdout + stderr
    wait_for(lambda: all(state(d) == "completed" for d in dirs), what="every run")
    assert "3 of 3 points done" in stdout
    _no_overlap(dirs)


def test_launch_never_starts_a_run_in_a_held_directory(tmp_path):
    """A held point is left alone and takes one of the -j 2 slots; released, the next
    launch runs it."""
    out, dirs = _campaign(tmp_path, 0.03)
    holder = start_holder(dirs[0])
    try:
        rep = json.loads(granflow("status", str(out), "--json").stdout)
        held = rep["runs"][0]
        assert held["state"] == "running" and f"pid {holder.pid}" in held["reason"]
        r = granflow("launch", str(out), "--local", "-j", "2", "-q")
        assert r.returncode == 0, r.stdout + r.stderr
        assert not (dirs[0] / "run.json").exists()
        assert [state(d) for d in dirs[1:]] == ["completed", "completed"]
        _no_overlap(dirs[1:])
    finally:
        holder.kill()
        holder.wait()
    r = granflow("launch", str(out), "--local", "-j", "2", "-q")
    assert r.returncode == 0 and "3 of 3 points done" in r.stdout, r.stdout + r.stderr
