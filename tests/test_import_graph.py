"""The package's import graph: no cycle between modules, and no import from a lower layer to a
higher one or between two modules of one layer that are different packages (function-level
imports count too: a lazy import still couples the two).

Layers, low → high; a layer's packages each import only themselves and the layers below::

    base utilities (errors, fileio, paths, config, stamps, device, presets, jobs, threads,
    budget, catalog, progress, distributed, plot_style)
    < metrics < engine < data < rays < render
    < training | evaluation | experiments
    < runs < reproduce viewer < download < cli

``training | evaluation | experiments``: three layers side by side, none of which imports
another (training validates with `metrics`, below it, not with evaluation). ``reproduce
viewer``: one layer (peers).

An import of ``a.b.c`` also runs the packages ``a.b`` and ``a`` (their ``__init__``), so the
graph has an edge to each of them too, except to the importing module's own packages (those
are already being imported).
"""

from __future__ import annotations

import ast
from pathlib import Path

import autoint_cli

ROOT = Path(autoint_cli.__file__).parent
LAYERS = [
    {
        "errors",
        "fileio",
        "paths",
        "config",
        "stamps",
        "device",
        "presets",
        "jobs",
        "threads",
        "budget",
        "catalog",
        "plugins",
    }
    | {"progress", "distributed", "plot_style", "__init__"},
    {"metrics"},
    {"engine"},
    {"data"},
    {"rays"},
    {"render"},
    ({"training"}, {"evaluation"}, {"experiments"}),  # side by side: no import between them
    {"runs"},
    {"reproduce", "viewer"},
    {"download"},
    {"cli", "__main__", "torchrun"},
]


def module_names() -> dict[str, Path]:
    out = {}
    for path in ROOT.rglob("*.py"):
        parts = ("autoint_cli", *path.relative_to(ROOT).with_suffix("").parts)
        if parts[-1] == "__init__" and len(parts) > 1:
            parts = parts[:-1]
        out[".".join(parts)] = path
    return out


MODULES = module_names()


def is_package(name: str) -> bool:
    return MODULES[name].name == "__init__.py"


def imports(name: str) -> set[str]:
    """The package modules ``name`` imports, anywhere in its body."""
    package = name if is_package(name) else name.rsplit(".", 1)[0]
    found = set()
    for node in ast.walk(ast.parse(MODULES[name].read_text(encoding="utf-8"))):
        if isinstance(node, ast.Import):
            targets = [a.name for a in node.names]
        elif isinstance(node, ast.ImportFrom):
            if node.level:
                base = package.split(".")
                base = base[: len(base) - node.level + 1]
                stem = ".".join(base + ([node.module] if node.module else []))
            else:
                stem = node.module or ""
            # ``from pkg import sub``: the submodule when there is one, else the package
            targets = [
                f"{stem}.{a.name}" if f"{stem}.{a.name}" in MODULES else stem for a in node.names
            ]
        else:
            continue
        for target in targets:
            while target and target not in MODULES:  # ``import a.b.fn``-like: the module
                target = target.rpartition(".")[0]
            if not target.startswith("autoint_cli") or target == name:
                continue
            found.add(target)
            parts = target.split(".")
            for i in range(2, len(parts)):  # the packages an import of ``target`` runs
                parent = ".".join(parts[:i])
                if not name.startswith(parent + ".") and parent != name:
                    found.add(parent)
    return found


GRAPH = {name: imports(name) for name in MODULES}


def top(name: str) -> str:
    return name.split(".")[1] if "." in name else "__init__"


def place(name: str) -> tuple[int, int]:
    """(height, column): the layer's index in `LAYERS`, and which of side-by-side layers."""
    for height, entry in enumerate(LAYERS):
        for column, names in enumerate(entry if isinstance(entry, tuple) else (entry,)):
            if top(name) in names:
                return height, column
    raise AssertionError(f"{name}: in no layer (add {top(name)!r} to LAYERS in this test)")


def layer(name: str) -> int:
    return place(name)[0]


def test_the_graph_sees_the_imports():
    # a relative, a lazy (function-level) and a package import each make an edge
    assert "autoint_cli.rays.container" in GRAPH["autoint_cli.rays.source"]
    assert "autoint_cli.data.builtin" in GRAPH["autoint_cli.data"]  # inside load_scene
    assert "autoint_cli.rays" in GRAPH["autoint_cli.render.field"]
    assert "autoint_cli.evaluation" in GRAPH["autoint_cli.runs"]  # runs its __init__
    assert len(GRAPH) > 60


def test_no_import_goes_up_a_layer():
    bad = [
        f"{a} (layer {layer(a)}) imports {b} (layer {layer(b)})"
        for a, targets in sorted(GRAPH.items())
        for b in sorted(targets)
        if layer(b) > layer(a)
    ]
    assert not bad, "\n".join(bad)


def test_no_import_goes_sideways():
    """Layers side by side (training, evaluation, experiments) import only the layers below,
    never one another."""
    bad = [
        f"{a} imports {b}"
        for a, targets in sorted(GRAPH.items())
        for b in sorted(targets)
        if layer(a) == layer(b) and place(a) != place(b)
    ]
    assert not bad, "\n".join(bad)


def test_the_docstring_states_the_order_checked():
    """The docstring's diagram lists the layers in `LAYERS`' order."""
    doc = " ".join(__doc__.split())
    diagram = doc[doc.index("< metrics") :] + " "
    names = [set().union(*e) if isinstance(e, tuple) else e for e in LAYERS[1:]]
    positions = [min(diagram.find(f" {n} ") % len(diagram) for n in layer) for layer in names]
    assert positions == sorted(positions) and max(positions) < len(diagram) - 1


def test_no_import_cycle():
    """Depth-first search; a back edge closes a cycle, reported as its modules in order."""
    state: dict[str, int] = {}  # 1: on the current path, 2: done
    path: list[str] = []
    cycles: list[list[str]] = []

    def visit(node: str) -> None:
        state[node] = 1
        path.append(node)
        for nxt in sorted(GRAPH[node]):
            if state.get(nxt) == 1:
                cycles.append(path[path.index(nxt) :] + [nxt])
            elif nxt not in state:
                visit(nxt)
        path.pop()
        state[node] = 2

    for node in sorted(GRAPH):
        if node not in state:
            visit(node)
    assert not cycles, "\n".join(" → ".join(c) for c in cycles)
