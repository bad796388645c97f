"""Code references in the docs cannot drift: they name symbols, and every one resolves.

A reference is ``path/to/file.py::Qualified.name`` (pytest's node-id form), resolved here
with :mod:`ast` against the file's definitions: functions, classes, methods, and names
assigned at module or class level. Line numbers (``file.py:42``, ``file.py#L42``, a bare
``:42`` after one) move with every edit above them, so the docs must not use them; a
backticked path to a ``.py`` file must exist (``docs/evaluation.md``, "References to code").
"""

from __future__ import annotations

import ast
import re
from functools import cache
from pathlib import Path

import pytest

ROOT = Path(__file__).resolve().parent.parent
DOCS = sorted([*(ROOT / "docs").glob("*.md"), ROOT / "README.md"])
NAME = r"[A-Za-z_][A-Za-z0-9_]*"
SYMBOL_REF = re.compile(rf"([A-Za-z0-9_./-]+\.py)::({NAME}(?:\.{NAME})*)")
LINE_REF = re.compile(r"\.py(?::\d+|#L\d+)|`:\d+(?:-\d+)?`")
PATH_REF = re.compile(r"`([A-Za-z0-9_.-]+(?:/[A-Za-z0-9_.-]+)+\.py)`")


@cache
def definitions(path: Path) -> dict[str, ast.AST]:
    """Every qualified name defined in ``path`` (``Class.method``, ``CONSTANT``, ...)."""
    found: dict[str, ast.AST] = {}

    def visit(body: list[ast.stmt], prefix: str) -> None:
        for node in body:
            if isinstance(node, ast.FunctionDef | ast.AsyncFunctionDef | ast.ClassDef):
                found[prefix + node.name] = node
                if isinstance(node, ast.ClassDef):
                    visit(node.body, f"{prefix}{node.name}.")
            targets: list[ast.expr] = []
            if isinstance(node, ast.Assign):
                targets = node.targets
            elif isinstance(node, ast.AnnAssign):
                targets = [node.target]
            for target in targets:
                if isinstance(target, ast.Name):
                    found[prefix + target.id] = node

    visit(ast.parse(path.read_text(encoding="utf-8")).body, "")
    return found


def references(pattern: re.Pattern[str]) -> list[tuple[str, re.Match[str]]]:
    """``(doc:line, match)`` of every match of ``pattern`` in the docs."""
    hits = []
    for doc in DOCS:
        for number, line in enumerate(doc.read_text(encoding="utf-8").splitlines(), 1):
            hits += [(f"{doc.name}:{number}", m) for m in pattern.finditer(line)]
    return hits


def broken_symbol_refs(hits: list[tuple[str, re.Match[str]]]) -> list[str]:
    """The references whose file is missing or does not define the symbol."""
    broken = []
    for where, match in hits:
        path, symbol = ROOT / match[1], match[2]
        if not path.is_file():
            broken.append(f"{where}: {match[0]}: no file {match[1]}")
        elif symbol not in definitions(path):
            broken.append(f"{where}: {match[0]}: {match[1]} defines no {symbol}")
    return broken


def test_docs_name_symbols_not_line_numbers() -> None:
    stale = [f"{where}: {match[0]!r}" for where, match in references(LINE_REF)]
    assert not stale, "line numbers drift; write path.py::Symbol instead:\n" + "\n".join(stale)


def test_every_symbol_reference_resolves() -> None:
    hits = references(SYMBOL_REF)
    assert len(hits) > 40  # the equation tables of docs/evaluation.md are among them
    broken = broken_symbol_refs(hits)
    assert not broken, "\n".join(broken)


def test_every_backticked_python_path_exists() -> None:
    missing = [
        f"{where}: {match[1]}"
        for where, match in references(PATH_REF)
        if not (ROOT / match[1]).is_file()
    ]
    assert not missing, "\n".join(missing)


def test_every_peer_learner_is_referenced_in_the_equation_tables() -> None:
    """Each learner class of the peers, tabular (``algos/peers/``) and deep
    (``algos/deep/peers.py``), is named in ``docs/evaluation.md`` by a reference to it or to
    one of its methods: a new peer cannot join without its equations' lines."""
    named = {
        (match[1], match[2].split(".")[0])
        for where, match in references(SYMBOL_REF)
        if where.startswith("evaluation.md:")
    }
    modules = [ROOT / "algos/deep/peers.py", *sorted((ROOT / "algos/peers").glob("*.py"))]
    learners = [
        (path.relative_to(ROOT).as_posix(), name)
        for path in modules
        for name, node in definitions(path).items()
        if isinstance(node, ast.ClassDef) and "." not in name and name.endswith("Learner")
    ]
    assert ("algos/deep/peers.py", "DeepIWRLearner") in learners  # the scan finds them
    missing = [f"{path}::{name}" for path, name in learners if (path, name) not in named]
    assert not missing, "not referenced in docs/evaluation.md: " + ", ".join(missing)


@pytest.mark.parametrize(
    ("text", "problem"),
    [
        ("`algos/peers/advise.py::AdviseLearner.scores`", None),
        ("`algos/peers/tamer.py::TECHNIQUES`", None),
        ("`algos/peers/advise.py::AdviseLearner.nothing`", "defines no"),
        ("`algos/peers/gone.py::AdviseLearner`", "no file"),
    ],
)
def test_the_checker_resolves_and_refuses(text: str, problem: str | None) -> None:
    """The check itself: a defined method and a module constant resolve; a missing symbol
    or file is named."""
    broken = broken_symbol_refs([("doc:1", m) for m in SYMBOL_REF.finditer(text)])
    assert (problem is None) == (not broken)
    assert problem is None or problem in broken[0]
    assert LINE_REF.search("`algos/peers/advise.py:44`") and LINE_REF.search("at `:78`")
