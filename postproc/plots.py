"""Figures of an SSH analysis, drawn as in the thesis (profiles against y in d, vertical).

Every figure carries its provenance (engine, N, W, φ, μ_G/P, steady window) in its title.
Files are written atomically (rendered to memory, then renamed into place).
"""

from __future__ import annotations

from pathlib import Path
from typing import TYPE_CHECKING

import matplotlib

matplotlib.use("Agg")
import matplotlib.pyplot as plt  # noqa: E402
import numpy as np  # noqa: E402

from granflow.io import atomic_write_bytes  # noqa: E402

if TYPE_CHECKING:  # pragma: no cover
    from .ssh import SSHAnalysis


def _save(fig, path: Path) -> None:
    import io

    buf = io.BytesIO()
    fig.savefig(buf, format="png", dpi=110, bbox_inches="tight")
    plt.close(fig)
    atomic_write_bytes(path, buf.getvalue())


def _title(rec: dict) -> str:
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
    fig.suptitle(_title(rec), fontsize=10)
    paths.append(out / "profiles.png")
    _save(fig, paths[-1])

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
        ax.set_title(_title(rec), fontsize=8)
        paths.append(out / "packing_semilog.png")
        _save(fig, paths[-1])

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
    fig.suptitle(_title(rec), fontsize=10)
    paths.append(out / "rotation_temperature_ratios.png")
    _save(fig, paths[-1])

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
        ax[0].set_title(_title(rec), fontsize=8)
        paths.append(out / "series.png")
        _save(fig, paths[-1])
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
    _save(fig, path)
    return path
