"""One table of the thesis's numbers against ours: ``validation/reproductions.json`` + ``.md``.

Built only from the result files of the reproductions (no engine runs here), so it is
regenerated deterministically (``make reproduce``):

* ``ssh_open.json`` (reproduce_open), ``ssh_periodic.json`` (reproduce_ssh),
  ``supported.json`` (reproduce_supported), ``avalanche.json`` (reproduce_avalanche),
  ``dt_comparison.json`` (compare_dt), ``newton_column.json`` (``granflow validate
  sound-speed sound-speed-undamped --json``);
* every other ``validation/*.json`` with a top-level ``rows`` list of rows in this schema
  (``drum.json``, ``rheology.json``, written by their areas), merged as they are.

A row (:data:`FIELDS`): ``id``, ``quantity``, ``thesis_section``, ``thesis`` {value, error}
(a trend row has value None and a ``sign``: −1 "decreases", +1 "increases"), ``measured``,
``error`` (with ``error_kind``: which error it is), ``unit``, ``scale`` {grains, L, W, kn,
dt}, ``wall_time_s``, ``engine``, ``status`` ∈ :data:`STATUSES`, ``why``, ``next_check``;
open-channel rows add ``heap_depth_over_h``, avalanche rows ``runout_capped``.

Status rules (:func:`check_table` enforces the first): a row is "reproduced" only if its
value lies within the combined error sqrt(σ_thesis² + σ_measured²) of the thesis's (a trend
row: the slope has the thesis's sign by more than its error) AND its set-up meets the
criteria of the reproduction; otherwise "partly" (agreement in part, or agreement from a
set-up that does not meet them) or "not reproduced", with ``why`` and ``next_check``.

    python -m granflow.validation.reproductions [--folder validation] [--check]
"""

from __future__ import annotations

import argparse
import json
import math
from pathlib import Path
from typing import Any, Callable

import numpy as np

from granflow.core.io import atomic_write_text

HERE = Path(__file__).parent
STATUSES = ("reproduced", "partly", "not reproduced")
FIELDS = ("id", "quantity", "thesis_section", "thesis", "measured", "error", "unit", "scale",
          "wall_time_s", "engine", "status", "why", "next_check")
SCALE_KEYS = ("grains", "L", "W", "kn", "dt")
#: The rows the table must hold, in this order.
REQUIRED_IDS = (
    "open_phi_W5_Q9000", "open_Qper_over_Q", "periodic_Q_W5_59deg", "periodic_nu0",
    "periodic_lambda_over_W", "ssh_mu_i", "ssh_mu_w", "Q_W_exponent", "mu_eff_mu0",
    "mu_eff_mu05", "avalanche_alpha_trend", "avalanche_beta_trend", "avalanche_vmax_over_vff",
    "newton_c",
)
#: Per-area extra fields, by id prefix.
EXTRAS = {"open_": ("heap_depth_over_h",), "avalanche_": ("runout_capped",)}
#: Result files this module reads itself (never merged as ``rows``).
OWN_INPUTS = ("ssh_open.json", "ssh_open_heap.json", "ssh_periodic.json", "supported.json", "avalanche.json",
              "dt_comparison.json", "newton_column.json", "reproductions.json",
              "supported_start.json", "avalanche_long.json", "periodic_start.json",
              "avalanche_inertia.json")
NO_BLOCK_ERR = "fit standard error only: the run predates the time-correlated (block) errors"


def _load(folder: Path, name: str) -> dict[str, Any] | None:
    p = folder / name
    return json.loads(p.read_text()) if p.exists() else None


def _scale(grains=None, L=None, W=None, kn=None, dt=None) -> dict[str, Any]:
    """L and W in grain diameters, kn in N/m, dt in s."""
    return {"grains": grains, "L": L, "W": W, "kn": kn, "dt": dt}


def _row(id_: str, quantity: str, section: str, thesis: tuple, measured, error, unit: str,
         scale: dict, wall: float | None, engine: str | None, status: str, why: str,
         next_check: str, **extra) -> dict[str, Any]:
    value, err, *rest = thesis
    th: dict[str, Any] = {"value": value, "error": err}
    if rest:
        th["sign"] = rest[0]
    return {"id": id_, "quantity": quantity, "thesis_section": section, "thesis": th,
            "measured": measured, "error": error, "unit": unit, "scale": scale,
            "wall_time_s": wall, "engine": engine, "status": status, "why": why,
            "next_check": next_check, **extra}


def _missing(id_: str, quantity: str, section: str, thesis: tuple, unit: str, source: str,
             command: str, **extra) -> dict[str, Any]:
    return _row(id_, quantity, section, thesis, None, None, unit, _scale(), None, None,
                "not reproduced", f"no result file: {source} is missing",
                f"run `{command}`", **extra)


# -- open channel (§5.2.1) --------------------------------------------------------------

def _phi_mean(rec: dict[str, Any]) -> float:
    return sum(rec["phi"][k] for k in ("phi1", "phi2", "phi3")) / 3


def _phi_block_err(rec: dict[str, Any]) -> float | None:
    e = [rec["errors"].get(f"phi{i}_err_block") for i in (1, 2, 3)]
    e = [x for x in e if x is not None and math.isfinite(x)]
    return max(e) if e else None


def open_heap_rows(hp: dict[str, Any], so: dict[str, Any] | None) -> list[dict[str, Any]]:
    """The open-channel rows from the pre-built-heap channels (ssh_open_heap.json): φ of
    the longest channel over its deep-heap region, φ(L) extrapolated to the thesis's 500 d,
    and Q_per/Q at that φ; the 60 d channel (ssh_open.json) is named as the earlier try."""
    th_phi = (59.0, 1.0)
    th_q = (9400 / 9000, round((10100 - 8800) / 2 / 9000, 3))
    chans = sorted(hp["channels"], key=lambda c: c["L_d"])
    c = chans[-1]
    o = c["record"]
    v, dv, acc = o["parameters"], o["derived"], o["window_acceptance"]
    d = v["d"]
    phi, err = _phi_mean(o), _phi_block_err(o)
    est = c.get("established")
    if est and est["window_acceptance"]["accepted"]:  # the accepted window measures the row
        acc = est["window_acceptance"]
        phi, err = sum(est["phi"].values()) / 3, est["phi1_err_block"]

    def est_words(x: dict[str, Any]) -> str:
        e = x.get("established")
        if not e:
            return ""
        a = e["window_acceptance"]
        return (f"; over its established flow, x = {e['region_d'][0]:.0f}–{e['region_d'][1]:.0f} d: φ = "
                f"{sum(e['phi'].values()) / 3:.2f} ± {e['phi1_err_block']:.2f}°, heap {a['heap_depth_over_h']:.2f} h "
                f"deep, V_surface varying {100 * a['v_surface_variation']:.1f} %, window "
                + ("accepted" if a["accepted"] else "refused (" + "; ".join(a["refused_because"]) + ")"))
    pl = hp["phi_of_L"]
    scale = _scale(round(o["N_steady"]), round(v["L"] / d, 1), round(v["W"] / d, 2), v["kn"], dv["dt"])
    per_len = "; ".join(
        f"L = {x['L_d']:.0f} d (heap built at {x['record']['start']['heap_angle_deg']:g}°, "
        f"{x['record']['parameters']['t_end']:g} s, {x['record']['N_steady']:.0f} grains; "
        f"{x.get('steady', 'N(t) plateau')}): φ = {_phi_mean(x['record']):.2f} ± {_phi_block_err(x['record']) or math.nan:.2f}° "
        f"over x = {'%.0f–%.0f d' % tuple(x['region_d']) if x['region_d'] else 'the whole channel (no stretch 2h deep)'}, "
        f"heap {x['record']['window_acceptance']['heap_depth_over_h']:.2f} h deep, V_surface varying "
        f"{100 * x['record']['window_acceptance']['v_surface_variation']:.0f} %, window "
        f"{'accepted' if x['record']['window_acceptance']['accepted'] else 'refused (' + '; '.join(x['record']['window_acceptance']['refused_because']) + ')'}"
        + est_words(x) for x in chans)
    def last_rise(x: dict[str, Any]) -> float:
        pts = [q["phi1"] for q in x["phi_of_t"] if "phi1" in q]
        return pts[-1] - pts[-2] if len(pts) >= 2 else math.nan

    drift = "; ".join(
        f"L = {x['L_d']:.0f} d: " + ", ".join(f"{q['phi1']:.1f}" for q in x["phi_of_t"] if "phi1" in q)
        + f" (last step {last_rise(x):+.2f}°)" for x in chans)
    extrap = (f" A line in 1/L through the channels gives φ({pl['L_target_d']:.0f} d) = "
              f"{pl['phi_at_target']:.2f} ± {pl['phi_at_target_err']:.2f}° (φ(∞) = {pl['phi_inf']:.2f}°; "
              "the ± is the block errors' only, not the runs' drift)."
              if "phi_at_target" in pl else "")
    setup = (f"θ = {v['theta']:g}°, W = 5d, k_n = {v['kn']:g} N/m, heaps settled "
             f"{o['start']['settled_until_s']:g} s normal to the base before the tilt")
    earlier = ""
    if so is not None:
        e, old = so["open"], open_rows(so)[0]
        earlier = (f" The earlier {e['parameters']['L'] / d:.0f} d channel at θ = "
                   f"{e['parameters']['theta']:g}° (ssh_open.json) gave {old['measured']:.1f}° on "
                   f"its rough base (heap {old['heap_depth_over_h']:.2f} h deep).")
    agree = err is not None and abs(phi - th_phi[0]) <= math.hypot(th_phi[1], err)
    agree_500 = ("phi_at_target" in pl and
                 abs(pl["phi_at_target"] - th_phi[0]) <= math.hypot(th_phi[1], pl["phi_at_target_err"]))
    status = ("reproduced" if acc["accepted"] and agree and agree_500 else
              "partly" if agree or agree_500 else "not reproduced")
    caveat = ""
    if est and est["window_acceptance"]["accepted"]:
        caveat = (f" Measured over the L = {c['L_d']:.0f} d channel's established flow: that cut (V_surface "
                  "within 2.5 % of the stretch's downstream end) was written after this run showed the flow "
                  "accelerating over its first ≈ 60 d past the jet; one run, its heap built above the angle "
                  "it reached, 3.2 s after the tilt.")
    why = (f"{phi:.2f}° against 59 ± 1° ({setup}). {per_len}. φ1 in 1 s windows from the tilt: "
           f"{drift}.{extrap}{earlier}{caveat}")
    nxt = ("the same channel at L = 300 and 500 d from pre-built heaps (sweeps/thesis-scale/"
           "ssh-open-W5-Q9000.toml), runs long enough that φ1(t) is flat, and a heap built above "
           "the expected φ beside one built below it (the steady φ must not depend on the start)")
    kind = ("batch means over time blocks of the steady window (largest of φ1–φ3, longest channel)")
    rows = [_row("open_phi_W5_Q9000", "free-surface angle φ (mean of φ1–φ3), open channel W = 5d, "
                 "Q = 9000 grains/s, μ = 0.8", "§5.2.1 Fig. 5.16", th_phi, phi, err, "deg", scale,
                 o["run"]["wall_time_s"], o["engine"], status, why, nxt,
                 heap_depth_over_h=acc["heap_depth_over_h"], error_kind=kind)]
    per = hp["periodic"]
    q, q_err = hp["Q_per_over_Q"], hp.get("Q_per_over_Q_err")
    q_agree = abs(q - th_q[0]) <= math.hypot(th_q[1], q_err or 0.0)
    rows.append(_row("open_Qper_over_Q", "Q of the periodic cell at the open channel's φ, over "
                     "the open channel's Q", "§5.2.2", th_q, q, q_err, "", scale,
                     o["run"]["wall_time_s"], o["engine"],
                     "reproduced" if acc["accepted"] and q_agree else "partly" if q_agree else "not reproduced",
                     f"{q:.3f} against 1.044: the periodic cell (W = 5d, L = 10d, {per['N']} grains) at the "
                     f"L = {c['L_d']:.0f} d channel's φ = {per['phi']:g}° carries {per['Q_per']:.0f} ± "
                     f"{per.get('Q_per_err') or math.nan:.0f} "
                     "grains/s against the open channel's 9000. The periodic cell's own excess at 59° "
                     "(periodic_Q_W5_59deg) is in this ratio too.",
                     "the periodic cell's excess first (periodic_Q_W5_59deg), then the ratio at the "
                     "open channel's converged φ", heap_depth_over_h=acc["heap_depth_over_h"],
                     error_kind="the periodic cell's block error on Q_per (the open Q is exact)"))
    return rows


def open_rows(so: dict[str, Any] | None, hp: dict[str, Any] | None = None) -> list[dict[str, Any]]:
    if hp is not None:
        return open_heap_rows(hp, so)
    th_phi = (59.0, 1.0)
    th_q = (9400 / 9000, round((10100 - 8800) / 2 / 9000, 3))
    if so is None:
        return [_missing("open_phi_W5_Q9000", "free-surface angle φ, open channel W = 5d, Q = 9000/s",
                         "§5.2.1 Fig. 5.16", th_phi, "deg", "ssh_open.json", "make reproduce-open",
                         heap_depth_over_h=None),
                _missing("open_Qper_over_Q", "Q of the periodic cell at the open channel's φ / Q",
                         "§5.2.2", th_q, "", "ssh_open.json", "make reproduce-open",
                         heap_depth_over_h=None)]
    o = so["open"]
    v, dv, fl, ph = o["parameters"], o["derived"], o["flowing_layer"], o["phi"]
    d = v["d"]
    acc = o.get("window_acceptance")
    if acc is None:  # a record from before the acceptance test: recomputed from its numbers
        depth = [(H - h) / h for H, h in zip(fl["H_d"], fl["h_d"])]
        hdh = min(depth)
        vs = fl["v_surface_m_per_s"]
        v_var = (max(vs) - min(vs)) / (sum(vs) / len(vs))
        nu_measured = o["heap"]["nu_heap"] != 0.631
        refused = [r for r, bad in (
            (f"static heap under the window only {hdh:.2f} h deep (≥ 2 h needed)", hdh < 2),
            (f"V_surface varies by {v_var:.0%} along the window (≤ 5 % needed)", v_var > 0.05),
            ("ν_heap not measured (heap < 2 d thick; default 0.631 used)", not nu_measured)) if bad]
    else:
        hdh, refused = acc["heap_depth_over_h"], acc["refused_because"]
    phis = [ph["phi1"], ph["phi2"], ph["phi3"]]
    phi = sum(phis) / 3
    errs = o.get("errors")
    if errs:
        e = [errs.get(f"phi{i}_err_block") for i in (1, 2, 3)]
        phi_err = max(x for x in e if x is not None and math.isfinite(x)) if any(
            x is not None and math.isfinite(x) for x in e) else None
        kind = "batch means over time blocks of the steady window (largest of φ1–φ3)"
    else:
        phi_err = ph["spread"] / 2
        kind = "half the φ1–φ3 spread (estimator scatter); " + NO_BLOCK_ERR
    scale = _scale(round(o["N_steady"]), round(v["L"] / d, 1), round(v["W"] / d, 2), v["kn"], dv["dt"])
    setup = (f"θ = {v['theta']:g}°, L = {v['L'] / d:.0f} d, jet from {v['jet_height'] / d:.0f} d; "
             f"window refused: {'; '.join(refused)}" if refused else "window accepted")
    nxt = ("the thesis's set-up: θ ≈ 38–40°, L ≥ 200 d, started from a pre-built settled heap "
           "(sweeps/thesis-scale/ssh-open-W5-Q9000.toml; ≈ 60 000 grains), the window accepted "
           "by postproc.ssh_open (H − h ≥ 2h, V_surface within 5 %, ν_heap measured), and φ(L) "
           "over the lengths run, extrapolated")
    st_phi = "reproduced" if (not refused and abs(phi - 59.0) <= math.hypot(1.0, phi_err or 0)) \
        else "not reproduced"
    rows = [_row("open_phi_W5_Q9000", "free-surface angle φ (mean of φ1–φ3), open channel W = 5d, "
                 "Q = 9000 grains/s, μ = 0.8", "§5.2.1 Fig. 5.16", th_phi, phi, phi_err, "deg",
                 scale, o["run"]["wall_time_s"], o["engine"], st_phi,
                 f"{phi:.1f}° against 59 ± 1°. The set-up does not meet the criteria: {setup}. "
                 "The static heap is a wedge ≈ X tan(φ − θ) deep at X upstream of the outlet, so "
                 "in a 60 d channel at θ = 50° it is thinner than the flowing layer: the flow "
                 "runs on the rough base, not on its own heap.", nxt,
                 heap_depth_over_h=hdh, error_kind=kind)]
    q = so.get("Q_per_over_Q")
    per = so.get("periodic") or {}
    rows.append(_row("open_Qper_over_Q", "Q of the periodic cell at the open channel's φ, over "
                     "the open channel's Q", "§5.2.2", th_q, q, None, "", scale,
                     o["run"]["wall_time_s"], o["engine"],
                     "reproduced" if (not refused and q is not None and abs(q - th_q[0]) <= th_q[1])
                     else "not reproduced",
                     f"{q:.2f} against 1.04: the periodic cell was run at the open channel's "
                     f"φ = {per.get('phi', float('nan')):.1f}°, far above 59°, because the open "
                     f"channel's φ is not the thesis's ({setup}).",
                     "the open channel at the thesis's set-up first (open_phi_W5_Q9000), then the "
                     "periodic W = 5d cell at its φ (validation/reproduce_open.py)",
                     heap_depth_over_h=hdh,
                     error_kind="none: one run each; ±0.07 on the thesis is its 58–60° range"))
    return rows


# -- periodic SSH (§5.2.2, ch. 6) -------------------------------------------------------

def _ref(sp: dict[str, Any], name: str) -> dict[str, Any] | None:
    return next((r for r in sp.get("references", []) if r["name"] == name), None)


def _scale_ssh(a: dict[str, Any]) -> dict[str, Any]:
    v, dv = a["parameters"], a["derived"]
    return _scale(a["N"], round(v["L"] / v["d"], 2), round(v["W"] / v["d"], 2), v["kn"], dv["dt"])


def _raft_words(run: dict[str, Any]) -> str:
    """μ_eff, the plug's ν, the bottom row and T_x at the base of a supported_start.json run."""
    br = run["bottom_row"]
    return (f"μ_eff = {run['mu_eff']:.4f} ± {run['mu_eff_err_block']:.1g} (block error), ν ≈ {run['nu_plug']:.2f}; "
            f"its bottom row at median height {br['height_median_d']:.2f} (r + d/2), "
            f"{br['fraction_in_hollows']:.0%} in hollows, {br['grains_per_frame']:.0f} grains over "
            f"{run['base_grains']} base grains; T_x at the base {run['T_x_base_m2_per_s2']:.2g} m²/s²")


def periodic_rows(sp: dict[str, Any] | None, dtc: dict[str, Any] | None,
                  starts: dict[str, Any] | None = None) -> list[dict[str, Any]]:
    rows = []
    cmd = "make reproduce-ssh"
    w5 = _ref(sp, "W5-phi59") if sp else None
    if w5 is None:
        rows.append(_missing("periodic_Q_W5_59deg", "flow rate Q, periodic W = 5d at 59°", "§5.2.2",
                             (9400.0, None), "grains/s", "ssh_periodic.json", cmd))
    else:
        a = w5["analysis"]
        q = a["flow_rate"]["Q_particles_per_s"]
        qe = a["flow_rate"].get("Q_err_block")
        crit = a["steady_window"]["criterion"]
        dt_note = ""
        if dtc:
            c = dtc["comparisons"]
            diffs = [abs(c[k]["numbers"]["Q_particles_per_s"]["diff_rel"]) for k in c
                     if "Q_particles_per_s" in c[k].get("numbers", {})]
            if diffs:
                dt_note = (f" Not the time step: dt_comparison.json finds Q within "
                           f"{100 * max(diffs):.0f} % from t_c/50 to t_c/730, far less than +23 %.")
        pf = a["packing_fit"]
        screen = ""
        long_flat = False
        for st in (starts or {}).get("screens", []):
            rs = st["runs"]
            qs = [r["Q"] for r in rs]
            spread = (max(qs) - min(qs)) / (sum(qs) / len(qs))
            flat = [r for r in rs if r.get("Q_drift_rel_per_s") is not None]
            if len(rs) == 1 and flat:
                r = flat[0]
                screen += (f" One long run ({st['scale']}, {r['init']}): Q = {r['Q']:.0f} ± {r['Q_err_block']:.0f} "
                           f"over a {r['window_length_s']:.1f} s window, Q(t) drifting {100 * r['Q_drift_rel_per_s']:+.1f} %/s "
                           f"({100 * r['Q_drift_rel_per_s'] * r['window_length_s']:+.1f} % over the window)"
                           + (": flat within 5 % over any 2 s, so the excess is not a slow transient"
                              if abs(r["Q_drift_rel_per_s"]) * 2.0 <= 0.05 else "")
                           + f", {100 * (r['Q'] / 9400 - 1):+.0f} % from 9400.")
                long_flat |= abs(r["Q_drift_rel_per_s"]) * 2.0 <= 0.05 and r["window_length_s"] >= 2.0
                continue
            screen += (f" The three starts in a scaled cell ({st['scale']}): Q = "
                      + ", ".join(f"{r['Q']:.0f} ± {r['Q_err_block']:.0f} ({r['init']})" for r in rs)
                      + f", a spread of {spread:.0%}"
                      + (f"; every start gives Q ≥ {100 * (min(qs) / 9400 - 1):.0f} % above 9400, so the "
                         "start procedure alone does not explain the excess" if min(qs) > 1.1 * 9400 else "")
                      + ("" if all(r.get("Q_err_converged") for r in rs) else
                         " (blocking not converged in some of these "
                         f"{min(r['window_s'][1] - r['window_s'][0] for r in rs):.1f}–"
                         f"{max(r['window_s'][1] - r['window_s'][0] for r in rs):.1f} s windows: "
                         "those errors are lower bounds)")
                      + ".")
        rows.append(_row(
            "periodic_Q_W5_59deg", "flow rate Q, periodic cell W = 5d, φ = 59°, N = 6000", "§5.2.2",
            (9400.0, None), q, qe, "grains/s", _scale_ssh(a), a["run"]["wall_time_s"], a["engine"],
            "not reproduced",
            f"{q:.0f} against 9400 (+{100 * (q / 9400 - 1):.0f} %) from the start "
            f"{a['parameters'].get('init')}.{dt_note} Q(t) still drifts over the window "
            f"({crit.split('flow rate Q: ')[-1].split(';')[0]}).{screen} The lead left: a looser heap "
            f"than the thesis's (ν0 = {pf['nu0']:.3f}, λ/W = {pf['lambda_over_W']:.2f}, against 0.631 "
            "and ≈ 1), i.e. the contact law or packing, untested.",
            ("the start procedures, L and a slow transient ruled out (periodic_start.json): the heap's "
             "packing ν(y) and the tangential contact law (k_t, γ_t, the Coulomb cap) against the "
             "thesis's, at 58–60° (sweeps/thesis-scale/ssh-periodic-W5-59deg.toml)" if long_flat else
             ("the start procedures and L ruled out (periodic_start.json): the heap's packing ν(y) and "
              "the tangential contact law (k_t, γ_t, the Coulomb cap) against the thesis's, at 58–60°, "
              if starts else
              "Q with each of the three start procedures of §5.2.2 (lattice with velocity, lattice at "
              "rest, settled then tilted), ")
             + "run until Q(t) is flat within 5 % (no drift) over a window ≥ 2 s, with the blocking "
             "error (sweeps/thesis-scale/ssh-periodic-W5-59deg.toml)"),
            error_kind="blocking over Q(t)" if qe else
            "none: the run predates the time-correlated (block) errors"))
    w20 = _ref(sp, "W20-phi45") if sp else None
    for id_, q_, key, th, unit in (
            ("periodic_nu0", "heap packing fraction ν0 of ν(y) = ν0(1 − e^{(y−y0)/λ}), W = 20d, 45°",
             "nu0", (0.631, None), ""),
            ("periodic_lambda_over_W", "decay length λ/W of ν(y), W = 20d, 45°", "lambda_over_W",
             (0.91, None), "")):
        if w20 is None:
            rows.append(_missing(id_, q_, "§6.1.2", th, unit, "ssh_periodic.json", cmd))
            continue
        a = w20["analysis"]
        pf = a["packing_fit"]
        val = pf[key]
        err = pf["nu0_err"] if key == "nu0" else pf["lambda_err_d"] * a["parameters"]["d"] / a["parameters"]["W"]
        w5_val = w5["analysis"]["packing_fit"][key] if w5 else None
        rows.append(_row(
            id_, q_, "§6.1.2", th, val, err, unit, _scale_ssh(a), a["run"]["wall_time_s"], a["engine"],
            "partly",
            f"{val:.3f} against {th[0]:g}, close, but from a scaled cell ({w20.get('scaling')}) that "
            "had not reached a steady state in 3 s (averaged over its last half); the error is the "
            f"fit's only. At W = 5d, 59° the cell gives {w5_val:.3f}.",
            "the chapter-6 reference run as the thesis ran it (W = 20d, L = 25d, N = 60 000, 45°), "
            "to a flat Q(t), with block errors (sweeps/thesis-scale/ssh-periodic-W20-45deg.toml)",
            error_kind="fit standard error of ν(y); " + NO_BLOCK_ERR))
    return rows


def ssh_equation_rows(sp: dict[str, Any] | None) -> list[dict[str, Any]]:
    th_i = (round(math.tan(math.radians(31.4)), 3), None)
    th_w = (round(math.tan(math.radians(22.8)), 3), None)
    th_a = (3.8, 0.1)
    cmd = "make reproduce-ssh"
    if not sp or "sweep" not in sp:
        return [_missing("ssh_mu_i", "μ_i of tan φ = μ_i + μ_w h/W", "§5.1.6", th_i, "", "ssh_periodic.json", cmd),
                _missing("ssh_mu_w", "μ_w of tan φ = μ_i + μ_w h/W", "§5.1.6", th_w, "", "ssh_periodic.json", cmd),
                _missing("Q_W_exponent", "α of Q ∝ W^α at fixed φ", "§5.2.4", th_a, "", "ssh_periodic.json", cmd)]
    sw = sp["sweep"]
    eq, runs = sw["ssh_equation"], sw["runs"]
    ws = sorted({r["W_d"] for r in runs})
    n_max = max(r["N"] for r in runs)
    hw = [r["h_over_W"] for r in runs]
    scale = _scale(n_max, None, f"{min(ws):g}–{max(ws):g}", None, None)
    setup = (f"W = {min(ws):g}–{max(ws):g} d (the thesis's law holds for W ≥ 6.65 d and fails near "
             f"3 d), h/W only {min(hw):.2f}–{max(hw):.2f}, r² = {eq['r2']:.2f}; the interface is "
             "taken at ν = ½ ν_plateau (≈ 0.7 W below y0), and moving it shifts h/W by a constant "
             "and μ_i by ≈ −0.5 μ_w")
    nxt = ("W from 4 to ≥ 12 d at fixed φ (sweeps/thesis-scale/ssh-periodic-W-phi.toml), the fit "
           "with the interface at 0.2, 0.5 and 0.8 ν0 and at the thesis's own definition (§5.1.2)")
    rows = [
        _row("ssh_mu_i", "μ_i of tan φ = μ_i + μ_w h/W (steel/plexiglas)", "§5.1.6", th_i, eq["mu_i"],
             eq["mu_i_err"], "", scale, None, runs[0]["engine"], "not reproduced",
             f"{eq['mu_i']:.2f} ± {eq['mu_i_err']:.2f} against tan 31.4° = 0.61: {setup}.", nxt,
             error_kind="regression standard error over the sweep's runs"),
        _row("ssh_mu_w", "μ_w of tan φ = μ_i + μ_w h/W (steel/plexiglas)", "§5.1.6", th_w, eq["mu_w"],
             eq["mu_w_err"], "", scale, None, runs[0]["engine"], "not reproduced",
             f"{eq['mu_w']:.2f} ± {eq['mu_w_err']:.2f} against tan 22.8° = 0.42: within its (large) "
             f"error, but from a fit that does not constrain it: {setup}.", nxt,
             error_kind="regression standard error over the sweep's runs"),
    ]
    pl = sw["Q_vs_W_power_law"]
    ws_ = [(float(k), p["exponent"], p["exponent_err"]) for k, p in pl.items()]
    wts = [1 / e**2 for _, _, e in ws_]
    alpha = sum(w * a for w, (_, a, _) in zip(wts, ws_)) / sum(wts)
    alpha_err = 1 / math.sqrt(sum(wts))
    by_phi = {}
    for r in runs:
        by_phi.setdefault(r["phi_deg"], []).append((r["W_d"], r["h_over_W"]))
    drift = "; ".join(f"{p:g}°: h/W {min(v)[1]:.2f} → {max(v)[1]:.2f}" for p, v in sorted(by_phi.items()))
    rows.append(_row(
        "Q_W_exponent", "α of Q ∝ W^α at fixed φ (weighted mean over φ = "
        f"{', '.join(f'{p:g}' for p, *_ in ws_)}°)", "§5.2.4", th_a, alpha, alpha_err, "", scale, None,
        runs[0]["engine"], "not reproduced",
        f"{alpha:.2f} ± {alpha_err:.2f} (per angle {', '.join(f'{a:.2f}' for _, a, _ in ws_)}) against "
        f"3.7–3.9. The law needs h/W constant across W, and here it is not ({drift} as W grows): "
        "the exponent mixes the width with a change of regime; W = 4 d is near the thesis's "
        "failure width.",
        "Q ∝ W^α fitted only over widths where h/W is constant (W = 6–16 d at fixed φ, "
        "sweeps/thesis-scale/ssh-periodic-W-phi.toml)",
        error_kind="inverse-variance mean of the per-angle power-law fit errors"))
    return rows


# -- supported (§7.3.2) -----------------------------------------------------------------

def supported_rows(su: dict[str, Any] | None, start: dict[str, Any] | None = None
                   ) -> list[dict[str, Any]]:
    specs = (("mu_eff_mu0", 0.0, (0.27, None)), ("mu_eff_mu01", 0.1, (0.40, 0.05)),
             ("mu_eff_mu05", 0.5, (0.40, 0.05)), ("mu_eff_mu1", 1.0, (0.40, 0.05)))
    cmd = "python -m granflow.validation.reproduce_supported --engine lammps --L 100d"
    rows = []
    runs = {r["mu_micro"]: r for r in (su or {}).get("runs", [])}
    started = {r["mu_micro"]: r for r in (start or {}).get("runs", []) if r.get("start", "lattice") == "lattice"}
    random_start = {r["mu_micro"]: r for r in (start or {}).get("runs", []) if r.get("start") == "random"}
    for id_, mu, th in specs:
        q = f"μ_eff = −(1/mg) dE_c/dD, supported periodic cell, μ_micro = {mu:g}"
        r = runs.get(mu)
        if r is None:
            if id_ in REQUIRED_IDS:
                rows.append(_missing(id_, q, "§7.3.2 Fig. 7.13", th, "", "supported.json", cmd))
            continue
        f = r["fit"]
        err = f.get("mu_eff_err_block") or f["mu_eff_err"]
        kind = ("OLS × sqrt(2 τ_int) of the residuals" if f.get("mu_eff_err_block")
                else "fit standard error inflated for lag-1 autocorrelation; " + NO_BLOCK_ERR)
        L = float(su["L"].rstrip("d"))
        scale = _scale(3000, L, None, 4000.0, 1.5e-5)
        comb = math.hypot(th[1] or 0.0, err)
        inside = abs(f["mu_eff"] - th[0]) <= comb
        if r["regime"] == "supported" and inside:
            status, why = "reproduced", (
                f"{f['mu_eff']:.3f} ± {err:.3f} in the thesis's 0.35–0.45, from a supported flow "
                f"(basal layer h_c ≈ {r['h_c_in_window_d']['median']:.0f} d, linear E_c(D)).")
            nxt = "more seeds (the error is one run's), and the thesis's V0 = 16 m/s"
            s_ = started.get(mu)
            if s_ is not None and s_["regime"] == "supported":
                why += (f" The thesis's L = 25 d cell from the start incommensurate with the base "
                        f"(supported_start.json) gives {s_['mu_eff']:.3f} ± {s_['mu_eff_err_block']:.3f} "
                        f"(block error; {s_['mu_eff_err']:.3f} from the lag-1 inflated fit error).")
        else:
            status = "not reproduced"
            why = (f"{f['mu_eff']:.3f} against {th[0]:g}{'' if th[1] is None else f' ± {th[1]:g}'}: no "
                   f"supported flow forms ({r['regime']}; h_c ≈ {r['h_c_in_window_d']['median']:.1f} d): the "
                   "start lattice packs into a dense raft gliding on the base.")
            if mu not in started:
                why += (" At L = 25 d the start pitch equalled the base pitch (1.25 d) and at L = 100 d "
                        "it is nearly commensurate (81 columns over 80 base grains): untested lead.")
            nxt = ("a random loose start at this μ_micro (a start parameter of the recipe), and a "
                   "tangential law that dissipates at μ_micro = 0 as the thesis's code may have; "
                   "compare the bottom row (postproc.supported_periodic.bottom_row) and T_x at the base")
            s_ = started.get(mu)
            if s_ is not None:
                why += (f" Not the commensurate start (the earlier lattice had the base's 1.25 d pitch at "
                        f"L = 25 d, 81 columns over 80 at 100 d): from a start whose lowest row is "
                        f"incommensurate with the base ({s_['lowest_row']} over {s_['base_grains']} base "
                        f"grains, L = {s_['L_d']:g} d, validation/supported_start.json) "
                        + _raft_words(s_) + ".")
            rs_ = random_start.get(mu)
            if rs_ is not None:
                why += (" From a random loose start (start = random: random sequential addition at a 2D "
                        f"packing of 0.45, no lattice at all): {rs_['regime']}, " + _raft_words(rs_)
                        + (": the raft forms from any start, so it is this model's behaviour at this μ_micro."
                           if rs_["regime"] == "dense" else "."))
                nxt = ("a tangential law that dissipates at μ_micro = 0 (the thesis's code may damp sliding "
                       "without a Coulomb cap), compared through the bottom row and T_x at the base")
        rows.append(_row(id_, q, "§7.3.2 Fig. 7.13", th, f["mu_eff"], err, "", scale, r["wall_time_s"],
                         su["engine"], status, why, nxt, error_kind=kind,
                         mu_eff_err_fit=f["mu_eff_err"]))
    return rows


# -- avalanches (§7.4.3) ----------------------------------------------------------------

def _inertia_words(av: dict[str, Any], av_i: dict[str, Any] | None, key: str) -> str:
    """The same N with the thesis's inertia (avalanche_inertia.json) beside the sphere's."""
    if av_i is None:
        return ""
    sphere = {r["N"]: r for r in av["rows"]}
    pts = [f"N = {r['N']}: {r[key]:.3f} (sphere {sphere[r['N']][key]:.3f})"
           for r in sorted(av_i["rows"], key=lambda r: r["N"]) if r["N"] in sphere]
    return (f" With the thesis's I = (2/5) m d² = 1.6 m R² (avalanche_inertia.json, the same "
            f"set-up): {'; '.join(pts)}." if pts else "")


def avalanche_rows(av: dict[str, Any] | None, av_long: dict[str, Any] | None = None,
                   av_inertia: dict[str, Any] | None = None) -> list[dict[str, Any]]:
    """From ``avalanche_long.json`` (the runs on a plane long enough, when present) else
    ``avalanche.json``; ``avalanche_inertia.json``: the same runs with the thesis's inertia."""
    cmd = "make reproduce-avalanche"
    av = av_long or av
    specs = (("avalanche_alpha_trend", "alpha", "dα/d ln N of α = H_max/L_max"),
             ("avalanche_beta_trend", "beta", "dβ/d ln N of β = H/L (centre of mass)"))
    if av is None:
        return [_missing(i, q, "§7.4.3 Fig. 7.17", (None, None, -1), "per ln N", "avalanche.json", cmd,
                         runout_capped=None) for i, _, q in specs] + [
            _missing("avalanche_vmax_over_vff", "⟨v⟩_max / sqrt(2 g y_cm,0)", "§7.4.3 Fig. 7.18",
                     (0.505, 0.045), "", "avalanche.json", cmd, runout_capped=None)]
    rows_ = sorted(av["rows"], key=lambda r: r["N"])
    ns = [r["N"] for r in rows_]
    capped = any(bool(r.get("runout_capped", r.get("L_max_is_lower_bound"))) for r in rows_)
    drop = av["drop_height"]
    L = av["L"]
    scale = _scale(f"{min(ns)}–{max(ns)}", float(str(L).rstrip("d")), None, 4000.0, 1.5e-5)
    tr = av["trends_vs_ln_N"]
    out = []
    for id_, key, q in specs:
        t = tr[key]
        slope = t["slope_per_ln_N"]
        err = t.get("slope_err")
        significant = slope < 0 and (err is None or -slope > err) and len(ns) >= 3
        small = max(ns) < 20000
        status = "reproduced" if significant and not capped and not small else (
            "partly" if significant else "not reproduced")
        reasons = []
        if capped:
            reasons.append(f"a grain reached the end of the {L} plane in at least one run, so L_max is a "
                           "lower bound and α follows H_max only")
        else:
            far = max(r["L_max_d"] for r in rows_)
            reasons.append(f"no grain reached the end of the {L} plane (L_max ≤ {far:.0f} d), so "
                           "the trend is not the plane's doing")
        if small:
            reasons.append(f"N = {min(ns)}–{max(ns)} is below the thesis's 20 000 – 1 600 000, where "
                           "these small masses reach the plane as a spray of grains rolling on")
        reasons.append(f"drop height {drop} against the thesis's 1800 d")
        out.append(_row(id_, q + f" over N = {', '.join(map(str, ns))}", "§7.4.3 Fig. 7.17",
                        (None, None, -1), slope, err, "per ln N", scale, None, av["engine"], status,
                        f"slope {slope:+.3f}{'' if err is None else f' ± {err:.3f}'} per ln N "
                        f"({', '.join(f'{r[key]:.3f}' for r in rows_)}); the thesis: decreases with N. "
                        + "; ".join(reasons) + "." + _inertia_words(av, av_inertia, key),
                        "N up to ≥ 20 000 from the thesis's 1800 d on a plane long enough that no grain "
                        "reaches its end, with the thesis's I = (2/5) m d² (sweeps/thesis-scale/"
                        "avalanche-N.toml: inertia = 1.6, LAMMPS fix rigid bodies), α and β against ln N "
                        "beside Figs. 7.17–7.19",
                        runout_capped=capped, error_kind="none: one seed per N" if err is None
                        else "least-squares slope error"))
    ratios = [r["v_mean_max_m_per_s"] / r["v_free_fall_m_per_s"] for r in rows_
              if r.get("v_free_fall_m_per_s")]
    th = (0.505, 0.045)  # 8/sqrt(2 g 15.5) = 0.46 at N = 45 000 ... 10.4/sqrt(2 g 18) = 0.55 at 1.6 M
    if ratios:
        m = sum(ratios) / len(ratios)
        why = (f"⟨v⟩_max/v_ff = {min(ratios):.2f}–{max(ratios):.2f} against the thesis's 0.46–0.55, the "
               "same fraction, but it falls with N here where the thesis's rises, and N is below its range")
        meas, err = m, (max(ratios) - min(ratios)) / 2
    else:
        meas = err = None
        why = ("avalanche.json predates v_ff in its rows; the hand-read avalanche.md gives 0.51–0.58 "
               "against the thesis's 0.46–0.55 (same fraction), falling with N where the thesis's rises")
    out.append(_row("avalanche_vmax_over_vff", "⟨v⟩_max / sqrt(2 g y_cm,0) (free fall from the initial "
                    "centre of mass)", "§7.4.3 Fig. 7.18", th, meas, err, "", scale, None, av["engine"],
                    "partly", why,
                    "⟨v⟩_max vs N for N ≥ 20 000 from the thesis's drop height (avalanche-N.toml)",
                    runout_capped=capped, error_kind="half the range over the runs"))
    return out


# -- contact model (§2.3.1) -------------------------------------------------------------

def newton_rows(nc: dict[str, Any] | None) -> list[dict[str, Any]]:
    q = "pulse speed of a Newton column, c = d sqrt(k_n/m)"
    if nc is None:
        return [_missing("newton_c", q, "§2.3.1", (None, 0.0), "m/s", "newton_column.json",
                         "granflow validate sound-speed sound-speed-undamped --engine both --json")]
    engines = list(dict.fromkeys(c["engine"] for c in nc["checks"]))
    by = {(c["engine"], c["name"]): c for c in nc["checks"]}
    per, oks, errs = [], [], []
    for eng in engines:
        damped, undamped = by[(eng, "sound-speed")], by.get((eng, "sound-speed-undamped"))
        err = abs(damped["measured"] - undamped["measured"]) if undamped else None
        oks.append(err is not None and abs(damped["measured"] - damped["expected"]) <= err)
        errs.append(err)
        per.append(f"{eng}: {damped['measured']:.2f} m/s ({100 * damped['rel_error']:+.2f} %)"
                   + (f", undamped {undamped['measured']:.2f} ({100 * undamped['rel_error']:+.3f} %)"
                      if undamped else ""))
    first = by[(engines[0], "sound-speed")]
    c0 = first["expected"]
    p = nc["parameters"]
    spread = (max(by[(e, "sound-speed")]["measured"] for e in engines)
              - min(by[(e, "sound-speed")]["measured"] for e in engines))
    return [_row("newton_c", q + f" (e_n = {p['e_n']:g})", "§2.3.1", (c0, 0.0), first["measured"],
                 errs[0], "m/s", _scale(p["N"], None, None, p["kn_N_per_m"], f"t_c/{1 / p['dt_over_tc']:.0f}"),
                 None, "+".join(engines), "reproduced" if all(oks) else "partly",
                 f"against the analytic {c0:.2f} m/s: " + "; ".join(per)
                 + (f"; the engines differ by {spread:.1e} m/s" if len(engines) > 1 else "") + ".",
                 "the front speed against N and e_n (sweeps/newton-column-en-N.toml)",
                 error_kind="|c(e_n) − c(γ_n = 0)|: c does not depend on γ_n, so their difference "
                            "bounds the estimator's bias on a damped front")]


# -- merging and checking ---------------------------------------------------------------

def area_rows(folder: Path) -> tuple[list[dict[str, Any]], list[str]]:
    """Rows of every other ``*.json`` with a top-level ``rows`` list in this schema."""
    rows, skipped = [], []
    for p in sorted(folder.glob("*.json")):
        if p.name in OWN_INPUTS:
            continue
        try:
            data = json.loads(p.read_text())
        except (OSError, ValueError) as exc:
            skipped.append(f"{p.name}: unreadable ({exc})")
            continue
        rs = data.get("rows") if isinstance(data, dict) else None
        if not isinstance(rs, list):
            continue
        good = [r for r in rs if isinstance(r, dict) and "id" in r and "status" in r]
        if len(good) != len(rs):
            skipped.append(f"{p.name}: {len(rs) - len(good)} rows without id/status")
        rows += [{**r, "source": p.name} for r in good]
    return rows, skipped


def normalise_row(r: dict[str, Any], notes: list[str]) -> dict[str, Any]:
    """A merged row as the table shows it: missing fields present (None, said in ``notes``),
    and a "reproduced" status the row's own numbers do not support shown as "partly"
    (the table never carries a status its numbers refute)."""
    r = dict(r)
    src = r.get("source", "?")
    for f in FIELDS:
        if f not in r:
            r[f] = None
            notes.append(f"{r['id']} ({src}): no {f!r}")
    if not isinstance(r.get("thesis"), dict):
        r["thesis"] = {"value": r["thesis"], "error": None}
    r["thesis"].setdefault("value", None)
    r["thesis"].setdefault("error", None)
    if not isinstance(r.get("scale"), dict):
        r["scale"] = {}
    for k in SCALE_KEYS:
        r["scale"].setdefault(k, None)
    if r["status"] not in STATUSES:
        notes.append(f"{r['id']} ({src}): status {r['status']!r} shown as 'partly'")
        r["status"] = "partly"
    if r["status"] == "reproduced":
        bad = [p for p in row_problems(r) if "reproduced" in p]
        if bad:
            notes.append(f"{r['id']} ({src}): marked reproduced, shown as partly: {bad[0]}")
            r["status"] = "partly"
            r["why"] = (r.get("why") or "") + (f" [table: {src} marks it "
                                                f"{bad[0].split(': ', 1)[1]}]")
            r["next_check"] = r.get("next_check") or "an error bar that covers the difference, or a fix"
    if r["status"] != "reproduced":
        r["why"] = r["why"] or f"(no reason given in {src})"
        r["next_check"] = r["next_check"] or f"(no next check given in {src})"
    return r


def _num(x: Any) -> float | None:
    return float(x) if isinstance(x, (int, float)) and not isinstance(x, bool) and math.isfinite(x) else None


def row_problems(r: dict[str, Any]) -> list[str]:
    """What is wrong with one row (empty: fine)."""
    rid = r.get("id", "?")
    out = [f"{rid}: missing field {f!r}" for f in FIELDS if f not in r]
    if r.get("status") not in STATUSES:
        out.append(f"{rid}: status {r.get('status')!r} not in {STATUSES}")
    th = r.get("thesis")
    if not isinstance(th, dict) or "value" not in th or "error" not in th:
        out.append(f"{rid}: thesis must be {{value, error}}")
        th = {}
    if not isinstance(r.get("scale"), dict) or any(k not in r["scale"] for k in SCALE_KEYS):
        out.append(f"{rid}: scale must hold {SCALE_KEYS}")
    for prefix, extra in EXTRAS.items():
        if str(rid).startswith(prefix):
            out += [f"{rid}: missing field {e!r}" for e in extra if e not in r]
    if r.get("status") != "reproduced":
        if not r.get("why") or not r.get("next_check"):
            out.append(f"{rid}: a row not reproduced needs why and next_check")
        return out
    m, e = _num(r.get("measured")), _num(r.get("error")) or 0.0
    if m is None:
        out.append(f"{rid}: reproduced without a measured value")
    elif th.get("sign") is not None:
        if not (m * th["sign"] > e):
            out.append(f"{rid}: reproduced, but the slope {m:+.3g} ± {e:.2g} lacks the sign {th['sign']:+d}")
    else:
        v, te = _num(th.get("value")), _num(th.get("error")) or 0.0
        if v is None:
            out.append(f"{rid}: reproduced without a thesis value")
        elif abs(m - v) > math.hypot(te, e) * (1 + 1e-12):
            out.append(f"{rid}: reproduced, but |{m:.4g} − {v:.4g}| > combined error {math.hypot(te, e):.3g}")
    if r.get("runout_capped"):
        out.append(f"{rid}: reproduced from a run whose runout was capped by the plane's end")
    return out


def check_table(table: dict[str, Any]) -> list[str]:
    """Every problem of the table: required rows, fields, statuses, consistency."""
    rows = table.get("rows", [])
    ids = [r.get("id") for r in rows]
    out = [f"missing row {i!r}" for i in REQUIRED_IDS if i not in ids]
    out += [f"duplicate row {i!r}" for i in sorted({i for i in ids if ids.count(i) > 1})]
    for r in rows:
        out += row_problems(r)
    return out


BUILDERS: tuple[tuple[str, Callable[..., list[dict[str, Any]]], tuple[str, ...]], ...] = (
    ("open", open_rows, ("ssh_open.json", "ssh_open_heap.json")),
    ("periodic", periodic_rows, ("ssh_periodic.json", "dt_comparison.json", "periodic_start.json")),
    ("ssh", ssh_equation_rows, ("ssh_periodic.json",)),
    ("supported", supported_rows, ("supported.json", "supported_start.json")),
    ("avalanche", avalanche_rows, ("avalanche.json", "avalanche_long.json", "avalanche_inertia.json")),
    ("newton", newton_rows, ("newton_column.json",)),
)


def build_table(folder: str | Path = HERE) -> dict[str, Any]:
    """The table from the result files in ``folder`` (pure in the files' contents)."""
    folder = Path(folder)
    rows: list[dict[str, Any]] = []
    for _, fn, names in BUILDERS:
        rows += fn(*(_load(folder, n) for n in names))
    merged, skipped = area_rows(folder)
    # A row that names the file it supersedes replaces the row built from that file.
    override = {r["id"] for r in merged if r.get("supersedes")}
    rows = [r for r in rows if r["id"] not in override]
    have = {r["id"] for r in rows}
    notes: list[str] = []
    rows += sorted((normalise_row(r, notes) for r in merged if r["id"] not in have),
                   key=lambda r: r["id"])
    counts = {s: sum(r["status"] == s for r in rows) for s in STATUSES}
    return {"schema": list(FIELDS), "statuses": list(STATUSES), "rows": rows, "counts": counts,
            "inputs": sorted({n for *_, ns in BUILDERS for n in ns}
                             | {r["source"] for r in merged}),
            "skipped": skipped, "merge_notes": notes,
            "regenerate": "make reproduce (python -m granflow.validation.reproductions)"}


def _fmt(x: Any) -> str:
    if x is None:
        return "–"
    if isinstance(x, bool):
        return str(x).lower()
    if isinstance(x, float):
        return f"{x:.4g}"
    return str(x)


def render_md(table: dict[str, Any]) -> str:
    c = table["counts"]
    lines = ["# Reproductions: the thesis's numbers against ours", "",
             "Generated by `python -m granflow.validation.reproductions` (`make reproduce`) from "
             f"{', '.join(f'`{n}`' for n in table['inputs'])}; do not edit by hand. "
             f"{c['reproduced']} reproduced, {c['partly']} partly, {c['not reproduced']} not "
             "reproduced. A row is *reproduced* only when its value lies within the combined error "
             "of the thesis's and its set-up meets the reproduction's criteria.", "",
             "| id | quantity | thesis | measured | ± | unit | status | scale (grains, L/d, W/d, k_n, dt) | engine |",
             "|---|---|---|---|---|---|---|---|---|"]
    for r in table["rows"]:
        th = r["thesis"]
        tv = ({-1: "decreases", 1: "increases"}[th["sign"]] if th.get("sign") is not None
              else _fmt(th["value"]) + ("" if th.get("error") in (None, 0, 0.0) else f" ± {_fmt(th['error'])}"))
        s = r["scale"]
        lines.append(f"| `{r['id']}` | {r['quantity']} ({r['thesis_section']}) | {tv} | {_fmt(r['measured'])} | "
                     f"{_fmt(r['error'])} | {r['unit']} | **{r['status']}** | "
                     f"{', '.join(_fmt(s.get(k)) for k in SCALE_KEYS)} | {_fmt(r['engine'])} |")
    lines += ["", "## Why, and the next check", ""]
    for r in table["rows"]:
        extra = "".join(f" {k} = {_fmt(r[k])}." for k in ("heap_depth_over_h", "runout_capped") if k in r)
        kind = f" (error: {r['error_kind']})" if r.get("error_kind") else ""
        lines += [f"- **`{r['id']}`** — {r['status']}.{extra} {r['why']}{kind}",
                  f"  Next: {r['next_check']}"]
    if table["skipped"]:
        lines += ["", "Skipped inputs: " + "; ".join(table["skipped"])]
    if table.get("merge_notes"):
        lines += ["", "Merged rows, as changed by the table: " + "; ".join(table["merge_notes"])]
    return "\n".join(lines) + "\n"


def write_table(folder: str | Path = HERE, out: str | Path | None = None) -> tuple[Path, list[str]]:
    folder = Path(folder)
    out = Path(out) if out else folder / "reproductions"
    table = build_table(folder)
    problems = check_table(table)
    atomic_write_text(out.with_suffix(".json"), json.dumps(table, indent=2, ensure_ascii=False,
                                                           allow_nan=False, default=_json_default) + "\n")
    atomic_write_text(out.with_suffix(".md"), render_md(table))
    return out.with_suffix(".json"), problems


def _json_default(x: Any) -> Any:
    return float(x)


def store_supported_start(run_dirs: list[str], folder: str | Path = HERE) -> Path:
    """Summarise analysed ``supported-periodic`` runs (fit over landing → end, as
    reproduce_supported does for dense runs) as ``supported_start.json``: μ_eff with its
    errors, the bottom row and T_x at the base, the start lattice."""
    from granflow.postproc import supported_periodic as sp

    runs = []
    for rd in run_dirs:
        a = sp.analyze_run(rd)
        t_end = a.record["parameters"]["t_end"]
        if a.record["fit"] is None:
            a = sp.analyze_run(rd, window=(a.record["landing_time_s"], t_end))
        r, f = a.record, a.record["fit"]
        from granflow.decks import params as params_mod
        from granflow.decks import recipes

        given = json.loads((Path(rd) / "params.json").read_text())
        pr = params_mod.resolve(params_mod.load_experiment("supported-periodic"), given["overrides"],
                                engine=given["engine"])
        plan = recipes.supported_periodic(pr)
        lattice, (n_low, a_low) = plan["lattice"], plan["lowest_row"]
        v = r["parameters"]
        runs.append({
            "run": str(rd), "mu_micro": v["mu"], "L_d": r["L_d"], "v0": v["v0"], "N": r["N"],
            "regime": r["regime"], "mu_eff": f["mu_eff"], "mu_eff_err": f["mu_eff_err"],
            "mu_eff_err_block": f["mu_eff_err_block"], "mu_eff_err_bootstrap": f["mu_eff_err_bootstrap"],
            "fit_window_s": [f["window"]["t_start_s"], f["window"]["t_end_s"]],
            "bottom_row": r["bottom_row"], "T_x_base_m2_per_s2": r["profiles_at"]["T_x_base_m2_per_s2"],
            "nu_plug": r["profiles_at"]["nu_plug"], "wall_time_s": r["run"]["wall_time_s"],
            "start": v.get("start", "lattice"), "t_end": t_end,
            "lattice": " x ".join(map(str, lattice)) if v.get("start", "lattice") == "lattice" else None,
            "lowest_row": (f"{n_low} grains {a_low / pr['d']:.3g} d apart"
                           if v.get("start", "lattice") == "lattice" else None),
            "base_grains": max(1, round(r["L_d"] / 1.25)), "engine": r["engine"]})
    runs.sort(key=lambda x: (x["start"], x["mu_micro"]))
    out = Path(folder) / "supported_start.json"
    atomic_write_text(out, json.dumps(
        {"what": "supported cell from a start lattice incommensurate with the base, and from a random start",
         "commands": [f"granflow new supported-periodic -o RUN --set mu={x['mu_micro']:g} --set v0="
                      f"{x['v0']:g} --set L={x['L_d']:g}d --set h0=30d --set t_end={x['t_end']:g} --set start={x['start']}; "
                      "granflow run RUN" for x in runs],
         "runs": runs}, indent=2) + "\n")
    return out


def store_periodic_start(run_dirs: list[str], folder: str | Path = HERE) -> Path:
    """Summarise analysed ``ssh-periodic`` runs that differ in their start procedure as
    ``periodic_start.json``: Q with its blocking error, Q's drift over the window, h, ν0."""
    from granflow.core.rundir import RunDir
    from granflow.postproc.series import read_series

    runs = []
    for rd in run_dirs:
        r = json.loads((Path(rd) / "analysis" / "analysis.json").read_text())
        v, fr, w = r["parameters"], r["flow_rate"], r["steady_window"]
        pf = r.get("packing_fit") or {}
        series = read_series(Path(rd), float(RunDir(rd).params()["derived"]["dt"]))
        t, q = np.asarray(series.time), np.asarray(series["vxsum"]) / float(v["L"])
        inw = (t >= w["t_start_s"]) & (t <= w["t_end_s"])
        drift = float(np.polyfit(t[inw], q[inw], 1)[0] / q[inw].mean()) if inw.sum() > 2 else None
        runs.append({"run": str(rd), "init": v["init"], "Q": fr["Q_particles_per_s"],
                     "Q_err_block": fr.get("Q_err_block"), "Q_err_converged": fr.get("Q_err_converged"),
                     "Q_drift_rel_per_s": drift, "window_length_s": w["t_end_s"] - w["t_start_s"],
                     "h_d": r["flowing_thickness"]["h_d"], "h_err_block_d": r["flowing_thickness"].get("h_err_block_d"),
                     "nu0": pf.get("nu0"), "lambda_over_W": pf.get("lambda_over_W"),
                     "window_s": [w["t_start_s"], w["t_end_s"]], "N": r["N"],
                     "wall_time_s": r["run"]["wall_time_s"], "engine": r["engine"]})
    v = json.loads((Path(run_dirs[0]) / "analysis" / "analysis.json").read_text())["parameters"]
    d = v["d"]
    scale = (f"W = {v['W'] / d:g}d, L = {v['L'] / d:g}d, N = {runs[0]['N']}, phi = {v['phi']:g}°, "
             f"k_n = {v['kn']:g} N/m, t_end = {v['t_end']:g} s")
    screen = {"scale": scale, "kn": v["kn"],
              "command": (f"granflow new ssh-periodic -o RUN --set W={v['W'] / d:g}d --set L={v['L'] / d:g}d "
                          f"--set N={runs[0]['N']} --set phi={v['phi']:g} --set kn={v['kn']:g} "
                          + ("--set gamma_n=1.0 " if v["kn"] == 40000.0 else "--set e_n=0.4 ")
                          + f"--set init=INIT --set t_end={v['t_end']:g} --set dump_dt=0.02; granflow run RUN; "
                          "granflow analyze RUN --steady-tol 0.15"),
              "runs": runs}
    out = Path(folder) / "periodic_start.json"
    old = json.loads(out.read_text()).get("screens", []) if out.exists() else []
    screens = sorted([x for x in old if x["scale"] != scale] + [screen], key=lambda x: -x["kn"])
    atomic_write_text(out, json.dumps(
        {"what": "periodic SSH cell, the three start procedures of §5.2.2",
         "screens": screens}, indent=2) + "\n")
    return out


#: The newton-column deck's parameters (decks/experiments/newton-column.toml) the checks ran with.
NEWTON_PARAMETERS = {"d_m": 0.008, "kn_N_per_m": 40000.0, "m_kg": 0.00016, "e_n": 0.4, "N": 100,
                     "dt_over_tc": 0.001}


def store_newton_checks(checks_file: str | Path, folder: str | Path = HERE) -> Path:
    """Wrap ``granflow validate ... --json`` output as ``newton_column.json``."""
    checks = json.loads(Path(checks_file).read_text())["checks"]
    out = Path(folder) / "newton_column.json"
    atomic_write_text(out, json.dumps(
        {"command": "granflow validate sound-speed sound-speed-undamped --engine both --json",
         "parameters": NEWTON_PARAMETERS, "checks": checks}, indent=2) + "\n")
    return out


def main(argv: list[str] | None = None) -> int:
    ap = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    ap.add_argument("--folder", default=str(HERE), help="where the result files are (default: validation/)")
    ap.add_argument("--out", default=None, help="output path without suffix (default: FOLDER/reproductions)")
    ap.add_argument("--check", action="store_true", help="only check the table; exit 1 on a problem")
    ap.add_argument("--newton-checks", default=None, metavar="FILE",
                    help="first store FILE (`granflow validate sound-speed sound-speed-undamped "
                         "--json`) as FOLDER/newton_column.json")
    ap.add_argument("--supported-start", nargs="+", default=None, metavar="RUN",
                    help="first summarise these analysed supported-periodic runs as "
                         "FOLDER/supported_start.json")
    ap.add_argument("--periodic-start", nargs="+", default=None, metavar="RUN",
                    help="first summarise these analysed ssh-periodic runs (one per start "
                         "procedure) as FOLDER/periodic_start.json")
    args = ap.parse_args(argv)
    if args.periodic_start:
        store_periodic_start(args.periodic_start, args.folder)
    if args.supported_start:
        store_supported_start(args.supported_start, args.folder)
    if args.newton_checks:
        store_newton_checks(args.newton_checks, args.folder)
    if args.check:
        problems = check_table(build_table(args.folder))
    else:
        path, problems = write_table(args.folder, args.out)
        print(f"wrote {path} and {path.with_suffix('.md')}")
    for p in problems:
        print("problem:", p)
    return 1 if problems else 0


if __name__ == "__main__":
    raise SystemExit(main())
