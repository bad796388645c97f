"""The SMDP of a map: via points as states, controller options as actions.

The gymnasium env, exact value iteration, route planning for subgoal commands and the
evaluation all read one :class:`OptionModel`, so the option semantics (applicability,
duration, next state) are defined in a single place.

An option may have several *outcomes* (probability, next state, duration): a pickup that
fails and returns the task to searching, a search that must be repeated. The planned
navigation model is the one-outcome case; :attr:`OptionModel.outcome_table` gives every
model in the outcome form, so value iteration, ``W``, ``H_w`` and policy evaluation
(:mod:`envs.smdp_values`) have one code path for both.
"""

from __future__ import annotations

import functools
import hashlib
import heapq
from collections.abc import Sequence
from dataclasses import dataclass, field

import numpy as np

from envs.harmonic import HarmonicController
from envs.line import LineController
from envs.maps import GridMap, MapError
from envs.supervisor import SafetySupervisor

PRIMITIVES: tuple[str, ...] = ("harmonic", "line")


def masked_max(q: np.ndarray, mask: np.ndarray) -> np.ndarray:
    """Max of ``q`` over applicable actions (last axis); 0 where no action applies (terminal)."""
    masked = np.where(mask, q, -np.inf)
    best = masked.max(axis=-1)
    return np.where(mask.any(axis=-1), best, 0.0)


def path_length(path: np.ndarray) -> float:
    """Euclidean length of a ``(k, 2)`` path, in cells."""
    return float(np.linalg.norm(np.diff(path, axis=0), axis=1).sum())


@dataclass(frozen=True, eq=False)
class Outcomes:
    """Outcomes of every (state, option): arrays ``(n_states, n_actions, k)``.

    ``prob[s, a]`` sums to 1 over ``k`` on applicable options (0 elsewhere); an outcome
    with probability 0 is padding. Durations of possible outcomes are > 0, so every policy's
    discount ``gamma ** T`` goes to 0 (the telescoping of ``theory.md`` section 4 needs it).
    """

    prob: np.ndarray
    next_state: np.ndarray
    duration: np.ndarray

    @property
    def k(self) -> int:
        return int(self.prob.shape[-1])

    def validate(self, mask: np.ndarray, n_states: int) -> None:
        """Raise ``ValueError`` naming the first inconsistent (state, option)."""
        shape = (*mask.shape, self.k)
        for name in ("prob", "next_state", "duration"):
            if getattr(self, name).shape != shape:
                raise ValueError(
                    f"outcome {name} has shape {getattr(self, name).shape}, expected {shape}"
                )
        possible = self.prob > 0
        problems = [
            (self.prob < 0, "a negative probability"),
            (possible & ((self.next_state < 0) | (self.next_state >= n_states)), "no next state"),
            (possible & ~(self.duration > 0), "a duration that is not > 0"),
            (possible & ~mask[..., None], "an outcome on an inapplicable option"),
        ]
        for bad, what in problems:
            if bad.any():
                s, a, _ = np.argwhere(bad)[0]
                raise ValueError(f"option {a} in state {s} has {what}")
        total = self.prob.sum(axis=-1)
        off = mask & ~np.isclose(total, 1.0, rtol=0.0, atol=1e-9)
        if off.any():
            s, a = np.argwhere(off)[0]
            raise ValueError(
                f"outcome probabilities of option {a} in state {s} sum to {total[s, a]:.6g}, not 1"
            )

    def sample(self, state: int, action: int, rng: np.random.Generator) -> tuple[int, float]:
        """One outcome ``(next state, duration)``; a one-outcome option draws no randomness."""
        prob = self.prob[state, action]
        if self.k == 1:
            index = 0
        else:
            index = min(
                int(np.searchsorted(np.cumsum(prob), rng.random(), side="right")), self.k - 1
            )
            while prob[index] <= 0:  # rounding at the top of the cumulative sum
                index -= 1
        return int(self.next_state[state, action, index]), float(
            self.duration[state, action, index]
        )


@dataclass(frozen=True, eq=False)
class OptionModel:
    """An SMDP: ``mask`` per (state, option) and its outcomes.

    ``next_state`` and ``duration`` are the *nominal* outcome (the only one of a
    deterministic model; the most likely one otherwise), which Dijkstra routes and greedy
    rollouts read; ``outcomes`` (``None``: the nominal one with probability 1) is what
    value iteration, ``W`` and the envs' sampling read, through :attr:`outcome_table`.

    Option ``a`` targets via point ``a % n_states`` with primitive ``PRIMITIVES[a // n_states]``
    (unless ``action_labels`` names the options, as a model read from JSON does).
    The goal is terminal: no option applies there.
    """

    state_names: tuple[str, ...]
    mask: np.ndarray
    next_state: np.ndarray
    duration: np.ndarray
    start: int
    goal: int
    goal_reward: float
    paths: dict[tuple[int, int], np.ndarray] = field(default_factory=dict)
    outcomes: Outcomes | None = None
    action_labels: tuple[str, ...] = ()

    def __post_init__(self) -> None:
        if self.outcomes is not None:
            self.outcomes.validate(self.mask, self.n_states)
        if self.action_labels and len(self.action_labels) != self.n_actions:
            raise ValueError(
                f"{len(self.action_labels)} action labels for {self.n_actions} options"
            )

    @property
    def n_states(self) -> int:
        return len(self.state_names)

    @property
    def deterministic(self) -> bool:
        """True when every option has a single possible outcome."""
        return self.outcomes is None or bool(((self.outcomes.prob > 0).sum(axis=-1) <= 1).all())

    @property
    def outcome_table(self) -> Outcomes:
        """The outcomes; for a deterministic model the nominal one with probability 1."""
        if self.outcomes is not None:
            return self.outcomes
        return Outcomes(
            prob=self.mask[..., None].astype(float),
            next_state=self.next_state[..., None],
            duration=self.duration[..., None],
        )

    def sample(self, state: int, action: int, rng: np.random.Generator) -> tuple[int, float]:
        """One outcome ``(next state, duration)`` of an applicable option; a deterministic
        model returns the nominal one without drawing from ``rng`` (seeded runs unchanged)."""
        if self.outcomes is None:
            return int(self.next_state[state, action]), float(self.duration[state, action])
        return self.outcomes.sample(state, action, rng)

    @property
    def n_actions(self) -> int:
        return int(self.mask.shape[1])

    def action_name(self, action: int) -> str:
        if self.action_labels:
            return self.action_labels[action]
        primitive, target = divmod(action, self.n_states)
        return f"{PRIMITIVES[primitive]}->{self.state_names[target]}"

    def action_index(self, primitive: str, target: str) -> int:
        if primitive not in PRIMITIVES:
            raise KeyError(f"unknown primitive {primitive!r}; known: {', '.join(PRIMITIVES)}")
        if target not in self.state_names:
            raise KeyError(f"unknown via point {target!r}; known: {', '.join(self.state_names)}")
        return PRIMITIVES.index(primitive) * self.n_states + self.state_names.index(target)

    def state_index(self, name: str) -> int:
        if name not in self.state_names:
            raise KeyError(f"unknown via point {name!r}; known: {', '.join(self.state_names)}")
        return self.state_names.index(name)

    @property
    def stranded(self) -> tuple[int, ...]:
        """Non-goal states where no option applies: an episode there cannot go on, and no
        guarantee is claimed from them."""
        return tuple(s for s, row in enumerate(self.mask) if s != self.goal and not row.any())

    @functools.cached_property
    def starts(self) -> tuple[int, ...]:
        """States an episode can start from: every one but the goal and the stranded ones
        (the envs' random starts), found once per model."""
        excluded = {*self.stranded, self.goal}
        return tuple(s for s in range(self.n_states) if s not in excluded)

    def task_reward(self, gamma: float) -> np.ndarray:
        """Goal-only task reward per (state, option), valued at the option's start.

        ``R`` arrives when an option ends at the goal, so it is worth ``R * gamma ** tau``
        when the option begins (in expectation over the outcomes); a route of total
        duration ``T`` is worth ``R * gamma ** T``.
        """
        out = self.outcome_table
        arrives = (out.prob > 0) & (out.next_state == self.goal)
        worth = np.where(arrives, out.prob * self.goal_reward * gamma**out.duration, 0.0)
        return np.where(self.mask, worth.sum(axis=-1), 0.0)

    def route(self, source: int, target: int) -> list[int]:
        """Options of the shortest-duration route from ``source`` to ``target`` (Dijkstra).

        Raises ``ValueError`` when ``target`` cannot be reached; an empty list when equal.
        The goal is terminal, so routes never pass through it.
        """
        best: dict[int, float] = {source: 0.0}
        via: dict[int, tuple[int, int]] = {}
        frontier = [(0.0, source)]
        while frontier:
            cost, state = heapq.heappop(frontier)
            if state == target:
                break
            if cost > best[state]:
                continue
            for action in map(int, np.flatnonzero(self.mask[state])):
                nxt = int(self.next_state[state, action])
                new_cost = cost + float(self.duration[state, action])
                if new_cost < best.get(nxt, np.inf):
                    best[nxt] = new_cost
                    via[nxt] = (state, action)
                    heapq.heappush(frontier, (new_cost, nxt))
        if target not in best:
            raise ValueError(
                f"no route from {self.state_names[source]} to {self.state_names[target]}"
            )
        actions: list[int] = []
        node = target
        while node != source:
            node, action = via[node]
            actions.append(action)
        return actions[::-1]


def build_option_model(
    gmap: GridMap,
    clearance: float = 1.0,
    option_range: float = 30.0,
    speed: float = 1.0,
    goal_reward: float = 1.0,
    *,
    cached: bool = True,
) -> OptionModel:
    """Plan every (via point, primitive, target) option of ``gmap`` through the supervisor.

    An option is applicable when its controller finds a path that the safety supervisor
    accepts and that is at most ``option_range`` cells long (**choice**: controllers act
    within a limited range, so tasks need sequences of via points, as in the paper).
    Cached on the map's content and the parameters: repeated envs on one map share one model;
    ``cached=False`` plans it again, outside the cache (what a benchmark times).
    """
    if not cached:
        return _build(gmap, clearance, option_range, speed, goal_reward)
    key = (_fingerprint(gmap), clearance, option_range, speed, goal_reward)
    if key not in _MODEL_CACHE:
        if len(_MODEL_CACHE) >= _MODEL_CACHE_SIZE:
            _MODEL_CACHE.pop(next(iter(_MODEL_CACHE)))
        _MODEL_CACHE[key] = _build(gmap, clearance, option_range, speed, goal_reward)
    return _MODEL_CACHE[key]


_MODEL_CACHE_SIZE = 1024
"""Option models kept (FIFO): more than any config's maps, so an env per process and its copies
(``train.n_envs``) build each map's model once."""
_MODEL_CACHE: dict[tuple[str, float, float, float, float], OptionModel] = {}


def _fingerprint(gmap: GridMap) -> str:
    digest = hashlib.sha256(np.ascontiguousarray(gmap.walls).tobytes())
    digest.update(repr((gmap.shape, list(gmap.via_points.items()), gmap.start, gmap.goal)).encode())
    return digest.hexdigest()


_RANGE_SLACK = 1e-6
"""Cells added to ``option_range`` before a target is ruled out by its straight-line distance:
far above the rounding of a path's length, far below a cell."""


def _build(
    gmap: GridMap,
    clearance: float,
    option_range: float,
    speed: float,
    goal_reward: float,
) -> OptionModel:
    if speed <= 0 or option_range <= 0:
        raise ValueError(f"speed and option_range must be > 0, got {speed}, {option_range}")
    supervisor = SafetySupervisor(gmap.walls, clearance)
    for name, cell in gmap.via_points.items():
        if not supervisor.safe[cell]:
            raise MapError(
                f"{gmap.where(f'via {name}')}: via point {name!r} at {cell} is within "
                f"env.clearance = {clearance} cells of a wall (map {gmap.name!r})"
            )
    harmonic = HarmonicController(supervisor)
    controllers: dict[str, HarmonicController | LineController] = {
        "harmonic": harmonic,
        "line": LineController(supervisor),
    }
    names = gmap.via_names
    n = len(names)
    mask = np.zeros((n, 2 * n), dtype=bool)
    next_state = np.full((n, 2 * n), -1, dtype=np.int64)
    duration = np.zeros((n, 2 * n))
    goal = gmap.index_of(gmap.goal)
    cells = np.array([gmap.via_points[name] for name in names], dtype=np.float64)
    gap = cells[:, None, :] - cells[None, :, :]
    # Every path from s to t is at least |t - s| long: no controller is asked for a target
    # farther than the range (the slack keeps every option whose path length rounds to it).
    near = np.hypot(gap[..., 0], gap[..., 1]) <= option_range + _RANGE_SLACK
    # Target by target, so the harmonic potential of one target is kept only while the
    # paths to it are planned (each costs 16 bytes a cell: 4 GB for 256 targets at 1000x1000)
    found: dict[tuple[int, int], np.ndarray] = {}
    for t, target in enumerate(names):
        for p, primitive in enumerate(PRIMITIVES):
            for s, source in enumerate(names):
                if s == goal or t == s or not near[s, t]:
                    continue
                path = controllers[primitive].plan(gmap.via_points[source], gmap.via_points[target])
                if path is None:
                    continue
                length = path_length(path)
                if length > option_range:
                    continue
                a = p * n + t
                mask[s, a] = True
                next_state[s, a] = t
                duration[s, a] = length / speed
                found[(s, a)] = path
        harmonic.planner.forget(gmap.via_points[target])
    paths = dict(sorted(found.items()))  # in (state, option) order, as the tables
    return OptionModel(
        state_names=names,
        mask=mask,
        next_state=next_state,
        duration=duration,
        start=gmap.index_of(gmap.start),
        goal=goal,
        goal_reward=goal_reward,
        paths=paths,
    )


OptionSpec = tuple[str, str, Sequence[tuple[str, float, float]]]
"""``(state, option name, [(next state, probability, duration), ...])``."""


def model_from_options(
    states: Sequence[str],
    goal: str,
    options: Sequence[OptionSpec],
    goal_reward: float = 1.0,
    start: str | None = None,
) -> OptionModel:
    """A (stochastic) option model from named states and options, e.g. one read from JSON.

    Options with the same name share an action index (applicable only in the states that
    list them); the nominal outcome is the most likely one. Raises ``ValueError`` naming
    the problem (unknown state, options at the goal, duplicated option, bad outcome).
    """
    names = tuple(states)
    if len(set(names)) != len(names):
        raise ValueError("state names must be unique")
    index = {name: i for i, name in enumerate(names)}

    def state_of(name: str, what: str) -> int:
        if name not in index:
            listed = ", ".join(names[:20]) + (
                f", ... ({len(names)} in all)" if len(names) > 20 else ""
            )
            raise ValueError(f"{what} {name!r} is not a state; states: {listed}")
        return index[name]

    g = state_of(goal, "goal")
    labels = tuple(dict.fromkeys(option for _, option, _ in options))
    column = {label: a for a, label in enumerate(labels)}
    k = max([1, *(len(outcomes) for _, _, outcomes in options)])
    n, m = len(names), len(labels)
    mask = np.zeros((n, m), dtype=bool)
    prob = np.zeros((n, m, k))
    nxt = np.full((n, m, k), -1, dtype=np.int64)
    dur = np.zeros((n, m, k))
    for state, option, outcomes in options:
        s, a = state_of(state, "option state"), column[option]
        if s == g:
            raise ValueError(f"option {option!r} at the goal {goal!r}: the goal is terminal")
        if mask[s, a]:
            raise ValueError(f"option {option!r} is given twice in state {state!r}")
        if not outcomes:
            raise ValueError(f"option {option!r} in state {state!r} has no outcomes")
        mask[s, a] = True
        for j, (target, p, tau) in enumerate(outcomes):
            nxt[s, a, j] = state_of(target, f"next state of {option!r} in {state!r}")
            prob[s, a, j], dur[s, a, j] = float(p), float(tau)
    nominal = np.argmax(prob, axis=-1)[..., None]
    return OptionModel(
        state_names=names,
        mask=mask,
        next_state=np.where(mask, np.take_along_axis(nxt, nominal, -1)[..., 0], -1),
        duration=np.where(mask, np.take_along_axis(dur, nominal, -1)[..., 0], 0.0),
        start=state_of(start, "start") if start is not None else 0,
        goal=g,
        goal_reward=goal_reward,
        outcomes=Outcomes(prob, nxt, dur),
        action_labels=labels,
    )
