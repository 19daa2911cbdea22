"""Triangle meshes of the inclined open channel (thesis §5.2.1), in the channel's own axes.

Axes: x along the flow (from ``x0`` to ``x0 + L``), y normal to the base (base at y = 0),
z across the channel (side walls at z = 0 and z = W). The templates tilt gravity by θ,
not the geometry, so every wall here is axis-aligned.

Each wall is a rectangle cut into near-square cells of two triangles. Why subdivide a
plane at all: LIGGGHTS warns for any element angle below 0.5° (``fix mesh/surface``
quality checks), which a 500d × 5d base split into two triangles breaks (0.57° at
L = 500d, W = 5d; LIGGGHTS 3.8 warns at 1000d); it assigns each element to the
processor whose subdomain holds its centre, so a few huge triangles leave most ranks
without wall work. Cells no longer than
``element_size`` (default: the rectangle's shorter side) keep every angle at 45° or
more. The rough base (half-cylinders every 1.25 d, §6.2.2) is not generated here.

Normals (right-hand rule on the node order) point into the channel: base +y,
``side_lo`` +z, ``side_hi`` −z; the inlet face points −y (down the injection jet; LIGGGHTS
``insert/stream`` flips it anyway to oppose the insertion velocity) and the outlet face +x.
"""

from __future__ import annotations

import math

import numpy as np

from .mesh import Mesh, MeshError

__all__ = ["rectangle", "channel_meshes"]


def _positive(name: str, value: float) -> float:
    value = float(value)
    if not math.isfinite(value) or value <= 0:
        raise MeshError(f"channel_meshes: {name} = {value!r} must be a finite length > 0")
    return value


def rectangle(origin, edge_u, edge_v, *, element_size: float | None = None) -> Mesh:
    """The parallelogram origin + s·edge_u + t·edge_v (s, t ∈ [0, 1]) as triangles.

    Cut into ceil(|u|/element_size) × ceil(|v|/element_size) cells of two triangles each
    (element_size None: the shorter edge, giving near-square cells); every triangle's
    normal is along edge_u × edge_v.
    """
    o, u, v = (np.asarray(a, dtype=float).reshape(3) for a in (origin, edge_u, edge_v))
    lu, lv = float(np.linalg.norm(u)), float(np.linalg.norm(v))
    if lu <= 0 or lv <= 0 or np.linalg.norm(np.cross(u, v)) <= 1e-12 * lu * lv:
        raise MeshError(f"rectangle: edges {u.tolist()} and {v.tolist()} must be non-zero and not parallel")
    size = min(lu, lv) if element_size is None else _positive("element_size", element_size)
    # 1e-9 slack: an edge that is an exact multiple of the size must not get one more cell
    nu = max(1, math.ceil(lu / size - 1e-9))
    nv = max(1, math.ceil(lv / size - 1e-9))
    s = np.linspace(0.0, 1.0, nu + 1)
    t = np.linspace(0.0, 1.0, nv + 1)
    S, T = np.meshgrid(s, t, indexing="ij")  # node (i, j) has index i*(nv+1) + j
    points = o + S.reshape(-1, 1) * u + T.reshape(-1, 1) * v
    i, j = np.meshgrid(np.arange(nu), np.arange(nv), indexing="ij")
    a = (i * (nv + 1) + j).ravel()
    b = a + (nv + 1)  # (i+1, j)
    c = b + 1  # (i+1, j+1)
    d = a + 1  # (i, j+1)
    tris = np.concatenate([np.column_stack([a, b, c]), np.column_stack([a, c, d])])
    return Mesh(points, tris)


def channel_meshes(L: float, W: float, H: float, *, x0: float = 0.0,
                   element_size: float | None = None,
                   inlet_x: tuple[float, float] | None = None, inlet_y: float | None = None,
                   inlet_z: tuple[float, float] | None = None,
                   outlet_x: float | None = None) -> dict[str, Mesh]:
    """The open channel's walls as meshes, keyed by name.

    - ``base``: y = 0, x ∈ [x0, x0+L], z ∈ [0, W] (normal +y);
    - ``side_lo``: z = 0, x ∈ [x0, x0+L], y ∈ [0, H] (normal +z);
    - ``side_hi``: z = W, same extent (normal −z);
    - ``inlet_face`` (when ``inlet_x`` and ``inlet_y`` are given): the horizontal rectangle
      y = inlet_y, x ∈ inlet_x, z ∈ inlet_z (default [0, W]) where LIGGGHTS
      ``fix insert/stream`` creates grains (normal −y); always two triangles, one planar face
      (``fix mesh/surface/planar`` needs a single planar face);
    - ``outlet_face`` (when ``outlet_x`` is given): the plane x = outlet_x, y ∈ [0, H],
      z ∈ [0, W] (normal +x), e.g. for ``fix massflow/mesh`` counting leaving grains.

    ``element_size`` bounds the cell size of base and side walls (default: each
    rectangle's shorter side). Raises :class:`MeshError` naming a bad argument.
    """
    L, W, H = _positive("L", L), _positive("W", W), _positive("H", H)
    x0 = float(x0)
    if not math.isfinite(x0):
        raise MeshError(f"channel_meshes: x0 = {x0!r} must be finite")
    es = None if element_size is None else _positive("element_size", element_size)
    meshes = {
        "base": rectangle((x0, 0.0, 0.0), (0.0, 0.0, W), (L, 0.0, 0.0), element_size=es),
        "side_lo": rectangle((x0, 0.0, 0.0), (L, 0.0, 0.0), (0.0, H, 0.0), element_size=es),
        "side_hi": rectangle((x0, 0.0, W), (0.0, H, 0.0), (L, 0.0, 0.0), element_size=es),
    }
    if (inlet_x is None) != (inlet_y is None):
        raise MeshError("channel_meshes: inlet_x and inlet_y must be given together (the inlet face)")
    if inlet_x is not None:
        xa, xb = (float(v) for v in inlet_x)
        za, zb = (0.0, W) if inlet_z is None else (float(v) for v in inlet_z)
        y_in = _positive("inlet_y", inlet_y)
        if not xb > xa:
            raise MeshError(f"channel_meshes: inlet_x = {inlet_x!r} must be (low, high) with high > low")
        if not zb > za:
            raise MeshError(f"channel_meshes: inlet_z = {inlet_z!r} must be (low, high) with high > low")
        if za < 0 or zb > W:
            raise MeshError(f"channel_meshes: inlet_z = {(za, zb)!r} must lie within [0, W = {W:g}]")
        meshes["inlet_face"] = rectangle((xa, y_in, za), (xb - xa, 0.0, 0.0), (0.0, 0.0, zb - za),
                                         element_size=max(xb - xa, zb - za))
    if outlet_x is not None:
        xo = float(outlet_x)
        if not math.isfinite(xo):
            raise MeshError(f"channel_meshes: outlet_x = {outlet_x!r} must be finite")
        meshes["outlet_face"] = rectangle((xo, 0.0, 0.0), (0.0, H, 0.0), (0.0, 0.0, W),
                                          element_size=max(H, W))
    return meshes
