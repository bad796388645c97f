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

The parts live beside this module: the settings (:mod:`perception.detector_config`), the
glare model (:mod:`perception.glare`), the camera geometry and size model
(:mod:`perception.camera_geometry`) and drawing (:mod:`perception.drawing`).
"""

from __future__ import annotations

import math
from dataclasses import dataclass
from functools import cached_property

import cv2
import numpy as np

from perception.camera_geometry import elevation, plan_centre_du, size_depth
from perception.colour_model import ColourModel, load_colour_model
from perception.detector_config import DetectorConfig
from perception.glare import FACE_REACH, grow_into_clipped

#: Image area at which ``min_area_px`` applies as given (the head camera's 128x128).
REFERENCE_AREA_PX = 128 * 128
#: Share of the blob's depth points ignored at each end of an extent (mask-edge pixels
#: that see the floor or the wall behind the basket).
DEPTH_TRIM_PERCENT = 2.0
#: A forward extent of the depth points under this share of the basket's width means the
#: far rim is out of sight (a shallow view): the lateral extent gives the footprint.
FAR_RIM_SHARE = 0.9
#: The confidence of a found blob is ``size x fill x border x occlusion``. Fill: a blob
#: filling its box ``min_fill + FULL_FILL_MARGIN`` or more scores 1, one at ``min_fill``
#: keeps ``FILL_FLOOR`` of the size score.
FULL_FILL_MARGIN = 0.4
FILL_FLOOR = 0.5
#: ... times this when the image border cuts the blob (the basket may be cut),
BORDER_CONFIDENCE = 0.7
#: ... and this when it looks partly hidden (bearing and size are the visible part's).
OCCLUDED_CONFIDENCE = 0.6
#: With depth, a blob is occluded when more than this share of the ring of pixels around it
#: sees a surface nearer than the basket (by ``occluder_depth_m`` past its half width).
NEARER_RING_SHARE = 0.15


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
            else plan_centre_du(
                rows, cols, x0, y0, f, pitch, w_img, h_img, distance, c.basket_height_m
            )
        )
        bearing = math.atan2(-(du if du_centre is None else du_centre), 1.0)

        size_score = min(1.0, area / (c.full_confidence_px * self._scale(h_img, w_img)))
        fill_score = min(1.0, max(0.0, (fill - c.min_fill) / FULL_FILL_MARGIN))
        confidence = (
            size_score
            * (FILL_FLOOR + (1.0 - FILL_FLOOR) * fill_score)
            * (BORDER_CONFIDENCE if border else 1.0)
            * (OCCLUDED_CONFIDENCE if occluded else 1.0)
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
        grown, left, top = grow_into_clipped(rgb, window, x0, y0, mask, px, py, reach)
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
        return float(near.mean()) > NEARER_RING_SHARE

    def _size_distance(self, w_px: int, area_px: int, dv: float, pitch: float, f: float) -> float:
        """Z-depth of the basket's centre from its apparent width and area (pinhole model)."""
        c = self.config
        e = elevation(pitch, dv)
        return f * size_depth(w_px, area_px, e, c.basket_width_m, c.basket_height_m)


def white_balance_table(gains: tuple[float, float, float]) -> np.ndarray | None:
    """The ``256 x 1 x 3`` look-up table (``cv2.LUT``) that scales each channel of a uint8
    RGB frame by its gain (saturating at 255); ``None`` for unit gains (nothing to do)."""
    if all(g == 1.0 for g in gains):
        return None
    levels = np.arange(256, dtype=np.float64)[:, None] * np.asarray(gains, dtype=np.float64)
    return np.clip(np.rint(levels), 0, 255).astype(np.uint8).reshape(256, 1, 3)
