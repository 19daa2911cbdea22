"""Reproduce the continuum rheology of periodic SSH cells (thesis §5.1.6, ch. 6, and its conclusion).

Runs a small slope sweep of the periodic SSH cell with the per-contact dump on, analyses
each run (h, Q, the side walls' friction μ* = |ΣF_t|/ΣF_n: :mod:`postproc.ssh_periodic`),
coarse-grains it over the same steady window (σ, μ, I, the momentum balance:
:mod:`postproc.cg`), fits μ(I) = μ_s + (μ_2 − μ_s)/(1 + I_0/I) to the flowing layers'
points of every run, and sets μ_s beside the SSH equation's μ_i (tan φ = μ_i + μ_w h/W)
and the measured wall friction μ*. Writes ``validation/rheology.json`` (rows
``rheology_mu_s``, ``rheology_balance_yy``, ``rheology_balance_xy`` for the reproductions
table, plus the points, fits and per-run records) and ``validation/rheology_mu_of_I.png``
(and ``.svg``), each atomically.

    python -m granflow.validation.reproduce_rheology [--work DIR] [--engine liggghts] [--np 1] [--quick]

Runs that already completed in ``--work`` are reused (re-running resumes the sweep).
"""

from __future__ import annotations

import argparse
import json
import math
import time
from pathlib import Path
from typing import Any

import numpy as np

from granflow import runner
from granflow.core.io import atomic_write_text
from granflow.core.rundir import RunDir
from granflow.postproc import cg, cg_plots, fits, friction_depth, ssh_periodic
from granflow.postproc.errors import AnalysisError

HERE = Path(__file__).parent

#: The sweep: slopes at one width. k_n softened to 4000 N/m at e_n = 0.40 (as the SSH sweep
#: of reproduce_ssh; measured to leave h unchanged, docs/engines.md); a 20d-long cell with a
#: shallow pile (≈ 14 d), 12 s, frames every 0.01 s (≈ 1100 in the steady window): the σ_xy
#: balance in the heap is a small difference of large terms, and its noise falls as
#: 1/√(L · window) and grows with depth (4 s left 0.05–0.28 of rms residual, 12 s 0.03–0.17).
SWEEP_PHI = (36.0, 40.0, 44.0)
BASE: dict[str, Any] = {"W": "5d", "L": "20d", "N": 1600, "kn": 4000.0, "e_n": 0.4, "t_end": 12.0,
                        "dump_dt": 0.01, "dump_format": "text", "contact_dump": True, "steady_tol": 0.15}
#: The balance control: the same cell at 40° with the Cundall spring (static friction; γ_t = 0),
#: whose dumped forces are (nearly) the ones the step applied. The sweep's law, the thesis's
#: regularized Coulomb one, is re-evaluated at the half-step velocities by the coarse graining
#: (postproc/applied_forces.py): the engines' contact dumps evaluate it at end-of-step
#: velocities, which for stuck contacts (γ_t Δt/m_t ≫ 1) is not the force the step applied,
#: and σ_xy from the dumped forces misses the balance by ~25 %.
CONTROL: dict[str, Any] = {"phi": 40.0, "tangential": "spring", "gamma_t": 0.0}
#: --quick: a smoke test of the whole chain (minutes; numbers not meaningful).
QUICK: dict[str, Any] = {"L": "5d", "N": 300, "t_end": 1.0, "dump_dt": 0.02}
#: μ_s "reproduces" μ_i only against a μ_i known to this error (a ±0.15 μ_i agrees with anything).
MU_I_SHARP = 0.05
#: Points of the μ(I) fit: dense slabs of the flowing layer (cg.campaign_mu_of_I) with I above this.
I_MIN = 1e-2
#: Status thresholds of the balance rows: "a few percent" and a looser "partly"; a residual
#: whose mean (measured − predicted)²/error² over the edges stays below CHI2_NOISE is noise.
CLOSES, PARTLY = 0.05, 0.15
CHI2_NOISE = 2.0


def _run(phi: float, base: dict[str, Any], engine: str, work: Path, np_: int, name: str | None = None,
         extra: dict[str, Any] | None = None) -> Path:
    return runner.ensure_run("ssh-periodic", {**base, "phi": phi, **(extra or {})}, engine,
                             work / engine / (name or f"phi{phi:g}"), np=np_)


def _ssh_analysis(run_dir: Path) -> ssh_periodic.SSHAnalysis:
    try:
        a = ssh_periodic.analyze_run(run_dir)
    except AnalysisError as exc:
        print(f"  {run_dir.name}: {exc}; using the last half of the run", flush=True)
        t_end = float(RunDir(run_dir).params()["values"]["t_end"])
        a = ssh_periodic.analyze_run(run_dir, window=(t_end / 2, t_end))
    ssh_periodic.write_analysis(a, run_dir)
    return a


def _wall_friction(a: ssh_periodic.SSHAnalysis) -> dict[str, Any]:
    """μ* = |⟨F_t⟩| / ⟨F_n⟩ of the side walls, weighted by wall contacts, in the flowing
    layer (its base to a d below the free surface) and in the heap below it."""
    r, p = a.record, a.profiles_y
    d = float(r["parameters"]["d"])
    y, mu, n = (np.asarray(p[k], dtype=float) for k in ("y_m", "mu_star", "wall_contacts"))
    base, top = r["flowing_thickness"]["y_base_d"] * d, (r["free_surface_d"] - 1.0) * d
    out: dict[str, Any] = {}
    for name, sel in (("flowing", (y >= base) & (y <= top)), ("heap", (y >= 2 * d) & (y < base))):
        ok = sel & np.isfinite(mu) & (n > 0)
        out[f"mu_star_{name}"] = float(np.average(mu[ok], weights=n[ok])) if ok.any() else None
    return out


def _annex_b(a: ssh_periodic.SSHAnalysis, c: cg.CGResult) -> dict[str, Any]:
    """Annex B's effective friction μ_eff(s) = tan φ − σ_μ(s)/W (eqs. 7–8, with the measured
    ν(y) and wall ratio μ_τ(y) = the side walls' |⟨F_t⟩|/⟨F_n⟩ per slab) against the
    coarse-grained μ_eff = σ_xy/σ_yy, in the flowing layer (free surface to h below it), and
    the annex's isotropy assumption σ_zz/σ_yy = 1 there."""
    r, p, f = a.record, a.profiles_y, c.fields
    v = r["parameters"]
    d, W = float(v["d"]), float(v["W"])
    y_surface = float(r["free_surface_d"]) * d
    y_bottom = float(r["flowing_thickness"]["y_base_d"]) * d
    mu_tau = np.interp(f["y_m"], np.asarray(p["y_m"], dtype=float),
                       np.nan_to_num(np.asarray(p["mu_star"], dtype=float)), left=0.0, right=0.0)
    try:
        cmp = friction_depth.compare(f["y_m"], f["nu"], f["mu"], f["sigma_yy"], f["sigma_zz"], mu_tau,
                                     y_surface=y_surface, y_bottom=y_bottom,
                                     tan_phi=math.tan(math.radians(float(v["phi"]))), W=W)
    except ValueError as exc:
        return {"error": str(exc)}
    return {**cmp.summary(), "depth_d": [float(cmp.s.min() / d), float(cmp.s.max() / d)],
            "profile": {"s_d": (cmp.s / d).tolist(), "mu_measured": cmp.mu_measured.tolist(),
                        "mu_annex_b": cmp.mu_predicted.tolist(), "mu_tau": cmp.mu_tau.tolist(),
                        "sigma_zz_over_sigma_yy": cmp.isotropy.tolist()}}


def _run_record(rd: Path, a: ssh_periodic.SSHAnalysis, c: cg.CGResult, t_wall: float) -> dict[str, Any]:
    r, cr = a.record, c.record
    v = r["parameters"]
    run = RunDir(rd).record() or {}
    params = RunDir(rd).params()
    return {
        "run": rd.name, "phi_deg": float(v["phi"]), "tan_phi": math.tan(math.radians(float(v["phi"]))),
        "N": r["N"], "W_d": float(v["W"]) / float(v["d"]), "L_d": float(v["L"]) / float(v["d"]),
        "h_d": r["flowing_thickness"]["h_d"], "h_over_W": r["flowing_thickness"]["h_over_W"],
        "Q_particles_per_s": r["flow_rate"]["Q_particles_per_s"], "free_surface_d": r["free_surface_d"],
        "window_s": cr["window_s"], "frames": cr["frames"],
        **_wall_friction(a),
        "momentum_balance": cr["momentum_balance"], "rheology": cr["rheology"],
        "mass_check": cr["mass_check"], "balance_offset": _offsets(c),
        "contact_forces": cr.get("contact_forces"), "annex_b": _annex_b(a, c),
        "scale": {"grains": r["N"], "L": float(v["L"]) / float(v["d"]), "W": float(v["W"]) / float(v["d"]),
                  "kn": float(v["kn"]), "dt": float(params["derived"]["dt"])},
        "wall_time_s": float(run.get("wall_time_s") or 0.0), "analysis_time_s": round(t_wall, 1),
        "engine": run.get("engine", ""),
    }


def _offsets(c: cg.CGResult) -> dict[str, dict[str, float]]:
    """Per balance component: the mean of (measured − predicted) over the checked edges
    and the mean block error of the measured side (Pa): a bias when |offset| ≫ error."""
    b, ax, fa = c.balance, c.record["axis"], c.record["flow_axis"]
    out = {}
    for comp in (f"{ax}{ax}", f"{fa}{ax}"):
        d = b[f"sigma_{comp}"] - b[f"predicted_{comp}"]
        e = b[f"sigma_{comp}_err"]
        out["yy" if comp == f"{ax}{ax}" else "xy"] = {
            "mean_offset_Pa": float(np.nanmean(d)), "rms_offset_Pa": float(np.sqrt(np.nanmean(d**2))),
            "mean_block_error_Pa": float(np.nanmean(e))}
    return out


def _ssh_equation(runs: list[dict[str, Any]]) -> dict[str, Any]:
    """tan φ = μ_i + μ_w h/W over the sweep's runs, with a plain word on its meaning."""
    ws = {round(r["W_d"], 6) for r in runs}
    try:
        f = fits.fit_ssh_equation([r["tan_phi"] for r in runs], [r["h_over_W"] for r in runs])
    except ValueError as exc:
        return {"fit": None, "meaningful": False, "why": str(exc)}
    meaningful = len(ws) >= 2 and f.mu_i_err < 0.1
    why = ("fitted over several widths" if meaningful else
           f"NOT MEANINGFUL: {len(runs)} slopes at a single width (W = {', '.join(f'{w:g}' for w in sorted(ws))} d), "
           f"so h/W spans only {min(r['h_over_W'] for r in runs):.2f}-{max(r['h_over_W'] for r in runs):.2f} "
           f"and mu_i is the line's extrapolation to h/W = 0 (mu_i = {f.mu_i:.3f} +- {f.mu_i_err:.3f}); "
           "it is drawn for completeness, not as a measurement")
    return {"fit": {"mu_i": f.mu_i, "mu_i_err": f.mu_i_err, "mu_w": f.mu_w, "mu_w_err": f.mu_w_err,
                    "r2": f.r2, "n": f.n}, "meaningful": meaningful, "why": why}


def _reference_ssh() -> dict[str, Any] | None:
    """μ_i, μ_w of the repository's SSH-equation sweep over widths (validation/ssh_equation.json:
    W = 4-12 d x φ = 36, 40, 44°, the same contact model) for each definition of the free
    surface, if it is there."""
    path = HERE / "ssh_equation.json"
    try:
        fits_by = json.loads(path.read_text())["ssh_equation"]
    except (OSError, KeyError, TypeError, ValueError):
        return None
    return {"by_definition": {k: {"mu_i": f["mu_i"], "mu_i_err": f["mu_i_err"], "mu_w": f["mu_w"],
                                  "mu_w_err": f["mu_w_err"], "label": f.get("label", k)}
                              for k, f in fits_by.items() if isinstance(f, dict) and "mu_i" in f},
            "source": "validation/ssh_equation.json (make reproduce-ssh-equation: W = 4, 6, 8, 12 d x "
                      "phi = 36, 40, 44 deg, same k_n, e_n, mu)"}


def _agrees(x: float, ex: float, y: float, ey: float) -> bool:
    return abs(x - y) <= 2 * math.hypot(ex, ey)


def _heap_words(heap: list[float], mu_s: float) -> str:
    if not heap:
        return ""
    low = min(heap)
    return (f" The lowest local mu of the dense part (the creeping heap) is {low:.3f}"
            + (": below mu_s, the walls hold the heap." if low < mu_s else "."))


def _status(x: float) -> str:
    return "reproduced" if x <= CLOSES else ("partly" if x <= PARTLY else "not reproduced")


def _rows(runs: list[dict[str, Any]], mui: dict[str, Any], fit: dict[str, Any] | None, n_pts: int,
          ref: dict[str, Any] | None, how: str, control: dict[str, Any] | None = None) -> list[dict[str, Any]]:
    engine = "+".join(sorted({r["engine"] for r in runs}))
    scale = dict(runs[0]["scale"])
    scale["grains"] = max(r["N"] for r in runs)
    wall = round(sum(r["wall_time_s"] for r in runs), 1)
    phis = ", ".join(f"{r['phi_deg']:g}" for r in runs)
    rows = []
    ctrl = control
    for key, comp, quantity, section in (
            ("yy", "yy_rel_residual", "relative residual of d sigma_yy/dy = -rho g cos phi + b_y (integral form)", "—"),
            ("xy", "xy_rel_residual", "relative residual of d sigma_xy/dy = rho g sin phi + b_x (side-wall friction)",
             "§6.1.6 (wall stresses)")):
        vals = [r["momentum_balance"][comp] for r in runs]
        errs = [r["momentum_balance"][f"{comp}_err"] for r in runs]
        per = ", ".join(f"phi = {r['phi_deg']:g}: {v:.3f} +- {e:.3f}" for r, v, e in zip(runs, vals, errs))
        off = [r["balance_offset"][key] for r in runs]
        biased = [abs(o["mean_offset_Pa"]) > 3 * o["mean_block_error_Pa"] for o in off]
        offs = ", ".join(f"{o['mean_offset_Pa']:+.1f} Pa (block error {o['mean_block_error_Pa']:.1f} Pa)" for o in off)
        used = [(r.get("contact_forces") or {}).get("grain_residual_used_mg") for r in runs]
        dumped = [(r.get("contact_forces") or {}).get("grain_residual_dumped_mg") for r in runs]
        forces_txt = ("contact forces re-evaluated at the half-step velocities (the engines' contact dumps "
                      "evaluate the regularized Coulomb law at end-of-step velocities): median grain "
                      f"residual |f - sum F - m g - F_walls| {max(u for u in used if u is not None):.1g} m g "
                      f"against {min(x for x in dumped if x is not None):.3g}-{max(x for x in dumped if x is not None):.3g} "
                      "m g with the dumped forces" if all(u is not None for u in used) else
                      "contact forces as dumped (the atom dumps have no f, tau: not re-evaluated)")
        chi2 = [r["momentum_balance"].get(f"{key}_chi2_per_edge") for r in runs]
        noise = all(c is not None and c <= CHI2_NOISE for c in chi2)
        worst = int(np.argmax(vals))
        v, e = vals[worst], errs[worst]
        st = _status(max(vals))
        if st != "reproduced" and noise:
            st = "partly"
        why = (f"worst run of the regularized-Coulomb sweep (the thesis's tangential law; phi = {phis} deg, "
               f"{forces_txt}): {per}; mean measured - predicted sigma_{key}: {offs}; (measured - "
               f"predicted)^2 over its own block error^2, mean over the edges: "
               + ", ".join(f"{c:.2f}" for c in chi2 if c is not None)
               + (f": every run's residual is within its statistical error (<= {CHI2_NOISE:g})"
                  + ("; the rms misses of more than a few percent come from the creeping heap's noise, "
                     "which a longer window lowers (4 s of frames gave 0.05-0.28 for sigma_xy)"
                     if max(vals) > CLOSES else "") if noise else
                  ": the residual exceeds its statistical error in at least one run")
               + ("; a mean offset of several block errors in at least one run" if any(biased) else "") + ".")
        if ctrl is not None:
            cv, ce = ctrl["momentum_balance"][comp], ctrl["momentum_balance"][f"{comp}_err"]
            why += (f" Control cell (phi = {ctrl['phi_deg']:g} deg, tangential = spring, gamma_t = 0, "
                    f"{ctrl['frames']} frames): {cv:.4f} +- {ce:.4f}.")
        rows.append({
            "id": f"rheology_balance_{key}", "quantity": quantity, "thesis_section": section,
            # the target: no residual, to "a few percent" (the thesis has no number for it)
            "thesis": {"value": 0.0, "error": CLOSES}, "measured": v, "error": e, "unit": "",
            "scale": scale, "wall_time_s": wall, "engine": engine, "status": st, "why": why,
            "next_check": "the same balance at the thesis's k_n = 4e4 N/m and in a cell of W = 10d",
            "how": how})
    mu_star = [r["mu_star_flowing"] for r in runs if r.get("mu_star_flowing") is not None]
    heap = [r["rheology"].get("mu_min") for r in runs if r["rheology"].get("mu_min") is not None]
    if fit:
        ms = f"{np.mean(mu_star):.3f} (runs {', '.join(f'{x:.3f}' for x in mu_star)})" if mu_star else "not measured"
        ssh_txt = (f"the sweep's own SSH-equation fit: {mui['why']}" if mui.get("fit") else
                   f"no SSH-equation fit ({mui.get('why')})")
        ref_txt, cmp_ok = "", False
        if ref:
            parts = []
            for k, f in ref["by_definition"].items():
                ok = _agrees(fit["mu_s"], fit["mu_s_err"], f["mu_i"], f["mu_i_err"])
                cmp_ok |= ok and k.startswith("thesis") and f["mu_i_err"] <= MU_I_SHARP
                parts.append(f"{f['label']}: {f['mu_i']:.2f} +- {f['mu_i_err']:.2f}"
                             + (" (agrees within 2 sigma)" if ok else ""))
            ref_txt = "; mu_i of the SSH equation over W = 4-12 d, by free-surface definition: " + "; ".join(parts)
        rows.insert(0, {
            "id": "rheology_mu_s", "quantity": "mu_s of mu(I) fitted to the flowing layers' local (I, mu) points",
            "thesis_section": "§5.1.6 (mu_i of the SSH equation)", "thesis": {"value": None, "error": None},
            "measured": fit["mu_s"], "error": fit["mu_s_err"], "unit": "", "scale": scale, "wall_time_s": wall,
            "engine": engine, "status": "reproduced" if cmp_ok else "partly",
            # no μ(I) in the thesis: the comparison is with this code's own SSH-equation fits
            "why": (f"{n_pts} points (I > {I_MIN:g}) from {len(runs)} runs (phi = {phis} deg; contact forces "
                    "re-evaluated at the half-step velocities: the dumped ones, at end-of-step velocities, "
                    "made sigma_xy small and gave mu_s = 0.368): mu_2 = "
                    f"{fit['mu_2']:.3f} +- {fit['mu_2_err']:.3f}, I0 = {fit['I0']:.3g} +- {fit['I0_err']:.2g}, "
                    f"chi2_red = {fit['chi2_red']:.2f}. Wall friction in the flowing layer mu* = {ms}; "
                    f"{ssh_txt}{ref_txt}." + _heap_words(heap, fit["mu_s"])),
            "next_check": "mu(I) from cells of W = 10d and 20d (with contact_dump = true), where the walls' "
                          "share of the shear falls: does mu_s move?",
            "how": how})
    rows += _annex_b_rows(runs, scale, wall, engine, how)
    return rows


#: Annex B, Fig. 3 (W/d = 5, μ = 0.8): the wall ratio μ_τ the annex infers from eq. 13.
ANNEX_B_MU_TAU_W5 = 0.18


def _annex_b_rows(runs: list[dict[str, Any]], scale: dict[str, Any], wall: float, engine: str,
                  how: str) -> list[dict[str, Any]]:
    ab = [(r, r.get("annex_b") or {}) for r in runs]
    ab = [(r, x) for r, x in ab if "rms_difference" in x]
    if not ab:
        return []
    rms = [x["rms_difference"] for _, x in ab]
    iso = [x["isotropy_mean"] for _, x in ab]
    per = ", ".join(f"phi = {r['phi_deg']:g}: rms {x['rms_difference']:.3f}, mean {x['mean_difference']:+.3f}, "
                    f"sigma_zz/sigma_yy {x['isotropy_min']:.2f}-{x['isotropy_max']:.2f}" for r, x in ab)
    worst = int(np.argmax(rms))
    mu_tau = [x["mu_tau_mean"] for _, x in ab]
    rows = [{
        "id": "rheology_annex_b_mu_eff",
        "quantity": "rms of measured mu_eff = sigma_xy/sigma_yy minus Annex B's tan phi - sigma_mu/W (eqs. 7-8) "
                    "in the flowing layer",
        "thesis_section": "Annex B (Louge et al. 2005), eqs. 7-8",
        "thesis": {"value": 0.0, "error": CLOSES}, "measured": rms[worst], "error": None, "unit": "",
        "scale": scale, "wall_time_s": wall, "engine": engine,
        "status": _status(max(rms)),
        "why": (f"worst run; the annex's force balance with the measured nu(y) and wall ratio mu_tau(y) "
                f"(side walls' |<F_t>|/<F_n> per slab) against the coarse-grained mu_eff: {per}. The annex "
                f"assumes sigma_zz = sigma_yy (measured mean {np.mean(iso):.2f}) and no Janssen effect."),
        "next_check": "the annex's terms one by one against the measured ones: the walls' shear "
                      "2 mu_tau tau_zz/W against b_x, tau_ss against rho_p g cos phi int nu (Janssen), the "
                      "ballistic layer's weight; then W = 10d",
        "how": how}]
    mt = float(np.mean(mu_tau))
    rows.append({
        "id": "annex_b_mu_tau_W5",
        "quantity": "wall stress ratio mu_tau in the flowing layer at W = 5d, mu = 0.8",
        "thesis_section": "Annex B, Fig. 3",
        "thesis": {"value": ANNEX_B_MU_TAU_W5, "error": None},
        "measured": mt, "error": float(np.std(mu_tau)) if len(mu_tau) > 1 else None, "unit": "",
        "scale": scale, "wall_time_s": wall, "engine": engine,
        "status": "reproduced" if abs(mt - ANNEX_B_MU_TAU_W5) <= 0.05 else "not reproduced",
        "why": (f"measured directly, mean of the runs ({', '.join(f'{x:.3f}' for x in mu_tau)}; spread as the "
                f"error), against the {ANNEX_B_MU_TAU_W5} the annex infers from its eq. 13 (h mu_w / l with "
                "gross slip at the walls): the annex's value is an inference through that model, ours the "
                "walls' forces themselves"),
        "next_check": "eq. 13 evaluated with this sweep's own h, mu_w and l (lambda of the nu(y) fit), to "
                      "tell the model's inference from the walls' measured ratio",
        "how": how})
    return rows


def main(argv: list[str] | None = None) -> int:
    ap = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    ap.add_argument("--work", default="runs/reproduce-rheology", help="where the runs live")
    ap.add_argument("--engine", default="liggghts", choices=("lammps", "liggghts"))
    ap.add_argument("--np", type=int, default=1)
    ap.add_argument("--quick", action="store_true", help="a tiny sweep (smoke test, minutes)")
    ap.add_argument("--out", default=str(HERE / "rheology"), help="result stem (.json, _mu_of_I.png)")
    args = ap.parse_args(argv)
    work = Path(args.work)
    base = {**BASE, **(QUICK if args.quick else {})}
    how = (f"python -m granflow.validation.reproduce_rheology --engine {args.engine} --np {args.np}"
           + (" --quick" if args.quick else "") + "; runs: granflow new ssh-periodic "
           + " ".join(f"--set {k}={str(v).lower() if isinstance(v, bool) else v}" for k, v in base.items())
           + f" --set phi=PHI (PHI in {', '.join(f'{p:g}' for p in SWEEP_PHI)}); granflow run; granflow cg RUN")
    dirs = [_run(phi, base, args.engine, work, args.np) for phi in SWEEP_PHI]
    ctrl_dir = _run(CONTROL["phi"], base, args.engine, work, args.np, name="control-spring",
                    extra={k: v for k, v in CONTROL.items() if k != "phi"})
    runs, control = [], None
    for rd in [*dirs, ctrl_dir]:
        t0 = time.monotonic()
        a = _ssh_analysis(rd)
        w = a.record["steady_window"]
        c = cg.coarse_grain_run(rd, window=(w["t_start_s"], w["t_end_s"]))
        cg.write_cg(c, RunDir(rd).analysis_dir)
        rec = _run_record(rd, a, c, time.monotonic() - t0)
        if rd == ctrl_dir:
            control = rec
        else:
            runs.append(rec)
        mb = c.record["momentum_balance"]
        print(f"  {rd.name}: h/W = {rec['h_over_W']:.3f}, balance yy {mb['yy_rel_residual']:.3g}, "
              f"xy {mb['xy_rel_residual']:.3g} ({c.record['frames']} frames)", flush=True)
    pts = cg.campaign_mu_of_I(dirs, I_min=I_MIN)
    fit = pts.get("fit")
    mui = _ssh_equation(runs)
    ref = _reference_ssh()
    rows = _rows(runs, mui, fit, len(pts["I"]), ref, how + "; control: --set tangential=spring --set gamma_t=0 "
                 "--set phi=40", control)

    out = Path(args.out)
    bands: dict[str, tuple[float, float]] = {}
    mu_star = [r["mu_star_flowing"] for r in runs if r.get("mu_star_flowing") is not None]
    if mu_star:
        bands["wall friction μ* (flowing layer, mean ± spread of runs)"] = (
            float(np.mean(mu_star)), float(np.std(mu_star)) if len(mu_star) > 1 else 0.0)
    if mui.get("fit") and mui["meaningful"]:  # one width's extrapolation is no μ_i: not drawn
        bands["SSH equation μ_i, this sweep"] = (mui["fit"]["mu_i"], mui["fit"]["mu_i_err"])
    if ref:
        for k, f in ref["by_definition"].items():
            if k.startswith("thesis"):
                bands[f"SSH equation μ_i, W = 4–12d, {f['label']}"] = (f["mu_i"], f["mu_i_err"])
    labels = {str(rd): f"φ = {r['phi_deg']:g}°, h/W = {r['h_over_W']:.2f}" for rd, r in zip(dirs, runs)}
    fig = cg_plots.mu_of_I_figure({**pts, "run_labels": labels}, Path(f"{out}_mu_of_I.png"), bands=bands,
                                  title=f"μ(I), periodic SSH cells W = {runs[0]['W_d']:g}d, L = {runs[0]['L_d']:g}d "
                                        f"({args.engine}, {sum(r['frames'] for r in runs)} frames)")
    record = {
        "rows": rows,
        "mu_of_I": {"fit": fit, "points": len(pts["I"]), "I_min": I_MIN,
                    "data": {"I": pts["I"], "mu": pts["mu"], "mu_err": pts["mu_err"],
                             "run": [Path(r).name for r in pts["run"]]}},
        "ssh_equation": mui, "ssh_equation_reference": ref,
        "runs": {r["run"]: r for r in runs}, "control": control,
        "figure": fig.name, "engine": args.engine, "quick": bool(args.quick),
    }
    atomic_write_text(out.with_suffix(".json"), json.dumps(cg._finite(record), indent=2, default=cg._jsonable) + "\n")
    print(f"wrote {out.with_suffix('.json')} and {fig}")
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
