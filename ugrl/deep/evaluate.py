"""``ugrl evaluate-deep``: deep agent vs tabular learner on training and held-out maps."""

from __future__ import annotations

import time
from pathlib import Path
from typing import Any

import numpy as np
from stable_baselines3.common.utils import set_random_seed

from algos.deep.guide import UserGuide
from algos.deep.smdp_dqn import SMDPDQN
from envs.deep_nav import DeepNavEnv, default_max_edges
from envs.maps import GridMap, load_map
from ugrl.deep.build import (
    horizon_of,
    make_agent,
    make_env,
    make_user,
    make_vec_env,
    set_torch_threads,
)
from ugrl.deep.callbacks import CurveCallback
from ugrl.deep.generalisation import one_command_generalisation
from ugrl.deep.report import checkpoint_report, plot_learning_curves, render_report
from ugrl.deep.rollouts import (
    Curve,
    GreedyStats,
    StartOutcome,
    capped_ratio,
    deep_outcomes,
    evaluate_deep_agent,
    nanmean,
    plan_crosses,
    plan_ratios,
    summarise,
    train_tabular,
    train_tabular_world,
)
from ugrl.deep.run_config import (
    DeepRunConfig,
    held_out_maps,
    load_deep_config,
    style_of,
    train_maps_of,
)
from ugrl.evaluation.backends import run_parallel
from ugrl.experiments.common import write_json, write_text


def train_deep(
    run: DeepRunConfig, maps: list[GridMap], eval_env: DeepNavEnv, horizon: float | None = None
) -> tuple[SMDPDQN, Curve, GreedyStats]:
    """Train on ``maps`` (bounds with ``horizon``: ``H`` over every map the agent will act on)."""
    env = make_vec_env(run, maps)
    set_random_seed(run.seed)
    agent = make_agent(run, env, horizon=horizon)
    user = make_user(run.user, run.seed)
    if user is not None:
        agent.guide = UserGuide(user, env)
    curve = Curve()
    callback = CurveCallback(eval_env, run.evaluate.eval_every, curve)
    agent.learn(run.train.total_timesteps, callback=callback)
    final = evaluate_deep_agent(agent, eval_env)
    curve.add(agent.num_timesteps, final.success, final.ratio, callback.train_seconds())
    return agent, curve, final


def _merge(curves: list[Curve], total: bool = True) -> Curve:
    """Per-map tabular curves as one: success averaged; samples and wall summed over maps
    (``total``: one learner per map, run one after the other) or averaged (per map)."""
    n = min(len(c.samples) for c in curves)
    combine = np.sum if total else np.mean
    merged = Curve()
    for i in range(n):
        merged.add(
            int(combine([c.samples[i] for c in curves])),
            float(np.mean([c.success[i] for c in curves])),
            nanmean([c.ratio[i] for c in curves]),
            float(combine([c.wall[i] for c in curves])),
        )
    return merged


def _mean_stats(stats: list[GreedyStats]) -> GreedyStats:
    return GreedyStats(
        float(np.mean([s.success for s in stats])),
        nanmean([s.ratio for s in stats]),
        float(np.mean([s.value_mean for s in stats])),
        float(np.min([s.value_min for s in stats])),
        sum(s.loops for s in stats),
        nanmean([s.ratio_capped for s in stats]),
        tuple(row for s in stats for row in s.per_map),
    )


def ratio_limit(env: DeepNavEnv, threshold: float) -> float | None:
    """The duration ratio a curve must also reach on ``env``'s maps: ``1 / threshold`` (95%
    of the true optimum) where some map has a world, else none (success alone)."""
    return 1.0 / threshold if any(w is not None for w in env.worlds) else None


def _method_row(
    curve: Curve,
    final: GreedyStats,
    threshold: float,
    clamp_rate: float | None,
    wall: float,
    limit: float | None = None,
) -> dict[str, Any]:
    return {
        "success": final.success,
        "duration_ratio": final.ratio,
        "value_kept": final.value_mean,
        "value_kept_worst": final.value_min,
        "samples_to_threshold": curve.samples_to(threshold, limit),
        "wall_to_threshold": curve.wall_to(threshold, limit),
        "clamp_rate": clamp_rate,
        "wall_s": round(wall, 2),
    }


def adapt_deep(
    agent: SMDPDQN,
    run: DeepRunConfig,
    gmap: GridMap,
    horizon: float,
    ratio_limit: float | None = None,
) -> Curve:
    """Fine-tune a copy of ``agent`` on one new map (no user) until its greedy policy reaches
    ``evaluate.success_threshold`` from every start (and a duration ratio at most
    ``ratio_limit``) or ``evaluate.adapt_budget`` samples pass; exploration stays at its
    final rate (the agent is not starting over)."""
    e = run.evaluate
    env = make_vec_env(run, [gmap])
    tuned = make_agent(run, env, horizon=horizon)
    tuned.policy.load_state_dict(agent.policy.state_dict())
    tuned.reward_net.load_state_dict(agent.reward_net.state_dict())
    final_eps = run.agent.exploration_final_eps
    tuned.exploration_schedule = lambda _: final_eps
    tuned.learning_starts = min(run.agent.batch_size, e.adapt_budget)
    curve = Curve()
    eval_env = make_env(run, [gmap], random_start=False)
    callback = CurveCallback(
        eval_env, e.adapt_every, curve, stop_at=e.success_threshold, stop_ratio=ratio_limit
    )
    tuned.learn(e.adapt_budget, callback=callback)
    final = evaluate_deep_agent(tuned, eval_env)
    curve.add(tuned.num_timesteps, final.success, final.ratio, callback.train_seconds())
    return curve


def _map_rows(stats: GreedyStats, env: DeepNavEnv) -> list[dict[str, Any]]:
    """Per-map rows: the greedy policy's, the map's style, and on a map with a world its
    ``plan_ratio`` (the floor plan's planner alone, over the same starts) and how many of
    its starts have a plan's route that crosses slow floor or a door (``crossing_starts``)."""
    rows = []
    for index, (row, data) in enumerate(zip(stats.per_map, env.maps, strict=True)):
        extra: dict[str, Any] = {"style": style_of(data.gmap), "world": False}
        if env.worlds[index] is not None:
            extra["world"] = True
            extra["plan_ratio"] = float(np.mean(plan_ratios(env, index)))
            extra["crossing_starts"] = int(plan_crosses(env, index).sum())
        rows.append({**row._asdict(), **extra})
    return rows


def style_rows(per_map: list[dict[str, Any]]) -> dict[str, dict[str, Any]]:
    """Per-map rows summed by style: success over all starts, loops, capped duration ratio
    weighted by starts (so a style's row is what its starts together scored)."""
    styles: dict[str, dict[str, Any]] = {}
    for row in per_map:
        acc = styles.setdefault(
            row["style"], {"maps": 0, "starts": 0, "successes": 0, "loops": 0, "_ratio": 0.0}
        )
        acc["maps"] += 1
        acc["starts"] += row["starts"]
        acc["successes"] += row["successes"]
        acc["loops"] += row["loops"]
        acc["_ratio"] += row["duration_ratio"] * row["starts"]
        acc["_plan"] = acc.get("_plan", 0.0) + row.get("plan_ratio", 1.0) * row["starts"]
    for acc in styles.values():
        acc["success"] = acc["successes"] / acc["starts"] if acc["starts"] else float("nan")
        acc["duration_ratio"] = acc.pop("_ratio") / acc["starts"] if acc["starts"] else float("nan")
        acc["plan_ratio"] = acc.pop("_plan") / acc["starts"] if acc["starts"] else float("nan")
    return styles


WORLD_KINDS = ("crosses", "crosses_forced", "clear")
"""Starts of maps with a world: the floor plan's route from there crosses slow floor or a
door and is worse than the world's optimum (``plan_ratio`` above :data:`PLAN_WORSE`: the
plan alone is wrong); crosses them but is still the best route (no way round); crosses
neither."""
PLAN_WORSE = 1.001


def world_rows(env: DeepNavEnv, outcomes: list[list[StartOutcome]]) -> dict[str, dict[str, Any]]:
    """The starts of the maps with a world, by kind (:data:`WORLD_KINDS`): per kind the
    maps and starts, success, loops, the greedy policy's capped duration ratio and the
    plan's (``plan_ratio``)."""
    kinds: dict[str, list[tuple[StartOutcome, float]]] = {k: [] for k in WORLD_KINDS}
    maps: dict[str, set[int]] = {k: set() for k in WORLD_KINDS}
    for index, per_start in enumerate(outcomes):
        if env.worlds[index] is None:
            continue
        crosses, plans = plan_crosses(env, index), plan_ratios(env, index)
        for outcome, cross, plan in zip(per_start, crosses, plans, strict=True):
            kind = "clear" if not cross else "crosses" if plan > PLAN_WORSE else "crosses_forced"
            kinds[kind].append((outcome, float(plan)))
            maps[kind].add(index)
    rows = {}
    for kind, pairs in kinds.items():
        if not pairs:
            continue
        done = [o for o, _ in pairs]
        rows[kind] = {
            "maps": len(maps[kind]),
            "starts": len(done),
            "successes": sum(o.success for o in done),
            "loops": sum(o.looped for o in done),
            "success": float(np.mean([o.success for o in done])),
            "duration_ratio": capped_ratio(done),
            "plan_ratio": float(np.mean([p for _, p in pairs])),
        }
    return rows


PER_ROWS = ("per_map", "per_style", "per_world")
"""The row blocks of :func:`zero_shot`, beside its totals."""


def zero_shot(agent: SMDPDQN, env: DeepNavEnv) -> dict[str, Any]:
    """Zero-shot block of ``metrics.json``: totals, then per-map and per-style rows."""
    outcomes = deep_outcomes(agent, env)
    stats = summarise(outcomes, [d.gmap.name for d in env.maps], agent.gamma)
    per_map = _map_rows(stats, env)
    starts = sum(r["starts"] for r in per_map)
    plan = sum(r.get("plan_ratio", 1.0) * r["starts"] for r in per_map) / starts
    return {
        "success": stats.success,
        "loops": stats.loops,
        "duration_ratio": stats.ratio_capped,
        "plan_ratio": plan,
        "duration_ratio_successful": stats.ratio,
        "value_kept": stats.value_mean,
        "value_kept_worst": stats.value_min,
        "starts": sum(r["starts"] for r in per_map),
        "per_map": per_map,
        "per_style": style_rows(per_map),
        "per_world": world_rows(env, outcomes),
    }


def run_seed(config: DeepRunConfig, seed: int) -> dict[str, Any]:
    """Everything ``evaluate-deep`` measures for one seed (one job of the parallel backend):
    the record of ``metrics.json["runs"]`` and this seed's curves under ``"curves"``."""
    set_torch_threads(config)
    run = config.model_copy(update={"seed": seed})
    train_maps = train_maps_of(config)
    held_maps = held_out_maps(config, train_maps)
    per_map = max(config.train.total_timesteps // len(train_maps), 1)
    tab_every = max(config.evaluate.eval_every // len(train_maps), 1)
    threshold = config.evaluate.success_threshold
    seen_env = make_env(config, train_maps, random_start=False)
    held_env = make_env(config, held_maps, random_start=False) if held_maps else None
    # H_w over every map the agent acts on: the training maps and the held-out ones
    horizon = horizon_of(config, seen_env, *([held_env] if held_env is not None else []))
    bounds = config.user_reward.bounds(horizon) if config.user_reward.bounded else None
    started = time.perf_counter()
    agent, deep_curve, deep_final = train_deep(run, train_maps, seen_env, horizon)
    deep_wall = time.perf_counter() - started
    started = time.perf_counter()
    tab = [
        train_tabular_world(run, m, per_map, seed, tab_every)
        if m.has_world and make_user(run.user, seed) is None
        else train_tabular(
            run, m, per_map, seed, tab_every, make_user(run.user, seed + 1000 * i), bounds
        )
        for i, m in enumerate(train_maps)
    ]
    tab_wall = time.perf_counter() - started
    rewards = [r for _, _, r in tab if r is not None]
    uses = sum(r.uses for r in rewards)
    tab_clamp = sum(r.clamped for r in rewards) / uses if uses else 0.0
    tab_curve = _merge([c for c, _, _ in tab])
    curves: dict[str, Any] = {"deep": vars(deep_curve), "tabular": vars(tab_curve)}
    limit = ratio_limit(seen_env, threshold)
    record: dict[str, Any] = {
        "seed": seed,
        "commands": {"deep": agent.commands.n_commands},
        "seen": {
            "deep": _method_row(
                deep_curve, deep_final, threshold, agent.clamp_rate, deep_wall, limit
            ),
            "tabular": _method_row(
                tab_curve,
                _mean_stats([f for _, f, _ in tab]),
                threshold,
                tab_clamp,
                tab_wall,
                limit,
            ),
        },
    }
    if held_env is not None:
        record["held_out"] = held_out_block(agent, run, held_env, curves, horizon)
    record["one_command"] = one_command_generalisation(
        agent, seen_env, held_env or seen_env, config.evaluate.command_fit_steps, seed
    )
    if config.evaluate.leave_one_style_out:
        record["leave_one_style_out"] = leave_one_style_out(run)
    record["curves"] = curves
    return record


def held_out_block(
    agent: SMDPDQN,
    run: DeepRunConfig,
    held_env: DeepNavEnv,
    curves: dict[str, Any],
    horizon: float,
) -> dict[str, Any]:
    """Zero-shot on every held-out map, then adaptation per map: the deep agent fine-tuned
    (0 samples where zero-shot already reaches the threshold) and the tabular learner from
    scratch, the same ``adapt_budget`` and evaluation cadence for both."""
    e = run.evaluate
    zero = zero_shot(agent, held_env)
    started = time.perf_counter()
    tabular = adaptation(agent, run, held_env, zero["per_map"], horizon)
    tab_wall = (time.perf_counter() - started) / len(held_env.maps)
    held_curve = _merge([c for c, _, _ in tabular], total=False)
    curves["held_tabular"] = vars(held_curve)
    deep_row = {
        **{k: v for k, v in zero.items() if k not in PER_ROWS},
        "samples_to_threshold": _median_reached(
            [r["deep_samples_to_threshold"] for r in zero["per_map"]]
        ),
        "wall_to_threshold": 0.0 if zero["success"] >= e.success_threshold else None,
    }
    return {
        "deep": deep_row,
        "tabular": _method_row(
            held_curve,
            _mean_stats([f for _, f, _ in tabular]),
            e.success_threshold,
            None,
            tab_wall,
            ratio_limit(held_env, e.success_threshold),
        ),
        "per_map": zero["per_map"],
        "per_style": zero["per_style"],
        "per_world": zero["per_world"],
    }


def adaptation(
    agent: SMDPDQN,
    run: DeepRunConfig,
    env: DeepNavEnv,
    per_map: list[dict[str, Any]],
    horizon: float,
) -> list[tuple[Curve, GreedyStats, Any]]:
    """Samples to the threshold per map of ``env`` into its row of ``per_map``
    (``tabular_samples_to_threshold``, ``deep_samples_to_threshold``): the tabular learner
    from scratch and the deep agent fine-tuned (0 where zero-shot already reaches it). On a
    map with a world the threshold is also 95% of the true optimum (a duration ratio at
    most ``1 / success_threshold``) and the tabular learner observes the doors it has seen
    (:func:`ugrl.deep.rollouts.train_tabular_world`). Returns the tabular runs."""
    e = run.evaluate
    tabular = []
    for index, (row, data) in enumerate(zip(per_map, env.maps, strict=True)):
        world = env.worlds[index] is not None
        limit = ratio_limit(env, e.success_threshold) if world else None
        train = train_tabular_world if world else train_tabular
        tabular.append(train(run, data.gmap, e.adapt_budget, run.seed, e.adapt_every))
        row["tabular_samples_to_threshold"] = tabular[-1][0].samples_to(e.success_threshold, limit)
        reached = row["success"] >= e.success_threshold and (
            limit is None or row["duration_ratio"] <= limit
        )
        row["deep_samples_to_threshold"] = (
            0
            if reached
            else adapt_deep(agent, run, data.gmap, horizon, limit).samples_to(
                e.success_threshold, limit
            )
        )
    return tabular


def _median_reached(values: list[int | None]) -> float | None:
    reached = [v for v in values if v is not None]
    return float(np.median(reached)) if len(reached) == len(values) and values else None


def leave_one_style_out(run: DeepRunConfig) -> dict[str, dict[str, Any]]:
    """For each style of ``maps.train_styled``: train on the other styles (same budget and
    seed), evaluate zero-shot on the held-out maps of the style left out."""
    styled, held = run.maps.train_styled, run.maps.held_out_styled
    if styled is None or held is None or len(styled.styles) < 2:
        raise ValueError(
            "evaluate.leave_one_style_out needs maps.train_styled with at least two styles "
            "and maps.held_out_styled"
        )
    rows: dict[str, dict[str, Any]] = {}
    for style in styled.styles:
        others = [s for s in styled.styles if s != style]
        maps_config = run.maps.model_copy(
            update={
                "train_styled": styled.model_copy(update={"styles": others}),
                "held_out_styled": held.model_copy(update={"styles": [style]}),
                "held_out": [],
                "held_out_generated": None,
            }
        )
        sub = run.model_copy(update={"maps": maps_config})
        train_maps = train_maps_of(sub)
        test_maps = held_out_maps(sub, train_maps)
        agent, _, _ = train_deep(sub, train_maps, make_env(sub, train_maps[:1], random_start=False))
        block = zero_shot(agent, make_env(sub, test_maps, random_start=False))
        rows[style] = {k: v for k, v in block.items() if k not in PER_ROWS}
    return rows


def evaluate_deep(config: DeepRunConfig, out: Path) -> dict[str, Any]:
    """Deep agent vs tabular learner, on the training maps and on the held-out maps, over
    ``evaluate.seeds`` (in parallel on ``evaluate.backend``); plus adaptation per held-out
    map, the one-command generalisation and, optionally, leave-one-style-out. Writes
    ``report.md``, ``learning_curves.png`` and ``metrics.json`` under ``out``."""
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    started_all = time.perf_counter()
    train_maps = train_maps_of(config)
    held_maps = held_out_maps(config, train_maps)
    seen_env = make_env(config, train_maps, random_start=False)
    held_env = make_env(config, held_maps, random_start=False) if held_maps else None
    horizon = horizon_of(config, seen_env, *([held_env] if held_env is not None else []))
    bounds = config.user_reward.bounds(horizon) if config.user_reward.bounded else None
    guarantee = None if bounds is None else bounds.guarantee(config.agent.gamma).value_fraction
    e = config.evaluate
    runs = run_parallel(run_seed, [(config, s) for s in e.seeds], e.backend, e.workers)
    curves: dict[str, list[Curve]] = {"deep": [], "tabular": [], "held_tabular": []}
    for record in runs:
        for key, data in record.pop("curves").items():
            curves[key].append(Curve(**data))
    out.mkdir(parents=True, exist_ok=True)
    threshold = e.success_threshold
    plot_learning_curves(plt, out / "learning_curves.png", config, curves, runs, threshold)
    metrics = {
        "budget": config.train.total_timesteps,
        "per_map_budget": max(config.train.total_timesteps // len(train_maps), 1),
        "adapt_budget": e.adapt_budget,
        "horizon": horizon,
        "guarantee": guarantee,
        "train_maps": [m.name for m in train_maps],
        "held_out_maps": [m.name for m in held_maps],
        "world": any(m.has_world for m in train_maps + held_maps),
        "runs": runs,
        "curves": {k: [vars(c) for c in v] for k, v in curves.items()},
        "wall_s": round(time.perf_counter() - started_all, 1),
    }
    write_json(out / "metrics.json", metrics)
    write_text(out / "report.md", render_report(config, metrics))
    return metrics


def acting_config(
    config: DeepRunConfig,
    maps: list[GridMap],
    max_via: int | None = None,
    max_edges: int | None = None,
) -> DeepRunConfig:
    """``config`` with env caps that hold every map of ``maps``, for a trained run to act on
    them: ``max_via`` and ``max_edges`` as given, else the run's own or, where a map has
    more, that map's via points and options (edges of the sparse graph). A given cap below a
    map's count is refused naming the map, its count and the cap."""
    e = config.env
    via = max_via if max_via is not None else max(e.max_via, *(len(m.via_points) for m in maps))

    def with_caps(max_via: int, max_edges: int | None) -> DeepRunConfig:
        env = e.model_copy(update={"max_via": max_via, "max_edges": max_edges})
        return config.model_copy(update={"env": env})

    if e.option_graph == "sparse" and max_edges is None:
        trained = e.max_edges if e.max_edges is not None else default_max_edges(e.max_via)
        # every option of a complete graph: no map is refused while its options are counted
        complete = max(2 * via * (via - 1), 1)
        counted = make_env(with_caps(via, complete), maps, random_start=False)
        max_edges = max(trained, *(d.n_edges for d in counted.maps))
    return with_caps(via, max_edges)


def checkpoint_zero_shot(
    run_folder: Path,
    maps: list[GridMap],
    adapt: bool = False,
    max_via: int | None = None,
    max_edges: int | None = None,
) -> dict[str, Any]:
    """Zero-shot metrics of the trained run ``run_folder`` on ``maps``: no sample, no
    optimiser step. The run's weights act through spaces sized for the maps
    (:func:`acting_config`; ``max_via``, ``max_edges``: given caps), so maps with more via
    points or options than it was trained with need no retraining. With ``adapt``, also
    samples to the threshold per map (:func:`adaptation`, the run's
    ``evaluate.adapt_budget``): the checkpoint fine-tuned, the tabular learner from scratch."""
    from ugrl.deep.checkpoint import load_checkpoint

    config = load_deep_config(run_folder / "config.yaml")
    set_torch_threads(config)
    acting = acting_config(config, maps, max_via, max_edges)
    env = make_env(acting, maps, random_start=False)
    agent = load_checkpoint(run_folder / "checkpoint", make_vec_env(acting, maps), acting=True)
    block = zero_shot(agent, env)
    per_map = block.pop("per_map")
    per_style = block.pop("per_style")
    per_world = block.pop("per_world")
    if adapt:
        adaptation(agent, acting, env, per_map, horizon_of(acting, env))
    return {
        "checkpoint": str(run_folder),
        "num_timesteps": agent.num_timesteps,
        "caps": {
            "trained": {"max_via": config.env.max_via, "max_edges": config.env.max_edges},
            "acting": {"max_via": env.max_via, "max_edges": acting.env.max_edges},
        },
        "zero_shot": block,
        "per_map": per_map,
        "per_style": per_style,
        "per_world": per_world,
    }


def evaluate_checkpoint(
    run_folder: Path,
    map_files: list[Path],
    out: Path,
    adapt: bool = False,
    max_via: int | None = None,
    max_edges: int | None = None,
) -> dict[str, Any]:
    """:func:`checkpoint_zero_shot` on the given map files; writes ``metrics.json``
    (``zero_shot``, ``per_map``, ``per_style``, ``per_world``, the caps) and ``report.md``."""
    if not map_files:
        raise ValueError("evaluate-deep --checkpoint needs at least one map (--maps FILE ...)")
    maps = [load_map(f) for f in map_files]
    metrics = checkpoint_zero_shot(run_folder, maps, adapt, max_via, max_edges)
    out.mkdir(parents=True, exist_ok=True)
    write_json(out / "metrics.json", metrics)
    write_text(out / "report.md", checkpoint_report(metrics))
    return metrics
