"""Stock SB3 / sb3-contrib algorithms with their default policies learn on every registered env."""

from __future__ import annotations

import gymnasium as gym
import numpy as np
import pytest
import torch as th
from stable_baselines3.common.torch_layers import CombinedExtractor

from envs.deep_nav import GRID_SCALE, DeepNavEnv
from envs.maps import generate_map
from ugrl.stock import (
    ALGOS,
    ENV_IDS,
    algorithm_kwargs,
    make_model,
    parameters_vector,
    run,
    success_rate,
    zoo_entry,
)

# a few hundred steps must reach several updates: small rollouts and an early learning start
FAST: dict[str, dict[str, object]] = {
    "dqn": {"learning_starts": 50, "buffer_size": 1000, "target_update_interval": 50},
    "qrdqn": {"learning_starts": 50, "buffer_size": 1000, "target_update_interval": 50},
    "ppo": {"n_steps": 64, "batch_size": 32, "n_epochs": 1},
    "ppo_mask": {"n_steps": 64, "batch_size": 32, "n_epochs": 1},
    "a2c": {},
}
# the map tensor small, so 15 runs stay a few seconds each on two shared cores
ENV_FAST: dict[str, dict[str, object]] = {
    "ugrl/ViaPointNav-v0": {},
    "ugrl/DeepNav-v0": {"grid_size": 8, "max_via": 12},
    "ugrl/Retrieval-v0": {"physics": False},
}


pytestmark = pytest.mark.usefixtures("one_torch_thread")


@pytest.mark.parametrize("env_id", ENV_IDS)
@pytest.mark.parametrize("algo", list(ALGOS))
def test_default_policy_learns_a_few_hundred_steps(algo: str, env_id: str) -> None:
    overrides = {**FAST[algo], "n_envs": 2, "env_kwargs": ENV_FAST[env_id]}
    model, env_kwargs = make_model(algo, env_id, seed=0, overrides=overrides)
    before = parameters_vector(model)
    model.learn(256)
    assert model.num_timesteps >= 256
    assert not np.allclose(before, parameters_vector(model)), "no gradient step was taken"
    rate = success_rate(model, gym.make(env_id, **env_kwargs), episodes=2)
    assert 0.0 <= rate <= 1.0


def test_deep_nav_grid_is_features_not_an_image() -> None:
    """The registered id declares the grid as a 0/1 float box: SB3 flattens it (NatureCNN
    does not fit a 32 x 32 grid); the class default stays the compact uint8 encoding."""
    env = gym.make("ugrl/DeepNav-v0")
    space = env.observation_space["grid"]  # type: ignore[index]
    assert space.dtype == np.float32 and space.low.min() == 0.0 and space.high.max() == 1.0
    model, _ = make_model("dqn", "ugrl/DeepNav-v0", overrides={"buffer_size": 100})
    extractor = model.policy.q_net.features_extractor  # type: ignore[attr-defined]
    assert isinstance(extractor, CombinedExtractor)
    assert isinstance(extractor.extractors["grid"], th.nn.Flatten)
    compact = DeepNavEnv(generate_map(20, seed=0), max_via=6, grid_size=12)
    wide = DeepNavEnv(generate_map(20, seed=0), max_via=6, grid_size=12, grid_dtype="float32")
    a, _ = compact.reset(seed=0)
    b, _ = wide.reset(seed=0)
    assert a["grid"].dtype == np.uint8 and b["grid"].dtype == np.float32
    np.testing.assert_array_equal(a["grid"] / np.float32(GRID_SCALE), b["grid"])
    assert wide.observation_space["grid"].contains(b["grid"])


def test_project_agent_reads_the_float_grid() -> None:
    """The project's SMDP DQN scales by the space's dtype: the registered encoding trains it."""
    from algos.deep import SMDPDQN

    env = gym.make("ugrl/DeepNav-v0", maps=generate_map(20, seed=0), max_via=6, grid_size=8)
    agent = SMDPDQN("DeepNavQPolicy", env, learning_starts=20, buffer_size=200, seed=0)
    agent.learn(60)
    assert agent.replay_buffer.observations["grid"].dtype == np.float32


def test_bad_grid_dtype_is_a_clear_error() -> None:
    with pytest.raises(ValueError, match="grid_dtype"):
        DeepNavEnv(generate_map(20, seed=0), max_via=6, grid_dtype="float16")


def test_zoo_entries_cover_every_algorithm_and_env() -> None:
    for algo in ALGOS:
        for env_id in ENV_IDS:
            entry = zoo_entry(algo, env_id)
            assert "n_timesteps" in entry and "policy" in entry
            kwargs = algorithm_kwargs(entry)
            assert "n_timesteps" not in kwargs and "env_kwargs" not in kwargs
    with pytest.raises(ValueError, match="unknown algorithm"):
        zoo_entry("sac", ENV_IDS[0])
    with pytest.raises(ValueError, match="no entry"):
        zoo_entry("ppo", "CartPole-v1")


def test_masked_ppo_solves_the_navigation_env() -> None:
    """A stock MaskablePPO, zoo hyperparameters, 2,048 steps: greedy routes reach the goal."""
    result = run("ppo_mask", "ugrl/ViaPointNav-v0", steps=2048, seed=0, eval_episodes=3)
    assert result.success == 1.0


@pytest.mark.slow
def test_masked_ppo_runs_the_physical_retrieval_task() -> None:
    """The PyBullet retrieval env (seconds an option) under a stock MaskablePPO."""
    model, _ = make_model(
        "ppo_mask",
        "ugrl/Retrieval-v0",
        overrides={
            **FAST["ppo_mask"],
            "n_steps": 8,
            "batch_size": 8,
            "n_envs": 1,
            "env_kwargs": {"physics": True, "camera_size": 64, "distractors": 0},
        },
    )
    model.learn(8)
    assert model.num_timesteps >= 8
