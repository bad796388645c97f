"""How the detector's labelled image sets are drawn: the distribution, not the rendering.

The default :class:`DatasetConfig` is the project's original set (one pink, grey room,
near-white light). :func:`hard_config` switches on what a new user's home brings: a random
pink per frame (a range of hue, saturation and value), coloured and textured floors and
walls, coloured lights from dim to washed out with specular highlights, occluders of any
non-pink colour put between the camera and the basket, several basket sizes, and hard
negatives (magentas, salmons, reds, purples with their colour jittered). The colour draws
below keep every non-basket colour out of the pink band. The frames themselves are rendered
in the PyBullet scene by :mod:`envs.basket_frames`.
"""

from __future__ import annotations

import colorsys
from dataclasses import dataclass
from typing import Any

import numpy as np

RGB = tuple[float, float, float]
"""A colour, RGB in ``[0, 1]`` (the scene's convention)."""

#: Hard negatives: the palette colours closest to pink, jittered in HSV when asked to.
HARD_NEGATIVES = ("magenta", "salmon", "red", "dark_red", "purple", "violet", "orange")
#: The pink band (hue degrees) that no floor, wall, occluder or random object may fall in.
PINK_EXCLUSION_DEG = (300.0, 360.0 + 8.0)


@dataclass(frozen=True)
class DatasetConfig:
    """How frames are drawn; the ranges are those of a small robot's head camera."""

    n_images: int = 300
    width: int = 128
    height: int = 128
    fov_deg: float = 60.0
    near: float = 0.02
    far: float = 10.0
    seed: int = 0
    camera_height: tuple[float, float] = (0.25, 0.45)
    pitch_deg: tuple[float, float] = (-35.0, -5.0)
    aim_distance: tuple[float, float] = (0.3, 2.5)
    """Camera-to-basket floor distance of the frames aimed at the basket, metres."""
    aim_prob: float = 0.65
    """Share of frames aimed near the basket (the rest look anywhere)."""
    absent_prob: float = 0.15
    """Share of frames with no basket at all: distractor-only frames."""
    n_distractors: tuple[int, int] = (2, 9)
    near_distractor_prob: float = 0.5
    """Chance that a distractor is put within 0.6 m of the basket, to occlude and confuse."""
    shadow_prob: float = 0.2
    light_color_spread: float = 0.1
    min_visible_px: int = 10
    """A frame is a positive when at least this many basket pixels are visible."""
    pink_hue_deg: tuple[float, float] | None = None
    """Draw the basket's pink per frame in this hue range (with ``pink_sat``, ``pink_val``);
    ``None``: the scene's one pink."""
    pink_sat: tuple[float, float] = (0.35, 0.75)
    pink_val: tuple[float, float] = (0.7, 1.0)
    room_colours: bool = False
    """Random floor and wall colours per frame, some textured (checks, stripes, noise)."""
    texture_prob: float = 0.5
    varied_light: bool = False
    """Draw the light from the wide ranges below instead of :meth:`Light.random`'s."""
    ambient: tuple[float, float] = (0.15, 0.9)
    diffuse: tuple[float, float] = (0.1, 0.8)
    specular: tuple[float, float] = (0.0, 0.8)
    occluder_prob: float = 0.0
    """Chance of one object put between the camera and the basket (of any non-pink colour)."""
    basket_sizes: tuple[tuple[float, float, float], ...] = ()
    """Outer sizes to draw the basket from, one per frame; empty: the scene's one size."""
    negative_jitter: bool = False
    """Jitter the distractors' palette colours (hue +-6 deg, saturation, value) per frame."""
    random_colour_prob: float = 0.0
    """Chance that a distractor gets a random non-pink colour instead of a palette one."""

    def __post_init__(self) -> None:
        for name in ("aim_prob", "absent_prob", "near_distractor_prob", "shadow_prob"):
            if not 0.0 <= getattr(self, name) <= 1.0:
                raise ValueError(f"{name} must be in [0, 1], got {getattr(self, name)}")
        for name in ("texture_prob", "occluder_prob", "random_colour_prob"):
            if not 0.0 <= getattr(self, name) <= 1.0:
                raise ValueError(f"{name} must be in [0, 1], got {getattr(self, name)}")
        if self.n_images < 0 or self.width < 8 or self.height < 8:
            raise ValueError(f"need n_images >= 0 and a frame of at least 8x8, got {self}")
        if self.n_distractors[0] > self.n_distractors[1]:
            raise ValueError(f"n_distractors must be (low, high), got {self.n_distractors}")
        for size in self.basket_sizes:
            if len(size) != 3 or min(size) <= 0.02:
                raise ValueError(f"a basket size is (width, depth, height) > 0.02 m, got {size}")


#: Basket sizes of the hard set: small, the project's own, large (width, depth, height).
HARD_BASKET_SIZES: tuple[tuple[float, float, float], ...] = (
    (0.08, 0.08, 0.055),
    (0.12, 0.12, 0.08),
    (0.18, 0.18, 0.11),
)


def hard_config(
    n_images: int = 300, width: int = 128, height: int = 128, seed: int = 0, **overrides: Any
) -> DatasetConfig:
    """The randomised set: other pinks, rooms, lights, occluders, sizes and hard negatives."""
    settings: dict[str, Any] = {
        "n_images": n_images,
        "width": width,
        "height": height,
        "seed": seed,
        "camera_height": (0.2, 0.6),
        "pitch_deg": (-45.0, -5.0),
        "pink_hue_deg": (318.0, 342.0),
        "room_colours": True,
        "varied_light": True,
        "light_color_spread": 0.15,
        "shadow_prob": 0.2,
        "occluder_prob": 0.35,
        "basket_sizes": HARD_BASKET_SIZES,
        "negative_jitter": True,
        "random_colour_prob": 0.3,
    }
    settings.update(overrides)
    return DatasetConfig(**settings)


def hsv_to_rgb(hue_deg: float, sat: float, val: float) -> RGB:
    """RGB in ``[0, 1]`` of a hue in degrees and a saturation and value in ``[0, 1]``."""
    r, g, b = colorsys.hsv_to_rgb((hue_deg % 360.0) / 360.0, sat, val)
    return (float(r), float(g), float(b))


def non_pink_rgb(
    rng: np.random.Generator, sat: tuple[float, float], val: tuple[float, float]
) -> RGB:
    """A random colour outside the pink band (greys of any hue are allowed)."""
    while True:
        h = float(rng.uniform(0.0, 360.0))
        s = float(rng.uniform(*sat))
        lo, hi = PINK_EXCLUSION_DEG
        if s > 0.15 and (lo <= h <= hi or h <= hi - 360.0):
            continue
        return hsv_to_rgb(h, s, float(rng.uniform(*val)))


def jitter_rgb(rng: np.random.Generator, rgb: RGB) -> RGB:
    """A palette colour moved a little in hue, saturation and value (never towards pink)."""
    h, s, v = colorsys.rgb_to_hsv(*rgb)
    dh = float(rng.uniform(-6.0, 6.0))
    hue = h * 360.0 + dh
    lo, _ = PINK_EXCLUSION_DEG
    if h * 360.0 < lo <= hue:  # a purple or magenta may not cross into the pink band
        hue = lo - 1.0
    s2 = float(np.clip(s + rng.uniform(-0.06, 0.06), 0.0, 1.0))
    return hsv_to_rgb(hue, s2, float(np.clip(v * rng.uniform(0.75, 1.0), 0.0, 1.0)))
