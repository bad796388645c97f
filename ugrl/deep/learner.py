"""A guided run's deep learner from its run config (``learner.kind: deep``).

The run config (``ugrl.config.RunConfig``: one map, ``env``, ``learner``, ``user_reward``)
becomes a one-map :class:`ugrl.deep.config.DeepRunConfig`, so the agent is built by the
deep runs' own factories (``ugrl.deep.build.make_env``/``make_agent``) or loaded from a
trained run's checkpoint (``learner.deep.checkpoint``), and wrapped in
:class:`algos.deep.learner.DeepLearner` for the guided loop; the retrieval task's deep learner
(:func:`build_retrieval_learner`) observes the task through
:class:`envs.deep_retrieval.DeepRetrievalEnv`.
"""

from __future__ import annotations

import numpy as np
from stable_baselines3.common.vec_env import DummyVecEnv

from algos.deep.learner import DeepLearner
from envs.deep_retrieval import DeepRetrievalEnv
from envs.maps import GridMap
from envs.retrieval import RetrievalEnv
from envs.smdp import OptionModel
from ugrl.config import ConfigError, RunConfig
from ugrl.deep.build import horizon_of, make_agent, make_env, make_vec_env, set_torch_threads
from ugrl.deep.config import AgentConfig, DeepEnvConfig, DeepMapsConfig, DeepRunConfig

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


def build_deep_learner(
    config: RunConfig, gmap: GridMap, model: OptionModel, bounded: bool, beta: float
) -> DeepLearner:
    """The deep learner of a guided run on ``gmap``, whose guided env has option ``model``."""
    deep_config = deep_run_config(config, bounded, beta)
    set_torch_threads(deep_config)
    encoder = make_env(deep_config, [gmap], random_start=False)
    if encoder.model.state_names != model.state_names or not np.array_equal(
        encoder.model.mask, model.mask
    ):
        raise ValueError(f"map {gmap.name!r}: the deep env's option model differs from the run's")
    env = make_vec_env(deep_config, [gmap])
    checkpoint = config.learner.deep.checkpoint
    if checkpoint is None:
        agent = make_agent(deep_config, env)
    else:
        from ugrl.deep.checkpoint import load_checkpoint

        try:
            agent = load_checkpoint(checkpoint, env)
        except ValueError as err:
            raise ConfigError(
                f"learner.deep.checkpoint {checkpoint}: cannot start from it ({err}); its "
                "observation (learner.deep.env) must match this run's"
            ) from None
        agent.bounds = (
            deep_config.user_reward.bounds(horizon_of(deep_config, encoder)) if bounded else None
        )
        agent.beta = beta
    return DeepLearner(
        agent, encoder.encoded_model(), config.learner.deep.epsilon, seed=config.seed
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
    return DeepLearner(agent, observed.encoded_model(), deep.epsilon, seed=config.seed)
