"""A labelled image set of the pink basket on disk: its labels, written and read back.

Layout: ``rgb/000000.png`` (RGB), ``depth/000000.png`` (uint16 millimetres),
``labels.jsonl`` (one :class:`BasketLabel` a line) and ``config.json``. Every file is written
to a temporary name and renamed, so a crash never leaves a half-written file behind. The
frames come from :mod:`envs.basket_frames` (rendered in the PyBullet scene); this module
knows nothing of the scene, so the detector's evaluation reads a set without PyBullet.
"""

from __future__ import annotations

import json
import os
from collections.abc import Iterable, Iterator
from dataclasses import asdict, dataclass, field
from pathlib import Path
from typing import Any

import cv2
import numpy as np


@dataclass
class BasketLabel:
    """Ground truth of one frame (for evaluation only; the detector never sees it).

    ``bearing`` is the horizontal angle of the basket's centre in the camera frame,
    positive to the left (the detector's convention); ``distance`` is the range from the
    camera to the centre of the basket's bounding box, metres.
    """

    index: int
    rgb_file: str
    depth_file: str
    width: int
    height: int
    fov_deg: float
    eye: list[float]
    yaw: float
    pitch: float
    basket_present: bool
    basket_position: list[float] | None
    basket_yaw: float | None
    in_frustum: bool
    visible_px: int
    unoccluded_px: int
    visible_fraction: float
    visible: bool
    bearing: float | None
    distance: float | None
    bbox: list[int] | None
    light: dict[str, Any] = field(default_factory=dict)
    distractors: list[dict[str, Any]] = field(default_factory=list)
    basket_size: list[float] | None = None
    """Outer width, depth and height of this frame's basket (``None`` in older sets)."""
    basket_rgb: list[float] | None = None
    """This frame's basket colour, RGB in [0, 1] (``None`` in older sets)."""
    occluder: bool = False
    """An object was put between the camera and the basket."""
    room: dict[str, Any] = field(default_factory=dict)

    @property
    def unoccluded_fraction(self) -> float:
        """Share of the basket's in-frame pixels that no object hides (= ``visible_fraction``)."""
        return self.visible_fraction

    @staticmethod
    def from_dict(d: dict[str, Any]) -> BasketLabel:
        return BasketLabel(**d)


@dataclass
class Sample:
    """One frame read back from disk."""

    rgb: np.ndarray
    depth: np.ndarray
    label: BasketLabel


def _atomic_write_bytes(path: Path, data: bytes) -> None:
    tmp = path.with_name(f".{path.name}.tmp")
    tmp.write_bytes(data)
    os.replace(tmp, path)


def write_png(path: Path, img: np.ndarray) -> None:
    """``img`` (BGR, grey or uint16) as a PNG at ``path``, written atomically."""
    ok, buf = cv2.imencode(".png", img)
    if not ok:
        raise OSError(f"could not encode {path}")
    _atomic_write_bytes(path, buf.tobytes())


def write_image_set(
    out_dir: str | os.PathLike[str],
    frames: Iterable[tuple[np.ndarray, np.ndarray, BasketLabel]],
    config: dict[str, Any],
) -> list[BasketLabel]:
    """Write ``(rgb, depth, label)`` frames and the ``config`` they were drawn with into
    ``out_dir``; returns the labels."""
    out = Path(out_dir)
    (out / "rgb").mkdir(parents=True, exist_ok=True)
    (out / "depth").mkdir(parents=True, exist_ok=True)
    labels: list[BasketLabel] = []
    for rgb, depth, label in frames:
        write_png(out / label.rgb_file, cv2.cvtColor(rgb, cv2.COLOR_RGB2BGR))
        mm = np.clip(np.round(depth * 1000.0), 0, 65535).astype(np.uint16)
        write_png(out / label.depth_file, mm)
        labels.append(label)
    lines = "".join(json.dumps(asdict(lab), allow_nan=False) + "\n" for lab in labels)
    _atomic_write_bytes(out / "labels.jsonl", lines.encode())
    _atomic_write_bytes(out / "config.json", json.dumps(config, indent=2, allow_nan=False).encode())
    return labels


def load_labels(data_dir: str | os.PathLike[str]) -> list[BasketLabel]:
    """The labels of a dataset directory, in index order."""
    path = Path(data_dir) / "labels.jsonl"
    with path.open() as fh:
        return [BasketLabel.from_dict(json.loads(line)) for line in fh if line.strip()]


def load_samples(data_dir: str | os.PathLike[str]) -> Iterator[Sample]:
    """Read the frames of a dataset back: RGB uint8 and depth in metres (float32)."""
    root = Path(data_dir)
    for label in load_labels(root):
        bgr = cv2.imread(str(root / label.rgb_file), cv2.IMREAD_COLOR)
        mm = cv2.imread(str(root / label.depth_file), cv2.IMREAD_UNCHANGED)
        if bgr is None or mm is None:
            raise FileNotFoundError(f"missing image of frame {label.index} in {root}")
        yield Sample(cv2.cvtColor(bgr, cv2.COLOR_BGR2RGB), mm.astype(np.float32) / 1000.0, label)
