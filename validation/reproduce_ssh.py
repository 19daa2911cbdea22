"""Reproduce the thesis's periodic SSH runs (§5.2.2, ch. 6) at the scale of this machine.

Writes ``validation/ssh_periodic.md`` (and ``.json``): for each reference run, ν0, λ/W,
contacts per grain in the heap, h, Q beside the thesis's values, with the engine, N, steps
and wall time; then the SSH-equation coefficients from a sweep of W and φ.

    python -m granflow.validation.reproduce_ssh [--work DIR] [--engine liggghts] [--quick]

Runs that already completed in ``--work`` are reused (re-running resumes a campaign).
"""

from __future__ import annotations

import argparse
import json
import math
from pathlib import Path
from typing import Any

from granflow import runner
from granflow.core.io import atomic_write_text
from granflow.core.rundir import RunDir
from granflow.postproc import report
from granflow.postproc import ssh_periodic as ssh

HERE = Path(__file__).parent

#: Reference runs: (name, overrides, thesis values, scaling note).
REFERENCES: list[tuple[str, dict[str, Any], dict[str, Any], str]] = [
    ("W5-phi59", {"W": "5d", "L": "25d", "N": 6000, "phi": 59.0, "t_end": 3.0, "dump_dt": 0.02},
     {"Q_particles_per_s": 9400, "source": "§5.2.2: periodic W = 5d, N = 6000, L = 25d; "
      "58° → 8800, 59° → 9400, 60° → 10 100 part/s"},
     "thesis parameters (k_n = 4e4 N/m), dt = t_c/50 instead of t_c/730"),
    ("W20-phi45", {"W": "20d", "L": "5d", "N": 8000, "phi": 45.0, "t_end": 3.0, "dump_dt": 0.02,
                   "kn": 4000.0, "e_n": 0.4},
     {"nu0": 0.631, "lambda_over_W": 18.2 / 20, "y0_d": 122.4, "n_c_heap": 6.0,
      "source": "§6.1: periodic W = 20d, L = 25d, φ = 45°, N = 60 000"},
     "L = 5d instead of 25d and N = 8000 instead of 60 000 (pile ≈ 70 d deep instead of 122 d); "
     "k_n softened to 4000 N/m at the same e_n = 0.40 (γ_n rescaled; dt = t_c/50 then 3.2x longer)"),
]
#: SSH-equation sweep (k_n softened to 4000 N/m at e_n = 0.40, as the tests; measured to leave h
#: unchanged, docs/engines.md).
SWEEP_W = (4, 6, 8)
SWEEP_PHI = (35.0, 40.0, 45.0)
SWEEP_BASE = {"kn": 4000.0, "e_n": 0.4, "L": "10d", "t_end": 2.5, "dump_dt": 0.02}
#: Grains per unit of W/d in the sweep: a pile ≈ 25 d deep at every width.
SWEEP_GRAINS_PER_D = 240
STEADY_TOL = 0.15


def _run(name: str, overrides: dict[str, Any], engine: str, work: Path, np_: int) -> Path:
    return runner.ensure_run("ssh-periodic", overrides, engine, work / engine / name, np=np_)


def _analysis(run_dir: Path) -> dict[str, Any]:
    try:
        a = ssh.analyze_run(run_dir, steady_tol=STEADY_TOL)
    except ssh.AnalysisError as exc:
        print(f"  {run_dir.name}: {exc}; using the last half of the run", flush=True)
        rec = RunDir(run_dir).params()
        t_end = rec["values"]["t_end"]
        a = ssh.analyze_run(run_dir, window=(t_end / 2, t_end))
    ssh.write_analysis(a, run_dir)
    return a.record


def _fmt(x: Any, spec: str = ".3g") -> str:
    return "" if x is None or (isinstance(x, float) and math.isnan(x)) else format(x, spec)


def main(argv: list[str] | None = None) -> int:
    ap = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    ap.add_argument("--work", default="runs/reproduce-ssh", help="where the runs live")
    ap.add_argument("--engine", default="liggghts", choices=("lammps", "liggghts"))
    ap.add_argument("--np", type=int, default=2)
    ap.add_argument("--quick", action="store_true", help="the sweep only (minutes)")
    ap.add_argument("--out", default=str(HERE / "ssh_periodic"))
    args = ap.parse_args(argv)
    work = Path(args.work)
    refs = [] if args.quick else REFERENCES
    rows = []
    for name, ov, thesis, scaling in refs:
        rd = _run(name, ov, args.engine, work, args.np)
        rows.append((name, _analysis(rd), thesis, scaling))
    sweep_dirs = []
    for w in SWEEP_W:
        for phi in SWEEP_PHI:
            ov = {**SWEEP_BASE, "W": f"{w}d", "phi": phi, "N": SWEEP_GRAINS_PER_D * w}
            sweep_dirs.append(_run(f"sweep-W{w}-phi{phi:g}", ov, args.engine, work, args.np))
    for rd in sweep_dirs:
        _analysis(rd)
    rep = report.write_report(sweep_dirs, work / args.engine / "sweep-report")

    lines = ["# Periodic SSH runs: reproduction of the thesis (§5.2.2, ch. 6)", "",
             f"Engine: {args.engine}; regenerate with `make reproduce-ssh`.", ""]
    lines += ["| run | scaling | N | steps | wall (s) | Q (grains/s) | h/d | ν0 | λ/W | y0/d | n_c heap | thesis |",
              "|---|---|---|---|---|---|---|---|---|---|---|---|"]
    for name, r, thesis, scaling in rows:
        pf = r["packing_fit"] or {}
        th = ", ".join(f"{k} = {v}" for k, v in thesis.items() if k != "source")
        lines.append(
            f"| {name} | {scaling} | {r['N']} | {r['run']['steps']} | {_fmt(r['run']['wall_time_s'], '.0f')} | "
            f"{_fmt(r['flow_rate']['Q_particles_per_s'], '.4g')} | {_fmt(r['flowing_thickness']['h_d'])} | "
            f"{_fmt(pf.get('nu0'))} | {_fmt(pf.get('lambda_over_W'))} | {_fmt(pf.get('y0_d'))} | "
            f"{_fmt(r['contacts_per_grain_heap'])} | {th} ({thesis['source']}) |")
    lines += ["", f"SSH-equation sweep: W ∈ {SWEEP_W} d × φ ∈ {SWEEP_PHI}°, k_n = 4000 N/m, "
              f"L = 10d, N = {SWEEP_GRAINS_PER_D}·W/d, 2.5 s each.", ""]
    lines += ["| run | W/d | φ | h/W | Q | ξ | regime |", "|---|---|---|---|---|---|---|"]
    for r in rep["runs"]:
        lines.append(f"| {r['run']} | {r['W_d']:.3g} | {r['phi_deg']:g} | {r['h_over_W']:.3f} | "
                     f"{r['Q_particles_per_s']:.4g} | {_fmt(r.get('xi'))} | {r.get('regime', '')} |")
    s = rep.get("ssh_equation")
    if s:
        lines += ["", f"tan φ = μ_i + μ_w h/W: μ_i = {s['mu_i']:.3f} ± {s['mu_i_err']:.3f} "
                  f"({s['angle_i_deg']:.1f}°), μ_w = {s['mu_w']:.3f} ± {s['mu_w_err']:.3f} "
                  f"({s['angle_w_deg']:.1f}°), r² = {s['r2']:.2f}. Thesis experiments: "
                  "steel/plexiglas μ_i = tan 31.4°, μ_w = tan 22.8°; sand/glass μ_i = tan 23°, μ_w = tan 37°."]
    out = Path(args.out)
    atomic_write_text(out.with_suffix(".md"), "\n".join(lines) + "\n")
    atomic_write_text(out.with_suffix(".json"), json.dumps(
        {"engine": args.engine, "references": [{"name": n, "analysis": r, "thesis": t, "scaling": s}
                                               for n, r, t, s in rows], "sweep": rep}, indent=2, default=str) + "\n")
    print(f"wrote {out.with_suffix('.md')}")
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
