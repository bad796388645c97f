"""Rule users: a preference that is a rule over what the user sees, not a via point's name.

A person rarely says "go by via-007"; they say "keep away from the walls", "not the straight
line for long moves", "don't cut across the rug". A :class:`Rule` is such a preference as a
predicate on a :class:`envs.users.Decision` (the map, the proposed option, its planned path),
so it judges options on maps it was never shown. A :class:`RuleUser` acts on it as a person
would: when the robot proposes an option the rule dislikes, it discourages it, or names an
acceptable alternative (a subgoal, or a joystick push onto the other primitive), at most
``patience`` times an episode, and with probability ``error`` it slips and discourages a
wrong option. Its commands are ordinary :mod:`envs.user_commands`, so they take the same way as
every other user's: the bias, the safety supervisor, the command log and the bounds.

:func:`disliked_table` evaluates a rule on every (state, option) of an option model through
the same :class:`~envs.users.Decision`, for metrics (the share of executed options a rule
dislikes) and for the exact optimum under the rule's bias (``algos.rule_ceiling``).
"""

from __future__ import annotations

import functools
from dataclasses import dataclass, replace
from typing import Literal, Protocol

import numpy as np

from envs.joystick_users import push_along
from envs.maps import GridMap
from envs.path_distance import resample
from envs.path_features import away_from_ends, path_clearance
from envs.sampling import uniform_choice
from envs.simulated_users import goal_distances
from envs.smdp import PRIMITIVES, OptionModel, path_length
from envs.supervisor import round_cells
from envs.user_commands import Command, Discourage, Subgoal
from envs.users import Decision


class Rule(Protocol):
    """A preference over what a user sees: ``dislikes(decision)`` is ``True`` when the user
    would not want the robot to run the proposed option."""

    @property
    def kind(self) -> str: ...

    def dislikes(self, decision: Decision) -> bool: ...


@functools.lru_cache(maxsize=32)
def _wall_distance(gmap: GridMap) -> np.ndarray:
    """The map's wall distance, once per map (maps are frozen and hashed by identity)."""
    return gmap.wall_distance()


def _cells(path: np.ndarray) -> np.ndarray:
    """The cells a path drives through (sampled every 0.25 cells, so no cell is skipped)."""
    return np.asarray(round_cells(resample(path)))


@dataclass(frozen=True)
class KeepClear:
    """Dislikes an option whose planned path comes within ``margin`` cells of a wall
    (cell-centre distance), counted only farther than ``margin`` from both of its via points:
    a via point may stand near a wall, and every option from it starts there."""

    margin: float = 3.0
    kind: str = "keep_clear"

    def __post_init__(self) -> None:
        if not self.margin > 0:
            raise ValueError(f"keep_clear: margin must be > 0 cells, got {self.margin}")

    def dislikes(self, decision: Decision) -> bool:
        if not away_from_ends(resample(decision.path), self.margin).any():
            return False
        clearance = path_clearance(decision.path, _wall_distance(decision.map), self.margin)
        return clearance < self.margin


@dataclass(frozen=True)
class PreferPrimitive:
    """Dislikes options of primitive ``dislike`` (``"line"`` or ``"harmonic"``) whose planned
    path is longer than ``min_length`` cells (0: every one): "the smooth controller for long
    moves" is ``PreferPrimitive("line", min_length=10)``."""

    dislike: str = "line"
    min_length: float = 0.0
    kind: str = "prefer_primitive"

    def __post_init__(self) -> None:
        if self.dislike not in PRIMITIVES:
            raise ValueError(
                f"prefer_primitive: dislike must be one of {', '.join(PRIMITIVES)}, "
                f"got {self.dislike!r}"
            )
        if self.min_length < 0:
            raise ValueError(f"prefer_primitive: min_length must be >= 0, got {self.min_length}")

    def dislikes(self, decision: Decision) -> bool:
        return decision.primitive == self.dislike and path_length(decision.path) > self.min_length


@dataclass(frozen=True)
class AvoidZone:
    """Dislikes an option whose planned path drives through a cell of the map's zone (``:``
    in the map file, ``GridMap.zones``); on a map without a zone it dislikes nothing."""

    kind: str = "avoid_zone"

    def dislikes(self, decision: Decision) -> bool:
        zones = decision.map.zones
        if not zones.any():
            return False
        cells = _cells(decision.path)
        return bool(zones[cells[:, 0], cells[:, 1]].any())


RULE_KINDS: tuple[str, ...] = ("keep_clear", "prefer_primitive", "avoid_zone")
"""The rule users' ``kind`` in configs (``user: {kind: keep_clear, margin: 3}``)."""

Alternative = Literal["none", "subgoal", "joystick"]


def decision_at(gmap: GridMap, model: OptionModel, state: int, option: int) -> Decision:
    """The decision a user sees when the robot at ``state`` proposes ``option`` (episode and
    step 0: rules judge geometry, not time)."""
    return Decision(0, 0, model.state_names[state], model.action_name(option), model, gmap)


def disliked_table(gmap: GridMap, model: OptionModel, rule: Rule) -> np.ndarray:
    """``(n_states, n_actions)`` bool, laid out as ``model.mask``: ``True`` where the option
    applies and ``rule`` dislikes it (the same predicate a :class:`RuleUser` asks)."""
    table = np.zeros(model.mask.shape, dtype=bool)
    for state, option in np.argwhere(model.mask):
        table[state, option] = rule.dislikes(decision_at(gmap, model, int(state), int(option)))
    return table


class RuleUser:
    """A user who acts on ``rule`` when the robot proposes an option it dislikes.

    :param alternative: what it says then: ``"none"``, discourage the option (the robot
        chooses again); ``"subgoal"``, name the via point whose route from here has no
        disliked option and ends nearest the goal (route duration plus the goal's shortest
        duration from it); ``"joystick"``, push along the other primitive's path to the same
        target when the rule accepts it. Without an acceptable alternative it discourages.
    :param patience: at most this many commands an episode (``None``: no limit).
    :param error: probability of a slip at a disliked proposal: it discourages a uniformly
        random other applicable option instead (drawn from its own generator, ``seed``).
    """

    def __init__(
        self,
        rule: Rule,
        alternative: Alternative = "none",
        patience: int | None = None,
        error: float = 0.0,
        seed: int = 0,
    ) -> None:
        if alternative not in ("none", "subgoal", "joystick"):
            raise ValueError(f"alternative must be none, subgoal or joystick, got {alternative!r}")
        if patience is not None and patience < 0:
            raise ValueError(f"patience must be >= 0 commands an episode, got {patience}")
        if not 0 <= error <= 1:
            raise ValueError(f"error must be in [0, 1], got {error}")
        self.rule = rule
        self.alternative = alternative
        self.patience = patience
        self.error = error
        self.rng = np.random.default_rng(seed)
        self.errors = 0
        """Slips so far (wrong commands)."""
        self._episode = -1
        self._spent = 0
        self._seen: tuple[OptionModel, GridMap] | None = None
        self._subgoals: dict[int, str | None] = {}
        self._to_goal = np.zeros(0)

    def command(self, decision: Decision) -> Command | None:
        if decision.episode != self._episode:
            self._episode, self._spent = decision.episode, 0
        if self.patience is not None and self._spent >= self.patience:
            return None
        if not self.rule.dislikes(decision):
            return None
        self._spent += 1
        model = decision.model
        state = model.state_index(decision.state)
        if self.rng.random() < self.error:
            proposed = model.action_index(decision.primitive, decision.target)
            others = [int(a) for a in np.flatnonzero(model.mask[state]) if a != proposed]
            if others:
                self.errors += 1
                return Discourage(model.action_name(uniform_choice(self.rng, others)))
        if self.alternative == "joystick":
            other = next(p for p in PRIMITIVES if p != decision.primitive)
            option = model.action_index(other, decision.target)
            if model.mask[state, option]:
                instead = replace(decision, proposed=model.action_name(option))
                if not self.rule.dislikes(instead):
                    return push_along(instead.path)
        elif self.alternative == "subgoal":
            target = self._subgoal(decision, state)
            if target is not None:
                return Subgoal(target)
        return Discourage(decision.proposed)

    def _subgoal(self, decision: Decision, state: int) -> str | None:
        """The acceptable subgoal from ``state`` (see ``alternative``), once per state and map."""
        model, gmap = decision.model, decision.map
        if self._seen is None or self._seen[0] is not model or self._seen[1] is not gmap:
            self._seen, self._subgoals = (model, gmap), {}
            self._to_goal = goal_distances(model)
        if state not in self._subgoals:
            to_goal = self._to_goal
            best: tuple[float, int] | None = None
            for target in range(model.n_states):
                if target == state or not np.isfinite(to_goal[target]):
                    continue
                try:
                    route = model.route(state, target)
                except ValueError:
                    continue
                node, total, accepted = state, 0.0, True
                for option in route:
                    if self.rule.dislikes(decision_at(gmap, model, node, option)):
                        accepted = False
                        break
                    total += float(model.duration[node, option])
                    node = int(model.next_state[node, option])
                if accepted and (best is None or total + to_goal[target] < best[0]):
                    best = (total + to_goal[target], target)
            self._subgoals[state] = None if best is None else model.state_names[best[1]]
        return self._subgoals[state]
