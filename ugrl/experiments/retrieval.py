"""Paper section 4.3: medicine retrieval in PyBullet (walk, search, pick up, bring back).

The retrieval SMDP (:class:`envs.retrieval.RetrievalEnv`) is learned by the configured
learner (``learner.kind``: the tabular SMDP Q-learner, or the deep options agent observing
the task through :class:`envs.deep_retrieval.DeepRetrievalEnv`) on its task model
(``physics=False``: the same states, options, masks and planned paths, with nominal search
and pickup times). Its greedy policy then drives the robot in the headless PyBullet scene,
where every option is executed physically and the learner keeps updating from what really
happened (a failed pickup sends the task back to ``seek``). Outputs: ``metrics.json``,
``frames/`` (head-camera images of search and pickup with the detector's box) and
``strip.png``.
"""

from __future__ import annotations

import time
from pathlib import Path
from typing import Any

import numpy as np

from algos.protocols import GuidedLearner
from algos.tabular import SMDPQLearner
from algos.transition import Transition
from envs.retrieval import RetrievalEnv
from envs.retrieval_task import CARRY, PHASES, TaskModel
from envs.scene import world_to_cell
from ugrl.config import RetrievalExperiment, RunConfig, map_from_config
from ugrl.experiments.common import plot_map, save_figure, write_json


def _spec(config: RunConfig) -> RetrievalExperiment:
    spec = getattr(config, "retrieval", None)
    return spec if isinstance(spec, RetrievalExperiment) else RetrievalExperiment()


def make_env(config: RunConfig, physics: bool, seed_frames: bool = False) -> RetrievalEnv:
    """The retrieval env of a run config (map, env and ``retrieval`` sections)."""
    spec = _spec(config)
    return RetrievalEnv(
        map_from_config(config.map),
        object_via=spec.object_via,
        physics=physics,
        clearance=config.env.clearance,
        option_range=config.env.option_range,
        speed=config.env.speed,
        goal_reward=config.env.goal_reward,
        max_options=spec.max_options,
        camera_size=spec.camera_size,
        basket_distance=spec.basket_distance,
        distractors=spec.distractors,
        record_frames=seed_frames,
        basket_size=spec.basket_size,
        camera_depth=spec.camera_depth,
        camera_white_balance=spec.camera_white_balance,
        sample_outcomes=spec.sample_outcomes,
    )


def task_learner(config: RunConfig, env: RetrievalEnv) -> GuidedLearner:
    """The configured learner (``learner.kind``) of the retrieval task on ``env``'s map: the
    tabular SMDP Q-learner over the task's states and options, or the deep options agent
    observing them through :class:`envs.deep_retrieval.DeepRetrievalEnv`."""
    learn = config.learner
    if learn.kind == "deep":
        from ugrl.deep.build_guided import build_retrieval_learner

        return build_retrieval_learner(config, env)
    return SMDPQLearner(
        env.model.mask,
        gamma=learn.gamma,
        alpha=learn.alpha,
        epsilon=learn.epsilon,
        seed=config.seed,
        planning=learn.planning,
    )


def train_episodes(config: RunConfig) -> int:
    """Episodes on the task model: ``retrieval.train_episodes``, or ``retrieval.deep_episodes``
    for the deep agent (each of its updates is a gradient step, not a table write)."""
    spec = _spec(config)
    return spec.deep_episodes if config.learner.kind == "deep" else spec.train_episodes


def learn_task_model(config: RunConfig) -> tuple[GuidedLearner, TaskModel]:
    """The configured learner trained on the task model (no physics): the same loop, act
    then learn from each executed option, for both learner kinds (the deep agent's episodes
    from random task states with ``retrieval.deep_exploring_starts``)."""
    env = make_env(config, physics=False)
    learner = task_learner(config, env)
    env.reset(seed=config.seed)
    model = env.model
    starts = [model.state_name(s) for s in range(model.n_states) if s != model.goal]
    exploring = config.learner.kind == "deep" and _spec(config).deep_exploring_starts
    for _ in range(train_episodes(config)):
        start = starts[int(env.np_random.integers(len(starts)))] if exploring else None
        state = int(env.reset(options={"state": start})[0])
        done = False
        while not done:
            action = learner.act(state, env.action_masks())
            nxt, reward, terminated, truncated, info = env.step(action)
            learner.update(
                Transition(
                    state,
                    action,
                    reward,
                    info["duration"],
                    int(nxt),
                    info["action_mask"],
                    terminated,
                )
            )
            state, done = int(nxt), terminated or truncated
    return learner, env.model


def _phase_label(model: TaskModel, state: int, action: int) -> str:
    _, phase = model.split(state)
    if action == model.search:
        return "search"
    if action == model.pickup:
        return "pickup"
    return "return" if phase == CARRY else "to_basket"


def execute(
    env: RetrievalEnv, learner: GuidedLearner, seed: int, alpha: float = 0.2
) -> dict[str, Any]:
    """One greedy episode in PyBullet; the learner updates from the real outcomes (a failed
    pickup is a transition back to ``seek``). The tabular learner does so at ``alpha``; the
    deep agent adds them to its replay buffer and keeps training at its own learning rate."""
    model = env.model
    if isinstance(learner, SMDPQLearner):
        learner.alpha = alpha
    state = int(env.reset(seed=seed)[0])
    options: list[dict[str, Any]] = []
    detections: list[dict[str, Any]] = []
    total, done, terminated = 0.0, False, False
    wall = time.perf_counter()
    sim_steps = 0
    while not done:
        mask = env.action_masks()
        action = learner.act(state, mask, explore=False)
        nxt, reward, terminated, truncated, info = env.step(action)
        learner.update(
            Transition(
                state, action, reward, info["duration"], int(nxt), info["action_mask"], terminated
            )
        )
        sim_steps += int(info.get("sim_steps", 0))
        total += info["duration"]
        options.append(
            {
                "phase": _phase_label(model, state, action),
                "option": info["option"],
                "from": model.state_name(state),
                "to": model.state_name(int(nxt)),
                "success": bool(info["success"]),
                "reason": info["reason"],
                "duration": float(info["duration"]),
            }
        )
        detections += [{**d, "option": len(options) - 1} for d in info.get("detections", [])]
        state, done = int(nxt), terminated or truncated
    wall = time.perf_counter() - wall
    phases: list[dict[str, Any]] = []
    for item in options:
        if phases and phases[-1]["phase"] == item["phase"]:
            ph = phases[-1]
            ph["options"].append(item["option"])
            ph["duration"] += item["duration"]
            ph["success"] = item["success"]
        else:
            phases.append(
                {
                    "phase": item["phase"],
                    "options": [item["option"]],
                    "duration": item["duration"],
                    "success": item["success"],
                }
            )
    path = [xy for trace in env.traces for xy in trace.trajectory]
    basket, _ = env.scene.basket_pose() if env.scene is not None else (np.zeros(3), 0.0)
    sighting_error = (
        float(np.linalg.norm(env.sighting[:2] - env.basket_xy))
        if env.sighting is not None
        else None
    )
    return {
        "success": bool(terminated),
        "duration": total,
        "options": options,
        "phases": phases,
        "detections": detections,
        "path_world": [[round(x, 4), round(y, 4)] for x, y in path],
        "route": [o["from"] for o in options] + ([options[-1]["to"]] if options else []),
        "basket_start_xy": [float(v) for v in env.basket_xy],
        "basket_final_height": float(basket[2]),
        "sighting_error_m": sighting_error,
        "sim_steps": sim_steps,
        "wall_s": wall,
        "sim_steps_per_s": sim_steps / wall if wall > 0 else 0.0,
    }


def run_retrieval(config: RunConfig, out: Path) -> dict[str, Any]:
    """Learn the task SMDP, execute it physically; write metrics, frames and the strip."""
    spec = _spec(config)
    learner, _model = learn_task_model(config)
    env = make_env(config, physics=True, seed_frames=True)
    try:
        for episode in range(spec.physical_episodes):
            result = execute(env, learner, config.seed + episode, spec.physical_alpha)
        frames = list(env.frames)
        metrics: dict[str, Any] = {
            "experiment": "retrieval",
            "learner": config.learner.kind,
            "seed": config.seed,
            "object_via": spec.object_via,
            "train_episodes": train_episodes(config),
            **result,
            "frames": [],
        }
        frame_dir = out / "frames"
        frame_dir.mkdir(parents=True, exist_ok=True)
        import cv2

        for i, (label, image) in enumerate(frames):
            name = f"{i:03d}_{label}.png"
            cv2.imwrite(str(frame_dir / name), cv2.cvtColor(image, cv2.COLOR_RGB2BGR))
            metrics["frames"].append(f"frames/{name}")
        _strip(env, frames, result, out / "strip.png", spec.strip_frames)
        metrics["strip"] = "strip.png"
    finally:
        env.close()
    write_json(out / "metrics.json", metrics)
    return metrics


def _strip(
    env: RetrievalEnv,
    frames: list[tuple[str, np.ndarray]],
    result: dict[str, Any],
    path: Path,
    n_frames: int,
) -> None:
    """Top view with the driven path, then head-camera frames of search and pickup."""
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    found = [i for i, (label, _) in enumerate(frames) if label.startswith("search")]
    pick = [i for i, (label, _) in enumerate(frames) if label.startswith("pickup")]
    chosen = (
        found[-2:] + [pick[round(k)] for k in np.linspace(0, len(pick) - 1, max(1, n_frames - 2))]
        if pick
        else found[-n_frames:]
    )
    figure, axes = plt.subplots(1, 1 + len(chosen), figsize=(3.0 * (1 + len(chosen)), 3.2))
    axes = np.atleast_1d(axes)
    cs = env.cell_size
    cells = (
        np.array([world_to_cell(xy, cs) for xy in result["path_world"]])
        if result["path_world"]
        else np.zeros((0, 2))
    )
    plot_map(axes[0], env.gmap, [("driven", cells)], "success" if result["success"] else "failed")
    b = world_to_cell(result["basket_start_xy"], cs)
    axes[0].plot(b[1], b[0], "s", color="hotpink", markersize=6)
    for ax, i in zip(axes[1:], chosen, strict=True):
        label, image = frames[i]
        ax.imshow(image)
        ax.set_title(label, fontsize=8)
        ax.set_xticks([])
        ax.set_yticks([])
    save_figure(figure, path)
    plt.close(figure)


def success_rate(config: RunConfig, seeds: list[int]) -> dict[str, Any]:
    """The retrieval run over ``seeds`` (each: its own basket pose and learning seed)."""
    runs = []
    for seed in seeds:
        cfg = config.model_copy(update={"seed": seed})
        learner, _ = learn_task_model(cfg)
        env = make_env(cfg, physics=True)
        try:
            result = execute(env, learner, seed, _spec(cfg).physical_alpha)
        finally:
            env.close()
        runs.append(
            {
                "seed": seed,
                "success": result["success"],
                "duration": result["duration"],
                "options": len(result["options"]),
                "pickup_attempts": sum(o["option"] == "pickup" for o in result["options"]),
                "failures": [o["reason"] for o in result["options"] if not o["success"]],
                "sighting_error_m": result["sighting_error_m"],
                "sim_steps": result["sim_steps"],
                "wall_s": result["wall_s"],
            }
        )
    ok = [r for r in runs if r["success"]]
    steps = sum(r["sim_steps"] for r in runs)
    wall = sum(r["wall_s"] for r in runs)
    return {
        "learner": config.learner.kind,
        "seeds": seeds,
        "success_rate": len(ok) / len(runs),
        "mean_duration_success": float(np.mean([r["duration"] for r in ok])) if ok else None,
        "mean_duration": float(np.mean([r["duration"] for r in runs])),
        "sim_steps_per_s": steps / wall if wall > 0 else 0.0,
        "runs": runs,
        "phases": list(PHASES),
    }
