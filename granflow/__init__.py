"""granflow: discrete-element studies of gravity-driven granular flows (Taberlet 2005) on
LAMMPS and LIGGGHTS. The command line is ``granflow`` (``granflow --help``)."""

from __future__ import annotations

from importlib import metadata as _metadata

try:
    __version__ = _metadata.version("granflow")
except _metadata.PackageNotFoundError:  # pragma: no cover - a bare source tree
    __version__ = "0+unknown"
