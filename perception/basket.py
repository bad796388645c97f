"""Detector of the pink basket of medicine in camera images (the pickup step's eyes).

The retrieval task (paper section 4.3) searches for the basket with the head camera, then
aligns the neck angle and the distance before lifting it. This module turns one RGB frame
(and, when the camera has it, a depth frame) into *found or not, bearing, distance*.
It is plain OpenCV on arrays: it imports no simulator and never reads ground truth, so the
same code runs on rendered frames, on recorded ones and in unit tests on synthetic images.

Method: every pixel goes through a colour model fitted to rendered frames
(:mod:`perception.colour_model`, a versioned look-up table shipped in
``perception/models/``), which keeps light pinks under glare and dark ones in dim light
that a hand-set HSV box loses (the box is still there, ``colour_model="hsv"``, for
comparison). Then a 3x3 closing, the largest connected component together with the parts
of the basket an occluder has cut off it (components within a few pixels), and a shape
check (area of all the parts scaled to the image, fill ratio, aspect) that rejects specks
and odd shapes. A face of the basket that glare has clipped, which no colour table can
keep, joins the blob when it is the blob's own paint made brighter.

Geometry: the bearing is that of the basket's centre seen from above (each pixel weighted
by the floor area it covers, which undoes the perspective that makes the near part look
bigger, and the centre taken a little below the rim), or of the visible part's centroid
when the blob touches the
image border or looks occluded (it came in several parts, its outline is notched, or,
with depth, something nearer borders it) the detection says so (``touches_border``,
``occluded``) and its confidence drops, because the centroid and the apparent size are
then the visible part's, not the basket's. Without depth, the distance comes from the
apparent size and the basket's real size (``basket_width_m``, ``basket_height_m``),
which ``ugrl calibrate-basket`` measures from one photograph at a known distance; with
depth, the centre's position (``position``) and range come from the blob's 3-D points and
that size.
"""

from __future__ import annotations

import math
from dataclasses import dataclass
from functools import cached_property

import cv2
import numpy as np
from numba import njit
from pydantic import BaseModel, ConfigDict, Field, model_validator

from perception.colour_model import DEFAULT_MODEL, ColourModel, load_colour_model

#: Image area at which ``min_area_px`` applies as given (the head camera's 128x128).
REFERENCE_AREA_PX = 128 * 128
#: Share of the blob's depth points ignored at each end of an extent (mask-edge pixels
#: that see the floor or the wall behind the basket).
DEPTH_TRIM_PERCENT = 2.0
#: A forward extent of the depth points under this share of the basket's width means the
#: far rim is out of sight (a shallow view): the lateral extent gives the footprint.
FAR_RIM_SHARE = 0.9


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


@dataclass(frozen=True)
class Detection:
    """What the detector saw in one frame.

    :param found: a basket-like pink component passed every check.
    :param bbox: ``(x, y, w, h)`` in pixels (x = column of the left edge, y = top row).
    :param centroid: ``(x, y)`` of the component's centroid in continuous pixel coordinates.
    :param bearing: horizontal angle from the optical axis to the basket's centre, radians
        (the plan centre of a whole blob, else the visible part's centroid),
        **positive when the basket is to the left** (counter-clockwise, the sense of yaw),
        so turning the neck by ``+bearing`` centres it. 0 when not found.
    :param distance: range from the camera to the basket's centre, metres (``|position|``
        when depth is given, else from the apparent size); ``None`` if not found.
    :param confidence: 0 when not found; grows with size and compactness, lower when the
        image border cuts the blob or something seems to hide part of it.
    :param touches_border: the blob reaches the image border (the basket may be cut).
    :param occluded: the blob looks partly hidden (several parts, a notched outline, or a
        nearer surface beside it): bearing and size are the visible part's.
    """

    found: bool
    bbox: tuple[int, int, int, int] | None = None
    centroid: tuple[float, float] | None = None
    bearing: float = 0.0
    distance: float | None = None
    confidence: float = 0.0
    touches_border: bool = False
    occluded: bool = False
    area: int = 0
    """Pixels of the blob (all its parts)."""
    position: tuple[float, float, float] | None = None
    """With depth: the basket's centre in the camera frame, metres (x right, y down, z along
    the optical axis); ``None`` without depth."""


NOT_FOUND = Detection(found=False)


class BasketDetector:
    """Finds the pink basket in ``HxWx3`` uint8 RGB frames (optionally with metric depth)."""

    def __init__(
        self, config: DetectorConfig | None = None, colour_model: ColourModel | None = None
    ) -> None:
        """``colour_model`` overrides the config's table (the fitting script tries its own)."""
        self.config = config or DetectorConfig()
        c = self.config
        self._lower = np.array([c.hue_min, c.sat_min, c.val_min], dtype=np.uint8)
        self._upper = np.array([c.hue_max, c.sat_max, 255], dtype=np.uint8)
        self._kernel = np.ones((3, 3), dtype=np.uint8)
        self._balance = white_balance_table(c.white_balance)
        self._table: ColourModel | None = colour_model
        if colour_model is None and c.colour_model != "hsv":
            self._table = load_colour_model(c.colour_model)

    @cached_property
    def colour_model_name(self) -> str:
        """What classifies the pixels: the table's name and version, or ``hsv``."""
        if self._table is None:
            return "hsv"
        return f"{self._table.name} v{self._table.metadata.get('version', '?')}"

    def mask(self, rgb: np.ndarray) -> np.ndarray:
        """The cleaned ``uint8`` (0/255) mask of pink pixels, before component selection."""
        out = np.zeros(rgb.shape[:2], dtype=np.uint8)
        found = self._pink_window(rgb)
        if found is not None:
            m, x0, y0 = found
            out[y0 : y0 + m.shape[0], x0 : x0 + m.shape[1]] = m
        return out

    def _pink_window(self, rgb: np.ndarray) -> tuple[np.ndarray, int, int] | None:
        """The cleaned pink mask of the window that holds every candidate pixel, and the
        window's top-left corner; ``None`` when no pixel is even a candidate.

        Candidates are the pixels inside the colour table's bounding HSV box (one fast
        ``inRange``); the table and the clean-up then run on their bounding window only,
        which in most frames is a small part of the image (and in basket-free frames is
        usually empty). The window has a margin of 2 pixels, so the 3x3 closing sees what
        it would see in the whole frame, and one of zeros beyond the frame's edge.
        """
        if rgb.ndim != 3 or rgb.shape[2] != 3 or rgb.dtype != np.uint8:
            raise ValueError(f"expected an HxWx3 uint8 RGB image, got {rgb.shape} {rgb.dtype}")
        if self._balance is not None:
            rgb = cv2.LUT(rgb, self._balance)
        hsv = cv2.cvtColor(rgb, cv2.COLOR_RGB2HSV)
        if self._table is not None:
            cand = cv2.inRange(hsv, self._table.lower, self._table.upper)
        else:
            cand = cv2.inRange(hsv, self._lower, self._upper)
            if min(rgb.shape[:2]) >= self.config.open_min_side:
                cand = cv2.morphologyEx(cand, cv2.MORPH_OPEN, self._kernel)
        if not cv2.countNonZero(cand):
            return None
        x, y, w, h = cv2.boundingRect(cand)
        x0, y0 = max(0, x - 2), max(0, y - 2)
        x1, y1 = min(rgb.shape[1], x + w + 2), min(rgb.shape[0], y + h + 2)
        if self._table is not None:
            m = self._table.mask_hsv(hsv[y0:y1, x0:x1])
        else:
            m = cand[y0:y1, x0:x1]
        # beyond the frame nothing is pink: OpenCV's erosion would count it as set, which
        # pulls a blob 1 px short of the image edge onto it (then cut by the border)
        padded = cv2.copyMakeBorder(m, 1, 1, 1, 1, cv2.BORDER_CONSTANT, value=0)
        return cv2.morphologyEx(padded, cv2.MORPH_CLOSE, self._kernel)[1:-1, 1:-1], x0, y0

    def min_area(self, height: int, width: int) -> int:
        """Smallest blob, its parts counted, accepted in a frame of this size:
        ``min_area_px`` at 128x128, scaled with the image's side (not its area, so a small
        far basket still counts)."""
        c = self.config
        return max(c.min_area_floor_px, round(c.min_area_px * self._scale(height, width)))

    @staticmethod
    def _scale(height: int, width: int) -> float:
        """The image's side relative to the 128x128 the pixel counts are given at."""
        return math.sqrt(height * width / REFERENCE_AREA_PX)

    def detect(
        self,
        rgb: np.ndarray,
        depth: np.ndarray | None = None,
        *,
        camera_pitch: float | None = None,
    ) -> Detection:
        """Detect the basket in one frame.

        :param rgb: ``HxWx3`` uint8, RGB channel order.
        :param depth: optional ``HxW`` metric z-depth (metres along the optical axis).
        :param camera_pitch: the camera's own pitch in radians (the robot's neck angle,
            negative looking down), used only by the size-based distance; defaults to
            ``config.camera_pitch_deg``.
        """
        c = self.config
        h_img, w_img = rgb.shape[:2]
        found = self._pink_window(rgb)
        if found is None:
            return NOT_FOUND
        m, ox, oy = found
        n, labels, stats, cents = cv2.connectedComponentsWithStats(m, connectivity=8)
        if n <= 1:
            return NOT_FOUND
        stats[:, 0] += ox  # window -> image coordinates
        stats[:, 1] += oy
        cents += (ox, oy)
        areas = stats[1:, cv2.CC_STAT_AREA]
        k = 1 + int(np.argmax(areas))
        if int(areas[k - 1]) < c.min_area_floor_px:  # speckle: no piece of any size
            return NOT_FOUND
        members = self._parts(stats, k, min(h_img, w_img))
        part = stats[members]
        area = int(part[:, 4].sum())
        # the blob with its parts: a rim that aliasing breaks into pieces is one object
        if area < self.min_area(h_img, w_img):
            return NOT_FOUND
        x = int(part[:, 0].min())
        y = int(part[:, 1].min())
        w = int((part[:, 0] + part[:, 2]).max()) - x
        h = int((part[:, 1] + part[:, 3]).max()) - y
        fill = area / float(w * h)
        border = x <= 0 or y <= 0 or x + w >= w_img or y + h >= h_img
        aspect = w / float(h)
        lo, hi = c.aspect_range
        if fill < c.min_fill or (not border and not lo <= aspect <= hi):
            return NOT_FOUND
        weights = part[:, 4].astype(np.float64)
        cx, cy = (weights @ cents[members]) / weights.sum()

        # the blob's own pixels, in a window around it (cheaper than the whole frame)
        # (the candidate window already lies inside the image: clip to it)
        x0, y0 = max(ox, x - 2), max(oy, y - 2)
        x1, y1 = min(ox + m.shape[1], x + w + 2), min(oy + m.shape[0], y + h + 2)
        lab = labels[y0 - oy : y1 - oy, x0 - ox : x1 - ox]
        window = lab == members[0] if len(members) == 1 else np.isin(lab, members)
        grown = self._with_clipped_face(rgb, (m, ox, oy), window, x0, y0)
        if grown is not None:  # a glare-clipped face of the basket joins the blob
            window, x0, y0 = grown
            rows, cols = np.nonzero(window)
            x, y = x0 + int(cols.min()), y0 + int(rows.min())
            w, h = x0 + int(cols.max()) + 1 - x, y0 + int(rows.max()) + 1 - y
            area = len(rows)
            fill = area / float(w * h)  # (border stays False: the growth stops at the edge)
            cx, cy = x0 + float(cols.mean()), y0 + float(rows.mean())
            y1, x1 = y0 + window.shape[0], x0 + window.shape[1]
        # a grown blob is one solid outline (its parts joined by the basket's own clipped
        # face): not cut; else several parts or a notched outline say occluded
        occluded = grown is None and (
            len(members) > 1 or self._solidity(window) < c.occluded_solidity
        )

        f = (h_img / 2.0) / math.tan(math.radians(c.fov_deg) / 2.0)
        u, v = float(cx) + 0.5, float(cy) + 0.5
        du, dv = (u - w_img / 2.0) / f, (v - h_img / 2.0) / f
        pitch = math.radians(c.camera_pitch_deg) if camera_pitch is None else camera_pitch
        ray = math.sqrt(1.0 + du * du + dv * dv)

        distance: float | None = None
        position: tuple[float, float, float] | None = None
        rows, cols = np.nonzero(window)  # the blob's pixels, in the window
        if depth is not None:
            zwin = depth[y0:y1, x0:x1]
            zs = zwin[rows, cols]
            ok = np.isfinite(zs) & (zs > 0)
            if ok.any():
                zs = zs[ok]
                xs = (cols[ok] + x0 + 0.5 - w_img / 2.0) / f * zs
                ys = (rows[ok] + y0 + 0.5 - h_img / 2.0) / f * zs
                position = self._depth_centre(xs, ys, zs, pitch)
                distance = math.sqrt(sum(q * q for q in position))
                occluded = occluded or self._nearer_beside(zwin, window, float(np.median(zs)))
        if distance is None:
            distance = self._size_distance(w, area, dv, pitch, f) * ray
        # the whole basket in view: its centre seen from above, else the visible part's
        du_centre = (
            None
            if border or occluded
            else _plan_centre_du(
                rows, cols, x0, y0, f, pitch, w_img, h_img, distance, c.basket_height_m
            )
        )
        bearing = math.atan2(-(du if du_centre is None else du_centre), 1.0)

        size_score = min(1.0, area / (c.full_confidence_px * self._scale(h_img, w_img)))
        fill_score = min(1.0, max(0.0, (fill - c.min_fill) / 0.4))
        confidence = (
            size_score
            * (0.5 + 0.5 * fill_score)
            * (0.7 if border else 1.0)
            * (0.6 if occluded else 1.0)
        )
        return Detection(
            found=True,
            bbox=(x, y, w, h),
            centroid=(u, v),
            bearing=bearing,
            distance=distance,
            confidence=float(min(1.0, max(0.0, confidence))),
            touches_border=border,
            occluded=occluded,
            area=area,
            position=position,
        )

    def _with_clipped_face(
        self,
        rgb: np.ndarray,
        pink: tuple[np.ndarray, int, int],
        window: np.ndarray,
        x0: int,
        y0: int,
    ) -> tuple[np.ndarray, int, int] | None:
        """The blob joined by the glare-clipped pixels next to it that are its own colour
        made brighter (:func:`fits_brightened_paint`; the pink parts they lead to join too),
        as a mask and its window's corner; ``None`` when there are none, or when the grown
        outline is not solid (:meth:`_solidity` under ``occluded_solidity``: not one box).
        ``pink``: the cleaned pink mask and its window's corner. ``rgb`` is the frame as the
        camera gave it, before any white balance: clipping is the sensor's.

        Under strong light a face of the basket clips one or two channels, and the clipped
        colour (hue about 300-310 deg at full value) is also what lit magenta and violet
        boxes show, so no colour table can keep it; the paint beside it can tell them apart.
        """
        mask, px, py = pink
        reach = round(FACE_REACH * max(window.shape))
        grown, left, top = _grow_into_clipped(rgb, window, x0, y0, mask, px, py, reach)
        if grown is None:
            return None
        grown = self._without_small_parts(grown)
        if self._solidity(grown) < self.config.occluded_solidity:
            return None
        return grown, left, top

    def _without_small_parts(self, grown: np.ndarray) -> np.ndarray:
        """The grown blob without the parts under ``merge_min_share`` of its largest: a
        speck that joined the small unlit blob is judged again against the whole basket,
        as :meth:`_parts` would have judged it. Pieces 1 px apart are one (the growth's
        first step skips a mixed pixel)."""
        bridged = cv2.dilate(grown.astype(np.uint8), self._kernel)
        n, labels = cv2.connectedComponents(bridged, connectivity=8)
        if n <= 2:
            return grown
        inside = np.bincount(labels[grown], minlength=n)[1:]  # grown pixels per part
        keep = 1 + np.flatnonzero(inside >= self.config.merge_min_share * inside.max())
        return grown & np.isin(labels, keep)

    def _parts(self, stats: np.ndarray, k: int, side: int) -> np.ndarray:
        """Labels of the largest blob ``k`` and of the pink parts an occluder cut off it."""
        if len(stats) == 2:
            return np.array([k])
        c = self.config
        gap = max(1, round(c.merge_gap * side))
        x, y, w, h, area = (int(v) for v in stats[k])
        sx, sy = stats[1:, 0], stats[1:, 1]
        ex, ey = sx + stats[1:, 2], sy + stats[1:, 3]
        dx = np.maximum(0, np.maximum(sx - (x + w), x - ex))
        dy = np.maximum(0, np.maximum(sy - (y + h), y - ey))
        near = (dx <= gap) & (dy <= gap) & (stats[1:, 4] >= c.merge_min_share * area)
        near[k - 1] = True
        return 1 + np.flatnonzero(near)

    @staticmethod
    def _solidity(window: np.ndarray) -> float:
        """Blob area over its convex hull's: about 1 for a whole box, lower when notched."""
        pts = cv2.findNonZero(window.astype(np.uint8))
        if pts is None or len(pts) < 3:
            return 1.0
        hull = cv2.convexHull(pts)
        # the hull of pixel centres misses half a pixel all round: add half its perimeter
        hull_area = cv2.contourArea(hull) + 0.5 * cv2.arcLength(hull, True)
        return min(1.0, float(window.sum()) / max(1.0, hull_area + 1.0))

    def _depth_centre(
        self, xs: np.ndarray, ys: np.ndarray, zs: np.ndarray, pitch: float
    ) -> tuple[float, float, float]:
        """The basket's centre (camera frame) from its visible points (camera frame).

        The visible surfaces (near sides, rim, inner walls and floor) are not the centre,
        and which of them the camera sees changes with range and pitch, so no fixed offset
        to their median range fits every view (it put the centre up to 5 cm too far in a
        close, steep view). In the level frame (forward, right, up) the box's footprint is
        a square whose extent along both horizontal axes is ``D (|cos a| + |sin a|)`` for
        its yaw ``a``: the centre lies half that beyond the nearest point (the lateral
        extent stands in when the far rim is hidden, at most ``D sqrt 2`` counts) and
        mid-way across; its height is half the basket's height below the rim.
        """
        c = self.config
        cp, sp = math.cos(pitch), math.sin(pitch)
        fwd = zs * cp + ys * sp
        up = zs * sp - ys * cp
        trim = (DEPTH_TRIM_PERCENT, 100.0 - DEPTH_TRIM_PERCENT)
        f_lo, f_hi = np.percentile(fwd, trim)
        r_lo, r_hi = np.percentile(xs, trim)
        top = float(np.percentile(up, trim[1]))
        extent = f_hi - f_lo
        if extent < FAR_RIM_SHARE * c.basket_width_m:  # far rim out of sight
            extent = max(extent, r_hi - r_lo)
        extent = min(extent, math.sqrt(2.0) * c.basket_width_m)
        f_c = float(f_lo) + 0.5 * extent
        u_c = top - 0.5 * c.basket_height_m
        return 0.5 * float(r_lo + r_hi), f_c * sp - u_c * cp, f_c * cp + u_c * sp

    def _nearer_beside(self, zwin: np.ndarray, window: np.ndarray, z_blob: float) -> bool:
        """Whether a surface nearer than the blob borders it (an occluder in front)."""
        ring = cv2.dilate(window.astype(np.uint8), self._kernel, iterations=2).astype(bool)
        ring &= ~window
        zr = zwin[ring]
        if not zr.size:
            return False
        near = zr < z_blob - self.config.occluder_depth_m - 0.5 * self.config.basket_width_m
        return float(near.mean()) > 0.15

    def _size_distance(self, w_px: int, area_px: int, dv: float, pitch: float, f: float) -> float:
        """Z-depth of the basket's centre from its apparent width and area (pinhole model)."""
        c = self.config
        e = elevation(pitch, dv)
        return f * size_depth(w_px, area_px, e, c.basket_width_m, c.basket_height_m)


#: How far below the plan view's plane the basket's centre lies, in half its height: the
#: plane is exact for the rim, the sides and the floor inside lie lower. Fitted on
#: validation frames (seeds 2600, 1500): the plane itself (0) left clear baskets 45 px
#: and wider 0.18-0.29 deg too far out, the centre (1) 0.27-0.31 too far in.
CENTRE_BELOW_PLANE = 0.4
#: A plan-view centre needs every blob pixel at least this far below the horizon (in the
#: normalised image coordinate); nearer the horizon the floor-plane weights blow up.
MIN_BELOW_HORIZON = 0.02


def _plan_centre_du(
    rows: np.ndarray,
    cols: np.ndarray,
    x0: int,
    y0: int,
    f: float,
    pitch: float,
    width: int,
    height: int,
    distance: float,
    basket_height: float,
) -> float | None:
    """The image column (normalised, ``du``) of the basket's centre seen from above.

    Perspective makes the near part of a box look bigger, so the silhouette's centroid
    leans towards it (up to 2.6 deg for a large basket close by). Each pixel is mapped to
    a horizontal plane below the camera and weighted by the plane area it covers
    (``t^3``, with ``t`` the ray's length to the plane per unit of height); the
    area-weighted centre is projected back from a little below that plane. The plane is
    exact for the top face, but the basket's centre lies lower (:data:`CENTRE_BELOW_PLANE`),
    and in a pitched camera a lower point of the same plan position is nearer the image's
    middle column; the plane's drop below the camera, which scales that, follows from
    ``distance`` (range to the centre, metres) and ``basket_height`` (metres).
    ``None`` when a pixel is too near the horizon for the plane to be meaningful.
    ``rows``/``cols``: the blob's pixels in the window at ``(x0, y0)``.
    """
    du = (cols + (x0 + 0.5 - width / 2.0)) / f
    dv = (rows + (y0 + 0.5 - height / 2.0)) / f
    cp, sp = math.cos(pitch), math.sin(pitch)
    below = dv * cp - sp  # minus the ray's vertical component, per unit forward
    if below.size == 0 or float(below.min()) < MIN_BELOW_HORIZON:
        return None
    t = 1.0 / below
    w = t**3
    total = float(w.sum())
    fwd = float(w @ (t * (cp + dv * sp))) / total  # the plane's centre, per unit drop
    right = float(w @ (t * du)) / total
    # distance^2 = (right^2 + fwd^2) top^2 + (top + lower)^2, for the plane's drop `top`
    lower, a = CENTRE_BELOW_PLANE * 0.5 * basket_height, right * right + fwd * fwd + 1.0
    root = math.sqrt(max(0.0, lower * lower - a * (lower * lower - distance * distance)))
    top = (root - lower) / a
    drop = 1.0 + lower / top if top > 0.0 else 1.0  # the centre's drop, per unit
    return right / (fwd * cp - sp * drop)


#: A channel at or above this level is clipped: the scene was at least this bright there.
CLIP_LEVEL = 250
#: Unclipped blob pixels needed to know the basket's paint (:func:`fits_brightened_paint`).
MIN_REFERENCE_PX = 4
#: How far beyond the blob's window (its box and 2 px all round) a clipped face may reach,
#: in multiples of the window's longer side.
FACE_REACH = 3.0
#: A clipped pixel less saturated than this (1 - min / max channel) is nearly white, which
#: a pale wall or floor is as much as a basket: any dark paint plus a highlight fits it.
MIN_FACE_SATURATION = 0.15
#: ... so it joins only as the paint under more light alone (no highlight), at most this
#: many times as bright as the blob's paint. Washed-out faces of validation baskets needed
#: 1.8-3.1; a lit pale floor tile beside a dark basket needed 7.4.
MAX_WHITE_FACE_GAIN = 4.0
#: Grey levels of slack in the brightened-paint fit (rounding, a tinted light).
PAINT_FIT_TOLERANCE = 12.0
#: With that slack a tiny ``k`` and a large highlight fit any pixel whose two unclipped
#: channels are within twice the slack: the face must get at least this share of the
#: paint's light.
MIN_FACE_GAIN = 0.5


@njit(cache=True)
def _gain_and_highlight_exist(
    o: np.ndarray, paint: np.ndarray, a: int, b: int, i: int, i_lower: bool
) -> bool:
    """Whether some ``k >= MIN_FACE_GAIN`` and ``s >= 0`` put ``k paint + s`` within
    :data:`PAINT_FIT_TOLERANCE` of ``o`` on the unclipped channels ``a`` and ``b`` and at
    least at the clip level on the clipped channel ``i`` (unless the paint's own ``i`` is
    clipped, ``i_lower``). Each bound is ``s >= l0 - l1 k`` or ``s <= u0 - u1 k``; every
    lower bound under every upper one leaves an interval of ``k``. (An exact solve on ``a``
    and ``b`` would turn a light's few per cent of colour into a negative highlight.)"""
    tol = PAINT_FIT_TOLERANCE
    oa, ob = float(o[a]), float(o[b])
    lows = [(oa - tol, paint[a]), (ob - tol, paint[b]), (0.0, 0.0)]
    if not i_lower:
        lows.append((CLIP_LEVEL - tol, paint[i]))
    highs = [(oa + tol, paint[a]), (ob + tol, paint[b])]
    k_lo, k_hi = MIN_FACE_GAIN, np.inf
    for l0, l1 in lows:
        for u0, u1 in highs:
            alpha, beta = u0 - l0, l1 - u1  # alpha + beta k >= 0
            if beta > 0.0:
                k_lo = max(k_lo, -alpha / beta)
            elif beta < 0.0:
                k_hi = min(k_hi, alpha / -beta)
            elif alpha < 0.0:
                return False
    return k_lo <= k_hi


@njit(cache=True)
def fits_brightened_paint(o: np.ndarray, paint: np.ndarray, lower: np.ndarray) -> bool:
    """Whether the uint8 RGB pixel ``o`` can be ``paint`` (RGB) seen under brighter light
    and clipped: ``k paint + s`` with ``k > 0`` and a highlight ``s >= 0`` added to every
    channel, the unclipped channels equal to it, the clipped ones at least at
    :data:`CLIP_LEVEL` (within :data:`PAINT_FIT_TOLERANCE`). ``lower`` marks the paint's
    own clipped channels (a blob clipped all over): known only to be at least the clip
    level, so any ``k > 0`` clips them, and they cannot fix ``k``.

    With one channel clipped, some ``k >= MIN_FACE_GAIN`` and ``s`` must fit the two others
    (:func:`_gain_and_highlight_exist`), whose paint must differ enough to pin ``k``; with
    two, the one left bounds ``k`` from above (``s >= 0``), and each clipped channel, which
    must be brighter in the paint, from below. A pixel with no channel clipped is not a face
    of this kind, nor is one clipped in every channel. One nearly white (saturation under
    :data:`MIN_FACE_SATURATION`) could be any pale surface; it fits only with two channels
    clipped and no highlight (``s = 0``: ``k`` from the channel left), ``k`` at most
    :data:`MAX_WHITE_FACE_GAIN`.
    """
    tol = PAINT_FIT_TOLERANCE
    n_clipped, i, j = 0, 0, 0
    for ch in range(3):
        if o[ch] >= CLIP_LEVEL:
            n_clipped += 1
            i = ch
        else:
            j = ch
    if min(o[0], o[1], o[2]) > (1.0 - MIN_FACE_SATURATION) * max(o[0], o[1], o[2]):
        # nearly white: any dark paint plus a highlight fits; only more light on it may
        if n_clipped != 2 or lower[j]:
            return False
        cj = max(paint[j], 1.0)
        k_low, k_high = (float(o[j]) - tol) / cj, (float(o[j]) + tol) / cj
        if k_low > MAX_WHITE_FACE_GAIN:
            return False
        for ch in range(3):
            if ch != j and not lower[ch] and k_high * paint[ch] < CLIP_LEVEL - tol:
                return False
        return True
    if n_clipped == 1:
        a, b = (i + 1) % 3, (i + 2) % 3
        spread = paint[a] - paint[b]
        if lower[a] or lower[b] or abs(spread) < 2.0 * tol:  # k is not determined
            return False
        return _gain_and_highlight_exist(o, paint, a, b, i, lower[i])
    if n_clipped == 2:
        if lower[j]:
            return False
        oj = float(o[j])
        k_min = 0.0
        for ch in range(3):
            if ch == j or lower[ch]:
                continue
            gap = paint[ch] - paint[j]
            if gap <= 0.0:  # a channel clipped while one brighter in the paint did not
                return False
            k_min = max(k_min, max(0.0, CLIP_LEVEL - tol - oj) / gap)
        return k_min <= (oj + tol) / max(paint[j], 1.0)
    return False


@njit(cache=True)
def _grow_into_clipped(
    rgb: np.ndarray,
    blob: np.ndarray,
    x0: int,
    y0: int,
    pink: np.ndarray,
    px: int,
    py: int,
    reach: int,
) -> tuple[np.ndarray | None, int, int]:
    """The blob (bool mask at ``(x0, y0)``) grown over the pixels that fit its paint
    brightened (:func:`fits_brightened_paint`) or are pink (``pink``, the cleaned mask at
    ``(px, py)``), through 8-neighbours (the first step may skip one mixed pixel): the
    mask, with a margin of 2, and its top-left corner ``(x, y)``.

    The paint is the median of the blob's unclipped pixels; a blob with fewer than
    :data:`MIN_REFERENCE_PX` of them (clipped all over) takes it from its pixels clipped in
    one channel only, the channel most of them share, which is then a lower bound.
    ``None`` when no clipped pixel touches the blob, the blob has too few pixels of either
    kind, nothing joins, or the growth reaches the image border or goes ``reach`` pixels
    beyond the blob's window (then it is not a face).
    """
    height, width = rgb.shape[0], rgb.shape[1]
    bh, bw = blob.shape
    own = np.empty((bh * bw, 3), dtype=np.float64)  # the blob's pixels, unclipped first
    clipped_in = np.full(bh * bw, -1, dtype=np.int64)  # their one clipped channel, or -1
    n_own, n_one, beside, on_border = 0, 0, False, False
    for y in range(bh):
        for x in range(bw):
            iy, ix = y + y0, x + x0
            brightest = max(rgb[iy, ix, 0], rgb[iy, ix, 1], rgb[iy, ix, 2])
            if blob[y, x]:
                on_border |= iy == 0 or ix == 0 or iy == height - 1 or ix == width - 1
                n_clipped, last = 0, 0
                for ch in range(3):
                    if rgb[iy, ix, ch] >= CLIP_LEVEL:
                        n_clipped, last = n_clipped + 1, ch
                if n_clipped == 0:
                    for ch in range(3):
                        own[n_own, ch] = rgb[iy, ix, ch]
                    n_own += 1
                elif n_clipped == 1:  # kept at the far end, for a blob clipped all over
                    n_one += 1
                    for ch in range(3):
                        own[bh * bw - n_one, ch] = rgb[iy, ix, ch]
                    clipped_in[bh * bw - n_one] = last
            elif brightest >= CLIP_LEVEL and not beside:  # the window holds the blob's ring
                for yy in range(max(0, y - 1), min(bh, y + 2)):
                    for xx in range(max(0, x - 1), min(bw, x + 2)):
                        beside |= blob[yy, xx]
    if not beside or on_border:
        return None, 0, 0
    lower = np.zeros(3, dtype=np.bool_)  # channels where the paint is only known to clip
    if n_own >= MIN_REFERENCE_PX:
        paint = np.array([np.median(own[:n_own, ch]) for ch in range(3)])
    else:  # the blob clipped all over: its pixels clipped in the channel most of them are
        tail = clipped_in[bh * bw - n_one :]
        counts = np.array([np.sum(tail == ch) for ch in range(3)])
        channel = int(np.argmax(counts))
        if counts[channel] < MIN_REFERENCE_PX:
            return None, 0, 0
        picked = own[bh * bw - n_one :][tail == channel]
        paint = np.array([np.median(picked[:, ch]) for ch in range(3)])
        lower[channel] = True
    # work in the blob's box grown by reach (+2: the margin), in its own coordinates
    ay, ax = max(0, y0 - reach - 2), max(0, x0 - reach - 2)
    ah, aw = min(height, y0 + bh + reach + 2) - ay, min(width, x0 + bw + reach + 2) - ax
    lo_y, hi_y, lo_x, hi_x = (
        y0 - reach - ay,
        y0 + bh + reach - ay,
        x0 - reach - ax,
        x0 + bw + reach - ax,
    )
    grown = np.zeros((ah, aw), dtype=np.bool_)
    seen = np.zeros((ah, aw), dtype=np.bool_)
    ys = np.empty(ah * aw, dtype=np.int32)
    xs = np.empty(ah * aw, dtype=np.int32)
    n = 0
    for y in range(bh):
        for x in range(bw):
            if blob[y, x]:
                grown[y + y0 - ay, x + x0 - ax] = seen[y + y0 - ay, x + x0 - ax] = True
                ys[n], xs[n] = y + y0 - ay, x + x0 - ax
                n += 1
    top, left, bottom, right = ah, aw, 0, 0
    n_blob, head = n, 0
    while head < n:
        cy, cx = ys[head], xs[head]
        step = 2 if head < n_blob else 1
        head += 1
        top, left = min(top, cy), min(left, cx)
        bottom, right = max(bottom, cy + 1), max(right, cx + 1)
        for yy in range(max(0, cy - step), min(ah, cy + step + 1)):
            for xx in range(max(0, cx - step), min(aw, cx + step + 1)):
                if seen[yy, xx]:
                    continue
                seen[yy, xx] = True
                iy, ix = yy + ay, xx + ax
                in_pink = 0 <= iy - py < pink.shape[0] and 0 <= ix - px < pink.shape[1]
                if not (
                    (in_pink and pink[iy - py, ix - px] > 0)
                    or fits_brightened_paint(rgb[iy, ix], paint, lower)
                ):
                    continue
                if iy in (0, height - 1) or ix in (0, width - 1):
                    return None, 0, 0
                if yy < lo_y or yy >= hi_y or xx < lo_x or xx >= hi_x:
                    return None, 0, 0
                grown[yy, xx] = True
                ys[n], xs[n] = yy, xx
                n += 1
    if n == n_blob:
        return None, 0, 0
    t, lf = max(0, top - 2), max(0, left - 2)
    return grown[t : bottom + 2, lf : right + 2].copy(), ax + lf, ay + t


def white_balance_table(gains: tuple[float, float, float]) -> np.ndarray | None:
    """The ``256 x 1 x 3`` look-up table (``cv2.LUT``) that scales each channel of a uint8
    RGB frame by its gain (saturating at 255); ``None`` for unit gains (nothing to do)."""
    if all(g == 1.0 for g in gains):
        return None
    levels = np.arange(256, dtype=np.float64)[:, None] * np.asarray(gains, dtype=np.float64)
    return np.clip(np.rint(levels), 0, 255).astype(np.uint8).reshape(256, 1, 3)


def elevation(pitch: float, dv: float) -> float:
    """Angle of the line of sight below horizontal, for a camera pitch and a row offset
    ``dv`` (normalised image coordinate, positive down), clamped to ``[0, pi / 2]``."""
    return max(0.0, min(math.pi / 2.0, -pitch + math.atan(dv)))


def size_depth(w_px: float, area_px: float, e: float, width_m: float, height_m: float) -> float:
    """Depth over focal length (``z / f``) at which a basket of this size looks this big.

    Seen at elevation ``e``, an upright box of height ``H`` and square footprint ``D`` at
    unknown yaw ``a`` has (orthographically, ``Z = z / f``) the width ``w Z = D k``, with
    ``k = |cos a| + |sin a|``, and the silhouette area ``A Z^2 = D^2 sin e + D H k cos e``
    (its top face plus its two visible sides). Eliminating ``k``:
    ``A Z^2 - H w cos e Z - D^2 sin e = 0``, whose positive root is returned. The area is
    counted over many pixels, so this is steadier than the bounding box's height (it
    halved the median error on the randomised set, docs/perception.md).
    """
    b = height_m * w_px * math.cos(e)
    return (b + math.sqrt(b * b + 4.0 * area_px * width_m**2 * math.sin(e))) / (2.0 * area_px)


def size_from_depth(
    w_px: float, area_px: float, e: float, z_m: float, f_px: float, k: float = 1.0
) -> tuple[float, float]:
    """The inverse of :func:`size_depth`: ``(width, height)`` of a basket whose centre is at
    z-depth ``z_m`` (focal length ``f_px``), with ``k = |cos a| + |sin a|`` of its (known)
    yaw to the line of sight.

    The width is read off the visible sides, which in a close view are nearer than the
    centre by about ``D k cos e / 2`` and so look bigger by that ratio (a few fixed-point
    rounds take it out). The height is then the one for which :func:`size_depth` gives
    back this very depth from this view, so the detector reads the calibration distance
    exactly; it absorbs what the orthographic model leaves out of the top face.
    """
    z = z_m / f_px
    width = w_px * z / k
    for _ in range(8):
        z_sides = max(1e-9, z - width * k * math.cos(e) / (2.0 * f_px))
        width = w_px * z_sides / k
    height = (area_px * z * z - width * width * math.sin(e)) / (w_px * z * math.cos(e))
    return width, height


def draw_detection(
    rgb: np.ndarray, det: Detection, color: tuple[int, int, int] = (0, 255, 0)
) -> np.ndarray:
    """A copy of ``rgb`` with the box, centroid and numbers drawn (for figures and checks)."""
    out = np.ascontiguousarray(rgb.copy())
    if det.found and det.bbox is not None and det.centroid is not None:
        x, y, w, h = det.bbox
        cv2.rectangle(out, (x, y), (x + w - 1, y + h - 1), color, 1)
        cv2.drawMarker(
            out, (int(det.centroid[0]), int(det.centroid[1])), color, cv2.MARKER_CROSS, 5
        )
        text = f"{math.degrees(det.bearing):+.1f}deg {det.distance or 0.0:.2f}m"
        scale = 0.3 if out.shape[0] < 200 else 0.45
        cv2.putText(out, text, (2, out.shape[0] - 4), cv2.FONT_HERSHEY_SIMPLEX, scale, color, 1)
    return out
