"""The medicine-retrieval task: robot physics, the head grasp, search/pickup options, the env."""

from __future__ import annotations

import json
import math
from pathlib import Path

import gymnasium as gym
import numpy as np
import pytest
from gymnasium.utils.env_checker import check_env

import envs  # noqa: F401  (registers the envs)
from algos.tabular import SMDPQLearner
from envs.maps import GridMap, bundled_map
from envs.retrieval import RetrievalEnv
from envs.retrieval_task import CARRY, FOUND, SEEK, build_task_model
from envs.robot import Robot
from envs.scene import Scene, cell_to_world
from ugrl.config import RunConfig
from ugrl.experiments.retrieval import (
    RetrievalExperiment,
    execute,
    learn_task_model,
    run_retrieval,
)


def small_map() -> GridMap:
    """12 x 16 cells: border walls and one inner wall at column 10, rows 2-9."""
    walls = np.zeros((12, 16), dtype=bool)
    walls[0, :] = walls[-1, :] = walls[:, 0] = walls[:, -1] = True
    walls[2:10, 10] = True
    return GridMap("small", walls, {"a": (5, 3), "b": (5, 13)}, "a", "b")


@pytest.fixture()
def robot() -> Robot:
    with Scene(small_map()) as scene:
        bot = Robot(scene)
        bot.place(cell_to_world((5, 4), 0.1), 0.0)  # facing +x, towards the inner wall
        yield bot


def test_task_model_masks_and_goal() -> None:
    model = build_task_model(bundled_map("default"))
    n = model.n_via
    obj, start = model.object_via, model.start
    assert model.mask.shape == (3 * n, 2 * n + 2)
    assert model.mask[model.state(obj, SEEK), model.search]
    assert not model.mask[model.state(obj, SEEK), model.pickup]
    assert model.mask[model.state(obj, FOUND), model.pickup]
    assert not model.mask[model.state(obj, CARRY), model.search]
    assert not model.mask[model.goal].any()  # (start, carry) is terminal
    # navigation options exist from the object's via point and from the start
    assert model.nav_mask[obj].any() and model.nav_mask[start].any()
    assert model.next_state[model.state(obj, SEEK), model.search] == model.state(obj, FOUND)
    other = next(v for v in range(n) if v not in (obj, start))
    assert model.next_state[model.state(other, SEEK), model.search] == model.state(other, SEEK)


def test_tabular_learner_solves_task_model() -> None:
    learner, model = learn_task_model(RunConfig(retrieval=RetrievalExperiment(train_episodes=200)))
    state, actions = model.state(model.start, SEEK), []
    for _ in range(30):
        action = learner.greedy(state)
        actions.append(model.action_name(action))
        state = int(model.next_state[state, action])
        if state == model.goal:
            break
    assert state == model.goal
    assert actions.count("search") == 1 and actions.count("pickup") == 1
    assert actions.index("search") < actions.index("pickup")


def test_robot_cannot_pass_through_a_wall(robot: Robot) -> None:
    face = 9.5 * 0.1  # the wall cell column 10 spans x in [0.95, 1.05]
    robot.drive(robot.cfg.speed, 0.0, 3 * 240)  # 3 s at full speed into the wall
    xy, _ = robot.pose()
    assert xy[0] + robot.cfg.body_half[0] <= face + 0.005
    assert xy[0] > 0.7  # it did drive up to the wall
    # a path straight through the wall is not followed through it either
    target = np.array(cell_to_world((5, 13), 0.1))
    ok = robot.follow_path(np.array([robot.pose()[0], target]), max_steps=4 * 240)
    assert not ok
    assert robot.pose()[0][0] + robot.cfg.body_half[0] <= face + 0.005


def test_pickup_fails_out_of_reach_and_off_centre(robot: Robot) -> None:
    scene = robot.scene
    xy, _ = robot.pose()
    basket = scene.add_basket(xy + np.array([robot.cfg.grasp_distance + 0.1, 0.0]))
    scene.step(30)
    ok, why = robot.try_attach(basket)
    assert not ok and "out of reach" in why and robot.constraint is None
    scene.place_basket(xy + np.array([robot.cfg.grasp_distance, 0.06]))
    scene.step(30)
    ok, why = robot.try_attach(basket)
    assert not ok and "not centred" in why and robot.constraint is None


def test_pickup_attaches_when_aligned(robot: Robot) -> None:
    scene = robot.scene
    xy, _ = robot.pose()
    basket = scene.add_basket(xy + np.array([robot.cfg.grasp_distance, 0.0]))
    scene.step(30)
    ok, _ = robot.try_attach(basket)
    assert ok
    robot.lift()
    assert scene.basket_pose()[0][2] > 0.15
    # it is carried along when the robot drives
    robot.drive(0.0, 1.5, 240)
    robot.drive(0.3, 0.0, 240)
    assert scene.basket_pose()[0][2] > 0.15


def _at_object(env: RetrievalEnv, seed: int) -> None:
    """Reset, then set the robot up at the object's via point in phase seek."""
    env.reset(seed=seed)
    assert env.robot is not None
    env.robot.place(env.via_xy(env.model.object_via), 0.0)
    env.robot.stop(24)
    env.state = env.model.state(env.model.object_via, SEEK)


def test_search_then_pickup_succeeds_after_alignment() -> None:
    env = RetrievalEnv(camera_size=128)
    try:
        _at_object(env, seed=3)
        assert env.robot is not None and env.scene is not None
        assert env.scene.basket_id is not None
        before, _, _, _ = env.robot.reach_check(env.scene.basket_id)
        assert not before  # from the via point the basket is out of reach
        _, _, _, _, info = env.step(env.model.search)
        assert info["success"] and info["phase"] == "found"
        assert any(d["found"] for d in info["detections"])
        assert env.sighting is not None
        assert np.linalg.norm(env.sighting[:2] - env.basket_xy) < 0.05
        _, _, _, _, info = env.step(env.model.pickup)
        assert info["success"], info["reason"]
        assert info["phase"] == "carry"
        assert env.scene.basket_pose()[0][2] > 0.15
    finally:
        env.close()


def test_failed_pickup_is_seen_by_the_learner() -> None:
    env = RetrievalEnv(camera_size=96)
    try:
        _at_object(env, seed=4)
        _, _, _, _, info = env.step(env.model.search)
        assert info["success"]
        assert env.scene is not None
        env.scene.place_basket(None)  # the basket is taken away after it was seen
        obs, reward, _, _, info = env.step(env.model.pickup)
        assert not info["success"] and info["reason"]
        assert info["phase"] == "seek" and reward == 0.0
        assert int(obs) == env.model.state(env.model.object_via, SEEK)
        assert env.robot is not None and env.robot.constraint is None
    finally:
        env.close()


def test_full_retrieval_run(tmp_path: Path) -> None:
    config = RunConfig(retrieval=RetrievalExperiment(train_episodes=200, camera_size=96))
    metrics = run_retrieval(config, tmp_path)
    assert metrics["success"], metrics["options"]
    assert [p["phase"] for p in metrics["phases"]] == ["to_basket", "search", "pickup", "return"]
    saved = json.loads((tmp_path / "metrics.json").read_text())
    for key in ("success", "phases", "detections", "path_world", "duration", "route"):
        assert key in saved
    assert saved["route"][0] == "start/seek" and saved["route"][-1] == "start/carry"
    assert (tmp_path / "strip.png").stat().st_size > 0
    frames = sorted((tmp_path / "frames").glob("*.png"))
    assert any("search" in f.name for f in frames) and any("pickup" in f.name for f in frames)


@pytest.mark.slow
def test_execute_other_seeds() -> None:
    config = RunConfig(retrieval=RetrievalExperiment(train_episodes=200))
    learner, _ = learn_task_model(config)
    env = RetrievalEnv()
    try:
        results = [execute(env, learner, seed)["success"] for seed in (5, 6, 7)]
    finally:
        env.close()
    assert sum(results) >= 2


def test_env_checker_physical_and_model() -> None:
    env = gym.make("ugrl/Retrieval-v0", camera_size=64, distractors=0)
    try:
        check_env(env.unwrapped, skip_render_check=True)
    finally:
        env.close()
    model_env = RetrievalEnv(physics=False, render_mode="rgb_array")
    check_env(model_env)
    _, info = model_env.reset(seed=0)
    assert info["action_mask"].dtype == bool
    frame = model_env.render()
    assert frame.ndim == 3 and frame.shape[2] == 3


def test_durations_are_positive_and_learnable() -> None:
    env = RetrievalEnv(physics=False)
    learner = SMDPQLearner(env.model.mask, gamma=0.99, alpha=1.0, epsilon=0.3, seed=0)
    state = int(env.reset(seed=0)[0])
    for _ in range(20):
        action = learner.act(state, env.action_masks())
        state_next, _, terminated, truncated, info = env.step(action)
        assert info["duration"] > 0
        state = int(state_next)
        if terminated or truncated:
            break
    assert math.isfinite(float(np.max(learner.q_task)))


def test_task_model_episodes_can_start_in_any_non_goal_state() -> None:
    env = RetrievalEnv(physics=False)
    model = env.model
    for state in range(model.n_states):
        assert model.state_index(model.state_name(state)) == state
    carried = model.state_name(model.state(model.object_via, CARRY))
    assert int(env.reset(seed=0, options={"state": carried})[0]) == model.state_index(carried)
    with pytest.raises(ValueError, match="is the goal"):
        env.reset(options={"state": model.state_name(model.goal)})
    with pytest.raises(ValueError, match="unknown state"):
        env.reset(options={"state": "via-005/lost"})
