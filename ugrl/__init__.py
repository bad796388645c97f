"""User-guided reinforcement learning for assistive robots.

The names most users need, imported on first use: ``import ugrl`` stays light (no torch,
no PyBullet) and each name loads only its own module::

    from ugrl import CONFIG_DIR, PreferenceUser, build_setup, load_config

    setup = build_setup(load_config(CONFIG_DIR / "paper.yaml"))
    setup.train(PreferenceUser("via-007", range(300, 400)), range(400))

The packages themselves (``envs``, ``algos``, ``perception``) hold the rest.
"""

from __future__ import annotations

import importlib
from importlib import metadata
from typing import TYPE_CHECKING, Any

try:
    __version__ = metadata.version("ugrl")
except metadata.PackageNotFoundError:  # a source tree on PYTHONPATH, not installed
    __version__ = "0+unknown"

_EXPORTS: dict[str, str] = {
    # configs and runs
    "CONFIG_DIR": "ugrl.package_data",
    "ConfigError": "ugrl.config",
    "RunConfig": "ugrl.config",
    "load_config": "ugrl.config_checks",
    "Setup": "ugrl.experiments.common",
    "build_setup": "ugrl.experiments.common",
    # maps and envs
    "GridMap": "envs.maps",
    "bundled_map": "envs.maps",
    "generate_map": "envs.maps",
    "load_map": "envs.maps",
    "ViaPointNavEnv": "envs.navigation",
    "DeepNavEnv": "envs.deep_nav",
    "RetrievalEnv": "envs.retrieval",
    # commands and users
    "Subgoal": "envs.user_commands",
    "ActionCommand": "envs.user_commands",
    "Discourage": "envs.user_commands",
    "Joystick": "envs.user_commands",
    "NoUser": "envs.users",
    "PreferenceUser": "envs.users",
    # learners, the user reward and its bounds
    "SMDPQLearner": "algos.tabular",
    "DeepLearner": "algos.deep.guided_agent",
    "BiasTable": "algos.bias",
    "TabularUserReward": "algos.user_reward",
    "UserRewardBounds": "algos.bounds",
    "run_episode": "algos.guided",
    # perception
    "BasketDetector": "perception.basket",
    "Detection": "perception.basket",
}

__all__ = [
    "CONFIG_DIR",
    "ActionCommand",
    "BasketDetector",
    "BiasTable",
    "ConfigError",
    "DeepLearner",
    "DeepNavEnv",
    "Detection",
    "Discourage",
    "GridMap",
    "Joystick",
    "NoUser",
    "PreferenceUser",
    "RetrievalEnv",
    "RunConfig",
    "SMDPQLearner",
    "Setup",
    "Subgoal",
    "TabularUserReward",
    "UserRewardBounds",
    "ViaPointNavEnv",
    "__version__",
    "build_setup",
    "bundled_map",
    "generate_map",
    "load_config",
    "load_map",
    "run_episode",
]
"""Every name of :data:`_EXPORTS`, listed for tools that read ``__all__`` statically."""


def __getattr__(name: str) -> Any:
    """Import a public name's module on first use (PEP 562)."""
    module = _EXPORTS.get(name)
    if module is None:
        raise AttributeError(f"module 'ugrl' has no attribute {name!r}")
    value = getattr(importlib.import_module(module), name)
    globals()[name] = value
    return value


def __dir__() -> list[str]:
    return sorted(__all__)


if TYPE_CHECKING:  # the names as type checkers and editors see them
    from algos.bias import BiasTable
    from algos.bounds import UserRewardBounds
    from algos.deep.guided_agent import DeepLearner
    from algos.guided import run_episode
    from algos.tabular import SMDPQLearner
    from algos.user_reward import TabularUserReward
    from envs.deep_nav import DeepNavEnv
    from envs.maps import GridMap, bundled_map, generate_map, load_map
    from envs.navigation import ViaPointNavEnv
    from envs.retrieval import RetrievalEnv
    from envs.user_commands import ActionCommand, Discourage, Joystick, Subgoal
    from envs.users import NoUser, PreferenceUser
    from perception.basket import BasketDetector, Detection
    from ugrl.config import ConfigError, RunConfig
    from ugrl.config_checks import load_config
    from ugrl.experiments.common import Setup, build_setup
    from ugrl.package_data import CONFIG_DIR
