"""ParaView output: a run's dump as a VTK time series, with its walls.

``export_vtk(run_dir)`` writes ``vtk/frame_<step>.vtu`` (one point per grain, with
velocity, angular velocity, radius, id, type and every other dump column as point data)
through meshio, a ``vtk/grains.pvd`` collection that ParaView opens as one time series
(the .pvd index is six lines of XML, written here), and ``vtk/walls.vtu`` with the flat
walls of the experiment as quads. Use ParaView's Glyph filter (sphere, scale by radius).
"""

from __future__ import annotations

from pathlib import Path
from typing import Any

import numpy as np

from granflow.decks.templater import load_run
from granflow.io import atomic_write_text

from .dump import iter_frames

VTK_DIR = "vtk"


def _quad(corners: list[tuple[float, float, float]]) -> np.ndarray:
    return np.asarray(corners, dtype=float)


def wall_quads(rec: dict[str, Any], box: np.ndarray) -> list[np.ndarray]:
    """The experiment's flat walls as 4-corner quads, in the run's coordinates."""
    v, exp = rec["values"], rec["experiment"]
    (x0, x1), (y0, y1), (z0, z1) = box
    if exp == "ssh-periodic":
        L, W, d = v["L"], v["W"], v["d"]
        top = y1
        floor = -0.5 * d if v.get("base", "rough") == "rough" else 0.0
        return [
            _quad([(0, floor, 0), (L, floor, 0), (L, top, 0), (0, top, 0)]),  # side wall z = 0
            _quad([(0, floor, W), (L, floor, W), (L, top, W), (0, top, W)]),  # side wall z = W
            _quad([(0, floor, 0), (L, floor, 0), (L, floor, W), (0, floor, W)]),  # floor
        ]
    if exp == "binary-collision" and v.get("partner") == "wall":
        return [_quad([(0, y0, z0), (0, y1, z0), (0, y1, z1), (0, y0, z1)])]
    return []


def export_vtk(run_dir: str | Path, out: str | Path | None = None) -> Path:
    """Write the VTK time series of a run; returns the folder."""
    import meshio

    run_dir = Path(run_dir)
    rec = load_run(run_dir)
    out = Path(out) if out else run_dir / VTK_DIR
    out.mkdir(parents=True, exist_ok=True)
    dt = rec["derived"].get("dt", 1.0)
    entries, box = [], None
    for f in iter_frames(run_dir / rec["run"]["dump_file"], sort_by_id=True):
        points = np.column_stack([f["x"], f["y"], f["z"] if "z" in f else np.zeros(f.natoms)])
        data: dict[str, np.ndarray] = {}
        for vec, comps in (("velocity", ("vx", "vy", "vz")), ("omega", ("omegax", "omegay", "omegaz"))):
            if all(c in f for c in comps):
                data[vec] = np.column_stack([f[c] for c in comps])
        for name in f.names:
            if name not in ("x", "y", "z", "vx", "vy", "vz", "omegax", "omegay", "omegaz"):
                data[name.replace("[", "_").replace("]", "")] = f[name]
        cells = [("vertex", np.arange(f.natoms).reshape(-1, 1))]
        name = f"frame_{f.timestep:010d}.vtu"
        meshio.write(out / name, meshio.Mesh(points, cells, point_data=data))
        entries.append((f.timestep * dt, name))
        box = f.box
    if not entries:
        raise ValueError(f"{run_dir}: the dump has no frames")
    quads = wall_quads(rec, box)
    if quads:
        pts = np.concatenate(quads)
        meshio.write(out / "walls.vtu", meshio.Mesh(pts, [("quad", np.arange(len(pts)).reshape(-1, 4))]))
    lines = ['<?xml version="1.0"?>',
             '<VTKFile type="Collection" version="0.1">', "  <Collection>"]
    lines += [f'    <DataSet timestep="{t:.9g}" file="{n}"/>' for t, n in entries]
    lines += ["  </Collection>", "</VTKFile>"]
    atomic_write_text(out / "grains.pvd", "\n".join(lines) + "\n")
    return out
