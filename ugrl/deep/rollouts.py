"""Greedy rollouts and their statistics, for the deep agent and the tabular baseline."""

from __future__ import annotations

import time
from dataclasses import dataclass, field
from typing import Any, NamedTuple

import numpy as np

from algos.bias import BiasTable
from algos.bounds import UserRewardBounds
from algos.deep.smdp_dqn import SMDPDQN
from algos.guided import run_episode
from algos.tabular import SMDPQLearner
from algos.user_reward import TabularUserReward
from envs.deep_nav import DeepNavEnv
from envs.maps import GridMap
from envs.navigation import ViaPointNavEnv
from envs.rendering import render_rgb
from envs.smdp_values import shortest_durations
from envs.users import NoUser, User
from ugrl.deep.config import DeepRunConfig


class StartOutcome(NamedTuple):
    """One greedy episode from one start, run to the goal or to the ``max_options`` cap."""

    success: bool
    looped: bool
    """The route revisited a via point: a deterministic greedy policy then cycles forever."""
    duration: float
    """Time to the goal, or to the cap for a failed start."""
    shortest: float
    """Exact shortest duration from the start (value iteration on the option model)."""


class MapRow(NamedTuple):
    """Per-map summary of :func:`summarise` (``docs/deep.md``, ``evaluate-deep``)."""

    map: str
    starts: int
    successes: int
    loops: int
    success: float
    duration_ratio: float
    """Mean duration / shortest over ALL starts, a failed one at its capped duration."""


class GreedyStats(NamedTuple):
    """The greedy policy from every (map, non-goal start that can reach the goal)."""

    success: float
    ratio: float
    """Mean duration / exact shortest duration over the successful starts (nan if none)."""
    value_mean: float
    """Mean task value kept, ``V_T^pi(s0) / V_T^*(s0) = gamma ** (T - T*)`` (0 on failure)."""
    value_min: float
    """Worst start's task value kept."""
    loops: int = 0
    """Starts whose greedy route revisited a via point."""
    ratio_capped: float = float("nan")
    """Mean duration / shortest over all starts, failed starts counted at the cap."""
    per_map: tuple[MapRow, ...] = ()


def summarise(outcomes: list[list[StartOutcome]], names: list[str], gamma: float) -> GreedyStats:
    """:class:`GreedyStats` of per-map lists of outcomes; the per-map rows sum to the totals."""
    flat = [o for per in outcomes for o in per]
    if not flat:
        raise ValueError("no start that can reach the goal on any map")
    kept = [gamma ** (o.duration - o.shortest) if o.success else 0.0 for o in flat]
    rows = tuple(
        MapRow(
            name,
            len(per),
            sum(o.success for o in per),
            sum(o.looped for o in per),
            float(np.mean([o.success for o in per])) if per else float("nan"),
            capped_ratio(per),
        )
        for name, per in zip(names, outcomes, strict=True)
    )
    return GreedyStats(
        float(np.mean([o.success for o in flat])),
        nanmean([o.duration / o.shortest for o in flat if o.success and o.shortest > 0]),
        float(np.mean(kept)),
        float(np.min(kept)),
        sum(o.looped for o in flat),
        capped_ratio(flat),
        rows,
    )


def capped_ratio(outcomes: list[StartOutcome]) -> float:
    """Mean duration / shortest, failures at their capped duration (never dropped)."""
    return nanmean([o.duration / o.shortest for o in outcomes if o.shortest > 0])


@dataclass
class Curve:
    """Greedy success rate and duration ratio after ``samples`` env samples and ``wall``
    seconds of training (evaluation time excluded)."""

    samples: list[int] = field(default_factory=list)
    success: list[float] = field(default_factory=list)
    ratio: list[float] = field(default_factory=list)
    wall: list[float] = field(default_factory=list)

    def add(self, samples: int, success: float, ratio: float, wall: float = 0.0) -> None:
        self.samples.append(int(samples))
        self.success.append(float(success))
        self.ratio.append(float(ratio))
        self.wall.append(float(wall))

    def first_at(self, threshold: float) -> int | None:
        return next((i for i, s in enumerate(self.success) if s >= threshold), None)

    def samples_to(self, threshold: float) -> int | None:
        i = self.first_at(threshold)
        return None if i is None else self.samples[i]

    def wall_to(self, threshold: float) -> float | None:
        i = self.first_at(threshold)
        return None if i is None else self.wall[i]


def greedy_actions(agent: SMDPDQN, env: DeepNavEnv, index: int) -> np.ndarray:
    """The greedy (``Q_C``) padded action of every state of map ``index``, one batched
    forward pass: a navigation observation is a function of the map and the state alone."""
    actions, _ = agent.predict(env.encoded_model(index).stacked(), deterministic=True)
    return np.asarray(actions, dtype=np.int64).reshape(-1)


def greedy_route(
    agent: SMDPDQN,
    env: DeepNavEnv,
    index: int,
    start: int,
    actions: np.ndarray | None = None,
) -> tuple[list[tuple[int, int]], dict[str, Any]]:
    """``(state, model option)`` pairs of the greedy (``Q_C``) route from ``start`` on map
    ``index`` of ``env`` (refused options left out), and the episode's final ``info``;
    ``actions``: :func:`greedy_actions` of that map, if already computed."""
    model = env.maps[index].model
    table = greedy_actions(agent, env, index) if actions is None else actions
    env.reset(options={"map": index, "start": model.state_names[start]})
    steps: list[tuple[int, int]] = []
    done, info = False, dict[str, Any]()
    while not done:
        state = env.state
        action = int(table[state])
        option = env.to_model_action(action)
        _, _, term, trunc, info = env.step(action)
        if option is not None and not info["refused"]:
            steps.append((state, option))
        done = term or trunc
    info["looped"] = has_revisit(start, steps)
    return steps, info


def has_revisit(start: int, steps: list[tuple[int, int]]) -> bool:
    """Whether a route of ``(state, option)`` steps from ``start`` came back to a state: the
    states an option ends in are the next steps' states (and the last one is the goal)."""
    states = [start, *(s for s, _ in steps[1:])]
    return len(set(states)) < len(states)


def deep_outcomes(agent: SMDPDQN, env: DeepNavEnv) -> list[list[StartOutcome]]:
    """The greedy outcome from every non-goal start that can reach the goal, per map."""
    result = []
    for index, data in enumerate(env.maps):
        per_map = []
        actions = greedy_actions(agent, env, index)
        for start in range(data.model.n_states):
            if start == data.model.goal or not np.isfinite(data.shortest[start]):
                continue
            _, info = greedy_route(agent, env, index, start, actions)
            per_map.append(
                StartOutcome(
                    bool(info["is_success"]),
                    bool(info["looped"]),
                    float(info["episode_duration"]),
                    float(info["shortest_duration"]),
                )
            )
        result.append(per_map)
    return result


def evaluate_deep_agent(agent: SMDPDQN, env: DeepNavEnv) -> GreedyStats:
    """Greedy success, loops, duration ratios and task value kept over every (map, start)."""
    names = [d.gmap.name for d in env.maps]
    return summarise(deep_outcomes(agent, env), names, agent.gamma)


def policy_path_image(
    agent: SMDPDQN, env: DeepNavEnv, index: int = 0, scale: int = 8
) -> np.ndarray:
    """HWC uint8 image of map ``index`` with the greedy route from its start (the options'
    paths joined), drawn by :func:`envs.rendering.render_rgb`."""
    data = env.maps[index]
    model = data.model
    steps, _ = greedy_route(agent, env, index, model.start)
    paths = [model.paths[key] for key in steps if key in model.paths]
    joined = [np.concatenate(paths)] if paths else []
    robot = data.gmap.via_points[model.state_names[model.start]]
    return render_rgb(data.gmap, robot=robot, paths=joined, scale=scale)


def evaluate_tabular(
    learner: SMDPQLearner, env: ViaPointNavEnv, gamma: float, shortest: np.ndarray | None = None
) -> GreedyStats:
    """The tabular greedy (``Q_C``) policy from every start, as :func:`evaluate_deep_agent`:
    run on the option model to the goal or the ``max_options`` cap. ``shortest``: the
    map's :func:`envs.smdp_values.shortest_durations`, if already computed."""
    model = env.model
    if shortest is None:
        shortest = shortest_durations(model, gamma)
    # the greedy option of every state at once (the first of the best applicable ones)
    greedy: list[int] = np.where(model.mask, learner.q_comp, -np.inf).argmax(axis=1).tolist()
    stuck = [not row.any() for row in model.mask]  # no option: the route fails there
    durations: list[list[float]] = model.duration.tolist()
    next_states: list[list[int]] = model.next_state.tolist()
    outcomes = []
    for start in range(model.n_states):
        if start == model.goal or not np.isfinite(shortest[start]):
            continue
        state, duration, visited, looped = start, 0.0, {start}, False
        for _ in range(env.max_options):
            if stuck[state]:
                break
            action = greedy[state]
            duration += durations[state][action]
            state = next_states[state][action]
            if state == model.goal:
                break
            looped = looped or state in visited
            visited.add(state)
        outcomes.append(StartOutcome(state == model.goal, looped, duration, float(shortest[start])))
    return summarise([outcomes], [env.gmap.name], gamma)


def train_tabular(
    config: DeepRunConfig,
    gmap: GridMap,
    budget: int,
    seed: int,
    every: int,
    user: User | None = None,
    bounds: UserRewardBounds | None = None,
) -> tuple[Curve, GreedyStats, TabularUserReward | None]:
    """The tabular baseline (``SMDPQLearner`` via ``algos.guided.run_episode``) on one map,
    with ``user`` in the loop (its bias clamped by ``bounds``) when given."""
    e = config.env
    env = ViaPointNavEnv(
        gmap,
        e.clearance,
        e.option_range,
        e.speed,
        e.goal_reward,
        e.max_options,
        random_start=True,
        **e.world_kwargs(),
    )
    env.reset(seed=seed)
    bias = BiasTable(env.model.mask)
    reward = None if user is None else TabularUserReward(bias, config.user_reward.beta, bounds)
    gamma = config.agent.gamma
    learner = SMDPQLearner(
        env.model.mask,
        gamma,
        config.evaluate.tabular_alpha,
        config.evaluate.tabular_epsilon,
        user_reward=reward,
        seed=seed,
    )
    shortest = shortest_durations(env.model, gamma)  # fixed per map: once, not per evaluation
    curve, active = Curve(), user or NoUser()
    samples, next_eval, episode, wall = 0, 0, 0, 0.0
    while samples < budget:
        if samples >= next_eval:
            stats = evaluate_tabular(learner, env, gamma, shortest)
            curve.add(samples, stats.success, stats.ratio, wall)
            next_eval += every
        started = time.perf_counter()
        samples += len(run_episode(env, learner, active, bias, episode).actions)
        wall += time.perf_counter() - started
        episode += 1
    final = evaluate_tabular(learner, env, gamma, shortest)
    curve.add(samples, final.success, final.ratio, wall)
    return curve, final, reward


def nanmean(values: list[float]) -> float:
    finite = [v for v in values if np.isfinite(v)]
    return float(np.mean(finite)) if finite else float("nan")
