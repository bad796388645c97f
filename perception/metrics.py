"""Accuracy and speed of the basket detector on a labelled image set.

Counting rules, chosen so that the numbers mean what a reader expects:

* a frame is a **positive** when at least ``min_visible_px`` basket pixels are visible
  (``label.visible``), a **negative** when none are, and is left out of precision and
  recall when a handful are (no detector should be blamed for a 3-pixel basket);
* a detection is a **true positive** only if its centroid falls inside the true visible
  bounding box (grown by ``match_margin_px``); a detection elsewhere on a positive frame
  counts as both a false positive and a false negative;
* bearing and distance errors are taken over true positives on **clear** frames: at least
  ``clear_fraction`` of the basket visible, ``clear_min_px`` pixels, and the true box not cut
  by the image border. Truncated and occluded baskets are counted in recall, not in these
  errors, because their centroid and size are not the basket's;
* box IoU (detected box against the true *visible* box) is taken over every true positive;
* :func:`condition_rows` splits a set by pink shade, light level, occlusion, basket size and
  frame size, so that :func:`evaluate_rows` reports precision and recall per condition.
  Basket-free frames belong to the light rows only (they have no shade, size or occlusion).
"""

from __future__ import annotations

import colorsys
import math
import time
from collections.abc import Callable, Iterable, Mapping, Sequence
from dataclasses import asdict, dataclass, field
from typing import Any

import numpy as np

from perception.basket import BasketDetector, Detection
from perception.image_set import BasketLabel, Sample

BEARING_LIMIT_DEG = 2.0
"""The largest bearing error the detector is held to on clear baskets (docs/perception.md)."""


@dataclass(frozen=True)
class ErrorStats:
    """Summary of absolute values (errors, or IoUs): count, mean, median, p95, extremes."""

    n: int
    mean: float
    median: float
    p95: float
    max: float = math.nan
    min: float = math.nan

    @staticmethod
    def of(errors: Sequence[float]) -> ErrorStats:
        if not errors:
            return ErrorStats(0, math.nan, math.nan, math.nan)
        a = np.abs(np.asarray(errors, dtype=np.float64))
        return ErrorStats(
            len(a),
            float(a.mean()),
            float(np.median(a)),
            float(np.percentile(a, 95)),
            float(a.max()),
            float(a.min()),
        )


@dataclass
class DetectionReport:
    """Counts, precision/recall and error statistics of one detector on one image set."""

    n_frames: int = 0
    n_positive: int = 0
    n_negative: int = 0
    n_ignored: int = 0
    n_clear: int = 0
    tp: int = 0
    fp: int = 0
    fn: int = 0
    tn: int = 0
    fp_on_negatives: int = 0
    clear_found: int = 0
    precision: float = math.nan
    recall: float = math.nan
    recall_clear: float = math.nan
    bearing_deg: ErrorStats = field(default_factory=lambda: ErrorStats.of([]))
    bearing_over_limit: int = 0
    """Clear true positives whose bearing error exceeds :data:`BEARING_LIMIT_DEG`."""
    distance_depth_m: ErrorStats = field(default_factory=lambda: ErrorStats.of([]))
    distance_depth_rel: ErrorStats = field(default_factory=lambda: ErrorStats.of([]))
    distance_size_m: ErrorStats = field(default_factory=lambda: ErrorStats.of([]))
    distance_size_rel: ErrorStats = field(default_factory=lambda: ErrorStats.of([]))
    distance_nominal_rel: ErrorStats = field(default_factory=lambda: ErrorStats.of([]))
    """Size-based distance with the detector's own (not the frame's) basket size."""
    iou: ErrorStats = field(default_factory=lambda: ErrorStats.of([]))
    occluded_flagged: int = 0
    """True positives whose detection says ``occluded``."""

    def to_dict(self) -> dict[str, Any]:
        return asdict(self)


def is_clear(label: BasketLabel, clear_fraction: float = 0.9, clear_min_px: int = 40) -> bool:
    """Whether a frame shows the basket whole and large enough to be measured."""
    if not label.visible or label.bbox is None:
        return False
    x, y, w, h = label.bbox
    inside = x > 0 and y > 0 and x + w < label.width and y + h < label.height
    return inside and label.visible_fraction >= clear_fraction and label.visible_px >= clear_min_px


def matches(det: Detection, label: BasketLabel, margin_px: float = 2.0) -> bool:
    """Whether a detection's centroid lies in the true visible box (grown by the margin)."""
    if not det.found or det.centroid is None or label.bbox is None:
        return False
    x, y, w, h = label.bbox
    u, v = det.centroid
    return x - margin_px <= u <= x + w + margin_px and y - margin_px <= v <= y + h + margin_px


def box_iou(a: Sequence[int], b: Sequence[int]) -> float:
    """Intersection over union of two ``(x, y, w, h)`` pixel boxes."""
    ax, ay, aw, ah = a
    bx, by, bw, bh = b
    iw = max(0, min(ax + aw, bx + bw) - max(ax, bx))
    ih = max(0, min(ay + ah, by + bh) - max(ay, by))
    inter = iw * ih
    union = aw * ah + bw * bh - inter
    return inter / union if union else 0.0


def evaluate(
    detector: BasketDetector,
    samples: Iterable[Sample],
    *,
    clear_fraction: float = 0.9,
    clear_min_px: int = 40,
    match_margin_px: float = 2.0,
    use_pitch: bool = True,
    size_detectors: Mapping[tuple[float, ...], BasketDetector] | None = None,
) -> DetectionReport:
    """Run the detector on every sample, with and without depth, and score it.

    ``use_pitch`` passes the camera's own pitch (the robot's neck angle, known from its
    joints) to the size-based distance; ``False`` uses the config's default pitch.
    ``size_detectors`` maps a basket size (``label.basket_size``) to a detector configured
    with that size, as calibrated: the size-based distance of such frames uses it.
    """
    rep = DetectionReport()
    bearing: list[float] = []
    dd_m: list[float] = []
    dd_rel: list[float] = []
    ds_m: list[float] = []
    ds_rel: list[float] = []
    dn_rel: list[float] = []
    ious: list[float] = []
    for s in samples:
        lab = s.label
        rep.n_frames += 1
        pitch = lab.pitch if use_pitch else None
        det = detector.detect(s.rgb, camera_pitch=pitch)
        if lab.visible:
            rep.n_positive += 1
            if matches(det, lab, match_margin_px):
                rep.tp += 1
                assert det.bbox is not None and lab.bbox is not None
                ious.append(box_iou(det.bbox, lab.bbox))
                rep.occluded_flagged += int(getattr(det, "occluded", False))
            else:
                rep.fn += 1
                rep.fp += int(det.found)
        elif lab.visible_px == 0:
            rep.n_negative += 1
            if det.found:
                rep.fp += 1
                rep.fp_on_negatives += 1
            else:
                rep.tn += 1
        else:
            rep.n_ignored += 1
        if not is_clear(lab, clear_fraction, clear_min_px):
            continue
        rep.n_clear += 1
        if not matches(det, lab, match_margin_px):
            continue
        rep.clear_found += 1
        assert lab.bearing is not None and lab.distance is not None and det.distance is not None
        bearing.append(math.degrees(det.bearing - lab.bearing))
        dn_rel.append((det.distance - lab.distance) / lab.distance)
        sized = detector
        if size_detectors is not None and lab.basket_size is not None:
            sized = size_detectors.get(tuple(lab.basket_size), detector)
        det_s = sized.detect(s.rgb, camera_pitch=pitch) if sized is not detector else det
        assert det_s.distance is not None
        ds_m.append(det_s.distance - lab.distance)
        ds_rel.append((det_s.distance - lab.distance) / lab.distance)
        det_d = sized.detect(s.rgb, s.depth, camera_pitch=pitch)
        if det_d.distance is not None:
            dd_m.append(det_d.distance - lab.distance)
            dd_rel.append((det_d.distance - lab.distance) / lab.distance)
    found = rep.tp + rep.fp
    rep.precision = rep.tp / found if found else math.nan
    rep.recall = rep.tp / rep.n_positive if rep.n_positive else math.nan
    rep.recall_clear = rep.clear_found / rep.n_clear if rep.n_clear else math.nan
    rep.bearing_deg = ErrorStats.of(bearing)
    rep.bearing_over_limit = sum(abs(e) > BEARING_LIMIT_DEG for e in bearing)
    rep.distance_depth_m = ErrorStats.of(dd_m)
    rep.distance_depth_rel = ErrorStats.of(dd_rel)
    rep.distance_size_m = ErrorStats.of(ds_m)
    rep.distance_size_rel = ErrorStats.of(ds_rel)
    rep.distance_nominal_rel = ErrorStats.of(dn_rel)
    rep.iou = ErrorStats.of(ious)
    return rep


def condition_rows(label: BasketLabel) -> list[str]:
    """The per-condition rows a frame belongs to, as ``family: value`` names.

    Pink shade from the basket's own colour (light: saturation < 0.5; deep: value < 0.85;
    else mid), light level from ``ambient + diffuse`` (dim < 0.6 <= normal < 1.1 <= bright),
    occlusion from the visible share (none >= 0.95, partial >= 0.5, heavy, and within heavy
    the baskets under 0.2 visible) plus a row for boxes cut by the border, size from the
    basket's width, and the frame size.
    """
    rows = [f"frame: {label.width}x{label.height}"]
    light = label.light.get("ambient", 0.6) + label.light.get("diffuse", 0.35)
    rows.append("light: " + ("dim" if light < 0.6 else "normal" if light < 1.1 else "bright"))
    if not label.visible:
        return rows
    if label.basket_rgb is not None:
        _, sat, val = colorsys.rgb_to_hsv(*label.basket_rgb)
        rows.append("pink: " + ("light" if sat < 0.5 else "deep" if val < 0.85 else "mid"))
    frac = label.visible_fraction
    rows.append("occlusion: " + ("none" if frac >= 0.95 else "partial" if frac >= 0.5 else "heavy"))
    if frac < 0.2:  # the part of heavy where only a rim or a corner is left to see
        rows.append("occlusion: heavy, under 20% visible")
    if label.bbox is not None:
        x, y, w, h = label.bbox
        if x <= 0 or y <= 0 or x + w >= label.width or y + h >= label.height:
            rows.append("occlusion: cut by border")
    if label.basket_size is not None:
        width = label.basket_size[0]
        rows.append("size: " + ("small" if width < 0.1 else "large" if width > 0.15 else "default"))
    return rows


def evaluate_rows(
    detector: BasketDetector, samples: Sequence[Sample], **kwargs: Any
) -> dict[str, DetectionReport]:
    """:func:`evaluate` on every condition row of :func:`condition_rows`, plus ``all``."""
    groups: dict[str, list[Sample]] = {"all": list(samples)}
    for s in samples:
        for row in condition_rows(s.label):
            groups.setdefault(row, []).append(s)
    return {row: evaluate(detector, group, **kwargs) for row, group in sorted(groups.items())}


def worst_cases(
    detector: BasketDetector, samples: Sequence[Sample], k: int = 12, **kwargs: Any
) -> list[tuple[Sample, Detection, str]]:
    """The misses with the most visible basket pixels, then the false positives.

    ``kwargs`` go to the detector (``camera_pitch`` is taken from each label).
    """
    misses: list[tuple[int, Sample, Detection, str]] = []
    for s in samples:
        det = detector.detect(s.rgb, camera_pitch=s.label.pitch, **kwargs)
        if s.label.visible and not matches(det, s.label):
            misses.append((s.label.visible_px, s, det, "miss" if not det.found else "wrong place"))
        elif s.label.visible_px == 0 and det.found:
            misses.append((-1, s, det, "false positive"))
    misses.sort(key=lambda m: -m[0])
    return [(s, d, why) for _, s, d, why in misses[:k]]


def frames_per_second(
    fn: Callable[[], object],
    n: int = 200,
    warmup: int = 5,
    clock: Callable[[], float] = time.perf_counter,
) -> float:
    """Calls of ``fn`` per second of ``clock`` (wall time by default), after a warm-up.

    ``clock=time.thread_time`` counts only the CPU time of the calling thread, which on a
    shared machine is what one core would give (other processes do not inflate it).
    """
    for _ in range(warmup):
        fn()
    t0 = clock()
    for _ in range(n):
        fn()
    return n / max(1e-9, clock() - t0)


def detector_fps(
    detector: BasketDetector,
    images: Sequence[np.ndarray],
    n: int = 300,
    clock: Callable[[], float] = time.perf_counter,
) -> float:
    """Frames per second of the detector alone, cycling through ``images``."""
    i = 0

    def step() -> Detection:
        nonlocal i
        i += 1
        return detector.detect(images[i % len(images)])

    return frames_per_second(step, n, clock=clock)


def format_report(rep: DetectionReport, title: str = "") -> str:
    """A short plain-text table of a report, for scripts and logs."""

    def st(e: ErrorStats, unit: str, scale: float = 1.0) -> str:
        return (
            f"mean {e.mean * scale:.3g}{unit}, median {e.median * scale:.3g}{unit}, "
            f"p95 {e.p95 * scale:.3g}{unit} (n={e.n})"
        )

    lines = [
        title,
        f"frames {rep.n_frames}: positive {rep.n_positive}, negative {rep.n_negative}, "
        f"ignored {rep.n_ignored}, clear {rep.n_clear}",
        f"tp {rep.tp} fp {rep.fp} (on negatives {rep.fp_on_negatives}) fn {rep.fn} tn {rep.tn}",
        f"precision {rep.precision:.3f}  recall {rep.recall:.3f}  recall(clear) "
        f"{rep.recall_clear:.3f}",
        f"bearing error: {st(rep.bearing_deg, ' deg')}, max {rep.bearing_deg.max:.3g} deg, "
        f"{rep.bearing_over_limit} over {BEARING_LIMIT_DEG:g} deg",
        f"distance error (depth): {st(rep.distance_depth_m, ' m')}; relative "
        f"{st(rep.distance_depth_rel, '%', 100.0)}",
        f"distance error (size):  {st(rep.distance_size_m, ' m')}; relative "
        f"{st(rep.distance_size_rel, '%', 100.0)}",
    ]
    return "\n".join(line for line in lines if line)
