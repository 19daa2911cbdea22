"""Coarse-grained continuum fields of a granular flow along one axis (Goldhirsch 2010,
Weinhart et al. 2012): mass and momentum density, velocity, kinetic and contact stress,
external force density, and the momentum balance they satisfy.

Frame of reference: the periodic SSH cell (thesis §5.2.2): x along the flow (periodic,
length L), y normal to the base, z across between side walls at z = 0 and z = W;
profiles are along y, the kernel integrated over the cross-section A = L·W, so the 1D
kernel ψ(y) (∫ψ dy = 1) gives fields per unit volume once divided by A.

Kernels (:class:`Kernel`), both of standard deviation ``width`` = w:
  Lucy   ψ(u) = 5/(4c) (1 + 3|u|/c)(1 − |u|/c)³ for |u| < c, c = √(21/2) w ≈ 3.24 w;
  Gaussian ψ(u) ∝ exp(−u²/2w²), truncated at |u| < c = 3w and renormalised.
Both have compact support, so every grain's mass lies inside a grid reaching c past the
outermost grain. No boundary correction (no mirror): the grid runs below the base and
above the surface, so Σ_k ρ_k Δ A is the total mass to rounding, and the fields within c
of the base are the smoothed ones (they read low there; use them from c above the base).

Fields are BIN AVERAGES over slabs [e_k, e_{k+1}) of the kernel fields (exact for any
slab width Δ, thanks to the kernel's antiderivatives Φ(u) = ∫ψ and Ψ(u) = ∫Φ):

  ρ_k   = (1/A) Σ_i m_i ψ̄_ik,           ψ̄_ik = [Φ(e_{k+1} − y_i) − Φ(e_k − y_i)] / Δ
  p_k   = (1/A) Σ_i m_i v_i ψ̄_ik,        V = p / ρ
  K_k   = (1/A) Σ_i m_i v_i ⊗ v_i ψ̄_ik  (momentum flux of the grains' motion)
  σ^k   = K − ρ V ⊗ V                    (kinetic stress, fluctuations about the CG field)
  σ^c_ab,k = (1/A) Σ_c f_a b_b λ̄_ck,     λ̄_ck = (1/Δ)∫_bin ∫_0^1 ψ(y − y_i + s b_y) ds dy
         = [Ψ(e_{k+1} − y_j) − Ψ(e_k − y_j) − Ψ(e_{k+1} − y_i) + Ψ(e_k − y_i)] / (b_y Δ)
  b_k   = (1/A) Σ_i F^ext_i ψ̄_ik         (external force density: side walls, ...)

for contact c between grains i and j, f the force ON i FROM j, b = x_i − x_j (minimum
image), each contact counted once; λ̄ → ψ̄ at the branch mid-point as b_y → 0. Sign
convention: COMPRESSIVE POSITIVE (granular rheology's), σ = σ^c + σ^k; a contact that
pushes i away from j has f·b > 0. Then the momentum balance of a steady flow uniform in x
and integrated over z reads

  ∂σ_ay/∂y = ρ g_a + b_a,   i.e.  ∂σ_yy/∂y = −ρ g cos φ + b_y,  ∂σ_xy/∂y = ρ g sin φ + b_x

(σ_xy < 0 under this convention; b_x < 0 is the side walls' friction per unit volume) and
its integral from the top, σ_ay(y) = −∫_y^∞ (ρ g_a + b_a) dy'. For one frame of a static
packing the integral form holds EXACTLY at the slab edges (:func:`point_weights`), which
:func:`momentum_balance` uses.

Pure functions: arrays in, arrays out; no file I/O.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np
from scipy import sparse
from scipy.special import erf

__all__ = [
    "Kernel", "uniform_edges", "grain_weights", "contact_weights", "point_weights",
    "contact_point_weights", "FrameFields", "frame_fields", "contact_stress",
    "kinetic_stress", "velocity", "momentum_balance", "Balance", "ends_of_contacts",
    "FieldsYZ", "frame_fields_yz",
]

#: Below |b_y| = this × w a contact's line integral is taken at its mid-point
#: (error O(b_y²/w²) ≈ 1e-12; the difference form would lose digits to cancellation).
_FLAT_BRANCH = 1e-6
#: Largest (item, slab) pairs evaluated at once (memory: a few tens of MB).
_CHUNK_PAIRS = 4_000_000
_LUCY_C = math.sqrt(21.0 / 2.0)  # c / w for the Lucy kernel of standard deviation w
_GAUSS_C = 3.0


@dataclass(frozen=True)
class Kernel:
    """A 1D coarse-graining kernel of standard deviation ``width`` (m): ``"lucy"`` or
    ``"gaussian"`` (module docstring). ``psi`` ψ(u), ``Phi`` Φ(u) = ∫_{-∞}^u ψ,
    ``Psi`` Ψ(u) = ∫_{-∞}^u Φ (Ψ(u) = u for u ≥ c, 0 for u ≤ −c)."""

    name: str = "lucy"
    width: float = 0.0

    def __post_init__(self) -> None:
        if self.name not in ("lucy", "gaussian"):
            raise ValueError(f"kernel must be 'lucy' or 'gaussian', got {self.name!r}")
        if not (self.width > 0 and math.isfinite(self.width)):
            raise ValueError(f"kernel width must be a positive length, got {self.width!r}")

    @property
    def cutoff(self) -> float:
        """c: ψ(u) = 0 for |u| ≥ c."""
        return self.width * (_LUCY_C if self.name == "lucy" else _GAUSS_C)

    # K(s) = ∫_0^s ψ and H(s) = ∫_0^s K for 0 ≤ s ≤ c (ψ even)
    def _kh(self, s: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        c = self.cutoff
        s = np.minimum(s, c)
        if self.name == "lucy":
            x = s / c
            k = 1.25 * (x - 2 * x**3 + 2 * x**4 - 0.6 * x**5)
            h = 1.25 * c * (0.5 * x**2 - 0.5 * x**4 + 0.4 * x**5 - x**6 / 10.0)
        else:
            a = math.sqrt(2.0) * self.width
            z = erf(c / a)
            k = erf(s / a) / (2 * z)
            h = (s * erf(s / a) + a / math.sqrt(math.pi) * (np.exp(-(s / a) ** 2) - 1.0)) / (2 * z)
        return k, h

    def psi(self, u) -> np.ndarray:
        u = np.abs(np.asarray(u, dtype=float))
        c = self.cutoff
        if self.name == "lucy":
            x = np.minimum(u / c, 1.0)
            out = 1.25 / c * (1 + 3 * x) * (1 - x) ** 3
        else:
            w = self.width
            out = np.exp(-0.5 * (u / w) ** 2) / (math.sqrt(2 * math.pi) * w * erf(c / (math.sqrt(2) * w)))
        return np.where(u < c, out, 0.0)

    def Phi(self, u) -> np.ndarray:
        u = np.asarray(u, dtype=float)
        k, _ = self._kh(np.abs(u))
        return 0.5 + np.sign(u) * k

    def Psi(self, u) -> np.ndarray:
        u = np.asarray(u, dtype=float)
        c = self.cutoff
        s = np.abs(u)
        _, h = self._kh(s)
        _, hc = self._kh(np.array(c))
        h = h + 0.5 * np.maximum(s - c, 0.0)
        return 0.5 * c - hc + 0.5 * u + h


def uniform_edges(lo: float, hi: float, step: float) -> np.ndarray:
    """Slab edges lo, lo + Δ, ... reaching at least ``hi``."""
    if not step > 0:
        raise ValueError(f"slab width must be positive, got {step!r}")
    n = max(1, int(math.ceil((hi - lo) / step - 1e-9)))
    return lo + step * np.arange(n + 1)


def _check_uniform(edges) -> tuple[np.ndarray, float]:
    edges = np.asarray(edges, dtype=float)
    if edges.ndim != 1 or edges.size < 2:
        raise ValueError("edges must be a 1-D array of at least 2 slab boundaries")
    step = (edges[-1] - edges[0]) / (edges.size - 1)
    if not (step > 0 and np.allclose(np.diff(edges), step, rtol=1e-9, atol=0.0)):
        raise ValueError("edges must be evenly spaced and increasing")
    return edges, step


def _pairs(lo: np.ndarray, hi: np.ndarray, edges: np.ndarray, step: float, n_slots: int):
    """For items spanning [lo, hi] (kernel support included): chunks of (item index,
    slot index) pairs covering every slot that may be nonzero; slots are slabs
    (n_slots = edges − 1) or edges (n_slots = edges)."""
    first = np.clip(np.floor((lo - edges[0]) / step).astype(np.int64) - 1, 0, n_slots - 1)
    last = np.clip(np.ceil((hi - edges[0]) / step).astype(np.int64) + 1, 0, n_slots - 1)
    span = int(np.max(last - first) + 1) if lo.size else 1
    chunk = max(1, _CHUNK_PAIRS // span)
    offsets = np.arange(span)
    for start in range(0, lo.size, chunk):
        sl = slice(start, min(start + chunk, lo.size))
        k = first[sl, None] + offsets
        keep = k <= last[sl, None]
        item = np.broadcast_to(np.arange(sl.start, sl.stop)[:, None], k.shape)
        yield item[keep], k[keep]


def _matrix(rows, cols, vals, shape) -> sparse.csr_matrix:
    return sparse.csr_matrix((vals, (rows, cols)), shape=shape)


def grain_weights(y, edges, kernel: Kernel) -> sparse.csr_matrix:
    """ψ̄_ki = [Φ(e_{k+1} − y_i) − Φ(e_k − y_i)] / Δ: the bin average of each grain's
    kernel (a sparse (slabs, grains) matrix). Σ_k ψ̄_ki Δ = 1 for a grain at least c inside
    the grid."""
    edges, step = _check_uniform(edges)
    y = np.asarray(y, dtype=float).ravel()
    c = kernel.cutoff
    rows, cols, vals = [], [], []
    for i, k in _pairs(y - c, y + c, edges, step, edges.size - 1):
        yi = y[i]
        vals.append((kernel.Phi(edges[k + 1] - yi) - kernel.Phi(edges[k] - yi)) / step)
        rows.append(k)
        cols.append(i)
    return _assemble(rows, cols, vals, (edges.size - 1, y.size))


def _assemble(rows, cols, vals, shape):
    if not rows:
        return sparse.csr_matrix(shape)
    return _matrix(np.concatenate(rows), np.concatenate(cols), np.concatenate(vals), shape)


def contact_weights(y_i, y_j, edges, kernel: Kernel) -> sparse.csr_matrix:
    """λ̄_kc: the bin average of ∫_0^1 ψ(y − y_i + s b_y) ds, b_y = y_i − y_j, for each
    contact's branch from y_i to y_j (a sparse (slabs, contacts) matrix); Σ_k λ̄_kc Δ = 1."""
    edges, step = _check_uniform(edges)
    yi_all = np.asarray(y_i, dtype=float).ravel()
    yj_all = np.asarray(y_j, dtype=float).ravel()
    c = kernel.cutoff
    flat = _FLAT_BRANCH * kernel.width
    rows, cols, vals = [], [], []
    for n, k in _pairs(np.minimum(yi_all, yj_all) - c, np.maximum(yi_all, yj_all) + c,
                       edges, step, edges.size - 1):
        yi, yj = yi_all[n], yj_all[n]
        by = yi - yj
        lo, hi = edges[k], edges[k + 1]
        is_flat = np.abs(by) < flat
        safe = np.where(is_flat, 1.0, by)
        line = (kernel.Psi(hi - yj) - kernel.Psi(lo - yj) - kernel.Psi(hi - yi) + kernel.Psi(lo - yi)) / (safe * step)
        mid = 0.5 * (yi + yj)
        point = (kernel.Phi(hi - mid) - kernel.Phi(lo - mid)) / step
        vals.append(np.where(is_flat, point, line))
        rows.append(k)
        cols.append(n)
    return _assemble(rows, cols, vals, (edges.size - 1, yi_all.size))


def point_weights(y, points, kernel: Kernel) -> sparse.csr_matrix:
    """ψ(p_k − y_i) at given evenly spaced ``points`` (a sparse (points, grains) matrix)."""
    points, step = _check_uniform(points)
    y = np.asarray(y, dtype=float).ravel()
    c = kernel.cutoff
    rows, cols, vals = [], [], []
    for i, k in _pairs(y - c, y + c, points, step, points.size):
        vals.append(kernel.psi(points[k] - y[i]))
        rows.append(k)
        cols.append(i)
    return _assemble(rows, cols, vals, (points.size, y.size))


def contact_point_weights(y_i, y_j, points, kernel: Kernel) -> sparse.csr_matrix:
    """∫_0^1 ψ(p_k − y_i + s b_y) ds = [Φ(p_k − y_j) − Φ(p_k − y_i)] / b_y at ``points``
    (a sparse (points, contacts) matrix; ψ at the mid-point when b_y → 0)."""
    points, step = _check_uniform(points)
    yi_all = np.asarray(y_i, dtype=float).ravel()
    yj_all = np.asarray(y_j, dtype=float).ravel()
    c = kernel.cutoff
    flat = _FLAT_BRANCH * kernel.width
    rows, cols, vals = [], [], []
    for n, k in _pairs(np.minimum(yi_all, yj_all) - c, np.maximum(yi_all, yj_all) + c,
                       points, step, points.size):
        yi, yj = yi_all[n], yj_all[n]
        by = yi - yj
        p = points[k]
        is_flat = np.abs(by) < flat
        line = (kernel.Phi(p - yj) - kernel.Phi(p - yi)) / np.where(is_flat, 1.0, by)
        vals.append(np.where(is_flat, kernel.psi(p - 0.5 * (yi + yj)), line))
        rows.append(k)
        cols.append(n)
    return _assemble(rows, cols, vals, (points.size, yi_all.size))


# --------------------------------------------------------------------------------------
# fields of one frame
# --------------------------------------------------------------------------------------


def atom_rows(ids, q) -> np.ndarray:
    """The row of each id of ``q`` among the atoms' ``ids``, −1 where it is not there (a
    fixed base grain left out of the atom dump)."""
    ids = np.asarray(ids).astype(np.int64).ravel()
    q = np.asarray(q).astype(np.int64).ravel()
    if ids.size == 0:
        return np.full(q.size, -1)
    order = np.argsort(ids, kind="stable")
    row = order[np.minimum(np.searchsorted(ids[order], q), ids.size - 1)]
    return np.where(ids[row] == q, row, -1)


def ends_of_contacts(ids, y, i, j, branch_y) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """(y_i, y_j, known) of each contact from the atoms' ``ids`` and heights ``y``: an end
    not among the atoms (a fixed base grain left out of the dump) is placed by the branch,
    y_j = y_i − b_y; ``known`` is False where neither end is among the atoms."""
    y = np.asarray(y, dtype=float).ravel()

    def find(q) -> tuple[np.ndarray, np.ndarray]:
        row = atom_rows(ids, q)
        ok = row >= 0
        return np.where(ok, y[np.clip(row, 0, None)] if y.size else np.nan, np.nan), ok

    yi, oki = find(i)
    yj, okj = find(j)
    by = np.asarray(branch_y, dtype=float).ravel()
    yi = np.where(oki, yi, yj + by)
    yj = np.where(okj, yj, yi - by)
    return yi, yj, oki | okj


@dataclass(frozen=True, eq=False)
class FrameFields:
    """The bin-averaged fields of one frame (per unit volume; module docstring):
    ``rho`` (n,), ``p`` (n, 3), ``K`` (n, 3, 3) = Σ m v⊗v ψ̄/A, ``sigma_c`` (n, 3, 3)
    (compressive positive, [a, b] = Σ f_a b_b), ``b`` (n, 3) external force density,
    ``number`` (n,) grains per volume; at the slab EDGES (point values) ``edge_sigma_c``
    (n+1, 3) = σ^c_ay and ``edge_K`` (n+1, 3) = K_ay, for the momentum balance."""

    edges: np.ndarray
    rho: np.ndarray
    p: np.ndarray
    K: np.ndarray
    sigma_c: np.ndarray
    b: np.ndarray
    number: np.ndarray
    edge_sigma_c: np.ndarray
    edge_K: np.ndarray

    def as_dict(self) -> dict[str, np.ndarray]:
        return {k: getattr(self, k) for k in ("rho", "p", "K", "sigma_c", "b", "number",
                                               "edge_sigma_c", "edge_K")}


def _ramp_free(kernel: Kernel, u: np.ndarray) -> tuple[np.ndarray, np.ndarray, np.ndarray, np.ndarray]:
    """ψ(u), Φ(u), F(u) = Φ(u) − H(u) and G(u) = Ψ(u) − max(u, 0) in one pass (H the step,
    ½ at 0). F (odd) and G (even) vanish for |u| ≥ c, unlike Φ and Ψ: a line weight splits
    into a G part per END of the branch plus the branch's own slab overlap (:func:`frame_fields`).
    Lucy in Horner form: K(x) = ∫_0^s ψ, H(x) = ∫_0^s K, x = s/c."""
    c = kernel.cutoff
    s = np.minimum(np.abs(u), c)
    inside = np.abs(u) < c
    sign = np.sign(u)
    if kernel.name == "lucy":
        x = s / c
        x2 = x * x
        psi = 1.25 / c * (1.0 + x2 * (-6.0 + x * (8.0 - 3.0 * x)))
        k = 1.25 * x * (1.0 + x2 * (-2.0 + x * (2.0 - 0.6 * x)))
        h = 1.25 * c * x2 * (0.5 + x2 * (-0.5 + x * (0.4 - 0.1 * x)))
        hc = 1.25 * c * 0.3
    else:
        k, h = kernel._kh(s)
        _, hc = kernel._kh(np.array(c))
        psi = kernel.psi(s)
    psi = np.where(inside, psi, 0.0)
    Phi = 0.5 + sign * k
    F = np.where(inside, sign * (k - 0.5), 0.0)
    G = np.where(inside, 0.5 * (c - s) - (hc - h), 0.0)
    return psi, Phi, F, G


def _columns(data: np.ndarray, rows: np.ndarray, n_rows: int) -> sparse.csc_matrix:
    """A (n_rows, m) matrix whose column q holds data[q, :] at rows[q, :] (rows outside
    [0, n_rows) dropped: their data set to 0)."""
    ok = (rows >= 0) & (rows < n_rows)
    m, span = data.shape
    return sparse.csc_matrix((np.where(ok, data, 0.0).ravel(), np.where(ok, rows, 0).ravel(),
                              np.arange(0, m * span + 1, span)), shape=(n_rows, m))


def _group(index: np.ndarray, values: np.ndarray, n: int) -> np.ndarray:
    """Σ of ``values`` rows sharing an ``index`` (n groups): (n, columns)."""
    if values.shape[1] == 0 or index.size == 0:
        return np.zeros((n, values.shape[1]))
    return np.column_stack([np.bincount(index, weights=values[:, q], minlength=n) for q in range(values.shape[1])])


def _height_sums(edges, step, kernel, h, point_bins, point_edges, end_bins, end_edges):
    """Kernel sums over the distinct heights ``h`` of a frame's items, the kernel's tables
    evaluated once per height at the S = ⌈2c/Δ⌉ + 2 edges its support touches:
    slabs Σ_h [point_bins_h ΔΦ_h + end_bins_h ΔG_h] / Δ and edges Σ_h [point_edges_h ψ_h +
    end_edges_h F_h] (values already summed per height)."""
    n_e = edges.size
    span = int(math.ceil(2 * kernel.cutoff / step)) + 2
    slabs = np.zeros((n_e - 1, point_bins.shape[1]))
    slabs_end = np.zeros((n_e - 1, end_bins.shape[1]))
    at_edges = np.zeros((n_e, point_edges.shape[1]))
    at_edges_end = np.zeros((n_e, end_edges.shape[1]))
    chunk = max(1, _CHUNK_PAIRS // span)
    off = np.arange(span)
    for a in range(0, h.size, chunk):
        sl = slice(a, a + chunk)
        k = np.floor((h[sl] - kernel.cutoff - edges[0]) / step).astype(np.int64)[:, None] + off
        e = np.where((k >= 0) & (k < n_e), edges[np.clip(k, 0, n_e - 1)], edges[0] + k * step)
        psi, Phi, F, G = _ramp_free(kernel, e - h[sl, None])
        rows = k[:, :-1]
        slabs += _columns(np.diff(Phi, axis=1) / step, rows, n_e - 1) @ point_bins[sl]
        slabs_end += _columns(np.diff(G, axis=1) / step, rows, n_e - 1) @ end_bins[sl]
        at_edges += _columns(psi, k, n_e) @ point_edges[sl]
        at_edges_end += _columns(F, k, n_e) @ end_edges[sl]
    return slabs, slabs_end, at_edges, at_edges_end


def _branch_sums(edges, step, y_i, y_j, v_bins, v_edges):
    """The ramp part of the contacts' line weights (:func:`frame_fields`): slabs
    Σ_c v_bins_c · |slab ∩ [y_j, y_i]| / (|b_y| Δ) and edges Σ_c v_edges_c ·
    [sgn(e − y_j) − sgn(e − y_i)] / (2 b_y) (1/|b_y| on the edges the branch crosses)."""
    n_e = edges.size
    bot, top = np.minimum(y_i, y_j), np.maximum(y_i, y_j)
    first = np.floor((bot - edges[0]) / step).astype(np.int64)
    last = np.floor((top - edges[0]) / step).astype(np.int64)
    span = int(np.max(last - first)) + 2 if y_i.size else 1
    k = first[:, None] + np.arange(span + 1)
    e = np.where((k >= 0) & (k < n_e), edges[np.clip(k, 0, n_e - 1)], edges[0] + k * step)
    by = y_i - y_j
    overlap = np.clip(np.minimum(e[:, 1:], top[:, None]) - np.maximum(e[:, :-1], bot[:, None]), 0.0, None)
    slabs = _columns(overlap / (np.abs(by)[:, None] * step), k[:, :-1], n_e - 1) @ v_bins
    cross = (np.sign(e - y_j[:, None]) - np.sign(e - y_i[:, None])) / (2.0 * by[:, None])
    return slabs, _columns(cross, k, n_e) @ v_edges


def frame_fields(edges, kernel: Kernel, area: float, *, y, mass, v,
                 contact_y_i=None, contact_y_j=None, force=None, branch=None,
                 external=None, external_y=None, axis: int = 1) -> FrameFields:
    """Every field of one frame on slabs ``edges`` (evenly spaced; fields at the edges
    too). Grains: heights ``y`` (n,), masses ``mass`` (n,) or scalar, velocities ``v``
    (n, 3). Contacts (optional): heights of both ends, ``force`` (c, 3) on i from j,
    ``branch`` (c, 3) = x_i − x_j. External forces (optional): ``external`` (e, 3) at heights
    ``external_y`` (e,) (side-wall contacts: the grain's height). ``area`` = A (m²).
    ``axis``: the profile's axis among the vector components (1: y; heights are the
    coordinates along it, and the edge fields are σ_a,axis and K_a,axis).

    The same numbers as the sparse weights (:func:`grain_weights`, :func:`contact_weights`,
    :func:`point_weights`, :func:`contact_point_weights`) to rounding, computed so that the
    kernel is evaluated once per DISTINCT height (grains, contact ends and wall contacts
    share them): with Ψ = G + max(u, 0) and Φ = F + H (G, F vanish beyond c), a contact's
    slab weight [ΔΨ(·−y_j) − ΔΨ(·−y_i)]/(b_y Δ) is [ΔG_j − ΔG_i]/(b_y Δ) (a term per end,
    summed per height before the kernel is applied) plus |slab ∩ branch|/(|b_y| Δ), and its
    edge weight [F_j − F_i]/b_y plus 1/|b_y| where the branch crosses the edge. Sums are
    sparse matrix products (one column per height)."""
    edges, step = _check_uniform(edges)
    y = np.asarray(y, dtype=float).ravel()
    m = np.broadcast_to(np.asarray(mass, dtype=float), y.shape)
    v = np.asarray(v, dtype=float).reshape(y.size, 3)
    n = edges.size - 1
    mv = m[:, None] * v
    mvv = (mv[:, :, None] * v[:, None, :]).reshape(y.size, 9)
    grain_bins = np.column_stack([m, mv, mvv, np.ones(y.size)])  # ρ, p, K, number
    grain_edges = mvv.reshape(y.size, 3, 3)[:, :, axis]
    have_c = force is not None and len(force)
    if have_c:
        f = np.asarray(force, dtype=float).reshape(-1, 3)
        bvec = np.asarray(branch, dtype=float).reshape(-1, 3)
        c_bins = (f[:, :, None] * bvec[:, None, :]).reshape(-1, 9)
        c_edges = f * bvec[:, axis:axis + 1]
        yi = np.asarray(contact_y_i, dtype=float).ravel()
        yj = np.asarray(contact_y_j, dtype=float).ravel()
    else:
        c_bins, c_edges, yi, yj = np.zeros((0, 9)), np.zeros((0, 3)), np.zeros(0), np.zeros(0)
    by = yi - yj
    flat = np.abs(by) < _FLAT_BRANCH * kernel.width  # (nearly) horizontal: the kernel at the mid-point
    line = ~flat
    if external is not None and len(external):
        ext = np.asarray(external, dtype=float).reshape(-1, 3)
        ext_y = np.asarray(external_y, dtype=float).ravel()
    else:
        ext, ext_y = np.zeros((0, 3)), np.zeros(0)
    mid = 0.5 * (yi[flat] + yj[flat])
    yi_l, yj_l = yi[line], yj[line]
    heights, where = np.unique(np.concatenate([y, ext_y, mid, yi_l, yj_l]), return_inverse=True)
    nh = heights.size
    cut = np.cumsum([y.size, ext_y.size, mid.size, yi_l.size])
    w_g, w_e, w_f, w_i, w_j = np.split(where.ravel(), cut)
    # Point items (grains, wall contacts, flat branches): columns [grains 14 | ext 3 | contacts 9].
    point_bins = np.zeros((nh, 26))
    point_bins[:, :14] = _group(w_g, grain_bins, nh)
    point_bins[:, 14:17] = _group(w_e, ext, nh)
    point_bins[:, 17:] = _group(w_f, c_bins[flat], nh)
    point_edges = np.zeros((nh, 6))
    point_edges[:, :3] = _group(w_g, grain_edges, nh)
    point_edges[:, 3:] = _group(w_f, c_edges[flat], nh)
    # Branch ends: + v/b_y at y_j, − v/b_y at y_i.
    inv = 1.0 / by[line]
    vb, ve = c_bins[line] * inv[:, None], c_edges[line] * inv[:, None]
    end_bins = _group(np.concatenate([w_j, w_i]), np.concatenate([vb, -vb]), nh)
    end_edges = _group(np.concatenate([w_j, w_i]), np.concatenate([ve, -ve]), nh)
    slabs, slabs_end, at_edges, at_edges_end = _height_sums(edges, step, kernel, heights, point_bins,
                                                            point_edges, end_bins, end_edges)
    sc_bins = slabs[:, 17:] + slabs_end
    sc_edges = at_edges[:, 3:] + at_edges_end
    if line.any():
        rb, re_ = _branch_sums(edges, step, yi_l, yj_l, c_bins[line], c_edges[line])
        sc_bins += rb
        sc_edges += re_
    bins = slabs[:, :14] / area
    rho, p, K, number = bins[:, 0], bins[:, 1:4], bins[:, 4:13].reshape(n, 3, 3), bins[:, 13]
    edge_K = at_edges[:, :3] / area
    sigma_c = sc_bins.reshape(n, 3, 3) / area
    edge_sigma_c = sc_edges / area
    b = slabs[:, 14:17] / area
    return FrameFields(edges, rho, p, K, sigma_c, b, number, edge_sigma_c, edge_K)


def contact_stress(edges, kernel: Kernel, area: float, y_i, y_j, force, branch) -> np.ndarray:
    """σ^c (slabs, 3, 3), compressive positive: (1/A) Σ_c f_a b_b λ̄_kc (module docstring)."""
    edges, _ = _check_uniform(edges)
    f = np.asarray(force, dtype=float).reshape(-1, 3)
    bvec = np.asarray(branch, dtype=float).reshape(-1, 3)
    C = contact_weights(y_i, y_j, edges, kernel) / area
    return (C @ (f[:, :, None] * bvec[:, None, :]).reshape(-1, 9)).reshape(-1, 3, 3)


def velocity(rho, p) -> np.ndarray:
    """V = p / ρ (NaN where ρ = 0)."""
    rho = np.asarray(rho, dtype=float)
    with np.errstate(invalid="ignore", divide="ignore"):
        return np.where(rho[:, None] > 0, p / np.where(rho > 0, rho, 1.0)[:, None], np.nan)


def kinetic_stress(rho, p, K) -> np.ndarray:
    """σ^k = K − ρ V⊗V = K − p⊗p/ρ (Weinhart 2012: fluctuations about the CG velocity;
    of time-averaged ρ, p, K: fluctuations about the time-averaged field). 0 where ρ = 0."""
    rho = np.asarray(rho, dtype=float)
    p = np.asarray(p, dtype=float)
    with np.errstate(invalid="ignore", divide="ignore"):
        inv = np.where(rho > 0, 1.0 / np.where(rho > 0, rho, 1.0), 0.0)
    return np.asarray(K, dtype=float) - p[:, :, None] * p[:, None, :] * inv[:, None, None]


@dataclass(frozen=True)
class Balance:
    """The momentum balance σ_ay(e) = −∫_e^top (ρ g_a + b_a) dy' at the slab edges in
    [y_lo, y_hi] (integral form, module docstring): ``stress`` (edges, 3) the measured
    σ_ay (contact + momentum flux), ``predicted`` (edges, 3), ``y`` the edges used, and
    the relative residuals ``rel_residual`` (3,) = rms(stress − predicted) / rms(predicted)
    per component a = x, y, z (NaN where the prediction is zero)."""

    y: np.ndarray
    stress: np.ndarray
    predicted: np.ndarray
    rel_residual: np.ndarray


def momentum_balance(edges, rho, b, edge_sigma_c, edge_K, gravity, *, y_lo: float,
                     y_hi: float | None = None) -> Balance:
    """Check ∂σ_ay/∂y = ρ g_a + b_a (compressive positive) in its integral form from the
    grid's top: σ_ay(e_k) = −Σ_{k' ≥ k} Δ (ρ̄_k' g_a + b̄_k'), exact (bin averages) for a
    static frame, for time averages of a steady flow up to ∂p/∂t. ``edge_K`` (the momentum
    flux K_ay = Σ m v_a v_y ψ/A) is added to ``edge_sigma_c``. ``gravity`` (3,) in m/s²;
    the edges kept are y_lo ≤ e ≤ y_hi (y_lo: c above the base, where its fixed grains'
    reactions enter)."""
    edges, step = _check_uniform(edges)
    src = np.asarray(rho, dtype=float)[:, None] * np.asarray(gravity, dtype=float)[None, :] + np.asarray(b, dtype=float)
    above = np.concatenate([np.cumsum((src * step)[::-1], axis=0)[::-1], np.zeros((1, 3))])
    predicted = -above
    stress = np.asarray(edge_sigma_c, dtype=float) + np.asarray(edge_K, dtype=float)
    keep = (edges >= y_lo) & (edges <= (edges[-1] if y_hi is None else y_hi))
    d = stress[keep] - predicted[keep]
    scale = np.sqrt(np.mean(predicted[keep] ** 2, axis=0))
    with np.errstate(invalid="ignore", divide="ignore"):
        rel = np.where(scale > 0, np.sqrt(np.mean(d**2, axis=0)) / np.where(scale > 0, scale, 1.0), np.nan)
    return Balance(edges[keep], stress[keep], predicted[keep], rel)


# --------------------------------------------------------------------------------------
# y–z fields between the side walls
# --------------------------------------------------------------------------------------

#: Gauss–Legendre points of a branch's line integral in 2D (:func:`frame_fields_yz`).
YZ_BRANCH_POINTS = 5


@dataclass(frozen=True, eq=False)
class FieldsYZ:
    """Cell averages on the (y, z) grid ``y_edges`` × ``z_edges``, per unit volume (the
    kernel integrated over the periodic length along x): ``rho`` (ny, nz), ``p`` (ny, nz, 3),
    ``K`` (ny, nz, 3, 3), ``sigma_c`` (ny, nz, 3, 3), ``number`` (ny, nz)."""

    y_edges: np.ndarray
    z_edges: np.ndarray
    rho: np.ndarray
    p: np.ndarray
    K: np.ndarray
    sigma_c: np.ndarray
    number: np.ndarray

    def as_dict(self) -> dict[str, np.ndarray]:
        return {k: getattr(self, k) for k in ("rho", "p", "K", "sigma_c", "number")}


def _bin_averages(kernel: Kernel, edges: np.ndarray, step: float, h: np.ndarray):
    """First slab index (n,) and the bin averages ψ̄ = ΔΦ/Δ (n, S) over S = ⌈2c/Δ⌉ + 1
    slabs from it, for points at ``h``."""
    n_e = edges.size
    span = int(math.ceil(2 * kernel.cutoff / step)) + 2
    k = np.floor((h - kernel.cutoff - edges[0]) / step).astype(np.int64)[:, None] + np.arange(span)
    e = np.where((k >= 0) & (k < n_e), edges[np.clip(k, 0, n_e - 1)], edges[0] + k * step)
    _, Phi, _, _ = _ramp_free(kernel, e - h[:, None])
    return k[:, 0], np.diff(Phi, axis=1) / step


def _cell_sums(y_edges, dy, z_edges, dz, kernel, y, z, values) -> np.ndarray:
    """Σ_i values_i ψ̄_y ψ̄_z per (y, z) cell: (ny·nz, columns)."""
    ny, nz = y_edges.size - 1, z_edges.size - 1
    out = np.zeros((ny * nz, values.shape[1]))
    if y.size == 0:
        return out
    sy = int(math.ceil(2 * kernel.cutoff / dy)) + 1
    sz = int(math.ceil(2 * kernel.cutoff / dz)) + 1
    chunk = max(1, _CHUNK_PAIRS // (sy * sz))
    for a in range(0, y.size, chunk):
        sl = slice(a, a + chunk)
        ky, wy = _bin_averages(kernel, y_edges, dy, y[sl])
        kz, wz = _bin_averages(kernel, z_edges, dz, z[sl])
        rows_y = ky[:, None] + np.arange(sy)
        rows_z = kz[:, None] + np.arange(sz)
        ok = ((rows_y >= 0) & (rows_y < ny))[:, :, None] & ((rows_z >= 0) & (rows_z < nz))[:, None, :]
        cell = np.where(ok, rows_y[:, :, None] * nz + rows_z[:, None, :], -1)
        w = wy[:, :, None] * wz[:, None, :]
        out += _columns(w.reshape(w.shape[0], -1), cell.reshape(w.shape[0], -1), ny * nz) @ values[sl]
    return out


def frame_fields_yz(y_edges, z_edges, kernel: Kernel, length: float, *, y, z, mass, v,
                    contact_i=None, contact_j=None, force=None, branch=None,
                    n_branch: int = YZ_BRANCH_POINTS) -> FieldsYZ:
    """The fields of one frame on a (y, z) grid (evenly spaced edges each), integrated along
    x over ``length`` (m): the kernel is the product ψ(y) ψ(z) of two 1D kernels, so a
    grain's cell average is exactly separable, ψ̄_y ψ̄_z. A contact's line integral
    ∫_0^1 ψ(y − y_i + s b_y) ψ(z − z_i + s b_z) ds is NOT separable: it is taken by
    ``n_branch``-point Gauss–Legendre quadrature along the branch, each point carrying the
    exact cell average of its kernel. Σ over cells of σ^c (ΔyΔz L) is still exactly Σ f⊗b;
    the profile's error is the quadrature's, ~1e-4 of the contact's for n = 5 and |b| ≤ d
    (w = d/2). ``contact_i``, ``contact_j`` (c, 2): the ends' (y, z). No wall correction:
    the grid runs c past the walls, the fields within c of a wall are smoothed across it."""
    y_edges, dy = _check_uniform(y_edges)
    z_edges, dz = _check_uniform(z_edges)
    y = np.asarray(y, dtype=float).ravel()
    z = np.asarray(z, dtype=float).ravel()
    m = np.broadcast_to(np.asarray(mass, dtype=float), y.shape)
    v = np.asarray(v, dtype=float).reshape(y.size, 3)
    ny, nz = y_edges.size - 1, z_edges.size - 1
    mv = m[:, None] * v
    vals = np.column_stack([m, mv, (mv[:, :, None] * v[:, None, :]).reshape(y.size, 9), np.ones(y.size)])
    g = _cell_sums(y_edges, dy, z_edges, dz, kernel, y, z, vals) / length
    sigma_c = np.zeros((ny * nz, 9))
    if force is not None and len(force):
        f = np.asarray(force, dtype=float).reshape(-1, 3)
        b = np.asarray(branch, dtype=float).reshape(-1, 3)
        ci = np.asarray(contact_i, dtype=float).reshape(-1, 2)
        cj = np.asarray(contact_j, dtype=float).reshape(-1, 2)
        s, w = np.polynomial.legendre.leggauss(n_branch)
        s, w = 0.5 * (s + 1.0), 0.5 * w
        fb = (f[:, :, None] * b[:, None, :]).reshape(-1, 9)
        pts = ci[None, :, :] + s[:, None, None] * (cj - ci)[None, :, :]  # from x_i to x_j
        sigma_c = _cell_sums(y_edges, dy, z_edges, dz, kernel, pts[..., 0].ravel(), pts[..., 1].ravel(),
                             (w[:, None, None] * fb[None, :, :]).reshape(-1, 9)) / length
    return FieldsYZ(y_edges, z_edges, g[:, 0].reshape(ny, nz), g[:, 1:4].reshape(ny, nz, 3),
                    g[:, 4:13].reshape(ny, nz, 3, 3), sigma_c.reshape(ny, nz, 3, 3), g[:, 13].reshape(ny, nz))
