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
from algos.world_learning import learn_in_world
from envs.deep_nav import DeepNavEnv
from envs.maps import GridMap
from envs.navigation import ViaPointNavEnv
from envs.rendering import render_rgb
from envs.smdp_values import greedy_rollout, shortest_durations, task_q_values
from envs.users import NoUser, User
from ugrl.deep.run_config import DeepRunConfig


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

    def first_at(self, threshold: float, ratio_limit: float | None = None) -> int | None:
        """First evaluation with success at least ``threshold`` (and, with ``ratio_limit``,
        a duration ratio at most that: on a map with a world, within 95% of the optimum)."""
        return next(
            (
                i
                for i, (s, r) in enumerate(zip(self.success, self.ratio, strict=True))
                if s >= threshold and (ratio_limit is None or r <= ratio_limit)
            ),
            None,
        )

    def samples_to(self, threshold: float, ratio_limit: float | None = None) -> int | None:
        i = self.first_at(threshold, ratio_limit)
        return None if i is None else self.samples[i]

    def wall_to(self, threshold: float, ratio_limit: float | None = None) -> float | None:
        i = self.first_at(threshold, ratio_limit)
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
    doors_shut: np.ndarray | None = None,
) -> tuple[list[tuple[int, int]], dict[str, Any]]:
    """``(state, model option)`` pairs of the greedy (``Q_C``) route from ``start`` on map
    ``index`` of ``env`` (refused options left out), and the episode's final ``info``;
    ``actions``: :func:`greedy_actions` of that map, if already computed.

    On a map with a world the episode's doors are ``doors_shut`` (``None``: drawn), the
    observation changes with what the robot has seen, so each choice is made from the
    observation at hand, and a loop is a return to a via point with nothing new seen (a
    turn back at a shut door is not one: the robot then knows the door)."""
    model = env.maps[index].model
    world = env.worlds[index]
    table = None
    if world is None:
        table = greedy_actions(agent, env, index) if actions is None else actions
    options: dict[str, Any] = {"map": index, "start": model.state_names[start]}
    if doors_shut is not None:
        options["doors_shut"] = doors_shut
    obs, _ = env.reset(options=options)
    steps: list[tuple[int, int]] = []
    seen = [(env.state, env.doors_known.tobytes())]
    done, info = False, dict[str, Any]()
    while not done:
        state = env.state
        if table is None:
            action = int(np.asarray(agent.predict(obs, deterministic=True)[0]).reshape(-1)[0])
        else:
            action = int(table[state])
        option = env.to_model_action(action)
        obs, _, term, trunc, info = env.step(action)
        if option is not None and not info["refused"]:
            steps.append((state, option))
            seen.append((env.state, env.doors_known.tobytes()))
        done = term or trunc
    looped = has_revisit(start, steps) if world is None else len(set(seen)) < len(seen)
    info["looped"] = looped
    return steps, info


def has_revisit(start: int, steps: list[tuple[int, int]]) -> bool:
    """Whether a route of ``(state, option)`` steps from ``start`` came back to a state: the
    states an option ends in are the next steps' states (and the last one is the goal)."""
    states = [start, *(s for s, _ in steps[1:])]
    return len(set(states)) < len(states)


def evaluated_starts(env: DeepNavEnv, index: int) -> tuple[list[int], np.ndarray]:
    """The starts an evaluation of map ``index`` goes through (every non-goal via point
    from which the goal can be reached: in the world, whatever the doors) and the exact
    optimal (expected) duration from every via point."""
    data, world = env.maps[index], env.worlds[index]
    shortest = data.shortest if world is None else world.exact.durations(env.gamma)
    starts = [
        s for s in range(data.model.n_states) if s != data.model.goal and np.isfinite(shortest[s])
    ]
    return starts, shortest


def world_outcome(agent: SMDPDQN, env: DeepNavEnv, index: int, start: int) -> StartOutcome:
    """The greedy policy from ``start`` on a map with a world, exactly: one episode per
    draw of the doors (:meth:`envs.world.World.draws`), weighted by its probability. A
    success only if every draw succeeds; a loop if any loops; the expected duration (a
    failed draw at its capped duration) against the expected optimum."""
    world = env.worlds[index]
    assert world is not None
    success, looped, duration = True, False, 0.0
    for chance, shut in world.draws():
        _, info = greedy_route(agent, env, index, start, doors_shut=shut)
        success = success and bool(info["is_success"])
        looped = looped or bool(info["looped"])
        duration += chance * float(info["episode_duration"])
    return StartOutcome(success, looped, duration, float(info["shortest_duration"]))


def plan_ratios(env: DeepNavEnv, index: int) -> np.ndarray:
    """Per evaluated start (:func:`evaluated_starts`) of map ``index``: the floor plan's
    planner executed in the world (:meth:`envs.world.WorldModel.plan_durations`), its
    expected duration over the optimum (1 on a map without a world: the plan is the truth)."""
    starts, shortest = evaluated_starts(env, index)
    world = env.worlds[index]
    if world is None:
        return np.ones(len(starts))
    planned = world.exact.plan_durations(env.gamma)
    return np.array([planned[s] / shortest[s] for s in starts])


def plan_crosses(env: DeepNavEnv, index: int) -> np.ndarray:
    """Per evaluated start of map ``index``: whether the floor plan's task-optimal route
    from it (doors open) crosses slow floor or a door, where the plan alone is wrong."""
    starts, _ = evaluated_starts(env, index)
    world = env.worlds[index]
    if world is None:
        return np.zeros(len(starts), dtype=bool)
    model = world.model
    q = task_q_values(model, env.gamma)
    out = []
    for start in starts:
        rollout = greedy_rollout(model, q, start, env.gamma)
        out.append(
            any(
                world.slow_fraction[s, a] > 0 or world.meets[s, a].any()
                for s, a in zip(rollout.states[:-1], rollout.actions, strict=True)
            )
        )
    return np.array(out, dtype=bool)


def deep_outcomes(agent: SMDPDQN, env: DeepNavEnv) -> list[list[StartOutcome]]:
    """The greedy outcome from every non-goal start that can reach the goal, per map (on a
    map with a world, over every draw of its doors: :func:`world_outcome`)."""
    result = []
    for index, data in enumerate(env.maps):
        per_map = []
        if env.worlds[index] is not None:
            starts, _ = evaluated_starts(env, index)
            result.append([world_outcome(agent, env, index, s) for s in starts])
            continue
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


IMAGE_SIDE = 1024
"""Longest side, in pixels, of a policy-path image (above it a cell gets one pixel)."""


def policy_path_image(
    agent: SMDPDQN, env: DeepNavEnv, index: int = 0, scale: int = 8
) -> np.ndarray:
    """HWC uint8 image of map ``index`` with the greedy route from its start (the options'
    paths joined), drawn by :func:`envs.rendering.render_rgb`; ``scale`` pixels a cell, fewer
    on a map wider than :data:`IMAGE_SIDE` / ``scale`` cells (a 1000x1000 floor at 8 would be
    a 192 MB image, several GB once TensorBoard has encoded it)."""
    data = env.maps[index]
    scale = max(1, min(scale, IMAGE_SIDE // max(data.gmap.shape)))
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


def tabular_env(config: DeepRunConfig, gmap: GridMap) -> ViaPointNavEnv:
    """The tabular baseline's env on ``gmap``: the deep run's env settings, world included,
    with exploring starts."""
    e = config.env
    return ViaPointNavEnv(
        gmap,
        e.clearance,
        e.option_range,
        e.speed,
        e.goal_reward,
        e.max_options,
        random_start=True,
        **e.world_kwargs(),
    )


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
    env = tabular_env(config, gmap)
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


def train_tabular_world(
    config: DeepRunConfig, gmap: GridMap, budget: int, seed: int, every: int
) -> tuple[Curve, GreedyStats, None]:
    """The tabular baseline from scratch on a map with a world
    (:func:`algos.world_learning.learn_in_world`: it observes the via point and the doors it
    has seen, alpha :data:`WORLD_ALPHA`), valued exactly from the map's start every
    ``every`` options: the curve's success is 1 where its greedy policy always arrives, its
    ratio the expected duration over the optimum."""
    env = tabular_env(config, gmap)
    started = time.perf_counter()
    points = learn_in_world(
        env,
        know_doors=True,
        budget=budget,
        every=every,
        gamma=config.agent.gamma,
        alpha=WORLD_ALPHA,
        epsilon=config.evaluate.tabular_epsilon,
        seed=seed,
    )
    wall = time.perf_counter() - started
    curve = Curve()
    for point in points:
        arrives = float(np.isfinite(point.duration_ratio))
        curve.add(point.samples, arrives, point.duration_ratio, wall * point.samples / budget)
    last = points[-1]
    arrives = bool(np.isfinite(last.duration_ratio))
    row = MapRow(gmap.name, 1, int(arrives), 0, float(arrives), last.duration_ratio)
    stats = GreedyStats(
        float(arrives),
        last.duration_ratio if arrives else float("nan"),
        last.value_fraction,
        last.value_fraction,
        0,
        last.duration_ratio,
        (row,),
    )
    return curve, stats, None


WORLD_ALPHA = 0.2
"""The tabular learner's step size in a world (its outcomes are stochastic: a door's state
is drawn per episode), as ``scripts/world_tabular.py`` uses."""


def nanmean(values: list[float]) -> float:
    finite = [v for v in values if np.isfinite(v)]
    return float(np.mean(finite)) if finite else float("nan")
