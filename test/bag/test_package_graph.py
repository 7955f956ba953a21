"""The bag package is acyclic: every module imports, and no chain of intra-package imports loops back."""

from __future__ import annotations

import ast
import importlib
import importlib.util
import pkgutil
from pathlib import Path

import pytest

import dc_servo_friction.bag as bag_package

PACKAGE = bag_package.__name__


def package_modules() -> list[str]:
    """Every module of the bag package, the package itself first."""
    return [PACKAGE, *sorted(f"{PACKAGE}.{m.name}" for m in pkgutil.iter_modules(bag_package.__path__))]


def _module_file(name: str) -> Path:
    spec = importlib.util.find_spec(name)
    assert spec is not None and spec.origin is not None, name
    return Path(spec.origin)


def _imported(node: ast.AST, module: str, is_package: bool, known: set[str]) -> set[str]:
    """Modules of ``known`` that one import statement of ``module`` names (absolute or relative)."""
    if isinstance(node, ast.Import):
        names = [alias.name for alias in node.names]
    elif isinstance(node, ast.ImportFrom):
        if node.level:
            parts = module.split(".")
            base_parts = parts if is_package else parts[:-1]
            base_parts = base_parts[: len(base_parts) - (node.level - 1)]
            base = ".".join(base_parts + ([node.module] if node.module else []))
        else:
            base = node.module or ""
        # `from pkg import mod` imports the submodule pkg.mod; `from pkg.mod import name` imports pkg.mod.
        names = [base] + [f"{base}.{alias.name}" for alias in node.names]
    else:
        return set()
    out = set()
    for name in names:
        # `import a.b.c` also imports a.b; the deepest known prefix is the module it depends on.
        target = name
        while target and target not in known:
            target = target.rpartition(".")[0]
        if target and target != module:
            out.add(target)
    return out


def import_graph() -> dict[str, set[str]]:
    """Module -> bag modules it imports anywhere (module level, functions, TYPE_CHECKING blocks)."""
    modules = package_modules()
    known = set(modules)
    graph: dict[str, set[str]] = {}
    for module in modules:
        file = _module_file(module)
        tree = ast.parse(file.read_text(encoding="utf-8"), filename=str(file))
        deps: set[str] = set()
        for node in ast.walk(tree):
            deps |= _imported(node, module, file.name == "__init__.py", known)
        graph[module] = deps
    return graph


def find_cycle(graph: dict[str, set[str]]) -> list[str] | None:
    """One import cycle as ``[a, b, ..., a]``, or None if the graph is acyclic (depth-first search)."""
    state: dict[str, int] = {}  # 1 on the current path, 2 finished
    path: list[str] = []

    def visit(node: str) -> list[str] | None:
        state[node] = 1
        path.append(node)
        for dep in sorted(graph.get(node, ())):
            if state.get(dep) == 1:
                return [*path[path.index(dep) :], dep]
            if dep not in state:
                found = visit(dep)
                if found:
                    return found
        path.pop()
        state[node] = 2
        return None

    for start in sorted(graph):
        if start not in state:
            found = visit(start)
            if found:
                return found
    return None


@pytest.mark.parametrize("module", package_modules())
def test_every_module_imports(module: str) -> None:
    assert importlib.import_module(module).__name__ == module


def test_cycle_finder_finds_the_cut_that_closed_a_circle() -> None:
    # The naive split along the six jobs: codec -> align -> reader -> storage -> reader.
    graph = {"codec": {"align"}, "align": {"reader"}, "reader": {"storage"}, "storage": {"reader"}}
    assert find_cycle(graph) == ["reader", "storage", "reader"]
    assert find_cycle({"a": {"b"}, "b": {"c"}, "c": set()}) is None
    assert find_cycle({"a": {"a"}}) == ["a", "a"]


def test_graph_reads_absolute_and_relative_imports() -> None:
    known = {"p", "p.a", "p.b", "p.c"}
    tree = ast.parse("from p.b import x\nfrom . import c\nimport p.a\nfrom .b import y\n")
    found: set[str] = set()
    for node in ast.walk(tree):
        found |= _imported(node, "p.a", False, known)
    assert found == {"p", "p.b", "p.c"}


def test_bag_package_has_no_import_cycle() -> None:
    graph = import_graph()
    # The graph is the real one: the layers import each other as documented.
    assert f"{PACKAGE}.reader" in graph[f"{PACKAGE}.align"]
    assert f"{PACKAGE}.records" in graph[f"{PACKAGE}.storage_mcap"]
    assert f"{PACKAGE}.writer" in graph[f"{PACKAGE}.recording"]
    assert find_cycle(graph) is None, find_cycle(graph)


def test_storages_sit_below_the_reader_and_run_data_above_it() -> None:
    graph = import_graph()
    below = {f"{PACKAGE}.{m}" for m in ("errors", "records", "storage_mcap", "storage_sqlite3", "codec")}
    for module in below:
        assert f"{PACKAGE}.reader" not in graph[module] and f"{PACKAGE}.run_data" not in graph[module], module
    assert f"{PACKAGE}.align" not in graph[f"{PACKAGE}.reader"]


@pytest.mark.parametrize("module", package_modules())
def test_no_module_imports_rclpy(module: str) -> None:
    tree = ast.parse(_module_file(module).read_text(encoding="utf-8"))
    names = {a.name for n in ast.walk(tree) if isinstance(n, ast.Import) for a in n.names}
    names |= {n.module or "" for n in ast.walk(tree) if isinstance(n, ast.ImportFrom)}
    assert not any(n == "rclpy" or n.startswith("rclpy.") for n in names)
