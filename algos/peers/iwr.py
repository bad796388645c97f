"""Peer: Intervention Weighted Regression, IWR (Mandlekar, Xu, Martín-Martín, Zhu, Fei-Fei &
Savarese 2020, "Human-in-the-Loop Imitation Learning using Remote Teleoperation"), with the
intervention reading of EIL (Spencer, Choudhury, Barnes, Schmittle, Chiang, Ramadge &
Srinivasa 2020, "Learning from Interventions: Human-robot interaction as both explicit and
implicit feedback", RSS): what the robot did while the person watched and let it go on is
implicitly approved, and what the person did on taking over is the explicit correction.

The data of a session are the intervention samples ``D_I`` (the person in control) and the
non-intervention samples ``D_nI`` (the robot in control, the person watching). Plain
behaviour cloning on ``D_I ∪ D_nI`` drowns the few corrections in the robot's own samples;
IWR re-weights them so that each set carries a fixed share of the loss (the paper balances
the two; ``share`` = 1/2 here, **not checked against the paper's text**, a parameter):

    L(pi) = share/|D_I| sum_{D_I} -log pi(a|s) + (1 - share)/|D_nI| sum_{D_nI} -log pi(a|s).

A tabular ``pi`` minimises it at ``pi(a|s) ∝ W(s,a)``, with

    W(s,a) = share * n_I(s,a) / |D_I| + (1 - share) * n_nI(s,a) / |D_nI|,

``n_I``, ``n_nI`` the samples of ``(s,a)`` in each set; its greedy action is ``argmax W``.

Here an intervention sample is an option a command made the robot execute (an action
command, each step of a subgoal's route, a joystick-steered primitive: a new ``encourage``
in the bias table); a non-intervention sample is any other option executed in the training
session (the commanded episodes; the harness ends it with :meth:`end_training_session`). A
vetoed option never ran and is no sample; the option chosen in its place is the robot's.

How the learner acts (**choice**): where the person intervened in the state (``n_I(s,.)``
has a sample among the allowed options) it follows IWR's policy ``argmax W`` (ties: ``Q``,
then random), where the re-weighting weighs the person's corrections against the robot's
own approved choices there; elsewhere it is epsilon-greedy SMDP Q-learning on the task
reward (so with no user it is Q-learning), learning from every executed option.
"""

from __future__ import annotations

import numpy as np

from algos.bias import BiasTable
from algos.peers.base import ImitationPeer, NewLabels
from algos.planning import LearnedOptionModel
from algos.transition import Transition


class IWRLearner(ImitationPeer):
    """IWR's re-weighted imitation where the person intervened, else SMDP Q-learning.

    :param bias: the bias table whose new commands mark the intervention samples.
    :param share: the share of the loss the intervention samples carry, in (0, 1].
    """

    def __init__(
        self,
        mask: np.ndarray,
        bias: BiasTable,
        gamma: float,
        alpha: float,
        epsilon: float,
        share: float = 0.5,
        seed: int = 0,
    ) -> None:
        super().__init__(mask, gamma, alpha, epsilon, seed)
        if not 0 < share <= 1:
            raise ValueError(f"share must be in (0, 1], got {share}")
        self.bias = bias
        self.share = share
        self.labels = NewLabels(bias)
        self.n_intervention = np.zeros(self.mask.shape, dtype=np.int64)
        self.n_robot = np.zeros(self.mask.shape, dtype=np.int64)
        self.in_session = True

    def end_training_session(self) -> None:
        """The person stops watching: no more non-intervention samples."""
        self.in_session = False

    def weights(self, state: int) -> np.ndarray:
        """``W(state, .)``: the re-weighted sample counts whose argmax is IWR's action."""
        total_i, total_r = int(self.n_intervention.sum()), int(self.n_robot.sum())
        # W(s,a) = share n_I(s,a)/|D_I| + (1 - share) n_nI(s,a)/|D_nI|: pi ∝ W minimises L
        w = np.zeros(self.mask.shape[1])
        if total_i:
            w += self.share * self.n_intervention[state] / total_i
        if total_r:
            w += (1.0 - self.share) * self.n_robot[state] / total_r
        return w

    def imitates(self, state: int, allowed: np.ndarray) -> bool:
        """Whether the person intervened in ``state`` on an allowed option."""
        return bool(self.n_intervention[state][allowed].max(initial=0) > 0)

    def preference(self, state: int) -> np.ndarray:
        """The reweighted policy's score of each option (:meth:`weights`)."""
        return self.weights(state)

    def update(self, t: Transition) -> float:
        """Record the executed option in ``D_I`` (commanded) or ``D_nI`` (the robot's, in
        the session), then SMDP Q-learning on the task reward; returns 0 (no advice reward)."""
        commanded = any((s, a) == (t.state, t.action) and n > 0 for s, a, n in self.labels.take())
        if commanded:
            self.n_intervention[t.state, t.action] += 1
        elif self.in_session:
            self.n_robot[t.state, t.action] += 1
        return super().update(t)

    def planned_update(
        self, state: int, action: int, model: LearnedOptionModel, rng: np.random.Generator
    ) -> None:
        """A planned backup is Q-learning only: a modelled option is no sample of ``D``."""
        super().update(model.sample(state, action, rng))
