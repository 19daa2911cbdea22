"""Does the default time step dt = t_c/50 change the results?

One small periodic SSH cell (the ``make ssh`` set-up: ssh-periodic, k_n = 4000 N/m,
e_n = 0.40, N = 1200, t_end = 2.5 s, steady_tol 0.15) is run at dt = t_c/50, t_c/100,
t_c/200 and the thesis's t_c/730 from the same start (and at t_c/50 with
``pair_fast = false``, the general LAMMPS style), analysed with :func:`granflow.postproc.ssh_periodic.analyze_run`, and its numbers (Q, h,
free surface, interior ν, contacts per grain) and profiles V_x(y), ν(y) (flowing layer
and heap apart) are compared with their uncertainties. Writes
``validation/dt_comparison.md`` and ``.json``.

Uncertainties are from the steady window: it is cut into ``BLOCKS`` consecutive blocks
of equal length; a quantity's standard error is the standard deviation of its block
values / sqrt(BLOCKS) (Q from the time series, the profiles and h, ν from the dump
frames of each block). Blocks of ≥ 0.2 s are several flow-rate correlation times long
here, so they are close to independent; if they are not, the errors are too small and
the comparison too strict. A difference is "within error" when
|a − b| ≤ 2 sqrt(σ_a² + σ_b²).

    python -m granflow.validation.compare_dt [--work runs/compare-dt] [--np 1]

Runs that already completed in ``--work`` are reused.
"""

from __future__ import annotations

import argparse
import json
import math
from pathlib import Path
from typing import Any

import numpy as np

from granflow import runner
from granflow.core.io import atomic_write_text
from granflow.core.rundir import RunDir
from granflow.postproc import fits, profiles
from granflow.postproc import ssh_periodic as ssh
from granflow.postproc.dump import iter_frames

HERE = Path(__file__).parent
#: The ``make ssh`` cell, with frames every 0.02 s for the block errors.
BASE = {"kn": 4000.0, "e_n": 0.4, "N": 1200, "t_end": 2.5, "dump_dt": 0.02}
STEADY_TOL = 0.15
#: The runs: name -> overrides. The first two are the main comparison (t_c/50 against t_c/200); the
#: others show the trend with dt and that the LAMMPS pair style (gran/hooke, the default
#: here, against granular) moves the results less than dt does.
RUNS: dict[str, dict[str, Any]] = {
    "tc50": {"dt": "tc/50"},
    "tc200": {"dt": "tc/200"},
    "tc100": {"dt": "tc/100"},
    "tc50-granular": {"dt": "tc/50", "pair_fast": False},
    "tc730": {"dt": "tc/730"},  # the thesis's step
}
#: (a, b) pairs compared: against t_c/200 and the thesis's t_c/730, and the two styles.
PAIRS = (("tc50", "tc200"), ("tc100", "tc200"), ("tc50", "tc50-granular"),
         ("tc200", "tc730"), ("tc50", "tc730"))
BLOCKS = 5
#: Differences larger than this many combined standard errors count as significant.
Z_LIMIT = 2.0


def block_se(values: np.ndarray) -> float:
    """Standard error of the mean of block values: std(ddof=1)/sqrt(n)."""
    values = np.asarray(values, dtype=float)
    values = values[np.isfinite(values)]
    return float(np.std(values, ddof=1) / math.sqrt(values.size)) if values.size > 1 else math.nan


def block_profiles(run_dir: Path, t0: float, t1: float, blocks: int = BLOCKS) -> dict[str, Any]:
    """Per-block V_x(y), ν(y), h, free surface and interior ν over the window [t0, t1]."""
    rec = RunDir(run_dir).params()
    v, dv = rec["values"], rec["derived"]
    d, L, W, dt = v["d"], v["L"], v["W"], dv["dt"]
    frames = [f for f in iter_frames(RunDir(run_dir).dump(rec)) if t0 <= f.timestep * dt <= t1]
    top = max(f["y"].max() for f in frames) + d
    edges = np.arange(-0.5 * d, top + ssh.COARSE_BIN_D * d, ssh.COARSE_BIN_D * d)
    fine = np.arange(-0.5 * d, top + ssh.FINE_BIN_D * d, ssh.FINE_BIN_D * d)
    yc, fc = 0.5 * (edges[1:] + edges[:-1]), 0.5 * (fine[1:] + fine[:-1])
    parts = np.array_split(np.arange(len(frames)), blocks)
    vx, nu, h, surf, nu_int = [], [], [], [], []
    for idx in parts:
        acc = profiles.ProfileAccumulator(edges)
        nu_b, nu_f = np.zeros(yc.size), np.zeros(fc.size)
        for k in idx:
            f = frames[k]
            acc.add(f["y"], vx=f["vx"])
            nu_b += profiles.packing_fraction_profile(f["y"], f["radius"], edges, L * W)
            nu_f += profiles.packing_fraction_profile(f["y"], f["radius"], fine, L * W)
        nu_b, nu_f = nu_b / len(idx), nu_f / len(idx)
        mean_vx = acc.mean("vx")
        y_s = fits.free_surface(fc, nu_f)
        dense = (acc.count > 0) & (yc <= y_s - d)
        layer = fits.flowing_thickness(yc[dense], mean_vx[dense], y_s)
        interior = (yc > 2 * d) & (yc < y_s - 3 * d)
        vx.append(mean_vx)
        nu.append(nu_b)
        h.append(layer.h / d)
        surf.append(y_s / d)
        nu_int.append(float(nu_b[interior].mean()))
    return {"y_d": yc / d, "vx": np.array(vx), "nu": np.array(nu), "h_d": np.array(h),
            "free_surface_d": np.array(surf), "nu_interior": np.array(nu_int),
            "frames": len(frames)}


def q_blocks(series: dict[str, np.ndarray], t0: float, t1: float, blocks: int = BLOCKS) -> np.ndarray:
    """Block means of the flow rate Q(t) = Σ v_x / L over the window."""
    t, q = series["time"], series["Q"]
    inside = (t >= t0) & (t <= t1)
    return np.array([part.mean() for part in np.array_split(q[inside], blocks)])


def summarise(run_dir: Path) -> dict[str, Any]:
    """The analysis record's numbers with block errors, and the block-averaged profiles."""
    a = ssh.analyze_run(run_dir, steady_tol=STEADY_TOL)
    w = a.record["steady_window"]
    t0, t1 = w["t_start_s"], w["t_end_s"]
    b = block_profiles(run_dir, t0, t1)
    qb = q_blocks(a.series, t0, t1)
    numbers = {
        "Q_particles_per_s": (a.record["flow_rate"]["Q_particles_per_s"], block_se(qb)),
        "h_d": (a.record["flowing_thickness"]["h_d"], block_se(b["h_d"])),
        "free_surface_d": (a.record["free_surface_d"], block_se(b["free_surface_d"])),
        "nu_interior": ((a.record["packing_interior"] or {}).get("mean", math.nan),
                        block_se(b["nu_interior"])),
        "contacts_per_grain_heap": (a.record["contacts_per_grain_heap"], math.nan),
    }
    run = a.record["run"]
    return {
        "run_dir": str(run_dir),
        "dt_s": a.record["derived"]["dt"],
        "dt_over_tc": a.record["derived"]["dt_over_tc"],
        "pair_style": a.record["derived"].get("lammps_pair_style"),
        "engine_version": a.record["engine_version"],
        "steps": run.get("steps"), "wall_time_s": run.get("wall_time_s"), "np": run.get("np"),
        "window_s": [t0, t1], "frames": b["frames"], "blocks": BLOCKS,
        "numbers": {k: {"value": val, "se": se} for k, (val, se) in numbers.items()},
        "profiles": {
            "y_d": b["y_d"],
            "vx": b["vx"].mean(axis=0), "vx_se": np.std(b["vx"], axis=0, ddof=1) / math.sqrt(BLOCKS),
            "nu": b["nu"].mean(axis=0), "nu_se": np.std(b["nu"], axis=0, ddof=1) / math.sqrt(BLOCKS),
        },
    }


def compare_profiles(a: dict[str, Any], b: dict[str, Any], name: str, y_max_d: float,
                     y_min_d: float = 0.5) -> dict[str, Any]:
    """z-scores of two block-averaged profiles on their common slabs in (y_min_d, y_max_d)."""
    pa, pb = a["profiles"], b["profiles"]
    n = min(len(pa["y_d"]), len(pb["y_d"]))
    y = np.asarray(pa["y_d"][:n])
    va, vb = np.asarray(pa[name][:n]), np.asarray(pb[name][:n])
    se = np.hypot(np.asarray(pa[f"{name}_se"][:n]), np.asarray(pb[f"{name}_se"][:n]))
    ok = np.isfinite(va) & np.isfinite(vb) & (se > 0) & (y > y_min_d) & (y < y_max_d)
    z = (va[ok] - vb[ok]) / se[ok]
    scale = float(np.nanmax(np.abs(va[ok]))) if ok.any() else math.nan
    return {
        "slabs": int(ok.sum()),
        "within_2se_fraction": float(np.mean(np.abs(z) <= Z_LIMIT)) if z.size else math.nan,
        "max_abs_z": float(np.max(np.abs(z))) if z.size else math.nan,
        "chi2_per_slab": float(np.mean(z * z)) if z.size else math.nan,
        "max_abs_diff_rel": float(np.max(np.abs(va[ok] - vb[ok])) / scale) if z.size else math.nan,
        "y_range_d": [float(y[ok].min()), float(y[ok].max())] if z.size else None,
    }


def _fmt(x: float, se: float | None = None) -> str:
    if x is None or not math.isfinite(x):
        return "—"
    s = f"{x:.4g}"
    return f"{s} ± {se:.2g}" if se is not None and math.isfinite(se) else s


def compare_numbers(a: dict[str, Any], b: dict[str, Any]) -> dict[str, Any]:
    """Differences of the summary numbers, relative and in combined standard errors."""
    out = {}
    for k in a["numbers"]:
        va, vb = a["numbers"][k], b["numbers"][k]
        se = math.hypot(va["se"], vb["se"])
        diff = va["value"] - vb["value"]
        out[k] = {"diff": diff, "diff_rel": diff / vb["value"] if vb["value"] else math.nan,
                  "z": diff / se if math.isfinite(se) and se > 0 else None}
    return out


def write_report(res: dict[str, Any], path_md: Path) -> None:
    runs = res["runs"]
    first = next(iter(runs.values()))
    names = list(runs)
    lines = [
        "# Does dt = t_c/50 change the results? (periodic SSH cell)",
        "",
        f"Regenerate: `python -m granflow.validation.compare_dt` (runs reused from `--work`). "
        f"Cell: `ssh-periodic` {', '.join(f'{k} = {v}' for k, v in BASE.items())}, steady_tol "
        f"{STEADY_TOL}; {first['engine_version']}. Errors: one standard error from {BLOCKS} "
        "consecutive blocks of each run's steady window (see the script's docstring); "
        f"'z' = difference / combined standard error, |z| ≤ {Z_LIMIT:g} counts as within error.",
        "",
        "| quantity | " + " | ".join(f"{n} ({runs[n]['pair_style']})" for n in names) + " |",
        "|---|" + "---|" * len(names),
    ]
    for k in first["numbers"]:
        lines.append(f"| {k} | " + " | ".join(
            _fmt(runs[n]["numbers"][k]["value"], runs[n]["numbers"][k]["se"]) for n in names) + " |")
    lines += ["", "| comparison | " + " | ".join(first["numbers"]) + " |",
              "|---|" + "---|" * len(first["numbers"])]
    for key, c in res["comparisons"].items():
        cells = []
        for k, v in c["numbers"].items():
            z = "" if v["z"] is None else f" ({v['z']:+.1f} σ)"
            cells.append(f"{v['diff_rel'] * 100:+.1f} %{z}")
        lines.append(f"| {key} | " + " | ".join(cells) + " |")
    lines += ["", "| profile comparison | region | slabs | within 2σ | max abs z | χ²/slab | max diff / max |",
              "|---|---|---|---|---|---|---|"]
    for key, c in res["comparisons"].items():
        for prof, regions in c["profiles"].items():
            for region, p in regions.items():
                if not p["slabs"]:
                    continue
                lines.append(f"| {key}: {prof}(y) | {region}, y = {p['y_range_d'][0]:.1f}–"
                             f"{p['y_range_d'][1]:.1f} d | {p['slabs']} | {p['within_2se_fraction'] * 100:.0f} % | "
                             f"{p['max_abs_z']:.1f} | {p['chi2_per_slab']:.1f} | {p['max_abs_diff_rel'] * 100:.1f} % |")
    lines += ["", "| run | pair style | dt (s) | steps | wall time (s) | ranks | steady window (s) | frames |",
              "|---|---|---|---|---|---|---|---|"]
    for n, r in runs.items():
        lines.append(f"| {n} | {r['pair_style']} | {r['dt_s']:.4g} | {r['steps']} | {r['wall_time_s']:.0f} | "
                     f"{r['np']} | {r['window_s'][0]:.2f}–{r['window_s'][1]:.2f} | {r['frames']} |")
    lines += ["", res.get("notes", ""), ""]
    atomic_write_text(path_md, "\n".join(lines))


def main(argv: list[str] | None = None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument("--work", type=Path, default=Path("runs/compare-dt"))
    ap.add_argument("--engine", default="lammps")
    ap.add_argument("--np", type=int, default=1)
    ap.add_argument("--only", help="comma-separated run names (default: all of RUNS)")
    ap.add_argument("--out", type=Path, default=HERE / "dt_comparison.md")
    args = ap.parse_args(argv)
    names = args.only.split(",") if args.only else list(RUNS)
    runs = {}
    for name in names:
        run_dir = runner.ensure_run("ssh-periodic", {**BASE, **RUNS[name]}, args.engine,
                                    args.work / args.engine / name, np=args.np)
        runs[name] = summarise(run_dir)
    comparisons = {}
    for a, b in PAIRS:
        if a in runs and b in runs:
            ra, rb = runs[a], runs[b]
            y_surf = min(ra["numbers"]["free_surface_d"]["value"], rb["numbers"]["free_surface_d"]["value"])
            y_base = max(y_surf - 2 * rb["numbers"]["h_d"]["value"], 0.5)
            comparisons[f"{a} vs {b}"] = {
                "numbers": compare_numbers(ra, rb),
                "profiles": {prof: {"flowing layer": compare_profiles(ra, rb, col, y_surf, y_base),
                                    "heap (creep)": compare_profiles(ra, rb, col, y_base, 0.5)}
                             for prof, col in (("V_x", "vx"), ("nu", "nu"))},
            }
    res = {"base": BASE, "steady_tol": STEADY_TOL, "runs": runs, "comparisons": comparisons,
           "notes": NOTES}
    js = args.out.with_suffix(".json")
    atomic_write_text(js, json.dumps(res, indent=2, default=lambda x: x.tolist()
                                     if isinstance(x, np.ndarray) else float(x)) + "\n")
    write_report(res, args.out)
    print(args.out.read_text())
    return 0


#: The conclusions, written from the tables measured on 2026-12-13 (LAMMPS, 1 rank); a
#: regenerated table must be read again against them.
NOTES = """## What the tables say (measured 2026-12-13)

- **Q and h: the default dt = t_c/50 is close.** Against t_c/200, Q differs by −0.8 %
  (0.4 σ) and h by +1.9 % (0.5 σ); against the thesis's t_c/730, Q by −4.9 % (2.3 σ) and
  h by +3.8 % (1.1 σ). Q at t_c/50, t_c/100, t_c/200 (1610, 1552, 1624) is not monotonic
  in dt, so part of these differences is run-to-run scatter; t_c/730 gives 1693 ± 22.
  Q and h are the numbers the SSH equation and the thesis's tables use: expect them
  within ≈ 5 % of the thesis's step at t_c/50.
- **The flowing layer's V_x(y):** t_c/200 and t_c/730 agree within 2 σ in 86 % of the
  slabs (χ²/slab 1.4); t_c/50 differs from t_c/730 by up to 13 % (χ²/slab 15), most of it
  from the free surface, which sits 0.6 d lower at t_c/50.
- **The heap's packing and creep depend on dt, beyond the errors, down to t_c/730.** The
  interior packing fraction falls monotonically with dt: 0.560, 0.555, 0.549, 0.544 at
  t_c/50, t_c/100, t_c/200, t_c/730 (t_c/50 vs t_c/730: +2.9 %, 6.9 σ); contacts per grain
  4.42, 4.24, 4.09, 3.92. The creep velocity in the heap (at y = 6.25 d) is 5.2, 2.7, 1.3,
  0.61 mm/s: it halves with each halving of dt down to t_c/200 and still falls at
  t_c/730 (the V_x(y) heap rows: χ²/slab 40–210). This is the regularized-Coulomb dashpot
  at γ_t = 5000 kg/s, far beyond the explicit limit at all these steps (γ_t dt/m_t ≫ 1): it
  has no true static friction, and how fast the heap creeps follows dt
  (docs/engines.md). Creep and the heap's packing are not converged at any step
  here; compare them only at equal dt (the thesis's t_c/730 for thesis numbers).
- **The yardstick for 'within error':** the block errors are from ONE run. Two runs that
  differ only in the LAMMPS pair style (gran/hooke vs granular at t_c/50, which separate
  like any two runs of a chaotic packing) agree on every number within 1.7 σ and on the
  flowing-layer V_x(y) within 2 σ everywhere, but their ν(y) profiles differ by χ²/slab
  7–14: the heap's frozen structure varies from run to run more than within a run, so the
  ν(y) block errors understate the run-to-run scatter. The dt trends of ν_interior and of
  the creep are monotonic and far larger than that scatter.
- **The pair style changes nothing measurable:** tc50 vs tc50-granular: Q +1.3 % (0.6 σ),
  h +6.6 % (1.7 σ), free surface and ν_interior identical to 0.1 %.
"""


if __name__ == "__main__":
    raise SystemExit(main())
