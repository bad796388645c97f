"""A second check of the basket detector, made differently from its own randomised set.

``scripts/eval_detector.py`` scores the detector on frames of ``envs.basket_frames``, the
generator its colour table was fitted on. This script renders its frames another way: in
the retrieval task's own scene (``envs/retrieval.py``: the default map, the task's basket
pose and distractors per seed, the default light), through the robot's own head camera
(``Robot.capture``, its pose from the head link), at the poses the task uses:

* ``search``: at the basket's via point, head pitched 30 deg down, the neck at 0, +-45 and
  +-90 deg, from a random body heading (the scan of ``search``);
* ``approach``: the body 0.25-1.2 m from the basket, turned towards it give or take
  20 deg, the head aimed at it give or take 8 deg (what ``pickup``'s servo sees).

Each frame is scored as rendered (``clean``), and through a model of a cheap real camera
(``camera``: a white-balance error of up to 15 % per channel, gamma 0.8-1.25, a slight blur,
sensor noise of 4 grey levels, JPEG at quality 75), which the generator never produces; the
white-balance error drawn per frame, or once per seed (``one camera``), and that camera
white-balanced from its first frame that shows a neutral surface (``calibrated``). The same
view is also rendered under a strong light drawn per seed (``glare``: ambient 0.75-0.9,
diffuse 0.6-0.8, specular 0.5-0.8, from a random direction above, each channel up to 10 %
down), which clips lit faces, as the randomised set's washed-out light does, in a scene that
set never draws. Labels come from PyBullet's segmentation of the same view; the unoccluded
share from a second render with the distractors moved away. Each case is reported on its
own with its failures listed (frame, visible pixels and share, what the detector returned).
``--baseline REV ...`` scores older detectors (as in ``scripts/eval_detector.py``) on the
very same frames.

Example (about a minute): ``python scripts/eval_detector_scene.py --seeds 20 --baseline
6d2bfd4 --json results/det_scene.json``
"""

from __future__ import annotations

import argparse
import math
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import cv2
import numpy as np
from eval_detector import baseline_detector, baseline_module  # scripts/, beside this one

from envs.basket_frames import PARK
from envs.retrieval import RetrievalEnv
from envs.scene import Light, render_frame, to_camera_frame, world_to_cell
from envs.scene import p as pb
from perception.basket import BasketDetector, white_balance_table
from perception.calibrate import estimate_white_balance
from perception.camera_model import camera_model
from perception.image_set import BasketLabel, Sample
from perception.metrics import DetectionReport, evaluate, format_report, matches
from ugrl.config_checks import load_config
from ugrl.experiments.common import write_json
from ugrl.experiments.retrieval import make_env

SEARCH_PITCH = math.radians(-30.0)
"""The head pitch of the task's scan (``RetrievalRobot._search``)."""
NECK_ANGLES = (0.0, math.pi / 4.0, -math.pi / 4.0, math.pi / 2.0, -math.pi / 2.0)


@dataclass
class Case:
    """The frames of one kind of pose, as rendered and through the camera model: with a
    white-balance error drawn per frame (``camera``), one error per seed (``one_camera``:
    one robot's camera), and that camera corrected by the gains
    :func:`perception.calibrate.estimate_white_balance` measured on the seed's first frame
    with a neutral surface (``calibrated``: what ``camera_white_balance`` from
    ``ugrl calibrate-basket`` does); and the same views under a strong light (``glare``)."""

    clean: list[Sample] = field(default_factory=list)
    camera: list[Sample] = field(default_factory=list)
    one_camera: list[Sample] = field(default_factory=list)
    calibrated: list[Sample] = field(default_factory=list)
    glare: list[Sample] = field(default_factory=list)

    def variants(self) -> dict[str, list[Sample]]:
        return {
            "clean": self.clean,
            "camera": self.camera,
            "one camera": self.one_camera,
            "calibrated": self.calibrated,
            "glare": self.glare,
        }


def glare_light(rng: np.random.Generator) -> Light:
    """A strong light from a random direction above, strong enough to clip lit faces."""
    base = Light.random(rng, color_spread=0.1)
    return Light(
        direction=base.direction,
        color=base.color,
        ambient=float(rng.uniform(0.75, 0.9)),
        diffuse=float(rng.uniform(0.6, 0.8)),
        specular=float(rng.uniform(0.5, 0.8)),
    )


def _label(env: RetrievalEnv, index: int) -> tuple[np.ndarray, np.ndarray, BasketLabel]:
    """The head camera's frame now, with its truth from segmentation renders."""
    assert env.robot is not None and env.scene is not None and env.scene.basket_id is not None
    robot, scene, basket = env.robot, env.scene, env.scene.basket_id
    frame = robot.capture()
    pose = frame.pose
    w, h, fov = robot.cfg.width, robot.cfg.height, robot.cfg.fov_deg

    def seg() -> np.ndarray:
        f = render_frame(scene.client, pose.eye, pose.yaw, pose.pitch, w, h, fov, segmentation=True)
        assert f.segmentation is not None
        return np.asarray(f.segmentation == basket)

    visible = seg()
    cid = scene.client
    bodies = [d.body for d in scene.distractors]
    poses = [pb.getBasePositionAndOrientation(b, physicsClientId=cid) for b in bodies]
    for b in bodies:
        scene.move(b, PARK)
    unoccluded = int(seg().sum())
    for b, (xyz, orn) in zip(bodies, poses, strict=True):
        pb.resetBasePositionAndOrientation(b, xyz, orn, physicsClientId=cid)
    centre, _ = scene.basket_pose()
    x_c, _, z_c = to_camera_frame(centre, pose.eye, pose.yaw, pose.pitch)
    n = int(visible.sum())
    bbox = None
    if n:
        ys, xs = np.nonzero(visible)
        bbox = [int(xs.min()), int(ys.min()), int(np.ptp(xs)) + 1, int(np.ptp(ys)) + 1]
    label = BasketLabel(
        index=index,
        rgb_file="",
        depth_file="",
        width=w,
        height=h,
        fov_deg=fov,
        eye=[float(v) for v in pose.eye],
        yaw=float(pose.yaw),
        pitch=float(pose.pitch),
        basket_present=True,
        basket_position=[float(v) for v in centre],
        basket_yaw=None,
        in_frustum=unoccluded > 0,
        visible_px=n,
        unoccluded_px=unoccluded,
        visible_fraction=min(1.0, n / unoccluded) if unoccluded else 0.0,
        visible=n >= 10,
        bearing=float(math.atan2(-x_c, z_c)),
        distance=float(np.linalg.norm(np.asarray(centre) - pose.eye)),
        bbox=bbox,
        basket_size=list(env.basket_size),
    )
    return frame.rgb, frame.depth, label


def _first_white_balance(frames: list[np.ndarray]) -> np.ndarray | None:
    """The white-balance LUT calibrated on the first of a camera's frames that shows a
    neutral surface (what ``ugrl calibrate-basket`` needs); ``None`` when none does."""
    for rgb in frames:
        try:
            return white_balance_table(estimate_white_balance(rgb))
        except ValueError:
            continue
    return None


def render_cases(config_path: str, seeds: list[int], approaches: int) -> dict[str, Case]:
    """Frames of the task's scene per seed: the search scan and approaches to the basket."""
    cases = {"search": Case(), "approach": Case()}
    env = make_env(load_config(config_path), physics=True)
    clear = env.gmap.wall_distance()
    try:
        for seed in seeds:
            env.reset(seed=seed)
            assert env.robot is not None
            assert env.scene is not None
            robot, rng = env.robot, np.random.default_rng(seed)
            via = env.via_xy(env.model.object_via)
            poses: list[tuple[str, np.ndarray, float, float, float]] = []
            yaw0 = float(rng.uniform(-math.pi, math.pi))
            for turn in (0.0, math.pi):
                poses += [("search", via, yaw0 + turn, neck, SEARCH_PITCH) for neck in NECK_ANGLES]
            while len(poses) < 2 * len(NECK_ANGLES) + approaches:
                d, a = rng.uniform(0.25, 1.2), rng.uniform(-math.pi, math.pi)
                xy = env.basket_xy + d * np.array([math.cos(a), math.sin(a)])
                row, col = (round(v) for v in world_to_cell(xy, env.cell_size))
                if not (0 <= row < clear.shape[0] and 0 <= col < clear.shape[1]):
                    continue
                if clear[row, col] < 2.5:  # the body (12 x 9 cm) stands clear of walls
                    continue
                facing = a + math.pi + math.radians(float(rng.uniform(-20.0, 20.0)))
                poses.append(("approach", xy, facing, 0.0, math.radians(rng.uniform(-8.0, 8.0))))
            drawn = np.random.default_rng([seed, 2]).uniform(0.85, 1.15, 3)  # this seed's camera
            gains = (float(drawn[0]), float(drawn[1]), float(drawn[2]))
            uncalibrated: list[tuple[Case, Sample]] = []  # this seed's frames, to calibrate
            glare = glare_light(np.random.default_rng([seed, 3]))
            for kind, xy, yaw, neck, head in poses:
                robot.place(xy, yaw)
                if kind == "approach":  # aim the head at the basket, off by the drawn error
                    eye = robot.camera_pose().eye
                    centre, _ = env.scene.basket_pose()
                    run = float(np.hypot(*(centre[:2] - eye[:2])))
                    head = max(-1.3, math.atan2(centre[2] - eye[2], run) + head)
                robot.set_head(neck, head)
                robot.settle_head()
                case = cases[kind]
                rgb, depth, label = _label(env, len(case.clean))
                case.clean.append(Sample(rgb, depth, label))
                noisy = camera_model(rgb, np.random.default_rng([seed, label.index, 1]))
                case.camera.append(Sample(noisy, depth, label))
                mine = camera_model(rgb, np.random.default_rng([seed, label.index, 1]), gains=gains)
                case.one_camera.append(Sample(mine, depth, label))
                uncalibrated.append((case, Sample(mine, depth, label)))
                lit = robot.capture(light=glare)
                case.glare.append(Sample(lit.rgb, lit.depth, label))
            balance = _first_white_balance([s.rgb for _, s in uncalibrated])
            for case, s in uncalibrated:
                fixed = s.rgb if balance is None else cv2.LUT(s.rgb, balance)
                case.calibrated.append(Sample(fixed, s.depth, s.label))
    finally:
        env.close()
    return cases


def failures(detector: BasketDetector, samples: list[Sample]) -> list[dict[str, Any]]:
    """Every miss and false positive of a case, with what the detector returned."""
    out = []
    for s in samples:
        lab = s.label
        det = detector.detect(s.rgb, camera_pitch=lab.pitch)
        if lab.visible and not matches(det, lab):
            why = "wrong place" if det.found else "miss"
        elif lab.visible_px == 0 and det.found:
            why = "false positive"
        else:
            continue
        out.append(
            {
                "frame": lab.index,
                "why": why,
                "visible_px": lab.visible_px,
                "unoccluded_fraction": round(lab.visible_fraction, 3),
                "true_bbox": lab.bbox,
                "detected_bbox": det.bbox,
            }
        )
    return out


def main(argv: list[str] | None = None) -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--config", default="configs/retrieval.yaml")
    ap.add_argument(
        "--seeds", type=int, default=20, help="how many seeds (the task's basket poses)"
    )
    ap.add_argument("--first-seed", type=int, default=0, help="seeds from this one on")
    ap.add_argument("--approaches", type=int, default=12, help="approach frames per seed")
    ap.add_argument(
        "--baseline", nargs="+", default=[], help="git revisions whose detectors to compare with"
    )
    ap.add_argument("--json", type=Path, default=None, help="write the results here")
    args = ap.parse_args(argv)
    cv2.setNumThreads(1)
    seeds = list(range(args.first_seed, args.first_seed + args.seeds))
    cases = render_cases(args.config, seeds, args.approaches)
    env_detector = make_env(load_config(args.config), physics=False).detector
    fov = env_detector.config.fov_deg
    detectors: dict[str, Any] = {
        rev: baseline_detector(baseline_module(rev), rev, fov) for rev in args.baseline
    }
    detectors["after"] = env_detector
    results: dict[str, Any] = {}
    for kind, case in cases.items():
        for variant, samples in case.variants().items():
            name = f"{kind}/{variant}"
            results[name] = {}
            for who, detector in detectors.items():
                rep: DetectionReport = evaluate(detector, samples, clear_fraction=0.8)
                fails = failures(detector, samples)
                print(format_report(rep, f"== {name}, {who}"))
                iou, bearing = rep.iou.median, rep.bearing_deg.max
                print(f"box IoU median {iou:.3f}; bearing max {bearing:.2f} deg")
                for f in fails:
                    print(f"  {f}")
                results[name][who] = {"report": rep.to_dict(), "failures": fails}
    if args.json is not None:
        write_json(args.json, results)


if __name__ == "__main__":
    main()
