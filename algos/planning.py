"""Planning from what was experienced: a learned option model and prioritised sweeping.

The one-step learner carries a command's effect (or a newly found route) back by one option
per visit. Planning replays the learner's own experience through a model *learned from its
transitions* (never read from the map), so the change reaches every state that leads to it
before the next decision:

* :class:`LearnedOptionModel` counts the outcomes ``(next state, duration, task reward,
  terminated)`` of every executed (state, option): a deterministic option has one outcome,
  a stochastic one (a pickup that fails, a retried search) an empirical distribution.
* :class:`PrioritizedSweeping` (Moore & Atkeson 1993, "Prioritized sweeping: reinforcement
  learning with less data and less time", Machine Learning 13; Sutton & Barto 2018,
  section 8.4) keeps a priority per (state, option) and backs up the most urgent ones by
  feeding a modelled transition to the learner's own ``update``: one code path for real and
  planned experience, so ours updates ``Q_T`` and ``Q_C`` with the clamp exactly as in a real
  step (bounds from the current ``Q_T``), and every peer keeps its own learning rule.

Priorities (``planning`` backups per executed option at most, while above ``threshold``):

* after a backup of ``(s, a)`` that moved its values by ``d``, ``(s, a)`` itself keeps
  ``d (1 - alpha) / alpha`` (what a deterministic outcome still owes; ``alpha`` the learner's
  ``backup_step``: its ``alpha``, 1 for Advise) and, when ``(s, a)`` has several outcomes, ``d``;
* when the state values ``V(s) = max_a Q(s, a)`` of any planned table move by ``D``, every
  experienced predecessor ``(p, b)`` gets ``D * E[gamma ** tau ; s' = s | p, b]``, and, for a
  learner whose reward at ``s`` depends on the values at ``s`` (ours: the bounds come from
  ``Q_T(s, .)``), every other experienced option of ``s`` gets ``D``;
* a command changes the bias at the robot's state: every experienced option of that state is
  backed up (its advice term changed).

Exploration (Moore & Atkeson's "optimism in the face of uncertainty", in the behaviour only):
while exploring, an applicable option the model has never seen is assumed to return the
largest reward (at least 1), and that optimism is carried through the learned model by value
iteration, so the robot tries the untried options where it is and otherwise heads for the
nearest one: it finishes exploring the route a user sent it to instead of falling back to
the route it knew. Once no untried option is reachable, the exploring choice is the learner's
own. The learned tables, and so the greedy policy, hold only what was experienced. A command
settles that question where it is given: the user chose the option to take there, so the
robot does not try the alternatives the user has ruled on (it may still pass through on its
way to an untried option elsewhere).

Planned backups are not experience: the learner's ``updates`` counter (which TAMER's weight
anneals on) is restored after each sweep, and each planned backup goes to the learner's
``planned_update`` with the learned model: by default its ``update`` on one sampled outcome,
but for a learner whose update counts evidence a backup over every outcome (Advise: Bayesian
Q-learning's posterior mean moves, its counts do not). A deterministic
model draws no randomness, so a seeded run reproduces its tables bit for bit; several
outcomes are sampled from the planner's own generator.
"""

from __future__ import annotations

from collections.abc import Sequence
from dataclasses import dataclass, field
from typing import Protocol

import numpy as np

from algos.bias import BiasTable
from algos.transition import Transition


@dataclass
class _Outcomes:
    """The outcomes seen of one (state, option), with their counts."""

    transitions: list[Transition] = field(default_factory=list)
    counts: list[int] = field(default_factory=list)
    total: int = 0


class LearnedOptionModel:
    """Empirical outcomes of every executed (state, option).

    :param n_states: number of states of the option space.
    :param n_actions: number of options.
    :param gamma: discount per time unit (for the predecessor weights ``E[gamma ** tau]``).
    """

    def __init__(self, n_states: int, n_actions: int, gamma: float) -> None:
        self.n_states = n_states
        self.n_actions = n_actions
        self.gamma = gamma
        self.known = np.zeros((n_states, n_actions), dtype=bool)
        """Options executed at least once, per state."""
        self._outcomes: dict[tuple[int, int], _Outcomes] = {}
        self._known_actions: list[list[int]] = [[] for _ in range(n_states)]
        self._into: list[dict[tuple[int, int], float]] = [{} for _ in range(n_states)]
        """Per next state: experienced predecessors and their weight ``E[gamma**tau; s']``."""
        self._discount_sums: dict[tuple[int, int, int], float] = {}

    def observe(self, t: Transition) -> bool:
        """Record one executed option; True when it is a new outcome of ``(state, action)``."""
        key = (t.state, t.action)
        entry = self._outcomes.get(key)
        if entry is None:
            entry = self._outcomes[key] = _Outcomes()
            self.known[key] = True
            self._known_actions[t.state].append(t.action)
        outcome = (t.next_state, t.duration, t.reward, t.terminated)
        for index, seen in enumerate(entry.transitions):
            if (seen.next_state, seen.duration, seen.reward, seen.terminated) == outcome:
                entry.counts[index] += 1
                new = False
                break
        else:
            mask = np.array(t.next_mask, dtype=bool)
            mask.setflags(write=False)
            entry.transitions.append(t._replace(next_mask=mask))
            entry.counts.append(1)
            new = True
        entry.total += 1
        discount = 0.0 if t.terminated else self.gamma**t.duration
        triple = (t.state, t.action, t.next_state)
        self._discount_sums[triple] = self._discount_sums.get(triple, 0.0) + discount
        # Weights of every successor of (s, a) change with the new total: refresh them all.
        for nxt in {o.next_state for o in entry.transitions}:
            self._into[nxt][key] = self._discount_sums[(t.state, t.action, nxt)] / entry.total
        return new

    def outcomes(self, state: int, action: int) -> list[tuple[float, Transition]]:
        """``(probability, transition)`` of every outcome seen of ``(state, action)``."""
        entry = self._outcomes.get((state, action))
        if entry is None:
            return []
        return [(c / entry.total, t) for c, t in zip(entry.counts, entry.transitions, strict=True)]

    def stochastic(self, state: int, action: int) -> bool:
        """True when ``(state, action)`` has shown more than one outcome."""
        entry = self._outcomes.get((state, action))
        return entry is not None and len(entry.transitions) > 1

    def sample(self, state: int, action: int, rng: np.random.Generator) -> Transition:
        """One outcome, in proportion to its count; one outcome draws no randomness."""
        entry = self._outcomes[(state, action)]
        if len(entry.transitions) == 1:
            return entry.transitions[0]
        pick = rng.random() * entry.total
        for count, transition in zip(entry.counts, entry.transitions, strict=True):
            pick -= count
            if pick < 0:
                return transition
        return entry.transitions[-1]

    def known_actions(self, state: int) -> list[int]:
        """Options executed at least once in ``state``, in the order first seen."""
        return self._known_actions[state]

    def predecessors(self, state: int) -> dict[tuple[int, int], float]:
        """Experienced ``(p, b)`` that led to ``state``, with ``E[gamma ** tau ; s' = state]``."""
        return self._into[state]


class Plannable(Protocol):
    """What :class:`PrioritizedSweeping` needs of a learner (``MaskedEpsilonGreedy`` has it)."""

    mask: np.ndarray
    gamma: float
    updates: int
    state_coupled_rewards: bool
    """The reward at ``s`` depends on the learner's values at ``s`` (ours: the bounds), so a
    change of ``V(s)`` makes every option of ``s`` due."""

    def update(self, t: Transition) -> float: ...

    def planned_update(
        self, state: int, action: int, model: LearnedOptionModel, rng: np.random.Generator
    ) -> None:
        """Back up ``(state, action)`` from the learned model (``MaskedEpsilonGreedy``:
        ``update`` on one outcome sampled with ``rng``)."""
        ...

    @property
    def backup_step(self) -> float:
        """The fraction of the way to its target one backup moves an entry
        (``MaskedEpsilonGreedy``: ``alpha``)."""
        ...

    def planned_tables(self) -> tuple[np.ndarray, ...]:
        """The value tables planning keeps consistent (ours: ``Q_T`` and ``Q_C``)."""
        ...

    def state_values(self, state: int) -> tuple[float, ...]:
        """``V(state)`` of each planned table (0 where no option applies)."""
        ...

    def advice_table(self) -> BiasTable | None:
        """The bias table whose changes make a state's options due for a backup."""
        ...


class PrioritizedSweeping:
    """Prioritised sweeping over a :class:`LearnedOptionModel`, backing up through the
    learner's own ``update`` (see the module docstring for the priorities).

    :param learner: the learner to plan for; call :meth:`observe` after each real update.
    :param budget: planned backups per executed option at most (``>= 1``).
    :param threshold: priorities at or below this are not worth a backup.
    :param seed: seed of the generator that samples stochastic outcomes.
    """

    def __init__(
        self,
        learner: Plannable,
        budget: int,
        threshold: float = 1e-7,
        seed: int = 0,
    ) -> None:
        if budget < 1:
            raise ValueError(f"planning budget must be >= 1 backup per option, got {budget}")
        if threshold < 0:
            raise ValueError(f"planning threshold must be >= 0, got {threshold}")
        self.learner = learner
        self.budget = budget
        self.threshold = threshold
        n_states, n_actions = learner.mask.shape
        self.model = LearnedOptionModel(n_states, n_actions, learner.gamma)
        self.priority = np.zeros((n_states, n_actions))
        self.rng = np.random.default_rng([seed, 0x5EE9])
        self.backups = 0
        """Planned backups made so far."""
        self._tables = learner.planned_tables()
        self._values = [learner.state_values(s) for s in range(n_states)]
        self._seen_revision: list[tuple[int, int]] = [(0, 0)] * n_states
        """Per state: the bias table (its id) and its row's revision last seen."""
        self._busy = False
        self._commanded = np.zeros(n_states, dtype=bool)
        """States where a command was given: no exploration bonus there."""
        self._optimism = 1.0
        """The return assumed of an untried option: the largest task reward seen, at least 1
        (the goal reward of the navigation tasks), so it outranks every discounted return."""
        self._optimism_stale = True
        self._frontier = np.zeros(n_states, dtype=bool)
        """States from which the learned model reaches an untried option."""
        self._untried = np.zeros((n_states, n_actions), dtype=bool)
        self._v_opt = np.zeros(n_states)

    def explore_scores(self, state: int, candidates: np.ndarray, values: np.ndarray) -> np.ndarray:
        """``values`` of ``candidates`` in ``state`` for the exploring choice, unless an untried
        option is reachable in the learned model: then the optimistic values, so the robot
        tries the untried options of ``state`` or heads for the nearest one elsewhere. In a
        commanded state its own untried options are not tried (the user chose there)."""
        self._refresh_optimism()
        if not self._frontier[state]:
            return values
        optimistic = np.array([self._optimistic_q(state, int(a)) for a in candidates])
        if self._commanded[state]:
            optimistic = np.where(self.model.known[state, candidates], optimistic, -np.inf)
        return optimistic

    def _backup_terms(self, state: int, action: int) -> list[tuple[float, float, bool, int]] | None:
        """``None`` for an untried option (it returns the optimism), else its learned outcomes
        as ``(p * gamma ** tau, r, terminated, s')``."""
        if self._untried[state, action]:
            return None
        gamma = self.learner.gamma
        return [
            (p * gamma**t.duration, t.reward, t.terminated, t.next_state)
            for p, t in self.model.outcomes(state, action)
        ]

    def _optimistic_value(
        self, terms: list[tuple[float, float, bool, int]] | None, v: Sequence[float] | np.ndarray
    ) -> float:
        """``Q_opt`` of one option from its :meth:`_backup_terms`: the optimism if untried,
        else the model's expected ``gamma ** tau (r + V_opt(s'))``."""
        if terms is None:
            return self._optimism
        return sum(w * (r + (0.0 if end else v[nxt])) for w, r, end, nxt in terms)

    def _optimistic_q(self, state: int, action: int) -> float:
        return self._optimistic_value(self._backup_terms(state, action), self._v_opt)

    def _refresh_optimism(self) -> None:
        """After the model or the commanded states changed: which states can reach an untried
        option (outside the commanded states), and ``V_opt`` by value iteration on the learned
        model with every such option returning the optimistic ``_optimism``."""
        if not self._optimism_stale:
            return
        self._optimism_stale = False
        mask, n_states = self.learner.mask, self.learner.mask.shape[0]
        self._untried = mask & ~self.model.known & ~self._commanded[:, None]
        frontier: np.ndarray = np.asarray(self._untried.any(axis=1))
        successors = [
            [
                t.next_state
                for a in self.model.known_actions(s)
                for _, t in self.model.outcomes(s, a)
                if not t.terminated
            ]
            for s in range(n_states)
        ]
        for _ in range(n_states):  # one hop of reachability per round
            grown = frontier | np.array([bool(frontier[nxt].any()) for nxt in successors])
            if np.array_equal(grown, frontier):
                break
            frontier = grown
        self._frontier = frontier
        rows = [
            [self._backup_terms(s, a) for a in np.flatnonzero(mask[s]).tolist()]
            for s in range(n_states)
        ]
        v: list[float] = [0.0] * n_states
        for _ in range(10 * n_states):  # Gauss-Seidel sweeps to the fixed point
            moved = False  # relative to each value: a long route's value may be 1e-14
            for s, row in enumerate(rows):
                if row:
                    best = max(self._optimistic_value(terms, v) for terms in row)
                    moved = moved or abs(best - v[s]) > 1e-12 * abs(best)
                    v[s] = best
            if not moved:
                break
        self._v_opt = np.array(v, dtype=np.float64)

    def _entries(self, state: int, action: int) -> list[float]:
        return [table.item(state, action) for table in self._tables]

    def observe(self, t: Transition, before: tuple[float, ...]) -> None:
        """After the learner's real update of ``t`` (``before``: its planned-table entries of
        ``(t.state, t.action)`` before that update): learn the model, then sweep."""
        if self._busy:
            return
        new_outcome = self.model.observe(t)
        if new_outcome:  # an outcome is new with its reward, so no known one exceeds this
            self._optimism = max(self._optimism, t.reward)
            self._optimism_stale = True
        s, a = t.state, t.action
        self._owe(s, a, _moved(self._entries(s, a), before), force=new_outcome)
        bias = self.learner.advice_table()  # read each time: it may be attached later
        if bias is not None and (id(bias), bias.revision(s)) != self._seen_revision[s]:
            self._seen_revision[s] = (id(bias), bias.revision(s))
            if bias.counts[s].any() and not self._commanded[s]:
                self._commanded[s] = True
                self._optimism_stale = True
            for b in self.model.known_actions(s):
                self.priority[s, b] = np.inf
        self._propagate(s, a)
        self.sweep()

    def _owe(self, state: int, action: int, change: float, force: bool = False) -> None:
        """Priority ``(state, action)`` keeps after a backup that moved it by ``change``."""
        alpha = self.learner.backup_step
        owed = change * (1.0 - alpha) / alpha
        if self.model.stochastic(state, action):
            owed = max(owed, change)
        if force:
            owed = np.inf
        if owed > self.priority[state, action]:
            self.priority[state, action] = owed

    def _propagate(self, state: int, action: int) -> None:
        """Raise the priorities that a change of ``V(state)`` makes due."""
        values = self.learner.state_values(state)
        moved = _moved(values, self._values[state])
        self._values[state] = values
        if moved <= self.threshold:
            return
        priority = self.priority
        for (p, b), weight in self.model.predecessors(state).items():
            due = moved * weight
            if due > priority[p, b]:
                priority[p, b] = due
        if self.learner.state_coupled_rewards:
            for b in self.model.known_actions(state):
                if b != action and moved > priority[state, b]:
                    priority[state, b] = moved

    def sweep(self) -> int:
        """Back up the most urgent (state, option) pairs, ``budget`` at most; returns how many."""
        learner, priority = self.learner, self.priority
        n_actions = priority.shape[1]
        updates = learner.updates
        self._busy = True
        done = 0
        try:
            while done < self.budget:
                flat = int(priority.argmax())
                s, a = divmod(flat, n_actions)
                if priority[s, a] <= self.threshold:
                    break
                priority[s, a] = 0.0
                before = self._entries(s, a)
                learner.planned_update(s, a, self.model, self.rng)
                self._owe(s, a, _moved(self._entries(s, a), before))
                self._propagate(s, a)
                done += 1
        finally:
            self._busy = False
            learner.updates = updates
        self.backups += done
        return done


def _moved(after: Sequence[float], before: Sequence[float]) -> float:
    """The largest change of any table between two readings of the same entries."""
    return max([abs(x - y) for x, y in zip(after, before, strict=True)])
