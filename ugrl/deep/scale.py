"""What a deep agent's decision and learning cost at 16 to 256 via points, dense or sparse.

The maps are open floors with via points on a lattice (:func:`lattice_map`): every via point
has its neighbours within ``option_range`` as options, so the option count grows linearly
with the via points, as on a building floor, while a dense graph grows with their square.
They are measuring maps, not floor plans. ``scripts/bench_sparse_graph.py`` writes the table
of ``docs/results/sparse_graph.md``; the scale benchmark can call :func:`decision_ms`,
:func:`learning_samples_per_s` and :func:`envs.deep_nav.observation_bytes` itself.
"""

from __future__ import annotations

import math
import time
from collections.abc import Sequence
from typing import Any

import numpy as np
import torch as th

from algos.deep.smdp_dqn import SMDPDQN
from envs.deep_nav import OptionGraph, observation_bytes
from envs.maps import GridMap
from ugrl.deep.build import make_agent, make_env, make_vec_env
from ugrl.deep.run_config import DeepRunConfig, with_overrides

MARGIN = 3
"""Free cells between the border wall and the outermost via points (clearance 1 needs 2)."""


def lattice_map(n_via: int, spacing: int = 10) -> GridMap:
    """An open square floor with ``n_via`` via points on a lattice ``spacing`` cells apart
    (raster order, ``v0`` the start in one corner, the last one the goal), inside a wall."""
    if n_via < 2 or spacing < 2:
        raise ValueError(f"lattice_map needs n_via >= 2 and spacing >= 2, got {n_via}, {spacing}")
    per_row = math.ceil(math.sqrt(n_via))
    side = (per_row - 1) * spacing + 2 * (MARGIN + 1) + 1
    walls = np.zeros((side, side), dtype=bool)
    walls[[0, -1], :] = walls[:, [0, -1]] = True
    offset = MARGIN + 1
    via = {
        f"v{i}": (offset + (i // per_row) * spacing, offset + (i % per_row) * spacing)
        for i in range(n_via)
    }
    return GridMap(
        f"lattice-{n_via}-s{spacing}", walls, via, "v0", f"v{n_via - 1}", source="lattice_map"
    )


def scale_config(n_via: int, option_graph: OptionGraph = "sparse", **agent: Any) -> DeepRunConfig:
    """The shipped generalisation agent (value iteration to the fixed point, no grid CNN, no
    message passing, 32 envs, a gradient step of 64 per vector step, one thread) with
    ``max_via = n_via`` and ``option_graph``; ``agent``: more agent keys."""
    return DeepRunConfig.model_validate(
        {
            "maps": {"train": [{"name": "default"}]},
            "env": {
                "max_via": n_via,
                "grid_size": 16,
                "option_graph": option_graph,
                "random_start": True,
                "max_options": 2 * n_via,
            },
            "agent": {
                "buffer_size": 5000,
                "learning_starts": 200,
                "batch_size": 64,
                "train_freq": 1,
                "value_iteration": True,
                "graph_rounds": 0,
                "grid_encoder": False,
                "reward_gradient_steps": 1,
                **agent,
            },
            "user": {"kind": "none"},
            "train": {"n_envs": 32, "torch_threads": 1},
        }
    )


def replay_observation_bytes(
    n_via: int, option_graph: OptionGraph, transitions: int, maps: int = 1, **space: Any
) -> int:
    """Observation bytes of an ``SMDPReplayBuffer`` of ``transitions`` transitions (each an
    observation and the next) over ``maps`` maps, as :func:`envs.deep_nav.observation_bytes`
    counts them (``space``: its keywords): a sparse graph's edges are stored once per map
    (``algos.deep.buffers.SHARED_KEYS``), an ``int32`` index per observation."""
    sizes = observation_bytes(n_via, option_graph=option_graph, **space)
    shared = sizes.get("edges", 0)
    index = 4 if shared else 0
    return 2 * transitions * (sizes["total"] - shared + index) + maps * shared


def median_decision_ms(
    agent: SMDPDQN, observations: Sequence[dict[str, np.ndarray]], repeats: int
) -> float:
    """Median milliseconds of one greedy ``predict`` over ``observations`` (taken in turn),
    after an untimed call on each of the first five (compiled code and caches warm)."""
    for obs in observations[:5]:
        agent.predict(obs, deterministic=True)
    times = []
    for k in range(repeats):
        obs = observations[k % len(observations)]
        started = time.perf_counter()
        agent.predict(obs, deterministic=True)
        times.append(time.perf_counter() - started)
    return float(np.median(times) * 1e3)


def decision_ms(config: DeepRunConfig, gmap: GridMap, repeats: int = 50) -> float:
    """Median milliseconds of one greedy decision (one observation, ``predict``) of an
    untrained agent of ``config`` on ``gmap``, one thread; the env's step is not in it."""
    th.set_num_threads(config.train.torch_threads)
    config = with_overrides(config, {"train": {"n_envs": 1}})
    env = make_env(config, [gmap])
    agent = make_agent(config, make_vec_env(config, [gmap]))
    obs, _ = env.reset(seed=0)
    return median_decision_ms(agent, [obs], repeats)


def learning_samples_per_s(
    config: DeepRunConfig,
    gmap: GridMap,
    samples: int = 2000,
    warmup: int = 400,
    commands: int = 0,
) -> float:
    """CPU samples/s of ``config``'s agent learning on ``gmap`` (env steps, batched action
    choice, gradient steps; ``warmup`` samples first, untimed, past ``learning_starts``),
    with ``commands`` user commands in the reward data (the reward net then fits every
    gradient step, as with a user in the loop; ``ugrl.deep.throughput.measure`` alike)."""
    th.set_num_threads(config.train.torch_threads)
    env = make_vec_env(config, [gmap])
    agent = make_agent(config, env)
    agent.learn(warmup)
    obs = env.reset()
    assert isinstance(obs, dict)
    for i in range(commands):  # a command for the first applicable option of a start
        row = {k: v[i % env.num_envs] for k, v in obs.items()}
        agent.add_command(row, int(np.flatnonzero(row["action_mask"])[0]))
    started = time.process_time()
    agent.learn(samples, reset_num_timesteps=False)
    return samples / (time.process_time() - started)
