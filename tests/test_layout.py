"""The layout's floors: the core imports no process package and no application, a process
package imports only the core and itself, and no module imports itself round a cycle.

Floors, bottom up: ``commcp_runtime`` (what crosses the wire and what every process
needs), the process packages ``agents``, ``sim_host`` and ``inference_worker`` (each
on its own, beside the others), then ``commcp_apps`` (the command line, the launcher,
the supervisor, the router, the evaluation harness, calibration and dataset commands).
Lazy imports inside functions and ``"module:function"`` strings count as imports.
"""

from __future__ import annotations

import ast
import re
from pathlib import Path

import pytest

from .conftest import ROOT

CORE = "commcp_runtime"
PROCESSES = ("agents", "sim_host", "inference_worker")
APPS = "commcp_apps"
PACKAGES = (CORE, *PROCESSES, APPS)
MODULE_STRING = re.compile(r"^(" + "|".join(PACKAGES) + r")((\.[A-Za-z_]\w*)+(:\w+)?|:\w+)$")


def allowed(package: str) -> set[str]:
    if package == CORE:
        return {CORE}
    if package in PROCESSES:
        return {CORE, package}
    return set(PACKAGES)


def module_name(path: Path) -> str:
    parts = list(path.relative_to(ROOT).with_suffix("").parts)
    if parts[-1] == "__init__":
        parts.pop()
    return ".".join(parts)


def modules() -> dict[str, Path]:
    return {module_name(p): p for pkg in PACKAGES for p in sorted((ROOT / pkg).rglob("*.py"))}


def imports(path: Path, name: str, strings: bool = True) -> set[str]:
    """Every module ``path`` imports, anywhere in it, plus (``strings``) the module strings it names."""
    tree = ast.parse(path.read_text(), str(path))
    package = name if path.name == "__init__.py" else name.rpartition(".")[0]
    found: set[str] = set()
    for node in ast.walk(tree):
        if isinstance(node, ast.Import):
            found.update(a.name for a in node.names)
        elif isinstance(node, ast.ImportFrom):
            base = node.module or ""
            if node.level:
                anchor = package.split(".")[: len(package.split(".")) - node.level + 1]
                base = ".".join([*anchor, base] if base else anchor)
            found.add(base)
            found.update(f"{base}.{a.name}" for a in node.names)
        elif (
            strings
            and isinstance(node, ast.Constant)
            and isinstance(node.value, str)
            and MODULE_STRING.match(node.value)
        ):
            found.add(node.value.partition(":")[0])
    return {m for m in found if m.split(".")[0] in PACKAGES}


def test_each_floor_imports_only_its_own_floor_and_those_below() -> None:
    wrong = []
    for name, path in modules().items():
        package = name.split(".")[0]
        for target in sorted(imports(path, name)):
            if target.split(".")[0] not in allowed(package):
                wrong.append(f"{path.relative_to(ROOT)} imports {target}")
    assert not wrong, "\n".join(wrong)


def test_the_checker_sees_lazy_imports_and_import_strings(tmp_path: Path) -> None:
    mod = tmp_path / "m.py"
    mod.write_text("def f():\n    from agents.process import main\n\nENTRY = 'sim_host.process:main'\n")
    assert {"agents.process", "agents.process.main", "sim_host.process"} <= imports(mod, "commcp_runtime.m")


def _graph() -> dict[str, set[str]]:
    """Who imports whom, by import statements (a plugin table naming its modules by string,
    loaded on demand, is not a cycle)."""
    mods = modules()
    graph: dict[str, set[str]] = {}
    for name, path in mods.items():
        edges = set()
        for target in imports(path, name, strings=False):
            while target and target not in mods:  # "pkg.mod.Name" -> "pkg.mod"
                target = target.rpartition(".")[0]
            if target and target != name:
                edges.add(target)
        graph[name] = edges
    return graph


def cycles(graph: dict[str, set[str]]) -> list[list[str]]:
    """Strongly connected components of more than one module (Tarjan)."""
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


def test_no_import_cycles() -> None:
    graph = _graph()
    # a package's __init__ re-exporting its modules is not a cycle of its own
    for name in graph:
        graph[name] = {t for t in graph[name] if not name.startswith(t + ".")}
    assert cycles(graph) == []


@pytest.mark.parametrize("graph,expected", [({"a": {"b"}, "b": {"a"}}, [["a", "b"]]), ({"a": {"b"}, "b": set()}, [])])
def test_the_cycle_finder_finds_cycles(graph: dict[str, set[str]], expected: list[list[str]]) -> None:
    assert cycles(graph) == expected


MAX_MODULE_LINES, MAX_FUNCTION_LINES = 400, 40


def _sized_files() -> list[Path]:
    return [p for top in (*PACKAGES, "bench") for p in sorted((ROOT / top).rglob("*.py"))]


def test_no_module_over_400_lines() -> None:
    long = [
        f"{p.relative_to(ROOT)}: {n}"
        for p in _sized_files()
        if (n := len(p.read_text().splitlines())) > MAX_MODULE_LINES
    ]
    assert not long, "\n".join(long)


def test_no_function_over_40_lines() -> None:
    long = []
    for path in _sized_files():
        for node in ast.walk(ast.parse(path.read_text(), str(path))):
            if isinstance(node, ast.FunctionDef | ast.AsyncFunctionDef):
                size = (node.end_lineno or node.lineno) - node.lineno + 1
                if size > MAX_FUNCTION_LINES:
                    long.append(f"{path.relative_to(ROOT)}:{node.lineno} {node.name}: {size} lines")
    assert not long, "\n".join(long)
