"""Analysis of one periodic SSH run (thesis §5.2.2, ch. 6): from dumps to numbers.

``analyze_run(run_dir)`` finds the steady window in the time series (kinetic energy and
flow rate Q must both plateau), reads the dump frames inside it and returns an
:class:`SSHAnalysis`: time-averaged profiles along y (normal to the base) and z (between
the walls), and the run's numbers — Q, mass hold-up, free surface, flowing thickness h
(tangent method §5.1.2) and creep length, the ν(y) fit (§6.1.2) with λ/W, contacts per
grain in the heap, wall stresses (§6.1.6). :func:`write_analysis` writes
``analysis/analysis.json``, ``analysis/profiles.csv`` (and the fine ν profile and the z
profiles) and the figures, each file atomically.

The pure pieces live in :mod:`profiles`, :mod:`fits` and :mod:`steady`; this module only
reads the run directory, accumulates over frames and assembles the record.
"""

from __future__ import annotations

import math
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import numpy as np

from . import fits, profiles, steady
from .dump import iter_frames
from .errors import ANALYSIS_DIR  # noqa: F401  (re-exported: where this analysis writes)
from .errors import AnalysisError, load_finished_run, provenance, write_outputs
from .series import read_series

#: Profile slab widths, in d: structure (ν) on d/10 slabs (§4.2.1), the rest on d/2.
FINE_BIN_D, COARSE_BIN_D, Z_BIN_D = 0.1, 0.5, 0.25
#: Relative tolerance of the plateau test on kinetic energy and Q.
STEADY_REL_TOL = 0.05


@dataclass
class SSHAnalysis:
    record: dict[str, Any]
    profiles_y: dict[str, np.ndarray]
    packing_fine: dict[str, np.ndarray]
    profiles_z: dict[str, np.ndarray]
    series: dict[str, np.ndarray] = field(default_factory=dict)


def _wall_forces(frame, engine: str, W: float) -> tuple[np.ndarray, np.ndarray, np.ndarray, np.ndarray]:
    """(y, F_n, F_tx, F_ty) of every grain–side-wall contact in a frame, both walls."""
    ys, fn, ftx, fty = [], [], [], []
    for wall, sign in (("side_lo", 1.0), ("side_hi", -1.0)):
        if engine == "lammps":
            flag = frame[f"f_{wall}[1]"] > 0
            f = [frame[f"f_{wall}[{k}]"] for k in (2, 3, 4)]
        else:
            f = [frame[f"f_force_{wall}[{k}]"] for k in (1, 2, 3)]
            flag = (f[0] != 0) | (f[1] != 0) | (f[2] != 0)
        ys.append(frame["y"][flag])
        fn.append(sign * f[2][flag])  # the wall pushes grains away from it: F_n > 0
        ftx.append(f[0][flag])
        fty.append(f[1][flag])
    return tuple(np.concatenate(a) for a in (ys, fn, ftx, fty))


def _window(run_dir: Path, dt: float, L: float, window: tuple[float, float] | None,
            rel_tol: float):
    s = read_series(run_dir, dt)
    q = s["vxsum"] / L
    series = {"time": s.time, "ke": s["ke"], "erot": s["erot"], "Q": q}
    if window is not None:
        return window, {"criterion": f"given by the user: t in [{window[0]}, {window[1]}] s"}, series
    found = []
    for name, values in (("kinetic energy", s["ke"]), ("flow rate Q", q)):
        w = steady.steady_window(s.time, values, rel_tol=rel_tol)
        if w is None:
            raise AnalysisError(
                f"{run_dir}: no steady state: the {name} has no plateau within "
                f"{rel_tol:.0%} (run longer, loosen --steady-tol, or give --window T0:T1)")
        found.append((name, w))
    t0 = max(w.t_start for _, w in found)
    t1 = min(w.t_end for _, w in found)
    info = {"criterion": "; ".join(f"{n}: {w.criterion}" for n, w in found)}
    return (t0, t1), info, series


def analyze_run(run_dir: str | Path, *, window: tuple[float, float] | None = None,
                steady_tol: float | None = None) -> SSHAnalysis:
    """Analyse a finished ``ssh-periodic`` run (see module docstring).

    ``steady_tol``: the plateau test's relative tolerance (block means and drift); by
    default the run's ``steady_tol`` parameter, else 5 %. Small cells fluctuate more
    (a 1200-grain cell needs ≈ 15 %).
    """
    run_dir = Path(run_dir)
    rec, run = load_finished_run(run_dir, "ssh-periodic")
    v, dv = rec["values"], rec["derived"]
    d, L, W, m, dt = v["d"], v["L"], v["W"], dv["m"], dv["dt"]
    if steady_tol is None:
        steady_tol = v.get("steady_tol", STEADY_REL_TOL)
    g = v.get("g", 9.81)
    (t0, t1), steady_info, series = _window(run_dir, dt, L, window, steady_tol)

    frames = [f for f in iter_frames(run_dir / rec["run"]["dump_file"])
              if t0 <= f.timestep * dt <= t1]
    if len(frames) < 3:
        raise AnalysisError(f"{run_dir}: only {len(frames)} dump frames in the steady window "
                            f"[{t0:.3g}, {t1:.3g}] s; dump more often (dump_dt)")
    top = max(f["y"].max() for f in frames) + d
    edges = np.arange(-0.5 * d, top + COARSE_BIN_D * d, COARSE_BIN_D * d)
    fine = np.arange(-0.5 * d, top + FINE_BIN_D * d, FINE_BIN_D * d)
    zedges = np.linspace(0.0, W, max(2, round(W / (Z_BIN_D * d))) + 1)
    yc, fc, zc = (0.5 * (e[1:] + e[:-1]) for e in (edges, fine, zedges))

    # Pass 1: mean fields, packing fractions, contacts, wall forces.
    names = ("vx", "vy", "vz", "omegax", "omegay", "omegaz", "c_nc")
    acc_y = profiles.ProfileAccumulator(edges)
    acc_z = profiles.ProfileAccumulator(zedges)
    nu = np.zeros(yc.size)
    nu_fine = np.zeros(fc.size)
    nu_z = np.zeros(zc.size)
    contacts: list[tuple[np.ndarray, ...]] = []
    slip = []
    engine = rec["engine"]
    for f in frames:
        acc_y.add(f["y"], y=f["y"], **{k: f[k] for k in names})
        acc_z.add(f["z"], vx=f["vx"])
        r = f["radius"]
        nu += profiles.packing_fraction_profile(f["y"], r, edges, L * W)
        nu_fine += profiles.packing_fraction_profile(f["y"], r, fine, L * W)
        depth = f["y"].max() - f["y"].min() + 2 * r.max()
        nu_z += profiles.packing_fraction_profile(f["z"], r, zedges, L * depth)
        contacts.append(_wall_forces(f, engine, W))
        slip.append(profiles.wall_slip(f["vx"], f["omegay"], r, f["z"], W).slip)
    nf = len(frames)
    nu, nu_fine, nu_z = nu / nf, nu_fine / nf, nu_z / nf
    mean = {k: acc_y.mean(k) for k in names}

    # Pass 2: granular temperatures about the time-averaged local field (§2.3.2).
    have = acc_y.count > 0
    y_field = acc_y.mean("y")[have]  # the slabs' grain-averaged heights
    temps = {}
    for comp in ("x", "y", "z"):
        t_sum, n_sum = np.zeros(yc.size), np.zeros(yc.size)
        for f in frames:
            t_f, n_f = profiles.granular_temperature(f["y"], f[f"v{comp}"], edges,
                                                     y_field, mean[f"v{comp}"][have])
            t_sum += np.nan_to_num(t_f) * n_f
            n_sum += n_f
        temps[f"T{comp}"] = np.where(n_sum > 0, t_sum / np.where(n_sum > 0, n_sum, 1), np.nan)

    # Numbers.
    y_surface = fits.free_surface(fc, nu_fine)
    # The tangent is sought in the dense flow, from one d below the interface down: the
    # dilute, saltating top layer has steep but meaningless velocity gradients.
    dense = have & (yc <= y_surface - d)
    layer = fits.flowing_thickness(yc[dense], mean["vx"][dense], y_surface)
    pfit = None
    try:
        pfit = fits.fit_packing_profile(fc, nu_fine, 2.0 * d, y_surface)
    except (RuntimeError, ValueError):
        pass
    heap = have & (yc > 2 * d) & (yc < layer.y_base - 2 * d)
    n_c_heap = float(np.average(mean["c_nc"][heap], weights=acc_y.count[heap])) if heap.any() else math.nan
    in_w = (series["time"] >= t0) & (series["time"] <= t1)
    q_particles = float(series["Q"][in_w].mean())  # Q = Σ v_x / L, sampled every series_dt
    n_grains = int(np.mean([f.natoms for f in frames]))
    holdup = fits.mass_holdup(n_grains, m, L, W)
    y_w, fn, ftx, fty = (np.concatenate(c) for c in zip(*contacts))
    walls = profiles.wall_pressure_profile(y_w, fn, np.column_stack([ftx, fty]), edges,
                                           2 * L * (edges[1] - edges[0]), n_frames=nf)
    rho_s = m / (math.pi * d**3 / 6)
    p_h = profiles.hydrostatic_pressure(yc, nu, rho_s, g, v["phi"])
    v_surface = float(np.interp(y_surface - d, yc[have], mean["vx"][have]))
    v_mid = float(np.interp(0.5 * y_surface, yc[have], mean["vx"][have]))
    interior = (yc > 2 * d) & (yc < y_surface - 3 * d)  # d/2 slabs: no layering
    nu_interior = nu[interior]
    slip = np.concatenate(slip) if slip else np.array([])

    record = {
        **provenance(rec, run),
        "steady_window": {"t_start_s": t0, "t_end_s": t1, "frames": nf, **steady_info},
        "N": n_grains,
        "flow_rate": {"Q_particles_per_s": q_particles, "Q_kg_per_s": q_particles * m,
                      "Q_kg_per_s_per_m": q_particles * m / W},
        "mass_holdup_kg_per_m2": holdup,
        "free_surface_d": y_surface / d,
        "flowing_thickness": {
            "h_d": layer.h / d, "y_base_d": layer.y_base / d, "h_over_W": layer.h / W,
            "tangent_slope_per_s": layer.slope,
            "creep_length_d": layer.creep_length / d if math.isfinite(layer.creep_length) else None,
            "method": "tangent to V_x(y) at its steepest part, extended to V_x = 0 (§5.1.2)",
        },
        "pile_depth_d": y_surface / d,
        "velocity_surface_m_per_s": v_surface,
        "velocity_mid_depth_m_per_s": v_mid,
        "localisation_ratio": v_mid / v_surface if v_surface else None,
        "localisation_ratio_definition": "V_x at half the pile depth / V_x one d below the free surface",
        "packing_fit": None if pfit is None else {
            "nu0": pfit.nu0, "nu0_err": pfit.nu0_err, "y0_d": pfit.y0 / d,
            "y0_err_d": pfit.y0_err / d, "lambda_d": pfit.lam / d, "lambda_err_d": pfit.lam_err / d,
            "lambda_over_W": pfit.lam / W, "residual_rms": pfit.residual_rms,
            "model": "nu(y) = nu0 (1 - exp((y - y0)/lambda)) (§6.1.2)",
        },
        "packing_interior": {
            "mean": float(nu_interior.mean()), "std": float(nu_interior.std()),
            "range_d": [2.0, y_surface / d - 3.0]} if nu_interior.size else None,
        "contacts_per_grain_heap": n_c_heap,
        "wall_slip_mean_m_per_s": float(slip.mean()) if slip.size else None,
        "units": {"Q_particles_per_s": "1/s", "Q_kg_per_s": "kg/s", "Q_kg_per_s_per_m": "kg/(s m)",
                  "lengths": "d unless the key says otherwise"},
    }
    prof = {"y_m": yc, "y_d": yc / d, "count": acc_y.count, "nu": nu,
            **{k.replace("c_nc", "n_c"): mean[k] for k in names},
            **temps, "Tx_over_Ty": temps["Tx"] / temps["Ty"], "Tz_over_Ty": temps["Tz"] / temps["Ty"],
            "vorticity": _on(have, profiles.vorticity(yc[have], mean["vx"][have])),
            "p_wall": walls.pressure, "p_hydrostatic": p_h, "mu_star": walls.mu_star,
            "wall_contacts": walls.count / nf}
    return SSHAnalysis(
        record=record,
        profiles_y=prof,
        packing_fine={"y_m": fc, "y_d": fc / d, "nu": nu_fine},
        profiles_z={"z_m": zc, "z_d": zc / d, "vx": acc_z.mean("vx"), "nu": nu_z},
        series=series,
    )


def _on(mask: np.ndarray, values: np.ndarray) -> np.ndarray:
    """``values`` computed on the slabs of ``mask``, NaN elsewhere."""
    out = np.full(mask.shape, np.nan)
    out[mask] = values
    return out



def write_analysis(a: SSHAnalysis, run_dir: str | Path, *, plots: bool = True) -> Path:
    """Write analysis/analysis.json, the profile CSVs and the figures; returns the folder."""
    from . import plots as plots_mod

    tables = {"profiles.csv": a.profiles_y, "packing_fine.csv": a.packing_fine, "profiles_z.csv": a.profiles_z}
    return write_outputs(run_dir, a.record, tables, (lambda out: plots_mod.ssh_figures(a, out)) if plots else None)


def summary(a: SSHAnalysis) -> str:
    """A few lines for the terminal."""
    r = a.record
    h, w = r["flowing_thickness"], r["steady_window"]
    lines = [
        f"steady window t = {w['t_start_s']:.3g}..{w['t_end_s']:.3g} s ({w['frames']} frames)",
        f"Q = {r['flow_rate']['Q_particles_per_s']:.4g} grains/s, free surface {r['free_surface_d']:.1f} d, "
        f"h = {h['h_d']:.2f} d (h/W = {h['h_over_W']:.3f}), V_mid/V_surface = {r['localisation_ratio']:.3g}",
    ]
    if r["packing_fit"]:
        pf = r["packing_fit"]
        lines.append(f"nu0 = {pf['nu0']:.3f} ± {pf['nu0_err']:.3f}, lambda = {pf['lambda_d']:.2f} ± "
                     f"{pf['lambda_err_d']:.2f} d (lambda/W = {pf['lambda_over_W']:.2f}), "
                     f"n_c in the heap = {r['contacts_per_grain_heap']:.2f}")
    return "\n  ".join(lines)

