"""Render an experiment's deck for one engine and write a run directory.

Templates are Jinja2 text files, one per experiment and engine, under
``decks/templates/<engine>/<template>.in.j2``; shared pieces (the contact model, the run
control) are ``_*.j2`` includes. Numbers reach the templates in SI as the shortest
text that reads back to the same double (filter ``num``), so both engines see
bit-identical parameters.

A run directory written by :func:`write_run_dir` holds ``params.json`` (the resolved
parameters, derived quantities and run plan) and the deck ``in.<engine>``, plus the input
files an experiment's recipe asks for (:func:`input_files`: wall meshes as ASCII STL, a
molecule file for LAMMPS insertion), each validated before anything is written.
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
#: Dump file name per ``dump_format``: LAMMPS writes ``dump custom`` in binary when the
#: name ends in ``.bin`` (postproc.dump reads both, by their first bytes).
DUMP_FILES = {"text": DUMP_FILE, "binary": DUMP_FILE + ".bin"}
#: Default ``dump_format`` per engine: binary where the binary dump names its columns
#: (LAMMPS); LIGGGHTS 3.8's binary dump has no column names, so text there.
DEFAULT_DUMP_FORMAT = {"lammps": "binary", "liggghts": "text"}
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


def dump_file_name(p: Params, engine: str | None = None) -> str:
    """The dump file of a run: ``dump_format`` if given, else the engine's default."""
    fmt = p.values.get("dump_format") or DEFAULT_DUMP_FORMAT.get(engine or "", "text")
    return DUMP_FILES[fmt]


def dump_path(run_dir: str | Path) -> Path:
    """The dump file of a written run directory (its name is in ``params.json``)."""
    return Path(run_dir) / load_run(run_dir)["run"]["dump_file"]


def run_plan(p: Params, engine: str | None = None) -> dict[str, Any]:
    """The recipe's context: geometry and run length for this experiment (the dump file
    name depends on the engine: :func:`dump_file_name`)."""
    recipe = RECIPES.get(p.experiment.recipe)
    if recipe is None:
        raise ParameterError(f"experiment {p.experiment.name}: no recipe '{p.experiment.recipe}'")
    plan = recipe(p)
    plan.setdefault("thermo_every", p.values.get("thermo_every", max(1, plan["steps"] // 100)))
    plan.setdefault("restart_every", p.values.get("restart_every", 0))
    plan.setdefault("dump_file", dump_file_name(p, engine))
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
    plan = run_plan(p, engine)
    ctx.update(contact_context(p, engine, tuple(plan.get("materials", DEFAULT_MATERIALS))))
    ctx.update(plan)
    if restart_file and "series_file" in plan:
        stem, _, ext = plan["series_file"].rpartition(".")
        ctx["series_file"] = f"{stem}.{restart_step}.{ext}"
    ctx.update(
        experiment=p.experiment.name,
        engine=engine,
        restart_file=restart_file,
        restart_step=restart_step or 0,
        restart_dir=RESTART_DIR,
        dimension=p.experiment.dimension,
    )
    return template.render(**ctx)


def record(p: Params, engine: str) -> dict[str, Any]:
    """What ``params.json`` holds: parameters, derived values, the run plan, provenance."""
    plan = {k: v for k, v in run_plan(p, engine).items() if k in
            ("steps", "dump_every", "dump_file", "thermo_every", "restart_every")}
    return {
        **p.as_record(),
        "engine": engine,
        "template": p.experiment.template,
        "deck": deck_name(engine),
        "run": plan,
        "granflow_version": granflow_version(),
    }


def input_files(p: Params) -> dict[str, Any]:
    """Files beside the deck that the recipe asks for (text, or a mesh), validated.

    ``meshes`` (name -> :class:`granflow.wall_meshes.Mesh`) become ``<name>.stl``, each
    checked (no degenerate or duplicate triangles, every node inside the box) with an error
    naming the mesh and the rule; ``molecule_file`` is a one-grain LAMMPS molecule (the
    template ``fix deposit`` inserts: diameter d, mass m).
    """
    plan = run_plan(p)
    files: dict[str, Any] = {}
    meshes = plan.get("meshes") or {}
    if meshes:
        from granflow.wall_meshes.mesh import MeshError
        from granflow.wall_meshes.validate import validate_mesh

        x0, x1, y0, y1, z0, z1 = plan["box"]
        for name, mesh in meshes.items():
            try:
                validate_mesh(mesh, name=name, box=((x0, x1), (y0, y1), (z0, z1)))
            except MeshError as exc:
                raise ParameterError(f"experiment {p.experiment.name}: {exc}") from None
            files[plan["mesh_files"][name]] = mesh
    if "molecule_file" in plan:
        files[plan["molecule_file"]] = (
            f"# granflow: one grain for fix deposit (d = {_num(p['d'])} m, m = {_num(p['m'])} kg)\n"
            "1 atoms\n\nCoords\n\n1 0 0 0\n\nTypes\n\n1 1\n\n"
            f"Diameters\n\n1 {_num(p['d'])}\n\nMasses\n\n1 {_num(p['m'])}\n")
    return files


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
        **input_files(p),
    }
    if out.exists():
        if not out.is_dir():
            raise FileExistsError(f"{out} exists and is not a directory")
        if any(out.iterdir()) and not force:
            raise FileExistsError(f"{out} is not empty; refusing to overwrite (use --force)")
    out.parent.mkdir(parents=True, exist_ok=True)
    tmp = Path(tempfile.mkdtemp(prefix=f".{out.name}.", dir=out.parent))
    try:
        for name, content in files.items():
            if isinstance(content, str):
                (tmp / name).write_text(content)
            else:  # a wall mesh
                from granflow.wall_meshes.mesh import write_stl

                write_stl(content, tmp / name)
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
