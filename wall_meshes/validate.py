"""Checks a wall mesh before a run, so a bad mesh fails here with a clear message instead of
inside LIGGGHTS (whose ``fix mesh/surface`` halts on duplicate elements, angles below
0.018°, more than 5 neighbours per element and element centres outside the box).

Rules (each :class:`MeshError` names the mesh and the rule it broke):

1. finite coordinates, triangle indices within the node list, at least one triangle;
2. no degenerate triangle: area ≥ ``area_rtol`` · scale² (scale = bounding-box diagonal)
   and smallest angle ≥ ``min_angle_deg`` (default 0.5°, LIGGGHTS's soft limit);
3. no duplicate triangle (same three nodes after merging nodes closer than
   ``merge_rtol`` · scale, in any order);
4. consistent orientation: no directed edge used twice, i.e. two triangles sharing an
   edge run it in opposite directions (their normals agree); an edge shared by more than
   two triangles is refused (non-manifold);
5. ``closed=True``: every edge shared by exactly two triangles;
6. ``normal`` given (planar walls): every triangle's unit normal within 1e-6 of it;
7. ``box`` given ((3, 2) lows and highs): every node inside it, with an absolute
   tolerance ``box_tol`` (default 1e-9 · scale). LIGGGHTS only warns for nodes outside.

Written with numpy rather than trimesh (not a dependency): edge counting is a sort and a
``np.unique`` over 3m edges, and the messages must name the project's rules.
"""

from __future__ import annotations

from pathlib import Path

import numpy as np

from .mesh import Mesh, MeshError, read_stl

__all__ = ["MeshError", "validate_mesh", "validate_stl", "merged_triangles"]


def merged_triangles(mesh: Mesh, merge_tol: float) -> np.ndarray:
    """Triangles re-indexed onto nodes merged when closer than ``merge_tol`` (grid rounding)."""
    if merge_tol <= 0:
        return mesh.triangles
    keys = np.round(mesh.points / merge_tol).astype(np.int64)
    _, inverse = np.unique(keys, axis=0, return_inverse=True)
    return inverse.reshape(-1)[mesh.triangles]


def _smallest_angles_deg(corners: np.ndarray) -> np.ndarray:
    """Smallest interior angle (degrees) of each triangle (m, 3, 3)."""
    angles = []
    for k in range(3):
        p = corners[:, k]
        e1 = corners[:, (k + 1) % 3] - p
        e2 = corners[:, (k + 2) % 3] - p
        n1, n2 = np.linalg.norm(e1, axis=1), np.linalg.norm(e2, axis=1)
        with np.errstate(invalid="ignore", divide="ignore"):
            cos = np.einsum("ij,ij->i", e1, e2) / (n1 * n2)
        angles.append(np.degrees(np.arccos(np.clip(np.nan_to_num(cos, nan=1.0), -1.0, 1.0))))
    return np.min(angles, axis=0)


def validate_mesh(mesh: Mesh, *, name: str, box=None, closed: bool = False, normal=None,
                  area_rtol: float = 1e-12, min_angle_deg: float = 0.5,
                  merge_rtol: float = 1e-9, box_tol: float | None = None) -> None:
    """Raise :class:`MeshError` naming ``name`` and the broken rule (see module doc); else None."""
    pts, tris = mesh.points, mesh.triangles

    def fail(rule: str, detail: str) -> None:
        raise MeshError(f"mesh {name!r}: {rule}: {detail}")

    # 1. well-formed arrays
    if tris.shape[0] == 0:
        fail("empty", "the mesh has no triangles")
    if not np.all(np.isfinite(pts)):
        fail("finite coordinates", f"{int((~np.isfinite(pts)).any(axis=1).sum())} node(s) are NaN or infinite")
    if tris.min() < 0 or tris.max() >= len(pts):
        fail("node indices", f"triangle indices must lie in [0, {len(pts) - 1}], "
                             f"found [{tris.min()}, {tris.max()}]")
    scale = mesh.scale()
    if scale <= 0:
        fail("degenerate triangle", "all nodes coincide")

    # 2. degenerate triangles
    areas = mesh.areas()
    bad = np.flatnonzero(areas < area_rtol * scale * scale)
    if bad.size:
        fail("degenerate triangle", f"{bad.size} triangle(s) with area < {area_rtol:g}·scale² "
                                    f"(first: #{bad[0]}, area {areas[bad[0]]:.3g}, scale {scale:.3g})")
    small = _smallest_angles_deg(mesh.corners())
    bad = np.flatnonzero(small < min_angle_deg)
    if bad.size:
        fail("degenerate triangle", f"{bad.size} triangle(s) with an angle < {min_angle_deg:g}° "
                                    f"(first: #{bad[0]}, {small[bad[0]]:.3g}°; LIGGGHTS warns below 0.5°)")

    # 3. duplicates, on merged nodes
    merged = merged_triangles(mesh, merge_rtol * scale)
    if np.any((merged[:, 0] == merged[:, 1]) | (merged[:, 1] == merged[:, 2]) | (merged[:, 0] == merged[:, 2])):
        fail("degenerate triangle", "a triangle has two nodes closer than the merge tolerance")
    key = np.sort(merged, axis=1)
    uniq, first, counts = np.unique(key, axis=0, return_index=True, return_counts=True)
    if np.any(counts > 1):
        k = int(np.flatnonzero(counts > 1)[0])
        fail("duplicate triangle", f"{int((counts - 1).sum())} duplicate(s) (first: the nodes of #{first[k]})")

    # 4-5. edges: directed (orientation) and undirected (manifold, closed)
    directed = np.concatenate([merged[:, [0, 1]], merged[:, [1, 2]], merged[:, [2, 0]]])
    d_uniq, d_counts = np.unique(directed, axis=0, return_counts=True)
    undirected = np.sort(directed, axis=1)
    u_uniq, u_counts = np.unique(undirected, axis=0, return_counts=True)
    if np.any(u_counts > 2):
        fail("manifold", f"{int((u_counts > 2).sum())} edge(s) shared by more than two triangles")
    if np.any(d_counts > 1):
        e = d_uniq[np.flatnonzero(d_counts > 1)[0]]
        fail("consistent orientation", f"{int((d_counts > 1).sum())} edge(s) run the same way by both "
                                       f"their triangles (normals flipped; first edge: nodes {e.tolist()})")
    if closed and np.any(u_counts != 2):
        fail("closed", f"{int((u_counts == 1).sum())} edge(s) belong to one triangle only "
                       f"(every edge of a closed mesh is shared by exactly two)")

    # 6. planar walls: the expected normal
    if normal is not None:
        n = np.asarray(normal, dtype=float).reshape(3)
        n = n / np.linalg.norm(n)
        dev = np.linalg.norm(mesh.normals() - n, axis=1)
        if np.any(dev > 1e-6):
            k = int(np.argmax(dev))
            fail("normal", f"{int((dev > 1e-6).sum())} triangle(s) not facing {n.tolist()} "
                           f"(first: #{k}, normal {mesh.normals()[k].round(6).tolist()})")

    # 7. inside the simulation box
    if box is not None:
        b = np.asarray(box, dtype=float).reshape(3, 2)
        tol = 1e-9 * scale if box_tol is None else float(box_tol)
        out = np.any((pts < b[:, 0] - tol) | (pts > b[:, 1] + tol), axis=1)
        if np.any(out):
            k = int(np.flatnonzero(out)[0])
            fail("inside box", f"{int(out.sum())} node(s) outside the box {b.tolist()} "
                               f"(first: {pts[k].tolist()}, tolerance {tol:.3g})")


def validate_stl(path: str | Path, *, name: str | None = None, **rules) -> Mesh:
    """Read an STL file (:func:`read_stl`, MeshError if it does not parse), validate it, return it."""
    mesh = read_stl(path, name=name)
    validate_mesh(mesh, name=name or Path(path).name, **rules)
    return mesh
