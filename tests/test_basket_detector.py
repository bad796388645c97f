"""The pink-basket detector: synthetic images (no simulator) and rendered, labelled frames."""

from __future__ import annotations

import importlib.util
import json
import math
import subprocess
import sys
from dataclasses import replace
from pathlib import Path

import cv2
import numpy as np
import pytest
from pydantic import ValidationError

from envs.basket_frames import (
    generate_dataset,
    generate_frames,
    labelled_frames,
    render_calibration_frame,
    room_map,
)
from envs.retrieval_robot import detection_point
from envs.scene import DISTRACTOR_COLORS, Scene, SceneConfig, render_frame
from perception.basket import BasketDetector, white_balance_table
from perception.calibrate import calibrate_size, estimate_white_balance
from perception.camera_model import camera_model
from perception.colour_model import (
    DEFAULT_MODEL,
    ColourModel,
    load_colour_model,
    resolve_model_path,
)
from perception.dataset_config import (
    HARD_BASKET_SIZES,
    HARD_NEGATIVES,
    DatasetConfig,
    hard_config,
    jitter_rgb,
    non_pink_rgb,
)
from perception.detector_config import DetectorConfig
from perception.drawing import draw_detection
from perception.glare import MAX_WHITE_FACE_GAIN, fits_brightened_paint
from perception.image_set import Sample, load_labels, load_samples
from perception.metrics import (
    ErrorStats,
    box_iou,
    condition_rows,
    evaluate,
    evaluate_rows,
    is_clear,
    matches,
)
from ugrl.cli import main as cli_main

ROOT = Path(__file__).resolve().parents[1]
BEARING_TOL_DEG = 3.0
DISTANCE_TOL_REL = 0.15

PINK = (255, 102, 178)  # (1.0, 0.4, 0.7)
DISTRACTORS = {
    "red": (230, 13, 13),
    "orange": (255, 128, 13),
    "salmon": (255, 128, 102),
    "purple": (128, 13, 140),
    "magenta": (242, 13, 242),
    "violet": (153, 51, 217),
}


def canvas(w: int = 160, h: int = 120) -> np.ndarray:
    img = np.full((h, w, 3), 140, dtype=np.uint8)
    img[: h // 3] = (200, 198, 190)  # a wall above a floor
    return img


def shade(rgb: tuple[int, int, int], k: float) -> tuple[int, int, int]:
    return (int(rgb[0] * k), int(rgb[1] * k), int(rgb[2] * k))


# -- synthetic images: no simulator --------------------------------------------------------


def test_detector_does_not_import_the_simulator() -> None:
    code = (
        "import sys, perception.basket; assert 'pybullet' not in sys.modules; "
        "assert 'envs' not in sys.modules"
    )
    subprocess.run([sys.executable, "-c", code], cwd=ROOT, check=True, timeout=60)


@pytest.mark.parametrize("brightness", [0.35, 0.6, 1.0])
def test_synthetic_pink_box_found_under_any_brightness(brightness: float) -> None:
    img = canvas()
    for i, rgb in enumerate(DISTRACTORS.values()):
        cv2.rectangle(img, (5 + 25 * i, 90), (20 + 25 * i, 110), shade(rgb, brightness), -1)
    cv2.rectangle(img, (30, 50), (49, 63), shade(PINK, brightness), -1)  # 20 x 14 px, left
    det = BasketDetector().detect(img)
    assert det.found
    assert det.bbox == (30, 50, 20, 14)
    assert det.bearing > 0  # left of centre is positive
    assert 0.0 < det.confidence <= 1.0


def test_synthetic_distractors_only_not_found() -> None:
    img = canvas()
    for i, rgb in enumerate(DISTRACTORS.values()):
        for j, k in enumerate((0.4, 0.7, 1.0)):
            cv2.rectangle(
                img, (4 + 26 * i, 45 + 25 * j), (24 + 26 * i, 64 + 25 * j), shade(rgb, k), -1
            )
    assert not BasketDetector().detect(img).found
    assert not BasketDetector().detect(canvas()).found


def test_synthetic_bearing_and_size_distance() -> None:
    cfg = DetectorConfig(camera_pitch_deg=0.0)
    w, h = 320, 240
    f = (h / 2) / math.tan(math.radians(cfg.fov_deg) / 2)
    img = canvas(w, h)
    # centred vertically (elevation 0): the apparent height is the basket's height
    z = 1.5
    hp = round(f * cfg.basket_height_m / z)
    wp = round(f * cfg.basket_width_m / z)
    x0 = 220
    y0 = h // 2 - hp // 2
    cv2.rectangle(img, (x0, y0), (x0 + wp - 1, y0 + hp - 1), PINK, -1)
    det = BasketDetector(cfg).detect(img)
    assert det.found and det.centroid is not None and det.distance is not None
    u = x0 + wp / 2
    assert det.bearing == pytest.approx(math.atan2(w / 2 - u, f), abs=1e-3)
    assert det.bearing < 0  # right of centre is negative
    ray = math.hypot(1.0, (u - w / 2) / f)
    assert det.distance == pytest.approx(z * ray, rel=0.06)
    # with depth, a flat face (the far rim hidden): the centre lies half the face's width
    # behind it, mid-way across, and the range is the centre's
    depth = np.full((h, w), 5.0, dtype=np.float32)
    depth[y0 : y0 + hp, x0 : x0 + wp] = 1.2
    det_d = BasketDetector(cfg).detect(img, depth)
    assert det_d.position is not None
    x, y, zc = det_d.position
    face = wp * 1.2 / f
    assert zc == pytest.approx(1.2 + face / 2, abs=0.005)
    assert x == pytest.approx((u - w / 2) / f * 1.2, abs=0.005)
    assert det_d.distance == pytest.approx(math.hypot(x, y, zc))


def test_synthetic_rejects_speck_and_thin_line() -> None:
    img = canvas()
    cv2.rectangle(img, (10, 10), (10, 11), PINK, -1)  # 2 px: below min_area
    assert BasketDetector().min_area(*img.shape[:2]) > 2
    assert not BasketDetector().detect(img).found
    img = canvas()
    cv2.line(img, (20, 60), (120, 100), PINK, 1)  # a pink thread: low fill ratio
    assert not BasketDetector().detect(img).found


def test_synthetic_finds_a_thin_rim() -> None:
    """The rim of a basket hidden behind a box but for 2 x 14 px is still the basket."""
    img = canvas()
    cv2.rectangle(img, (40, 50), (41, 63), PINK, -1)
    det = BasketDetector().detect(img)
    assert det.found and det.bbox == (40, 50, 2, 14)


def test_a_rim_broken_into_pieces_is_one_basket() -> None:
    """At 320x240 the smallest blob is 9 px; a rim that aliasing breaks into pieces of
    4 + 3 + 3 px (none 9 alone) is found whole."""
    img = canvas(320, 240)
    d = BasketDetector()
    assert d.min_area(240, 320) == 9
    for y0, y1 in ((100, 103), (107, 109), (113, 115)):  # a 1 px wide rim, cut twice
        img[y0 : y1 + 1, 150] = PINK
    det = d.detect(img)
    assert det.found and det.bbox == (150, 100, 1, 16) and det.area == 10


def test_speckle_stays_out_however_much_of_it() -> None:
    """Pieces under ``min_area_floor_px`` are speckle (a lit corner of a violet ball):
    no number of them together makes a basket."""
    img = canvas(320, 240)
    for i in range(2):
        for j in range(3):  # six 2 px pieces, 12 px in all, in a 7 x 9 box
            img[100 + 4 * j, 150 + 5 * i : 152 + 5 * i] = PINK
    d = BasketDetector()
    assert d.config.min_area_floor_px > 2 and d.min_area(240, 320) < 12
    assert not d.detect(img).found


def test_a_blob_one_pixel_short_of_the_edge_stays_off_it() -> None:
    """The 3x3 closing sees nothing pink beyond the frame: a basket ending one column
    before the edge is not pulled onto it (which would flag it cut by the border)."""
    img = canvas()
    cv2.rectangle(img, (130, 50), (158, 71), PINK, -1)  # the frame's last column is 159
    det = BasketDetector().detect(img)
    assert det.found and det.bbox == (130, 50, 29, 22) and not det.touches_border
    cv2.rectangle(img, (130, 50), (159, 71), PINK, -1)
    det = BasketDetector().detect(img)
    assert det.found and det.bbox == (130, 50, 30, 22) and det.touches_border


def test_detector_rejects_bad_input_and_config() -> None:
    with pytest.raises(ValueError, match="uint8"):
        BasketDetector().detect(np.zeros((10, 10, 3), dtype=np.float32))
    with pytest.raises(ValidationError):
        DetectorConfig(hue_min=170, hue_max=160)
    with pytest.raises(ValidationError):
        DetectorConfig(nonsense=1)  # type: ignore[call-arg]


def test_error_stats_and_match() -> None:
    st = ErrorStats.of([1.0, -2.0, 3.0])
    assert (st.n, st.mean, st.median) == (3, 2.0, 2.0)
    assert math.isnan(ErrorStats.of([]).mean)


# -- rendered, labelled frames ---------------------------------------------------------------


@pytest.fixture(scope="module")
def frames() -> list[Sample]:
    cfg = DatasetConfig(n_images=120, width=128, height=128, seed=123, absent_prob=0.25)
    return [Sample(rgb, depth, lab) for rgb, depth, lab in generate_frames(cfg)]


def test_rendered_negatives_give_not_found(frames: list[Sample]) -> None:
    det = BasketDetector()
    negatives = [s for s in frames if s.label.visible_px == 0]
    distractor_only = [s for s in negatives if not s.label.basket_present]
    assert len(distractor_only) >= 15
    assert sum(len(s.label.distractors) for s in distractor_only) > 50
    for s in negatives:
        assert not det.detect(s.rgb, s.depth).found, s.label.index


def test_rendered_clear_baskets_bearing_and_distance(frames: list[Sample]) -> None:
    det = BasketDetector()
    clear = [s for s in frames if is_clear(s.label)]
    assert len(clear) >= 25
    size_rel = []
    for s in clear:
        lab = s.label
        assert lab.bearing is not None and lab.distance is not None
        d = det.detect(s.rgb, s.depth, camera_pitch=lab.pitch)
        assert matches(d, lab), lab.index
        assert d.distance is not None
        assert abs(math.degrees(d.bearing - lab.bearing)) < BEARING_TOL_DEG
        assert abs(d.distance - lab.distance) / lab.distance < DISTANCE_TOL_REL
        d_size = det.detect(s.rgb, camera_pitch=lab.pitch)
        assert d_size.distance is not None
        size_rel.append(abs(d_size.distance - lab.distance) / lab.distance)
    # the size-only estimate cannot know the basket's yaw: looser, on most frames
    assert float(np.median(size_rel)) < 0.10
    assert float(np.mean(np.asarray(size_rel) < DISTANCE_TOL_REL)) >= 0.85


def test_rendered_precision_recall(frames: list[Sample]) -> None:
    rep = evaluate(BasketDetector(), frames)
    assert rep.n_positive >= 30 and rep.n_negative >= 30
    assert rep.precision >= 0.98
    assert rep.recall >= 0.9
    assert rep.recall_clear == 1.0
    assert rep.bearing_deg.p95 < BEARING_TOL_DEG


def test_frame_changes_finds_what_a_second_detector_changed(frames: list[Sample]) -> None:
    """``eval_detector.py --changes``: nothing between a detector and itself; a wider field
    of view moves bearings, not boxes; a blind one loses every basket found before."""
    spec = importlib.util.spec_from_file_location(
        "eval_detector", ROOT / "scripts" / "eval_detector.py"
    )
    assert spec is not None and spec.loader is not None
    script = importlib.util.module_from_spec(spec)
    spec.loader.exec_module(script)
    same = script.frame_changes(BasketDetector(), BasketDetector(), frames, 0.8, 0.3)
    assert same["changed"] == 0 and not same["found"] and not same["moved"]
    wide = BasketDetector(DetectorConfig(fov_deg=75.0))
    moved = script.frame_changes(BasketDetector(), wide, frames, 0.8, 0.3)
    assert moved["changed"] == 0 and moved["moved"] and not moved["found"]
    assert all(abs(abs(m["before_deg"]) - abs(m["after_deg"])) > 0.3 for m in moved["moved"])
    blind = BasketDetector(DetectorConfig(min_area_px=100_000))
    lost = script.frame_changes(BasketDetector(), blind, frames, 0.8, 0.3)
    found_before = [s.label.index for s in frames if BasketDetector().detect(s.rgb).found]
    assert [f["frame"] for f in lost["found"]] == found_before
    assert not any(f["found_after"] for f in lost["found"]) and not lost["moved"]


def test_dataset_files_and_determinism(tmp_path: Path) -> None:
    cfg = DatasetConfig(n_images=6, width=64, height=48, seed=7)
    labels = generate_dataset(tmp_path / "a", cfg)
    again = generate_dataset(tmp_path / "b", cfg)
    assert [lab.bearing for lab in labels] == [lab.bearing for lab in again]
    assert load_labels(tmp_path / "a") == labels
    lines = (tmp_path / "a" / "labels.jsonl").read_text().splitlines()
    assert len(lines) == 6 and json.loads(lines[0])["rgb_file"] == "rgb/000000.png"
    assert not list((tmp_path / "a").rglob(".*.tmp"))  # atomic writes left nothing behind
    samples = list(load_samples(tmp_path / "a"))
    assert samples[0].rgb.shape == (48, 64, 3) and samples[0].depth.dtype == np.float32
    for s in samples:
        lab = s.label
        assert 0.0 <= lab.visible_fraction <= 1.0
        assert lab.visible == (lab.visible_px >= cfg.min_visible_px)
        assert lab.basket_present or lab.visible_px == 0


def test_draw_detection(frames: list[Sample]) -> None:
    s = next(s for s in frames if is_clear(s.label))
    d = BasketDetector().detect(s.rgb)
    out = draw_detection(s.rgb, d)
    assert out.shape == s.rgb.shape and not np.array_equal(out, s.rgb)


# -- the colour model: a versioned artifact ------------------------------------------------


def test_colour_model_artifact_is_small_versioned_and_offline() -> None:
    path = resolve_model_path(DEFAULT_MODEL)
    assert path.is_file() and path.stat().st_size < 64_000
    model = load_colour_model()
    meta = model.metadata
    assert meta["version"] == 2 and meta["script"] == "scripts/fit_basket_colour.py"
    assert isinstance(meta["seed"], int) and meta["seed"] < 5000  # disjoint from the test set
    assert (ROOT / meta["script"]).is_file()
    assert model.bins == (90, 32, 32) and set(np.unique(model.lut)) <= {0, 1}


def _pixel(model: ColourModel, rgb: tuple[float, float, float]) -> bool:
    img = np.full((4, 4, 3), [round(255 * v) for v in rgb], dtype=np.uint8)
    return bool(model.mask(img).all())


@pytest.mark.parametrize("k", [0.45, 0.7, 1.0])
def test_colour_model_pinks_in_any_light_and_not_the_hard_negatives(k: float) -> None:
    model = load_colour_model()
    for pink in ((1.0, 0.4, 0.7), (0.9, 0.35, 0.6), (1.0, 0.55, 0.8)):
        assert _pixel(model, tuple(k * v for v in pink)), (pink, k)  # type: ignore[arg-type]
    for name in ("red", "magenta", "purple", "orange", "salmon", "blue", "green", "yellow"):
        rgb = tuple(k * v for v in DISTRACTOR_COLORS[name])
        assert not _pixel(model, rgb), (name, k)  # type: ignore[arg-type]
    for grey in (0.2, 0.5, 0.8, 1.0):
        assert not _pixel(model, (grey, grey, grey))


def test_colour_model_save_load_and_bad_files(tmp_path: Path) -> None:
    lut = np.zeros((90, 32, 32), dtype=np.uint8)
    lut[80:85, 10:20, 20:] = 1
    path = ColourModel(lut, {"name": "t", "version": 3}).save(tmp_path / "t_v3.npz")
    back = load_colour_model(path)
    assert np.array_equal(back.lut, lut) and back.metadata["version"] == 3
    assert not list(tmp_path.glob(".*.tmp"))
    with pytest.raises(FileNotFoundError, match="no colour model"):
        load_colour_model(tmp_path / "missing.npz")
    (tmp_path / "bad.npz").write_bytes(b"not an npz")
    with pytest.raises(ValueError, match="not a basket colour model"):
        load_colour_model(tmp_path / "bad.npz")
    with pytest.raises(ValueError, match="colour table"):
        ColourModel(np.zeros((7, 32, 32), dtype=np.uint8))
    with pytest.raises(FileNotFoundError):
        BasketDetector(DetectorConfig(colour_model="no_such_model"))


def test_hsv_box_is_still_available() -> None:
    img = canvas()
    cv2.rectangle(img, (30, 50), (49, 63), PINK, -1)
    det = BasketDetector(DetectorConfig(colour_model="hsv"))
    assert det.colour_model_name == "hsv" and det.detect(img).bbox == (30, 50, 20, 14)
    assert BasketDetector().colour_model_name.startswith("basket_colour v2")


# -- occlusion-aware geometry ------------------------------------------------------------------


def test_occluded_basket_is_merged_and_flagged() -> None:
    img = canvas()
    cv2.rectangle(img, (40, 50), (69, 71), PINK, -1)  # 30 x 22 px
    whole = BasketDetector().detect(img)
    assert whole.found and not whole.occluded and not whole.touches_border
    cv2.rectangle(img, (52, 40), (56, 80), DISTRACTORS["red"], -1)  # a red pole in front
    cut = BasketDetector().detect(img)
    assert cut.found and cut.occluded
    assert cut.bbox == (40, 50, 30, 22)  # both parts, not just the larger one
    assert cut.confidence < whole.confidence
    notched = canvas()
    cv2.rectangle(notched, (40, 50), (69, 71), PINK, -1)
    cv2.rectangle(notched, (40, 50), (57, 62), DISTRACTORS["orange"], -1)  # a corner hidden
    det = BasketDetector().detect(notched)
    assert det.found and det.occluded


def test_occluder_seen_in_depth() -> None:
    img = canvas()
    cv2.rectangle(img, (40, 50), (69, 71), PINK, -1)
    depth = np.full(img.shape[:2], 3.0, dtype=np.float32)
    depth[50:72, 40:70] = 1.0
    assert not BasketDetector().detect(img, depth).occluded
    depth[40:80, 70:80] = 0.5  # something nearer right beside it
    assert BasketDetector().detect(img, depth).occluded


def test_border_lowers_confidence_and_min_area_scales() -> None:
    img = canvas()
    cv2.rectangle(img, (0, 50), (19, 63), PINK, -1)
    det = BasketDetector().detect(img)
    assert det.found and det.touches_border and det.confidence < 0.75
    d = BasketDetector()
    assert d.min_area(128, 128) == d.config.min_area_px
    assert d.min_area(240, 320) > d.min_area(128, 128) > d.min_area(48, 64) - 1


SIDE = shade(PINK, 0.8)  # the basket's side in the light; its face below is lit brighter
NOT_CLIPPED = np.zeros(3, dtype=bool)  # the paint's clipped channels: none


def clipped(rgb: tuple[int, int, int], k: float, highlight: float = 0.0) -> tuple[int, ...]:
    """``rgb`` lit ``k`` times brighter plus a white highlight, as a camera clips it."""
    return tuple(min(255, round(k * c + highlight)) for c in rgb)


@pytest.mark.parametrize(
    ("k", "highlight"),
    [(1.3, 0.0), (1.6, 0.0), (2.0, 0.0), (2.5, 0.0), (1.3, 25.0), (1.6, 25.0), (2.0, 25.0)],
)
def test_a_brightened_paint_fits_when_clipped(k: float, highlight: float) -> None:
    paint = np.array(SIDE, dtype=np.float64)
    pixel = np.array(clipped(SIDE, k, highlight), dtype=np.uint8)
    assert 0 < int((pixel >= 250).sum()) < 3  # one or two channels clipped
    assert fits_brightened_paint(pixel, paint, NOT_CLIPPED)


@pytest.mark.parametrize(
    "pixel",
    [
        (255, 20, 250),  # a lit magenta box: far too little green for this pink
        (255, 150, 130),  # salmon: green above blue
        (190, 60, 255),  # a lit purple: blue clipped, red not, though red is the paint's top
        (244, 255, 255),  # green and blue clipped, red not
        (255, 255, 255),  # white: could be anything
        (252, 246, 243),  # nearly white, one channel clipped: a highlight, any paint
        (230, 90, 160),  # nothing clipped: not a glare face
    ],
)
def test_other_clipped_colours_do_not_fit(pixel: tuple[int, int, int]) -> None:
    assert not fits_brightened_paint(
        np.array(pixel, dtype=np.uint8), np.array(SIDE, dtype=np.float64), NOT_CLIPPED
    )


def test_a_nearly_white_face_fits_only_as_more_light_on_the_paint() -> None:
    """Any paint plus a highlight fits a nearly white pixel, so it joins only as the paint
    under more light alone, at most ``MAX_WHITE_FACE_GAIN`` times as bright."""
    face = np.array((255, 229, 255), dtype=np.uint8)  # saturation 0.10
    light_pink = np.array((202.0, 130.0, 172.0))
    assert fits_brightened_paint(face, light_pink, NOT_CLIPPED)  # 229 / 130: 1.8 x
    tile = np.array((255, 249, 255), dtype=np.uint8)  # a lit pale floor tile
    dark_pink = np.array((85.0, 33.0, 64.0))
    assert MAX_WHITE_FACE_GAIN < 249 / 33
    assert not fits_brightened_paint(tile, dark_pink, NOT_CLIPPED)  # 7.5 x: not its face
    assert fits_brightened_paint(tile, dark_pink * 2.0, NOT_CLIPPED)  # 3.8 x


def test_a_tinted_light_is_within_the_tolerance() -> None:
    """Under a bluish light a lit face is 1.81 x the paint in green and 1.85 x in blue: an
    exact solve on the two reads a highlight of -20, but 1.83 x with none is within 3 grey
    levels of both."""
    paint = np.array((166.0, 103.0, 132.0))
    assert fits_brightened_paint(np.array((255, 186, 244), np.uint8), paint, NOT_CLIPPED)
    # but not as almost no light and a large highlight: a salmon wall beside a paint whose
    # red clips (green and blue 23 apart, within twice the slack, so k = 0.01 would do)
    red_clipped = np.array((True, False, False))
    salmon = np.array((255, 174, 151), np.uint8)
    assert not fits_brightened_paint(salmon, np.array((255.0, 83.0, 201.0)), red_clipped)


def test_a_paint_clipped_itself_is_a_lower_bound() -> None:
    paint = np.array((255.0, 114.0, 202.0))  # red clipped: only known to be >= 250
    dimmer = np.array((255, 90, 160), dtype=np.uint8)  # k = 0.79 on green and blue
    red_clipped = np.array((True, False, False))
    assert fits_brightened_paint(dimmer, paint, red_clipped)  # a redder paint clips at 0.79x
    assert not fits_brightened_paint(dimmer, paint, NOT_CLIPPED)  # 0.79 x 255 would not clip
    # a clipped paint channel cannot fix k: green clipped in the pixel leaves red and blue
    assert not fits_brightened_paint(np.array((240, 255, 200), np.uint8), paint, red_clipped)


def side_and_face(
    face: tuple[int, ...], face_width: int = 20, side: tuple[int, ...] = SIDE
) -> np.ndarray:
    """A basket's 20 x 14 px side beside a face of ``face`` colour (``face_width`` wide)."""
    img = canvas()
    cv2.rectangle(img, (40, 50), (59, 63), side, -1)
    cv2.rectangle(img, (60, 50), (59 + face_width, 63), face, -1)
    return img


@pytest.mark.parametrize(
    ("side", "face"),
    [
        (SIDE, clipped(PINK, 1.5)),
        (SIDE, clipped(PINK, 1.9)),
        # the side clips red too (as the task's basket renders under glare): its green and
        # blue give the paint
        ((255, 114, 202), (255, 132, 235)),
    ],
)
def test_a_glare_clipped_face_joins_the_blob(side: tuple[int, ...], face: tuple[int, ...]) -> None:
    img = side_and_face(face, side=side)
    assert BasketDetector().mask(img)[50:64, 40:60].all()  # the colours keep the side ...
    assert BasketDetector().mask(img)[50:64, 60:80].sum() == 0  # ... and miss the face
    det = BasketDetector().detect(img)
    assert det.found and det.bbox == (40, 50, 40, 14) and not det.occluded
    side_only = BasketDetector().detect(side_and_face((140, 140, 140), side=side))
    assert side_only.bbox == (40, 50, 20, 14)
    assert det.bearing < side_only.bearing  # the centre moved right, onto the whole box


def test_parts_joined_by_a_clipped_face_are_one_whole_basket() -> None:
    img = side_and_face(clipped(PINK, 1.5), face_width=5)  # a lit rim between two sides
    cv2.rectangle(img, (65, 50), (84, 63), SIDE, -1)
    det = BasketDetector().detect(img)
    assert det.found and det.bbox == (40, 50, 45, 14)
    assert not det.occluded  # the parts were cut by glare, not by something in front
    cut = img.copy()
    cut[50:64, 60:65] = (140, 140, 140)  # a grey pole in front instead
    assert BasketDetector().detect(cut).occluded


def test_a_speck_beside_the_unlit_rim_leaves_once_the_face_joins() -> None:
    """A 4 px speck is a part of the 80 px unlit rim (5 % of it), not of the whole lit
    basket: it would spoil the grown outline's solidity and keep the face out."""
    img = canvas()
    cv2.rectangle(img, (60, 50), (89, 69), clipped(PINK, 1.5), -1)  # the lit face
    cv2.rectangle(img, (56, 50), (59, 69), SIDE, -1)  # the unlit rim beside it
    cv2.rectangle(img, (48, 44), (49, 45), SIDE, -1)  # a speck above the rim
    det = BasketDetector().detect(img)
    assert det.found and det.bbox == (56, 50, 34, 20) and not det.occluded


def test_a_face_much_larger_than_its_unlit_seed_joins() -> None:
    """A basket clipped all but a 6 x 6 px corner: its face reaches 2.6 windows beyond
    that seed, within ``FACE_REACH``."""
    img = canvas()
    cv2.rectangle(img, (40, 50), (45, 55), SIDE, -1)
    cv2.rectangle(img, (46, 50), (73, 55), clipped(PINK, 1.5), -1)
    det = BasketDetector().detect(img)
    assert det.found and det.bbox == (40, 50, 34, 6)


def test_what_is_not_the_baskets_face_stays_out() -> None:
    side_only = (40, 50, 20, 14)
    detector = BasketDetector()
    # a lit magenta box beside the basket
    assert detector.detect(side_and_face((255, 20, 250))).bbox == side_only
    # a face reaching more than FACE_REACH windows beyond the blob (a pale wall)
    assert detector.detect(side_and_face(clipped(PINK, 1.5), face_width=90)).bbox == side_only
    # clipped light that runs to the image border
    img = canvas()
    cv2.rectangle(img, (120, 50), (139, 63), SIDE, -1)
    cv2.rectangle(img, (140, 50), (159, 63), clipped(PINK, 1.5), -1)
    assert detector.detect(img).bbox == (120, 50, 20, 14)
    # a strip hanging off the blob's top corner: no solid outline with it
    img = canvas()
    cv2.rectangle(img, (40, 50), (59, 63), SIDE, -1)
    cv2.rectangle(img, (60, 50), (95, 52), clipped(PINK, 1.5), -1)
    assert detector.detect(img).bbox == side_only


# -- the randomised generator and the per-condition report -------------------------------------


def test_hard_generator_draws_pinks_sizes_occluders() -> None:
    cfg = hard_config(24, 64, 64, seed=11, occluder_prob=0.9, absent_prob=0.0, aim_prob=1.0)
    frames = list(labelled_frames(cfg))
    labels = [f.label for f in frames]
    sizes = {tuple(lab.basket_size) for lab in labels if lab.basket_size}
    assert sizes <= set(HARD_BASKET_SIZES) and len(sizes) >= 2
    assert len({tuple(lab.basket_rgb) for lab in labels if lab.basket_rgb}) == len(labels)
    assert any(lab.occluder for lab in labels)
    assert len({lab.room["floor"]["rgb"][0] for lab in labels}) > 1
    for f in frames:
        assert f.mask.sum() == f.label.visible_px
        assert 0.0 <= f.label.unoccluded_fraction <= 1.0
    again = [f.label for f in labelled_frames(cfg)]
    assert [lab.basket_rgb for lab in again] == [lab.basket_rgb for lab in labels]


def test_non_pink_colours_stay_out_of_the_pink_band() -> None:
    import colorsys

    rng = np.random.default_rng(0)
    for _ in range(300):
        h, s, _ = colorsys.rgb_to_hsv(*non_pink_rgb(rng, (0.0, 1.0), (0.2, 1.0)))
        assert s <= 0.15 or not (h >= 300 / 360 or h <= 8 / 360)
    for name in HARD_NEGATIVES:
        h, _, _ = colorsys.rgb_to_hsv(*jitter_rgb(rng, DISTRACTOR_COLORS[name]))
        assert not 300 / 360 <= h < 355 / 360, name


def test_camera_model_is_seeded_and_neutral_when_off() -> None:
    img = canvas()
    cv2.rectangle(img, (30, 50), (49, 63), PINK, -1)
    a = camera_model(img, np.random.default_rng(5))
    b = camera_model(img, np.random.default_rng(5))
    assert a.shape == img.shape and a.dtype == np.uint8 and np.array_equal(a, b)
    assert np.abs(a.astype(int) - img).mean() > 1.0
    off = camera_model(
        img,
        np.random.default_rng(5),
        white_balance=0.0,
        gamma=(1.0, 1.0),
        blur_sigma=0.0,
        noise=0.0,
        jpeg_quality=100,
    )
    # JPEG alone, at its best quality: only the pink box's edges move (chroma subsampling)
    assert np.abs(off.astype(int) - img).mean() < 0.5 * np.abs(a.astype(int) - img).mean()


def test_condition_rows_and_iou() -> None:
    frames = list(labelled_frames(hard_config(30, 64, 64, seed=3, absent_prob=0.3)))
    rows = condition_rows(frames[0].label)
    assert rows[0] == "frame: 64x64" and rows[1].startswith("light: ")
    seen = next(f.label for f in frames if f.label.visible)
    rim = "occlusion: heavy, under 20% visible"
    assert {"occlusion: heavy", rim} <= set(condition_rows(replace(seen, visible_fraction=0.1)))
    assert rim not in condition_rows(replace(seen, visible_fraction=0.3))
    samples = [Sample(f.rgb, f.depth, f.label) for f in frames]
    reports = evaluate_rows(BasketDetector(), samples)
    assert reports["all"].n_frames == 30
    assert sum(r.n_frames for k, r in reports.items() if k.startswith("light: ")) == 30
    assert box_iou((0, 0, 10, 10), (5, 0, 10, 10)) == pytest.approx(50 / 150)
    assert box_iou((0, 0, 2, 2), (5, 5, 2, 2)) == 0.0


def test_rendered_hard_set_precision_recall() -> None:
    cfg = hard_config(80, 128, 128, seed=4321)
    samples = [Sample(f.rgb, f.depth, f.label) for f in labelled_frames(cfg)]
    rep = evaluate(BasketDetector(), samples, clear_fraction=0.8)
    assert rep.n_positive >= 20
    assert rep.precision >= 0.97 and rep.recall >= 0.9
    assert rep.bearing_deg.max < 2.0 and rep.iou.median > 0.9


# -- distance without depth: the basket's size, calibrated ------------------------------------


@pytest.mark.parametrize("size", [(0.08, 0.08, 0.055), (0.18, 0.18, 0.11)])
def test_calibrated_size_gives_the_distance(size: tuple[float, float, float]) -> None:
    pitch = math.radians(-20.0)
    rgb, _, rng = render_calibration_frame(size, 0.8)
    measured = calibrate_size(rgb, rng, camera_pitch=pitch)
    assert measured.width_m == pytest.approx(size[0], rel=0.08)
    # the nominal (0.12 m) size is far off for these baskets; the calibrated one is not
    far_rgb, _, far = render_calibration_frame(size, 1.3, pitch_deg=-28.0)
    nominal = BasketDetector().detect(far_rgb, camera_pitch=math.radians(-28.0))
    assert nominal.distance is not None and abs(nominal.distance / far - 1.0) > 0.2
    det = BasketDetector(measured.detector_config()).detect(
        far_rgb, camera_pitch=math.radians(-28.0)
    )
    assert det.distance == pytest.approx(far, rel=0.05)


@pytest.mark.parametrize(("distance", "pitch_deg"), [(0.25, -55.0), (0.5, -30.0), (1.5, -8.0)])
def test_depth_finds_the_centre_close_and_far(distance: float, pitch_deg: float) -> None:
    """The centre from depth holds from a close, steep view (the pickup's last frames, where
    a fixed offset to the median range put it 4 cm too far) to a far, shallow one."""
    size = (0.2, 0.2, 0.1)
    rgb, depth, rng = render_calibration_frame(size, distance, pitch_deg, 128, 128)
    cfg = DetectorConfig(basket_width_m=size[0], basket_height_m=size[2])
    det = BasketDetector(cfg).detect(rgb, depth, camera_pitch=math.radians(pitch_deg))
    assert det.position is not None and det.distance is not None
    # the centre is on the optical axis at the range
    assert np.allclose(det.position, (0.0, 0.0, rng), atol=0.008)
    assert det.distance == pytest.approx(rng, abs=0.005)
    # ... and that is where the retrieval task puts it in the world
    point = detection_point(det, np.zeros(3), 0.0, math.radians(pitch_deg), 128, 128, 60.0)
    pitch = math.radians(pitch_deg)
    assert np.allclose(point, rng * np.array([math.cos(pitch), 0.0, math.sin(pitch)]), atol=0.008)


@pytest.mark.parametrize("basket_yaw", [0.3, 0.6])
def test_bearing_of_a_large_yawed_basket_close_by(basket_yaw: float) -> None:
    """Perspective makes the near side look bigger, so the silhouette's centroid is off the
    centre; the plan centre (pixels weighted by the floor area they cover) is nearer."""
    size = (0.18, 0.18, 0.11)
    pitch = math.radians(-35.0)
    with Scene(room_map(), SceneConfig(basket_size=size)) as scene:
        centre = np.array([2.0, -3.0, size[2] / 2])
        scene.add_basket(centre[:2], basket_yaw)
        eye = centre + 0.45 * np.array([-math.cos(pitch), 0.0, -math.sin(pitch)])
        frame = render_frame(scene.client, eye, 0.0, pitch, 128, 128, 60.0)
    cfg = DetectorConfig(basket_width_m=size[0], basket_height_m=size[2])
    det = BasketDetector(cfg).detect(frame.rgb, camera_pitch=pitch)
    assert det.found and det.centroid is not None and not (det.occluded or det.touches_border)
    f = 64 / math.tan(math.radians(30.0))
    of_centroid = math.atan2(-(det.centroid[0] - 64) / f, 1.0)  # the truth is 0
    assert abs(det.bearing) < 0.7 * abs(of_centroid)
    assert abs(math.degrees(det.bearing)) < 1.0


@pytest.mark.parametrize("side_deg", [8.0, 14.0])
def test_bearing_of_a_large_basket_close_by_off_to_the_side(side_deg: float) -> None:
    """Seen from above and to one side, the rim's plane puts the centre too far out (in a
    pitched camera a lower point of the same plan position lies nearer the middle column):
    the plan centre is projected back from the basket's centre, below the rim."""
    size = (0.18, 0.18, 0.11)
    pitch = math.radians(-45.0)
    with Scene(room_map(), SceneConfig(basket_size=size)) as scene:
        centre = np.array([2.0, -3.0, size[2] / 2])
        scene.add_basket(centre[:2], 0.0)
        eye = centre + 0.5 * np.array([-math.cos(pitch), 0.0, -math.sin(pitch)])
        yaw = math.radians(side_deg)  # the camera turned left: the basket right of its axis
        frame = render_frame(scene.client, eye, yaw, pitch, 128, 128, 60.0)
    cfg = DetectorConfig(basket_width_m=size[0], basket_height_m=size[2])
    det = BasketDetector(cfg).detect(frame.rgb, camera_pitch=pitch)
    assert det.found and not (det.occluded or det.touches_border)
    d = centre - eye
    left = -d[0] * math.sin(yaw) + d[1] * math.cos(yaw)
    ahead = d[0] * math.cos(yaw) + d[1] * math.sin(yaw)
    truth = math.atan2(left, ahead * math.cos(pitch) + d[2] * math.sin(pitch))
    assert abs(math.degrees(det.bearing - truth)) < 0.4  # from the rim's plane: 0.45, 0.62


CAST = (1.15, 0.88, 1.0)  # a camera's channel gains, off by up to 15 %


def _cast(img: np.ndarray, gains: tuple[float, float, float] = CAST) -> np.ndarray:
    return np.clip(np.rint(img * np.asarray(gains)), 0, 255).astype(np.uint8)


def test_white_balance_undoes_a_colour_cast() -> None:
    img = canvas()
    img[:, 120:] = DISTRACTORS["magenta"]  # a magenta box beside the basket
    cv2.rectangle(img, (40, 50), (69, 71), PINK, -1)
    seen = _cast(img)
    gains = estimate_white_balance(seen)
    assert np.asarray(gains) * np.asarray(CAST) == pytest.approx(np.full(3, 1.0), abs=0.03)
    corrected = BasketDetector(DetectorConfig(white_balance=gains)).detect(seen)
    assert corrected.bbox == BasketDetector().detect(img).bbox == (40, 50, 30, 22)
    table = white_balance_table(gains)
    assert table is not None and white_balance_table((1.0, 1.0, 1.0)) is None
    assert BasketDetector().detect(cv2.LUT(seen, table)) == corrected  # the same correction


def test_white_balance_needs_a_neutral_surface_and_sane_gains() -> None:
    with pytest.raises(ValueError, match="neutral surface"):
        estimate_white_balance(np.full((32, 32, 3), PINK, dtype=np.uint8))
    with pytest.raises(ValidationError, match="white_balance"):
        DetectorConfig(white_balance=(1.0, 0.0, 1.0))


def test_calibration_refuses_what_it_cannot_measure() -> None:
    with pytest.raises(ValueError, match="no basket"):
        calibrate_size(canvas(), 1.0)
    with pytest.raises(ValueError, match="distance"):
        calibrate_size(canvas())
    img = canvas()
    cv2.rectangle(img, (0, 50), (19, 63), PINK, -1)
    with pytest.raises(ValueError, match="border"):
        calibrate_size(img, 1.0)


def test_cli_calibrate_basket(tmp_path: Path, capsys: pytest.CaptureFixture[str]) -> None:
    rgb, depth, rng = render_calibration_frame((0.12, 0.12, 0.08), 0.8)
    image = tmp_path / "basket.png"
    cv2.imwrite(str(image), cv2.cvtColor(rgb, cv2.COLOR_RGB2BGR))
    assert cli_main(["calibrate-basket", str(image), "--distance", f"{rng:.3f}"]) == 0
    out = capsys.readouterr().out
    assert "basket_size: [0.1" in out
    gains = [float(g) for g in out.split("camera_white_balance: [")[1].split("]")[0].split(",")]
    assert gains == pytest.approx([1.0, 1.0, 1.0], abs=0.06)  # a render is nearly neutral
    mm = tmp_path / "depth.png"
    cv2.imwrite(str(mm), np.round(depth * 1000).astype(np.uint16))
    assert cli_main(["calibrate-basket", str(image), "--depth", str(mm)]) == 0
    assert cli_main(["calibrate-basket", str(image)]) == 2
    assert "--distance" in capsys.readouterr().err
    assert cli_main(["calibrate-basket", str(tmp_path / "none.png"), "--distance", "1"]) == 2


def test_retrieval_config_carries_the_basket_size() -> None:
    from envs.retrieval import RetrievalEnv
    from ugrl.config_checks import load_config
    from ugrl.experiments.retrieval import RetrievalExperiment, make_env

    config = load_config(ROOT / "configs" / "retrieval.yaml")
    assert config.retrieval is not None and config.retrieval.basket_size == (0.12, 0.12, 0.08)
    with pytest.raises(ValidationError, match="basket_size"):
        RetrievalExperiment(basket_size=(0.12, 0.12, 2.0))
    spec = config.retrieval.model_copy(
        update={
            "basket_size": (0.2, 0.2, 0.1),
            "camera_depth": False,
            "camera_white_balance": (1.1, 1.0, 0.9),
        }
    )
    env = make_env(config.model_copy(update={"retrieval": spec}), physics=False)
    assert isinstance(env, RetrievalEnv) and not env.camera_depth
    assert env.detector.config.basket_width_m == 0.2
    assert env.detector.config.basket_height_m == 0.1
    assert env.detector.config.white_balance == (1.1, 1.0, 0.9)
