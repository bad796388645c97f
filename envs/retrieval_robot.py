"""The retrieval task's options executed physically, in a headless PyBullet scene.

Navigation follows the option's planned path through the physics; ``search`` scans with the
neck until :class:`~perception.basket.BasketDetector` finds the basket in a camera frame;
``pickup`` servos on the detector's bearing and distance and lifts only when the robot's
grasp really holds the basket (:meth:`envs.robot.Robot.try_attach`). The task model they
execute is :mod:`envs.retrieval_task`'s; the env over both is :mod:`envs.retrieval`.
"""

from __future__ import annotations

import math
from dataclasses import dataclass, field
from typing import Any

import numpy as np

from envs.maps import GridMap
from envs.retrieval_task import CARRY, FOUND, SEEK, TaskModel
from envs.robot import TIME_STEP, Robot, RobotConfig, wrap
from envs.scene import DISTRACTOR_COLORS, Scene, SceneConfig, camera_axes, cell_to_world
from perception.basket import BasketDetector, Detection
from perception.drawing import draw_detection

#: Colours of the distractors: near pink in hue or saturation, never the basket's pink.
DISTRACTOR_NAMES: tuple[str, ...] = ("red", "violet", "orange", "magenta", "salmon", "purple")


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


def via_world_xy(gmap: GridMap, model: TaskModel, via: int, cell_size: float) -> np.ndarray:
    """World ``(x, y)`` of the task model's via point ``via`` on ``gmap``."""
    return np.asarray(cell_to_world(gmap.via_points[model.via_names[via]], cell_size))


class RetrievalRobot:
    """The scene, the robot and the detector of physical retrieval episodes on one map.

    Built once per env, on its first physical episode (a PyBullet client is costly); each
    episode :meth:`place` puts the robot, the basket and the distractors, and :meth:`execute`
    runs one option of the task model, returning its trace and the task state it ended in.
    Nothing here reads ground truth but the grasp (the world decides whether it holds).
    """

    def __init__(
        self,
        gmap: GridMap,
        model: TaskModel,
        robot_config: RobotConfig,
        detector: BasketDetector,
        *,
        basket_size: tuple[float, float, float],
        camera_depth: bool,
        distractors: int,
        record_frames: bool,
    ) -> None:
        self.gmap = gmap
        self.model = model
        self.robot_config = robot_config
        self.detector = detector
        self.basket_size = basket_size
        self.camera_depth = camera_depth
        self.camera_size = robot_config.width
        self.n_distractors = distractors
        self.record_frames = record_frames
        self.cell_size = SceneConfig().cell_size
        self._distractor_ids: list[int] = []
        self.sighting: np.ndarray | None = None
        """Where the last successful search saw the basket (world ``x, y, z``)."""
        self.frames: list[tuple[str, np.ndarray]] = []
        """This episode's annotated camera frames (with ``record_frames``)."""
        self._build_scene()

    def via_xy(self, via: int) -> np.ndarray:
        return via_world_xy(self.gmap, self.model, via, self.cell_size)

    def clear(self) -> None:
        """Forget the last episode's sighting and frames."""
        self.sighting = None
        self.frames = []

    def place(
        self,
        basket_xy: np.ndarray,
        basket_yaw: float,
        distractor_xy: list[np.ndarray],
        rng: np.random.Generator,
    ) -> None:
        """A new episode: the robot at the start (its heading and the distractors' colours
        and yaws drawn from ``rng``), the basket and the distractors where given."""
        self.robot.place(self.via_xy(self.model.start), float(rng.uniform(-math.pi, math.pi)))
        self.scene.place_basket(basket_xy, basket_yaw)
        for body, xy in zip(self._distractor_ids, distractor_xy, strict=True):
            colour = DISTRACTOR_NAMES[int(rng.integers(len(DISTRACTOR_NAMES)))]
            self.scene.move(body, (xy[0], xy[1], 0.04), float(rng.uniform(-3, 3)))
            self.scene.recolor(body, DISTRACTOR_COLORS[colour])
        self.robot.steps = 0
        self.robot.stop(24)

    def _build_scene(self) -> None:
        self.scene: Scene = Scene(self.gmap, SceneConfig(basket_size=self.basket_size))
        self.robot: Robot = Robot(self.scene, self.robot_config)
        self.scene.add_basket((0.0, 0.0))
        # the patient in bed near the start (a static body, for the eye; off the paths)
        sx, sy = self.via_xy(self.model.start)
        bed = self.scene.add_distractor((sx, sy - 0.45), "blue", size=0.2)
        self._patient = bed
        for _ in range(self.n_distractors):
            self._distractor_ids.append(self.scene.add_distractor((0.0, -50.0), "red", size=0.08))

    def execute(self, action: int, via: int, phase: int) -> tuple[OptionTrace, int]:
        """Run option ``action`` from ``via`` in ``phase``: its trace (``sim_steps`` set) and
        the task state where it ended (where the robot is if it got stuck)."""
        m = self.model
        before = self.robot.steps
        if action == m.search:
            trace = self._search(via)
            state = m.state(via, FOUND if trace.success else SEEK)
        elif action == m.pickup:
            trace = self._pickup(via)
            state = m.state(via, CARRY if trace.success else SEEK)
        else:
            trace = self._navigate(action, via)
            target = int(m.nav_next[via, action])
            if not trace.success:  # stuck: the state is where the robot is
                target = self._nearest_via()
            if phase == CARRY and not self._carrying():
                trace.success, trace.reason = False, "the basket was dropped on the way"
                phase = SEEK
            state = m.state(target, CARRY if phase == CARRY else SEEK)
        trace.sim_steps = self.robot.steps - before
        return trace, state

    def _carrying(self) -> bool:
        return self.robot.held is not None and self.scene.basket_pose()[0][2] > 0.1

    def _nearest_via(self) -> int:
        xy, _ = self.robot.pose()
        return int(
            np.argmin([np.linalg.norm(self.via_xy(v) - xy) for v in range(self.model.n_via)])
        )

    def _navigate(self, action: int, via: int) -> OptionTrace:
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
        return self.robot.follow_path(
            world, reverse=reverse, on_step=lambda xy: traj.append((float(xy[0]), float(xy[1])))
        )

    def _look(self, label: str, trace: OptionTrace) -> tuple[Detection, np.ndarray | None]:
        """One head-camera frame through the detector; the sighting's world point if found."""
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

    def close(self) -> None:
        self.scene.close()
