"""User commands: the words a person (or a simulated user) can say to the robot.

Commands are plain data. They reach the learner only through the bias table (as reward
modifiers) and through the options they make the robot execute, never through the
learner's tables, so simulated users, replayed logs and a live person are interchangeable.
"""

from __future__ import annotations

import math
from dataclasses import asdict, dataclass
from typing import Any


class CommandError(ValueError):
    """A command that names something unknown or cannot be carried out safely."""


@dataclass(frozen=True)
class Subgoal:
    """Go by via point ``target``: routed by the shortest options, each counted as commanded."""

    target: str
    kind: str = "subgoal"


@dataclass(frozen=True)
class ActionCommand:
    """Execute option ``option`` (e.g. ``"line->via-003"``) now."""

    option: str
    kind: str = "action"


@dataclass(frozen=True)
class Discourage:
    """Do not take option ``option`` here: its bias falls, and the robot chooses again."""

    option: str
    kind: str = "discourage"


@dataclass(frozen=True)
class Joystick:
    """Push the running option in direction ``(d_row, d_col)`` (any non-zero length) with
    ``strength`` in ``(0, 1]``: the robot moves ``strength * JOYSTICK_REACH`` cells that way,
    as far as the safety supervisor allows (``envs.joystick_users``, ``docs/guidance.md``)."""

    d_row: float
    d_col: float
    strength: float = 1.0
    kind: str = "joystick"

    @classmethod
    def from_angle(cls, angle: float, strength: float = 1.0) -> Joystick:
        """``angle`` in radians, counter-clockwise from east (+col), north is -row."""
        return cls(-math.sin(angle), math.cos(angle), strength)


Command = Subgoal | ActionCommand | Discourage | Joystick

_KINDS: dict[str, type[Subgoal] | type[ActionCommand] | type[Discourage] | type[Joystick]] = {
    "subgoal": Subgoal,
    "action": ActionCommand,
    "discourage": Discourage,
    "joystick": Joystick,
}


def command_to_dict(command: Command) -> dict[str, Any]:
    return asdict(command)


def command_from_dict(data: dict[str, Any]) -> Command:
    """Inverse of :func:`command_to_dict`, with an error that names what is wrong."""
    if not isinstance(data, dict):
        raise CommandError(f"a command is a JSON object, got {data!r}")
    kind = data.get("kind")
    if not isinstance(kind, str) or kind not in _KINDS:
        raise CommandError(f"unknown command kind {kind!r}; known: {', '.join(_KINDS)}")
    cls = _KINDS[kind]
    fields = {k: v for k, v in data.items() if k != "kind"}
    try:
        command = cls(**fields)
    except TypeError as err:
        raise CommandError(f"malformed {kind} command {data!r}: {err}") from None
    if isinstance(command, Joystick):
        values = (command.d_row, command.d_col, command.strength)
        if not all(
            isinstance(v, int | float) and not isinstance(v, bool) and math.isfinite(v)
            for v in values
        ):
            raise CommandError(
                f"malformed joystick command {data!r}: fields must be finite numbers"
            )
        if command.d_row == 0 and command.d_col == 0:
            raise CommandError(f"malformed joystick command {data!r}: direction is zero")
        if not 0 < command.strength <= 1:
            raise CommandError(f"malformed joystick command {data!r}: strength must be in (0, 1]")
    elif not all(isinstance(v, str) and v for v in fields.values()):
        raise CommandError(f"malformed {kind} command {data!r}: fields must be non-empty strings")
    return command


def parse_option(option: str) -> tuple[str, str]:
    """Split ``"primitive->target"`` into its parts."""
    primitive, sep, target = option.partition("->")
    if not sep or not primitive or not target:
        raise CommandError(f"malformed option {option!r}; expected 'primitive->via-point'")
    return primitive, target
