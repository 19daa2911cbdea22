"""Submit a campaign's pending points to Slurm as one job array (``granflow launch --slurm``).

The Slurm side (sbatch, squeue, the array script) is :mod:`granflow.campaign.slurm`; which
points are pending, and the cleaning of a point before it is run again, is
:mod:`granflow.campaign.status`. This module joins them, as :mod:`launch_local` does for
local runs.

Site settings: the sbatch options (``--account``, ``--qos``, ``--mem``, ``--constraint``,
``--gres``, ``--partition``, ``--time``, ``--sbatch-arg``) come from the options, else the
campaign's ``granflow.toml``, else the user's config (``[slurm]``; ``sbatch_args`` of the
config come first, then the options'); the preamble from the config only. The engine
executable and launcher (``--lmp``, ``--liggghts``, ``--mpirun``) are checked here, before
anything is submitted, and passed to each task's ``granflow run``; the ``GRANFLOW_*``
variables set here are exported by the script; the config files each task reads itself.
"""

from __future__ import annotations

import os
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any, Sequence

from granflow import config as config_mod

from . import status as status_mod
from . import sweep as sweep_mod
from .launch_local import configured_run_options
from .slurm import (SlurmError, check_preamble, check_text, link_task_logs, sbatch, site_directives,
                    write_array)
from .sweep import CampaignError

#: [slurm] keys that are sbatch options
_SBATCH_KEYS = ("account", "qos", "mem", "constraint", "gres", "partition", "time")


@dataclass
class Submission:
    job_id: str | None
    points: list[str]
    script: Path | None
    skipped: dict[str, str]  # name -> why it was not submitted
    directives: list[str] = field(default_factory=list)
    warnings: list[str] = field(default_factory=list)


@dataclass
class SiteOptions:
    """What a site adds to a submission: the ``#SBATCH`` texts, the preamble, the options
    of each ``granflow run`` and the variables the script exports."""

    directives: list[str]
    preamble: list[str]
    preamble_from: str
    run_args: list[str]
    exports: dict[str, str]
    partition: str | None
    time: str | None
    recorded: dict[str, Any]


def site_options(campaign_dir: Path, engine: str, ntasks: int, *,
                 options: dict[str, Any], sbatch_args: Sequence[str] = (),
                 lmp: str | None = None, liggghts: str | None = None,
                 mpirun: str | None = None) -> SiteOptions:
    """Resolve and check everything a site chooses (options > campaign granflow.toml >
    user config), before anything is submitted."""
    conf = config_mod.slurm_settings(campaign_dir)
    values: dict[str, str | None] = {}
    where: dict[str, str] = {}
    for key in _SBATCH_KEYS:
        if options.get(key) is not None:
            values[key] = options[key]
        elif key in conf:
            values[key] = conf[key].value
            where[key] = conf[key].where
    args: list[str] = []
    if "sbatch_args" in conf:
        for arg in conf["sbatch_args"].value:
            where[f"sbatch_args.{len(args)}"] = f"{conf['sbatch_args'].where}: {arg!r}"
            args.append(arg)
    args += list(sbatch_args)
    try:
        directives = site_directives(**{k: values.get(k) for k in _SBATCH_KEYS[:5]},
                                     sbatch_args=args, where=where)
        for key in ("partition", "time"):
            if values.get(key) is not None:
                check_text(values[key], where.get(key, f"--{key} {values[key]!r}"))
        preamble, preamble_from = [], ""
        if "preamble" in conf:
            preamble = check_preamble(conf["preamble"].value, conf["preamble"].where)
            preamble_from = conf["preamble"].source.rsplit(" [", 1)[0]
    except SlurmError as exc:
        raise CampaignError(str(exc)) from None
    # the engine and launcher: checked here, passed on as the options the launch was given
    eng, run_args = configured_run_options(campaign_dir, engine, lmp=lmp, liggghts=liggghts,
                                           mpirun=mpirun)
    exports = {v: os.environ[v] for v in config_mod.ENV_VARS if os.environ.get(v)}
    prov = eng.provenance(ntasks)["engine_executable"]
    recorded = {"sbatch": directives, "preamble": preamble, "run_args": run_args,
                "exports": exports, "engine_executable": prov,
                "mpirun": ({"command": eng.launcher_text, "from": eng.launcher_from}
                           if eng.site_launcher is not None else None)}
    return SiteOptions(directives, preamble, preamble_from, run_args, exports,
                       values.get("partition"), values.get("time"), recorded)


def submit(campaign_dir: str | Path, *, ntasks: int | None = None, partition: str | None = None,
           time: str | None = None, retry_failed: bool = False,
           throttle: int | None = None, account: str | None = None, qos: str | None = None,
           mem: str | None = None, constraint: str | None = None, gres: str | None = None,
           sbatch_args: Sequence[str] = (), lmp: str | None = None, liggghts: str | None = None,
           mpirun: str | None = None) -> Submission:
    """Submit the campaign's pending points as one job array; record it in campaign.json."""
    campaign_dir = Path(campaign_dir).resolve()
    campaign = sweep_mod.load_campaign(campaign_dir)
    ntasks = ntasks or int(campaign.get("np", 1))
    if ntasks < 1 or (throttle is not None and throttle < 1):
        raise CampaignError(f"--ntasks {ntasks} / -j {throttle}: must be >= 1")
    site = site_options(campaign_dir, campaign["engine"], ntasks, options={
        "account": account, "qos": qos, "mem": mem, "constraint": constraint, "gres": gres,
        "partition": partition, "time": time}, sbatch_args=sbatch_args, lmp=lmp,
        liggghts=liggghts, mpirun=mpirun)
    partition, time = site.partition, site.time
    with sweep_mod.locked(campaign_dir, status_mod.LAUNCH_LOCK, blocking=False) as free:
        if not free:
            raise CampaignError(f"{campaign_dir}: a local launch is running on this campaign")
        campaign = sweep_mod.load_campaign(campaign_dir)
        # strict: with Slurm unreachable, a queued task could be submitted twice
        statuses = status_mod.statuses(campaign_dir, campaign, slurm=True, strict=True)
        todo, skipped = status_mod.select(statuses, retry_failed=retry_failed)
        if not todo:
            return Submission(None, [], None, skipped)
        lines = []
        for st in todo:
            if st.action == "run":
                status_mod.clean_outputs(campaign_dir, campaign, st.name)
            lines.append(st.run_dir + (" --resume" if st.action == "resume" else ""))
        index = len(campaign.get("jobs", [])) + 1
        job_name = "gf-" + sweep_mod.format_value(campaign_dir.name)[:40]
        script, listing = write_array(campaign_dir, index, lines, ntasks=ntasks,
                                      partition=partition, time=time, throttle=throttle,
                                      job_name=job_name, directives=site.directives,
                                      preamble=site.preamble, preamble_from=site.preamble_from,
                                      run_args=site.run_args, exports=site.exports)
        job_id = sbatch(script, cwd=campaign_dir)
        names = [st.name for st in todo]
        warnings = link_task_logs(campaign_dir, job_id, names)

        def record(data: dict[str, Any]) -> None:
            data.setdefault("jobs", []).append({
                "job_id": job_id, "index": index, "submitted": sweep_mod.now(),
                "script": str(script.relative_to(campaign_dir)),
                "list": str(listing.relative_to(campaign_dir)),
                "tasks": names, "ntasks": ntasks, "partition": partition, "time": time,
                "retry_failed": retry_failed, "site": site.recorded, "final": {},
            })
            by_name = sweep_mod.point_by_name(data)
            for i, name in enumerate(names):
                by_name[name]["launch"] = {"kind": "slurm", "job_id": job_id, "task": i,
                                           "at": sweep_mod.now()}

        sweep_mod.update_campaign(campaign_dir, record)
    return Submission(job_id, names, script, skipped, site.directives, warnings)
