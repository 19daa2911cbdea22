"""Parameter files: every bad value is refused with one clear line, before any engine runs."""

from __future__ import annotations

import json
import math

import pytest

from granflow.decks import contact
from granflow.decks import params as P
from granflow.decks import templater

from conftest import granflow


def test_thesis_derived_quantities():
    """§5.2 grains: t_c = 1.463e-4 s and e_n = 0.40 for k_n = 4e4 N/m, γ_n = 1 kg/s, m = 0.16 g."""
    p = P.resolve("binary-collision")
    d = p.derived
    assert d["m_eff"] == pytest.approx(8e-5)
    assert d["t_c"] == pytest.approx(math.pi / math.sqrt(4e4 / 8e-5 - (1 / 1.6e-4) ** 2), rel=1e-12)
    assert d["t_c"] == pytest.approx(1.463e-4, rel=1e-3)
    assert d["e_n"] == pytest.approx(0.4007, abs=1e-4)
    assert d["sound_speed"] == pytest.approx(0.008 * math.sqrt(4e4 / 1.6e-4))
    assert d["deformation_d"] == pytest.approx(1.6e-4 * 9.81 / 4e4 / 0.008)
    assert d["dt_over_tc"] == pytest.approx(1e-3)
    assert d["kt"] == pytest.approx(2 / 7 * 4e4)


def test_default_dt_is_tc_over_50():
    exp = P.load_experiment("binary-collision")
    defaults = {k: v for k, v in exp.defaults.items() if k != "dt"}
    p = P.resolve(P.Experiment(**{**exp.__dict__, "defaults": defaults}))
    assert p.derived["dt"] == pytest.approx(p.derived["t_c"] / 50)


def test_en_sets_gamma_n_and_round_trips():
    p = P.resolve("binary-collision", {"d": "0.002", "kn": 1e5, "density": 2500, "e_n": 0.7})
    assert p.derived["m"] == pytest.approx(2500 * math.pi * 0.002**3 / 6)
    assert p.derived["e_n"] == pytest.approx(0.7, rel=1e-12)
    g = contact.damping_for_restitution(1e5, 0.7, p.derived["m_eff"])
    assert p.derived["gamma_n"] == pytest.approx(g)


def test_lengths_in_diameters_and_dt_as_fraction():
    assert P._convert("W", "5d", 0.008, {}) == pytest.approx(0.04)
    p = P.resolve("binary-collision", {"dt": "tc/200"})
    assert p.derived["dt"] == pytest.approx(p.derived["t_c"] / 200)


@pytest.mark.parametrize("overrides, message", [
    ({"kn": -5}, "kn = -5 N/m: kn must be > 0"),
    ({"kn": 0}, "kn must be > 0"),
    ({"dt": 3.1e-5}, "dt = 3.1e-05 s exceeds t_c/10 = 1.46e-05 s"),
    ({"mu": -0.1}, "mu = -0.1: mu must be >= 0"),
    ({"mu_wall": -1}, "mu_wall must be >= 0"),
    ({"foo": 1}, "unknown key 'foo' for experiment binary-collision"),
    ({"gamma_n": 5.0}, "gamma_n = 5 kg/s makes the contact overdamped"),
    ({"e_n": 1.5}, "e_n must be <= 1"),
    ({"e_n": 0.7, "gamma_n": 1.0}, "gamma_n and e_n both given"),
    ({"d": "abc"}, "d = 'abc': must be a number"),
    ({"partner": "floor"}, "partner = 'floor': must be one of grain, wall"),
    ({"tangential": "spring"}, "gamma_t·dt/m_t = 32 exceeds the explicit limit 2"),
    ({"gamma_n": 0.0}, "gamma_t > 0 needs gamma_n > 0"),
    ({"dt": "tc/0"}, "the divisor of tc must be > 0"),
])
def test_bad_values_are_refused_with_the_rule(overrides, message):
    with pytest.raises(P.ParameterError) as exc:
        P.resolve("binary-collision", overrides)
    assert message in str(exc.value)
    assert "\n" not in str(exc.value)


def test_width_below_one_grain():
    with pytest.raises(P.ParameterError, match=r"W = 0.5d = 0.5d is below one grain diameter"):
        P.resolve("bench-box", {"W": "0.5d"})


def test_newton_column_needs_30_grains():
    with pytest.raises(P.ParameterError, match="N must be >= 30 here"):
        P.resolve("newton-column", {"N": 10})


def test_unknown_experiment():
    with pytest.raises(P.ParameterError, match="unknown experiment 'nope'; known: .*binary-collision"):
        P.load_experiment("nope")


def test_override_of_density_replaces_default_mass():
    p = P.resolve("binary-collision", {"density": 2500})
    assert "m" not in p.values and p.derived["m"] == pytest.approx(2500 * math.pi * 0.008**3 / 6)


def test_liggghts_allows_gamma_t_without_gamma_n():
    p = P.resolve("binary-collision", {"gamma_n": 0.0}, engine="liggghts")
    assert p.derived["e_n"] == 1.0


@pytest.mark.parametrize("args, message", [
    (["--set", "kn=-5"], "kn must be > 0"),
    (["--set", "W=1"], "unknown key 'W'"),
    (["--set", "gamma_n=10"], "overdamped"),
    (["--set", "dt=1e-3"], "exceeds t_c/10"),
])
def test_cli_new_refuses_bad_input_and_leaves_nothing(tmp_path, args, message):
    out = tmp_path / "run"
    r = granflow("new", "binary-collision", "-o", str(out), *args)
    assert r.returncode == 2
    assert message in r.stderr and r.stderr.count("\n") == 1
    assert not out.exists() and list(tmp_path.iterdir()) == []


def test_cli_new_unknown_experiment(tmp_path):
    r = granflow("new", "ssh-nowhere", "-o", str(tmp_path / "x"))
    assert r.returncode == 2 and "unknown experiment 'ssh-nowhere'" in r.stderr
    assert list(tmp_path.iterdir()) == []


def test_new_writes_params_and_deck_only_and_refuses_overwrite(tmp_path):
    out = tmp_path / "run"
    r = granflow("new", "binary-collision", "-o", str(out), "--engine", "liggghts", "--set", "mu=0.3")
    assert r.returncode == 0, r.stderr
    assert sorted(f.name for f in out.iterdir()) == ["experiment.toml", "in.liggghts", "params.json"]
    rec = json.loads((out / "params.json").read_text())
    assert rec["values"]["mu"] == 0.3 and rec["engine"] == "liggghts"
    assert rec["derived"]["t_c"] > 0 and rec["units"]["kn"] == "N/m"
    (out / "notes.txt").write_text("mine")
    r = granflow("new", "binary-collision", "-o", str(out))
    assert r.returncode == 2 and "not empty" in r.stderr
    assert (out / "notes.txt").read_text() == "mine"
    r = granflow("new", "binary-collision", "-o", str(out), "--force")
    assert r.returncode == 0 and not (out / "notes.txt").exists()


def test_both_engines_get_identical_numbers():
    """The same parameter file yields the same coefficients in both decks."""
    # pair_fast = false: LAMMPS's general granular style takes the absolute damping as is.
    p = P.resolve("binary-collision", {"partner": "wall", "mu_wall": 0.3, "pair_fast": False})
    lmp, lig = templater.render(p, "lammps"), templater.render(p, "liggghts")
    assert "pair_coeff      * * hooke 40000.0 1.0 tangential linear_nohistory 5000.0 0.8 damping velocity" in lmp
    assert "wall/gran granular hooke 40000.0 1.0 tangential linear_nohistory 5000.0 0.3 damping velocity xplane" in lmp
    # The fast style (default, equal grains): damping per unit effective mass, m_eff = m/2
    # for a grain pair (m = 0.16 g: 1/0.8e-4 = 12 500 1/s) and m for the wall (6250 1/s).
    fast = templater.render(P.resolve("binary-collision", {"partner": "wall", "mu_wall": 0.3}), "lammps")
    assert "pair_style      gran/hooke 40000.0 11428.571428571428 12499.999999999998 " in fast
    assert "wall/gran hooke 40000.0 11428.571428571428 6249.999999999999 31249999.999999996 0.3 1 xplane" in fast
    assert "gamman_abs peratomtypepair 2 1.0 1.0 1.0 1.0" in lig
    assert "coefficientFriction peratomtypepair 2 0.8 0.3 0.3 0.3" in lig
    assert "absolute_damping on" in lig
    assert f"timestep        {p.derived['dt']!r}" in lmp and f"timestep        {p.derived['dt']!r}" in lig
