"""The bounds' horizon ``H`` estimated from the learner's own experience, as a peer must.

The exact ``H_w`` (``theory.md`` section 4a) reads the map's option model, which no peer has.
:class:`LearnedHorizon` estimates it from what the robot executed, counted by the same
:class:`~algos.planning.LearnedOptionModel` the planner learns from, and keeps the estimate
safe (never below the true ``H_w``) with deterministic outcomes:

* until every applicable option of every state that has one was executed at least once,
  ``H`` is the fallback ``n_states - 1``: a task-optimal route of deterministic options is a
  simple path (a cycle only adds duration), so it makes at most ``n_states - 1`` decisions,
  and ``H_w`` is that count; the number of via points is known before any step;
* once the learned model covers the mask (``refine``), it is the true model (one outcome per
  option, the one observed) and ``H`` is :func:`~envs.smdp_values.weighted_horizon` of
  it, the exact ``H_w``; it is computed once.

An estimate from a partial model is not used: an option never tried may be a shortcut that
makes the learned ``H_w`` too large, or a state not yet known to reach the goal may hide a
longer task-optimal route, and an underestimate voids the guarantee. With stochastic
outcomes neither step is a bound (a route's expected decision count can exceed
``n_states - 1``, and observed frequencies are not the probabilities); :attr:`deterministic`
turns false when an option showed two outcomes, and ``docs/theory.md`` says what a bound
would then need.
"""

from __future__ import annotations

from dataclasses import replace

import numpy as np

from algos.planning import LearnedOptionModel
from algos.tabular import SMDPQLearner
from algos.transition import Transition
from algos.user_reward import TabularUserReward
from envs.smdp import OptionModel, Outcomes
from envs.smdp_values import weighted_horizon


def fallback_horizon(n_states: int) -> float:
    """``max(1, n_states - 1)``: the most decisions of a simple path through the via points."""
    return float(max(1, n_states - 1))


class LearnedHorizon:
    """``H`` from the executed options (module docstring).

    :param mask: applicability of the options (known to every learner).
    :param gamma: discount per unit of time.
    :param refine: use the learned model's ``H_w`` once it covers the mask; ``False`` keeps
        the fallback for the whole run.
    """

    def __init__(self, mask: np.ndarray, gamma: float, refine: bool = True) -> None:
        self.mask = np.asarray(mask, dtype=bool)
        self.gamma = gamma
        self.refine = refine
        n_states, n_actions = self.mask.shape
        self.model = LearnedOptionModel(n_states, n_actions, gamma)
        self.horizon = fallback_horizon(n_states)
        self.refined = False
        """True once ``horizon`` is the learned model's ``H_w``."""
        self.deterministic = True
        self._goal: int | None = None
        self._missing = int(self.mask.sum())

    def observe(self, t: Transition) -> bool:
        """Count one executed option; True when ``horizon`` changed."""
        if t.terminated:
            self._goal = t.next_state
        was_known = bool(self.model.known[t.state, t.action])
        new_outcome = self.model.observe(t)
        if new_outcome and was_known:
            self.deterministic = False
        if not was_known and self.mask[t.state, t.action]:
            self._missing -= 1
        if self.refined or not self.refine or self._missing > 0 or self._goal is None:
            return False
        self.refined = True
        estimate = weighted_horizon(self.option_model(), self.gamma)
        changed = estimate != self.horizon
        self.horizon = estimate
        return changed

    def option_model(self) -> OptionModel:
        """The learned model as an :class:`OptionModel`: the observed outcomes with their
        frequencies, the goal where episodes ended, a unit goal reward (``H_w`` is the same
        at any scale of the task reward)."""
        if self._goal is None:
            raise ValueError("no episode has reached the goal yet: the goal is unknown")
        n_states, n_actions = self.mask.shape
        known = self.model.known.copy()
        cells = [(int(s), int(a)) for s, a in zip(*np.nonzero(known), strict=True)]
        k = max([len(self.model.outcomes(s, a)) for s, a in cells] or [1])
        prob = np.zeros((n_states, n_actions, k))
        nxt = np.zeros((n_states, n_actions, k), dtype=int)
        duration = np.ones((n_states, n_actions, k))
        for s, a in cells:
            for j, (p, seen) in enumerate(self.model.outcomes(s, a)):
                prob[s, a, j], nxt[s, a, j], duration[s, a, j] = p, seen.next_state, seen.duration
        nominal = prob.argmax(axis=-1)[..., None]
        return OptionModel(
            state_names=tuple(str(s) for s in range(n_states)),
            mask=known,
            next_state=np.take_along_axis(nxt, nominal, axis=-1)[..., 0],
            duration=np.take_along_axis(duration, nominal, axis=-1)[..., 0],
            start=0,
            goal=self._goal,
            goal_reward=1.0,
            outcomes=None if k == 1 else Outcomes(prob=prob, next_state=nxt, duration=duration),
        )


class LearnedHorizonLearner(SMDPQLearner):
    """Ours with ``H`` from :class:`LearnedHorizon`: the user reward's bounds take each new
    estimate (``user_reward.horizon: learned``; ``states`` keeps the fallback).

    The bounds start from the fallback; the clamp of every later update uses the current
    ``H``. Planned backups replay known outcomes, so they never change the estimate.
    """

    def __init__(
        self,
        mask: np.ndarray,
        gamma: float,
        alpha: float,
        epsilon: float,
        user_reward: TabularUserReward,
        seed: int = 0,
        planning: int = 0,
        refine: bool = True,
    ) -> None:
        if user_reward.bounds is None:
            raise ValueError("a learned horizon needs bounded user rewards")
        self.horizon_estimate = LearnedHorizon(mask, gamma, refine)
        user_reward.bounds = replace(user_reward.bounds, horizon=self.horizon_estimate.horizon)
        super().__init__(mask, gamma, alpha, epsilon, user_reward, seed, planning)

    def update(self, t: Transition) -> float:
        if self.horizon_estimate.observe(t):
            assert self.user_reward is not None and self.user_reward.bounds is not None
            self.user_reward.bounds = replace(
                self.user_reward.bounds, horizon=self.horizon_estimate.horizon
            )
        return super().update(t)
