"""The live retrieval session: "fetch the medicine" in PyBullet, with the head camera shown.

A config with a ``retrieval:`` section makes ``ugrl live`` start a :class:`RetrievalSession`.
The learner is first taught on the task model, as the experiment does
(:func:`ugrl.experiments.retrieval.learn_task_model`); then each "Fetch the medicine" request
runs one physical episode of :class:`envs.retrieval.RetrievalEnv` (headless PyBullet,
``DIRECT``): walk to the basket's via point, ``search`` with the head camera, ``pickup``
(align on the detector's bearing and range, lift) and carry it back, the learner updating
from the real outcomes as :func:`ugrl.experiments.retrieval.execute` does (the tabular
learner at ``retrieval.physical_alpha``). Either learner kind (``learner.kind``) runs it: the
options table shows its ``tables()`` (the deep agent's critics and clamped reward network).

The decision and command flow is the navigation session's where it applies: at every
decision the greedy proposal is shown and the person may discourage a navigation option
(the learner chooses again), set a subgoal (the shortest route of navigation options to a
via point, each commanded and encouraged through the bias table), or command an option by
name. Commands are logged in the same :class:`envs.command_log.CommandLog`, refused ones
with the reason. ``search`` and ``pickup`` cannot be discouraged, and a joystick push is
refused: the physical robot follows the options' planned paths.

The camera: the env's detector is wrapped (:class:`TappedDetector`), so every frame that
the robot's perception sees is also offered to the page, with the detector's box drawn
(:func:`perception.drawing.draw_detection`), at most one every ``frame_interval`` seconds
(and whenever the detector's verdict changes), JPEG, base64, at most 160 pixels a side.
The env itself is unchanged.
"""

from __future__ import annotations

import base64
import heapq
import math
import time
from collections.abc import Callable
from pathlib import Path
from typing import Any

import cv2
import numpy as np

from algos.bias import BiasTable
from algos.protocols import GuidedLearner
from algos.tabular import SMDPQLearner
from algos.transition import Transition
from algos.user_reward import TabularUserReward
from envs.command_log import CommandRecord
from envs.rendering import cell_rows
from envs.retrieval import RetrievalEnv
from envs.retrieval_task import CARRY, PHASES, TaskModel
from envs.scene import world_to_cell
from envs.user_commands import ActionCommand, Command, CommandError, Discourage, Joystick, Subgoal
from perception.basket import BasketDetector, Detection
from perception.detector_config import DetectorConfig
from perception.drawing import draw_detection
from ugrl.config import RunConfig
from ugrl.experiments.retrieval import RetrievalExperiment, learn_task_model, make_env
from ugrl.live.session import EpisodeRecord, Event, LiveSession, Publish, _path, q_digest

FRAME_INTERVAL = 0.2
"""Seconds between two camera frames sent to the page (at most ~5 frames/s)."""
FRAME_MAX_SIDE = 160
"""Frames larger than this (pixels, either side) are scaled down before encoding."""
MAX_PATH_POINTS = 150
"""An option's executed path is thinned to at most this many points for the page."""


class TappedDetector(BasketDetector):
    """The env's own detector, also handing each frame and its detection to ``tap``."""

    def __init__(
        self, config: DetectorConfig, tap: Callable[[np.ndarray, Detection], None]
    ) -> None:
        super().__init__(config)
        self.tap = tap

    def detect(
        self,
        rgb: np.ndarray,
        depth: np.ndarray | None = None,
        *,
        camera_pitch: float | None = None,
    ) -> Detection:
        det = super().detect(rgb, depth, camera_pitch=camera_pitch)
        self.tap(rgb, det)
        return det


def encode_frame(rgb: np.ndarray, det: Detection) -> tuple[str, int, int]:
    """``data:image/jpeg;base64,...`` of the frame with the detector's box, and its size."""
    image = draw_detection(rgb, det)
    height, width = image.shape[:2]
    scale = FRAME_MAX_SIDE / max(height, width)
    if scale < 1:
        width, height = max(1, round(width * scale)), max(1, round(height * scale))
        image = cv2.resize(image, (width, height), interpolation=cv2.INTER_AREA)
    ok, data = cv2.imencode(
        ".jpg", cv2.cvtColor(image, cv2.COLOR_RGB2BGR), [cv2.IMWRITE_JPEG_QUALITY, 85]
    )
    if not ok:
        raise RuntimeError("could not encode a camera frame")
    return (
        "data:image/jpeg;base64," + base64.b64encode(data.tobytes()).decode("ascii"),
        width,
        height,
    )


def detection_dict(det: Detection) -> dict[str, Any]:
    return {
        "found": bool(det.found),
        "bearing_deg": None if not det.found else round(math.degrees(det.bearing), 2),
        "distance_m": None if det.distance is None else round(float(det.distance), 3),
        "confidence": round(float(det.confidence), 3),
        "bbox": [int(v) for v in det.bbox] if det.bbox else None,
    }


def _spec(config: RunConfig) -> RetrievalExperiment:
    return config.retrieval if config.retrieval is not None else RetrievalExperiment()


class RetrievalSession(LiveSession):
    """One person watching (and guiding) the physical medicine retrieval.

    Same interface as :class:`~ugrl.live.session.LiveSession` (the server does not tell them
    apart); ``frame_interval`` throttles the camera frames sent to the page.
    """

    task = "retrieval"

    def __init__(
        self,
        config: RunConfig,
        out: Path,
        pace: float = 0.6,
        publish: Publish | None = None,
        frame_interval: float = FRAME_INTERVAL,
    ) -> None:
        self.frame_interval = frame_interval
        self.frames_sent = 0
        self.option = ""
        self._phase = PHASES[0]
        self._last_frame = -math.inf
        self._last_found: bool | None = None
        self._pending: tuple[np.ndarray, Detection] | None = None
        super().__init__(config, out, pace, publish)

    def _build(self) -> None:
        config = self.config
        spec = _spec(config)
        learner, model = learn_task_model(config)
        self.model: TaskModel = model
        if isinstance(learner, SMDPQLearner):
            reward_cfg = config.user_reward
            # H_w over every state of the task model (with its search and pickup failures),
            # not only the start: the person may guide the robot from any of them.
            horizon = reward_cfg.resolve_horizon([model.option_model()], config.learner.gamma)
            learner.user_reward = TabularUserReward(
                BiasTable(model.mask),
                reward_cfg.beta,
                reward_cfg.bounds(horizon) if reward_cfg.bounded else None,
            )
            learner.alpha = spec.physical_alpha
        # commands go where the learner reads them: the tabular bias table, or the deep
        # agent's command data that trains its user-reward network (bounded at build)
        self.bias = learner.bias
        self._learner = learner
        self.env: RetrievalEnv = make_env(config, physics=True)
        self.env.detector = TappedDetector(self.env.detector.config, self._on_frame)
        self._names = {model.action_name(a): a for a in range(model.n_actions)}

    @property
    def learner(self) -> GuidedLearner:
        return self._learner

    # -- the camera ------------------------------------------------------------------------

    def _on_frame(self, rgb: np.ndarray, det: Detection) -> None:
        now = time.monotonic()
        changed = det.found != self._last_found
        if now - self._last_frame >= self.frame_interval or (
            changed and now - self._last_frame >= self.frame_interval / 4
        ):
            self._send_frame(rgb, det, now)
        else:
            self._pending = (rgb.copy(), det)

    def _flush_frame(self) -> None:
        """The option's last frame not sent yet (the page then shows how the option ended)."""
        if self._pending is not None:
            rgb, det = self._pending
            self._send_frame(rgb, det, time.monotonic())

    def _send_frame(self, rgb: np.ndarray, det: Detection, now: float) -> None:
        self._pending = None
        self._last_frame, self._last_found = now, det.found
        image, width, height = encode_frame(rgb, det)
        self.frames_sent += 1
        self.publish(
            {
                "type": "frame",
                "episode": self.current[0],
                "index": self.frames_sent,
                "option": self.option,
                "phase": self._phase,
                "image": image,
                "width": width,
                "height": height,
                "detection": detection_dict(det),
            }
        )

    # -- what the page sees ------------------------------------------------------------------

    def _via_cell(self, via: int) -> list[float]:
        return [float(v) for v in self.env.gmap.via_points[self.model.via_names[via]]]

    def map_event(self) -> Event:
        event = self._map_of(self.env)
        event["goal"] = self.model.via_names[self.model.object_via]
        event["object"] = self.model.via_names[self.model.object_via]
        return event

    def _map_of(self, env: RetrievalEnv) -> Event:
        gmap = env.gmap
        return {
            "type": "map",
            "name": gmap.name,
            "walls": cell_rows(gmap),
            "via_points": {name: list(cell) for name, cell in gmap.via_points.items()},
            "start": gmap.start,
            "goal": gmap.goal,
            "task": self.task,
            "learner": self.learner.kind,
        }

    def status_event(self) -> Event:
        via, phase = self.model.split(self.env.state)
        return {
            "type": "status",
            "paused": self.control.paused,
            "running": self.running,
            "tasks": self.tasks,
            "episodes": len(self.episodes),
            "robot": self.model.via_names[via],
            "phase": PHASES[phase],
            "task": self.task,
            "digest": q_digest(self.learner),
        }

    def _decision(self, episode: int, step: int, state: int, proposed: int) -> Event:
        model, learner = self.model, self.learner
        via, phase = model.split(state)
        tables = learner.tables()
        plan = (
            _path(np.asarray(model.paths[(via, proposed)], dtype=np.float64))
            if proposed < 2 * model.n_via
            else [self._via_cell(via)]
        )
        return {
            "type": "decision",
            "episode": episode,
            "step": step,
            "state": model.via_names[via],
            "phase": PHASES[phase],
            "state_name": model.state_name(state),
            "proposed": model.action_name(proposed),
            "plan": plan,
            "options": [
                {
                    "option": model.action_name(int(a)),
                    "q_task": round(float(tables.q_task[state, a]), 5),
                    "r_user": round(float(tables.r_user[state, a]), 5),
                    "q_comp": round(float(tables.q_comp[state, a]), 5),
                }
                for a in np.flatnonzero(model.mask[state])
            ],
        }

    def _executed_path(self, via: int) -> list[list[float]]:
        traj = self.env.traces[-1].trajectory if self.env.traces else []
        if len(traj) < 2:
            return [self._via_cell(via), self._via_cell(via)]
        points = np.asarray(traj, dtype=np.float64)
        keep = np.unique(np.linspace(0, len(points) - 1, MAX_PATH_POINTS).round().astype(int))
        cells = [world_to_cell(p, self.env.cell_size) for p in points[keep]]
        return _path(np.asarray(cells))

    # -- commands ------------------------------------------------------------------------------

    def _route(self, via: int, target: int) -> list[int]:
        """Navigation options of the shortest-duration route between two via points."""
        model = self.model
        best, came = {via: 0.0}, {}
        frontier = [(0.0, via)]
        while frontier:
            cost, here = heapq.heappop(frontier)
            if here == target:
                break
            if cost > best[here]:
                continue
            for a in map(int, np.flatnonzero(model.nav_mask[here])):
                nxt, new = int(model.nav_next[here, a]), cost + float(model.nav_duration[here, a])
                if new < best.get(nxt, math.inf):
                    best[nxt], came[nxt] = new, (here, a)
                    heapq.heappush(frontier, (new, nxt))
        if target not in best:
            names = model.via_names
            raise CommandError(f"no route of options from {names[via]} to {names[target]}")
        route: list[int] = []
        while target != via:
            target, action = came[target]
            route.append(action)
        return route[::-1]

    def _option(self, name: str, state: int) -> int:
        if name not in self._names:
            raise CommandError(f"unknown option {name!r}")
        action = self._names[name]
        if not self.model.mask[state, action]:
            raise CommandError(f"{name} is not applicable at {self.model.state_name(state)}")
        return action

    def _resolve(self, command: Command, state: int, proposed: int) -> tuple[int, bool, list[int]]:
        """(action to execute, commanded?, queued route steps); ``CommandError`` if refused."""
        model = self.model
        if isinstance(command, Joystick):
            raise CommandError(
                "the physical robot follows the options' planned paths; joystick pushes "
                "steer only the navigation session"
            )
        if isinstance(command, Discourage):
            vetoed = self._option(command.option, state)
            if vetoed >= 2 * model.n_via:
                raise CommandError(
                    f"{command.option} is a step of the task itself; only navigation options "
                    "can be discouraged"
                )
            self.bias.discourage(state, vetoed)
            allowed = self.env.action_masks()
            allowed[vetoed] = False
            choice = self.learner.act(state, allowed, explore=False) if allowed.any() else proposed
            return choice, False, []
        if isinstance(command, Subgoal):
            if command.target not in model.via_names:
                raise CommandError(f"unknown via point {command.target!r}")
            via, _ = model.split(state)
            target = model.via_names.index(command.target)
            if target == via:
                raise CommandError(f"subgoal {command.target!r} is where the robot already is")
            route = self._route(via, target)
            return route[0], True, route[1:]
        assert isinstance(command, ActionCommand)
        return self._option(command.option, state), True, []

    def _obey(
        self, command: Command, state: int, proposed: int, episode: int, step: int
    ) -> tuple[int, bool, list[int]]:
        name = self.model.state_name(state)
        try:
            outcome = self._resolve(command, state, proposed)
        except CommandError as err:
            self.log.append(CommandRecord(episode, step, name, command, False, str(err)))
            return proposed, False, []
        self.log.append(CommandRecord(episode, step, name, command, True))
        return outcome

    # -- one physical episode ----------------------------------------------------------------

    def run_one(self) -> EpisodeRecord:
        """Fetch the medicine once, physically (in the calling thread)."""
        env, model, learner = self.env, self.model, self.learner
        episode = len(self.episodes)
        start = model.via_names[model.start]
        seed = self.config.seed + episode
        self.current = (episode, 0)
        self.option, self._phase = "", PHASES[0]
        self._last_found, self._pending = None, None
        self.publish({"type": "episode", "episode": episode, "start": start, "seed": seed})
        state = int(env.reset(seed=seed)[0])
        queued: list[int] = []
        commands, options, duration = 0, 0, 0.0
        terminated = done = False
        while not done:
            mask = env.action_masks()
            commanded = bool(queued)
            if queued and mask[queued[0]]:
                action = queued.pop(0)
            else:
                queued, commanded = [], False  # a stuck robot is not where the route went on
                action = learner.act(state, mask, explore=False)
                key = (episode, options)
                command = self.ask(key, self._decision(episode, options, state, action))
                if command is not None:
                    commands += 1
                    action, commanded, queued = self._obey(command, state, action, *key)
            if commanded:
                self.bias.encourage(state, action)
            via, phase = model.split(state)
            self.option, self._phase = model.action_name(action), PHASES[phase]
            nxt, reward, terminated, truncated, info = env.step(action)
            self._flush_frame()
            learner.update(
                Transition(
                    state,
                    action,
                    reward,
                    info["duration"],
                    int(nxt),
                    info["action_mask"],
                    terminated,
                )
            )
            options += 1
            duration += float(info["duration"])
            to_via, to_phase = model.split(int(nxt))
            event = {
                "type": "step",
                "episode": episode,
                "from": model.via_names[via],
                "to": model.via_names[to_via],
                "from_state": model.state_name(state),
                "to_state": model.state_name(int(nxt)),
                "option": info["option"],
                "phase": PHASES[to_phase],
                "path": self._executed_path(via),
                "duration": round(float(info["duration"]), 3),
                "refused": bool(info["refused"]),
                "success": bool(info["success"]),
                "reason": info["reason"],
                "terminated": bool(terminated),
                "truncated": bool(truncated),
                "pace": self.pace,
            }
            self.steps.append(event)
            self.publish(event)
            self.control.wait(self.pace)
            state, done = int(nxt), terminated or truncated
        record = EpisodeRecord(episode, start, options, bool(terminated), q_digest(learner))
        self.episodes.append(record)
        self.running = False
        self._write_record()
        _, final_phase = model.split(state)
        self.publish(
            {
                "type": "episode_end",
                "episode": episode,
                "reached_goal": bool(terminated),
                "carried": final_phase == CARRY,
                "options": options,
                "commands": commands,
                "duration": round(duration, 3),
                "digest": record.digest,
            }
        )
        self.publish(self.status_event())
        return record

    def close(self, timeout: float = 5.0) -> None:
        super().close(timeout)
        if self._thread is None or not self._thread.is_alive():
            self.env.close()
