"""Camera geometry of the detector: the basket's centre seen from above, the elevation of a
line of sight, and the size model that turns apparent size into depth and back."""

from __future__ import annotations

import math

import numpy as np

#: How far below the plan view's plane the basket's centre lies, in half its height: the
#: plane is exact for the rim, the sides and the floor inside lie lower. Fitted on
#: validation frames (seeds 2600, 1500): the plane itself (0) left clear baskets 45 px
#: and wider 0.18-0.29 deg too far out, the centre (1) 0.27-0.31 too far in.
CENTRE_BELOW_PLANE = 0.4
#: A plan-view centre needs every blob pixel at least this far below the horizon (in the
#: normalised image coordinate); nearer the horizon the floor-plane weights blow up.
MIN_BELOW_HORIZON = 0.02


def plan_centre_du(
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
