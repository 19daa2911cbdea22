"""The layers of granflow point one way (see granflow/core/__init__.py).

Every import between granflow's own modules, at the top of a file or inside a function,
is read from the source with ``ast`` and checked: a module imports only modules of its own
layer or below, ``postproc`` never imports the decks, the runner, the CLI or campaigns,
``decks`` never imports ``postproc``, and no two modules import each other in a cycle.
"""

from __future__ import annotations

import ast
from pathlib import Path

ROOT = Path(__file__).resolve().parents[1]
#: import name -> source folder (as setup.py maps them)
FOLDERS = {"granflow": "granflow", "granflow.decks": "decks", "granflow.postproc": "postproc",
           "granflow.validation": "validation", "granflow.wall_meshes": "wall_meshes",
           "granflow.sweeps": "sweeps"}
#: (prefix, layer), the longest matching prefix wins
LAYERS = [
    ("granflow", 0),  # the package's __init__ (its version)
    ("granflow.core", 0),
    ("granflow.engines", 1), ("granflow.wall_meshes", 1),
    ("granflow.postproc.dump", 1), ("granflow.postproc.dump_kernel", 1),
    ("granflow.postproc.series", 1),
    ("granflow.decks", 2),
    ("granflow.runner", 3), ("granflow.run_checks", 3),
    ("granflow.postproc", 4),
    ("granflow.analyzers", 6), ("granflow.experiments", 6), ("granflow.campaign", 6), ("granflow.validation", 6), ("granflow.sweeps", 6),
    ("granflow.cli", 7), ("granflow.api", 7),
]
#: (importer prefix, imported prefixes it must never import)
FORBIDDEN = [
    ("granflow.postproc", ("granflow.decks", "granflow.runner", "granflow.run_checks",
                           "granflow.cli", "granflow.campaign", "granflow.analyzers",
                           "granflow.experiments", "granflow.validation")),
    ("granflow.decks", ("granflow.postproc",)),
    ("granflow.wall_meshes", ("granflow.decks",)),
]


def _modules() -> dict[str, Path]:
    out = {}
    for pkg, folder in FOLDERS.items():
        for f in (ROOT / folder).rglob("*.py"):
            if "__pycache__" in f.parts:
                continue
            rel = f.relative_to(ROOT / folder).with_suffix("")
            parts = [p for p in rel.parts if p != "__init__"]
            out[".".join([pkg, *parts])] = f
    return out


def _imports(name: str, path: Path, known: set[str]) -> set[str]:
    """granflow modules ``name`` imports anywhere in its source."""
    is_pkg = path.name == "__init__.py"
    base = name.split(".") if is_pkg else name.split(".")[:-1]
    found = set()
    tree = ast.parse(path.read_text(), str(path))
    typing_only = {id(n) for node in ast.walk(tree) if isinstance(node, ast.If)
                   and "TYPE_CHECKING" in ast.unparse(node.test) for n in ast.walk(node)}
    for node in ast.walk(tree):
        targets = []
        if id(node) in typing_only:  # `if TYPE_CHECKING:` imports never run
            continue
        if isinstance(node, ast.Import):
            targets = [a.name for a in node.names]
        elif isinstance(node, ast.ImportFrom):
            mod = node.module or ""
            if node.level:
                mod = ".".join(base[:len(base) - node.level + 1] + ([mod] if mod else []))
            # `from pkg import sub` imports the submodule; `from pkg import name`, pkg itself
            targets = [f"{mod}.{a.name}" if f"{mod}.{a.name}" in known else mod
                       for a in node.names]
        for t in targets:
            while t and t not in known:
                t = t.rpartition(".")[0]
            if t and t != name:
                found.add(t)
    return found


def _layer(name: str) -> int:
    best = max((p for p, _ in LAYERS if name == p or name.startswith(p + ".")), key=len)
    return dict(LAYERS)[best]


#: (importer, imported) edges left out: the package's __init__ re-exports the top-level
#: API lazily (a module __getattr__ imports granflow.api on first use, never at import).
LAZY_EXPORTS = {("granflow", "granflow.api")}


def _graph() -> dict[str, set[str]]:
    mods = _modules()
    return {n: {m for m in _imports(n, p, set(mods)) if (n, m) not in LAZY_EXPORTS}
            for n, p in mods.items()}


def test_every_module_has_a_layer():
    for name in _graph():
        assert _layer(name) >= 0


def test_imports_point_down():
    bad = [f"{a} (layer {_layer(a)}) imports {b} (layer {_layer(b)})"
           for a, deps in _graph().items() for b in deps if _layer(b) > _layer(a)]
    assert not bad, "\n".join(sorted(bad))


def test_forbidden_imports():
    bad = []
    for a, deps in _graph().items():
        for prefix, banned in FORBIDDEN:
            if a == prefix or a.startswith(prefix + "."):
                bad += [f"{a} imports {b}" for b in deps
                        if any(b == x or b.startswith(x + ".") for x in banned)]
    assert not bad, "\n".join(sorted(bad))


def test_no_import_cycles():
    graph = _graph()
    index, low, stack, on, cycles, counter = {}, {}, [], set(), [], [0]

    def visit(v: str) -> None:  # Tarjan's strongly connected components
        index[v] = low[v] = counter[0]
        counter[0] += 1
        stack.append(v)
        on.add(v)
        for w in graph.get(v, ()):
            if w not in index:
                visit(w)
                low[v] = min(low[v], low[w])
            elif w in on:
                low[v] = min(low[v], index[w])
        if low[v] == index[v]:
            comp = []
            while True:
                w = stack.pop()
                on.discard(w)
                comp.append(w)
                if w == v:
                    break
            # a package importing its own submodules (its __init__) is not a cycle
            if len(comp) > 1:
                cycles.append(sorted(comp))

    for v in graph:
        if v not in index:
            visit(v)
    assert not cycles, cycles
