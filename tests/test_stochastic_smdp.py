"""Stochastic option models: outcomes, exact values, ``W``, ``H_w`` and the checked horizon."""

import numpy as np
import pytest
from hypothesis import given, settings

from envs.random_smdp import random_model
from envs.smdp import OptionModel, Outcomes, model_from_options
from envs.smdp_values import (
    HorizonError,
    greedy_policy,
    policy_values,
    q_values,
    resolve_horizon,
    task_horizon,
    task_q_values,
    w_values,
    weighted_horizon,
)
from tests.strategies import option_models

GAMMA = 0.99


def retry_model(loop: float = 0.9, attempt: float = 0.1, safe: float = 70.0) -> OptionModel:
    """``theory.md`` 4a's counterexample: a short retry beside a long safe option."""
    return model_from_options(
        ["start", "other", "goal"],
        "goal",
        [
            ("start", "retry", [("start", loop, attempt), ("goal", 1 - loop, attempt)]),
            ("start", "safe", [("goal", 1.0, safe)]),
            ("other", "go", [("start", 1.0, 1.0)]),
        ],
    )


def dense_transition_matrix(model: OptionModel, policy: np.ndarray, gamma: float) -> np.ndarray:
    """``P[s, s'] = E[gamma ** tau; s' | s, policy(s)]`` in absolute units, built densely here
    as an independent check of the sparse scaled solves."""
    out = model.outcome_table
    matrix = np.zeros((model.n_states, model.n_states))
    for s in range(model.n_states):
        if s == model.goal or not model.mask[s].any():
            continue
        for p, nxt, tau in zip(
            out.prob[s, policy[s]],
            out.next_state[s, policy[s]],
            out.duration[s, policy[s]],
            strict=True,
        ):
            if p > 0 and nxt != model.goal:
                matrix[s, nxt] += p * gamma**tau
    return matrix


def test_deterministic_model_is_the_one_outcome_case() -> None:
    model = random_model(np.random.default_rng(3), 6)
    table = model.outcome_table
    assert model.deterministic and table.k == 1
    np.testing.assert_array_equal(table.prob[..., 0], model.mask.astype(float))
    np.testing.assert_array_equal(table.next_state[..., 0], model.next_state)
    # the old deterministic formula of value iteration
    q = task_q_values(model, GAMMA)
    v = np.where(model.mask, q, -np.inf).max(axis=1)
    v = np.where(model.mask.any(axis=1), v, 0.0)
    v[model.goal] = 0.0
    nxt = np.where(model.mask, model.next_state, 0)
    expected = np.where(model.mask, model.task_reward(GAMMA) + GAMMA**model.duration * v[nxt], 0)
    np.testing.assert_allclose(q, expected, atol=1e-11)


def test_sampling_a_deterministic_model_draws_nothing() -> None:
    model = random_model(np.random.default_rng(3), 6)
    rng = np.random.default_rng(0)
    s, a = map(int, np.argwhere(model.mask)[0])
    assert model.sample(s, a, rng) == (int(model.next_state[s, a]), float(model.duration[s, a]))
    assert rng.random() == np.random.default_rng(0).random()


def test_sampled_outcomes_follow_their_probabilities() -> None:
    model = retry_model()
    rng = np.random.default_rng(1)
    retry = model.action_labels.index("retry")
    draws = [model.sample(0, retry, rng)[0] for _ in range(20_000)]
    assert np.mean(np.array(draws) == 0) == pytest.approx(0.9, abs=0.01)


def test_retry_values_match_closed_forms() -> None:
    model = retry_model()
    q = task_q_values(model, GAMMA)
    g = GAMMA**0.1
    v_retry = 0.1 * g / (1 - 0.9 * g)
    assert q[0, model.action_labels.index("retry")] == pytest.approx(v_retry, rel=1e-12)
    assert q[0, model.action_labels.index("safe")] == pytest.approx(GAMMA**70, rel=1e-12)
    w = w_values(model, GAMMA)
    # W = V / (1 - 0.9 g): on average 1 / (1 - 0.9 g) decisions, value-weighted
    assert w[0] == pytest.approx(v_retry / (1 - 0.9 * g), rel=1e-10)
    assert w[1] == pytest.approx(GAMMA * v_retry + GAMMA * w[0], rel=1e-10)
    assert weighted_horizon(model, GAMMA) == pytest.approx(w[1] / (GAMMA * v_retry), rel=1e-10)
    # the old H: the nominal (most likely) path from start loops, so it counts nothing useful
    assert task_horizon(model, q, GAMMA) < weighted_horizon(model, GAMMA)


@settings(max_examples=60, deadline=None)
@given(model=option_models())
def test_weighted_horizon_is_the_longest_optimal_path_when_deterministic(
    model: OptionModel,
) -> None:
    q = task_q_values(model, GAMMA)
    assert weighted_horizon(model, GAMMA) == task_horizon(model, q, GAMMA)


def test_w_solves_its_linear_bellman_equation() -> None:
    """``W = V_T + P_pi W`` along the task-optimal policy, checked by one linear solve."""
    for seed in range(10):
        model = random_model(np.random.default_rng(seed), 6, retry_fraction=0.6)
        q = task_q_values(model, GAMMA)
        policy = greedy_policy(model, q)
        v = policy_values(model, policy, GAMMA, model.task_reward(GAMMA))
        matrix = dense_transition_matrix(model, policy, GAMMA)
        w = np.linalg.solve(np.eye(model.n_states) - matrix, v)
        np.testing.assert_allclose(w_values(model, GAMMA), w, rtol=1e-9, atol=1e-12)


def test_policy_values_of_the_optimal_policy_are_the_optimal_values() -> None:
    for seed in range(10):
        model = random_model(np.random.default_rng(seed), 7, retry_fraction=0.5)
        q = task_q_values(model, GAMMA)
        v = policy_values(model, greedy_policy(model, q), GAMMA, model.task_reward(GAMMA))
        best = np.where(model.mask.any(axis=1), np.where(model.mask, q, -np.inf).max(axis=1), 0)
        np.testing.assert_allclose(v, best, atol=1e-10)


def test_w_matches_monte_carlo_on_the_retry_example() -> None:
    """``W(s) = E[gamma**T N]`` by simulation of the task-optimal policy (seeded)."""
    model = retry_model(loop=0.7, attempt=0.5)
    q = task_q_values(model, GAMMA)
    policy = greedy_policy(model, q)
    rng = np.random.default_rng(0)
    total = 0.0
    runs = 20_000
    for _ in range(runs):
        state, time, decisions = 0, 0.0, 0
        while state != model.goal:
            state, tau = model.sample(state, int(policy[state]), rng)
            time += tau
            decisions += 1
        total += GAMMA**time * decisions
    assert total / runs == pytest.approx(w_values(model, GAMMA)[0], rel=0.02)


@pytest.mark.parametrize(
    ("options", "message"),
    [
        ([("a", "x", [("goal", 0.5, 1.0)])], "sum to 0.5"),
        ([("a", "x", [("goal", 1.0, 0.0)])], "duration"),
        ([("a", "x", [("nowhere", 1.0, 1.0)])], "nowhere"),
        ([("goal", "x", [("a", 1.0, 1.0)])], "terminal"),
        ([("a", "x", [("goal", 1.0, 1.0)]), ("a", "x", [("goal", 1.0, 2.0)])], "twice"),
    ],
)
def test_bad_models_are_named(options: list, message: str) -> None:
    with pytest.raises(ValueError, match=message):
        model_from_options(["a", "goal"], "goal", options)


def test_outcome_shapes_are_checked() -> None:
    model = random_model(np.random.default_rng(0), 4)
    bad = Outcomes(np.ones((4, 8, 1)), np.zeros((4, 8, 2), dtype=np.int64), np.ones((4, 8, 1)))
    with pytest.raises(ValueError, match="shape"):
        OptionModel(
            model.state_names,
            model.mask,
            model.next_state,
            model.duration,
            0,
            model.goal,
            1.0,
            outcomes=bad,
        )


def test_resolve_horizon_auto_and_fixed() -> None:
    model = retry_model()
    h_w = weighted_horizon(model, GAMMA)
    assert resolve_horizon("auto", [model], GAMMA) == h_w
    assert resolve_horizon(12, [model], GAMMA) == 12
    with pytest.raises(HorizonError, match=r"horizon 3 is below H_w = 10\.91"):
        resolve_horizon(3, [model], GAMMA)
    deterministic = random_model(np.random.default_rng(2), 6)
    # over several maps: the largest H_w of them
    both = resolve_horizon("auto", [deterministic, model], GAMMA)
    assert both == max(h_w, weighted_horizon(deterministic, GAMMA))


def test_q_values_take_the_expectation_over_outcomes() -> None:
    model = retry_model(loop=0.5, attempt=2.0)
    reward = np.where(model.mask, 1.0, 0.0)
    q = q_values(model, GAMMA, reward)
    retry = model.action_labels.index("retry")
    # Q = 1 + 0.5 g V(start); V(start) = max(Q_retry, Q_safe) = Q_retry (safe pays once)
    g = GAMMA**2.0
    assert q[0, retry] == pytest.approx(1 / (1 - 0.5 * g), rel=1e-10)


def test_retrieval_task_model_has_calibrated_failures() -> None:
    from envs.maps import bundled_map
    from envs.retrieval import RetrievalEnv
    from envs.retrieval_task import FOUND, PICKUP_FAIL_P, SEEK, build_task_model

    env = RetrievalEnv(physics=False, sample_outcomes=True)
    m = env.model
    found = m.state(m.object_via, FOUND)
    option = m.option_model()
    assert not option.deterministic
    table = option.outcome_table
    np.testing.assert_allclose(table.prob[found, m.pickup], [1 - PICKUP_FAIL_P, PICKUP_FAIL_P])
    assert table.next_state[found, m.pickup, 1] == m.state(m.object_via, SEEK)
    env.reset(seed=0)
    failures = 0
    for _ in range(2000):
        env.state = found
        _, _, _, _, info = env.step(m.pickup)
        failures += not info["success"]
    assert failures / 2000 == pytest.approx(PICKUP_FAIL_P, abs=0.02)
    deterministic = build_task_model(
        bundled_map("default"), search_fail_p=0.0, pickup_fail_p=0.0
    ).option_model()
    gamma = 0.99
    q = task_q_values(deterministic, gamma)
    assert weighted_horizon(option, gamma) > weighted_horizon(deterministic, gamma)
    assert weighted_horizon(deterministic, gamma) == task_horizon(deterministic, q, gamma)
