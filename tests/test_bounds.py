import math

import numpy as np
import pytest
import torch

from algos.bounds import UserRewardBounds
from envs.smdp import masked_max


def test_upper_and_lower_formulas() -> None:
    bounds = UserRewardBounds(lam=0.3, kappa=0.6, horizon=4)
    q = np.array([0.5, 0.8, 0.2])
    v = np.array(0.8)
    np.testing.assert_allclose(bounds.upper(q, v), 0.4 * (0.8 - q))
    assert bounds.lower(v) == pytest.approx(-(0.3 / 4) * 0.8)
    assert bounds.lower(np.array(-1.0)) == 0.0


def test_clamp_keeps_rewards_inside_bounds() -> None:
    bounds = UserRewardBounds(lam=0.2, kappa=0.5, horizon=3)
    rng = np.random.default_rng(0)
    q = rng.uniform(0, 1, size=(50, 6))
    v = q.max(axis=1, keepdims=True)
    raw = rng.normal(0, 5, size=q.shape)
    clamped = bounds.clamp(raw, q, v)
    assert np.all(clamped <= bounds.upper(q, v) + 1e-12)
    assert np.all(clamped >= bounds.lower(v) - 1e-12)
    inside = (raw <= bounds.upper(q, v)) & (raw >= bounds.lower(v))
    np.testing.assert_array_equal(clamped[inside], raw[inside])


def test_the_float_clamp_is_the_array_clamp_bit_for_bit() -> None:
    bounds = UserRewardBounds(lam=0.3, kappa=0.6, horizon=7)
    rng = np.random.default_rng(0)
    raw, q, v = rng.normal(0, 2, size=(3, 500))
    v[:50] = -np.abs(v[:50])  # V_T < 0: the lower bound is 0
    q[50:100] = v[50:100] + 1.0  # Q_T above V_T: u < 0, below l (numpy's clip: u wins)
    expected = bounds.clamp(raw, q, v)
    got = [
        bounds.clamp_float(r, a, b)
        for r, a, b in zip(raw.tolist(), q.tolist(), v.tolist(), strict=True)
    ]
    np.testing.assert_array_equal(np.array(got), expected)
    assert {type(x) for x in got} == {float}
    assert len(set(np.sign(expected - raw))) == 3  # clamped up, down and left alone


def test_same_code_serves_torch_tensors() -> None:
    bounds = UserRewardBounds(lam=0.2, kappa=0.5, horizon=3)
    q = np.array([[0.1, 0.6, 0.3]])
    v = q.max(axis=1, keepdims=True)
    raw = np.array([[2.0, 2.0, -2.0]])
    expected = bounds.clamp(raw, q, v)
    got = bounds.clamp(torch.tensor(raw), torch.tensor(q), torch.tensor(v))
    np.testing.assert_allclose(got.numpy(), expected)


@pytest.mark.parametrize(
    ("lam", "kappa", "horizon"), [(0.6, 0.6, 3), (-0.1, 0.5, 3), (0.1, 1.2, 3), (0.1, 0.5, 0)]
)
def test_invalid_parameters_are_named(lam: float, kappa: float, horizon: int) -> None:
    with pytest.raises(ValueError, match=r"lam|horizon"):
        UserRewardBounds(lam, kappa, horizon)


def test_guarantee_numbers() -> None:
    g = UserRewardBounds(lam=0.3, kappa=0.6, horizon=5).guarantee(gamma=0.99)
    assert g.value_fraction == pytest.approx(0.5)
    assert g.extra_duration == pytest.approx(math.log(2) / math.log(1 / 0.99))
    assert g.adoptable_gap == pytest.approx(0.3 / (5 * 0.6))


def test_masked_max_ignores_masked_and_zero_for_terminal() -> None:
    q = np.array([[5.0, 1.0, 2.0], [3.0, 3.0, 3.0]])
    mask = np.array([[False, True, True], [False, False, False]])
    np.testing.assert_array_equal(masked_max(q, mask), [2.0, 0.0])


@pytest.mark.parametrize(
    ("lam", "kappa", "horizon"), [(0.0, 0.5, 1), (0.3, 1.0, 1.0), (0.1, 0.2, 10.91)]
)
def test_edge_parameters_are_valid(lam: float, kappa: float, horizon: float) -> None:
    bounds = UserRewardBounds(lam, kappa, horizon)
    assert bounds.guarantee(0.5).value_fraction == pytest.approx(1 - lam / kappa)


@pytest.mark.parametrize("horizon", [0.999, math.inf, math.nan])
def test_horizon_must_be_finite_and_at_least_one(horizon: float) -> None:
    with pytest.raises(ValueError, match="horizon"):
        UserRewardBounds(0.1, 0.5, horizon)


@pytest.mark.parametrize("gamma", [0.0, 1.0, -0.5])
def test_guarantee_needs_a_discount_strictly_between_0_and_1(gamma: float) -> None:
    with pytest.raises(ValueError, match="gamma"):
        UserRewardBounds(0.1, 0.5, 2).guarantee(gamma)


def test_lower_bound_is_zero_for_non_positive_values_and_linear_above() -> None:
    bounds = UserRewardBounds(lam=0.4, kappa=0.8, horizon=2)
    np.testing.assert_allclose(bounds.lower(np.array([-2.0, 0.0, 0.5, 2.0])), [0, 0, -0.1, -0.4])
    np.testing.assert_allclose(bounds.upper(np.array([1.0, 0.25]), np.array(1.0)), [0.0, 0.15])
