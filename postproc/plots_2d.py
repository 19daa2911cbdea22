"""Figures of a supported-flow analysis: now in :mod:`granflow.postproc.plots` (one module,
one style for every analysis's figures); the names stay importable from here."""

from .plots import _fit_figure, _save, _shade, _supported_title, front_figure, supported_figures  # noqa: F401

__all__ = ["supported_figures", "front_figure"]
