"""Streaming reader for LAMMPS and LIGGGHTS ``dump custom`` text files.

Reads plain or gzip-compressed dumps (gzip is recognised by its magic bytes, not by
the file name) and yields one :class:`Frame` at a time, so memory stays constant in
the number of frames.

Why the reader is ours rather than a library's:

* ``lammpsio`` drops the ``radius`` and ``omega*`` columns that granular dumps are
  about;
* MDAnalysis refuses a trajectory whose atom count changes between frames, which
  every open channel with inflow/outflow produces;
* pandas (``read_csv(sep=" ")``) shifts the columns silently on LIGGGHTS 3.8's trailing
  space after every value and after the last column name.

Layout of one frame, as both engines write it (LAMMPS 2025 writes ``UNITS`` first,
then ``TIME``, then ``TIMESTEP``)::

    ITEM: UNITS                  (dump_modify units yes; first frame only)
    si
    ITEM: TIME                   (dump_modify time yes; every frame)
    0.0001
    ITEM: TIMESTEP
    50
    ITEM: NUMBER OF ATOMS
    30
    ITEM: BOX BOUNDS pp pp fm    (or "xy xz yz pp pp fm" with a third number per line)
    0.0000000000000000e+00 1.0000000000000001e-01
    ...
    ITEM: ATOMS id type x y z vx vy vz omegax omegay omegaz radius
    26 1 0.00786398 0.06987 0.00485978 0 0 0 0 0 0 0.004
    ...

Everything is split on runs of whitespace, never on single spaces. Any deviation
(missing or extra lines, a wrong number of values, a non-numeric value, a header item
out of order, a file ending inside a frame, a changing column set) raises
:class:`DumpError` naming the file, the 0-based frame index and the 1-based line.
"""

from __future__ import annotations

import dataclasses
import gzip
import io
import os
import zlib
from dataclasses import dataclass
from itertools import islice
from typing import IO, Iterator

import numpy as np

__all__ = ["DumpError", "Frame", "iter_frames", "read_frames", "dump_info"]

_GZIP_MAGIC = b"\x1f\x8b"
_TRICLINIC_FLAGS = ("xy", "xz", "yz")

# Header items in the order a frame must carry them; the first two are optional.
_ORDER = ("UNITS", "TIME", "TIMESTEP", "NUMBER OF ATOMS", "BOX BOUNDS", "ATOMS")
_FRAME_START = ("UNITS", "TIME", "TIMESTEP")


def _expected(stage: int) -> str:
    """The header item required after the item at ``stage`` (UNITS and TIME are optional)."""
    return f"'ITEM: {_ORDER[max(stage + 1, _ORDER.index('TIMESTEP'))]}'"


class DumpError(ValueError):
    """A dump file that cannot be read; names the file, frame index and line number."""

    def __init__(self, path: str, frame: int, line: int, what: str) -> None:
        self.path = path
        self.frame = frame
        self.line = line
        self.what = what
        super().__init__(f"{path}: frame {frame}, line {line}: {what}")


@dataclass(frozen=True, eq=False)
class Frame:
    """One snapshot of a dump file.

    ``box`` holds ``[[xlo, xhi], [ylo, yhi], [zlo, zhi]]`` as written; for a triclinic
    box these are LAMMPS's bounding-box bounds (``xlo_bound`` ...) and ``tilt`` holds
    ``[xy, xz, yz]``, otherwise ``tilt`` is None. Every column is float64, ids and
    types included. ``units`` is the ``ITEM: UNITS`` value (LAMMPS writes it in the
    first frame only; the reader carries it on to the later frames), else None.
    """

    index: int
    timestep: int
    time: float | None
    natoms: int
    box: np.ndarray
    tilt: np.ndarray | None
    boundary: tuple[str, str, str]
    columns: dict[str, np.ndarray]
    units: str | None = None

    def __getitem__(self, name: str) -> np.ndarray:
        return self.columns[name]

    def __contains__(self, name: object) -> bool:
        return name in self.columns

    @property
    def names(self) -> list[str]:
        """Column names in file order."""
        return list(self.columns)

    def sorted_by_id(self) -> Frame:
        """A copy with the atoms ordered by the ``id`` column (neither engine sorts)."""
        if "id" not in self.columns:
            raise KeyError(f"frame {self.index} has no 'id' column to sort by")
        order = np.argsort(self.columns["id"], kind="stable")
        return dataclasses.replace(
            self, columns={k: v[order] for k, v in self.columns.items()}
        )


def _open_text(path: str) -> IO[str]:
    """Open ``path`` for reading text, decompressing if it starts with the gzip magic."""
    with open(path, "rb") as fb:
        magic = fb.read(2)
    if magic == _GZIP_MAGIC:
        return io.TextIOWrapper(gzip.open(path, "rb"), encoding="utf-8", newline=None)
    return open(path, "r", encoding="utf-8", newline=None)


class _Parser:
    """Line-counting frame parser over one open text stream."""

    def __init__(self, path: str, fh: IO[str], parse_atoms: bool = True) -> None:
        self.path = path
        self.fh = fh
        self.parse_atoms = parse_atoms
        self.lineno = 0  # number of lines consumed so far
        self.frame = 0  # index of the frame being parsed
        self.units: str | None = None
        self.names: list[str] | None = None
        self.terminated = True  # whether the last line read ended with a newline

    # -- low-level helpers -------------------------------------------------------------

    def error(self, what: str, line: int | None = None) -> DumpError:
        return DumpError(self.path, self.frame, self.lineno if line is None else line, what)

    def readline(self) -> str | None:
        """The next line without its newline, or None at end of file."""
        try:
            line = self.fh.readline()
        except (EOFError, OSError, zlib.error, UnicodeDecodeError) as exc:
            raise self.error(f"cannot read past this line: {exc}", self.lineno + 1) from exc
        if not line:
            return None
        self.lineno += 1
        self.terminated = line.endswith("\n")
        return line.rstrip("\r\n")

    def need(self, expected: str) -> str:
        line = self.readline()
        if line is None:
            raise self.error(f"file ends inside the frame (expected {expected})", self.lineno + 1)
        return line

    def item(self, line: str, expected: str) -> tuple[str, str]:
        """Split an ``ITEM:`` line into (known item name, rest of the line)."""
        if not line.startswith("ITEM:"):
            raise self.error(f"expected {expected}, got {line.strip()[:60]!r}")
        text = " ".join(line[5:].split())
        for name in _ORDER:
            if text == name or text.startswith(name + " "):
                return name, text[len(name):].strip()
        raise self.error(f"unknown header item {line.strip()[:60]!r}")

    def value(self, conv, what: str):
        line = self.need(what)
        try:
            return conv(line.strip())
        except ValueError:
            raise self.error(f"expected {what}, got {line.strip()[:60]!r}") from None

    # -- frames ------------------------------------------------------------------------

    def next_frame(self) -> Frame | None:
        """Parse one frame; None at a clean end of file."""
        line = self.readline()
        while line is not None and not line.strip():  # tolerate blank lines between frames
            line = self.readline()
        if line is None:
            if self.frame == 0:
                raise self.error("no frames (file is empty)", self.lineno + 1)
            return None

        time: float | None = None
        stage = -1
        name, rest = self.item(line, "'ITEM: TIMESTEP'")
        while True:
            pos = _ORDER.index(name)
            if pos <= stage or (stage < 0 and name not in _FRAME_START) or (
                pos > _ORDER.index("TIMESTEP") and pos != stage + 1
            ):
                raise self.error(
                    f"header item out of order: expected {_expected(stage)}, got 'ITEM: {name}'"
                )
            stage = pos
            if name == "UNITS":
                self.units = self.need("the unit style").strip()
            elif name == "TIME":
                time = self.value(float, "the simulation time")
            elif name == "TIMESTEP":
                timestep = self.value(int, "an integer timestep")
            elif name == "NUMBER OF ATOMS":
                natoms = self.value(int, "an integer atom count")
                if natoms < 0:
                    raise self.error(f"negative atom count {natoms}")
            elif name == "BOX BOUNDS":
                box, tilt, boundary = self.box(rest)
            else:  # ATOMS
                break
            name, rest = self.item(self.need(_expected(stage)), _expected(stage))

        if not self.terminated:
            raise self.error("file ends in the middle of the 'ITEM: ATOMS' line (no newline)")
        names = rest.split()
        if not names:
            raise self.error("'ITEM: ATOMS' line names no columns")
        if len(set(names)) != len(names):
            raise self.error(f"duplicate column names in {names}")
        if self.names is None:
            self.names = names
        elif names != self.names:
            raise self.error(f"column set changed from {self.names} to {names}")

        columns = self.atoms(natoms, names)
        frame = Frame(
            index=self.frame,
            timestep=timestep,
            time=time,
            natoms=natoms,
            box=box,
            tilt=tilt,
            boundary=boundary,
            columns=columns if columns is not None else {},  # None: dump_info mode
            units=self.units,
        )
        self.frame += 1
        return frame

    def box(self, flags: str) -> tuple[np.ndarray, np.ndarray | None, tuple[str, str, str]]:
        toks = flags.split()
        triclinic = tuple(toks[:3]) == _TRICLINIC_FLAGS
        if triclinic:
            toks = toks[3:]
        if toks and len(toks) != 3:
            raise self.error(f"unsupported BOX BOUNDS flags {flags!r}")
        boundary = (toks[0], toks[1], toks[2]) if toks else ("", "", "")
        nval = 3 if triclinic else 2
        rows = []
        for axis in "xyz":
            line = self.need(f"the {axis} box bounds")
            parts = line.split()
            try:
                if len(parts) != nval:
                    raise ValueError
                rows.append([float(p) for p in parts])
            except ValueError:
                raise self.error(
                    f"expected {nval} numbers for the {axis} box bounds, got {line.strip()[:60]!r}"
                ) from None
        arr = np.array(rows, dtype=np.float64)
        tilt = arr[:, 2].copy() if triclinic else None
        return np.ascontiguousarray(arr[:, :2]), tilt, boundary

    def atoms(self, natoms: int, names: list[str]) -> dict[str, np.ndarray] | None:
        first = self.lineno + 1
        try:
            lines = list(islice(self.fh, natoms))
        except (EOFError, OSError, zlib.error, UnicodeDecodeError) as exc:
            raise self.error(f"cannot read the atom lines: {exc}", first) from exc
        self.lineno += len(lines)
        if len(lines) < natoms:
            raise self.error(
                f"file ends inside the frame after {len(lines)} of {natoms} atom lines",
                first + len(lines),
            )
        if lines and not lines[-1].endswith("\n"):
            # Both engines end every line with a newline: a file whose last line has none
            # was cut mid-line (e.g. a dump still being written), and a number cut short
            # would otherwise be read as a wrong value.
            raise self.error(
                f"file ends in the middle of atom line {natoms} of {natoms} (no newline)",
                self.lineno,
            )
        if not self.parse_atoms:
            return None
        ncol = len(names)
        if natoms == 0:
            return {n: np.empty(0, dtype=np.float64) for n in names}
        try:
            data = np.loadtxt(lines, dtype=np.float64, comments=None, ndmin=2)
        except ValueError:
            data = None
        if data is None or data.shape != (natoms, ncol):
            self.locate_bad_line(lines, first, ncol)
            raise self.error("malformed atom lines", first)  # pragma: no cover - safety net
        return {n: np.ascontiguousarray(data[:, i]) for i, n in enumerate(names)}

    def locate_bad_line(self, lines: list[str], first: int, ncol: int) -> None:
        """Raise DumpError for the first malformed atom line (error path only)."""
        for k, line in enumerate(lines):
            parts = line.split()
            if line.startswith("ITEM:"):
                raise self.error(
                    f"expected an atom line, got header {line.strip()[:60]!r} "
                    f"(atom line {k + 1} of {len(lines)})",
                    first + k,
                )
            if len(parts) != ncol:
                raise self.error(
                    f"atom line has {len(parts)} values, expected {ncol}", first + k
                )
            for p in parts:
                try:
                    float(p)
                except ValueError:
                    raise self.error(f"non-numeric value {p!r} in atom line", first + k) from None


def iter_frames(path: str | os.PathLike[str], *, sort_by_id: bool = False) -> Iterator[Frame]:
    """Yield the frames of a dump file one at a time (plain or gzip).

    With ``sort_by_id`` every frame is returned with its atoms ordered by ``id``.
    Raises :class:`DumpError` on an empty, truncated or malformed file; the frames
    before the bad one are yielded first.
    """
    path = os.fspath(path)
    with _open_text(path) as fh:
        parser = _Parser(path, fh)
        while (frame := parser.next_frame()) is not None:
            yield frame.sorted_by_id() if sort_by_id else frame


def read_frames(path: str | os.PathLike[str], **kw) -> list[Frame]:
    """All frames of a dump file as a list (keyword arguments go to :func:`iter_frames`)."""
    return list(iter_frames(path, **kw))


def dump_info(path: str | os.PathLike[str]) -> dict:
    """Summarise a dump file without converting atom values.

    Returns ``{"path", "frames", "timesteps", "atoms", "columns"}``. The whole file is
    read, so a truncated last frame or a broken header still raises :class:`DumpError`.
    """
    path = os.fspath(path)
    timesteps: list[int] = []
    atoms: list[int] = []
    with _open_text(path) as fh:
        parser = _Parser(path, fh, parse_atoms=False)
        while (frame := parser.next_frame()) is not None:
            timesteps.append(frame.timestep)
            atoms.append(frame.natoms)
    return {
        "path": path,
        "frames": len(timesteps),
        "timesteps": timesteps,
        "atoms": atoms,
        "columns": list(parser.names or []),
    }
