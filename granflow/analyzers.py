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

from granflow.validation import checks

Analyzer = Callable[[Path], dict[str, float]]
Fit = Callable[[list[dict[str, Any]]], dict[str, Any]]


def _rel(measured: float, expected: float) -> float:
    return (measured - expected) / expected if expected else float("nan")


def binary_collision(run_dir: Path) -> dict[str, float]:
    """t_c and e_n of a binary (or grain-wall) collision vs the analytic Hooke model."""
    col, t_c, e_n = checks.collision_of_run(run_dir)
    return {
        "t_c_measured": col.t_c, "t_c_analytic": t_c, "t_c_rel_error": _rel(col.t_c, t_c),
        "e_n_measured": col.e_n, "e_n_analytic": e_n, "e_n_rel_error": _rel(col.e_n, e_n),
        "n_contact_samples": float(col.n_contact_samples),
    }


def newton_column(run_dir: Path) -> dict[str, float]:
    """The pulse speed c of a Newton column vs c = d sqrt(k_n/m)."""
    pulse, c = checks.pulse_of_run(run_dir)
    return {
        "c_measured": pulse.c, "c_stderr": pulse.c_stderr, "c_analytic": c,
        "c_rel_error": _rel(pulse.c, c),
        "n_grains_fit": float(pulse.n_grains), "max_residual_s": pulse.max_residual,
    }


def ssh_periodic(run_dir: Path) -> dict[str, float]:
    """The periodic SSH cell's numbers (postproc.ssh), analysing the run if needed."""
    from granflow.postproc.report import load_analysis

    r = load_analysis(Path(run_dir))
    pf = r.get("packing_fit") or {}
    v = r["parameters"]
    return {
        # named apart from the parameter keys (phi, mu_wall), which may be sweep axes
        "tan_phi": float(np.tan(np.radians(v["phi"]))), "mu_G_P": v["mu_wall"], "W_d": v["W"] / v["d"],
        "Q_particles_per_s": r["flow_rate"]["Q_particles_per_s"],
        "h_d": r["flowing_thickness"]["h_d"], "h_over_W": r["flowing_thickness"]["h_over_W"],
        "free_surface_d": r["free_surface_d"], "localisation_ratio": r["localisation_ratio"],
        "nu0": pf.get("nu0", float("nan")), "lambda_over_W": pf.get("lambda_over_W", float("nan")),
        "contacts_per_grain_heap": r["contacts_per_grain_heap"],
    }


def ssh_equation(rows: list[dict[str, Any]]) -> dict[str, Any]:
    """tan φ = μ_i + μ_w h/W over the campaign's runs with μ_G/P > 0 (§5.1.6), and ξ per run."""
    from granflow.postproc import fits

    ssh_rows = [r for r in rows if float(r["mu_G_P"]) > 0]
    fit = fits.fit_ssh_equation([float(r["tan_phi"]) for r in ssh_rows],
                                [float(r["h_over_W"]) for r in ssh_rows])
    return {"mu_i": fit.mu_i, "mu_i_err": fit.mu_i_err, "mu_w": fit.mu_w, "mu_w_err": fit.mu_w_err,
            "r2": fit.r2, "n": fit.n,
            "xi": {r["run"]: fits.xi_number(fit.mu_w, float(r["h_over_W"]), fit.mu_i, 1.0)
                   for r in ssh_rows if "run" in r}}


ANALYZERS: dict[str, Analyzer] = {
    "binary-collision": binary_collision,
    "newton-column": newton_column,
    "ssh-periodic": ssh_periodic,
}

#: Campaign-level fits, experiment -> function(rows of results.csv as dicts) -> dict.
CAMPAIGN_FITS: dict[str, Fit] = {"ssh-periodic": ssh_equation}


def avalanche(run_dir: Path) -> dict[str, float]:
    """α, β, ⟨v⟩_max, L_max of a 2D avalanche (postproc.runout, §7.4.3)."""
    from granflow.postproc import runout

    r = runout.analyze_run(Path(run_dir)).record
    return {"alpha": r["alpha"], "beta": r["beta"], "tan_phi": r["tan_phi"],
            "v_mean_max_m_per_s": r["v_mean_max_m_per_s"], "L_max_d": r["L_max_d"],
            "H_max_d": r["H_max_d"], "L_cm_d": r["L_cm_d"], "H_cm_d": r["H_cm_d"],
            "alpha_q99": r["alpha_q99"], "L_q99_d": r["L_q99_d"],
            "L_max_is_lower_bound": float(r["L_max_is_lower_bound"]),
            "stop_t_s": r["stop"]["t_s"], "stopped": float(r["stop"]["criterion_met"]),
            "all_accounted_for": float(r["counts"]["all_accounted_for"])}


def runout_trends(rows: list[dict[str, Any]]) -> dict[str, Any]:
    """α, β, ⟨v⟩_max and L_max against ln N over the campaign (thesis figs. 7.17-7.19)."""
    from granflow.postproc import runout

    n = [float(r["N"]) for r in rows]
    return {k: runout.trend_vs_n(n, [float(r[k]) for r in rows])
            for k in ("alpha", "beta", "v_mean_max_m_per_s", "L_max_d", "alpha_q99")}


ANALYZERS["avalanche"] = avalanche
CAMPAIGN_FITS["avalanche"] = runout_trends


def ssh_open(run_dir: Path) -> dict[str, float]:
    """The open channel's numbers (postproc.ssh_open), analysing the run if needed."""
    import json

    from granflow.postproc import ssh_open as mod

    path = Path(run_dir) / mod.ANALYSIS_DIR / "analysis.json"
    if not path.is_file():
        mod.write_analysis(mod.analyze_run(run_dir), run_dir)
    r = json.loads(path.read_text())
    v, p, fl = r["parameters"], r["phi"], r["flowing_layer"]
    fit = r["heap"]["bcre_fit"] or {}
    return {
        "W_d": v["W"] / v["d"], "Q_achieved": r["inflow"]["Q_achieved"],
        "phi1": p["phi1"], "phi2": p["phi2"], "phi3": p["phi3"], "phi_surface": p["from_surface"],
        "tan_phi": float(np.tan(np.radians(p["phi1"]))), "mu_G_P": v["mu_wall"],
        "h_d": fl["h_mean_d"], "h_over_W": fl["h_over_W"], "h_max_rel_dev": fl["h_max_rel_dev"],
        "N_steady": r["N_steady"],
        "A_inf_d2": fit.get("A_inf_m2", float("nan")) / v["d"] ** 2,
        "tau_s": fit.get("tau_s", float("nan")), "tau_err_s": fit.get("tau_err_s", float("nan")),
        "gamma_per_s": fit.get("gamma_per_s", float("nan")),
        "gamma_err_per_s": fit.get("gamma_err_per_s", float("nan")),
    }


def open_channel_trends(rows: list[dict[str, Any]]) -> dict[str, Any]:
    """Over open-channel runs: φ∞ vs Q for each W (Figs. 5.10, 5.19), the exchange rate γ
    against h (§5.3.5: γ ∝ h, slope independent of W) and the SSH equation on (tan φ1, h/W)."""
    from granflow.postproc import channel, fits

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


ANALYZERS["ssh-open"] = ssh_open
CAMPAIGN_FITS["ssh-open"] = open_channel_trends
