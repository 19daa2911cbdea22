"""Figures of the coarse-grained fields (:mod:`cg`): stress components, μ and I profiles,
the momentum balance's two sides, and a campaign's μ(I) with its fit. Profiles are drawn
against y in d, vertical, as the thesis draws them; errors (``*_err``) are error bars or
bands. Style and saving: :mod:`plots`."""

from __future__ import annotations

from collections.abc import Mapping, Sequence
from pathlib import Path
from typing import TYPE_CHECKING, Any

import numpy as np

from . import plots, rheology

if TYPE_CHECKING:  # pragma: no cover
    from .cg import CGResult

__all__ = ["cg_figures", "mu_of_I_figure", "yz_figure"]


def _title(rec: Mapping[str, Any]) -> str:
    p = rec.get("parameters") or {}
    bits = [rec.get("engine", ""), f"{rec['kernel']} w = {rec['width_d']:.2g} d", f"{rec['frames']} frames"]
    if "phi" in p:
        bits.insert(1, f"φ = {p['phi']}°")
    return ", ".join(b for b in bits if b)


def cg_figures(result: "CGResult", out: Path) -> list[Path]:
    """cg_stress.png (σ_yy, σ_xy, σ_xx, σ_zz and the contact/kinetic split), cg_rheology.png
    (μ, I, ν, V_x) and cg_balance.png (measured σ_ay against −∫(ρ g_a + b_a))."""
    import matplotlib.pyplot as plt

    f, r, bal = result.fields, result.record, result.balance
    ax_, fa = r["axis"], r["flow_axis"]
    y = f[f"{ax_}_d"]
    paths = []
    with plots.style():
        fig, axs = plt.subplots(1, 2, figsize=(9, 4.5), sharey=True)
        for name, ls in ((f"sigma_{ax_}{ax_}", "-"), (f"sigma_{fa}{ax_}", "--"),
                         (f"sigma_{fa}{fa}", ":"), ("sigma_zz" if "z" not in (ax_, fa) else f"sigma_{ax_}{ax_}", "-.")):
            axs[0].plot(f[name], y, ls, label=name.replace("sigma_", "σ_"))
            axs[0].fill_betweenx(y, f[name] - f[f"{name}_err"], f[name] + f[f"{name}_err"], alpha=0.2)
        axs[0].set_xlabel("stress (Pa, compressive positive)")
        axs[0].set_ylabel(f"{ax_} (d)")
        axs[0].legend()
        n = f"{ax_}{ax_}"
        axs[1].plot(f[f"sigma_c_{n}"], y, "-", label=f"contact σ^c_{n}")
        axs[1].plot(f[f"sigma_k_{n}"], y, "--", label=f"kinetic σ^k_{n}")
        axs[1].set_xscale("symlog", linthresh=max(1e-3, float(np.nanmax(np.abs(f[f"sigma_k_{n}"]), initial=1e-3))))
        axs[1].set_xlabel("stress (Pa)")
        axs[1].legend()
        fig.suptitle(_title(r))
        paths.append(plots.save(fig, out / "cg_stress.png"))
        plt.close(fig)

        fig, axs = plt.subplots(1, 4, figsize=(12, 4.5), sharey=True)
        for a, name, label in zip(axs, ("mu", "I", "nu", f"v{fa}"),
                                  ("μ = |σ_xy|/σ_yy", "I = γ̇ d / √(P/ρ_p)", "ν = ρ/ρ_p", f"V_{fa} (m/s)")):
            a.errorbar(f[name], y, xerr=f[f"{name}_err"], fmt=".", ms=3)
            a.set_xlabel(label)
        axs[0].set_ylabel(f"{ax_} (d)")
        if np.any(np.asarray(f["I"]) > 0):
            axs[1].set_xscale("log")
        axs[0].set_xlim(0, 1.5)
        y0 = r["momentum_balance"]["y_from_d"]
        for a in axs:
            a.axhline(y0, color="0.6", ls=":", lw=1)
        fig.suptitle(_title(r))
        paths.append(plots.save(fig, out / "cg_rheology.png"))
        plt.close(fig)

        fig, axs = plt.subplots(1, 2, figsize=(9, 4.5), sharey=True)
        yb = bal[f"{ax_}_d"]
        mb = r["momentum_balance"]
        for a, comp, res in ((axs[0], f"{ax_}{ax_}", mb["yy_rel_residual"]), (axs[1], f"{fa}{ax_}", mb["xy_rel_residual"])):
            a.plot(bal[f"sigma_{comp}"], yb, "-", label=f"σ_{comp} measured")
            a.plot(bal[f"predicted_{comp}"], yb, "--", label="−∫(ρg + b) from the top")
            a.set_xlabel("Pa")
            a.set_title(f"{comp}: relative residual {res:.2g}")
            a.legend()
        axs[0].set_ylabel(f"{ax_} (d)")
        fig.suptitle(_title(r))
        paths.append(plots.save(fig, out / "cg_balance.png"))
        plt.close(fig)
    return paths


def mu_of_I_figure(points: Mapping[str, Sequence], path: Path, *,
                   references: Mapping[str, float] | None = None, title: str = "",
                   bands: Mapping[str, tuple[float, float]] | None = None) -> Path:
    """μ(I) points (``I``, ``mu``, ``mu_err``; one colour per ``run`` when given) with the
    fit (``fit``, drawn over the fitted range, its parameters ± errors in the legend),
    horizontal reference lines (name -> μ, e.g. tan φ) and bands (name -> (μ, error), e.g.
    μ_i of the SSH equation, the wall friction μ*)."""
    import matplotlib.pyplot as plt

    I = np.asarray(points["I"], dtype=float)
    mu = np.asarray(points["mu"], dtype=float)
    err = np.asarray(points["mu_err"], dtype=float)
    runs = list(points.get("run") or [""] * I.size)
    labels = dict(points.get("run_labels") or {})
    with plots.style():
        fig, ax = plt.subplots(figsize=(6.5, 4.8))
        for name in dict.fromkeys(runs):
            sel = np.array([r == name for r in runs], dtype=bool)
            ax.errorbar(I[sel], mu[sel], yerr=err[sel], fmt="o", ms=3, capsize=1.5, elinewidth=0.8,
                        label=labels.get(name, Path(name).name if name else "local μ, I (CG)"))
        fit = points.get("fit")
        if fit and I.size and np.any(I > 0):
            xs = np.geomspace(I[I > 0].min(), I.max(), 200)
            ax.plot(xs, rheology.mu_of_I(xs, fit["mu_s"], fit["mu_2"], fit["I0"]), "k-",
                    label=f"fit: μ_s = {fit['mu_s']:.3f} ± {fit['mu_s_err']:.3f}, μ_2 = {fit['mu_2']:.3f} ± "
                          f"{fit['mu_2_err']:.3f}, I_0 = {fit['I0']:.3g} ± {fit['I0_err']:.2g}")
        for k, (name, (value, e)) in enumerate((bands or {}).items()):
            color = ("tab:red", "tab:purple", "tab:brown", "tab:olive")[k % 4]
            ax.axhline(value, color=color, ls="--", lw=1, label=f"{name}: {value:.3f} ± {e:.3f}")
            if e and np.isfinite(e):
                ax.axhspan(value - e, value + e, color=color, alpha=0.12, lw=0)
        for k, (name, value) in enumerate((references or {}).items()):
            ax.axhline(value, color="0.4", ls=("--", ":", "-.")[k % 3], lw=1, label=name)
        ax.set_xscale("log")
        if mu.size and np.nanmin(mu - err) >= 0:
            ax.set_ylim(bottom=0.0)  # a reference below 0 stays in the legend, not the frame
        ax.set_xlabel("I = γ̇ d / √(P/ρ_p)")
        ax.set_ylabel("μ = |σ_xy| / σ_yy")
        ax.legend(fontsize=6.5, loc="lower right", framealpha=0.9)
        if title:
            ax.set_title(title, fontsize=9)
        p = plots.save(fig, path)
        plt.close(fig)
    return p


def yz_figure(result, path: Path) -> Path:
    """V_x, σ_xy and σ_xz over the (z, y) cross-section between the walls (:func:`cg.coarse_grain_yz_run`)."""
    import matplotlib.pyplot as plt

    f, r = result.fields, result.record
    ny, nz = r["grid"]
    y = np.asarray(f["y_d"]).reshape(ny, nz)
    z = np.asarray(f["z_d"]).reshape(ny, nz)
    with plots.style():
        fig, axs = plt.subplots(1, 3, figsize=(11, 4.8), sharey=True)
        for a, name, label in zip(axs, ("vx", "sigma_xy", "sigma_xz"), ("V_x (m/s)", "σ_xy (Pa)", "σ_xz (Pa)")):
            m = a.pcolormesh(z, y, np.asarray(f[name]).reshape(ny, nz), shading="nearest")
            fig.colorbar(m, ax=a, label=label)
            a.set_xlabel("z (d)")
        axs[0].set_ylabel("y (d)")
        fig.suptitle(f"{r.get('engine', '')} {r['kernel']} w = {r['width_d']:.2g} d, {r['frames']} frames")
        p = plots.save(fig, path)
        plt.close(fig)
    return p
