"""The world beside the plan: slow floor and doors that may be shut.

The option model of a map (:func:`envs.smdp.build_option_model`) is its *plan*: the floor
plan's geometry, every door open, every cell at full speed. A map with ``~`` slow floor or
``+`` doors (``docs/maps.md``, "The world") also has a *world*, which the envs execute and
time: :class:`World` runs an option's planned path through it (one piece of code for
:class:`envs.navigation.ViaPointNavEnv` and :class:`envs.deep_nav.DeepNavEnv`), and
:func:`build_world_model` is the exact stochastic option model of that world, the reference
every learner is measured against and the model ``ugrl guarantee`` reports ``H_w`` of.

Semantics (``docs/maps.md``):

* a path's time is the sum of its pieces' lengths over ``speed``, times ``1 / slow_speed``
  on pieces whose cell is slow floor;
* a door is a 4-connected group of door cells, shut for a whole episode with probability
  ``door_shut_p``, independently of the other doors; a shut door is a wall;
* the robot learns a door's state when a point of the path it drives comes within
  ``door_sight`` cells of the door, or when the door stops it;
* an option whose path comes within ``clearance`` of a shut door (the supervisor's rule
  with the door a wall) turns back at the last safe point before it, or where it sees the
  door if earlier, and drives back to its via point: the option ends where it began, after
  the time there and back (at least ``refusal_duration``, the time of a refused option).
"""

from __future__ import annotations

import dataclasses
import functools
import itertools
import math
from collections.abc import Iterator
from dataclasses import dataclass, field

import numpy as np
import scipy.sparse as sp
import scipy.sparse.linalg as spla
from scipy import ndimage

from envs.maps import GridMap
from envs.smdp import OptionModel, Outcomes
from envs.smdp_values import greedy_policy, scaled_task, task_q_values
from envs.supervisor import SafetySupervisor, densify, round_cells

PLANS: tuple[str, ...] = ("floor", "true_expected")
"""``env.plan``: the floor plan's geometry durations (doors open, full speed), or each
option's true expected duration in the world (doors drawn with ``door_shut_p``, nothing
known; next states as planned), for ablation."""

MAX_WORLD_STATES = 50_000
"""Most states (via point x known door states) :func:`build_world_model` enumerates."""

UNKNOWN, OPEN, SHUT = 0, 1, 2
"""What the robot knows of a door (the codes of a knowledge vector)."""
_CODE = "?os"

_NEVER = np.iinfo(np.int64).max // 4
"""Index of an event (seeing, being stopped by a door) that never happens along a path."""


def check_world(slow_speed: float, door_shut_p: float, door_sight: float, plan: str) -> None:
    """Raise ``ValueError`` naming the first world setting out of its range."""
    if not (math.isfinite(slow_speed) and 0.0 < slow_speed <= 1.0):
        raise ValueError(
            f"env.slow_speed must be in (0, 1] (a fraction of speed), got {slow_speed}"
        )
    if not (math.isfinite(door_shut_p) and 0.0 <= door_shut_p <= 1.0):
        raise ValueError(f"env.door_shut_p must be a probability in [0, 1], got {door_shut_p}")
    if not (math.isfinite(door_sight) and door_sight >= 0.0):
        raise ValueError(f"env.door_sight must be >= 0 cells, got {door_sight}")
    if plan not in PLANS:
        raise ValueError(f"env.plan must be one of {', '.join(PLANS)}, got {plan!r}")


@dataclass(frozen=True)
class WorldSettings:
    """What the world adds to the plan's settings (the ``env`` section's names)."""

    slow_speed: float = 0.5
    door_shut_p: float = 0.5
    door_sight: float = 3.0
    refusal_duration: float = 1.0

    def __post_init__(self) -> None:
        check_world(self.slow_speed, self.door_shut_p, self.door_sight, "floor")
        if not self.refusal_duration > 0:  # a turn on the spot must take time (gamma ** tau < 1)
            raise ValueError(f"refusal_duration must be > 0, got {self.refusal_duration}")


@dataclass(frozen=True, eq=False)
class Trace:
    """A path, densified (:func:`envs.supervisor.densify`), with what happens where along
    it in the world (:meth:`World.trace`)."""

    dense: np.ndarray
    time: np.ndarray
    """World time to reach each dense point from the path's start."""
    block: np.ndarray
    """Per door: first dense index unsafe with that door shut (``_NEVER``: none)."""
    seen: np.ndarray
    """Per door: first dense index within ``door_sight`` of the door (``_NEVER``: none)."""

    @property
    def relevant(self) -> np.ndarray:
        """The doors this option can see or be stopped by."""
        return np.flatnonzero((self.block < _NEVER) | (self.seen < _NEVER))


@dataclass(frozen=True)
class Execution:
    """An option executed in the world."""

    next_state: int
    duration: float
    revealed: np.ndarray
    """``bool`` per door: the doors whose state the robot saw on the way."""
    path: np.ndarray
    """The points driven (there, and back if the option turned)."""
    turned: bool


def _first(hits: np.ndarray) -> int:
    """Index of the first ``True`` of ``hits``, ``_NEVER`` when none."""
    return int(np.argmax(hits)) if hits.any() else _NEVER


class World:
    """A map's world beside its plan ``model`` (the floor-plan option model of ``gmap``).

    Built once per (map, settings) by :meth:`of`; :meth:`draw` draws an episode's doors,
    :meth:`execute` runs one option. With no doors, nothing is drawn from the rng.
    """

    def __init__(
        self,
        gmap: GridMap,
        model: OptionModel,
        clearance: float,
        speed: float,
        settings: WorldSettings,
    ) -> None:
        self.gmap = gmap
        self.model = model
        self.settings = settings
        self.doors = gmap.door_groups()
        walls = gmap.walls
        self._unsafe_with = []
        distance_to = []
        for d in range(len(self.doors)):
            door = gmap.door_mask([d])
            self._unsafe_with.append(~SafetySupervisor(walls | door, clearance).safe)
            distance_to.append(np.asarray(ndimage.distance_transform_edt(~door)))
        self._distance_to = distance_to
        self._rate = np.where(gmap.slow, 1.0 / (speed * settings.slow_speed), 1.0 / speed)
        self._traces = {key: self.trace(path) for key, path in model.paths.items()}
        vias = np.array([gmap.via_points[n] for n in model.state_names], dtype=np.int64)
        self._sight = np.array(
            [[dist[r, c] <= settings.door_sight for dist in distance_to] for r, c in vias],
            dtype=bool,
        ).reshape(len(vias), len(self.doors))

    @classmethod
    def of(
        cls,
        gmap: GridMap,
        model: OptionModel,
        clearance: float,
        speed: float,
        settings: WorldSettings,
    ) -> World:
        """The world of ``gmap`` under ``settings``, made once per plan model and shared."""
        key = (id(model), gmap.slow.tobytes(), gmap.doors.tobytes(), clearance, speed, settings)
        if key not in _WORLDS:
            if len(_WORLDS) >= _WORLDS_SIZE:
                _WORLDS.pop(next(iter(_WORLDS)))
            _WORLDS[key] = cls(gmap, model, clearance, speed, settings)
        return _WORLDS[key]

    def trace(self, path: np.ndarray) -> Trace:
        """What happens along ``path`` (a supervisor-checked ``(k, 2)`` path): its world
        time to each quarter-cell point, and where each door is seen and stops it."""
        dense, _ = densify(path)
        mid = round_cells((dense[1:] + dense[:-1]) / 2.0)
        pieces = np.hypot(*np.diff(dense, axis=0).T) * self._rate[mid[:, 0], mid[:, 1]]
        cells = round_cells(dense)
        rows, cols = cells[:, 0], cells[:, 1]
        sight = self.settings.door_sight
        return Trace(
            dense,
            np.concatenate([[0.0], np.cumsum(pieces)]),
            np.array([_first(unsafe[rows, cols]) for unsafe in self._unsafe_with], np.int64),
            np.array([_first(dist[rows, cols] <= sight) for dist in self._distance_to], np.int64),
        )

    @property
    def n_doors(self) -> int:
        return len(self.doors)

    @functools.cached_property
    def slow_fraction(self) -> np.ndarray:
        """Per plan option ``(state, action)``: the fraction of its path's length on slow
        floor (0 on inapplicable options); what the deep agent sees of a path's rugs."""
        out = np.zeros_like(self.model.duration)
        for (s, a), trace in self._traces.items():
            steps = np.hypot(*np.diff(trace.dense, axis=0).T)
            mid = round_cells((trace.dense[1:] + trace.dense[:-1]) / 2.0)
            total = steps.sum()
            slow = steps[self.gmap.slow[mid[:, 0], mid[:, 1]]].sum()
            out[s, a] = slow / total if total > 0 else 0.0
        return out

    @functools.cached_property
    def meets(self) -> np.ndarray:
        """``bool`` per plan option and door, ``(n_states, n_actions, n_doors)``: the door,
        shut, stops the option (its path comes within ``clearance`` of it)."""
        out = np.zeros((*self.model.duration.shape, self.n_doors), dtype=bool)
        for (s, a), trace in self._traces.items():
            out[s, a] = trace.block < _NEVER
        return out

    def draw(self, rng: np.random.Generator) -> np.ndarray:
        """An episode's doors: ``bool`` per door, ``True`` when shut."""
        if not self.doors:
            return np.zeros(0, dtype=bool)
        return rng.random(self.n_doors) < self.settings.door_shut_p

    def draws(self) -> list[tuple[float, np.ndarray]]:
        """Every episode's doors with its probability (:meth:`draw`'s outcomes; those of
        probability 0 left out): what an exact evaluation of a policy goes through."""
        p = self.settings.door_shut_p
        out = []
        for bits in itertools.product((False, True), repeat=self.n_doors):
            chance = math.prod(p if b else 1.0 - p for b in bits)
            if chance > 0.0:
                out.append((chance, np.array(bits, dtype=bool)))
        return out

    def in_sight(self, state: int) -> np.ndarray:
        """``bool`` per door: the doors within ``door_sight`` of via point ``state``."""
        return self._sight[state].copy()

    def execute(self, state: int, action: int, shut: np.ndarray) -> Execution:
        """Run applicable option ``action`` from via point ``state`` with doors ``shut``."""
        target = int(self.model.next_state[state, action])
        return self.drive(self._traces[(state, action)], state, target, shut)

    def drive(self, trace: Trace, state: int, target: int, shut: np.ndarray) -> Execution:
        """Drive the path of ``trace`` from via point ``state`` towards ``target`` with
        doors ``shut``: to ``target``, or back to ``state`` from before a shut door."""
        blocking = shut & (trace.block < _NEVER)
        if not blocking.any():
            end = len(trace.dense) - 1
            return Execution(target, float(trace.time[end]), trace.seen <= end, trace.dense, False)
        turn = max(0, int(min(trace.seen[blocking].min(), trace.block[blocking].min() - 1)))
        revealed = (trace.seen <= turn) | (blocking & (trace.block - 1 <= turn))
        there = trace.dense[: turn + 1]
        return Execution(
            state,
            max(2.0 * float(trace.time[turn]), self.settings.refusal_duration),
            revealed,
            np.vstack([there, there[::-1]]),
            True,
        )

    def outcomes(
        self, state: int, action: int, known: np.ndarray
    ) -> Iterator[tuple[float, Execution, np.ndarray]]:
        """Every outcome of an option given the knowledge vector ``known`` (codes
        ``UNKNOWN``, ``OPEN``, ``SHUT`` per door): ``(probability, execution, new
        knowledge)``, the unknown doors it can meet drawn independently with
        ``door_shut_p``; outcomes of probability 0 are left out."""
        p = self.settings.door_shut_p
        relevant = self._traces[(state, action)].relevant
        unknown = [int(d) for d in relevant if known[d] == UNKNOWN]
        for bits in itertools.product((False, True), repeat=len(unknown)):
            prob = math.prod(p if b else 1.0 - p for b in bits)
            if prob == 0.0:
                continue
            shut = known == SHUT
            shut[unknown] = bits
            done = self.execute(state, action, shut)
            after = known.copy()
            after[done.revealed] = np.where(shut[done.revealed], SHUT, OPEN)
            yield prob, done, after

    def expected_durations(self) -> np.ndarray:
        """Each option's expected world duration with nothing known (``env.plan:
        true_expected``), 0 on inapplicable options."""
        out = np.zeros_like(self.model.duration)
        nothing = np.zeros(self.n_doors, dtype=np.int8)
        for s, a in self._traces:
            out[s, a] = sum(p * done.duration for p, done, _ in self.outcomes(s, a, nothing))
        return out

    def planned(self, plan: str) -> OptionModel:
        """The plan the envs observe and plan with: the floor plan, or ``true_expected``."""
        return self.model if plan == "floor" else self._true_expected

    @functools.cached_property
    def _true_expected(self) -> OptionModel:
        return dataclasses.replace(self.model, duration=self.expected_durations())

    @functools.cached_property
    def exact(self) -> WorldModel:
        """The exact stochastic option model of this world (:func:`build_world_model`)."""
        return build_world_model(self)

    def door_cells(self, doors: np.ndarray) -> np.ndarray:
        """The cell mask of the doors selected by ``doors`` (``bool`` per door)."""
        return self.gmap.door_mask(np.flatnonzero(doors).tolist())

    def door_names(self, doors: np.ndarray | list[int]) -> str:
        """``door 0 at (r, c)...`` for a message (each door by its first cell)."""
        return ", ".join(f"door {d} at {tuple(map(int, self.doors[d][0]))}" for d in doors)


_WORLDS: dict[tuple[object, ...], World] = {}
_WORLDS_SIZE = 1024
"""Worlds kept (FIFO), as many as ``envs.smdp`` keeps option models."""


# ------------------------------------------------------------------- the exact reference


@dataclass(frozen=True, eq=False)
class WorldModel:
    """The true stochastic option model of a world, exact for per-episode doors.

    A state is a via point with what the robot knows of every door (``"via-003[?s]"``: door
    0 unknown, door 1 seen shut), so a door stays shut for the whole episode: knowledge is
    part of the state, and an unknown door is shut with ``door_shut_p`` whatever else is
    known (doors are independent). The goal is one state whatever is known. ``model`` is an
    :class:`envs.smdp.OptionModel` with outcomes, so ``envs.smdp_values`` solves it.
    """

    world: World
    model: OptionModel
    via: np.ndarray
    """The via point (plan state) of each state."""
    starts: tuple[tuple[tuple[float, int], ...], ...]
    """Per via point: ``(probability, state)`` of what the robot knows when it stands there
    at an episode's start (the doors within sight of it)."""
    index: dict[tuple[int, bytes], int] = field(default_factory=dict, repr=False)
    """``(via point, knowledge bytes)`` -> state (the goal's knowledge is ``b""``)."""
    _durations: dict[float, np.ndarray] = field(default_factory=dict, repr=False)

    def state(self, via: int, shut: np.ndarray, seen: np.ndarray) -> int:
        """The state of the robot at ``via`` that has ``seen`` the doors of which ``shut``
        are shut (the envs' ``doors_known`` and ``doors_shut``)."""
        if via == self.world.model.goal:
            return self.model.goal
        return self.index[(via, knowledge(shut, seen).tobytes())]

    def values(self, gamma: float) -> np.ndarray:
        """The true optimal task value ``V_T*`` from each via point at an episode's start."""
        task = scaled_task(self.model, gamma)
        return self.per_via(np.where(task.reaching, np.exp(task.log_scale), 0.0))

    def durations(self, gamma: float) -> np.ndarray:
        """Expected duration of the task-optimal policy from each via point at an episode's
        start (``inf`` where shut doors may cut the goal off: that episode never ends);
        computed once per ``gamma`` (read-only)."""
        if gamma not in self._durations:
            policy = scaled_task(self.model, gamma).policy
            times = self.per_via(expected_durations(self.model, policy))
            times.setflags(write=False)
            self._durations[gamma] = times
        return self._durations[gamma]

    def plan_durations(self, gamma: float) -> np.ndarray:
        """Expected duration from each via point at an episode's start of the floor plan's
        planner executed in the world (``plan_ratio`` of ``ugrl evaluate-deep``): the
        task-optimal option of the plan, planned again with the doors seen shut as walls
        (the options they stop left out), blind to slow floor and to the chance a door is
        shut. ``inf`` where it may never arrive."""
        plan = self.world.model
        policies: dict[bytes, np.ndarray] = {}
        policy = np.zeros(self.model.n_states, dtype=np.int64)
        for (via, known), state in self.index.items():
            shut = np.frombuffer(known, dtype=np.int8) == SHUT
            key = shut.tobytes()
            if key not in policies:
                mask = plan.mask & ~self.world.meets[:, :, shut].any(axis=-1)
                blind = dataclasses.replace(plan, mask=mask, outcomes=None)
                policies[key] = greedy_policy(blind, task_q_values(blind, gamma))
            policy[state] = policies[key][via]
        return self.per_via(expected_durations(self.model, policy))

    def per_via(self, table: np.ndarray) -> np.ndarray:
        """A per-state table averaged over the start knowledge of each via point (the
        goal's entry is the goal state's)."""
        out = np.array([sum(p * table[s] for p, s in starts) for starts in self.starts])
        out[self.world.model.goal] = table[self.model.goal]
        return out


def build_world_model(world: World, goal_reward: float | None = None) -> WorldModel:
    """The exact stochastic option model of ``world`` (see :class:`WorldModel`).

    States are enumerated from every via point's start knowledge; raises ``ValueError``
    when there are more than :data:`MAX_WORLD_STATES` (too many doors for the exact model).
    """
    plan = world.model
    n_doors, goal_via = world.n_doors, plan.goal
    index: dict[tuple[int, bytes], int] = {}
    keys: list[tuple[int, np.ndarray]] = []

    def state_of(via: int, known: np.ndarray) -> int:
        key = (via, b"" if via == goal_via else known.tobytes())
        if key not in index:
            if len(index) >= MAX_WORLD_STATES:
                raise ValueError(
                    f"map {world.gmap.name!r}: the exact world model has more than "
                    f"{MAX_WORLD_STATES} states (via points x known doors) with "
                    f"{n_doors} doors; use fewer doors"
                )
            index[key] = len(keys)
            keys.append((via, known))
        return index[key]

    p = world.settings.door_shut_p
    starts = []
    for via in range(plan.n_states):
        sight = np.flatnonzero(world.in_sight(via))
        ways = []
        for bits in itertools.product((False, True), repeat=len(sight)):
            chance = math.prod(p if b else 1.0 - p for b in bits)
            if chance > 0.0:
                known = np.zeros(n_doors, dtype=np.int8)
                known[sight] = np.where(bits, SHUT, OPEN)
                ways.append((chance, state_of(via, known)))
        starts.append(tuple(ways))
    table: dict[tuple[int, int], dict[tuple[int, float], float]] = {}
    done = 0
    while done < len(keys):  # keys grow as new knowledge is reached
        via, known = keys[done]
        if via != goal_via:
            for a in map(int, np.flatnonzero(plan.mask[via])):
                merged: dict[tuple[int, float], float] = {}
                for chance, run, after in world.outcomes(via, a, known):
                    key = (state_of(run.next_state, after), run.duration)
                    merged[key] = merged.get(key, 0.0) + chance
                table[(done, a)] = merged
        done += 1
    n, m = len(keys), plan.n_actions
    k = max([1, *(len(v) for v in table.values())])
    prob = np.zeros((n, m, k))
    nxt = np.full((n, m, k), -1, dtype=np.int64)
    dur = np.zeros((n, m, k))
    mask = np.zeros((n, m), dtype=bool)
    for (s, a), merged in table.items():
        mask[s, a] = True
        for j, ((t, tau), q) in enumerate(merged.items()):
            prob[s, a, j], nxt[s, a, j], dur[s, a, j] = q, t, tau
    nominal = np.argmax(prob, axis=-1)[..., None]
    names = tuple(
        plan.state_names[via] + ("" if via == goal_via else f"[{_code(known)}]")
        for via, known in keys
    )
    start = max(starts[plan.start])[1]
    model = OptionModel(
        state_names=names,
        mask=mask,
        next_state=np.where(mask, np.take_along_axis(nxt, nominal, -1)[..., 0], -1),
        duration=np.where(mask, np.take_along_axis(dur, nominal, -1)[..., 0], 0.0),
        start=start,
        goal=index[(goal_via, b"")],  # made with the start knowledge of the goal
        goal_reward=plan.goal_reward if goal_reward is None else goal_reward,
        outcomes=Outcomes(prob, nxt, dur),
        action_labels=tuple(plan.action_name(a) for a in range(m)),
    )
    return WorldModel(world, model, np.array([v for v, _ in keys]), tuple(starts), index)


def knowledge(shut: np.ndarray, seen: np.ndarray) -> np.ndarray:
    """The knowledge vector (``UNKNOWN``, ``OPEN``, ``SHUT`` per door) of a robot that has
    ``seen`` the doors of which ``shut`` are shut."""
    return np.where(seen, np.where(shut, SHUT, OPEN), UNKNOWN).astype(np.int8)


def _code(known: np.ndarray) -> str:
    return "".join(_CODE[int(c)] for c in known)


def expected_durations(model: OptionModel, policy: np.ndarray) -> np.ndarray:
    """Expected time to the goal following ``policy`` (an option per state) from every state:
    ``inf`` where the goal is not reached with probability 1, 0 at the goal."""
    out = model.outcome_table
    n = model.n_states
    rows = np.arange(n)
    prob, nxt, dur = (
        out.prob[rows, policy],
        out.next_state[rows, policy],
        out.duration[rows, policy],
    )
    possible = (prob > 0) & model.mask[rows, policy][:, None]
    target = np.maximum(nxt, 0)
    reaches = rows == model.goal  # some run of the policy gets to the goal from here
    while (more := ~reaches & (possible & reaches[target]).any(axis=-1)).any():
        reaches |= more
    stuck = ~reaches  # some run of the policy gets where the goal is out of reach
    while (more := ~stuck & (possible & stuck[target]).any(axis=-1)).any():
        stuck |= more
    finite = ~stuck
    times = np.full(n, np.inf)
    times[model.goal] = 0.0
    solve = np.flatnonzero(finite & (rows != model.goal))
    if len(solve):  # (I - P) T = E[tau] over the states whose every run ends at the goal
        column = np.full(n, -1)
        column[solve] = np.arange(len(solve))
        inner = possible[solve] & (column[target[solve]] >= 0)
        i, j = np.nonzero(inner)
        step = sp.csr_matrix(
            (prob[solve][i, j], (i, column[target[solve]][i, j])), shape=(len(solve),) * 2
        )
        system = sp.identity(len(solve), format="csc") - step.tocsc()
        times[solve] = spla.spsolve(system, (prob[solve] * dur[solve]).sum(axis=-1))
    return times


def door_only_warning(world: World) -> str | None:
    """A warning when the goal is reachable from the start only through doors (naming the
    doors each of which alone cuts it off), ``None`` otherwise."""
    gmap = world.gmap
    if not world.doors:
        return None
    start, goal = gmap.via_points[gmap.start], gmap.via_points[gmap.goal]

    def connected(closed: np.ndarray) -> bool:
        labels, _ = ndimage.label(~(gmap.walls | closed))
        return bool(labels[start] == labels[goal])

    if connected(gmap.doors):
        return None
    alone = [d for d in range(world.n_doors) if not connected(gmap.door_mask([d]))]
    names = world.door_names(alone) if alone else "the doors together"
    return (
        f"map {gmap.name!r}: the goal {gmap.goal!r} is reachable from {gmap.start!r} only through "
        f"doors ({names}); an episode in which they are shut cannot succeed: the robot turns "
        "back at each shut door and the episode is truncated after env.max_options options"
    )
