"""Simulated users for the experiments, and the replay of a logged session.

A user is asked at every decision of the robot (:class:`Decision`: the map, where the robot
is, which option it proposes and the path that option will drive) and answers with a command
or ``None``. Simulated users draw their
randomness from a generator of their own, so adding a user never changes the learner's
random stream, and a replayed log reproduces a run bit for bit.
"""

from __future__ import annotations

from collections.abc import Container, Sequence
from dataclasses import dataclass
from typing import Protocol

import numpy as np

from envs.command_log import CommandRecord
from envs.maps import Cell, GridMap
from envs.sampling import uniform_choice
from envs.smdp import OptionModel
from envs.user_commands import ActionCommand, Command, CommandError, Subgoal


@dataclass(frozen=True)
class Decision:
    """What a user sees when the robot is about to run an option: everything a person
    watching would see, under the names every user reads (simulated, rule and plugin users,
    ``docs/guidance.md``): ``map``, ``robot_cell``, ``proposed``, ``primitive``, ``target``,
    ``path``, ``episode``, ``step``, ``model``; ``state`` is the robot's via point."""

    episode: int
    step: int
    state: str
    proposed: str
    """The proposed option's name, ``"primitive->via-point"``."""
    model: OptionModel
    map: GridMap
    """The map: ``walls``, ``via_points``, ``zones``."""

    @property
    def robot_cell(self) -> Cell:
        """The robot's cell: its via point's ``(row, col)``."""
        return self.map.via_points[self.state]

    @property
    def primitive(self) -> str:
        """The proposed option's motion primitive (``"harmonic"`` or ``"line"``)."""
        return self.proposed.partition("->")[0]

    @property
    def target(self) -> str:
        """The via point the proposed option drives to."""
        return self.proposed.partition("->")[2]

    @property
    def path(self) -> np.ndarray:
        """``(n, 2)`` float ``(row, col)`` points of the proposed option's planned path: what
        the controller will drive through (the robot's cell alone if it has no path here)."""
        model = self.model
        key = (model.state_index(self.state), model.action_index(self.primitive, self.target))
        if key in model.paths:
            return model.paths[key]
        return np.array([self.robot_cell], dtype=np.float64)


class User(Protocol):
    def command(self, decision: Decision) -> Command | None: ...


class NoUser:
    """Fully autonomous operation."""

    def command(self, decision: Decision) -> Command | None:
        return None


class ActiveIn:
    """Restricts a user to chosen episodes (it is not asked in the others)."""

    def __init__(self, user: User, episodes: Container[int]) -> None:
        self.user, self.episodes = user, episodes

    def command(self, decision: Decision) -> Command | None:
        return self.user.command(decision) if decision.episode in self.episodes else None


class PreferenceUser:
    """Gives one subgoal (its preferred via point) at the first decision of chosen episodes."""

    def __init__(self, subgoal: str, episodes: Container[int]) -> None:
        self.subgoal = subgoal
        self.episodes = episodes

    def command(self, decision: Decision) -> Command | None:
        if decision.step == 0 and decision.episode in self.episodes:
            return Subgoal(self.subgoal)
        return None


class LoopCommander:
    """Commands a loop between ``a`` and ``b`` in chosen episodes: to ``a`` first, then
    ``b, a, b, ...`` until ``laps`` round trips are done, then nothing."""

    def __init__(self, a: str, b: str, laps: int, episodes: Container[int]) -> None:
        if a == b:
            raise CommandError(f"a loop needs two different via points, got {a!r} twice")
        self.a, self.b = a, b
        self.legs = 2 * laps
        self.episodes = episodes
        self._legs_done: dict[int, int] = {}

    def command(self, decision: Decision) -> Command | None:
        if decision.episode not in self.episodes:
            return None
        done = self._legs_done.get(decision.episode, 0)
        if done >= self.legs:
            return None
        if decision.state not in (self.a, self.b):
            return Subgoal(self.a)
        self._legs_done[decision.episode] = done + 1
        return Subgoal(self.b if decision.state == self.a else self.a)


class RandomContradictoryUser:
    """With probability ``p`` at each decision, commands a uniformly random applicable option."""

    def __init__(self, probability: float, seed: int) -> None:
        if not 0 <= probability <= 1:
            raise ValueError(f"probability must be in [0, 1], got {probability}")
        self.probability = probability
        self.rng = np.random.default_rng(seed)

    def command(self, decision: Decision) -> Command | None:
        if self.rng.random() >= self.probability:
            return None
        model = decision.model
        options = np.flatnonzero(model.mask[model.state_index(decision.state)])
        return ActionCommand(model.action_name(int(uniform_choice(self.rng, options))))


class ReplayUser:
    """Issues the commands of a log at the same (episode, decision) as they were given."""

    def __init__(self, records: Sequence[CommandRecord]) -> None:
        self._by_time = {(r.episode, r.step): r for r in records}

    def command(self, decision: Decision) -> Command | None:
        record = self._by_time.get((decision.episode, decision.step))
        if record is None:
            return None
        if record.state != decision.state:
            raise CommandError(
                f"replay diverged at episode {record.episode} step {record.step}: the log was "
                f"given in {record.state!r}, the robot is in {decision.state!r}"
            )
        return record.command
