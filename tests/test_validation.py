"""`granflow validate` on the real engines: e_n and t_c within 1 %, c within 2 % (§2.3.1)."""

from __future__ import annotations

import json

import pytest

from conftest import granflow, needs_liggghts

CHECK_NAMES = {"restitution", "contact-time", "wall-restitution", "wall-contact-time",
               "sound-speed", "sound-speed-v0x10", "sound-speed-undamped"}


def _validate(*args: str) -> dict:
    r = granflow("validate", "--engine", "both", "--json", *args)
    out = json.loads(r.stdout)
    assert r.returncode == (0 if all(c["ok"] for c in out["checks"]) else 1), r.stderr
    return out


def _assert_all_within_tolerance(out: dict) -> None:
    checks = out["checks"]
    assert {c["name"] for c in checks} == CHECK_NAMES
    assert {c["engine"] for c in checks} == {"lammps", "liggghts"}
    for c in checks:
        assert set(c) == {"name", "engine", "measured", "expected", "rel_error", "tolerance", "ok"}
        tol = 0.02 if c["name"].startswith("sound") else 0.01
        assert c["tolerance"] == tol
        assert abs(c["measured"] / c["expected"] - 1) <= tol, c
        assert c["ok"]


@pytest.mark.engine
@pytest.mark.slow  # ~10 s: every check on both engines
@needs_liggghts
@pytest.mark.liggghts
def test_validate_thesis_parameters_both_engines():
    out = _validate()
    _assert_all_within_tolerance(out)
    by = {(c["name"], c["engine"]): c["measured"] for c in out["checks"]}
    # The two engines integrate the same model: their measurements agree far inside tolerance.
    for name in CHECK_NAMES:
        assert by[(name, "lammps")] == pytest.approx(by[(name, "liggghts")], rel=1e-6)


@pytest.mark.engine
@pytest.mark.slow  # ~10 s: every check on both engines
@needs_liggghts
@pytest.mark.liggghts
def test_validate_other_parameter_set_both_engines():
    """d = 2 mm, k_n = 1e5 N/m, ρ = 2500 kg/m³, e_n = 0.7."""
    out = _validate("--set", "d=0.002", "--set", "kn=1e5", "--set", "density=2500",
                    "--set", "e_n=0.7")
    _assert_all_within_tolerance(out)
    expected_c = 0.002 * (1e5 / (2500 * 3.141592653589793 * 0.002**3 / 6)) ** 0.5
    assert [c["expected"] for c in out["checks"] if c["name"] == "sound-speed"][0] == pytest.approx(expected_c)


@pytest.mark.engine
def test_validate_table_on_lammps():
    r = granflow("validate", "collision", "--engine", "lammps")
    assert r.returncode == 0, r.stderr
    assert "2 passed, 0 failed" in r.stdout and "restitution" in r.stdout


def test_overdamped_is_rejected_not_measured():
    r = granflow("validate", "sound-speed", "--set", "gamma_n=4")
    assert r.returncode == 2
    assert "overdamped" in r.stderr and "no wave" in r.stderr
    assert r.stdout == ""


def test_validate_unknown_key_and_check():
    r = granflow("validate", "--set", "W=5d")
    assert r.returncode == 2 and "unknown key 'W'" in r.stderr
    r = granflow("validate", "sound")
    assert r.returncode == 2 and "unknown check 'sound'" in r.stderr
