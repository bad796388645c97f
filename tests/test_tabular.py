import copy

import numpy as np
import pytest

from algos.bias import BiasTable
from algos.bounds import UserRewardBounds
from algos.tabular import SMDPQLearner
from algos.transition import Transition
from algos.user_reward import TabularUserReward
from envs.navigation import ViaPointNavEnv
from envs.smdp import masked_max
from envs.smdp_values import greedy_rollout, task_q_values
from envs.users import NoUser
from ugrl.config import RunConfig
from ugrl.experiments.common import build_setup


def test_update_uses_gamma_to_the_duration() -> None:
    mask = np.ones((3, 2), dtype=bool)
    learner = SMDPQLearner(mask, gamma=0.9, alpha=1.0, epsilon=0.0)
    learner.q_task = learner.q_comp = [[0.0, 0.0], [2.0, 5.0], [0.0, 0.0]]
    learner.update(Transition(0, 0, 0.0, 3.0, 1, np.array([True, True]), False))
    assert learner.q_task[0, 0] == pytest.approx(0.9**3 * 5.0)
    learner.update(Transition(0, 1, 1.0, 2.0, 2, np.array([False, False]), True))
    assert learner.q_task[0, 1] == pytest.approx(0.9**2 * 1.0)


def test_bootstrap_max_ignores_masked_options() -> None:
    mask = np.ones((2, 2), dtype=bool)
    learner = SMDPQLearner(mask, gamma=0.5, alpha=1.0, epsilon=0.0)
    learner.q_task = [[0.0, 0.0], [1.0, 100.0]]
    learner.update(Transition(0, 0, 0.0, 1.0, 1, np.array([True, False]), False))
    assert learner.q_task[0, 0] == pytest.approx(0.5)


def test_the_cached_state_values_are_the_masked_maxima() -> None:
    rng = np.random.default_rng(0)
    mask = rng.random((6, 5)) < 0.6
    mask[5] = False  # a terminal state: V = 0
    bias = BiasTable(mask)
    reward = TabularUserReward(bias, beta=1.0, bounds=UserRewardBounds(0.3, 0.6, 4))
    learner = SMDPQLearner(mask, gamma=0.9, alpha=0.7, epsilon=0.0, user_reward=reward)
    for _ in range(400):  # rewards of both signs and commands: maxima rise and fall
        s = int(rng.integers(5))
        a = int(rng.integers(5))  # inapplicable options too: they never count in V
        nxt = int(rng.integers(6))
        if mask[s, a] and rng.random() < 0.3:
            (bias.encourage if rng.random() < 0.5 else bias.discourage)(s, a)
        learner.update(Transition(s, a, float(rng.normal()), 1.0, nxt, mask[nxt], False))
        for table, values in zip(learner.planned_tables(), learner._values, strict=True):
            np.testing.assert_array_equal(values, masked_max(table, mask))
    with pytest.raises(ValueError, match="read-only"):
        learner.q_task[0, 0] = 1.0  # the tables change only through update and the setters
    learner.q_comp = np.full(mask.shape, -1.0)
    np.testing.assert_array_equal(learner._values[1], masked_max(learner.q_comp, mask))
    twin = copy.deepcopy(learner)
    twin.update(Transition(0, int(np.flatnonzero(mask[0])[0]), 5.0, 1.0, 5, mask[5], True))
    assert twin.q_comp.max() > learner.q_comp.max()  # the copy's views show its own tables


def test_masked_options_are_never_chosen() -> None:
    mask = np.array([[True, False, True, False]])
    learner = SMDPQLearner(mask, gamma=0.9, alpha=0.5, epsilon=1.0, seed=3)
    learner.q_comp = [[0.0, 9.0, 0.0, 9.0]]
    chosen = {learner.act(0) for _ in range(200)}
    learner.epsilon = 0.0
    chosen |= {learner.act(0) for _ in range(50)}
    assert chosen == {0, 2}


def test_composite_table_adds_the_clamped_user_reward() -> None:
    mask = np.ones((2, 2), dtype=bool)
    bias = BiasTable(mask)
    bias.encourage(0, 1)
    reward = TabularUserReward(bias, beta=10.0, bounds=UserRewardBounds(0.2, 0.5, 2))
    learner = SMDPQLearner(mask, gamma=0.9, alpha=1.0, epsilon=0.0, user_reward=reward)
    learner.q_task = [[1.0, 0.5], [0.0, 0.0]]
    used = learner.update(Transition(0, 1, 0.0, 1.0, 1, np.array([False, False]), True))
    assert used == pytest.approx(0.5 * (1.0 - 0.0))
    assert learner.q_comp[0, 1] == pytest.approx(learner.q_task[0, 1] + used)
    assert reward.clamp_rate == 1.0


def test_a_seeded_run_reproduces_its_tables_bit_for_bit(small_config: RunConfig) -> None:
    tables = []
    for _ in range(2):
        setup = build_setup(small_config)
        setup.train(NoUser(), range(60))
        tables.append((setup.learner.q_task.tobytes(), setup.learner.q_comp.tobytes()))
    assert tables[0] == tables[1]
    other = build_setup(small_config.model_copy(update={"seed": 1}))
    other.train(NoUser(), range(60))
    assert other.learner.q_task.tobytes() != tables[0][0]


def test_learned_task_values_approach_value_iteration(small_config: RunConfig) -> None:
    setup = build_setup(small_config)
    setup.train(NoUser(), range(400))
    exact = task_q_values(setup.model, small_config.learner.gamma)
    learned = greedy_rollout(setup.model, setup.learner.q_task, setup.model.start, 0.99)
    optimal = greedy_rollout(setup.model, exact, setup.model.start, 0.99)
    assert learned.reached_goal
    assert learned.task_value >= 0.97 * optimal.task_value


@pytest.mark.parametrize(
    ("gamma", "alpha", "epsilon"), [(1.0, 0.5, 0.1), (0.9, 0.0, 0.1), (0.9, 0.5, 1.5)]
)
def test_bad_hyperparameters_are_named(gamma: float, alpha: float, epsilon: float) -> None:
    with pytest.raises(ValueError, match=r"gamma|alpha|epsilon"):
        SMDPQLearner(np.ones((1, 1), dtype=bool), gamma, alpha, epsilon)


def test_value_iteration_matches_the_shortest_route(env: ViaPointNavEnv) -> None:
    q = task_q_values(env.model, 0.99)
    rollout = greedy_rollout(env.model, q, env.model.start, 0.99)
    shortest, state = 0.0, env.model.start
    for action in env.model.route(env.model.start, env.model.goal):
        shortest += env.model.duration[state, action]
        state = int(env.model.next_state[state, action])
    assert state == env.model.goal
    assert rollout.reached_goal
    assert rollout.duration == pytest.approx(shortest)
    assert rollout.task_value == pytest.approx(0.99**shortest)
