"""Peer: look-ahead potential-based advice (Wiewiora, Cottrell & Elkan 2003, "Principled
Methods for Advising Reinforcement Learning Agents", ICML).

Advice is a potential over state-action pairs, here the scaled zero-sum bias
``Phi(s,a) = scale * bias(s,a)``. The shaping reward of an executed option (SMDP form:
``gamma ** tau`` in place of ``gamma``) is

    F(s, a, s', a') = gamma**tau Phi(s', a') - Phi(s, a)

and the agent learns ``Q^`` on ``r_T + F``. With look-ahead advice ``Q^`` converges to
``Q* - Phi``, so the agent must act on ``Q^(s,a) + Phi(s,a)`` (the paper's biased action
selection); that policy is optimal for the task alone: the advice speeds learning but,
once ``Q^`` has converged, cannot change the policy. Off-policy (Q-learning) form: ``a'`` is
the greedy option of ``Q^ + Phi`` in ``s'``, so the target is

    gamma**tau r_T - Phi(s,a) + gamma**tau max_{a'} (Q^(s',a') + Phi(s',a'))

(0 after the goal). The potential moves when the user commands; the paper's guarantee is
for a fixed ``Phi``.
"""

from __future__ import annotations

import numpy as np

from algos.bias import BiasTable
from algos.peers.base import TabularPeer
from algos.tabular import best_option
from algos.transition import Transition


class LookAheadAdviceLearner(TabularPeer):
    """SMDP Q-learning with look-ahead advice ``Phi = scale * bias``; acts on ``Q^ + Phi``."""

    def __init__(
        self,
        mask: np.ndarray,
        bias: BiasTable,
        gamma: float,
        alpha: float,
        epsilon: float,
        scale: float = 1.0,
        seed: int = 0,
    ) -> None:
        super().__init__(mask, gamma, alpha, epsilon, seed)
        if scale < 0:
            raise ValueError(f"scale must be >= 0, got {scale}")
        self.bias = bias
        self.scale = scale

    def potential(self, state: int) -> np.ndarray:
        """``Phi(s, .) = scale * bias(s, .)``."""
        return self.scale * self.bias.bias(state)

    def scores(self, state: int) -> np.ndarray:
        return self.q[state] + self.potential(state)

    def update(self, t: Transition) -> float:
        """One step on ``r_T + F``; returns ``F``."""
        phi = float(self.potential(t.state)[t.action])
        if t.terminated or not t.next_mask.any():
            phi_next, q_next = 0.0, 0.0
        else:
            nxt = best_option(self.scores(t.next_state), t.next_mask)
            phi_next = float(self.potential(t.next_state)[nxt])
            q_next = float(self.q[t.next_state, nxt])
        discount = self.gamma**t.duration
        shaping = (0.0 if t.terminated else discount * phi_next) - phi
        self.q_step(t, shaping, q_next)
        return shaping
