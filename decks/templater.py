"""Render an experiment's deck for one engine and write a run directory.

Templates are Jinja2 text files, one per experiment and engine, under
``decks/templates/<engine>/<template>.in.j2``; shared pieces (the contact model, the run
control) are ``_*.j2`` includes. Numbers reach the templates in SI as the shortest
text that reads back to the same double (filter ``num``), so both engines see
bit-identical parameters.

A run directory written by :func:`write_run_dir` holds ``params.json`` (the resolved
parameters, derived quantities, run plan and the deck's sha256), the deck ``in.<engine>``
and a copy of the experiment file (``experiment.toml``), plus the input files an experiment's recipe asks for (:func:`input_files`: wall meshes as ASCII STL, a
molecule file for LAMMPS insertion), each validated before anything is written.
"""

from __future__ import annotations

import hashlib
import json
import os
import re
import shutil
from importlib import metadata
from pathlib import Path
from typing import Any

import jinja2

from granflow.core.io import is_cwd_or_above, shared_temp_dir
from granflow.core.rundir import EXPERIMENT_FILE, PARAMS_FILE, RESTART_DIR, deck_name, series_name
from granflow.engines import engine as get_engine

from .engines import DEFAULT_MATERIALS, ENGINES, contact_context
from .params import ParameterError, Params, check_name
from .recipes import DUMP_COLUMNS, RECIPES

TEMPLATES_DIR = Path(__file__).parent / "templates"
DUMP_FILE = "dump.atoms"
#: Dump file name per ``dump_format``: LAMMPS writes ``dump custom`` in binary when the
#: name ends in ``.bin`` (postproc.dump reads both, by their first bytes).
DUMP_FILES = {"text": DUMP_FILE, "binary": DUMP_FILE + ".bin"}

# LAMMPS and LIGGGHTS execute `shell`, `include`, `python`, expand `$x`/`${x}` and continue
# lines on `&`: every string that reaches a deck from outside the templates is checked
# against one of these patterns first, so nothing from a user can end a line or add a command.
#: A file name or relative path the deck reads or writes.
SAFE_PATH = re.compile(r"[A-Za-z0-9_][A-Za-z0-9_.-]{0,127}(/[A-Za-z0-9_][A-Za-z0-9_.-]{0,127}){0,7}")
#: A choice value (``base = "rough"``, ``tangential = "coulomb"``).
SAFE_WORD = re.compile(r"[A-Za-z0-9_]{1,64}")
#: Commands no template writes: a rendered deck whose line starts with one is refused.
_FORBIDDEN_COMMANDS = re.compile(r"^\s*(shell|include|python|plugin|label\s+\S*\s*\$)\b",
                                 re.MULTILINE)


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
    fmt = p.values.get("dump_format") or (get_engine(engine).default_dump_format
                                          if engine else "text")
    return DUMP_FILES[fmt]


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


def _unsafe(rule: re.Pattern[str], value: object) -> bool:
    return not (isinstance(value, str) and rule.fullmatch(value))


def check_deck_strings(ctx: dict[str, Any]) -> None:
    """Refuse a render context whose user-reachable strings could inject engine commands.

    The experiment name, every file or folder name (keys ``*_file``, ``*_dir``, the mesh
    files) and every string parameter value must pass :func:`params.check_name` or match
    :data:`SAFE_PATH` or :data:`SAFE_WORD`; the error names the key and the rule.
    """
    check_name(ctx.get("experiment"))
    for key, value in ctx.items():
        if value is None:
            continue
        if key.endswith(("_file", "_dir")) and _unsafe(SAFE_PATH, value):
            raise ParameterError(f"{key} = {value!r}: a file name in a deck must be letters, "
                                 "digits, '_', '.', '-' and '/' only")
    for name in [*(ctx.get("mesh_files") or {}).values(), *(ctx.get("copied_files") or {})]:
        if _unsafe(SAFE_PATH, name):
            raise ParameterError(f"mesh file {name!r}: letters, digits, '_', '.', '-' only")


def check_parameter_strings(values: dict[str, Any]) -> None:
    """Every string parameter value must be a plain word (choices are, once validated);
    ``path`` values (``start_from``) never reach a deck: it reads a copy (``copied_files``)."""
    from .params import SPECS

    for key, value in values.items():
        if key in SPECS and SPECS[key].kind == "path":
            continue
        if isinstance(value, str) and _unsafe(SAFE_WORD, value):
            raise ParameterError(f"{key} = {value!r}: a text value must be a plain word "
                                 "(letters, digits, '_')")


#: Atom-dump columns added beside a contact dump (``contact_dump = true``): the total force
#: and torque each grain felt in the step, from which the coarse graining recovers the
#: half-step velocities the step's contact forces were evaluated at
#: (granflow.postproc.applied_forces).
CONTACT_DUMP_ATOM_COLUMNS = ("fx", "fy", "fz", "tqx", "tqy", "tqz")


def dump_columns(template: str, engine: str, values: dict[str, Any] | None = None) -> list[str]:
    """The dump columns of ``template`` on ``engine`` (:data:`recipes.DUMP_COLUMNS`), and
    :data:`CONTACT_DUMP_ATOM_COLUMNS` where ``values`` ask for a contact dump."""
    out: list[str] = []
    for col in DUMP_COLUMNS[template]:
        out += get_engine(engine).wall_force_columns(col[1]) if isinstance(col, tuple) else [col]
    if values and values.get("contact_dump"):
        out += list(CONTACT_DUMP_ATOM_COLUMNS)
    return out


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
        ctx["series_file"] = series_name(restart_step)
    ctx.update(
        experiment=p.experiment.name,
        engine=engine,
        restart_file=restart_file,
        restart_step=restart_step or 0,
        restart_dir=RESTART_DIR,
        dimension=p.experiment.dimension,
    )
    ctx["dump_columns"] = " ".join(dump_columns(p.experiment.template, engine, p.values))
    check_parameter_strings(p.values)
    check_deck_strings(ctx)
    text = template.render(**ctx)
    bad = _FORBIDDEN_COMMANDS.search(text)
    if bad:  # a template bug, never a user's input: the checks above stop those
        raise ParameterError(f"the {engine} deck of {p.experiment.name} would run "
                             f"{bad.group(0).strip()!r}; refusing to write it")
    return text


def sha256_text(text: str) -> str:
    return hashlib.sha256(text.encode()).hexdigest()


def record(p: Params, engine: str, deck_text: str | None = None) -> dict[str, Any]:
    """What ``params.json`` holds: parameters, derived values, the run plan, provenance
    (granflow's version, the experiment file copied beside it, the deck's sha256)."""
    plan = {k: v for k, v in run_plan(p, engine).items() if k in
            ("steps", "dump_every", "dump_file", "thermo_every", "restart_every")}
    rec = {
        **p.as_record(),
        "engine": engine,
        "template": p.experiment.template,
        "deck": deck_name(engine),
        "run": plan,
        "granflow_version": granflow_version(),
        "experiment_file": EXPERIMENT_FILE,
        "experiment_source": str(p.experiment.path),
    }
    if deck_text is not None:
        rec["deck_sha256"] = sha256_text(deck_text)
    return rec


def input_files(p: Params) -> dict[str, Any]:
    """Files beside the deck that the recipe asks for (text, or a mesh), validated.

    ``meshes`` (name -> :class:`granflow.wall_meshes.Mesh`) become ``<name>.stl``, each
    checked (no degenerate or duplicate triangles, every node inside the box) with an error
    naming the mesh and the rule; ``molecule_file`` is a one-grain LAMMPS molecule (the
    template ``fix deposit`` inserts: diameter d, mass m); ``rigid`` brings its bodies' file.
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
    for name, source in (plan.get("copied_files") or {}).items():  # e.g. a settled state
        if _unsafe(SAFE_PATH, name):
            raise ParameterError(f"copied file {name!r}: letters, digits, '_', '.', '-' only")
        try:
            files[name] = Path(source).read_bytes()
        except OSError as exc:
            raise ParameterError(f"{source}: cannot be read ({exc.strerror or exc})") from None
    rigid = plan.get("rigid")
    if rigid:  # the rigid bodies of grains with another moment of inertia (recipes.rigid_inertia)
        files[rigid["infile"]] = rigid["infile_text"]
    if "molecule_file" in plan:
        files[plan["molecule_file"]] = (
            f"# granflow: one grain for fix deposit (d = {_num(p['d'])} m, m = {_num(p['m'])} kg)\n"
            "1 atoms\n\nCoords\n\n1 0 0 0\n\nTypes\n\n1 1\n\n"
            f"Diameters\n\n1 {_num(p['d'])}\n\nMasses\n\n1 {_num(p['m'])}\n")
    return files


def _refuse_replacing(out: Path) -> None:
    """``--force`` replaces a granflow run directory, nothing else a user made."""
    if is_cwd_or_above(out):
        raise FileExistsError(f"{out} is the current directory or one above it; refusing to "
                              "replace it (give a new run directory)")
    if not (out / PARAMS_FILE).is_file():
        raise FileExistsError(f"{out} is not empty and is not a granflow run directory (no "
                              f"{PARAMS_FILE}); refusing to replace it, even with --force")
    from granflow.core.lock import assert_idle

    assert_idle(out, purpose="replace it")


def write_run_dir(p: Params, engine: str, out: str | Path, *, force: bool = False) -> Path:
    """Write ``out`` with the parameters, the deck and the experiment file, atomically.

    Everything is rendered in memory first, so a bad template leaves nothing behind; the
    directory appears whole (written beside it, then renamed; into an existing empty
    directory, file by file). A non-empty ``out`` is refused unless ``force`` and it is a
    granflow run directory that no process is running, which is then replaced. A symbolic
    link is refused. Files and folders follow the user's umask.
    """
    out = Path(out)
    deck = render(p, engine)
    files = {
        PARAMS_FILE: json.dumps(record(p, engine, deck), indent=2, sort_keys=True) + "\n",
        deck_name(engine): deck,
        EXPERIMENT_FILE: p.experiment.path.read_bytes(),
        **input_files(p),
    }
    if out.is_symlink():
        raise FileExistsError(f"{out} is a symbolic link; give the directory itself "
                              f"({os.path.realpath(out)})")
    replace = False
    if out.exists():
        if not out.is_dir():
            raise FileExistsError(f"{out} exists and is not a directory")
        if any(out.iterdir()):
            if not force:
                raise FileExistsError(f"{out} is not empty; refusing to overwrite (use --force "
                                      "to replace a granflow run directory)")
            _refuse_replacing(out)
            replace = True
    parent = out.resolve().parent
    parent.mkdir(parents=True, exist_ok=True)
    tmp = shared_temp_dir(parent, prefix=f".{out.resolve().name}.")
    try:
        for name, content in files.items():
            if isinstance(content, bytes):
                (tmp / name).write_bytes(content)
            elif isinstance(content, str):
                (tmp / name).write_text(content)
            else:  # a wall mesh
                from granflow.wall_meshes.mesh import write_stl

                write_stl(content, tmp / name)
        if replace:
            old = parent / f".{out.resolve().name}.old.{os.getpid()}"
            out.rename(old)
            tmp.rename(out)
            shutil.rmtree(old)
        elif out.exists():  # an empty directory, perhaps the current one: fill it in place
            for f in tmp.iterdir():
                f.rename(out / f.name)
            tmp.rmdir()
        else:
            tmp.rename(out)
    except BaseException:
        shutil.rmtree(tmp, ignore_errors=True)
        raise
    return out
