"""The glare model: which clipped pixels beside a blob are its own paint under more light.

Under strong light a face of the basket clips one or two channels, and the clipped colour
(hue about 300-310 deg at full value) is also what lit magenta and violet boxes show, so no
colour table can keep it; the paint beside it can tell them apart
(:func:`fits_brightened_paint`), and :func:`grow_into_clipped` grows the blob over such
pixels. Compiled with numba: the growth visits every pixel of the blob's neighbourhood.
"""

from __future__ import annotations

import numpy as np
from numba import njit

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
def grow_into_clipped(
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
