"""Campaign-level numbers over several SSH runs (thesis §5.1.6, §5.2.4, §6.3.3).

- the SSH equation tan φ = μ_i + μ_w h/W by linear regression over the runs;
- ξ = μ_w h/(μ_i W) per run, with its regime (Bagnold / intermediate / SSH);
- Q_tot ∝ W^α at fixed φ (thesis: α ≈ 3.7–3.9 in simulation).

Reads each run's ``analysis/analysis.json`` (analysing the run first when it is missing)
and writes ``report.json``, ``report.md`` and ``ssh_equation.png`` into the output folder.
The rows are the campaign table's (:meth:`ssh_periodic.SSHAnalysis.equation_columns`) and
the SSH equation is the campaign's fit (:func:`ssh_periodic.ssh_equation_fit`, the one
``granflow collect`` writes to fits.json): one fit, fitted once, one set of names.
"""

from __future__ import annotations

import json
import math
from collections import defaultdict
from pathlib import Path
from typing import Any, Iterable

import numpy as np

from granflow.core.io import atomic_write_text

from . import fits
from .ssh_periodic import ANALYSIS_DIR, AnalysisError, SSHAnalysis, load_analysis, ssh_equation_fit, xi_of

__all__ = ["load_analysis", "build_report", "write_report", "ANALYSIS_DIR"]


def _rows(records: list[dict[str, Any]]) -> list[dict[str, Any]]:
    """One row per record: the run, engine and N, the SSH equation's columns named as in a
    campaign table (:meth:`SSHAnalysis.equation_columns`: tan_phi, mu_G_P, W_d, h_d, h_over_W,
    Q_particles_per_s) and φ in degrees."""
    return [{"run": r.get("run_dir"), "engine": r["engine"], "N": r["N"],
             **SSHAnalysis.equation_columns(r), "phi_deg": r["parameters"]["phi"]} for r in records]


def _report(records: list[dict[str, Any]]) -> tuple[dict[str, Any], fits.SSHFit | None]:
    rows = _rows(records)
    out: dict[str, Any] = {"runs": rows}
    n_ssh = sum(1 for row in rows if row["mu_G_P"] > 0)
    fit = None
    if n_ssh >= 3:
        fit = ssh_equation_fit(rows)  # the campaign's fit (granflow collect's fits.json)
        out["ssh_equation"] = {"mu_i": fit.mu_i, "mu_i_err": fit.mu_i_err, "mu_w": fit.mu_w,
                               "mu_w_err": fit.mu_w_err, "r2": fit.r2, "n": fit.n,
                               "angle_i_deg": math.degrees(math.atan(fit.mu_i)),
                               "angle_w_deg": math.degrees(math.atan(fit.mu_w)),
                               "model": "tan phi = mu_i + mu_w h/W (§5.1.6)"}
        for row in rows:
            xi = xi_of(fit, row)
            row["xi"], row["regime"] = xi, fits.flow_regime(xi)
    else:
        out["ssh_equation"] = None
        out["ssh_equation_note"] = f"needs >= 3 runs with mu_wall > 0, got {n_ssh}"
    by_phi: dict[float, list[dict]] = defaultdict(list)
    for row in rows:
        by_phi[row["phi_deg"]].append(row)
    laws = {}
    for phi, group in by_phi.items():
        widths = {r["W_d"] for r in group}
        if len(widths) >= 2:
            law = fits.power_law([r["W_d"] for r in group], [r["Q_particles_per_s"] for r in group])
            laws[f"{phi:g}"] = {"exponent": law.exponent, "exponent_err": law.exponent_err,
                                "prefactor": law.prefactor, "n": len(group)}
    out["Q_vs_W_power_law"] = laws
    return out, fit


def build_report(records: list[dict[str, Any]]) -> dict[str, Any]:
    """The report's numbers from analysis records (pure: records in, dict out). The SSH
    equation is the campaign's fit (:func:`ssh_periodic.ssh_equation_fit` over the runs
    with μ_G/P > 0, at least 3), ξ = μ_w (h/W)/μ_i per run (:func:`ssh_periodic.xi_of`);
    the columns are named as in ``granflow collect``'s table."""
    return _report(records)[0]


def _markdown(rep: dict[str, Any]) -> str:
    lines = ["# SSH report", "", "| run | engine | N | W/d | φ (°) | μ_G/P | h/d | h/W | Q (1/s) | ξ | regime |",
             "|---|---|---|---|---|---|---|---|---|---|---|"]
    for r in rep["runs"]:
        xi = f"{r['xi']:.2f}" if "xi" in r else ""
        lines.append(f"| {r['run']} | {r['engine']} | {r['N']} | {r['W_d']:.3g} | {r['phi_deg']:g} | "
                     f"{r['mu_G_P']:g} | {r['h_d']:.2f} | {r['h_over_W']:.3f} | "
                     f"{r['Q_particles_per_s']:.4g} | {xi} | {r.get('regime', '')} |")
    s = rep.get("ssh_equation")
    lines.append("")
    if s:
        lines.append(f"SSH equation: μ_i = {s['mu_i']:.3f} ± {s['mu_i_err']:.3f} "
                     f"({s['angle_i_deg']:.1f}°), μ_w = {s['mu_w']:.3f} ± {s['mu_w_err']:.3f} "
                     f"({s['angle_w_deg']:.1f}°), r² = {s['r2']:.3f}, {s['n']} runs.")
    else:
        lines.append(f"SSH equation: not fitted ({rep.get('ssh_equation_note')}).")
    for phi, law in rep["Q_vs_W_power_law"].items():
        lines.append(f"Q ∝ W^α at φ = {phi}°: α = {law['exponent']:.2f} ± {law['exponent_err']:.2f} "
                     f"({law['n']} runs; thesis 3.7–3.9)")
    return "\n".join(lines) + "\n"


def write_report(run_dirs: Iterable[str | Path], out: str | Path) -> dict[str, Any]:
    records = []
    for rd in map(Path, run_dirs):
        try:
            rec = load_analysis(rd)
        except AnalysisError as exc:
            raise AnalysisError(f"report: {exc}") from None
        rec["run_dir"] = rd.name
        records.append(rec)
    rep, fit = _report(records)
    out = Path(out)
    out.mkdir(parents=True, exist_ok=True)
    atomic_write_text(out / "report.json", json.dumps(rep, indent=2) + "\n")
    atomic_write_text(out / "report.md", _markdown(rep))
    if fit is not None:
        from .plots import ssh_equation_figure

        rows = [r for r in rep["runs"] if r["mu_G_P"] > 0]
        ssh_equation_figure(np.array([r["tan_phi"] for r in rows]), np.array([r["h_over_W"] for r in rows]),
                            fit, [r["engine"] for r in rows], out / "ssh_equation.png")
    return rep
