"""The jam front of the open horizontal 2D channel (thesis §7.1.2, fig. 7.2, 7.6).

Frame: x along the channel from the inlet wall (x = 0) to the base's end (x = L), y up,
base-grain centres on y = 0. Grains are fed at x ≈ 0 at V0 and leave beyond L.

In a dense flow the grains stop: "les grains s'arrêtent et forment un bouchon qui remonte
dans le canal" (§7.1.2) — a jammed region grows from downstream towards the inlet, which
it finally plugs. Pure functions (numpy in, numbers / frozen dataclasses out):

* :func:`binned_velocity` — the mean V_x per x-bin of one frame (grain average);
* :func:`front_position` — x_f, the upstream edge of the jam: the lowest bin centre that
  starts ``run`` consecutive occupied bins with ⟨V_x⟩ < ``frac`` V0 (one slow bin alone
  is noise); NaN when there is none;
* :func:`front_motion` — x_f(t) reduced to when the front appears, how far up it climbs
  and its speed dx_f/dt (a straight line from its most downstream position to where it
  first reaches its most upstream one, with the autocorrelation-aware error of
  :func:`granflow.postproc.supported.linear_fit`);
* :func:`classify_channel` — ``jammed`` (a front climbs back by at least ``min_climb``),
  ``front`` (a jam that does not climb), ``flowing`` (no jam within the run).

:func:`analyze_run` reads a finished ``supported-open`` run, checks that every grain is
accounted for (inserted = present + removed at the exit), adds the flow state of the
downstream half (:func:`granflow.postproc.supported.classify_profile` on its ν(y)), and
:func:`write_analysis` writes ``analysis/`` atomically.
"""

from __future__ import annotations

import math
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import numpy as np

from . import supported
from .dump import iter_frames
from .errors import ANALYSIS_DIR  # noqa: F401  (re-exported: where this analysis writes)
from .errors import AnalysisError, load_finished_run, provenance, write_outputs
from .series import read_series

__all__ = [
    "FRONT_FRAC", "BIN_D", "MIN_COUNT", "RUN_BINS", "MIN_CLIMB_BINS",
    "binned_velocity", "front_position", "FrontMotion", "front_motion", "classify_channel",
    "JamAnalysis", "analyze_run", "write_analysis", "summary", "AnalysisError",
]

EXPERIMENT = "supported-open"
#: A bin is jammed when its mean V_x is below this fraction of V0.
FRONT_FRAC = 0.2
#: Bin width along x, in d (h0 = 10 d: about 50 grains per bin in a dense plug).
BIN_D = 5.0
#: Fewest grains for a bin to count as occupied.
MIN_COUNT = 3
#: Consecutive slow bins that make a jam (one alone may be a stray slow grain).
RUN_BINS = 2
#: A front is "climbing" when it moves upstream by at least this many bins.
MIN_CLIMB_BINS = 3


def binned_velocity(x, vx, edges, min_count: int = MIN_COUNT) -> tuple[np.ndarray, np.ndarray]:
    """(mean V_x per bin, grains per bin) for bins ``edges``; NaN where fewer than
    ``min_count`` grains. Grains outside the edges are ignored."""
    x = np.asarray(x, dtype=float)
    vx = np.asarray(vx, dtype=float)
    edges = np.asarray(edges, dtype=float)
    idx = np.searchsorted(edges, x, side="right") - 1
    ok = (idx >= 0) & (idx < edges.size - 1)
    n = np.bincount(idx[ok], minlength=edges.size - 1)
    s = np.bincount(idx[ok], weights=vx[ok], minlength=edges.size - 1)
    with np.errstate(invalid="ignore", divide="ignore"):
        mean = np.where(n >= min_count, s / np.maximum(n, 1), np.nan)
    return mean, n


def front_position(centres, vx_mean, v0: float, frac: float = FRONT_FRAC,
                   run: int = RUN_BINS) -> float:
    """x_f: the lowest bin centre that starts ``run`` consecutive bins with
    ⟨V_x⟩ < ``frac`` · V0 (NaN bins are not slow); NaN when no such run exists."""
    c = np.asarray(centres, dtype=float)
    v = np.asarray(vx_mean, dtype=float)
    slow = np.isfinite(v) & (v < frac * v0)
    if run < 1:
        raise ValueError("run must be >= 1")
    for i in range(slow.size - run + 1):
        if slow[i:i + run].all():
            return float(c[i])
    return math.nan


@dataclass(frozen=True)
class FrontMotion:
    """The jam front over time: ``t_first`` when it is first seen (None: never), at
    ``x_first``; ``x_down``/``t_down`` its most downstream position after that, ``x_up``/
    ``t_up`` its most upstream one afterwards (first time reached); ``speed`` dx_f/dt
    (m/s, negative = upstream) of the straight line through x_f(t) from t_down to t_up,
    ``speed_err`` its standard error, ``n`` the frames fitted (NaN/0 with fewer than 3)."""

    t_first: float | None
    x_first: float
    t_down: float
    x_down: float
    t_up: float
    x_up: float
    speed: float
    speed_err: float
    n: int


def front_motion(t, x_f) -> FrontMotion:
    """Reduce x_f(t) (NaN where no front) to a :class:`FrontMotion`."""
    t = np.asarray(t, dtype=float)
    x = np.asarray(x_f, dtype=float)
    seen = np.flatnonzero(np.isfinite(x))
    nan = math.nan
    if seen.size == 0:
        return FrontMotion(None, nan, nan, nan, nan, nan, nan, nan, 0)
    i0 = int(seen[0])
    xs = np.where(np.isfinite(x), x, -np.inf)
    i_down = i0 + int(np.argmax(xs[i0:]))
    xu = np.where(np.isfinite(x), x, np.inf)
    i_up = i_down + int(np.argmin(xu[i_down:]))
    sel = np.arange(i_down, i_up + 1)
    sel = sel[np.isfinite(x[sel])]
    speed = err = nan
    if sel.size >= 3:
        fit = supported.linear_fit(t[sel], x[sel])
        speed, err = fit.slope, fit.slope_err
    return FrontMotion(float(t[i0]), float(x[i0]), float(t[i_down]), float(x[i_down]),
                       float(t[i_up]), float(x[i_up]), float(speed), float(err), int(sel.size))


def classify_channel(motion: FrontMotion, bin_width: float,
                     min_climb_bins: float = MIN_CLIMB_BINS) -> str:
    """``jammed``: a front climbs back upstream by ≥ ``min_climb_bins`` bins at a negative
    speed; ``front``: a jam forms but does not climb that far; ``flowing``: no jam."""
    if motion.t_first is None:
        return "flowing"
    climbed = motion.x_down - motion.x_up
    if climbed >= min_climb_bins * bin_width and motion.speed < 0:
        return "jammed"
    return "front"


# --------------------------------------------------------------------------------------
# one run
# --------------------------------------------------------------------------------------


@dataclass
class JamAnalysis:
    record: dict[str, Any]
    front: dict[str, np.ndarray]
    series: dict[str, np.ndarray]
    vx_map: dict[str, np.ndarray]


def analyze_run(run_dir: str | Path, *, frac: float | None = None, bin_d: float = BIN_D,
                min_count: int = MIN_COUNT, run_bins: int = RUN_BINS,
                state_fraction: float = 0.2) -> JamAnalysis:
    """Analyse a finished ``supported-open`` run.

    Every dump frame gets the binned ⟨V_x⟩(x) over [0, L] (``bin_d`` d bins) and the front
    x_f (:func:`front_position`, ``frac`` from the run's ``front_frac`` unless given); the
    run's regime is :func:`classify_channel` of :func:`front_motion`. The counts come from
    the deck's series (inserted, removed at the exit, skipped insertions, present):
    inserted − removed must equal the grains present at every sample. The flow state of
    the downstream half [L/2, L] is :func:`supported.classify_profile` of its ν(y) over the
    last ``state_fraction`` of the frames.
    """
    run_dir = Path(run_dir)
    rec, run = load_finished_run(run_dir, EXPERIMENT)
    v, dv = rec["values"], rec["derived"]
    d, L, dt, v0 = v["d"], v["L"], dv["dt"], v["v0"]
    frac = float(v.get("front_frac", FRONT_FRAC) if frac is None else frac)
    nu_c = float(v.get("nu_c", supported.NU_C))
    edges = np.arange(0.0, L + 1e-9 * d, bin_d * d)
    centres = 0.5 * (edges[1:] + edges[:-1])
    times, xf, maps, natoms = [], [], [], []
    frames = list(iter_frames(run_dir / rec["run"]["dump_file"]))
    if len(frames) < 5:
        raise AnalysisError(f"{run_dir}: {len(frames)} dump frames; the front needs a time series")
    for f in frames:
        mean, _ = binned_velocity(f["x"], f["vx"], edges, min_count)
        times.append(f.timestep * dt)
        maps.append(mean)
        xf.append(front_position(centres, mean, v0, frac, run_bins))
        natoms.append(f.natoms)
    t = np.array(times)
    x_f = np.array(xf)
    motion = front_motion(t, x_f)
    regime = classify_channel(motion, bin_d * d)

    # Downstream flow state: nu(y) of [L/2, L] over the last frames.
    late = frames[int(len(frames) * (1 - state_fraction)):] or frames[-1:]
    top = max(float(f["y"].max()) for f in late)
    sedges = np.arange(0.0, top + 2 * d, supported.STRIP_D * d)
    nu = np.zeros(sedges.size - 1)
    for f in late:
        sel = (f["x"] >= 0.5 * L) & (f["x"] <= L)
        nu += supported.strip_packing(f["y"][sel], f["radius"][sel], 0.5 * L, sedges)
    nu /= len(late)
    state = supported.classify_profile(0.5 * (sedges[1:] + sedges[:-1]), nu, d=d, nu_c=nu_c)

    s = read_series(run_dir, dt)
    _, keep = np.unique(s.step, return_index=True)
    n_in, n_out = s["v_n_in"][keep], s["v_n_out"][keep]
    n_skip, present = s["v_n_skip"][keep], s["v_nflow"][keep]
    # Each chunk inserts (n_in), runs, then counts and deletes the grains past the exit
    # (n_out): at every sample the grains present are exactly n_in − n_out.
    balance = n_in - n_out - present
    t_s = s.time[keep]
    inserted_total = int(n_in[-1])
    removed_total = int(n_out[-1])
    record: dict[str, Any] = {
        **provenance(rec, run),
        "regime": regime,
        "front": {
            "detected": motion.t_first is not None,
            "t_first_s": motion.t_first,
            "x_first_d": _d(motion.x_first, d), "x_down_d": _d(motion.x_down, d),
            "x_up_d": _d(motion.x_up, d), "t_down_s": _f(motion.t_down), "t_up_s": _f(motion.t_up),
            "speed_m_per_s": _f(motion.speed), "speed_err_m_per_s": _f(motion.speed_err),
            "speed_over_V0": _f(motion.speed / v0), "frames_fitted": motion.n,
            "reached_inlet": bool(motion.t_first is not None and motion.x_up <= centres[run_bins - 1]),
            "rule": (f"x_f = lowest centre of {run_bins} consecutive {bin_d:g} d bins (>= "
                     f"{min_count} grains) with mean V_x < {frac:g} V0; speed = straight line "
                     "through x_f(t) from its most downstream to its most upstream position; "
                     f"jammed if it climbs >= {MIN_CLIMB_BINS} bins at a negative speed"),
        },
        "downstream_state": {"regime": state.name, "h_c_d": _d(state.h_c, d),
                             "nu_plug": _f(state.nu_plug), "frames": len(late),
                             "x_range_d": [0.5 * L / d, L / d]},
        "counts": {"inserted": inserted_total, "removed_at_exit": removed_total,
                   "present_final": int(present[-1]), "skipped_insertions": int(n_skip[-1]),
                   "balance_max_abs": int(np.max(np.abs(balance))) if balance.size else 0,
                   "all_accounted_for": bool(np.all(balance == 0))},
        "inflow": {"nominal_grains_per_s": v["h0"] * v0 / d**2,
                   "achieved_grains_per_s": inserted_total / float(t_s[-1]) if t_s[-1] > 0 else None},
        "units": {"lengths": "d unless the key says otherwise", "t": "s", "speeds": "m/s"},
    }
    front = {"t_s": t, "x_f_d": x_f / d, "n_grains": np.array(natoms, dtype=float)}
    series = {"t_s": t_s, "inserted": n_in, "removed": n_out, "skipped": n_skip,
              "present": present, "balance": balance}
    return JamAnalysis(record=record, front=front, series=series,
                       vx_map={"t_s": t, "x_d": centres / d, "vx": np.array(maps)})


def _f(x: float) -> float | None:
    return None if x is None or not math.isfinite(x) else float(x)


def _d(x: float, d: float) -> float | None:
    return None if x is None or not math.isfinite(x) else float(x) / d


def write_analysis(a: JamAnalysis, run_dir: str | Path, *, plots: bool = True) -> Path:
    """analysis/analysis.json, front.csv (x_f(t)), counts.csv and (``plots``) the x–t map of
    ⟨V_x⟩/V0 with x_f(t), each written atomically."""
    return write_outputs(run_dir, a.record, {"front.csv": a.front, "counts.csv": a.series},
                         (lambda out: _figure(a, out)) if plots else None)


def summary(a: JamAnalysis) -> str:
    """A few lines for the command line."""
    r = a.record
    f, c = r["front"], r["counts"]
    lines = [f"regime: {r['regime']}; downstream half: {r['downstream_state']['regime']}"]
    if f["detected"]:
        sp = f["speed_m_per_s"]
        lines.append(f"  jam front from t = {f['t_first_s']:.3g} s at x = {f['x_first_d']:.0f} d, "
                     f"up to x = {f['x_up_d']:.0f} d; speed "
                     + ("n/a" if sp is None else f"{sp:.3g} ± {f['speed_err_m_per_s']:.2g} m/s")
                     + (" (reached the inlet)" if f["reached_inlet"] else ""))
    lines.append(f"  grains: inserted {c['inserted']}, removed at exit {c['removed_at_exit']}, "
                 f"present {c['present_final']}, skipped insertions {c['skipped_insertions']}; "
                 f"accounted for: {c['all_accounted_for']}")
    return "\n".join(lines)


def _figure(a: JamAnalysis, out: Path) -> Path:
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    from .plots_2d import _save

    r, v = a.record, a.record["parameters"]
    m = a.vx_map
    fig, ax = plt.subplots(figsize=(7, 4))
    dx = float(m["x_d"][1] - m["x_d"][0]) if m["x_d"].size > 1 else 1.0
    im = ax.pcolormesh(np.append(m["x_d"] - dx / 2, m["x_d"][-1] + dx / 2),
                       np.append(m["t_s"], m["t_s"][-1] + (m["t_s"][-1] - m["t_s"][-2] if m["t_s"].size > 1 else 1)),
                       m["vx"] / v["v0"], shading="flat", cmap="viridis", vmin=0, vmax=1.1)
    ax.plot(a.front["x_f_d"], a.front["t_s"], "r.-", ms=3, lw=1, label="jam front x_f")
    fig.colorbar(im, ax=ax, label="⟨V_x⟩ / V0")
    ax.set_xlabel("x / d")
    ax.set_ylabel("t (s)")
    ax.legend(fontsize=8, loc="upper right")
    ax.set_title(f"{r['engine']}: L = {v['L'] / v['d']:.0f}d, h0 = {v['h0'] / v['d']:.0f}d, "
                 f"V0 = {v['v0']:g} m/s: {r['regime']}", fontsize=9)
    return _save(fig, out / "front.png")
