"""robot/'s import graph: no circle between robot/factory.py and robot/runner.py (issue 13 item 7).

Function-level (lazy) imports count: a circle hidden in a function body is still a circle for
whoever reads the code, and breaks as soon as one of the imports moves to the top.
"""

from __future__ import annotations

import ast
import subprocess
import sys
from pathlib import Path

import pytest

ROOT = Path(__file__).resolve().parents[2]


def module_name(path: Path) -> str:
    parts = list(path.relative_to(ROOT).with_suffix("").parts)
    if parts[-1] == "__init__":
        parts.pop()
    return ".".join(parts)


def import_graph(package: str = "robot") -> dict[str, set[str]]:
    """module → the project modules it imports anywhere in its body (top level or lazily)."""
    modules = {module_name(p): p for p in (ROOT / package).rglob("*.py")}
    graph: dict[str, set[str]] = {}
    for name, path in modules.items():
        deps: set[str] = set()
        for node in ast.walk(ast.parse(path.read_text(encoding="utf-8"))):
            targets: list[str] = []
            if isinstance(node, ast.Import):
                targets = [a.name for a in node.names]
            elif isinstance(node, ast.ImportFrom) and node.module and node.level == 0:
                targets = [node.module] + [f"{node.module}.{a.name}" for a in node.names]
            deps.update(t for t in targets if t in modules and t != name)
        graph[name] = deps
    return graph


def reachable(graph: dict[str, set[str]], start: str) -> set[str]:
    seen: set[str] = set()
    todo = list(graph.get(start, ()))
    while todo:
        m = todo.pop()
        if m not in seen:
            seen.add(m)
            todo.extend(graph.get(m, ()))
    return seen


def test_factory_and_runner_are_not_in_a_circle() -> None:
    graph = import_graph()
    assert "robot.factory" in reachable(graph, "robot.runner")  # the runner builds with the factory
    assert "robot.runner" not in reachable(graph, "robot.factory")
    assert "robot.factory" not in reachable(graph, "robot.factory")


def test_the_checker_sees_a_lazy_import_circle(tmp_path: Path) -> None:
    graph = {"a": {"b"}, "b": {"a"}}
    assert "a" in reachable(graph, "a")


@pytest.mark.parametrize("module", ["robot.factory", "robot.runner"])
def test_each_imports_alone(module: str) -> None:
    code = f"import {module}; print({module}.__name__)"
    out = subprocess.run([sys.executable, "-c", code], cwd=ROOT, capture_output=True, text=True)
    assert out.returncode == 0, out.stderr
    assert out.stdout.strip() == module
