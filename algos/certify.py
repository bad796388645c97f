"""Exact certification of the guarantee on an SMDP, against an adversarial user.

The theorem (``theory.md`` sections 4 and 4a) says the composite-optimal policy keeps at
least ``1 - lam / kappa`` of the task value from every start, for *every* user reward in
the box ``[l(s, a), u(s, a)]``, once ``H >= H_w``. This module checks it at exact values,
in each state's own value scale (:class:`envs.smdp_values.ScaledTask`: the bounds and
the kept fraction are homogeneous in ``V_T``, so nothing depends on how small the values
are): ``Q_T`` and the composite-optimal policy by policy iteration (sparse linear solves),
and an adversary that picks, per option, the corner ``l`` or ``u`` of the box: every corner
when the model has at most ``exhaustive`` options, a local search from structured and
random corners up to ``local_search`` options, and only the structured corners beyond
(:attr:`Certificate.search` says which; the theorem itself needs no search).

User rewards are made the way the learners make them: a raw reward of ``+-big`` passes
through :meth:`algos.bounds.UserRewardBounds.clamp` (or through any ``user_reward``
function given, e.g. the tabular learner's :class:`algos.user_reward.TabularUserReward`),
so a weakened clamp is what is checked.
"""

from __future__ import annotations

import itertools
from collections.abc import Callable
from dataclasses import dataclass
from typing import Literal

import numpy as np

from algos.bounds import UserRewardBounds
from envs.smdp import OptionModel, masked_max
from envs.smdp_values import (
    optimal_scaled_policy,
    scaled_task,
    task_optimal,
    uncovered_states,
    weighted_horizon,
)

BIG = 1e9
"""Raw user reward magnitude that the clamp always cuts to a corner of the box."""


Search = Literal["exhaustive", "local", "structured"]

UserRewardFn = Callable[[np.ndarray, np.ndarray], np.ndarray]
"""``(raw user reward table, Q_T table) -> clamped r_U table``: how a learner turns raw into r_U."""


def clamp_rewards(bounds: UserRewardBounds, mask: np.ndarray) -> UserRewardFn:
    """The bounds' clamp on a whole table, 0 on inapplicable options."""

    def user_reward(raw: np.ndarray, q_task: np.ndarray) -> np.ndarray:
        v_task = masked_max(q_task, mask)[:, None]
        return np.where(mask, bounds.clamp(raw, q_task, v_task), 0.0)

    return user_reward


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
    search: Search
    """How the corners were chosen: every one, a local search, or the structured ones only
    (then ``worst_kept`` is the worst of those; the theorem still applies when
    ``horizon_ok``, and every corner of a model that size is not evaluated)."""
    uncovered: tuple[int, ...] = ()
    """Non-goal states with optimal task value 0 (no option applies, or the goal is out of
    reach): nothing is kept or claimed there (:func:`envs.smdp_values.uncovered_states`)."""

    @property
    def exhaustive(self) -> bool:
        return self.search == "exhaustive"

    @property
    def horizon_ok(self) -> bool:
        return self.horizon >= self.h_w * (1.0 - 1e-9)

    @property
    def holds(self) -> bool:
        return self.horizon_ok and self.worst_kept >= self.bound - 1e-9


class _Adversary:
    """Evaluates corners of one model's box: the worst kept fraction over all starts."""

    def __init__(self, model: OptionModel, gamma: float, user_reward: UserRewardFn) -> None:
        self.model, self.user_reward = model, user_reward
        self.task = scaled_task(model, gamma)
        self.q_task = self.task.q
        self.v_star = self.task.values
        self.starts = np.flatnonzero(self.task.reaching)
        self.options = np.argwhere(model.mask)
        self.evaluated = 0

    def kept(self, up: np.ndarray) -> tuple[float, int]:
        """(least kept fraction, its start) of the composite-optimal policy at corner ``up``."""
        self.evaluated += 1
        r_user = self.user_reward(np.where(up, BIG, -BIG), self.q_task)
        policy = optimal_scaled_policy(self.task, self.task.reward + r_user)
        v = self.task.evaluate(policy, self.task.reward)
        # task values are >= 0; a policy that never arrives is 0 up to a rounding sign
        ratios = np.maximum(v[self.starts], 0.0) / self.v_star[self.starts]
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
    local_search: int = 200,
    restarts: int = 8,
    seed: int = 0,
    user_reward: UserRewardFn | None = None,
) -> Certificate:
    """Search the corners of the ``[l, u]`` box for the user that keeps the least task value.

    :param exhaustive: evaluate every corner when the model has at most this many options.
    :param local_search: up to this many options, a local search (one option flipped at a
        time) from the structured corners (all ``u``, all ``l``, ``l`` on task-optimal options
        and ``u`` elsewhere) and ``restarts`` random ones; beyond it only the structured
        corners are evaluated, each one policy iteration with sparse solves.
    :param user_reward: how raw rewards become ``r_U`` (default: ``bounds.clamp``).
    :raises ValueError: when no state can reach the goal (nothing would be certified).
    """
    reward_fn = clamp_rewards(bounds, model.mask) if user_reward is None else user_reward
    adversary = _Adversary(model, gamma, reward_fn)
    if not adversary.starts.size:
        goal = model.state_names[model.goal]
        raise ValueError(f"the goal {goal!r} cannot be reached from any state: nothing to certify")
    n = len(adversary.options)
    best = (np.inf, model.goal)
    search: Search = "exhaustive" if n <= exhaustive else "local"
    if n > local_search:
        search = "structured"
    if search == "exhaustive":
        for corner in itertools.product((False, True), repeat=n):
            best = min(best, adversary.kept(adversary.corner(np.array(corner, dtype=bool))))
    else:
        rng = np.random.default_rng(seed)
        optimal = task_optimal(model, adversary.q_task)[tuple(adversary.options.T)]
        seeds: list[np.ndarray] = [np.ones(n, bool), np.zeros(n, bool), ~optimal]
        if search == "local":
            seeds += [rng.random(n) < 0.5 for _ in range(restarts)]
        for bits in seeds:
            current = adversary.kept(adversary.corner(bits))
            improved = search == "local"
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
    return Certificate(
        bound=1.0 - bounds.lam / bounds.kappa,
        worst_kept=float(best[0]),
        worst_start=int(best[1]),
        horizon=float(bounds.horizon),
        h_w=weighted_horizon(model, gamma),
        corners=adversary.evaluated,
        search=search,
        uncovered=uncovered_states(model, gamma),
    )
