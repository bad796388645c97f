"""The basket detector's settings: colour model, shape checks and the basket's geometry."""

from __future__ import annotations

import math

from pydantic import BaseModel, ConfigDict, Field, model_validator

from perception.colour_model import DEFAULT_MODEL


class DetectorConfig(BaseModel):
    """The colour model, the shape checks and the basket's known geometry.

    ``colour_model`` names a bundled table (``basket_colour_v2``) or an ``.npz`` path;
    ``"hsv"`` uses the hand-set box of ``hue_*``, ``sat_*``, ``val_min`` instead (hue in
    OpenCV units, 0-179 = degrees / 2; saturation and value 0-255), with the 3x3 opening
    of large frames that the box needs against speckle.
    """

    model_config = ConfigDict(frozen=True, extra="forbid")

    colour_model: str = Field(
        default=DEFAULT_MODEL, description="bundled table name, .npz path, or 'hsv'"
    )

    hue_min: int = Field(default=158, ge=0, le=179, description="lowest pink hue (316 deg)")
    hue_max: int = Field(default=176, ge=0, le=179, description="highest pink hue (352 deg)")
    sat_min: int = Field(default=95, ge=0, le=255, description="below: greys, whites, highlights")
    sat_max: int = Field(default=212, ge=0, le=255, description="above: saturated reds/magentas")
    val_min: int = Field(default=35, ge=0, le=255, description="below: too dark for a reliable hue")
    min_area_px: int = Field(
        default=4,
        ge=1,
        description="smallest blob (with the parts an occluder cut off it) accepted at "
        "128x128, pixels; scaled with the image's side (small: the sliver of a basket hidden "
        "but for its rim is a few pixels)",
    )
    min_area_floor_px: int = Field(
        default=4,
        ge=1,
        description="never below this, pixels; a blob's largest piece must reach it too "
        "(pieces all smaller are speckle)",
    )
    full_confidence_px: int = Field(
        default=32, ge=1, description="blobs this big (at 128x128, scaled) get full size score"
    )
    min_fill: float = Field(default=0.1, ge=0.0, le=1.0, description="component area / bbox area")
    aspect_range: tuple[float, float] = Field(
        default=(0.05, 20.0),
        description="accepted bbox width/height unless cut by the image border (wide: a rim "
        "seen past an occluder is a thin line)",
    )
    open_min_side: int = Field(
        default=200,
        ge=1,
        description="hsv only: a 3x3 opening on images whose small side is at least this",
    )
    merge_gap: float = Field(
        default=0.06,
        ge=0.0,
        le=0.5,
        description="pink parts this close (share of the image's small side) join the blob",
    )
    merge_min_share: float = Field(
        default=0.05, ge=0.0, le=1.0, description="... if at least this share of its area"
    )
    occluded_solidity: float = Field(
        default=0.85,
        ge=0.0,
        le=1.0,
        description="blob area / convex hull area below this: notched, flagged occluded",
    )
    occluder_depth_m: float = Field(
        default=0.03,
        ge=0.0,
        description="with depth: a surface this much nearer around the blob flags occluded",
    )
    white_balance: tuple[float, float, float] = Field(
        default=(1.0, 1.0, 1.0),
        description="per-channel (R, G, B) gains applied to every frame first: a camera's white "
        "balance correction, measured by ugrl calibrate-basket (the table was fitted on "
        "neutral renders, and a colour cast moves magentas and greys into its pinks)",
    )
    basket_width_m: float = Field(
        default=0.12, gt=0.0, description="outer width (= depth) of the basket"
    )
    basket_height_m: float = Field(default=0.08, gt=0.0, description="outer height of the basket")
    fov_deg: float = Field(default=60.0, gt=0.0, lt=180.0, description="vertical field of view")
    camera_pitch_deg: float = Field(
        default=-20.0,
        ge=-90.0,
        le=90.0,
        description="default neck pitch (negative = down) for sizes",
    )

    @model_validator(mode="after")
    def _check_ranges(self) -> DetectorConfig:
        if self.hue_min > self.hue_max:
            raise ValueError(f"hue_min {self.hue_min} > hue_max {self.hue_max}")
        if self.sat_min > self.sat_max:
            raise ValueError(f"sat_min {self.sat_min} > sat_max {self.sat_max}")
        lo, hi = self.aspect_range
        if not 0.0 < lo <= hi:
            raise ValueError(f"aspect_range must be 0 < low <= high, got {self.aspect_range}")
        if not all(math.isfinite(g) and 0.25 <= g <= 4.0 for g in self.white_balance):
            raise ValueError(f"white_balance gains must be 0.25-4, got {self.white_balance}")
        return self
