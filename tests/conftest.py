"""Shared fixtures: the bundled default map's env and a small run config."""

from __future__ import annotations

import pytest

from envs.navigation import ViaPointNavEnv
from ugrl.config import CONFIG_DIR, RunConfig
from ugrl.config_checks import load_config


def config_path(name: str) -> str:
    """A bundled config's path, as the CLI takes it: the tests run from any working folder."""
    return str(CONFIG_DIR / name)


PAPER_CONFIG = config_path("paper.yaml")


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
