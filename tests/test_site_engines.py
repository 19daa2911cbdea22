"""Site engines and MPI: the executable and launcher a run uses, where each came from, the
style check against the executable's ``-h``, Slurm allocations, and plain progress lines.

The fast tests check the choices, their errors and the parsers without starting anything;
the ``engine`` tests run the real LAMMPS through wrapper scripts the test writes (each
records its argv, then execs the wheel's ``lmp`` or ``mpiexec``) and fake executables
named ``lmp``/``liggghts`` that print a ``-h`` lacking a style.
"""

from __future__ import annotations

import io
import json
import os
import re
import subprocess
import sys
import time
from pathlib import Path

import pytest

from granflow import config as C
from granflow import engines as E
from granflow import runner
from granflow.campaign import slurm as S
from granflow.campaign import status as ST

from conftest import granflow_exe

LAMMPS_HELP = """
Large-scale Atomic/Molecular Massively Parallel Simulator - 1 Jan 2099

* Atom styles:

atomic          sphere

* Pair styles:

gran/hooke      gran/hooke/history              lj/cut

* Fix styles

ave/time        gravity         wall/gran       enforce2d

* Compute styles:

ke              reduce          erotate/sphere  contact/atom

* Region styles:

block

* Dump styles:

custom
"""


@pytest.fixture(autouse=True)
def clean_site(tmp_path, monkeypatch):
    """No user config, no cache, no GRANFLOW_* variable, no Slurm job from outside."""
    monkeypatch.setenv("XDG_CONFIG_HOME", str(tmp_path / "xdg-config"))
    monkeypatch.setenv("XDG_CACHE_HOME", str(tmp_path / "xdg-cache"))
    for var in (*C.ENV_VARS, "SLURM_JOB_ID", "SLURM_NTASKS", "SLURM_NPROCS",
                "GRANFLOW_PROGRESS_INTERVAL", "OMP_NUM_THREADS"):
        monkeypatch.delenv(var, raising=False)
    E._HELP_MEMO.clear()


def script(path: Path, text: str) -> Path:
    path.parent.mkdir(parents=True, exist_ok=True)
    path.write_text("#!/bin/sh\n" + text)
    path.chmod(0o755)
    return path


def user_config(text: str) -> Path:
    path = C.user_config_path()
    path.parent.mkdir(parents=True, exist_ok=True)
    path.write_text(text)
    return path


def gf(*args: str, env: dict | None = None, timeout: float = 300) -> subprocess.CompletedProcess:
    return subprocess.run([granflow_exe(), *args], capture_output=True, text=True,
                          env={**os.environ, **(env or {})}, timeout=timeout)


def new_run(tmp_path: Path, name: str, experiment: str = "binary-collision", *sets: str,
            engine: str = "lammps") -> Path:
    out = tmp_path / name
    r = gf("new", experiment, "-o", str(out), "--engine", engine, *sets)
    assert r.returncode == 0, r.stderr
    return out


def run_json(run_dir: Path) -> dict:
    return json.loads((run_dir / "run.json").read_text())


def wheel_wrapper(path: Path, log: Path) -> Path:
    """A site-style wrapper of the wheel's lmp: it sets what a `module load` would."""
    lib = E._mpich_lib_dir()
    return script(path, f'echo "$0 $*" >> {log}\nexport LD_LIBRARY_PATH={lib}\n'
                        f'exec {E.LAMMPS.builtin_executable()} "$@"\n')


# --- the choice and its sources (no engine) ---------------------------------------------

def test_precedence_option_env_campaign_user(tmp_path, monkeypatch):
    exes = {k: script(tmp_path / "bin" / k, "exit 0\n") for k in ("opt", "env", "camp", "user")}
    camp = tmp_path / "camp"
    camp.mkdir()
    (camp / "granflow.toml").write_text(f'[engines]\nlmp = "{exes["camp"]}"\n')
    user = user_config(f'[engines]\nlmp = "{exes["user"]}"\nmpirun = "sh -c"\n')
    monkeypatch.setenv("GRANFLOW_LMP", str(exes["env"]))
    assert C.executable_setting("lammps", option=str(exes["opt"]), campaign_dir=camp) == \
        (exes["opt"], "--lmp")
    assert C.executable_setting("lammps", campaign_dir=camp) == (exes["env"], "GRANFLOW_LMP")
    monkeypatch.delenv("GRANFLOW_LMP")
    assert C.executable_setting("lammps", campaign_dir=camp) == \
        (exes["camp"], f"{camp / 'granflow.toml'} [engines] lmp")
    assert C.executable_setting("lammps") == (exes["user"], f"{user} [engines] lmp")
    assert C.executable_setting("liggghts") is None  # nothing chosen: the built-in one
    argv, text, src = C.launcher_setting()
    assert argv == ["sh", "-c"] and src == f"{user} [engines] mpirun"
    # XDG_CONFIG_HOME is honoured; without it ~/.config
    assert user == tmp_path / "xdg-config" / "granflow" / "config.toml"
    monkeypatch.delenv("XDG_CONFIG_HOME")
    assert C.user_config_path() == Path.home() / ".config" / "granflow" / "config.toml"
    # a config path relative to the file's folder
    (camp / "granflow.toml").write_text('[engines]\nlmp = "../bin/camp"\n')
    assert C.executable_setting("lammps", campaign_dir=camp)[0] == exes["camp"]


def test_bad_values_are_one_line_errors_naming_the_source(tmp_path, monkeypatch):
    plain = tmp_path / "plain"
    plain.write_text("x")
    cases = [
        (dict(option="/no/such/lmp"), r"^--lmp '/no/such/lmp': no such file \(must be an executable"),
        (dict(option=str(plain)), r"^--lmp '.*plain': not executable, no x permission"),
        (dict(option=str(tmp_path)), r"^--lmp '.*': not a file"),
        (dict(option="no-such-lmp-here"), r"^--lmp 'no-such-lmp-here': not found on PATH"),
        (dict(option="lmp\nx"), r"newline or control character"),
    ]
    for kwargs, pattern in cases:
        with pytest.raises(C.ConfigError) as exc:
            C.executable_setting("lammps", **kwargs)
        assert re.search(pattern, str(exc.value)) and "\n" not in str(exc.value), str(exc.value)
    monkeypatch.setenv("GRANFLOW_LIGGGHTS", "/nope")
    with pytest.raises(C.ConfigError, match=r"^GRANFLOW_LIGGGHTS='/nope': no such file"):
        C.executable_setting("liggghts")
    monkeypatch.delenv("GRANFLOW_LIGGGHTS")
    for text, pattern in [('[engine]\nlmp = "x"\n', r"unknown section \[engine\]"),
                          ('[engines]\nlmpp = "x"\n', r"\[engines\] lmpp: unknown key"),
                          ('[engines]\nlmp = 3\n', r"\[engines\] lmp = 3: must be a string"),
                          ('[slurm]\npreamble = "module load x"\n', r"must be a list of strings"),
                          ('[slurm]\npreamble = ["a\\nb"]\n', r"newline or control character"),
                          ('[engines\n', r"not valid TOML")]:
        path = user_config(text)
        with pytest.raises(C.ConfigError, match=re.escape(str(path)) + ".*" + pattern):
            C.executable_setting("lammps")
    user_config("")
    for value, pattern in [("srun 'x", r"cannot split it .*never run through a shell"),
                           ("--mpi=pmix", r"must start with the launcher program"),
                           ("no-such-launcher -n", r"not found on PATH \(its first word"),
                           ("sh {n}", r"only \{np\} may be written in braces")]:
        with pytest.raises(C.ConfigError, match=r"^--mpirun ['\"].*['\"]: " + pattern):
            C.launcher_setting(option=value)
    with pytest.raises(E.UsageError, match=r"--liggghts '/x': this run's engine is lammps"):
        E.configured("lammps", liggghts="/x")


def test_launcher_argv_by_source_and_allocation(tmp_path, monkeypatch):
    fake_bin = tmp_path / "fakebin"
    srun = script(fake_bin / "srun", "exit 0\n")
    site = E.configured("lammps", mpirun="sh -x")
    assert site.launch(4) == (["sh", "-x", "-n", "4"], "--mpirun")
    assert site.launch(1)[0] == ["sh", "-x", "-n", "1"]  # a chosen launcher runs every count
    assert E.configured("lammps", mpirun="sh --ranks={np} -v").launcher(3) == ["sh", "--ranks=3", "-v"]
    wheel = E.configured("lammps")
    assert wheel.launcher(1) == [] and wheel.launcher(2)[1:] == ["-n", "2"]
    assert wheel.provenance(2)["launcher"]["from"] == "default"
    # inside a Slurm allocation: srun (PMI-2 for the wheel's MPICH); one rank: none
    monkeypatch.setenv("PATH", f"{fake_bin}{os.pathsep}{os.environ['PATH']}")
    monkeypatch.setenv("SLURM_JOB_ID", "77")
    monkeypatch.setenv("SLURM_NTASKS", "4")
    assert E.slurm_allocation() == ("77", 4)
    argv, src = wheel.launch(4)
    assert argv == [str(srun), "--mpi=pmi2", "-n", "4"] and "Slurm job 77" in src
    assert wheel.launch(1) == ([], "default (one rank: no launcher)")
    own = E.configured("lammps", lmp=str(srun))  # any executable file stands for a site build
    assert own.launcher(4) == [str(srun), "-n", "4"] and own.env_added() == {"OMP_NUM_THREADS": "1"}
    assert site.launcher(4) == ["sh", "-x", "-n", "4"]  # the site's choice still wins
    if E.LIGGGHTS.available():
        lig = E.configured("liggghts").launcher(2)
        assert "--oversubscribe" not in lig and lig[-2:] == ["-np", "2"]
    # never oversubscribe: refused, with the numbers and what to do
    E.check_allocation(4)
    with pytest.raises(E.UsageError, match=r"--np 5: more ranks than the 4 task\(s\) of Slurm job 77 "
                       r"\(SLURM_NTASKS=4\); refusing to oversubscribe"):
        E.check_allocation(5)
    monkeypatch.delenv("SLURM_NTASKS")
    monkeypatch.setenv("SLURM_NPROCS", "2")
    with pytest.raises(E.UsageError, match=r"\(SLURM_NPROCS=2\)"):
        E.check_allocation(3)
    monkeypatch.delenv("SLURM_NPROCS")
    E.check_allocation(64)  # no task count: nothing to compare with


def test_deck_and_help_parsers():
    deck = """# a comment: fix 1 all nve/comment
atom_style      sphere
pair_style      gran/hooke 1 2 3 &
                4 5 6
fix             1 all nve/sphere   # trailing comment
fix             g all ${gravity} 9.81
compute         c all reduce/typo sum vx
region          box block 0 1 0 1 0 1
region          box delete
dump            d all custom 100 dump.bin id
variable        x equal 1
"""
    styles = E.deck_styles(deck)
    assert styles == [("atom", "sphere", 2), ("pair", "gran/hooke", 3), ("fix", "nve/sphere", 5),
                      ("compute", "reduce/typo", 7), ("region", "block", 8), ("dump", "custom", 10)]
    have = E.parse_help_styles(LAMMPS_HELP)
    assert have["fix"] == {"ave/time", "gravity", "wall/gran", "enforce2d"}
    assert "gran/hooke/history" in have["pair"] and have["region"] == {"block"}
    lig = ("pair_style gran model hooke/stiffness tangential no_history cohesion off\n"
           "fix w all wall/gran model hertz tangential history rolling_friction cdt primitive type 1 zplane 0\n"
           "fix m all mesh/surface file x.stl type 1 surface_vel 0 0 0\n")
    got = E.deck_styles(lig, liggghts=True)
    assert ("normal models for pair gran", "hooke/stiffness", 1) in got
    assert ("rolling models for pair gran", "cdt", 2) in got
    assert not any(s == "off" or c.startswith("surface") for c, s, _ in got)
    hybrid = "pair_style hybrid gran/hooke 1 2 3 lj/cut 2.5\npair_coeff * * gran/hooke\npair_coeff 1 1 lj/cut 1 1\n"
    assert [s for c, s, _ in E.deck_styles(hybrid) if c == "pair"] == ["hybrid", "gran/hooke", "lj/cut"]
    assert E.parse_help_styles("no lists here\n") is None


def test_sbatch_directives_are_checked_and_quoted(tmp_path):
    got = S.site_directives(account="proj1", mem="100M", constraint="a&b", gres="gpu:1",
                            sbatch_args=["--exclusive", "--comment=it's a b"])
    assert got == ["--account=proj1", "--mem=100M", "'--constraint=a&b'", "--gres=gpu:1",
                   "--exclusive", "'--comment=it'\"'\"'s a b'"]
    for kwargs, pattern in [(dict(sbatch_args=["--comment=a\nb"]), r"newline or control character"),
                            (dict(sbatch_args=["--comment=a\\b"]), r"backslash"),
                            (dict(sbatch_args=["comment=x"]), r"must be one sbatch option"),
                            (dict(sbatch_args=["--array=0-3"]), r"--array is not accepted here"),
                            (dict(sbatch_args=["-A", ]), r"-A is not accepted here: use --account"),
                            (dict(sbatch_args=["--output=x"]), r"granflow sets it"),
                            (dict(mem="4 GB"), r"--mem '4 GB': must be a size"),
                            (dict(account="a\tb"), r"--account 'a\\tb': has a newline")]:
        with pytest.raises(S.SlurmError, match=pattern):
            S.site_directives(**kwargs)
    camp = tmp_path / "camp"
    camp.mkdir()
    script_path, _ = S.write_array(camp, 1, ["runs/a", "runs/b --resume"], ntasks=2,
                                   partition=None, time="1:00:00", throttle=1, job_name="gf-x",
                                   directives=got, preamble=["module load lammps/2099",
                                                             "source '/opt/my env.sh'"],
                                   preamble_from="granflow.toml",
                                   run_args=["--lmp", "/opt/lmp dir/lmp", "--mpirun", "srun --mpi=pmix"],
                                   exports={"GRANFLOW_MPIRUN": "srun --mpi=pmi2"})
    text = script_path.read_text()
    lines = text.splitlines()
    assert "#SBATCH --array=0-1%1" in lines and "#SBATCH '--comment=it'\"'\"'s a b'" in lines
    assert lines.index("module load lammps/2099") < next(i for i, ln in enumerate(lines)
                                                         if ln.startswith("exec "))
    assert "export GRANFLOW_MPIRUN='srun --mpi=pmi2'" in lines
    assert lines[-1].endswith("--np \"${SLURM_NTASKS:-1}\" --lmp '/opt/lmp dir/lmp' --mpirun "
                              "'srun --mpi=pmix' $flags") and " -q " not in lines[-1]
    assert subprocess.run(["bash", "-n", str(script_path)]).returncode == 0
    assert all(not ln.startswith("#SBATCH") for ln in lines[lines.index("# end of preamble"):])


def test_plain_progress_lines_at_tenths_and_heartbeat():
    out = io.StringIO()
    p = runner.PlainProgress(1000, label="r", stream=out, interval=3600,
                             detail=lambda n: f", t = {n * 1e-3:g} s")
    for n in range(0, 1001, 50):
        p.update(n)
    lines = out.getvalue().splitlines()
    pct = [int(re.search(r": +(\d+)% \(", ln).group(1)) for ln in lines]
    assert pct == [0, 10, 20, 30, 40, 50, 60, 70, 80, 90, 100]
    assert lines[5].startswith("granflow: r:  50% (500/1000 steps, t = 0.5 s), ") and "ETA" in lines[5]
    out = io.StringIO()
    p = runner.PlainProgress(10 ** 9, label="slow", stream=out, interval=0.05).start_heartbeat()
    p.update(1)
    time.sleep(0.5)
    p.close()
    beats = out.getvalue().splitlines()
    assert len(beats) >= 3 and all("(1/1000000000 steps" in ln for ln in beats[1:])
    assert runner.plain_progress_wanted(None, io.StringIO())
    assert not runner.plain_progress_wanted(False, io.StringIO())


def test_status_asks_sacct_for_tasks_squeue_forgot(tmp_path, monkeypatch):
    """Fake squeue (forgot the job), scontrol and sacct on PATH: with accounting, the tasks
    keep their final states; without it (sacct fails), they stay unknown, as before."""
    fake = tmp_path / "fakebin"
    script(fake / "squeue", 'echo "slurm_load_jobs error: Invalid job id specified" >&2; exit 1\n')
    script(fake / "scontrol", 'echo "slurm_load_jobs error: Invalid job id specified" >&2; exit 1\n')
    sacct = script(fake / "sacct", 'case "$*" in *"-j 41"*) printf "%s\\n" "41_0|COMPLETED|0:0|None" '
                   '"41_1|FAILED|2:0|NonZeroExitCode" "41_[2-3%2]|CANCELLED by 0|0:15|None";; esac\n')
    monkeypatch.setenv("PATH", f"{fake}{os.pathsep}{os.environ['PATH']}")
    monkeypatch.setenv("SLURM_CONF", str(tmp_path / "fake-slurm.conf"))
    S._ACCOUNTING.clear()
    job = {"job_id": "41", "tasks": ["a", "b", "c", "d"], "final": {}}
    st = S.job_states(job)
    assert {t: s.state for t, s in st.items()} == {0: "COMPLETED", 1: "FAILED", 2: "CANCELLED",
                                                    3: "CANCELLED"}
    assert st[1].exit_code == "2:0" and st[1].reason == "NonZeroExitCode"
    # the cached final state wins over accounting
    job["final"] = {"0": {"state": "TIMEOUT"}}
    assert S.job_states(job)[0].state == "TIMEOUT"
    # status end to end on a campaign made by sweep (no engine)
    sw = tmp_path / "s.toml"
    sw.write_text('experiment = "binary-collision"\n[axes]\ne_n = [0.6, 0.7]\n')
    camp = tmp_path / "camp"
    assert gf("sweep", str(sw), "-o", str(camp)).returncode == 0
    data = json.loads((camp / "campaign.json").read_text())
    data["jobs"] = [{"job_id": "41", "index": 1, "tasks": ["e_n=0.6", "e_n=0.7"], "final": {}}]
    for i, p in enumerate(data["points"]):
        p["launch"] = {"kind": "slurm", "job_id": "41", "task": i}
    (camp / "campaign.json").write_text(json.dumps(data))
    sts = {s.name: s for s in ST.statuses(camp)}
    assert sts["e_n=0.6"].slurm_state == "COMPLETED" and sts["e_n=0.6"].state == "failed"  # no run.json
    assert sts["e_n=0.7"].state == "failed" and sts["e_n=0.7"].reason == "FAILED (exit 2:0)"
    # without accounting: today's behaviour, the forgotten tasks are unknown
    sacct.write_text('#!/bin/sh\necho "sacct: error: Slurm accounting storage is disabled" >&2; exit 1\n')
    S._ACCOUNTING.clear()
    data["jobs"][0]["final"] = {}
    (camp / "campaign.json").write_text(json.dumps(data))
    assert S.accounting_available() is False
    assert [s.state for s in ST.statuses(camp)] == ["pending", "pending"]


def test_cli_refuses_bad_choices_before_anything_starts(tmp_path):
    run_dir = new_run(tmp_path, "r")
    for args, env, pattern in [
        (["--lmp", "/no/such/lmp"], {}, r"--lmp '/no/such/lmp': no such file"),
        (["--liggghts", "/usr/bin/true"], {}, r"this run's engine is lammps, not liggghts"),
        (["--mpirun", "srun 'x"], {}, r"--mpirun \"srun 'x\": cannot split it"),
        ([], {"GRANFLOW_LMP": str(tmp_path)}, r"GRANFLOW_LMP='.*': not a file"),
        ([], {"GRANFLOW_MPIRUN": "no-such-mpirun"}, r"GRANFLOW_MPIRUN='no-such-mpirun': not found"),
        (["--np", "3"], {"SLURM_JOB_ID": "9", "SLURM_NTASKS": "2"}, r"refusing to oversubscribe"),
    ]:
        r = gf("run", str(run_dir), *args, env=env)
        assert r.returncode == 2, r.stderr
        lines = r.stderr.strip().splitlines()
        assert len(lines) == 1 and re.search(pattern, lines[0]), r.stderr
    assert not (run_dir / "run.json").exists() and not (run_dir / "log.lammps").exists()
    sw = tmp_path / "s.toml"
    sw.write_text('experiment = "binary-collision"\n[axes]\ne_n = [0.6]\n')
    camp = tmp_path / "camp"
    assert gf("sweep", str(sw), "-o", str(camp)).returncode == 0
    for args, pattern in [(["--local", "--account", "p"], r"--account applies to --slurm"),
                          (["--local", "--lmp", "/nope"], r"--lmp '/nope': no such file"),
                          (["--slurm", "--sbatch-arg=--comment=a\nb"], r"newline or control"),
                          (["--slurm", "--mem", "lots"], r"--mem 'lots': must be a size"),
                          (["--slurm", "--sbatch-arg=--array=1"], r"--array is not accepted")]:
        r = gf("launch", str(camp), *args)
        assert r.returncode == 2 and re.search(pattern, r.stderr), r.stderr
    r = gf("launch", str(camp), "--local", "-j", "2", "--np", "2",
           env={"SLURM_JOB_ID": "8", "SLURM_NTASKS": "3"})
    assert r.returncode == 2 and ("-j 2 x --np 2 = 4 ranks at once: more than the 3 task(s) of "
                                  "Slurm job 8; refusing to oversubscribe the allocation (-j 1 "
                                  "fits)") in r.stderr, r.stderr
    (camp / "granflow.toml").write_text('[slurm]\npreamble = ["ok", "also ok"]\nmem = "x1"\n')
    r = gf("launch", str(camp), "--slurm")
    assert r.returncode == 2 and "granflow.toml: [slurm] mem = 'x1': must be a size" in r.stderr
    assert not json.loads((camp / "campaign.json").read_text()).get("jobs")


# --- on the real engine --------------------------------------------------------------------

@pytest.mark.engine
def test_wrapper_given_with_lmp_runs_and_is_recorded(tmp_path):
    argv_log = tmp_path / "argv.txt"
    wrapper = wheel_wrapper(tmp_path / "site" / "lmp-wrapper", argv_log)
    run_dir = new_run(tmp_path, "r")
    r = gf("run", str(run_dir), "-q", "--lmp", str(wrapper))
    assert r.returncode == 0, r.stderr
    rec = run_json(run_dir)
    assert rec["state"] == "completed"
    assert rec["engine_executable"] == {"path": str(wrapper), "from": "--lmp"}
    assert rec["command"][0] == str(wrapper) and "LD_LIBRARY_PATH" not in rec["env"]
    calls = argv_log.read_text().splitlines()
    assert calls == [f"{wrapper} -h", f"{wrapper} -in in.lammps -log none -nocite"]
    assert "Loop time of" in (run_dir / "log.lammps").read_text()
    # the -h is cached (path, mtime): a second run asks it again only once the file changed
    run2 = new_run(tmp_path, "r2")
    assert gf("run", str(run2), "-q", "--lmp", str(wrapper)).returncode == 0
    assert [c for c in argv_log.read_text().splitlines() if c.endswith(" -h")] == [f"{wrapper} -h"]
    os.utime(wrapper, ns=(time.time_ns(), time.time_ns() + 10 ** 9))
    run3 = new_run(tmp_path, "r3")
    assert gf("run", str(run3), "-q", "--lmp", str(wrapper)).returncode == 0
    assert len([c for c in argv_log.read_text().splitlines() if c.endswith(" -h")]) == 2


@pytest.mark.engine
def test_env_and_config_files_choose_the_executable_in_order(tmp_path):
    logs = {k: tmp_path / f"{k}.argv" for k in ("opt", "env", "camp", "user")}
    wrappers = {k: wheel_wrapper(tmp_path / "site" / f"lmp-{k}", log) for k, log in logs.items()}
    sw = tmp_path / "s.toml"
    sw.write_text('experiment = "binary-collision"\n[axes]\ne_n = [0.6, 0.7, 0.8, 0.9, 0.95]\n')
    camp = tmp_path / "camp"
    assert gf("sweep", str(sw), "-o", str(camp)).returncode == 0
    user = user_config(f'[engines]\nlmp = "{wrappers["user"]}"\n')
    camp_conf = camp / "granflow.toml"
    camp_conf.write_text(f'[engines]\nlmp = "{wrappers["camp"]}"\n')
    env = {"GRANFLOW_LMP": str(wrappers["env"])}
    cases = [("e_n=0.6", ["--lmp", str(wrappers["opt"])], env, "opt", "--lmp"),
             ("e_n=0.7", [], env, "env", "GRANFLOW_LMP"),
             ("e_n=0.8", [], {}, "camp", f"{camp_conf} [engines] lmp")]
    for name, args, extra, used, src in cases:
        r = gf("run", str(camp / "runs" / name), "-q", *args, env=extra)
        assert r.returncode == 0, r.stderr
        assert run_json(camp / "runs" / name)["engine_executable"] == {"path": str(wrappers[used]),
                                                                        "from": src}
        assert "-in in.lammps" in logs[used].read_text()
    camp_conf.unlink()
    r = gf("run", str(camp / "runs" / "e_n=0.9"), "-q")
    assert r.returncode == 0, r.stderr
    assert run_json(camp / "runs" / "e_n=0.9")["engine_executable"]["from"] == f"{user} [engines] lmp"
    # a local launch passes its --lmp and --mpirun to every run
    mpi_log = tmp_path / "mpi.argv"
    mpiexec = script(tmp_path / "site" / "my-mpiexec",
                     f'echo "$0 $*" >> {mpi_log}\nexec {Path(sys.executable).parent / "mpiexec"} "$@"\n')
    before = logs["opt"].read_text()
    r = gf("launch", str(camp), "--local", "-q", "--np", "2", "--lmp", str(wrappers["opt"]),
           "--mpirun", f"{mpiexec} -n {{np}}")
    assert r.returncode == 0 and "ran 1 (1 completed" in r.stdout, r.stdout + r.stderr
    rec = run_json(camp / "runs" / "e_n=0.95")
    assert rec["engine_executable"] == {"path": str(wrappers["opt"]), "from": "--lmp"}
    assert rec["launcher"] == {"argv": [str(mpiexec), "-n", "2"], "command": f"{mpiexec} -n {{np}}",
                               "from": "--mpirun"}
    assert mpi_log.read_text().startswith(f"{mpiexec} -n 2 {wrappers['opt']} -in in.lammps")
    assert logs["opt"].read_text().count("-in in.lammps") == before.count("-in in.lammps") + 2
    assert "on 2 procs" in (camp / "runs" / "e_n=0.95" / "log.lammps").read_text()


def _fake_help(path: Path, help_text: str, argv_log: Path) -> Path:
    return script(path, f'echo "$*" >> {argv_log}\ncat <<\'EOF\'\n{help_text}\nEOF\n')


@pytest.mark.engine
def test_deck_needing_a_style_the_build_lacks_is_refused_before_it_starts(tmp_path):
    argv_log = tmp_path / "fake.argv"
    fake = _fake_help(tmp_path / "fakebin" / "lmp", LAMMPS_HELP, argv_log)  # no nve/sphere
    run_dir = new_run(tmp_path, "r")
    r = gf("run", str(run_dir), "--lmp", str(fake))
    assert r.returncode == 2
    assert "failed before its engine started" in r.stderr
    assert re.search(r"ERROR: Unrecognized fix style 'nve/sphere' \(in\.lammps line \d+\): "
                     + re.escape(str(fake)) + " does not have it", r.stderr), r.stderr
    assert argv_log.read_text().splitlines() == ["-h"]  # asked for its styles, never started
    rec = run_json(run_dir)
    assert rec["state"] == "failed" and rec["exit_code"] is None and "not started" in rec["refused"]
    assert rec["errors"][0].startswith("ERROR: Unrecognized fix style 'nve/sphere'")
    assert "nve/sphere" in (run_dir / "log.lammps").read_text()
    # LIGGGHTS: its contact models are checked too
    lig_help = LAMMPS_HELP.replace("sphere\n", "sphere granular\n").replace(
        "lj/cut", "gran") + "\n* Normal models for pair gran:\n\nhertz\n\n* Tangential models for pair gran:\n\nhistory no_history\n"
    lig = _fake_help(tmp_path / "fakebin" / "liggghts", lig_help, argv_log)
    lrun = new_run(tmp_path, "l", engine="liggghts")
    r = gf("run", str(lrun), "--liggghts", str(lig))
    assert r.returncode == 2
    assert "ERROR: Unrecognized normal model 'hooke/stiffness' for pair gran" in r.stderr, r.stderr
    assert f"{lig} does not have it" in r.stderr


@pytest.mark.engine
def test_refused_resume_leaves_the_run_resumable(tmp_path):
    run_dir = new_run(tmp_path, "r", "newton-column", "--set", "N=30", "--set", "t_end=0.01",
                      "--set", "restart_every=20000")
    assert gf("run", str(run_dir), "-q").returncode == 0
    (run_dir / "run.json").write_text(json.dumps({**run_json(run_dir), "state": "interrupted"}))
    before = (run_dir / "run.json").read_bytes()
    fake = _fake_help(tmp_path / "fakebin" / "lmp", LAMMPS_HELP, tmp_path / "argv")
    r = gf("run", str(run_dir), "--resume", "--lmp", str(fake))
    assert r.returncode == 2 and "Unrecognized fix style 'nve/sphere'" in r.stderr
    assert (run_dir / "run.json").read_bytes() == before
    assert not (run_dir / "in.lammps.resume").exists()
    assert gf("run", str(run_dir), "-q", "--resume").returncode == 0


@pytest.mark.engine
def test_separate_one_rank_engines_are_stopped(tmp_path):
    """A launcher whose MPI is not the engine's starts N one-rank engines: granflow sees
    "1 by 1 by 1 MPI processor grid" for --np 2 and stops them."""
    two = script(tmp_path / "bin" / "not-my-mpi", 'shift 2\n"$@" & "$@" & wait\n')
    run_dir = new_run(tmp_path, "r", "newton-column", "--set", "N=30", "--set", "t_end=0.5")
    t0 = time.monotonic()
    r = gf("run", str(run_dir), "-q", "--np", "2", "--mpirun", str(two))
    assert r.returncode == 2
    assert "the engine reports 1 MPI rank(s), not the 2 of --np" in r.stderr, r.stderr
    assert time.monotonic() - t0 < 20  # stopped at once, not run to the end twice
    rec = run_json(run_dir)
    assert rec["state"] == "failed" and rec["launcher"]["argv"] == [str(two), "-n", "2"]


@pytest.mark.engine
def test_plain_progress_lines_when_stdout_is_a_pipe(tmp_path):
    run_dir = new_run(tmp_path, "r", "newton-column", "--set", "N=30")
    r = gf("run", str(run_dir))  # stdout: a pipe
    assert r.returncode == 0, r.stderr
    lines = [ln for ln in r.stdout.splitlines() if ln.startswith("granflow: r: newton-column")]
    pct = [int(re.search(r": +(\d+)% \(", ln).group(1)) for ln in lines]
    assert pct[0] == 0 and pct[-1] == 100 and len(set(pct)) >= 8 and pct == sorted(pct), r.stdout
    assert all("s simulated)" in ln and " elapsed, ETA " in ln for ln in lines)
    assert r.stdout.splitlines()[-1].startswith("completed: ")
    quiet = new_run(tmp_path, "q", "newton-column", "--set", "N=30")
    r = gf("run", str(quiet), "-q")
    assert r.returncode == 0 and "%" not in r.stdout
    # a local launch: campaign lines on its stdout, each run's lines in its log
    sw = tmp_path / "s.toml"
    sw.write_text('experiment = "newton-column"\n[base]\nN = 30\n[axes]\ne_n = [0.6, 0.7]\n')
    camp = tmp_path / "camp"
    assert gf("sweep", str(sw), "-o", str(camp)).returncode == 0
    r = gf("launch", str(camp), "--local", "-j", "1")
    assert r.returncode == 0, r.stderr
    assert re.search(r"^granflow: campaign camp:   0% \(0/2 runs", r.stdout, re.M), r.stdout
    assert re.search(r"^granflow: campaign camp: 100% \(2/2 runs", r.stdout, re.M), r.stdout
    log = (camp / "logs" / "e_n=0.6.out").read_text()
    assert re.search(r"^granflow: e_n=0.6: newton-column \[lammps\]: 100% ", log, re.M), log
