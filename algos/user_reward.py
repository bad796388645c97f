"""The tabular user reward: the scaled zero-sum bias, clamped to the bounds.

``r_U(s, a) = clip(beta * bias(s, a), l(s, a), u(s, a))`` (``theory.md`` section 3), with the
bounds computed from the task table ``Q_T`` at the moment the reward is used. Passing
``bounds=None`` gives the unbounded bias reward of the original paper's naive variant, kept
as a peer to show the loops that the bounds prevent.
"""

from __future__ import annotations

import numpy as np

from algos.bias import BiasTable
from algos.bounds import UserRewardBounds
from envs.smdp import masked_max


class TabularUserReward:
    """User reward from a bias table; counts how often the clamp was active."""

    def __init__(self, bias: BiasTable, beta: float, bounds: UserRewardBounds | None) -> None:
        if beta < 0:
            raise ValueError(f"beta must be >= 0, got {beta}")
        self.bias = bias
        self.beta = beta
        self.bounds = bounds
        self.uses = 0
        self.clamped = 0

    def rewards(self, q_task: np.ndarray) -> np.ndarray:
        """The whole ``r_U`` table for a task table ``q_task`` (no statistics recorded)."""
        raw = self.beta * self.bias.bias()
        if self.bounds is None:
            return raw
        v_task = masked_max(q_task, self.bias.mask)[:, None]
        return np.where(self.bias.mask, self.bounds.clamp(raw, q_task, v_task), 0.0)

    def __call__(self, state: int, action: int, q_task_row: np.ndarray) -> float:
        """``r_U(state, action)`` given the current task values of ``state``."""
        v_task = float(masked_max(q_task_row, self.bias.mask[state]))
        return self.reward(state, action, float(q_task_row[action]), v_task)

    def reward(self, state: int, action: int, q_task: float, v_task: float) -> float:
        """``r_U(state, action)`` from ``Q_T(state, action)`` and ``V_T(state)`` alone: the
        learners' hot path, O(1) per update (the bias row is kept derived by the table)."""
        raw = self.beta * self.bias.value(state, action)
        self.uses += 1
        if self.bounds is None:
            return raw
        clamped = self.bounds.clamp_float(raw, q_task, v_task)
        self.clamped += clamped != raw
        return clamped

    @property
    def clamp_rate(self) -> float:
        """Fraction of uses where the clamp changed the reward."""
        return self.clamped / self.uses if self.uses else 0.0
