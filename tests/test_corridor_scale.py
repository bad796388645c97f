"""A long corridor whose start value is below 1e-15: every map-scale path keeps its bounds.

At ``gamma = 0.75`` per time unit the 150-unit corridor is worth ``0.75 ** 150 = 1.8e-19``.
With deterministic outcomes ``Q(s, a) = gamma ** (tau_a + T*(s'_a))``, so the same map's
values at ``gamma = 0.99`` (of order 0.2) give every value at 0.75 by
``Q_0.75 = Q_0.99 ** (ln 0.75 / ln 0.99)``: the bounds computed directly must equal the
rescaled ones, for the exact tabular solve and for the deep critics' value prior alike.
"""

from __future__ import annotations

import math

import numpy as np
import pytest
import torch as th

from algos.bias import BiasTable
from algos.bounds import UserRewardBounds
from algos.deep.value_iteration import GraphValueIteration
from algos.tabular import SMDPQLearner
from algos.transition import Transition
from algos.user_reward import TabularUserReward
from envs.deep_nav import DeepNavEnv
from envs.maps import GridMap, parse_map
from envs.smdp import OptionModel, build_option_model, masked_max
from envs.smdp_values import greedy_rollout, task_q_values, weighted_horizon

SMALL, LARGE = 0.75, 0.99
LAM, KAPPA = 0.3, 0.6


def corridor() -> GridMap:
    """A 3-cell-wide corridor 155 cells long, a via point every 10 cells."""
    length = 155
    vias = [f"via: v{i:02d} 2 {3 + 10 * i}" for i in range(16)]
    rows = ["#" * (length + 2)] + ["#" + "." * length + "#"] * 3 + ["#" * (length + 2)]
    header = ["name: corridor", "start: v00", "goal: v15", *vias, "grid:"]
    return parse_map("\n".join(header + rows) + "\n")


def exact_bounds(q: np.ndarray, mask: np.ndarray, horizon: float) -> tuple[np.ndarray, ...]:
    v = masked_max(q, mask)[:, None]
    bounds = UserRewardBounds(LAM, KAPPA, horizon)
    return np.where(mask, bounds.lower(v), 0.0), np.where(mask, bounds.upper(q, v), 0.0)


@pytest.fixture(scope="module")
def model() -> OptionModel:
    return build_option_model(corridor())


def test_the_start_value_is_below_1e15(model: OptionModel) -> None:
    v_start = task_q_values(model, SMALL)[model.start].max()
    assert v_start == pytest.approx(SMALL**150, rel=1e-9)
    assert v_start < 1e-15


def test_tabular_bounds_equal_the_rescaled_ones(model: OptionModel) -> None:
    small, large = task_q_values(model, SMALL), task_q_values(model, LARGE)
    rescaled = np.where(model.mask, large ** (math.log(SMALL) / math.log(LARGE)), 0.0)
    horizon = weighted_horizon(model, SMALL)
    assert horizon == weighted_horizon(model, LARGE) == 5  # 30-cell hops: 150 / 30
    v = masked_max(small, model.mask)[:, None]
    unit = np.where(v > 0, v, 1.0)  # compared in units of each state's value: ties are 0 to
    for direct, other in zip(  # rounding of V, not of 1
        exact_bounds(small, model.mask, horizon),
        exact_bounds(rescaled, model.mask, horizon),
        strict=True,
    ):
        np.testing.assert_allclose(direct / unit, other / unit, rtol=1e-9, atol=1e-12)


def test_deep_prior_bounds_equal_the_rescaled_ones(model: OptionModel) -> None:
    env = DeepNavEnv([corridor()], max_via=16, grid_size=12, gamma=SMALL, option_graph=True)
    layer = GraphValueIteration(SMALL, max_duration=30.0)
    large = task_q_values(model, LARGE)
    rescaled = np.where(model.mask, large ** (math.log(SMALL) / math.log(LARGE)), 0.0)
    lower, upper = exact_bounds(rescaled, model.mask, 5)
    for s in range(model.n_states):
        if s == model.goal:
            continue
        obs, _ = env.reset(options={"start": model.state_names[s]})
        with th.no_grad():
            prior = layer({k: th.as_tensor(v[None]) for k, v in obs.items()})[0].double()
        actions = np.flatnonzero(model.mask[s])
        q = np.array([float(prior[env.to_slot_action(int(a))]) for a in actions])
        np.testing.assert_allclose(q, rescaled[s, actions], rtol=1e-4, atol=0.0)
        bounds = UserRewardBounds(LAM, KAPPA, 5)
        v = th.tensor(q.max())
        np.testing.assert_allclose(float(bounds.lower(v)), lower[s, actions[0]], rtol=1e-4)
        np.testing.assert_allclose(
            bounds.upper(th.tensor(q), v).numpy() / q.max(),
            upper[s, actions] / q.max(),
            rtol=1e-4,
            atol=1e-5,  # float32 rounding of tied options
        )


def test_a_map_below_the_float32_range_is_refused_by_the_deep_env() -> None:
    with pytest.raises(ValueError, match="below the deep critics' float32 range"):
        DeepNavEnv([corridor()], max_via=16, grid_size=12, gamma=0.5, option_graph=True)


def test_the_learned_route_keeps_the_guarantee_against_a_discouraging_user(
    model: OptionModel,
) -> None:
    """Q-learning at value scale 1e-19, every goal-ward option discouraged: the composite
    route still reaches the goal and keeps at least ``1 - lam / kappa`` of the task value."""
    mask = model.mask
    bias = BiasTable(mask)
    forward = [(s, a) for s, a in zip(*np.nonzero(mask), strict=True) if model.next_state[s, a] > s]
    for s, a in forward:
        for _ in range(5):
            bias.discourage(int(s), int(a))
    horizon = weighted_horizon(model, SMALL)
    reward = TabularUserReward(bias, beta=1.0, bounds=UserRewardBounds(LAM, KAPPA, horizon))
    learner = SMDPQLearner(mask, gamma=SMALL, alpha=1.0, epsilon=0.0, user_reward=reward, seed=0)
    options = [(int(s), int(a)) for s, a in zip(*np.nonzero(mask), strict=True)]
    for _ in range(60):  # full sweeps, goal first: alpha = 1 makes each sweep exact
        for s, a in sorted(options, reverse=True):
            nxt, tau = int(model.next_state[s, a]), float(model.duration[s, a])
            done = nxt == model.goal
            learner.update(Transition(s, a, float(done), tau, nxt, mask[nxt], done))
    exact = task_q_values(model, SMALL)
    np.testing.assert_allclose(np.where(mask, learner.q_task, 0), exact, rtol=1e-9, atol=0)
    route = greedy_rollout(model, np.asarray(learner.q_comp), model.start, SMALL)
    assert route.reached_goal and not route.looped
    assert route.task_value >= (1 - LAM / KAPPA) * exact[model.start].max()
    assert reward.clamp_rate > 0.5  # the user pushed against the bounds
