"""Atomic file writes: a result appears whole or not at all; CSV text of named columns."""

from __future__ import annotations

import csv
import io
import os
import tempfile
from pathlib import Path


def umask() -> int:
    """The process's umask (read by setting and restoring it)."""
    mask = os.umask(0o022)
    os.umask(mask)
    return mask


def shared_temp_dir(parent: str | Path, prefix: str, suffix: str = "") -> Path:
    """A new hidden folder in ``parent`` (``tempfile.mkdtemp``) with the mode the user's
    umask gives a folder: mkdtemp makes 0700, which a group could not read once renamed."""
    tmp = Path(tempfile.mkdtemp(prefix=prefix, suffix=suffix, dir=parent))
    os.chmod(tmp, 0o777 & ~umask())
    return tmp


def is_cwd_or_above(path: str | Path) -> bool:
    """Is ``path`` the current directory or one of the folders above it?"""
    here, target = Path.cwd().resolve(), Path(path).resolve()
    return target == here or target in here.parents


def atomic_write_bytes(path: str | Path, data: bytes) -> None:
    """Write ``data`` to a temporary file beside ``path``, fsync it, then rename over ``path``."""
    path = Path(path)
    fd, tmp = tempfile.mkstemp(prefix=f".{path.name}.", dir=path.parent)
    try:
        os.fchmod(fd, 0o666 & ~umask())  # mkstemp makes 0600: follow the user's umask
        with os.fdopen(fd, "wb") as fh:
            fh.write(data)
            fh.flush()
            os.fsync(fh.fileno())
        os.replace(tmp, path)
    except BaseException:
        if os.path.exists(tmp):
            os.unlink(tmp)
        raise


def atomic_write_text(path: str | Path, text: str) -> None:
    atomic_write_bytes(path, text.encode())


def columns_csv(columns: dict, fmt: str = ".8g") -> str:
    """CSV text of equal-length named columns (numbers formatted with ``fmt``)."""
    out = io.StringIO()
    writer = csv.writer(out)
    names = list(columns)
    writer.writerow(names)
    for row in zip(*(columns[n] for n in names)):
        writer.writerow([format(x, fmt) for x in row])
    return out.getvalue()
