"""Simulated users for the evaluation: helpful, noisy, sparse, adversarial, conflicting.

Modelled on the simulated teachers of preference-learning benchmarks (stochastic,
mistaken, skipping and myopic teachers, e.g. B-Pref, Lee et al. 2021): each is the
helpful user with one flaw. All follow the :class:`envs.users.User` protocol, see only a
:class:`envs.users.Decision`, and draw randomness from a generator of their own, so a user
never changes the learner's random stream. They are active in chosen ``episodes`` only.

| user | what it does at an active episode |
|---|---|
| :class:`HelpfulUser` | names its preferred subgoal at the first decision |
| :class:`NoisyUser` | the same, but names a wrong via point with probability ``error`` |
| :class:`SparseUser` | the same, but answers only with probability ``rate`` |
| :class:`AdversarialUser` | commands a loop and discourages every goal-ward option |
| :class:`ConflictingUser` | prefers a subgoal whose detour costs more than the task allows |

The random contradictory user is :class:`envs.users.RandomContradictoryUser`.
"""

from __future__ import annotations

from collections.abc import Container

import numpy as np

from envs.smdp import OptionModel
from envs.user_commands import Command, CommandError, Discourage, Subgoal
from envs.users import Decision


class HelpfulUser:
    """Names the true preferred subgoal at the first decision of every active episode."""

    def __init__(self, subgoal: str, episodes: Container[int]) -> None:
        self.subgoal = subgoal
        self.episodes = episodes

    def wants(self, decision: Decision) -> bool:
        return (
            decision.step == 0
            and decision.episode in self.episodes
            and decision.state != self.subgoal
        )

    def command(self, decision: Decision) -> Command | None:
        return Subgoal(self.subgoal) if self.wants(decision) else None


class NoisyUser(HelpfulUser):
    """A mistaken teacher: with probability ``error`` names a uniformly random wrong via point
    (neither the preferred one, nor the goal, nor where the robot is)."""

    def __init__(self, subgoal: str, episodes: Container[int], error: float, seed: int) -> None:
        super().__init__(subgoal, episodes)
        if not 0 <= error <= 1:
            raise ValueError(f"error must be in [0, 1], got {error}")
        self.error = error
        self.rng = np.random.default_rng(seed)

    def command(self, decision: Decision) -> Command | None:
        if not self.wants(decision):
            return None
        if self.rng.random() >= self.error:
            return Subgoal(self.subgoal)
        model = decision.model
        wrong = [
            name
            for name in model.state_names
            if name not in (self.subgoal, decision.state, model.state_names[model.goal])
        ]
        return Subgoal(str(self.rng.choice(wrong))) if wrong else None


class SparseUser(HelpfulUser):
    """A skipping teacher: answers only with probability ``rate`` (then helpfully)."""

    def __init__(self, subgoal: str, episodes: Container[int], rate: float, seed: int) -> None:
        super().__init__(subgoal, episodes)
        if not 0 <= rate <= 1:
            raise ValueError(f"rate must be in [0, 1], got {rate}")
        self.rate = rate
        self.rng = np.random.default_rng(seed)

    def command(self, decision: Decision) -> Command | None:
        if not self.wants(decision) or self.rng.random() >= self.rate:
            return None
        return Subgoal(self.subgoal)


class ConflictingUser(HelpfulUser):
    """A user whose preference conflicts with the task: it insists on a subgoal whose detour
    costs more of the task value than the bounds let a user take (``theory.md`` section 4,
    "what the user can still change"). A bounded learner should refuse it."""


def goal_distances(model: OptionModel) -> np.ndarray:
    """Shortest duration from every via point to the goal (``inf`` where unreachable)."""
    dist = np.full(model.n_states, np.inf)
    dist[model.goal] = 0.0
    for state in range(model.n_states):
        if state == model.goal:
            continue
        try:
            route = model.route(state, model.goal)
        except ValueError:
            continue
        node, total = state, 0.0
        for action in route:
            total += float(model.duration[node, action])
            node = int(model.next_state[node, action])
        dist[state] = total
    return dist


class AdversarialUser:
    """Commands a loop ``a <-> b`` and discourages every goal-ward option, in active episodes.

    At each decision: at ``a`` (or ``b``) it commands the other one; elsewhere, if the
    proposed option gets closer to the goal (shorter remaining duration) it discourages
    it; otherwise it sends the robot to ``a``. It never stops within an active episode.
    """

    def __init__(self, a: str, b: str, episodes: Container[int]) -> None:
        if a == b:
            raise CommandError(f"a loop needs two different via points, got {a!r} twice")
        self.a, self.b = a, b
        self.episodes = episodes
        self._model: OptionModel | None = None
        self._dist = np.zeros(0)

    def command(self, decision: Decision) -> Command | None:
        if decision.episode not in self.episodes:
            return None
        if decision.state == self.a:
            return Subgoal(self.b)
        if decision.state == self.b:
            return Subgoal(self.a)
        model = decision.model
        state = model.state_index(decision.state)
        proposed = _option(model, decision.proposed)
        if self._model is not model:
            self._model, self._dist = model, goal_distances(model)
        dist = self._dist
        if model.mask[state, proposed] and dist[model.next_state[state, proposed]] < dist[state]:
            return Discourage(decision.proposed)
        return Subgoal(self.a)


def _option(model: OptionModel, name: str) -> int:
    primitive, _, target = name.partition("->")
    return model.action_index(primitive, target)
