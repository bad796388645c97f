"""A guided run's deep learner from its run config (``learner.kind: deep``).

The run config (``ugrl.config.RunConfig``: one map, ``env``, ``learner``, ``user_reward``)
becomes a one-map :class:`ugrl.deep.run_config.DeepRunConfig`, so the agent is built by the
deep runs' own factories (``ugrl.deep.build.make_env``/``make_agent``) or loaded from a
trained run's checkpoint (``learner.deep.checkpoint``), and wrapped in
:class:`algos.deep.guided_agent.DeepLearner` for the guided loop; the retrieval task's deep learner
(:func:`build_retrieval_learner`) observes the task through
:class:`envs.deep_retrieval.DeepRetrievalEnv`.
"""

from __future__ import annotations

from functools import lru_cache
from pathlib import Path

import numpy as np
from stable_baselines3.common.vec_env import DummyVecEnv

from algos.deep.guided_agent import DeepLearner
from algos.deep.smdp_dqn import SMDPDQN
from envs.deep_nav import WORLD_CHANNELS, ZONE_CHANNEL, channels_of
from envs.deep_retrieval import DeepRetrievalEnv
from envs.maps import GridMap
from envs.retrieval import RetrievalEnv
from envs.smdp import OptionModel
from ugrl.config import ConfigError, RunConfig
from ugrl.deep.build import make_agent, make_env, make_vec_env, set_torch_threads
from ugrl.deep.run_config import AgentConfig, DeepEnvConfig, DeepMapsConfig, DeepRunConfig

RETRIEVAL_AGENT: dict[str, bool] = {"value_iteration": False, "grid_encoder": True}
"""``learner.deep.agent`` keys the retrieval agent overrides (no option graph to plan over)."""


def deep_run_config(config: RunConfig, bounded: bool, beta: float) -> DeepRunConfig:
    """The deep-run config of a guided run on ``config``'s map (``bounded``/``beta``: the
    user reward of this run, which may override the config's for the clamp-removed peer)."""
    deep = config.learner.deep
    return DeepRunConfig(
        seed=config.seed,
        maps=DeepMapsConfig(train=[config.map]),
        env=DeepEnvConfig(**config.env.model_dump(), **deep.env),
        agent=AgentConfig(gamma=config.learner.gamma, **deep.agent),
        user_reward=config.user_reward.model_copy(update={"bounded": bounded, "beta": beta}),
    )


@lru_cache(maxsize=2)
def trained_agent(run: Path) -> SMDPDQN:
    """The trained agent of a run folder or one of its checkpoints (``ugrl train``), loaded
    once per process (every guided run or evaluation cell that starts from it reads it)."""
    from ugrl.deep.checkpoint import CheckpointError, load_checkpoint

    try:
        return load_checkpoint(run)
    except (CheckpointError, OSError, ValueError) as err:
        raise ConfigError(f"{run}: cannot load a trained run from it ({err})") from None


def start_from(agent: SMDPDQN, trained: SMDPDQN, source: str) -> None:
    """Set ``agent``'s critics (with their targets) and reward network to ``trained``'s
    weights. Its replay buffer, commands and optimiser state stay fresh: a guided run starts
    from what the trained run learned, not from its data (which may come from several envs
    and from another run's user). ``source`` names the config key in errors; a trained run
    that observed the grid with another set of channels (the zone channel,
    ``envs.deep_nav.ZONE_CHANNEL``) is refused, naming the setting that matches it."""
    mine, theirs = (_grid_channels(a) for a in (agent, trained))
    if mine != theirs:
        has_zone, has_world = ZONE_CHANNEL in theirs, WORLD_CHANNELS[0] in theirs
        raise ConfigError(
            f"{source}: it observed the grid channels {', '.join(theirs)}, this run "
            f"{', '.join(mine)}; set learner.deep.env.zone_channel: {str(has_zone).lower()} "
            f"and world_channels: {str(has_world).lower()} to observe as it did "
            "(docs/deep.md, the zone channel)"
        )
    try:
        agent.policy.load_state_dict(trained.policy.state_dict())
        agent.reward_net.load_state_dict(trained.reward_net.state_dict())
    except RuntimeError as err:
        raise ConfigError(
            f"{source}: its networks do not fit this run's ({str(err).splitlines()[0]}); "
            "learner.deep.agent and learner.deep.env must give the trained run's "
            "architecture and observation"
        ) from None


def _grid_channels(agent: SMDPDQN) -> tuple[str, ...]:
    shape = agent.observation_space["grid"].shape  # type: ignore[index]
    assert shape is not None
    return channels_of(shape[0])


def build_deep_learner(
    config: RunConfig, gmap: GridMap, model: OptionModel, bounded: bool, beta: float
) -> DeepLearner:
    """The deep learner of a guided run on ``gmap``, whose guided env has option ``model``;
    with ``learner.deep.checkpoint``, its networks start from that trained run's
    (:func:`start_from`)."""
    deep_config = deep_run_config(config, bounded, beta)
    set_torch_threads(deep_config)
    encoder = make_env(deep_config, [gmap], random_start=False)
    if encoder.model.state_names != model.state_names or not np.array_equal(
        encoder.model.mask, model.mask
    ):
        raise ValueError(f"map {gmap.name!r}: the deep env's option model differs from the run's")
    checkpoint = config.learner.deep.checkpoint
    # loaded before this run's agent is built, which seeds the global generators: a load
    # (the first of a process seeds them too) must not shift this run's random stream
    trained = None if checkpoint is None else trained_agent(checkpoint)
    agent = make_agent(deep_config, make_vec_env(deep_config, [gmap]))
    if trained is not None:
        start_from(agent, trained, f"learner.deep.checkpoint {checkpoint}")
    deep = config.learner.deep
    agent.silence, agent.command_targets = deep.silence, deep.command_targets
    return DeepLearner(
        agent, encoder.encoded_model(), deep.epsilon, seed=config.seed, composite=deep.composite
    )


def build_retrieval_learner(config: RunConfig, task: RetrievalEnv) -> DeepLearner:
    """The deep learner of the retrieval task on ``task``'s map (the task model's or the
    physical env's: both have the same states and options).

    Its observation is :class:`envs.deep_retrieval.DeepRetrievalEnv`'s, which has no option
    graph: the value-iteration prior plans over navigation options only, and search and
    pickup are not edges of that graph. So the agent is ``learner.deep``'s with the prior
    off and the map read by the grid encoder (``RETRIEVAL_AGENT``), and it cannot start from
    a navigation checkpoint (2 primitives per slot, not 4).
    """
    deep = config.learner.deep
    if deep.checkpoint is not None:
        raise ConfigError(
            "learner.deep.checkpoint: a navigation run's checkpoint has 2 primitives per slot, "
            "the retrieval agent 4 (search, pickup); train it on the task model instead"
        )
    deep = deep.model_copy(
        update={
            "agent": {**deep.agent, **RETRIEVAL_AGENT},
            "env": {**deep.env, "option_graph": False},
        }
    )
    config = config.model_copy(update={"learner": config.learner.model_copy(update={"deep": deep})})
    deep_config = deep_run_config(config, config.user_reward.bounded, config.user_reward.beta)
    set_torch_threads(deep_config)
    observed = DeepRetrievalEnv(
        task, deep_config.env.max_via, deep_config.env.grid_size, deep_config.agent.gamma
    )
    horizon = config.user_reward.resolve_horizon([task.model.option_model()], config.learner.gamma)
    agent = make_agent(deep_config, DummyVecEnv([lambda: observed]), horizon=horizon)
    agent.silence, agent.command_targets = deep.silence, deep.command_targets
    return DeepLearner(agent, observed.encoded_model(), deep.epsilon, seed=config.seed)
