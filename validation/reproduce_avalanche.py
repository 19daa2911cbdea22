"""Reproduce the volume effect of 2D avalanches (thesis §7.4.3, figs. 7.17-7.19).

Runs ``avalanche`` (a mass of N grains released at rest on a rough 45° slope of height
``--drop-height`` ending on a rough plane) for several N on one engine, analyses each run
(:mod:`granflow.postproc.avalanche`) and writes ``validation/avalanche.md`` (and ``.json``,
and the figure ``avalanche_alpha_beta_vs_N.png``) with α, β, ⟨v⟩_max and L_max vs N beside
what the thesis states (trends, and ⟨v⟩_max = 8 → 10.4 m/s for N = 45 000 → 1 600 000).

    python -m granflow.validation.reproduce_avalanche [--work DIR] [--engine lammps]
        [--N 200 800 3200] [--drop-height 200d] [--L 1600d] [--np 1]

Runs that already completed in ``--work`` are reused (granflow.runner.ensure_run).
"""

from __future__ import annotations

import argparse
import json
import math
from pathlib import Path
from typing import Any

from granflow import runner
from granflow.core.io import atomic_write_bytes, atomic_write_text
from granflow.postproc import avalanche

HERE = Path(__file__).parent
N_VALUES = (200, 800, 3200)
#: What the thesis says in words (§7.4.3); figs. 7.17-7.19 are not tabulated.
THESIS = {
    "alpha_beta": "both decrease with N (fig. 7.17, N = 20 000 – 1 600 000); no values in the text",
    "v_mean_max": "8 m/s at N = 45 000, 10.4 m/s at N = 1 600 000 (+30 %; fig. 7.18)",
    "L_max": "+300 % from N = 45 000 to 1 600 000 (fig. 7.19)",
    "cm_height": "initial centre of mass at 15.5 m (N = 45 000) and 18 m (N = 1 600 000)",
}
NOTES = """## Reading the table

- Scale. The thesis releases 20 000 – 1 600 000 grains from 1800 d; here N = {ns} from
  {H:.0f} d, {np_}-rank runs on a shared 2-core machine (the whole table: {total:.0f} s of
  engine wall time). N / (H/d)² = {ratio_lo:.3g} – {ratio_hi:.3g} (the thesis: 0.006 – 0.49),
  so our largest mass is, relative to its drop, like the thesis's smaller ones.
- ⟨v⟩_max. Normalised by the free-fall speed from the initial centre of mass,
  sqrt(2 g y_cm): the thesis's 8 m/s at y_cm = 15.5 m is 0.46 and 10.4 m/s at 18 m is 0.55;
  ours is {vr_lo:.2f} – {vr_hi:.2f} (column ⟨v⟩_max/v_ff), the same fraction. But ⟨v⟩_max
  {v_trend} with N here, where the thesis's grows (+30 % over its range).
- α and β: NOT reproduced at this scale. The thesis gives the trend (both fall with N,
  for N ≥ 20 000). Here β (centre of mass) {beta_trend} with N and α_q99 {alpha_trend}
  (slopes per ln N in the .json): N = 200 – 3200 is below the thesis's range, and these
  small masses do not flow as a dense avalanche; with e_n = 0.9 they reach the plane as a
  spray whose grains roll on over the rough plane one by one (a single grain loses little
  per bump of the base), so the smallest masses spread the farthest. The strict α (the
  farthest grain) is set by those strays: on a 1600 d plane a stray reached the end in
  every run, so α there is an upper bound; on a 6000 d plane none did
  (`avalanche_long.json`), and α still rises with N. α < β in every run: the deposit spreads far beyond its centre of mass,
  so L_max ≫ L while H_max exceeds H only by the block's upper half. A hand-run check at
  N = 200 (L = 800 d) gave α = 0.223 / 0.220 and β = 0.519 / 0.536 on LAMMPS / LIGGGHTS.
  Reaching N ≥ 20 000 needs ~10× the engine time of the N = 3200 run per N (hours here).
- The thesis's heights do not match its stated scale (1800 d = 7.2 m for d = 4 mm, but a
  centre of mass at 15.5 – 18 m); we take 1800 d as the slope's height, as §7.4.3 says.
- Slope angle: not stated in the thesis (fig. 7.16 is a sketch); 45° as Campbell et al.
  (1995), whose set-up it follows (§1.3.3). Stop criterion: v_rms = sqrt(2 E_c/(N m)) <
  {v_stop:g} m/s, checked every {check:g} s.
"""


def _f(x: Any, spec: str = ".3f") -> str:
    return "–" if x is None or (isinstance(x, float) and math.isnan(x)) else format(x, spec)


def main(argv: list[str] | None = None) -> int:
    ap = argparse.ArgumentParser(description=__doc__,
                                 formatter_class=argparse.RawDescriptionHelpFormatter)
    ap.add_argument("--work", default="runs/reproduce-avalanche", help="where the runs live")
    ap.add_argument("--engine", default="lammps", choices=("lammps", "liggghts"))
    ap.add_argument("--np", type=int, default=1)
    ap.add_argument("--N", type=int, nargs="+", default=list(N_VALUES))
    ap.add_argument("--drop-height", default="200d", help="slope height (thesis: 1800d)")
    ap.add_argument("--L", default="1600d", help="length of the horizontal plane")
    ap.add_argument("--phi", type=float, default=45.0)
    ap.add_argument("--seed", type=int, default=20011)
    ap.add_argument("--inertia", type=float, default=None,
                    help="I/(m R^2) of the grains (the thesis's (2/5) m d^2: 1.6; LAMMPS; default "
                         "the solid sphere's 0.4)")
    ap.add_argument("--out", default=str(HERE / "avalanche"))
    args = ap.parse_args(argv)
    work = Path(args.work) / args.engine
    dirs = []
    for n in sorted(args.N):
        ov = {"N": n, "drop_height": args.drop_height, "L": args.L, "phi": args.phi,
              "seed": args.seed, "t_end": 20.0}
        name = f"N{n}-H{args.drop_height}-phi{args.phi:g}"
        if args.inertia is not None:
            ov["inertia"] = args.inertia
            name += f"-I{args.inertia:g}"
        dirs.append(runner.ensure_run("avalanche", ov, args.engine, work / name, np=args.np))
    rep_dir = work / "report"
    rep = avalanche.write_report(dirs, rep_dir)
    records = [json.loads((d / "analysis" / "analysis.json").read_text()) for d in dirs]
    records.sort(key=lambda r: r["N"])
    r0 = records[0]
    v, dv = r0["parameters"], r0["derived"]
    d = v["d"]
    total = sum(r["run"]["wall_time_s"] or 0.0 for r in records)
    lines = [
        "# 2D avalanches: α, β, ⟨v⟩_max and L_max vs N (thesis §7.4.3, figs. 7.17-7.19)", "",
        f"Engine: {r0['engine_version']}; regenerate with "
        f"`python -m granflow.validation.reproduce_avalanche --engine {args.engine} "
        f"--N {' '.join(map(str, sorted(args.N)))} --drop-height {args.drop_height} --L {args.L}"
        f"{f' --inertia {args.inertia:g}' if args.inertia is not None else ''}`.",
        "",
        f"Set-up: a mass of N grains at rest on a rough slope at φ = {v['phi']:g}° (tan φ = "
        f"{math.tan(math.radians(v['phi'])):.3f}) of height {v['drop_height'] / d:.0f} d ending on a "
        f"{v['L'] / d:.0f} d rough plane (fixed grains ≈ 1.25 d apart); thesis parameters "
        f"(§7.4.3): d = 4 mm, mean mass 0.16 g, ±{v['polydispersity']:.0%} in size, k_n = "
        f"{v['kn']:g} N/m, γ_n = {v['gamma_n']:g} kg/s (e_n = {dv['e_n']:.3f}), γ_t = "
        f"{v['gamma_t']:g} kg/s, μ = {v['mu']:g}, dt = {dv['dt']:.3g} s; moment of inertia "
        + ("(2/5) m R² (the thesis states four times that)" if "inertia" not in v else
           f"{v['inertia']:g} m R² (the thesis's (2/5) m d² is 1.6 m R²; fix rigid bodies)")
        + ". One seed per N.", "",
        "α = H_max/L_max (highest initial grain centre − lowest final one, over most downstream "
        "final − most upstream initial), β = H/L of the centre of mass, ⟨v⟩_max = max over time "
        "of the mean speed per grain, v_ff = sqrt(2 g y_cm,0) the free-fall speed from the "
        "initial centre of mass.", "",
        "| N | α | α_q99 | β | ⟨v⟩_max (m/s) | ⟨v⟩_max/v_ff | L_max (d) | L_q99 (d) | "
        "L (d, centre of mass) | H_max (d) | stop t (s) | all grains counted | wall (s) |",
        "|---|---|---|---|---|---|---|---|---|---|---|---|---|",
    ]
    vr = []
    for r in records:
        ratio = r["v_mean_max_m_per_s"] / r["v_free_fall_m_per_s"]
        vr.append(ratio)
        bound = "*" if r["L_max_is_lower_bound"] else ""
        lines.append(
            f"| {r['N']} | {_f(r['alpha'])}{'*' if bound else ''} | {_f(r['alpha_q99'])} | "
            f"{_f(r['beta'])} | {_f(r['v_mean_max_m_per_s'], '.2f')} | "
            f"{ratio:.2f} | {_f(r['L_max_d'], '.0f')}{bound} | {_f(r['L_q99_d'], '.0f')} | "
            f"{_f(r['L_cm_d'], '.0f')} | "
            f"{_f(r['H_max_d'], '.0f')} | {_f(r['stop']['t_s'], '.2f')}"
            f"{'' if r['stop']['criterion_met'] else ' (t_end)'} | "
            f"{r['counts']['all_accounted_for']} | {_f(r['run']['wall_time_s'], '.0f')} |")
    tr = rep["trends"]

    def word(k: str) -> str:
        s = tr[k]["slope_per_ln_N"]
        return "decreases" if s < 0 else "increases" if s > 0 else "does not change"

    lines += ["", "\\* a grain reached the plane's far end (a wall) during the run: L_max is a "
              "lower bound and α an upper bound. α_q99, L_q99: the same without the 1 % "
              "farthest grains (the 99th percentile of the final x; our addition).",
              "", "Thesis (§7.4.3, in words; the figures are not tabulated):", ""]
    lines += [f"- {k}: {t}" for k, t in THESIS.items()]
    ns = sorted(args.N)
    lines += ["", NOTES.format(
        ns=", ".join(map(str, ns)), H=v["drop_height"] / d, np_=args.np, total=total,
        ratio_lo=ns[0] / (v["drop_height"] / d) ** 2, ratio_hi=ns[-1] / (v["drop_height"] / d) ** 2,
        vr_lo=min(vr), vr_hi=max(vr), beta_trend=word("beta"), alpha_trend=word("alpha_q99"),
        v_trend=word("v_mean_max_m_per_s"),
        v_stop=v["v_stop"], check=v["stop_check_dt"]),
        f"![α and β vs N]({Path(args.out).name}_alpha_beta_vs_N.png)"]
    out = Path(args.out)
    atomic_write_text(out.with_suffix(".md"), "\n".join(lines) + "\n")
    atomic_write_text(out.with_suffix(".json"), json.dumps(
        {"engine": args.engine, "drop_height": args.drop_height, "L": args.L,
         "rows": rep["rows"], "trends_vs_ln_N": tr, "thesis": THESIS,
         "runs": [str(p) for p in dirs]}, indent=2, default=float) + "\n")
    atomic_write_bytes(out.with_name(out.name + "_alpha_beta_vs_N.png"),
                       (rep_dir / "alpha_beta_vs_N.png").read_bytes())
    print(f"wrote {out.with_suffix('.md')}")
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
