"""Reproduce the thesis's open-channel SSH run (§5.2.1) and its periodic equivalent (§5.2.2).

The thesis: W = 5d, L = 500d, Q = 9000 grains/s, μ = μ_wall = 0.8 → φ = 59° ± 1°; the
periodic cell at 59° carries 9400 grains/s (58° → 8800, 60° → 10 100), so Q_per/Q = 9400/9000.
Here, at the scale this machine allows: L = 60d, k_n softened to 4000 N/m at the thesis's
e_n = 0.40 (dt = t_c/50 then 3.2× longer), θ = 50° (the thesis does not state its channel's
inclination). The inflow stops at t_inflow so the run also shows the heap's relaxation.
The periodic cell (W = 5d, L = 10d, 2400 grains, the same grains) is then run at the open
run's φ1 and gives Q_per.

Writes ``validation/ssh_open.md`` and ``.json``; runs that completed in ``--work`` are reused.

    python -m granflow.validation.reproduce_open [--work DIR] [--engine lammps] [--np 2]
"""

from __future__ import annotations

import argparse
import json
from pathlib import Path
from typing import Any

import numpy as np

from granflow import runner
from granflow.core.io import atomic_write_bytes, atomic_write_text
from granflow.postproc import channel, ssh_open
from granflow.postproc import ssh_periodic as ssh

HERE = Path(__file__).parent
OPEN = {"W": "5d", "L": "60d", "H": "55d", "theta": 50.0, "Q": 9000.0, "jet_height": "45d",
        "jet_length": "10d", "t_end": 7.0, "t_inflow": 5.5, "dump_dt": 0.05, "series_dt": 0.01,
        "restart_every": 100000}
#: Traffic waves (§5.3.6) need a dump every few ms: a small channel dumped every 4 ms.
WAVES = {"W": "4d", "L": "32d", "H": "40d", "jet_height": "30d", "jet_length": "6d", "Q": 4000.0,
         "theta": 45.0, "t_end": 2.0, "dump_dt": 0.004, "series_dt": 0.01, "steady_tol": 0.1}
PERIODIC = {"W": "5d", "L": "10d", "N": 2400, "kn": 4000.0, "e_n": 0.4, "t_end": 3.0,
            "dump_dt": 0.02, "steady_tol": 0.15}
THESIS = {"phi": 59.0, "phi_err": 1.0, "Q": 9000.0, "Q_per_at_59": 9400.0,
          "source": "§5.2.1 Fig. 5.16 (W = 5d, L = 500d, Q = 9000 part/s, μ = 0.8: φ = 59° ± 1°); "
                    "§5.2.2 (periodic W = 5d: 58° → 8800, 59° → 9400, 60° → 10 100 part/s)"}


def relaxation(a: ssh_open.OpenAnalysis, t_inflow: float) -> dict[str, float]:
    """N(t) after the inflow stops: grains left at the end and the fraction of the heap lost."""
    t, n = a.series["time_s"], a.series["N_channel"]
    after = t > t_inflow
    if not after.any():
        return {}
    n_stop = float(np.interp(t_inflow, t, n))
    return {"t_after_s": float(t[after][-1] - t_inflow), "N_at_stop": n_stop,
            "N_end": float(n[after][-1]), "fraction_left": float(n[after][-1] / n_stop)}


def main(argv: list[str] | None = None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--work", type=Path, default=Path("runs/reproduce-open"))
    ap.add_argument("--engine", default="lammps", choices=("lammps", "liggghts"))
    ap.add_argument("--np", type=int, default=1)
    ap.add_argument("--out", type=Path, default=HERE)
    ap.add_argument("--sweep", type=Path, default=None,
                    help="a collected campaign of sweeps/ssh-open-W-Q.toml: adds phi(Q) per W, "
                         "gamma vs h and the SSH equation on the open runs")
    args = ap.parse_args(argv)

    open_dir = runner.ensure_run("ssh-open", OPEN, args.engine, args.work / args.engine / "open-W5", np=args.np)
    a = ssh_open.analyze_run(open_dir)
    ssh_open.write_analysis(a, open_dir)
    r = a.record
    phi = round(r["phi"]["phi1"], 1)
    per_dir = runner.ensure_run("ssh-periodic", {**PERIODIC, "phi": phi}, args.engine,
                                args.work / args.engine / f"periodic-W5-phi{phi:g}", np=args.np)
    try:
        pa = ssh.analyze_run(per_dir)
        per_window = "steady window"
    except ssh.AnalysisError as exc:  # a cell this steep may accelerate for ever
        print(f"  {per_dir.name}: {exc}; Q over the last half of the run", flush=True)
        pa = ssh.analyze_run(per_dir, window=(PERIODIC["t_end"] / 2, PERIODIC["t_end"]))
        per_window = "no steady state: the last half of the run"
    ssh.write_analysis(pa, per_dir)
    q_per = pa.record["flow_rate"]["Q_particles_per_s"]
    q_open = r["inflow"]["Q_achieved"]
    ratio = channel.equivalence_ratio(q_open, q_per)
    wave_dir = runner.ensure_run("ssh-open", WAVES, args.engine, args.work / args.engine / "waves-W4",
                                 np=args.np)
    wa = ssh_open.analyze_run(wave_dir)
    ssh_open.write_analysis(wa, wave_dir)
    result = {"waves": {"run": str(wave_dir), "record": wa.record["waves"], "phi1": wa.record["phi"]["phi1"],
                        "v_surface": wa.record["flowing_layer"]["v_surface_m_per_s"],
                        "figure": str(wave_dir / "analysis" / "waves.png")},
              "open": r, "periodic": {"phi": phi, "Q_per": q_per, "run": str(per_dir),
                                      "h_d": pa.record["flowing_thickness"]["h_d"], "window": per_window},
              "Q_per_over_Q": ratio.value, "relaxation": relaxation(a, OPEN["t_inflow"]),
              "thesis": THESIS, "engine": args.engine}
    if args.sweep:
        result["sweep"] = sweep_summary(args.sweep, args.out / "ssh_open_phi_vs_Q.png")
    # The run's figures the page shows, beside it (the run directories live under --work).
    for src, name in ((open_dir / "analysis" / "heap_growth.png", "ssh_open_heap_growth.png"),
                      (open_dir / "analysis" / "grains_in_channel.png", "ssh_open_grains_in_channel.png"),
                      (wave_dir / "analysis" / "waves.png", "ssh_open_waves.png")):
        if src.is_file():
            atomic_write_bytes(args.out / name, src.read_bytes())
    atomic_write_text(args.out / "ssh_open.json", json.dumps(result, indent=2, default=float) + "\n")
    atomic_write_text(args.out / "ssh_open.md", report(result))
    print(report(result))
    return 0


def sweep_summary(campaign: Path, figure: Path) -> dict[str, Any]:
    """φ1(Q) per W, γ vs h and the SSH equation from a collected ssh-open campaign
    (``fits.json``, ``results.csv``), with the φ(Q) figure (Figs. 5.10, 5.19)."""
    import csv

    from granflow.postproc import plots_channel

    fits = json.loads((campaign / "fits.json").read_text())
    with (campaign / "results.csv").open() as fh:
        rows = list(csv.DictReader(fh))
    series = {label: tuple(zip(*pts)) for label, pts in fits["phi_vs_Q"].items()}
    plots_channel.phi_vs_q_figure(series, figure, title=f"open channel, {campaign.name}")
    finished = {r["run"] for r in rows}
    planned = sorted(p.name for p in (campaign / "runs").iterdir() if p.is_dir())
    return {"campaign": campaign.name, "rows": rows, "fits": fits, "figure": figure.name,
            "not_finished": [p for p in planned if p not in finished]}


def report(res: dict[str, Any]) -> str:
    r, per, th = res["open"], res["periodic"], res["thesis"]
    p, fl, fit, inf = r["phi"], r["flowing_layer"], r["heap"]["bcre_fit"], r["inflow"]
    v = r["parameters"]
    d = v["d"]
    rel = res["relaxation"]
    lines = [
        "# Open-channel SSH run (§5.2.1) and its periodic equivalent (§5.2.2)",
        "",
        f"Engine: {r['engine_version']}; regenerate with `python -m granflow.validation.reproduce_open`.",
        "",
        f"Scale: W = {v['W'] / d:g}d, L = {v['L'] / d:g}d (thesis 500d), θ = {v['theta']:g}° (not stated "
        f"in the thesis), Q = {v['Q']:g} grains/s, μ = μ_wall = {v['mu']:g}, k_n = {v['kn']:g} N/m at "
        f"e_n = {v['e_n']:g} (thesis 40 000 N/m), dt = {r['derived']['dt']:.3g} s; "
        f"{r['run']['steps']} steps in {r['run']['wall_time_s']:.0f} s of wall time.",
        "",
        "| quantity | this run | thesis |",
        "|---|---|---|",
        f"| achieved inflow Q (grains/s) | {inf['Q_achieved']:.5g} ({100 * inf['Q_achieved_rel']:.2f} % of requested) | 9000 |",
        f"| φ1, φ2, φ3 (°) | {p['phi1']:.2f}, {p['phi2']:.2f}, {p['phi3']:.2f} | 59 ± 1 (three estimators within 1°) |",
        f"| φ from the free surface's slope (°) | {p['from_surface']:.2f} ± {p['from_surface_err']:.2f} | |",
        f"| h (d), h/W | {fl['h_mean_d']:.2f}, {fl['h_over_W']:.2f} | |",
        f"| h along x, largest deviation | {100 * fl['h_max_rel_dev']:.0f} % | uniform (Fig. 5.16) |",
        f"| grains in the channel, steady | {r['N_steady']:.0f} (`ssh_open_grains_in_channel.png`) | rises then saturates (Fig. 5.15) |",
    ]
    if fit:
        lines += [
            f"| BCRE fit: A∞ (d²), τ (s), γ (1/s) | {fit['A_inf_m2'] / d**2:.4g} ± {fit['A_inf_err_m2'] / d**2:.2g}, "
            f"{fit['tau_s']:.3g} ± {fit['tau_err_s']:.2g}, {fit['gamma_per_s']:.3g} | A_t = A∞(1 − e^(−t/τ)) (§5.3) |",
            f"| BCRE fit rms residual | {100 * fit['residual_rms_rel']:.1f} % of A∞ | |",
            f"| BCRE angle θ + arctan(2A∞/L²) (°) | {fit['phi_bcre']:.2f} | |",
        ]
    lines += [
        f"| periodic cell at φ = {per['phi']:g}°: Q_per (grains/s) | {per['Q_per']:.5g} (h = {per['h_d']:.2f} d; "
        f"{per.get('window', 'steady window')}) | 9400 at 59° |",
        f"| Q_per/Q | {res['Q_per_over_Q']:.3f} | 9400/9000 = {9400 / 9000:.3f} |",
    ]
    if rel:
        lines.append(f"| relaxation: grains left {rel['t_after_s']:.2g} s after the inflow stops | "
                     f"{100 * rel['fraction_left']:.0f} % | the heap erodes and empties (Fig. 5.7) |")
    w = res.get("waves")
    if w:
        wr = w["record"]
        lines += [
            "",
            f"Traffic waves (§5.3.6), a small channel (W = 4d, L = 32d, Q = 4000 grains/s, θ = 45°, "
            f"φ1 = {w['phi1']:.1f}°) dumped every {1000 * wr['dump_dt_s']:.0f} ms over its steady "
            f"window ({wr['frames']} frames): δH(x, t) in `ssh_open_waves.png`.",
            "",
            "| | this run | thesis (experiment, W = 5 mm, φ = 45°) |",
            "|---|---|---|",
            f"| v_surf (m/s) | {wr.get('v_surf_m_per_s', float('nan')):.3g} (semblance "
            f"{wr.get('semblance_surf', float('nan')):.2f}; grains' V_surface "
            f"{np.nanmean(w['v_surface']):.3g}) | 0.82 |",
            f"| v_up (m/s) | {wr.get('v_up_m_per_s', float('nan')):.3g} (semblance "
            f"{wr.get('semblance_up', float('nan')):.2f}) | −0.12 (upstream) |",
            "",
            "A speed counts as measured when its semblance reaches "
            f"{wr.get('min_semblance', 0.5):g} (1: a pattern travelling unchanged). "
            + ("Both reach it." if wr.get("v_surf_coherent") and wr.get("v_up_coherent") else
               "Not reached here: at this scale the surface carries no coherent waves (the "
               "height in 1 d bins fluctuates by ~1 d from frame to frame), and the speeds "
               "above are the best of noise, not measurements."),
        ]
    sw = res.get("sweep")
    if sw:
        f = sw["fits"]
        lines += ["", f"Sweep `{sw['campaign']}` (sweeps/ssh-open-W-Q.toml: L = 24d, θ = 45°, 2 s each): "
                  f"φ∞(Q) per W in `{sw['figure']}`.", "",
                  "| W/d | Q (grains/s) | φ1 (°) | φ from the surface (°) | h (d) | h/W | τ (s) | γ (1/s) |",
                  "|---|---|---|---|---|---|---|---|"]
        for r in sorted(sw["rows"], key=lambda r: (float(r["W_d"]), float(r["Q_achieved"]))):
            lines.append(f"| {float(r['W_d']):g} | {float(r['Q_achieved']):.0f} | {float(r['phi1']):.1f} | "
                         f"{float(r['phi_surface']):.1f} | {float(r['h_d']):.2f} | {float(r['h_over_W']):.2f} | "
                         f"{float(r['tau_s']):.3f} | {float(r['gamma_per_s']):.2f} |")
        if sw["not_finished"]:
            lines.append(f"| not finished: {', '.join(sw['not_finished'])} | | | | | | | |")
        g, e = f.get("gamma_vs_h"), f.get("ssh_equation")
        if g:
            gam = [float(r["gamma_per_s"]) for r in sw["rows"]]
            hs = [float(r["h_d"]) for r in sw["rows"]]
            lines += ["", f"γ = (dγ/dh) h through the origin: dγ/dh = {g['slope_per_s_per_d']:.3f} ± "
                      f"{g['slope_err']:.3f} s⁻¹ per d over {g['n']} runs (§5.3.5: γ ∝ h, slope independent "
                      f"of W). But γ spans only {min(gam):.2f}–{max(gam):.2f} s⁻¹ while h spans "
                      f"{min(hs):.1f}–{max(hs):.1f} d: in channels this short the growth rate barely "
                      "depends on h, so this slope does not confirm the thesis's proportionality."]
        if e:
            lines += [f"SSH equation on these open runs (tan φ1 against h/W): μ_i = {e['mu_i']:.2f} ± "
                      f"{e['mu_i_err']:.2f}, μ_w = {e['mu_w']:.2f} ± {e['mu_w_err']:.2f}, r² = {e['r2']:.2f}."]
    lines += ["", f"Source: {th['source']}.", ""]
    return "\n".join(lines)


if __name__ == "__main__":
    raise SystemExit(main())
