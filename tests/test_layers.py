"""The import graph of the project's packages has no cycle between modules.

The layers themselves (ugrl on algos on envs on perception) are import-linter's contract in
pyproject.toml (`lint-imports`, run by `make lint`); this test holds what a layers contract
cannot: inside one package no two modules import each other, directly or round a loop, at
module level or inside a function (grimp reads both, and ``TYPE_CHECKING`` blocks too).
"""

from __future__ import annotations

import grimp
import pytest

PACKAGES = ("envs", "algos", "perception", "ugrl")


def import_cycles(graph: grimp.ImportGraph) -> list[list[str]]:
    """The strongly connected components of more than one module (Tarjan, iterative)."""
    index: dict[str, int] = {}
    low: dict[str, int] = {}
    stack: list[str] = []
    on_stack: set[str] = set()
    cycles: list[list[str]] = []
    for root in sorted(graph.modules):
        if root in index:
            continue
        work = [(root, iter(sorted(graph.find_modules_directly_imported_by(root))))]
        index[root] = low[root] = len(index)
        stack.append(root)
        on_stack.add(root)
        while work:
            module, imported = work[-1]
            step = next(imported, None)
            if step is not None:
                if step not in index:
                    index[step] = low[step] = len(index)
                    stack.append(step)
                    on_stack.add(step)
                    work.append((step, iter(sorted(graph.find_modules_directly_imported_by(step)))))
                elif step in on_stack:
                    low[module] = min(low[module], index[step])
                continue
            work.pop()
            if work:
                low[work[-1][0]] = min(low[work[-1][0]], low[module])
            if low[module] == index[module]:
                component = []
                while True:
                    top = stack.pop()
                    on_stack.discard(top)
                    component.append(top)
                    if top == module:
                        break
                if len(component) > 1:
                    cycles.append(sorted(component))
    return cycles


@pytest.fixture(scope="module")
def graph() -> grimp.ImportGraph:
    return grimp.build_graph(*PACKAGES, cache_dir=None)


def test_no_module_imports_round_a_cycle(graph: grimp.ImportGraph) -> None:
    cycles = import_cycles(graph)
    assert not cycles, "import cycles: " + "; ".join(" <-> ".join(c) for c in cycles)


def test_the_cycle_finder_finds_a_cycle() -> None:
    built = grimp.ImportGraph()
    for module in ("a", "a.x", "a.y", "a.z"):
        built.add_module(module)
    built.add_import(importer="a.x", imported="a.y")
    built.add_import(importer="a.y", imported="a.x")
    built.add_import(importer="a.z", imported="a.x")
    assert import_cycles(built) == [["a.x", "a.y"]]
