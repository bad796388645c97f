"""The shared skeleton of the tabular peers: one task table, masked epsilon-greedy acting.

A peer overrides two hooks of :class:`algos.tabular.MaskedEpsilonGreedy` (the
stable-baselines3 habit of a base that owns the loop):

* :meth:`TabularPeer.scores` -- the per-option scores its policy maximises in a state;
* :meth:`TabularPeer.update` -- how it learns from one executed option.

SMDP convention (as :class:`algos.tabular.SMDPQLearner`): the task reward arrives when an
option of duration ``tau`` ends, so it is worth ``gamma ** tau * r`` at the option's start,
and the bootstrap is ``gamma ** tau * max_{a' applicable in s'} Q(s', a')`` (0 at the goal).
"""

from __future__ import annotations

import numpy as np

from algos.bias import BiasTable
from algos.tabular import MaskedEpsilonGreedy
from algos.transition import Transition
from envs.sampling import uniform_choice
from envs.smdp import masked_max


class TabularPeer(MaskedEpsilonGreedy):
    """Masked epsilon-greedy over :meth:`scores`; ``q`` is SMDP Q-learning on the task reward."""

    def __init__(
        self, mask: np.ndarray, gamma: float, alpha: float, epsilon: float, seed: int = 0
    ) -> None:
        super().__init__(mask, gamma, alpha, epsilon, seed)
        self.q = np.zeros(self.mask.shape)

    def scores(self, state: int) -> np.ndarray:
        return self.q[state]

    def planned_tables(self) -> tuple[np.ndarray, ...]:
        """Planning (``enable_planning``) keeps ``q`` consistent with the learned model."""
        return (self.q,)

    def update(self, t: Transition) -> float:
        """Plain SMDP Q-learning on the task reward; returns the advice used (none: 0)."""
        self.q_step(t, 0.0, float(masked_max(self.q[t.next_state], t.next_mask)))
        return 0.0

    def q_step(self, t: Transition, extra: float, bootstrap_value: float) -> None:
        """``q(s,a) += alpha (gamma**tau (r + v') + extra - q(s,a))``; v' = 0 at the goal."""
        discount = self.gamma**t.duration
        boot = 0.0 if t.terminated else discount * bootstrap_value
        target = discount * t.reward + extra + boot
        before = float(self.q[t.state, t.action])
        self.q[t.state, t.action] = before + self.alpha * (target - before)
        self.updates += 1
        self.planned(t, (before,))


class ImitationPeer(TabularPeer):
    """A peer that imitates the person where they intervened: in such a state it takes the
    option :meth:`preference` ranks first (ties by ``q``, then at random while exploring),
    elsewhere SMDP Q-learning's epsilon-greedy choice (HG-DAgger, IWR)."""

    def preference(self, state: int) -> np.ndarray:
        """The imitation policy's score of each option of ``state``."""
        raise NotImplementedError

    def imitates(self, state: int, allowed: np.ndarray) -> bool:
        """Whether the imitation policy speaks for an allowed option of ``state``."""
        return bool(self.preference(state)[allowed].max(initial=0) > 0)

    def act(self, state: int, mask: np.ndarray | None = None, explore: bool = True) -> int:
        allowed = self.mask[state] if mask is None else mask
        if not allowed.any():
            raise ValueError(f"no applicable option in state {state}")
        if self.imitates(state, allowed):
            return argmax_then(self.preference(state), self.q[state], allowed, self.rng, explore)
        return super().act(state, allowed, explore)

    def greedy(self, state: int) -> int:
        allowed = self.mask[state]
        if self.imitates(state, allowed):
            return argmax_then(self.preference(state), self.q[state], allowed, self.rng, False)
        return super().greedy(state)


class NewLabels:
    """The labels a bias table received since the last :meth:`take`: the peers that learn
    from each command as an event (TAMER's signals, COACH's feedback, IWR's intervention
    samples) read them here. The guided loop calls the learner between any two commands
    (``act`` after a veto, ``update`` after a commanded option), so each take holds at
    most the one command since the learner's last call."""

    def __init__(self, bias: BiasTable) -> None:
        self.bias = bias
        self._seen = bias.counts.copy()

    def take(self) -> list[tuple[int, int, int]]:
        """``(state, option, n)`` per changed count: ``n > 0`` new commands of the option,
        ``n < 0`` new vetoes (in the table's row-major order)."""
        new = self.bias.counts - self._seen
        if not new.any():
            return []
        self._seen = self.bias.counts.copy()
        return [(int(s), int(a), int(new[s, a])) for s, a in np.argwhere(new)]


def argmax_then(
    primary: np.ndarray,
    secondary: np.ndarray,
    allowed: np.ndarray,
    rng: np.random.Generator,
    randomise: bool,
) -> int:
    """``argmax primary`` over ``allowed``, ties by ``secondary``, then at random (or the
    lowest index when not ``randomise``): a human model's choice, ties to the task values."""
    candidates = np.flatnonzero(allowed)
    first = primary[candidates]
    candidates = candidates[first == first.max()]
    second = secondary[candidates]
    candidates = candidates[second == second.max()]
    return int(uniform_choice(rng, candidates)) if randomise else int(candidates[0])
