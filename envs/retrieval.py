"""The medicine-retrieval task (paper section 4.3) as a Gymnasium SMDP env.

The robot starts where the patient is, walks to the via point near the medicine, searches
for the pink basket with its head camera, aligns and lifts the basket with its head, and
carries it back. The decision problem is the navigation SMDP of :mod:`envs.smdp` times a
task phase; the options are the navigation options (same via points, same harmonic and
line controllers, same paths) plus ``search`` and ``pickup``.

Two executions of one SMDP share the class:

* ``physics=True``: every option runs in a headless PyBullet scene (:mod:`envs.scene`,
  :mod:`envs.robot`). Navigation follows the option's planned path through the physics;
  ``search`` scans with the neck until :class:`~perception.basket.BasketDetector` finds the
  basket in a camera frame; ``pickup`` servos on the detector's bearing and distance and
  lifts only when the robot's grasp really holds the basket (:meth:`envs.robot.Robot.try_attach`).
* ``physics=False``: the *task model*: option outcomes and durations from the planned
  paths and nominal search and pickup times. Tabular learning runs here in milliseconds;
  the learned table then drives the physical robot.
"""

from __future__ import annotations

import dataclasses
import math
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import gymnasium as gym
import numpy as np
from gymnasium import spaces

from envs.maps import GridMap
from envs.navigation import resolve_map
from envs.rendering import render_rgb
from envs.robot import TIME_STEP, Robot, RobotConfig, wrap
from envs.scene import (
    DISTRACTOR_COLORS,
    Scene,
    SceneConfig,
    camera_axes,
    cell_to_world,
    world_to_cell,
)
from envs.smdp import OptionModel, Outcomes, build_option_model
from perception.basket import BasketDetector, Detection
from perception.detector_config import DetectorConfig
from perception.drawing import draw_detection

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

#: Colours of the distractors: near pink in hue or saturation, never the basket's pink.
DISTRACTOR_NAMES: tuple[str, ...] = ("red", "violet", "orange", "magenta", "salmon", "purple")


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


# -- perception helpers (no ground truth) ------------------------------------------------


def detection_point(
    det: Detection,
    eye: np.ndarray,
    yaw: float,
    pitch: float,
    width: int,
    height: int,
    fov_deg: float,
) -> np.ndarray:
    """World ``(x, y, z)`` of a detection: its centre from depth when it has one, else the
    ray through its centroid, scaled by its range (the visible part's centroid is not the
    centre's direction in a close, steep view: depth knows better).

    Only the detection and the camera's own pose (the robot's proprioception) are used.
    """
    assert det.centroid is not None and det.distance is not None
    forward, right, up = camera_axes(yaw, pitch)
    if det.position is not None:
        x, y, z = det.position
        return np.asarray(eye) + x * right - y * up + z * forward
    f = (height / 2.0) / math.tan(math.radians(fov_deg) / 2.0)
    du = (det.centroid[0] - width / 2.0) / f
    dv = (det.centroid[1] - height / 2.0) / f
    ray = forward + du * right - dv * up
    return np.asarray(eye) + det.distance * ray / np.linalg.norm(ray)


@dataclass
class OptionTrace:
    """What one physically executed option did."""

    name: str
    success: bool
    reason: str
    sim_steps: int
    trajectory: list[tuple[float, float]] = field(default_factory=list)
    detections: list[dict[str, Any]] = field(default_factory=list)
    frames: list[tuple[str, np.ndarray]] = field(default_factory=list)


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
        self.detector = BasketDetector(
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
        self.scene: Scene | None = None
        self.robot: Robot | None = None
        self._distractor_ids: list[int] = []
        self.state = self.model.state(self.model.start, SEEK)
        self.options_taken = 0
        self.traces: list[OptionTrace] = []
        self.sighting: np.ndarray | None = None
        self.basket_xy = np.zeros(2)

    # -- set-up ------------------------------------------------------------------------------
    @property
    def cell_size(self) -> float:
        return SceneConfig().cell_size

    def via_xy(self, via: int) -> np.ndarray:
        return np.asarray(
            cell_to_world(self.gmap.via_points[self.model.via_names[via]], self.cell_size)
        )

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

    def _build_scene(self) -> None:
        self.scene = Scene(self.gmap, SceneConfig(basket_size=self.basket_size))
        self.robot = Robot(self.scene, self.robot_config)
        self.scene.add_basket((0.0, 0.0))
        # the patient in bed near the start (a static body, for the eye; off the paths)
        sx, sy = self.via_xy(self.model.start)
        bed = self.scene.add_distractor((sx, sy - 0.45), "blue", size=0.2)
        self._patient = bed
        for _ in range(self.n_distractors):
            self._distractor_ids.append(self.scene.add_distractor((0.0, -50.0), "red", size=0.08))

    def reset(
        self, *, seed: int | None = None, options: dict[str, Any] | None = None
    ) -> tuple[np.int64, dict[str, Any]]:
        super().reset(seed=seed)
        self.state = self._start_state((options or {}).get("state"))
        self.options_taken = 0
        self.traces = []
        self.frames: list[tuple[str, np.ndarray]] = []
        self.sighting = None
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
        if self.physics:
            if self.scene is None:
                self._build_scene()
            assert self.scene is not None and self.robot is not None
            self.robot.place(
                self.via_xy(self.model.start), float(self.np_random.uniform(-math.pi, math.pi))
            )
            self.scene.place_basket(self.basket_xy, basket_yaw)
            for body, xy in zip(self._distractor_ids, distractor_xy, strict=True):
                colour = DISTRACTOR_NAMES[int(self.np_random.integers(len(DISTRACTOR_NAMES)))]
                self.scene.move(body, (xy[0], xy[1], 0.04), float(self.np_random.uniform(-3, 3)))
                self.scene.recolor(body, DISTRACTOR_COLORS[colour])
            self.robot.steps = 0
            self.robot.stop(24)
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
            trace = self._execute(action, via, phase)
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

    def _execute(self, action: int, via: int, phase: int) -> OptionTrace:
        m = self.model
        assert self.robot is not None
        before = self.robot.steps
        if action == m.search:
            trace = self._search(via)
            self.state = m.state(via, FOUND if trace.success else SEEK)
        elif action == m.pickup:
            trace = self._pickup(via)
            self.state = m.state(via, CARRY if trace.success else SEEK)
        else:
            trace = self._navigate(action, via)
            target = int(m.nav_next[via, action])
            if not trace.success:  # stuck: the state is where the robot is
                target = self._nearest_via()
            if phase == CARRY and not self._carrying():
                trace.success, trace.reason = False, "the basket was dropped on the way"
                phase = SEEK
            self.state = m.state(target, CARRY if phase == CARRY else SEEK)
        trace.sim_steps = self.robot.steps - before
        return trace

    def _carrying(self) -> bool:
        assert self.robot is not None and self.scene is not None
        return self.robot.held is not None and self.scene.basket_pose()[0][2] > 0.1

    def _nearest_via(self) -> int:
        assert self.robot is not None
        xy, _ = self.robot.pose()
        return int(
            np.argmin([np.linalg.norm(self.via_xy(v) - xy) for v in range(self.model.n_via)])
        )

    def _navigate(self, action: int, via: int) -> OptionTrace:
        assert self.robot is not None
        robot = self.robot
        path = self.model.paths[(via, action)]
        world = np.array([cell_to_world(c, self.cell_size) for c in path])
        robot.set_head(0.0, 0.0)
        traj: list[tuple[float, float]] = []
        ok = self._follow(world, traj)
        trace = OptionTrace(
            self.model.action_name(action),
            ok,
            "" if ok else "the robot did not reach the via point (blocked)",
            0,
            traj,
        )
        return trace

    def _follow(
        self, world: np.ndarray, traj: list[tuple[float, float]], reverse: bool = False
    ) -> bool:
        assert self.robot is not None
        return self.robot.follow_path(
            world, reverse=reverse, on_step=lambda xy: traj.append((float(xy[0]), float(xy[1])))
        )

    def _look(self, label: str, trace: OptionTrace) -> tuple[Detection, np.ndarray | None]:
        """One head-camera frame through the detector; the sighting's world point if found."""
        assert self.robot is not None
        frame = self.robot.capture()
        depth = frame.depth if self.camera_depth else None
        det = self.detector.detect(frame.rgb, depth, camera_pitch=frame.pose.pitch)
        point = None
        if det.found:
            point = detection_point(
                det,
                frame.pose.eye,
                frame.pose.yaw,
                frame.pose.pitch,
                self.camera_size,
                self.camera_size,
                self.robot_config.fov_deg,
            )
        neck, head = self.robot.neck()
        trace.detections.append(
            {
                "label": label,
                "found": det.found,
                "bearing": det.bearing,
                "distance": det.distance,
                "confidence": det.confidence,
                "bbox": list(det.bbox) if det.bbox else None,
                "neck": neck,
                "head": head,
            }
        )
        if self.record_frames:
            trace.frames.append((label, draw_detection(frame.rgb, det)))
        return det, point

    def _search(self, via: int) -> OptionTrace:
        """Scan with the neck (and one half turn of the body) until the basket is seen."""
        assert self.robot is not None
        robot = self.robot
        trace = OptionTrace("search", False, "no basket in a full scan", 0)
        pitch = math.radians(-30.0)
        quarter = math.pi / 4.0
        views = [
            (0, 0.0),
            (0, quarter),
            (0, 2 * quarter),
            (0, -quarter),
            (0, -2 * quarter),
            (1, 0.0),
            (1, quarter),
            (1, -quarter),
        ]
        _, yaw0 = robot.pose()
        turned = 0
        for k, (half_turn, neck) in enumerate(views):
            if half_turn != turned:
                robot.set_head(0.0, pitch)
                robot.turn_to(wrap(yaw0 + math.pi))
                turned = half_turn
            robot.set_head(neck, pitch)
            robot.settle_head()
            det, point = self._look(f"search-{k}", trace)
            if det.found and point is not None:
                # centre the gaze on it and look again (the neck angle is what pickup uses)
                robot.set_head(robot.neck()[0] + det.bearing, pitch)
                robot.settle_head()
                det2, point2 = self._look(f"search-{k}-centred", trace)
                if det2.found and point2 is not None:
                    det, point = det2, point2
                self.sighting = point
                trace.success, trace.reason = True, "basket found"
                break
        self._save_frames(trace)
        return trace

    def _save_frames(self, trace: OptionTrace) -> None:
        if self.record_frames:
            self.frames.extend(trace.frames)

    def _pickup(self, via: int) -> OptionTrace:
        """Turn by the neck angle, servo on bearing and range, lift; then back to the via point."""
        assert self.robot is not None and self.scene is not None
        robot, cfg = self.robot, self.robot_config
        trace = OptionTrace("pickup", False, "", 0)
        traj: list[tuple[float, float]] = []
        # 1. the body turns to where the neck looks (neck angle + the detector's bearing)
        neck, head = robot.neck()
        _, yaw = robot.pose()
        det, point = self._look("pickup-start", trace)
        offset = neck + (det.bearing if det.found else 0.0)
        robot.set_head(0.0, head)
        robot.turn_to(wrap(yaw + offset))
        # 2. visual servo: close the distance and centre the basket on the body's axis
        lost, good = 0, 0
        deadline = robot.steps + int(20.0 / TIME_STEP)
        frame_every = 8
        k = 0
        while robot.steps < deadline:
            det, point = self._look(f"pickup-{k}", trace) if k % 10 == 0 else self._look_quiet()
            k += 1
            if not det.found or point is None:
                lost += 1
                if lost > 40:
                    trace.reason = "lost sight of the basket"
                    break
                robot.drive(-0.05, 0.0, frame_every)
                continue
            lost = 0
            # head tracks the basket: neck on the bearing, pitch on the vertical offset
            n_now, h_now = robot.neck()
            assert det.centroid is not None
            f = (self.camera_size / 2.0) / math.tan(math.radians(cfg.fov_deg) / 2.0)
            dv = (det.centroid[1] - self.camera_size / 2.0) / f
            robot.set_head(n_now + 0.5 * det.bearing, h_now - 0.5 * math.atan(dv))
            xy, yaw = robot.pose()
            d = point[:2] - xy
            bx = d[0] * math.cos(yaw) + d[1] * math.sin(yaw)
            by = -d[0] * math.sin(yaw) + d[1] * math.cos(yaw)
            ex = bx - cfg.grasp_distance
            heading = math.atan2(by, bx)
            if abs(ex) < 0.01 and abs(by) < 0.006:
                good += 1
                if good >= 3:
                    break
                robot.stop(frame_every)
                continue
            good = 0
            v = float(np.clip(2.5 * ex, -0.25, 0.25)) * max(0.0, math.cos(heading)) ** 2
            if abs(heading) > math.radians(25):
                v = min(v, 0.0) if ex < 0 else 0.0
            robot.drive(v, 3.0 * heading, frame_every)
            here = robot.pose()[0]
            traj.append((float(here[0]), float(here[1])))
        else:
            trace.reason = "alignment timed out"
        robot.stop(12)
        # 3. lift with the head: the world decides whether the grasp holds
        if not trace.reason:
            ok, why = robot.try_attach(self.scene.basket_id)  # type: ignore[arg-type]
            if ok:
                robot.lift()
                if self._carrying():
                    trace.success, trace.reason = True, "basket lifted"
                else:
                    trace.reason = "basket slipped while lifting"
                    robot.release()
            else:
                trace.reason = f"grasp failed: {why}"
        self._look("pickup-end", trace)
        # 4. back to the via point (reversing along the approach)
        robot.set_head(0.0, 0.0)
        xy, _ = robot.pose()
        back = np.array([xy, self.via_xy(via)])
        self._follow(back, traj, reverse=True)
        trace.trajectory = traj
        self._save_frames(trace)
        return trace

    def _look_quiet(self) -> tuple[Detection, np.ndarray | None]:
        quiet = OptionTrace("", False, "", 0)
        saved = self.record_frames
        self.record_frames = False
        try:
            return self._look("", quiet)
        finally:
            self.record_frames = saved

    # -- output ------------------------------------------------------------------------------
    def render(self) -> Any:
        if self.render_mode != "rgb_array":
            return None
        if self.physics and self.robot is not None:
            robot_cell = world_to_cell(self.robot.pose()[0], self.cell_size)
        else:
            robot_cell = self.gmap.via_points[self.model.via_names[self.model.split(self.state)[0]]]
        paths = [
            np.array([world_to_cell(q, self.cell_size) for q in t.trajectory])
            for t in self.traces
            if len(t.trajectory) > 1
        ]
        return render_rgb(self.gmap, robot_cell, paths)

    def close(self) -> None:
        if self.scene is not None:
            self.scene.close()
        self.scene = None
        self.robot = None
        self._distractor_ids = []
