"""The base of every run analysis: a run directory in, its dump streamed, one typed result out.

In the manner of MDAnalysis's ``AnalysisBase``: an analysis is a subclass of
:class:`RunAnalysis` that says which experiment it reads and implements three steps, and
:meth:`RunAnalysis.run` drives them::

    class Jam(RunAnalysis):
        experiment = "supported-open"

        def _prepare(self):                   # the time series, the window, the accumulators
            self.window = None                # (t0, t1) in s: only frames inside are seen
        def _single_frame(self, frame):      # one dump frame: accumulate, never keep it
            ...
        def _conclude(self) -> JamAnalysis:  # the record and the tables
            ...

    result = Jam(run_dir).run().results

``run()`` calls ``_prepare()``, then streams the dump's frames inside ``window``
(:func:`granflow.postproc.dump.iter_frames`, a generator: one frame in memory at a time)
into ``_single_frame``, ``passes`` times (``pass_index`` says which; ``_end_pass()`` after
each: a second pass may use what the first found, e.g. mean fields for fluctuations), then
``_conclude()``. An analysis keeps per-frame quantities only where it needs them over time,
and then small ones (a profile, a front position), never the frames: its memory does not
grow with the number of frames (tests/test_analysis_base.py measures it).
:meth:`RunAnalysis.frame_starts` gives every frame's timestep and atom count from the
frame headers alone (no atom value converted) when an analysis must know them up front.

The result is a frozen dataclass derived from :class:`AnalysisResult`: ``record`` (what
``analysis/analysis.json`` holds: provenance, then the numbers, keys with unit suffixes
and a ``units`` entry), and :class:`Table` fields (the CSV files: named columns with a
``units`` mapping). The same object gives :meth:`~AnalysisResult.summary` (what
``granflow analyze`` prints), :meth:`~AnalysisResult.campaign_row` (the flat numbers
``granflow collect`` tabulates), :meth:`~AnalysisResult.figures` and
:meth:`~AnalysisResult.write` (through the one writer,
:func:`granflow.postproc.errors.write_outputs`).
"""

from __future__ import annotations

import json
from collections.abc import Iterator, Mapping
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any, Callable, ClassVar

import numpy as np

from granflow.core.rundir import RunDir

from .dump import Frame, FrameStart, frame_offsets, iter_frames
from .errors import AnalysisError, load_finished_run, provenance, write_outputs

__all__ = ["Table", "AnalysisResult", "RunAnalysis", "unit_of", "saved_or_new_record"]

#: Column-name suffixes and their units (the naming rule of every record and table).
SUFFIX_UNITS = (
    ("_m_per_s2", "m/s²"), ("_m_per_s", "m/s"), ("_per_s", "1/s"), ("_m2", "m²"),
    ("_kg_per_s", "kg/s"), ("_deg", "°"), ("_m", "m"), ("_s", "s"), ("_d", "d (grain diameters)"),
)


def unit_of(name: str, units: Mapping[str, str] | None = None) -> str | None:
    """The unit of a column or record key: ``units[name]`` when given, else by its suffix
    (``t_s`` → s, ``y_d`` → d, ``v_m_per_s`` → m/s; :data:`SUFFIX_UNITS`), else None."""
    if units and name in units:
        return units[name]
    for suffix, unit in SUFFIX_UNITS:
        if name.endswith(suffix):
            return unit
    return None


@dataclass(frozen=True, eq=False)
class Table(Mapping[str, np.ndarray]):
    """Named columns of equal length (one CSV file), read like a dict; ``units`` gives the
    unit of each column whose name carries none (see :func:`unit_of`)."""

    columns: Mapping[str, np.ndarray]
    units: Mapping[str, str] = field(default_factory=dict)

    def __getitem__(self, name: str) -> np.ndarray:
        return self.columns[name]

    def __iter__(self) -> Iterator[str]:
        return iter(self.columns)

    def __len__(self) -> int:
        return len(self.columns)

    def unit(self, name: str) -> str | None:
        """The unit of column ``name`` (:func:`unit_of`)."""
        if name not in self.columns:
            raise KeyError(name)
        return unit_of(name, self.units)


@dataclass(frozen=True, eq=False)
class AnalysisResult:
    """What one analysis of one run found: ``record`` (analysis.json) and, in subclasses,
    :class:`Table` fields named in ``TABLES`` (CSV file name -> field)."""

    record: dict[str, Any]

    #: CSV file name -> name of the Table field written there.
    TABLES: ClassVar[Mapping[str, str]] = {}

    def tables(self) -> dict[str, Table]:
        """CSV file name -> table, in the order they are written."""
        return {name: getattr(self, attr) for name, attr in self.TABLES.items()}

    def write(self, run_dir: str | Path, *, plots: bool = True) -> Path:
        """``run_dir/analysis/``: analysis.json, the tables as CSV and (``plots``) the
        figures, each file atomically; returns the folder."""
        return write_outputs(run_dir, self.record, self.tables(), self.figures if plots else None)

    def summary(self) -> str:
        """The lines ``granflow analyze`` prints."""
        raise NotImplementedError

    def figures(self, out_dir: Path) -> list[Path]:
        """Draw the figures into ``out_dir``; returns their paths."""
        return []

    @classmethod
    def row(cls, record: Mapping[str, Any]) -> dict[str, float]:
        """The campaign row of a record (in memory or read back from analysis.json): flat
        numbers named apart from the parameter keys, which share ``granflow collect``'s table."""
        raise NotImplementedError

    def campaign_row(self) -> dict[str, float]:
        """This result's row of ``granflow collect``'s table (:meth:`row`)."""
        return self.row(self.record)


class RunAnalysis:
    """One analysis of one finished run (see the module docstring).

    ``__init__`` reads params.json and run.json (:class:`AnalysisError` unless the run is a
    completed one of ``experiment``); subclasses take their options as keyword arguments
    and call ``super().__init__(run_dir)`` first. Attributes for the steps: ``run_dir``,
    ``values`` (parameters), ``derived``, ``dt``, ``engine``; ``window`` ((t0, t1) s or
    None: all frames); ``pass_index``, ``n_frames`` (frames seen so far in this pass).
    """

    #: The experiment this analysis reads (params.json's ``experiment``).
    experiment: ClassVar[str]
    #: How many times :meth:`run` streams the frames (an instance may change it in _prepare).
    passes: int = 1

    def __init__(self, run_dir: str | Path) -> None:
        self.run_dir = Path(run_dir)
        self.params_record, self.run_record = load_finished_run(self.run_dir, self.experiment)
        self.values: dict[str, Any] = self.params_record["values"]
        self.derived: dict[str, Any] = self.params_record["derived"]
        self.dt: float = self.derived["dt"]
        self.engine: str = self.params_record["engine"]
        self.window: tuple[float, float] | None = None
        self.pass_index = 0
        self.n_frames = 0
        self.results: AnalysisResult | None = None
        self._stop = False
        self._starts: list[FrameStart] | None = None

    # --- the frames ----------------------------------------------------------------------
    @property
    def dump_path(self) -> Path:
        return RunDir(self.run_dir).dump(self.params_record)

    def frame_time(self, frame: Frame | FrameStart) -> float:
        """t = timestep × dt (s)."""
        return frame.timestep * self.dt

    def in_window(self, t: float) -> bool:
        return self.window is None or self.window[0] <= t <= self.window[1]

    def iter_frames(self) -> Iterator[Frame]:
        """The dump's frames with t in ``window``, streamed one at a time."""
        for frame in iter_frames(self.dump_path):
            if self.in_window(self.frame_time(frame)):
                yield frame

    def frame_starts(self) -> list[FrameStart]:
        """Every frame's offset, timestep and atom count, from the headers alone (no atom
        value converted; :func:`granflow.postproc.dump.frame_offsets`), read once."""
        if self._starts is None:
            self._starts = frame_offsets(self.dump_path)
        return self._starts

    def stop_pass(self) -> None:
        """End the current pass after this frame (the frames left are not read)."""
        self._stop = True

    def provenance(self) -> dict[str, Any]:
        """The head of every record (:func:`granflow.postproc.errors.provenance`)."""
        return provenance(self.params_record, self.run_record)

    # --- the driver ----------------------------------------------------------------------
    def run(self) -> RunAnalysis:
        """_prepare, ``passes`` × (every frame in the window → _single_frame, _end_pass),
        _conclude (its return value is ``results``); returns self."""
        self._prepare()
        p = 0
        while p < self.passes:
            self.pass_index, self.n_frames, self._stop = p, 0, False
            for frame in self.iter_frames():
                self._single_frame(frame)
                self.n_frames += 1
                if self._stop:
                    break
            self._end_pass()
            p += 1
        self.results = self._conclude()
        return self

    def _prepare(self) -> None:
        """Before the first frame: read the time series, set ``window``, allocate."""

    def _single_frame(self, frame: Frame) -> None:
        raise NotImplementedError

    def _end_pass(self) -> None:
        """After each pass (``pass_index``; ``n_frames`` frames were seen)."""

    def _conclude(self) -> AnalysisResult:
        raise NotImplementedError

    def require_frames(self, n: int, why: str) -> None:
        """AnalysisError ``why`` (formatted with ``n`` and ``run_dir``) when this pass saw
        fewer than ``n`` frames."""
        if self.n_frames < n:
            raise AnalysisError(why.format(n=self.n_frames, run_dir=self.run_dir))


def saved_or_new_record(run_dir: str | Path, analyze: Callable[[Path], AnalysisResult]) -> dict[str, Any]:
    """The run's analysis record: ``analysis/analysis.json`` when it exists, else
    ``analyze(run_dir)`` written there (figures included) first."""
    path = RunDir(run_dir).analysis_file()
    if not path.is_file():
        analyze(Path(run_dir)).write(run_dir)
    return json.loads(path.read_text())
