"""Errors of the analyses, importable without numpy/scipy (the CLI catches them)."""


class AnalysisError(ValueError):
    """The run cannot be analysed as asked (not finished, no steady state, ...)."""
