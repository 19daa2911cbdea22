"""A triangle mesh and its ASCII STL file (read and written through meshio).

``Mesh`` holds node coordinates and triangles (node indices); ``write_stl`` writes it as
ASCII STL atomically (through :mod:`granflow.core.io`), ``read_stl`` reads an STL back and
raises :class:`MeshError` when the file does not parse.
"""

from __future__ import annotations

import tempfile
import warnings
from dataclasses import dataclass
from pathlib import Path

import numpy as np

from granflow.core.errors import GranflowError
from granflow.core.io import atomic_write_bytes

__all__ = ["MeshError", "Mesh", "write_stl", "read_stl"]


class MeshError(GranflowError, ValueError):
    """A mesh (or a mesh argument) broke a rule; the message names the mesh and the rule."""


@dataclass(frozen=True)
class Mesh:
    """Triangle mesh: ``points`` (n, 3) float coordinates, ``triangles`` (m, 3) int node indices.

    A triangle's normal is (p1 − p0) × (p2 − p0) (right-hand rule on its node order).
    """

    points: np.ndarray
    triangles: np.ndarray

    def __post_init__(self) -> None:
        object.__setattr__(self, "points", np.asarray(self.points, dtype=float).reshape(-1, 3))
        object.__setattr__(self, "triangles", np.asarray(self.triangles, dtype=np.int64).reshape(-1, 3))

    def corners(self) -> np.ndarray:
        """(m, 3, 3): the three corners of each triangle."""
        return self.points[self.triangles]

    def cross(self) -> np.ndarray:
        """(m, 3): (p1 − p0) × (p2 − p0), whose length is twice the triangle's area."""
        c = self.corners()
        return np.cross(c[:, 1] - c[:, 0], c[:, 2] - c[:, 0])

    def areas(self) -> np.ndarray:
        return 0.5 * np.linalg.norm(self.cross(), axis=1)

    def normals(self) -> np.ndarray:
        """(m, 3) unit normals (NaN rows for zero-area triangles)."""
        c = self.cross()
        n = np.linalg.norm(c, axis=1, keepdims=True)
        with np.errstate(invalid="ignore", divide="ignore"):
            return c / n

    def bounds(self) -> np.ndarray:
        """(3, 2): [[xmin, xmax], [ymin, ymax], [zmin, zmax]]."""
        return np.column_stack([self.points.min(axis=0), self.points.max(axis=0)])

    def scale(self) -> float:
        """Length of the bounding-box diagonal (the reference length for tolerances)."""
        b = self.bounds()
        return float(np.linalg.norm(b[:, 1] - b[:, 0])) if self.points.size else 0.0


def write_stl(mesh: Mesh, path: str | Path) -> Path:
    """Write ``mesh`` as an ASCII STL file, atomically (whole or not at all).

    meshio writes to a path, so the text is rendered in a private temporary folder, then
    handed to :func:`granflow.core.io.atomic_write_bytes` (temp file beside ``path``, fsync,
    rename). Coordinates keep Python's shortest round-trip repr of each float64, so
    nodes shared by neighbouring facets stay identical in the file (LIGGGHTS merges nodes
    closer than its ``precision``, 1e-8 by default).
    """
    import meshio

    path = Path(path)
    with tempfile.TemporaryDirectory() as tmp:
        tmp_file = Path(tmp) / "mesh.stl"
        meshio.write(tmp_file, meshio.Mesh(mesh.points, [("triangle", mesh.triangles)]),
                     file_format="stl", binary=False)
        atomic_write_bytes(path, tmp_file.read_bytes())
    return path


def read_stl(path: str | Path, *, name: str | None = None) -> Mesh:
    """Read an STL file (ASCII or binary) through meshio; coincident nodes come back merged.

    Raises :class:`MeshError` naming the file when it is missing, does not parse, or
    holds no triangles.
    """
    import meshio

    path = Path(path)
    label = name or path.name
    if not path.is_file():
        raise MeshError(f"mesh {label!r}: STL file {path} does not exist")
    try:
        with warnings.catch_warnings():
            warnings.simplefilter("ignore")
            m = meshio.read(path, file_format="stl")
    except Exception as exc:  # meshio raises ReadError, ValueError, IndexError... on garbage
        raise MeshError(f"mesh {label!r}: STL file {path} does not parse ({type(exc).__name__}: {exc})") from exc
    tris = [c.data for c in m.cells if c.type == "triangle"]
    if not tris or sum(len(t) for t in tris) == 0:
        raise MeshError(f"mesh {label!r}: STL file {path} holds no triangles")
    points = np.asarray(m.points, dtype=float)
    if points.ndim != 2 or points.shape[1] != 3 or not np.all(np.isfinite(points)):
        raise MeshError(f"mesh {label!r}: STL file {path} has non-finite or non-3D vertices")
    return Mesh(points, np.concatenate(tris))
