"""Reproduce the rotating drum of the thesis's Annex A (Taberlet, Losert & Richard,
Europhys. Lett. 68, 522 (2004)) at the scale of this machine.

Runs (or, with ``--reuse``, only analyses) one long drum run per engine from the
experiment's own parameter file (decks/experiments/drum.toml: R = 20 R_S, l = 100 R_S,
35 % filled, 3544 grains, 0.5 rev/s), analyses each (:mod:`postproc.drum`) and writes
``validation/drum.json`` (a top-level ``rows`` list for the reproductions table, plus
per-run records) and ``validation/drum_space_time.png`` (the longest run's Fig. 1a),
each atomically. Rows:

* ``drum_radial_segregation``: the rotation at which the radial core of small grains
  appears (radial index φ_core − φ_out, :func:`core_onset`), per engine;
* ``drum_bands_appear``: Δseg plateau against the random-mixture baseline and the band
  count; the run length bands would need;
* ``drum_end_wall_S_bands``: small-grain excess in the slices next to each end wall;
* ``drum_oscillations_species_friction``: the oscillation test (2D Fourier transform of
  the space-time diagram); runs with species-dependent friction are not run here;
* ``drum_wall_speed``: R Ω of the drum against R × the bed's turning rate at the wall;
* ``drum_engines_agree``: time-mean Δseg(t) and radial index of the two engines over
  their common rotations against their statistical errors (and, with ``--small``, the
  seed-to-seed scatter of a tiny drum run twice on LAMMPS).

    python -m granflow.validation.reproduce_drum [--work DIR] [--np 1] [--small]
    python -m granflow.validation.reproduce_drum --reuse RUN_DIR [RUN_DIR ...] [--small]

Runs that already completed in ``--work`` are reused (re-running resumes).
"""

from __future__ import annotations

import argparse
import json
import math
import tempfile
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import numpy as np

from granflow import runner
from granflow.core.io import atomic_write_bytes, atomic_write_text
from granflow.core.rundir import RunDir
from granflow.decks.contact import species_pairs
from granflow.postproc import drum

HERE = Path(__file__).parent
ENGINES = ("lammps", "liggghts")
#: The long runs: the experiment's defaults (R = 4.8 cm, l = 24 cm, fill 0.35), each engine
#: its own pour; 8 rotations on LAMMPS (≈ 20 min on one free core), 3 on LIGGGHTS (2.3x slower).
LONG: dict[str, dict[str, Any]] = {"lammps": {"t_end": 16.0}, "liggghts": {"t_end": 6.0}}
#: The tiny drum of the engine comparison (tests/test_drum_engines.py uses the same): R = 10 R_S,
#: l = 40 R_S, 354 grains, short pour batches, one rotation; a second LAMMPS seed for the scatter.
SMALL: dict[str, Any] = {"drum_radius": "2.4 cm", "drum_length": "9.6 cm", "fill_fraction": 0.35,
                         "t_pour": 0.08, "t_settle": 0.15, "t_end": 2.0, "dump_dt": 0.05}
SMALL_SEEDS = (15485863, 32452843)  # primes (LIGGGHTS needs them)
#: The radial core has appeared when the running mean (3 frames) of the radial index first
#: reaches this fraction of its late plateau (frames from PLATEAU_FROM rotations on).
ONSET_FRACTION = 0.5
PLATEAU_FROM = 2.0
#: Blocks of the block standard error of a time mean (frames are correlated over ~a rotation).
BLOCKS = 4
#: Agreement criterion: |difference| within this many combined standard errors.
K_SIGMA = 3.0
#: The paper's first bands ("shortly after the rotation starts" in a 160 cm drum; tens of
#: rotations in its Fig. 1a, 3): rotations a run should reach before "no bands" means anything.
ROTATIONS_FOR_BANDS = 50
#: The rough drum wall's cost per rotation over the smooth one's, when no rough-wall run is at
#: hand: its ~2950 glued wall grains beside the bed's 3544 (an estimate from the grain count;
#: measured once here: 83 s against 67 s a rotation, 1.24x, on a shared machine).
ROUGH_COST = 1.8
THESIS = "Annex A (Europhys. Lett. 68, 522 (2004))"


# --------------------------------------------------------------------------------------
# pure measures
# --------------------------------------------------------------------------------------


def time_mean(x, blocks: int = BLOCKS) -> tuple[float, float]:
    """(mean, block standard error) of a time series: the std of the means of ``blocks``
    equal consecutive blocks divided by sqrt(blocks) (correlated frames: the plain std/√n
    would understate the error)."""
    x = np.asarray(x, dtype=float)
    x = x[np.isfinite(x)]
    if x.size == 0:
        return math.nan, math.nan
    parts = [p for p in np.array_split(x, min(blocks, x.size)) if p.size]
    means = np.array([p.mean() for p in parts])
    se = float(means.std(ddof=1) / math.sqrt(means.size)) if means.size > 1 else math.nan
    return float(x.mean()), se


def core_onset(rot, radial, *, fraction: float = ONSET_FRACTION, plateau_from: float = PLATEAU_FROM,
               smooth: int = 3) -> dict[str, Any]:
    """When the radial core appears: the plateau P = mean radial index over rotations ≥
    ``plateau_from`` (else the last third of the frames), the first rotation at which the
    ``smooth``-frame running mean reaches ``fraction`` · P, and the initial value and
    noise (first 3 frames). None when P is not above 3 × the frame noise (no core)."""
    rot = np.asarray(rot, dtype=float)
    r = np.asarray(radial, dtype=float)
    late = rot >= plateau_from if (rot >= plateau_from).sum() >= 3 else np.arange(r.size) >= 2 * r.size // 3
    plat = float(np.nanmean(r[late]))
    noise = float(np.nanstd(r[late]))
    run = np.convolve(np.nan_to_num(r), np.ones(smooth) / smooth, mode="full")[:r.size]
    run[:smooth - 1] = np.nan
    i = np.flatnonzero(run >= fraction * plat)
    onset = float(rot[i[0]] - 0.5 * (smooth - 1) * np.median(np.diff(rot))) if i.size else None
    ok = plat > 3 * max(noise, 1e-12) / math.sqrt(max(1, late.sum() / BLOCKS))
    return {"plateau": plat, "plateau_std": noise, "initial": float(np.nanmean(r[:3])),
            "onset_rotations": onset if ok else None, "core": bool(ok)}


def end_wall_excess(n_small, edges, width_slices: int) -> dict[str, np.ndarray]:
    """Per frame, the small-grain excess next to each end wall in binomial standard
    deviations: z = (n − n̄)/sqrt(n̄), n the small grains in the ``width_slices`` slices
    at the end, n̄ = N_s · (their width)/l."""
    n = np.asarray(n_small, dtype=float)
    w = np.diff(np.asarray(edges, dtype=float))
    total = n.sum(axis=1)
    out = {}
    for side, sl in (("left", slice(0, width_slices)), ("right", slice(-width_slices, None))):
        expected = total * w[sl].sum() / w.sum()
        out[side] = (n[:, sl].sum(axis=1) - expected) / np.sqrt(expected)
    return out


# --------------------------------------------------------------------------------------
# one run
# --------------------------------------------------------------------------------------


@dataclass
class DrumRun:
    """A finished drum run and its analysis."""

    path: Path
    engine: str
    values: dict[str, Any]
    derived: dict[str, Any]
    record: dict[str, Any]   # run.json
    result: drum.DrumResult

    @property
    def rotations(self) -> np.ndarray:
        return np.asarray(self.result.series["rotations"], dtype=float)

    @property
    def grains(self) -> int:
        return int(self.derived["n_small"] + self.derived["n_large"])

    @property
    def wall_time_s(self) -> float:
        return float(self.record.get("wall_time_s") or 0.0)

    @property
    def label(self) -> str:
        """The engine and the run's length: tells two runs of one engine apart."""
        return f"{self.engine} ({self.rotations[-1]:.0f} rot)"

    def rotation_wall_s(self) -> float:
        """Wall time per rotation of the rotation phase (the run's wall time prorated by
        its rotation steps)."""
        steps = float(self.record.get("steps") or 0) or 1.0
        rot_steps = float(self.derived.get("rotation_steps") or steps)
        span = max(float(self.rotations[-1] - self.rotations[0]), 1e-9)
        return self.wall_time_s * rot_steps / steps / span

    def scale(self) -> dict[str, Any]:
        d = 2.0 * float(self.values["r_small"])
        return {"grains": self.grains, "L": float(self.values["drum_length"]) / d,
                "W": float(self.values["drum_radius"]) / d,
                "kn": float(species_pairs(self.values)[0].kn), "dt": float(self.derived["dt"]),
                "unit": "L = drum length, W = drum radius, in small-grain diameters; kn of the small-small pair (N/m)"}


def load_run(path: str | Path) -> DrumRun:
    path = Path(path)
    rd = RunDir(path)
    rec = rd.record() or {}
    if rec.get("state") != "completed":
        raise SystemExit(f"{path}: not a completed run (state {rec.get('state')!r})")
    p = rd.params()
    if p.get("experiment") != "drum":
        raise SystemExit(f"{path}: a {p.get('experiment')!r} run, not a drum run")
    return DrumRun(path, str(rec.get("engine") or p.get("engine")), p["values"], p["derived"], rec,
                   drum.analyze_run(path))


def _wall_ratios(r: DrumRun) -> np.ndarray:
    """The bed's turning rate at the wall over Ω, per frame (the post-run check's
    figures in run.json, recomputed when absent)."""
    w = (r.record.get("checks") or {}).get("omega_bed_over_omega")
    if w is None:
        from granflow.run_checks import check_drum

        w = check_drum(r.path, RunDir(r.path).params())[1].get("omega_bed_over_omega", [])
    return np.array([math.nan if x is None else x for x in w], dtype=float)


# --------------------------------------------------------------------------------------
# the comparison of engines (also used by tests/test_drum_engines.py)
# --------------------------------------------------------------------------------------


def compare(a_series: dict[str, Any], b_series: dict[str, Any], key: str) -> dict[str, float]:
    """Time means of ``key`` of two runs over their common rotations (frames at the same
    rotations up to the shorter run's end), their difference and its standard error
    sqrt(se_a² + se_b²) (block errors, :func:`time_mean`)."""
    ra, rb = (np.asarray(s["rotations"], dtype=float) for s in (a_series, b_series))
    end = min(ra[-1], rb[-1]) + 1e-9
    ma, sa = time_mean(np.asarray(a_series[key], dtype=float)[ra <= end])
    mb, sb = time_mean(np.asarray(b_series[key], dtype=float)[rb <= end])
    return {"a": ma, "a_se": sa, "b": mb, "b_se": sb, "difference": ma - mb,
            "se": math.hypot(sa, sb), "rotations": float(end)}


def small_runs(work: Path, np_: int = 1) -> dict[str, Path]:
    """The tiny drum on both engines (seed 1) and on LAMMPS again (seed 2)."""
    runs = {}
    for eng, seed in (("lammps", SMALL_SEEDS[0]), ("liggghts", SMALL_SEEDS[0]), ("lammps", SMALL_SEEDS[1])):
        runs[f"{eng}-{seed}"] = runner.ensure_run("drum", {**SMALL, "seed": seed}, eng,
                                                  work / "small" / f"{eng}-{seed}", np=np_, progress=False)
    return runs


def small_comparison(runs: dict[str, Path]) -> dict[str, Any]:
    """Engine difference and seed-to-seed difference of time-mean Δseg and radial index."""
    a = {k: drum.analyze_run(p) for k, p in runs.items()}
    l1, g1, l2 = (a[f"{e}-{s}"].series for e, s in (("lammps", SMALL_SEEDS[0]), ("liggghts", SMALL_SEEDS[0]),
                                                      ("lammps", SMALL_SEEDS[1])))
    out: dict[str, Any] = {"grains": int(a[next(iter(a))].record["N_small"] + a[next(iter(a))].record["N_large"]),
                           "mixed_baseline": a[next(iter(a))].record["segregation"]["mixed_baseline"],
                           "wall_time_s": {k: float((RunDir(p).record() or {}).get("wall_time_s") or 0) for k, p in runs.items()}}
    for key in ("delta_seg", "radial_index"):
        out[key] = {"engines": compare(l1, g1, key), "seeds": compare(l1, l2, key)}
    # the radial index at the end of the rotation (last quarter of the frames), per run
    out["radial_index_late"] = {k: float(np.nanmean(v.series["radial_index"][-max(1, v.series["radial_index"].size // 4):]))
                                for k, v in a.items()}
    return out


# --------------------------------------------------------------------------------------
# the rows
# --------------------------------------------------------------------------------------


def _row(id_: str, quantity: str, thesis: dict[str, Any], measured, error, unit: str, runs: list[DrumRun],
         status: str, why: str, next_check: str, how: str, **extra: Any) -> dict[str, Any]:
    big = max(runs, key=lambda r: r.grains)
    return {"id": id_, "quantity": quantity, "thesis_section": THESIS, "thesis": thesis,
            "measured": measured, "error": error, "unit": unit, "scale": big.scale(),
            "wall_time_s": round(sum(r.wall_time_s for r in runs), 1),
            "engine": "+".join(sorted({r.engine for r in runs})), "status": status, "why": why,
            "next_check": next_check, "how": how, **extra}


def rows(runs: list[DrumRun], small: dict[str, Any] | None, how: str) -> list[dict[str, Any]]:
    out = []
    longest = max(runs, key=lambda r: r.rotations[-1])

    # radial segregation
    onsets = {r.label: core_onset(r.rotations, r.result.series["radial_index"]) for r in runs}
    vals = [o["onset_rotations"] for o in onsets.values() if o["onset_rotations"] is not None]
    frame_rot = float(np.median(np.diff(longest.rotations)))
    ok = len(vals) == len(runs) and max(vals) <= 3.0
    per = "; ".join(f"{e}: onset {_fmt(o['onset_rotations'])} rot, plateau {o['plateau']:.3f} +- "
                    f"{o['plateau_std']:.3f} (from {o['initial']:+.3f} in the poured bed)" for e, o in onsets.items())
    out.append(_row(
        "drum_radial_segregation", "rotations until the radial core of small grains appears", {
            "value": None, "error": None, "text": "radial segregation observed throughout the drum after only a few rotations"},
        float(np.mean(vals)) if vals else None, (0.5 * (max(vals) - min(vals)) if len(vals) > 1 else 0.0) + frame_rot,
        "rotations", runs, "reproduced" if ok else "not reproduced",
        f"radial index = per-slice mean of phi_s(core) - phi_s(outside), core = the grains nearest the bed's "
        f"cross-section centroid holding {drum.CORE_FRACTION:g} of its volume; onset = the 3-frame running mean "
        f"reaching {ONSET_FRACTION:g} x the plateau (mean over rotations >= {PLATEAU_FROM:g}). {per}. Error: half "
        f"the engines' spread + one frame ({frame_rot:.2g} rot).",
        "the same at the paper's drum radius 40 R_S (sweeps/thesis-scale/drum-A.toml) and with a second seed",
        how, per_engine=onsets))

    # bands appear
    seg = longest.result.record["segregation"]
    bands = longest.result.record["bands"]
    n_rot = float(longest.rotations[-1])
    per_rot = longest.rotation_wall_s()
    need_h = ROTATIONS_FOR_BANDS * per_rot / 3600
    appeared = bands["final_S"] + bands["final_L"] > 0
    long_enough = n_rot >= ROTATIONS_FOR_BANDS
    rough_runs = [r for r in runs if r.values.get("drum_wall") == "rough"]
    rough_txt = ""
    for r in rough_runs:
        if r is not longest:
            sg, bd = r.result.record["segregation"], r.result.record["bands"]
            rough_txt += (f" The rough-wall drum ({r.label}, {r.grains} bed grains, "
                          f"{r.rotation_wall_s():.0f} s a rotation): Delta_seg plateau {sg['plateau']:.3f} +- "
                          f"{sg['plateau_std']:.3f} against {sg['mixed_baseline']:.3f} random, {bd['final_S']} S- and "
                          f"{bd['final_L']} L-bands at the end.")
    rough_rot = max(rough_runs, key=lambda r: r.rotations[-1]) if rough_runs else None
    rough_per_rot = rough_rot.rotation_wall_s() if rough_rot else ROUGH_COST * per_rot
    rough_left = ROTATIONS_FOR_BANDS + 10  # from the pour: a finished run is not extended
    rough_hours = rough_left * rough_per_rot / 3600
    rough_cost = (f"measured {rough_per_rot:.0f} s a rotation" if rough_rot else
                  f"{ROUGH_COST:g}x the smooth drum's {per_rot:.0f} s a rotation, an estimate")
    out.append(_row(
        "drum_bands_appear", "Delta_seg plateau and axial bands after the run", {
            "value": 1.0, "error": None, "text": "bands appear and coarsen over tens of rotations (Fig. 1a: Delta_seg -> ~1, pure bands)"},
        seg["plateau"], seg["plateau_std"], "", [longest], "reproduced" if appeared else "not reproduced",
        (f"{longest.engine}, {n_rot:.1f} rotations: Delta_seg plateau {seg['plateau']:.3f} +- {seg['plateau_std']:.3f} "
         f"(last {seg['plateau_frames']} frames) against {seg['mixed_baseline']:.3f} for a random mixture of the same "
         f"N_s in {longest.result.record['slices']['count']} slices; {bands['final_S']} S- and {bands['final_L']} "
         f"L-bands at the end, {bands['merge_events']} merging events. "
         + ("" if appeared else
            (f"No bands in {n_rot:.0f} rotations of this scaled drum, where the paper's appear within tens; "
             "Delta_seg stays above the random mixture because the slices next to the end walls lose small "
             "grains (drum_end_wall_S_bands) while the middle gains them: one broad S-rich zone, no band "
             "pattern. Not tested as causes: the slipping smooth wall (the bed turns at ~0.73 Omega, "
             "drum_wall_speed) and the drum's size (R = 20 R_S, l = 100 R_S)." if long_enough else
             f"Too few rotations to tell: the paper's bands take tens of rotations and this drum turned "
             f"{n_rot:.0f}.")) + rough_txt),
        (f"the rough drum wall (drum_wall = rough: the bed turns at ~0.98 Omega) to {ROTATIONS_FOR_BANDS + 10} "
         f"rotations of the same drum, from its pour (~{rough_hours:.1f} h on one rank, {rough_cost}), "
         "then the paper's drum (sweeps/thesis-scale/drum-A.toml)"
         if long_enough else
         f"{ROTATIONS_FOR_BANDS} rotations of the same drum ({longest.engine}, one rank: measured {per_rot:.0f} s "
         f"wall per rotation -> {need_h:.1f} h): granflow new drum --set t_end={ROTATIONS_FOR_BANDS / float(longest.values['rotation_rate']):g}"
         f" --set start_from={longest.values.get('start_from') or 'RUN/settled.data'}"),
        how, rotations=n_rot, wall_s_per_rotation=per_rot, bands_final=bands["final"]))

    # S-bands next to the end walls
    k = max(1, int(round(drum.MIN_BAND_D)))
    ends, txt, wall_txt = {}, [], []
    for r in runs:
        m = r.result.maps
        edges = drum.slice_edges(float(r.values["drum_length"]), drum.SLICE_D * 2 * float(r.values["r_large"]))
        zs = end_wall_excess(m["n_small"], edges, k)
        zs1 = end_wall_excess(m["n_small"], edges, 1)  # the slice right at each wall
        tail = max(1, int(math.ceil(drum.PLATEAU_FRACTION * m["n_small"].shape[0])))
        half = len(zs1["left"]) // 2
        fb = r.result.record["bands"]["final"]
        s_ends = bool(fb) and fb[0]["kind"] == "S" and fb[-1]["kind"] == "S"
        ends[r.label] = {"z_left_first": float(zs["left"][:3].mean()), "z_right_first": float(zs["right"][:3].mean()),
                          "z_left_last": float(zs["left"][-tail:].mean()), "z_right_last": float(zs["right"][-tail:].mean()),
                          "S_bands_at_both_ends": s_ends,
                          "z_wall_slice_last_half": [float(zs1["left"][half:].mean()), float(zs1["right"][half:].mean())]}
        e = ends[r.label]
        txt.append(f"{r.label}: left {e['z_left_first']:+.1f} -> {e['z_left_last']:+.1f}, right "
                   f"{e['z_right_first']:+.1f} -> {e['z_right_last']:+.1f} sigma")
        if r.rotations[-1] >= ROTATIONS_FOR_BANDS / 2:  # smooth against rough, over the last half
            wall_txt.append(f"{r.label}, {r.values.get('drum_wall', 'smooth')} wall: "
                            + ", ".join(f"{z:+.1f}" for z in e["z_wall_slice_last_half"]))
    allz = [min(e["z_left_last"], e["z_right_last"]) for e in ends.values()]
    grew = all(min(e["z_left_last"] - e["z_left_first"], e["z_right_last"] - e["z_right_first"]) > 0 for e in ends.values())
    st = ("reproduced" if all(e["S_bands_at_both_ends"] for e in ends.values())
          else "partly" if min(allz) > K_SIGMA and grew else "not reproduced")
    out.append(_row(
        "drum_end_wall_S_bands", f"small-grain excess in the {k} slices ({k} d_L) next to each end wall", {
            "value": None, "error": None, "text": "the bands next to the walls are always S-bands"},
        float(np.mean(allz)), 1.0, "binomial sigma", runs, st,
        (f"z = (n_s - N_s w/l)/sqrt(N_s w/l) at each end, first 3 frames -> last {drum.PLATEAU_FRACTION:g} of the "
         f"frames: {'; '.join(txt)}; measured = the mean over the runs of the smaller end's late z (error: 1, "
         "one binomial sigma a frame). "
         + "No band pattern at the end of any run, so no S-band at the walls"
         + (f"; the longest run's ends are short of small grains (late z {ends[longest.label]['z_left_last']:+.1f} and "
            f"{ends[longest.label]['z_right_last']:+.1f} sigma), the opposite of the paper's S-bands"
            if max(ends[longest.label]["z_left_last"], ends[longest.label]["z_right_last"]) < -1.0 else "")
         + ("; in the one slice at each wall, mean z over the second half of the long runs: "
            + "; ".join(wall_txt) + " (a frame's z has sigma 1; its mean over correlated frames less)"
            if wall_txt else "")
         if st != "reproduced" else "S-bands at both end walls in every run's last frame"),
        ("the rough-wall drum past 60 rotations: do its small-rich wall slices grow into S-bands? (the end "
         "walls are flat, with the drum wall's mu_SW, mu_LW; the paper's are not described in the copy "
         "used here)"),
        how, per_engine=ends))

    # oscillations with species-dependent friction
    osc = longest.result.record["oscillation"]
    mu = {k_: longest.values[k_] for k_ in ("mu_ss", "mu_sl", "mu_ll", "mu_sw", "mu_lw")}
    out.append(_row(
        "drum_oscillations_species_friction", "band oscillation peak in the 2D Fourier transform of the space-time diagram", {
            "value": None, "error": None, "text": "a neat peak for run C (species-dependent friction), none for run B (equal friction)"},
        osc.get("ratio"), None, "S(f)/background", [longest], "not reproduced",
        (f"not run: only equal friction here ({', '.join(f'{k_} = {v:g}' for k_, v in mu.items())}); its "
         f"{longest.engine} run shows {'a peak' if osc.get('detected') else 'no peak'} (ratio "
         f"{_fmt(osc.get('ratio'))} vs threshold {_fmt(osc.get('threshold'))}, as the paper's run B), but "
         "without bands there is nothing to oscillate, so this checks neither case"),
        "granflow sweep sweeps/thesis-scale/drum-BC-mu.toml (runs B and C, l = 48 cm, ~24 000 grains, 220 s: "
        "≈ 14 CPU-hours a run on LAMMPS), then granflow analyze: a peak for C only",
        how, oscillation=osc))

    # wall speed
    R, omega = float(longest.values["drum_radius"]), 2 * math.pi * float(longest.values["rotation_rate"])
    ws = {}
    for r in runs:
        w = _wall_ratios(r)
        later = w[r.rotations[:w.size] >= 0.5] if w.size == r.rotations.size else w[5:]
        m_, se = time_mean(later)
        ws[r.label] = {"ratio": m_, "ratio_se": se, "first_frames": [_fmt(x) for x in w[1:4]],
                        "wall_speed_bed_m_s": R * omega * m_}
    ratios = [v["ratio"] for v in ws.values()]
    out.append(_row(
        "drum_wall_speed", "speed of the bed at the drum wall against the wall speed R Omega", {
            "value": R * omega, "error": 0.0, "text": "the bed is carried by the frictional drum wall (R Omega)"},
        R * omega * float(np.mean(ratios)), R * omega * float(np.sqrt(np.sum(np.square([v["ratio_se"] for v in ws.values()]))) / len(ws)),
        "m/s", runs, "partly",
        (f"R Omega = {R * omega:.4f} m/s. The wall turns at R Omega in both engines (the settled bed follows it as a "
         f"solid body in the first frames: tests/test_drum_deck.py, 0.9-1.05; here Omega_bed/Omega = "
         + "; ".join(f"{e} {', '.join(v['first_frames'])}" for e, v in ws.items())
         + "), then the bed slips on the smooth cylinder (mu_w = "
         f"{longest.values['mu_sw']:g}): from 0.5 rotation on, Omega_bed/Omega = "
         + ", ".join(f"{e} {v['ratio']:.3f} +- {v['ratio_se']:.3f}" for e, v in ws.items())
         + " (bottom wall grains' v_theta/r, block errors): the engines agree, the wall does not carry the bed"),
        "a rough drum wall (glued grains) or mu_sw = mu_lw = 1: Omega_bed/Omega -> 1", how, per_engine=ws))

    # engines agree
    if len(runs) >= 2:
        # the LIGGGHTS run against the longest LAMMPS run of the same drum wall
        b = next((r for r in runs if r.engine == "liggghts"), runs[1])
        same = [r for r in runs if r.engine == "lammps"
                and r.values.get("drum_wall", "smooth") == b.values.get("drum_wall", "smooth")]
        a = max(same, key=lambda r: r.rotations[-1]) if same else runs[0]
        cs = compare(a.result.series, b.result.series, "delta_seg")
        cr = compare(a.result.series, b.result.series, "radial_index")
        ok_long = abs(cs["difference"]) <= K_SIGMA * cs["se"] and abs(cr["difference"]) <= K_SIGMA * cr["se"]
        why = (f"time means over the common {cs['rotations']:.1f} rotations ({a.engine} vs {b.engine}): Delta_seg "
               f"{cs['a']:.4f} +- {cs['a_se']:.4f} vs {cs['b']:.4f} +- {cs['b_se']:.4f}, difference "
               f"{cs['difference']:+.4f} +- {cs['se']:.4f}; radial index {cr['a']:.3f} +- {cr['a_se']:.3f} vs "
               f"{cr['b']:.3f} +- {cr['b_se']:.3f}, difference {cr['difference']:+.3f} +- {cr['se']:.3f} "
               f"(block errors, {BLOCKS} blocks; agreement: within {K_SIGMA:g} sigma). Random-mixture Delta_seg "
               f"{a.result.record['segregation']['mixed_baseline']:.3f}. The two runs start from different pours "
               "(the LAMMPS one from a settled state of its own pour run).")
        ok_small = None
        if small:
            s_d, s_r = small["delta_seg"], small["radial_index"]
            scat_d = max(abs(s_d["seeds"]["difference"]), s_d["seeds"]["se"])
            scat_r = max(abs(s_r["seeds"]["difference"]), s_r["seeds"]["se"])
            ok_small = (abs(s_d["engines"]["difference"]) <= K_SIGMA * scat_d
                        and abs(s_r["engines"]["difference"]) <= K_SIGMA * scat_r)
            why += (f" Tiny drum ({small['grains']} grains, 1 rotation, 2 LAMMPS seeds): engine difference "
                    f"Delta_seg {s_d['engines']['difference']:+.4f}, radial {s_r['engines']['difference']:+.3f}; "
                    f"seed-to-seed {s_d['seeds']['difference']:+.4f} (se {s_d['seeds']['se']:.4f}), radial "
                    f"{s_r['seeds']['difference']:+.3f} (se {s_r['seeds']['se']:.3f}): "
                    + ("within" if ok_small else "NOT within") + f" {K_SIGMA:g} x the scatter.")
        st = ("reproduced" if ok_long and ok_small is not False else "partly" if ok_long or ok_small else "not reproduced")
        out.append(_row(
            "drum_engines_agree", "LAMMPS - LIGGGHTS time-mean Delta_seg over the common rotations", {
                "value": 0.0, "error": None, "text": "(granflow's own aim) the engines agree within run-to-run scatter"},
            cs["difference"], cs["se"], "", [a, b], st, why,
            "a second seed of each long run (run-to-run scatter at 3544 grains) and the common window "
            "extended to 8 rotations on LIGGGHTS; the pour's sub/super-binomial axial uniformity per engine",
            how, delta_seg=cs, radial_index=cr, small=small))
    return out


def _fmt(x: Any, spec: str = ".3g") -> str:
    return "n/a" if x is None or (isinstance(x, float) and not math.isfinite(x)) else format(x, spec)


def _finite(o: Any) -> Any:
    if isinstance(o, dict):
        return {str(k): _finite(v) for k, v in o.items()}
    if isinstance(o, (list, tuple)):
        return [_finite(v) for v in o]
    if isinstance(o, (np.floating, float)):
        return float(o) if math.isfinite(float(o)) else None
    if isinstance(o, np.integer):
        return int(o)
    if isinstance(o, np.bool_):
        return bool(o)
    if isinstance(o, np.ndarray):
        return _finite(o.tolist())
    return o


def main(argv: list[str] | None = None) -> int:
    ap = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    ap.add_argument("--work", default="runs/reproduce-drum", help="where the runs live")
    ap.add_argument("--np", type=int, default=1)
    ap.add_argument("--reuse", nargs="+", metavar="RUN_DIR", help="analyse these finished drum runs, run nothing long")
    ap.add_argument("--small", action="store_true", help="also the tiny three-run engine/seed comparison (~35 s engine time)")
    ap.add_argument("--out", default=str(HERE / "drum"), help="result stem (.json, _space_time.png)")
    args = ap.parse_args(argv)
    work = Path(args.work)
    if args.reuse:
        dirs = [Path(p) for p in args.reuse]
        how = "python -m granflow.validation.reproduce_drum --reuse " + " ".join(str(d) for d in dirs)
    else:
        dirs = [runner.ensure_run("drum", LONG[e], e, work / e, np=args.np) for e in ENGINES]
        how = ("python -m granflow.validation.reproduce_drum; runs: granflow new drum --engine ENGINE "
               + " ".join(f"--set t_end={LONG[e]['t_end']:g} ({e})" for e in ENGINES) + "; granflow run")
    how += " --small" if args.small else ""
    runs = [load_run(d) for d in dirs]
    for r in runs:
        print(f"  {r.path}: {r.engine}, {r.grains} grains, {r.rotations[-1]:.1f} rotations", flush=True)
    small = small_comparison(small_runs(work, args.np)) if args.small else None
    table = rows(runs, small, how)
    out = Path(args.out)
    longest = max(runs, key=lambda r: r.rotations[-1])
    from granflow.postproc import drum_plots

    fig = out.parent / f"{out.name}_space_time.png"
    with tempfile.TemporaryDirectory() as tmp:  # the figure has a fixed name: render aside, then copy
        png = drum_plots.spacetime_figure(longest.result, Path(tmp))
        atomic_write_bytes(fig, Path(png).read_bytes())
    record = {"rows": table,
              "runs": {str(r.path): {"engine": r.engine, "grains": r.grains, "rotations": float(r.rotations[-1]),
                                     "wall_time_s": r.wall_time_s, "wall_s_per_rotation": r.rotation_wall_s(),
                                     "analysis": r.result.record,
                                     "series": {k: np.asarray(r.result.series[k]).tolist()
                                                for k in ("rotations", "delta_seg", "radial_index")}}
                       for r in runs},
              "figure": Path(fig).name}
    atomic_write_text(out.with_suffix(".json"), json.dumps(_finite(record), indent=2, default=str) + "\n")
    for row in table:
        print(f"  {row['id']}: {row['status']} (measured {_fmt(row['measured'])})")
    print(f"wrote {out.with_suffix('.json')} and {fig}")
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
