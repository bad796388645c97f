"""The detector's labelled frames of the pink basket, rendered in the PyBullet scene.

The detector's accuracy has to be *measured*, not asserted, so this module renders frames
from random head-camera poses, lights and distractor layouts and labels each with the
truth the detector must recover: is the basket visible, at what bearing, at what range.
Visibility comes from PyBullet's segmentation mask, compared with the same frame rendered
in a second client that holds the basket alone, so that occlusion is measured rather than
guessed; frames cut by the frustum are labelled by the pixels that remain.

Two distributions share one code path (:class:`perception.dataset_config.DatasetConfig`,
:func:`~perception.dataset_config.hard_config`). Every extra random draw is made only when
its option is on, so the default set is frame for frame what it always was. The set's files
and labels are :mod:`perception.image_set`'s; it lives here, above both, because it needs
the scene and the detector's package must not.
"""

from __future__ import annotations

import json
import math
import os
import tempfile
from collections.abc import Iterator
from dataclasses import asdict
from pathlib import Path
from typing import Any, NamedTuple

import numpy as np

from envs.maps import GridMap
from envs.scene import (
    DISTRACTOR_COLORS,
    RGB,
    CameraFrame,
    Light,
    Scene,
    SceneConfig,
    cell_to_world,
    connect_direct,
    create_basket,
    disconnect,
    render_camera,
    render_frame,
    reset_pose,
    to_camera_frame,
)
from envs.scene import p as pb  # imported there with its banner silenced
from perception.basket import BasketDetector, Detection
from perception.dataset_config import (
    HARD_NEGATIVES,
    DatasetConfig,
    hsv_to_rgb,
    jitter_rgb,
    non_pink_rgb,
)
from perception.image_set import BasketLabel, write_image_set, write_png
from perception.metrics import frames_per_second

SHAPES = ("box", "cylinder", "sphere")
PARK = (0.0, 0.0, -50.0)  # far below the floor: out of every frustum


def room_map(rows: int = 40, cols: int = 40) -> GridMap:
    """A small home (4 x 4 m at 0.1 m a cell): outer walls and two partial inner walls."""
    walls = np.zeros((rows, cols), dtype=bool)
    walls[0, :] = walls[-1, :] = walls[:, 0] = walls[:, -1] = True
    walls[rows // 3, : cols // 2] = True
    walls[rows // 2 :, (2 * cols) // 3] = True
    via = {"start": (3, 3), "via-005": (rows - 6, cols // 3)}
    return GridMap("room", walls, via, "start", "via-005")


class LabelledFrame(NamedTuple):
    """One rendered frame with its truth: ``mask`` is True on the visible basket pixels."""

    rgb: np.ndarray
    depth: np.ndarray
    mask: np.ndarray
    label: BasketLabel


class _Generator:
    """Holds the two clients and the body pools; one frame per :meth:`frame` call.

    The full scene renders the frame; the probe client holds the same basket alone, so
    that the pixels it would cover unoccluded are counted from the very same camera.
    """

    def __init__(self, cfg: DatasetConfig, grid_map: GridMap, scene_config: SceneConfig):
        self.cfg = cfg
        self.rng = np.random.default_rng(cfg.seed)
        self.scene = Scene(grid_map, scene_config)
        self.cs = scene_config.cell_size
        self.scene.add_basket((0.0, 0.0))
        self.probe = connect_direct()
        sc = scene_config
        self.probe_basket = create_basket(
            self.probe, (0.0, 0.0, 0.0), size=sc.basket_size, wall=sc.basket_wall, rgb=sc.basket_rgb
        )
        self.pool: list[tuple[int, str, float]] = []
        for shape in SHAPES:
            for _ in range(cfg.n_distractors[1]):
                size = float(self.rng.uniform(0.06, 0.15))
                body = self.scene.add_distractor((0.0, 0.0), "red", shape=shape, size=size)
                self.scene.move(body, PARK)
                self.pool.append((body, shape, size))
        self.free = self.scene.free_cells(clearance_cells=2.0)
        # (size, body in the scene, body in the probe); the first is the scene's own basket
        assert self.scene.basket_id is not None
        self.baskets: list[tuple[tuple[float, float, float], int, int]] = [
            (sc.basket_size, self.scene.basket_id, self.probe_basket)
        ]
        for extra in cfg.basket_sizes:
            if tuple(extra) == tuple(sc.basket_size):
                continue
            wall = sc.basket_wall * extra[0] / sc.basket_size[0]
            in_scene = create_basket(
                self.scene.client, PARK, size=extra, wall=wall, rgb=sc.basket_rgb
            )
            in_probe = create_basket(self.probe, PARK, size=extra, wall=wall, rgb=sc.basket_rgb)
            self.baskets.append((extra, in_scene, in_probe))
        self.occluders: list[tuple[int, str, float]] = []
        if cfg.occluder_prob > 0.0:
            for shape in SHAPES:
                size = float(self.rng.uniform(0.06, 0.14))
                body = self.scene.add_distractor(PARK, "red", shape=shape, size=size)
                self.scene.move(body, PARK)
                self.occluders.append((body, shape, size))
        self._texdir: tempfile.TemporaryDirectory[str] | None = None
        self.textures: list[tuple[str, int]] = []
        if cfg.room_colours:
            self._texdir = tempfile.TemporaryDirectory(prefix="ugrl-tex-")
            self.textures = self._make_textures(Path(self._texdir.name))

    def close(self) -> None:
        disconnect(self.probe)
        self.scene.close()
        if self._texdir is not None:
            self._texdir.cleanup()

    def _make_textures(self, folder: Path) -> list[tuple[str, int]]:
        """A few tiled textures (checks, stripes, noise), grey-scale: the body colour tints them."""
        rng = np.random.default_rng(self.cfg.seed + 7919)
        n = 128
        yy, xx = np.indices((n, n))
        pats = {
            "checks": ((xx // 16 + yy // 16) % 2) * 0.45 + 0.55,
            "stripes": ((xx // 8) % 2) * 0.35 + 0.65,
            "planks": ((yy // 24) % 2) * 0.2 + 0.7 + 0.1 * np.sin(xx / 5.0),
            "noise": np.clip(0.75 + 0.15 * rng.standard_normal((n, n)), 0.3, 1.0),
        }
        out = []
        for name, pat in pats.items():
            img = np.clip(pat * 255.0, 0, 255).astype(np.uint8)
            path = folder / f"{name}.png"
            write_png(path, np.dstack([img, img, img]))
            out.append((name, int(pb.loadTexture(str(path), physicsClientId=self.scene.client))))
        return out

    def _free_xy(self) -> np.ndarray:
        cell = self.free[self.rng.integers(len(self.free))]
        jitter = self.rng.uniform(-0.5, 0.5, size=2)
        return np.asarray(cell_to_world(cell + jitter, self.cs))

    def _is_free(self, xy: np.ndarray) -> bool:
        r, c = -xy[1] / self.cs, xy[0] / self.cs
        cell = np.round([r, c]).astype(int)
        return bool(np.any(np.all(self.free == cell, axis=1)))

    def _dress_room(self) -> dict[str, Any]:
        """Random floor and wall colours (some textured); returns what was drawn."""
        rng, sc = self.rng, self.scene
        room: dict[str, Any] = {}
        for part, bodies in (("floor", [sc.floor_id]), ("wall", sc.wall_ids)):
            rgb = non_pink_rgb(rng, (0.0, 0.6), (0.25, 0.95))
            tex_name, tex = "", -1
            if rng.random() < self.cfg.texture_prob:
                tex_name, tex = self.textures[int(rng.integers(len(self.textures)))]
            for body in bodies:
                pb.changeVisualShape(
                    body,
                    -1,
                    rgbaColor=[*rgb, 1.0],
                    textureUniqueId=tex,
                    physicsClientId=sc.client,
                )
            room[part] = {"rgb": list(rgb), "texture": tex_name}
        return room

    def _light(self) -> Light:
        cfg, rng = self.cfg, self.rng
        if not cfg.varied_light:
            return Light.random(
                rng, color_spread=cfg.light_color_spread, shadow_prob=cfg.shadow_prob
            )
        az = rng.uniform(0.0, 2.0 * math.pi)
        el = rng.uniform(math.radians(15.0), math.radians(90.0))
        direction = (math.cos(el) * math.cos(az), math.cos(el) * math.sin(az), math.sin(el))
        color = tuple(float(1.0 - rng.uniform(0.0, cfg.light_color_spread)) for _ in range(3))
        return Light(
            direction=direction,
            color=(color[0], color[1], color[2]),
            ambient=float(rng.uniform(*cfg.ambient)),
            diffuse=float(rng.uniform(*cfg.diffuse)),
            specular=float(rng.uniform(*cfg.specular)),
            shadow=bool(rng.random() < cfg.shadow_prob),
        )

    def _distractor_rgb(self) -> tuple[str, RGB]:
        cfg, rng = self.cfg, self.rng
        if cfg.random_colour_prob > 0.0 and rng.random() < cfg.random_colour_prob:
            return "random", non_pink_rgb(rng, (0.0, 1.0), (0.2, 1.0))
        if cfg.negative_jitter:
            name = str(
                rng.choice(HARD_NEGATIVES if rng.random() < 0.6 else list(DISTRACTOR_COLORS))
            )
            return name, jitter_rgb(rng, DISTRACTOR_COLORS[name])
        name = str(rng.choice(list(DISTRACTOR_COLORS)))
        return name, DISTRACTOR_COLORS[name]

    def _place_occluder(
        self, eye: np.ndarray, basket_xy: np.ndarray, half_width: float
    ) -> dict[str, Any] | None:
        """Put one occluder on the floor between the camera and the basket, a little aside."""
        rng, sc = self.rng, self.scene
        for body, _, _ in self.occluders:
            sc.move(body, PARK)
        if not self.occluders or rng.random() >= self.cfg.occluder_prob:
            return None
        body, shape, size = self.occluders[int(rng.integers(len(self.occluders)))]
        to_eye = eye[:2] - basket_xy
        dist = float(np.hypot(*to_eye))
        gap = half_width * math.sqrt(2.0) + size / 2.0 + 0.02
        if dist < gap + size + 0.05:
            return None
        along = to_eye / dist
        side = np.array([-along[1], along[0]])
        r = float(rng.uniform(gap, min(gap + 0.25, dist - size)))
        lateral = float(rng.uniform(-1.0, 1.0)) * (half_width + size / 2.0)
        xy = basket_xy + r * along + lateral * side
        rgb = non_pink_rgb(rng, (0.0, 1.0), (0.15, 1.0))
        sc.recolor(body, rgb)
        sc.move(body, (xy[0], xy[1], size / 2.0), float(rng.uniform(-math.pi, math.pi)))
        return {
            "color": "occluder",
            "rgb": list(rgb),
            "shape": shape,
            "size": size,
            "xy": [float(v) for v in xy],
        }

    def frame(self, index: int) -> LabelledFrame:
        cfg, rng, sc = self.cfg, self.rng, self.scene
        present = bool(rng.random() >= cfg.absent_prob)
        basket_xy = self._free_xy()
        basket_yaw = float(rng.uniform(-math.pi, math.pi))
        # this frame's basket: its size and colour (one draw each, only when asked for)
        k = int(rng.integers(len(self.baskets))) if cfg.basket_sizes else 0
        size, body, probe_body = self.baskets[k]
        for _, other, other_probe in self.baskets:
            if other != body:
                reset_pose(sc.client, other, PARK)
                reset_pose(self.probe, other_probe, PARK)
        basket_rgb = sc.config.basket_rgb
        if cfg.pink_hue_deg is not None:
            basket_rgb = hsv_to_rgb(
                float(rng.uniform(*cfg.pink_hue_deg)),
                float(rng.uniform(*cfg.pink_sat)),
                float(rng.uniform(*cfg.pink_val)),
            )
            sc.recolor(body, basket_rgb)
        room = self._dress_room() if cfg.room_colours else {}
        h_half = size[2] / 2.0
        centre = np.array([basket_xy[0], basket_xy[1], h_half])
        reset_pose(sc.client, body, centre if present else PARK, basket_yaw)

        # distractors: some near the basket (occluders, confusers), the others anywhere
        n_d = int(rng.integers(cfg.n_distractors[0], cfg.n_distractors[1] + 1))
        chosen = rng.choice(len(self.pool), size=n_d, replace=False)
        distractors: list[dict[str, Any]] = []
        placed: list[np.ndarray] = [basket_xy]
        for i, (d_body, shape, d_size) in enumerate(self.pool):
            if i not in chosen:
                sc.move(d_body, PARK)
                continue
            for _ in range(30):
                if rng.random() < cfg.near_distractor_prob:
                    a, r = rng.uniform(-math.pi, math.pi), rng.uniform(0.15, 0.6)
                    xy = basket_xy + r * np.array([math.cos(a), math.sin(a)])
                else:
                    xy = self._free_xy()
                if self._is_free(xy) and all(
                    np.hypot(*(xy - q)) > 0.12 + d_size / 2.0 for q in placed
                ):
                    break
            placed.append(xy)
            name, rgb = self._distractor_rgb()
            sc.recolor(d_body, rgb)
            sc.move(d_body, (xy[0], xy[1], d_size / 2.0), float(rng.uniform(-math.pi, math.pi)))
            distractors.append(
                {"color": name, "shape": shape, "size": d_size, "xy": [float(v) for v in xy]}
            )

        # camera: aimed near the basket, or anywhere
        z_eye = float(rng.uniform(*cfg.camera_height))
        pitch = math.radians(float(rng.uniform(*cfg.pitch_deg)))
        aspect = cfg.width / cfg.height
        hfov = 2.0 * math.atan(math.tan(math.radians(cfg.fov_deg) / 2.0) * aspect)
        eye_xy = self._free_xy()
        yaw = float(rng.uniform(-math.pi, math.pi))
        if rng.random() < cfg.aim_prob:
            for _ in range(50):
                a = rng.uniform(-math.pi, math.pi)
                d = rng.uniform(*cfg.aim_distance)
                cand = basket_xy + d * np.array([math.cos(a), math.sin(a)])
                if self._is_free(cand):
                    eye_xy = cand
                    to_b = basket_xy - eye_xy
                    yaw = math.atan2(to_b[1], to_b[0]) + float(rng.uniform(-0.6, 0.6) * hfov)
                    elev = math.atan2(h_half - z_eye, float(np.hypot(*to_b)))
                    vfov = math.radians(cfg.fov_deg)
                    pitch = float(
                        np.clip(elev + rng.uniform(-0.4, 0.4) * vfov, math.radians(-45), 0.1)
                    )
                    break
        eye = np.array([eye_xy[0], eye_xy[1], z_eye])
        light = self._light()
        occluder = self._place_occluder(eye, basket_xy, size[0] / 2.0) if present else None
        if occluder is not None:
            distractors.append(occluder)

        def view(client: int) -> CameraFrame:
            """This frame's camera, in the scene or in the basket-only probe client."""
            return render_frame(
                client,
                eye,
                yaw,
                pitch,
                cfg.width,
                cfg.height,
                cfg.fov_deg,
                cfg.near,
                cfg.far,
                light,
                segmentation=True,
            )

        frame = view(sc.client)
        assert frame.segmentation is not None
        visible = frame.segmentation == body
        visible_px = int(visible.sum()) if present else 0
        unoccluded_px = 0
        in_frustum = False
        bearing = distance = None
        bbox = None
        if present:
            reset_pose(self.probe, probe_body, centre, basket_yaw)
            alone = view(self.probe)
            assert alone.segmentation is not None
            unoccluded_px = int((alone.segmentation == probe_body).sum())
            x_c, _, z_c = to_camera_frame(centre, eye, yaw, pitch)
            bearing = float(math.atan2(-x_c, z_c))
            distance = float(np.linalg.norm(centre - eye))
            in_frustum = unoccluded_px > 0
            if visible_px:
                ys, xs = np.nonzero(visible)
                bbox = [
                    int(xs.min()),
                    int(ys.min()),
                    int(xs.max() - xs.min() + 1),
                    int(ys.max() - ys.min() + 1),
                ]
        label = BasketLabel(
            index=index,
            rgb_file=f"rgb/{index:06d}.png",
            depth_file=f"depth/{index:06d}.png",
            width=cfg.width,
            height=cfg.height,
            fov_deg=cfg.fov_deg,
            eye=[float(v) for v in eye],
            yaw=float(yaw),
            pitch=float(pitch),
            basket_present=present,
            basket_position=[float(v) for v in centre] if present else None,
            basket_yaw=basket_yaw if present else None,
            in_frustum=in_frustum,
            visible_px=visible_px,
            unoccluded_px=unoccluded_px,
            visible_fraction=min(1.0, visible_px / unoccluded_px) if unoccluded_px else 0.0,
            visible=visible_px >= cfg.min_visible_px,
            bearing=bearing,
            distance=distance,
            bbox=bbox,
            light=json.loads(
                json.dumps(asdict(light), allow_nan=False)
            ),  # tuples -> lists, as on disk
            distractors=distractors,
            basket_size=[float(v) for v in size],
            basket_rgb=[float(v) for v in basket_rgb],
            occluder=occluder is not None,
            room=room,
        )
        return LabelledFrame(frame.rgb, frame.depth, visible & present, label)


def labelled_frames(
    config: DatasetConfig,
    grid_map: GridMap | None = None,
    scene_config: SceneConfig | None = None,
) -> Iterator[LabelledFrame]:
    """Yield frames with their per-pixel basket mask (what a colour model is fitted on)."""
    gen = _Generator(config, grid_map or room_map(), scene_config or SceneConfig())
    try:
        for i in range(config.n_images):
            yield gen.frame(i)
    finally:
        gen.close()


def generate_frames(
    config: DatasetConfig,
    grid_map: GridMap | None = None,
    scene_config: SceneConfig | None = None,
) -> Iterator[tuple[np.ndarray, np.ndarray, BasketLabel]]:
    """Yield ``(rgb, depth, label)`` frames without touching the disk (tests use this)."""
    for f in labelled_frames(config, grid_map, scene_config):
        yield f.rgb, f.depth, f.label


def render_calibration_frame(
    basket_size: tuple[float, float, float],
    distance: float = 0.8,
    pitch_deg: float = -20.0,
    width: int = 320,
    height: int = 240,
    fov_deg: float = 60.0,
) -> tuple[np.ndarray, np.ndarray, float]:
    """A square-on view of a basket of ``basket_size`` at ``distance`` (camera to centre),
    centred, in the room, as a user would photograph it for ``ugrl calibrate-basket``.

    Returns ``(rgb, depth, range)``; the pitch is that of the line of sight to the centre.
    """
    scene_cfg = SceneConfig(basket_size=basket_size)
    with Scene(room_map(), scene_cfg) as scene:
        centre = np.array([2.0, -3.0, basket_size[2] / 2.0])
        scene.add_basket(centre[:2], 0.0)
        pitch = math.radians(pitch_deg)
        horizontal = distance * math.cos(pitch)
        eye = centre + np.array([-horizontal, 0.0, -distance * math.sin(pitch)])
        frame = render_frame(scene.client, eye, 0.0, pitch, width, height, fov_deg)
        return frame.rgb, frame.depth, float(np.linalg.norm(centre - eye))


def generate_dataset(
    out_dir: str | os.PathLike[str],
    config: DatasetConfig,
    grid_map: GridMap | None = None,
    scene_config: SceneConfig | None = None,
) -> list[BasketLabel]:
    """Render ``config.n_images`` frames into ``out_dir``; returns the labels."""
    return write_image_set(out_dir, generate_frames(config, grid_map, scene_config), asdict(config))


def render_detect_fps(
    detector: BasketDetector, width: int, height: int, n: int = 200, fov_deg: float = 60.0
) -> float:
    """Frames per second of render (TinyRenderer, no shadow) plus detect, in the room scene.

    The camera stands 1 m from the basket with distractors around it, as in the search.
    """
    with Scene(room_map()) as scene:
        scene.add_basket((2.0, -3.0), 0.3)
        for i, name in enumerate(("red", "magenta", "orange", "purple", "salmon")):
            scene.add_distractor((1.7 + 0.15 * i, -2.7), name, shape="box", size=0.08)
        eye = (1.0, -3.0, 0.35)

        def step() -> Detection:
            rgb, _ = render_camera(scene.client, eye, 0.0, -0.3, width, height, fov_deg)
            return detector.detect(rgb)

        return frames_per_second(step, n)
