"""The package's import graph has no circle: an AST pass over src/facedrive, function-level imports counted."""

from __future__ import annotations

import ast
from pathlib import Path

SRC = Path(__file__).resolve().parents[1] / "src" / "facedrive"


def _modules() -> dict[str, tuple[Path, bool]]:
    modules = {}
    for path in SRC.rglob("*.py"):
        parts = list(path.relative_to(SRC.parent).with_suffix("").parts)
        package = parts[-1] == "__init__"
        modules[".".join(parts[:-1] if package else parts)] = (path, package)
    return modules


def import_graph() -> dict[str, set[str]]:
    """Module -> the facedrive modules it imports anywhere in its body (top level or inside functions).

    ``from . import sub`` depends on the submodule only; ``from .pkg import name`` on the package
    (its ``__init__`` runs) unless every name is a submodule.
    """
    modules = _modules()
    graph = {}
    for name, (path, package) in modules.items():
        here = name if package else name.rsplit(".", 1)[0]
        deps = set()
        for node in ast.walk(ast.parse(path.read_text(encoding="utf-8"))):
            if isinstance(node, ast.Import):
                deps.update(a.name for a in node.names if a.name in modules)
            elif isinstance(node, ast.ImportFrom):
                if node.level:
                    base = here.split(".")[: len(here.split(".")) - (node.level - 1)]
                    target = ".".join(base + ([node.module] if node.module else []))
                else:
                    target = node.module or ""
                subs = [f"{target}.{a.name}" for a in node.names if f"{target}.{a.name}" in modules]
                deps.update(subs)
                if target in modules and len(subs) < len(node.names):
                    deps.add(target)
        deps.discard(name)
        graph[name] = deps
    return graph


def import_cycles(graph: dict[str, set[str]]) -> list[list[str]]:
    """The strongly connected components with more than one module (Tarjan), each sorted."""
    index, low, stack, on_stack, cycles = {}, {}, [], set(), []

    def visit(v):
        index[v] = low[v] = len(index)
        stack.append(v)
        on_stack.add(v)
        for w in sorted(graph[v]):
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
                cycles.append(sorted(component))

    for v in sorted(graph):
        if v not in index:
            visit(v)
    return cycles


def test_the_import_graph_has_no_circle():
    graph = import_graph()
    assert len(graph) > 50 and "facedrive.cli" in graph
    cycles = import_cycles(graph)
    described = ["; ".join(f"{m} -> {', '.join(sorted(graph[m] & set(c)))}" for m in c) for c in cycles]
    assert not cycles, "import circles: " + " | ".join(described)


def test_the_checker_finds_a_circle_and_a_function_level_import():
    graph = {"a": {"b"}, "b": {"c"}, "c": {"a"}, "d": {"a"}}
    assert import_cycles(graph) == [["a", "b", "c"]]
    assert "facedrive.pipeline" in import_graph()["facedrive.cli"]  # imported inside a function


#: The pipeline and the commands: the top of the package, imported by nothing below them.
TOP = {"facedrive.animate", "facedrive.pipeline", "facedrive.cli", "facedrive.cli_options", "facedrive.batch",
       "facedrive.evaluate", "facedrive.plan_cli", "facedrive.demo", "facedrive.register"}
#: Packages below the pipeline: inputs, outputs, data sets, drivers.
LOWER = ("facedrive.export", "facedrive.motion", "facedrive.datasets", "facedrive.baselines")


def test_no_module_below_the_pipeline_imports_it():
    graph = import_graph()
    upward = {m: sorted(graph[m] & TOP) for m in graph if m.startswith(LOWER) and graph[m] & TOP}
    assert not upward, f"modules importing upward: {upward}"
