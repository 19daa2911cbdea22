"""Dump columns as VTK arrays, and the VTK files of an export (pure functions + meshio).

:func:`group_columns` turns a dump's column names into a :class:`Layout`: which columns
are the points and which become which named point-data array. It looks at names only,
so it is decided once per column set and unit-tested without a dump:

* ``x y z`` -> the points (else ``xu yu zu``, else the scaled ``xs ys zs`` / ``xsu ysu
  zsu``, converted with the frame's box); a 2D dump without ``z`` gets z = 0;
* ``vx vy vz`` -> ``velocity``, ``omegax ..`` -> ``omega``, ``fx ..`` -> ``force``,
  ``tqx ..`` -> ``torque``, ``ix iy iz`` -> ``image`` (integers), ``angmomx ..`` ->
  ``angmom``, ``mux ..`` -> ``dipole``; the position columns not used as points ->
  ``position`` / ``unwrapped`` / ``scaled`` / ``scaled_unwrapped``. A vector whose z
  is missing (2D) gets z = 0; one missing x or y stays scalars;
* ``name[1] name[2] name[3]`` (the LAMMPS header style) or ``name_1 name_2 name_3`` of a
  compute, fix, variable or custom property (``c_``, ``f_``, ``v_``, ``d_``, ``i_``,
  ``d2_``, ``i2_``) -> one vector named ``name``; other element counts stay scalars,
  ``name[k]`` written ``name_k``;
* the per-atom arrays of known wall fixes (``wall_fixes``, read from a run's deck):
  LAMMPS ``fix ID wall/gran ... contacts`` writes ``f_ID[1..8]`` = contact flag, force
  exerted by the wall (3), contact point (3), radius (LAMMPS doc ``fix wall/gran``) ->
  ``ID_contact``, ``ID_force``, ``ID_contact_point``, ``ID_contact_radius``; LIGGGHTS
  ``store_force yes`` writes the property/atom ``force_ID`` -> ``f_force_ID[1..3]`` ->
  ``ID_force``;
* ``id``, ``mol`` -> int64, ``type``, ``proc``, ``procp1`` -> int32; every other column
  (``radius``, ``diameter``, ``mass``, ``c_nc`` ...) a float64 scalar.

A frame is written as a VTK XML unstructured grid (``.vtu``) of one vertex cell per
grain; the time index is a ParaView ``.pvd`` collection (a few lines of XML).
"""

from __future__ import annotations

import re
from dataclasses import dataclass, field
from pathlib import Path
from typing import Iterable, Mapping, Sequence
from xml.sax.saxutils import quoteattr

import numpy as np

from .errors import AnalysisError

#: Point sets, in order of preference for the points, with the vector name each gets
#: when another set is the points.
POSITION_SETS: tuple[tuple[str, tuple[str, str, str]], ...] = (
    ("position", ("x", "y", "z")),
    ("unwrapped", ("xu", "yu", "zu")),
    ("scaled", ("xs", "ys", "zs")),
    ("scaled_unwrapped", ("xsu", "ysu", "zsu")),
)
_SCALED = {"scaled", "scaled_unwrapped"}

#: Per-atom vectors the engines write as three named columns.
KNOWN_VECTORS: tuple[tuple[str, tuple[str, str, str]], ...] = (
    ("velocity", ("vx", "vy", "vz")),
    ("omega", ("omegax", "omegay", "omegaz")),
    ("force", ("fx", "fy", "fz")),
    ("torque", ("tqx", "tqy", "tqz")),
    ("image", ("ix", "iy", "iz")),
    ("angmom", ("angmomx", "angmomy", "angmomz")),
    ("dipole", ("mux", "muy", "muz")),
)

#: Integer columns and their dtype (the reader gives every column as float64).
INTEGER_COLUMNS = {"id": "int64", "mol": "int64", "type": "int32", "proc": "int32",
                   "procp1": "int32", "ix": "int32", "iy": "int32", "iz": "int32"}

_ARRAY_BRACKET = re.compile(r"^((?:[cfvdi]|d2|i2)_.+)\[(\d+)\]$")
_ARRAY_UNDERSCORE = re.compile(r"^((?:[cfvdi]|d2|i2)_.+)_(\d+)$")

#: Roles of the elements of a wall fix's per-atom array: kind -> [(suffix, indices)].
WALL_ARRAYS: dict[str, tuple[str, tuple[tuple[str, tuple[int, ...]], ...]]] = {
    # LAMMPS fix wall/gran ... contacts: f_ID[1..8]
    "contacts": ("f_{id}", (("contact", (1,)), ("force", (2, 3, 4)),
                            ("contact_point", (5, 6, 7)), ("contact_radius", (8,)))),
    # LIGGGHTS fix wall/gran ... store_force yes: fix property/atom force_ID, f_force_ID[1..3]
    "store_force": ("f_force_{id}", (("force", (1, 2, 3)),)),
}


@dataclass(frozen=True)
class Field:
    """One point-data array: its VTK name, the dump columns of its components (None: a
    component the dump lacks, written as 0) and its dtype."""

    name: str
    columns: tuple[str | None, ...]
    dtype: str = "float64"

    @property
    def is_vector(self) -> bool:
        return len(self.columns) == 3


@dataclass(frozen=True)
class Layout:
    """Where a frame's points come from (``scaled``: box fractions) and its arrays."""

    points: tuple[str, str, str | None]
    scaled: bool = False
    fields: tuple[Field, ...] = field(default_factory=tuple)

    def field(self, name: str) -> Field:
        return next(f for f in self.fields if f.name == name)


class LayoutError(AnalysisError):
    """The columns hold no point positions (an AnalysisError: the CLI prints it as one
    line and exits 2)."""


def array_element(name: str) -> tuple[str, int] | None:
    """``("c_f", 2)`` for ``c_f[2]`` or ``c_f_2`` (a compute/fix/variable/property array
    element), else None."""
    m = _ARRAY_BRACKET.match(name) or _ARRAY_UNDERSCORE.match(name)
    return (m.group(1), int(m.group(2))) if m else None


def vtk_name(column: str) -> str:
    """A column name as a VTK array name: ``f_x[2]`` -> ``f_x_2`` (brackets trouble
    ParaView's Calculator)."""
    return re.sub(r"\[(\d+)\]", r"_\1", column)


def _vector(names: set[str], comps: Sequence[str]) -> tuple[str | None, ...] | None:
    """The components of a known vector if x and y are there (z may be missing: 2D)."""
    x, y, z = comps
    if x in names and y in names:
        return (x, y, z if z in names else None)
    return None


def group_columns(names: Sequence[str], wall_fixes: Mapping[str, str] | None = None) -> Layout:
    """The :class:`Layout` of a dump with these columns (see the module docstring).

    ``wall_fixes`` maps a fix ID to the kind of per-atom array it writes (a key of
    :data:`WALL_ARRAYS`). Raises :class:`LayoutError` when no ``x y`` (or ``xu``,
    ``xs``, ``xsu`` pair) is among the columns.
    """
    have = set(names)
    used: set[str] = set()
    fields: list[Field] = []

    def add(name: str, columns: tuple[str | None, ...], dtype: str = "float64") -> None:
        taken = {f.name for f in fields}
        base, k = name, 2
        while name in taken:  # a dump column named like a vector: keep both
            name, k = f"{base}_{k}", k + 1
        fields.append(Field(name, columns, dtype))
        used.update(c for c in columns if c is not None)

    points, scaled = None, False
    for vec, comps in POSITION_SETS:
        cols = _vector(have, comps)
        if cols is None:
            continue
        if points is None:
            points, scaled = cols, vec in _SCALED
            used.update(c for c in cols if c is not None)
        else:
            add(vec, cols)
    if points is None:
        raise LayoutError("no point positions among the columns (x y [z], xu yu, xs ys or "
                          f"xsu ysu): {' '.join(names) or 'none'}")
    for vec, comps in KNOWN_VECTORS:
        cols = _vector(have, comps)
        if cols is not None:
            add(vec, cols, "int32" if vec == "image" else "float64")

    # per-atom arrays: name -> {index: column}
    arrays: dict[str, dict[int, str]] = {}
    for col in names:
        el = array_element(col)
        if el is not None and col not in used:
            arrays.setdefault(el[0], {})[el[1]] = col
    for fix_id, kind in (wall_fixes or {}).items():
        pattern, roles = WALL_ARRAYS[kind]
        elements = arrays.get(pattern.format(id=fix_id), {})
        for suffix, idx in roles:
            if all(i in elements for i in idx):
                add(f"{fix_id}_{suffix}", tuple(elements[i] for i in idx))
    for base, elements in arrays.items():
        if set(elements) == {1, 2, 3} and not used & set(elements.values()):
            add(base, (elements[1], elements[2], elements[3]))

    for col in names:  # the rest, in file order
        if col not in used:
            add(vtk_name(col), (col,), INTEGER_COLUMNS.get(col, "float64"))
    return Layout(points, scaled, tuple(fields))


def unscale(s: np.ndarray, box: np.ndarray, tilt: np.ndarray | None) -> np.ndarray:
    """Box fractions (``xs ys zs``, shape (n, 3)) as coordinates. For a triclinic box the
    dump's bounds are LAMMPS's bounding box (``Howto triclinic``), undone here."""
    (xlo, xhi), (ylo, yhi), (zlo, zhi) = box
    xy = xz = yz = 0.0
    if tilt is not None:
        xy, xz, yz = tilt
        xlo -= min(0.0, xy, xz, xy + xz)
        xhi -= max(0.0, xy, xz, xy + xz)
        ylo -= min(0.0, yz)
        yhi -= max(0.0, yz)
    xs, ys, zs = s.T
    return np.column_stack([xlo + xs * (xhi - xlo) + ys * xy + zs * xz,
                            ylo + ys * (yhi - ylo) + zs * yz,
                            zlo + zs * (zhi - zlo)])


def _stack(columns: Mapping[str, np.ndarray], cols: Sequence[str | None], n: int,
           dtype: str) -> np.ndarray:
    parts = [np.zeros(n) if c is None else columns[c] for c in cols]
    arr = parts[0] if len(parts) == 1 else np.column_stack(parts)
    if dtype != "float64":
        arr = np.rint(arr).astype(dtype)  # integers the reader holds as float64
    return np.ascontiguousarray(arr)


def frame_arrays(columns: Mapping[str, np.ndarray], natoms: int, layout: Layout,
                 box: np.ndarray | None = None, tilt: np.ndarray | None = None,
                 ) -> tuple[np.ndarray, dict[str, np.ndarray]]:
    """(points (n, 3) float64, point data) of one frame's columns under ``layout``."""
    points = _stack(columns, layout.points, natoms, "float64").reshape(natoms, 3)
    if layout.scaled:
        if box is None:
            raise LayoutError("scaled positions need the box")
        points = unscale(points, box, tilt)
    data = {f.name: _stack(columns, f.columns, natoms, f.dtype) for f in layout.fields}
    for f in layout.fields:
        if f.is_vector:
            data[f.name] = data[f.name].reshape(natoms, 3)
    return points, data


def points_mesh(points: np.ndarray, point_data: Mapping[str, np.ndarray]):
    """A meshio mesh of one vertex cell per point."""
    import meshio

    cells = [("vertex", np.arange(len(points), dtype=np.int64).reshape(-1, 1))]
    return meshio.Mesh(points, cells, point_data=dict(point_data))


def write_vtu(path: str | Path, mesh, compress: bool = False) -> None:
    """Write a meshio mesh as a VTK XML unstructured grid: base64 binary, zlib-compressed
    with ``compress`` (about 10 times slower to write; float data shrinks little)."""
    import meshio

    meshio.write(path, mesh, file_format="vtu", compression="zlib" if compress else None)


# --------------------------------------------------------------------------------------
# walls
# --------------------------------------------------------------------------------------


@dataclass(frozen=True)
class Plane:
    """A flat wall ``axis = position`` (a fix wall/gran xplane/yplane/zplane)."""

    name: str
    axis: int  # 0 x, 1 y, 2 z
    position: float


def plane_corners(plane: Plane, box: np.ndarray) -> np.ndarray:
    """The 4 corners (4, 3) of ``plane`` across the box, in order around the quad."""
    a, b = [k for k in range(3) if k != plane.axis]
    corners = np.zeros((4, 3))
    for i, (ua, ub) in enumerate(((0, 0), (1, 0), (1, 1), (0, 1))):
        corners[i, plane.axis] = plane.position
        corners[i, a] = box[a][ua]
        corners[i, b] = box[b][ub]
    return corners


def planes_mesh(planes: Sequence[Plane], box: np.ndarray, two_d: bool = False):
    """The flat walls as one mesh: a quad each across the box (3D), or a line at z = 0
    (2D: a y or x plane seen edge-on); cell data ``wall`` numbers them in order."""
    import meshio

    pts, cells = [], []
    for plane in planes:
        if two_d:
            if plane.axis == 2:
                continue
            c = plane_corners(plane, box)[:2]
            c[:, 2] = 0.0
        else:
            c = plane_corners(plane, box)
        cells.append(np.arange(len(c)) + sum(len(p) for p in pts))
        pts.append(c)
    if not pts:
        return None
    kind = "line" if two_d else "quad"
    return meshio.Mesh(np.concatenate(pts), [(kind, np.array(cells))],
                       cell_data={"wall": [np.arange(len(cells), dtype=np.int32)]})


def stl_mesh(path: str | Path):
    """An STL wall mesh (ASCII or binary) read with meshio: its triangles only."""
    import warnings

    import meshio

    with warnings.catch_warnings():  # meshio's binary-or-ASCII probe overflows on ASCII
        warnings.simplefilter("ignore", RuntimeWarning)
        m = meshio.read(path, file_format="stl")
    tri = [c.data for c in m.cells if c.type == "triangle"]
    if not tri:
        raise ValueError(f"{path}: no triangles in the STL file")
    return meshio.Mesh(m.points, [("triangle", np.concatenate(tri))])


# --------------------------------------------------------------------------------------
# the time index
# --------------------------------------------------------------------------------------


def _num(t: float) -> str:
    """A time as the shortest text that reads back the same (an integer step as such)."""
    return str(int(t)) if isinstance(t, (int, np.integer)) else repr(float(t))


def pvd_text(entries: Iterable[tuple[float, str]]) -> str:
    """A ParaView collection: one ``<DataSet timestep=T file=F/>`` per (time, file)."""
    lines = ['<?xml version="1.0"?>',
             '<VTKFile type="Collection" version="0.1" byte_order="LittleEndian">',
             "  <Collection>"]
    lines += [f'    <DataSet timestep="{_num(t)}" group="" part="0" file={quoteattr(f)}/>'
              for t, f in entries]
    lines += ["  </Collection>", "</VTKFile>", ""]
    return "\n".join(lines)
