"""A campaign's page: ``report/report.md`` with its tables and PNG figures.

Runs ``collect`` first (analyses and ``results.csv``), then draws every result column
against the first sweep axis (one curve per value of the second axis, if any). Each
figure's title carries the experiment, the engine and the fixed parameters; the page
lists the sweep, the results table and the campaign-level fits (``fits.json``).
"""

from __future__ import annotations

import io
import json
from pathlib import Path
from typing import Any

from granflow.core.io import atomic_write_bytes, atomic_write_text

from . import collect as collect_mod
from . import sweep as sweep_mod

REPORT_DIR = "report"


def _number(x: Any) -> float | None:
    try:
        return float(x)
    except (TypeError, ValueError):
        return None


def _figure(rows: list[dict[str, Any]], x_key: str, group_key: str | None, y_key: str,
            title: str, path: Path) -> None:
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    groups: dict[Any, list[tuple[float, float]]] = {}
    for r in rows:
        x, y = _number(r.get(x_key)), _number(r.get(y_key))
        if x is None or y is None:
            continue
        groups.setdefault(r.get(group_key) if group_key else None, []).append((x, y))
    fig, ax = plt.subplots(figsize=(5, 3.6))
    for g, pts in sorted(groups.items(), key=lambda kv: str(kv[0])):
        pts.sort()
        ax.plot([p[0] for p in pts], [p[1] for p in pts], "o-",
                label=f"{group_key} = {g}" if group_key else None)
    ax.set_xlabel(x_key)
    ax.set_ylabel(y_key)
    if group_key:
        ax.legend(fontsize=7)
    ax.set_title(title, fontsize=7)
    buf = io.BytesIO()
    fig.savefig(buf, format="png", dpi=100, bbox_inches="tight")
    plt.close(fig)
    atomic_write_bytes(path, buf.getvalue())


def write_campaign_report(campaign_dir: str | Path, *, jobs: int | None = None) -> Path:
    """Collect, then write ``CAMPAIGN/report/report.md`` and its figures; returns the page."""
    campaign_dir = Path(campaign_dir)
    campaign = sweep_mod.load_campaign(campaign_dir)
    res = collect_mod.collect(campaign_dir, jobs=jobs)
    out = campaign_dir / REPORT_DIR
    out.mkdir(exist_ok=True)
    axes = list(campaign.get("axes", {}))
    base = campaign.get("base", {})
    fixed = ", ".join(f"{k} = {v}" for k, v in base.items())
    title = f"{campaign['experiment']} on {campaign['engine']}; {fixed}"
    skip = {"run", "wall_time_s", "np", "error", *axes}
    results = [c for c in res.columns if c not in skip]
    lines = [f"# Campaign {campaign_dir.name}: {campaign['experiment']} on {campaign['engine']}", "",
             campaign.get("description", ""), "",
             f"Fixed parameters: {fixed or 'experiment defaults'}.  ",
             f"Axes ({campaign.get('mode', 'product')}): " +
             ", ".join(f"{k} = {v}" for k, v in campaign.get("axes", {}).items()) + "  ",
             f"Runs: {len(res.rows)} analysed, {len(res.unfinished)} not finished, "
             f"{len(res.errors)} failed analysis.", ""]
    if axes:
        for y in results:
            name = f"{y.replace('/', '_')}_vs_{axes[0]}.png"
            _figure(res.rows, axes[0], axes[1] if len(axes) > 1 else None, y, title, out / name)
            lines += [f"![{y} vs {axes[0]}]({name})", ""]
    lines += ["## Results", "", "| " + " | ".join(res.columns) + " |",
              "|" + "---|" * len(res.columns)]
    for r in res.rows:
        cells = []
        for c in res.columns:
            v = r.get(c, "")
            cells.append(f"{v:.4g}" if isinstance(v, float) else str(v))
        lines.append("| " + " | ".join(cells) + " |")
    if res.fits:
        lines += ["", "## Campaign fits", "", "```json", json.dumps(res.fits, indent=2, default=float), "```"]
    if res.unfinished:
        lines += ["", "Not finished: " + ", ".join(res.unfinished)]
    page = out / "report.md"
    atomic_write_text(page, "\n".join(lines) + "\n")
    return page
