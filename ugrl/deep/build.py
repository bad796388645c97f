"""Env, agent and user factories of a deep run: one place turns a config into objects."""

from __future__ import annotations

from collections.abc import Callable
from typing import Any

import torch as th
from stable_baselines3.common.monitor import Monitor
from stable_baselines3.common.vec_env import DummyVecEnv, VecEnv

from algos.deep.smdp_dqn import SMDPDQN
from envs.deep_nav import DeepNavEnv
from envs.maps import GridMap
from envs.users import PreferenceUser, RandomContradictoryUser, User
from ugrl.config import PluginUserConfig, RuleUserConfig
from ugrl.deep.run_config import DeepRunConfig, UserConfig


def set_torch_threads(config: DeepRunConfig) -> None:
    th.set_num_threads(config.train.torch_threads)


def make_env(
    config: DeepRunConfig, maps: list[GridMap], random_start: bool | None = None
) -> DeepNavEnv:
    e = config.env
    return DeepNavEnv(
        maps,
        max_via=e.max_via,
        grid_size=e.grid_size,
        clearance=e.clearance,
        option_range=e.option_range,
        speed=e.speed,
        goal_reward=e.goal_reward,
        max_options=e.max_options,
        random_start=e.random_start if random_start is None else random_start,
        gamma=config.agent.gamma,
        option_graph=e.option_graph,
        max_edges=e.max_edges,
        zone_channel=e.zone_channel,
        world_channels=e.world_channels,
        option_paths=e.option_paths,
        **e.world_kwargs(),
    )


def make_vec_env(config: DeepRunConfig, maps: list[GridMap]) -> VecEnv:
    """``train.n_envs`` copies of the env over ``maps`` (env ``i`` seeded ``seed + i``), each
    in a ``Monitor``: several envs batch the agent's action choice and collect that many
    samples per step, for the same number of gradient steps per ``train_freq`` steps."""

    def monitored(i: int) -> Callable[[], Monitor]:
        env = make_env(config, maps)
        env.reset(seed=config.seed + i)
        return lambda: Monitor(env, info_keywords=("is_success",))

    return DummyVecEnv([monitored(i) for i in range(config.train.n_envs)])


def horizon_of(config: DeepRunConfig, *envs: DeepNavEnv) -> float:
    """``H`` for an agent acting on every map of ``envs`` (training, held-out): ``auto`` is
    their largest ``H_w`` (of the plan, and of the world's exact model on a map with one);
    a configured horizon below it is a ``HorizonError`` naming both."""
    models = [d.model for env in envs for d in env.maps]
    models += [w.exact.model for env in envs for w in env.worlds if w is not None]
    return config.user_reward.resolve_horizon(models, config.agent.gamma)


def make_agent(
    config: DeepRunConfig,
    env: VecEnv,
    tensorboard_log: str | None = None,
    horizon: float | None = None,
) -> SMDPDQN:
    """The configured :class:`SMDPDQN` on ``env``; its bounds use ``horizon`` (``H`` over every
    map it will act on, :func:`horizon_of`), by default ``H`` of ``env``'s own maps."""
    a = config.agent
    inner = env.envs[0].unwrapped  # type: ignore[attr-defined]
    if horizon is None:
        horizon = horizon_of(config, inner)
    bounds = config.user_reward.bounds(horizon) if config.user_reward.bounded else None
    # the critics' encoder and the reward net's read the map the same way
    encoder: dict[str, Any] = {"grid_encoder": a.grid_encoder}
    if config.env.option_graph:
        encoder["graph_rounds"] = a.graph_rounds
    return SMDPDQN(
        "DeepNavQPolicy",
        env,
        learning_rate=a.learning_rate,
        buffer_size=a.buffer_size,
        learning_starts=a.learning_starts,
        batch_size=a.batch_size,
        gamma=a.gamma,
        train_freq=a.train_freq,
        gradient_steps=a.gradient_steps,
        target_update_interval=a.target_update_interval,
        exploration_fraction=a.exploration_fraction,
        exploration_final_eps=a.exploration_final_eps,
        policy_kwargs={
            "net_arch": a.net_arch,
            "features_extractor_kwargs": {"features_dim": a.features_dim, **encoder},
            "value_prior": value_prior(config),
        },
        bounds=bounds,
        beta=config.user_reward.beta,
        reward_net_kwargs={"encoder_kwargs": encoder},
        reward_learning_rate=a.reward_learning_rate,
        reward_gradient_steps=a.reward_gradient_steps,
        edge_gradient_steps=a.edge_gradient_steps,
        tensorboard_log=tensorboard_log,
        seed=config.seed,
        device=config.train.device,
    )


def value_prior(config: DeepRunConfig) -> dict[str, Any] | None:
    """Kwargs of :class:`algos.deep.value_iteration.GraphValueIteration`, from the env and
    agent sections (``None`` without ``agent.value_iteration``)."""
    a, e = config.agent, config.env
    if not a.value_iteration:
        return None
    return {
        "gamma": a.gamma,
        "max_duration": e.option_range / e.speed,
        "goal_reward": e.goal_reward,
        "max_rounds": a.value_rounds,
    }


def make_user(config: UserConfig | RuleUserConfig | PluginUserConfig, seed: int) -> User | None:
    """The training loop's user (``None``: autonomous)."""
    if isinstance(config, RuleUserConfig | PluginUserConfig):
        return config.build(seed)
    if config.kind == "preference":
        assert config.subgoal is not None
        return PreferenceUser(config.subgoal, set(config.episodes))
    if config.kind == "random":
        return RandomContradictoryUser(config.probability, seed)
    return None
