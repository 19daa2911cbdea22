"""Checks of a finished run's own output, by experiment, that make the runner fail it.

The engine can finish cleanly and still not have done what the parameters asked: both
engines insert fewer grains than requested, with only a warning, when the inlet is
congested (LAMMPS ``fix deposit``: "Particle deposition was unsuccessful"; LIGGGHTS:
"Less insertions than requested"). :func:`granflow.postproc.series.inflow_rate` measures the rate actually
achieved from the run's time series; the runner fails the run when it falls short of the
requested Q by more than ``q_tolerance``.
"""

from __future__ import annotations

from pathlib import Path
from typing import Any, Callable

import numpy as np

from granflow.decks.drum_geometry import WALL_GRAIN_TYPE  # a rough drum wall's glued grains
from granflow.postproc.series import inflow_rate

#: Default largest shortfall of the achieved inflow rate, as a fraction of Q.
Q_TOLERANCE = 0.05


def check_inflow(run_dir: Path, rec: dict[str, Any], since_step: int | None = None
                 ) -> tuple[list[str], dict[str, Any]]:
    """Problems (empty when fine) and the measured figures for ``run.json``.

    n_in(t) is the count of inserted grains (the largest atom id less the base grains; a
    pre-built heap's grains, present from step 0, are counted in it and reported apart).
    Grains unaccounted for, Δn_in − ΔN_channel − Δn_removed over the samples after
    ``since_step`` (the restart step of a resumed run: the engine's removal counter may have
    started again from zero there), left the box elsewhere than through the outlet.
    """
    from granflow.postproc.series import SeriesError, inflow_interval, read_series

    values, derived = rec["values"], rec["derived"]
    try:
        s = read_series(run_dir, derived["dt"])
    except SeriesError as exc:
        return [f"inflow: cannot measure the achieved rate: {exc}"], {}
    n_in = np.maximum(s["n_in"], 0)  # the step-0 sample of an empty smooth channel
    t_start, t_stop = inflow_interval(values, derived, float(s.time[-1]))
    q = values["Q"]
    tol = values.get("q_tolerance", Q_TOLERANCE)
    try:
        achieved = inflow_rate(s.time, n_in, t_stop, t_start)
    except ValueError as exc:
        return [f"inflow: cannot measure the achieved rate: {exc}"], {}
    k = 0 if since_step is None else int(np.searchsorted(s.step, since_step, side="right"))
    k = min(k, s.step.size - 1)
    n_ch, removed = s["n_channel"], s["n_removed"]
    unaccounted = int((n_in[-1] - n_in[k]) - (n_ch[-1] - n_ch[k]) - (removed[-1] - removed[k]))
    figures = {"Q_requested": q, "Q_achieved": achieved, "shortfall": 1 - achieved / q,
               "q_tolerance": tol, "n_inserted": int(n_in[-1] - n_in[0]),
               "n_removed": int(s["n_removed"][-1]), "n_unaccounted": unaccounted}
    if n_in[0] > 0:  # a pre-built heap (its grains come before the jet's in the ids)
        figures["n_heap_built"] = int(n_in[0])
    problems = []
    if achieved < (1 - tol) * q:
        problems.append(
            f"inflow: achieved Q = {achieved:.4g} grains/s is {100 * (1 - achieved / q):.1f} % below "
            f"the requested Q = {q:.4g} (q_tolerance = {tol:g}): the jet is congested (a pile "
            "reaching it: raise jet_height, v_jet or jet_length, or lower Q)")
    if unaccounted > 0:
        problems.append(f"outflow: {unaccounted} grains left the box elsewhere than through the outlet")
    return problems, figures


#: Drum: a grain centre may lie this far (in r_small) beyond the wall it touches (the
#: overlap under the bed's weight is ~1e-3 r_small; an escaped grain is far beyond).
DRUM_WALL_TOLERANCE = 0.25
#: Drum: grains "at the wall" have a gap R − r_c − r_i below this fraction of their radius.
DRUM_CONTACT_GAP = 0.2


def drum_wall_omega(x: np.ndarray, y: np.ndarray, vx: np.ndarray, vy: np.ndarray,
                    radius: np.ndarray, drum_radius: float) -> tuple[float, int]:
    """Angular velocity about the drum axis (+z) of the grains at the wall in the bottom
    quarter (y < −|x|, in the bed), and their number: median of v_θ/r_c with
    v_θ = (x v_y − y v_x)/r_c, r_c = sqrt(x² + y²). A bed turning with the drum as a solid
    body has v_θ = Ω r_c for every grain, so R times it is the wall speed R Ω (Annex A: the
    drum turns at Ω = 2π f). NaN when no grain is at the wall there."""
    rc = np.hypot(x, y)
    at_wall = (drum_radius - rc - radius < DRUM_CONTACT_GAP * radius) & (y < -np.abs(x))
    if not at_wall.any():
        return float("nan"), 0
    vt = (x[at_wall] * vy[at_wall] - y[at_wall] * vx[at_wall]) / rc[at_wall]
    return float(np.median(vt / rc[at_wall])), int(at_wall.sum())


def drum_escapes(x: np.ndarray, y: np.ndarray, z: np.ndarray, radius: np.ndarray,
                 drum_radius: float, drum_length: float, tol: float) -> int:
    """Grains not inside the closed drum: r_c + r_i > R + tol, z − r_i < −tol or
    z + r_i > l + tol."""
    rc = np.hypot(x, y)
    out = (rc + radius > drum_radius + tol) | (z - radius < -tol) | (z + radius > drum_length + tol)
    return int(out.sum())


def check_drum(run_dir: Path, rec: dict[str, Any], since_step: int | None = None
               ) -> tuple[list[str], dict[str, Any]]:
    """Drum (Annex A): every frame of the rotation dump holds all n_small + n_large grains
    (none lost, none missing from the filling), every grain inside the drum, and the bed's
    turning rate at the wall (:func:`drum_wall_omega`) beside the drum's: figures
    ``wall_speed_expected`` = R Ω, ``wall_speed_bed`` = R × the median over frames of the
    bottom wall grains' Ω, their ratio and, frame by frame, ``omega_bed_over_omega``.
    The bed's rate is a measurement (a bed may slip on a smooth wall), not a failure.

    With ``drum_wall = "rough"`` the glued grains (type 3) are no grains of the bed: they
    are left out of the counts and the escape test, the bed's wall is their inner surface
    R − 2 R_S (the bed's rate is measured there, still reported as R × its Ω), and
    ``n_wall_grains`` is their number in the dump."""
    from granflow.postproc.dump import DumpError, iter_frames

    values, derived = rec["values"], rec["derived"]
    R, length = values["drum_radius"], values["drum_length"]
    rough = values.get("drum_wall", "smooth") == "rough"
    inner = R - (2.0 * values["r_small"] if rough else 0.0)  # the wall the bed touches
    walls: set[int] = set()
    omega = 2 * np.pi * values["rotation_rate"]
    n_expected = derived["n_small"] + derived["n_large"]
    tol = DRUM_WALL_TOLERANCE * values["r_small"]
    path = run_dir / rec["run"]["dump_file"]
    problems: list[str] = []
    ratios: list[float] = []
    counts: set[int] = set()
    escaped = frames = 0
    try:
        for frame in iter_frames(path):
            frames += 1
            keep = frame["type"] != WALL_GRAIN_TYPE if rough else slice(None)
            x, y, z, r = frame["x"][keep], frame["y"][keep], frame["z"][keep], frame["radius"][keep]
            counts.add(int(x.size))
            walls.add(frame.natoms - int(x.size))
            escaped = max(escaped, drum_escapes(x, y, z, r, R, length, tol))
            w, n = drum_wall_omega(x, y, frame["vx"][keep], frame["vy"][keep], r, inner)
            ratios.append(w / omega if n else float("nan"))
    except (DumpError, OSError, KeyError) as exc:
        return [f"drum: cannot read the rotation dump {path.name}: {exc}"], {}
    if frames == 0:
        return [f"drum: the rotation dump {path.name} holds no frame"], {}
    if counts != {n_expected}:
        problems.append(f"drum: the dump holds {sorted(counts)} grains, the drum was filled with "
                        f"{n_expected} ({derived['n_small']} small + {derived['n_large']} large): "
                        "grains were lost or the pour fell short")
    if escaped:
        problems.append(f"drum: {escaped} grains outside the drum (beyond R, z < 0 or z > l by "
                        f"more than {DRUM_WALL_TOLERANCE:g} r_small)")
    later = np.array(ratios[1:] or ratios)  # frame 0 is the rotation's first step
    bed = float(np.nanmedian(later)) if np.isfinite(later).any() else float("nan")
    known = bool(np.isfinite(bed))  # JSON has no NaN: a frame without wall grains is null
    figures = {"n_grains": sorted(counts), "n_expected": n_expected, "n_escaped": escaped,
               "wall_speed_expected": R * omega,
               "wall_speed_bed": R * omega * bed if known else None,
               "wall_speed_ratio": bed if known else None,
               "omega_bed_over_omega": [w if np.isfinite(w) else None for w in ratios]}
    if rough:
        figures["n_wall_grains"] = sorted(walls)
    return problems, figures


#: experiment name -> check(run_dir, params record, restart step or None) -> (problems,
#: figures for run.json)
CHECKS: dict[str, Callable[..., tuple[list[str], dict[str, Any]]]] = {
    "ssh-open": check_inflow,
    "drum": check_drum,
}


def run_checks(run_dir: Path, rec: dict[str, Any], since_step: int | None = None
               ) -> tuple[list[str], dict[str, Any]]:
    check = CHECKS.get(rec["experiment"])
    return check(run_dir, rec, since_step) if check else ([], {})
