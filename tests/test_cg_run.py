"""Coarse graining of whole runs and dump pairs (postproc/cg.py, ``granflow cg``)."""

from __future__ import annotations

import io
import json
import warnings
from contextlib import redirect_stdout
from pathlib import Path

import numpy as np
import pytest

from granflow import cli, runner
from granflow.postproc import cg
from granflow.postproc.coarse_grain import Kernel

from conftest import ENGINE_PARAMS

D, M, G = 0.008, 1.6e-4, 9.81


def _write_column(tmp_path, n: int = 20, frames: int = 3):
    """A text atom dump and a LAMMPS-layout contact dump of a vertical stack of n grains on
    a fixed base grain (id 1000, not in the atom dump), forces exactly the weight above."""
    atoms, local = io.StringIO(), io.StringIO()
    for f in range(frames):
        atoms.write(f"ITEM: TIMESTEP\n{100 * f}\nITEM: NUMBER OF ATOMS\n{n}\nITEM: BOX BOUNDS pp ff pp\n"
                    f"0 {D}\n{-D} {(n + 2) * D}\n0 {D}\nITEM: ATOMS id type x y z vx vy vz radius\n")
        for k in range(n):
            atoms.write(f"{k + 1} 1 {D / 2} {(k + 0.5) * D!r} {D / 2} 0 0 0 {D / 2}\n")
        local.write(f"ITEM: TIMESTEP\n{100 * f}\nITEM: NUMBER OF ENTRIES\n{n}\nITEM: BOX BOUNDS pp ff pp\n"
                    f"0 {D}\n{-D} {(n + 2) * D}\n0 {D}\nITEM: ENTRIES c_contact_ids[1] c_contact_ids[2] "
                    + " ".join(f"c_contact_pair[{k}]" for k in range(1, 11)) + "\n")
        for k in range(n):  # contact below grain k: on k from k-1 (or the base), + (n - k) m g
            j = k if k else 1000
            local.write(f"{k + 1} {j} 0 {D!r} 0 0 {(n - k) * M * G!r} 0 0 0 0 0\n")
    (tmp_path / "atoms.dump").write_text(atoms.getvalue())
    (tmp_path / "contacts.dump").write_text(local.getvalue())
    return tmp_path / "atoms.dump", tmp_path / "contacts.dump"


def _column_setup(**kw):
    return cg.CGSetup(area=D * D, gravity=(0.0, -G, 0.0), d=D, rho_p=M / (np.pi * D**3 / 6),
                      kernel=Kernel("lucy", D / 2), mass=M, **kw)


def test_dump_pair_static_column(tmp_path):
    """Any atom + contact dump pair: the static stack's σ_yy closes the balance at the
    rounding of the text values (repr: 17 digits, so ~1e-15), mass is conserved exactly."""
    atoms, contacts = _write_column(tmp_path)
    r = cg.coarse_grain_dumps(atoms, contacts, engine="lammps", setup=_column_setup(), dt=1e-5)
    mb = r.record["momentum_balance"]
    assert mb["yy_rel_residual"] < 1e-12
    assert r.record["frames"] == 3 and r.record["mass_check"] == pytest.approx(1.0, abs=1e-13)
    # every block is the same frame: zero error bars
    assert np.nanmax(r.fields["sigma_yy_err"]) < 1e-9 * np.nanmax(r.fields["sigma_yy"])
    # the default balance range starts c above the lowest contact end (the base grain, y = -d/2)
    assert mb["y_from_m"] == pytest.approx(-D / 2 + r.record["cutoff_d"] * D)
    paths = cg.write_cg(r, tmp_path / "out", plots=False)
    assert {p.name for p in paths} == {"cg.csv", "cg.json", "cg_balance.csv"}
    head = (tmp_path / "out" / "cg.csv").read_text().splitlines()[0].split(",")
    assert "sigma_yy" in head and "sigma_yy_err" in head and "mu" in head and "I" in head


def test_dump_pair_cli_and_errors(tmp_path):
    atoms, contacts = _write_column(tmp_path, n=10, frames=2)
    buf = io.StringIO()
    with redirect_stdout(buf):
        rc = cli.main(["cg", "--atoms", str(atoms), "--contacts", str(contacts), "--engine", "lammps",
                       "--area", str(D * D), "--gravity", "0,-9.81,0", "--d", str(D), "--density", repr(M / (np.pi * D**3 / 6)),
                       "--dt", "1e-5", "-o", str(tmp_path / "o"), "--json", "--no-plots"])
    assert rc == 0
    out = json.loads(buf.getvalue())
    assert out["momentum_balance"]["yy_rel_residual"] < 1e-12  # masses from radius and ρ_p: the same m
    assert "sigma_yy" in out["fields"]
    # a missing option is one usage error (status 2), before any file is read
    assert cli.main(["cg", "--atoms", str(atoms), "--contacts", str(contacts)]) == 2
    with pytest.raises(ValueError, match="width"):
        cg.parse_length("half a grain", D)
    assert cg.parse_length("0.5d", D) == pytest.approx(D / 2)
    assert cg.parse_length("4mm", D) == pytest.approx(0.004)


# --- engines -------------------------------------------------------------------------------

#: ~200 grains at rest on the rough base (φ = 0), Cundall tangential spring so friction holds
#: them still (the contacts tests' packing); text dumps (the contact reader reads text).
STATIC = {"phi": 0.0, "N": 200, "L": "5d", "W": "5d", "kn": 4000.0, "tangential": "spring",
          "gamma_t": 0.0, "t_end": 1.0, "dump_dt": 0.5, "dump_format": "text", "contact_dump": True}


def _ssh_run(tmp_path_factory, tag: str, engine: str, values: dict) -> Path:
    run_dir = tmp_path_factory.mktemp(f"cg-{tag}-{engine}") / "run"
    return runner.ensure_run("ssh-periodic", values, engine, run_dir, progress=False)


@pytest.fixture(scope="module", params=ENGINE_PARAMS)
def static_run(request, tmp_path_factory):
    return _ssh_run(tmp_path_factory, "static", request.param, STATIC)


@pytest.mark.engine
def test_static_packing_sigma_yy_is_weight_above(static_run):
    """A packing at rest on each engine: σ_yy(y) = ∫_y^top (ρ g − b_y) dy' (the weight of
    the grains above less what the side walls' friction holds, b_y from the walls' forces).
    The residual is set by the text dump's 6 significant digits (5e-6 per value) and the
    packing's residual accelerations (E_c ~ 1e-16 J): measured ~1e-6; bound 1e-4."""
    r = cg.coarse_grain_run(static_run, window=(0.9, 1.1))  # the last frame (t = 1 s)
    mb = r.record["momentum_balance"]
    assert mb["yy_rel_residual"] < 1e-4
    assert r.record["mass_check"] == pytest.approx(1.0, abs=1e-12)
    f, bal = r.fields, r.balance
    # the side walls carry part of the weight (Janssen) but never more than all of it:
    # σ_yy at the bottom of the balance range lies between 30 % and 100 % of the weight above
    y0 = bal["y_m"][0]
    yc = f["y_m"]
    weight_above = G * np.sum(f["rho"][yc > y0]) * r.record["slab_m"]
    assert 0.3 * weight_above < bal["sigma_yy"][0] <= weight_above * 1.001
    # at rest: no kinetic stress to speak of, velocities ~0
    assert np.nanmax(np.abs(f["sigma_k_yy"])) < 1e-6 * np.nanmax(f["sigma_yy"])


@pytest.mark.engine
def test_cg_command_on_a_run(static_run):
    buf = io.StringIO()
    with redirect_stdout(buf):
        assert cli.main(["cg", str(static_run), "--window", "0.9:1.1", "--json", "--width", "0.4d"]) == 0
    out = json.loads(buf.getvalue())
    assert out["width_d"] == pytest.approx(0.4) and out["momentum_balance"]["yy_rel_residual"] < 1e-4
    assert (static_run / "analysis" / "cg.csv").is_file() and (static_run / "analysis" / "cg_balance.png").is_file()


@pytest.mark.engine
def test_yz_fields_hold_the_profiles_totals(static_run):
    """The (y, z) fields between the walls (``granflow cg --yz``) integrate to the same mass
    as the profile (both exact bin averages: 1e-12) and to the same Σ f_y b_y (exact for
    the 5-point branch quadrature too, each point's weights summing to 1; the kinetic
    stress, ~1e-6 of σ_yy at rest, differs between the two grids: bound 1e-5)."""
    one = cg.coarse_grain_run(static_run, window=(0.9, 1.1))
    yz = cg.coarse_grain_yz_run(static_run, window=(0.9, 1.1))
    cell, slab = yz.record["cell_d"] * D, one.record["slab_m"]
    rho_p, area = one.record["rho_p_kg_per_m3"], one.record["area_m2"]
    L = area / float(json.loads((static_run / "params.json").read_text())["values"]["W"])
    f1, f2 = one.fields, yz.fields
    assert np.nansum(f2["nu"]) * cell**2 * L == pytest.approx(np.nansum(f1["nu"]) * slab * area, rel=1e-12)
    assert np.nansum(f2["sigma_yy"]) * cell**2 * L == pytest.approx(np.nansum(f1["sigma_yy"]) * slab * area, rel=1e-5)
    buf = io.StringIO()
    with redirect_stdout(buf):
        assert cli.main(["cg", str(static_run), "--window", "0.9:1.1", "--yz", "--no-plots"]) == 0
    assert (static_run / "analysis" / "cg_yz.csv").is_file()


#: A small cell just tilted, with the thesis's regularized Coulomb law (γ_t = 5000 kg/s:
#: γ_t Δt / m_t ≫ 1, stuck contacts chatter): the contact dump's forces are evaluated at
#: end-of-step velocities, the step applied those at the half-step velocities.
CHATTER = {"phi": 30.0, "N": 300, "L": "5d", "W": "5d", "kn": 4000.0, "t_settle": 0.2, "t_end": 0.3,
           "dump_dt": 0.05, "contact_dump": True}


@pytest.fixture(scope="module", params=ENGINE_PARAMS)
def chatter_run(request, tmp_path_factory):
    return _ssh_run(tmp_path_factory, "chatter", request.param, CHATTER)


@pytest.mark.engine
def test_reevaluated_contact_forces_balance_every_grain(chatter_run):
    """Per grain, f_i (the atom dump: what the step applied) = Σ_j F_ij + m g + F_walls.
    With the dumped F_ij each grain is off by ~10 m g (measured 10.5-10.7 m g in a flowing
    2400-grain cell on both engines); with F_ij re-evaluated at the half-step velocities the
    balance is exact to the dump's precision (measured 1.6e-14 m g binary, 6e-10 m g text at
    16 digits; bound 1e-6). The dumped side's bound, 0.1 m g, is 10^5 times the other's."""
    with warnings.catch_warnings():
        warnings.simplefilter("error")  # no "unbalanced" warning once re-evaluated
        r = cg.coarse_grain_run(chatter_run, window=(0.0, 1.0))
    cf = r.record["contact_forces"]
    assert cf["source"] == ["applied: the run's contact law re-evaluated at the half-step velocities"]
    assert cf["grain_residual_used_mg"] < 1e-6
    assert cf["grain_residual_dumped_mg"] > 0.1
    assert cf["balanced"] is True
