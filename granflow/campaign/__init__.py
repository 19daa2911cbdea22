"""Campaigns: parameter sweeps of one experiment, launched locally or on Slurm.

A sweep file (TOML) names an experiment, an engine, ``[base]`` parameters and ``[axes]``;
``granflow sweep`` turns it into a campaign directory::

    CAMPAIGN/
      campaign.json        the sweep file's text, every point and its run directory, the
                           launches (local, Slurm job ids), written atomically
      runs/<name>/         one run directory per point (params.json + deck), named by the
                           point's axis values, e.g. ``e_n=0.7__N=40``
      logs/<name>.out      output of the last local ``granflow run`` of that point
      slurm/array-K.sh     the K-th job-array script, its run list ``array-K.list`` and the
                           tasks' output ``<jobid>_<task>.out``
      results.csv          ``granflow collect``: parameters x results (and results.parquet)

Modules: :mod:`.sweep` (sweep file -> run directories + campaign.json),
:mod:`.launch_local` (bounded parallel ``granflow run``), :mod:`.slurm` (job arrays and
the sbatch/squeue/scontrol/scancel wrappers), :mod:`.status` (per-run state from run.json
and Slurm), :mod:`.collect` (the analyzers of :mod:`granflow.analyzers` over finished
runs), :mod:`.cli` (the ``sweep``, ``launch``, ``status``, ``collect`` subcommands).
"""

from __future__ import annotations

from .sweep import CAMPAIGN_FILE, CampaignError, SweepError, load_campaign, load_sweep, make_campaign

__all__ = ["CAMPAIGN_FILE", "CampaignError", "SweepError", "load_campaign", "load_sweep",
           "make_campaign"]
