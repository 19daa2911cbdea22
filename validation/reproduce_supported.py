"""Reproduce the thesis's μ_eff(μ_micro) of supported flows (§7.3.2, fig. 7.13).

Runs the periodic 2D cell (``supported-periodic``) at V0 = 10 m/s, h0 = 30d for
μ_micro ∈ {0, 0.1, 0.3, 0.5, 1.0} on one engine, analyses each run
(:mod:`granflow.postproc.supported_periodic`) and writes ``validation/supported.md`` (and
``.json``) with μ_eff beside the thesis's values: 0.35–0.45 for μ_micro in (0, 1], 0.27
at μ_micro = 0.

    python -m granflow.validation.reproduce_supported [--work DIR] [--engine lammps]
        [--L 100d] [--t-end 3.0] [--np 2]

Runs that already completed in ``--work`` are reused.
"""

from __future__ import annotations

import argparse
import json
import math
from pathlib import Path
from typing import Any

from granflow import runner
from granflow.core.io import atomic_write_text
from granflow.postproc import supported_periodic as supported

HERE = Path(__file__).parent
MU_MICRO = (0.0, 0.1, 0.3, 0.5, 1.0)
#: Fig. 7.13 as the text states it (§7.3.2): the figure's points are not tabulated.
THESIS = {0.0: "0.27", 0.1: "0.35–0.45", 0.3: "0.35–0.45", 0.5: "0.35–0.45", 1.0: "0.35–0.45"}
BASE = {"v0": 10.0, "h0": "30d", "dump_dt": 0.02, "series_dt": 0.002}
NOTES = """## Reading the table

- μ_micro ≥ 0.3: the thesis's supported regime. A dilute, agitated basal layer (h_c ≈ 12 d at
  ν_c = 0.75) forms within ≈ 0.1 s, carries a dense plug (ν ≈ 0.8) whose V_x(t) and
  E_c(D) are straight lines (both halves of the window agree within 5 %), then collapses at
  t* ≈ 1.7–1.9 s, at V* ≈ 2.7–2.8 m/s whatever μ_micro (the thesis: the collapse happens
  near one V* for a given h0, §7.2.4); after t* the deceleration is no longer linear.
  μ_eff = 0.40–0.43, inside the thesis's 0.35–0.45, rising weakly with μ_micro as in
  fig. 7.13; μ_eff ≠ μ_micro (1.0 gives 0.43).
- μ_micro ≤ 0.1 (and 0.2, checked at L = 25 d): NOT reproduced. No basal layer ever forms:
  the start lattice lands, packs into a dense raft (ν ≈ 0.84, T_x ≈ 0) that glides over
  the rough base as a rigid block, decelerating at μ_eff ≈ 0.03 (μ_micro = 0), 0.13 (0.1),
  0.23 (0.2, L = 25 d, fit 0.3–1.5 s) — a sliding block, but a dense one; the thesis
  reports a supported flow with μ_eff = 0.27 at μ_micro = 0 and 0.35–0.45 at 0.1. The
  raft persisted (L = 25 d, 1–2 s, runs by hand) at V0 = 16 m/s (μ_micro = 0 and 0.1) and
  25 m/s (0.1), and at V0 = 10 m/s with another seed, with 21 size classes instead of 5
  (0.1), and with grain–base friction 0.5 under frictionless grain–grain contacts (0). Candidate causes, not tested: the thesis's
  moment of inertia (four times ours, see decks/README.md; it cannot matter at μ_micro = 0,
  where there is no torque), a tangential dissipation that stays on at μ_micro = 0 in the
  thesis's code, or a start that does not compact into a raft.
"""


def _run(name: str, overrides: dict[str, Any], engine: str, work: Path, np_: int) -> Path:
    return runner.ensure_run("supported-periodic", overrides, engine, work / engine / name, np=np_)


def _f(x: Any, spec: str = ".3f") -> str:
    return "–" if x is None or (isinstance(x, float) and math.isnan(x)) else format(x, spec)


def main(argv: list[str] | None = None) -> int:
    ap = argparse.ArgumentParser(description=__doc__,
                                 formatter_class=argparse.RawDescriptionHelpFormatter)
    ap.add_argument("--work", default="runs/reproduce-supported", help="where the runs live")
    ap.add_argument("--engine", default="lammps", choices=("lammps", "liggghts"))
    ap.add_argument("--np", type=int, default=2)
    ap.add_argument("--L", default="100d", help="cell length (thesis: 25d; profiles 250d)")
    ap.add_argument("--t-end", type=float, default=3.0)
    ap.add_argument("--seed", type=int, default=20011)
    ap.add_argument("--out", default=str(HERE / "supported"))
    args = ap.parse_args(argv)
    work = Path(args.work)
    rows = []
    for mu in MU_MICRO:
        ov = {**BASE, "mu": mu, "L": args.L, "t_end": args.t_end, "seed": args.seed}
        rd = _run(f"V10-h30-L{args.L}-mu{mu:g}", ov, args.engine, work, args.np)
        a = supported.analyze_run(rd)
        if a.record["fit"] is None:  # never supported: the deceleration after landing
            a = supported.analyze_run(rd, window=(a.record["landing_time_s"], args.t_end))
        supported.write_analysis(a, rd)
        rows.append((mu, a.record, rd))
        print(f"  mu_micro = {mu:g}: {supported.summary(a)}", flush=True)

    r0 = rows[0][1]
    v, dv = r0["parameters"], r0["derived"]
    lines = [
        "# Supported flows: μ_eff vs μ_micro (thesis §7.3.2, fig. 7.13)", "",
        f"Engine: {r0['engine_version']}; regenerate with "
        f"`python -m granflow.validation.reproduce_supported --engine {args.engine} --L {args.L}`.",
        "",
        f"Scale: periodic 2D cell L = {r0['L_d']:.0f} d (the thesis's periodic cell: 25 d), "
        f"h0 = 30 d, N = {r0['N']} grains, V0 = 10 m/s, {args.t_end:g} s simulated per run "
        f"({r0['run']['steps']} steps of dt = {dv['dt']:.3g} s = t_c/{1 / dv['dt_over_tc']:.0f}), "
        f"{args.np} MPI ranks, one seed ({args.seed}). Thesis parameters (§7.1.1): d = 4 mm, "
        f"mean mass 0.16 g, ±{v['polydispersity']:.0%} in size ({v['size_classes']} equal classes), "
        f"k_n = {v['kn']:g} N/m, γ_n = {v['gamma_n']:g} kg/s (e_n = {dv['e_n']:.3f}), "
        f"γ_t = {v['gamma_t']:g} kg/s (regularized Coulomb); moment of inertia (2/5) m R² "
        "(the thesis states (2/5) m d², four times that).", "",
        "μ_eff = −(1/(m g)) dE_c/dD, the slope of E_c/(m g d) against D/d over the supported "
        "window (longest stretch of dump frames with a dilute basal layer, h_c > 2.5 d, under a "
        "dense plug ≥ 3 d; ν_c = 0.75; its first 10 % dropped); μ_V = −(dV_x/dt)/g over the "
        "same window. Errors: one standard error, inflated for the residuals' lag-1 "
        "autocorrelation (the plug bounces on its basal layer with a period of ≈ 0.2 s).", "",
        "| μ_micro | regime | μ_eff (E_c(D)) | μ_V (V_x(t)) | halves μ_eff | fit window t (s) | "
        "h_c/d (median) | t* (s) | V* (m/s) | linear | wall (s) | thesis μ_eff |",
        "|---|---|---|---|---|---|---|---|---|---|---|---|",
    ]
    out_json = []
    for mu, r, rd in rows:
        f = r["fit"] or {}
        w = r["supported_window"] or {}
        fw = f.get("window", {})
        hc = (r["h_c_in_window_d"] or {}).get("median")
        halves = f.get("mu_eff_halves")
        lines.append(
            f"| {mu:g} | {r['regime']}{'' if r['supported_window'] else ' (fit: landing to end)'} | "
            f"{_f(f.get('mu_eff'))} ± {_f(f.get('mu_eff_err'))} | "
            f"{_f(f.get('mu_from_velocity'))} ± {_f(f.get('mu_from_velocity_err'))} | "
            f"{'/'.join(_f(h) for h in halves) if halves else '–'} | "
            f"{_f(fw.get('t_start_s'), '.2f')}–{_f(fw.get('t_end_s'), '.2f')} | {_f(hc, '.1f')} | "
            f"{_f(w.get('t_star_s'), '.2f')} | {_f(w.get('V_star_m_per_s'), '.2f')} | "
            f"{f.get('linear', '–')} | {_f(r['run']['wall_time_s'], '.0f')} | {THESIS[mu]} |")
        out_json.append({"mu_micro": mu, "run_dir": str(rd), "regime": r["regime"],
                         "fit": f, "supported_window": w, "h_c_in_window_d": r["h_c_in_window_d"],
                         "wall_time_s": r["run"]["wall_time_s"], "thesis": THESIS[mu]})
    lines += ["", "t*: first dense frame after the supported stretch (collapse of the basal layer); "
              "V* the mean velocity then; – where the run ended still supported. Wall times are "
              "for 2 ranks on a 2-core machine; the first two ran beside other jobs (≈ 80 s "
              "otherwise).", "", NOTES]
    atomic_write_text(Path(args.out).with_suffix(".md"), "\n".join(lines) + "\n")
    atomic_write_text(Path(args.out).with_suffix(".json"),
                      json.dumps({"engine": args.engine, "L": args.L, "runs": out_json},
                                 indent=2, default=float) + "\n")
    print(f"wrote {Path(args.out).with_suffix('.md')}")
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
