"""The figures of every analysis, in one style, drawn as in the thesis (profiles against y
in d, vertical), each carrying its provenance (engine, sizes, parameters, window) in its
title. Every function returns the path(s) written.

One style for all (:data:`STYLE`, :func:`style`, :func:`apply_style`): the Okabe–Ito
colour-blind-safe palette (:data:`PALETTE`; data in blue, fits in vermillion, references
in grey/black, dashes as well as colours), ticks inside on all four sides, units on every
axis. :func:`save` writes the PNG (150 dpi) and, beside it, the same figure as SVG
(:data:`FORMATS`; colour maps rasterised inside it), each atomically. Figures of other
modules use the same: ``with plots.style(): fig, ax = plt.subplots(); ...;
plots.save(fig, path)``.

Conventions (so that a figure can go into a paper): a fit line is drawn only over the
range it was fitted on; profile slabs holding few grains (fewer than
:data:`MIN_COUNT_FRACTION` of the fullest slab's count over the window) are not drawn,
and the figure says so; the tangent construction of the flowing thickness h (§5.1.2)
is drawn, not only its result; statistical errors (``*_err``) are error bars.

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

import contextlib
import functools
import io
from collections.abc import Callable, Iterator, Mapping, Sequence
from pathlib import Path
from typing import TYPE_CHECKING, Any, TypeVar

import matplotlib

matplotlib.use("Agg")
import matplotlib.pyplot as plt  # noqa: E402
import numpy as np  # noqa: E402
from cycler import cycler  # noqa: E402

from granflow.core.io import atomic_write_bytes  # noqa: E402

from .channel import BcreFit, NetInflow, WaveSpeeds, bcre_model, bcre_residual  # noqa: E402

if TYPE_CHECKING:  # pragma: no cover
    from .avalanche import RunoutAnalysis
    from .ssh_periodic import SSHAnalysis
    from .supported_open import JamAnalysis
    from .supported_periodic import SupportedAnalysis

__all__ = ["PALETTE", "STYLE", "FORMATS", "MIN_COUNT_FRACTION", "style", "styled", "apply_style",
           "save", "sparse_bins", "mask_note", "ssh_figures", "ssh_equation_figure",
           "supported_figures", "front_figure", "runout_figures", "runout_report_figure",
           "heap_growth_figure", "inflow_figure", "wave_diagram", "phi_vs_q_figure",
           "along_x_figure", "open_run_figures"]

# --------------------------------------------------------------------------------------
# the one style
# --------------------------------------------------------------------------------------

#: Okabe & Ito's colour-blind-safe palette (2008), by name.
PALETTE = {"blue": "#0072b2", "vermillion": "#d55e00", "green": "#009e73", "purple": "#cc79a7",
           "orange": "#e69f00", "sky": "#56b4e9", "yellow": "#f0e442", "black": "#000000",
           "grey": "#7f7f7f"}
#: The roles of the colours: measured data, a fit or model, a reference (surface, window).
DATA, FIT, REF, SHADE = PALETTE["blue"], PALETTE["vermillion"], "0.25", PALETTE["green"]
_CYCLE = [PALETTE[k] for k in ("blue", "vermillion", "green", "purple", "orange", "sky", "black")]
#: matplotlib rcParams of every granflow figure (:func:`style`).
STYLE: dict[str, Any] = {
    "axes.prop_cycle": cycler(color=_CYCLE),
    "font.size": 9, "axes.labelsize": 9, "axes.titlesize": 8, "figure.titlesize": 9,
    "legend.fontsize": 7.5, "legend.frameon": False, "xtick.labelsize": 8, "ytick.labelsize": 8,
    "xtick.direction": "in", "ytick.direction": "in", "xtick.top": True, "ytick.right": True,
    "xtick.minor.visible": False, "axes.linewidth": 0.8, "lines.linewidth": 1.2,
    "lines.markersize": 3.5, "errorbar.capsize": 2, "image.cmap": "viridis",
    "savefig.bbox": "tight", "svg.hashsalt": "granflow", "svg.fonttype": "path",
    "axes.formatter.use_mathtext": True,
}
#: Formats written by :func:`save`: the PNG first (the path returned), the others beside it.
FORMATS: tuple[str, ...] = ("png", "svg")
PNG_DPI = 150
#: Profile slabs with fewer grains than this fraction of the fullest slab's (summed over
#: the window) are not drawn: their means and variances are noise (the dilute top layer).
MIN_COUNT_FRACTION = 0.05

F = TypeVar("F", bound=Callable[..., Any])


@contextlib.contextmanager
def style() -> Iterator[None]:
    """Draw inside ``with plots.style():`` to get granflow's figure style (:data:`STYLE`)."""
    with plt.rc_context(STYLE):
        yield


def styled(func: F) -> F:
    """Decorator: run a figure function inside :func:`style`."""

    @functools.wraps(func)
    def wrapper(*args: Any, **kwargs: Any) -> Any:
        with style():
            return func(*args, **kwargs)

    return wrapper  # type: ignore[return-value]


def apply_style(fig) -> Any:
    """Restyle a figure drawn outside :func:`style` (ticks inside on four sides, fonts,
    the palette for lines drawn in matplotlib's default colours); returns it."""
    default = [matplotlib.colors.to_hex(c["color"]) for c in matplotlib.rcParamsDefault["axes.prop_cycle"]]
    for ax in fig.axes:
        ax.tick_params(direction="in", top=True, right=True, labelsize=STYLE["xtick.labelsize"])
        ax.xaxis.label.set_size(STYLE["axes.labelsize"])
        ax.yaxis.label.set_size(STYLE["axes.labelsize"])
        ax.title.set_size(STYLE["axes.titlesize"])
        for line in ax.get_lines():
            c = matplotlib.colors.to_hex(line.get_color())
            if c in default:
                line.set_color(_CYCLE[default.index(c) % len(_CYCLE)])
    return fig


def save(fig, path: str | Path, formats: Sequence[str] | None = None) -> Path:
    """Write ``fig`` as PNG at ``path`` (150 dpi) and in the other :data:`FORMATS` beside
    it (same stem), each rendered to memory then written atomically; closes the figure.
    Returns the PNG's path."""
    path = Path(path)
    for ax in fig.axes:  # colour maps as images inside vector files (size, viewers)
        for coll in ax.collections:
            if isinstance(coll, matplotlib.collections.QuadMesh):
                coll.set_rasterized(True)
    try:
        for fmt in formats or FORMATS:
            buf = io.BytesIO()
            meta = {"Date": None} if fmt == "svg" else ({"CreationDate": None} if fmt == "pdf" else {})
            with style():
                fig.savefig(buf, format=fmt, dpi=PNG_DPI, bbox_inches="tight", metadata=meta or None)
            atomic_write_bytes(path.with_suffix(f".{fmt}"), buf.getvalue())
    finally:
        plt.close(fig)
    return path.with_suffix(".png") if "png" in (formats or FORMATS) else path


_save = save  # the former private name (plots_2d, plots_channel)


def sparse_bins(count: Any, fraction: float = MIN_COUNT_FRACTION) -> np.ndarray:
    """True where a slab holds fewer grains than ``fraction`` × the fullest slab's count
    (``count``: grains per slab, summed or per frame: the ratio is the same); NaN counts
    are sparse."""
    c = np.asarray(count, dtype=float)
    top = np.nanmax(c) if c.size and np.any(np.isfinite(c)) else 0.0
    return ~(np.nan_to_num(c, nan=-1.0) >= fraction * top) if top > 0 else np.ones(c.shape, bool)


def _masked(values: Any, mask: np.ndarray) -> np.ndarray:
    out = np.array(values, dtype=float)
    out[mask] = np.nan
    return out


def mask_note(fig, mask: np.ndarray, fraction: float = MIN_COUNT_FRACTION) -> None:
    """Say under the figure how many slabs were left out by :func:`sparse_bins`."""
    n = int(np.count_nonzero(mask))
    fig.text(0.01, -0.01, f"{n} of {mask.size} slabs not drawn: fewer than {fraction:.0%} of "
             "the fullest slab's grains over the window", fontsize=7, color="0.3",
             ha="left", va="top")


def _tag(artist, gid: str):
    """Name an artist (its SVG id; the tests find it by this name)."""
    (artist[0] if isinstance(artist, list) else artist).set_gid(gid)
    return artist


# --------------------------------------------------------------------------------------
# periodic SSH (§5.2.2, ch. 6)
# --------------------------------------------------------------------------------------


def _err_of(table: Mapping[str, Any], name: str, mask: np.ndarray | None = None) -> np.ndarray | None:
    """The column ``name_err`` of ``table`` (its statistical error), masked like the values;
    None where the table has none (records written before the errors were)."""
    if name + "_err" not in table:
        return None
    err = np.asarray(table[name + "_err"], dtype=float)
    return err if mask is None else _masked(err, mask)


def _xerr(ax, x, y, err, gid: str, color: str = DATA, label: str | None = None):
    """Horizontal ±1σ error bars of a profile drawn against y, where value and error are
    finite; the bars (a LineCollection) are named ``gid``. Nothing without ``err``."""
    if err is None:
        return None
    x, y, err = (np.asarray(a, dtype=float) for a in (x, y, err))
    ok = np.isfinite(x) & np.isfinite(err) & np.isfinite(y)
    if not ok.any():
        return None
    c = ax.errorbar(x[ok], y[ok], xerr=err[ok], fmt="none", ecolor=color, elinewidth=0.7,
                    capsize=1.5, alpha=0.85, label=label)
    c.lines[2][0].set_gid(gid)
    return c


def _xband(ax, x, y, err, gid: str, color: str = DATA, log: bool = False):
    """A ±1σ band x ± err around a profile drawn against y (a PolyCollection named ``gid``);
    on a log axis the lower edge is kept positive."""
    if err is None:
        return None
    x, y, err = (np.asarray(a, dtype=float) for a in (x, y, err))
    ok = np.isfinite(x) & np.isfinite(err) & np.isfinite(y)
    if not ok.any():
        return None
    lo, hi = x - err, x + err
    if log:
        lo = np.where(lo > 0, lo, 0.1 * x)
    band = ax.fill_betweenx(y, lo, hi, where=ok, color=color, alpha=0.25, lw=0, interpolate=False)
    band.set_gid(gid)
    return band


def _ssh_title(rec: dict) -> str:
    v = rec["parameters"]
    w = rec["steady_window"]
    return (f"{rec['engine']}: N = {rec['N']}, W = {v['W'] / v['d']:.3g}d, φ = {v['phi']:g}°, "
            f"μ_G/P = {v['mu_wall']:g}; t ∈ [{w['t_start_s']:.2f}, {w['t_end_s']:.2f}] s")


def _packing_fit_range(rec: dict) -> tuple[float, float]:
    pf = rec["packing_fit"]
    lo, hi = pf.get("fit_range_d") or (2.0, rec["free_surface_d"])  # older records: the default
    return float(lo), float(hi)


def _draw_tangent(ax, rec: dict, d: float, vx: np.ndarray, y: np.ndarray) -> None:
    """The tangent construction of h (§5.1.2) on a linear V_x(y) panel: the line fitted to
    the steepest part of V_x(y), extended down to V_x = 0 at y_base; h between y_base and
    the free surface."""
    h = rec["flowing_thickness"]
    slope, y0, ys = h.get("tangent_slope_per_s"), h["y_base_d"], rec["free_surface_d"]
    if slope:
        lo, hi = h.get("fit_range_d") or (y0, ys)
        sel = (y >= lo) & (y <= hi)
        ax.plot(vx[sel], y[sel], "o", ms=4, mfc="none", mec=FIT, label="tangent fitted on")
        yy = np.array([y0, hi])
        _tag(ax.plot(slope * (yy - y0) * d, yy, "--", color=FIT, lw=1,
                     label=f"tangent, dV_x/dy = {slope:.3g} s⁻¹"), "tangent")
    _tag(ax.axhline(ys, color=REF, lw=0.8, ls=":", label="free surface"), "free_surface")
    _tag(ax.axhline(y0, color=FIT, lw=0.6, ls="-."), "y_base")
    x_arrow = 0.92 * np.nanmax(vx) if np.any(np.isfinite(vx)) else 0.0
    ax.annotate("", xy=(x_arrow, y0), xytext=(x_arrow, ys),
                arrowprops={"arrowstyle": "<->", "color": REF, "lw": 0.8})
    ax.text(x_arrow, 0.5 * (y0 + ys), f" h = {h['h_d']:.2f} d", ha="right", va="center",
            fontsize=7.5, rotation=90)


@styled
def ssh_figures(a: "SSHAnalysis", out: Path, *, min_count_fraction: float = MIN_COUNT_FRACTION) -> list[Path]:
    """profiles.png (V_x with the tangent construction of h, |V_x| on a log scale, ν with its
    fit, n_c, T: Figs. 6.2/6.6/6.7/6.9), packing_semilog.png, rotation_temperature_ratios.png,
    series.png. Slabs with fewer than ``min_count_fraction`` of the fullest slab's grains
    are not drawn (:func:`sparse_bins`). The profiles' statistical errors (``*_err``
    columns: batch means over frame blocks) are ±1σ error bars (V_x, |V_x|, n_c, ω_z) or
    bands (ν, T)."""
    rec, p, fine = a.record, a.profiles_y, a.packing_fine
    d = rec["parameters"]["d"]
    y = np.asarray(p["y_d"], dtype=float)
    sparse = sparse_bins(p["count"], min_count_fraction)
    col = {k: _masked(p[k], sparse) for k in ("vx", "n_c", "Tx", "Ty", "Tz", "omegaz", "vorticity",
                                               "Tx_over_Ty", "Tz_over_Ty")}
    paths = []

    fig, ax = plt.subplots(1, 5, figsize=(15, 5), sharey=True)
    _tag(ax[0].plot(col["vx"], y, ".-", color=DATA, label="V_x"), "vx")
    nblk = (rec.get("profile_errors") or {}).get("blocks")
    _xerr(ax[0], col["vx"], y, _err_of(p, "vx", sparse), "vx_err",
          label=f"±1σ ({nblk} frame blocks)" if nblk else "±1σ")
    _draw_tangent(ax[0], rec, d, col["vx"], y)
    ax[0].set_xlabel("V_x (m/s)")
    ax[0].set_ylabel("y / d")
    ax[0].set_xlim(left=min(0.0, float(np.nanmin(col["vx"])) if np.any(np.isfinite(col["vx"])) else 0.0))
    ax[0].legend(loc="lower right")
    ax[1].semilogx(np.abs(col["vx"]), y, ".-", color=DATA, label="|V_x|")
    _xerr(ax[1], np.abs(col["vx"]), y, _err_of(p, "vx", sparse), "abs_vx_err")
    h = rec["flowing_thickness"]
    ax[1].axhline(h["y_base_d"], color=FIT, lw=0.6, ls="-.", label="y_base (tangent)")
    ax[1].axhline(rec["free_surface_d"], color=REF, lw=0.8, ls=":")
    ax[1].set_xlabel("|V_x| (m/s)")
    ax[1].legend(loc="lower right")
    ax[2].plot(fine["nu"], fine["y_d"], "-", lw=0.8, color=DATA, label="ν, d/10 slabs")
    _xband(ax[2], fine["nu"], fine["y_d"], _err_of(fine, "nu"), "nu_band")
    pf = rec.get("packing_fit")
    if pf:
        lo, hi = _packing_fit_range(rec)
        yy = np.linspace(lo, min(hi, pf["y0_d"]), 200)
        model = pf["nu0"] * (1 - np.exp((yy - pf["y0_d"]) / pf["lambda_d"]))
        _tag(ax[2].plot(model, yy, "--", color=FIT,
                        label=f"fit on [{lo:.3g}, {hi:.3g}] d,\nλ = {pf['lambda_d']:.2g} ± "
                        f"{pf['lambda_err_d']:.1g} d"), "nu_fit")
    ax[2].set_xlabel("packing fraction ν")
    ax[2].legend(loc="lower left")
    ax[3].plot(col["n_c"], y, ".-", color=DATA)
    _xerr(ax[3], col["n_c"], y, _err_of(p, "n_c", sparse), "n_c_err")
    ax[3].set_xlabel("contacts per grain n_c")
    for comp, ls in (("Tx", "-"), ("Ty", "--"), ("Tz", ":")):
        line, = ax[3 + 1].semilogx(col[comp], y, ls, label=f"T_{comp[1]}")
        _xband(ax[4], col[comp], y, _err_of(p, comp, sparse), f"{comp}_band", line.get_color(), log=True)
    ax[4].set_xlabel("granular temperature T (m²/s²)")
    for a_ in (ax[1], ax[4]):
        a_.xaxis.set_minor_formatter(matplotlib.ticker.NullFormatter())
    ax[4].legend()
    fig.suptitle(_ssh_title(rec))
    mask_note(fig, sparse, min_count_fraction)
    paths.append(save(fig, out / "profiles.png"))

    if pf:
        paths.append(_packing_semilog(rec, fine, out / "packing_semilog.png"))

    fig, ax = plt.subplots(1, 2, figsize=(9, 5), sharey=True)
    _tag(ax[0].plot(col["omegaz"], y, ".-", color=DATA, label="ω_z"), "omegaz")
    _xerr(ax[0], col["omegaz"], y, _err_of(p, "omegaz", sparse), "omegaz_err")
    ax[0].plot(col["vorticity"], y, "--", color=FIT, label="−½ ∂V_x/∂y")
    ax[0].set_xlabel("ω_z, −½ ∂V_x/∂y (rad/s)")
    ax[0].set_ylabel("y / d")
    ax[0].legend()
    _tag(ax[1].plot(col["Tx_over_Ty"], y, "-", color=DATA, label="T_x/T_y"), "Tx_over_Ty")
    ax[1].plot(col["Tz_over_Ty"], y, "--", color=PALETTE["green"], label="T_z/T_y")
    ax[1].axvline(1.0, color=REF, lw=0.6, ls=":")
    ax[1].set_xlabel("temperature ratio (dimensionless)")
    ax[1].legend()
    for a_ in ax:
        a_.axhline(rec["free_surface_d"], color=REF, lw=0.8, ls=":")
    fig.suptitle(_ssh_title(rec))
    mask_note(fig, sparse, min_count_fraction)
    paths.append(save(fig, out / "rotation_temperature_ratios.png"))

    s = a.series
    if s:
        fig, ax = plt.subplots(2, 1, figsize=(6, 5), sharex=True)
        ax[0].plot(s["time"], s["ke"], color=DATA)
        ax[0].set_ylabel("E_c (J)")
        ax[1].plot(s["time"], s["Q"], color=DATA)
        ax[1].set_ylabel("Q (grains/s)")
        ax[1].set_xlabel("t (s)")
        for a_ in ax:
            a_.axvspan(rec["steady_window"]["t_start_s"], rec["steady_window"]["t_end_s"],
                       color=SHADE, alpha=0.15, label="steady window")
        ax[0].legend()
        ax[0].set_title(_ssh_title(rec))
        paths.append(save(fig, out / "series.png"))
    return paths


def _packing_semilog(rec: dict, fine: Mapping[str, np.ndarray], path: Path) -> Path:
    """ln((ν0 − ν)/ν0) against y: a straight line of slope 1/λ where ν(y) = ν0 (1 − e^{(y−y0)/λ})
    (§6.1.2). The fit line covers the fitted range only, and within it only where the model
    stands above the noise floor ln(rms residual/ν0), below which no point can follow it."""
    pf = rec["packing_fit"]
    nu0, lo, hi = pf["nu0"], *_packing_fit_range(rec)
    y, nu = np.asarray(fine["y_d"], dtype=float), np.asarray(fine["nu"], dtype=float)
    ok = (nu > 0) & (nu < nu0) & np.isfinite(nu)
    val = np.log((nu0 - nu[ok]) / nu0)
    yo = y[ok]
    inside = (yo >= lo) & (yo <= hi)
    fig, ax = plt.subplots(figsize=(5.5, 4))
    ax.plot(yo[inside], val[inside], ".", ms=3, color=DATA, label="ν, d/10 slabs (fitted range)")
    if np.any(~inside):
        ax.plot(yo[~inside], val[~inside], ".", ms=3, color=PALETTE["grey"], label="outside the fitted range")
    floor = np.log(pf["residual_rms"] / nu0) if pf.get("residual_rms", 0) > 0 else -np.inf
    yy = np.linspace(lo, min(hi, pf["y0_d"]), 400)
    line = (yy - pf["y0_d"]) / pf["lambda_d"]
    keep = line >= floor
    _tag(ax.plot(yy[keep], line[keep], "-", color=FIT,
                 label=f"fit: slope 1/λ, λ = {pf['lambda_d']:.2g} ± {pf['lambda_err_d']:.1g} d"), "fit")
    if np.isfinite(floor):
        _tag(ax.axhline(floor, color=REF, lw=0.7, ls=":", label="noise floor: ln(rms residual / ν0)"),
             "noise_floor")
    if val.size:
        ax.set_ylim(min(float(np.min(val[inside])) if inside.any() else float(val.min()), floor
                        if np.isfinite(floor) else float(val.min())) - 0.5, max(float(val.max()), 0.0) + 0.3)
    ax.set_xlabel("y / d")
    ax.set_ylabel("ln((ν0 − ν)/ν0) (dimensionless)")
    ax.legend(loc="lower right")
    ax.set_title(_ssh_title(rec))
    return save(fig, path)


@styled
def ssh_equation_figure(tan_phi: np.ndarray, h_over_w: np.ndarray, fit, labels: list[str],
                        path: Path, *, h_over_w_err: np.ndarray | None = None,
                        tan_phi_err: np.ndarray | None = None) -> Path:
    """tan φ against h/W with the SSH-equation fit tan φ = μ_i + μ_w h/W (§5.1.6, Fig. 5.23),
    drawn over the fitted h/W range; statistical errors, where given, as error bars."""
    x, yv = np.asarray(h_over_w, dtype=float), np.asarray(tan_phi, dtype=float)
    fig, ax = plt.subplots(figsize=(5, 4))
    ax.errorbar(x, yv, xerr=h_over_w_err, yerr=tan_phi_err, fmt="o", color=DATA, ms=4,
                label="runs" + ("" if h_over_w_err is None and tan_phi_err is None else " (±1σ)"))
    xx = np.linspace(float(x.min()), float(x.max()), 50)
    _tag(ax.plot(xx, fit.mu_i + fit.mu_w * xx, "-", color=FIT,
                 label=f"μ_i = {fit.mu_i:.3f} ± {fit.mu_i_err:.3f}, μ_w = {fit.mu_w:.3f} ± {fit.mu_w_err:.3f}"),
         "fit")
    ax.set_xlabel("h / W (dimensionless)")
    ax.set_ylabel("tan φ (dimensionless)")
    ax.legend()
    ax.set_title("SSH equation tan φ = μ_i + μ_w h/W: " + ", ".join(sorted(set(labels))))
    return save(fig, Path(path))


# --------------------------------------------------------------------------------------
# supported flows (§7.2-7.3)
# --------------------------------------------------------------------------------------


_COLOURS = {0: PALETTE["blue"], 1: PALETTE["vermillion"], 2: PALETTE["grey"]}
_NAMES = {0: "dense", 1: "supported", 2: "gaseous"}


def _supported_title(rec: dict) -> str:
    v = rec["parameters"]
    return (f"{rec['engine']}: N = {rec['N']}, L = {rec['L_d']:.3g}d, h0 = {v['h0'] / v['d']:.3g}d, "
            f"V0 = {v['v0']:g} m/s, μ_micro = {v['mu']:g}; regime {rec['regime']}")


def _shade(ax, rec: dict) -> None:
    f = rec.get("fit")
    if f:
        w = f["window"]
        ax.axvspan(w["t_start_s"], w["t_end_s"], color=FIT, alpha=0.08, label="fit window")


def _fit_figure(x, y, sel, label, line, xlabel: str, ylabel: str, residual_label: str):
    """Data against x over a panel of its residuals from a straight-line fit on ``sel``
    (``line``: slope, intercept, legend text; None draws the data alone)."""
    fig, ax = plt.subplots(2, 1, figsize=(7, 6), sharex=True, gridspec_kw={"height_ratios": [3, 1]})
    ax[0].plot(x, y, "-", lw=1, color=DATA, label=label)
    if line:
        slope, intercept, text = line
        fitted = slope * x[sel] + intercept
        _tag(ax[0].plot(x[sel], fitted, "--", color=FIT, label=text), "fit")
        ax[1].plot(x[sel], y[sel] - fitted, "-", lw=0.8, color=DATA)
        ax[1].axhline(0, color=REF, lw=0.5)
    ax[0].set_ylabel(ylabel)
    ax[1].set_xlabel(xlabel)
    ax[1].set_ylabel(residual_label)
    return fig, ax


@styled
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
        ax.axvline(w["t_star_s"], color=REF, ls="--", lw=0.8, label="t*")
    ax.set_xlabel("t (s)")
    ax.set_ylabel(f"h_c / d  (ν = {rec['regime_criteria']['nu_c']:g})")
    ax.set_title(_supported_title(rec))
    ax.legend()
    paths.append(save(fig, out / "h_c.png"))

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
    ax[0].legend()
    ax[0].set_title(_supported_title(rec))
    paths.append(save(fig, out / "V_x.png"))

    fig, ax = _fit_figure(
        s["D_d"], s["Ec_over_mgd"], sel, "E_c / (m g d)",
        el and (el["slope_Ec_over_mgd_per_D_over_d"], el["intercept_Ec_over_mgd"],
                f"fit: μ_eff = {fit['mu_eff']:.3f} ± {fit['mu_eff_err']:.3f}"),
        "D / d", "E_c / (m g d)", "residual (m g d)")
    if fit:
        ax[0].axvspan(fw["D_start_d"], fw["D_end_d"], color=FIT, alpha=0.08, label="fit window")
    ax[0].legend()
    ax[0].set_title(_supported_title(rec))
    paths.append(save(fig, out / "E_c_D.png"))

    # Profiles across the flow (fig. 7.8); sparse strips (the gas above the flow) not drawn
    fig, ax = plt.subplots(1, 4, figsize=(14, 5), sharey=True)
    y = np.asarray(p["y_d"], dtype=float)
    sparse = (sparse_bins(p["count_per_frame"]) if "count_per_frame" in p
              else np.zeros(y.shape, bool))
    col = {k: _masked(p[k], sparse) for k in ("V_x", "T_x", "T_y", "psi6")}
    ax[0].plot(col["V_x"], y, ".-", color=DATA)
    ax[0].set_xlabel("V_x (m/s)")
    ax[0].set_ylabel("y / d")
    ax[1].plot(p["nu"], y, ".-", color=DATA)
    ax[1].axvline(rec["regime_criteria"]["nu_c"], color=REF, ls=":", lw=0.8, label="ν_c")
    ax[1].set_xlabel("packing fraction ν")
    ax[1].legend()
    ax[2].plot(col["T_x"], y, ".-", label="T_x")
    ax[2].plot(col["T_y"], y, ".--", label="T_y")
    ax[2].set_xlabel("granular temperature T (m²/s²)")
    ax[2].legend()
    ax[3].plot(col["psi6"], y, ".-", color=DATA)
    ax[3].set_xlabel("|Ψ6| (dimensionless)")
    at = rec["profiles_at"]
    if at.get("h_c_d") is not None:
        for a_ in ax:
            a_.axhline(at["h_c_d"], color=FIT, ls="--", lw=0.8)
    fig.suptitle(_supported_title(rec) + f"\nprofiles over {at['frames']} frames, t ∈ "
                 f"[{at['t_range_s'][0]:.2f}, {at['t_range_s'][1]:.2f}] s; dashed: h_c")
    if "count_per_frame" in p:
        mask_note(fig, sparse)
    paths.append(save(fig, out / "profiles.png"))

    # ν(y, t) map
    nm = a.nu_maps
    if nm:
        fig, ax = plt.subplots(figsize=(8, 4))
        t, yy, nu = nm["t_s"], nm["y_d"], nm["nu"]
        im = ax.pcolormesh(t, yy, nu.T, shading="nearest", vmin=0, vmax=0.9, cmap="viridis")
        ax.plot(fr["t_s"], fr["h_c_d"], ".", color="w", ms=2)
        fig.colorbar(im, ax=ax, label="packing fraction ν")
        ax.set_xlabel("t (s)")
        ax.set_ylabel("y / d")
        ax.set_title(_supported_title(rec) + "; dots: h_c")
        paths.append(save(fig, out / "nu_map.png"))
    return paths


# --------------------------------------------------------------------------------------
# the jam front of the open 2D channel (§7.1.2)
# --------------------------------------------------------------------------------------


@styled
def front_figure(a: "JamAnalysis", out: Path) -> Path:
    """front.png: the x–t map of ⟨V_x⟩/V0 with the jam front x_f(t) (thesis fig. 7.6)."""
    r, v = a.record, a.record["parameters"]
    m = a.vx_map
    fig, ax = plt.subplots(figsize=(7, 4))
    dx = float(m["x_d"][1] - m["x_d"][0]) if m["x_d"].size > 1 else 1.0
    im = ax.pcolormesh(np.append(m["x_d"] - dx / 2, m["x_d"][-1] + dx / 2),
                       np.append(m["t_s"], m["t_s"][-1] + (m["t_s"][-1] - m["t_s"][-2] if m["t_s"].size > 1 else 1)),
                       m["vx"] / v["v0"], shading="flat", cmap="viridis", vmin=0, vmax=1.1)
    ax.plot(a.front["x_f_d"], a.front["t_s"], ".-", color=FIT, ms=3, lw=1, label="jam front x_f")
    fig.colorbar(im, ax=ax, label="⟨V_x⟩ / V0")
    ax.set_xlabel("x / d")
    ax.set_ylabel("t (s)")
    ax.legend(loc="upper right")
    ax.set_title(f"{r['engine']}: L = {v['L'] / v['d']:.0f}d, h0 = {v['h0'] / v['d']:.0f}d, "
                 f"V0 = {v['v0']:g} m/s: {r['regime']}")
    return save(fig, out / "front.png")


# --------------------------------------------------------------------------------------
# avalanches (§7.4)
# --------------------------------------------------------------------------------------


@styled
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
    ax.plot(a.initial["x"] / d, a.initial["y"] / d, ".", ms=2, color=PALETTE["blue"], label="initial")
    ax.plot(a.final["x"] / d, a.final["y"] / d, ".", ms=2, color=PALETTE["vermillion"], label="final")
    for key, col in (("cm_initial_d", PALETTE["blue"]), ("cm_final_d", PALETTE["vermillion"])):
        ax.plot(*r[key], "o", mfc="none", mec=col, ms=9)
    ax.set_xlabel("x / d")
    ax.set_ylabel("y / d")
    ax.set_aspect("equal", adjustable="datalim")
    ax.legend()
    ax.set_title(title)
    paths = [save(fig, out / "runout.png")]
    fig, ax = plt.subplots(figsize=(6, 3.5))
    ax.plot(a.series["t_s"], a.series["v_mean_m_per_s"], label="⟨|v|⟩")
    ax.plot(a.series["t_s"], a.series["v_rms_m_per_s"], lw=0.8, label="v_rms")
    ax.axhline(v["v_stop"], color=REF, ls=":", label="v_stop")
    ax.set_yscale("log")
    ax.set_xlabel("t (s)")
    ax.set_ylabel("speed (m/s)")
    ax.legend()
    ax.set_title(title)
    paths.append(save(fig, out / "v_mean.png"))
    return paths


@styled
def runout_report_figure(cols: dict[str, np.ndarray], records: Sequence[dict[str, Any]], out: Path) -> Path:
    """alpha_beta_vs_N.png: α, β, α_q99, L_max and ⟨v⟩_max against N over runs (figs. 7.17-7.19)."""
    fig, (ax, bx) = plt.subplots(1, 2, figsize=(9, 3.5))
    ax.semilogx(cols["N"], cols["alpha"], "o-", label="α = H_max/L_max")
    ax.semilogx(cols["N"], cols["beta"], "s-", label="β = H/L (centre of mass)")
    ax.semilogx(cols["N"], cols["alpha_q99"], "^:", label="α without the 1 % farthest grains")
    ax.set_xlabel("N (grains)")
    ax.set_ylabel("aspect ratio (dimensionless)")
    ax.legend()
    bx.semilogx(cols["N"], cols["L_max_d"], "o-", color=PALETTE["green"])
    bx.set_xlabel("N (grains)")
    bx.set_ylabel("L_max / d", color=PALETTE["green"])
    b2 = bx.twinx()
    b2.semilogx(cols["N"], cols["v_mean_max_m_per_s"], "s--", color=PALETTE["purple"])
    b2.set_ylabel("⟨v⟩_max (m/s)", color=PALETTE["purple"])
    for axis in (ax, bx):  # label the N values only (log-axis minor labels collide)
        axis.minorticks_off()
        axis.set_xticks(cols["N"], [f"{n:.0f}" for n in cols["N"]])
    if records:
        r, v = records[0], records[0]["parameters"]
        fig.suptitle(f"{r['engine']}: H = {v['drop_height'] / v['d']:.0f}d, φ = {v['phi']:g}°, "
                     f"μ = {v['mu']:g} (thesis figs. 7.17-7.19)")
    return save(fig, out / "alpha_beta_vs_N.png")


# --------------------------------------------------------------------------------------
# the open SSH channel (§5.2-5.3)
# --------------------------------------------------------------------------------------


@styled
def heap_growth_figure(t, A, fit: BcreFit, path: str | Path, *, ylabel: str = "heap area A_t (m²)",
                       title: str = "") -> Path:
    """A(t) (or N(t)) with A∞(1 − e^{−(t−t0)/τ}) and, inset, (A∞ − A)/A∞ on a log scale."""
    t, A = np.asarray(t, dtype=float), np.asarray(A, dtype=float)
    fig, ax = plt.subplots(figsize=(6.5, 4.5))
    ax.plot(t, A, ".", ms=2, color=DATA, label="simulation")
    tt = np.linspace(t.min(), t.max(), 400)
    ax.plot(tt, bcre_model(tt, fit.A_inf, fit.tau, fit.t0), "-", color=FIT,
            label=f"A∞ = {fit.A_inf:.4g} ± {fit.A_inf_err:.2g}, τ = {fit.tau:.3g} ± {fit.tau_err:.2g} s")
    ax.axhline(fit.A_inf, color=FIT, lw=0.6, ls=":")
    ax.set_xlabel("t (s)")
    ax.set_ylabel(ylabel)
    ax.legend(loc="lower right")
    s, r = bcre_residual(t, A, fit)
    ok = r > 0
    if np.count_nonzero(ok) > 1:
        ins = ax.inset_axes([0.55, 0.35, 0.4, 0.35])
        ins.semilogy(s[ok], r[ok], ".", ms=1.5, color=DATA)
        ins.semilogy(s[ok], np.exp(-s[ok] / fit.tau), "-", color=FIT, lw=0.8)
        ins.set_xlabel("t − t0 (s)")
        ins.set_ylabel("(A∞ − A)/A∞")
        ins.tick_params(labelsize=6)
    ax.set_title(title)
    return save(fig, Path(path))


@styled
def inflow_figure(q: NetInflow, path: str | Path, *, Q_requested: float | None = None,
                  title: str = "") -> Path:
    """Q_in, Q_out and Q_SSH = Q_in − Q_out (grains/s) against t."""
    fig, ax = plt.subplots(figsize=(6.5, 4))
    ax.plot(q.t, q.Q_in, label="Q_in")
    ax.plot(q.t, q.Q_out, label="Q_out")
    ax.plot(q.t, q.Q_ssh, label="Q_SSH = Q_in − Q_out")
    if Q_requested is not None:
        ax.axhline(Q_requested, color=REF, lw=0.7, ls="--", label=f"requested Q = {Q_requested:g}")
    ax.set_xlabel("t (s)")
    ax.set_ylabel(f"Q (grains/s; slope over {q.window} samples)" if q.window else "Q (grains/s)")
    ax.legend()
    ax.set_title(title)
    return save(fig, Path(path))


@styled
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
        for v, style, name in ((v_surf, "-", "v_surf"), (v_up, "--", "v_up")):
            if np.isfinite(v) and v != 0:
                tt = np.array([t[0], t[-1]])
                xx = xc + v * (tt - tc)
                ax.plot(xx / scale, tt, style, lw=1.2, color="k", label=f"{name} = {v:.3g} m/s")
        ax.set_xlim(x[0] / scale, x[-1] / scale)
        ax.set_ylim(t[0], t[-1])
        ax.legend(loc="upper right")
    ax.set_xlabel("x / d" if d else "x (m)")
    ax.set_ylabel("t (s)")
    ax.set_title(title)
    return save(fig, Path(path))


@styled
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
    ax.legend()
    ax.set_title(title)
    return save(fig, Path(path))


@styled
def along_x_figure(x, H, h, v_surf, path: str | Path, *, d: float, title: str = "") -> Path:
    """Free surface H, flowing thickness h (in d) and surface velocity against x / d."""
    x = np.asarray(x, dtype=float) / d
    fig, ax = plt.subplots(2, 1, figsize=(6, 5), sharex=True)
    ax[0].plot(x, np.asarray(H) / d, "o-", label="free surface H")
    ax[0].plot(x, np.asarray(h) / d, "s-", label="flowing thickness h")
    ax[0].set_ylabel("H, h / d")
    ax[0].legend()
    ax[1].plot(x, v_surf, "o-")
    ax[1].set_ylabel("surface V_x (m/s)")
    ax[1].set_xlabel("x / d")
    ax[0].set_title(title)
    return save(fig, Path(path))


@styled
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
    ax.axvspan(w["t_start_s"], w["t_end_s"], color=SHADE, alpha=0.15, label="steady window")
    if fit is not None:
        # N = N_flow + A ν W / V_grain, the inverse of channel.heap_area_from_counts
        per_area = rec["heap"]["nu_heap"] * W / (np.pi * d**3 / 6)
        ax.plot(t, rec["heap"]["N_flowing"] + bcre_model(t, fit.A_inf, fit.tau, fit.t0) * per_area,
                "--", color=FIT, lw=1, label=f"BCRE fit, τ = {fit.tau:.3g} s")
    ax.set_xlabel("t (s)")
    ax.set_ylabel("N (grains)")
    ax.legend()
    ax.set_title(title)
    paths.append(save(fig, out / "grains_in_channel.png"))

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
