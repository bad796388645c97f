"""Peer: policy shaping with "Advise" (Griffith, Subramanian, Scholz, Isbell & Thomaz 2013,
"Policy Shaping: Integrating Human Feedback with Reinforcement Learning", NeurIPS).

Feedback is evidence about which action is optimal, not a reward. With ``Delta(s,a)`` the
net feedback count (right minus wrong labels) and ``C`` the assumed consistency of the
user (the probability that a label is right), Advise's estimate of the feedback policy is
(with one action it reduces to ``C**D / (C**D + (1-C)**D)``)

    P_F(a | s) ∝ C ** Delta(s,a) * (1 - C) ** (sum_{j != a} Delta(s,j))

and the agent acts on the product with the policy of its own learner,

    pi(a | s) = P_Q(a | s) P_F(a | s) / sum_b P_Q(b | s) P_F(b | s).

The paper's learner is Bayesian Q-learning (Dearden et al. 1998), and ``P_Q(a | s)`` is the
probability, under the BQL posterior, that ``a`` is the optimal action: so it is here
(:mod:`algos.peers.bayesian_q`, SMDP moment updating on the task reward only; feedback never
enters it). Exploration samples ``pi`` (mixed with uniform by the harness's shared
``epsilon``; ``epsilon = 0`` is the paper's agent); the greedy policy is ``argmax pi``.

Here ``Delta = BiasTable.counts``: every commanded option (a subgoal's route steps, an
action command) is one "right" label, every discouraged option one "wrong" label.
Defaults: ``C = 0.8`` (the paper's experiments vary C in [0.55, 1.0)).
"""

from __future__ import annotations

import math

import numpy as np

from algos.bias import BiasTable
from algos.peers.base import TabularPeer
from algos.peers.bayesian_q import BayesianQ, NormalGammaPrior
from algos.planning import LearnedOptionModel
from algos.transition import Transition
from envs.sampling import uniform_choice


def log_feedback_policy(delta: np.ndarray, allowed: np.ndarray, consistency: float) -> np.ndarray:
    """``log P_F(a|s)`` up to a constant over one state's options, ``Delta`` its net feedback
    counts: ``D_a log C + (sum_{j!=a} D_j) log(1-C)`` (the deep peer's too, so both read
    feedback alike; inapplicable options count 0)."""
    d = np.where(allowed, delta, 0).astype(float)
    others = d.sum() - d
    return d * math.log(consistency) + others * math.log(1.0 - consistency)


class AdviseLearner(TabularPeer):
    """Bayesian Q-learning on the task reward, acting on ``pi ∝ P_Q * P_F``.

    :param bias: the bias table whose net counts are the feedback ``Delta``.
    :param consistency: ``C`` in (0.5, 1): how often the user is assumed right.
    :param prior: the normal-gamma prior of every option's return.
    :param alpha: kept for the shared learner signature; BQL's step is its posterior count
        (planning reads :attr:`backup_step` instead).
    """

    def __init__(
        self,
        mask: np.ndarray,
        bias: BiasTable,
        gamma: float,
        alpha: float,
        epsilon: float = 0.0,
        consistency: float = 0.8,
        prior: NormalGammaPrior | None = None,
        seed: int = 0,
    ) -> None:
        super().__init__(mask, gamma, alpha, epsilon, seed)
        if not 0.5 < consistency < 1.0:
            raise ValueError(f"consistency C must be in (0.5, 1), got {consistency}")
        self.bias = bias
        self.consistency = consistency
        self.bql = BayesianQ(self.mask, prior)
        self.q = self.bql.mean  # the posterior means: the peer's point estimate of Q_T

    def log_feedback(self, state: int) -> np.ndarray:
        """``log P_F(a|s)`` up to a constant (:func:`log_feedback_policy`)."""
        return log_feedback_policy(self.bias.counts[state], self.mask[state], self.consistency)

    def scores(self, state: int) -> np.ndarray:
        """``log(P_Q * P_F)`` up to a constant: the greedy policy maximises it."""
        return self.bql.log_prob_optimal(state) + self.log_feedback(state)

    def update(self, t: Transition) -> float:
        """One BQL moment update on the task reward, then the planner's sweep (if any);
        feedback is not a reward (returns 0)."""
        before = float(self.q[t.state, t.action])
        self.bql.update(t, self.gamma)
        self.updates += 1
        self.planned(t, (before,))
        return 0.0

    def planned_update(
        self, state: int, action: int, model: LearnedOptionModel, rng: np.random.Generator
    ) -> None:
        """A planned backup of ``(state, action)`` over every outcome ``model`` learned of it
        (no sample: ``rng`` is not drawn): the posterior mean moves, the counts do not (a
        modelled transition is no evidence, :meth:`BayesianQ.planned_update`)."""
        self.bql.planned_update(model.outcomes(state, action), self.gamma)

    @property
    def backup_step(self) -> float:
        """1: a planned backup lands on its fixed point, and a real update of an outcome the
        model knows lands there too (one more count) unless a successor moved since, which the
        planner already owes the entry; ``alpha`` plays no part in BQL."""
        return 1.0

    def policy(self, state: int, mask: np.ndarray | None = None) -> np.ndarray:
        """``pi(.|s)`` over the options allowed by ``mask``."""
        allowed = self.mask[state] if mask is None else mask
        logits = np.where(allowed, self.scores(state), -np.inf)
        weights = np.exp(logits - logits.max())
        return weights / weights.sum()

    def act(self, state: int, mask: np.ndarray | None = None, explore: bool = True) -> int:
        """Sample ``pi`` (mixed with uniform by ``epsilon``); greedy when not exploring."""
        if not explore:
            return super().act(state, mask, explore=False)
        allowed = self.mask[state] if mask is None else mask
        if not allowed.any():
            raise ValueError(f"no applicable option in state {state}")
        if self.rng.random() < self.epsilon:
            return int(uniform_choice(self.rng, np.flatnonzero(allowed)))
        return int(self.rng.choice(len(allowed), p=self.policy(state, allowed)))
