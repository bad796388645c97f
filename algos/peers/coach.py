"""Peer: COACH, Convergent Actor-Critic by Humans (MacGlashan, Ho, Loftin, Peng, Wang,
Roberts, Taylor & Littman 2017, "Interactive Learning from Policy-Dependent Human
Feedback", ICML).

Human feedback depends on the learner's current policy: it says whether an action was
better or worse than what the learner usually does, so it behaves like the *advantage*
``A^pi(s,a)``, not like a reward. COACH therefore takes the actor-critic policy-gradient
step with the human feedback ``f`` in place of the advantage:

    theta <- theta + alpha_theta * f * grad_theta log pi_theta(a | s).

The actor is a tabular softmax over the applicable options,
``pi(a|s) = exp theta(s,a) / sum_b exp theta(s,b)``, so
``d log pi(a|s) / d theta(s,b) = 1[b = a] - pi(b|s)``. Here ``f = +1`` per command of an
option (an action command, each step of a subgoal's route, a joystick-steered primitive)
and ``f = -1`` per veto, on the option the label names; the labels name their option, so
COACH's eligibility trace over recent actions (for feedback that arrives late) is not
needed (trace decay 0).

Without feedback the learner is the actor-critic that COACH modifies (**choice**: the
critic is SMDP Q-learning on the task reward, the advantage estimate
``A(s,a) = Q(s,a) - sum_b pi(b|s) Q(s,b)`` after the critic's step), so the policy keeps
learning the task once the person stops; the feedback replaces that advantage on the
options it labels. The learner samples ``pi`` (mixed with uniform by the harness's shared
``epsilon``); the greedy policy is ``argmax theta``.
"""

from __future__ import annotations

import numpy as np

from algos.bias import BiasTable
from algos.peers.base import NewLabels, TabularPeer
from algos.transition import Transition
from envs.sampling import uniform_choice
from envs.smdp import masked_max


class CoachLearner(TabularPeer):
    """A softmax actor stepped by human feedback as the advantage, else by the critic's.

    :param bias: the bias table whose new commands and vetoes are the feedback ``f``.
    :param alpha_theta: the actor's step size.
    """

    def __init__(
        self,
        mask: np.ndarray,
        bias: BiasTable,
        gamma: float,
        alpha: float,
        epsilon: float,
        alpha_theta: float = 0.5,
        seed: int = 0,
    ) -> None:
        super().__init__(mask, gamma, alpha, epsilon, seed)
        if alpha_theta <= 0:
            raise ValueError(f"alpha_theta must be > 0, got {alpha_theta}")
        self.bias = bias
        self.alpha_theta = alpha_theta
        self.labels = NewLabels(bias)
        self.theta = np.zeros(self.mask.shape)

    def scores(self, state: int) -> np.ndarray:
        """``theta(state, .)``: the greedy policy is ``argmax pi = argmax theta``."""
        return self.theta[state]

    def policy(self, state: int, mask: np.ndarray | None = None) -> np.ndarray:
        """``pi(.|s)``, the softmax of ``theta`` over the options allowed by ``mask``."""
        allowed = self.mask[state] if mask is None else mask
        logits = np.where(allowed, self.theta[state], -np.inf)
        weights = np.exp(logits - logits.max())
        return weights / weights.sum()

    def actor_step(self, state: int, action: int, advantage: float) -> None:
        """``theta(s,.) += alpha_theta * advantage * (1[. = a] - pi(.|s))`` over the
        applicable options: the policy-gradient step of ``log pi(a|s)``."""
        grad = np.eye(self.mask.shape[1])[action] - self.policy(state)
        self.theta[state] += self.alpha_theta * advantage * np.where(self.mask[state], grad, 0.0)

    def absorb_feedback(self) -> list[tuple[int, int]]:
        """COACH's step for every label since the last call, ``f = +-1`` each; returns the
        commanded ``(state, option)`` pairs (their transition's advantage is ``f``)."""
        commanded = []
        for s, a, n in self.labels.take():
            f = 1.0 if n > 0 else -1.0
            for _ in range(abs(n)):
                self.actor_step(s, a, f)  # theta += alpha_theta f grad log pi(a|s)
            if n > 0:
                commanded.append((s, a))
        return commanded

    def act(self, state: int, mask: np.ndarray | None = None, explore: bool = True) -> int:
        """Sample ``pi`` (mixed with uniform by ``epsilon``); greedy when not exploring."""
        self.absorb_feedback()  # a veto's f = -1 before the choice in its place
        if not explore:
            return super().act(state, mask, explore=False)
        allowed = self.mask[state] if mask is None else mask
        if not allowed.any():
            raise ValueError(f"no applicable option in state {state}")
        if self.rng.random() < self.epsilon:
            return int(uniform_choice(self.rng, np.flatnonzero(allowed)))
        return int(self.rng.choice(len(allowed), p=self.policy(state, allowed)))

    def update(self, t: Transition) -> float:
        """The critic's SMDP Q-learning step, then the actor's: with ``f`` if a command
        made this option run, else with the critic's advantage; returns the one used."""
        commanded = (t.state, t.action) in self.absorb_feedback()
        self.q_step(t, 0.0, float(masked_max(self.q[t.next_state], t.next_mask)))
        if commanded:
            return 1.0
        # A(s,a) = Q(s,a) - sum_b pi(b|s) Q(s,b): the advantage COACH's f stands in for
        q = np.where(self.mask[t.state], self.q[t.state], 0.0)
        advantage = float(q[t.action] - self.policy(t.state) @ q)
        self.actor_step(t.state, t.action, advantage)
        return advantage
