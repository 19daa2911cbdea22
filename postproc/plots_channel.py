"""Figures of the open-channel analyses (thesis §5.2–5.3), PNG through matplotlib's Agg
backend, written atomically (:func:`plots._save`: rendered to memory, then renamed).

- :func:`heap_growth_figure` — N(t) or A(t) with the BCRE fit, and the semi-log inset
  (A∞ − A_t)/A∞ vs t (Figs. 5.15, 5.29);
- :func:`inflow_figure` — Q_in, Q_out, Q_SSH vs t (Fig. 5.28);
- :func:`wave_diagram` — δH(x, t) as a red/blue spatio-temporal diagram with the fitted
  v_surf and v_up drawn as lines (Fig. 5.33);
- :func:`phi_vs_q_figure` — φ∞ against Q, one series per W (Figs. 5.10, 5.19);
- :func:`along_x_figure` — H, h and the surface velocity along the flow (uniformity);
- :func:`open_run_figures` — all of a run's figures from :class:`ssh_open.OpenAnalysis`.

``title`` carries the provenance (engine, W, θ, …); every function returns the path.
"""

from __future__ import annotations

from collections.abc import Mapping
from pathlib import Path

import matplotlib

matplotlib.use("Agg")
import matplotlib.pyplot as plt  # noqa: E402
import numpy as np  # noqa: E402

from .channel import BcreFit, NetInflow, WaveSpeeds, bcre_model, bcre_residual  # noqa: E402
from .plots import _save  # noqa: E402

__all__ = ["heap_growth_figure", "inflow_figure", "wave_diagram", "phi_vs_q_figure",
           "along_x_figure", "open_run_figures"]


def heap_growth_figure(t, A, fit: BcreFit, path: str | Path, *, ylabel: str = "heap area A_t (m²)",
                       title: str = "") -> Path:
    """A(t) (or N(t)) with A∞(1 − e^{−(t−t0)/τ}) and, inset, (A∞ − A)/A∞ on a log scale."""
    t, A = np.asarray(t, dtype=float), np.asarray(A, dtype=float)
    fig, ax = plt.subplots(figsize=(6.5, 4.5))
    ax.plot(t, A, ".", ms=2, color="0.3", label="simulation")
    tt = np.linspace(t.min(), t.max(), 400)
    ax.plot(tt, bcre_model(tt, fit.A_inf, fit.tau, fit.t0), "r-",
            label=f"A∞ = {fit.A_inf:.4g} ± {fit.A_inf_err:.2g}, τ = {fit.tau:.3g} ± {fit.tau_err:.2g} s")
    ax.axhline(fit.A_inf, color="r", lw=0.6, ls=":")
    ax.set_xlabel("t (s)")
    ax.set_ylabel(ylabel)
    ax.legend(fontsize=8, loc="lower right")
    s, r = bcre_residual(t, A, fit)
    ok = r > 0
    if np.count_nonzero(ok) > 1:
        ins = ax.inset_axes([0.55, 0.35, 0.4, 0.35])
        ins.semilogy(s[ok], r[ok], ".", ms=1.5, color="0.3")
        ins.semilogy(s[ok], np.exp(-s[ok] / fit.tau), "r-", lw=0.8)
        ins.set_xlabel("t − t0 (s)", fontsize=7)
        ins.set_ylabel("(A∞ − A)/A∞", fontsize=7)
        ins.tick_params(labelsize=6)
    ax.set_title(title, fontsize=9)
    path = Path(path)
    _save(fig, path)
    return path


def inflow_figure(q: NetInflow, path: str | Path, *, Q_requested: float | None = None,
                  title: str = "") -> Path:
    """Q_in, Q_out and Q_SSH = Q_in − Q_out (grains/s) against t."""
    fig, ax = plt.subplots(figsize=(6.5, 4))
    ax.plot(q.t, q.Q_in, label="Q_in")
    ax.plot(q.t, q.Q_out, label="Q_out")
    ax.plot(q.t, q.Q_ssh, label="Q_SSH = Q_in − Q_out")
    if Q_requested is not None:
        ax.axhline(Q_requested, color="k", lw=0.7, ls="--", label=f"requested Q = {Q_requested:g}")
    ax.set_xlabel("t (s)")
    ax.set_ylabel(f"grains/s (slope over {q.window} samples)" if q.window else "grains/s")
    ax.legend(fontsize=8)
    ax.set_title(title, fontsize=9)
    path = Path(path)
    _save(fig, path)
    return path


def wave_diagram(dH, x, t, path: str | Path, *, speeds: WaveSpeeds | tuple[float, float] | None = None,
                 d: float | None = None, title: str = "") -> Path:
    """δH(x, t) coded red (> 0) to blue (< 0), x across and t up, with lines of slope
    v_surf and v_up through the centre when ``speeds`` (a WaveSpeeds or (v_surf, v_up))
    is given (thesis Fig. 5.32–5.33)."""
    dH = np.asarray(dH, dtype=float)
    x, t = np.asarray(x, dtype=float), np.asarray(t, dtype=float)
    scale = d if d else 1.0
    lim = np.nanmax(np.abs(dH)) if np.any(np.isfinite(dH)) else 1.0
    fig, ax = plt.subplots(figsize=(7, 5))
    mesh = ax.pcolormesh(x / scale, t, dH / scale, cmap="RdBu_r", vmin=-lim / scale, vmax=lim / scale,
                         shading="nearest")
    fig.colorbar(mesh, ax=ax, label="δH / d" if d else "δH (m)")
    if speeds is not None:
        v_surf, v_up = (speeds.v_surf, speeds.v_up) if isinstance(speeds, WaveSpeeds) else speeds
        xc, tc = 0.5 * (x[0] + x[-1]), 0.5 * (t[0] + t[-1])
        for v, style, name in ((v_surf, "k-", "v_surf"), (v_up, "b--", "v_up")):
            if np.isfinite(v) and v != 0:
                tt = np.array([t[0], t[-1]])
                xx = xc + v * (tt - tc)
                ax.plot(xx / scale, tt, style, lw=1.2, label=f"{name} = {v:.3g} m/s")
        ax.set_xlim(x[0] / scale, x[-1] / scale)
        ax.set_ylim(t[0], t[-1])
        ax.legend(fontsize=8, loc="upper right")
    ax.set_xlabel("x / d" if d else "x (m)")
    ax.set_ylabel("t (s)")
    ax.set_title(title, fontsize=9)
    path = Path(path)
    _save(fig, path)
    return path


def phi_vs_q_figure(series: Mapping[str, tuple], path: str | Path, *, title: str = "") -> Path:
    """φ∞ against Q, one series per label: ``{"W = 5d": (Q, phi[, phi_err])}``."""
    fig, ax = plt.subplots(figsize=(5.5, 4.2))
    for label, values in series.items():
        Q, phi = np.asarray(values[0], dtype=float), np.asarray(values[1], dtype=float)
        err = np.asarray(values[2], dtype=float) if len(values) > 2 else None
        order = np.argsort(Q)
        ax.errorbar(Q[order], phi[order], yerr=None if err is None else err[order], fmt="o-",
                    ms=4, capsize=2, label=label)
    ax.set_xlabel("Q (grains/s)")
    ax.set_ylabel("φ∞ (°)")
    ax.legend(fontsize=8)
    ax.set_title(title, fontsize=9)
    path = Path(path)
    _save(fig, path)
    return path


def along_x_figure(x, H, h, v_surf, path: str | Path, *, d: float, title: str = "") -> Path:
    """Free surface H, flowing thickness h (in d) and surface velocity against x / d."""
    x = np.asarray(x, dtype=float) / d
    fig, ax = plt.subplots(2, 1, figsize=(6, 5), sharex=True)
    ax[0].plot(x, np.asarray(H) / d, "o-", label="free surface H")
    ax[0].plot(x, np.asarray(h) / d, "s-", label="flowing thickness h")
    ax[0].set_ylabel("/ d")
    ax[0].legend(fontsize=8)
    ax[1].plot(x, v_surf, "o-")
    ax[1].set_ylabel("surface V_x (m/s)")
    ax[1].set_xlabel("x / d")
    ax[0].set_title(title, fontsize=9)
    path = Path(path)
    _save(fig, path)
    return path


def open_run_figures(a, out: str | Path) -> list[Path]:
    """The figures of one ``ssh-open`` analysis (:class:`ssh_open.OpenAnalysis`) in ``out``:
    grains_in_channel.png (N(t), steady window, the BCRE fit mapped back to N), heap_growth.png
    (A(t) with the fit and semi-log inset), inflow.png, along_x.png, and waves.png when the
    record has a δH(x, t) field."""
    out = Path(out)
    rec, s = a.record, a.series
    v = rec["parameters"]
    d, W = v["d"], v["W"]
    title = (f"{rec['engine']}: W = {W / d:.3g}d, θ = {v['theta']:g}°, Q = {v['Q']:g} grains/s; "
             f"φ1 = {rec['phi']['phi1']:.1f}°")
    t = np.asarray(s["time_s"], dtype=float)
    paths = []
    fit_rec = rec["heap"]["bcre_fit"]
    fit = None
    if fit_rec:
        fit = BcreFit(A_inf=fit_rec["A_inf_m2"], tau=fit_rec["tau_s"], gamma=fit_rec["gamma_per_s"],
                      A_inf_err=fit_rec["A_inf_err_m2"], tau_err=fit_rec["tau_err_s"],
                      gamma_err=fit_rec["gamma_err_per_s"], residual_rms=fit_rec["residual_rms_m2"],
                      t0=fit_rec["t0_s"], t0_err=float("nan"), t0_fitted=True, n=fit_rec["n"])

    fig, ax = plt.subplots(figsize=(6.5, 4))
    ax.plot(t, s["N_channel"], "-", lw=1, label="grains in the channel N(t)")
    w = rec["steady_window"]
    ax.axvspan(w["t_start_s"], w["t_end_s"], color="g", alpha=0.15, label="steady window")
    if fit is not None:
        # N = N_flow + A ν W / V_grain, the inverse of channel.heap_area_from_counts
        per_area = rec["heap"]["nu_heap"] * W / (np.pi * d**3 / 6)
        ax.plot(t, rec["heap"]["N_flowing"] + bcre_model(t, fit.A_inf, fit.tau, fit.t0) * per_area,
                "r--", lw=1, label=f"BCRE fit, τ = {fit.tau:.3g} s")
    ax.set_xlabel("t (s)")
    ax.set_ylabel("N")
    ax.legend(fontsize=8)
    ax.set_title(title, fontsize=9)
    paths.append(out / "grains_in_channel.png")
    _save(fig, paths[-1])

    if fit is not None:
        grow = t >= fit.t0
        paths.append(heap_growth_figure(t[grow], np.asarray(s["A_m2"])[grow], fit, out / "heap_growth.png",
                                        title=title))
    q = NetInflow(t=t, Q_in=np.asarray(s["Q_in"]), Q_out=np.asarray(s["Q_out"]),
                  Q_ssh=np.asarray(s["Q_ssh"]), window=0)
    paths.append(inflow_figure(q, out / "inflow.png", Q_requested=v["Q"], title=title))
    al = a.along_x
    paths.append(along_x_figure(al["x_m"], al["H_m"], al["h_m"], al["v_surface_m_per_s"],
                                out / "along_x.png", d=d, title=title))
    if a.waves:
        wr = rec["waves"]
        speeds = (wr.get("v_surf_m_per_s", float("nan")), wr.get("v_up_m_per_s", float("nan")))
        paths.append(wave_diagram(a.waves["delta_H_m"], a.waves["x_m"], a.waves["t_s"], out / "waves.png",
                                  speeds=speeds, d=d, title=title))
    return paths
