"""Figures of the open-channel analyses: now in :mod:`granflow.postproc.plots` (one module,
one style for every analysis's figures); the names stay importable from here."""

from .plots import (_save, along_x_figure, heap_growth_figure, inflow_figure,  # noqa: F401
                    open_run_figures, phi_vs_q_figure, wave_diagram)

__all__ = ["heap_growth_figure", "inflow_figure", "wave_diagram", "phi_vs_q_figure",
           "along_x_figure", "open_run_figures"]
