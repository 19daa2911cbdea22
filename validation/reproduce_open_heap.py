"""The open-channel SSH run as the thesis ran it (§5.2.1): a heap deeper than the flow.

The thesis: W = 5d, L = 500d, N = 300 000, Q = 9000 grains/s, μ = μ_wall = 0.8 → φ = 59° ± 1°.
Its channel's θ is not stated; with N = 300 000 at L = 500d the static heap's surface rises
≈ 21° above the base, so θ ≈ 38°. Here θ = 38°, W = 5d, channels of L = 120d and 200d (the
60d run of reproduce_open.py sits on its rough base: its heap is thinner than the flow),
k_n softened to 4000 N/m at e_n = 0.40. Each channel starts from a pre-built heap
(``heap_angle``, settled normal to the base for ``t_settle`` before the tilt) so that the
growth transient, τ ∝ L² (§5.3), is short; the thesis grew its heaps from an empty channel.

The measurement region is where the static heap under the flow is at least 2h deep
(postproc.ssh_open's window acceptance), and within it the established flow: from the first
window whose V_surface is within 2.5 % of the stretch's last (the flow accelerates over its
first ≈ 60 d past the jet). φ(L) over the lengths run is reported and extrapolated linearly
in 1/L; the periodic cell at the longest channel's φ gives Q_per/Q.

Writes ``validation/ssh_open_heap.md`` and ``.json``; runs completed in ``--work`` are reused.

    python -m granflow.validation.reproduce_open_heap [--work DIR] [--np 2]
"""

from __future__ import annotations

import argparse
import json
from pathlib import Path
from typing import Any

import numpy as np

from granflow import runner
from granflow.core.io import atomic_write_text
from granflow.postproc import channel, ssh_open
from granflow.postproc import ssh_periodic as ssh

HERE = Path(__file__).parent
#: Every channel: the thesis's W, Q and grains (k_n softened), θ = 38°, a heap built at 64°
#: (it settled at 56.6°: its slope above the base shrinks by the lattice's compaction).
BASE = {"W": "5d", "theta": 38.0, "Q": 9000.0, "heap_angle": 64.0, "t_settle": 0.8,
        "jet_length": "8d", "t_end": 8.0, "dump_dt": 0.1, "series_dt": 0.01,
        "restart_every": 200000}
#: Per length: the jet above the built heap's top plus a flowing layer (≈ 16d) and margin.
#: The 120 d heap, built at 64°, settled at 56.6° and grew to ≈ 62.5° in 5 s; the 200 d one
#: is built at 70° (settling to ≈ 61°) so that it starts near the steady angle, as its
#: growth time (∝ L²) is ≈ 3× longer, and runs 4 s (45 min on 2 ranks).
LENGTHS = {"L120": {"L": "120d", "H": "100d", "jet_height": "80d"},
           "L200": {"L": "200d", "H": "150d", "jet_height": "135d", "heap_angle": 70.0, "t_end": 4.0}}
THESIS = {"phi": 59.0, "phi_err": 1.0, "L_d": 500.0,
          "source": "§5.2.1 Fig. 5.16 (W = 5d, L = 500d, Q = 9000 part/s, μ = 0.8: φ = 59° ± 1°)"}


def runs(work: Path, engine: str, np_: int) -> dict[str, Path]:
    """Each channel's run directory, run here unless it completed already."""
    return {name: runner.ensure_run("ssh-open", {**BASE, **extra}, engine, work / engine / f"heap-{name}",
                                    np=np_)
            for name, extra in LENGTHS.items()}


#: The first pass measures the whole uniform region in this many windows along x; the
#: measured stretch is then the windows whose static heap is ≥ 2h deep (H − h ≥ 2h).
SCAN_WINDOWS = 12
#: φ1 against time: the analysis over consecutive windows of this length from the tilt on.
PHI_OF_T_S = 1.0
#: Without a plateau of N(t) the channel is measured over its last LAST_S seconds.
LAST_S = 2.0
#: The periodic cell at the longest channel's φ (as reproduce_open.py): Q_per/Q.
PERIODIC = {"W": "5d", "L": "10d", "N": 2400, "kn": 4000.0, "e_n": 0.4, "t_end": 3.0,
            "dump_dt": 0.02, "steady_tol": 0.15}


def deep_heap_region(rec: dict[str, Any]) -> tuple[float, float] | None:
    """(x0, x1) in d: the longest run of consecutive scan windows whose static heap is at
    least ssh_open.HEAP_OVER_H h deep (None when none is)."""
    lo, hi = rec["uniform_region_d"]
    edges = np.linspace(lo, hi, len(rec["flowing_layer"]["x_d"]) + 1)
    ok = np.asarray(rec["window_acceptance"]["heap_depth_over_h_by_window"]) >= ssh_open.HEAP_OVER_H
    best, start = (0, 0), None
    for i, good in enumerate([*ok, False]):
        if good and start is None:
            start = i
        elif not good and start is not None:
            best = max(best, (i - start, start))
            start = None
    n, first = best
    return None if n == 0 else (float(edges[first]), float(edges[first + n]))


#: The established flow: the windows of the deep-heap stretch from the first whose V_surface
#: is within ESTABLISHED_TOL of the stretch's last window (the flow accelerates over its first
#: tens of d past the jet, much longer than the analysis' 5 d transition zone).
ESTABLISHED_TOL = 0.025


def established_region(rec: dict[str, Any], n_windows: int) -> tuple[float, float] | None:
    """(x0, x1) in d: the part of the measured stretch (``rec``, in ``n_windows`` windows)
    from the first window whose V_surface is within ESTABLISHED_TOL of the last window's
    (None when that leaves fewer than 2 windows)."""
    lo, hi = rec["uniform_region_d"]
    vs = np.asarray(rec["flowing_layer"]["v_surface_m_per_s"], dtype=float)
    near = np.abs(vs / vs[-1] - 1) <= ESTABLISHED_TOL
    first = int(np.argmax(near))
    if n_windows - first < 2:
        return None
    return (float(lo + first * (hi - lo) / n_windows), float(hi))


def measure(run_dir: Path) -> dict[str, Any]:
    """One channel: the scan, the deep-heap region, its analysis and φ1(t)."""
    try:
        scan = ssh_open.analyze_run(run_dir, windows=SCAN_WINDOWS).record
        window, steady = None, "N(t) plateau"
    except ssh_open.AnalysisError as exc:  # N(t) still rising or falling: say so, measure the end
        t_end = json.loads((run_dir / "params.json").read_text())["values"]["t_end"]
        window, steady = (t_end - LAST_S, t_end), f"no steady state ({exc}); the last {LAST_S:g} s"
        scan = ssh_open.analyze_run(run_dir, windows=SCAN_WINDOWS, window=window).record
    region = deep_heap_region(scan)
    # The region is measured in the scan's own windows: wide windows along a sloping heap
    # smear H and h (a 50 d window spans ≈ 20 d of free-surface height here).
    lo, hi = scan["uniform_region_d"]

    def scan_windows(stretch: tuple[float, float]) -> int:  # the scan's windows it spans
        return max(1, round((stretch[1] - stretch[0]) / ((hi - lo) / SCAN_WINDOWS)))

    n_win = scan_windows(region) if region else ssh_open.N_WINDOWS
    a = ssh_open.analyze_run(run_dir, region=region, window=window, windows=n_win) if region else None
    if a is not None:
        ssh_open.write_analysis(a, run_dir)
    r = (a or ssh_open.analyze_run(run_dir, window=window)).record
    est = established_region(r, n_win) if a is not None else None
    established = None
    if est:
        e = ssh_open.analyze_run(run_dir, region=est, window=window, windows=scan_windows(est)).record
        established = {"region_d": est, "phi": {k: e["phi"][k] for k in ("phi1", "phi2", "phi3")},
                       "phi1_err_block": e["errors"]["phi1_err_block"],
                       "window_acceptance": e["window_acceptance"],
                       "h_mean_d": e["flowing_layer"]["h_mean_d"]}
    t_tilt, t_end = r["derived"]["t_inflow_start"], r["parameters"]["t_end"]
    phi_t = []
    for t0 in np.arange(t_tilt, t_end - 0.5 * PHI_OF_T_S, PHI_OF_T_S):
        w = (float(t0), float(min(t0 + PHI_OF_T_S, t_end)))
        try:
            rw = ssh_open.analyze_run(run_dir, window=w, region=region).record
            phi_t.append({"t0_s": w[0], "t1_s": w[1], "phi1": rw["phi"]["phi1"], "N": rw["N_steady"],
                          "h_d": rw["flowing_layer"]["h_mean_d"]})
        except ssh_open.AnalysisError as exc:
            phi_t.append({"t0_s": w[0], "t1_s": w[1], "skipped": str(exc)})
    d = r["parameters"]["d"]
    return {"run": str(run_dir), "L_d": r["parameters"]["L"] / d, "record": r,
            "scan": {"x_d": scan["flowing_layer"]["x_d"], "H_d": scan["flowing_layer"]["H_d"],
                     "h_d": scan["flowing_layer"]["h_d"],
                     "heap_depth_over_h": scan["window_acceptance"]["heap_depth_over_h_by_window"]},
            "region_d": region, "phi_of_t": phi_t, "steady": steady, "established": established}


def phi_of_length(chans: list[dict[str, Any]], L_target: float) -> dict[str, Any]:
    """φ (mean of φ1–φ3) against 1/L, a straight line through the channels run, at L_target."""
    L = np.array([c["L_d"] for c in chans])
    phi = np.array([np.mean([c["record"]["phi"][k] for k in ("phi1", "phi2", "phi3")]) for c in chans])
    err = np.array([c["record"]["errors"]["phi1_err_block"] for c in chans], dtype=float)
    if L.size < 2:
        return {"L_d": L.tolist(), "phi": phi.tolist()}
    slope, icpt = np.polyfit(1 / L, phi, 1)
    at = icpt + slope / L_target
    # error of the extrapolation from the channels' block errors (independent runs)
    w = (1 / L_target - (1 / L).mean()) / ((1 / L - (1 / L).mean()) ** 2).sum()
    coef = 1 / L.size + w * (1 / L - (1 / L).mean())
    at_err = float(np.sqrt(np.nansum((coef * err) ** 2)))
    return {"L_d": L.tolist(), "phi": phi.tolist(), "phi_err": err.tolist(), "slope_per_inv_L": float(slope),
            "phi_inf": float(icpt), "L_target_d": L_target, "phi_at_target": float(at),
            "phi_at_target_err": at_err}


def main(argv: list[str] | None = None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--work", type=Path, default=Path("runs/reproduce-open"))
    ap.add_argument("--engine", default="lammps", choices=("lammps", "liggghts"))
    ap.add_argument("--np", type=int, default=2)
    ap.add_argument("--out", type=Path, default=HERE)
    args = ap.parse_args(argv)
    dirs = runs(args.work, args.engine, args.np)
    chans = [measure(p) for p in dirs.values()]
    longest = max(chans, key=lambda c: c["L_d"])
    r = longest["record"]
    # the periodic cell at the channel's φ: its established flow's when that window is accepted
    est = longest.get("established")
    phis = (est["phi"] if est and est["window_acceptance"]["accepted"] else
            {k: r["phi"][k] for k in ("phi1", "phi2", "phi3")})
    phi = round(float(np.mean(list(phis.values()))), 1)
    per_dir = runner.ensure_run("ssh-periodic", {**PERIODIC, "phi": phi}, args.engine,
                                args.work / args.engine / f"periodic-W5-phi{phi:g}", np=args.np)
    pa = ssh.analyze_run(per_dir)
    ssh.write_analysis(pa, per_dir)
    fr = pa.record["flow_rate"]
    q_open = r["inflow"]["Q_achieved"]
    ratio = channel.equivalence_ratio(q_open, fr["Q_particles_per_s"],
                                      (0.0, fr.get("Q_err_block") or 0.0))
    result = {"channels": chans, "phi_of_L": phi_of_length(chans, THESIS["L_d"]),
              "periodic": {"phi": phi, "run": str(per_dir), "Q_per": fr["Q_particles_per_s"],
                           "Q_per_err": fr.get("Q_err_block"), "N": pa.record["N"]},
              "Q_per_over_Q": ratio.value, "Q_per_over_Q_err": ratio.err,
              "thesis": THESIS, "engine": args.engine, "set_up": {**BASE, "lengths": LENGTHS}}
    atomic_write_text(args.out / "ssh_open_heap.json", json.dumps(result, indent=2, default=float) + "\n")
    atomic_write_text(args.out / "ssh_open_heap.md", report(result))
    print(report(result))
    return 0


def report(res: dict[str, Any]) -> str:
    """The page: set-up, per channel φ, h, the heap under the flow, acceptance, φ(t), φ(L)."""
    th, pl, per = res["thesis"], res["phi_of_L"], res["periodic"]
    lines = ["# Open-channel SSH from a pre-built heap (§5.2.1): φ at W = 5d, Q = 9000 grains/s", "",
             f"Regenerate with `python -m granflow.validation.reproduce_open_heap` (engine {res['engine']}).",
             "", "| L (d) | grains (steady) | steps, wall time | φ1, φ2, φ3 (°) | ± (block) | h (d) | "
             "heap under the flow (h) | V_surface variation | window | region (d) |",
             "|---|---|---|---|---|---|---|---|---|---|"]
    for c in res["channels"]:
        r = c["record"]
        p, fl, acc = r["phi"], r["flowing_layer"], r["window_acceptance"]
        reg = c["region_d"]
        lines.append(
            f"| {c['L_d']:.0f} | {r['N_steady']:.0f} | {r['run']['steps']}, {r['run']['wall_time_s'] / 60:.0f} min | "
            f"{p['phi1']:.2f}, {p['phi2']:.2f}, {p['phi3']:.2f} | {r['errors']['phi1_err_block']:.2f} | "
            f"{fl['h_mean_d']:.1f} | {acc['heap_depth_over_h']:.2f} | {100 * acc['v_surface_variation']:.1f} % | "
            f"{'accepted' if acc['accepted'] else 'REFUSED: ' + '; '.join(acc['refused_because'])} | "
            f"{'%.0f–%.0f' % tuple(reg) if reg else 'none ≥ 2h deep'} |")
    lines += ["", "The established flow: the deep-heap stretch from the first window whose V_surface is "
              f"within {100 * ESTABLISHED_TOL:g} % of its last window's (the flow accelerates over its first "
              "tens of d past the jet):", ""]
    for c in res["channels"]:
        e = c.get("established")
        if not e:
            lines.append(f"- L = {c['L_d']:.0f} d: none (V_surface never settles within the stretch)")
            continue
        acc = e["window_acceptance"]
        lines.append(
            f"- L = {c['L_d']:.0f} d, x = {e['region_d'][0]:.0f}–{e['region_d'][1]:.0f} d: φ1, φ2, φ3 = "
            f"{e['phi']['phi1']:.2f}, {e['phi']['phi2']:.2f}, {e['phi']['phi3']:.2f}° (± {e['phi1_err_block']:.2f}), "
            f"h = {e['h_mean_d']:.1f} d, heap {acc['heap_depth_over_h']:.2f} h deep, V_surface varying "
            f"{100 * acc['v_surface_variation']:.1f} %: window "
            + ("accepted" if acc["accepted"] else "REFUSED: " + "; ".join(acc["refused_because"])))
    lines += ["", "φ1 against time from the tilt (1 s windows over the deep-heap stretch):", ""]
    for c in res["channels"]:
        pts = ", ".join(f"{q['t0_s']:.1f}–{q['t1_s']:.1f} s: {q['phi1']:.2f}°" if "phi1" in q
                        else f"{q['t0_s']:.1f} s: skipped" for q in c["phi_of_t"])
        lines.append(f"- L = {c['L_d']:.0f} d: {pts}")
    if "phi_at_target" in pl:
        lines += ["", f"φ(L), a line in 1/L through the {len(pl['L_d'])} channels: φ(∞) = {pl['phi_inf']:.2f}°, "
                  f"φ({pl['L_target_d']:.0f} d) = {pl['phi_at_target']:.2f} ± {pl['phi_at_target_err']:.2f}° "
                  f"against the thesis's {th['phi']:g} ± {th['phi_err']:g}°."]
    lines += ["", f"Periodic cell (W = 5d, L = 10d, {per['N']} grains) at the longest channel's φ = {per['phi']:g}° "
              "(its established flow's when that window is accepted): Q_per = "
              f"{per['Q_per']:.0f} grains/s; Q_per/Q = {res['Q_per_over_Q']:.3f} ± {res['Q_per_over_Q_err']:.3f} "
              "against the thesis's 9400/9000 = 1.044.", ""]
    return "\n".join(lines) + "\n"


if __name__ == "__main__":
    raise SystemExit(main())
