"""The retrieval task's model: the navigation SMDP of a map times a task phase.

States are ``phase * n_via + via`` (phases ``seek``, ``found``, ``carry``); the options are
the map's navigation options plus ``search`` and ``pickup``, whose failures are calibrated
in PyBullet. :class:`envs.retrieval.RetrievalEnv` executes it, on the model or physically
(:mod:`envs.retrieval_robot`).
"""

from __future__ import annotations

import dataclasses
from dataclasses import dataclass

import numpy as np

from envs.maps import GridMap
from envs.smdp import OptionModel, Outcomes, build_option_model

PHASES: tuple[str, ...] = ("seek", "found", "carry")
"""Task phases: basket not located yet; located from this via point; carried."""
SEEK, FOUND, CARRY = range(3)

SEARCH_FAIL_P = 1 / 33
"""Probability that ``search`` at the basket's via point misses it: calibrated in PyBullet
(``scripts/calibrate_retrieval.py --seeds 30``: 0 misses in 31 searches, Laplace rule
``(0 + 1) / (31 + 2)``; ``docs/retrieval.md``)."""
PICKUP_FAIL_P = 2 / 33
"""Probability that ``pickup`` fails and the task returns to ``seek``: same runs, 1 failure
in 31 pickups, ``(1 + 1) / (31 + 2)``."""


@dataclass(frozen=True, eq=False)
class TaskModel:
    """The retrieval SMDP: navigation tables per via point, and the full (via, phase) tables.

    State ``s = phase * n_via + via``; action ``a < 2 * n_via`` is the navigation option of
    :class:`~envs.smdp.OptionModel` (same index), ``search = 2 n_via``, ``pickup = 2 n_via + 1``.
    Unlike the navigation model, no via point is terminal for navigation; the goal is
    ``(start, carry)``.
    """

    via_names: tuple[str, ...]
    start: int
    object_via: int
    nav_mask: np.ndarray
    nav_next: np.ndarray
    nav_duration: np.ndarray
    paths: dict[tuple[int, int], np.ndarray]
    mask: np.ndarray
    next_state: np.ndarray
    duration: np.ndarray
    goal_reward: float
    primitive_names: tuple[str, ...] = ("harmonic", "line")
    outcomes: Outcomes | None = None
    """Stochastic outcomes of search and pickup (``None``: they always succeed)."""

    @property
    def n_via(self) -> int:
        return len(self.via_names)

    @property
    def n_states(self) -> int:
        return len(PHASES) * self.n_via

    @property
    def n_actions(self) -> int:
        return 2 * self.n_via + 2

    @property
    def search(self) -> int:
        return 2 * self.n_via

    @property
    def pickup(self) -> int:
        return 2 * self.n_via + 1

    @property
    def goal(self) -> int:
        return self.state(self.start, CARRY)

    def state(self, via: int, phase: int) -> int:
        return phase * self.n_via + via

    def split(self, state: int) -> tuple[int, int]:
        """``(via, phase)`` of a state index."""
        phase, via = divmod(int(state), self.n_via)
        return via, phase

    def state_name(self, state: int) -> str:
        via, phase = self.split(state)
        return f"{self.via_names[via]}/{PHASES[phase]}"

    def state_index(self, name: str) -> int:
        """The state of a name ``via/phase`` (:meth:`state_name`'s inverse)."""
        via, _, phase = name.partition("/")
        if via not in self.via_names or phase not in PHASES:
            known = ", ".join(self.via_names)
            raise KeyError(
                f"unknown state {name!r}: want VIA/PHASE, VIA in {known}, PHASE in {PHASES}"
            )
        return self.state(self.via_names.index(via), PHASES.index(phase))

    def option_model(self) -> OptionModel:
        """The task SMDP as an :class:`~envs.smdp.OptionModel` (states ``via/phase``), for
        exact values, ``W`` and ``H_w`` (:mod:`envs.smdp_values`)."""
        return OptionModel(
            state_names=tuple(self.state_name(s) for s in range(self.n_states)),
            mask=self.mask,
            next_state=self.next_state,
            duration=self.duration,
            start=self.state(self.start, SEEK),
            goal=self.goal,
            goal_reward=self.goal_reward,
            outcomes=self.outcomes,
            action_labels=tuple(self.action_name(a) for a in range(self.n_actions)),
        )

    def sample(self, state: int, action: int, rng: np.random.Generator) -> tuple[int, float]:
        """One outcome ``(next state, duration)`` of an applicable option (task model)."""
        if self.outcomes is None:
            return int(self.next_state[state, action]), float(self.duration[state, action])
        return self.outcomes.sample(state, action, rng)

    def action_name(self, action: int) -> str:
        if action == self.search:
            return "search"
        if action == self.pickup:
            return "pickup"
        primitive, target = divmod(int(action), self.n_via)
        return f"{self.primitive_names[primitive]}->{self.via_names[target]}"


def build_task_model(
    gmap: GridMap,
    object_via: str = "via-005",
    clearance: float = 1.0,
    option_range: float = 30.0,
    speed: float = 1.0,
    goal_reward: float = 1.0,
    search_found_duration: float = 8.0,
    search_fail_duration: float = 14.0,
    pickup_duration: float = 12.0,
    search_fail_p: float = SEARCH_FAIL_P,
    pickup_fail_p: float = PICKUP_FAIL_P,
) -> TaskModel:
    """The retrieval SMDP on ``gmap``, from the navigation option model of the same map.

    ``search`` at the object's via point misses with ``search_fail_p`` (taking
    ``search_fail_duration``, phase stays ``seek``) and ``pickup`` fails with
    ``pickup_fail_p`` (back to ``seek``); ``next_state``/``duration`` hold the nominal
    (successful) outcome, ``outcomes`` both.

    :func:`~envs.smdp.build_option_model` makes its goal terminal, so it is built twice
    (goal at ``object_via`` and goal at the start) and each via point takes its row from the
    model in which it is not terminal: the paths come from the same controllers and supervisor.
    Durations are in the navigation model's time unit (one cell at ``speed``).
    """
    for name, p in (("search_fail_p", search_fail_p), ("pickup_fail_p", pickup_fail_p)):
        if not 0.0 <= p < 1.0:
            raise ValueError(f"{name} must be in [0, 1), got {p}")
    start = gmap.index_of(gmap.start)
    obj = gmap.index_of(object_via)
    if obj == start:
        raise ValueError(f"the object's via point {object_via!r} is the start")
    to_obj = build_option_model(
        dataclasses.replace(gmap, goal=object_via), clearance, option_range, speed, goal_reward
    )
    alt_goal = next(name for name in gmap.via_names if name not in (object_via,))
    if alt_goal == object_via:
        raise ValueError("the map needs at least two via points")
    other = build_option_model(
        dataclasses.replace(gmap, start=object_via, goal=alt_goal),
        clearance,
        option_range,
        speed,
        goal_reward,
    )
    n = len(gmap.via_names)
    nav_mask = to_obj.mask.copy()
    nav_next = to_obj.next_state.copy()
    nav_duration = to_obj.duration.copy()
    paths = dict(to_obj.paths)
    donor: OptionModel = other
    nav_mask[obj], nav_next[obj], nav_duration[obj] = (
        donor.mask[obj],
        donor.next_state[obj],
        donor.duration[obj],
    )
    for (src, act), path in donor.paths.items():
        if src == obj:
            paths[(src, act)] = path

    n_s, n_a = len(PHASES) * n, 2 * n + 2
    mask = np.zeros((n_s, n_a), dtype=bool)
    next_state = np.full((n_s, n_a), -1, dtype=np.int64)
    duration = np.zeros((n_s, n_a))
    search, pickup = 2 * n, 2 * n + 1
    prob = np.zeros((n_s, n_a, 2))
    out_next = np.full((n_s, n_a, 2), -1, dtype=np.int64)
    out_duration = np.zeros((n_s, n_a, 2))
    for via in range(n):
        for phase in range(len(PHASES)):
            s = phase * n + via
            if phase == CARRY and via == start:
                continue  # the goal is terminal
            after = CARRY if phase == CARRY else SEEK  # moving away loses the sighting
            for a in np.flatnonzero(nav_mask[via]):
                mask[s, a] = True
                next_state[s, a] = after * n + int(nav_next[via, a])
                duration[s, a] = nav_duration[via, a]
            if phase == SEEK:
                mask[s, search] = True
                found = via == obj
                next_state[s, search] = (FOUND if found else SEEK) * n + via
                duration[s, search] = search_found_duration if found else search_fail_duration
            if phase == FOUND:
                mask[s, pickup] = True
                next_state[s, pickup] = CARRY * n + via
                duration[s, pickup] = pickup_duration
    prob[..., 0] = mask
    out_next[..., 0], out_duration[..., 0] = next_state, duration
    failures = [
        (SEEK, search, search_fail_p, search_fail_duration),
        (FOUND, pickup, pickup_fail_p, pickup_duration),
    ]
    for phase, option, p, tau in failures:
        s = phase * n + obj
        prob[s, option] = (1.0 - p, p)
        out_next[s, option, 1], out_duration[s, option, 1] = SEEK * n + obj, tau
    return TaskModel(
        via_names=gmap.via_names,
        start=start,
        object_via=obj,
        nav_mask=nav_mask,
        nav_next=nav_next,
        nav_duration=nav_duration,
        paths=paths,
        mask=mask,
        next_state=next_state,
        duration=duration,
        goal_reward=goal_reward,
        outcomes=Outcomes(prob, out_next, out_duration),
    )
