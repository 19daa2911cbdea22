"""What reaches a deck, and what a run directory is: no engine command from any name, no
user file replaced or made unreadable, the deck's provenance, lost grains stop the run.

LAMMPS and LIGGGHTS execute ``shell``, ``include`` and ``python`` lines and expand ``$x``;
each hostile name below would run ``touch PWNED`` if it reached a deck unchecked.
"""

from __future__ import annotations

import dataclasses
import hashlib
import json
import os

import pytest

from granflow.core.rundir import RunDir
from granflow import runner
from granflow.decks import params as P
from granflow.decks import templater

from conftest import ENGINE_PARAMS, ENGINES, granflow

HOSTILE = ["bc\nshell touch PWNED", "bc & shell touch PWNED", "bc$(touch PWNED)",
           "bc${x}", "bc # x", "bc;touch PWNED", "bc\rshell touch PWNED", "bc\x00x", "bc x"]


#: the names a file can have (no NUL)
HOSTILE_FILES = [n for n in HOSTILE if "\x00" not in n]


@pytest.mark.parametrize("name", HOSTILE_FILES)
def test_hostile_experiment_file_name_is_refused_before_any_engine(tmp_path, name, monkeypatch):
    """The name of a user's experiment TOML (its stem) is written into the deck: refused."""
    src = P.EXPERIMENTS_DIR / "binary-collision.toml"
    toml = tmp_path / f"{name}.toml"
    toml.write_bytes(src.read_bytes())
    monkeypatch.chdir(tmp_path)
    r = granflow("new", str(toml), "-o", str(tmp_path / "run"))
    assert r.returncode == 2, r.stderr
    assert r.stderr.startswith("granflow: error:") and "Traceback" not in r.stderr
    assert not (tmp_path / "run").exists() and not (tmp_path / "PWNED").exists()


@pytest.mark.parametrize("engine", ENGINES)
@pytest.mark.parametrize("name", HOSTILE)
def test_render_refuses_a_hostile_name_even_past_the_loader(name, engine):
    """The templater checks again what the loader checked: an Experiment built in code with
    a hostile name, or a hostile file name in the plan, never becomes a deck."""
    p = P.resolve("binary-collision", engine=engine)
    bad = dataclasses.replace(p, experiment=dataclasses.replace(p.experiment, name=name))
    with pytest.raises(P.ParameterError, match="experiment name"):
        templater.render(bad, engine)
    with pytest.raises(P.ParameterError, match="restart_file"):
        templater.render(p, engine, restart_file=f"restart/{name}", restart_step=1)
    with pytest.raises(P.ParameterError, match="plain word"):
        templater.render(dataclasses.replace(p, values={**p.values, "tangential": name}), engine)


def test_every_template_renders_without_engine_escapes():
    """No generated deck runs shell/include/python, and every deck names its experiment."""
    for name in P.list_experiments():
        for engine in ENGINES:
            text = templater.render(P.resolve(name, engine=engine), engine)
            first = text.splitlines()[0]
            assert first.startswith("# granflow deck: experiment ") and name in first
            for line in text.splitlines():
                assert line.split()[:1] not in (["shell"], ["include"], ["python"]), line


@pytest.mark.parametrize("engine", ENGINE_PARAMS)
def test_hostile_names_never_run_on_the_engines(tmp_path, engine, monkeypatch):
    """End to end on the engine: a run made with every hostile name tried on every path
    (experiment file, restart file) runs no command."""
    monkeypatch.chdir(tmp_path)
    for i, name in enumerate(HOSTILE_FILES):
        toml = tmp_path / f"{name}.toml"
        toml.write_bytes((P.EXPERIMENTS_DIR / "binary-collision.toml").read_bytes())
        r = granflow("new", str(toml), "-o", f"r{i}", "--engine", engine)
        assert r.returncode == 2
    run_dir = templater.write_run_dir(P.resolve("binary-collision", {"restart_every": 50},
                                                engine=engine), engine, tmp_path / "ok")
    runner.run(run_dir, progress=False)
    (run_dir / "run.json").unlink()  # pretend it was killed, then plant a hostile restart
    restart = next((run_dir / "restart").glob(f"restart.*.{engine}"))
    hostile = run_dir / "restart" / f"restart.999999.x\nshell touch PWNED\n.{engine}"
    hostile.write_bytes(restart.read_bytes())
    granflow("run", "-q", "--resume", str(run_dir))
    assert not (tmp_path / "PWNED").exists() and not (run_dir / "PWNED").exists()


# --- the run directory ---------------------------------------------------------------------

def _p():
    return P.resolve("binary-collision")


def test_new_into_the_current_empty_directory(tmp_path, monkeypatch):
    monkeypatch.chdir(tmp_path)
    r = granflow("new", "binary-collision", "-o", ".")
    assert r.returncode == 0, r.stderr
    assert (tmp_path / "params.json").is_file() and (tmp_path / "in.lammps").is_file()
    assert not [p for p in tmp_path.iterdir() if p.name.startswith(".")]


def test_force_never_replaces_a_directory_above_or_not_a_run(tmp_path, monkeypatch):
    inner = tmp_path / "work"
    inner.mkdir()
    (tmp_path / "thesis.tex").write_text("mine")
    monkeypatch.chdir(inner)
    r = granflow("new", "binary-collision", "-o", "..", "--force")
    assert r.returncode == 2 and "current directory or one above" in r.stderr
    assert (tmp_path / "thesis.tex").read_text() == "mine"
    mine = tmp_path / "mine"
    mine.mkdir()
    (mine / "notes.txt").write_text("keep")
    r = granflow("new", "binary-collision", "-o", str(mine), "--force")
    assert r.returncode == 2 and "not a granflow run directory" in r.stderr
    assert (mine / "notes.txt").read_text() == "keep"


def test_force_replaces_a_run_directory_but_not_through_a_symlink(tmp_path):
    real = templater.write_run_dir(_p(), "lammps", tmp_path / "real")
    link = tmp_path / "L"
    link.symlink_to(real)
    with pytest.raises(FileExistsError, match="symbolic link"):
        templater.write_run_dir(_p(), "lammps", link, force=True)
    assert link.is_symlink() and not list(tmp_path.glob(".L*")) and not list(tmp_path.glob(".real*"))
    r = granflow("new", "binary-collision", "-o", str(link), "--force")
    assert r.returncode == 2 and "symbolic link" in r.stderr
    templater.write_run_dir(P.resolve("binary-collision", {"v0": 0.25}), "lammps", real, force=True)
    assert json.loads((real / "params.json").read_text())["values"]["v0"] == 0.25
    assert not [p for p in tmp_path.iterdir() if p.name.startswith(".")]


@pytest.mark.engine
def test_run_directory_follows_the_umask(tmp_path):
    old = os.umask(0o002)
    try:
        run_dir = templater.write_run_dir(_p(), "lammps", tmp_path / "r")
        runner.run(run_dir, progress=False)
    finally:
        os.umask(old)
    assert run_dir.stat().st_mode & 0o777 == 0o775
    for name in ("params.json", "in.lammps", "experiment.toml", "run.json"):
        assert (run_dir / name).stat().st_mode & 0o777 == 0o664, name


def test_params_json_records_the_deck_and_the_experiment_file(tmp_path):
    run_dir = templater.write_run_dir(_p(), "lammps", tmp_path / "r")
    rec = RunDir(run_dir).params()
    deck = (run_dir / "in.lammps").read_bytes()
    assert rec["deck_sha256"] == hashlib.sha256(deck).hexdigest()
    assert (run_dir / rec["experiment_file"]).read_bytes() == \
        (P.EXPERIMENTS_DIR / "binary-collision.toml").read_bytes()


@pytest.mark.parametrize("engine", ENGINE_PARAMS)
def test_a_lost_grain_stops_the_run(tmp_path, engine):
    """Two grains that rebound for long enough leave the closed box: the engine stops on the
    lost grain (thermo_modify lost error) and the run is reported failed, naming it."""
    p = P.resolve("binary-collision", {"v0": 20.0, "dt": "tc/50", "t_end": 0.05}, engine=engine)
    run_dir = templater.write_run_dir(p, engine, tmp_path / "r")
    with pytest.raises(runner.RunError, match="(?i)lost atoms"):
        runner.run(run_dir, progress=False)
    assert json.loads((run_dir / "run.json").read_text())["state"] == "failed"


def test_only_the_open_channel_tolerates_leaving_grains():
    """lost ignore/warn appears only where grains leave on purpose, with the reason beside it."""
    for name in P.list_experiments():
        for engine in ENGINES:
            text = templater.render(P.resolve(name, engine=engine), engine)
            for i, line in enumerate(lines := text.splitlines()):
                if line.startswith("thermo_modify") and " lost " in line and "lost error" not in line:
                    assert name == "ssh-open", (name, engine, line)
                    assert "on purpose" in "\n".join(lines[max(0, i - 6):i]), (name, engine)
