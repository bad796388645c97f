"""Peer: dynamic potential-based advice (Harutyunyan, Devlin, Vrancx & Nowé 2015,
"Expressing Arbitrary Reward Functions as Potential-Based Advice", AAAI).

An arbitrary advice reward ``R_dag`` (here ``scale * bias(s,a)``, what the user asked for)
is turned into a dynamic state-action potential: a secondary value function ``Phi`` learnt
at the same time as ``Q`` on the *negated* advice reward,

    Phi_{t+1}(s,a) = Phi_t(s,a) + alpha_phi ( -R_dag(s,a) + gamma**tau Phi_t(s',a') - Phi_t(s,a) )

and the agent learns ``Q`` on ``r_T + F`` with the dynamic potential-based shaping

    F_t = gamma**tau Phi_{t+1}(s',a') - Phi_t(s,a).

The paper argues that ``Phi`` converges to ``-Q^{R_dag}``, so that ``F`` equals ``R_dag`` in
expectation while keeping the potential-based form of Devlin & Kudenko (2012), and that the
optimal policy is therefore unchanged. Behboudian et al. (2020, 2022) showed that this
policy invariance does not hold in general: the values learnt on ``r_T + F`` are not the
task's, so the policy greedy in them can differ from the task-optimal one. Their corrected
method, PIES, keeps the advice out of the learnt values (:mod:`algos.peers.pies`, method
``pies``); this peer is kept as published. The agent acts epsilon-greedily on ``Q`` as in
the paper's experiments. SMDP/off-policy form (**choice**:
our :class:`Transition` carries no next action): ``a'`` is the greedy option of ``Q`` in
``s'``, ``gamma ** tau`` replaces ``gamma``, and ``Phi = 0`` after the goal.
"""

from __future__ import annotations

import numpy as np

from algos.bias import BiasTable
from algos.peers.base import TabularPeer
from algos.tabular import best_option
from algos.transition import Transition


class DynamicAdviceLearner(TabularPeer):
    """SMDP Q-learning shaped by a learnt potential of the advice reward ``scale * bias``."""

    def __init__(
        self,
        mask: np.ndarray,
        bias: BiasTable,
        gamma: float,
        alpha: float,
        epsilon: float,
        scale: float = 1.0,
        alpha_phi: float = 0.5,
        seed: int = 0,
    ) -> None:
        super().__init__(mask, gamma, alpha, epsilon, seed)
        if scale < 0:
            raise ValueError(f"scale must be >= 0, got {scale}")
        if not 0 < alpha_phi <= 1:
            raise ValueError(f"alpha_phi must be in (0, 1], got {alpha_phi}")
        self.bias = bias
        self.scale = scale
        self.alpha_phi = alpha_phi
        self.phi = np.zeros(self.mask.shape)

    def update(self, t: Transition) -> float:
        """Update ``Phi`` then ``Q``; returns the shaping reward ``F_t``."""
        s, a = t.state, t.action
        discount = self.gamma**t.duration
        final = t.terminated or not t.next_mask.any()
        nxt = -1 if final else best_option(self.q[t.next_state], t.next_mask)
        advice = self.scale * float(self.bias.bias(s)[a])
        phi_t = float(self.phi[s, a])
        phi_next_t = 0.0 if final else float(self.phi[t.next_state, nxt])
        self.phi[s, a] += self.alpha_phi * (-advice + discount * phi_next_t - phi_t)
        phi_next = 0.0 if final else float(self.phi[t.next_state, nxt])
        shaping = discount * phi_next - phi_t
        self.q_step(t, shaping, 0.0 if final else float(self.q[t.next_state, nxt]))
        return shaping
