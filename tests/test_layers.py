"""The house's arrows point down: every import of every module (function-level ones too) is checked
against the layer order of docs/design.md, and the module graph has no circle.

Layers, bottom to top (a module may import its own group or any lower layer, never a sibling group
of the same layer or anything above):

    0  controllers · drivers          pure math · CAN; they import nothing of each other or above
    1  plant_emulator                 the machine (may use drivers and controllers)
    2  hil (package docstring), hil.errors
    3  hil.clock · hil.results · hil.telemetry
    4  hil.config · hil.paper
    5  hil.engine
    6  hil.session
    7  hil.campaign
    8  hil.tuning                     tuning gains on a campaign (Optuna)
    9  hil.commands · hil.api          the command line · the Python API (docs/api.md)
   10  hil.__main__
"""

from __future__ import annotations

import ast
from pathlib import Path

import pytest

ROOT = Path(__file__).resolve().parents[1]
PACKAGES = ("controllers", "drivers", "plant_emulator", "hil")
LAYERS = {
    "controllers": 0, "drivers": 0,
    "plant_emulator": 1,
    "hil": 2, "hil.errors": 2,
    "hil.clock": 3, "hil.results": 3, "hil.telemetry": 3,
    "hil.config": 4, "hil.paper": 4,
    "hil.engine": 5,
    "hil.session": 6,
    "hil.campaign": 7,
    "hil.tuning": 8,
    "hil.commands": 9, "hil.api": 9,
    "hil.__main__": 10,
}


def module_name(path: Path) -> str:
    parts = list(path.relative_to(ROOT).with_suffix("").parts)
    return ".".join(parts[:-1] if parts[-1] == "__init__" else parts)


def group_of(module: str) -> str:
    """The layer group of a module: its top package, or for hil its first sub-package/module."""
    parts = module.split(".")
    if parts[0] == "hil" and len(parts) > 1:
        return f"hil.{parts[1]}"
    return parts[0]


def project_imports(source: str, known: set[str]) -> set[str]:
    """Project modules imported anywhere in `source` (module level or inside functions)."""
    found = set()
    for node in ast.walk(ast.parse(source)):
        if isinstance(node, ast.Import):
            names = [alias.name for alias in node.names]
        elif isinstance(node, ast.ImportFrom) and node.level == 0 and node.module:
            names = [node.module] + [f"{node.module}.{alias.name}" for alias in node.names]
        else:
            continue
        for name in names:
            if name.split(".")[0] not in PACKAGES:
                continue
            while name and name not in known:
                name = name.rpartition(".")[0]
            if name:
                found.add(name)
    return found


def import_graph(sources: dict[str, str]) -> dict[str, set[str]]:
    known = set(sources)
    return {m: project_imports(src, known) - {m} for m, src in sources.items()}


def layer_violations(graph: dict[str, set[str]]) -> list[str]:
    out = []
    for importer, imported in sorted(graph.items()):
        g_from = group_of(importer)
        for target in sorted(imported):
            g_to = group_of(target)
            if g_from == g_to:
                continue
            if g_from not in LAYERS or g_to not in LAYERS:
                out.append(f"{importer} -> {target}: group {g_from if g_from not in LAYERS else g_to} has no layer")
            elif LAYERS[g_to] >= LAYERS[g_from]:
                out.append(f"{importer} (layer {LAYERS[g_from]}) imports {target} (layer {LAYERS[g_to]})")
    return out


def circles(graph: dict[str, set[str]]) -> list[list[str]]:
    """Every strongly connected component of more than one module (Tarjan)."""
    index: dict[str, int] = {}
    low: dict[str, int] = {}
    stack: list[str] = []
    on_stack: set[str] = set()
    found: list[list[str]] = []

    def visit(v: str) -> None:
        index[v] = low[v] = len(index)
        stack.append(v)
        on_stack.add(v)
        for w in graph.get(v, ()):
            if w not in index:
                visit(w)
                low[v] = min(low[v], low[w])
            elif w in on_stack:
                low[v] = min(low[v], index[w])
        if low[v] == index[v]:
            component = []
            while True:
                w = stack.pop()
                on_stack.discard(w)
                component.append(w)
                if w == v:
                    break
            if len(component) > 1:
                found.append(sorted(component))

    for v in sorted(graph):
        if v not in index:
            visit(v)
    return found


def project_sources() -> dict[str, str]:
    return {module_name(p): p.read_text() for pkg in PACKAGES for p in (ROOT / pkg).rglob("*.py")}


def test_every_import_points_down():
    assert layer_violations(import_graph(project_sources())) == []


def test_no_import_circle():
    assert circles(import_graph(project_sources())) == []


def test_every_module_has_a_layer():
    assert {group_of(m) for m in project_sources()} <= set(LAYERS)


@pytest.mark.parametrize("importer, source, expected", [
    ("controllers.pi", "from hil.errors import ConfigError\n", "controllers.pi (layer 0) imports hil.errors (layer 2)"),
    ("drivers.bus", "def f():\n    import controllers.pi\n", "drivers.bus (layer 0) imports controllers.pi (layer 0)"),
    ("hil.engine.sil", "from hil.commands.main import main\n", "hil.engine.sil (layer 5) imports hil.commands.main (layer 9)"),
])
def test_a_planted_upward_import_is_caught(importer, source, expected):
    sources = project_sources()
    sources[importer] = sources.get(importer, "") + source
    assert expected in layer_violations(import_graph(sources))


def test_a_planted_circle_is_caught():
    sources = project_sources()
    sources["hil.results.metrics"] += "\nimport hil.results.trace\n"
    sources["hil.results.trace"] += "\nimport hil.results.metrics\n"
    assert ["hil.results.metrics", "hil.results.trace"] in [c for c in circles(import_graph(sources))]
