"""Figures of a supported-flow analysis (thesis figs. 7.8, 7.9, 7.11, 7.12).

Each figure carries its provenance (engine, N, L, V0, μ_micro, the fit window) in its
title and is written atomically (rendered in memory, then renamed into place).
"""

from __future__ import annotations

import io
from pathlib import Path
from typing import TYPE_CHECKING

import matplotlib

matplotlib.use("Agg")
import matplotlib.pyplot as plt  # noqa: E402


from granflow.io import atomic_write_bytes  # noqa: E402

if TYPE_CHECKING:  # pragma: no cover
    from .supported import SupportedAnalysis

_COLOURS = {0: "tab:blue", 1: "tab:red", 2: "tab:gray"}
_NAMES = {0: "dense", 1: "supported", 2: "gaseous"}


def _save(fig, path: Path) -> Path:
    buf = io.BytesIO()
    fig.savefig(buf, format="png", dpi=110, bbox_inches="tight")
    plt.close(fig)
    atomic_write_bytes(path, buf.getvalue())
    return path


def _title(rec: dict) -> str:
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
    ax.set_title(_title(rec), fontsize=8)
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
    ax[0].set_title(_title(rec), fontsize=8)
    paths.append(_save(fig, out / "V_x.png"))

    fig, ax = _fit_figure(
        s["D_d"], s["Ec_over_mgd"], sel, "E_c / (m g d)",
        el and (el["slope_Ec_over_mgd_per_D_over_d"], el["intercept_Ec_over_mgd"],
                f"fit: μ_eff = {fit['mu_eff']:.3f} ± {fit['mu_eff_err']:.3f}"),
        "D / d", "E_c / (m g d)", "residual")
    if fit:
        ax[0].axvspan(fw["D_start_d"], fw["D_end_d"], color="tab:red", alpha=0.08, label="fit window")
    ax[0].legend(fontsize=8)
    ax[0].set_title(_title(rec), fontsize=8)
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
    fig.suptitle(_title(rec) + f"\nprofiles over {at['frames']} frames, t ∈ "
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
        ax.set_title(_title(rec) + "; dots: h_c", fontsize=8)
        paths.append(_save(fig, out / "nu_map.png"))
    return paths
