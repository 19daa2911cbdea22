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
  :func:`granflow.postproc.supported_periodic.linear_fit`);
* :func:`classify_channel` — ``jammed`` (a front climbs back by at least ``min_climb``),
  ``front`` (a jam that does not climb), ``flowing`` (no jam within the run).

:func:`analyze_run` (:class:`SupportedOpen`, on :class:`base.RunAnalysis`: the dump
streamed once, never held) reads a finished ``supported-open`` run, checks that every grain is
accounted for (inserted = present + removed at the exit), adds the flow state of the
downstream half (:func:`granflow.postproc.supported_periodic.classify_profile` on its ν(y)), and
:func:`write_analysis` writes ``analysis/`` atomically.
"""

from __future__ import annotations

import math
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import numpy as np

from . import profiles
from . import supported_periodic as supported
from .base import AnalysisResult, RunAnalysis, Table
from .errors import ANALYSIS_DIR  # noqa: F401  (re-exported: where this analysis writes)
from .errors import AnalysisError
from .series import read_series

__all__ = [
    "FRONT_FRAC", "BIN_D", "MIN_COUNT", "RUN_BINS", "MIN_CLIMB_BINS",
    "binned_velocity", "front_position", "FrontMotion", "front_motion", "classify_channel",
    "JamAnalysis", "SupportedOpen", "analyze_run", "write_analysis", "summary", "campaign_row",
    "AnalysisError",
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

#: Codes of the channel regimes in the campaign row.
REGIME_CODES = {"flowing": 0, "front": 1, "jammed": 2}


@dataclass(frozen=True, eq=False)
class JamAnalysis(AnalysisResult):
    """One open-channel supported-flow run: ``record``, the ``front`` x_f(t), the grain
    counts ``series`` and ``vx_map`` (⟨V_x⟩(x, t), for the figure)."""

    front: Table
    series: Table
    vx_map: Table

    TABLES = {"front.csv": "front", "counts.csv": "series"}

    def summary(self) -> str:
        """A few lines for the command line."""
        r = self.record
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

    def figures(self, out_dir: Path) -> list[Path]:
        from . import plots

        return [plots.front_figure(self, out_dir)]

    @classmethod
    def row(cls, record: dict[str, Any]) -> dict[str, float]:
        """The regime (code of :data:`REGIME_CODES`), the front (when first seen, how far up,
        its speed), the grain counts and the achieved inflow; NaN where not measured."""
        f, c = record["front"], record["counts"]
        num = supported._num
        return {"regime_code": float(REGIME_CODES[record["regime"]]),
                "front_detected": float(f["detected"]), "front_t_first_s": num(f["t_first_s"]),
                "front_x_up_d": num(f["x_up_d"]), "front_speed_m_per_s": num(f["speed_m_per_s"]),
                "front_speed_err_m_per_s": num(f["speed_err_m_per_s"]),
                "front_speed_over_V0": num(f["speed_over_V0"]),
                "front_reached_inlet": float(f["reached_inlet"]),
                "downstream_regime_code": float(supported.REGIME_CODES[record["downstream_state"]["regime"]]),
                "inserted": float(c["inserted"]), "removed_at_exit": float(c["removed_at_exit"]),
                "all_accounted_for": float(c["all_accounted_for"]),
                "inflow_achieved_grains_per_s": num(record["inflow"]["achieved_grains_per_s"])}


class SupportedOpen(RunAnalysis):
    """A finished ``supported-open`` run, streamed once.

    Every dump frame gets the binned ⟨V_x⟩(x) over [0, L] (``bin_d`` d bins) and the front
    x_f (:func:`front_position`, ``frac`` from the run's ``front_frac`` unless given); the
    run's regime is :func:`classify_channel` of :func:`front_motion`. The counts come from
    the deck's series (inserted, removed at the exit, skipped insertions, present):
    inserted − removed must equal the grains present at every sample. The flow state of
    the downstream half [L/2, L] is :func:`supported.classify_profile` of its ν(y) over the
    last ``state_fraction`` of the frames (which frames those are is known up front from
    the frame headers; their strips grow with the highest grain seen).
    """

    experiment = EXPERIMENT

    def __init__(self, run_dir: str | Path, *, frac: float | None = None, bin_d: float = BIN_D,
                 min_count: int = MIN_COUNT, run_bins: int = RUN_BINS,
                 state_fraction: float = 0.2) -> None:
        super().__init__(run_dir)
        v = self.values
        self.d, self.L, self.v0 = v["d"], v["L"], v["v0"]
        self.frac = float(v.get("front_frac", FRONT_FRAC) if frac is None else frac)
        self.nu_c = float(v.get("nu_c", supported.NU_C))
        self.bin_d, self.min_count, self.run_bins = bin_d, min_count, run_bins
        self.state_fraction = state_fraction

    def _prepare(self) -> None:
        d, L = self.d, self.L
        n = len(self.frame_starts())
        if n < 5:
            raise AnalysisError(f"{self.run_dir}: {n} dump frames; the front needs a time series")
        # the frames of the downstream state: frames[int(n (1 - state_fraction)):] or the last
        late = list(range(n))[int(n * (1 - self.state_fraction)):] or [n - 1]
        self.late_from, self.late_count = late[0], len(late)
        self.edges = np.arange(0.0, L + 1e-9 * d, self.bin_d * d)
        self.centres = 0.5 * (self.edges[1:] + self.edges[:-1])
        self.times: list[float] = []
        self.xf: list[float] = []
        self.maps: list[np.ndarray] = []
        self.natoms: list[int] = []
        self.top = -math.inf
        self.sedges = np.zeros(0)
        self.nu = np.zeros(0)

    def _single_frame(self, f) -> None:
        mean, _ = binned_velocity(f["x"], f["vx"], self.edges, self.min_count)
        self.times.append(f.timestep * self.dt)
        self.maps.append(mean)
        self.xf.append(front_position(self.centres, mean, self.v0, self.frac, self.run_bins))
        self.natoms.append(f.natoms)
        if self.n_frames >= self.late_from:
            self._downstream(f)

    def _downstream(self, f) -> None:
        """ν(y) of [L/2, L] in one of the last frames, on strips to above the highest grain."""
        d, L = self.d, self.L
        top = float(f["y"].max())
        if top > self.top:
            self.top = top
            sedges = profiles.growing_edges(0.0, top + 2 * d, supported.STRIP_D * d)
            if sedges.size > self.sedges.size:
                self.sedges = sedges
                self.nu = profiles.pad_slabs(self.nu, sedges.size - 1)
        sel = (f["x"] >= 0.5 * L) & (f["x"] <= L)
        self.nu += supported.strip_packing(f["y"][sel], f["radius"][sel], 0.5 * L, self.sedges)

    def _conclude(self) -> JamAnalysis:
        d, L, dt, v0, v = self.d, self.L, self.dt, self.v0, self.values
        frac, bin_d, min_count, run_bins = self.frac, self.bin_d, self.min_count, self.run_bins
        centres = self.centres
        if self.n_frames != len(self.frame_starts()):  # pragma: no cover - the dump changed under us
            raise AnalysisError(f"{self.run_dir}: the dump changed while it was read")
        t = np.array(self.times)
        x_f = np.array(self.xf)
        motion = front_motion(t, x_f)
        regime = classify_channel(motion, bin_d * d)
        sedges = self.sedges
        nu = self.nu / self.late_count
        state = supported.classify_profile(0.5 * (sedges[1:] + sedges[:-1]), nu, d=d, nu_c=self.nu_c)

        s = read_series(self.run_dir, dt)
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
            **self.provenance(),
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
                                 "nu_plug": _f(state.nu_plug), "frames": self.late_count,
                                 "x_range_d": [0.5 * L / d, L / d]},
            "counts": {"inserted": inserted_total, "removed_at_exit": removed_total,
                       "present_final": int(present[-1]), "skipped_insertions": int(n_skip[-1]),
                       "balance_max_abs": int(np.max(np.abs(balance))) if balance.size else 0,
                       "all_accounted_for": bool(np.all(balance == 0))},
            "inflow": {"nominal_grains_per_s": v["h0"] * v0 / d**2,
                       "achieved_grains_per_s": inserted_total / float(t_s[-1]) if t_s[-1] > 0 else None},
            "units": {"lengths": "d unless the key says otherwise", "t": "s", "speeds": "m/s"},
        }
        front = {"t_s": t, "x_f_d": x_f / d, "n_grains": np.array(self.natoms, dtype=float)}
        series = {"t_s": t_s, "inserted": n_in, "removed": n_out, "skipped": n_skip,
                  "present": present, "balance": balance}
        counts = {k: "grains" for k in ("inserted", "removed", "skipped", "present", "balance")}
        return JamAnalysis(record=record, front=Table(front, {"n_grains": "grains"}),
                           series=Table(series, counts),
                           vx_map=Table({"t_s": t, "x_d": centres / d, "vx": np.array(self.maps)},
                                        {"vx": "m/s"}))


def analyze_run(run_dir: str | Path, *, frac: float | None = None, bin_d: float = BIN_D,
                min_count: int = MIN_COUNT, run_bins: int = RUN_BINS,
                state_fraction: float = 0.2) -> JamAnalysis:
    """Analyse a finished ``supported-open`` run (:class:`SupportedOpen`)."""
    return SupportedOpen(run_dir, frac=frac, bin_d=bin_d, min_count=min_count, run_bins=run_bins,
                         state_fraction=state_fraction).run().results


def _f(x: float) -> float | None:
    return None if x is None or not math.isfinite(x) else float(x)


def _d(x: float, d: float) -> float | None:
    return None if x is None or not math.isfinite(x) else float(x) / d


def write_analysis(a: JamAnalysis, run_dir: str | Path, *, plots: bool = True) -> Path:
    """analysis/analysis.json, front.csv (x_f(t)), counts.csv and (``plots``) the x–t map of
    ⟨V_x⟩/V0 with x_f(t), each written atomically."""
    return a.write(run_dir, plots=plots)


def summary(a: JamAnalysis) -> str:
    """A few lines for the command line."""
    return a.summary()


def campaign_row(run_dir: str | Path) -> dict[str, float]:
    """The run's row of ``granflow collect``'s table (:meth:`JamAnalysis.row`), analysing
    it afresh."""
    return analyze_run(run_dir).campaign_row()
