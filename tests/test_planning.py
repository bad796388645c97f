"""Planning over the learned option model: the model, the sweep, the learners that use it."""

from __future__ import annotations

import numpy as np
import pytest

from algos.bias import BiasTable
from algos.bounds import UserRewardBounds
from algos.planning import LearnedOptionModel, PrioritizedSweeping
from algos.tabular import SMDPQLearner
from algos.transition import Transition
from algos.user_reward import TabularUserReward
from envs.smdp import OptionModel
from envs.smdp_values import task_q_values
from envs.users import NoUser
from tests.conftest import config_path
from tests.strategies import make_model
from ugrl.config import RunConfig
from ugrl.experiments.common import build_setup


def _step(model: OptionModel, s: int, a: int) -> Transition:
    nxt = int(model.next_state[s, a])
    goal = nxt == model.goal
    return Transition(s, a, float(goal), float(model.duration[s, a]), nxt, model.mask[nxt], goal)


def _chain(n: int = 6) -> OptionModel:
    """A corridor 0 -> 1 -> ... -> n-1 (goal), each option one step forward or back."""
    mask = np.zeros((n, 2 * n), dtype=bool)
    for s in range(n - 1):
        mask[s, s + 1] = True
        if s:
            mask[s, s - 1] = True
    return make_model(mask, np.full((n, 2 * n), 2.0), goal=n - 1)


def test_learned_model_counts_outcomes_and_weighs_predecessors() -> None:
    model = LearnedOptionModel(3, 2, gamma=0.9)
    mask = np.array([True, True])
    for nxt, tau in [(1, 1.0), (1, 1.0), (2, 2.0)]:
        model.observe(Transition(0, 1, 0.0, tau, nxt, mask, False))
    outcomes = model.outcomes(0, 1)
    assert [p for p, _ in outcomes] == pytest.approx([2 / 3, 1 / 3])
    assert model.stochastic(0, 1) and not model.stochastic(0, 0)
    assert model.predecessors(1)[(0, 1)] == pytest.approx(2 / 3 * 0.9)
    assert model.predecessors(2)[(0, 1)] == pytest.approx(1 / 3 * 0.9**2)
    rng = np.random.default_rng(0)
    drawn = [model.sample(0, 1, rng).next_state for _ in range(3000)]
    assert np.mean(np.array(drawn) == 1) == pytest.approx(2 / 3, abs=0.03)


def test_one_outcome_draws_no_randomness() -> None:
    model = LearnedOptionModel(2, 2, gamma=0.9)
    model.observe(Transition(0, 1, 1.0, 1.0, 1, np.array([False, False]), True))
    rng = np.random.default_rng(0)
    state = rng.bit_generator.state
    model.sample(0, 1, rng)
    assert rng.bit_generator.state == state


def test_one_walk_to_the_goal_values_every_state_it_passed() -> None:
    """Planning carries the goal reward back along the whole walk within the episode; the
    one-step learner moves it back by one option."""
    model = _chain()
    plain = SMDPQLearner(model.mask, gamma=0.9, alpha=1.0, epsilon=0.0)
    planned = SMDPQLearner(model.mask, gamma=0.9, alpha=1.0, epsilon=0.0, planning=50)
    for learner in (plain, planned):
        for s in range(model.n_states - 1):
            learner.update(_step(model, s, s + 1))
    assert plain.q_task[0, 1] == 0.0
    assert planned.q_task[0, 1] == pytest.approx(0.9 ** (2.0 * (model.n_states - 1)))
    assert planned.planner is not None and planned.planner.backups > 0
    assert planned.updates == plain.updates  # planned backups are not experience


def test_planning_converges_to_value_iteration_on_the_experienced_model() -> None:
    rng = np.random.default_rng(3)
    n = 7
    model = make_model(rng.random((n, 2 * n)) < 0.5, rng.uniform(1, 20, (n, 2 * n)), goal=n - 1)
    learner = SMDPQLearner(model.mask, gamma=0.95, alpha=0.5, epsilon=0.0, planning=400)
    for s, a in zip(*np.nonzero(model.mask), strict=True):
        learner.update(_step(model, int(s), int(a)))
    assert learner.planner is not None
    while learner.planner.sweep():
        pass
    exact = task_q_values(model, 0.95)
    np.testing.assert_allclose(learner.q_task[model.mask], exact[model.mask], atol=1e-6)
    np.testing.assert_allclose(learner.q_comp[model.mask], exact[model.mask], atol=1e-6)


def test_a_command_reaches_the_composite_table_within_the_same_step() -> None:
    """A commanded option's clamped user reward is backed up into Q_C of every predecessor."""
    model = _chain()
    bias = BiasTable(model.mask)
    reward = TabularUserReward(bias, beta=1.0, bounds=UserRewardBounds(0.5, 0.6, 5))
    learner = SMDPQLearner(
        model.mask, gamma=0.9, alpha=1.0, epsilon=0.0, user_reward=reward, planning=100
    )
    for s in range(model.n_states - 1):
        learner.update(_step(model, s, s + 1))
    for s in range(1, model.n_states - 1):
        learner.update(_step(model, s, s - 1))  # every backward option experienced
    before = learner.q_comp[0, 1]
    bias.encourage(3, 2)  # the user commands the step back from 3 to 2
    learner.update(_step(model, 3, 2))
    r_user = reward.rewards(learner.q_task)
    assert r_user[3, 2] > 0 > r_user[3, 4]
    # Q_C(3, 3->4) was backed up with the clamped reward of the command, without executing it
    assert learner.q_comp[3, 4] == pytest.approx(learner.q_task[3, 4] + r_user[3, 4])
    assert learner.q_comp[0, 1] != before  # and the change reached three options upstream
    exact = task_q_values(model, 0.9)
    np.testing.assert_allclose(learner.q_task[model.mask], exact[model.mask], atol=1e-9)


def test_exploration_tries_untried_options_but_not_where_the_user_commanded() -> None:
    mask = np.array([[True, True, True], [False, False, False]])
    learner = SMDPQLearner(mask, gamma=0.9, alpha=1.0, epsilon=0.0, planning=5)
    learner.update(Transition(0, 0, 1.0, 1.0, 1, mask[1], True))
    assert learner.act(0) in (1, 2)  # the tried option is worth more, the untried go first
    assert learner.greedy(0) == 0  # the greedy policy holds only what was experienced
    bias = BiasTable(mask)
    commanded = SMDPQLearner(
        mask,
        gamma=0.9,
        alpha=1.0,
        epsilon=0.0,
        user_reward=TabularUserReward(bias, 1.0, None),
        planning=5,
    )
    bias.encourage(0, 0)
    commanded.update(Transition(0, 0, 1.0, 1.0, 1, mask[1], True))
    assert {commanded.act(0) for _ in range(20)} == {0}


def test_exploration_heads_for_the_nearest_untried_option_through_the_model() -> None:
    """Every option of state 0 is tried, and 0 -> 1 -> goal is the best known route; but 2
    has an untried option, so the exploring choice at 0 goes to 2 (optimism carried through
    the learned model), tries it there, and is the learner's own once nothing is left."""
    mask = np.zeros((4, 4), dtype=bool)  # option k drives to state k; 3 is the goal
    mask[0, [1, 2]] = mask[1, 3] = mask[2, [0, 3]] = True
    learner = SMDPQLearner(mask, gamma=0.9, alpha=1.0, epsilon=0.0, planning=20)
    for s, k in ((0, 1), (1, 3), (0, 2), (2, 0)):
        learner.update(Transition(s, k, float(k == 3), 1.0, k, mask[k], k == 3))
    assert learner.greedy(0) == 1  # what was experienced
    assert learner.act(0) == 2 and learner.act(2) == 3  # the way to the untried option
    learner.update(Transition(2, 3, 1.0, 1.0, 3, mask[3], True))
    assert {learner.act(0) for _ in range(20)} == {1, 2}  # a tie: both routes are 2 options
    assert learner.act(2) == 3


def test_planning_zero_is_the_one_step_learner(small_config: RunConfig) -> None:
    setup = build_setup(small_config)
    assert small_config.learner.planning == 0 and setup.learner.planner is None
    with pytest.raises(ValueError, match="planning"):
        setup.learner.enable_planning(-1)
    with pytest.raises(ValueError, match="budget"):
        PrioritizedSweeping(setup.learner, budget=0)


def test_a_seeded_planning_run_reproduces_its_tables(small_config: RunConfig) -> None:
    config = small_config.model_copy(
        update={"learner": small_config.learner.model_copy(update={"planning": 20})}
    )
    digests = []
    for _ in range(2):
        setup = build_setup(config)
        setup.train(NoUser(), range(30))
        digests.append(setup.learner.q_task.tobytes() + setup.learner.q_comp.tobytes())
    assert digests[0] == digests[1]


def test_planning_finds_the_task_optimal_route_in_few_episodes(small_config: RunConfig) -> None:
    from ugrl.experiments.convergence import episodes_to_converge

    config = small_config.model_copy(
        update={"learner": small_config.learner.model_copy(update={"planning": 30})}
    )
    episodes = episodes_to_converge(build_setup(config), NoUser(), 60, "optimal")
    assert episodes is not None and episodes <= 30


def test_peers_plan_through_their_own_update() -> None:
    from algos.peers import LookAheadAdviceLearner, plain_q_learner

    model = _chain()
    for make in (
        lambda: plain_q_learner(model.mask, gamma=0.9, alpha=1.0, epsilon=0.0),
        lambda: LookAheadAdviceLearner(
            model.mask, BiasTable(model.mask), gamma=0.9, alpha=1.0, epsilon=0.0
        ),
    ):
        learner = make()
        learner.enable_planning(50)
        for s in range(model.n_states - 1):
            learner.update(_step(model, s, s + 1))
        values = learner.planned_tables()[0]
        assert values[0, 1] == pytest.approx(0.9 ** (2.0 * (model.n_states - 1)))


def test_advise_plans_a_found_route_back_and_counts_only_real_transitions() -> None:
    """Advise+ps: a walk that finds a shorter route to the goal makes it the greedy choice at
    the start within the walk (one-step Advise keeps the long route), and its posterior
    counts (``lam``, ``alpha``) are those of the real transitions alone."""
    from algos.peers import AdviseLearner

    n = 5  # 0 -> goal 4 directly (40 time units) or along 0 -> 1 -> 2 -> 3 -> 4 (2 each)
    mask = np.zeros((n, 2 * n), dtype=bool)
    mask[0, 4] = mask[0, 1] = mask[1, 2] = mask[2, 3] = mask[3, 4] = True
    durations = np.full(mask.shape, 2.0)
    durations[0, 4] = 40.0
    model = make_model(mask, durations, goal=n - 1)
    learners = []
    for planning in (0, 50):
        learner = AdviseLearner(model.mask, BiasTable(model.mask), gamma=0.9, alpha=1.0)
        learner.enable_planning(planning)
        for s, a in [(0, 4), (0, 1), (1, 2), (2, 3), (3, 4)]:  # the long route, then the new
            learner.update(_step(model, s, a))
        learners.append(learner)
    plain, planned = learners
    assert plain.greedy(0) == 4 and planned.greedy(0) == 1
    # each option has one real return, weighed as much as the prior mean 0: the planned
    # fixed point halves the successor's discounted value at every step back
    half = 0.9**2 / 2
    assert planned.q[0, 1] == pytest.approx(half**4) and plain.q[0, 1] == 0.0
    assert planned.q[0, 4] == plain.q[0, 4] == pytest.approx(0.9**40 / 2)
    for counts in ("lam", "alpha"):
        np.testing.assert_array_equal(getattr(planned.bql, counts), getattr(plain.bql, counts))
    assert planned.bql.lam[model.mask].sum() == 5 * 2.0  # prior 1 + one real return each
    assert planned.planner is not None and planned.planner.backups > 0
    assert planned.updates == plain.updates == 5


def test_a_seeded_advise_planning_run_reproduces_its_posterior() -> None:
    from algos.peers import AdviseLearner
    from ugrl.evaluation.runs import run_traced
    from ugrl.evaluation.schema import load_eval_config

    config = load_eval_config(config_path("eval_peers.yaml"))
    small = config.model_copy(update={"episodes": 20, "command_episodes": 8})
    records, tables = [], []
    for _ in range(2):
        record, learner, _ = run_traced(small, 0, "advise+ps", "helpful", seed=3)
        assert isinstance(learner, AdviseLearner) and learner.planner is not None
        assert learner.planner.backups > 0
        records.append(record["episodes_to_criterion"])
        bql = learner.bql
        tables.append(b"".join(t.tobytes() for t in (bql.mean, bql.lam, bql.alpha, bql.beta)))
    assert tables[0] == tables[1] and records[0] == records[1]


def test_the_bias_row_is_kept_derived() -> None:
    mask = np.array([[True, True, False, True], [False, True, True, False]])
    bias = BiasTable(mask)
    bias.encourage(0, 1)
    bias.encourage(0, 1)
    bias.discourage(1, 2)
    counts = np.where(mask, bias.counts, 0)
    n = mask.sum(axis=1, keepdims=True)
    expected = np.where(mask, counts - counts.sum(axis=1, keepdims=True) / n, 0.0)
    np.testing.assert_array_equal(bias.bias(), expected)
    assert bias.value(0, 1) == expected[0, 1]
    with pytest.raises(ValueError):
        bias.counts[0, 0] = 5  # read-only: the derived row would go stale
    revision = bias.revision(0)
    bias.encourage(0, 3)
    assert bias.revision(0) != revision


def test_the_evaluation_runs_each_method_with_and_without_planning() -> None:
    from ugrl.evaluation.runs import run_one
    from ugrl.evaluation.schema import EvalConfig, load_eval_config, split_method

    config = load_eval_config(config_path("eval_peers.yaml"))
    assert set(config.planned_methods) == set(config.methods) and config.learner.planning > 0
    assert split_method("advise+ps") == ("advise", True)
    small = config.model_copy(update={"episodes": 12, "command_episodes": 6})
    planned = run_one(small, 0, "ours+ps", "helpful", seed=0)
    plain = run_one(small, 0, "ours", "helpful", seed=0)
    assert (
        "prioritised sweeping" in planned["title"]
        and plain["title"] == "ours (bounded bias reward)"
    )
    assert planned["episodes_to_criterion"] is not None
    assert planned["episodes_to_criterion"] <= (plain["episodes_to_criterion"] or 13)
    with pytest.raises(ValueError, match="planning"):
        EvalConfig(planned_methods=["ours"])
