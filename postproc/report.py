"""Campaign-level numbers over several SSH runs (thesis §5.1.6, §5.2.4, §6.3.3).

- the SSH equation tan φ = μ_i + μ_w h/W by linear regression over the runs;
- ξ = μ_w h/(μ_i W) per run, with its regime (Bagnold / intermediate / SSH);
- Q_tot ∝ W^α at fixed φ (thesis: α ≈ 3.7–3.9 in simulation).

Reads each run's ``analysis/analysis.json`` (analysing the run first when it is missing)
and writes ``report.json``, ``report.md`` and ``ssh_equation.png`` into the output folder.
"""

from __future__ import annotations

import json
import math
from collections import defaultdict
from pathlib import Path
from typing import Any, Iterable

import numpy as np

from granflow.io import atomic_write_text

from . import fits
from .ssh import ANALYSIS_DIR, AnalysisError, analyze_run, write_analysis


def load_analysis(run_dir: Path) -> dict[str, Any]:
    path = run_dir / ANALYSIS_DIR / "analysis.json"
    if not path.is_file():
        write_analysis(analyze_run(run_dir), run_dir)
    return json.loads(path.read_text())


def build_report(records: list[dict[str, Any]]) -> dict[str, Any]:
    """The report's numbers from analysis records (pure: records in, dict out)."""
    rows = []
    for r in records:
        v = r["parameters"]
        rows.append({
            "run": r.get("run_dir"), "engine": r["engine"], "N": r["N"],
            "W_d": v["W"] / v["d"], "phi_deg": v["phi"], "mu_wall": v["mu_wall"],
            "tan_phi": math.tan(math.radians(v["phi"])),
            "h_d": r["flowing_thickness"]["h_d"], "h_over_W": r["flowing_thickness"]["h_over_W"],
            "Q_particles_per_s": r["flow_rate"]["Q_particles_per_s"],
        })
    out: dict[str, Any] = {"runs": rows}
    ssh_rows = [row for row in rows if row["mu_wall"] > 0]
    if len(ssh_rows) >= 3:
        fit = fits.fit_ssh_equation([r["tan_phi"] for r in ssh_rows], [r["h_over_W"] for r in ssh_rows])
        out["ssh_equation"] = {"mu_i": fit.mu_i, "mu_i_err": fit.mu_i_err, "mu_w": fit.mu_w,
                               "mu_w_err": fit.mu_w_err, "r2": fit.r2, "n": fit.n,
                               "angle_i_deg": math.degrees(math.atan(fit.mu_i)),
                               "angle_w_deg": math.degrees(math.atan(fit.mu_w)),
                               "model": "tan phi = mu_i + mu_w h/W (§5.1.6)"}
        for row in rows:
            xi = fits.xi_number(fit.mu_w, row["h_d"], fit.mu_i, row["W_d"])
            row["xi"], row["regime"] = xi, fits.flow_regime(xi)
    else:
        out["ssh_equation"] = None
        out["ssh_equation_note"] = f"needs >= 3 runs with mu_wall > 0, got {len(ssh_rows)}"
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
    return out


def _markdown(rep: dict[str, Any]) -> str:
    lines = ["# SSH report", "", "| run | engine | N | W/d | φ (°) | μ_G/P | h/d | h/W | Q (1/s) | ξ | regime |",
             "|---|---|---|---|---|---|---|---|---|---|---|"]
    for r in rep["runs"]:
        xi = f"{r['xi']:.2f}" if "xi" in r else ""
        lines.append(f"| {r['run']} | {r['engine']} | {r['N']} | {r['W_d']:.3g} | {r['phi_deg']:g} | "
                     f"{r['mu_wall']:g} | {r['h_d']:.2f} | {r['h_over_W']:.3f} | "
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
    rep = build_report(records)
    out = Path(out)
    out.mkdir(parents=True, exist_ok=True)
    atomic_write_text(out / "report.json", json.dumps(rep, indent=2) + "\n")
    atomic_write_text(out / "report.md", _markdown(rep))
    if rep.get("ssh_equation"):
        from .plots import ssh_equation_figure
        rows = [r for r in rep["runs"] if r["mu_wall"] > 0]
        fit = fits.fit_ssh_equation([r["tan_phi"] for r in rows], [r["h_over_W"] for r in rows])
        ssh_equation_figure(np.array([r["tan_phi"] for r in rows]), np.array([r["h_over_W"] for r in rows]),
                            fit, [r["engine"] for r in rows], out / "ssh_equation.png")
    return rep
