"""The figures of every analysis, in one style: PNG through matplotlib's Agg backend, drawn
as in the thesis (profiles against y in d, vertical), each carrying its provenance (engine,
sizes, parameters, window) in its title, written atomically (:func:`_save`: rendered to
memory at 110 dpi, then renamed into place). Every function returns the path(s) written.

- periodic SSH (§5.2.2, ch. 6): :func:`ssh_figures`, :func:`ssh_equation_figure` (Fig. 5.23);
- supported flows (§7.2–7.3, figs. 7.8, 7.9, 7.11, 7.12): :func:`supported_figures`;
- the open channel's jam front (§7.1.2, fig. 7.6): :func:`front_figure`;
- avalanches (§7.4): :func:`runout_figures`, :func:`runout_report_figure` (figs. 7.17–7.19);
- the open SSH channel (§5.2–5.3): :func:`heap_growth_figure` (Figs. 5.15, 5.29),
  :func:`inflow_figure` (Fig. 5.28), :func:`wave_diagram` (Fig. 5.33),
  :func:`phi_vs_q_figure` (Figs. 5.10, 5.19), :func:`along_x_figure`, and
  :func:`open_run_figures` (all of a run's, from :class:`ssh_open.OpenAnalysis`).

``plots_2d`` and ``plots_channel`` are the former homes of some of these (their names
still import from there).
"""

from __future__ import annotations

import io
from collections.abc import Mapping, Sequence
from pathlib import Path
from typing import TYPE_CHECKING, Any

import matplotlib

matplotlib.use("Agg")
import matplotlib.pyplot as plt  # noqa: E402
import numpy as np  # noqa: E402

from granflow.core.io import atomic_write_bytes  # noqa: E402

from .channel import BcreFit, NetInflow, WaveSpeeds, bcre_model, bcre_residual  # noqa: E402

if TYPE_CHECKING:  # pragma: no cover
    from .avalanche import RunoutAnalysis
    from .ssh_periodic import SSHAnalysis
    from .supported_open import JamAnalysis
    from .supported_periodic import SupportedAnalysis

__all__ = ["ssh_figures", "ssh_equation_figure", "supported_figures", "front_figure",
           "runout_figures", "runout_report_figure", "heap_growth_figure", "inflow_figure",
           "wave_diagram", "phi_vs_q_figure", "along_x_figure", "open_run_figures"]


def _save(fig, path: Path) -> Path:
    """Render ``fig`` to PNG in memory (110 dpi, tight), close it, write ``path`` atomically."""
    buf = io.BytesIO()
    fig.savefig(buf, format="png", dpi=110, bbox_inches="tight")
    plt.close(fig)
    atomic_write_bytes(path, buf.getvalue())
    return Path(path)


# --------------------------------------------------------------------------------------
# periodic SSH (§5.2.2, ch. 6)
# --------------------------------------------------------------------------------------


def _ssh_title(rec: dict) -> str:
    v = rec["parameters"]
    w = rec["steady_window"]
    return (f"{rec['engine']}: N = {rec['N']}, W = {v['W'] / v['d']:.3g}d, φ = {v['phi']:g}°, "
            f"μ_G/P = {v['mu_wall']:g}; t ∈ [{w['t_start_s']:.2f}, {w['t_end_s']:.2f}] s")


def ssh_figures(a: "SSHAnalysis", out: Path) -> list[Path]:
    """profiles.png (V_x, ν, n_c, T as Figs. 6.2/6.6/6.7/6.9), packing_semilog.png, series.png."""
    rec, p, fine = a.record, a.profiles_y, a.packing_fine
    h = rec["flowing_thickness"]
    paths = []

    fig, ax = plt.subplots(1, 4, figsize=(14, 5), sharey=True)
    ax[0].semilogx(np.abs(p["vx"]), p["y_d"], ".-")
    ax[0].set_xlabel("|V_x| (m/s)")
    ax[0].set_ylabel("y / d")
    ax[0].axhline(rec["free_surface_d"], color="k", lw=0.8, ls=":", label="free surface")
    ax[0].axhline(h["y_base_d"], color="r", lw=0.8, ls="--", label=f"h = {h['h_d']:.2f} d")
    ax[0].legend(fontsize=8)
    ax[1].plot(fine["nu"], fine["y_d"], "-", lw=0.8, label="ν, d/10 slabs")
    pf = rec.get("packing_fit")
    if pf:
        model = pf["nu0"] * (1 - np.exp((fine["y_d"] - pf["y0_d"]) / pf["lambda_d"]))
        ok = fine["y_d"] < pf["y0_d"]
        ax[1].plot(model[ok], fine["y_d"][ok], "r--", label=f"fit λ = {pf['lambda_d']:.1f} d")
    ax[1].set_xlabel("ν")
    ax[1].legend(fontsize=8)
    ax[2].plot(p["n_c"], p["y_d"], ".-")
    ax[2].set_xlabel("contacts per grain n_c")
    for comp, style in (("Tx", "-"), ("Ty", "--"), ("Tz", ":")):
        ax[3].semilogx(p[comp], p["y_d"], style, label=comp)
    ax[3].set_xlabel("T (m²/s²)")
    ax[3].legend(fontsize=8)
    fig.suptitle(_ssh_title(rec), fontsize=10)
    paths.append(_save(fig, out / "profiles.png"))

    if pf:
        fig, ax = plt.subplots(figsize=(5, 4))
        nu0 = pf["nu0"]
        ok = (fine["nu"] > 0) & (fine["nu"] < nu0)
        ax.plot(fine["y_d"][ok], np.log((nu0 - fine["nu"][ok]) / nu0), ".", ms=3)
        yy = fine["y_d"][ok]
        ax.plot(yy, (yy - pf["y0_d"]) / pf["lambda_d"], "r-", label=f"slope 1/λ, λ = {pf['lambda_d']:.1f} d")
        ax.set_xlabel("y / d")
        ax.set_ylabel("ln((ν0 − ν)/ν0)")
        ax.legend(fontsize=8)
        ax.set_title(_ssh_title(rec), fontsize=8)
        paths.append(_save(fig, out / "packing_semilog.png"))

    fig, ax = plt.subplots(1, 2, figsize=(9, 5), sharey=True)
    ax[0].plot(p["omegaz"], p["y_d"], ".-", label="ω_z")
    ax[0].plot(p["vorticity"], p["y_d"], "r--", label="−½ ∂V_x/∂y")
    ax[0].set_xlabel("rad/s")
    ax[0].set_ylabel("y / d")
    ax[0].legend(fontsize=8)
    ax[1].plot(p["Tx_over_Ty"], p["y_d"], "-", label="T_x/T_y")
    ax[1].plot(p["Tz_over_Ty"], p["y_d"], "--", label="T_z/T_y")
    ax[1].set_xlabel("temperature ratio")
    ax[1].legend(fontsize=8)
    fig.suptitle(_ssh_title(rec), fontsize=10)
    paths.append(_save(fig, out / "rotation_temperature_ratios.png"))

    s = a.series
    if s:
        fig, ax = plt.subplots(2, 1, figsize=(6, 5), sharex=True)
        ax[0].plot(s["time"], s["ke"])
        ax[0].set_ylabel("E_c (J)")
        ax[1].plot(s["time"], s["Q"])
        ax[1].set_ylabel("Q (grains/s)")
        ax[1].set_xlabel("t (s)")
        for a_ in ax:
            a_.axvspan(rec["steady_window"]["t_start_s"], rec["steady_window"]["t_end_s"],
                       color="g", alpha=0.15, label="steady window")
        ax[0].legend(fontsize=8)
        ax[0].set_title(_ssh_title(rec), fontsize=8)
        paths.append(_save(fig, out / "series.png"))
    return paths


def ssh_equation_figure(tan_phi: np.ndarray, h_over_w: np.ndarray, fit, labels: list[str],
                        path: Path) -> Path:
    """tan φ against h/W with the SSH-equation fit (Fig. 5.23)."""
    fig, ax = plt.subplots(figsize=(5, 4))
    ax.plot(h_over_w, tan_phi, "o")
    x = np.linspace(0, max(h_over_w) * 1.1, 50)
    ax.plot(x, fit.mu_i + fit.mu_w * x, "r-",
            label=f"μ_i = {fit.mu_i:.3f} ± {fit.mu_i_err:.3f}, μ_w = {fit.mu_w:.3f} ± {fit.mu_w_err:.3f}")
    ax.set_xlabel("h / W")
    ax.set_ylabel("tan φ")
    ax.legend(fontsize=8)
    ax.set_title("SSH equation tan φ = μ_i + μ_w h/W: " + ", ".join(sorted(set(labels))), fontsize=8)
    return _save(fig, Path(path))


# --------------------------------------------------------------------------------------
# supported flows (§7.2-7.3)
# --------------------------------------------------------------------------------------


_COLOURS = {0: "tab:blue", 1: "tab:red", 2: "tab:gray"}
_NAMES = {0: "dense", 1: "supported", 2: "gaseous"}


def _supported_title(rec: dict) -> str:
    v = rec["parameters"]
    return (f"{rec['engine']}: N = {rec['N']}, L = {rec['L_d']:.3g}d, h0 = {v['h0'] / v['d']:.3g}d, "
            f"V0 = {v['v0']:g} m/s, μ_micro = {v['mu']:g}; regime {rec['regime']}")


def _shade(ax, rec: dict) -> None:
    f = rec.get("fit")
    if f:
        w = f["window"]
        ax.axvspan(w["t_start_s"], w["t_end_s"], color="tab:red", alpha=0.08, label="fit window")


def _fit_figure(x, y, sel, label, line, xlabel: str, ylabel: str, residual_label: str):
    """Data against x over a panel of its residuals from a straight-line fit on ``sel``
    (``line``: slope, intercept, legend text; None draws the data alone)."""
    fig, ax = plt.subplots(2, 1, figsize=(7, 6), sharex=True, gridspec_kw={"height_ratios": [3, 1]})
    ax[0].plot(x, y, "-", lw=1, label=label)
    if line:
        slope, intercept, text = line
        fitted = slope * x[sel] + intercept
        ax[0].plot(x[sel], fitted, "r--", label=text)
        ax[1].plot(x[sel], y[sel] - fitted, "-", lw=0.8)
        ax[1].axhline(0, color="k", lw=0.5)
    ax[0].set_ylabel(ylabel)
    ax[1].set_xlabel(xlabel)
    ax[1].set_ylabel(residual_label)
    return fig, ax


def supported_figures(a: "SupportedAnalysis", out: Path) -> list[Path]:
    """h_c.png, V_x.png, E_c_D.png, profiles.png, nu_map.png in ``out``."""
    rec, s, fr, p = a.record, a.series, a.frames, a.profiles
    fit = rec.get("fit")
    paths = []

    # h_c(t), per frame, coloured by regime (fig. 7.9a)
    fig, ax = plt.subplots(figsize=(7, 4))
    for code, name in _NAMES.items():
        sel = fr["regime"] == code
        if sel.any():
            ax.plot(fr["t_s"][sel], fr["h_c_d"][sel], "o", ms=3, color=_COLOURS[code], label=name)
    _shade(ax, rec)
    w = rec.get("supported_window")
    if w and w.get("t_star_s") is not None:
        ax.axvline(w["t_star_s"], color="k", ls="--", lw=0.8, label="t*")
    ax.set_xlabel("t (s)")
    ax.set_ylabel(f"h_c / d  (ν = {rec['regime_criteria']['nu_c']:g})")
    ax.set_title(_supported_title(rec), fontsize=8)
    ax.legend(fontsize=8)
    paths.append(_save(fig, out / "h_c.png"))

    # V_x(t) with the sliding-block line (fig. 7.9b / 7.11), E_c(D) with its fit (fig. 7.12)
    sel = None
    if fit:
        fw = fit["window"]
        sel = (s["t_s"] >= fw["t_start_s"]) & (s["t_s"] <= fw["t_end_s"])
    vl, el = (fit["velocity_line"], fit["energy_line"]) if fit else (None, None)
    fig, ax = _fit_figure(
        s["t_s"], s["V_x_m_per_s"], sel, "⟨V_x⟩",
        vl and (vl["slope_m_per_s2"], vl["intercept_m_per_s"],
                f"fit: μ = {fit['mu_from_velocity']:.3f} ± {fit['mu_from_velocity_err']:.3f}"),
        "t (s)", "⟨V_x⟩ (m/s)", "residual (m/s)")
    _shade(ax[0], rec)
    ax[0].legend(fontsize=8)
    ax[0].set_title(_supported_title(rec), fontsize=8)
    paths.append(_save(fig, out / "V_x.png"))

    fig, ax = _fit_figure(
        s["D_d"], s["Ec_over_mgd"], sel, "E_c / (m g d)",
        el and (el["slope_Ec_over_mgd_per_D_over_d"], el["intercept_Ec_over_mgd"],
                f"fit: μ_eff = {fit['mu_eff']:.3f} ± {fit['mu_eff_err']:.3f}"),
        "D / d", "E_c / (m g d)", "residual")
    if fit:
        ax[0].axvspan(fw["D_start_d"], fw["D_end_d"], color="tab:red", alpha=0.08, label="fit window")
    ax[0].legend(fontsize=8)
    ax[0].set_title(_supported_title(rec), fontsize=8)
    paths.append(_save(fig, out / "E_c_D.png"))

    # Profiles across the flow (fig. 7.8)
    fig, ax = plt.subplots(1, 4, figsize=(14, 5), sharey=True)
    y = p["y_d"]
    ax[0].plot(p["V_x"], y, ".-")
    ax[0].set_xlabel("V_x (m/s)")
    ax[0].set_ylabel("y / d")
    ax[1].plot(p["nu"], y, ".-")
    ax[1].axvline(rec["regime_criteria"]["nu_c"], color="k", ls=":", lw=0.8, label="ν_c")
    ax[1].set_xlabel("ν")
    ax[2].plot(p["T_x"], y, ".-", label="T_x")
    ax[2].plot(p["T_y"], y, ".-", label="T_y")
    ax[2].set_xlabel("T (m²/s²)")
    ax[2].legend(fontsize=8)
    ax[3].plot(p["psi6"], y, ".-")
    ax[3].set_xlabel("|Ψ6|")
    at = rec["profiles_at"]
    if at.get("h_c_d") is not None:
        for a_ in ax:
            a_.axhline(at["h_c_d"], color="r", ls="--", lw=0.8)
    fig.suptitle(_supported_title(rec) + f"\nprofiles over {at['frames']} frames, t ∈ "
                 f"[{at['t_range_s'][0]:.2f}, {at['t_range_s'][1]:.2f}] s; dashed: h_c", fontsize=8)
    paths.append(_save(fig, out / "profiles.png"))

    # ν(y, t) map
    nm = a.nu_maps
    if nm:
        fig, ax = plt.subplots(figsize=(8, 4))
        t, yy, nu = nm["t_s"], nm["y_d"], nm["nu"]
        im = ax.pcolormesh(t, yy, nu.T, shading="nearest", vmin=0, vmax=0.9, cmap="viridis")
        ax.plot(fr["t_s"], fr["h_c_d"], "w.", ms=2)
        fig.colorbar(im, ax=ax, label="ν")
        ax.set_xlabel("t (s)")
        ax.set_ylabel("y / d")
        ax.set_title(_supported_title(rec) + "; dots: h_c", fontsize=8)
        paths.append(_save(fig, out / "nu_map.png"))
    return paths


# --------------------------------------------------------------------------------------
# the jam front of the open 2D channel (§7.1.2)
# --------------------------------------------------------------------------------------


def front_figure(a: "JamAnalysis", out: Path) -> Path:
    """front.png: the x–t map of ⟨V_x⟩/V0 with the jam front x_f(t) (thesis fig. 7.6)."""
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


# --------------------------------------------------------------------------------------
# avalanches (§7.4)
# --------------------------------------------------------------------------------------


def runout_figures(a: "RunoutAnalysis", out: Path, base: tuple[np.ndarray, np.ndarray]) -> list[Path]:
    """runout.png (initial and final grains over the ``base`` line (x, y in m), the centres
    of mass) and v_mean.png (⟨|v|⟩ and v_rms against t, fig. 7.18) of one avalanche."""
    r, v = a.record, a.record["parameters"]
    d = v["d"]
    title = (f"{r['engine']}: N = {r['N']}, H = {v['drop_height'] / d:.0f}d, φ = {v['phi']:g}°: "
             f"α = {r['alpha']:.3f}, β = {r['beta']:.3f}")
    fig, ax = plt.subplots(figsize=(10, 3.5))
    xs, ys = base
    ax.plot(xs / d, ys / d, "k-", lw=1, label="base")
    ax.plot(a.initial["x"] / d, a.initial["y"] / d, ".", ms=2, color="tab:blue", label="initial")
    ax.plot(a.final["x"] / d, a.final["y"] / d, ".", ms=2, color="tab:red", label="final")
    for key, col in (("cm_initial_d", "tab:blue"), ("cm_final_d", "tab:red")):
        ax.plot(*r[key], "o", mfc="none", mec=col, ms=9)
    ax.set_xlabel("x / d")
    ax.set_ylabel("y / d")
    ax.set_aspect("equal", adjustable="datalim")
    ax.legend(fontsize=8)
    ax.set_title(title, fontsize=9)
    paths = [_save(fig, out / "runout.png")]
    fig, ax = plt.subplots(figsize=(6, 3.5))
    ax.plot(a.series["t_s"], a.series["v_mean_m_per_s"], label="⟨|v|⟩")
    ax.plot(a.series["t_s"], a.series["v_rms_m_per_s"], lw=0.8, label="v_rms")
    ax.axhline(v["v_stop"], color="gray", ls=":", label="v_stop")
    ax.set_yscale("log")
    ax.set_xlabel("t (s)")
    ax.set_ylabel("speed (m/s)")
    ax.legend(fontsize=8)
    ax.set_title(title, fontsize=9)
    paths.append(_save(fig, out / "v_mean.png"))
    return paths


def runout_report_figure(cols: dict[str, np.ndarray], records: Sequence[dict[str, Any]], out: Path) -> Path:
    """alpha_beta_vs_N.png: α, β, α_q99, L_max and ⟨v⟩_max against N over runs (figs. 7.17-7.19)."""
    fig, (ax, bx) = plt.subplots(1, 2, figsize=(9, 3.5))
    ax.semilogx(cols["N"], cols["alpha"], "o-", label="α = H_max/L_max")
    ax.semilogx(cols["N"], cols["beta"], "s-", label="β = H/L (centre of mass)")
    ax.semilogx(cols["N"], cols["alpha_q99"], "^:", label="α without the 1 % farthest grains")
    ax.set_xlabel("N")
    ax.set_ylabel("aspect ratio")
    ax.legend(fontsize=8)
    bx.semilogx(cols["N"], cols["L_max_d"], "o-", color="tab:green")
    bx.set_xlabel("N")
    bx.set_ylabel("L_max / d", color="tab:green")
    b2 = bx.twinx()
    b2.semilogx(cols["N"], cols["v_mean_max_m_per_s"], "s--", color="tab:purple")
    b2.set_ylabel("⟨v⟩_max (m/s)", color="tab:purple")
    for axis in (ax, bx):  # label the N values only (log-axis minor labels collide)
        axis.minorticks_off()
        axis.set_xticks(cols["N"], [f"{n:.0f}" for n in cols["N"]])
    if records:
        r, v = records[0], records[0]["parameters"]
        fig.suptitle(f"{r['engine']}: H = {v['drop_height'] / v['d']:.0f}d, φ = {v['phi']:g}°, "
                     f"μ = {v['mu']:g} (thesis figs. 7.17-7.19)", fontsize=9)
    return _save(fig, out / "alpha_beta_vs_N.png")


# --------------------------------------------------------------------------------------
# the open SSH channel (§5.2-5.3)
# --------------------------------------------------------------------------------------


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
    return _save(fig, Path(path))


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
    return _save(fig, Path(path))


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
    return _save(fig, Path(path))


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
    return _save(fig, Path(path))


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
    return _save(fig, Path(path))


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
    paths.append(_save(fig, out / "grains_in_channel.png"))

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
