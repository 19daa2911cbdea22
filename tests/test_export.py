"""`granflow export` on dumps granflow did not make (a modern LPP), and on run directories.

The engine dumps come from small decks written here in the style of the engines' own
examples (grains poured into a box), run with the engine executables directly, not
through granflow's templater: LAMMPS writes the same run as text, gzip and binary with
compute/fix/variable columns, and one file per frame; LIGGGHTS pours grains into an STL
box (``fix mesh/surface``) and dumps text. In both the atom count changes (0 grains at
step 0, then each insertion). The exported files are read back with meshio (ParaView's
and VTK's own readers where installed) and compared with the dump reader's values.
"""

from __future__ import annotations

import io
import json
import re
import subprocess
import sys
import xml.etree.ElementTree as ET
from pathlib import Path

import meshio
import numpy as np
import pytest

from granflow.engines import available, engine_command, engine_env
from granflow.postproc import export as ex
from granflow.postproc import vtk
from granflow.postproc.dump import read_frames

from conftest import granflow, granflow_exe, needs_liggghts

needs_lammps = pytest.mark.skipif(not available("lammps"), reason="LAMMPS wheel not installed")

# --------------------------------------------------------------------------------------
# 1. columns -> arrays (pure)
# --------------------------------------------------------------------------------------

POUR_COLUMNS = ("id type x y z vx vy vz omegax omegay omegaz fx fy fz radius c_nc c_pf[1] "
                "c_pf[2] c_pf[3] f_floor[1] f_floor[2] f_floor[3] f_floor[4] v_ke").split()


def test_group_columns_of_a_granular_dump():
    lay = vtk.group_columns(POUR_COLUMNS)
    assert lay.points == ("x", "y", "z") and not lay.scaled
    got = {f.name: (f.columns, f.dtype) for f in lay.fields}
    assert got == {
        "velocity": (("vx", "vy", "vz"), "float64"),
        "omega": (("omegax", "omegay", "omegaz"), "float64"),
        "force": (("fx", "fy", "fz"), "float64"),
        "c_pf": (("c_pf[1]", "c_pf[2]", "c_pf[3]"), "float64"),  # a compute's triplet
        "id": (("id",), "int64"),
        "type": (("type",), "int32"),
        "radius": (("radius",), "float64"),
        "c_nc": (("c_nc",), "float64"),
        # 4 elements are no vector: scalars, brackets written as _k (ParaView's Calculator)
        **{f"f_floor_{k}": ((f"f_floor[{k}]",), "float64") for k in range(1, 5)},
        "v_ke": (("v_ke",), "float64"),
    }


def test_group_columns_underscore_style_and_wall_fixes():
    names = ["id", "x", "y", "z", *[f"f_side_lo_{k}" for k in range(1, 5)],
             *[f"f_side_hi[{k}]" for k in range(1, 5)], *[f"f_force_w[{k}]" for k in (1, 2, 3)],
             *[f"c_s[{k}]" for k in range(1, 7)], "c_u_1", "c_u_2", "c_u_3", "v_a"]
    plain = vtk.group_columns(names)
    assert plain.field("f_force_w").columns == ("f_force_w[1]", "f_force_w[2]", "f_force_w[3]")
    assert plain.field("c_u").columns == ("c_u_1", "c_u_2", "c_u_3")  # name_1 name_2 name_3
    assert plain.field("f_side_lo_1").columns == ("f_side_lo_1",)
    assert plain.field("c_s_6").columns == ("c_s[6]",)  # 6 elements: scalars
    walls = vtk.group_columns(names, {"side_lo": "contacts", "side_hi": "contacts",
                                      "w": "store_force"})
    # LAMMPS fix wall/gran ... contacts: [1] contact flag, [2..4] the force of the wall
    assert walls.field("side_lo_contact").columns == ("f_side_lo_1",)
    assert walls.field("side_lo_force").columns == ("f_side_lo_2", "f_side_lo_3", "f_side_lo_4")
    assert walls.field("side_hi_force").columns == ("f_side_hi[2]", "f_side_hi[3]", "f_side_hi[4]")
    assert walls.field("w_force").columns == ("f_force_w[1]", "f_force_w[2]", "f_force_w[3]")
    assert not [f.name for f in walls.fields if f.name.startswith(("f_side", "f_force"))]


def test_group_columns_positions_2d_and_none():
    two_d = vtk.group_columns(["id", "type", "x", "y", "vx", "vy", "omegaz", "radius", "mass"])
    assert two_d.points == ("x", "y", None)  # z = 0
    assert two_d.field("velocity").columns == ("vx", "vy", None)
    assert two_d.field("omegaz").columns == ("omegaz",)  # one component: a scalar
    both = vtk.group_columns(["x", "y", "z", "xu", "yu", "zu", "ix", "iy", "iz"])
    assert both.points == ("x", "y", "z") and both.field("unwrapped").columns == ("xu", "yu", "zu")
    assert both.field("image").dtype == "int32"
    assert vtk.group_columns(["xu", "yu", "zu"]).points == ("xu", "yu", "zu")
    assert vtk.group_columns(["id", "xs", "ys", "zs"]).scaled
    clash = vtk.group_columns(["x", "y", "vx", "vy", "velocity"])
    assert [f.name for f in clash.fields] == ["velocity", "velocity_2"]
    with pytest.raises(vtk.LayoutError, match="no point positions"):
        vtk.group_columns(["c1", "c2", "c3"])  # a LIGGGHTS binary dump's unnamed columns


def test_frame_arrays_values_and_dtypes():
    n = 4
    cols = {"id": np.array([4.0, 2, 3, 1]), "type": np.array([1.0, 2, 1, 1]),
            "x": np.arange(n) * 0.1, "y": np.arange(n) * 0.2, "vx": np.ones(n),
            "vy": -np.ones(n), "c_a[1]": np.ones(n), "c_a[2]": np.zeros(n), "c_a[3]": np.ones(n)}
    pts, data = vtk.frame_arrays(cols, n, vtk.group_columns(list(cols)))
    np.testing.assert_array_equal(pts, np.column_stack([cols["x"], cols["y"], np.zeros(n)]))
    assert data["velocity"].shape == (n, 3) and data["c_a"].shape == (n, 3)
    np.testing.assert_array_equal(data["velocity"][:, 2], 0.0)
    assert data["id"].dtype == np.int64 and data["type"].dtype == np.int32
    np.testing.assert_array_equal(data["id"], [4, 2, 3, 1])


@pytest.mark.parametrize("tilt", [None, (0.02, -0.01, 0.03)])
def test_unscale_inverts_lammps_fractions(tilt):
    lo, hi = np.array([0.0, -0.1, 0.2]), np.array([1.0, 0.4, 0.7])
    s = np.random.default_rng(1).random((20, 3))
    xy, xz, yz = tilt or (0.0, 0.0, 0.0)
    L = hi - lo
    want = np.column_stack([lo[0] + s[:, 0] * L[0] + s[:, 1] * xy + s[:, 2] * xz,
                            lo[1] + s[:, 1] * L[1] + s[:, 2] * yz, lo[2] + s[:, 2] * L[2]])
    box = np.column_stack([lo, hi])
    if tilt:  # the dump holds the bounding box (LAMMPS Howto triclinic)
        box[0] += [min(0, xy, xz, xy + xz), max(0, xy, xz, xy + xz)]
        box[1] += [min(0, yz), max(0, yz)]
    np.testing.assert_allclose(vtk.unscale(s, box, None if tilt is None else np.array(tilt)),
                               want, rtol=0, atol=1e-15)


DECK = """\
create_box      2 box
create_atoms    1 region fill
create_atoms    2 single 0.004 -0.004 0.004 units box
create_atoms    2 single 0.012 -0.004 0.004 units box   # a comment
create_atoms    2 single 0.1 0.2 0.3
set             type * diameter 0.008
set             type 2 mass 1
group           flow type 1
group           base type 2
fix             floor flow wall/gran hooke 4000 NULL 1 NULL 0.8 1 yplane -0.004 NULL
fix             sides flow wall/gran hooke 4000 NULL 1 NULL 0.8 1 zplane 0.0 0.04 contacts
fix             w all wall/gran model hooke/stiffness primitive type 2 xplane 0.1 store_force yes &
                absolute_damping on
fix             v all wall/gran model hooke primitive type 2 xplane ${x0}
dump            atoms flow custom 100 dump.atoms.bin id type x y z
"""


def test_deck_parsing():
    cmds = ex.deck_commands(DECK)
    assert ex.wall_fixes_of(cmds) == {"sides": "contacts", "w": "store_force"}
    assert ex.planes_of(cmds) == [vtk.Plane("floor", 1, -0.004), vtk.Plane("sides_lo", 2, 0.0),
                                  vtk.Plane("sides_hi", 2, 0.04), vtk.Plane("w", 0, 0.1)]
    base = ex.base_grains_of(cmds)  # units lattice (the default) is skipped
    assert base.type == 2 and base.radius == 0.004
    np.testing.assert_array_equal(base.points, [[0.004, -0.004, 0.004], [0.012, -0.004, 0.004]])
    assert ex.dump_columns_of(cmds, "dump.atoms.bin") == ["id", "type", "x", "y", "z"]
    assert ex.base_grains_of(ex.deck_commands("create_atoms 2 single 0 0 0 units box")) is None


def test_planes_mesh_spans_the_box():
    box = np.array([[0.0, 0.08], [-0.008, 0.3], [0.0, 0.04]])
    m = vtk.planes_mesh([vtk.Plane("floor", 1, -0.004), vtk.Plane("side", 2, 0.04)], box)
    assert m.cells[0].type == "quad" and len(m.cells[0].data) == 2
    np.testing.assert_array_equal(m.points[:4, 1], -0.004)
    np.testing.assert_array_equal(m.points[4:, 2], 0.04)
    np.testing.assert_array_equal(m.points[:, 0].reshape(2, 4).min(1), 0.0)
    line = vtk.planes_mesh([vtk.Plane("floor", 1, 0.0), vtk.Plane("z", 2, 0.0)], box, two_d=True)
    assert line.cells[0].type == "line" and len(line.cells[0].data) == 1  # z walls: none in 2D


def test_frame_names_and_pvd():
    assert ex.frame_names([0, 100, 100, 200]) == [
        "frame_0000000000.vtu", "frame_0000000100.vtu", "frame_0000000100_1.vtu",
        "frame_0000000200.vtu"]
    root = ET.fromstring(vtk.pvd_text([(0, "a.vtu"), (np.float64(2.5e-05), 'b"&.vtu')]))
    assert [(d.get("timestep"), d.get("file")) for d in root.iter("DataSet")] == [
        ("0", "a.vtu"), ("2.5e-05", 'b"&.vtu')]


def test_progress_lines_in_a_log():
    out = io.StringIO()  # not a TTY: plain lines each 10 %
    p = ex.Progress(40, "export x", stream=out)
    for _ in range(40):
        p.update(1)
    lines = out.getvalue().splitlines()
    assert lines == [f"export x: {k}% ({4 * k // 10}/40 frames)" for k in range(10, 101, 10)]
    quiet, short = io.StringIO(), io.StringIO()
    ex.Progress(40, "x", enabled=False, stream=quiet).update(40)
    ex.Progress(5, "x", stream=short).update(5)  # a short export: no progress
    assert quiet.getvalue() == short.getvalue() == ""


def test_chunks_cover_every_frame_once():
    for n, jobs in ((1, 4), (7, 2), (26, 2), (1000, 16)):
        ch = ex._chunks(n, jobs)
        assert [a for a, _ in ch] == [0] + [b for _, b in ch[:-1]] and ch[-1][1] == n


def test_postproc_does_not_import_the_deck_layer():
    code = ("import sys, granflow.postproc.export, granflow.postproc.vtk; "
            "bad = [m for m in sys.modules if m.startswith(('granflow.decks', "
            "'granflow.runner', 'granflow.cli'))]; print(bad); sys.exit(bool(bad))")
    r = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True)
    assert r.returncode == 0, r.stdout + r.stderr


# --------------------------------------------------------------------------------------
# 2. real engine dumps
# --------------------------------------------------------------------------------------

#: Grains poured into a box (LAMMPS examples/granular style): 0 atoms at step 0, 250 at
#: the first insertion, 400 at the second; one run dumped as text (with compute, fix and
#: variable columns), gzip with times, binary with times, and one text file per frame.
LAMMPS_POUR = """\
units           si
atom_style      sphere
atom_modify     map array
boundary        p p fm
newton          off
comm_modify     vel yes
region          box block 0 0.1 0 0.1 0 0.2 units box
create_box      1 box
neighbor        0.002 bin
neigh_modify    delay 0
pair_style      granular
pair_coeff      * * hooke 4000 0.5 tangential linear_history 1140 0.5 0.5 damping velocity
timestep        5e-5
fix             integrate all nve/sphere
fix             gravity all gravity 9.81 vector 0 0 -1
fix             floor all wall/gran granular hooke 4000 0.5 tangential linear_history 1140 0.5 0.5 damping velocity zplane 0.0 NULL contacts
region          slab block 0.01 0.09 0.01 0.09 0.14 0.19 units box
fix             pour all pour 400 1 4767 region slab diam one 0.008 dens 2500 2500 vol 0.3 100
compute         nc all contact/atom
compute         pf all property/atom fx fy fz
variable        ke atom 0.5*mass*(vx*vx+vy*vy+vz*vz)
dump            text all custom 200 dump.txt id type x y z vx vy vz omegax omegay omegaz fx fy fz radius c_nc c_pf[1] c_pf[2] c_pf[3] f_floor[1] f_floor[2] f_floor[3] f_floor[4] v_ke
dump            gz all custom 200 dump.txt.gz id type x y z vx vy vz omegax omegay omegaz radius c_pf[*] v_ke
dump_modify     gz time yes
dump            bin all custom 200 dump.bin id type x y z vx vy vz omegax omegay omegaz radius c_nc c_pf[1] c_pf[2] c_pf[3] f_floor[1] f_floor[2] f_floor[3] f_floor[4]
dump_modify     bin time yes
dump            many all custom 1000 many/dump.*.txt id type x y z vx vy vz radius
thermo          1000
run             5000
"""
DT = 5e-5


def run_deck(engine: str, deck: str, where: Path) -> None:
    (where / "in.deck").write_text(deck)
    cmd = engine_command(engine, "in.deck", "log.engine")
    # LIGGGHTS 3.8 crashes (SIGSEGV) printing a mesh's summary with -screen none
    proc = subprocess.run(cmd, cwd=where, env=engine_env(engine), capture_output=True,
                          text=True, timeout=120, stdin=subprocess.DEVNULL)
    assert proc.returncode == 0, (proc.stdout + proc.stderr)[-3000:]


@pytest.fixture(scope="module")
def pour(tmp_path_factory) -> Path:
    if not available("lammps"):
        pytest.skip("LAMMPS wheel not installed")
    where = tmp_path_factory.mktemp("pour")
    (where / "many").mkdir()
    run_deck("lammps", LAMMPS_POUR, where)
    return where


def pvd_entries(out: Path) -> list[tuple[str, str]]:
    root = ET.parse(out / "grains.pvd").getroot()
    return [(d.get("timestep"), d.get("file")) for d in root.iter("DataSet")]


def vtu_points(path: Path) -> int:
    """NumberOfPoints of a .vtu, from its XML (meshio 5.3 cannot read back an empty one)."""
    return int(ET.parse(path).getroot().find("UnstructuredGrid/Piece").get("NumberOfPoints"))


def check_series(out: Path, dumps: list[Path], times: str, **kw) -> list:
    """Every frame of ``dumps`` (one series) is in ``out`` with the dump's values."""
    frames = sorted((f for d in dumps for f in read_frames(d, sort_by_id=True, **kw)),
                    key=lambda f: f.timestep)
    entries = pvd_entries(out)
    assert [e[1] for e in entries] == [f"frame_{f.timestep:010d}.vtu" for f in frames]
    want_t = {"time": [f.time for f in frames], "step": [f.timestep for f in frames],
              "dt": [f.timestep * DT for f in frames]}[times]
    np.testing.assert_allclose([float(e[0]) for e in entries], want_t, rtol=1e-15)
    for f, (_, name) in zip(frames, entries):
        assert vtu_points(out / name) == f.natoms
        if f.natoms == 0:
            continue
        m = meshio.read(out / name)
        assert len(m.points) == f.natoms and m.cells[0].type == "vertex"
        z = f["z"] if "z" in f else np.zeros(f.natoms)
        np.testing.assert_array_equal(m.points, np.column_stack([f["x"], f["y"], z]))
        np.testing.assert_array_equal(m.point_data["velocity"],
                                      np.column_stack([f["vx"], f["vy"], f["vz"]]))
        assert m.point_data["id"].dtype == np.int64 and m.point_data["type"].dtype == np.int32
        np.testing.assert_array_equal(m.point_data["id"], f["id"])
        np.testing.assert_array_equal(m.point_data["radius"], f["radius"])
        for name_, arr in m.point_data.items():
            assert arr.shape in ((f.natoms,), (f.natoms, 3)), name_
    return frames


@needs_lammps
@pytest.mark.engine
@pytest.mark.parametrize("name, times", [("dump.txt", "step"), ("dump.txt.gz", "time"),
                                         ("dump.bin", "time")])
def test_lammps_dumps(pour, tmp_path, name, times):
    out = tmp_path / "vtk"
    r = granflow("export", str(pour / name), "-o", str(out), "-j", "2")
    assert r.returncode == 0, r.stderr
    assert f"wrote {out}/: 26 frames of 0-400 grains" in r.stdout
    frames = check_series(out, [pour / name], times)
    assert sorted({f.natoms for f in frames}) == [0, 250, 400]  # inserted: the count changes
    last = meshio.read(out / "frame_0000005000.vtu")
    f = frames[-1]
    np.testing.assert_array_equal(last.point_data["omega"],
                                  np.column_stack([f["omegax"], f["omegay"], f["omegaz"]]))
    np.testing.assert_array_equal(last.point_data["c_pf"],
                                  np.column_stack([f[f"c_pf[{k}]"] for k in (1, 2, 3)]))
    if name != "dump.txt.gz":  # a generic dump: the wall fix's 4 columns stay scalars
        np.testing.assert_array_equal(last.point_data["f_floor_1"], f["f_floor[1]"])
        assert last.point_data["f_floor_1"].max() == 1.0  # grains on the floor
    written = sorted(p.name for p in out.iterdir())
    assert written == sorted(e[1] for e in pvd_entries(out)) + ["grains.pvd"]
    assert not [p for p in tmp_path.iterdir() if p.name.startswith(".")]  # temp folder renamed


@needs_lammps
@pytest.mark.engine
def test_one_file_per_frame_is_one_series(pour, tmp_path):
    files = sorted((pour / "many").glob("dump.*.txt"), reverse=True)  # any order
    assert len(files) == 6
    out = tmp_path / "series"
    r = granflow("export", *map(str, files), "-o", str(out), "--dt", str(DT))
    assert r.returncode == 0, r.stderr
    check_series(out, files, "dt")


@needs_lammps
@pytest.mark.engine
def test_parallel_equals_serial_and_progress(pour, tmp_path):
    ex.export([pour / "dump.bin"], tmp_path / "j1", jobs=1, progress=False)
    r = granflow("export", str(pour / "dump.bin"), "-o", str(tmp_path / "j3"), "-j", "3")
    assert r.returncode == 0, r.stderr
    a, b = sorted((tmp_path / "j1").iterdir()), sorted((tmp_path / "j3").iterdir())
    assert [p.name for p in a] == [p.name for p in b]
    assert all(p.read_bytes() == q.read_bytes() for p, q in zip(a, b))
    # not a TTY: a plain progress line each 10 %
    steps = re.findall(r"^granflow export dump\.bin: (\d+)% \(\d+/26 frames\)$", r.stderr, re.M)
    assert steps == [str(k) for k in range(10, 101, 10)]
    q = granflow("export", str(pour / "dump.bin"), "-o", str(tmp_path / "q"), "-q")
    assert q.returncode == 0 and q.stderr == ""


def box_stl(x0: float, x1: float, y0: float, y1: float, z0: float, z1: float) -> str:
    """An open-top box (floor and four sides, 10 triangles) as ASCII STL."""
    def c(i, j, k):
        return ((x0, x1)[i], (y0, y1)[j], (z0, z1)[k])

    quads = [(c(0, 0, 0), c(1, 0, 0), c(1, 1, 0), c(0, 1, 0)),
             (c(0, 0, 0), c(1, 0, 0), c(1, 0, 1), c(0, 0, 1)),
             (c(0, 1, 0), c(1, 1, 0), c(1, 1, 1), c(0, 1, 1)),
             (c(0, 0, 0), c(0, 1, 0), c(0, 1, 1), c(0, 0, 1)),
             (c(1, 0, 0), c(1, 1, 0), c(1, 1, 1), c(1, 0, 1))]
    out = ["solid box"]
    for a, b, cc, d in quads:
        for tri in ((a, b, cc), (a, cc, d)):
            out += ["  facet normal 0 0 0", "    outer loop"]
            out += [f"      vertex {p[0]!r} {p[1]!r} {p[2]!r}" for p in tri]
            out += ["    endloop", "  endfacet"]
    return "\n".join(out + ["endsolid box", ""])


#: Grains inserted into an STL box every 1000 steps (LIGGGHTS tutorial style): 0, 60,
#: 120 ... 300 grains; text dump with a compute's triplet.
LIGGGHTS_BOX = """\
atom_style      granular
atom_modify     map array
boundary        f f f
newton          off
communicate     single vel yes
units           si
region          domain block 0 0.1 0 0.1 0 0.2 units box
create_box      1 domain
neighbor        0.002 bin
neigh_modify    delay 0
fix             m1 all property/global kn peratomtypepair 1 4000
fix             m2 all property/global kt peratomtypepair 1 1140
fix             m3 all property/global gamman_abs peratomtypepair 1 0.5
fix             m4 all property/global gammat_abs peratomtypepair 1 0.5
fix             m5 all property/global coefficientFriction peratomtypepair 1 0.5
pair_style      gran model hooke/stiffness tangential history absolute_damping on
pair_coeff      * *
timestep        5e-5
fix             gravity all gravity 9.81 vector 0 0 -1
fix             box all mesh/surface file box.stl type 1
fix             walls all wall/gran model hooke/stiffness tangential history mesh n_meshes 1 meshes box absolute_damping on
fix             pts all particletemplate/sphere 15485863 atom_type 1 density constant 2500 radius constant 0.004
fix             pdd all particledistribution/discrete 32452843 1 pts 1.0
region          feed block 0.015 0.085 0.015 0.085 0.11 0.14 units box
fix             ins all insert/pack seed 32452867 distributiontemplate pdd maxattempt 200 insert_every 1000 overlapcheck yes all_in yes vel constant 0 0 -0.5 region feed particles_in_region 60 ntry_mc 10000
fix             integrate all nve/sphere
compute         pf all property/atom fx fy fz
dump            text all custom 200 dump.liggghts id type x y z vx vy vz omegax omegay omegaz fx fy fz radius mass c_pf[1] c_pf[2] c_pf[3]
thermo          1000
run             5000
"""


@needs_liggghts
@pytest.mark.liggghts  # (implies engine)
def test_liggghts_stl_box_and_insertion(tmp_path):
    (tmp_path / "box.stl").write_text(box_stl(0.005, 0.095, 0.005, 0.095, 0.005, 0.15))
    run_deck("liggghts", LIGGGHTS_BOX, tmp_path)
    out = tmp_path / "vtk"
    r = granflow("export", str(tmp_path / "dump.liggghts"), "--mesh", str(tmp_path / "box.stl"))
    assert r.returncode == 0, r.stderr  # default output: vtk/ beside the dump
    frames = check_series(out, [tmp_path / "dump.liggghts"], "step")
    assert sorted({f.natoms for f in frames}) == [0, 60, 120, 180, 240, 300]
    last = meshio.read(out / "frame_0000005000.vtu")
    np.testing.assert_array_equal(last.point_data["force"],
                                  np.column_stack([frames[-1][c] for c in ("fx", "fy", "fz")]))
    assert last.point_data["c_pf"].shape == (300, 3)
    np.testing.assert_array_equal(last.point_data["mass"], frames[-1]["mass"])
    box = meshio.read(out / "wall_box.vtu")
    assert box.cells[0].type == "triangle" and len(box.cells[0].data) == 10
    np.testing.assert_array_equal(box.points.min(0), [0.005, 0.005, 0.005])
    np.testing.assert_array_equal(box.points.max(0), [0.095, 0.095, 0.15])


# --------------------------------------------------------------------------------------
# 3. granflow run directories: walls, base grains, side-wall forces
# --------------------------------------------------------------------------------------

SMALL = ["--set", "N=300", "--set", "t_end=0.15", "--set", "kn=4000", "--set", "e_n=0.4",
         "--set", "dump_dt=0.05"]  # the grains reach the side walls by 0.15 s


def make_run(where: Path, experiment: str, engine: str, *sets: str) -> Path:
    """``granflow new`` + ``granflow run``, started in ``where`` (LIGGGHTS' version probe
    leaves a log.liggghts in the current directory)."""
    run = where / f"{experiment}-{engine}"
    for args in (["new", experiment, "-o", str(run), "--engine", engine, *sets],
                 ["run", str(run), "-q"]):
        r = subprocess.run([granflow_exe(), *args], cwd=where, capture_output=True, text=True,
                           timeout=600)
        assert r.returncode == 0, r.stderr
    return run


@pytest.mark.parametrize("engine", [
    pytest.param("lammps", marks=[needs_lammps, pytest.mark.engine]),
    pytest.param("liggghts", marks=[needs_liggghts, pytest.mark.liggghts, pytest.mark.engine])])
def test_ssh_periodic_run_dir(tmp_path, engine):
    run = make_run(tmp_path, "ssh-periodic", engine, *SMALL)
    r = granflow("export", str(run))
    assert r.returncode == 0, r.stderr
    out = run / "vtk"
    rec = json.loads((run / "params.json").read_text())
    v, dt = rec["values"], rec["derived"]["dt"]
    dump = run / rec["run"]["dump_file"]
    frames = read_frames(dump, sort_by_id=True)
    assert len(frames) == len(pvd_entries(out)) >= 4
    np.testing.assert_allclose([float(t) for t, _ in pvd_entries(out)],
                               [f.timestep * dt for f in frames], rtol=1e-15)
    # the flat walls: floor y = -d/2 (rough base), side walls z = 0 and z = W
    walls = meshio.read(out / "walls.vtu")
    quads = walls.points[walls.cells[0].data]
    assert walls.cells[0].type == "quad" and len(quads) == 3
    np.testing.assert_array_equal(quads[0][:, 1], -0.5 * v["d"])
    np.testing.assert_array_equal(quads[1][:, 2], 0.0)
    np.testing.assert_array_equal(quads[2][:, 2], v["W"])
    # the fixed base grains: not in the dump, from the deck, once
    deck = (run / rec["deck"]).read_text()
    n_base = len(re.findall(r"^create_atoms\s+2 single", deck, re.M))
    base = meshio.read(out / "base.vtu")
    assert len(base.points) == n_base > 0
    np.testing.assert_array_equal(base.point_data["radius"], v["d"] / 2)
    np.testing.assert_array_equal(base.point_data["type"], 2)
    assert not any(f["type"].max() > 1 for f in frames)
    # the side-wall forces as named vectors
    f = frames[-1]
    last = meshio.read(out / f"frame_{f.timestep:010d}.vtu")
    assert not [k for k in last.point_data if k.startswith("f_")]
    for side in ("side_lo", "side_hi"):
        cols = ([f"f_{side}[{k}]" for k in (2, 3, 4)] if engine == "lammps"
                else [f"f_force_{side}[{k}]" for k in (1, 2, 3)])
        want = np.column_stack([f[c] for c in cols])
        np.testing.assert_array_equal(last.point_data[f"{side}_force"], want)
        if engine == "lammps":
            np.testing.assert_array_equal(last.point_data[f"{side}_contact"], f[f"f_{side}[1]"])
    assert np.abs(last.point_data["side_lo_force"]).max() > 0  # grains press on the walls


@needs_liggghts
@pytest.mark.liggghts  # (implies engine)
def test_ssh_open_run_dir_exports_its_meshes(tmp_path):
    run = make_run(tmp_path, "ssh-open", "liggghts", "--set", "t_end=0.02", "--set", "kn=4000",
                   "--set", "dump_dt=0.01")
    r = granflow("export", str(run), "-o", str(tmp_path / "out"))
    assert r.returncode == 0, r.stderr
    stls = sorted(p.stem for p in run.glob("*.stl"))
    assert stls == ["back", "floor", "outlet", "side_hi", "side_lo"]
    for stem in stls:
        wall = meshio.read(tmp_path / "out" / f"wall_{stem}.vtu")
        facets = (run / f"{stem}.stl").read_text().count("facet normal")  # ASCII STL
        assert wall.cells[0].type == "triangle" and len(wall.cells[0].data) == facets > 0
    assert (tmp_path / "out" / "base.vtu").is_file()


# --------------------------------------------------------------------------------------
# 4. errors, and output that appears whole
# --------------------------------------------------------------------------------------


@pytest.mark.parametrize("content", [bytes(range(256)), b"{\"not\": \"a dump\"}\n"])
def test_not_a_dump_is_one_line_exit_2(tmp_path, content):
    bad = tmp_path / "notadump"
    bad.write_bytes(content)
    r = granflow("export", str(bad))
    assert r.returncode == 2
    assert re.fullmatch(rf"granflow: error: {re.escape(str(bad))}: frame 0, .*\n", r.stderr)
    assert sorted(p.name for p in tmp_path.iterdir()) == ["notadump"]  # nothing written


def test_folder_without_params_is_refused(tmp_path):
    r = granflow("export", str(tmp_path))
    assert r.returncode == 2 and "not a granflow run directory (no params.json)" in r.stderr


@needs_lammps
@pytest.mark.engine
def test_existing_output_is_refused_unless_force(pour, tmp_path):
    out = tmp_path / "vtk"
    assert granflow("export", str(pour / "dump.bin"), "-o", str(out), "-q").returncode == 0
    r = granflow("export", str(pour / "dump.bin"), "-o", str(out), "-q")
    assert r.returncode == 2 and "exists and is not empty; refusing to overwrite" in r.stderr
    (out / "frame_0000000000.vtu").write_text("old")
    r = granflow("export", str(pour / "dump.bin"), "-o", str(out), "-q", "--force")
    assert r.returncode == 0, r.stderr  # an earlier export is replaced
    assert (out / "frame_0000000000.vtu").read_text() != "old"
    (out / "notes.txt").write_text("mine")
    r = granflow("export", str(pour / "dump.bin"), "-o", str(out), "-q", "--force")
    assert r.returncode == 2 and "refusing to replace it, even with --force" in r.stderr
    assert (out / "notes.txt").read_text() == "mine"
    empty = tmp_path / "empty"
    empty.mkdir()
    assert granflow("export", str(pour / "dump.bin"), "-o", str(empty), "-q").returncode == 0


@needs_lammps
@pytest.mark.engine
def test_failed_export_leaves_nothing(pour, tmp_path, monkeypatch):
    calls = []
    real = ex.write_vtu

    def failing(path, mesh, compress=False):
        calls.append(path)
        if len(calls) == 3:
            raise OSError("disk full")
        real(path, mesh, compress)

    monkeypatch.setattr(ex, "write_vtu", failing)
    with pytest.raises(OSError, match="disk full"):
        ex.export([pour / "dump.txt"], tmp_path / "vtk", jobs=1, progress=False)
    assert list(tmp_path.iterdir()) == []  # neither the output nor its temp folder


# --------------------------------------------------------------------------------------
# 5. ParaView's and VTK's own readers, where installed
# --------------------------------------------------------------------------------------


@needs_lammps
@pytest.mark.engine
def test_vtk_reader_reads_every_frame(pour, tmp_path):
    vtkmod = pytest.importorskip("vtkmodules.vtkIOXML",
                                 reason="VTK's Python package (vtk) is not installed")
    out = tmp_path / "vtk"
    ex.export([pour / "dump.txt"], out, progress=False)
    for (_, name), f in zip(pvd_entries(out), read_frames(pour / "dump.txt")):
        r = vtkmod.vtkXMLUnstructuredGridReader()
        r.SetFileName(str(out / name))
        r.Update()
        grid = r.GetOutput()
        assert r.GetErrorCode() == 0 and grid.GetNumberOfPoints() == f.natoms
        assert grid.GetPointData().GetArray("velocity").GetNumberOfComponents() == 3


@needs_lammps
@pytest.mark.engine
def test_paraview_opens_the_series(pour, tmp_path):
    try:
        from paraview import simple
    except ImportError:
        pytest.skip("ParaView's Python (paraview.simple) is not installed")
    out = tmp_path / "vtk"
    ex.export([pour / "dump.bin"], out, progress=False)
    reader = simple.OpenDataFile(str(out / "grains.pvd"))
    steps = list(reader.TimestepValues)
    frames = read_frames(pour / "dump.bin")
    np.testing.assert_allclose(steps, [f.time for f in frames], rtol=1e-12)
    reader.UpdatePipeline(steps[-1])
    assert reader.GetDataInformation().GetNumberOfPoints() == frames[-1].natoms
