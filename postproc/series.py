"""Time series written by the flow decks (``fix ave/time ... file series.dat``).

Columns: TimeStep, then the experiment's: c_ke (translational kinetic energy of the flowing
grains, J), c_erot (rotational, J), c_vxsum (Σ v_x, m/s); the open channel's v_n_channel
(grains in the channel), v_n_in (grains inserted so far, from the largest atom id) and
v_n_removed (the engine's count of grains removed at the outlet). Columns are
named without the ``c_``/``v_`` prefix. A resumed run writes
``series.<restart step>.dat``; :func:`read_series` joins the pieces, the later piece
winning where they overlap.
"""

from __future__ import annotations

from dataclasses import dataclass
from pathlib import Path

import numpy as np

from granflow.core.errors import GranflowError
from granflow.core.rundir import RunDir

SERIES_GLOB = "series*.dat"


class SeriesError(GranflowError, ValueError):
    """A series file is missing or unreadable."""


@dataclass(frozen=True)
class Series:
    step: np.ndarray
    time: np.ndarray  # s
    columns: dict[str, np.ndarray]

    def __getitem__(self, name: str) -> np.ndarray:
        """A column by its short name (``ke``) or as the deck names it (``c_ke``)."""
        return self.columns[name] if name in self.columns else self.columns[_short(name)]


def _read_one(path: Path) -> tuple[list[str], np.ndarray]:
    names: list[str] = []
    with path.open() as fh:
        for line in fh:
            if line.startswith("#"):
                names = line[1:].split()  # the last comment line holds the column names
            else:
                break
    try:
        data = np.loadtxt(path, comments="#", ndmin=2)
    except ValueError as exc:
        raise SeriesError(f"{path}: unreadable time series: {exc}") from None
    if data.size and len(names) != data.shape[1]:
        raise SeriesError(f"{path}: {data.shape[1]} columns but header names {names}")
    return names, data


def _short(column: str) -> str:
    """``c_ke`` -> ``ke``, ``v_n_out`` -> ``n_out``: the engine's compute/variable prefix off."""
    for prefix in ("c_", "v_"):
        if column.startswith(prefix):
            return column[len(prefix):]
    return column


#: Cumulative counters (deck names): LAMMPS ``fix evaporate`` does not keep its count in
#: restart files, so a resumed run counts again from zero.
CUMULATIVE = ("v_n_removed",)


def _carry_counters(before: np.ndarray, after: np.ndarray, restart_step: int,
                    names: list[str]) -> np.ndarray:
    """``after`` with each cumulative column offset by its value at ``restart_step`` in
    ``before`` (exact when a sample falls on that step, interpolated otherwise), where the
    counter was restarted (its first value below that one)."""
    after = after.copy()
    for j, name in enumerate(names):
        if name in CUMULATIVE and before.size:
            at_restart = float(np.interp(restart_step, before[:, 0], before[:, j]))
            if after[0, j] < at_restart:
                after[:, j] += at_restart
    return after


def read_series(run_dir: str | Path, dt: float) -> Series:
    """The run's time series, pieces of resumed runs joined in step order."""
    run_dir = Path(run_dir)
    paths = RunDir(run_dir).series_files()
    if not paths:
        raise SeriesError(f"{run_dir}: no time series ({SERIES_GLOB}); did the run start?")
    names, pieces = None, []
    for path in paths:
        n, data = _read_one(path)
        if names is None:
            names = n
        elif n != names:
            raise SeriesError(f"{path}: columns {n} differ from {names}")
        if data.size:
            restart = int(path.name.split(".")[1]) if path.name.count(".") == 2 else 0
            pieces.append((restart, data))
    if not pieces:
        raise SeriesError(f"{run_dir}: the time series is empty")
    # A later piece restarts at its restart step: drop earlier rows from that step on, and
    # carry cumulative counters over when the engine restarted them from zero.
    kept = []
    for i, (_, data) in enumerate(pieces):
        if i > 0:
            data = _carry_counters(kept[-1], data, pieces[i][0], names)
        if i + 1 < len(pieces):
            data = data[data[:, 0] < pieces[i + 1][1][0, 0]]
        kept.append(data)
    table = np.concatenate(kept)
    step = table[:, 0].astype(np.int64)
    cols = {_short(name): table[:, j] for j, name in enumerate(names) if j > 0}
    return Series(step=step, time=step * dt, columns=cols)


def inflow_interval(values: dict, derived: dict, t_last: float) -> tuple[float, float]:
    """When an open channel's inflow runs, on the run's clock: from ``t_inflow_start``
    (a pre-built heap's settling, else 0) to ``t_inflow`` (else the last sample)."""
    return derived.get("t_inflow_start", 0.0), min(values.get("t_inflow", np.inf), t_last)


def inflow_rate(time: np.ndarray, n_in: np.ndarray, t_stop: float, t_start: float = 0.0) -> float:
    """Achieved inflow rate (grains/s): least-squares slope of the cumulative count of
    inserted grains n_in(t) over the samples with t_start ≤ t ≤ t_stop."""
    keep = (time <= t_stop * (1 + 1e-9)) & (time >= t_start * (1 - 1e-9))
    if keep.sum() < 2:
        raise ValueError("fewer than two time-series samples while the inflow runs")
    return float(np.polyfit(time[keep], n_in[keep], 1)[0])
