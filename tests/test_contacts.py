"""Per-contact dumps (postproc/contacts.py) on both engines.

Reader tests run on small files in each engine's exact local-dump layout (lines copied from
real runs of the decks' ``contact_dump = true``); engine tests settle a ~200-grain static
packing (ssh-periodic at φ = 0, Cundall tangential spring so that friction holds it still)
and check what every column means: per-grain force balance, the branch vector against the
atom dump's positions, |branch| against the overlap, and the sign of the tangential force.
"""

from __future__ import annotations

import gzip
import json
import math

import numpy as np
import pytest

from granflow import runner
from granflow.decks import params as P
from granflow.decks import templater
from granflow.engines import engine as engine_named
from granflow.postproc.contacts import (ContactColumns, iter_contact_frames,
                                        liggghts_columns, run_contact_frames)
from granflow.postproc.dump import DumpError
from granflow.postproc.errors import AnalysisError

from conftest import ENGINE_PARAMS

# --- reader: each engine's layout, copied from real output -------------------------------

#: LAMMPS 22 Jul 2025 (ids, then pair/local dx dy dz fx fy fz p1 p2 p3 p4; a trailing space)
LAMMPS_TEXT = """\
ITEM: TIMESTEP
0
ITEM: NUMBER OF ENTRIES
0
ITEM: BOX BOUNDS pp ff ff
0.0000000000000000e+00 4.0000000000000001e-02
-8.0000000000000002e-03 4.4600000000000006e-01
0.0000000000000000e+00 4.0000000000000001e-02
ITEM: ENTRIES c_contact_ids[1] c_contact_ids[2] c_contact_pair[1] c_contact_pair[2] \
c_contact_pair[3] c_contact_pair[4] c_contact_pair[5] c_contact_pair[6] c_contact_pair[7] \
c_contact_pair[8] c_contact_pair[9] c_contact_pair[10]
ITEM: TIMESTEP
52636
ITEM: NUMBER OF ENTRIES
3
ITEM: BOX BOUNDS pp ff ff
0.0000000000000000e+00 4.0000000000000001e-02
-8.0000000000000002e-03 4.4600000000000006e-01
0.0000000000000000e+00 4.0000000000000001e-02
ITEM: ENTRIES c_contact_ids[1] c_contact_ids[2] c_contact_pair[1] c_contact_pair[2] \
c_contact_pair[3] c_contact_pair[4] c_contact_pair[5] c_contact_pair[6] c_contact_pair[7] \
c_contact_pair[8] c_contact_pair[9] c_contact_pair[10]
1 2 -0.00799212 0.000227942 -9.50854e-05 -0.0162521 0.000463522 -0.000193357 1.66496e-05 \
9.8401e-05 -0.00116354 0.00116781 
1 5 0.00137087 -0.00787884 -5.22734e-06 0.00190759 -0.0109636 -7.27394e-06 -0.00316792 \
-0.000551185 -1.93067e-05 0.00321557 
1 54 -0.003821 0.00363695 -0.00600876 -0.00804827 0.00766062 -0.0126564 -0.00119937 \
-0.00111209 8.95642e-05 0.00163807 
""".replace("\\\n", "")

#: LIGGGHTS 3.8 (pair/gran/local pos id force delta; a space after every value and name).
#: The second entry crosses the periodic x boundary (flag 1): x_i − x_j = 0.0321 − L.
LIGGGHTS_TEXT = """\
ITEM: TIMESTEP
52636
ITEM: NUMBER OF ENTRIES
2
ITEM: BOX BOUNDS pp ff ff
0 0.04
-0.008 0.446
0 0.04
ITEM: ENTRIES c_contact_pair[1] c_contact_pair[2] c_contact_pair[3] c_contact_pair[4] \
c_contact_pair[5] c_contact_pair[6] c_contact_pair[7] c_contact_pair[8] c_contact_pair[9] \
c_contact_pair[10] c_contact_pair[11] c_contact_pair[12] c_contact_pair[13] 
0.00653233 0.00778239 0.0040359 0.00783934 0.0156637 0.0039964 1 5 0 -0.00986924 -0.042802 \
0.00506367 1.09661e-05 
0.0358979 0.00788535 0.0360012 0.00389773 0.00785985 0.0360001 160 157 1 -0.000634977 \
0.000301068 -3.01488e-05 1.58984e-07 
""".replace("\\\n", "")


def _write(tmp_path, text, name="contacts.dump"):
    path = tmp_path / name
    path.write_text(text)
    return path


def test_lammps_layout(tmp_path):
    frames = list(iter_contact_frames(_write(tmp_path, LAMMPS_TEXT), engine="lammps"))
    assert [f.timestep for f in frames] == [0, 52636] and frames[0].n == 0
    f = frames[1]
    assert f.i.tolist() == [1, 1, 1] and f.j.tolist() == [2, 5, 54] and f.i.dtype == np.int64
    # total force = normal (fx fy fz) + tangential (p1 p2 p3)
    np.testing.assert_allclose(f.force[1], [0.00190759 - 0.00316792, -0.0109636 - 0.000551185,
                                            -7.27394e-06 - 1.93067e-05])
    np.testing.assert_allclose(f.branch[0], [-0.00799212, 0.000227942, -9.50854e-05])
    # the normal part is along the branch vector, repulsive (pushes i away from j)
    assert (f.normal_force() > 0).all()
    np.testing.assert_allclose(np.linalg.norm(f.tangential_force(), axis=1),
                               [0.00116781, 0.00321557, 0.00163807], rtol=2e-4)


def test_liggghts_layout_and_minimum_image(tmp_path):
    (f,) = iter_contact_frames(_write(tmp_path, LIGGGHTS_TEXT), engine="liggghts")
    assert f.i.tolist() == [1, 160] and f.j.tolist() == [5, 157]
    np.testing.assert_allclose(f.force[0], [-0.00986924, -0.042802, 0.00506367])
    # across the periodic boundary: 0.0358979 - 0.00389773 - 0.04
    np.testing.assert_allclose(f.branch[1], [0.0358979 - 0.00389773 - 0.04,
                                             0.00788535 - 0.00785985, 0.0360012 - 0.0360001])
    # |branch| = d - delta (d = 8 mm), to the 6 digits of %g positions (±5e-8 m each)
    np.testing.assert_allclose(np.linalg.norm(f.branch, axis=1), 0.008 - np.array(
        [1.09661e-05, 1.58984e-07]), atol=1e-7)


def test_liggghts_columns_follow_the_compute_order():
    c = liggghts_columns(("force", "id", "pos", "vel"))  # the compute's order, not this one
    assert (c.pos_i, c.pos_j, c.i, c.j, c.force, c.ncol) == (
        (0, 1, 2), (3, 4, 5), 12, 13, ((15, 16, 17),), 18)
    c = liggghts_columns(("pos", "id", "force_normal", "force_tangential"))
    assert c.force == ((9, 10, 11), (12, 13, 14))
    with pytest.raises(ValueError, match="pos and id"):
        liggghts_columns(("force",))
    with pytest.raises(ValueError, match="unknown"):
        liggghts_columns(("pos", "id", "force", "forces"))


def test_custom_layout(tmp_path):
    """Another deck's dump: ids and total force only from a pair/local with its own order."""
    text = LAMMPS_TEXT
    cols = ContactColumns(i=1, j=0, branch=(2, 3, 4), force=((5, 6, 7),), ncol=12)
    f = list(iter_contact_frames(_write(tmp_path, text), engine="lammps", columns=cols))[1]
    assert f.i.tolist() == [2, 5, 54]
    np.testing.assert_allclose(f.force[0], [-0.0162521, 0.000463522, -0.000193357])


def test_gzip_reads_the_same(tmp_path):
    path = tmp_path / "contacts.dump.gz"
    path.write_bytes(gzip.compress(LAMMPS_TEXT.encode()))
    plain = list(iter_contact_frames(_write(tmp_path, LAMMPS_TEXT), engine="lammps"))
    zipped = list(iter_contact_frames(path, engine="lammps"))
    assert [f.timestep for f in zipped] == [0, 52636]
    np.testing.assert_array_equal(zipped[1].force, plain[1].force)


# (what is damaged, the text, the 0-based frame and 1-based line named, the message part)
_LINES = LAMMPS_TEXT.splitlines(keepends=True)
_BAD = [
    ("cut in the entries", "".join(_LINES[:-1]), 1, 21, "ends after 2 of 3 entries"),
    ("cut in the header", "".join(_LINES[:14]), 1, 14, "ends inside the frame"),
    ("a value missing", "".join(_LINES[:-1]) + "1 54 -0.003821 0.00363695\n", 1, 21,
     "4 values, expected 12"),
    ("a word", "".join(_LINES[:-2]) + _LINES[-2].replace("0.00137087", "abc") + _LINES[-1],
     1, 20, "'abc' is not a number"),
    ("too few entries", "".join(_LINES[:-1]) + LAMMPS_TEXT, 1, 21, "holds 2 entries"),
    ("a nan", "".join(_LINES[:-1]) + _LINES[-1].replace("-0.003821", "nan"), 1, 21,
     "not finite"),
    ("a fractional id", "".join(_LINES[:-1]) + _LINES[-1].replace("1 54", "1 54.5", 1), 1,
     21, "ids must be positive integers"),
    ("a bad count", LAMMPS_TEXT.replace("3\nITEM: BOX", "three\nITEM: BOX"), 1, 13,
     "not an integer"),
    ("an atom dump", LAMMPS_TEXT.replace("NUMBER OF ENTRIES", "NUMBER OF ATOMS"), 0, 3,
     "an atom dump?"),
]


@pytest.mark.parametrize("what,text,frame,line,msg", _BAD, ids=[b[0] for b in _BAD])
def test_damaged_files_name_frame_and_line(tmp_path, what, text, frame, line, msg):
    path = _write(tmp_path, text)
    seen = []
    with pytest.raises(DumpError) as err:
        for f in iter_contact_frames(path, engine="lammps"):
            seen.append(f.timestep)
    assert (err.value.frame, err.value.line) == (frame, line), str(err.value)
    assert msg in str(err.value) and str(path) in str(err.value)
    assert len(seen) == frame  # the frames before the damaged one came first


def test_wrong_column_count_for_the_layout(tmp_path):
    with pytest.raises(DumpError, match="12 columns, the liggghts layout reads 13"):
        list(iter_contact_frames(_write(tmp_path, LAMMPS_TEXT), engine="liggghts"))


def test_cut_gzip_names_the_file(tmp_path):
    path = tmp_path / "contacts.dump.gz"
    path.write_bytes(gzip.compress(LAMMPS_TEXT.encode())[:-30])
    with pytest.raises(DumpError, match="contacts.dump.gz: frame"):
        list(iter_contact_frames(path, engine="lammps"))


def test_empty_and_bad_engine(tmp_path):
    with pytest.raises(DumpError, match="empty file"):
        list(iter_contact_frames(_write(tmp_path, ""), engine="lammps"))
    with pytest.raises(ValueError, match="engine = 'lamps'"):
        list(iter_contact_frames(_write(tmp_path, LAMMPS_TEXT), engine="lamps"))


# --- the contact_dump switch ------------------------------------------------------------

def test_contact_dump_off_leaves_the_decks_alone():
    """contact_dump = false renders what the decks rendered before the switch existed:
    no compute or dump beyond the atom dump. contact_dump = true adds the contact dump's
    block, the grains' force and torque as the atom dump's last columns, and full-precision
    formats; nothing else."""
    for eng in ("lammps", "liggghts"):
        off = templater.render(P.resolve("ssh-periodic", {}, engine=eng), eng)
        on = templater.render(P.resolve("ssh-periodic", {"contact_dump": True}, engine=eng),
                              eng)
        assert "contacts.dump" not in off and "local" not in off
        atoms = [ln for ln in off.splitlines() if ln.startswith("dump            atoms")]
        assert len(atoms) == 1
        # what the decks add is what the coarse graining's re-evaluation reads
        from granflow.postproc.applied_forces import FORCE_COLUMNS

        assert tuple(templater.CONTACT_DUMP_ATOM_COLUMNS) == FORCE_COLUMNS
        wide = atoms[0] + " " + " ".join(templater.CONTACT_DUMP_ATOM_COLUMNS)
        assert wide in on.splitlines()
        on_lines = [atoms[0] if ln == wide else ln for ln in on.splitlines()]
        added = [ln for ln in on_lines if ln not in off.splitlines()]
        assert all(ln.startswith(("#", "compute", "dump ", "dump_modify")) for ln in added), added
        assert [ln for ln in on_lines if ln in set(off.splitlines())] == off.splitlines()


# --- engines: a static packing -----------------------------------------------------------

#: ~200 grains at rest on the rough base (φ = 0). tangential = "spring" (Cundall): the
#: regularized Coulomb law creeps under any tangential load and never comes to rest.
#: k_n softened to 4000 N/m (t_c ≈ 1 ms, dt = t_c/50); 1 s simulated brings the kinetic
#: energy from ~1e-5 J to ~1e-16 J (measured, both engines), 3-7 s of wall time each.
STATIC = {"phi": 0.0, "N": 200, "L": "5d", "W": "5d", "kn": 4000.0, "tangential": "spring",
          "gamma_t": 0.0, "t_end": 1.0, "dump_dt": 0.5, "dump_format": "text",
          "contact_dump": True}


@pytest.fixture(scope="module", params=ENGINE_PARAMS)
def static(request, tmp_path_factory):
    eng = request.param
    run_dir = tmp_path_factory.mktemp(f"contacts-{eng}") / "static"
    runner.ensure_run("ssh-periodic", STATIC, eng, run_dir, progress=False)
    *_, (atoms, contacts) = run_contact_frames(run_dir)
    return eng, run_dir, atoms, contacts


def _per_grain(ids, idx, values):
    """Sum of ``values`` rows into the rows of the grains ``ids`` (by id ``idx``)."""
    out = np.zeros((int(max(ids.max(), idx.max())) + 1, 3))
    np.add.at(out, idx, values)
    return out[ids]


@pytest.mark.engine
def test_static_packing_force_balance(static):
    """Σ_j F_ij + F_walls + m g = m a ≈ 0 for every moving grain.

    Tolerance: |m a| of a grain vibrating with the packing's kinetic energy E at the contact
    frequency ω = √(k_n/m_eff) is at most m ω √(2E/m) (E: the whole packing's, an upper
    bound for one grain); the text dump rounds each force component to 6 digits (5e-6 of
    it), ≤ 12 contacts per grain. Three times their sum (a few 1e-3 m g here; the measured
    residual is ~1e-4 m g on both engines, ≈ 17 m g without the tangential part)."""
    eng, run_dir, atoms, c = static
    rec = json.loads((run_dir / "params.json").read_text())
    m, g, kn = rec["derived"]["m"], rec["values"]["g"], rec["values"]["kn"]
    ke = float(np.loadtxt(run_dir / "series.dat")[-1, 1])
    ids = atoms["id"].astype(np.int64)
    force = _per_grain(ids, c.i, c.force) - _per_grain(ids, c.j, c.force)  # j feels -F
    e = engine_named(eng)
    for wall in ("side_lo", "side_hi"):
        _, fw = e.wall_contacts(atoms, wall)
        force += np.c_[fw[0], fw[1], fw[2]]
    force[:, 1] -= m * g
    flow = atoms["type"] == 1
    omega = math.sqrt(kn / (m / 2))
    tol = 3 * (m * omega * math.sqrt(2 * ke / m) + 12 * 5e-6 * np.abs(c.force).max())
    assert ke < 1e-12, "the packing has not come to rest"
    assert np.abs(force[flow]).max() < tol, (np.abs(force[flow]).max() / (m * g), tol / (m * g))
    # the fixed base grains are atoms of the contact dump too (they carry the packing)
    base = ~np.isin(c.j, ids) | ~np.isin(c.i, ids)
    assert base.sum() > 10
    # their reaction carries the whole weight: Σ F_y on flow grains from base ones = N m g
    from_base = np.where(np.isin(c.i, ids), 1, -1)[base] * c.force[base, 1]
    side_y = sum(e.wall_contacts(atoms, w)[1][1].sum() for w in ("side_lo", "side_hi"))
    assert from_base.sum() + side_y == pytest.approx(flow.sum() * m * g, rel=1e-3)


@pytest.mark.engine
def test_contact_geometry(static):
    """Branch = x_i − x_j (minimum image) of the atom dump; |branch| = d − overlap with the
    overlap δ = F_n/k_n at rest (no damping force left); each contact appears once."""
    eng, run_dir, atoms, c = static
    d, kn = 0.008, STATIC["kn"]
    ids = atoms["id"].astype(np.int64)
    pos = {int(k): np.array(p) for k, p in zip(ids, np.c_[atoms["x"], atoms["y"], atoms["z"]])}
    both = np.isin(c.i, ids) & np.isin(c.j, ids)
    expect = np.array([pos[a] - pos[b] for a, b in zip(c.i[both], c.j[both])])
    length = atoms.box[0, 1] - atoms.box[0, 0]
    expect[:, 0] -= length * np.round(expect[:, 0] / length)
    # %g positions: 6 digits of coordinates up to ~0.1 m, ±5e-8 m each, two per difference
    assert np.abs(c.branch[both] - expect).max() < 2e-7
    # one line per contact (newton on), so no pair to check for antisymmetry; were both
    # orders present, F_ij = -F_ji
    pairs = {(min(a, b), max(a, b)) for a, b in zip(c.i, c.j)}
    assert len(pairs) == c.n
    overlap = c.normal_force() / kn
    np.testing.assert_allclose(np.linalg.norm(c.branch, axis=1), d - overlap, atol=2e-7)
    assert overlap.max() > 1e-6  # the test above is not vacuous: overlaps of ~µm


@pytest.mark.engine
@pytest.mark.parametrize("eng", ENGINE_PARAMS)
def test_tangential_force_opposes_sliding(eng, tmp_path):
    """Regularized Coulomb (LAMMPS: gran/hooke, the decks' fast style) while the grains
    settle (0.2 s): the tangential force on i is −μ F_n t̂, t̂ the sliding direction of i's
    contact point relative to j's (from the dumped velocities and spins)."""
    run_dir = tmp_path / "falling"
    runner.ensure_run("ssh-periodic", {**STATIC, "tangential": "coulomb", "gamma_t": 5000.0,
                                       "t_end": 0.2, "dump_dt": 0.2}, eng, run_dir,
                      progress=False)
    *_, (a, c) = run_contact_frames(run_dir)
    ids = a["id"].astype(np.int64)
    both = np.isin(c.i, ids) & np.isin(c.j, ids)
    row = {int(k): n for n, k in enumerate(ids)}
    vi, vj = ([np.c_[a["vx"], a["vy"], a["vz"]][[row[int(k)] for k in idx[both]]]
               for idx in (c.i, c.j)])
    wi, wj = ([np.c_[a["omegax"], a["omegay"], a["omegaz"]][[row[int(k)] for k in idx[both]]]
               for idx in (c.i, c.j)])
    n = c.branch[both] / np.linalg.norm(c.branch[both], axis=1)[:, None]
    r = 0.004
    slide = vi - vj + np.cross(wi, -r * n) - np.cross(wj, r * n)
    slide -= np.einsum("ij,ij->i", slide, n)[:, None] * n
    ft = c.tangential_force()[both]
    cos = np.einsum("ij,ij->i", ft, slide) / (np.linalg.norm(ft, axis=1)
                                              * np.linalg.norm(slide, axis=1))
    assert both.sum() > 50 and np.median(cos) < -0.999
    ratio = np.linalg.norm(ft, axis=1) / c.normal_force()[both]
    assert np.median(ratio) == pytest.approx(0.8, rel=1e-3)  # μ = 0.8: sliding contacts


def test_run_contact_frames_refuses_a_missing_frame(tmp_path):
    """A run directory whose contact dump lacks a frame of the atom dump is refused."""
    p = P.resolve("ssh-periodic", {"contact_dump": True, "dump_format": "text"},
                  engine="lammps")
    templater.write_run_dir(p, "lammps", tmp_path / "run")
    run = tmp_path / "run"
    (run / "dump.atoms").write_text(
        "ITEM: TIMESTEP\n0\nITEM: NUMBER OF ATOMS\n1\nITEM: BOX BOUNDS pp ff ff\n0 1\n0 1\n0 1\n"
        "ITEM: ATOMS id type x y z\n1 1 0.5 0.5 0.5\n"
        "ITEM: TIMESTEP\n10\nITEM: NUMBER OF ATOMS\n1\nITEM: BOX BOUNDS pp ff ff\n0 1\n0 1\n"
        "0 1\nITEM: ATOMS id type x y z\n1 1 0.5 0.5 0.5\n")
    (run / "contacts.dump").write_text("".join(_LINES[:9]))  # step 0 only
    frames = run_contact_frames(run)
    a, c = next(frames)
    assert a.timestep == c.timestep == 0
    with pytest.raises(AnalysisError, match="atom frame at step 10 has no contact frame"):
        next(frames)
