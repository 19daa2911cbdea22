"""The fast LAMMPS deck (``pair_style gran/hooke``) against the general one (``granular``).

For grains of one mass with the regularized Coulomb law the templater emits gran/hooke with
the damping converted per unit effective mass (decks/tuning.py). These tests run both
styles on the real engine and check that they integrate the same equations:

- to round-off where the two codes compute the same law (rotation blocked: the torque
  lever arm, the one place where they differ, R in gran/hooke and R − δ/2 in granular,
  plays no part);
- head-on collisions give identical e_n and t_c, within 1 % of the analytic values.
"""

from __future__ import annotations

import math
import re
from pathlib import Path

import numpy as np
import pytest

from granflow.core.rundir import RunDir
from granflow import runner
from granflow.decks import params as P
from granflow.decks import templater, tuning
from granflow.postproc.dump import iter_frames
from granflow.validation import checks


def _deck(experiment: str, overrides: dict, engine: str = "lammps") -> str:
    return templater.render(P.resolve(experiment, overrides, engine=engine), engine)


# --------------------------------------------------------------------------------------
# which style, and its numbers (no engine)
# --------------------------------------------------------------------------------------


@pytest.mark.parametrize("experiment, overrides, style", [
    ("bench-box", {}, "gran/hooke"),
    ("ssh-periodic", {}, "gran/hooke"),
    ("binary-collision", {}, "gran/hooke"),
    ("ssh-periodic", {"pair_fast": False}, "granular"),
    # Cundall spring: gran/hooke/history is not the same law (classic history update).
    ("ssh-periodic", {"tangential": "spring", "gamma_t": 0.01}, "granular"),
    # polydisperse: m_eff differs between pairs, an absolute γ has no per-m_eff form.
    ("supported-periodic", {}, "granular"),
    ("supported-periodic", {"polydispersity": 0.0}, "gran/hooke"),
])
def test_style_choice_and_record(tmp_path, experiment, overrides, style):
    p = P.resolve(experiment, overrides, engine="lammps")
    out = templater.write_run_dir(p, "lammps", tmp_path / "run")
    deck = (out / "in.lammps").read_text()
    assert RunDir(out).params()["derived"]["lammps_pair_style"] == style
    assert re.search(rf"^pair_style\s+{re.escape(style)}\b", deck, re.M)
    walls = re.findall(r"^fix\s+\S+\s+\S+\s+wall/gran\s+(\S+)", deck, re.M)
    assert set(walls) <= {"hooke" if style == "gran/hooke" else "granular"}


def test_gran_hooke_damping_is_per_unit_effective_mass():
    """γ' = γ/m_eff: m_eff = m/2 for a pair of equal grains, m on a wall (thesis γ absolute)."""
    p = P.resolve("ssh-periodic", {}, engine="lammps")
    m, g_n, g_t, kn = p["m"], p["gamma_n"], p["gamma_t"], p["kn"]
    deck = templater.render(p, "lammps")
    pair = re.search(r"^pair_style\s+gran/hooke\s+(.*)$", deck, re.M).group(1).split()
    assert [float(x) for x in pair] == pytest.approx(
        [kn, 2 / 7 * kn, g_n / (m / 2), g_t / (m / 2), p["mu"], 1], rel=1e-15)
    wall = re.search(r"^fix\s+side_lo\s+\S+\s+wall/gran\s+hooke\s+(.*?)\s+zplane", deck, re.M)
    assert [float(x) for x in wall.group(1).split()] == pytest.approx(
        [kn, 2 / 7 * kn, g_n / m, g_t / m, p["mu_wall"], 1], rel=1e-15)
    # What LAMMPS multiplies back: m_eff·γ' = γ to an ulp or two.
    assert tuning.per_unit_mass(g_n, m, m) * (m * m / (m + m)) == pytest.approx(g_n, rel=4e-16)


def test_domain_split_never_cuts_the_flow_depth():
    """processors: '1' on the depth axis (and on z in 2D), '*' where the load is even."""
    assert tuning.processors_grid("z") == "* * 1"  # bench-box: depth z, walls in y
    assert tuning.processors_grid("y") == "* 1 *"  # SSH cells: depth y, walls in z
    assert tuning.processors_grid("y", 2) == "* 1 1"
    with pytest.raises(ValueError, match="depth_axis"):
        tuning.processors_grid("w")
    for engine in ("lammps", "liggghts"):
        bench = _deck("bench-box", {}, engine)
        ssh = _deck("ssh-periodic", {}, engine)
        assert re.search(r"^processors\s+\* \* 1$", bench, re.M)
        assert re.search(r"^processors\s+\* 1 \*$", ssh, re.M)
        d = P.resolve("ssh-periodic", {}).values["d"]
        skin = float(re.search(r"^neighbor\s+(\S+) bin$", ssh, re.M).group(1))
        assert skin == pytest.approx(tuning.SKIN_D * d, rel=1e-15)


def test_liggghts_deck_does_not_change_with_pair_fast():
    assert _deck("ssh-periodic", {"pair_fast": True}, "liggghts") == \
        _deck("ssh-periodic", {"pair_fast": False}, "liggghts")


# --------------------------------------------------------------------------------------
# the same trajectories (real LAMMPS runs)
# --------------------------------------------------------------------------------------

#: A 300-grain periodic SSH cell, k_n softened to 4000 N/m (dt = t_c/50 = 9.3 µs): the
#: lattice falls onto the base after ~4000 steps; the run goes 2500 steps further.
CELL = {"kn": 4000.0, "e_n": 0.4, "N": 300, "t_end": 0.06, "dump_every": 50, "rotation": False}


def _frames(tmp_path: Path, tag: str, overrides: dict) -> list:
    """Run ssh-periodic and return its frames, sorted by id, positions at full precision."""
    p = P.resolve("ssh-periodic", overrides, engine="lammps")
    run_dir = templater.write_run_dir(p, "lammps", tmp_path / tag)
    dump = run_dir / RunDir(run_dir).params()["run"]["dump_file"]
    if dump.suffix != ".bin":  # a text dump writes %g (6 digits); round-off needs all 17
        deck = run_dir / "in.lammps"
        deck.write_text(re.sub(r"^(dump\s+atoms .*\n)", r"\1dump_modify     atoms format float %.17e\n",
                               deck.read_text(), count=1, flags=re.M))
    runner.run(run_dir, progress=False)
    return list(iter_frames(dump, sort_by_id=True))


def _rel_velocity_diff(a, b) -> float:
    """max over grains and components of |v_a − v_b| / max |v_a| (0 while all are at rest)."""
    dv = max(float(np.abs(a[c] - b[c]).max()) for c in ("vx", "vy", "vz"))
    scale = max(float(np.abs(a[c]).max()) for c in ("vx", "vy", "vz"))
    return dv / scale if scale > 0 else dv


@pytest.mark.engine
@pytest.mark.parametrize("base", ["rough", "smooth"])
def test_fast_and_general_give_the_same_trajectories(tmp_path, base):
    """gran/hooke and granular agree to round-off on a cell with grain, base and wall contacts.

    The tolerance: a dense granular packing is chaotic, so any difference, even in the last
    bit, grows by orders of magnitude within a few hundred steps once grains collide. The
    yardstick is therefore a control run of the general style with k_n changed by ONE ulp
    (relative 1.1e-16): at every frame, while that control is still below 1e-6 (not yet
    saturated), the fast–general difference must stay within CHAOS_FACTOR of it. Measured
    here: the ratio stays below 35 (rough and smooth base); with rotation ON it is
    1e11–1e12 from the first contact on: that is the torque lever arm, R in gran/hooke and
    R − δ/2 in granular, a relative δ/d ≈ 5e-3 in these impacts. So a change of the law
    fails by far, and the ulp-level differences of the two codes' arithmetic (order of
    operations, γ/m_eff·m_eff = γ ± 2 ulp) pass.
    """
    over = {**CELL, "base": base}
    gen = _frames(tmp_path, "granular", {**over, "pair_fast": False})
    fast = _frames(tmp_path, "gran-hooke", {**over, "pair_fast": True})
    ctrl = _frames(tmp_path, "granular-kn-ulp",
                   {**over, "pair_fast": False, "kn": math.nextafter(CELL["kn"], math.inf)})
    assert len(gen) == len(fast) == len(ctrl) > 50
    d = P.resolve("ssh-periodic", over).values["d"]
    compared = 0
    for a, b, c in zip(gen, fast, ctrl):
        assert a.timestep == b.timestep == c.timestep
        assert np.array_equal(a["id"], b["id"])
        d_fast, d_ctrl = _rel_velocity_diff(a, b), _rel_velocity_diff(a, c)
        if d_ctrl > 1e-6:
            break  # the control has saturated: chaos, no longer a yardstick
        assert d_fast <= CHAOS_FACTOR * d_ctrl + 1e-15, (a.timestep, d_fast, d_ctrl)
        # Positions move by v·dt per step, so their difference (in d) is far smaller still.
        pos = max(float(np.abs(a[k] - b[k]).max()) for k in "xyz") / d
        assert pos <= CHAOS_FACTOR * d_ctrl + 1e-15, (a.timestep, pos)
        compared += a["c_nc"].sum() > 0
    # The comparison covered frames with contacts (grains on the base; the smooth base is
    # a wall/gran fix, the rough one non-integrated grains of the same mass).
    assert compared >= 3


#: How far beyond a one-ulp control the fast–general difference may go (see above).
CHAOS_FACTOR = 1e3


@pytest.mark.engine
@pytest.mark.parametrize("partner", ["grain", "wall"])
def test_binary_collision_same_with_both_styles(tmp_path, partner):
    """Head-on (no torque): e_n and t_c identical in both styles and within 1 % of §2.2.6."""
    out = {}
    for fast in (True, False):
        p = P.resolve("binary-collision", {"partner": partner, "pair_fast": fast}, engine="lammps")
        assert p.derived["lammps_pair_style"] == ("gran/hooke" if fast else "granular")
        run_dir = templater.write_run_dir(p, "lammps", tmp_path / f"{partner}-{fast}")
        runner.run(run_dir, progress=False)
        col, tc_expected, en_expected = checks.collision_of_run(run_dir)
        out[fast] = (col.t_c, col.e_n)
        # 1 %: the validation tolerance (validation/README.md) at the checks' dt = t_c/1000.
        assert col.e_n == pytest.approx(en_expected, rel=checks.TOL_COLLISION)
        assert col.t_c == pytest.approx(tc_expected, rel=checks.TOL_COLLISION)
    # Same law, only the arithmetic differs: agreement far below the integrator's error.
    assert out[True] == pytest.approx(out[False], rel=1e-9)
