"""The composite optimum planned from a task critic (algos.composite_plan)."""

import numpy as np
from hypothesis import HealthCheck, given, settings
from hypothesis import strategies as st

from algos.bounds import UserRewardBounds
from algos.composite_plan import critic_discounts, plan_composite
from envs.smdp import OptionModel, masked_max
from envs.smdp_values import greedy_rollout, q_values, task_q_values
from tests.strategies import option_models

GAMMA = 0.95


def worst_user(q_task: np.ndarray, model: OptionModel, bounds: UserRewardBounds) -> np.ndarray:
    """The clamp's extremes against the task: the lower bound on every task-optimal option,
    the upper one on every other (what the most adversarial command history reaches)."""
    v_task = masked_max(q_task, model.mask)[:, None]
    optimal = model.mask & np.isclose(q_task, v_task, rtol=1e-12, atol=0)
    reward = np.where(optimal, bounds.lower(v_task), bounds.upper(q_task, v_task))
    return np.where(model.mask, reward, 0.0)


def test_plan_on_a_two_route_model_equals_the_hand_solution() -> None:
    # 0 -> 2 (goal) directly, or 0 -> 1 -> 2; exact task values
    mask = np.zeros((3, 3), dtype=bool)
    mask[0, [1, 2]] = True
    mask[1, 2] = True
    successors = np.tile(np.arange(3), (3, 1))
    q_task = np.zeros((3, 3))
    q_task[0, 2], q_task[1, 2] = 0.9, 0.8
    q_task[0, 1] = 0.5 * 0.8  # d(0, 1) = 0.5
    r_user = np.zeros((3, 3))
    r_user[0, 1], r_user[1, 2] = 0.3, 0.1
    q_comp = plan_composite(q_task, r_user, successors, mask, goal=2)
    assert q_comp[1, 2] == 0.8 + 0.1
    assert np.isclose(q_comp[0, 1], 0.3 + 0.5 * 0.9)
    assert q_comp[0, 2] == 0.9
    assert critic_discounts(q_task, successors, mask, 2)[0, 1] == 0.5


@settings(max_examples=60, deadline=None, suppress_health_check=[HealthCheck.too_slow])
@given(model=option_models(), seed=st.integers(0, 2**16))
def test_plan_of_the_exact_critic_is_the_exact_composite_optimum(
    model: OptionModel, seed: int
) -> None:
    """With the exact ``Q_T``, the planned ``Q_C`` is value iteration's on the true model."""
    q_task = task_q_values(model, GAMMA)
    bounds = UserRewardBounds(0.5, 0.6, float(model.n_states))
    v_task = masked_max(q_task, model.mask)[:, None]
    raw = np.random.default_rng(seed).normal(scale=0.5, size=q_task.shape)
    r_user = np.where(model.mask, bounds.clamp(raw, q_task, v_task), 0.0)
    planned = plan_composite(q_task, r_user, model.next_state, model.mask, model.goal)
    exact = q_values(model, GAMMA, model.task_reward(GAMMA) + r_user)
    reachable = v_task[:, 0] > 0
    assert np.allclose(planned[reachable], exact[reachable], rtol=1e-9, atol=1e-12)


@settings(max_examples=60, deadline=None, suppress_health_check=[HealthCheck.too_slow])
@given(model=option_models(), seed=st.integers(0, 2**16), noise=st.floats(0.0, 0.3))
def test_planned_routes_never_loop_whatever_the_critic_and_the_user(
    model: OptionModel, seed: int, noise: float
) -> None:
    """The theorem on the critic's own SMDP: with bounds from the same (wrong) critic and
    the most adversarial clamped reward, the planned greedy route reaches the goal from
    every state the critic values above 0."""
    rng = np.random.default_rng(seed)
    exact = task_q_values(model, GAMMA)
    q_task = np.where(model.mask, exact * np.exp(rng.normal(scale=noise, size=exact.shape)), 0)
    bounds = UserRewardBounds(0.5, 0.6, float(model.n_states))
    r_user = worst_user(q_task, model, bounds)
    q_comp = plan_composite(q_task, r_user, model.next_state, model.mask, model.goal)
    v_task = masked_max(q_task, model.mask)
    for start in range(model.n_states):
        if start != model.goal and v_task[start] > 0:
            route = greedy_rollout(model, np.where(model.mask, q_comp, -np.inf), start, GAMMA)
            assert route.reached_goal and not route.looped, (start, route.states)


@settings(max_examples=40, deadline=None, suppress_health_check=[HealthCheck.too_slow])
@given(model=option_models())
def test_with_the_exact_critic_the_plan_keeps_the_guarantee(model: OptionModel) -> None:
    q_task = task_q_values(model, GAMMA)
    bounds = UserRewardBounds(0.5, 0.6, float(model.n_states))
    q_comp = plan_composite(
        q_task, worst_user(q_task, model, bounds), model.next_state, model.mask, model.goal
    )
    v_task = masked_max(q_task, model.mask)
    kept = bounds.guarantee(GAMMA).value_fraction
    for start in range(model.n_states):
        if start != model.goal and v_task[start] > 0:
            route = greedy_rollout(model, np.where(model.mask, q_comp, -np.inf), start, GAMMA)
            assert route.task_value >= kept * v_task[start] * (1 - 1e-9)
