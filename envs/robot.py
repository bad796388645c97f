"""A small home robot in the PyBullet scene: a colliding body, a neck that turns, a head that
tilts, an RGB-D camera on the head, and a head grasp for the pink basket.

The paper's robot ("Astro", Wang et al. section 4.3) walks, turns its neck to look for the
basket and lifts it with its head. Here the walking gait is abstracted into a
velocity-controlled planar base; everything else moves through the physics:

* **Base.** A fixed-base multibody whose first three joints are a prismatic ``x``, a
  prismatic ``y`` and a revolute yaw, driven by velocity motors with a bounded force. The
  body box sits on the yaw joint, a little above the floor (no wheel or foot friction is
  modelled). Walls are static boxes: a contact stops the body, the motors cannot push
  through, so the robot never passes a wall. Nothing is teleported after :meth:`Robot.place`.
* **Neck and head.** A revolute neck yaw on top of the body and a revolute head pitch, both
  position-controlled; the camera looks along the head's ``+x``. :meth:`Robot.camera_pose`
  reads the head link's pose (proprioception), never the basket.
* **Grasp.** :meth:`Robot.try_attach` is the physical check of the lift: the basket is
  attached to the head by a fixed constraint only when its true centre lies within
  ``grasp_tolerance`` of the grasp point in front of the body and within
  ``centre_tolerance`` of the body's axis. Ground truth is used here, and only here (and in
  measurements): it plays the part of the real world deciding whether a lift works.
  :meth:`Robot.lift` then drives the constraint's pivot up to the carry pose, so the basket
  rises through the physics.

Control helpers (:meth:`Robot.drive`, :meth:`Robot.follow_path`, :meth:`Robot.turn_to`)
run the physics themselves and count simulation steps in :attr:`Robot.steps`.
"""

from __future__ import annotations

import math
from collections.abc import Callable
from dataclasses import dataclass
from typing import NamedTuple

import numpy as np

from envs.scene import Light, Point, Scene, p, render_frame

JOINT_X, JOINT_Y, JOINT_YAW, JOINT_NECK, JOINT_HEAD = range(5)
"""Joint indices of the robot multibody (link ``i`` is the child of joint ``i``)."""

TIME_STEP = 1.0 / 240.0
"""PyBullet's default physics step, seconds."""


@dataclass(frozen=True)
class RobotConfig:
    """Geometry, limits and gains of the robot; defaults fit a 0.1 m cell and 1-cell clearance."""

    body_half: tuple[float, float, float] = (0.06, 0.045, 0.05)
    """Half length, width and height of the body box, metres."""
    body_z: float = 0.08
    """Height of the body box's centre above the floor (its underside is 0.03 m up)."""
    neck_length: float = 0.12
    """Neck joint on the body top to the head pitch joint, metres."""
    head_half: tuple[float, float, float] = (0.035, 0.03, 0.025)
    camera_forward: float = 0.035
    """Camera (eye) ahead of the head pitch axis, metres."""
    speed: float = 0.5
    """Nominal forward speed, m/s."""
    yaw_rate: float = 3.0
    """Largest turn rate, rad/s."""
    motor_force: float = 40.0
    """Bound on each base motor's force (N) or torque (N m)."""
    neck_range: float = math.radians(100.0)
    head_range: tuple[float, float] = (math.radians(-80.0), math.radians(30.0))
    neck_rate: float = 4.0
    """Largest neck/head speed, rad/s."""
    grasp_distance: float = 0.17
    """Body centre to the grasp point on the body's axis, metres."""
    grasp_tolerance: float = 0.04
    """Largest distance (along the axis) of the basket's centre from the grasp point, metres."""
    centre_tolerance: float = 0.025
    """Largest sideways offset of the basket's centre from the body's axis, metres."""
    carry_offset: tuple[float, float, float] = (0.11, 0.0, -0.02)
    """Where the carried basket's centre sits in the head frame, metres."""
    fov_deg: float = 60.0
    width: int = 128
    height: int = 128


class CameraPose(NamedTuple):
    eye: np.ndarray
    yaw: float
    pitch: float


class RGBD(NamedTuple):
    rgb: np.ndarray
    depth: np.ndarray
    pose: CameraPose


def wrap(angle: float) -> float:
    """An angle wrapped to ``[-pi, pi)``."""
    return (angle + math.pi) % (2.0 * math.pi) - math.pi


class Robot:
    """The robot's body, joints, camera and grasp in a :class:`~envs.scene.Scene`."""

    def __init__(self, scene: Scene, config: RobotConfig | None = None) -> None:
        self.scene = scene
        self.cfg = config or RobotConfig()
        self.client = scene.client
        self.steps = 0
        self.constraint: int | None = None
        self.held: int | None = None
        self.body_id = self._build()
        self.neck_target = 0.0
        self.head_target = 0.0

    # -- building -----------------------------------------------------------------------
    def _build(self) -> int:
        c, cid = self.cfg, self.client
        bx, by, bz = c.body_half
        hx, hy, hz = c.head_half
        body_col = p.createCollisionShape(p.GEOM_BOX, halfExtents=[bx, by, bz], physicsClientId=cid)
        body_vis = p.createVisualShape(
            p.GEOM_BOX,
            halfExtents=[bx, by, bz],
            rgbaColor=[0.25, 0.35, 0.55, 1],
            physicsClientId=cid,
        )
        neck_vis = p.createVisualShape(
            p.GEOM_CYLINDER,
            radius=0.012,
            length=c.neck_length,
            visualFramePosition=[0, 0, c.neck_length / 2.0],
            rgbaColor=[0.3, 0.3, 0.3, 1],
            physicsClientId=cid,
        )
        head_col = p.createCollisionShape(p.GEOM_BOX, halfExtents=[hx, hy, hz], physicsClientId=cid)
        head_vis = p.createVisualShape(
            p.GEOM_BOX, halfExtents=[hx, hy, hz], rgbaColor=[0.9, 0.9, 0.95, 1], physicsClientId=cid
        )
        body = p.createMultiBody(
            baseMass=0.0,
            baseCollisionShapeIndex=-1,
            baseVisualShapeIndex=-1,
            basePosition=[0.0, 0.0, c.body_z],
            linkMasses=[0.5, 0.5, 3.0, 0.2, 0.3],
            linkCollisionShapeIndices=[-1, -1, body_col, -1, head_col],
            linkVisualShapeIndices=[-1, -1, body_vis, neck_vis, head_vis],
            linkPositions=[
                [0, 0, 0],
                [0, 0, 0],
                [0, 0, 0],
                [0.3 * bx, 0, bz],
                [0, 0, c.neck_length],
            ],
            linkOrientations=[[0, 0, 0, 1]] * 5,
            linkInertialFramePositions=[[0, 0, 0]] * 5,
            linkInertialFrameOrientations=[[0, 0, 0, 1]] * 5,
            linkParentIndices=[0, 1, 2, 3, 4],
            linkJointTypes=[
                p.JOINT_PRISMATIC,
                p.JOINT_PRISMATIC,
                p.JOINT_REVOLUTE,
                p.JOINT_REVOLUTE,
                p.JOINT_REVOLUTE,
            ],
            linkJointAxis=[[1, 0, 0], [0, 1, 0], [0, 0, 1], [0, 0, 1], [0, -1, 0]],
            useMaximalCoordinates=False,
            physicsClientId=cid,
        )
        for j in range(5):
            p.changeDynamics(
                body,
                j,
                linearDamping=0.0,
                angularDamping=0.0,
                jointDamping=0.0,
                physicsClientId=cid,
            )
        return int(body)

    # -- state (proprioception) ------------------------------------------------------------
    def place(self, xy: Point, yaw: float) -> None:
        """Set the base joints to a pose (episode set-up only; never during a task)."""
        self.release()
        cid = self.client
        for j, v in (
            (JOINT_X, xy[0]),
            (JOINT_Y, xy[1]),
            (JOINT_YAW, yaw),
            (JOINT_NECK, 0.0),
            (JOINT_HEAD, 0.0),
        ):
            p.resetJointState(self.body_id, j, float(v), 0.0, physicsClientId=cid)
        self.neck_target = self.head_target = 0.0
        self._command(0.0, 0.0, 0.0)

    def pose(self) -> tuple[np.ndarray, float]:
        """World ``(x, y)`` of the body centre and its yaw, from the joint encoders."""
        states = p.getJointStates(
            self.body_id, [JOINT_X, JOINT_Y, JOINT_YAW], physicsClientId=self.client
        )
        return np.array([states[0][0], states[1][0]]), float(states[2][0])

    def neck(self) -> tuple[float, float]:
        """Current neck yaw and head pitch (positive up), radians."""
        s = p.getJointStates(self.body_id, [JOINT_NECK, JOINT_HEAD], physicsClientId=self.client)
        return float(s[0][0]), float(s[1][0])

    def camera_pose(self) -> CameraPose:
        """Eye position and viewing direction from the head link's pose."""
        pos, orn = p.getLinkState(
            self.body_id, JOINT_HEAD, computeForwardKinematics=True, physicsClientId=self.client
        )[4:6]
        rot = np.asarray(p.getMatrixFromQuaternion(orn)).reshape(3, 3)
        forward = rot[:, 0]
        eye = np.asarray(pos) + forward * self.cfg.camera_forward
        yaw = math.atan2(forward[1], forward[0])
        pitch = math.asin(max(-1.0, min(1.0, float(forward[2]))))
        return CameraPose(eye, yaw, pitch)

    def grasp_point(self) -> np.ndarray:
        """World ``(x, y)`` of the grasp point on the body's axis."""
        xy, yaw = self.pose()
        return xy + self.cfg.grasp_distance * np.array([math.cos(yaw), math.sin(yaw)])

    def capture(
        self, width: int | None = None, height: int | None = None, light: Light | None = None
    ) -> RGBD:
        """Render the head camera (RGB and metric z-depth) at its current pose, under
        ``light`` (default: :class:`envs.scene.Light`'s)."""
        pose = self.camera_pose()
        frame = render_frame(
            self.client,
            pose.eye,
            pose.yaw,
            pose.pitch,
            width or self.cfg.width,
            height or self.cfg.height,
            self.cfg.fov_deg,
            light=light,
        )
        return RGBD(frame.rgb, frame.depth, pose)

    # -- actuation --------------------------------------------------------------------------
    def _command(self, vx: float, vy: float, wz: float) -> None:
        f = self.cfg.motor_force
        p.setJointMotorControlArray(
            self.body_id,
            [JOINT_X, JOINT_Y, JOINT_YAW],
            p.VELOCITY_CONTROL,
            targetVelocities=[vx, vy, wz],
            forces=[f, f, f],
            physicsClientId=self.client,
        )
        p.setJointMotorControlArray(
            self.body_id,
            [JOINT_NECK, JOINT_HEAD],
            p.POSITION_CONTROL,
            targetPositions=[self.neck_target, self.head_target],
            forces=[5.0, 5.0],
            positionGains=[0.3, 0.3],
            physicsClientId=self.client,
        )

    def set_head(self, neck: float | None = None, head: float | None = None) -> None:
        """Targets of the neck yaw and the head pitch (clipped to their ranges)."""
        c = self.cfg
        if neck is not None:
            self.neck_target = float(np.clip(neck, -c.neck_range, c.neck_range))
        if head is not None:
            self.head_target = float(np.clip(head, *c.head_range))

    def drive(self, forward: float, turn: float, n: int = 1) -> None:
        """Command a forward speed (m/s) and turn rate (rad/s) for ``n`` physics steps."""
        c = self.cfg
        forward = float(np.clip(forward, -c.speed, c.speed))
        turn = float(np.clip(turn, -c.yaw_rate, c.yaw_rate))
        for _ in range(n):
            _, yaw = self.pose()
            self._command(forward * math.cos(yaw), forward * math.sin(yaw), turn)
            p.stepSimulation(physicsClientId=self.client)
            self.steps += 1

    def stop(self, n: int = 12) -> None:
        """Brake to rest for ``n`` steps."""
        self.drive(0.0, 0.0, n)

    def settle_head(self, tol: float = 0.02, max_steps: int = 240) -> None:
        """Step with the base at rest until the neck and head reach their targets."""
        for _ in range(max_steps):
            neck, head = self.neck()
            if abs(neck - self.neck_target) < tol and abs(head - self.head_target) < tol:
                break
            self.drive(0.0, 0.0, 1)

    def turn_to(self, yaw: float, tol: float = 0.03, max_steps: int = 1200) -> bool:
        """Turn in place to a world yaw; ``False`` when it did not get there."""
        for _ in range(max_steps):
            _, now = self.pose()
            err = wrap(yaw - now)
            if abs(err) < tol:
                self.stop(4)
                return True
            self.drive(0.0, 4.0 * err, 1)
        return False

    def follow_path(
        self,
        waypoints: np.ndarray,
        *,
        lookahead: float = 0.12,
        tolerance: float = 0.03,
        max_steps: int | None = None,
        reverse: bool = False,
        on_step: Callable[[np.ndarray], None] | None = None,
        record_every: int = 12,
    ) -> bool:
        """Pure-pursuit along world ``(k, 2)`` waypoints; ``True`` on reaching the last one.

        The robot turns in place while the carrot is far off its heading and slows near
        the end. ``max_steps`` (default: twice the nominal time plus 5 s) ends a run that is
        stuck, e.g. against a wall. ``reverse`` drives backwards (the carrot is behind).
        ``on_step`` receives the body's ``(x, y)`` every ``record_every`` physics steps.
        """
        pts = np.asarray(waypoints, dtype=np.float64)
        if len(pts) == 0:
            return True
        seg = np.linalg.norm(np.diff(pts, axis=0), axis=1)
        length = float(seg.sum())
        c = self.cfg
        if max_steps is None:
            max_steps = int((2.0 * length / c.speed + 5.0) / TIME_STEP)
        cum = np.concatenate([[0.0], np.cumsum(seg)])
        progress = 0.0
        goal = pts[-1]
        for i in range(max_steps):
            xy, yaw = self.pose()
            if on_step is not None and i % record_every == 0:
                on_step(xy)
            if np.linalg.norm(goal - xy) < tolerance:
                if on_step is not None:
                    on_step(xy)
                self.stop(6)
                return True
            # nearest point at or ahead of the progress so far (monotone along the path)
            window = (cum >= progress - 1e-9) & (cum <= progress + 3.0 * lookahead)
            idx = np.flatnonzero(window)
            if idx.size:
                near = idx[int(np.argmin(np.linalg.norm(pts[idx] - xy, axis=1)))]
                progress = max(progress, float(cum[near]))
            target_s = min(length, progress + lookahead)
            k = int(np.searchsorted(cum, target_s))
            k = min(max(k, 1), len(pts) - 1)
            t = (target_s - cum[k - 1]) / max(seg[k - 1], 1e-9)
            carrot = pts[k - 1] + t * (pts[k] - pts[k - 1]) if len(pts) > 1 else goal
            if np.linalg.norm(goal - xy) < lookahead:
                carrot = goal
            d = carrot - xy
            heading = math.atan2(d[1], d[0])
            if reverse:
                heading = wrap(heading + math.pi)
            err = wrap(heading - yaw)
            dist_goal = float(np.linalg.norm(goal - xy))
            v = c.speed * max(0.0, math.cos(err)) ** 4 * min(1.0, dist_goal / 0.1 + 0.2)
            if abs(err) > math.radians(50):
                v = 0.0
            self.drive(-v if reverse else v, 6.0 * err, 1)
        self.stop(6)
        return False

    # -- grasp --------------------------------------------------------------------------------
    def reach_check(self, body: int) -> tuple[bool, str, float, float]:
        """Whether ``body``'s true centre is at the grasp point: ``(ok, why, along, across)``.

        ``along``/``across`` are the centre's offsets from the grasp point in the body frame.
        Ground truth, used for the physical attach decision and for measurements only.
        """
        c = self.cfg
        pos, _ = p.getBasePositionAndOrientation(body, physicsClientId=self.client)
        xy, yaw = self.pose()
        d = np.asarray(pos[:2]) - xy
        along = float(d[0] * math.cos(yaw) + d[1] * math.sin(yaw)) - c.grasp_distance
        across = float(-d[0] * math.sin(yaw) + d[1] * math.cos(yaw))
        if abs(along) > c.grasp_tolerance:
            return False, f"out of reach: {along:+.3f} m from the grasp point", along, across
        if abs(across) > c.centre_tolerance:
            return False, f"not centred: {across:+.3f} m off the body axis", along, across
        return True, "within reach and centred", along, across

    def try_attach(self, body: int) -> tuple[bool, str]:
        """Attach ``body`` to the head by a fixed constraint if it really is graspable."""
        ok, why, _, _ = self.reach_check(body)
        if not ok:
            return False, why
        cid = self.client
        head_pos, head_orn = p.getLinkState(
            self.body_id, JOINT_HEAD, computeForwardKinematics=True, physicsClientId=cid
        )[4:6]
        pos, orn = p.getBasePositionAndOrientation(body, physicsClientId=cid)
        inv_pos, inv_orn = p.invertTransform(head_pos, head_orn)
        rel_pos, rel_orn = p.multiplyTransforms(inv_pos, inv_orn, pos, orn)
        for link in range(-1, 5):
            p.setCollisionFilterPair(self.body_id, body, link, -1, 0, physicsClientId=cid)
        # parent: the basket's frame; child: the head frame with the basket's pose in it, so
        # moving the child pivot moves the basket within the head frame (see lift)
        self.constraint = int(
            p.createConstraint(
                body,
                -1,
                self.body_id,
                JOINT_HEAD,
                p.JOINT_FIXED,
                [0, 0, 0],
                parentFramePosition=[0, 0, 0],
                childFramePosition=list(rel_pos),
                parentFrameOrientation=[0, 0, 0, 1],
                childFrameOrientation=list(rel_orn),
                physicsClientId=cid,
            )
        )
        p.changeConstraint(self.constraint, maxForce=60.0, physicsClientId=cid)
        self.held = body
        self._rel = (np.asarray(rel_pos), rel_orn)
        return True, why

    def lift(self, n: int = 240) -> None:
        """Raise the head and move the attached body's pivot up to the carry pose."""
        if self.constraint is None:
            raise RuntimeError("nothing is attached")
        start, orn = self._rel
        end = np.asarray(self.cfg.carry_offset)
        self.set_head(head=0.0)
        for i in range(n):
            t = (i + 1) / n
            pivot = (1 - t) * start + t * end
            p.changeConstraint(
                self.constraint,
                jointChildPivot=pivot.tolist(),
                jointChildFrameOrientation=list(orn),
                maxForce=60.0,
                physicsClientId=self.client,
            )
            self.drive(0.0, 0.0, 1)

    def release(self) -> None:
        """Drop whatever is held (episode set-up)."""
        if self.constraint is not None:
            p.removeConstraint(self.constraint, physicsClientId=self.client)
            if self.held is not None:
                for link in range(-1, 5):
                    p.setCollisionFilterPair(
                        self.body_id, self.held, link, -1, 1, physicsClientId=self.client
                    )
        self.constraint = None
        self.held = None
