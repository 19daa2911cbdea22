"""The SSH equation over widths (thesis §5.1.6, §5.2.4): μ_i, μ_w per interface definition, α of Q ∝ W^α.

Runs a sweep of small periodic SSH cells (W = 4, 6, 8, 12 d × three slopes, k_n softened
to 4000 N/m at e_n = 0.40 as reproduce_ssh's sweep, per-contact dump on), analyses each
run with the gas/liquid interface (the free surface h is measured from) placed at
ν = f·ν_plateau for f in :data:`THRESHOLDS` and at the thesis's own definition (§6.1.2: the
free surface y0 of the fitted ν(y) = ν0 (1 − e^{(y−y0)/λ})), fits tan φ = μ_i + μ_w h/W
for each, fits Q ∝ W^α at each slope only over the widths whose h/W agree, and
coarse-grains every run for μ(I) (μ_s beside μ_i). Writes ``validation/ssh_equation.json``
(rows ``ssh_mu_i``, ``ssh_mu_w``, ``Q_W_exponent``, ``ssh_mu_i_threshold_F``,
``ssh_mu_w_threshold_F``, ``ssh_mu_s_of_I`` in the reproductions table's schema, plus
every run's numbers) and ``validation/ssh_equation.png``, each atomically.

    python -m granflow.validation.reproduce_ssh_equation [--work DIR] [--engine liggghts] [-j 2] [--runs-only]

Runs that already completed in ``--work`` are reused (re-running resumes the sweep).
"""

from __future__ import annotations

import argparse
import json
import math
import time
from concurrent.futures import ProcessPoolExecutor
from pathlib import Path
from typing import Any

import numpy as np

from granflow import runner
from granflow.core.io import atomic_write_text
from granflow.core.rundir import RunDir
from granflow.postproc import cg, fits, ssh_periodic
from granflow.postproc.errors import AnalysisError

HERE = Path(__file__).parent

#: The sweep. Widths from the thesis's failure width (≈ 3–4 d) to 12 d; three slopes.
SWEEP_W = (4, 6, 8, 12)
SWEEP_PHI = (36.0, 40.0, 44.0)
#: L = 10d as reproduce_ssh's sweep; 3 s (longer where :data:`LONGER` says).
BASE: dict[str, Any] = {"kn": 4000.0, "e_n": 0.4, "L": "10d", "t_end": 3.0, "dump_dt": 0.02,
                        "dump_format": "text", "contact_dump": True, "steady_tol": 0.15}
#: Grains per unit W/d at L = 10d: a pile ≈ 21 d deep; deeper (2.5 W) where W > 8 d, so the
#: static heap under the flowing layer stays deeper than h.
GRAINS_PER_D = 240
DEPTH_D, DEPTH_OVER_W = 24.0, 2.5


def n_grains(w_d: float) -> int:
    """Grains of the W = w_d·d cell: 240 w_d, scaled up where 2.5 W exceeds a 24 d pile."""
    return int(round(GRAINS_PER_D * w_d * max(1.0, DEPTH_OVER_W * w_d / DEPTH_D)))


#: Longer runs where 3 s is not enough: at W = 12 d, 40° and 44° the kinetic energy still
#: rose by ≈ 10 % over the last second of a 3 s run (measured here).
LONGER: dict[tuple[int, float], float] = {(12, 40.0): 4.5, (12, 44.0): 4.5}


def sweep() -> list[tuple[str, dict[str, Any]]]:
    """(name, overrides) of every run, the longest first."""
    out = []
    for w in sorted(SWEEP_W, reverse=True):
        for phi in SWEEP_PHI:
            ov = {**BASE, "W": f"{w}d", "phi": phi, "N": n_grains(w)}
            name = f"W{w}-phi{phi:g}"
            if (w, phi) in LONGER:
                ov["t_end"] = LONGER[(w, phi)]
                name += f"-{ov['t_end']:g}s"
            out.append((name, ov))
    return sorted(out, key=lambda item: -item[1]["N"] * item[1]["t_end"])


def _one_run(item: tuple[str, dict[str, Any], str, str]) -> Path:
    _, ov, engine, run_dir = item
    return runner.ensure_run("ssh-periodic", ov, engine, Path(run_dir), np=1, progress=False)


def run_sweep(engine: str, work: Path, jobs: int) -> list[Path]:
    """Every run of :func:`sweep` completed in work/engine/NAME (``jobs`` at a time, 1 rank each)."""
    todo = [(name, ov, engine, str(work / engine / name)) for name, ov in sweep()]
    t0 = time.monotonic()
    # Processes, not threads: the runner installs signal handlers (main thread only).
    with ProcessPoolExecutor(max_workers=jobs) as ex:
        dirs = list(ex.map(_one_run, todo))
    print(f"sweep: {len(dirs)} runs ready in {time.monotonic() - t0:.0f} s", flush=True)
    return dirs


#: The interface definitions, in the order of the table; the thesis's own first (§5.1.2:
#: h from the velocity profile, as §5.2.1 says the simulations measured it).
DEFINITIONS = ("thesis_velocity", "thesis_y0") + tuple(f"nu_{f:g}" for f in fits.INTERFACE_FRACTIONS)
LABELS = {"thesis_velocity": "thesis §5.1.2 (tangent meets the gas layer's V_x)",
          "thesis_y0": "thesis §6.1.2 (y0 of the ν(y) fit)",
          **{f"nu_{f:g}": f"ν = {f:g} ν_plateau" for f in fits.INTERFACE_FRACTIONS}}
#: Q ∝ W^α is fitted over the longest run of consecutive widths whose h/W (thesis's h) lie
#: within this of their mean: the law assumes the flow's shape h/W does not change with W.
H_OVER_W_TOL = 0.10
#: μ(I) points: dense slabs of the flowing layers with I above this (as reproduce_rheology).
I_MIN = 1e-2
STEADY_TOL = BASE["steady_tol"]
#: The SSH equation is also fitted over the widths from this on (d): the thesis's law holds
#: from W ≈ 6.65 d in its experiments and fails near 3 d.
WIDE_FROM_D = 6.0
#: A window whose Q(t) drifts by more than this per second is reported as not flat.
DRIFT_MAX = 0.03
THESIS_MU_I, THESIS_MU_W = round(math.tan(math.radians(31.4)), 3), round(math.tan(math.radians(22.8)), 3)
THESIS_ALPHA = (3.8, 0.1)


def constant_h_over_W(rows: list[dict[str, Any]], rel_tol: float = H_OVER_W_TOL) -> list[dict[str, Any]]:
    """The longest run of consecutive widths (rows with ``W_d``, ``h_over_W``) whose h/W lie
    within ``rel_tol`` of their mean (ties: the wider widths); at least 2 rows, else []."""
    rs = sorted(rows, key=lambda r: r["W_d"])
    best: list[dict[str, Any]] = []
    for i in range(len(rs)):
        for j in range(i + 2, len(rs) + 1):
            hw = np.array([r["h_over_W"] for r in rs[i:j]], dtype=float)
            if np.all(np.isfinite(hw)) and np.max(np.abs(hw - hw.mean())) <= rel_tol * hw.mean():
                if j - i >= len(best):
                    best = rs[i:j]
    return best


def analyse(run_dir: Path) -> dict[str, Any]:
    """One run's numbers: the SSH analysis (every interface definition) and its cg fields."""
    try:
        a = ssh_periodic.analyze_run(run_dir, steady_tol=STEADY_TOL)
        how = "steady window found"
    except AnalysisError as exc:
        t_end = RunDir(run_dir).params()["values"]["t_end"]
        a = ssh_periodic.analyze_run(run_dir, window=(t_end / 2, t_end))
        how = f"no plateau ({exc}); the last half of the run"
    ssh_periodic.write_analysis(a, run_dir, plots=False)
    r = a.record
    w = r["steady_window"]
    cg_ok, cg_forces = None, None
    try:
        c = cg.coarse_grain_run(run_dir, window=(w["t_start_s"], w["t_end_s"]))
        cg.write_cg(c, RunDir(run_dir).analysis_dir, plots=False)
        cg_ok, cg_forces = True, c.record.get("contact_forces")
    except (AnalysisError, ValueError) as exc:
        cg_ok = f"cg failed: {exc}"
    v = r["parameters"]
    fl = r["flowing_thickness"]
    t, q = np.asarray(a.series["time"]), np.asarray(a.series["Q"])
    inw = (t >= w["t_start_s"]) & (t <= w["t_end_s"])
    drift = float(np.polyfit(t[inw], q[inw], 1)[0] / q[inw].mean()) if inw.sum() > 2 else math.nan
    return {"run": run_dir.name, "W_d": v["W"] / v["d"], "phi_deg": v["phi"],
            "tan_phi": math.tan(math.radians(v["phi"])), "N": r["N"],
            "L_d": v["L"] / v["d"], "kn": v["kn"], "dt": r["derived"]["dt"] if "derived" in r else None,
            "wall_time_s": r["run"].get("wall_time_s"), "steps": r["run"].get("steps"),
            "window": [w["t_start_s"], w["t_end_s"]], "window_choice": how,
            "Q": r["flow_rate"]["Q_particles_per_s"], "Q_err": r["flow_rate"]["Q_err_block"],
            "Q_drift_rel_per_s": drift,
            "nu0": (r["packing_fit"] or {}).get("nu0"), "lambda_over_W": (r["packing_fit"] or {}).get("lambda_over_W"),
            "y_base_d": fl["y_base_d"], "tangent_fit_range_d": fl["fit_range_d"],
            "interfaces": {k: fl["interfaces"][k] for k in DEFINITIONS if k in fl["interfaces"]},
            "v_gas_m_per_s": fl["interfaces"]["definitions"]["v_gas_m_per_s"], "cg": cg_ok,
            "cg_contact_forces": cg_forces}


def ssh_fits(runs: list[dict[str, Any]], n_draws: int = 2000, seed: int = 1) -> dict[str, Any]:
    """tan φ = μ_i + μ_w h/W per definition: the regression's standard errors, and the spread
    of μ_i, μ_w when each h is redrawn within its block error (Gaussian, ``n_draws`` times)."""
    rng = np.random.default_rng(seed)
    out = {}
    for key in DEFINITIONS:
        rs = [r for r in runs if key in r["interfaces"]]
        if len(rs) < 3:
            continue
        t = np.array([r["tan_phi"] for r in rs])
        hw = np.array([r["interfaces"][key]["h_over_W"] for r in rs])
        e = np.array([(r["interfaces"][key]["h_err_block_d"] or 0.0) / r["W_d"] for r in rs])
        f = fits.fit_ssh_equation(t, hw)
        draws = np.array([(lambda g: (g.mu_i, g.mu_w))(fits.fit_ssh_equation(t, hw + e * rng.standard_normal(e.size)))
                          for _ in range(n_draws)])
        out[key] = {"mu_i": f.mu_i, "mu_i_err": f.mu_i_err, "mu_w": f.mu_w, "mu_w_err": f.mu_w_err,
                    "r2": f.r2, "n": f.n, "mu_i_err_from_h_blocks": float(draws[:, 0].std()),
                    "mu_w_err_from_h_blocks": float(draws[:, 1].std()),
                    "h_over_W_range": [float(hw.min()), float(hw.max())], "label": LABELS[key]}
    return out


def q_w_exponents(runs: list[dict[str, Any]], key: str = "thesis_velocity") -> dict[str, Any]:
    """Per slope: the widths whose h/W (h from interface definition ``key``) agree
    (:func:`constant_h_over_W`) and the power law Q ∝ W^α over them (≥ 3 widths: the fit's
    error; 2 widths: from Q's block errors); and α over all widths."""
    out = {}
    for phi in sorted({r["phi_deg"] for r in runs}):
        rs = [{**r, "h_over_W": r["interfaces"][key]["h_over_W"]}
              for r in runs if r["phi_deg"] == phi and key in r["interfaces"]]
        sel = constant_h_over_W(rs)
        allw = fits.power_law([r["W_d"] for r in rs], [r["Q"] for r in rs]) if len(rs) >= 2 else None
        entry: dict[str, Any] = {
            "h_over_W": {f"{r['W_d']:g}": r["h_over_W"] for r in rs},
            "widths_kept": [r["W_d"] for r in sel],
            "alpha_all_widths": None if allw is None else allw.exponent,
            "alpha_all_widths_err": None if allw is None else allw.exponent_err}
        if len(sel) >= 3:
            pl = fits.power_law([r["W_d"] for r in sel], [r["Q"] for r in sel])
            entry.update(alpha=pl.exponent, alpha_err=pl.exponent_err)
        elif len(sel) == 2:
            pl = fits.power_law([r["W_d"] for r in sel], [r["Q"] for r in sel])
            q, w = [r["Q"] for r in sel], [r["W_d"] for r in sel]
            qe = [r["Q_err"] or 0.0 for r in sel]
            err = math.hypot(qe[0] / q[0], qe[1] / q[1]) / math.log(w[1] / w[0])
            entry.update(alpha=pl.exponent, alpha_err=err, alpha_note="two widths: error from Q's block errors only")
        out[f"{phi:g}"] = entry
    return out


def mu_of_I(run_dirs: list[Path]) -> dict[str, Any] | None:
    ok = [rd for rd in run_dirs if (rd / "analysis" / "cg.json").is_file()]
    return cg.campaign_mu_of_I(ok, I_min=I_MIN) if ok else None


def _jsonable(x: Any) -> Any:
    if isinstance(x, (np.floating, np.integer)):
        return x.item()
    if isinstance(x, np.ndarray):
        return x.tolist()
    return str(x)


SETUP = ("k_n softened to 4000 N/m (e_n = 0.40 kept), L = 10 d, piles ≈ 21–30 d deep, "
         "W ≤ 12 d, 3 s per run (4.5 s at W = 12 d, 40° and 44°)")


def _status(m: float | None, e: float | None, th: float, th_err: float | None = None) -> str:
    """"partly" when the thesis's value is within the combined error (the set-up is scaled,
    :data:`SETUP`, so never "reproduced"), else "not reproduced"."""
    if m is None or e is None or not math.isfinite(e):
        return "not reproduced"
    return "partly" if abs(m - th) <= math.hypot(e, th_err or 0.0) else "not reproduced"


def _row(id_, quantity, section, thesis, measured, error, scale, wall, engine, status, why, nxt, **extra):
    return {"id": id_, "quantity": quantity, "thesis_section": section,
            "thesis": {"value": thesis[0], "error": thesis[1]}, "measured": measured, "error": error,
            "unit": "", "scale": scale, "wall_time_s": wall, "engine": engine, "status": status,
            "why": why, "next_check": nxt, **extra}


def table_rows(res: dict[str, Any]) -> list[dict[str, Any]]:
    """The rows of the reproductions table (schema of validation/reproductions.py)."""
    runs, eq, qw, eng = res["runs"], res["ssh_equation"], res["Q_vs_W"], res["engine"]
    ws = sorted({r["W_d"] for r in runs})
    scale = {"grains": max(r["N"] for r in runs), "L": runs[0]["L_d"], "W": f"{min(ws):g}–{max(ws):g}",
             "kn": runs[0]["kn"], "dt": runs[0]["dt"]}
    wall = sum(r["wall_time_s"] or 0.0 for r in runs) or None
    unsteady = [r["run"] for r in runs if r["window_choice"] != "steady window found"]
    setup = SETUP + (f"; no plateau of E_c and Q within {STEADY_TOL:.0%} in {', '.join(unsteady)} "
                     "(averaged over the last half of the run)" if unsteady else
                     f"; every run reached a plateau of E_c and Q within {STEADY_TOL:.0%}")
    drifting = [f"{r['run']} ({r['Q_drift_rel_per_s']:+.0%}/s)" for r in runs
                if abs(r.get("Q_drift_rel_per_s") or 0.0) > DRIFT_MAX]
    if drifting:
        setup += (f"; the linear trend of Q(t) over the window exceeds {DRIFT_MAX:.0%} per second in "
                  + ", ".join(drifting) + " (a slow transient or the noise of a ~1.5 s window: not "
                  "told apart here)")
    others = "; ".join(f"{LABELS[k]}: μ_i = {f['mu_i']:.3f} ± {f['mu_i_err']:.3f}, μ_w = {f['mu_w']:.3f} ± "
                       f"{f['mu_w_err']:.3f} (h/W {f['h_over_W_range'][0]:.2f}–{f['h_over_W_range'][1]:.2f})"
                       for k, f in eq.items())
    annex = ("Annex B's fit of the thesis's own simulations (μ = 0.8, h from the tangent's intercept) "
             "gives μ_w ≈ 0.4, μ_i ≈ 0.21")
    nxt = ("the same sweep at the thesis's k_n = 40 000 N/m and L = 25 d, with W = 16–20 d added "
           "(sweeps/thesis-scale/ssh-periodic-W-phi.toml): does μ_i stay below tan 31.4° there?")
    rows = []
    err_kind = ("regression standard error over the runs (it holds their scatter); h's block errors "
                "propagated alone give the *_from_h_blocks spread in ssh_equation.json")
    for key in DEFINITIONS:
        if key not in eq:
            continue
        f = eq[key]
        tag = "" if key == "thesis_velocity" else ("_y0" if key == "thesis_y0" else f"_threshold_{key[3:]}")
        for name, th, sym, deg in (("mu_i", THESIS_MU_I, "μ_i", "31.4"), ("mu_w", THESIS_MU_W, "μ_w", "22.8")):
            m, e = f[name], f[f"{name}_err"]
            st = _status(m, e, th)
            why = (f"{m:.3f} ± {e:.3f} (± {f[name + '_err_from_h_blocks']:.3f} from h's block errors) "
                   f"against tan {deg}° = {th} (steel/plexiglas experiments), interface: {LABELS[key]}; "
                   f"{f['n']} runs, W = {min(ws):g}–{max(ws):g} d, r² = {f['r2']:.2f}. {annex}. "
                   f"Set-up: {setup}." + (f" All definitions: {others}." if key == "thesis_velocity" else ""))
            wide = res.get(f"ssh_equation_W_ge_{WIDE_FROM_D:g}d", {}).get(key)
            if wide:
                why += (f" Over W ≥ {WIDE_FROM_D:g} d only ({wide['n']} runs): {sym} = {wide[name]:.3f} ± "
                        f"{wide[name + '_err']:.3f}, r² = {wide['r2']:.2f}.")
            rows.append(_row(f"ssh_{name}{tag}", f"{sym} of tan φ = μ_i + μ_w h/W, h from {LABELS[key]}",
                             "§5.1.2, §5.1.6, §6.1.2", (th, None), m, e, scale, wall, eng, st, why, nxt,
                             error_kind=err_kind, source_runs=[r["run"] for r in runs],
                             **({"supersedes": "ssh_periodic.json"} if not tag else {})))
    # Q ∝ W^α only where h/W is constant.
    def _kept(q):
        return "; ".join(f"{phi}°: W = {', '.join(f'{w:g}' for w in e['widths_kept']) or 'none'}"
                         + (f", α = {e['alpha']:.2f} ± {e['alpha_err']:.2f}" if e.get("alpha") is not None else "")
                         for phi, e in q.items())
    by_def = " With h/W by the other definitions: " + " | ".join(
        f"{LABELS[k]}: {_kept(q)}" for k, q in res.get("Q_vs_W_by_definition", {}).items()
        if k != "thesis_velocity") + "."
    per = [(phi, q) for phi, q in qw.items() if q.get("alpha") is not None and q.get("alpha_err")]
    desc = "; ".join(f"{phi}°: h/W " + ", ".join(f"{w} d {hw:.2f}" for w, hw in q["h_over_W"].items())
                     + f" → kept W = {', '.join(f'{w:g}' for w in q['widths_kept']) or 'none'}"
                     + (f", α = {q['alpha']:.2f} ± {q['alpha_err']:.2f}" if q.get("alpha") is not None else "")
                     + (f" (all widths {q['alpha_all_widths']:.2f})" if q.get("alpha_all_widths") is not None else "")
                     for phi, q in qw.items())
    if per:
        wts = [1 / q["alpha_err"] ** 2 for _, q in per]
        alpha = sum(w * q["alpha"] for w, (_, q) in zip(wts, per)) / sum(wts)
        alpha_err = 1 / math.sqrt(sum(wts))
        st = _status(alpha, alpha_err, *THESIS_ALPHA)
        why = (f"{alpha:.2f} ± {alpha_err:.2f} against 3.7–3.9, fitted per slope only over consecutive "
               f"widths whose h/W (thesis's h) agree within {H_OVER_W_TOL:.0%}: {desc}.{by_def} Set-up: {setup}.")
    else:
        alpha = alpha_err = None
        st = "not reproduced"
        why = (f"no slope has two or more consecutive widths whose h/W agree within {H_OVER_W_TOL:.0%}: "
               f"{desc}. Set-up: {setup}.")
    rows.append(_row("Q_W_exponent", "α of Q ∝ W^α at fixed φ, over widths of constant h/W", "§5.2.4",
                     THESIS_ALPHA, alpha, alpha_err, scale, wall, eng, st, why,
                     "widths 8–20 d at each slope (h/W should settle once W ≫ d), thesis-scale k_n and L",
                     error_kind="inverse-variance mean of the per-slope power-law fit errors",
                     per_slope=qw, supersedes="ssh_periodic.json"))
    mi = res.get("mu_of_I") or {}
    fit = mi.get("fit")
    if fit:
        th_i = eq.get("thesis_velocity", {})
        ms, mse = fit["mu_s"], fit["mu_s_err"]
        cmp = "; ".join(f"{LABELS[k]} μ_i = {f['mu_i']:.3f} ± {f['mu_i_err']:.3f}" for k, f in eq.items())
        rows.append(_row(
            "ssh_mu_s_of_I", "μ_s of μ(I) over the W = 4–12 d sweep's flowing layers (beside μ_i)",
            "§5.1.6 (μ_i of the SSH equation)", (None, None), ms, mse, scale, wall, eng, "partly",
            f"μ_s = {ms:.3f} ± {mse:.3f} from {mi['n_points']} local (I, μ) points (I > {I_MIN:g}), "
            f"μ_2 = {fit.get('mu_2', float('nan')):.3f}, I0 = {fit.get('I0', float('nan')):.3f}; against the "
            f"SSH equation's {cmp}. The thesis gives no μ(I). " + _forces_words(res["runs"]),
            "μ(I) from wider cells (W = 20d) and the thesis's k_n = 4e4 N/m",
            error_kind="fit standard error of μ(I) over the points (their block errors as weights)"))
    return rows


def _forces_words(runs: list[dict[str, Any]]) -> str:
    """How the contact forces of the sweep's coarse graining were obtained."""
    cf = [r.get("cg_contact_forces") or {} for r in runs]
    used = [c.get("grain_residual_used_mg") for c in cf]
    if cf and all(u is not None and c.get("balanced") for u, c in zip(used, cf)):
        dumped = [c["grain_residual_dumped_mg"] for c in cf]
        return (f"Contact forces re-evaluated at the half-step velocities: median grain residual "
                f"{max(used):.1g} m g, against {min(dumped):.2g}-{max(dumped):.2g} m g with the dumped ones.")
    return ("The contact forces are the dumped ones, evaluated at end-of-step velocities: with the "
            "regularized Coulomb law they are not the applied ones and σ_xy, hence μ_s, comes out low "
            "(rerun the sweep: its decks now dump f and τ for the re-evaluation).")


def figure(res: dict[str, Any], path: Path) -> None:
    """tan φ against h/W per interface definition with its fit; Q against W per slope."""
    import io

    import matplotlib
    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    runs, eq = res["runs"], res["ssh_equation"]
    fig, (a1, a2) = plt.subplots(1, 2, figsize=(11, 4.2))
    for key, c in zip(DEFINITIONS, ("k", "C3", "C0", "C1", "C2")):
        if key not in eq:
            continue
        hw = np.array([r["interfaces"][key]["h_over_W"] for r in runs])
        err = np.array([(r["interfaces"][key]["h_err_block_d"] or 0) / r["W_d"] for r in runs])
        t = np.array([r["tan_phi"] for r in runs])
        f = eq[key]
        a1.errorbar(hw, t, xerr=err, fmt="o", color=c, ms=4,
                    label=f"{LABELS[key]}: μ_i {f['mu_i']:.2f}±{f['mu_i_err']:.2f}, μ_w {f['mu_w']:.2f}±{f['mu_w_err']:.2f}")
        x = np.linspace(0, max(hw.max(), 0.1) * 1.1, 2)
        a1.plot(x, f["mu_i"] + f["mu_w"] * x, "-", color=c, lw=1)
    x = np.linspace(0, 2.5, 2)
    a1.plot(x, THESIS_MU_I + THESIS_MU_W * x, ":", color="grey", label="thesis experiments (steel/plexiglas)")
    a1.set_xlabel("h / W")
    a1.set_ylabel("tan φ")
    a1.legend(fontsize=6.5, loc="lower right")
    a1.set_title("SSH equation per interface definition")
    for phi, c in zip(sorted({r["phi_deg"] for r in runs}), ("C0", "C1", "C2", "C3")):
        rs = sorted((r for r in runs if r["phi_deg"] == phi), key=lambda r: r["W_d"])
        a2.errorbar([r["W_d"] for r in rs], [r["Q"] for r in rs], yerr=[r["Q_err"] or 0 for r in rs],
                    fmt="o-", color=c, label=f"φ = {phi:g}°")
    w = np.array([4.0, 12.0])
    q0 = max(r["Q"] for r in runs if r["W_d"] == 12)
    a2.plot(w, q0 * (w / 12) ** 3.8, ":", color="grey", label="W^3.8 (thesis)")
    a2.set_xscale("log")
    a2.set_yscale("log")
    a2.set_xlabel("W / d")
    a2.set_ylabel("Q (grains/s)")
    a2.legend(fontsize=7)
    a2.set_title("Q against W at fixed φ")
    fig.tight_layout()
    buf = io.BytesIO()
    fig.savefig(buf, format="png", dpi=120)
    plt.close(fig)
    from granflow.core.io import atomic_write_bytes
    atomic_write_bytes(path, buf.getvalue())


def main(argv: list[str] | None = None) -> int:
    ap = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    ap.add_argument("--work", default="runs/reproduce-ssh-equation", help="where the runs live")
    ap.add_argument("--engine", default="liggghts", choices=("lammps", "liggghts"))
    ap.add_argument("-j", "--jobs", type=int, default=2, help="runs at a time (1 rank each)")
    ap.add_argument("--runs-only", action="store_true", help="run the sweep, analyse nothing")
    ap.add_argument("--out", default=str(HERE / "ssh_equation"))
    args = ap.parse_args(argv)
    dirs = run_sweep(args.engine, Path(args.work), args.jobs)
    if args.runs_only:
        return 0
    t0 = time.monotonic()
    with ProcessPoolExecutor(max_workers=args.jobs) as ex:  # analysis + cg, a run per process
        runs = list(ex.map(analyse, dirs))
    print(f"analysed and coarse-grained {len(runs)} runs in {time.monotonic() - t0:.0f} s", flush=True)
    eq = ssh_fits(runs)
    # the thesis's law holds from W ≈ 6.65 d (steel/plexiglas) and fails near 3 d
    eq_wide = ssh_fits([r for r in runs if r["W_d"] >= WIDE_FROM_D])
    qw = q_w_exponents(runs)
    qw_all = {k: q_w_exponents(runs, k) for k in DEFINITIONS}
    mi = mu_of_I(dirs)
    result = {"engine": args.engine, "command": "make reproduce-ssh-equation",
              "sweep": {"W_d": list(SWEEP_W), "phi_deg": list(SWEEP_PHI), "base": BASE,
                        "grains": {f"{w:g}": n_grains(w) for w in SWEEP_W}},
              "runs": runs, "ssh_equation": eq,
              f"ssh_equation_W_ge_{WIDE_FROM_D:g}d": eq_wide, "Q_vs_W": qw, "Q_vs_W_by_definition": qw_all,
              "mu_of_I": None if mi is None else {"fit": mi.get("fit"), "n_points": len(mi["I"]),
                                                  "I": mi["I"], "mu": mi["mu"], "mu_err": mi["mu_err"],
                                                  "run": [Path(r).name for r in mi["run"]]}}
    result["rows"] = table_rows(result)
    out = Path(args.out)
    atomic_write_text(out.with_suffix(".json"), json.dumps(result, indent=2, default=_jsonable) + "\n")
    figure(result, out.with_suffix(".png"))
    print(f"wrote {out.with_suffix('.json')}")
    for r in result["rows"]:
        print(f"  {r['id']}: {r['measured']} ± {r['error']} ({r['status']})")
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
