"""Checks of a finished run's own output, by experiment, that make the runner fail it.

The engine can finish cleanly and still not have done what the parameters asked: both
engines insert fewer grains than requested, with only a warning, when the inlet is
congested (LAMMPS ``fix deposit``: "Particle deposition was unsuccessful"; LIGGGHTS:
"Less insertions than requested"). :func:`granflow.postproc.series.inflow_rate` measures the rate actually
achieved from the run's time series; the runner fails the run when it falls short of the
requested Q by more than ``q_tolerance``.
"""

from __future__ import annotations

from pathlib import Path
from typing import Any, Callable

import numpy as np

from granflow.postproc.series import inflow_rate

#: Default largest shortfall of the achieved inflow rate, as a fraction of Q.
Q_TOLERANCE = 0.05


def check_inflow(run_dir: Path, rec: dict[str, Any], since_step: int | None = None
                 ) -> tuple[list[str], dict[str, Any]]:
    """Problems (empty when fine) and the measured figures for ``run.json``.

    n_in(t) is the count of inserted grains (the largest atom id less the base grains).
    Grains unaccounted for, Δn_in − ΔN_channel − Δn_removed over the samples after
    ``since_step`` (the restart step of a resumed run: the engine's removal counter may have
    started again from zero there), left the box elsewhere than through the outlet.
    """
    from granflow.postproc.series import SeriesError, read_series

    values, derived = rec["values"], rec["derived"]
    try:
        s = read_series(run_dir, derived["dt"])
    except SeriesError as exc:
        return [f"inflow: cannot measure the achieved rate: {exc}"], {}
    n_in = np.maximum(s["n_in"], 0)  # the step-0 sample of an empty smooth channel
    t_stop = min(values.get("t_inflow", np.inf), float(s.time[-1]))
    q = values["Q"]
    tol = values.get("q_tolerance", Q_TOLERANCE)
    try:
        achieved = inflow_rate(s.time, n_in, t_stop)
    except ValueError as exc:
        return [f"inflow: cannot measure the achieved rate: {exc}"], {}
    k = 0 if since_step is None else int(np.searchsorted(s.step, since_step, side="right"))
    k = min(k, s.step.size - 1)
    n_ch, removed = s["n_channel"], s["n_removed"]
    unaccounted = int((n_in[-1] - n_in[k]) - (n_ch[-1] - n_ch[k]) - (removed[-1] - removed[k]))
    figures = {"Q_requested": q, "Q_achieved": achieved, "shortfall": 1 - achieved / q,
               "q_tolerance": tol, "n_inserted": int(n_in[-1]), "n_removed": int(s["n_removed"][-1]),
               "n_unaccounted": unaccounted}
    problems = []
    if achieved < (1 - tol) * q:
        problems.append(
            f"inflow: achieved Q = {achieved:.4g} grains/s is {100 * (1 - achieved / q):.1f} % below "
            f"the requested Q = {q:.4g} (q_tolerance = {tol:g}): the jet is congested (a pile "
            "reaching it: raise jet_height, v_jet or jet_length, or lower Q)")
    if unaccounted > 0:
        problems.append(f"outflow: {unaccounted} grains left the box elsewhere than through the outlet")
    return problems, figures


#: experiment name -> check(run_dir, params record, restart step or None) -> (problems,
#: figures for run.json)
CHECKS: dict[str, Callable[..., tuple[list[str], dict[str, Any]]]] = {
    "ssh-open": check_inflow,
}


def run_checks(run_dir: Path, rec: dict[str, Any], since_step: int | None = None
               ) -> tuple[list[str], dict[str, Any]]:
    check = CHECKS.get(rec["experiment"])
    return check(run_dir, rec, since_step) if check else ([], {})
