"""Per-run analyzers: experiment name -> function(run_dir) -> flat dict of result numbers.

``granflow collect`` applies ``ANALYZERS[experiment]`` to every finished run of a campaign
and tabulates parameters x results. An analyzer reads the run directory only (params.json
for the resolved parameters and derived values, the dump through
:func:`granflow.postproc.dump.iter_frames`) and returns plain floats: the measured values
(``*_measured``), their analytic counterparts (``*_analytic``) and the relative errors
(``*_rel_error``); the names never clash with parameter keys, which share the table.
The measurements are those of the validation checks (validation/checks.py,
validation/measure.py), applied to a run that already exists.

``CAMPAIGN_FITS`` (experiment -> function(rows) -> dict) holds campaign-level fits over the
collected table; ``granflow collect`` applies the one of the campaign's experiment, if any,
and writes its result to ``fits.json``.
"""

from __future__ import annotations

from pathlib import Path
from typing import Any, Callable

import numpy as np

from granflow.decks import templater
from granflow.postproc.dump import iter_frames
from granflow.validation import measure

Analyzer = Callable[[Path], dict[str, float]]
Fit = Callable[[list[dict[str, Any]]], dict[str, Any]]


def _load(run_dir: Path) -> tuple[dict[str, Any], list]:
    rec = templater.load_run(run_dir)
    dump = Path(run_dir) / rec["run"]["dump_file"]
    frames = list(iter_frames(dump, sort_by_id=True))
    if len(frames) < 2:
        raise ValueError(f"{dump}: {len(frames)} frame(s); the analysis needs a time series")
    return rec, frames


def _series(frames: list, dt: float, column: str) -> tuple[np.ndarray, np.ndarray]:
    """Times and one column per frame (as validation/checks.py's helper)."""
    t = np.array([f.timestep for f in frames]) * dt
    return t, np.stack([f[column] for f in frames])


def _rel(measured: float, expected: float) -> float:
    return (measured - expected) / expected if expected else float("nan")


def binary_collision(run_dir: Path) -> dict[str, float]:
    """t_c and e_n of a binary (or grain-wall) collision vs the analytic Hooke model."""
    rec, frames = _load(run_dir)
    values, derived = rec["values"], rec["derived"]
    wall = values.get("partner", "grain") == "wall"
    d = values["d"]
    t, x = _series(frames, derived["dt"], "x")
    _, vx = _series(frames, derived["dt"], "vx")
    if wall:
        overlap, v_rel = d / 2 - x[:, 0], -vx[:, 0]
    else:
        overlap, v_rel = d - (x[:, 1] - x[:, 0]), vx[:, 0] - vx[:, 1]
    col = measure.collision_times_and_restitution(t, overlap, v_rel)
    suffix = "_wall" if wall else ""
    t_c, e_n = derived[f"t_c{suffix}"], derived[f"e_n{suffix}"]
    return {
        "t_c_measured": col.t_c, "t_c_analytic": t_c, "t_c_rel_error": _rel(col.t_c, t_c),
        "e_n_measured": col.e_n, "e_n_analytic": e_n, "e_n_rel_error": _rel(col.e_n, e_n),
        "n_contact_samples": float(col.n_contact_samples),
    }


def newton_column(run_dir: Path) -> dict[str, float]:
    """The pulse speed c of a Newton column vs c = d sqrt(k_n/m)."""
    rec, frames = _load(run_dir)
    derived = rec["derived"]
    t, vx = _series(frames, derived["dt"], "vx")
    x0 = frames[0]["x"][1:]  # grain 1 is the striker
    pulse = measure.pulse_speed(x0, t, vx[:, 1:])
    c = derived["sound_speed"]
    return {
        "c_measured": pulse.c, "c_stderr": pulse.c_stderr, "c_analytic": c,
        "c_rel_error": _rel(pulse.c, c),
        "n_grains_fit": float(pulse.n_grains), "max_residual_s": pulse.max_residual,
    }


ANALYZERS: dict[str, Analyzer] = {
    "binary-collision": binary_collision,
    "newton-column": newton_column,
}

#: Campaign-level fits, experiment -> function(rows of results.csv as dicts) -> dict.
CAMPAIGN_FITS: dict[str, Fit] = {}
