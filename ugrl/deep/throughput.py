"""Samples per second of the deep agent while it learns, side by side in one run.

Each variant trains the same agent on the same maps with a user's commands in its reward
data; the measure is CPU time of this process (``time.process_time``), so other load on a
shared machine inflates every variant alike and the ratios stay comparable.
"""

from __future__ import annotations

import time
from collections.abc import Sequence
from typing import Any

import numpy as np

from ugrl.deep.build import make_agent, make_vec_env, set_torch_threads
from ugrl.deep.run_config import DeepRunConfig, train_maps_of, with_overrides

SHIPPED = "as configured (deep_generalise.yaml: 32 envs, train_freq 1, 1 reward-net step)"
"""The variant of the config as written (no override)."""

VARIANTS: dict[str, dict[str, dict[str, Any]]] = {
    "1 env, train_freq 4, 4 reward-net steps": {
        "train": {"n_envs": 1},
        "agent": {"train_freq": 4, "reward_gradient_steps": 4},
    },
    "1 env, train_freq 4, 1 reward-net step": {
        "train": {"n_envs": 1},
        "agent": {"train_freq": 4, "reward_gradient_steps": 1},
    },
    "8 envs, train_freq 1 (a gradient step per 8 samples)": {"train": {"n_envs": 8}},
    "16 envs, train_freq 1 (a gradient step per 16 samples)": {"train": {"n_envs": 16}},
    SHIPPED: {},
}
"""Overrides of the config per variant: the cost of a sample is one env step plus a share of
a batched action choice and of a gradient step (``n_envs`` samples per ``train_freq``)."""


def measure(
    config: DeepRunConfig,
    samples: int = 2000,
    warmup: int = 600,
    commands: int = 50,
    variants: Sequence[str] | None = None,
) -> list[dict[str, Any]]:
    """CPU samples/s of ``variants`` (default: all of :data:`VARIANTS`) on ``config``'s
    training maps, with ``commands`` user commands in the reward data; ``ratio`` is to the
    first variant measured. ``warmup`` samples run first, untimed: keep it at least
    ``agent.learning_starts``, so that the timed samples include the gradient steps."""
    names = list(VARIANTS if variants is None else variants)
    for name in names:  # all refused before any is timed
        if name not in VARIANTS:
            raise ValueError(f"unknown throughput variant {name!r}; known: {list(VARIANTS)}")
    set_torch_threads(config)
    maps = train_maps_of(config)
    rows: list[dict[str, Any]] = []
    for name in names:
        run = with_overrides(config, VARIANTS[name])
        env = make_vec_env(run, maps)
        agent = make_agent(run, env)
        agent.learn(warmup)
        obs = env.reset()
        assert isinstance(obs, dict)
        for _ in range(commands):  # commands in the reward data, as with a user in the loop
            row = {k: v[0] for k, v in obs.items()}
            agent.add_command(row, int(np.flatnonzero(row["action_mask"])[0]))
        started = time.process_time()
        agent.learn(samples, reset_num_timesteps=False)
        rate = samples / (time.process_time() - started)
        rows.append({"variant": name, "samples_per_s_cpu": round(rate, 1)})
        print(rows[-1], flush=True)
    base = float(rows[0]["samples_per_s_cpu"])
    for row in rows:
        row["ratio"] = round(row["samples_per_s_cpu"] / base, 2)
    return rows


def prior_pass_ms(config: DeepRunConfig, batch: int = 128, repeats: int = 200) -> float:
    """Median milliseconds of one forward and backward pass of the value-iteration prior
    (:class:`algos.deep.value_iteration.GraphValueIteration`) on ``batch`` observations of
    ``config``'s training maps (random starts), one thread."""
    set_torch_threads(config)
    run = with_overrides(config, {"train": {"n_envs": 1}})
    agent = make_agent(run, make_vec_env(run, train_maps_of(run)))
    prior = agent.q_net.prior
    if prior is None:
        raise ValueError("the config's agent has no value-iteration prior (agent.value_iteration)")
    agent.learn(batch)  # fills the replay buffer with random-start transitions
    observations = agent.replay_buffer.sample(batch).observations
    times = []
    for _ in range(repeats):
        started = time.perf_counter()
        prior(observations).sum().backward()
        times.append(time.perf_counter() - started)
    return float(np.median(times) * 1e3)
