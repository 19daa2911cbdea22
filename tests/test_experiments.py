"""The experiment registry: every experiment has one entry, and every piece an entry names
exists where the convention says (granflow/experiments.py)."""

from __future__ import annotations

import json
import re
from pathlib import Path

from granflow import analyzers, run_checks
from granflow.decks import params as P
from granflow.decks import recipes
from granflow.experiments import UNITS, unit

from conftest import granflow

ROOT = Path(__file__).resolve().parents[1]


def test_every_parameter_file_has_one_entry_and_back():
    assert set(P.list_experiments()) == set(UNITS)


def test_each_analysis_module_carries_the_experiment_name():
    for u in UNITS.values():
        if u.has_analysis:
            mod = u.analysis()
            assert mod.__name__ == f"granflow.postproc.{u.name.replace('-', '_')}"
            for fn in ("analyze_run", "write_analysis", "summary"):
                assert callable(getattr(mod, fn)), (u.name, fn)


def test_recipes_templates_checks_and_campaign_tables_name_registered_experiments():
    for u in UNITS.values():
        assert u.experiment().recipe in recipes.RECIPES, u.name
        assert set(u.engines()) == {"lammps", "liggghts"}, u.name
    for table in (run_checks.CHECKS, analyzers.ANALYZERS, analyzers.CAMPAIGN_FITS):
        assert set(table) <= set(UNITS), set(table) - set(UNITS)


def test_make_targets_exist():
    targets = set(re.findall(r"^([a-z][a-z-]*):", (ROOT / "Makefile").read_text(), re.M))
    for u in UNITS.values():
        if u.make_target:
            assert u.make_target in targets, u.name


def test_an_unregistered_experiment_runs_but_has_no_analysis():
    u = unit("my-own")
    assert not u.has_analysis and u.report is None


def test_experiments_command_lists_what_each_has():
    r = granflow("experiments", "--json")
    assert r.returncode == 0, r.stderr
    rows = {row["name"]: row for row in json.loads(r.stdout)}
    assert set(rows) == set(UNITS)
    assert "analyze" in rows["ssh-open"]["has"] and "checks" in rows["ssh-open"]["has"]
    assert rows["binary-collision"]["role"] == "validation"


def test_dump_columns_are_written_once_for_both_engines():
    """Each template's dump line is the recipe table's columns, the side-wall force columns
    being the engine's own (the same object the analyses decode them with)."""
    from granflow.decks import templater
    from granflow.engines import engine

    for name in P.list_experiments():
        for eng in ("lammps", "liggghts"):
            p = P.resolve(name, engine=eng)
            deck = templater.render(p, eng)
            (line,) = [ln for ln in deck.splitlines() if ln.startswith("dump            atoms")]
            columns = templater.dump_columns(p.experiment.template, eng, p.values)
            assert line.split()[6:] == columns, (name, eng)
            for col in recipes.DUMP_COLUMNS[p.experiment.template]:
                if isinstance(col, tuple):
                    assert set(engine(eng).wall_force_columns(col[1])) <= set(columns)


def test_both_engines_macro_libraries_share_names_and_signatures():
    """An experiment's two templates call the same macros with the same arguments
    (decks/templates/<engine>/_contact.j2); only the engine syntax inside differs."""
    shared = ("pair", "plane_wall")
    sigs = {}
    for eng in ("lammps", "liggghts"):
        text = (ROOT / "decks" / "templates" / eng / "_contact.j2").read_text()
        sigs[eng] = dict(re.findall(r"\{% macro (\w+)\(([^)]*)\)", text))
        assert set(shared) <= set(sigs[eng]), eng
    for name in shared:
        assert sigs["lammps"][name] == sigs["liggghts"][name], name
    for name in P.list_experiments():
        calls = {}
        template = P.load_experiment(name).template
        for eng in ("lammps", "liggghts"):
            text = (ROOT / "decks" / "templates" / eng / f"{template}.in.j2").read_text()
            calls[eng] = re.findall(r"contact\.plane_wall\(([^)]*(?:\([^)]*\))?[^)]*)\)", text)
        # bench_box: LAMMPS bounds both side walls with one fix; ssh_open: LIGGGHTS loads the
        # open channel's walls as STL meshes (wall_meshes/), LAMMPS has the same planes
        if template not in ("bench_box", "ssh_open"):
            assert calls["lammps"] == calls["liggghts"], (name, calls)
