"""Joystick commands: what a nudge makes the robot do, and simulated joystick users.

A :class:`envs.user_commands.Joystick` arrives at a decision, while the proposed option is about to
run (``docs/guidance.md``). :func:`steer` turns it into an executed path:

1. the nudge: from the robot's via point, ``strength * JOYSTICK_REACH`` cells in the commanded
   direction, through :meth:`envs.supervisor.SafetySupervisor.limit_motion`: a direction that
   would collide or break the clearance is stopped short (*corrected*) or, when it would not
   even leave the robot's cell, *refused* (the robot does not move, the proposal runs as
   planned, and the refusal is logged with the supervisor's reason);
2. the completion: the option's target stays the same, and the proposed option's controller
   (the other one if it cannot) drives on from where the nudge ended; if neither can, the robot
   retraces the nudge and runs the option's planned path;
3. the comparison: the executed path against each applicable primitive's planned path for this
   via-point pair (:func:`envs.path_distance.closest_path`); the closer primitive is the option
   the user commanded (it gets the user's bias) and the one the transition is learned as.

Simulated users draw randomness from a generator of their own, as in :mod:`envs.users`.
"""

from __future__ import annotations

import hashlib
import math
from dataclasses import dataclass

import numpy as np

from envs.harmonic import HarmonicController
from envs.line import LineController
from envs.path_distance import closest_path, path_distance, resample
from envs.path_features import path_clearance
from envs.smdp import PRIMITIVES, OptionModel
from envs.supervisor import SafetySupervisor, round_cells
from envs.user_commands import Command, Joystick
from envs.users import Decision

#: Cells a full-strength joystick push moves the robot (**choice**: a fifth of the paper's
#: 30-cell option range, enough to set the shape of a path's start).
JOYSTICK_REACH = 6.0


@dataclass(frozen=True)
class Steering:
    """The outcome of a joystick command.

    :param refused: the supervisor refused the push (the robot did not move).
    :param reason: the supervisor's verdict on the push, and the comparison when not refused.
    :param path: the executed path (nudge plus completion), ``None`` when refused.
    :param action: the option the executed path is closest to (learned and encouraged), or
        ``-1`` when refused.
    :param distances: path distance to each primitive's planned path, by option name.
    """

    refused: bool
    reason: str
    path: np.ndarray | None
    action: int
    distances: dict[str, float]


class _Controllers:
    def __init__(self, supervisor: SafetySupervisor) -> None:
        self.supervisor = supervisor
        self.line = LineController(supervisor)
        self.harmonic = HarmonicController(supervisor)

    def complete(self, primitive: str, point: np.ndarray, target: np.ndarray) -> np.ndarray | None:
        """A safe path from continuous ``point`` to ``target`` with ``primitive``, or ``None``."""
        if primitive == "line":
            path = self.line.plan(point, target)  # type: ignore[arg-type]
        else:
            r, c = (int(v) for v in round_cells(point[None])[0])
            cells = self.harmonic.plan((r, c), (int(target[0]), int(target[1])))
            path = None if cells is None else np.vstack([point[None], cells])
        if path is None or not self.supervisor.check_path(path).ok:
            return None
        return np.asarray(path, dtype=np.float64)


_CONTROLLERS: dict[tuple[str, float], _Controllers] = {}


def _controllers(supervisor: SafetySupervisor) -> _Controllers:
    key = (
        hashlib.sha256(np.ascontiguousarray(supervisor.walls).tobytes()).hexdigest(),
        supervisor.clearance,
    )
    if key not in _CONTROLLERS:
        if len(_CONTROLLERS) >= 16:
            _CONTROLLERS.pop(next(iter(_CONTROLLERS)))
        _CONTROLLERS[key] = _Controllers(supervisor)
    return _CONTROLLERS[key]


def steer(
    model: OptionModel,
    supervisor: SafetySupervisor,
    via_points: dict[str, tuple[int, int]],
    state: int,
    proposed: int,
    command: Joystick,
    reach: float = JOYSTICK_REACH,
) -> Steering:
    """Execute ``command`` on the proposed option (module docstring, steps 1-3)."""
    name = model.state_names[state]
    if not (0 <= proposed < model.n_actions and model.mask[state, proposed]):
        return Steering(
            True,
            f"no option to steer: {model.action_name(proposed)} is not applicable at {name}",
            None,
            -1,
            {},
        )
    primitive, target = divmod(proposed, model.n_states)
    start = np.asarray(via_points[name], dtype=np.float64)
    goal = np.asarray(via_points[model.state_names[target]], dtype=np.float64)
    motion = supervisor.limit_motion(
        start, (command.d_row, command.d_col), command.strength * reach
    )
    if motion.refused:
        return Steering(True, motion.reason, None, -1, {})
    if np.array_equal(round_cells(motion.path[-1:])[0], round_cells(start[None])[0]):
        # Stopped inside the robot's own cell: the push did not move it off its via point.
        reason = motion.reason.replace("command stopped", "command refused: stopped", 1)
        return Steering(True, reason, None, -1, {})
    nudge = motion.path
    controllers = _controllers(supervisor)
    own = PRIMITIVES[primitive]
    completion = None
    for p in (own, *(q for q in PRIMITIVES if q != own)):
        completion = controllers.complete(p, nudge[-1], goal)
        if completion is not None:
            break
    if completion is None:  # retrace the nudge, then run the planned path
        path = np.vstack([nudge, nudge[-2::-1], model.paths[(state, proposed)][1:]])
    else:
        path = np.vstack([nudge, completion[1:]])
    path[-1] = goal
    # Line first: between equally close paths of equal length, the simpler motion.
    candidates = {
        model.action_name(a): model.paths[(state, a)]
        for p in ("line", "harmonic")
        if model.mask[state, a := PRIMITIVES.index(p) * model.n_states + target]
    }
    best, distances = closest_path(path, candidates)
    scores = ", ".join(f"{k} {v:.2f}" for k, v in distances.items())
    reason = f"{motion.reason}; executed path closest to {best} (path distance {scores})"
    return Steering(False, reason, path, model.action_index(*best.split("->")), distances)


# --------------------------------------------------------------------------- simulated users


def _pair_paths(decision: Decision) -> tuple[np.ndarray | None, dict[str, np.ndarray]]:
    """The proposed option's planned path and both primitives' paths for its pair."""
    model = decision.model
    state = model.state_index(decision.state)
    primitive, _, target = decision.proposed.partition("->")
    paths = {
        p: model.paths[(state, a)]
        for p in PRIMITIVES
        if model.mask[state, a := model.action_index(p, target)]
    }
    return paths.get(primitive), paths


def push_along(path: np.ndarray, reach: float = JOYSTICK_REACH, strength: float = 1.0) -> Joystick:
    """The push that drives the start of ``path``: towards its point ``strength * reach``
    cells along (its end when shorter)."""
    dense = resample(path)
    k = min(len(dense) - 1, math.ceil(strength * reach / 0.25))
    d = dense[k] - dense[0]
    if not np.any(d):
        d = dense[-1] - dense[0]
    return Joystick(float(d[0]), float(d[1]), strength)


class StraightLineJoystickUser:
    """Prefers straight lines in open space: when the robot proposes a harmonic option whose
    path strays more than ``tolerance`` cells (path distance) from the straight line to the
    same target, and that line is applicable, it pushes along the line (with ``probability``)."""

    def __init__(self, tolerance: float = 0.5, probability: float = 1.0, seed: int = 0) -> None:
        if not 0 <= probability <= 1:
            raise ValueError(f"probability must be in [0, 1], got {probability}")
        self.tolerance = tolerance
        self.probability = probability
        self.rng = np.random.default_rng(seed)
        self._deviation: dict[tuple[str, str], float] = {}

    def command(self, decision: Decision) -> Command | None:
        proposed, paths = _pair_paths(decision)
        if proposed is None or "line" not in paths or decision.proposed.startswith("line"):
            return None
        key = (decision.state, decision.proposed)
        if key not in self._deviation:  # planned paths are fixed: measure each pair once
            self._deviation[key] = path_distance(proposed, paths["line"])
        if self._deviation[key] <= self.tolerance:
            return None
        if self.rng.random() >= self.probability:
            return None
        return push_along(paths["line"])


class WallAverseJoystickUser:
    """Keeps away from walls: when the proposed option's path comes within ``margin`` cells of
    a wall (cell-centre distance, away from its two via points) and the other primitive's path
    keeps further away, it pushes along that other path (with ``probability``)."""

    def __init__(
        self,
        supervisor: SafetySupervisor,
        margin: float = 3.0,
        probability: float = 1.0,
        seed: int = 0,
    ) -> None:
        if not 0 <= probability <= 1:
            raise ValueError(f"probability must be in [0, 1], got {probability}")
        self.supervisor = supervisor
        self.margin = margin
        self.probability = probability
        self.rng = np.random.default_rng(seed)

    def clearance(self, path: np.ndarray) -> float:
        """Smallest wall distance along ``path`` outside ``margin`` of its two ends."""
        return path_clearance(path, self.supervisor.distance, self.margin)

    def command(self, decision: Decision) -> Command | None:
        proposed, paths = _pair_paths(decision)
        if proposed is None or len(paths) < 2:
            return None
        mine = decision.proposed.partition("->")[0]
        other = next(p for p in paths if p != mine)
        near = self.clearance(proposed)
        if near >= self.margin or self.clearance(paths[other]) <= near:
            return None
        if self.rng.random() >= self.probability:
            return None
        return push_along(paths[other])


class NoisyJoystickUser:
    """Another joystick user whose push, with probability ``error_rate``, goes in a uniformly
    random direction instead (a slip of the thumb); its other commands pass unchanged."""

    def __init__(
        self,
        inner: StraightLineJoystickUser | WallAverseJoystickUser,
        error_rate: float,
        seed: int = 0,
    ) -> None:
        if not 0 <= error_rate <= 1:
            raise ValueError(f"error_rate must be in [0, 1], got {error_rate}")
        self.inner = inner
        self.error_rate = error_rate
        self.rng = np.random.default_rng(seed)
        self.errors = 0

    def command(self, decision: Decision) -> Command | None:
        command = self.inner.command(decision)
        if not isinstance(command, Joystick) or self.rng.random() >= self.error_rate:
            return command
        self.errors += 1
        return Joystick.from_angle(float(self.rng.uniform(0, 2 * math.pi)), command.strength)
