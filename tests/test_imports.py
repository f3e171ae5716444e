"""agents/ has no import circle: every import of one of its modules by another, at module level or
inside a function, is an edge, and the edges must form no cycle (SPEC §1: dependencies flow one way)."""

from __future__ import annotations

import ast
import graphlib
from pathlib import Path

import pytest

ROOT = Path(__file__).resolve().parents[1]


def module_name(path: Path, root: Path) -> str:
    """``agents/benchmark/run.py`` -> ``agents.benchmark.run``; a package's ``__init__.py`` is the package."""
    parts = list(path.relative_to(root).with_suffix("").parts)
    return ".".join(parts[:-1] if parts[-1] == "__init__" else parts)


def import_graph(package: Path) -> dict[str, set[str]]:
    """Each module of ``package`` -> the modules of the package it imports anywhere in its source
    (``from a.b import c`` counts as ``a.b``, and as ``a.b.c`` when that is a module)."""
    modules = {module_name(path, package.parent): path for path in sorted(package.rglob("*.py"))}
    graph = {}
    for name, path in modules.items():
        imported: set[str] = set()
        for node in ast.walk(ast.parse(path.read_text(encoding="utf-8"), str(path))):
            if isinstance(node, ast.Import):
                imported |= {alias.name for alias in node.names}
            elif isinstance(node, ast.ImportFrom) and node.level:
                raise ValueError(f"{path}:{node.lineno}: a relative import; this walk reads absolute ones only")
            elif isinstance(node, ast.ImportFrom) and node.module:
                imported |= {node.module, *(f"{node.module}.{alias.name}" for alias in node.names)}
        graph[name] = {target for target in imported if target in modules and target != name}
    return graph


def circle(graph: dict[str, set[str]]) -> list[str] | None:
    """One import circle of ``graph`` (first module repeated at the end), or None."""
    try:
        graphlib.TopologicalSorter(graph).prepare()
    except graphlib.CycleError as error:
        return error.args[1]
    return None


def test_agents_has_no_import_circle():
    graph = import_graph(ROOT / "agents")
    assert {"agents", "agents.baselines", "agents.mpc", "agents.benchmark", "agents.cli"} <= set(graph)
    assert "agents.mpc" in graph["agents.baselines"]  # the walk sees imports inside functions
    found = circle(graph)
    assert found is None, f"agents/ imports in a circle: {' -> '.join(found)}"


def test_the_walk_finds_a_circle_through_a_function_level_import(tmp_path):
    package = tmp_path / "pkg"
    (package / "sub").mkdir(parents=True)
    (package / "__init__.py").write_text("")
    (package / "sub" / "__init__.py").write_text("from pkg.sub.one import ONE\n")
    (package / "sub" / "one.py").write_text("ONE = 1\n\ndef two():\n    from pkg.two import TWO\n    return TWO\n")
    (package / "two.py").write_text("import numpy\nfrom pkg.sub import one\nTWO = 2\n")
    graph = import_graph(package)
    assert graph == {"pkg": set(), "pkg.sub": {"pkg.sub.one"}, "pkg.sub.one": {"pkg.two"},
                     "pkg.two": {"pkg.sub", "pkg.sub.one"}}
    found = circle(graph)
    assert found[0] == found[-1] and {"pkg.sub.one", "pkg.two"} <= set(found)
    (package / "sub" / "one.py").write_text("ONE = 1\n")
    assert circle(import_graph(package)) is None


def test_a_relative_import_is_refused_by_the_walk(tmp_path):
    package = tmp_path / "pkg"
    package.mkdir()
    (package / "__init__.py").write_text("from . import x\n")
    with pytest.raises(ValueError, match="relative import"):
        import_graph(package)


def test_the_moved_modules_keep_their_public_imports():
    from agents.benchmark import run_benchmark, stats
    from agents.benchmark.run import run_benchmark as runner
    from agents.fidelity import closed_loop, open_loop

    assert run_benchmark is runner and stats.__name__ == "agents.benchmark.stats"
    assert closed_loop.compare_runs is open_loop.compare_runs  # closed loop builds on the open loop's comparison
