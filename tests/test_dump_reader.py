"""Tests of granflow.postproc.dump on synthetic texts and on real LAMMPS/LIGGGHTS dumps."""

from __future__ import annotations

import gzip
import itertools
import importlib.metadata
import os
import shutil
import subprocess
import sys
from pathlib import Path

import numpy as np
import pytest

from granflow.core import rundir
from granflow.postproc.dump import DumpError, Frame, dump_info, iter_frames, read_frames

COLS = "id type x y z vx vy vz omegax omegay omegaz radius".split()
HEADER_LINES = 9  # TIMESTEP(2) + NUMBER OF ATOMS(2) + BOX BOUNDS(4) + ATOMS(1)


# --------------------------------------------------------------------------------------
# synthetic dump texts
# --------------------------------------------------------------------------------------


def atoms_table(n: int, step: int, seed: int = 0) -> np.ndarray:
    """n atoms x len(COLS) values; ids are a shuffled 1..n, z falls with the step."""
    rng = np.random.default_rng(seed + step)
    t = np.zeros((n, len(COLS)))
    t[:, 0] = rng.permutation(n) + 1
    t[:, 1] = 1 + (t[:, 0] % 2)
    t[:, 2:5] = rng.random((n, 3)) * 0.1
    t[:, 4] = 0.09 - 1e-6 * step * t[:, 0]
    t[:, 5:11] = rng.normal(size=(n, 6))
    t[:, 11] = 0.004
    return t


def frame_text(
    step: int,
    table: np.ndarray,
    style: str = "lammps",
    *,
    time: float | None = None,
    units: str | None = None,
    cols: list[str] = COLS,
    box=((0.0, 0.1), (0.0, 0.05), (0.0, 0.2)),
    boundary: str = "pp ff mm",
) -> str:
    """One frame as LAMMPS (%.16e bounds) or LIGGGHTS 3.8 (%g, trailing spaces) writes it."""
    out = []
    if units is not None:
        out += ["ITEM: UNITS", units]
    if time is not None:
        out += ["ITEM: TIME", f"{time:.16g}"]
    out += ["ITEM: TIMESTEP", str(step), "ITEM: NUMBER OF ATOMS", str(len(table))]
    out.append(f"ITEM: BOX BOUNDS {boundary}")
    for lo, hi in box:
        out.append(f"{lo:.16e} {hi:.16e}" if style == "lammps" else f"{lo:g} {hi:g}")
    if style == "lammps":
        out.append("ITEM: ATOMS " + " ".join(cols))
        for row in table:
            out.append(" ".join(f"{int(v)}" if i < 2 else f"{v:g}" for i, v in enumerate(row)))
    else:
        out.append("ITEM: ATOMS " + " ".join(cols) + " ")
        for row in table:
            out.append("".join(f"{int(v)} " if i < 2 else f"{v:g} " for i, v in enumerate(row)))
    return "\n".join(out) + "\n"


def write(path: Path, text: str, compress: bool = False) -> Path:
    if compress:
        with gzip.open(path, "wt") as fh:
            fh.write(text)
    else:
        path.write_text(text)
    return path


def three_frames(style: str = "lammps", n: int = 5) -> tuple[str, list[np.ndarray]]:
    tables = [atoms_table(n, step) for step in (0, 50, 100)]
    text = "".join(frame_text(s, t, style) for s, t in zip((0, 50, 100), tables))
    return text, tables


def assert_matches(frame: Frame, table: np.ndarray) -> None:
    """Values as %g-formatted: compare with a relative tolerance of the format."""
    assert frame.names == COLS
    for i, name in enumerate(COLS):
        np.testing.assert_allclose(frame[name], table[:, i], rtol=1e-5, atol=1e-12)


# --------------------------------------------------------------------------------------
# 1. synthetic texts in both engines' styles
# --------------------------------------------------------------------------------------


@pytest.mark.parametrize("style", ["lammps", "liggghts"])
def test_engine_styles(tmp_path, style):
    text, tables = three_frames(style)
    if style == "liggghts":
        assert "radius \n" in text and " \n" in text.splitlines(keepends=True)[-1]
    frames = read_frames(write(tmp_path / f"{style}.dump", text))
    assert [f.index for f in frames] == [0, 1, 2]
    assert [f.timestep for f in frames] == [0, 50, 100]
    for f, t in zip(frames, tables):
        assert f.natoms == 5 and f.time is None and f.tilt is None and f.units is None
        assert f.boundary == ("pp", "ff", "mm")
        assert f.box.shape == (3, 2)
        np.testing.assert_array_equal(f.box, [[0.0, 0.1], [0.0, 0.05], [0.0, 0.2]])
        assert_matches(f, t)
        assert "radius" in f and "omegaz" in f and "mass" not in f
        assert all(v.dtype == np.float64 and v.shape == (5,) for v in f.columns.values())


def test_integer_looking_columns_are_float(tmp_path):
    text, tables = three_frames()
    f = next(iter_frames(write(tmp_path / "d", text)))
    assert f["id"].dtype == np.float64 and f["type"].dtype == np.float64
    np.testing.assert_array_equal(f["id"], tables[0][:, 0])
    # a column whose first values look integral and later ones do not
    t = tables[0].copy()
    t[:, 2] = [0, 1, 2, 3.25, 4]
    f = next(iter_frames(write(tmp_path / "e", frame_text(0, t))))
    np.testing.assert_array_equal(f["x"], [0, 1, 2, 3.25, 4])
    assert f["x"].dtype == np.float64


def test_gzip_detected_by_magic_not_name(tmp_path):
    text, tables = three_frames("liggghts")
    gz_no_ext = write(tmp_path / "dump.custom", text, compress=True)
    assert gz_no_ext.read_bytes()[:2] == b"\x1f\x8b"
    plain_with_gz_name = write(tmp_path / "dump.custom.gz", text)
    for p in (gz_no_ext, plain_with_gz_name):
        frames = read_frames(p)
        assert [f.timestep for f in frames] == [0, 50, 100]
        assert_matches(frames[2], tables[2])


def test_time_and_units_items(tmp_path):
    t = atoms_table(4, 0)
    text = (
        frame_text(0, t, units="si", time=0.0)
        + frame_text(50, t, time=1e-4)
        + frame_text(100, t, time=2e-4)
    )
    frames = read_frames(write(tmp_path / "d.gz", text, compress=True))
    assert [f.time for f in frames] == [0.0, 1e-4, 2e-4]
    assert [f.timestep for f in frames] == [0, 50, 100]
    # UNITS is written in the first frame only and carried on
    assert [f.units for f in frames] == ["si", "si", "si"]


def test_changing_atom_count(tmp_path):
    counts = [10, 7, 0, 12]
    tables = [atoms_table(n, 50 * k) for k, n in enumerate(counts)]
    text = "".join(frame_text(50 * k, t, "liggghts") for k, t in enumerate(tables))
    path = write(tmp_path / "open_channel.dump", text)
    frames = read_frames(path)
    assert [f.natoms for f in frames] == counts
    assert [len(f["x"]) for f in frames] == counts
    assert frames[2].names == COLS and frames[2]["radius"].shape == (0,)
    assert_matches(frames[3], tables[3])
    info = dump_info(path)
    assert info == {
        "path": str(path),
        "frames": 4,
        "timesteps": [0, 50, 100, 150],
        "atoms": counts,
        "columns": COLS,
    }


def test_sorted_by_id(tmp_path):
    text, tables = three_frames(n=8)
    path = write(tmp_path / "d", text)
    raw = read_frames(path)
    assert not np.all(np.diff(raw[0]["id"]) > 0)  # the fixture is really unsorted
    for f, t in zip(read_frames(path, sort_by_id=True), tables):
        np.testing.assert_array_equal(f["id"], np.arange(1, 9))
        order = np.argsort(t[:, 0])
        assert_matches(f, t[order])
    s = raw[1].sorted_by_id()
    assert s.index == 1 and s.timestep == 50 and np.all(np.diff(s["id"]) > 0)
    # rows stay together: z was built from the id
    np.testing.assert_allclose(s["z"], 0.09 - 1e-6 * 50 * s["id"], rtol=1e-5)
    assert not np.all(np.diff(raw[1]["id"]) > 0)  # original untouched


def test_triclinic_header(tmp_path):
    t = atoms_table(3, 0)
    text = frame_text(0, t, boundary="xy xz yz pp pp fm")
    lines = text.splitlines()
    lines[5] = "-1.0000000000000000e-02 1.1000000000000000e-01 1.0000000000000000e-02"
    lines[6] = "0.0000000000000000e+00 1.0000000000000001e-01 -2.0000000000000000e-02"
    lines[7] = "0.0000000000000000e+00 2.0000000000000000e-01 3.0000000000000000e-03"
    f = next(iter_frames(write(tmp_path / "tri", "\n".join(lines) + "\n")))
    assert f.boundary == ("pp", "pp", "fm")
    np.testing.assert_array_equal(f.box, [[-0.01, 0.11], [0.0, 0.1], [0.0, 0.2]])
    np.testing.assert_array_equal(f.tilt, [0.01, -0.02, 0.003])


def test_box_bounds_without_flags(tmp_path):
    text = frame_text(0, atoms_table(2, 0)).replace("ITEM: BOX BOUNDS pp ff mm", "ITEM: BOX BOUNDS")
    f = next(iter_frames(write(tmp_path / "d", text)))
    assert f.boundary == ("", "", "")


def test_iter_frames_streams_good_frames_before_error(tmp_path):
    text, _ = three_frames()
    path = write(tmp_path / "d", text[: text.rindex("ITEM: ATOMS")])
    it = iter_frames(path)
    assert next(it).timestep == 0
    assert next(it).timestep == 50
    with pytest.raises(DumpError):
        next(it)


# --------------------------------------------------------------------------------------
# 2. malformed files: DumpError names file, frame index, line number
# --------------------------------------------------------------------------------------

N = 5
FRAME_LINES = HEADER_LINES + N


def atom_line(frame: int, k: int) -> int:
    """1-based line number of atom line k (0-based) of frame (0-based)."""
    return frame * FRAME_LINES + HEADER_LINES + 1 + k


def check_error(exc: DumpError, path: Path, frame: int, line: int) -> None:
    msg = str(exc)
    assert path.name in msg
    assert f"frame {frame}," in msg
    assert f"line {line}:" in msg
    assert (exc.frame, exc.line) == (frame, line)


def malformed(tmp_path: Path, name: str, text: str, compress: bool = False) -> Path:
    return write(tmp_path / name, text, compress)


@pytest.mark.parametrize("compress", [False, True])
def test_truncated_in_atoms_of_frame_2(tmp_path, compress):
    text, _ = three_frames()
    lines = text.splitlines(keepends=True)
    keep = atom_line(2, 2) - 1  # frame 2 keeps two of its five atom lines
    path = malformed(tmp_path, "cut_atoms.dump", "".join(lines[:keep]), compress)
    for reader in (read_frames, dump_info):
        with pytest.raises(DumpError, match="ends inside the frame") as e:
            reader(path)
        check_error(e.value, path, 2, atom_line(2, 2))


@pytest.mark.parametrize("keep", [12, -3])
def test_truncated_mid_line(tmp_path, keep):
    """Last line cut short; with keep=-3 it still has 12 values ('0.004' -> '0.')."""
    text, _ = three_frames()
    lines = text.splitlines(keepends=True)
    last = lines[atom_line(2, N - 1) - 1]
    assert last.endswith(" 0.004\n")
    cut = "".join(lines[: atom_line(2, N - 1) - 1]) + last[:keep]
    path = malformed(tmp_path, "cut_midline.dump", cut)
    for reader in (read_frames, dump_info):
        with pytest.raises(DumpError, match="middle of atom line 5 of 5") as e:
            reader(path)
        check_error(e.value, path, 2, atom_line(2, N - 1))


def test_zero_atoms_cut_in_atoms_header(tmp_path):
    text = frame_text(0, atoms_table(2, 0)) + frame_text(50, atoms_table(0, 50))
    path = malformed(tmp_path, "cut0.dump", text[: -len(" radius\n")])
    with pytest.raises(DumpError, match="ITEM: ATOMS") as e:
        read_frames(path)
    check_error(e.value, path, 1, 11 + 9)
    assert read_frames(malformed(tmp_path, "ok0.dump", text))[1].natoms == 0


def test_truncated_in_header(tmp_path):
    text, _ = three_frames()
    lines = text.splitlines(keepends=True)
    # frame 1 ends right after "ITEM: NUMBER OF ATOMS": 3 of its lines are present
    path = malformed(tmp_path, "cut_header.dump", "".join(lines[: FRAME_LINES + 3]))
    assert lines[FRAME_LINES + 2] == "ITEM: NUMBER OF ATOMS\n"
    for reader in (read_frames, dump_info):
        with pytest.raises(DumpError, match="ends inside the frame") as e:
            reader(path)
        check_error(e.value, path, 1, FRAME_LINES + 4)
    # cut inside the box bounds
    path = malformed(tmp_path, "cut_box.dump", "".join(lines[: FRAME_LINES + 6]))
    with pytest.raises(DumpError, match="box bounds") as e:
        read_frames(path)
    check_error(e.value, path, 1, FRAME_LINES + 7)


@pytest.mark.parametrize("style", ["lammps", "liggghts"])
def test_missing_value(tmp_path, style):
    text, _ = three_frames(style)
    lines = text.splitlines(keepends=True)
    bad = atom_line(1, 2)
    parts = lines[bad - 1].split()
    lines[bad - 1] = " ".join(parts[:-1]) + "\n"
    path = malformed(tmp_path, "missing.dump", "".join(lines))
    with pytest.raises(DumpError, match="11 values, expected 12") as e:
        read_frames(path)
    check_error(e.value, path, 1, bad)


def test_extra_value_compensated_by_missing_one(tmp_path):
    """Total token count right, but two lines wrong: still caught, at the first bad line."""
    text, _ = three_frames()
    lines = text.splitlines(keepends=True)
    a, b = atom_line(0, 1), atom_line(0, 3)
    lines[a - 1] = lines[a - 1].rstrip("\n") + " 7\n"
    lines[b - 1] = " ".join(lines[b - 1].split()[:-1]) + "\n"
    path = malformed(tmp_path, "shifted.dump", "".join(lines))
    with pytest.raises(DumpError, match="13 values") as e:
        read_frames(path)
    check_error(e.value, path, 0, a)


def test_non_numeric_value(tmp_path):
    text, _ = three_frames()
    lines = text.splitlines(keepends=True)
    bad = atom_line(0, 1)
    parts = lines[bad - 1].split()
    parts[4] = "abc"
    lines[bad - 1] = " ".join(parts) + "\n"
    path = malformed(tmp_path, "nonnum.dump", "".join(lines))
    with pytest.raises(DumpError, match="non-numeric value 'abc'") as e:
        read_frames(path)
    check_error(e.value, path, 0, bad)


def test_header_item_out_of_order(tmp_path):
    text, _ = three_frames()
    lines = text.splitlines(keepends=True)
    s = FRAME_LINES  # frame 1: swap NUMBER OF ATOMS and BOX BOUNDS blocks
    lines[s + 2 : s + 8] = lines[s + 4 : s + 8] + lines[s + 2 : s + 4]
    path = malformed(tmp_path, "order.dump", "".join(lines))
    with pytest.raises(DumpError, match="out of order") as e:
        read_frames(path)
    check_error(e.value, path, 1, s + 3)


def test_too_many_atom_lines(tmp_path):
    """NUMBER OF ATOMS smaller than the atom block: the next frame starts on an atom line."""
    text, _ = three_frames()
    lines = text.splitlines(keepends=True)
    lines[3] = f"{N - 1}\n"
    path = malformed(tmp_path, "count.dump", "".join(lines))
    with pytest.raises(DumpError, match="expected 'ITEM: TIMESTEP'") as e:
        read_frames(path)
    check_error(e.value, path, 1, atom_line(0, N - 1))


def test_too_few_atom_lines(tmp_path):
    """NUMBER OF ATOMS larger than the atom block: a header line lands in the block."""
    text, _ = three_frames()
    lines = text.splitlines(keepends=True)
    lines[3] = f"{N + 1}\n"
    path = malformed(tmp_path, "count.dump", "".join(lines))
    with pytest.raises(DumpError, match="expected an atom line") as e:
        read_frames(path)
    check_error(e.value, path, 0, FRAME_LINES + 1)


def test_non_integer_timestep(tmp_path):
    text, _ = three_frames()
    lines = text.splitlines(keepends=True)
    lines[2 * FRAME_LINES + 1] = "1.5e3\n"
    path = malformed(tmp_path, "ts.dump", "".join(lines))
    with pytest.raises(DumpError, match="integer timestep") as e:
        read_frames(path)
    check_error(e.value, path, 2, 2 * FRAME_LINES + 2)


def test_column_set_change(tmp_path):
    t = atoms_table(3, 0)
    other = COLS[:-1] + ["diameter"]
    text = frame_text(0, t) + frame_text(50, t, cols=other)
    path = malformed(tmp_path, "cols.dump", text)
    with pytest.raises(DumpError, match="column set changed") as e:
        read_frames(path)
    check_error(e.value, path, 1, 9 + 3 + 9)


@pytest.mark.parametrize("content", ["", "\n\n"])
def test_empty_file(tmp_path, content):
    path = malformed(tmp_path, "empty.dump", content)
    for reader in (read_frames, dump_info):
        with pytest.raises(DumpError, match="no frames") as e:
            reader(path)
        assert "empty.dump" in str(e.value) and e.value.frame == 0
    gz = malformed(tmp_path, "empty.dump.gz", content, compress=True)
    with pytest.raises(DumpError, match="no frames"):
        read_frames(gz)


def test_truncated_gzip_stream(tmp_path):
    text, _ = three_frames()
    raw = gzip.compress(text.encode())
    path = tmp_path / "cut.dump.gz"
    path.write_bytes(raw[: len(raw) * 2 // 3])
    with pytest.raises(DumpError) as e:
        read_frames(path)
    assert "cut.dump.gz" in str(e.value)


def test_dump_error_is_value_error():
    assert issubclass(DumpError, ValueError)


# --------------------------------------------------------------------------------------
# 3. real dumps from both engines
# --------------------------------------------------------------------------------------


def lammps_command() -> tuple[list[str], dict[str, str]] | None:
    """The PyPI wheel's lmp binary and an environment finding the mpich wheel's libmpi."""
    try:
        import lammps
    except ImportError:
        return None
    lmp = Path(lammps.__file__).parent / "lmp"
    if not lmp.exists():
        return None
    env = dict(os.environ)
    try:
        libs = [f for f in importlib.metadata.files("mpich") or [] if f.name == "libmpi.so.12"]
    except importlib.metadata.PackageNotFoundError:
        libs = []
    if libs:
        libdir = str(Path(libs[0].locate()).resolve().parent)
        env["LD_LIBRARY_PATH"] = os.pathsep.join(
            p for p in (libdir, env.get("LD_LIBRARY_PATH", "")) if p
        )
    return [str(lmp)], env


LAMMPS = lammps_command()
LIGGGHTS = shutil.which("liggghts")

LAMMPS_DECK = """\
units si
atom_style sphere
boundary p p fm
region box block 0 0.1 0 0.1 0 0.1 units box
create_box 1 box
region src block 0.01 0.09 0.01 0.09 0.02 0.09 units box
create_atoms 1 random 30 12345 src overlap 0.009 maxtry 100
set type 1 diameter 0.008
set type 1 density 2500
pair_style granular
pair_coeff * * hooke 40000 1 tangential linear_nohistory 1 0.5 damping velocity
comm_modify vel yes
fix 1 all nve/sphere
fix g all gravity 9.81 vector 0 0 -1
fix w all wall/gran granular hooke 40000 1 tangential linear_nohistory 1 0.5 damping velocity zplane 0.0 NULL
timestep 2e-6
dump d all custom 50 {dump} id type x y z vx vy vz omegax omegay omegaz radius
{modify}
run 100
{between}
run 100
"""

LIGGGHTS_DECK = """\
atom_style granular
atom_modify map array
boundary p p f
newton off
communicate single vel yes
units si
region reg block 0 0.1 0 0.1 0 0.1 units box
create_box 2 reg
neighbor 0.002 bin
neigh_modify delay 0
fix p1 all property/global kn peratomtypepair 2 40000 40000 40000 40000
fix p2 all property/global kt peratomtypepair 2 40000 40000 40000 40000
fix p3 all property/global gamman_abs peratomtypepair 2 1 1 1 1
fix p4 all property/global gammat_abs peratomtypepair 2 1 1 1 1
fix p5 all property/global coefficientFriction peratomtypepair 2 0.5 0.5 0.5 0.5
pair_style gran model hooke/stiffness tangential no_history absolute_damping on
pair_coeff * *
timestep 2e-6
fix w all wall/gran model hooke/stiffness tangential no_history primitive type 2 zplane 0.0 absolute_damping on
region lat block 0.01 0.09 0.01 0.09 0.02 0.05 units box
lattice sc 0.016
create_atoms 1 region lat
set group all diameter 0.008 density 2500
fix integr all nve/sphere
fix g all gravity 9.81 vector 0 0 -1
dump d all custom 50 dump.liggghts id type x y z vx vy vz omegax omegay omegaz radius
run 200
"""


def run_engine(cmd: list[str], deck: str, cwd: Path, env: dict[str, str] | None = None) -> None:
    (cwd / "in.deck").write_text(deck)
    proc = subprocess.run(
        cmd + ["-in", "in.deck", "-log", "none"],
        cwd=cwd,
        env=env,
        capture_output=True,
        text=True,
        timeout=60,
    )
    assert proc.returncode == 0, proc.stdout[-3000:] + proc.stderr[-3000:]


def check_falling(frames: list[Frame]) -> None:
    """Grains start at rest and fall freely (no contact yet).

    The engines print 6 significant digits, so z moves visibly only by the last frame
    (0.5 g t^2 = 8e-7 m after 200 steps); vz = -g t is visible from frame 1 on.
    """
    s = [f.sorted_by_id() for f in frames]
    for f in s:
        np.testing.assert_allclose(f["vz"], -9.81 * f.timestep * 2e-6, rtol=1e-4, atol=0)
    for a, b in zip(s, s[1:]):
        np.testing.assert_array_equal(a["id"], b["id"])
        assert np.all(b["z"] <= a["z"])
    assert np.all(s[-1]["z"] < s[0]["z"])


@pytest.mark.engine
@pytest.mark.skipif(LAMMPS is None, reason="LAMMPS wheel (lammps + mpich) not installed")
def test_real_lammps_gzip_with_time(tmp_path):
    cmd, env = LAMMPS
    deck = LAMMPS_DECK.format(dump="dump.lammps.gz", modify="dump_modify d time yes", between="")
    run_engine(cmd + ["-screen", "none"], deck, tmp_path, env)
    path = tmp_path / "dump.lammps.gz"
    assert path.read_bytes()[:2] == b"\x1f\x8b"
    with gzip.open(path, "rt") as fh:
        head = [next(fh) for _ in range(9)]
    assert head[0] == "ITEM: TIME\n" and head[2] == "ITEM: TIMESTEP\n"  # TIME comes first
    assert head[7].split()[1] == "1.0000000000000001e-01"  # %.16e bounds
    frames = read_frames(path)
    assert [f.timestep for f in frames] == [0, 50, 100, 150, 200]
    np.testing.assert_allclose([f.time for f in frames], [s * 2e-6 for s in (0, 50, 100, 150, 200)])
    for f in frames:
        assert f.natoms == 30 and f.names == COLS and f.boundary == ("pp", "pp", "fm")
        np.testing.assert_array_equal(f.box, [[0, 0.1]] * 3)
        np.testing.assert_array_equal(f["radius"], 0.004)
        np.testing.assert_array_equal(np.sort(f["id"]), np.arange(1, 31))
    assert not np.all(np.diff(frames[0]["id"]) > 0)  # LAMMPS did not sort the ids
    check_falling(frames)
    assert dump_info(path)["timesteps"] == [0, 50, 100, 150, 200]


@pytest.mark.engine
@pytest.mark.skipif(LAMMPS is None, reason="LAMMPS wheel (lammps + mpich) not installed")
def test_real_lammps_changing_atom_count(tmp_path):
    cmd, env = LAMMPS
    deck = LAMMPS_DECK.format(
        dump="dump.lammps",
        modify="",
        between="region top block INF INF INF INF 0.05 INF units box\ndelete_atoms region top compress no",
    )
    run_engine(cmd + ["-screen", "none"], deck, tmp_path, env)
    path = tmp_path / "dump.lammps"
    info = dump_info(path)
    assert info["timesteps"] == [0, 50, 100, 150, 200]
    assert info["atoms"][:3] == [30, 30, 30]
    assert 0 < info["atoms"][3] == info["atoms"][4] < 30
    frames = read_frames(path, sort_by_id=True)
    assert [f.natoms for f in frames] == info["atoms"]
    assert all(f.time is None for f in frames)
    assert np.all(frames[4]["z"] < 0.05)
    # survivors keep their id (delete_atoms ... compress no) and keep falling
    kept = np.isin(frames[2]["id"], frames[3]["id"])
    assert kept.sum() == frames[3].natoms
    assert np.all(frames[4]["z"] < frames[2]["z"][kept])
    check_falling(frames[3:])


@pytest.mark.engine
@pytest.mark.liggghts
@pytest.mark.skipif(LIGGGHTS is None, reason="LIGGGHTS (liggghts) not installed")
def test_real_liggghts(tmp_path):
    run_engine([LIGGGHTS], LIGGGHTS_DECK, tmp_path)
    path = tmp_path / "dump.liggghts"
    raw = path.read_text().splitlines(keepends=True)
    # the quirks the reader exists for: %g bounds, trailing spaces after names and values
    assert raw[5] == "0 0.1\n"
    assert raw[8] == "ITEM: ATOMS " + " ".join(COLS) + " \n"
    assert raw[9].endswith(" \n") and len(raw[9].split()) == len(COLS)
    frames = read_frames(path)
    assert [f.timestep for f in frames] == [0, 50, 100, 150, 200]
    for f in frames:
        assert f.natoms == 50 and f.names == COLS and f.boundary == ("pp", "pp", "ff")
        assert f.time is None and f.units is None
        np.testing.assert_array_equal(f.box, [[0, 0.1]] * 3)
        np.testing.assert_array_equal(f["radius"], 0.004)
        np.testing.assert_array_equal(f["type"], 1.0)
        np.testing.assert_array_equal(np.sort(f["id"]), np.arange(1, 51))
    # lattice sc 0.016 inside [0.01, 0.09]^2 x [0.02, 0.05]: two layers at z = 0.032, 0.048
    np.testing.assert_allclose(np.unique(frames[0]["z"]), [0.032, 0.048])
    check_falling(frames)
    assert dump_info(path)["atoms"] == [50] * 5


# --------------------------------------------------------------------------------------
# 4. the fast text path: every atom-block parser reads and rejects exactly the same
# --------------------------------------------------------------------------------------

import struct  # noqa: E402

from granflow.postproc import dump as dump_mod  # noqa: E402

PARSERS = dump_mod.available_parsers()  # the compiled kernel, polars, pyarrow, numpy


@pytest.fixture(params=PARSERS)
def parser(request, monkeypatch):
    monkeypatch.setenv("GRANFLOW_DUMP_PARSER", request.param)
    return request.param


@pytest.mark.parametrize("style", ["lammps", "liggghts"])
def test_fast_path_large_frames(tmp_path, parser, style):
    """3000-atom frames (several parser threads' blocks), both engines' spacing, changing
    counts, a 0-atom frame: the same float64 values as float() of every token."""
    counts = [3000, 2999, 0, 3001]
    tables = [atoms_table(n, 50 * k) for k, n in enumerate(counts)]
    text = "".join(frame_text(50 * k, t, style) for k, t in enumerate(tables))
    path = write(tmp_path / "big.dump", text)
    frames = read_frames(path)
    assert [f.natoms for f in frames] == counts
    blocks = text.split("ITEM: ATOMS")[1:]
    for f, block in zip(frames, blocks):
        rows = [line.split() for line in block.splitlines()[1:] if not line.startswith("ITEM")]
        rows = rows[: f.natoms]
        want = np.array([[float(v) for v in r] for r in rows]).reshape(f.natoms, len(COLS))
        for i, name in enumerate(COLS):
            np.testing.assert_array_equal(f[name], want[:, i])
            assert f[name].flags.writeable and f[name].flags.c_contiguous


def test_fast_path_liggghts_trailing_space_quirks(tmp_path, parser):
    """Trailing spaces, a missing trailing space on one line, padding with several spaces
    and a tab: all read as whitespace runs (the line-by-line path takes what the CSV
    parser refuses)."""
    t = atoms_table(6, 0)
    text = frame_text(0, t, "liggghts")
    lines = text.splitlines(keepends=True)
    lines[10] = lines[10].rstrip(" \n") + "\n"  # no trailing space on atom line 2
    lines[11] = "  " + lines[11].replace(" ", "   ", 2)  # padded
    lines[12] = lines[12].replace(" ", "\t", 1)
    f = next(iter_frames(write(tmp_path / "q.dump", "".join(lines))))
    assert_matches(f, t)


ERROR_CASES = {
    "short line": lambda ls: ls.__setitem__(11, " ".join(ls[11].split()[:-1]) + "\n"),
    "long line": lambda ls: ls.__setitem__(11, ls[11].rstrip("\n") + " 7\n"),
    "word": lambda ls: ls.__setitem__(12, ls[12].replace("0.004", "abc")),
    "blank line in atoms": lambda ls: ls.__setitem__(12, "\n"),
    "count too small": lambda ls: ls.__setitem__(3, "4\n"),
    "count too large": lambda ls: ls.__setitem__(3, "6\n"),
    "cut mid line": lambda ls: ls.__delitem__(slice(2 * FRAME_LINES - 1, None)) or ls.append("1 1 0."),
}


@pytest.mark.parametrize("style", ["lammps", "liggghts"])
@pytest.mark.parametrize("case", sorted(ERROR_CASES))
def test_fast_path_errors_match_line_by_line(tmp_path, monkeypatch, style, case):
    """Each parser raises the DumpError the line-by-line (numpy) reader raises."""
    text, _ = three_frames(style)
    lines = text.splitlines(keepends=True)
    ERROR_CASES[case](lines)
    path = write(tmp_path / "bad.dump", "".join(lines))
    got = {}
    for name in PARSERS:
        monkeypatch.setenv("GRANFLOW_DUMP_PARSER", name)
        with pytest.raises(DumpError) as e:
            read_frames(path)
        got[name] = str(e.value)
    assert len(set(got.values())) == 1, got


def test_unknown_parser_is_refused(tmp_path, monkeypatch):
    monkeypatch.setenv("GRANFLOW_DUMP_PARSER", "fortran")
    with pytest.raises(ValueError, match="GRANFLOW_DUMP_PARSER"):
        read_frames(write(tmp_path / "d", three_frames()[0]))


def _first_atom(frame: Frame) -> float:
    return float(frame["x"].sum())


@pytest.mark.parametrize("compress", [False, True])
def test_map_frames_matches_serial(tmp_path, compress):
    counts = [40, 41, 0, 39, 40, 38, 42]
    tables = [atoms_table(n, 50 * k) for k, n in enumerate(counts)]
    text = frame_text(0, tables[0], units="si", time=0.0) + "".join(
        frame_text(50 * k, t, "liggghts", time=k * 1e-4) for k, t in enumerate(tables) if k)
    path = write(tmp_path / "m.dump", text.replace("radius \n", "radius\n", 1)
                 .replace("ITEM: ATOMS id type x y z vx vy vz omegax omegay omegaz radius\n",
                          "ITEM: ATOMS id type x y z vx vy vz omegax omegay omegaz radius \n"),
                 compress)
    serial = [_first_atom(f) for f in iter_frames(path)]
    assert dump_mod.map_frames(_first_atom, path, processes=2) == serial
    units = dump_mod.map_frames(_units_of, path, processes=2)
    assert units == [("si", k) for k in range(len(counts))]


def _units_of(frame: Frame) -> tuple:
    return frame.units, frame.index


def test_map_frames_reports_the_global_frame_and_line(tmp_path):
    text, _ = three_frames()
    lines = text.splitlines(keepends=True)
    bad = atom_line(2, 1)
    lines[bad - 1] = lines[bad - 1].replace("0.004", "abc")
    path = write(tmp_path / "bad.dump", "".join(lines))
    with pytest.raises(DumpError, match="non-numeric value 'abc'") as e:
        dump_mod.map_frames(_first_atom, path, processes=2)
    check_error(e.value, path, 2, bad)


# --------------------------------------------------------------------------------------
# 5. binary dumps, written by the engines
# --------------------------------------------------------------------------------------

BINARY_DECK = LAMMPS_DECK.replace(
    "dump d all custom 50 {dump} id type x y z vx vy vz omegax omegay omegaz radius",
    "dump d all custom 50 dump.txt id type x y z vx vy vz omegax omegay omegaz radius\n"
    "dump b all custom 50 dump.bin id type x y z vx vy vz omegax omegay omegaz radius\n"
    "dump_modify d units yes time yes\n"
    "dump_modify b units yes time yes",
).format(dump="", modify="", between="")


@pytest.fixture(scope="module")
def lammps_binary(tmp_path_factory) -> Path:
    if LAMMPS is None:
        pytest.skip("LAMMPS wheel (lammps + mpich) not installed")
    cmd, env = LAMMPS
    where = tmp_path_factory.mktemp("binary")
    run_engine(cmd + ["-screen", "none"], BINARY_DECK, where, env)
    return where


@pytest.mark.engine
def test_real_lammps_binary_matches_text(lammps_binary):
    """The same run dumped twice: binary holds the doubles, text %g (6 digits) of them."""
    txt, binp = lammps_binary / "dump.txt", lammps_binary / "dump.bin"
    raw = binp.read_bytes()
    assert raw[:18] == struct.pack("<q", -10) + b"DUMPCUSTOM"  # the magic LAMMPS writes
    assert dump_mod.dump_format(binp) == "binary" and dump_mod.dump_format(txt) == "text"
    a, b = read_frames(txt), read_frames(binp)
    assert [f.timestep for f in b] == [f.timestep for f in a] == [0, 50, 100, 150, 200]
    for fa, fb in zip(a, b):
        assert fb.names == fa.names == COLS
        assert (fb.natoms, fb.boundary, fb.units, fb.tilt) == (fa.natoms, fa.boundary, "si", None)
        assert fa.units == "si"
        assert fb.time == pytest.approx(fa.time, rel=1e-12, abs=0)  # text: %g-like digits
        np.testing.assert_array_equal(fb.box, fa.box)  # %.16e: exact
        for name in ("id", "type", "radius"):
            np.testing.assert_array_equal(fb[name], fa[name])
        for name in COLS:
            # %g keeps 6 significant digits: |text - double| <= 5e-6 |double|
            np.testing.assert_allclose(fa[name], fb[name], rtol=5e-6, atol=0)
            assert fb[name].flags.c_contiguous and fb[name].dtype == np.float64
    check_falling(b)
    info_t, info_b = dump_info(txt), dump_info(binp)
    assert {**info_b, "path": ""} == {**info_t, "path": ""}
    assert dump_mod.map_frames(_first_atom, binp, processes=2) == [_first_atom(f) for f in b]


@pytest.mark.engine
def test_real_lammps_binary_truncated(lammps_binary, tmp_path):
    binp = lammps_binary / "dump.bin"
    starts = dump_mod.frame_offsets(binp)
    assert [s.timestep for s in starts] == [0, 50, 100, 150, 200]
    raw = binp.read_bytes()
    size = len(raw) - starts[-1].offset  # bytes per frame
    for cut, what in ((starts[3].offset + size // 2, "atoms"),  # in the atom values
                      (starts[3].offset + 30, "reading the"),  # in the header
                      (starts[3].offset + 4, "timestep")):
        path = tmp_path / f"cut{cut}.bin"
        path.write_bytes(raw[:cut])
        for reader in (read_frames, dump_info):
            with pytest.raises(DumpError, match="ends inside the frame") as e:
                reader(path)
            assert e.value.frame == 3 and e.value.line is None
            assert what in str(e.value) and path.name in str(e.value)
            assert f"frame 3, byte {e.value.offset}:" in str(e.value)
            assert starts[3].offset <= e.value.offset <= cut
        assert [f.timestep for f in itertools.islice(iter_frames(path), 3)] == [0, 50, 100]


@pytest.mark.engine
def test_binary_garbage_after_frames(lammps_binary, tmp_path):
    path = tmp_path / "junk.bin"
    path.write_bytes((lammps_binary / "dump.bin").read_bytes() + b"ITEM: TIMESTEP\n")
    with pytest.raises(DumpError, match="frame 5, byte") as e:
        read_frames(path)
    assert "DUMPCUSTOM" in str(e.value)


@pytest.mark.engine
def test_truncate_dump_binary_and_resume_join(lammps_binary, tmp_path):
    """runner.truncate_dump cuts a binary dump at the restart step, a torn frame with it,
    and keeps the kept frames aside (LAMMPS rewrites a binary dump: no append)."""
    from granflow import runner

    raw = (lammps_binary / "dump.bin").read_bytes()
    starts = dump_mod.frame_offsets(lammps_binary / "dump.bin")
    path = tmp_path / "dump.atoms.bin"
    path.write_bytes(raw[: starts[4].offset - 100])  # killed while writing frame 3 (step 150)
    runner.truncate_dump(path, 200)  # the restart is at step 200: frame 3 is torn, cut it
    part = path.with_name(path.name + rundir.DUMP_PART)
    assert not path.exists() and part.read_bytes() == raw[: starts[3].offset]
    path.write_bytes(raw[starts[3].offset:])  # what the resumed engine writes from step 150
    runner.join_resumed_dump(path)
    assert path.read_bytes() == raw and not part.exists()
    assert [f.timestep for f in iter_frames(path)] == [0, 50, 100, 150, 200]
    runner.truncate_dump(path, 100)  # an intact file: cut before step 100
    assert part.read_bytes() == raw[: starts[2].offset]
    runner.join_resumed_dump(path)  # the engine never started: the frames come back
    assert path.read_bytes() == raw[: starts[2].offset]


def test_truncate_dump_text_with_time_items(tmp_path):
    """A text dump is cut in place before the frame's first header item (TIME, not
    TIMESTEP), so no dangling 'ITEM: TIME' is left for the resumed run."""
    from granflow import runner

    t = atoms_table(3, 0)
    frames = [frame_text(s, t, time=s * 1e-4) for s in (0, 50, 100)]
    path = write(tmp_path / "dump.atoms", "".join(frames) + frames[0][:40])
    runner.truncate_dump(path, 100)
    assert path.read_text() == "".join(frames[:2])
    runner.truncate_dump(path, 500)  # nothing at or after 500: untouched
    assert path.read_text() == "".join(frames[:2])


@pytest.mark.engine
@pytest.mark.liggghts
@pytest.mark.skipif(LIGGGHTS is None, reason="LIGGGHTS (liggghts) not installed")
def test_real_liggghts_binary(tmp_path):
    """LIGGGHTS 3.8 writes the pre-2019 LAMMPS layout: no magic, no column names."""
    deck = LIGGGHTS_DECK.replace(
        "dump d all custom 50 dump.liggghts",
        "dump b all custom 50 dump.bin id type x y z vx vy vz omegax omegay omegaz radius\n"
        "dump d all custom 50 dump.liggghts")
    run_engine([LIGGGHTS], deck, tmp_path)
    binp = tmp_path / "dump.bin"
    assert dump_mod.dump_format(binp) == "binary-legacy"
    assert struct.unpack("<q", binp.read_bytes()[:8])[0] == 0  # the first timestep, no magic
    assert dump_info(binp)["columns"] == [f"c{k}" for k in range(1, 13)]
    a, b = read_frames(tmp_path / "dump.liggghts"), read_frames(binp, columns=COLS)
    assert [f.timestep for f in b] == [f.timestep for f in a] == [0, 50, 100, 150, 200]
    for fa, fb in zip(a, b):
        assert fb.names == COLS and fb.boundary == fa.boundary == ("pp", "pp", "ff")
        np.testing.assert_array_equal(fb.box, fa.box)
        for name in COLS:
            np.testing.assert_allclose(fa[name], fb[name], rtol=5e-6, atol=0)
    check_falling(b)
    with pytest.raises(DumpError, match="12 values per atom but 3 column names"):
        read_frames(binp, columns=["id", "x", "y"])


@pytest.mark.skipif("c" not in PARSERS, reason="no C compiler: the kernel is not built")
def test_kernel_converts_like_float():
    """The compiled kernel gives float()'s double for every spelling the engines print
    (and more digits than the fast path takes), and refuses what float()/loadtxt refuse."""
    rng = np.random.default_rng(0)
    x = np.concatenate([rng.standard_normal(5000) * 10.0 ** rng.integers(-300, 300, 5000),
                        rng.random(5000), [0.0, -0.0, 5e-324, 1.7976931348623157e308]])
    for fmt in ("%g", "%.15e", "%.17g", "%.6f", "%d"):
        vals = x if fmt != "%d" else np.round(x[:5000] * 1e6 % 1e9)
        text = "".join(f"{fmt % v} {fmt % -v}\n" for v in vals).encode()
        got = dump_mod._parse_c(text, len(vals), ["a", "b"], False)
        want = np.array([float(t) for t in text.split()]).reshape(-1, 2)
        np.testing.assert_array_equal(got["a"], want[:, 0])
        np.testing.assert_array_equal(np.signbit(got["b"]), np.signbit(want[:, 1]))
    for tok in ("inf", "-Infinity", "NaN", "1e400", "1e-400", "9007199254740993", "1E+05"):
        got = dump_mod._parse_c(f"1 {tok}\n".encode(), 1, ["a", "b"], False)["b"][0]
        assert got == float(tok) or (np.isnan(got) and np.isnan(float(tok))), tok
    for tok in (".", "-", "1e", "e5", "1.2.3", "0x1", "1,5", "1d5", "nan(1)", "--1", "1_0"):
        assert dump_mod._parse_c(f"1 {tok}\n".encode(), 1, ["a", "b"], False) is None, tok


def test_without_a_compiler_the_reader_falls_back(tmp_path):
    code = ("from granflow.postproc import dump, dump_kernel; "
            "print(dump_kernel.kernel() is None, dump.text_parser())")
    env = {**os.environ, "CC": str(tmp_path / "no-such-cc"), "XDG_CACHE_HOME": str(tmp_path)}
    env.pop("GRANFLOW_DUMP_PARSER", None)
    out = subprocess.run([sys.executable, "-c", code], env=env, capture_output=True,
                         text=True, timeout=60)
    assert out.returncode == 0, out.stderr
    none, parser = out.stdout.split()
    assert none == "True" and parser == dump_mod.available_parsers()[1]


@pytest.mark.parametrize("gzip_on_path", [True, False])
def test_gzip_by_pipe_or_module(tmp_path, monkeypatch, gzip_on_path):
    """gzip -dc in a second process when gzip is on PATH, else Python's gzip module:
    the same frames, and a cut stream is a DumpError either way."""
    if not gzip_on_path:
        monkeypatch.setenv("PATH", str(tmp_path))  # no gzip executable there
    elif shutil.which("gzip") is None:
        pytest.skip("no gzip executable")
    text, tables = three_frames("liggghts", n=400)
    path = write(tmp_path / "d.gz", text, compress=True)
    frames = read_frames(path)
    assert [f.timestep for f in frames] == [0, 50, 100]
    assert_matches(frames[2], tables[2])
    raw = path.read_bytes()
    cut = tmp_path / "cut.gz"
    cut.write_bytes(raw[: len(raw) * 2 // 3])
    with pytest.raises(DumpError, match="cut.gz"):
        read_frames(cut)
