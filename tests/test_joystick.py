"""Joystick commands: safe execution, logging, simulated joystick users and the guarantee."""

import numpy as np
import pytest

from algos.bias import BiasTable
from algos.bounds import UserRewardBounds
from algos.guided import run_episode
from algos.tabular import SMDPQLearner
from algos.user_reward import TabularUserReward
from envs.command_log import CommandLog, read_command_log
from envs.joystick_users import (
    NoisyJoystickUser,
    StraightLineJoystickUser,
    WallAverseJoystickUser,
    steer,
)
from envs.navigation import ViaPointNavEnv
from envs.smdp import masked_max
from envs.smdp_values import greedy_rollout, q_values, task_horizon, task_q_values
from envs.user_commands import CommandError, Joystick, command_from_dict, command_to_dict
from envs.users import Decision

GAMMA = 0.99


@pytest.fixture(scope="module")
def env() -> ViaPointNavEnv:
    return ViaPointNavEnv("astro", max_options=40, random_start=True)


class PushUser:
    """Pushes in one direction at every decision."""

    def __init__(self, d_row: float, d_col: float) -> None:
        self.push = Joystick(d_row, d_col, 1.0)

    def command(self, decision: Decision) -> Joystick:
        return self.push


def learner_for(env: ViaPointNavEnv, bias: BiasTable, seed: int = 0) -> SMDPQLearner:
    q_task = task_q_values(env.model, GAMMA)
    bounds = UserRewardBounds(0.5, 0.6, task_horizon(env.model, q_task, GAMMA))
    return SMDPQLearner(
        env.model.mask, GAMMA, 1.0, 0.3, TabularUserReward(bias, 1.0, bounds), seed=seed
    )


def test_joystick_round_trips_and_rejects_malformed(tmp_path) -> None:
    command = Joystick(-0.5, 2.0, 0.75)
    assert command_from_dict(command_to_dict(command)) == command
    assert Joystick.from_angle(np.pi / 2).d_row == pytest.approx(-1.0)  # north is -row
    for bad in (
        {"d_row": 0, "d_col": 0},
        {"d_row": "x", "d_col": 1},
        {"d_row": 1, "d_col": 0, "strength": 2},
    ):
        with pytest.raises(CommandError):
            command_from_dict({"kind": "joystick", **bad})


def test_a_push_into_the_wall_never_enters_it_and_the_refusal_is_logged(env, tmp_path) -> None:
    model = env.model
    bias = BiasTable(model.mask)
    log = CommandLog(tmp_path / "commands.jsonl")
    # From via-003, 2.2 cells below the partition's end: push straight up, and up-left.
    for episode, push in enumerate([(-1.0, 0.0), (-1.0, -1.0), (-1.0, -3.0)]):
        result = run_episode(
            env, learner_for(env, bias), PushUser(*push), bias, episode, log, start="via-003"
        )
        for path in result.paths:
            assert env.supervisor.check_path(path).ok
    records = read_command_log(tmp_path / "commands.jsonl")
    assert [r.command for r in records] == [r.command for r in log.records]
    refused = [r for r in records if not r.accepted]
    assert refused and all("refused" in r.reason and "clearance" in r.reason for r in refused)
    corrected = [r for r in records if r.accepted and "stopped after" in r.reason]
    assert corrected and all("clearance violated" in r.reason for r in corrected)


def test_steer_refuses_an_option_that_is_not_running(env) -> None:
    model = env.model
    state = model.state_index("start")
    steering = steer(
        model,
        env.supervisor,
        env.gmap.via_points,
        state,
        model.action_index("line", "via-005"),
        Joystick(0.0, 1.0),
    )
    assert steering.refused and steering.path is None


def test_executed_path_is_learned_as_the_closer_primitive(env) -> None:
    model = env.model
    state, target = model.state_index("via-003"), "via-004"
    harmonic = model.action_index("harmonic", target)
    line = model.paths[(state, model.action_index("line", target))]
    steering = steer(
        model, env.supervisor, env.gmap.via_points, state, harmonic, Joystick(*(line[-1] - line[0]))
    )
    assert not steering.refused and steering.path is not None
    assert model.action_name(steering.action) == "line->via-004"
    assert steering.distances["line->via-004"] < steering.distances["harmonic->via-004"]
    assert np.allclose(steering.path[0], env.gmap.via_points["via-003"])
    assert np.allclose(steering.path[-1], env.gmap.via_points[target])


@pytest.mark.parametrize("seed", [0])
def test_straight_line_user_teaches_line_and_the_task_is_still_reached(seed: int) -> None:
    env = ViaPointNavEnv("astro", max_options=40, random_start=True)
    env.reset(seed=seed)
    model = env.model
    bias = BiasTable(model.mask)
    learner = learner_for(env, bias, seed)
    user = StraightLineJoystickUser(tolerance=0.5)
    commands = sum(
        run_episode(env, learner, user, bias, episode).commands for episode in range(200)
    )
    assert commands > 0
    state = model.state_index("via-003")  # open pair: the harmonic path curves, the line applies
    line, harmonic = (
        model.action_index("line", "via-004"),
        model.action_index("harmonic", "via-004"),
    )
    assert bias.bias(state)[line] > bias.bias(state)[harmonic]
    assert learner.q_comp[state, line] > learner.q_comp[state, harmonic]
    # The guarantee holds for these commands: learned and exact composite policies reach the goal.
    q_task = task_q_values(model, GAMMA)
    assert learner.user_reward is not None
    reward = TabularUserReward(bias, 1.0, learner.user_reward.bounds).rewards(q_task)
    q_comp = q_values(model, GAMMA, model.task_reward(GAMMA) + reward)
    v_task = masked_max(q_task, model.mask)
    for start in range(model.n_states):
        if start == model.goal:
            continue
        assert greedy_rollout(model, learner.q_comp, start, GAMMA).reached_goal
        exact = greedy_rollout(model, q_comp, start, GAMMA)
        assert exact.reached_goal
        assert exact.task_value >= (1 - 0.5 / 0.6) * v_task[start] - 1e-12


def test_wall_averse_user_pushes_along_the_path_further_from_walls(env) -> None:
    model = env.model
    user = WallAverseJoystickUser(env.supervisor, margin=3.0)
    pushes = 0
    for state in range(model.n_states):
        for action in np.flatnonzero(model.mask[state]):
            decision = Decision(
                0, 0, model.state_names[state], model.action_name(int(action)), model, env.gmap
            )
            command = user.command(decision)
            if not isinstance(command, Joystick):
                continue
            pushes += 1
            steering = steer(
                model, env.supervisor, env.gmap.via_points, state, int(action), command
            )
            if not steering.refused:
                assert env.supervisor.check_path(steering.path).ok
    assert pushes > 0


def test_noisy_user_errs_at_its_stated_rate(env) -> None:
    model = env.model
    state = model.state_index("via-003")
    decision = Decision(0, 0, "via-003", "harmonic->via-004", model, env.gmap)
    noisy = NoisyJoystickUser(StraightLineJoystickUser(), error_rate=0.3, seed=1)
    clean = StraightLineJoystickUser().command(decision)
    pushes = [noisy.command(decision) for _ in range(1000)]
    wrong = sum(p != clean for p in pushes)
    assert noisy.errors == wrong
    assert abs(wrong / 1000 - 0.3) < 0.05
    assert model.mask[state].any()
