"""Analysis of one open-channel SSH run (thesis §5.2.1, §5.3): from the run to numbers.

``analyze_run(run_dir)`` (:class:`SSHOpen`, on :class:`base.RunAnalysis`) reads the run's
time series (grains in the channel N(t) and grains inserted n_in(t), every ``series_dt``;
n_out = n_in − N left through the outlet) and its dump frames in the steady window
(streamed twice, never held), and returns an :class:`OpenAnalysis`:

- inflow: the achieved rate Q_in (slope of the inserted count n_in) against the requested Q,
  Q_in(t), Q_out(t) and Q_SSH = Q_in − Q_out (Fig. 5.28);
- the front's arrival at the outlet, and the steady state: the window where N(t) is a
  plateau (:func:`steady.steady_window`);
- heap growth (§5.3): the lateral heap area A_t = (N − N_flow) V_grain/(ν W) fitted with
  A_t = A∞ (1 − exp(−(t − t0)/τ)) (γ = 1/τ), and the BCRE angle θ + arctan(2 A∞/L²) to set
  beside the measured φ;
- in the steady window, over the uniform part of the channel (past the jet's transition
  zone, short of the outlet): φ by the three velocity estimators φ1, φ2, φ3 (§5.2.1) and
  from the free-surface slope, and the flowing layer (H, h, V_surface) in several windows
  along x with its largest relative deviation (uniformity);
- traffic waves (§5.3.6): δH(x, t) over the steady frames and the speeds v_surf, v_up
  (meaningful only when the dump is frequent, ``dump_dt`` ≲ d/V_surface).

:func:`write_analysis` writes ``analysis/analysis.json``, the series and profiles as CSV,
and the figures, each atomically. The pure pieces live in :mod:`channel`.
"""

from __future__ import annotations

import math
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import numpy as np

from . import channel, fits, profiles, stats, steady
from .base import AnalysisResult, RunAnalysis, Table, saved_or_new_record
from .errors import ANALYSIS_DIR  # noqa: F401  (re-exported: where this analysis writes)
from .errors import AnalysisError
from .series import inflow_interval, inflow_rate, read_series

#: The uniform part of the channel starts this many d past the jet's end (the thesis's
#: transition zone between the feeding and the established flow, §5.1.1 Fig. 5.5) ...
TRANSITION_D = 5.0
#: ... and ends this many d before the outlet, where the grains accelerate off the edge.
OUTLET_ZONE_D = 3.0
#: Number of windows along x for the uniformity of the flowing layer (``windows``: at most
#: MAX_WINDOWS).
N_WINDOWS, MAX_WINDOWS = 3, 50
#: Heap packing fraction used for A_t when the run's heap is too thin to measure it
#: (the thesis's ν0 = 0.631, §6.1.1).
NU_HEAP_DEFAULT = 0.631
#: Relative tolerance of the plateau test on N(t).
STEADY_REL_TOL = 0.05
#: Window acceptance (as the thesis ran the channel, §5.2.1): the static heap under every
#: window along x at least HEAP_OVER_H × h deep (H − h ≥ 2h), V_surface varying by at most
#: V_SURFACE_TOL ((max − min)/mean) along the uniform region, and ν_heap measured.
HEAP_OVER_H = 2.0
V_SURFACE_TOL = 0.05
#: The steady window is cut into this many time blocks; φ1–φ3 and h are measured on each
#: and their errors are the batch-means ones (stats.batch_means).
ERROR_BLOCKS = 4
#: X bins of the surface height field for the traffic waves, in d.
WAVE_BIN_D = 1.0
#: A wave speed counts as measured when δH is this coherent along its lines (semblance 1: a
#: pattern travelling unchanged; uncorrelated noise gives ≈ 1/frames-per-line).
WAVE_MIN_SEMBLANCE = 0.5


SERIES_UNITS = {"N_channel": "grains", "n_out": "grains", "n_in": "grains", "Q_in": "grains/s",
                "Q_out": "grains/s", "Q_ssh": "grains/s"}


@dataclass(frozen=True, eq=False)
class OpenAnalysis(AnalysisResult):
    """One open-channel SSH run: ``record``, the time ``series`` (N, n_in, n_out, A_t, the
    flow rates), the flowing layer ``along_x``, the free ``surface`` H(x) and the traffic
    ``waves`` δH(x, t) (empty when not measured)."""

    series: Table
    along_x: Table
    surface: Table
    waves: Table = field(default_factory=lambda: Table({}))

    TABLES = {"series.csv": "series", "along_x.csv": "along_x", "surface.csv": "surface"}

    def summary(self) -> str:
        """A few lines for the terminal."""
        r = self.record
        i, p, fl, w = r["inflow"], r["phi"], r["flowing_layer"], r["steady_window"]
        fit = r["heap"]["bcre_fit"]
        lines = [
            f"inflow Q = {i['Q_achieved']:.4g} grains/s ({100 * i['Q_achieved_rel']:.1f} % of the requested "
            f"{i['Q_requested']:.4g}); front at the outlet at {r['front_at_outlet_s']:.3g} s",
            f"steady window t = {w['t_start_s']:.3g}..{w['t_end_s']:.3g} s ({w['frames']} frames), "
            f"N = {r['N_steady']:.0f} grains in the channel, Q_out/Q_in = {i['Q_out_over_Q_in']:.3f}",
            f"phi1 = {p['phi1']:.2f}, phi2 = {p['phi2']:.2f}, phi3 = {p['phi3']:.2f} deg (spread "
            f"{p['spread']:.2f}); from the surface {p['from_surface']:.2f} ± {p['from_surface_err']:.2f} deg "
            f"(theta = {r['parameters']['theta']:g})",
            f"h = {fl['h_mean_d']:.2f} d (h/W = {fl['h_over_W']:.3f}), along x within "
            f"{100 * fl['h_max_rel_dev']:.0f} % (h) and {100 * fl['v_surface_max_rel_dev']:.0f} % (V_surface)",
        ]
        acc = r.get("window_acceptance")
        if acc is not None:
            lines.append("window accepted (heap >= 2h deep, V_surface uniform, nu_heap measured)"
                         if acc["accepted"] else "window REFUSED: " + "; ".join(acc["refused_because"]))
        if fit:
            lines.append(f"heap: A_inf = {fit['A_inf_m2'] / r['parameters']['d'] ** 2:.4g} d^2, tau = "
                         f"{fit['tau_s']:.3g} ± {fit['tau_err_s']:.2g} s, gamma = {fit['gamma_per_s']:.3g} /s, "
                         f"rms residual {100 * fit['residual_rms_rel']:.1f} % of A_inf; BCRE angle "
                         f"{fit['phi_bcre']:.2f} deg")
        return "\n  ".join(lines)

    def figures(self, out_dir: Path) -> list[Path]:
        from . import plots

        return plots.open_run_figures(self, out_dir)

    @classmethod
    def row(cls, record: dict[str, Any]) -> dict[str, float]:
        """Q achieved, φ1–φ3 and from the surface, tan φ1, h and its uniformity, N in the
        steady state, the heap's BCRE fit (A∞, τ, γ; NaN without one)."""
        r = record
        v, p, fl = r["parameters"], r["phi"], r["flowing_layer"]
        fit = r["heap"]["bcre_fit"] or {}
        nan = float("nan")
        return {
            "W_d": v["W"] / v["d"], "Q_achieved": r["inflow"]["Q_achieved"],
            "phi1": p["phi1"], "phi2": p["phi2"], "phi3": p["phi3"], "phi_surface": p["from_surface"],
            "tan_phi": float(np.tan(np.radians(p["phi1"]))), "mu_G_P": v["mu_wall"],
            "h_d": fl["h_mean_d"], "h_over_W": fl["h_over_W"], "h_max_rel_dev": fl["h_max_rel_dev"],
            "N_steady": r["N_steady"],
            "A_inf_d2": fit.get("A_inf_m2", nan) / v["d"] ** 2,
            "tau_s": fit.get("tau_s", nan), "tau_err_s": fit.get("tau_err_s", nan),
            "gamma_per_s": fit.get("gamma_per_s", nan),
            "gamma_err_per_s": fit.get("gamma_err_per_s", nan),
        }


def window_acceptance(H, h, v_surface, *, nu_heap_measured: bool, d: float) -> dict[str, Any]:
    """Whether the measurement window is the thesis's: the flow on its own static heap (§5.2.1).

    Per window along x: free surface H and flowing thickness h above the base (m), surface
    speed V_surface. Accepted when the static heap under every window is deep enough,
    H − h ≥ HEAP_OVER_H·h, V_surface varies by at most V_SURFACE_TOL, (max − min)/mean,
    and ν_heap was measured (the heap ≥ 2 d under the flowing layer). ``refused_because``
    says which failed, in words.
    """
    H, h, vs = (np.asarray(a, dtype=float) for a in (H, h, v_surface))
    depth = H - h
    ratio = depth / h
    v_var = float((np.nanmax(vs) - np.nanmin(vs)) / np.nanmean(vs))
    refused = []
    if not np.all(ratio >= HEAP_OVER_H):
        refused.append(f"static heap under the window only {np.nanmin(ratio):.2f} h deep "
                       f"(H - h >= {HEAP_OVER_H:g} h needed; the flow may run on the base)")
    if not v_var <= V_SURFACE_TOL:
        refused.append(f"V_surface varies by {v_var:.1%} along the window (<= {V_SURFACE_TOL:.0%} "
                       "needed: the flow is not uniform)")
    if not nu_heap_measured:
        refused.append(f"heap under the flowing layer thinner than 2 d: nu_heap not measured "
                       f"(the default {NU_HEAP_DEFAULT} was used)")
    return {
        "accepted": not refused, "refused_because": refused,
        "heap_depth_over_h": float(np.nanmin(ratio)),
        "heap_depth_over_h_by_window": ratio.tolist(),
        "heap_depth_d": (depth / d).tolist(),
        "v_surface_variation": v_var, "nu_heap_measured": bool(nu_heap_measured),
        "criteria": f"H - h >= {HEAP_OVER_H:g} h in every window along x, (max - min)/mean of "
                    f"V_surface <= {V_SURFACE_TOL:.0%}, nu_heap measured (heap >= 2 d below the "
                    "flowing layer) (§5.2.1: the flow on its own static heap)",
    }


def _uniform_region(v: dict[str, Any], d: float, given: tuple[float, float] | None = None
                    ) -> tuple[float, float]:
    """The part of the channel the estimators measure: past the jet's transition zone and
    short of the outlet zone, or ``given`` = (x0, x1) in d inside those bounds."""
    lo = d + v["jet_length"] + TRANSITION_D * d
    hi = v["L"] - OUTLET_ZONE_D * d
    if given is not None:
        x0, x1 = (float(x) * d for x in given)
        if not (lo - 1e-9 * d <= x0 < x1 <= hi + 1e-9 * d) or x1 - x0 < 3 * d:
            raise AnalysisError(
                f"region = {given[0]:g}:{given[1]:g} d: it must lie within the uniform part of the "
                f"channel, {lo / d:.3g} to {hi / d:.3g} d (past the jet's transition zone, short of "
                "the outlet zone), and span at least 3 d")
        return x0, x1
    if hi - lo < 3 * d:
        raise AnalysisError(
            f"L = {v['L'] / d:.3g}d leaves no uniform region between the jet's transition zone "
            f"(to x = {lo / d:.3g}d) and the outlet zone (from {hi / d:.3g}d); lengthen the channel")
    return lo, hi


class SSHOpen(RunAnalysis):
    """A finished ``ssh-open`` run, its steady frames streamed five times.

    Before: the time series (inflow, outflow, grains in the channel) and the steady window
    (found on N(t) unless ``window`` is given; ``steady_tol`` the plateau test's relative
    tolerance, default the run's ``steady_tol``, else 5 %). The estimators of φ, H(x) and
    the flowing layer average "sur plusieurs instants" over the uniform region's grains of
    all the steady frames together; they are the streaming variants in :mod:`channel`
    (:class:`channel.StreamingPhi`, :class:`channel.StreamingSurfaceProfile`,
    :class:`channel.StreamingAlongX`), equal bit for bit to the whole-array functions on
    those grains concatenated:

    - passes 0–2: the speed threshold's percentile exactly (histograms of the speeds,
      then the few values near the rank); the free surfaces' slab ranges, chunks and
      volume shares; V_X(y) per window; pass 0 also each frame's H(x) for the waves;
    - pass 3 (the threshold, H(x) and the flowing layer's base known): φ2's cells and the
      flowing grains' count, the flowing grains in the channel and the heap's packing;
    - pass 4: the sums of φ1 and φ3 and of the surface speed (numpy's pairwise order,
      which needs the counts of pass 3).

    Memory: per-bin and per-cell accumulators and one row of H(x) per frame, flat in the
    number of frames.
    """

    experiment = "ssh-open"
    passes = 5
    COLUMNS = ("x", "y", "z", "vx", "vy", "radius")

    def __init__(self, run_dir: str | Path, *, window: tuple[float, float] | None = None,
                 steady_tol: float | None = None, region: tuple[float, float] | None = None,
                 windows: int = N_WINDOWS) -> None:
        super().__init__(run_dir)
        v = self.values
        self.d, self.L, self.W, self.theta, self.q_req = v["d"], v["L"], v["W"], v["theta"], v["Q"]
        self.steady_tol = v.get("steady_tol", STEADY_REL_TOL) if steady_tol is None else steady_tol
        self.user_window = window
        self.user_region = region
        if not (isinstance(windows, int) and 1 <= windows <= MAX_WINDOWS):
            raise AnalysisError(f"windows = {windows!r}: the windows along x must be a whole number "
                                f"from 1 to {MAX_WINDOWS}")
        self.n_windows = windows

    def _prepare(self) -> None:
        v, d, run_dir, steady_tol = self.values, self.d, self.run_dir, self.steady_tol
        # Time series: inflow, outflow, grains in the channel.
        s = read_series(run_dir, self.dt)
        t, n_channel = s.time, s["n_channel"]
        n_in = np.maximum(s["n_in"], 0)  # inserted so far (the step-0 sample of an empty channel: 0)
        n_out = n_in - n_channel  # left through the outlet (the runner checked that no other way)
        t_start, t_stop = inflow_interval(v, self.derived, float(t[-1]))
        self.prebuilt_heap = "heap_angle" in v  # the heap settled from t = 0 to t_start
        # its kinetic energy when the channel tilts: ≈ 0 if it had settled
        self.ke_at_tilt = float(np.interp(t_start, t, s["ke"])) if self.prebuilt_heap else None
        self.q_in = inflow_rate(t, n_in, t_stop, t_start)
        self.rates = channel.net_inflow(t, n_in, n_out)
        reached = np.flatnonzero(n_out > 0)
        if reached.size == 0:
            raise AnalysisError(f"{run_dir}: no grain reached the outlet in {t[-1]:.3g} s; run longer")
        self.t_front = float(t[reached[0]])
        self.inflow = (t <= t_stop * (1 + 1e-9)) & (t >= t_start * (1 - 1e-9))
        if self.user_window is None:
            w = steady.steady_window(t[self.inflow], n_channel[self.inflow], rel_tol=steady_tol)
            if w is None:
                raise AnalysisError(
                    f"{run_dir}: no steady state: N(t) has no plateau within {steady_tol:.0%} while "
                    "the inflow runs (run longer, loosen --steady-tol, or give --window T0:T1)")
            t0, t1, self.criterion = w.t_start, w.t_end, w.criterion
        else:
            t0, t1 = self.user_window
            self.criterion = f"given by the user: t in [{t0}, {t1}] s"
        self.window = (t0, t1)
        self.t, self.n_channel, self.n_in, self.n_out = t, n_channel, n_in, n_out
        try:
            self.region: tuple[float, float] | None = _uniform_region(v, d, self.user_region)
            self.region_error = None
        except AnalysisError as exc:  # said after the frame count, as the frames come first
            self.region, self.region_error = None, exc
        x_lo, x_hi = self.region or (0.0, 1.0)
        self.wave_edges = np.arange(x_lo, x_hi + 0.5 * WAVE_BIN_D * d, WAVE_BIN_D * d)
        d = self.d
        self.phi_acc = channel.StreamingPhi(d=d, theta=self.theta)
        n_bins = max(3, int((x_hi - x_lo) / (2 * d)))
        self.surf_acc = channel.StreamingSurfaceProfile(d=d, bins=np.linspace(x_lo, x_hi, n_bins + 1))
        self.ax_acc = channel.StreamingAlongX(d=d, x_edges=np.linspace(x_lo, x_hi, self.n_windows + 1))
        # The same estimators per time block of the window (errors by batch means).
        self.phi_blocks = [channel.StreamingPhi(d=d, theta=self.theta) for _ in range(ERROR_BLOCKS)]
        self.ax_blocks = [channel.StreamingAlongX(d=d, x_edges=np.linspace(x_lo, x_hi, self.n_windows + 1))
                          for _ in range(ERROR_BLOCKS)]
        self.block_errors: list[str] = []
        self.heap_slab: np.ndarray | None = None
        self.frame_times: list[float] = []
        self.H_rows: list[np.ndarray] = []
        self.wave_error: ValueError | None = None
        self.n_fast = 0
        self.nu_heap_sum = 0.0

    def _single_frame(self, f) -> None:
        if self.region is None:
            return
        x_lo, x_hi = self.region
        p = self.pass_index
        uni = (f["x"] >= x_lo) & (f["x"] < x_hi)
        sub = {k: f[k][uni] for k in self.COLUMNS}
        self.phi_acc.add(p, sub["x"], sub["y"], sub["vx"], sub["vy"], z=sub["z"])
        if p < self.surf_acc.passes:
            self.surf_acc.add(p, sub["x"], sub["y"], radius=sub["radius"])
        self.ax_acc.add(p, sub["x"], sub["y"], sub["vx"], radius=sub["radius"])
        t0, t1 = self.window
        b = min(int((f.timestep * self.dt - t0) / max(t1 - t0, 1e-300) * ERROR_BLOCKS), ERROR_BLOCKS - 1)
        self.phi_blocks[max(b, 0)].add(p, sub["x"], sub["y"], sub["vx"], sub["vy"], z=sub["z"])
        self.ax_blocks[max(b, 0)].add(p, sub["x"], sub["y"], sub["vx"], radius=sub["radius"])
        if p == 0:
            self.frame_times.append(f.timestep * self.dt)
            if self.wave_error is None:
                try:
                    hf = channel.surface_height_field([f.timestep * self.dt], [f["x"]], [f["y"]], d=self.d,
                                                      x_edges=self.wave_edges, min_count=5)
                    self.H_rows.append(hf.H[0])
                except ValueError as exc:
                    self.wave_error = exc
        elif p == 3:
            speeds = np.hypot(f["vx"], f["vy"])
            self.n_fast += int(np.sum(speeds >= self.phi_acc.v_min))
            if self.heap_slab is not None:
                self.nu_heap_sum += profiles.packing_fraction_profile(
                    sub["y"], sub["radius"], self.heap_slab, (x_hi - x_lo) * self.W)[0]

    def _end_pass(self) -> None:
        p = self.pass_index
        if p == 0:
            t0, t1 = self.window
            self.require_frames(3, "{run_dir}: only {n} dump frames in the steady window "
                                   f"[{t0:.3g}, {t1:.3g}] s; dump more often (dump_dt)")
            if self.region_error is not None:
                raise self.region_error
            self.nf = self.n_frames
            self.surf_acc.min_count = 10 * self.nf
        self.phi_acc.end_pass(p)
        for acc in (*self.phi_blocks, *self.ax_blocks):
            try:
                acc.end_pass(p)
            except (ValueError, IndexError) as exc:  # a sparse block: its numbers are NaN
                self.block_errors.append(f"pass {p}: {exc}")
        if p < self.surf_acc.passes:
            self.surf_acc.end_pass(p)
        try:
            self.ax_acc.end_pass(p)
        except ValueError as exc:
            raise AnalysisError(f"{self.run_dir}: the flowing layer along x: {exc}") from None
        if p == 2:
            # Free-surface angle from the surface's slope; the static heap's packing (pass 3)
            # in the uniform region between 1 d above the base and 1 d below the flowing
            # layer's base; NU_HEAP_DEFAULT if thinner than 2 d.
            d = self.d
            self.surf = surf = self.surf_acc.result()
            ok = np.isfinite(surf.H)
            self.angle = channel.phi_from_surface(surf.x_centres[ok], surf.H[ok], self.theta)
            y_base = float(np.nanmin(self.ax_acc.partial().y_base))
            self.heap_slab = None if y_base - 2 * d < 2 * d else np.array([d, y_base - d])
        elif p == 4:
            self.phis = self.phi_acc.result()
            self.ax = self.ax_acc.result()
            self.block_values = {"phi1": [], "phi2": [], "phi3": [], "h": []}
            for pa, aa in zip(self.phi_blocks, self.ax_blocks):
                try:
                    r = pa.result()
                    vals = [r["phi1"], r["phi2"], r["phi3"]]
                except (ValueError, IndexError, KeyError):
                    vals = [math.nan] * 3
                try:
                    hb = float(np.nanmean(aa.result().h))
                except (ValueError, IndexError):
                    hb = math.nan
                for k, v_ in zip(("phi1", "phi2", "phi3", "h"), (*vals, hb)):
                    self.block_values[k].append(float(v_))

    def _conclude(self) -> OpenAnalysis:
        d, L, W, theta, q_req = self.d, self.L, self.W, self.theta, self.q_req
        t0, t1 = self.window
        t, n_channel, n_in, n_out, inflow = self.t, self.n_channel, self.n_in, self.n_out, self.inflow
        q_in, rates, nf, phis, surf, angle, ax = (self.q_in, self.rates, self.nf, self.phis, self.surf,
                                                  self.angle, self.ax)
        x_lo, x_hi = self.region
        in_w = (t >= t0) & (t <= t1)
        h_mean = float(np.nanmean(ax.h))

        # Heap growth (§5.3): A_t from N(t), the grains of the flowing layer and the jet removed.
        n_flow = float(np.int64(self.n_fast) / nf)
        nu_heap = NU_HEAP_DEFAULT if self.heap_slab is None else float(self.nu_heap_sum / nf)
        area = channel.heap_area_from_counts(n_channel, n_flowing=n_flow, d=d, nu=nu_heap, W=W)
        # Fitted from the first sample where the heap exists (N above the flowing layer's
        # count), with t0 free: before it the channel is still filling with flowing grains.
        started = np.flatnonzero(inflow & (area > 0))
        grow = inflow & (t >= (t[started[0]] if started.size else math.inf))
        bcre = None
        try:  # (a pre-built heap does not grow from zero: no BCRE growth to fit)
            bcre = None if self.prebuilt_heap else channel.fit_bcre(t[grow], area[grow], t0=None)
        except (RuntimeError, ValueError):
            pass
        phi_bcre = (float(channel.heap_angle_from_area(bcre.A_inf, L, theta)) if bcre else None)

        # Traffic waves (§5.3.6) over the steady frames, across the uniform region.
        waves: dict[str, np.ndarray] = {}
        wave_rec: dict[str, Any] = {"frames": nf, "dump_dt_s": self.params_record["run"]["dump_every"] * self.dt}
        wave_edges = self.wave_edges
        try:
            if self.wave_error is not None:
                raise self.wave_error
            hf = channel.HeightField(x=0.5 * (wave_edges[:-1] + wave_edges[1:]),
                                     t=np.asarray(self.frame_times, dtype=float),
                                     H=np.array(self.H_rows).reshape(nf, wave_edges.size - 1))
            dH = channel.delta_H(hf.H)
            ws = channel.wave_speeds(dH, hf.x, hf.t)
            waves = {"x_m": hf.x, "t_s": hf.t, "delta_H_m": dH}
            # The slant stack sees speeds up to the span crossed in 8 frames; a surface speed
            # above that (the grains' own, ≈ V_surface) cannot be measured from this dump.
            fastest = (x_hi - x_lo) / (wave_rec["dump_dt_s"] * 8)
            wave_rec.update(v_surf_m_per_s=ws.v_surf, v_up_m_per_s=ws.v_up,
                            semblance_surf=ws.semblance_surf, semblance_up=ws.semblance_up,
                            fastest_resolvable_m_per_s=fastest,
                            v_surf_resolved=bool(fastest > 1.2 * float(np.nanmax(ax.v_surf))),
                            v_surf_coherent=bool(ws.semblance_surf >= WAVE_MIN_SEMBLANCE),
                            v_up_coherent=bool(ws.semblance_up >= WAVE_MIN_SEMBLANCE),
                            min_semblance=WAVE_MIN_SEMBLANCE)
        except ValueError as exc:
            wave_rec["skipped"] = str(exc)

        q_out_w = float(rates.Q_out[in_w].mean())
        # Errors by batch means over the window's time blocks; N(t) by blocking.
        bv = self.block_values
        errs = {k: stats.batch_means(bv[k])[1] for k in bv}
        n_block = stats.blocking(n_channel[in_w]) if np.count_nonzero(in_w) >= 8 else None
        # Window acceptance (HEAP_OVER_H, V_SURFACE_TOL, ν_heap measured): said, not raised.
        acceptance = window_acceptance(ax.H, ax.h, ax.v_surf, nu_heap_measured=self.heap_slab is not None,
                                       d=d)
        record = {
            **self.provenance(),
            "inflow": {"Q_requested": q_req, "Q_achieved": q_in, "Q_achieved_rel": q_in / q_req,
                       "Q_out_steady": q_out_w, "Q_out_over_Q_in": q_out_w / q_in,
                       "n_inserted": int(n_in[-1] - n_in[0]), "n_out": int(n_out[-1])},
            "front_at_outlet_s": self.t_front,
            "steady_window": {"t_start_s": t0, "t_end_s": t1, "frames": nf, "criterion": self.criterion},
            "N_steady": float(n_channel[in_w].mean()),
            "N_steady_err_block": n_block.error if n_block else None,
            "window_acceptance": acceptance,
            "errors": {"phi1_err_block": errs["phi1"], "phi2_err_block": errs["phi2"],
                       "phi3_err_block": errs["phi3"], "h_err_block_d": errs["h"] / d,
                       "blocks": {k: list(v_) for k, v_ in bv.items()}, "n_blocks": ERROR_BLOCKS,
                       "block_failures": self.block_errors,
                       "method": f"batch means over {ERROR_BLOCKS} consecutive time blocks of the "
                                 "steady window (each block's own estimators), std/sqrt(n)"},
            "uniform_region_d": [x_lo / d, x_hi / d],
            "region_given": self.user_region is not None,
            "start": ({"heap_angle_deg": self.values["heap_angle"], "N_built": int(n_channel[0]),
                       "settled_until_s": self.derived["t_inflow_start"],
                       "E_c_at_tilt_J": self.ke_at_tilt}
                      if self.prebuilt_heap else "empty channel"),
            "phi": {**{k: phis[k] for k in ("phi1", "phi2", "phi3", "spread")},
                    "from_surface": angle.phi, "from_surface_err": angle.phi_err,
                    "v_min_m_per_s": phis["v_min"], "n_grains": phis["n_grains"]},
            "flowing_layer": {
                "x_d": (ax.x_centres / d).tolist(), "H_d": (ax.H / d).tolist(), "h_d": (ax.h / d).tolist(),
                "v_surface_m_per_s": ax.v_surf.tolist(), "h_mean_d": h_mean / d, "h_over_W": h_mean / W,
                "h_max_rel_dev": channel.max_relative_deviation(ax.h),
                "v_surface_max_rel_dev": channel.max_relative_deviation(ax.v_surf),
                "method": "h: tangent to V_x(y) extended to V_x = 0 (§5.1.2), in windows along x",
            },
            "heap": {
                "nu_heap": nu_heap, "N_flowing": n_flow,
                "bcre_fit": None if bcre is None else {
                    "A_inf_m2": bcre.A_inf, "A_inf_err_m2": bcre.A_inf_err, "tau_s": bcre.tau,
                    "tau_err_s": bcre.tau_err, "gamma_per_s": bcre.gamma, "gamma_err_per_s": bcre.gamma_err,
                    "t0_s": bcre.t0, "residual_rms_m2": bcre.residual_rms,
                    "residual_rms_rel": bcre.residual_rms / bcre.A_inf, "n": bcre.n,
                    "phi_bcre": phi_bcre,
                    "model": "A_t = A_inf (1 - exp(-(t - t0)/tau)), A_t = (N - N_flow) V_grain/(nu W) (§5.3)"},
            },
            "waves": wave_rec,
            "units": {"angles": "deg", "Q": "grains/s", "lengths": "d unless the key says otherwise"},
        }
        series = {"time_s": t, "N_channel": n_channel, "n_out": n_out, "n_in": n_in, "A_m2": area,
                  "Q_in": rates.Q_in, "Q_out": rates.Q_out, "Q_ssh": rates.Q_ssh}
        if bcre is not None:
            series["A_fit_m2"] = channel.bcre_model(t, bcre.A_inf, bcre.tau, bcre.t0)
        along = {"x_m": ax.x_centres, "H_m": ax.H, "h_m": ax.h, "y_base_m": ax.y_base,
                 "v_surface_m_per_s": ax.v_surf, "count": ax.count}
        surface = {"x_m": surf.x_centres, "H_m": surf.H}
        return OpenAnalysis(record=record, series=Table(series, SERIES_UNITS),
                            along_x=Table(along, {"count": "grains, summed over the frames"}),
                            surface=Table(surface), waves=Table(waves))


def analyze_run(run_dir: str | Path, *, window: tuple[float, float] | None = None,
                steady_tol: float | None = None, region: tuple[float, float] | None = None,
                windows: int = N_WINDOWS) -> OpenAnalysis:
    """Analyse a finished ``ssh-open`` run (:class:`SSHOpen`, the module docstring).

    ``window``: the steady window [t0, t1] in s (default: found on N(t)); ``steady_tol``: the
    plateau test's relative tolerance (default the run's ``steady_tol``, else 5 %);
    ``region``: (x0, x1) in d, the stretch of channel measured (default: all of it past the
    jet's transition zone and short of the outlet zone), cut into ``windows`` windows along x
    for the flowing layer's uniformity and the window acceptance.
    """
    return SSHOpen(run_dir, window=window, steady_tol=steady_tol, region=region,
                   windows=windows).run().results


def write_analysis(a: OpenAnalysis, run_dir: str | Path, *, plots: bool = True) -> Path:
    """Write analysis/analysis.json, series.csv, along_x.csv, surface.csv and the figures."""
    return a.write(run_dir, plots=plots)


def summary(a: OpenAnalysis) -> str:
    """A few lines for the terminal."""
    return a.summary()


def campaign_row(run_dir: str | Path) -> dict[str, float]:
    """The run's row of ``granflow collect``'s table (:meth:`OpenAnalysis.row`), from its
    analysis record (analysing the run, figures included, when there is none)."""
    return OpenAnalysis.row(saved_or_new_record(run_dir, analyze_run))


def campaign_fit(rows: list[dict[str, Any]]) -> dict[str, Any]:
    """Over open-channel runs: φ∞ vs Q for each W (Figs. 5.10, 5.19), the exchange rate γ
    against h (§5.3.5: γ ∝ h, slope independent of W) and the SSH equation on (tan φ1, h/W)."""
    by_w: dict[float, list[tuple[float, float]]] = {}
    for r in rows:
        by_w.setdefault(round(float(r["W_d"]), 6), []).append((float(r["Q_achieved"]), float(r["phi1"])))
    out: dict[str, Any] = {"phi_vs_Q": {f"W={w:g}d": sorted(pts) for w, pts in sorted(by_w.items())}}
    grow = [r for r in rows if np.isfinite(float(r["gamma_per_s"]))]
    if len(grow) >= 2:
        g = channel.gamma_vs_h([float(r["gamma_per_s"]) for r in grow],
                               [float(r["h_d"]) for r in grow])
        out["gamma_vs_h"] = {"slope_per_s_per_d": g.slope, "slope_err": g.slope_err, "n": g.n}
    if len(rows) >= 3:
        f = fits.fit_ssh_equation([float(r["tan_phi"]) for r in rows], [float(r["h_over_W"]) for r in rows])
        out["ssh_equation"] = {"mu_i": f.mu_i, "mu_i_err": f.mu_i_err, "mu_w": f.mu_w,
                               "mu_w_err": f.mu_w_err, "r2": f.r2, "n": f.n}
    return out
