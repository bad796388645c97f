"""Exact certification of the guarantee on a small SMDP, against an adversarial user.

The theorem (``theory.md`` sections 4 and 4a) says the composite-optimal policy keeps at
least ``1 - lam / kappa`` of the task value from every start, for *every* user reward in
the box ``[l(s, a), u(s, a)]``, once ``H >= H_w``. This module checks it at exact values:
``Q_T`` by value iteration, the composite-optimal policy by policy iteration (linear
solves), its task value by :func:`algos.value_iteration.policy_values`, and an adversary
that picks, per option, the corner ``l`` or ``u`` of the box: every corner when the model
has at most ``exhaustive`` options, else a local search from structured and random corners.

User rewards are made the way the learners make them: a raw reward of ``+-big`` passes
through :meth:`algos.bounds.UserRewardBounds.clamp` (or through any ``user_reward``
function given, e.g. the tabular learner's :class:`algos.user_reward.TabularUserReward`),
so a weakened clamp is what is checked.
"""

from __future__ import annotations

import itertools
from collections.abc import Callable
from dataclasses import dataclass

import numpy as np

from algos.bounds import UserRewardBounds, masked_max
from algos.value_iteration import (
    discounted_outcomes,
    greedy_policy,
    policy_values,
    task_optimal,
    task_q_values,
    uncovered_states,
    weighted_horizon,
)
from envs.smdp import OptionModel

BIG = 1e9
"""Raw user reward magnitude that the clamp always cuts to a corner of the box."""


UserRewardFn = Callable[[np.ndarray, np.ndarray], np.ndarray]
"""``(raw user reward table, Q_T table) -> clamped r_U table``: how a learner turns raw into r_U."""


def clamp_rewards(bounds: UserRewardBounds, mask: np.ndarray) -> UserRewardFn:
    """The bounds' clamp on a whole table, 0 on inapplicable options."""

    def user_reward(raw: np.ndarray, q_task: np.ndarray) -> np.ndarray:
        v_task = masked_max(q_task, mask)[:, None]
        return np.where(mask, bounds.clamp(raw, q_task, v_task), 0.0)

    return user_reward


def optimal_policy(model: OptionModel, gamma: float, reward: np.ndarray) -> np.ndarray:
    """An exactly optimal stationary policy for ``reward`` (policy iteration).

    Starts from the reward's greedy one-step choice and switches an option only where
    another is better by more than rounding, so it stops at a true optimum.
    """
    discount, nxt = discounted_outcomes(model, gamma)
    policy = greedy_policy(model, reward)
    for _ in range(10 * model.n_states * max(1, model.n_actions) + 10):
        v = policy_values(model, policy, gamma, reward)
        q = np.where(model.mask, reward + (discount * v[nxt]).sum(axis=-1), -np.inf)
        acting = model.mask.any(axis=1)
        best = np.where(acting, q.max(axis=1), 0.0)
        current = np.where(acting, q[np.arange(model.n_states), policy], 0.0)
        better = acting & (best > current + 1e-12 * (1.0 + np.abs(best)))
        if not better.any():
            return policy
        policy = np.where(better, np.argmax(q, axis=1), policy)
    raise RuntimeError("policy iteration did not converge")


@dataclass(frozen=True)
class Certificate:
    """What :func:`certify` found; ``holds`` needs ``H >= H_w`` and no violating corner."""

    bound: float
    """``1 - lam / kappa``: the fraction of the task value the theorem guarantees."""
    worst_kept: float
    """The least ``V_T^{pi_C}(s) / V_T^*(s)`` over starts and the corners searched."""
    worst_start: int
    horizon: float
    """The ``H`` the bounds used."""
    h_w: float
    """``H_w`` of the model: the least ``H`` for which the theorem holds."""
    corners: int
    """Corners of the ``[l, u]`` box evaluated."""
    exhaustive: bool
    uncovered: tuple[int, ...] = ()
    """Non-goal states with optimal task value 0 (no option applies, or the goal is out of
    reach): nothing is kept or claimed there (:func:`algos.value_iteration.uncovered_states`)."""

    @property
    def horizon_ok(self) -> bool:
        return self.horizon >= self.h_w * (1.0 - 1e-9)

    @property
    def holds(self) -> bool:
        return self.horizon_ok and self.worst_kept >= self.bound - 1e-9


class _Adversary:
    """Evaluates corners of one model's box: the worst kept fraction over all starts."""

    def __init__(self, model: OptionModel, gamma: float, user_reward: UserRewardFn) -> None:
        self.model, self.gamma, self.user_reward = model, gamma, user_reward
        self.q_task = task_q_values(model, gamma)
        self.v_star = masked_max(self.q_task, model.mask)
        self.v_star[model.goal] = 0.0
        self.starts = np.flatnonzero(self.v_star > 0)
        self.r_task = model.task_reward(gamma)
        self.options = np.argwhere(model.mask)
        self.evaluated = 0

    def kept(self, up: np.ndarray) -> tuple[float, int]:
        """(least kept fraction, its start) of the composite-optimal policy at corner ``up``."""
        self.evaluated += 1
        r_user = self.user_reward(np.where(up, BIG, -BIG), self.q_task)
        policy = optimal_policy(self.model, self.gamma, self.r_task + r_user)
        v = policy_values(self.model, policy, self.gamma, self.r_task)
        if not self.starts.size:
            return 1.0, self.model.goal
        ratios = v[self.starts] / self.v_star[self.starts]
        worst = int(np.argmin(ratios))
        return float(ratios[worst]), int(self.starts[worst])

    def corner(self, bits: np.ndarray) -> np.ndarray:
        up = np.zeros(self.model.mask.shape, dtype=bool)
        up[tuple(self.options.T)] = bits
        return up


def certify(
    model: OptionModel,
    gamma: float,
    bounds: UserRewardBounds,
    exhaustive: int = 12,
    restarts: int = 8,
    seed: int = 0,
    user_reward: UserRewardFn | None = None,
) -> Certificate:
    """Search the corners of the ``[l, u]`` box for the user that keeps the least task value.

    :param exhaustive: evaluate every corner when the model has at most this many options.
    :param restarts: random starting corners of the local search otherwise (besides the
        structured ones: all ``u``, all ``l``, ``l`` on task-optimal options and ``u`` elsewhere).
    :param user_reward: how raw rewards become ``r_U`` (default: ``bounds.clamp``).
    """
    reward_fn = clamp_rewards(bounds, model.mask) if user_reward is None else user_reward
    adversary = _Adversary(model, gamma, reward_fn)
    n = len(adversary.options)
    best = (np.inf, model.goal)
    if n <= exhaustive:
        for corner in itertools.product((False, True), repeat=n):
            best = min(best, adversary.kept(adversary.corner(np.array(corner, dtype=bool))))
    else:
        rng = np.random.default_rng(seed)
        optimal = task_optimal(model, adversary.q_task)[tuple(adversary.options.T)]
        seeds: list[np.ndarray] = [np.ones(n, bool), np.zeros(n, bool), ~optimal]
        seeds += [rng.random(n) < 0.5 for _ in range(restarts)]
        for bits in seeds:
            current = adversary.kept(adversary.corner(bits))
            improved = True
            while improved:
                improved = False
                for i in rng.permutation(n):
                    bits[i] = ~bits[i]
                    trial = adversary.kept(adversary.corner(bits))
                    if trial[0] < current[0] - 1e-12:
                        current, improved = trial, True
                    else:
                        bits[i] = ~bits[i]
            best = min(best, current)
    worst_kept, worst_start = (1.0, model.goal) if not np.isfinite(best[0]) else best
    return Certificate(
        bound=1.0 - bounds.lam / bounds.kappa,
        worst_kept=float(worst_kept),
        worst_start=int(worst_start),
        horizon=float(bounds.horizon),
        h_w=weighted_horizon(model, gamma, adversary.q_task),
        corners=adversary.evaluated,
        exhaustive=n <= exhaustive,
        uncovered=uncovered_states(model, adversary.q_task),
    )
