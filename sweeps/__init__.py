"""Example sweep files, installed with granflow: ``granflow sweep --list`` names them and
``granflow sweep --example NAME -o CAMPAIGN`` expands one (see README.md here)."""

from __future__ import annotations

from importlib import resources
from pathlib import Path


def names() -> list[str]:
    """The example sweeps shipped with granflow, by name (file stem)."""
    return sorted(p.name[:-5] for p in resources.files(__name__).iterdir()
                  if p.name.endswith(".toml"))


def path(name: str) -> Path:
    """The file of example sweep ``name``; ``KeyError`` naming the known ones if none."""
    if name not in names():
        raise KeyError(f"no example sweep {name!r}; examples: {', '.join(names())}")
    return Path(str(resources.files(__name__) / f"{name}.toml"))
