"""wall_meshes: the open channel's meshes, their validation, the ASCII STL round trip, and
LIGGGHTS 3.8 loading a generated STL as walls (a real run of three grains)."""

from __future__ import annotations

import math
import subprocess

import numpy as np
import pytest

from granflow.engines import engine_command, engine_env
from granflow.postproc.dump import read_frames
from granflow.wall_meshes import (Mesh, MeshError, channel_meshes, read_stl, rectangle,
                                  validate_mesh, validate_stl, write_stl)

from conftest import needs_liggghts

d = 0.008
L, W, H = 10 * d, 5 * d, 6 * d
BOX = [[0, L], [0, H], [0, W]]
NORMALS = {"base": (0, 1, 0), "side_lo": (0, 0, 1), "side_hi": (0, 0, -1),
           "inlet_face": (0, -1, 0), "outlet_face": (1, 0, 0)}


def _channel(**kw):
    return channel_meshes(L, W, H, inlet_x=(0, 3 * d), inlet_y=5 * d, outlet_x=L, **kw)


def _tetrahedron() -> Mesh:
    pts = [(0, 0, 0), (1, 0, 0), (0, 1, 0), (0, 0, 1)]
    return Mesh(pts, [(0, 2, 1), (0, 1, 3), (1, 2, 3), (0, 3, 2)])  # outward normals


# ----------------------------------------------------------------------------- generator


@pytest.mark.parametrize("element_size", [None, 2 * d, 0.7 * d])
def test_channel_meshes_pass_validation_and_cover_their_rectangles(element_size):
    meshes = _channel(element_size=element_size)
    assert set(meshes) == set(NORMALS)
    for name, m in meshes.items():
        validate_mesh(m, name=name, box=BOX, normal=NORMALS[name])
    # exact extents and areas (a plane split into cells covers its rectangle exactly)
    np.testing.assert_allclose(meshes["base"].bounds(), [[0, L], [0, 0], [0, W]], atol=1e-15)
    np.testing.assert_allclose(meshes["side_hi"].bounds(), [[0, L], [0, H], [W, W]], atol=1e-15)
    np.testing.assert_allclose(meshes["inlet_face"].bounds(), [[0, 3 * d], [5 * d, 5 * d], [0, W]], atol=1e-15)
    assert meshes["base"].areas().sum() == pytest.approx(L * W, rel=1e-12)
    assert meshes["side_lo"].areas().sum() == pytest.approx(L * H, rel=1e-12)
    assert len(meshes["inlet_face"].triangles) == 2  # one planar face (mesh/surface/planar)


def test_element_size_bounds_every_edge():
    m = channel_meshes(500 * d, 5 * d, 20 * d, element_size=2 * d)["base"]
    c = m.corners()
    edges = np.linalg.norm(c - np.roll(c, 1, axis=1), axis=2)
    # cells are at most element_size on a side, so the diagonal at most √2 · element_size
    assert edges.max() <= math.sqrt(2) * 2 * d * (1 + 1e-12)
    # default: near-square cells, every angle ≥ 45° (LIGGGHTS warns below 0.5°)
    m = channel_meshes(500 * d, 5 * d, 20 * d)["base"]
    assert len(m.triangles) == 2 * 100
    validate_mesh(m, name="base", min_angle_deg=45 - 1e-9)


def test_rectangle_covers_a_slanted_parallelogram_facing_u_cross_v():
    u, v = np.array([0.3, 0.1, 0.0]), np.array([0.0, 0.05, 0.2])
    m = rectangle((1.0, 2.0, 3.0), u, v, element_size=0.04)
    n = np.cross(u, v)
    assert m.areas().sum() == pytest.approx(np.linalg.norm(n), rel=1e-12)
    validate_mesh(m, name="slanted", normal=n)
    assert len(m.triangles) == 2 * math.ceil(np.linalg.norm(u) / 0.04) * math.ceil(np.linalg.norm(v) / 0.04)
    with pytest.raises(MeshError, match="not parallel"):
        rectangle((0, 0, 0), u, 2 * u)


@pytest.mark.parametrize("kwargs, word", [
    ({"L": -1.0}, "L"), ({"W": 0.0}, "W"), ({"H": float("nan")}, "H"),
    ({"element_size": 0.0}, "element_size"),
    ({"inlet_x": (0.0, 0.01)}, "inlet_y"),
    ({"inlet_x": (0.02, 0.01), "inlet_y": 0.04}, "inlet_x"),
    ({"inlet_x": (0.0, 0.01), "inlet_y": 0.04, "inlet_z": (0.0, 2 * W)}, "inlet_z"),
])
def test_bad_channel_arguments_name_the_parameter(kwargs, word):
    args = {"L": L, "W": W, "H": H, **kwargs}
    with pytest.raises(MeshError, match=word):
        channel_meshes(args.pop("L"), args.pop("W"), args.pop("H"), **args)


# ----------------------------------------------------------------------------- validator


def test_closed_tetrahedron_passes_and_an_open_one_fails():
    validate_mesh(_tetrahedron(), name="tet", closed=True)
    t = _tetrahedron()
    with pytest.raises(MeshError, match=r"'open_tet': closed: 3 edge\(s\)"):
        validate_mesh(Mesh(t.points, t.triangles[:3]), name="open_tet", closed=True)
    # an open plane is fine when closedness is not required, refused when it is
    base = _channel()["base"]
    validate_mesh(base, name="base")
    with pytest.raises(MeshError, match="'base': closed"):
        validate_mesh(base, name="base", closed=True)


def test_degenerate_triangle_is_refused():
    pts = [(0, 0, 0), (1, 0, 0), (0, 1, 0), (2, 0, 0)]
    with pytest.raises(MeshError, match="'flat': degenerate triangle"):
        validate_mesh(Mesh(pts, [(0, 1, 2), (0, 3, 1)]), name="flat")  # collinear nodes 0, 3, 1
    sliver = [(0, 0, 0), (1, 0, 0), (0.5, 1e-4, 0)]  # area 5e-5 (not zero) but a 0.011° angle
    with pytest.raises(MeshError, match="'sliver': degenerate triangle.*angle"):
        validate_mesh(Mesh(sliver, [(0, 1, 2)]), name="sliver")


def test_duplicate_triangle_is_refused_also_through_copied_nodes():
    base = _channel()["base"]
    doubled = Mesh(np.vstack([base.points, base.points[base.triangles[0]]]),
                   np.vstack([base.triangles, len(base.points) + np.array([[2, 1, 0]])]))
    with pytest.raises(MeshError, match="'base': duplicate triangle"):
        validate_mesh(doubled, name="base")


def test_flipped_triangle_breaks_consistent_orientation():
    base = _channel()["base"]
    tris = base.triangles.copy()
    tris[3] = tris[3][::-1]
    with pytest.raises(MeshError, match="'base': consistent orientation"):
        validate_mesh(Mesh(base.points, tris), name="base")
    with pytest.raises(MeshError, match="'base': normal"):
        validate_mesh(base, name="base", normal=(0, -1, 0))


def test_nodes_outside_the_box_are_refused():
    base = _channel()["base"]
    validate_mesh(base, name="base", box=BOX)  # nodes on the box faces are inside
    shrunk = [[0, L - 1e-4], [0, H], [0, W]]
    with pytest.raises(MeshError, match=r"'base': inside box: \d+ node\(s\) outside"):
        validate_mesh(base, name="base", box=shrunk)


def test_garbage_and_missing_files_raise_mesh_error(tmp_path):
    bad = tmp_path / "bad.stl"
    bad.write_text("solid x\nfacet normal 0 0 1\n outer loop\n  vertex 0 0\n")
    with pytest.raises(MeshError, match="'bad.stl'.*does not parse"):
        validate_stl(bad)
    (tmp_path / "noise.stl").write_bytes(b"\x00\x01garbage" * 7)
    with pytest.raises(MeshError, match="noise"):
        read_stl(tmp_path / "noise.stl")
    with pytest.raises(MeshError, match="does not exist"):
        read_stl(tmp_path / "missing.stl", name="base")


# ----------------------------------------------------------------------------- STL round trip


def test_ascii_stl_round_trip_preserves_geometry(tmp_path):
    for name, m in _channel(element_size=1.5 * d).items():
        path = write_stl(m, tmp_path / f"{name}.stl")
        assert path.read_text().startswith("solid")  # ASCII, as LIGGGHTS 3.8 documents
        back = validate_stl(path, name=name, box=BOX, normal=NORMALS[name])
        # same node set (meshio merges the per-facet copies), same triangles as corner sets
        assert len(back.points) == len(m.points) and len(back.triangles) == len(m.triangles)
        key = lambda mesh: np.sort(np.round(mesh.corners(), 12).reshape(len(mesh.triangles), -1), axis=0)
        np.testing.assert_array_equal(key(back), key(m))  # shortest-repr floats: exact
        np.testing.assert_allclose(back.normals(), m.normals(), atol=1e-12)


# ----------------------------------------------------------------------------- LIGGGHTS


@pytest.mark.engine
@pytest.mark.liggghts
@needs_liggghts
def test_liggghts_loads_generated_stl_as_walls(tmp_path):
    """Three frictionless grains on the mesh base: one settles, two slide into the side walls.

    Analytic checks (Hooke spring, absolute damping, wall = infinite mass):
    rest height y = R − m g/k_n; rebound speed e_n v with e_n = exp(−γ_n t_c/(2m)),
    t_c = π/sqrt(k_n/m − (γ_n/2m)²). At dt = t_c/200 the sub-step offset of the contact
    start moves e_n by ≲ 0.2 % (measured −0.03 % here, +0.1 % at t_c/400), so 0.5 %.
    """
    m, kn, gn, g = 0.16e-3, 4000.0, 0.3, 9.81
    tc = math.pi / math.sqrt(kn / m - (gn / (2 * m)) ** 2)
    e_n = math.exp(-gn * tc / (2 * m))
    dt, v0 = tc / 200, 0.3
    # one bounce only: the sliding grains reach a wall after (W/2 − R)/v0 = 0.053 s and
    # would reach the other one 0.19 s later
    steps = int(0.15 / dt)
    meshes = _channel(element_size=2 * d)
    for name, mesh in meshes.items():
        write_stl(mesh, tmp_path / f"{name}.stl")
    rho = m / (math.pi * d**3 / 6)
    deck = f"""units si
atom_style granular
atom_modify map array
newton off
communicate single vel yes
boundary f f f
region box block 0 {L!r} 0 {H!r} 0 {W!r} units box
create_box 2 box
neighbor {0.1 * d!r} bin
neigh_modify delay 0
fix m1 all property/global kn peratomtypepair 2 {kn} {kn} {kn} {kn}
fix m2 all property/global kt peratomtypepair 2 {kn} {kn} {kn} {kn}
fix m3 all property/global gamman_abs peratomtypepair 2 {gn} {gn} {gn} {gn}
fix m4 all property/global gammat_abs peratomtypepair 2 0 0 0 0
fix m5 all property/global coefficientFriction peratomtypepair 2 0 0 0 0
pair_style gran model hooke/stiffness tangential no_history absolute_damping on
pair_coeff * *
timestep {dt!r}
fix base all mesh/surface file base.stl type 2
fix slo all mesh/surface file side_lo.stl type 2
fix shi all mesh/surface file side_hi.stl type 2
fix inlet all mesh/surface/planar file inlet_face.stl type 2
fix walls all wall/gran model hooke/stiffness tangential no_history mesh n_meshes 3 meshes base slo shi absolute_damping on
create_atoms 1 single {2.5 * d!r} {0.5 * d + 5e-4!r} {W / 2!r} units box
create_atoms 1 single {5 * d!r} {0.5 * d!r} {W / 2!r} units box
create_atoms 1 single {7.5 * d!r} {0.5 * d!r} {W / 2!r} units box
set group all diameter {d!r} density {rho!r}
set atom 2 vz {-v0}
set atom 3 vz {v0}
fix gravity all gravity {g} vector 0 -1 0
fix integrate all nve/sphere
dump atoms all custom {steps} dump.atoms id x y z vx vy vz
dump_modify atoms format "%d %.15e %.15e %.15e %.15e %.15e %.15e"
run {steps}
"""
    (tmp_path / "deck.in").write_text(deck)
    proc = subprocess.run(engine_command("liggghts", "deck.in", "log.lammps"), cwd=tmp_path,
                          env=engine_env("liggghts"), capture_output=True, text=True, timeout=120)
    out = proc.stdout + proc.stderr
    assert proc.returncode == 0, out[-2000:]
    for fix_id, name in (("base", "base"), ("slo", "side_lo"), ("shi", "side_hi"), ("inlet", "inlet_face")):
        n = len(meshes[name].triangles)  # LIGGGHTS kept every element (none lost, none merged)
        assert f"mesh {fix_id} containing {n} triangle(s) successful" in out
    assert "WARNING" not in out  # no "nodes outside box", no aspect-ratio warning
    last = read_frames(tmp_path / "dump.atoms", sort_by_id=True)[-1]
    R = d / 2
    np.testing.assert_allclose(last["y"], R - m * g / kn, rtol=0, atol=1e-3 * m * g / kn)
    assert last["vz"][1] == pytest.approx(e_n * v0, rel=5e-3)  # off side_lo (z = 0)
    assert last["vz"][2] == pytest.approx(-e_n * v0, rel=5e-3)  # off side_hi (z = W)
    assert last["z"][1] > R and last["z"][2] < W - R  # bounced back into the channel
