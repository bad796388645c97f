"""The guided run: the robot learns while a user may command it at every decision.

At each decision the learner proposes an option (masked epsilon-greedy on ``Q_C``) and the
user sees it (``envs.users.Decision``). The answer takes effect as in the paper:

* no command: the robot executes its proposal (autonomous operation);
* an action command: the robot executes the commanded option;
* a subgoal: the robot executes the shortest route of options to it, each one commanded;
* discourage: the proposal is vetoed for this decision and the learner chooses again;
* joystick: the proposal runs with the user's push at its start (``envs.joystick_users.steer``,
  through the safety supervisor); it is learned and encouraged as the primitive whose planned
  path is closest to the executed one (``docs/guidance.md``).

Commanded options are encouraged through the run's :class:`algos.protocols.Feedback` (the
tabular bias table, or the deep agent's command dataset), discouraged ones discouraged, and
every executed option, commanded or not, trains the learner; the loop is the same for every
learner kind (:class:`algos.protocols.GuidedLearner`). Commands that name an
unknown via point or an option that is not applicable are refused and logged with the
reason; the robot then acts on its own.
"""

from __future__ import annotations

from dataclasses import dataclass, field

import numpy as np

from algos.protocols import Feedback, Learner
from algos.transition import Transition
from envs.command_log import CommandLog, CommandRecord
from envs.joystick_users import steer
from envs.navigation import ViaPointNavEnv
from envs.smdp import OptionModel
from envs.user_commands import Command, CommandError, Discourage, Joystick, Subgoal, parse_option
from envs.users import Decision, User


@dataclass
class EpisodeResult:
    """What one episode did, for metrics and figures."""

    states: list[int] = field(default_factory=list)
    actions: list[int] = field(default_factory=list)
    commanded: list[bool] = field(default_factory=list)
    paths: list[np.ndarray] = field(default_factory=list)
    """The executed path of each option (``info["path"]``)."""
    reached_goal: bool = False
    duration: float = 0.0
    task_return: float = 0.0
    commands: int = 0


def option_index(model: OptionModel, option: str) -> int:
    primitive, target = parse_option(option)
    try:
        return model.action_index(primitive, target)
    except KeyError as err:
        raise CommandError(str(err.args[0])) from None


def resolve_command(model: OptionModel, state: int, command: Command) -> list[int]:
    """The options a subgoal or action command makes the robot execute from ``state``."""
    if isinstance(command, Subgoal):
        try:
            target = model.state_index(command.target)
        except KeyError as err:
            raise CommandError(str(err.args[0])) from None
        if target == state:
            raise CommandError(f"subgoal {command.target!r} is where the robot already is")
        try:
            return model.route(state, target)
        except ValueError as err:
            raise CommandError(str(err)) from None
    if isinstance(command, Joystick):
        raise CommandError("a joystick command steers the running option; it names no option")
    action = option_index(model, command.option)
    if not model.mask[state, action]:
        raise CommandError(
            f"{command.option} is not applicable at {model.state_names[state]}: the safety "
            "supervisor found no collision-free path within the clearance and range"
        )
    return [action]


def run_episode(
    env: ViaPointNavEnv,
    learner: Learner,
    user: User,
    bias: Feedback,
    episode: int,
    log: CommandLog | None = None,
    explore: bool = True,
    gamma: float | None = None,
    start: str | None = None,
) -> EpisodeResult:
    """One episode of guided learning from ``start`` (default: the env's choice);
    ``gamma`` (default: the learner's) scores the return. ``bias`` receives the commands'
    verdicts: a :class:`algos.bias.BiasTable`, or the learner itself when it is a
    :class:`algos.protocols.GuidedLearner`."""
    model = env.model
    discount = learner.gamma if gamma is None else gamma
    result = EpisodeResult()
    state = int(env.reset(options=None if start is None else {"start": start})[0])
    result.states.append(state)
    queued: list[int] = []
    done = False
    while not done:
        mask = env.action_masks()
        step = len(result.actions)
        commanded = bool(queued)
        driven: np.ndarray | None = None
        if queued:
            action = queued.pop(0)
        else:
            if not mask.any():
                raise ValueError(env.no_option_reason(state))
            action = learner.act(state, mask, explore)
            command = user.command(
                Decision(
                    episode,
                    step,
                    model.state_names[state],
                    model.action_name(action),
                    model,
                    env.gmap,
                )
            )
            if isinstance(command, Joystick):
                result.commands += 1
                action, commanded, driven = _steer(command, env, state, action, episode, step, log)
            elif command is not None:
                result.commands += 1
                action, commanded, queued = _obey(
                    command, model, state, action, mask, learner, bias, explore, episode, step, log
                )
        if commanded:
            bias.encourage(state, action)
        observation, reward, terminated, truncated, info = (
            env.step(action) if driven is None else env.execute_path(action, driven)
        )
        next_state = int(observation)
        learner.update(
            Transition(
                state, action, reward, info["duration"], next_state, info["action_mask"], terminated
            )
        )
        result.duration += info["duration"]
        result.task_return += reward * discount**result.duration
        result.actions.append(action)
        result.paths.append(info["path"])
        result.commanded.append(commanded)
        result.states.append(next_state)
        state = next_state
        done = terminated or truncated
        result.reached_goal = terminated
    return result


def _steer(
    command: Joystick,
    env: ViaPointNavEnv,
    state: int,
    proposed: int,
    episode: int,
    step: int,
    log: CommandLog | None,
) -> tuple[int, bool, np.ndarray | None]:
    """Apply a joystick command: (option learned, commanded?, executed path or ``None``)."""
    steering = steer(env.model, env.supervisor, env.gmap.via_points, state, proposed, command)
    if log is not None:
        name = env.model.state_names[state]
        accepted = not steering.refused
        log.append(CommandRecord(episode, step, name, command, accepted, steering.reason))
    if steering.refused:
        return proposed, False, None
    return steering.action, True, steering.path


def _obey(
    command: Command,
    model: OptionModel,
    state: int,
    proposed: int,
    mask: np.ndarray,
    learner: Learner,
    bias: Feedback,
    explore: bool,
    episode: int,
    step: int,
    log: CommandLog | None,
) -> tuple[int, bool, list[int]]:
    """Apply one command: returns (action to execute, commanded?, queued route steps)."""
    name = model.state_names[state]
    try:
        if isinstance(command, Discourage):
            vetoed = option_index(model, command.option)
            if not mask[vetoed]:
                raise CommandError(f"{command.option} is not applicable at {name}")
            bias.discourage(state, vetoed)
            allowed = mask.copy()
            allowed[vetoed] = False
            choice = learner.act(state, allowed, explore) if allowed.any() else proposed
            outcome: tuple[int, bool, list[int]] = (choice, False, [])
        else:
            route = resolve_command(model, state, command)
            outcome = (route[0], True, route[1:])
    except CommandError as err:
        if log is not None:
            log.append(CommandRecord(episode, step, name, command, False, str(err)))
        return proposed, False, []
    if log is not None:
        log.append(CommandRecord(episode, step, name, command, True))
    return outcome
