"""A live guidance session: the guided loop in a background thread, a person's commands in.

The learner, bias table and guided loop are the experiments' own
(:func:`ugrl.experiments.common.build_setup`, :func:`algos.guided.run_episode`); a person
is one more :class:`envs.users.User`. :class:`LiveUser` answers each decision with the next
command queued from the page (or ``None``), so commands reach the learner exactly as a
simulated user's do: through the bias table and the options they make the robot execute.
Everything the page shows is published as JSON-ready events to a subscriber callback.

Exact replay: every command the loop receives is logged by the loop itself in the JSON-lines
:class:`envs.command_log.CommandLog` (accepted or refused, with the reason); the session
writes the resolved config and a ``session.json`` (each episode's start and the Q-table
digest after it) next to the log, which is all :mod:`ugrl.live.replay` needs.
"""

from __future__ import annotations

import threading
from collections import deque
from collections.abc import Callable, Sequence
from dataclasses import dataclass, replace
from pathlib import Path
from typing import Any

import numpy as np
import yaml

from algos.guided import run_episode
from algos.protocols import GuidedLearner
from envs.command_log import CommandLog, CommandRecord
from envs.navigation import ViaPointNavEnv
from envs.rendering import cell_rows
from envs.user_commands import (
    Command,
    CommandError,
    Discourage,
    Joystick,
    command_to_dict,
    parse_option,
)
from envs.users import Decision
from ugrl.config import MapConfig, RunConfig
from ugrl.experiments.common import Setup, describe_map, next_map_setup, write_json, write_text

Event = dict[str, Any]
Publish = Callable[[Event], None]

LOG_NAME = "commands.jsonl"
CONFIG_NAME = "config.yaml"
SESSION_NAME = "session.json"
MAX_QUEUED = 16
"""Commands that may wait for the robot's next decisions; one more is refused."""
MAX_PACE = 60.0
"""Longest ``pace``, in seconds."""


class SessionClosed(Exception):
    """Raised inside the loop thread to unwind an episode when the session stops."""


def q_digest(learner: GuidedLearner) -> str:
    """SHA-256 of what the learner learned (tabular: the exact float64 bytes of the task and
    composite Q tables; deep: the critics' and the reward network's parameters)."""
    return learner.digest()


def _path(points: np.ndarray) -> list[list[float]]:
    return np.asarray(points, dtype=np.float64).round(3).tolist()


class _Control:
    """Pause, shutdown and the person's command queue, shared by the user and the env."""

    def __init__(self) -> None:
        self.cond = threading.Condition()
        self.paused = False
        self.closed = False
        self.commands: deque[tuple[Command, tuple[int, int] | None]] = deque()

    def wait(self, seconds: float, until_command: bool = False) -> None:
        """Sleep ``seconds`` (cut short by a command if asked), then block while paused."""
        with self.cond:
            self.cond.wait_for(
                lambda: self.closed or (until_command and bool(self.commands)), timeout=seconds
            )
            self.cond.wait_for(lambda: self.closed or not self.paused)
            if self.closed:
                raise SessionClosed


class LiveUser:
    """The person at the page, as a :class:`envs.users.User`.

    ``command`` publishes the decision (state, proposed option and its plan, the state's
    ``Q_T``, ``r_U`` and ``Q_C``), gives the person up to ``pace`` seconds (indefinitely while
    paused), then returns the oldest queued command, or ``None``. A discourage names the
    decision it was meant for; one that arrives after that decision has passed is dropped and
    the person told so, because discouraging the same option in another state is not what
    they asked for.
    """

    def __init__(self, session: LiveSession) -> None:
        self.session = session

    def command(self, decision: Decision) -> Command | None:
        session = self.session
        return session.ask((decision.episode, decision.step), session.decision_event(decision))


class LiveNavEnv(ViaPointNavEnv):
    """The session's env: publishes each executed option's path, then waits ``pace`` seconds
    (and while paused) so the page can animate it. Dynamics are the wrapped env's own."""

    def __init__(self, base: ViaPointNavEnv, session: LiveSession) -> None:
        # Adopt the built env as is (model, map, seeded generator): no second model build.
        self.__dict__.update(base.__dict__)
        self.session = session

    def step(self, action: Any) -> tuple[np.int64, float, bool, bool, dict[str, Any]]:
        source = self.state
        return self._shown(source, super().step(action))

    def execute_path(
        self, action: int, path: np.ndarray
    ) -> tuple[np.int64, float, bool, bool, dict[str, Any]]:
        source = self.state
        return self._shown(source, super().execute_path(action, path))

    def _shown(
        self, source: int, result: tuple[np.int64, float, bool, bool, dict[str, Any]]
    ) -> tuple[np.int64, float, bool, bool, dict[str, Any]]:
        observation, _reward, terminated, truncated, info = result
        session = self.session
        event = {
            "type": "step",
            "episode": session.current[0],
            "from": self.model.state_names[source],
            "to": self.model.state_names[int(observation)],
            "option": info["option"],
            "path": _path(info["path"]),
            "duration": round(float(info["duration"]), 3),
            "refused": bool(info["refused"]),
            "reason": info["reason"],
            "terminated": bool(terminated),
            "truncated": bool(truncated),
            "pace": session.pace,
        }
        session.steps.append(event)
        session.publish(event)
        session.control.wait(session.pace)
        return result


class _PublishingLog(CommandLog):
    """The durable command log, also shown to the person (refusals with their reasons)."""

    def __init__(self, path: Path, session: LiveSession) -> None:
        super().__init__(path)
        self.session = session

    def append(self, record: CommandRecord) -> None:
        super().append(record)
        self.session.map_commands[self.session.map_index] += 1
        self.session.publish(
            {
                "type": "command",
                "episode": record.episode,
                "step": record.step,
                "state": record.state,
                "command": command_to_dict(record.command),
                "accepted": record.accepted,
                "reason": record.reason,
            }
        )


def _map_record(spec: MapConfig) -> dict[str, Any]:
    """A map config as the session record keeps it: a file path made absolute."""
    data = spec.model_dump(mode="json", exclude_none=True)
    if spec.path is not None:
        data["path"] = str(Path(spec.path).resolve())
    return data


@dataclass
class EpisodeRecord:
    episode: int
    start: str
    options: int
    reached_goal: bool
    digest: str
    map: int = 0
    """Its map's index in the session's sequence of maps."""


class LiveSession:
    """One person guiding one learner; the guided loop runs in :meth:`start`'s thread.

    :param config: the run config (map, env, learner, user reward, seed).
    :param out: folder for ``commands.jsonl``, ``config.yaml`` and ``session.json``.
    :param pace: seconds the robot waits at each decision for a command, and the seconds
        each option's motion is shown (0: as fast as the learner runs).
    :param publish: receives every event (called from the loop thread).
    """

    def __init__(
        self,
        config: RunConfig,
        out: Path,
        pace: float = 0.6,
        publish: Publish | None = None,
        maps: Sequence[MapConfig] = (),
    ) -> None:
        if not 0 <= pace <= MAX_PACE:  # also refuses nan
            raise ValueError(f"pace must be between 0 and {MAX_PACE:g} seconds, got {pace}")
        self.config = config
        self.sequence: list[MapConfig] = [config.map, *maps]
        """The maps guided in turn (:meth:`next_map`); the config's own map first."""
        self.map_index = 0
        self.map_commands = [0] * len(self.sequence)
        """Commands logged on each map of :attr:`sequence`."""
        self.out = Path(out)
        self.pace = pace
        self.subscribers: list[Publish] = [publish] if publish is not None else []
        self.control = _Control()
        self._build()
        log_path = self.out / LOG_NAME
        if log_path.exists() and log_path.stat().st_size:
            raise ValueError(f"{log_path} already holds a session; choose another --out")
        self.log = _PublishingLog(log_path, self)
        log_path.touch()
        self.user = LiveUser(self)
        self.episodes: list[EpisodeRecord] = []
        self.steps: list[Event] = []
        self.current = (0, 0)
        self.running = False
        self.tasks = 0
        self._thread: threading.Thread | None = None
        self._write_record()

    task = "navigation"
    """What a "Fetch the medicine" request runs (``retrieval``: :mod:`ugrl.live.retrieval`)."""

    def _build(self) -> None:
        """The setup of the current map, the learner carried from the previous one's."""
        previous: Setup | None = getattr(self, "setup", None)
        base = next_map_setup(self.config, self.sequence[self.map_index], previous)
        self.setup: Setup = replace(base, env=LiveNavEnv(base.env, self))

    def next_map(self) -> None:
        """Move on to the next map of :attr:`sequence` between tasks; the deep learner keeps
        its networks and its command data (:func:`ugrl.experiments.common.carry`), the
        tabular learner starts a fresh table there."""
        with self.control.cond:
            if self.running or self.tasks:
                raise CommandError("finish the running task before moving to the next map")
            if self.map_index + 1 >= len(self.sequence):
                raise CommandError("this is the session's last map")
            self.map_index += 1
            self._build()
        self._write_record()
        self.publish(self.map_event())
        self.publish(self.status_event())

    @property
    def learner(self) -> GuidedLearner:
        return self.setup.learner

    # -- what the page sees ------------------------------------------------------------

    def publish(self, event: Event) -> None:
        for subscriber in list(self.subscribers):
            subscriber(event)

    def map_event(self) -> Event:
        gmap = self.setup.env.gmap
        return {
            "type": "map",
            "name": gmap.name,
            "walls": cell_rows(gmap),  # walls, zone, slow floor and doors, as in the map file
            "via_points": {name: list(cell) for name, cell in gmap.via_points.items()},
            "start": gmap.start,
            "goal": gmap.goal,
            "task": self.task,
            "learner": self.setup.kind,
        }

    def status_event(self) -> Event:
        """At rest the robot is shown where the next task starts (the map's start, not where
        pre-training or the last episode left it), with the start's options and the learner's
        proposal there."""
        env = self.setup.env
        event: Event = {
            "type": "status",
            "paused": self.control.paused,
            "running": self.running,
            "tasks": self.tasks,
            "episodes": len(self.episodes),
            "robot": env.model.state_names[env.state],
            "task": self.task,
            "digest": q_digest(self.learner),
            "map": self.map_index,
            "maps": [
                {"name": describe_map(spec), "commands": n}
                for spec, n in zip(self.sequence, self.map_commands, strict=True)
            ],
        }
        if not self.running:
            model = self.setup.model
            start = model.state_index(env.gmap.start)
            options = self.option_rows(start)
            event["robot"] = env.gmap.start
            event["options"] = options
            if options:
                event["proposed"] = max(options, key=lambda row: row["q_comp"])["option"]
        return event

    def option_rows(self, state: int) -> list[dict[str, Any]]:
        """``q_task``, ``r_user`` and ``q_comp`` of each applicable option in ``state``."""
        model, tables = self.setup.model, self.setup.learner.tables()
        return [
            {
                "option": model.action_name(int(a)),
                "q_task": round(float(tables.q_task[state, a]), 5),
                "r_user": round(float(tables.r_user[state, a]), 5),
                "q_comp": round(float(tables.q_comp[state, a]), 5),
            }
            for a in np.flatnonzero(model.mask[state])
        ]

    def decision_event(self, decision: Decision) -> Event:
        model = self.setup.model
        state = model.state_index(decision.state)
        proposed = model.action_index(*parse_option(decision.proposed))
        options = self.option_rows(state)
        return {
            "type": "decision",
            "episode": decision.episode,
            "step": decision.step,
            "state": decision.state,
            "proposed": decision.proposed,
            "plan": _path(model.paths[(state, proposed)]),
            "options": options,
        }

    # -- what the person does ------------------------------------------------------------

    def ask(self, key: tuple[int, int], event: Event) -> Command | None:
        """Publish a decision, wait up to ``pace`` s (and while paused) for the person, and
        return the oldest queued command (``None``: none). A discourage meant for another
        decision is dropped and the person told so."""
        self.current = key
        self.publish(event)
        control = self.control
        control.wait(self.pace, until_command=True)
        with control.cond:
            while control.commands:
                command, meant_for = control.commands.popleft()
                if isinstance(command, Discourage) and meant_for not in (None, self.current):
                    self.publish(
                        {
                            "type": "dropped",
                            "command": command_to_dict(command),
                            "reason": "the robot had already chosen; discourage its new choice",
                        }
                    )
                    continue
                self.publish({"type": "queue", "queued": len(control.commands)})
                return command
        return None

    def submit(self, command: Command, decision: tuple[int, int] | None = None) -> None:
        """Queue a command for the next decision (``decision``: the one it was meant for).

        A joystick push replaces a queued, not yet used push: a held arrow key must not
        pile up pushes for decisions to come. A full queue (:data:`MAX_QUEUED`) raises
        ``CommandError``.
        """
        with self.control.cond:
            queue = self.control.commands
            if isinstance(command, Joystick):
                kept = [item for item in queue if not isinstance(item[0], Joystick)]
                queue.clear()
                queue.extend(kept)
            if len(queue) >= MAX_QUEUED:
                raise CommandError(
                    f"the command queue is full ({MAX_QUEUED} waiting for the robot's next "
                    "decisions); wait for it to take them"
                )
            queue.append((command, decision))
            self.control.cond.notify_all()
            queued = len(queue)
        self.publish({"type": "queue", "queued": queued})

    def set_paused(self, paused: bool) -> None:
        with self.control.cond:
            self.control.paused = paused
            self.control.cond.notify_all()
        self.publish(self.status_event())

    def request_task(self) -> None:
        """ "Fetch the medicine": one more episode from the map's start towards the goal."""
        with self.control.cond:
            self.tasks += 1
            self.control.cond.notify_all()
        self.publish(self.status_event())

    # -- the loop thread -----------------------------------------------------------------

    def start(self) -> None:
        self._thread = threading.Thread(target=self._run, name="ugrl-live-loop", daemon=True)
        self._thread.start()

    def close(self, timeout: float = 5.0) -> None:
        with self.control.cond:
            self.control.closed = True
            self.control.cond.notify_all()
        if self._thread is not None:
            self._thread.join(timeout)

    def _run(self) -> None:
        control = self.control
        while True:
            with control.cond:
                control.cond.wait_for(lambda: control.closed or self.tasks > 0)
                if control.closed:
                    return
                self.tasks -= 1
                self.running = True
            self.publish(self.status_event())
            try:
                self.run_one()
            except SessionClosed:
                return
            except Exception as err:  # shown to the person; the server keeps serving
                self.running = False
                self.publish({"type": "error", "message": f"episode failed: {err}"})
                return

    def run_one(self) -> EpisodeRecord:
        """Run one guided episode from the map's start (in the calling thread)."""
        setup = self.setup
        episode, start = len(self.episodes), setup.env.gmap.start
        self.current = (episode, 0)
        self.publish({"type": "episode", "episode": episode, "start": start})
        result = run_episode(
            setup.env, setup.learner, self.user, setup.learner, episode, self.log, start=start
        )
        record = EpisodeRecord(
            episode,
            start,
            len(result.actions),
            result.reached_goal,
            q_digest(setup.learner),
            self.map_index,
        )
        self.episodes.append(record)
        self.running = False
        self._write_record()
        self.publish(
            {
                "type": "episode_end",
                "episode": episode,
                "reached_goal": result.reached_goal,
                "options": len(result.actions),
                "commands": result.commands,
                "duration": round(result.duration, 3),
                "digest": record.digest,
            }
        )
        self.publish(self.status_event())
        return record

    def _write_record(self) -> None:
        data = self.config.model_dump(mode="json", exclude_none=True)
        if self.config.map.path is not None:
            data["map"]["path"] = str(Path(self.config.map.path).resolve())
        write_text(self.out / CONFIG_NAME, yaml.safe_dump(data, sort_keys=False))
        write_json(
            self.out / SESSION_NAME,
            {
                "task": self.task,
                "config": CONFIG_NAME,
                "log": LOG_NAME,
                "episodes": [vars(e) for e in self.episodes],
                "digest": q_digest(self.learner),
                "log_records": len(self.log.records),
                "log_head": self.log.head,
                "maps": [_map_record(spec) for spec in self.sequence],
                "map": self.map_index,
            },
        )
