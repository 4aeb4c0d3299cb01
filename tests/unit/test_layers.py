"""The layers are checked, not eyeballed: import-linter's contracts hold, and they bite.

The contracts live in ``pyproject.toml`` ([tool.importlinter]): face -> roles ->
transport -> ground, the roles independent of each other, no cycles. The test
runs ``lint-imports`` on the project, then on a copy with one deliberately wrong
import, and a module-level cycle search over the whole import graph.
"""

from __future__ import annotations

import os
import shutil
import subprocess
import sys
from pathlib import Path

import grimp
import pytest

ROOT = Path(__file__).resolve().parents[2]
PACKAGES = ("swarm", "robot_agent", "coordinator", "transport", "logs", "bench")


def _lint(tree: Path) -> subprocess.CompletedProcess[str]:
    env = {**os.environ, "PYTHONPATH": str(tree), "NO_COLOR": "1"}
    lint = Path(sys.executable).with_name("lint-imports")
    return subprocess.run([str(lint), str(tree / "pyproject.toml"), "--no-cache"], cwd=tree, env=env, capture_output=True, text=True, timeout=120)


def _copy_project(dest: Path) -> Path:
    for pkg in PACKAGES:
        shutil.copytree(ROOT / pkg, dest / pkg, ignore=shutil.ignore_patterns("__pycache__", "results"))
    shutil.copy(ROOT / "pyproject.toml", dest / "pyproject.toml")
    return dest


def test_the_project_keeps_its_contracts() -> None:
    res = _lint(ROOT)
    assert res.returncode == 0, res.stdout + res.stderr
    assert "0 broken" in res.stdout


@pytest.mark.parametrize(
    ("module", "line", "named"),
    [
        # the bus must know nothing above it
        ("transport/bus.py", "import coordinator.core  # noqa: F401", "transport.bus -> coordinator.core"),
        # a role never imports another role
        ("robot_agent/core.py", "import logs.reader  # noqa: F401", "robot_agent.core -> logs.reader"),
        # the ground imports nothing of ours above it
        ("swarm/domain/geometry.py", "import swarm.app.sim  # noqa: F401", "swarm.domain.geometry -> swarm.app.sim"),
        # a cycle inside a package
        ("swarm/domain/errors.py", "import swarm.domain.scenario  # noqa: F401", ".errors -> .scenario"),
    ],
)
def test_a_wrong_import_fails_naming_it(tmp_path: Path, module: str, line: str, named: str) -> None:
    tree = _copy_project(tmp_path)
    path = tree / module
    path.write_text(path.read_text() + f"\n{line}\n")
    res = _lint(tree)
    assert res.returncode == 1, res.stdout + res.stderr
    assert "BROKEN" in res.stdout
    assert named in res.stdout, res.stdout


def _strongly_connected(graph: grimp.ImportGraph, modules: set[str]) -> list[list[str]]:
    """Tarjan's algorithm, iterative: every set of modules that import each other in a ring."""
    index: dict[str, int] = {}
    low: dict[str, int] = {}
    on_stack: set[str] = set()
    stack: list[str] = []
    found: list[list[str]] = []
    counter = 0
    for root in sorted(modules):
        if root in index:
            continue
        work = [(root, iter(sorted(graph.find_modules_directly_imported_by(root) & modules)))]
        index[root] = low[root] = counter
        counter += 1
        stack.append(root)
        on_stack.add(root)
        while work:
            node, children = work[-1]
            child = next(children, None)
            if child is not None:
                if child not in index:
                    index[child] = low[child] = counter
                    counter += 1
                    stack.append(child)
                    on_stack.add(child)
                    work.append((child, iter(sorted(graph.find_modules_directly_imported_by(child) & modules))))
                elif child in on_stack:
                    low[node] = min(low[node], index[child])
                continue
            work.pop()
            if work:
                low[work[-1][0]] = min(low[work[-1][0]], low[node])
            if low[node] == index[node]:
                ring = []
                while True:
                    m = stack.pop()
                    on_stack.discard(m)
                    ring.append(m)
                    if m == node:
                        break
                if len(ring) > 1:
                    found.append(sorted(ring))
    return found


def test_no_module_imports_itself_through_others() -> None:
    """Across every package at once, module by module (lazy imports inside functions count)."""
    graph = grimp.build_graph(*PACKAGES, cache_dir=None)
    cycles = _strongly_connected(graph, set(graph.modules))
    assert cycles == [], f"import cycles: {cycles}"


def test_the_cycle_search_finds_a_planted_ring() -> None:
    graph = grimp.ImportGraph()
    for m in ("a", "a.x", "a.y", "a.z"):
        graph.add_module(m)
    graph.add_import(importer="a.x", imported="a.y")
    graph.add_import(importer="a.y", imported="a.z")
    graph.add_import(importer="a.z", imported="a.x")
    assert _strongly_connected(graph, set(graph.modules)) == [["a.x", "a.y", "a.z"]]
