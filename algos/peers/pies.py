"""Peer: PIES, Policy Invariant Explicit Shaping (Behboudian, Satsangi, Taylor, Harutyunyan &
Bowling 2020, "Useful Policy Invariant Shaping from Arbitrary Advice", arXiv:2011.01297;
2022, "Policy invariant explicit shaping: an efficient alternative to reward shaping",
Neural Computing and Applications).

Behboudian et al. show that the dynamic potential-based advice of Harutyunyan et al. 2015
(:mod:`algos.peers.dynamic_advice`) is not policy invariant in general: the values it
learns on ``r_T + F`` are not the task's, so the policy greedy in them can differ from the
task-optimal one. PIES keeps the advice out of the learned values altogether: ``Q`` learns
on the task reward only,

    Q(s,a) <- Q(s,a) + alpha (gamma**tau r_T + gamma**tau max_{a'} Q(s',a') - Q(s,a)),

a secondary value ``Phi`` learns the advice reward ``R_dag`` itself,

    Phi(s,a) <- Phi(s,a) + alpha_phi (R_dag(s,a) + gamma**tau Phi(s',a') - Phi(s,a)),

and only action selection uses it, with a weight ``xi_t`` that decays to 0:

    a = argmax_a  Q(s,a) + xi_t Phi(s,a),     xi_t = xi_0 * max(0, 1 - t / C).

Once ``xi_t = 0`` the policy is greedy in the task ``Q`` alone, so the advice can speed
learning but cannot change what is learned. ``R_dag = scale * bias(s,a)`` as for the
dynamic peer. SMDP/off-policy form: ``gamma ** tau`` for ``gamma``, ``a'`` the greedy
option of ``Q + xi Phi`` in ``s'``, ``Phi = 0`` after the goal; **choice**: the paper
decays ``xi`` linearly over ``C`` episodes, here over ``C`` options (a learner does not
see episode ends, as for TAMER's ``beta``).
"""

from __future__ import annotations

import numpy as np

from algos.bias import BiasTable
from algos.peers.base import TabularPeer
from algos.tabular import best_option
from algos.transition import Transition
from envs.smdp import masked_max


class PiesLearner(TabularPeer):
    """SMDP Q-learning on the task; acts on ``Q + xi_t Phi``, ``Phi`` the advice's values.

    :param bias: the bias table; the advice reward is ``scale * bias``.
    :param scale: ``R_dag = scale * bias``.
    :param alpha_phi: step size of ``Phi``.
    :param xi0: ``xi_0``, the initial weight of ``Phi`` in action selection.
    :param anneal: ``C``: options over which ``xi`` decays linearly to 0.
    """

    def __init__(
        self,
        mask: np.ndarray,
        bias: BiasTable,
        gamma: float,
        alpha: float,
        epsilon: float,
        scale: float = 1.0,
        alpha_phi: float = 0.5,
        xi0: float = 1.0,
        anneal: float = 2000.0,
        seed: int = 0,
    ) -> None:
        super().__init__(mask, gamma, alpha, epsilon, seed)
        if scale < 0 or xi0 < 0:
            raise ValueError(f"scale and xi0 must be >= 0, got {scale}, {xi0}")
        if not 0 < alpha_phi <= 1:
            raise ValueError(f"alpha_phi must be in (0, 1], got {alpha_phi}")
        if anneal <= 0:
            raise ValueError(f"anneal C must be > 0 options, got {anneal}")
        self.bias = bias
        self.scale = scale
        self.alpha_phi = alpha_phi
        self.xi0 = xi0
        self.anneal = anneal
        self.phi = np.zeros(self.mask.shape)

    @property
    def xi(self) -> float:
        """``xi_t = xi_0 * max(0, 1 - t / C)``, ``t`` the options learned from so far."""
        return self.xi0 * max(0.0, 1.0 - self.updates / self.anneal)

    def scores(self, state: int) -> np.ndarray:
        """``Q(s,.) + xi_t Phi(s,.)``: the explicit shaping of action selection only."""
        return self.q[state] + self.xi * self.phi[state]

    def update(self, t: Transition) -> float:
        """``Phi`` on the advice reward, ``Q`` on the task reward; returns ``R_dag(s,a)``."""
        s, a = t.state, t.action
        discount = self.gamma**t.duration
        advice = self.scale * self.bias.value(s, a)
        phi_next = 0.0
        if not t.terminated and t.next_mask.any():
            nxt = best_option(self.scores(t.next_state), t.next_mask)
            phi_next = float(self.phi[t.next_state, nxt])
        # Phi(s,a) += alpha_phi (R_dag(s,a) + gamma**tau Phi(s',a') - Phi(s,a))
        self.phi[s, a] += self.alpha_phi * (advice + discount * phi_next - self.phi[s, a])
        # Q(s,a) += alpha (gamma**tau r_T + gamma**tau max_a' Q(s',a') - Q(s,a)): no advice
        self.q_step(t, 0.0, float(masked_max(self.q[t.next_state], t.next_mask)))
        return advice
