"""Shared fixtures (the bundled default map's env, a small run config) and the test groups.

Every test is marked ``unit`` or ``integration``, as the code is layered
(``docs/architecture.md``): a test of ``envs``, ``algos`` or ``perception`` alone is a unit
test; one that goes through ``ugrl`` (configs, the CLI, the experiments, the harness, the
live page) is an integration test. The mark follows from the test module's imports, so a
new test file is grouped without a list to keep up to date. ``slow`` is set by hand on
tests that take more than seconds. ``pytest -m unit``, ``-m integration``, ``-m "not slow"``.
"""

from __future__ import annotations

import ast
from collections.abc import Iterator
from functools import cache
from pathlib import Path

import pytest

from envs.navigation import ViaPointNavEnv
from ugrl.config import CONFIG_DIR, RunConfig
from ugrl.config_checks import load_config


def config_path(name: str) -> str:
    """A bundled config's path, as the CLI takes it: the tests run from any working folder."""
    return str(CONFIG_DIR / name)


PAPER_CONFIG = config_path("paper.yaml")


@pytest.fixture
def one_torch_thread() -> Iterator[None]:
    """Small networks: one torch thread is fastest, and several fight the test workers
    (``pytestmark = pytest.mark.usefixtures("one_torch_thread")`` in a module)."""
    import torch as th

    before = th.get_num_threads()
    th.set_num_threads(1)
    yield
    th.set_num_threads(before)


@pytest.fixture
def env() -> ViaPointNavEnv:
    return ViaPointNavEnv("default")


@pytest.fixture
def small_config() -> RunConfig:
    """The paper config with test-sized episode budgets."""
    config = load_config(PAPER_CONFIG)
    assert config.subgoal is not None and config.loop is not None
    return config.model_copy(
        update={
            "subgoal": config.subgoal.model_copy(
                update={"train_episodes": 300, "after_episodes": 200}
            ),
            "loop": config.loop.model_copy(
                update={"train_episodes": 300, "commanded_episodes": 5, "after_episodes": 50}
            ),
        }
    )


INTEGRATION_IMPORTS = ("ugrl", "tests.conftest")
"""A test module importing any of these (or a test using ``small_config``) is integration."""


@cache
def _imports_the_glue(path: Path) -> bool:
    tree = ast.parse(path.read_text(encoding="utf-8"))
    for node in ast.walk(tree):
        names: list[str] = []
        if isinstance(node, ast.Import):
            names = [alias.name for alias in node.names]
        elif isinstance(node, ast.ImportFrom) and node.module and node.level == 0:
            names = [node.module]
        if any(n == m or n.startswith(m + ".") for n in names for m in INTEGRATION_IMPORTS):
            return True
    return False


def pytest_collection_modifyitems(items: list[pytest.Item]) -> None:
    """Mark each test ``integration`` or ``unit`` (see the module docstring)."""
    for item in items:
        glue = _imports_the_glue(Path(item.path)) or "small_config" in getattr(
            item, "fixturenames", ()
        )
        item.add_marker(pytest.mark.integration if glue else pytest.mark.unit)
