"""Peer: TAMER+RL (Knox & Stone 2010, "Combining Manual Feedback with Subsequent MDP Reward
Signals for Reinforcement Learning", AAMAS), in its sequential form: the human model ``H``
is learned first, from the person's feedback, and then combined with a reinforcement
learner on the task reward.

1. **Training session: TAMER** (Knox & Stone 2009). While the person is training, the agent
   acts greedily on its model ``H(s,a)`` of the human's reinforcement (no epsilon: TAMER's
   agent is greedy; the person's commands steer it) and learns ``H`` by
   regression on the feedback. A feedback signal ``h`` refers to recent behaviour with a
   delay the agent does not know, so TAMER's *credit assignment* spreads it over the recent
   events with a delay density ``f``: event ``j``, spanning delays ``[t_j, t_j + 1)`` back
   from the signal, gets credit ``c_j = integral_{t_j}^{t_j + 1} f(x) dx``; the tabular
   gradient step on the credit-weighted squared error ``sum_j c_j (h - H(s_j,a_j))**2`` is

       H(s_j,a_j) <- H(s_j,a_j) + alpha_h c_j (h - H(s_j,a_j)).

   Here time is counted in options (an SMDP step), ``f`` is uniform on
   ``[0, credit_window)`` options, and a signal is one label of the bias table: ``h = +1``
   per new command of ``(s,a)``, ``-1`` per discourage. Event 0 is the labelled option itself,
   events 1, 2, ... the options executed before it in the same episode (most recent first).
2. **After the session: TAMER+RL.** ``H`` is frozen (labels that arrive later are ignored)
   and ``Q`` is SMDP Q-learning on the task reward, combined with ``H`` by one of the
   paper's techniques, with a weight ``beta_t = beta_0 * decay**t`` annealed so that the task
   value takes over (``t``: options since the session ended):

   * ``action_biasing``: ``a = argmax_a Q(s,a) + beta_t H(s,a)`` (``H`` acts on action
     selection only, never on the values learned);
   * ``control_sharing``: with probability ``min(beta_t, 1)`` take ``a = argmax_a H(s,a)``,
     otherwise the RL agent's own (epsilon-greedy) choice;
   * ``reward_shaping``: learn ``Q`` on ``R'(s,a) = R(s,a) + beta_t H(s,a)``; act on ``Q``.

Deviations, all forced by the harness: ``Q`` learns from the training session's transitions
too (off-policy, the paper's RL phase starts after it); ``beta`` decays per option, not per
episode (the learner does not see episode boundaries); ties in ``argmax H`` (every option
the person never labelled) are broken by ``Q``, then at random. The harness ends the session
after the commanded episodes (:meth:`TamerRLLearner.end_training_session`).
"""

from __future__ import annotations

import math
from typing import Literal, get_args

import numpy as np

from algos.bias import BiasTable
from algos.peers.base import NewLabels, TabularPeer, argmax_then
from algos.transition import Transition
from envs.smdp import masked_max

Technique = Literal["action_biasing", "control_sharing", "reward_shaping"]
TECHNIQUES: tuple[str, ...] = get_args(Technique)


def credit_weights(window: float) -> np.ndarray:
    """``c_j``: the mass of ``Uniform[0, window)`` on ``[j, j + 1)``, ``j = 0, 1, ...``."""
    if window <= 0:
        raise ValueError(f"credit window must be > 0 options, got {window}")
    edges = np.arange(math.ceil(window) + 1, dtype=float)
    return np.diff(np.minimum(edges, window)) / window


class TrainingSession:
    """TAMER+RL's schedule (Knox & Stone 2010), for the tabular and the deep peer: ``H`` is
    learned while the person trains, then frozen and combined with weight
    ``beta_t = beta_0 * decay**t``, ``t`` the learner's options since the session ended."""

    updates: int
    rng: np.random.Generator

    def start_session(self, weight: float, decay: float, credit_window: float) -> None:
        if weight < 0 or not 0 < decay <= 1:
            raise ValueError(f"need weight >= 0 and decay in (0, 1], got {weight}, {decay}")
        self.weight0 = weight
        self.decay = decay
        self.credit = credit_weights(credit_window)
        self.in_session = True
        self._session_end = 0
        self._history: list[tuple[int, int, int]] = []  # (s, a, s') of this episode

    @property
    def weight(self) -> float:
        """``beta_t = beta_0 * decay**t``, ``t`` options since the session ended."""
        if self.in_session:
            return float(self.weight0)
        return float(self.weight0 * self.decay ** (self.updates - self._session_end))

    def close_session(self) -> None:
        """``H`` is frozen from now on; ``beta_t`` starts decaying."""
        self.in_session = False
        self._session_end = self.updates

    # --- credit assignment over the options of the episode -------------------------------
    def _remember(self, t: Transition) -> None:
        """Keep the executed option for credit (the last ``len(credit)`` of this episode)."""
        if self._history and self._history[-1][2] != t.state:
            self._history.clear()
        self._history.append((t.state, t.action, t.next_state))
        del self._history[: -len(self.credit)]

    def _events(self, state: int | None) -> list[tuple[int, int]]:
        """The executed options of this episode up to ``state``, most recent first."""
        if state is None or not self._history or self._history[-1][2] != state:
            return []
        return [(s, a) for s, a, _ in reversed(self._history)]

    # --- TAMER's choice --------------------------------------------------------------------
    def h_row(self, state: int) -> np.ndarray:
        """``H(state, .)``."""
        raise NotImplementedError

    def q_row(self, state: int) -> np.ndarray:
        """The reinforcement learner's ``Q(state, .)`` (ties of ``H`` go to it)."""
        raise NotImplementedError

    def _h_greedy(self, state: int, allowed: np.ndarray, randomise: bool) -> int:
        """``argmax_a H(s,a)`` over ``allowed``, ties by ``Q``, then at random (or lowest)."""
        return argmax_then(self.h_row(state), self.q_row(state), allowed, self.rng, randomise)


class TamerRLLearner(TrainingSession, TabularPeer):
    """TAMER while the person trains, then SMDP Q-learning combined with the frozen ``H``.

    :param bias: the bias table whose new labels are the feedback signals.
    :param weight: ``beta_0``.
    :param decay: ``beta_t = beta_0 * decay**t``.
    :param alpha_h: step size of the regression of ``H``.
    :param technique: how ``H`` is combined with ``Q`` after the session.
    :param credit_window: width of the uniform delay density, in options.
    """

    def __init__(
        self,
        mask: np.ndarray,
        bias: BiasTable,
        gamma: float,
        alpha: float,
        epsilon: float,
        weight: float = 1.0,
        decay: float = 0.999,
        alpha_h: float = 0.5,
        seed: int = 0,
        *,
        technique: Technique = "action_biasing",
        credit_window: float = 2.0,
    ) -> None:
        super().__init__(mask, gamma, alpha, epsilon, seed)
        if not 0 < alpha_h <= 1:
            raise ValueError(f"need alpha_h in (0, 1], got {alpha_h}")
        if technique not in TECHNIQUES:
            raise ValueError(f"unknown technique {technique!r}; known: {', '.join(TECHNIQUES)}")
        self.bias = bias
        self.start_session(weight, decay, credit_window)
        self.alpha_h = alpha_h
        self.technique = technique
        self.h = np.zeros(self.mask.shape)
        self.labels = NewLabels(bias)

    # --- the human model ---------------------------------------------------------------
    def end_training_session(self) -> None:
        """Freeze ``H`` (after absorbing the last labels) and start combining it with ``Q``."""
        if self.in_session:
            self._absorb_feedback(None)
            self.close_session()

    def _absorb_feedback(self, state: int | None) -> None:
        """Credit every label given since the last call (TAMER's update, module docstring)."""
        labels = self.labels.take()
        if not labels or not self.in_session:
            return
        past = self._events(state)
        for s, a, n in labels:
            signal = 1.0 if n > 0 else -1.0
            events = [(s, a), *past]
            for _ in range(abs(n)):
                for (es, ea), c in zip(events, self.credit, strict=False):
                    self.h[es, ea] += self.alpha_h * c * (signal - self.h[es, ea])

    # --- acting ------------------------------------------------------------------------
    def scores(self, state: int) -> np.ndarray:
        """What the agent maximises: ``Q + beta H`` (action biasing), else ``Q``."""
        self._absorb_feedback(state)
        if self.technique == "action_biasing" and not self.in_session:
            return self.q[state] + self.weight * self.h[state]
        return self.q[state]

    def h_row(self, state: int) -> np.ndarray:
        return self.h[state]

    def q_row(self, state: int) -> np.ndarray:
        return self.q[state]

    def _follows_h(self, explore: bool) -> bool:
        """Whether this choice is ``H``'s: always in the session; control sharing after it."""
        if self.in_session:
            return True
        if self.technique != "control_sharing":
            return False
        share = min(self.weight, 1.0)
        return bool(self.rng.random() < share) if explore else share >= 0.5

    def act(self, state: int, mask: np.ndarray | None = None, explore: bool = True) -> int:
        allowed = self.mask[state] if mask is None else mask
        if not allowed.any():
            raise ValueError(f"no applicable option in state {state}")
        self._absorb_feedback(state)
        if self._follows_h(explore):
            return self._h_greedy(state, allowed, randomise=explore)
        return super().act(state, allowed, explore)  # the RL agent's epsilon-greedy choice

    def greedy(self, state: int) -> int:
        """The choice without exploration: ``H``'s in the session (and while control sharing
        gives ``H`` at least half the choices), else the technique's ``argmax``."""
        if self._follows_h(explore=False):
            return self._h_greedy(state, self.mask[state], randomise=False)
        return super().greedy(state)

    # --- learning ----------------------------------------------------------------------
    def update(self, t: Transition) -> float:
        """Q-learning on the task reward (plus ``beta H`` when shaping); returns ``beta H(s,a)``."""
        self._absorb_feedback(t.state)
        used = self.weight * float(self.h[t.state, t.action])
        shaping = 0.0
        if self.technique == "reward_shaping" and not self.in_session:
            shaping = used
        self.q_step(t, shaping, float(masked_max(self.q[t.next_state], t.next_mask)))
        self._remember(t)
        return used


TamerActionBiasLearner = TamerRLLearner
"""The former name (action biasing is the default technique)."""
