"""One base for every error granflow reports to a user.

Each part of granflow raises its own kind (``ParameterError``, ``DumpError``,
``RunError``, ...), all subclasses of :class:`GranflowError`, whose message is one line
naming what was wrong and the rule it broke. The command line catches
:class:`GranflowError` once; anything else is a bug and is reported as one.
"""

from __future__ import annotations


class GranflowError(Exception):
    """An error a user can act on: the message says what was wrong and why."""


class UsageError(GranflowError):
    """The command line was misused (options that do not go together, a missing one)."""


class RunDirError(GranflowError, ValueError):
    """A folder is not a granflow run directory, or its ``params.json`` is unreadable."""
