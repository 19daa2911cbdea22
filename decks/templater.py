"""Render an experiment's deck for one engine and write a run directory.

Templates are Jinja2 text files, one per experiment and engine, under
``decks/templates/<engine>/<template>.in.j2``; shared pieces (the contact model, the run
control) are ``_*.j2`` includes. Numbers reach the templates in SI as the shortest
text that reads back to the same double (filter ``num``), so both engines see
bit-identical parameters.

A run directory written by :func:`write_run_dir` holds exactly: ``params.json`` (the
resolved parameters, derived quantities and run plan) and the deck ``in.<engine>``.
"""

from __future__ import annotations

import json
import os
import shutil
import tempfile
from importlib import metadata
from pathlib import Path
from typing import Any

import jinja2

from .engines import DEFAULT_MATERIALS, ENGINES, contact_context
from .params import Params, ParameterError
from .recipes import RECIPES

TEMPLATES_DIR = Path(__file__).parent / "templates"
PARAMS_FILE = "params.json"
DUMP_FILE = "dump.atoms"
RESTART_DIR = "restart"


def deck_name(engine: str) -> str:
    return f"in.{engine}"


def _num(x: Any) -> str:
    return repr(float(x))  # shortest text that reads back to the same double


_ENV = jinja2.Environment(
    loader=jinja2.FileSystemLoader(str(TEMPLATES_DIR)),
    undefined=jinja2.StrictUndefined,
    keep_trailing_newline=True,
    trim_blocks=True,
    lstrip_blocks=True,
)
_ENV.filters["num"] = _num


def granflow_version() -> str:
    try:
        return metadata.version("granflow")
    except metadata.PackageNotFoundError:  # pragma: no cover - running from a bare tree
        return "unknown"


def run_plan(p: Params) -> dict[str, Any]:
    """The recipe's context: geometry and run length for this experiment."""
    recipe = RECIPES.get(p.experiment.recipe)
    if recipe is None:
        raise ParameterError(f"experiment {p.experiment.name}: no recipe '{p.experiment.recipe}'")
    plan = recipe(p)
    plan.setdefault("thermo_every", p.values.get("thermo_every", max(1, plan["steps"] // 100)))
    plan.setdefault("restart_every", p.values.get("restart_every", 0))
    plan.setdefault("dump_file", DUMP_FILE)
    return plan


def render(p: Params, engine: str, *, restart_file: str | None = None,
           restart_step: int | None = None) -> str:
    """The deck text for ``engine``; with ``restart_file`` a deck that resumes from it.

    A resumed deck writes its time series to ``series.<restart_step>.dat`` (LIGGGHTS's
    ``fix ave/time`` cannot append), beside the first run's.
    """
    if engine not in ENGINES:
        raise ParameterError(f"engine = {engine!r}: must be one of {', '.join(ENGINES)}")
    name = f"{engine}/{p.experiment.template}.in.j2"
    try:
        template = _ENV.get_template(name)
    except jinja2.TemplateNotFound:
        raise ParameterError(
            f"experiment {p.experiment.name} has no {engine} deck (decks/templates/{name})"
        ) from None
    ctx: dict[str, Any] = {**p.values, **p.derived}
    plan = run_plan(p)
    ctx.update(contact_context(p, engine, tuple(plan.get("materials", DEFAULT_MATERIALS))))
    ctx.update(plan)
    if restart_file and "series_file" in plan:
        stem, _, ext = plan["series_file"].rpartition(".")
        ctx["series_file"] = f"{stem}.{restart_step}.{ext}"
    ctx.update(
        experiment=p.experiment.name,
        engine=engine,
        restart_file=restart_file,
        restart_dir=RESTART_DIR,
        dimension=p.experiment.dimension,
    )
    return template.render(**ctx)


def record(p: Params, engine: str) -> dict[str, Any]:
    """What ``params.json`` holds: parameters, derived values, the run plan, provenance."""
    plan = {k: v for k, v in run_plan(p).items() if k in
            ("steps", "dump_every", "dump_file", "thermo_every", "restart_every")}
    return {
        **p.as_record(),
        "engine": engine,
        "template": p.experiment.template,
        "deck": deck_name(engine),
        "run": plan,
        "granflow_version": granflow_version(),
    }


def write_run_dir(p: Params, engine: str, out: str | Path, *, force: bool = False) -> Path:
    """Write ``out`` with the parameters and the deck, atomically.

    Everything is rendered in memory first, so a bad template leaves nothing behind; the
    directory appears whole (written beside it, then renamed). A non-empty ``out`` is
    refused unless ``force``, which replaces it.
    """
    out = Path(out)
    files = {
        PARAMS_FILE: json.dumps(record(p, engine), indent=2, sort_keys=True) + "\n",
        deck_name(engine): render(p, engine),
    }
    if out.exists():
        if not out.is_dir():
            raise FileExistsError(f"{out} exists and is not a directory")
        if any(out.iterdir()) and not force:
            raise FileExistsError(f"{out} is not empty; refusing to overwrite (use --force)")
    out.parent.mkdir(parents=True, exist_ok=True)
    tmp = Path(tempfile.mkdtemp(prefix=f".{out.name}.", dir=out.parent))
    try:
        for name, text in files.items():
            (tmp / name).write_text(text)
        if out.exists():
            old = out.with_name(f".{out.name}.old.{os.getpid()}")
            out.rename(old)
            tmp.rename(out)
            shutil.rmtree(old)
        else:
            tmp.rename(out)
    except BaseException:
        shutil.rmtree(tmp, ignore_errors=True)
        raise
    return out


def load_run(run_dir: str | Path) -> dict[str, Any]:
    """The ``params.json`` record of a run directory."""
    path = Path(run_dir) / PARAMS_FILE
    if not path.is_file():
        raise FileNotFoundError(f"{run_dir} is not a granflow run directory (no {PARAMS_FILE})")
    return json.loads(path.read_text())
