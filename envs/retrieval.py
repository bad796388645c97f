"""The medicine-retrieval task (paper section 4.3) as a Gymnasium SMDP env.

The robot starts where the patient is, walks to the via point near the medicine, searches
for the pink basket with its head camera, aligns and lifts the basket with its head, and
carries it back. The decision problem is the navigation SMDP of :mod:`envs.smdp` times a
task phase; the options are the navigation options (same via points, same harmonic and
line controllers, same paths) plus ``search`` and ``pickup``.

Two executions of one SMDP share the class:

* ``physics=True``: every option runs in a headless PyBullet scene
  (:class:`envs.retrieval_robot.RetrievalRobot`: navigation along the planned path,
  ``search`` and ``pickup`` on what the detector sees).
* ``physics=False``: the *task model* (:mod:`envs.retrieval_task`): option outcomes and
  durations from the planned paths and nominal search and pickup times. Tabular learning
  runs here in milliseconds; the learned table then drives the physical robot.

This module is the env over both: the episode's starting state (the basket's and the
distractors' places drawn from the env's generator), masks, refusals, rewards and
rendering.
"""

from __future__ import annotations

import dataclasses
import math
from pathlib import Path
from typing import Any

import gymnasium as gym
import numpy as np
from gymnasium import spaces

from envs.maps import GridMap
from envs.navigation import resolve_map
from envs.rendering import render_rgb
from envs.retrieval_robot import OptionTrace, RetrievalRobot, via_world_xy
from envs.retrieval_task import PHASES, SEEK, build_task_model
from envs.robot import TIME_STEP, Robot, RobotConfig
from envs.scene import Scene, SceneConfig, cell_to_world, world_to_cell
from perception.basket import BasketDetector
from perception.detector_config import DetectorConfig


class RetrievalEnv(gym.Env[np.int64, np.int64]):
    """Fetch the pink basket of medicine from near ``object_via`` and bring it to the start.

    ## Description
    The paper's MavHome retrieval task (Wang et al., section 4.3). The state is the via
    point the robot is at and the task phase (``seek``: basket not located; ``found``:
    located from here; ``carry``: held). Options are the navigation options of the grid env
    (harmonic and line controllers between via points, through the safety supervisor) plus
    ``search`` (scan with the neck and head until the detector sees the basket; fails after
    a full scan) and ``pickup`` (turn to the basket by the neck angle, close the distance
    on the detector's bearing and range, lift with the head; the basket is attached only if
    it really is within reach and centred, otherwise the option fails and the phase returns
    to ``seek``). With ``physics=True`` each option runs in PyBullet (headless); with
    ``physics=False`` outcomes and durations come from the task model (for fast learning):
    the nominal (successful) outcome, or with ``sample_outcomes`` one sampled from the
    model's calibrated search and pickup failures.
    ``info["duration"]`` is the option's duration ``tau``; learners discount by ``gamma ** tau``.

    ## Action Space
    ``Discrete(2 * n_via + 2)``: ``a < 2 n_via`` is primitive ``("harmonic", "line")[a // n_via]``
    towards via point ``a % n_via`` (the grid env's indices); ``2 n_via`` is ``search``,
    ``2 n_via + 1`` is ``pickup``. ``action_masks()`` gives the applicable ones; an
    inapplicable option is refused: nothing moves, the step takes ``refusal_duration``.

    ## Observation Space
    | obs | meaning |
    |---|---|
    | ``Discrete(3 * n_via)`` | ``phase * n_via + via``; phases ``seek=0, found=1, carry=2`` |

    ## Rewards
    Goal-only: ``goal_reward`` when an option ends at the start with the basket carried
    (physically: still attached to the head), 0 otherwise.

    ## Starting State
    The map's start in phase ``seek``; the basket at a random pose (distance
    ``basket_distance`` metres from ``object_via``, any bearing and yaw, clear of walls)
    drawn from ``self.np_random``.
    On the task model (``physics=False``), ``options={"state": "via-003/carry"}`` starts in
    any non-goal task state instead (exploring starts for learners); a physical episode
    always starts at the start, without the basket.

    ## Episode End
    ``terminated`` at ``(start, carry)``; ``truncated`` after ``max_options`` options. The
    final ``info`` carries ``is_success`` (SB3's and rl-zoo3's success rate read it).

    ## Arguments
    ``gmap``, ``object_via``, ``physics``, ``clearance``, ``option_range``, ``speed``,
    ``goal_reward``, ``max_options``, ``refusal_duration``, ``camera_size`` (square head
    camera, pixels), ``basket_distance``, ``distractors`` (coloured non-basket objects near
    the basket), ``record_frames`` (keep annotated camera frames in ``self.frames``),
    ``robot`` (:class:`~envs.robot.RobotConfig`), ``render_mode`` (``"rgb_array"``: top view),
    ``basket_size`` (outer width, depth, height, metres: the scene's basket and the size the
    detector's depth-free distance assumes; measure it with ``ugrl calibrate-basket``),
    ``camera_depth`` (the head camera gives depth, which the detector then uses for range;
    ``False``: an RGB-only camera, range from the basket's apparent size),
    ``camera_white_balance`` (R, G, B gains the detector applies to every frame: a real
    camera's white balance correction, from ``ugrl calibrate-basket``).

    ## Version History
    * v0: initial version.
    """

    metadata = {"render_modes": ["rgb_array"], "render_fps": 4}

    def __init__(
        self,
        gmap: GridMap | str | Path = "default",
        object_via: str = "via-005",
        physics: bool = True,
        clearance: float = 1.0,
        option_range: float = 30.0,
        speed: float = 1.0,
        goal_reward: float = 1.0,
        max_options: int = 40,
        refusal_duration: float = 1.0,
        camera_size: int = 128,
        basket_distance: tuple[float, float] = (0.35, 0.7),
        distractors: int = 2,
        record_frames: bool = False,
        robot: RobotConfig | None = None,
        render_mode: str | None = None,
        sample_outcomes: bool = False,
        basket_size: tuple[float, float, float] = (0.12, 0.12, 0.08),
        camera_depth: bool = True,
        camera_white_balance: tuple[float, float, float] = (1.0, 1.0, 1.0),
    ) -> None:
        if render_mode is not None and render_mode not in self.metadata["render_modes"]:
            raise ValueError(f"unknown render_mode {render_mode!r}; known: rgb_array")
        if max_options < 1:
            raise ValueError(f"max_options must be >= 1, got {max_options}")
        self.gmap = resolve_map(gmap)
        self.model = build_task_model(
            self.gmap, object_via, clearance, option_range, speed, goal_reward
        )
        self.physics = physics
        self.sample_outcomes = sample_outcomes
        self.model_speed = speed
        self.option_range = option_range
        self.max_options = max_options
        self.refusal_duration = refusal_duration
        self.camera_size = camera_size
        self.basket_distance = basket_distance
        self.n_distractors = distractors
        self.record_frames = record_frames
        self.robot_config = dataclasses.replace(
            robot or RobotConfig(), width=camera_size, height=camera_size
        )
        self.render_mode = render_mode
        self.observation_space = spaces.Discrete(self.model.n_states)
        self.action_space = spaces.Discrete(self.model.n_actions)
        self.basket_size = basket_size
        self.camera_depth = camera_depth
        self._detector = BasketDetector(
            DetectorConfig(
                basket_width_m=basket_size[0],
                basket_height_m=basket_size[2],
                white_balance=camera_white_balance,
            )
        )
        self._wall_distance = self.gmap.wall_distance()
        self._path_points = np.concatenate(
            [
                np.array([cell_to_world(c, self.cell_size) for c in path])
                for path in self.model.paths.values()
            ]
        )
        self.physical: RetrievalRobot | None = None
        """The scene, robot and detector of physical episodes (built on the first one)."""
        self.state = self.model.state(self.model.start, SEEK)
        self.options_taken = 0
        self.traces: list[OptionTrace] = []
        self.basket_xy = np.zeros(2)

    # -- set-up ------------------------------------------------------------------------------
    @property
    def cell_size(self) -> float:
        return SceneConfig().cell_size

    def via_xy(self, via: int) -> np.ndarray:
        return via_world_xy(self.gmap, self.model, via, self.cell_size)

    @property
    def detector(self) -> BasketDetector:
        """What physical episodes see the basket with (the live page taps it)."""
        return self._detector

    @detector.setter
    def detector(self, detector: BasketDetector) -> None:
        self._detector = detector
        if self.physical is not None:
            self.physical.detector = detector

    @property
    def scene(self) -> Scene | None:
        """The PyBullet scene of physical episodes (``None`` before the first one)."""
        return None if self.physical is None else self.physical.scene

    @property
    def robot(self) -> Robot | None:
        return None if self.physical is None else self.physical.robot

    @property
    def sighting(self) -> np.ndarray | None:
        """Where this episode's last successful search saw the basket (world ``x, y, z``)."""
        return None if self.physical is None else self.physical.sighting

    @property
    def frames(self) -> list[tuple[str, np.ndarray]]:
        """This episode's annotated camera frames (physical, with ``record_frames``)."""
        return [] if self.physical is None else self.physical.frames

    def _time_units(self, sim_steps: int) -> float:
        """Simulated time in the SMDP's unit: one cell at ``speed``, at the nominal speed."""
        cells_per_s = self.robot_config.speed / self.cell_size
        return sim_steps * TIME_STEP * cells_per_s / self.model_speed

    def _free_xy(
        self,
        centre: np.ndarray,
        radius: tuple[float, float],
        min_wall: float,
        avoid: list[np.ndarray],
        min_gap: float,
        path_gap: float,
    ) -> np.ndarray:
        dist = self._wall_distance
        path_pts = self._path_points
        for _ in range(2000):
            r = self.np_random.uniform(*radius)
            ang = self.np_random.uniform(-math.pi, math.pi)
            xy = centre + r * np.array([math.cos(ang), math.sin(ang)])
            row, col = (round(v) for v in world_to_cell(xy, self.cell_size))
            if not (0 <= row < dist.shape[0] and 0 <= col < dist.shape[1]):
                continue
            if dist[row, col] < min_wall:
                continue
            if any(np.linalg.norm(xy - q) < min_gap for q in avoid):
                continue
            if path_gap > 0 and np.min(np.linalg.norm(path_pts - xy, axis=1)) < path_gap:
                continue
            return xy
        raise RuntimeError("no free place for an object near the via point")

    def reset(
        self, *, seed: int | None = None, options: dict[str, Any] | None = None
    ) -> tuple[np.int64, dict[str, Any]]:
        super().reset(seed=seed)
        self.state = self._start_state((options or {}).get("state"))
        self.options_taken = 0
        self.traces = []
        obj_xy = self.via_xy(self.model.object_via)
        # off every planned path, so that arriving robots do not push it away
        self.basket_xy = self._free_xy(obj_xy, self.basket_distance, 3.0, [], 0.0, 0.2)
        basket_yaw = float(self.np_random.uniform(-math.pi, math.pi))
        placed = [self.basket_xy, obj_xy]
        distractor_xy = []
        for _ in range(self.n_distractors):
            xy = self._free_xy(obj_xy, (0.6, 1.4), 2.0, placed, 0.4, 0.25)
            placed.append(xy)
            distractor_xy.append(xy)
        if self.physical is not None:
            self.physical.clear()
        if self.physics:
            if self.physical is None:
                self.physical = RetrievalRobot(
                    self.gmap,
                    self.model,
                    self.robot_config,
                    self.detector,
                    basket_size=self.basket_size,
                    camera_depth=self.camera_depth,
                    distractors=self.n_distractors,
                    record_frames=self.record_frames,
                )
            self.physical.place(self.basket_xy, basket_yaw, distractor_xy, self.np_random)
        return np.int64(self.state), {"action_mask": self.action_masks(), "phase": PHASES[SEEK]}

    def _start_state(self, name: str | None) -> int:
        m = self.model
        if name is None:
            return m.state(m.start, SEEK)
        if self.physics:
            raise ValueError(
                "a physical episode starts at the start: options['state'] is for the task model"
            )
        try:
            state = m.state_index(name)
        except KeyError as err:
            raise ValueError(err.args[0]) from None
        if state == m.goal:
            raise ValueError(f"{name!r} is the goal: an episode cannot start there")
        return state

    def action_masks(self) -> np.ndarray:
        """Applicable options in the current state (``bool`` array of ``n_actions``)."""
        return self.model.mask[self.state].copy()

    # -- stepping ----------------------------------------------------------------------------
    def step(self, action: Any) -> tuple[np.int64, float, bool, bool, dict[str, Any]]:
        action = int(action)
        if not self.action_space.contains(action):
            raise ValueError(f"action {action} outside Discrete({self.model.n_actions})")
        m = self.model
        name = m.action_name(action)
        info: dict[str, Any] = {"option": name, "refused": False, "success": True, "reason": ""}
        source = self.state
        via, phase = m.split(source)
        if not m.mask[source, action]:
            info.update(
                refused=True,
                success=False,
                duration=self.refusal_duration,
                reason=f"{name} is not applicable at {m.state_name(source)}",
            )
        elif not self.physics and self.sample_outcomes:
            self.state, info["duration"] = m.sample(source, action, self.np_random)
            info["success"] = self.state == int(m.next_state[source, action])
        elif not self.physics:
            self.state = int(m.next_state[source, action])
            info["duration"] = float(m.duration[source, action])
        else:
            assert self.physical is not None
            trace, self.state = self.physical.execute(action, via, phase)
            self.traces.append(trace)
            info.update(
                success=trace.success,
                reason=trace.reason,
                duration=self._time_units(trace.sim_steps),
                sim_steps=trace.sim_steps,
                detections=trace.detections,
            )
        self.options_taken += 1
        terminated = self.state == m.goal
        reward = m.goal_reward if terminated else 0.0
        truncated = not terminated and self.options_taken >= self.max_options
        if terminated or truncated:
            info["is_success"] = terminated
        _, new_phase = m.split(self.state)
        info["phase"] = PHASES[new_phase]
        info["action_mask"] = self.action_masks()
        return np.int64(self.state), reward, terminated, truncated, info

    # -- output ------------------------------------------------------------------------------
    def render(self) -> Any:
        if self.render_mode != "rgb_array":
            return None
        if self.physics and self.physical is not None:
            robot_cell = world_to_cell(self.physical.robot.pose()[0], self.cell_size)
        else:
            robot_cell = self.gmap.via_points[self.model.via_names[self.model.split(self.state)[0]]]
        paths = [
            np.array([world_to_cell(q, self.cell_size) for q in t.trajectory])
            for t in self.traces
            if len(t.trajectory) > 1
        ]
        return render_rgb(self.gmap, robot_cell, paths)

    def close(self) -> None:
        if self.physical is not None:
            self.physical.close()
        self.physical = None
