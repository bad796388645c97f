"""Measure the basket's real size from one photograph, so that distance needs no depth.

Without depth the detector's range comes from the basket's apparent size, so it is only as
good as the size it assumes: a basket 1.5 times the default reads 1.5 times nearer. This
module inverts the detector's own size model (:func:`perception.camera_geometry.size_depth`): in a
frame where the basket stands at a known range (measured with a tape, or read from a depth
frame) and is seen square-on, its apparent width gives its width and its apparent area,
less the part of the top face that the downward view adds, gives its height.

The same photograph sets the camera's white balance (:func:`estimate_white_balance`): the
colour table was fitted on neutral renders, and a camera whose channels are off by 10-15 %
tints a grey room pink and turns magenta boxes into basket colours.

``ugrl calibrate-basket IMAGE --distance M`` runs both and prints the config lines to use.
"""

from __future__ import annotations

import argparse
import math
from dataclasses import dataclass
from pathlib import Path

import cv2
import numpy as np

from perception.basket import BasketDetector
from perception.camera_geometry import elevation, size_from_depth
from perception.detector_config import DetectorConfig
from perception.glare import CLIP_LEVEL


@dataclass(frozen=True)
class BasketSize:
    """A calibrated basket: outer width (= depth, square footprint) and height, metres."""

    width_m: float
    height_m: float
    distance_m: float
    """The range the size was measured at (given, or from depth)."""

    def detector_config(self, base: DetectorConfig | None = None) -> DetectorConfig:
        """``base`` (default: the default config) with this basket's size."""
        return (base or DetectorConfig()).model_copy(
            update={"basket_width_m": self.width_m, "basket_height_m": self.height_m}
        )


#: Saturation (1 - min / max channel) under which a pixel counts as a neutral surface: a grey
#: wall seen through gains off by 15 % reaches about 0.26; the basket's pinks start near 0.3.
NEUTRAL_SATURATION = 0.3


def estimate_white_balance(
    rgb: np.ndarray, *, rounds: int = 3, min_share: float = 0.05
) -> tuple[float, float, float]:
    """Per-channel ``(R, G, B)`` gains that make the frame's neutral surfaces grey.

    Grey world over the pixels that are nearly grey already (walls, floor, a grey card;
    clipped and very dark pixels left out), repeated a few ``rounds`` with the neutral test
    tightened on the corrected colours, so the basket and other coloured things do not
    count. The gains keep the neutral pixels' mean brightness (their mean is 1).

    :raises ValueError: fewer than ``min_share`` of the pixels look neutral (the photo needs
        a grey or white surface in view).
    """
    if rgb.ndim != 3 or rgb.shape[2] != 3 or rgb.dtype != np.uint8:
        raise ValueError(f"expected an HxWx3 uint8 RGB image, got {rgb.shape} {rgb.dtype}")
    pixels = rgb.reshape(-1, 3).astype(np.float64)
    brightest = pixels.max(axis=1)
    usable = (brightest < CLIP_LEVEL) & (brightest > 25)
    gains = np.ones(3)
    for r in range(max(1, rounds)):
        seen = pixels * gains
        saturation = 1.0 - seen.min(axis=1) / np.maximum(seen.max(axis=1), 1e-9)
        neutral = usable & (saturation < NEUTRAL_SATURATION / (1 + r))
        if neutral.mean() < min_share:
            raise ValueError(
                f"only {neutral.mean():.1%} of the image looks grey or white: the white balance "
                "needs a neutral surface (a wall, a grey card) in view"
            )
        means = pixels[neutral].mean(axis=0)
        gains = means.mean() / means
    return (float(gains[0]), float(gains[1]), float(gains[2]))


def calibrate_size(
    rgb: np.ndarray,
    distance_m: float | None = None,
    *,
    depth: np.ndarray | None = None,
    camera_pitch: float | None = None,
    yaw: float = 0.0,
    config: DetectorConfig | None = None,
) -> BasketSize:
    """The basket's size from one frame at a known range (``distance_m``, or ``depth``).

    :param distance_m: range from the camera to the basket's centre, metres.
    :param depth: metric z-depth frame; used (through the detector) when no distance is given.
    :param camera_pitch: the camera's pitch, radians (default: the config's).
    :param yaw: the basket's yaw relative to the line of sight (0: square-on); a turned
        basket looks wider by ``|cos yaw| + |sin yaw|``.
    :raises ValueError: no basket in the frame, no range, or the basket is cut by the border
        or looks occluded (its apparent size would not be its size).
    """
    if distance_m is None and depth is None:
        raise ValueError("give the basket's distance (metres) or a depth frame")
    if distance_m is not None and not 0.05 < distance_m < 20.0:
        raise ValueError(f"distance must be between 0.05 and 20 m, got {distance_m}")
    c = config or DetectorConfig()
    det = BasketDetector(c).detect(rgb, depth if distance_m is None else None)
    if not det.found or det.bbox is None or det.centroid is None:
        raise ValueError("no basket found in the image")
    if det.touches_border or det.occluded:
        why = "cut by the image border" if det.touches_border else "partly hidden"
        raise ValueError(f"the basket is {why}: its apparent size is not its size")
    rng = distance_m if distance_m is not None else det.distance
    assert rng is not None
    h_img, w_img = rgb.shape[:2]
    f = (h_img / 2.0) / math.tan(math.radians(c.fov_deg) / 2.0)
    du = (det.centroid[0] - w_img / 2.0) / f
    dv = (det.centroid[1] - h_img / 2.0) / f
    z = rng / math.sqrt(1.0 + du * du + dv * dv)
    pitch = math.radians(c.camera_pitch_deg) if camera_pitch is None else camera_pitch
    e = elevation(pitch, dv)
    k = abs(math.cos(yaw)) + abs(math.sin(yaw))
    width, height = size_from_depth(det.bbox[2], det.area, e, z, f, k)
    if height <= 0.0:
        raise ValueError(
            f"the basket's apparent area ({det.area} px) is less than its top face alone "
            "would give: check the camera pitch"
        )
    return BasketSize(float(width), float(height), float(rng))


def _read_rgb(path: Path) -> np.ndarray:
    bgr = cv2.imread(str(path), cv2.IMREAD_COLOR)
    if bgr is None:
        raise OSError(f"cannot read image {path}")
    return cv2.cvtColor(bgr, cv2.COLOR_BGR2RGB)


def _read_depth(path: Path) -> np.ndarray:
    mm = cv2.imread(str(path), cv2.IMREAD_UNCHANGED)
    if mm is None or mm.ndim != 2:
        raise OSError(f"cannot read a single-channel depth image (millimetres) from {path}")
    return mm.astype(np.float32) / 1000.0


def calibrate_command(args: argparse.Namespace) -> int:
    """``ugrl calibrate-basket``: print the basket's size and the config lines to use."""
    image = Path(args.image)
    depth = _read_depth(Path(args.depth)) if args.depth else None
    if args.distance is None and depth is None:
        raise ValueError("give --distance M (camera to basket centre) or --depth DEPTH.png")
    rgb = _read_rgb(image)
    try:
        balance: tuple[float, float, float] | None = estimate_white_balance(rgb)
    except ValueError as err:
        print(f"white balance not measured: {err}")
        balance = None
    config = DetectorConfig(fov_deg=args.fov, white_balance=balance or (1.0, 1.0, 1.0))
    size = calibrate_size(
        rgb,
        args.distance,
        depth=depth,
        camera_pitch=math.radians(args.pitch),
        yaw=math.radians(args.yaw),
        config=config,
    )
    print(
        f"basket in {image}: width {size.width_m:.3f} m, height {size.height_m:.3f} m "
        f"(at {size.distance_m:.2f} m)"
    )
    print("retrieval config:")
    print(f"  basket_size: [{size.width_m:.3f}, {size.width_m:.3f}, {size.height_m:.3f}]")
    if balance is not None:
        print(f"  camera_white_balance: [{balance[0]:.3f}, {balance[1]:.3f}, {balance[2]:.3f}]")
    return 0
