"""Peers side by side: every method under every simulated user, same maps, same seeds.

``run_evaluation(config, out)`` runs the grid ``methods x users x maps x seeds`` of an
:class:`EvalConfig` (``configs/eval_peers.yaml``) and writes ``out/report.md`` (tables of
mean and 95% confidence interval over seeds), ``out/results.json`` (every run's metrics and
curves), ``out/config.json`` (the resolved config and command line) and one PNG of learning
curves with confidence bands per (map, user).

One run, for seed ``k``:

1. build the map, env, bias table and exact ``Q_T`` (for evaluation only) from the config
   with seed ``k``, and the method's learner on that bias table (commands reach every
   learner only through the bias table and the options they make the robot execute);
2. ``command_episodes`` episodes from the map's start with the user active, then
   autonomous episodes from random starts up to ``episodes`` in all (``q_learning`` is run
   with no user at all: it is the reference);
3. after every episode, the greedy route from the start is rolled out on the exact model.

Metrics (``theory.md`` section 4 for the guarantee ``1 - lam/kappa``):

* ``episodes``/``samples`` to criterion: the first episode (options executed so far) after
  which the greedy route reaches the goal -- through the preferred subgoal for the
  helpful, noisy and sparse users -- at every later evaluation;
* ``success``/``value``: whether the final greedy route reaches the goal, and the task value
  it keeps as a fraction of the optimum (``value_min``: the worst over all start states);
* ``loops``: the final greedy policy loops from some start; ``loop_rate``: fraction of
  evaluations whose route from the start looped;
* ``adherence``: fraction of the evaluations after the commands stop whose route passes the
  user's preferred (or, for the conflicting user, insisted-on) subgoal;
* ``commands`` given; ``duration``: the final route's duration over the shortest.

Runs are independent and seeded only by ``(seed, map, method, user)``, and results are
collected in job order, so the numbers do not depend on the number of worker processes nor
on the backend: ``local`` (a process pool on this machine, the default) or ``ray`` (the same
jobs as Ray tasks, on a local Ray or a cluster; the optional extra ``ray``,
``docs/evaluation.md``).
"""

from __future__ import annotations

import sys
import time
from pathlib import Path
from typing import Any

import numpy as np

from algos.guided import run_episode
from algos.protocols import GuidedLearner, Learner, policy_table
from envs.smdp_values import greedy_rollout
from ugrl.config import RunConfig
from ugrl.evaluation.backends import run_parallel
from ugrl.evaluation.factories import (
    end_training_session,
    final_horizon,
    make_learner,
    make_user,
    user_seed,
)
from ugrl.evaluation.report import write_report
from ugrl.evaluation.schema import (
    PREFERENCE_USERS,
    Backend,
    EvalConfig,
    MapSpec,
    method_family,
    method_title,
    split_method,
)
from ugrl.experiments.common import Setup, build_setup, write_json


def resolve_targets(setup: Setup, spec: MapSpec) -> dict[str, Any]:
    """The preferred and conflicting subgoals and the loop pair of a map (``auto`` resolved).

    ``auto``: the preferred subgoal is the via point off the optimal route with the smallest
    task-value gap of going by it; the conflicting one the largest finite gap; the loop pair
    the two closest mutually reachable via points (neither start nor goal).
    """
    model, gamma = setup.model, setup.config.learner.gamma
    v_star = np.where(model.mask, setup.optimal_q_task, -np.inf).max(axis=1)
    v_star = np.where(np.isfinite(v_star), v_star, 0.0)
    start, goal = model.start, model.goal
    optimal = greedy_rollout(model, setup.optimal_q_task, start, gamma)
    gaps: dict[int, float] = {}
    for v in range(model.n_states):
        if v in (start, goal) or v_star[v] <= 0:
            continue
        try:
            route = model.route(start, v)
        except ValueError:
            continue
        node, duration = start, 0.0
        for action in route:
            duration += float(model.duration[node, action])
            node = int(model.next_state[node, action])
        gaps[v] = 1.0 - gamma**duration * v_star[v] / v_star[start]
    off_route = {v: g for v, g in gaps.items() if v not in optimal.states}
    names = model.state_names
    preferred = spec.preferred
    if preferred == "auto":
        preferred = names[min(off_route, key=lambda v: off_route[v])] if off_route else names[goal]
    conflicting = spec.conflicting
    if conflicting == "auto":
        conflicting = names[max(gaps, key=lambda v: gaps[v])] if gaps else names[goal]
    loop = spec.loop
    if loop == "auto":
        pairs = [
            (float(model.duration[a, b] + model.duration[b, a]), a, b)
            for a in range(model.n_states)
            for b in range(a + 1, model.n_states)
            if {a, b}.isdisjoint({start, goal}) and model.mask[a, b] and model.mask[b, a]
        ]
        if not pairs:
            raise ValueError(f"map {spec.label}: no pair of via points for a loop")
        _, a, b = min(pairs)
        loop = (names[a], names[b])
    for name in (preferred, conflicting, *loop):
        model.state_index(name)
    return {
        "preferred": preferred,
        "conflicting": conflicting,
        "loop": tuple(loop),
        "gaps": {names[v]: g for v, g in gaps.items()},
    }


Job = tuple[EvalConfig, int, str, str, int]
"""One run of the grid: config, map index, method, user, seed."""


def run_one(
    config: EvalConfig, map_index: int, method: str, user_name: str, seed: int
) -> dict[str, Any]:
    """One (map, method, user, seed) run: its metrics and per-episode curves."""
    return run_traced(config, map_index, method, user_name, seed)[0]


def run_traced(
    config: EvalConfig, map_index: int, method: str, user_name: str, seed: int
) -> tuple[dict[str, Any], Learner, Setup]:
    """:func:`run_one`'s record with the learner it trained and its setup (to diagnose a
    run: ``scripts/diagnose_eval_run.py``)."""
    spec = config.maps[map_index]
    base, planned = split_method(method)
    family = method_family(method)
    planning = config.learner.planning if planned else 0  # plain rows are one-step
    user_reward = config.user_reward
    if base == "deep_unbounded":
        user_reward = user_reward.model_copy(
            update={"bounded": False, "beta": config.peers.unbounded_beta}
        )
    if base == "ours_exact_h":  # the ablation: H from the map's exact option model
        user_reward = user_reward.model_copy(update={"horizon": "auto"})
    learner_config = config.learner.model_copy(update={"planning": planning, "kind": family})
    if family == "deep" and config.deep_pretrained is not None:
        # the guided runs' own start from a trained run (weights only)
        deep = learner_config.deep.model_copy(update={"checkpoint": config.deep_pretrained})
        learner_config = learner_config.model_copy(update={"deep": deep})
    run_config = RunConfig(
        seed=seed, map=spec.map, env=config.env, learner=learner_config, user_reward=user_reward
    )
    setup = build_setup(run_config)
    model, env, gamma = setup.model, setup.env, config.learner.gamma
    targets = resolve_targets(setup, spec)
    learner = make_learner(method, setup, config.peers, seed)
    feedback = learner.bias if isinstance(learner, GuidedLearner) else setup.bias
    autonomous = config.episodes - config.command_episodes
    n_episodes = config.command_episodes + (setup.budget(autonomous) if autonomous else 0)
    commanded = range(config.command_episodes)
    active = "none" if base == "q_learning" else user_name
    user = make_user(
        active,
        targets,
        commanded,
        config.user_params,
        user_seed(seed, map_index, user_name, list(config.custom_users)),
        config.custom_users,
    )
    preferred_name = (
        targets["conflicting"]
        if user_name == "conflicting"
        else targets["preferred"]
        if user_name in PREFERENCE_USERS
        else None
    )
    preferred = None if preferred_name is None else model.state_index(preferred_name)
    wants_pref = user_name in PREFERENCE_USERS
    optimal = greedy_rollout(model, setup.optimal_q_task, model.start, gamma)

    value, criterion, looped, through = [], [], [], []
    samples: list[int] = []
    commands = 0
    for episode in range(n_episodes):
        if episode == config.command_episodes:
            end_training_session(learner)
        start = env.gmap.start if episode < config.command_episodes else None
        result = run_episode(env, learner, user, feedback, episode, start=start)
        commands += result.commands
        samples.append((samples[-1] if samples else 0) + len(result.actions))
        route = greedy_rollout(model, policy_table(learner), model.start, gamma)
        passes = preferred is not None and preferred in route.states
        value.append(route.task_value / optimal.task_value)
        looped.append(route.looped)
        through.append(passes)
        criterion.append(route.reached_goal and (passes or not wants_pref))

    table = policy_table(learner)
    kept, loops_anywhere = [], False
    for s in range(model.n_states):
        best = setup.optimal_q_task[s][model.mask[s]]
        if s == model.goal or best.size == 0 or best.max() <= 0:
            continue
        rollout = greedy_rollout(model, table, s, gamma)
        loops_anywhere |= rollout.looped
        kept.append(rollout.task_value / best.max())
    final = greedy_rollout(model, table, model.start, gamma)
    hit = [e for e in range(n_episodes) if all(criterion[e:])]
    after = slice(config.command_episodes, None)
    record = {
        "map": spec.label,
        "method": method,
        "user": user_name,
        "seed": seed,
        "family": family,
        "title": method_title(method),
        "episodes": n_episodes,
        "options": samples[-1],
        "targets": {k: targets[k] for k in ("preferred", "conflicting", "loop")},
        "success": final.reached_goal,
        "value": final.task_value / optimal.task_value,
        "value_min": float(min(kept)) if kept else float("nan"),
        "loops": loops_anywhere,
        "loop_rate": float(np.mean(looped)),
        "episodes_to_criterion": hit[0] + 1 if hit else None,
        "samples_to_criterion": samples[hit[0]] if hit else None,
        "adherence": float(np.mean(through[after]))
        if preferred is not None and through[after]
        else None,
        "commands": commands,
        "duration": final.duration / optimal.duration if final.reached_goal else None,
        "route": [model.state_names[s] for s in final.states],
        "guarantee": setup.bounds.guarantee(gamma).value_fraction,
        "horizon": final_horizon(learner, setup),
        "curve_value": value,
        "curve_criterion": [float(c) for c in criterion],
    }
    return record, learner, setup


def run_grid(
    config: EvalConfig, workers: int | None = None, backend: Backend | None = None
) -> list[dict[str, Any]]:
    """Every run of the grid, in job order (independent of the number of workers and of
    the backend; ``workers``/``backend`` override the config's)."""
    jobs: list[Job] = [
        (config, m, method, user, config.seed_offset + k)
        for m in range(len(config.maps))
        for method in config.grid_methods
        for user in config.user_labels
        for k in range(config.seeds)
    ]
    n = workers if workers is not None else config.workers
    return run_parallel(run_one, jobs, backend or config.backend, n, config.ray_address)


def run_evaluation(config: EvalConfig, out: Path, command: str | None = None) -> Path:
    """Run the grid and write the report; returns the path of ``report.md``."""
    out = Path(out)
    command = command if command is not None else " ".join(sys.argv)
    started = time.perf_counter()
    results = run_grid(config)
    wall = time.perf_counter() - started
    write_json(out / "config.json", {"config": config.model_dump(mode="json"), "command": command})
    write_json(out / "results.json", {"wall_s": wall, "runs": results})
    return write_report(config, results, out, wall, command)
