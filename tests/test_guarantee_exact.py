"""The theorem (``theory.md`` 4 and 4a) at exact values, through the learners' own clamp.

Every check makes the user reward the way a learner does: the tabular learner's
:class:`~algos.user_reward.TabularUserReward` (called per option, as
:meth:`algos.tabular.SMDPQLearner.update` calls it) or the deep agent's call of
:meth:`~algos.bounds.UserRewardBounds.clamp` on torch tensors, fed raw rewards of ``+-1e9``
so that the clamp decides each corner of the ``[l, u]`` box; the adversary searches the
corners (all of them on small models) for the composite-optimal policy that keeps the
least task value. The cases are seeded, so a weakened bound fails the same way every run
(``make mutation`` relies on it).
"""

from __future__ import annotations

import numpy as np
import pytest
import torch

from algos.bias import BiasTable
from algos.bounds import UserRewardBounds
from algos.certify import UserRewardFn, certify
from algos.tabular import SMDPQLearner
from algos.transition import Transition
from algos.user_reward import TabularUserReward
from envs.random_smdp import random_model
from envs.smdp import OptionModel, masked_max, model_from_options
from envs.smdp_values import (
    policy_values,
    task_q_values,
    uncovered_states,
    w_values,
    weighted_horizon,
)
from tests.test_stochastic_smdp import retry_model


class RawBias(BiasTable):
    """A bias table that hands the user reward a given raw table (``beta = 1``)."""

    def __init__(self, mask: np.ndarray, raw: np.ndarray) -> None:
        super().__init__(mask)
        self.raw = raw

    def bias(self, state: int | None = None) -> np.ndarray:
        table = np.where(self.mask, self.raw, 0.0)
        return table if state is None else table[state]

    def value(self, state: int, action: int) -> float:
        """One entry (the tabular learner's per-update read)."""
        return float(self.bias(state)[action])


def tabular_path(bounds: UserRewardBounds, mask: np.ndarray) -> UserRewardFn:
    """``r_U`` exactly as the tabular learner gets it: one call per (state, option)."""

    def user_reward(raw: np.ndarray, q_task: np.ndarray) -> np.ndarray:
        reward = TabularUserReward(RawBias(mask, raw), beta=1.0, bounds=bounds)
        table = np.zeros(mask.shape)
        for s, a in np.argwhere(mask):
            table[s, a] = reward(int(s), int(a), q_task[s])
        np.testing.assert_array_equal(table, reward.rewards(q_task))  # both entry points agree
        return table

    return user_reward


def deep_path(bounds: UserRewardBounds, mask: np.ndarray) -> UserRewardFn:
    """``r_U`` as :meth:`algos.deep.smdp_dqn.SMDPDQN.user_reward` clamps it: torch tensors,
    ``v_task`` the max of the (masked) task critic, one gathered action per row."""

    def user_reward(raw: np.ndarray, q_task: np.ndarray) -> np.ndarray:
        states, actions = np.nonzero(mask)
        q = torch.tensor(np.where(mask, q_task, -np.inf))
        v = q.max(dim=1, keepdim=True).values[states]
        q_act = q[states, actions][:, None]
        clamped = bounds.clamp(torch.tensor(raw[states, actions])[:, None], q_act, v)
        table = np.zeros(mask.shape)
        table[states, actions] = clamped[:, 0].numpy()
        return table

    return user_reward


def cases() -> list[tuple[str, OptionModel, float, float, float]]:
    """(name, model, gamma, lam, kappa): seeded random deterministic and stochastic SMDPs,
    ``lam`` from half of ``kappa`` up to ``0.999 kappa``; those where no state reaches the
    goal are left out (nothing is certified there: :func:`certify` refuses them)."""
    out = []
    rng = np.random.default_rng(2024)
    for i in range(36):
        retry = 0.0 if i % 2 == 0 else 0.6
        model = random_model(rng, int(rng.integers(3, 6)), rng.uniform(0.3, 0.6), retry)
        kappa = float(rng.uniform(0.1, 1.0))
        lam = kappa * float((0.5, 0.9, 0.999)[i % 3])
        gamma = rng.uniform(0.9, 0.995)
        if len(uncovered_states(model, gamma)) == model.n_states - 1:
            continue
        out.append((f"{'stoch' if retry else 'det'}-{i}", model, gamma, lam, kappa))
    return out


CASES = cases()


def check(model: OptionModel, gamma: float, bounds: UserRewardBounds, path: str) -> float:
    make = tabular_path if path == "tabular" else deep_path
    cert = certify(
        model, gamma, bounds, exhaustive=8, restarts=2, user_reward=make(bounds, model.mask)
    )
    return cert.worst_kept


def test_the_retry_example_is_tight_at_h_w() -> None:
    """At ``H_w`` the worst user keeps the bound; 1% less ``H`` and the bound breaks."""
    model, gamma, lam, kappa = retry_model(), 0.99, 0.3, 0.6
    h_w = weighted_horizon(model, gamma)
    # the start's own W / V_T (H_w is the max over states: one decision more from "other")
    h_start = w_values(model, gamma)[0] / task_q_values(model, gamma).max(axis=1)[0]
    for path in ("tabular", "deep"):
        assert check(model, gamma, UserRewardBounds(lam, kappa, h_w), path) >= 0.5 - 1e-9
        assert check(model, gamma, UserRewardBounds(lam, kappa, h_start), path) >= 0.5 - 1e-9
        assert check(model, gamma, UserRewardBounds(lam, kappa, 0.99 * h_start), path) < 0.5
        assert check(model, gamma, UserRewardBounds(lam, kappa, 3), path) == pytest.approx(
            0.49981, abs=1e-5
        )


def margin_model(gap: float) -> OptionModel:
    """One decision: the task-optimal option to the goal (duration 1) or a slower one whose
    value is ``1 - gap`` of it."""
    gamma = 0.99
    slow = 1.0 + np.log(1.0 - gap) / np.log(gamma)
    return model_from_options(
        ["start", "goal"],
        "goal",
        [("start", "fast", [("goal", 1.0, 1.0)]), ("start", "slow", [("goal", 1.0, slow)])],
    )


def test_the_upper_margin_is_exactly_what_the_bound_needs() -> None:
    """With ``H = 1`` the upper bound alone decides: a gap just above ``lam / kappa`` is
    refused, just below adopted; any smaller margin ``(1 - kappa')`` adopts a gap that
    breaks the bound (the weakening ``kappa' = 0.9 kappa`` among them)."""
    lam, kappa = 0.3, 0.6
    for path in ("tabular", "deep"):
        above = check(margin_model(0.505), 0.99, UserRewardBounds(lam, kappa, 1), path)
        assert above == pytest.approx(1.0)
        below = check(margin_model(0.495), 0.99, UserRewardBounds(lam, kappa, 1), path)
        assert below == pytest.approx(0.505)
        weaker = UserRewardBounds(lam * 0.9 / 0.9, 0.9 * kappa, 1)
        assert check(margin_model(0.53), 0.99, weaker, path) < 1 - lam / kappa


def test_a_fixed_horizon_below_h_w_lets_some_model_break_the_bound() -> None:
    """The check on ``H`` is needed: ``H = 1`` on models that need more breaks the bound."""
    broken = []
    for name, model, gamma, lam, kappa in CASES:
        if weighted_horizon(model, gamma) >= 2:
            kept = check(model, gamma, UserRewardBounds(lam, kappa, 1), "tabular")
            if kept < 1 - lam / kappa - 1e-9:
                broken.append(name)
                break
    assert broken


def test_without_the_clamp_some_corner_breaks_the_bound() -> None:
    """The clamp is necessary: raw rewards of ``+-1e9`` unclamped trap the policy."""
    model = retry_model()

    def unclamped(raw: np.ndarray, q_task: np.ndarray) -> np.ndarray:
        return np.where(model.mask, raw, 0.0)

    bounds = UserRewardBounds(0.3, 0.6, weighted_horizon(model, 0.99))
    assert certify(model, 0.99, bounds, user_reward=unclamped).worst_kept < 0.5


def test_a_converged_learner_keeps_the_bound() -> None:
    """SMDP Q-learning from sampled outcomes, with the worst corner commanded, converges to a
    policy that keeps the bound; its learned ``Q_T`` is in the clamp, as in every run."""
    model = retry_model(loop=0.6, attempt=1.0, safe=40.0)
    gamma, lam, kappa = 0.99, 0.3, 0.6
    bounds = UserRewardBounds(lam, kappa, weighted_horizon(model, gamma))
    q_exact = task_q_values(model, gamma)
    v_exact = masked_max(q_exact, model.mask)
    optimal = q_exact >= v_exact[:, None] - 1e-12
    raw = np.where(model.mask & ~optimal, 1e9, -1e9)  # penalise the optimum, raise the rest
    user = TabularUserReward(RawBias(model.mask, raw), beta=1.0, bounds=bounds)
    learner = SMDPQLearner(model.mask, gamma=gamma, alpha=0.05, epsilon=1.0, user_reward=user)
    rng = np.random.default_rng(0)
    starts = [s for s in range(model.n_states) if model.mask[s].any()]
    for step in range(30_000):
        state = starts[step % len(starts)]
        action = learner.act(state)
        nxt, tau = model.sample(state, action, rng)
        done = nxt == model.goal
        learner.update(Transition(state, action, float(done), tau, nxt, model.mask[nxt], done))
    assert user.clamp_rate > 0.9
    policy = np.array([learner.greedy(s) if model.mask[s].any() else 0 for s in range(3)])
    kept = policy_values(model, policy, gamma, model.task_reward(gamma))
    for s in starts:
        assert kept[s] >= (1 - lam / kappa) * v_exact[s] - 1e-3, (s, kept[s], v_exact[s])


@pytest.mark.parametrize(("path", "every"), [("tabular", 1), ("deep", 6)])
def test_no_corner_of_the_box_breaks_the_bound(path: str, every: int) -> None:
    """Every case through the tabular learner's reward; every sixth through the deep clamp
    (torch per corner is slower; the clamp code is the same)."""
    moved = 0
    cases = CASES[::every]
    for name, model, gamma, lam, kappa in cases:
        bounds = UserRewardBounds(lam, kappa, weighted_horizon(model, gamma))
        kept = check(model, gamma, bounds, path)
        assert kept >= 1 - lam / kappa - 1e-9, (name, kept, 1 - lam / kappa)
        moved += kept < 1 - 1e-9
    assert moved >= len(cases) // 4, "the adversary rarely moves the policy: it searches too little"
