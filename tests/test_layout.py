"""The package's layers (docs/architecture.md): a module imports only from its own layer and
the layers below it."""

from __future__ import annotations

import ast
from pathlib import Path

PACKAGE = Path(__file__).resolve().parents[1] / "jaxmotion"
LAYERS = [
    {"_small", "_bernstein", "_roots", "_quaternion", "_status", "_spline", "_atomic"},
    {"_motion", "_native"},
    {"_precision", "_validate"},
    {"_pair", "_estimate", "_interpolate", "_feasibility", "_diagnostics"},
    {"_timing", "_retime"},
    {"_objectives", "_banded", "_tune"},
    {"_contact", "_formats", "_storage", "_examples", "_resample"},
    {"__init__", "_cli", "__main__", "plot"},
]
CYCLES = {frozenset({"_motion", "_native"})}  # the kernel evaluates a Motion; Motion calls the kernel


def _imports(path: Path) -> set[str]:
    out = set()
    for node in ast.walk(ast.parse(path.read_text())):
        if isinstance(node, ast.ImportFrom) and node.level == 1:
            if node.module:
                out.add(node.module.split(".")[0])
            else:
                out.update(alias.name for alias in node.names)
    return out


def test_every_module_has_a_layer():
    modules = {p.stem for p in PACKAGE.glob("*.py")}
    placed = set().union(*LAYERS)
    assert modules == placed, f"unplaced: {sorted(modules - placed)}, gone: {sorted(placed - modules)}"


def test_imports_go_down_the_layers():
    layer = {name: k for k, names in enumerate(LAYERS) for name in names}
    upward = []
    for path in sorted(PACKAGE.glob("*.py")):
        for target in _imports(path):
            if target in layer and layer[target] > layer[path.stem]:
                upward.append(f"{path.stem} -> {target}")
    assert not upward, f"imports up the layers: {upward}"


def test_no_import_cycles_but_the_known_one():
    graph = {p.stem: _imports(p) & {q.stem for q in PACKAGE.glob("*.py")} for p in PACKAGE.glob("*.py")}
    cycles = {frozenset({a, b}) for a in graph for b in graph[a] if a in graph.get(b, set()) and a != b}
    assert cycles == CYCLES
