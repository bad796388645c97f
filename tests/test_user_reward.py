"""The tabular user reward: scaling, the clamp on both entry points, the clamp statistics."""

import numpy as np
import pytest

from algos.bias import BiasTable
from algos.bounds import UserRewardBounds
from algos.user_reward import TabularUserReward

MASK = np.array([[True, True, False, True], [False, False, False, False]])
Q = np.array([[0.5, 0.8, 9.0, 0.2], [0.0, 0.0, 0.0, 0.0]])
BOUNDS = UserRewardBounds(lam=0.3, kappa=0.6, horizon=2)


def table_with(counts: list[int]) -> BiasTable:
    bias = BiasTable(MASK)
    for action, count in enumerate(counts):
        for _ in range(abs(count)):
            (bias.encourage if count > 0 else bias.discourage)(0, action)
    return bias


def test_beta_scales_the_bias_and_zero_is_allowed() -> None:
    bias = table_with([1, 0, 0, 0])  # bias row (2/3, -1/3, 0, -1/3)
    unbounded = TabularUserReward(bias, beta=0.02, bounds=None)
    assert unbounded(0, 0, Q[0]) == pytest.approx(0.02 * 2 / 3)
    np.testing.assert_allclose(unbounded.rewards(Q)[0], 0.02 * bias.bias(0))
    assert TabularUserReward(bias, beta=0.0, bounds=BOUNDS)(0, 0, Q[0]) == 0.0
    with pytest.raises(ValueError, match="beta"):
        TabularUserReward(bias, beta=-0.1, bounds=BOUNDS)


def test_small_rewards_pass_and_large_ones_are_clamped_on_both_entry_points() -> None:
    bias = table_with([3, 0, 0, 0])  # raw beta * bias: (2, -1, 0, -1) at beta = 1
    reward = TabularUserReward(bias, beta=1.0, bounds=BOUNDS)
    v = 0.8  # V_T over the applicable options; the masked 9.0 is ignored
    expected = [0.4 * (v - 0.5), -(0.3 / 2) * v, 0.0, -(0.3 / 2) * v]
    per_call = [reward(0, a, Q[0]) if MASK[0, a] else 0.0 for a in range(4)]
    np.testing.assert_allclose(per_call, expected)
    np.testing.assert_allclose(reward.rewards(Q)[0], expected)
    np.testing.assert_array_equal(reward.rewards(Q)[1], 0.0)  # nothing applies: exactly 0
    inside = TabularUserReward(table_with([1, 0, 0, 0]), beta=0.01, bounds=BOUNDS)
    assert inside(0, 1, Q[0]) == pytest.approx(-0.01 / 3)  # within [l, u]: unchanged


def test_clamp_rate_counts_exactly() -> None:
    reward = TabularUserReward(table_with([3, 0, 0, 0]), beta=1.0, bounds=BOUNDS)
    assert reward.clamp_rate == 0.0 and reward.uses == 0 and reward.clamped == 0
    reward(0, 0, Q[0])  # 2 -> 0.12: clamped
    small = TabularUserReward(table_with([1, 0, 0, 0]), beta=0.01, bounds=BOUNDS)
    small(0, 0, Q[0])  # 0.0067 <= u = 0.12: not clamped
    assert small.clamp_rate == 0.0 and small.uses == 1
    reward.beta = 0.0
    reward(0, 0, Q[0])
    reward(0, 1, Q[0])
    assert (reward.uses, reward.clamped) == (3, 1)
    assert reward.clamp_rate == pytest.approx(1 / 3)
    reward.rewards(Q)  # the table records no statistics
    assert reward.uses == 3
