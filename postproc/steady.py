"""Steady-state detection on a time series (total kinetic energy, flow rate Q, grain count).

SSH flows reach their steady state only after a long transient (thesis §4.3, §5.2: the
number of grains in the open channel rises then saturates, fig. 5.15; A_t follows
1 − exp(−t/τ), §5.3). Averages must be taken over the plateau only, and the analysis
output should say which window it used and why: :func:`steady_window` returns the
window with a sentence stating the rule and the numbers.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

__all__ = ["SteadyWindow", "steady_window", "N_BLOCKS", "MIN_SAMPLES"]

N_BLOCKS = 4  # the candidate window is split into this many blocks of equal sample count
MIN_SAMPLES = 2 * N_BLOCKS  # fewest samples a window may have (2 per block)


@dataclass(frozen=True)
class SteadyWindow:
    """The steady part [t_start, t_end] of a series.

    ``mean`` and ``std`` of the series over the window; ``drift`` the change over the
    window of the least-squares straight line (slope × (t_end − t_start)), in the
    series' units; ``criterion`` a sentence stating the rule and its numbers.
    """

    t_start: float
    t_end: float
    mean: float
    std: float
    drift: float
    criterion: str


def _window_sums(c: np.ndarray, i: np.ndarray, j: np.ndarray) -> np.ndarray:
    """Σ over samples i..j−1 from the cumulative sums c (c[0] = 0)."""
    return c[j] - c[i]


def steady_window(t, series, *, rel_tol: float = 0.05, min_fraction: float = 0.2,
                  leading_blocks: bool = True) -> SteadyWindow | None:
    """Earliest start t_s such that the series on [t_s, t_end] is a plateau, or None.

    The rule, for a candidate window of samples i..n−1 (t_end the last time):

    1. it lasts at least ``min_fraction`` of the whole series' duration, and has at
       least MIN_SAMPLES samples;
    2. split into N_BLOCKS = 4 blocks of equal sample count, every block mean lies
       within ``rel_tol`` × |window mean| of the window mean (no step, no slow rise
       hidden by the noise of single samples);
    3. the least-squares straight line over the window changes by less than
       ``rel_tol`` × |window mean| over the window's length (no trend).

    4. (``leading_blocks=True``, our addition) the leading blocks of the window, of
       4, 8, 16, ... samples (up to a quarter of the window), also have means within
       ``rel_tol`` × |window mean| + 3 σ_b of the window mean, σ_b the standard error of
       a b-sample block mean measured on the end of the series (the last
       ``min_fraction`` of its duration) by the blocking method (std of the means of
       consecutive b-sample blocks there, so correlated noise is allowed for).

    Why rule 4: rules 2–3 alone are diluted by a long window: a transient that is short
    against a quarter of the window hardly moves the first block's mean, so the
    detected start creeps earlier as the run gets longer (for 1 − e^{−t/τ} + 1 % noise:
    t_s = 2.5 τ, 1.8 τ, 0.4 τ, 0 for runs of 10, 20, 80, 200 τ). Rule 4 resolves the
    start as finely as the noise allows and makes t_s independent of the run length
    (≈ 3 τ there, where the series is within 5 % of its plateau).

    t_s is the earliest sample time satisfying all rules; None when none does (the
    series is still rising, or ends too soon after saturating). Every candidate start is
    tested in O(log n) from cumulative sums, so long series are cheap. The criterion is
    relative, so it needs a series whose plateau is not ≈ 0 (kinetic energy, Q, N).
    Non-finite samples raise ValueError; ``t`` must be strictly increasing.
    """
    t = np.asarray(t, dtype=float).ravel()
    s = np.asarray(series, dtype=float).ravel()
    if t.shape != s.shape:
        raise ValueError(f"t and series differ in length: {t.size} vs {s.size}")
    if t.size < MIN_SAMPLES:
        raise ValueError(f"steady_window needs at least {MIN_SAMPLES} samples, got {t.size}")
    if not (np.all(np.isfinite(t)) and np.all(np.isfinite(s))):
        raise ValueError("t and series must be finite")
    if not np.all(np.diff(t) > 0):
        raise ValueError("t must be strictly increasing")
    if not 0 < min_fraction <= 1:
        raise ValueError(f"min_fraction must be in (0, 1], got {min_fraction}")

    n = t.size
    duration = t[-1] - t[0]
    # Centre both series first so the cumulative sums do not lose precision.
    t_ref, s_ref = t.mean(), s.mean()
    tc, sc = t - t_ref, s - s_ref
    zero = np.zeros(1)
    c_s = np.concatenate([zero, np.cumsum(sc)])
    c_t = np.concatenate([zero, np.cumsum(tc)])
    c_tt = np.concatenate([zero, np.cumsum(tc * tc)])
    c_ts = np.concatenate([zero, np.cumsum(tc * sc)])

    start = np.arange(n - MIN_SAMPLES + 1)
    start = start[t[-1] - t[start] >= min_fraction * duration * (1 - 1e-12)]
    if start.size == 0:
        return None
    m = n - start
    end = np.full_like(start, n)
    mean_c = _window_sums(c_s, start, end) / m
    mean = mean_c + s_ref
    scale = rel_tol * np.abs(mean)

    # Block means (blocks of equal sample count, the last ones absorb the remainder).
    worst = np.zeros(start.size)
    for k in range(N_BLOCKS):
        b0 = start + (k * m) // N_BLOCKS
        b1 = start + ((k + 1) * m) // N_BLOCKS
        block = _window_sums(c_s, b0, b1) / (b1 - b0)
        worst = np.maximum(worst, np.abs(block - mean_c))

    # Least-squares slope over each window.
    st = _window_sums(c_t, start, end)
    stt = _window_sums(c_tt, start, end) - st * st / m
    sts = _window_sums(c_ts, start, end) - st * _window_sums(c_s, start, end) / m
    slope = sts / stt
    length = t[-1] - t[start]
    drift = slope * length

    ok = (worst <= scale) & (np.abs(drift) <= scale)

    # Rule 4: leading blocks of b = 4, 8, 16, ... samples, tolerance widened by 3 sigma_b.
    sizes: list[int] = []
    if leading_blocks:
        tail_n = max(MIN_SAMPLES, int(np.count_nonzero(t >= t[-1] - min_fraction * duration)))
        tail = s[n - tail_n:]
        b = 4
        while tail_n // b >= N_BLOCKS:
            means = tail[: (tail_n // b) * b].reshape(-1, b).mean(axis=1)
            sigma = float(means.std(ddof=1))
            test = b <= m // N_BLOCKS
            lead = _window_sums(c_s, start, np.minimum(start + b, n)) / b
            bad = test & (np.abs(lead - mean_c) > scale + 3.0 * sigma)
            ok &= ~bad
            sizes.append(b)
            b *= 2
    if not np.any(ok):
        return None
    w = int(np.flatnonzero(ok)[0])
    i = int(start[w])
    window = s[i:]
    mu = float(mean[w])
    denom = abs(mu) if mu != 0 else float("nan")
    criterion = (
        f"steady from t = {t[i]:.6g} to t = {t[-1]:.6g} ({length[w] / duration:.0%} of the "
        f"series, {m[w]} samples): the earliest start for which the {N_BLOCKS} block means "
        f"stay within {rel_tol:.1%} of the window mean {mu:.6g} (largest deviation "
        f"{worst[w] / denom:.2%}) and the fitted linear drift over the window, "
        f"{drift[w]:.3g}, is below {rel_tol:.1%} of |mean| ({abs(drift[w]) / denom:.2%}); "
        f"windows must cover at least {min_fraction:.0%} of the series"
    )
    if sizes:
        criterion += (
            f"; its leading blocks of {sizes[0]}..{sizes[-1]} samples also stay within that "
            f"tolerance plus 3 standard errors (blocking estimate on the last "
            f"{min_fraction:.0%} of the series)"
        )
    return SteadyWindow(t_start=float(t[i]), t_end=float(t[-1]), mean=mu,
                        std=float(window.std()), drift=float(drift[w]), criterion=criterion)
