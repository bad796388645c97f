"""The learner interfaces that the guided loop, the experiments and the live page drive.

:class:`Learner` is what :func:`algos.guided.run_episode` and the evaluation harness need:
act, learn from an executed option, report the greedy choice, over the masked option space
of one :class:`envs.smdp.OptionModel` (states and options are the model's indices). Ours
(:class:`algos.tabular.SMDPQLearner`), every peer in :mod:`algos.peers` and the deep
options agent (:class:`algos.deep.guided_agent.DeepLearner`, an adapter over
:class:`algos.deep.smdp_dqn.SMDPDQN`) implement it.

User commands never reach a learner directly: they arrive only through a :class:`Feedback`
sink (the tabular :class:`algos.bias.BiasTable`, or the deep agent's command dataset that
trains its user-reward network) and through the options that commands make the robot
execute (``theory.md`` section 3). :class:`GuidedLearner` is the one interface both of our
learner kinds implement, so commands, the safety supervisor, the command log and the metrics
are the same code whichever kind runs (``learner.kind`` in a run config).
"""

from __future__ import annotations

from dataclasses import dataclass
from typing import Protocol, runtime_checkable

import numpy as np

from algos.bias import BiasTable
from algos.transition import Transition


@runtime_checkable
class Learner(Protocol):
    """What :func:`algos.guided.run_episode` and :mod:`ugrl.evaluation` need of a learner."""

    gamma: float
    """Discount per time unit; an option of duration ``tau`` is discounted by ``gamma ** tau``."""
    mask: np.ndarray
    """``(n_states, n_actions)`` applicability of the options."""

    def act(self, state: int, mask: np.ndarray | None = None, explore: bool = True) -> int:
        """The option to execute in ``state`` among ``mask`` (default: all applicable)."""
        ...

    def update(self, t: Transition) -> float:
        """Learn from one executed option; returns the advice/user reward it used (0: none)."""
        ...

    def greedy(self, state: int) -> int:
        """The learner's current greedy option, consuming no randomness."""
        ...


def policy_table(learner: Learner) -> np.ndarray:
    """A one-hot ``(n_states, n_actions)`` table whose masked argmax is ``learner.greedy``.

    :func:`envs.smdp_values.greedy_rollout` follows the argmax of a table, so this
    turns any learner's greedy policy into a rollout without knowing its internals.
    """
    table = np.zeros(learner.mask.shape)
    for state in range(len(learner.mask)):
        if learner.mask[state].any():
            table[state, learner.greedy(state)] = 1.0
    return table


@runtime_checkable
class Feedback(Protocol):
    """Where the guided loop sends a command's verdict on an option (``theory.md`` section 3)."""

    def encourage(self, state: int, action: int) -> None:
        """The user commanded ``action`` in ``state`` (or it was on a commanded route)."""
        ...

    def discourage(self, state: int, action: int) -> None:
        """The user vetoed ``action`` in ``state``."""
        ...


@dataclass(frozen=True)
class ValueTables:
    """What a learner believes, per (state, option) of the option model, for figures and the
    live page: ``(n_states, n_actions)`` each, 0 on inapplicable options."""

    q_task: np.ndarray
    """``Q_T``: the task critic."""
    r_user: np.ndarray
    """The clamped user reward ``r_U`` the composite critic learns from."""
    q_comp: np.ndarray
    """``Q_C``: the composite critic that drives behaviour."""


@runtime_checkable
class GuidedLearner(Learner, Feedback, Protocol):
    """One of our learner kinds (``"tabular"`` or ``"deep"``): a :class:`Learner` that is its own
    :class:`Feedback` sink and shows its critics, so every experiment and the live page run
    either kind through the same guided loop."""

    kind: str
    """``"tabular"`` or ``"deep"`` (recorded as ``"learner"`` in every ``metrics.json``)."""

    @property
    def bias(self) -> BiasTable:
        """Net command counts per (state, option): the tabular bias, or the deep agent's record
        of the commands its reward network is trained on."""
        ...

    def tables(self) -> ValueTables:
        """``Q_T``, clamped ``r_U`` and ``Q_C`` over every state of the option model."""
        ...

    @property
    def clamp_rate(self) -> float:
        """Fraction of the user rewards used so far that the clamp changed."""
        ...

    def digest(self) -> str:
        """SHA-256 of the learned parameters: equal digests mean a bit-identical learner."""
        ...
