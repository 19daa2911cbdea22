"""Coarse-grained fields of a run, time-averaged with errors: ``granflow cg RUN``.

:func:`coarse_grain_run` (a granflow run directory with ``contact_dump = true``) and
:func:`coarse_grain_dumps` (any LAMMPS or LIGGGHTS atom dump + contact (local) dump pair,
axes and gravity given) stream the frames inside a time window, one (atoms, contacts)
pair in memory at a time, into a :class:`CGAccumulator`, which sums each frame's fields
(:func:`coarse_grain.frame_fields`) into ``n_blocks`` consecutive blocks of the window.
The fields are the time averages (Σ over frames / frames) of ρ, p, K, σ^c, b; then
V = p/ρ, σ^k = K − ρVV (fluctuations about the time-averaged field), σ = σ^c + σ^k, the
granular temperature T_a = σ^k_aa/ρ, the rheology μ, P, γ̇, I (:mod:`rheology`) and the
momentum balance (:func:`coarse_grain.momentum_balance`). Errors: the standard error
over blocks, std(block values)/√n_blocks, of every field and derived quantity (valid when
a block is longer than the flow's correlation time).

Writes (atomically) ``analysis/cg.csv`` (fields at slab centres, units in cg.json),
``analysis/cg_balance.csv`` (the two sides of the balance at slab edges), ``analysis/cg.json``
(the record) and the figures ``analysis/cg_*.png`` (:mod:`cg_plots`); the run's own
``analysis.json`` is left alone. :func:`coarse_grain_yz_run` (``granflow cg --yz``): the same
fields on a (y, z) grid between the side walls, ``analysis/cg_yz.csv``.
"""

from __future__ import annotations

import json
import math
import re
import warnings
from collections.abc import Iterable, Iterator, Mapping, Sequence
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import numpy as np

from granflow.core.rundir import CONTACT_FILE, RunDir

from . import coarse_grain as cgm
from . import rheology, steady
from .applied_forces import CoulombLaw, Reevaluation, contact_rows, grain_residual, has_force_columns
from .contacts import ContactFrame, iter_contact_frames
from .dump import Frame, iter_frames
from .errors import AnalysisError, load_finished_run, provenance
from .series import read_series

__all__ = ["CGSetup", "CGAccumulator", "CGResult", "coarse_grain_run", "coarse_grain_dumps",
           "write_cg", "parse_length", "campaign_mu_of_I", "FIELD_UNITS", "coarse_grain_yz_run", "write_cg_yz"]

#: Default blocks of the window for the errors.
N_BLOCKS = 5
_AXES = "xyz"

FIELD_UNITS = {
    "y_m": "m", "y_d": "d", "rho": "kg/m³", "nu": "", "number": "grains/m³",
    "vx": "m/s", "vy": "m/s", "vz": "m/s", "Tx": "m²/s²", "Ty": "m²/s²", "Tz": "m²/s²",
    "bx": "N/m³", "by": "N/m³", "bz": "N/m³", "mu": "", "P": "Pa", "shear_rate": "1/s", "I": "",
    **{f"sigma_{a}{b}": "Pa" for a in _AXES for b in _AXES},
    **{f"sigma_c_{a}{b}": "Pa" for a in _AXES for b in _AXES},
    **{f"sigma_k_{a}{b}": "Pa" for a in _AXES for b in _AXES},
}


def parse_length(text: str | float, d: float) -> float:
    """A length: a number (m), or with a unit: ``0.5d`` (grain diameters), ``4mm``, ``0.4cm``,
    ``0.004m``. ValueError naming the rule otherwise."""
    if isinstance(text, (int, float)):
        value = float(text)
    else:
        m = re.fullmatch(r"\s*([0-9.eE+-]+)\s*(d|mm|cm|m)?\s*", str(text))
        if not m:
            raise ValueError(f"width = {text!r}: a length is a number with an optional unit "
                             "(d, mm, cm, m), e.g. 0.5d")
        value = float(m.group(1)) * {"d": d, "mm": 1e-3, "cm": 1e-2, "m": 1.0, None: 1.0}[m.group(2)]
    if not (value > 0 and math.isfinite(value)):
        raise ValueError(f"width = {text!r}: must be a positive length")
    return value


@dataclass(frozen=True)
class CGSetup:
    """What the coarse graining needs to know of a system.

    ``area``: the cross-section A (m²) the profile averages over (L·W in the SSH cell);
    ``gravity`` (3,) m/s²; ``d`` the grain diameter (m, for I and the y_d column);
    ``rho_p`` the grains' material density (kg/m³); ``kernel``; ``step`` the slab width
    (m, default w/2); ``axis`` 0, 1, 2 (the profile axis, default y); ``mass`` per grain
    (kg) when the dump has no ``mass`` column (else ρ_p (4/3)πr³ from ``radius``);
    ``walls``: the engine's side walls whose per-grain force columns the atom dump has
    (external forces), read with ``engine``; ``balance_from``: the lowest height of the
    balance check (m; default: c above the lowest grain or contact end seen, where the
    base's fixed grains, absent from the atom dump, take their reactions); ``flow_axis``:
    the shear stress reported is σ_(flow_axis, axis) (x: σ_xy in the SSH cell);
    ``reevaluate``: the run's history-free contact law, to replace the dumped contact
    forces by those the step applied (:mod:`applied_forces`; needs f and τ in the atom
    dump)."""

    area: float
    gravity: tuple[float, float, float]
    d: float
    rho_p: float
    kernel: cgm.Kernel
    step: float | None = None
    axis: int = 1
    mass: float | None = None
    engine: str | None = None
    walls: tuple[str, ...] = ()
    balance_from: float | None = None
    flow_axis: int = 0
    reevaluate: Reevaluation | None = None

    def __post_init__(self) -> None:
        if not self.area > 0:
            raise ValueError(f"area = {self.area!r}: must be positive (m²)")
        if self.axis not in (0, 1, 2) or self.flow_axis not in (0, 1, 2) or self.axis == self.flow_axis:
            raise ValueError(f"axis = {self.axis!r}, flow_axis = {self.flow_axis!r}: two different "
                             "axes among 0, 1, 2 (x, y, z)")
        if self.step is not None and not self.step > 0:
            raise ValueError(f"step = {self.step!r}: the slab width must be positive")

    @property
    def slab(self) -> float:
        return self.step or 0.5 * self.kernel.width


#: The per-frame sums the accumulator keeps, name -> trailing shape.
_SUMS = {"rho": (), "p": (3,), "K": (3, 3), "sigma_c": (3, 3), "b": (3,), "number": (),
         "edge_sigma_c": (3,), "edge_K": (3,)}


class CGAccumulator:
    """Sums of every frame's fields into ``n_blocks`` blocks of the window [t0, t1]
    (memory: blocks × slabs, flat in frames). The slabs start at ``lo`` (fixed) and grow
    upwards with the highest grain seen."""

    def __init__(self, setup: CGSetup, lo: float, hi: float, window: tuple[float, float],
                 n_blocks: int = N_BLOCKS) -> None:
        if n_blocks < 1:
            raise ValueError(f"n_blocks = {n_blocks}: at least 1")
        self.setup, self.window, self.n_blocks = setup, window, n_blocks
        self.reach = setup.kernel.cutoff + 2 * setup.slab
        self.edges = cgm.uniform_edges(lo - self.reach, hi + self.reach, setup.slab)
        self.sums = {k: np.zeros((n_blocks, self.edges.size - 1 + k.startswith("edge")) + s)
                     for k, s in _SUMS.items()}
        self.frames = np.zeros(n_blocks, dtype=np.int64)
        self.mass_sum = 0.0
        self.lowest = math.inf
        #: Per frame, the median over grains of |f_i − Σ_j F_ij − m_i g − F_i,walls| / (m g)
        #: with the dumped and with the forces used (:mod:`applied_forces`).
        self.residual: dict[str, list[float]] = {"dumped": [], "used": []}
        self.force_source: set[str] = set()

    def _grow(self, top: float) -> None:
        if top + self.reach <= self.edges[-1]:
            return
        new = cgm.uniform_edges(self.edges[0], top + self.reach + 10 * self.setup.slab, self.setup.slab)
        extra = new.size - self.edges.size
        self.sums = {k: np.concatenate([v, np.zeros((v.shape[0], extra) + v.shape[2:])], axis=1)
                     for k, v in self.sums.items()}
        self.edges = new

    def block_of(self, t: float) -> int:
        t0, t1 = self.window
        if t1 <= t0:
            return 0
        return int(min(self.n_blocks - 1, max(0, math.floor((t - t0) / (t1 - t0) * self.n_blocks))))

    def add(self, t: float, frame: Frame, contacts: ContactFrame | None) -> None:
        """One frame (its atoms and, if any, its contacts) at time ``t``."""
        s = self.setup
        ax = _AXES[s.axis]
        y = frame[ax]
        if y.size and y.min() - self.reach < self.edges[0]:
            raise AnalysisError(f"a grain at {ax} = {y.min():.4g} m lies below the coarse-graining "
                                f"grid (from {self.edges[0] + self.reach:.4g} m, the first frame's box)")
        if y.size:
            self._grow(float(y.max()))
            self.lowest = min(self.lowest, float(y.min()))
        mass = _masses(frame, s)
        v = np.column_stack([frame["vx"], frame["vy"], frame["vz"]])
        ext = ext_y = None
        ext_full = np.zeros((frame.natoms, 3))
        if s.walls:
            from granflow.engines import engine as get_engine

            eng = get_engine(s.engine)
            fs, ys = [], []
            for wall in s.walls:
                flag, f = eng.wall_contacts(frame, wall)
                fs.append(np.column_stack([c[flag] for c in f]))
                ys.append(y[flag])
                ext_full[flag] += fs[-1]
            ext, ext_y = np.concatenate(fs), np.concatenate(ys)
        kw: dict[str, Any] = {}
        if contacts is not None and contacts.n:
            yi, yj, known = cgm.ends_of_contacts(frame["id"], y, contacts.i, contacts.j,
                                                 contacts.branch[:, s.axis])
            lowest_end = float(np.min(np.minimum(yi, yj)[known])) if known.any() else math.inf
            if lowest_end - self.reach < self.edges[0]:
                raise AnalysisError(f"a contact reaches {ax} = {lowest_end:.4g} m, below the grid")
            self.lowest = min(self.lowest, lowest_end)
            self._grow(float(np.max(np.maximum(yi, yj)[known])) if known.any() else -math.inf)
            force = self._contact_forces(frame, contacts, mass, ext_full)
            kw = dict(contact_y_i=yi[known], contact_y_j=yj[known],
                      force=force[known], branch=contacts.branch[known])
        f = cgm.frame_fields(self.edges, s.kernel, s.area, y=y, mass=mass, v=v, external=ext,
                             external_y=ext_y, axis=s.axis, **kw)
        b = self.block_of(t)
        for k, arr in f.as_dict().items():
            self.sums[k][b] += arr
        self.frames[b] += 1
        self.mass_sum += float(np.sum(mass))

    def _contact_forces(self, frame: Frame, contacts: ContactFrame, mass: np.ndarray,
                        external: np.ndarray) -> np.ndarray:
        """:func:`contact_forces_of`, with each frame's grain residual of the dumped and of
        the forces used recorded (when the atom dump has f)."""
        s = self.setup
        rows = contact_rows(frame["id"], contacts)
        force, source = contact_forces_of(s, frame, contacts, mass, rows=rows)
        self.force_source.add(source)
        if has_force_columns(frame, torque=False):
            scale = float(np.mean(mass)) * float(np.linalg.norm(s.gravity)) or 1.0
            f_total = np.column_stack([frame["fx"], frame["fy"], frame["fz"]])

            def residual(f) -> float:
                r = grain_residual(frame["id"], f_total, mass, s.gravity, contacts, f, external, rows=rows)
                return float(np.median(np.linalg.norm(r, axis=1))) / scale

            self.residual["dumped"].append(residual(None))
            self.residual["used"].append(self.residual["dumped"][-1] if force is contacts.force
                                         else residual(force))
        return force

    def result(self, record_head: Mapping[str, Any] | None = None) -> CGResult:
        return _conclude(self, dict(record_head or {}))


def contact_forces_of(s: CGSetup, frame: Frame, contacts: ContactFrame, mass: np.ndarray, *,
                      rows: tuple[np.ndarray, np.ndarray] | None = None) -> tuple[np.ndarray, str]:
    """(forces on i from j, where they come from): the applied ones, re-evaluated at the
    half-step velocities (:mod:`applied_forces`), where the setup knows the run's
    history-free law and the atom dump has f and τ; else the dumped ones. ``rows``: the
    contacts' atom rows (:func:`applied_forces.contact_rows`), if at hand."""
    if s.reevaluate is None:
        return contacts.force, "dumped"
    if not has_force_columns(frame):
        return contacts.force, ("dumped (the atom dump has no fx fy fz tqx tqy tqz: the applied "
                                "forces cannot be re-evaluated)")
    radius = frame["radius"] if "radius" in frame else np.full(frame.natoms, 0.5 * s.d)
    return (s.reevaluate.forces(frame, contacts, mass, radius, rows=rows),
            "applied: the run's contact law re-evaluated at the half-step velocities")


def _masses(frame: Frame, s: CGSetup) -> np.ndarray:
    n = frame.natoms
    if "mass" in frame:
        return frame["mass"]
    if s.mass is not None:
        if "radius" in frame:  # polydisperse: the same density
            r = frame["radius"]
            return s.mass * (r / (0.5 * s.d)) ** 3
        return np.full(n, s.mass)
    if "radius" in frame:
        return s.rho_p * 4.0 / 3.0 * math.pi * frame["radius"] ** 3
    raise AnalysisError("the atom dump has neither a mass nor a radius column: give the grain mass")


# --------------------------------------------------------------------------------------
# the result
# --------------------------------------------------------------------------------------


@dataclass(frozen=True, eq=False)
class CGResult:
    """``record`` (cg.json), ``fields`` (cg.csv columns, slab centres, with ``*_err``)
    and ``balance`` (cg_balance.csv columns, slab edges)."""

    record: dict[str, Any]
    fields: dict[str, np.ndarray]
    balance: dict[str, np.ndarray] = field(default_factory=dict)

    def summary(self) -> str:
        r = self.record
        mb = r["momentum_balance"]
        return (f"{r['frames']} frames in t = {r['window_s'][0]:.4g}..{r['window_s'][1]:.4g} s, "
                f"{r['kernel']} kernel w = {r['width_d']:.3g} d, slabs {r['slab_d']:.3g} d\n  "
                f"momentum balance (from y = {mb['y_from_d']:.2f} d): yy residual "
                f"{mb['yy_rel_residual']:.3g}, xy residual {mb['xy_rel_residual']:.3g}\n  "
                f"mass: sum of rho dy A / grains' mass = {r['mass_check']:.12f}" + _force_words(r))

    def json_summary(self) -> dict[str, Any]:
        """What ``granflow cg --json`` prints: the field names (errors: ``NAME_err``) and the
        record, NaN as null."""
        return _finite({"fields": [k for k in self.fields if not k.endswith("_err")], **self.record})


def _chi2(residual, err) -> float:
    """mean((residual/err)²) over the edges with a positive error (NaN if none)."""
    r, e = np.asarray(residual, dtype=float), np.asarray(err, dtype=float)
    ok = np.isfinite(r) & np.isfinite(e) & (e > 0)
    return float(np.mean((r[ok] / e[ok]) ** 2)) if ok.any() else float("nan")


def _force_words(r: Mapping[str, Any]) -> str:
    cf = r.get("contact_forces") or {}
    src = "; ".join(cf.get("source", [])) or "none"
    out = f"\n  contact forces: {src}"
    if cf.get("grain_residual_used_mg") is not None:
        out += (f"\n  grain balance |f - sum F - m g - F_walls| (median, m g): dumped "
                f"{cf['grain_residual_dumped_mg']:.3g}, used {cf['grain_residual_used_mg']:.3g}")
    return out


def _block_values(acc: CGAccumulator, which) -> tuple[dict, dict]:
    """(mean of the whole window, standard error over blocks) of ``which(sums/frames)``."""
    n = acc.frames
    full = {k: v.sum(axis=0) / max(n.sum(), 1) for k, v in acc.sums.items()}
    mean = which(full)
    have = np.flatnonzero(n > 0)
    if have.size < 2:
        return mean, {k: np.full_like(np.asarray(v, dtype=float), np.nan) for k, v in mean.items()}
    per = [which({k: v[b] / n[b] for k, v in acc.sums.items()}) for b in have]
    with np.errstate(invalid="ignore"), warnings.catch_warnings():
        warnings.simplefilter("ignore", RuntimeWarning)  # slabs empty in all but one block
        err = {k: np.nanstd(np.stack([np.asarray(p[k], dtype=float) for p in per]), axis=0, ddof=1)
               / math.sqrt(have.size) for k in mean}
    return mean, err


def _derived(acc: CGAccumulator, bal_from: float):
    s = acc.setup
    edges = acc.edges
    yc = 0.5 * (edges[1:] + edges[:-1])
    g = np.asarray(s.gravity, dtype=float)
    ax, flow = s.axis, s.flow_axis

    def which(f):
        rho, p, K, sc = f["rho"], f["p"], f["K"], f["sigma_c"]
        V = cgm.velocity(rho, p)
        sk = cgm.kinetic_stress(rho, p, K)
        sig = sc + sk
        rh = rheology.local_rheology(yc, sig[:, flow, ax], sig[:, ax, ax], V[:, flow], s.d, s.rho_p)
        with np.errstate(invalid="ignore", divide="ignore"):
            T = np.where(rho[:, None] > 0, np.einsum("kaa->ka", sk) / np.where(rho > 0, rho, 1)[:, None], np.nan)
        out = {"rho": rho, "nu": rho / s.rho_p, "number": f["number"]}
        out.update({f"v{a}": V[:, k] for k, a in enumerate(_AXES)})
        out.update({f"T{a}": T[:, k] for k, a in enumerate(_AXES)})
        out.update({f"b{a}": f["b"][:, k] for k, a in enumerate(_AXES)})
        for name, t in (("sigma", sig), ("sigma_c", sc), ("sigma_k", sk)):
            out.update({f"{name}_{a}{b}": t[:, i, j] for i, a in enumerate(_AXES) for j, b in enumerate(_AXES)})
        out.update({"mu": rh.mu, "P": rh.P, "shear_rate": rh.shear_rate, "I": rh.I})
        bal = cgm.momentum_balance(edges, rho, f["b"], f["edge_sigma_c"], f["edge_K"], g, y_lo=bal_from)
        out["_res_normal"] = np.array(bal.rel_residual[ax])
        out["_res_shear"] = np.array(bal.rel_residual[flow])
        out["_bal_y"] = bal.y
        for k, a in enumerate(_AXES):
            out[f"_bal_stress_{a}"] = bal.stress[:, k]
            out[f"_bal_predicted_{a}"] = bal.predicted[:, k]
            out[f"_bal_diff_{a}"] = bal.stress[:, k] - bal.predicted[:, k]
        return out

    return which, flow


def _conclude(acc: CGAccumulator, head: dict[str, Any]) -> CGResult:
    s = acc.setup
    nf = int(acc.frames.sum())
    if nf == 0:
        raise AnalysisError("no frame in the window: nothing to coarse-grain")
    bal_from = s.balance_from if s.balance_from is not None else acc.lowest + s.kernel.cutoff
    which, flow = _derived(acc, bal_from)
    mean, err = _block_values(acc, which)
    edges = acc.edges
    yc = 0.5 * (edges[1:] + edges[:-1])
    # Trim to the slabs that ever held matter or stress.
    sn = np.abs(mean[f"sigma_c_{_AXES[s.axis] * 2}"])
    live = (mean["number"] > 0) | (sn > 1e-12 * np.max(sn, initial=0.0))  # rounding is not stress
    k = np.flatnonzero(live)
    sl = slice(k[0], k[-1] + 1) if k.size else slice(0, 0)
    ax = _AXES[s.axis]
    fields: dict[str, np.ndarray] = {f"{ax}_m": yc[sl], f"{ax}_d": yc[sl] / s.d}
    for name in mean:
        if name.startswith("_"):
            continue
        fields[name] = np.asarray(mean[name])[sl]
        fields[f"{name}_err"] = np.asarray(err[name])[sl]
    top = yc[sl][-1] + s.slab if k.size else -math.inf
    bk = mean["_bal_y"] <= top  # the balance's edges up to the last live slab
    balance = {f"{ax}_m": mean["_bal_y"][bk], f"{ax}_d": mean["_bal_y"][bk] / s.d}
    fa = _AXES[flow]
    for a in (ax, fa):
        balance[f"sigma_{a}{ax}"] = mean[f"_bal_stress_{a}"][bk]
        balance[f"sigma_{a}{ax}_err"] = err[f"_bal_stress_{a}"][bk]
        balance[f"predicted_{a}{ax}"] = mean[f"_bal_predicted_{a}"][bk]
        # measured − predicted with ITS block error: both sides come from the same frames
        balance[f"residual_{a}{ax}"] = mean[f"_bal_diff_{a}"][bk]
        balance[f"residual_{a}{ax}_err"] = err[f"_bal_diff_{a}"][bk]
    mass_check = float(np.sum(mean["rho"]) * s.slab * s.area / (acc.mass_sum / nf))
    rec = {
        **head,
        "kernel": s.kernel.name, "width_m": s.kernel.width, "width_d": s.kernel.width / s.d,
        "cutoff_d": s.kernel.cutoff / s.d, "slab_m": s.slab, "slab_d": s.slab / s.d,
        "axis": ax, "flow_axis": fa, "area_m2": s.area, "gravity_m_per_s2": list(s.gravity),
        "rho_p_kg_per_m3": s.rho_p, "d_m": s.d,
        "window_s": list(acc.window), "frames": nf, "n_blocks": int(np.count_nonzero(acc.frames)),
        "mass_check": mass_check,
        "momentum_balance": {
            "yy_rel_residual": float(mean["_res_normal"]), "yy_rel_residual_err": float(err["_res_normal"]),
            "xy_rel_residual": float(mean["_res_shear"]), "xy_rel_residual_err": float(err["_res_shear"]),
            "yy_chi2_per_edge": _chi2(balance[f"residual_{ax}{ax}"], balance[f"residual_{ax}{ax}_err"]),
            "xy_chi2_per_edge": _chi2(balance[f"residual_{fa}{ax}"], balance[f"residual_{fa}{ax}_err"]),
            "chi2_note": ("mean over the checked edges of (measured - predicted)^2 / its block error^2: "
                          "~1 when the residual is noise (edges are correlated, so only a guide)"),
            "y_from_m": bal_from, "y_from_d": bal_from / s.d,
            "form": (f"sigma_a{ax}(y) = -int_y^top (rho g_a + b_a) dy' at slab edges, a = {ax} "
                     f"('yy') and {fa} ('xy'); rms(measured - predicted) / rms(predicted)"),
        },
        "sign_convention": "compressive positive: sigma_c = (1/A) sum_c f_ij (x) (x_i - x_j) psi-line",
        "errors": "standard error over the blocks of the window (std / sqrt(n_blocks))",
        "units": {k: FIELD_UNITS.get(k, "") for k in fields if not k.endswith("_err")},
    }
    rec["contact_forces"] = _force_record(acc)
    rec["rheology"] = _rheology_summary(fields, s, bal_from)
    return CGResult(rec, fields, balance)


#: A median grain residual (in m g) above which the contact forces are taken not to be
#: those applied: the Cundall spring's dumped forces leave 0.012 m g (their damping at
#: end-of-step velocities, a 0.3 % balance), the regularized Coulomb law's 6–16 m g.
FORCE_RESIDUAL_WARN = 0.1


def _force_record(acc: CGAccumulator) -> dict[str, Any]:
    """Where the contact forces came from, and how well they balance the grains: the
    median over frames of each frame's median grain residual |f_i − Σ_j F_ij − m_i g −
    F_i,walls| in units of m g (:mod:`applied_forces`)."""
    out: dict[str, Any] = {"source": sorted(acc.force_source)}
    for k, v in acc.residual.items():
        out[f"grain_residual_{k}_mg"] = float(np.median(v)) if v else None
    used = out["grain_residual_used_mg"]
    out["balanced"] = None if used is None else bool(used < FORCE_RESIDUAL_WARN)
    if used is not None and used >= FORCE_RESIDUAL_WARN:
        warnings.warn(f"the contact forces coarse-grained leave each grain unbalanced by a median "
                      f"{used:.3g} m g: they are not the forces the steps applied (a "
                      "velocity-dependent law evaluated at the dump's end-of-step velocities); "
                      "the stresses are biased", stacklevel=3)
    return out


def _rheology_summary(f: Mapping[str, np.ndarray], s: CGSetup, y_from: float) -> dict[str, Any]:
    """μ and I in the dense part (ν > 0.3, above ``y_from``, below the last d of matter)."""
    ax = _AXES[s.axis]
    y = f[f"{ax}_m"]
    if y.size == 0:
        return {}
    dense = (f["nu"] > 0.3) & (y >= y_from)
    if dense.any():
        dense &= y <= y[dense].max() - s.d
    mu, I = f["mu"][dense], f["I"][dense]
    ok = np.isfinite(mu) & np.isfinite(I)
    if not ok.any():
        return {"dense_points": 0}
    return {"dense_points": int(ok.sum()), "mu_min": float(np.min(mu[ok])), "mu_max": float(np.max(mu[ok])),
            "I_min": float(np.min(I[ok])), "I_max": float(np.max(I[ok])),
            "dense_range_m": [float(y[dense].min()), float(y[dense].max())]}


# --------------------------------------------------------------------------------------
# runs and dumps
# --------------------------------------------------------------------------------------


def _paired(atoms: Iterable[Frame], contacts: Iterable[ContactFrame] | None, where: str
            ) -> Iterator[tuple[Frame, ContactFrame | None]]:
    if contacts is None:
        for a in atoms:
            yield a, None
        return
    ai, ci = iter(atoms), iter(contacts)
    while True:
        a, c = next(ai, None), next(ci, None)
        if a is None and c is None:
            return
        if a is None or c is None or a.timestep != c.timestep:
            raise AnalysisError(f"{where}: atom and contact frames do not pair up "
                                f"(atom step {getattr(a, 'timestep', None)}, contact step "
                                f"{getattr(c, 'timestep', None)})")
        yield a, c


def _stream(pairs, setup: CGSetup, time_of, window: tuple[float, float] | None,
            n_blocks: int, head: dict) -> CGResult:
    acc = None
    t_all: list[float] = []
    for a, c in pairs:
        t = time_of(a)
        if window is not None and not (window[0] <= t <= window[1]):
            continue
        if acc is None:
            lo, hi = a.box[setup.axis]
            y = a[_AXES[setup.axis]]
            lo = min(lo, float(y.min()) if y.size else lo) - setup.d
            acc = CGAccumulator(setup, lo, hi, window or (t, math.inf), n_blocks)
            if window is None:
                raise AnalysisError("internal: a window is needed")  # pragma: no cover
        acc.add(t, a, c)
        t_all.append(t)
    if acc is None:
        raise AnalysisError(f"no frame in the window {window}")
    return acc.result({**head, "frame_times_s": [t_all[0], t_all[-1]]})


def _default_window(run_dir: Path, dt: float, L: float, times: Sequence[float], steady_tol: float
                    ) -> tuple[tuple[float, float], str]:
    """The steady window (kinetic energy and Q plateau, as the SSH analysis), else the
    second half of the frames (a static packing has no plateau of a nonzero mean)."""
    try:
        s = read_series(run_dir, dt)
        q = s["vxsum"] / L
        found = [steady.steady_window(s.time, v, rel_tol=steady_tol) for v in (s["ke"], q)]
        if all(w is not None for w in found) and abs(float(np.mean(q))) > 0:
            return (max(w.t_start for w in found), min(w.t_end for w in found)), "steady (E_c and Q plateau)"
    except (OSError, ValueError, KeyError, AnalysisError):
        pass
    t = sorted(times)
    return (t[len(t) // 2], t[-1]), "second half of the frames (no steady plateau found)"


def run_setup(run_dir: str | Path, *, width: str | float | None = None, kernel: str = "lucy",
              step: str | float | None = None) -> tuple[CGSetup, dict, dict]:
    """The :class:`CGSetup` of a granflow ``ssh-periodic`` run (cell L × W, gravity tilted
    by φ, side walls' forces from the atom dump)."""
    rec, run = load_finished_run(Path(run_dir), "ssh-periodic")
    v, dv = rec["values"], rec["derived"]
    d = float(v["d"])
    m = float(dv["m"]) if "m" in dv else float(v["m"])
    phi = math.radians(float(v["phi"]))
    g = float(v.get("g", 9.81))
    w = parse_length(width if width is not None else "0.5d", d)
    setup = CGSetup(area=float(v["L"]) * float(v["W"]), gravity=(g * math.sin(phi), -g * math.cos(phi), 0.0),
                    d=d, rho_p=m / (math.pi * d**3 / 6), kernel=cgm.Kernel(kernel, w),
                    step=None if step is None else parse_length(step, d), axis=1, mass=m,
                    engine=rec["engine"], walls=("side_lo", "side_hi"), reevaluate=run_law(rec))
    return setup, rec, run


def run_law(rec: Mapping[str, Any]) -> Reevaluation | None:
    """The history-free contact law of a granflow run (``tangential = "coulomb"``), to
    re-evaluate its applied contact forces; None for a history law (Cundall spring)."""
    v, dv = rec["values"], rec["derived"]
    if v.get("tangential", "coulomb") != "coulomb":
        return None
    gamma_n = float(dv["gamma_n"] if v.get("gamma_n") is None else v["gamma_n"])
    law = CoulombLaw.of_engine(rec["engine"], kn=float(v["kn"]), gamma_n=gamma_n,
                               gamma_t=float(v.get("gamma_t") or 0.0), mu=float(v["mu"]))
    return Reevaluation(law, dt=float(dv["dt"]), fixed_radius=0.5 * float(v["d"]),
                        rotation=bool(v.get("rotation", True)))


def coarse_grain_run(run_dir: str | Path, *, width: str | float | None = None, kernel: str = "lucy",
                     step: str | float | None = None, window: tuple[float, float] | None = None,
                     n_blocks: int = N_BLOCKS) -> CGResult:
    """Coarse-grain a finished ``ssh-periodic`` run that wrote ``contacts.dump``
    (``contact_dump = true``) over ``window`` (s; default: the steady window, else the
    second half of the frames); ``width`` w (default 0.5d), ``step`` the slab width
    (default w/2)."""
    run_dir = Path(run_dir)
    setup, rec, run = run_setup(run_dir, width=width, kernel=kernel, step=step)
    rd = RunDir(run_dir)
    contacts = run_dir / CONTACT_FILE
    if not contacts.is_file():
        raise AnalysisError(f"{run_dir}: no {CONTACT_FILE}: run it with contact_dump = true "
                            "(the contact stress needs every contact's force and branch)")
    dt = float(rec["derived"]["dt"])
    how = "given"
    if window is None:
        from .dump import frame_offsets

        times = [fs.timestep * dt for fs in frame_offsets(rd.dump(rec))]
        window, how = _default_window(run_dir, dt, float(rec["values"]["L"]), times,
                                      float(rec["values"].get("steady_tol", 0.05)))
    pairs = _paired(iter_frames(rd.dump(rec), sort_by_id=False),
                    iter_contact_frames(contacts, engine=rec["engine"]), str(run_dir))
    head = {**provenance(rec, run), "window_choice": how}
    return _stream(pairs, setup, lambda a: a.timestep * dt, window, n_blocks, head)


def coarse_grain_dumps(atoms: str | Path, contacts: str | Path | None, *, engine: str,
                       setup: CGSetup, dt: float | None = None,
                       window: tuple[float, float] | None = None, n_blocks: int = N_BLOCKS) -> CGResult:
    """Coarse-grain any atom dump (columns id, x, y, z, vx, vy, vz and mass or radius) and
    its contact (local) dump of ``engine`` (:func:`contacts.iter_contact_frames`), both
    written at the same timesteps. Times are the frames' TIME item, else timestep × ``dt``;
    ``window`` in those times (default: every frame)."""
    def time_of(a: Frame) -> float:
        if a.time is not None:
            return float(a.time)
        if dt is None:
            raise AnalysisError(f"{atoms}: the dump has no TIME item: give the timestep dt")
        return a.timestep * dt

    if window is None:
        ts = [time_of(a) for a in iter_frames(atoms)]
        if not ts:
            raise AnalysisError(f"{atoms}: no frame")
        window = (min(ts), max(ts))
    cf = None if contacts is None else iter_contact_frames(contacts, engine=engine)
    pairs = _paired(iter_frames(atoms), cf, str(atoms))
    return _stream(pairs, setup, time_of, window, n_blocks,
                   {"atoms": str(atoms), "contacts": None if contacts is None else str(contacts),
                    "engine": engine, "window_choice": "given" if window else "all frames"})


def write_cg(result: CGResult, out_dir: str | Path, *, plots: bool = True) -> list[Path]:
    """cg.csv, cg_balance.csv, cg.json (and the figures) in ``out_dir``, each atomically."""
    from granflow.core.io import atomic_write_text, columns_csv

    out = Path(out_dir)
    out.mkdir(parents=True, exist_ok=True)
    paths = [out / "cg.csv", out / "cg_balance.csv", out / "cg.json"]
    atomic_write_text(paths[0], columns_csv(result.fields))
    atomic_write_text(paths[1], columns_csv(result.balance))
    atomic_write_text(paths[2], json.dumps(_finite(result.record), indent=2, default=_jsonable) + "\n")
    if plots:
        from . import cg_plots

        paths += cg_plots.cg_figures(result, out)
    return paths


def _finite(x):
    """``x`` with every non-finite float replaced by None (strict JSON)."""
    if isinstance(x, dict):
        return {k: _finite(v) for k, v in x.items()}
    if isinstance(x, (list, tuple)):
        return [_finite(v) for v in x]
    if isinstance(x, (float, np.floating)):
        return float(x) if math.isfinite(x) else None
    if isinstance(x, np.integer):
        return int(x)
    return x


def _jsonable(x):
    if isinstance(x, np.generic):
        return x.item()
    if isinstance(x, np.ndarray):
        return x.tolist()
    return float(x)


def campaign_mu_of_I(run_dirs: Sequence[str | Path], *, I_min: float = 1e-4) -> dict[str, Any]:
    """μ(I) points from the ``analysis/cg.csv`` of every run (dense slabs: ν > 0.3, inside
    the balance range, a d below the last matter, I > ``I_min``) and the fit
    :func:`rheology.fit_mu_of_I` over them."""
    import csv

    pts_I, pts_mu, pts_err, runs = [], [], [], []
    for rd in run_dirs:
        a = Path(rd) / "analysis"
        rec = json.loads((a / "cg.json").read_text())
        with open(a / "cg.csv") as fh:
            rows = list(csv.DictReader(fh))
        col = {k: np.array([float(r[k]) for r in rows]) for k in rows[0]} if rows else {}
        ax = rec["axis"]
        y = col.get(f"{ax}_m", np.zeros(0))
        dense = (col.get("nu", y * 0) > 0.3) & (y >= rec["momentum_balance"]["y_from_m"])
        if dense.any():
            dense &= y <= y[dense].max() - rec["d_m"]
        ok = dense & np.isfinite(col["I"]) & (col["I"] > I_min) & np.isfinite(col["mu"])
        pts_I += list(col["I"][ok])
        pts_mu += list(col["mu"][ok])
        pts_err += list(np.where(np.isfinite(col["mu_err"][ok]) & (col["mu_err"][ok] > 0),
                                 col["mu_err"][ok], np.nan))
        runs += [str(rd)] * int(ok.sum())
    err = np.asarray(pts_err, dtype=float)
    fill = np.nanmedian(err) if np.isfinite(err).any() else 0.01
    err = np.where(np.isfinite(err), err, fill)
    out: dict[str, Any] = {"I": pts_I, "mu": pts_mu, "mu_err": list(err), "run": runs}
    try:
        out["fit"] = rheology.fit_mu_of_I(pts_I, pts_mu, err).as_dict()
    except (ValueError, RuntimeError) as exc:
        out["fit"] = None
        out["fit_error"] = str(exc)
    return out


# --------------------------------------------------------------------------------------
# y–z fields between the side walls (granflow cg --yz)
# --------------------------------------------------------------------------------------


class _YZAccumulator:
    """Block sums of :func:`coarse_grain.frame_fields_yz` over the window (the grid fixed
    from the first frame: y up to its highest grain + 5 d, z across the walls)."""

    def __init__(self, setup: CGSetup, y_lo: float, y_hi: float, W: float, L: float,
                 window: tuple[float, float], n_blocks: int) -> None:
        self.setup, self.window, self.n_blocks, self.L = setup, window, n_blocks, L
        reach = setup.kernel.cutoff + 2 * setup.slab
        self.y_edges = cgm.uniform_edges(y_lo - reach, y_hi + 5 * setup.d + reach, setup.slab)
        self.z_edges = cgm.uniform_edges(-reach, W + reach, setup.slab)
        shape = (self.y_edges.size - 1, self.z_edges.size - 1)
        trail = {"rho": (), "p": (3,), "K": (3, 3), "sigma_c": (3, 3), "number": ()}
        self.sums = {k: np.zeros((n_blocks,) + shape + s) for k, s in trail.items()}
        self.frames = np.zeros(n_blocks, dtype=np.int64)
        self.force_source: set[str] = set()

    block_of = CGAccumulator.block_of

    def add(self, t: float, frame: Frame, contacts: ContactFrame | None) -> None:
        s = self.setup
        y, z = frame["y"], frame["z"]
        if y.size and y.max() > self.y_edges[-1] - s.kernel.cutoff:
            raise AnalysisError(f"a grain at y = {y.max():.4g} m is above the y-z grid (to "
                                f"{self.y_edges[-1]:.4g} m, from the first frame)")
        v = np.column_stack([frame["vx"], frame["vy"], frame["vz"]])
        kw: dict[str, Any] = {}
        if contacts is not None and contacts.n:
            yi, yj, known = cgm.ends_of_contacts(frame["id"], y, contacts.i, contacts.j, contacts.branch[:, 1])
            zi, zj, _ = cgm.ends_of_contacts(frame["id"], z, contacts.i, contacts.j, contacts.branch[:, 2])
            if known.any() and np.min(np.minimum(yi, yj)[known]) - s.kernel.cutoff < self.y_edges[0]:
                raise AnalysisError(f"a contact reaches y = {np.min(np.minimum(yi, yj)[known]):.4g} m, "
                                    "below the y-z grid")
            force, source = contact_forces_of(s, frame, contacts, _masses(frame, s))
            self.force_source.add(source)
            kw = dict(contact_i=np.column_stack([yi, zi])[known], contact_j=np.column_stack([yj, zj])[known],
                      force=force[known], branch=contacts.branch[known])
        f = cgm.frame_fields_yz(self.y_edges, self.z_edges, s.kernel, self.L, y=y, z=z,
                                mass=_masses(frame, s), v=v, **kw)
        b = self.block_of(t)
        for k, arr in f.as_dict().items():
            self.sums[k][b] += arr
        self.frames[b] += 1


def coarse_grain_yz_run(run_dir: str | Path, *, width: str | float | None = None, kernel: str = "lucy",
                        step: str | float | None = None, window: tuple[float, float] | None = None,
                        n_blocks: int = N_BLOCKS) -> CGResult:
    """The (y, z) fields of a finished ``ssh-periodic`` run between its side walls
    (:func:`coarse_grain.frame_fields_yz`: the kernel integrated along x over L), time-averaged
    over ``window`` (default as :func:`coarse_grain_run`) with block errors: ν, V, σ = σ^c + σ^k
    and μ = |σ_xy|/σ_yy per cell; ``fields`` are flat columns over the cells (y-major)."""
    run_dir = Path(run_dir)
    setup, rec, run = run_setup(run_dir, width=width, kernel=kernel, step=step)
    v = rec["values"]
    contacts = run_dir / CONTACT_FILE
    if not contacts.is_file():
        raise AnalysisError(f"{run_dir}: no {CONTACT_FILE}: run it with contact_dump = true")
    dt = float(rec["derived"]["dt"])
    rd = RunDir(run_dir)
    how = "given"
    if window is None:
        from .dump import frame_offsets

        times = [fs.timestep * dt for fs in frame_offsets(rd.dump(rec))]
        window, how = _default_window(run_dir, dt, float(v["L"]), times, float(v.get("steady_tol", 0.05)))
    acc = None
    for a, c in _paired(iter_frames(rd.dump(rec), sort_by_id=False),
                        iter_contact_frames(contacts, engine=rec["engine"]), str(run_dir)):
        t = a.timestep * dt
        if not window[0] <= t <= window[1]:
            continue
        if acc is None:
            y = a["y"]
            acc = _YZAccumulator(setup, float(y.min()) - setup.d, float(y.max()), float(v["W"]), float(v["L"]),
                                 window, n_blocks)
        acc.add(t, a, c)
    if acc is None:
        raise AnalysisError(f"{run_dir}: no frame in the window {window}")
    yc = 0.5 * (acc.y_edges[1:] + acc.y_edges[:-1])
    zc = 0.5 * (acc.z_edges[1:] + acc.z_edges[:-1])

    def which(f):
        rho, p, K = f["rho"], f["p"], f["K"]
        with np.errstate(invalid="ignore", divide="ignore"):
            inv = np.where(rho > 0, 1.0 / np.where(rho > 0, rho, 1.0), np.nan)
            V = p * inv[..., None]
            sk = K - p[..., :, None] * p[..., None, :] * np.nan_to_num(inv)[..., None, None]
            sig = f["sigma_c"] + sk
            mu = np.where(sig[..., 1, 1] > 0, np.abs(sig[..., 0, 1]) / sig[..., 1, 1], np.nan)
        out = {"nu": rho / setup.rho_p, **{f"v{a}": V[..., k] for k, a in enumerate(_AXES)}}
        for a, b in ("xx", "yy", "zz", "xy", "xz", "yz"):
            i, j = _AXES.index(a), _AXES.index(b)
            out[f"sigma_{a}{b}"] = sig[..., i, j]
        out["mu"] = mu
        return out

    mean, err = _block_values(acc, which)
    Y, Z = np.meshgrid(yc, zc, indexing="ij")
    syy = np.abs(np.nan_to_num(mean["sigma_yy"]))
    live = ((mean["nu"] > 0) | (syy > 1e-12 * np.max(syy, initial=0.0))).any(axis=1)  # base contacts: stress, no grain
    k = np.flatnonzero(live)
    sl = slice(k[0], k[-1] + 1) if k.size else slice(0, 0)
    fields: dict[str, np.ndarray] = {"y_m": Y[sl].ravel(), "z_m": Z[sl].ravel(),
                                     "y_d": Y[sl].ravel() / setup.d, "z_d": Z[sl].ravel() / setup.d}
    for name in mean:
        fields[name] = np.asarray(mean[name])[sl].ravel()
        fields[f"{name}_err"] = np.asarray(err[name])[sl].ravel()
    record = {**provenance(rec, run), "window_choice": how, "window_s": list(window),
              "frames": int(acc.frames.sum()), "kernel": setup.kernel.name, "width_d": setup.kernel.width / setup.d,
              "cell_d": setup.slab / setup.d, "grid": [int(sl.stop - sl.start), int(zc.size)], "d_m": setup.d,
              "branch_quadrature": f"{cgm.YZ_BRANCH_POINTS}-point Gauss-Legendre along each branch "
                                   "(the 2D line integral is not separable; ~1e-4 of the exact 1D profile)",
              "walls": "no wall correction: fields within c of a wall are smoothed across it",
              "contact_forces": {"source": sorted(acc.force_source)},
              "units": {k: FIELD_UNITS.get(k, "") for k in fields if not k.endswith("_err")}}
    return CGResult(record, fields)


def write_cg_yz(result: CGResult, out_dir: str | Path, *, plots: bool = True) -> list[Path]:
    """cg_yz.csv and cg_yz.json (and cg_yz.png) in ``out_dir``, each atomically."""
    from granflow.core.io import atomic_write_text, columns_csv

    out = Path(out_dir)
    out.mkdir(parents=True, exist_ok=True)
    paths = [out / "cg_yz.csv", out / "cg_yz.json"]
    atomic_write_text(paths[0], columns_csv(result.fields))
    atomic_write_text(paths[1], json.dumps(_finite(result.record), indent=2, default=_jsonable) + "\n")
    if plots:
        from . import cg_plots

        paths.append(cg_plots.yz_figure(result, out / "cg_yz.png"))
    return paths
