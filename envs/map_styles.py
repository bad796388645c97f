"""Seeded procedural maps of many styles, with via points the option model can route through.

:func:`envs.maps.generate_map` draws one kind of building (rooms from recursive division).
An agent that should work in any building has to see others, so this module adds a family of
named styles (:data:`STYLES`): caves, random-walk tunnels, city blocks, spirals, serpentines,
slanted walls, pillar fields, rings with dividers, corridors with side rooms, open halls,
mixtures of these, and the room generator itself.

Every style is a *layout* function (walls plus "anchor" cells that mean something in that
style: junctions, room centres, corridor corners, dead ends). One shared pipeline then makes
the free space connected, picks ``start`` and ``goal`` far apart, chooses via points among
the anchors (adding cells on shortest paths where anchors are too far apart), and checks in
the option model (:func:`envs.smdp.build_option_model`) that the goal is reachable from every
via point. A draw that fails is redrawn from a seed-derived stream, so the same arguments
always give the same map. Pictures and per-style descriptions: ``docs/maps.md``.
"""

from __future__ import annotations

import dataclasses
import functools
import zlib
from collections.abc import Callable, Sequence
from dataclasses import dataclass

import numpy as np
from scipy import ndimage

from envs.maps import (
    VIA_MIN_WALL_DISTANCE,
    Cell,
    GridMap,
    bfs_distances,
    generate_map,
    validate,
    wall_distance,
)
from envs.smdp import OptionModel, build_option_model
from envs.smdp_values import greedy_rollout, task_q_values
from envs.world import World, WorldSettings

MIN_SIDE = 20
"""Smallest map side :func:`generate_styled_map` accepts."""
MAX_SIDE = 48
"""Largest map side :func:`generate_styled_map` accepts."""
MIN_VIA = 5
"""Fewest via points besides ``start`` on a styled map."""
HOP = 22
"""Longest 4-connected safe-set path (cells) between a via point and the next one towards the
goal, so that a harmonic or line option (at most ``option_range`` 30 cells) joins them."""
ATTEMPTS = 12
"""Deterministic redraws (seed-derived streams) before a style gives up on a size."""
DIRECT_ATTEMPTS = 3
"""Redraws spent looking for a map whose goal is more than one option from ``start``; small
open maps (a 20x20 hall) may have none, and then the first valid draw is kept."""


@dataclass
class _Layout:
    """What a style draws: walls (``True`` = obstacle) and meaningful cells, best first."""

    walls: np.ndarray
    anchors: list[Cell]


LayoutFn = Callable[[int, int, np.random.Generator, int], _Layout]
"""``(rows, cols, rng, attempt) -> layout``; later attempts may draw wider passages."""


# ------------------------------------------------------------------------- grid helpers


def _bordered(rows: int, cols: int) -> np.ndarray:
    walls = np.zeros((rows, cols), dtype=bool)
    walls[[0, -1], :] = True
    walls[:, [0, -1]] = True
    return walls


Point = Sequence[float] | np.ndarray


def _segment_mask(shape: tuple[int, int], a: Point, b: Point, radius: float) -> np.ndarray:
    """Cells whose centre lies within ``radius`` of the segment ``a -> b``."""
    rr, cc = np.indices(shape, dtype=np.float64)
    pa, pb = np.asarray(a, dtype=np.float64), np.asarray(b, dtype=np.float64)
    d = pb - pa
    length2 = float(d @ d)
    if length2 == 0.0:
        t = np.zeros(shape)
    else:
        t = np.clip(((rr - pa[0]) * d[0] + (cc - pa[1]) * d[1]) / length2, 0.0, 1.0)
    return np.hypot(rr - (pa[0] + t * d[0]), cc - (pa[1] + t * d[1])) <= radius


def _connect(walls: np.ndarray) -> np.ndarray:
    """Join the via-safe regions by tunnels, then fill free pockets still cut off.

    Cells more than :data:`VIA_MIN_WALL_DISTANCE` from walls form the set where via points may
    lie. While it has several pieces of a dozen cells or more, the piece nearest the largest
    gets a straight, 5-cell-wide tunnel to it; free cells not joined to the largest piece are
    then filled, so no unreachable hollow is left.
    """
    walls = walls.copy()
    for _ in range(40):
        safe = wall_distance(walls) > VIA_MIN_WALL_DISTANCE
        labels, _ = ndimage.label(safe)
        sizes = np.bincount(labels.ravel())
        sizes[0] = 0
        main_label = int(np.argmax(sizes))
        main = labels == main_label
        others = (sizes >= 12)[labels] & ~main & safe
        if not others.any():
            break
        dist, idx = ndimage.distance_transform_edt(~main, return_indices=True)
        r, c = np.unravel_index(int(np.argmin(np.where(others, dist, np.inf))), walls.shape)
        p, q = (float(r), float(c)), (float(idx[0][r, c]), float(idx[1][r, c]))
        tunnel = _segment_mask(walls.shape, p, q, 2.5)
        tunnel[[0, -1], :] = False
        tunnel[:, [0, -1]] = False
        walls &= ~tunnel
    safe = wall_distance(walls) > VIA_MIN_WALL_DISTANCE
    labels, _ = ndimage.label(safe)
    sizes = np.bincount(labels.ravel())
    sizes[0] = 0
    if sizes.size > 1:
        seed_cell = np.argwhere(labels == int(np.argmax(sizes)))[0]
        free_labels, _ = ndimage.label(~walls)
        walls |= free_labels != free_labels[tuple(seed_cell)]
    return walls


def _peaks(walls: np.ndarray) -> list[Cell]:
    """Local maxima of the wall distance (chamber centres, junctions), widest first."""
    dist = wall_distance(walls)
    peak = (dist >= ndimage.maximum_filter(dist, size=5)) & (dist > 2.0)
    cells = [(int(r), int(c)) for r, c in zip(*np.nonzero(peak), strict=True)]
    return sorted(cells, key=lambda cell: -dist[cell])


def _shuffled(rng: np.random.Generator, cells: list[Cell]) -> list[Cell]:
    return [cells[i] for i in rng.permutation(len(cells))]


def _splits(
    rng: np.random.Generator, lo: int, hi: int, part: tuple[int, int], gap: tuple[int, int]
) -> list[tuple[int, int]]:
    """Cut ``[lo, hi]`` into parts of random length ``part`` separated by gaps of ``gap``.

    Returns the ``(first, last)`` cells of each part; the last part takes what is left.
    """
    out: list[tuple[int, int]] = []
    pos = lo
    while True:
        length = int(rng.integers(part[0], part[1] + 1))
        space = int(rng.integers(gap[0], gap[1] + 1))
        if pos + length + space + part[0] - 1 > hi:  # no room for another whole part
            out.append((pos, hi))
            return out
        out.append((pos, pos + length - 1))
        pos += length + space


# ------------------------------------------------------------------------------ styles


def _rooms(rows: int, cols: int, rng: np.random.Generator, attempt: int) -> _Layout:
    """The room/door generator of :func:`envs.maps.generate_map`; its via points are anchors."""
    target = int(np.clip(round(np.sqrt(rows * cols) / 7), 3, 8))
    gmap = generate_map((rows, cols), seed=int(rng.integers(2**31)), rooms=target)
    return _Layout(gmap.walls.copy(), [gmap.via_points[v] for v in gmap.via_names])


def _caves(rows: int, cols: int, rng: np.random.Generator, attempt: int) -> _Layout:
    """Cellular automaton: random rock, then the 4-5 smoothing rule, then wide passages."""
    walls = rng.random((rows, cols)) < 0.45 - 0.01 * attempt
    for _ in range(5):
        walls[[0, -1], :] = True
        walls[:, [0, -1]] = True
        count = ndimage.uniform_filter(walls.astype(float), size=3, mode="constant", cval=1.0) * 9
        walls = count >= 5 - 0.5
    walls |= _bordered(rows, cols)
    # Widen: free cells next to free cells on both sides stay free; thin rock fins go.
    walls = ndimage.binary_opening(walls, structure=np.ones((2, 2), bool)) | _bordered(rows, cols)
    return _Layout(walls, [])


def _cave_walk(rows: int, cols: int, rng: np.random.Generator, attempt: int) -> _Layout:
    """Drunkard's walks: walkers leave from carved cells and wander, carving round tunnels.

    Each walker keeps its heading but for small random turns, so tunnels wind rather than
    pile up into a blob; it walks one to two map sides and starts from a random cell already
    carved, so tunnels branch. Walking stops when 30% of the map is open. Branch points and
    tunnel ends (dead ends) are the anchors.
    """
    walls = np.ones((rows, cols), dtype=bool)
    rr, cc = np.indices((rows, cols))
    radius = 2.0 + 0.2 * attempt
    side = min(rows, cols)
    anchors: list[Cell] = []
    r, c = rows / 2 + rng.uniform(-2, 2), cols / 2 + rng.uniform(-2, 2)
    for _ in range(40):
        heading = rng.uniform(0, 2 * np.pi)
        anchors.append((round(r), round(c)))
        for _ in range(int(rng.integers(side, 2 * side))):
            heading += rng.normal(0.0, 0.15)
            r, c = r + np.sin(heading), c + np.cos(heading)
            if not 3 <= r <= rows - 4:  # bounce off the margin like a billiard ball
                heading = -heading
            if not 3 <= c <= cols - 4:
                heading = np.pi - heading
            r, c = float(np.clip(r, 3, rows - 4)), float(np.clip(c, 3, cols - 4))
            walls[(rr - r) ** 2 + (cc - c) ** 2 <= radius**2] = False
        anchors.append((round(r), round(c)))
        if (~walls).sum() >= 0.30 * rows * cols:
            break
        carved = np.argwhere(~walls)
        r, c = (float(v) for v in carved[rng.integers(len(carved))])
    walls |= _bordered(rows, cols)
    return _Layout(walls, anchors[::-1])


def _blocks(rows: int, cols: int, rng: np.random.Generator, attempt: int) -> _Layout:
    """City blocks of unequal size between streets; some streets are closed off."""
    street = (3 + attempt // 4, 5 + attempt // 4)
    block = (3, 10)
    row_parts = _splits(rng, 1, rows - 2, street, block)
    col_parts = _splits(rng, 1, cols - 2, street, block)
    walls = _bordered(rows, cols)
    walls[1:-1, 1:-1] = True
    for r0, r1 in row_parts:
        walls[r0 : r1 + 1, 1:-1] = False
    for c0, c1 in col_parts:
        walls[1:-1, c0 : c1 + 1] = False
    crossings = [((r0 + r1) // 2, (c0 + c1) // 2) for r0, r1 in row_parts for c0, c1 in col_parts]
    # Close some street segments between two crossings (longer blocks, T-junctions, dead
    # ends), keeping the street network connected.
    segments: list[tuple[slice, slice]] = []
    for i, (r0, r1) in enumerate(row_parts):
        for j in range(len(col_parts) - 1):
            segments.append((slice(r0, r1 + 1), slice(col_parts[j][1] + 1, col_parts[j + 1][0])))
        if i + 1 < len(row_parts):
            for c0, c1 in col_parts:
                segments.append((slice(r1 + 1, row_parts[i + 1][0]), slice(c0, c1 + 1)))
    for k in rng.permutation(len(segments))[: len(segments) // 4]:
        rs, cs = segments[int(k)]
        trial = walls.copy()
        trial[rs, cs] = True
        if ndimage.label(~trial)[1] == 1:
            walls = trial
    return _Layout(walls, _shuffled(rng, crossings))


def _spiral(rows: int, cols: int, rng: np.random.Generator, attempt: int) -> _Layout:
    """One corridor winding from the outside to a dead end in the middle."""
    side = min(rows, cols)
    width = int(rng.integers(max(4, side // 9), max(5, side // 5) + 1)) + attempt // 2
    pitch = width + 1
    walls = _bordered(rows, cols)
    corners: list[Cell] = []
    top, left, bottom, right = pitch, 0, rows - 1, cols - 1
    # The spiral wall: right along `top`, down `right - pitch`, left along `bottom - pitch`,
    # up `left + pitch`, then one pitch further in each turn.
    r, c = top, left
    k = 0
    while True:
        direction = k % 4
        if direction == 0:
            end = right - pitch
            if end - c < pitch:
                break
            walls[r, c : end + 1] = True
            c = end
        elif direction == 1:
            end = bottom - pitch
            if end - r < pitch:
                break
            walls[r : end + 1, c] = True
            r = end
        elif direction == 2:
            end = left + pitch
            if c - end < pitch:
                break
            walls[r, end : c + 1] = True
            c = end
        else:
            end = top + pitch
            if r - end < pitch:
                break
            walls[end : r + 1, c] = True
            r = end
            top, left, bottom, right = top + pitch, left + pitch, bottom - pitch, right - pitch
        corners.append((r, c))
        k += 1
    # Corridor corners lie diagonally inside the wall's corners, half a corridor away.
    half = (width + 1) // 2
    anchors = [(1 + width // 2, 1 + width // 2)]
    for i, (r, c) in enumerate(corners):
        dr = half if i % 4 in (0, 3) else -half
        dc = half if i % 4 in (0, 1) else -half
        anchors.append((r - dr if i % 4 in (0, 1) else r + dr, c + dc))
    return _Layout(walls, anchors[::-1])


def _serpentine(rows: int, cols: int, rng: np.random.Generator, attempt: int) -> _Layout:
    """Parallel walls with the opening at alternate ends: one corridor snaking to and fro."""
    transpose = bool(rng.integers(2))
    h, w = (cols, rows) if transpose else (rows, cols)
    side = min(rows, cols)
    lanes = _splits(
        rng, 1, h - 2, (max(4, side // 9) + attempt // 2, max(5, side // 6) + attempt), (1, 1)
    )
    gap = int(rng.integers(5, 8))
    walls = _bordered(h, w)
    anchors: list[Cell] = []
    for i, (r0, r1) in enumerate(lanes):
        mid = (r0 + r1) // 2
        anchors += [(mid, 1 + gap // 2), (mid, w - 2 - gap // 2), (mid, w // 2)]
        if i + 1 < len(lanes):
            line = r1 + 1
            if i % 2 == 0:
                walls[line, : w - 1 - gap] = True
            else:
                walls[line, 1 + gap :] = True
    if transpose:
        walls = walls.T.copy()
        anchors = [(c, r) for r, c in anchors]
    return _Layout(walls, anchors)


def _diagonal(rows: int, cols: int, rng: np.random.Generator, attempt: int) -> _Layout:
    """Parallel slanted partitions from alternate sides, and a few slanted free walls."""
    walls = _bordered(rows, cols)
    shape = (rows, cols)
    transpose = rows > cols  # partitions cross the short side, spaced along the long one
    h, w = (cols, rows) if transpose else (rows, cols)
    n = max(1, min(4, w // 10))
    slope = rng.uniform(0.35, 0.75) * rng.choice([-1, 1])
    anchors: list[Cell] = []
    middles = (np.arange(1, n + 1) * w / (n + 1)) + rng.uniform(-1.5, 1.5, n)
    for i, m in enumerate(middles):
        reach = (h - 1) * (rng.uniform(0.6, 0.72) - 0.02 * attempt)
        y0, y1 = (0.0, reach) if i % 2 == 0 else (h - 1.0, h - 1.0 - reach)
        x0 = m + slope * (y0 - h / 2)
        x1 = m + slope * (y1 - h / 2)
        a, b = (y0, x0), (y1, x1)
        unit = np.subtract(b, a) / np.hypot(*np.subtract(b, a))
        tip = np.array(b) + unit * 4
        if transpose:
            a, b, tip = (a[1], a[0]), (b[1], b[0]), tip[::-1]
        walls |= _segment_mask(shape, a, b, 0.75)
        anchors.append((round(float(tip[0])), round(float(tip[1]))))
    if min(rows, cols) >= 16:
        for _ in range(int(rng.integers(0, 3))):
            centre = rng.uniform([6, 6], [rows - 7, cols - 7])
            angle = rng.uniform(np.pi / 8, 3 * np.pi / 8) + rng.integers(2) * np.pi / 2
            half = rng.uniform(2, 4) * np.array([np.sin(angle), np.cos(angle)])
            piece = _segment_mask(shape, centre - half, centre + half, 0.75)
            if not (ndimage.binary_dilation(piece, iterations=4) & walls).any():
                walls |= piece
    return _Layout(walls, anchors)


def _pillars(rows: int, cols: int, rng: np.random.Generator, attempt: int) -> _Layout:
    """An open floor with a jittered grid of square pillars, a few left out."""
    size = int(rng.integers(1, 3))
    gap = int(rng.integers(4, 7)) + attempt // 3
    pitch = size + gap
    walls = _bordered(rows, cols)
    anchors: list[Cell] = []
    for r in range(gap + 1, rows - 1 - gap - size + 1, pitch):
        for c in range(gap + 1, cols - 1 - gap - size + 1, pitch):
            if rng.random() < 0.15:
                continue
            jr, jc = (int(v) for v in rng.integers(-1, 2, 2))
            walls[r + jr : r + jr + size, c + jc : c + jc + size] = True
    for r in range(1 + gap // 2, rows - 1, pitch):
        for c in range(1 + gap // 2, cols - 1, pitch):
            anchors.append((r, c))
    return _Layout(walls, _shuffled(rng, anchors))


def _ring(rows: int, cols: int, rng: np.random.Generator, attempt: int) -> _Layout:
    """Nested loop corridors around a solid core, joined by doors, some cut by a divider."""
    side = min(rows, cols)
    width = int(rng.integers(4, 7)) + attempt // 3
    pitch = width + 1
    n_rings = max(1, min(3, (side // 2 - 4) // pitch))
    walls = _bordered(rows, cols)
    anchors: list[Cell] = []
    for k in range(1, n_rings + 1):
        o = k * pitch
        r0, c0, r1, c1 = o, o, rows - 1 - o, cols - 1 - o
        if k == n_rings:
            walls[r0 : r1 + 1, c0 : c1 + 1] = True
        else:
            walls[[r0, r1], c0 : c1 + 1] = True
            walls[r0 : r1 + 1, [c0, c1]] = True
        # The corridor outside this outline: its corner squares and side middles are anchors.
        inner = o - pitch + 1 + width // 2
        ir0, ic0, ir1, ic1 = inner, inner, rows - 1 - inner, cols - 1 - inner
        anchors += [(ir0, ic0), (ir0, ic1), (ir1, ic0), (ir1, ic1)]
        anchors += [(ir0, (ic0 + ic1) // 2), (ir1, (ic0 + ic1) // 2)]
        anchors += [((ir0 + ir1) // 2, ic0), ((ir0 + ir1) // 2, ic1)]
        sides = [int(s) for s in rng.permutation(4)]
        if k < n_rings:  # doors through this outline into the next corridor in
            for s in sides[: int(rng.integers(1, 3))]:
                along = (c0 + 2, c1 - 2 - width) if s < 2 else (r0 + 2, r1 - 2 - width)
                p = int(rng.integers(along[0], max(along[0], along[1]) + 1))
                if s < 2:
                    walls[r0 if s == 0 else r1, p : p + width] = False
                else:
                    walls[p : p + width, c0 if s == 2 else c1] = False
        if rng.random() < 0.7:  # a divider across the corridor outside this outline
            s = sides[-1]
            lo = o - pitch + 1
            if s < 2:
                p = int(rng.integers(c0 + 1, c1))
                rs = slice(lo, o) if s == 0 else slice(rows - o, rows - lo)
                walls[rs, p] = True
            else:
                p = int(rng.integers(r0 + 1, r1))
                cs = slice(lo, o) if s == 2 else slice(cols - o, cols - lo)
                walls[p, cs] = True
    return _Layout(walls, _shuffled(rng, anchors))


def _side_rooms(rows: int, cols: int, rng: np.random.Generator, attempt: int) -> _Layout:
    """A long corridor with rooms on both sides, each entered by one door."""
    transpose = cols < rows or (cols == rows and bool(rng.integers(2)))
    h, w = (cols, rows) if transpose else (rows, cols)
    corridor = int(rng.integers(4, 7)) + attempt // 3
    top = int(rng.integers(max(6, (h - corridor) // 2 - 4), (h - corridor) // 2 + 4))
    top = min(top, h - 2 - corridor - 6)
    c_lo, c_hi = top + 1, top + corridor  # corridor rows
    walls = _bordered(h, w)
    walls[top, :] = True
    walls[c_hi + 1, :] = True
    anchors: list[Cell] = []
    mid = (c_lo + c_hi) // 2
    door = 5
    for band, wall_row in (
        ((1, top - 1), top),
        ((c_hi + 2, h - 2), c_hi + 1),
    ):
        for c0, c1 in _splits(rng, 1, w - 2, (7, 13), (1, 1)):
            if c1 + 1 < w - 1:
                walls[band[0] : band[1] + 1, c1 + 1] = True
            if c1 - c0 + 1 < door + 2:
                continue
            d0 = int(rng.integers(c0 + 1, c1 - door + 2))
            walls[wall_row, d0 : d0 + door] = False
            anchors.append(((band[0] + band[1]) // 2, (c0 + c1) // 2))
            anchors.append((mid, d0 + door // 2))
    anchors += [(mid, 3), (mid, w - 4)]
    order = _shuffled(rng, anchors)
    if transpose:
        walls = walls.T.copy()
        order = [(c, r) for r, c in order]
    return _Layout(walls, order)


def _hall(rows: int, cols: int, rng: np.random.Generator, attempt: int) -> _Layout:
    """Big open halls in a row, each partition open over a quarter to a half of its length."""
    transpose = cols < rows or (cols == rows and bool(rng.integers(2)))
    h, w = (cols, rows) if transpose else (rows, cols)
    n = 1 if w < 20 else 2 if w < 36 else int(rng.integers(2, 4))
    edges = [0, *(round(w * k / n) + int(rng.integers(-3, 4)) for k in range(1, n)), w - 1]
    walls = _bordered(h, w)
    anchors: list[Cell] = []
    for i in range(n):
        c0, c1 = edges[i] + 1, edges[i + 1] - 1
        anchors.append(((h - 1) // 2, (c0 + c1) // 2))
        anchors += [(4, c0 + 3), (4, c1 - 3), (h - 5, c0 + 3), (h - 5, c1 - 3)]
        if i > 0:
            line = edges[i]
            walls[:, line] = True
            opening = int(rng.integers(max(6, h // 4), max(7, h // 2) + 1))
            o0 = int(rng.integers(1, h - 1 - opening + 1))
            walls[o0 : o0 + opening, line] = False
            anchors.insert(0, (o0 + opening // 2, line))
    if min(h, w) >= 16:  # furniture: a few tables, kept off the walls and each other
        for _ in range(int(rng.integers(1, 5))):
            r, c = int(rng.integers(5, h - 7)), int(rng.integers(5, w - 7))
            piece = np.zeros_like(walls)
            piece[r : r + int(rng.integers(1, 3)), c : c + int(rng.integers(2, 5))] = True
            if not (ndimage.binary_dilation(piece, iterations=4) & walls).any():
                walls |= piece
    if transpose:
        walls = walls.T.copy()
        anchors = [(c, r) for r, c in anchors]
    return _Layout(walls, anchors)


_MIXABLE = ("rooms", "caves", "cave_walk", "blocks", "serpentine", "diagonal", "pillars", "hall")


def _mixed(rows: int, cols: int, rng: np.random.Generator, attempt: int) -> _Layout:
    """Two or three regions of different styles side by side, joined where they meet."""
    transpose = cols < rows or (cols == rows and bool(rng.integers(2)))
    h, w = (cols, rows) if transpose else (rows, cols)
    n = 3 if w >= 40 else 2
    cuts = [0] + [round(w * k / n) + int(rng.integers(-2, 3)) for k in range(1, n)] + [w - 1]
    styles = rng.choice(len(_MIXABLE), n, replace=False)
    walls = _bordered(h, w)
    anchors: list[Cell] = []
    for k in range(n):
        c0, c1 = cuts[k], cuts[k + 1]
        fn = _LAYOUTS[_MIXABLE[int(styles[k])]]
        part = fn(h, c1 - c0 + 1, rng, attempt)
        walls[:, c0 : c1 + 1] |= part.walls
        anchors += [(r, c + c0) for r, c in part.anchors]
        if k > 0:  # a door through the shared wall, where both sides are open
            open_both = ~walls[:, c0 - 1] & ~walls[:, c0 + 1]
            runs = np.convolve(open_both.astype(int), np.ones(5, int), mode="valid") == 5
            if runs.any():
                starts = np.flatnonzero(runs)
                s = int(starts[rng.integers(len(starts))])
                walls[s : s + 5, c0] = False
                anchors.insert(0, (s + 2, c0))
    if transpose:
        walls = walls.T.copy()
        anchors = [(c, r) for r, c in anchors]
    return _Layout(walls, anchors)


def _flipped(layout: _Layout, rng: np.random.Generator) -> _Layout:
    """The layout mirrored top-bottom and/or left-right at random, so that a style's entry,
    turning sense and room sides vary from seed to seed."""
    rows, cols = layout.walls.shape
    walls, anchors = layout.walls, layout.anchors
    if rng.integers(2):
        walls, anchors = walls[::-1], [(rows - 1 - r, c) for r, c in anchors]
    if rng.integers(2):
        walls, anchors = walls[:, ::-1], [(r, cols - 1 - c) for r, c in anchors]
    return _Layout(np.ascontiguousarray(walls), anchors)


_LAYOUTS: dict[str, LayoutFn] = {
    "rooms": _rooms,
    "caves": _caves,
    "cave_walk": _cave_walk,
    "blocks": _blocks,
    "spiral": _spiral,
    "serpentine": _serpentine,
    "diagonal": _diagonal,
    "pillars": _pillars,
    "ring": _ring,
    "side_rooms": _side_rooms,
    "hall": _hall,
    "mixed": _mixed,
}

STYLES: tuple[str, ...] = tuple(_LAYOUTS)
"""Registered style names, in the order ``docs/maps.md`` shows them."""


# ------------------------------------------------------------------------ via placement


def goal_reachers(model: OptionModel) -> np.ndarray:
    """``bool`` per state: some sequence of applicable options leads from it to the goal."""
    reach = np.zeros(model.n_states, dtype=bool)
    reach[model.goal] = True
    changed = True
    while changed:
        nxt = np.where(model.mask, model.next_state, model.goal)  # masked entries are ignored
        hits = (model.mask & reach[nxt]).any(axis=1) & ~reach
        changed = bool(hits.any())
        reach |= hits
    return reach


def _direct(model: OptionModel) -> bool:
    """Whether one option takes ``start`` to the goal (a trivial task)."""
    arrives = model.mask[model.start] & (model.next_state[model.start] == model.goal)
    return bool(arrives.any())


def _safe_main(walls: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """The largest 4-connected piece of the via-safe set, and the wall distance."""
    dist = wall_distance(walls)
    labels, n = ndimage.label(dist > VIA_MIN_WALL_DISTANCE)
    if n == 0:
        return np.zeros_like(walls), dist
    sizes = np.bincount(labels.ravel())
    sizes[0] = 0
    return labels == int(np.argmax(sizes)), dist


class _Placer:
    """Chooses via points on one layout: hop-bounded chains to the goal, anchors first.

    Distances are 4-connected BFS lengths inside the via-safe set; each cell's BFS is
    computed once, and the distance to a set of cells is the minimum over its members.
    """

    def __init__(self, walls: np.ndarray, anchors: list[Cell], hop: int) -> None:
        self.shape = (int(walls.shape[0]), int(walls.shape[1]))
        self.safe, self.dist = _safe_main(walls)
        self.blocked = ~self.safe
        self.hop = hop
        self._cache: dict[Cell, np.ndarray] = {}
        snapped: list[Cell] = []
        _, idx = ndimage.distance_transform_edt(~self.safe, return_indices=True)
        for r, c in [*anchors, *_peaks(walls)]:
            if not (0 <= r < self.shape[0] and 0 <= c < self.shape[1]):
                continue
            near = (int(idx[0][r, c]), int(idx[1][r, c]))
            if np.hypot(near[0] - r, near[1] - c) > 2.0:
                continue
            if all(abs(near[0] - a[0]) + abs(near[1] - a[1]) > 3 for a in snapped):
                snapped.append(near)
        self.anchors = snapped

    def bfs(self, cell: Cell) -> np.ndarray:
        """Safe-set BFS distance from ``cell``; unreachable cells get a huge value."""
        out = self._cache.get(cell)
        if out is None:
            d = bfs_distances(self.blocked, cell)
            out = np.where(d < 0, _FAR, d)
            self._cache[cell] = out
        return out

    def bfs_set(self, cells: Sequence[Cell]) -> np.ndarray:
        return np.minimum.reduce([self.bfs(c) for c in cells])

    def on_path(self, a: Cell, d_a: np.ndarray, d_b: np.ndarray, at: int) -> Cell:
        """The most open cell ``at`` steps from ``a`` on a shortest path to the ``d_b`` set."""
        total = int(d_b[a])
        cells = np.argwhere((d_a == at) & (d_b == total - at))
        best = max(cells, key=lambda rc: (self.dist[rc[0], rc[1]], -rc[0], -rc[1]))
        return (int(best[0]), int(best[1]))

    def chain(self, cell: Cell, chosen: list[Cell]) -> list[Cell]:
        """Cells to add so that ``cell`` reaches ``chosen`` in hops of at most ``hop``."""
        added: list[Cell] = []
        d_set = self.bfs_set(chosen)
        cur = cell
        while d_set[cur] > self.hop:
            d_cur = self.bfs(cur)
            good = [
                (int(d_set[cur] - d_set[a]), a)
                for a in self.anchors
                if 0 < d_cur[a] <= self.hop and d_set[cur] - d_set[a] >= self.hop // 2
            ]
            nxt = max(good)[1] if good else self.on_path(cur, d_cur, d_set, self.hop)
            added.append(nxt)
            cur = nxt
        return added


_FAR = np.iinfo(np.int64).max // 4


def _place(
    walls: np.ndarray, anchors: list[Cell], max_via: int, hop: int
) -> tuple[Cell, Cell, list[Cell]] | None:
    """``(start, goal, other via cells)`` within the budget, or ``None`` if it does not fit."""
    placer = _Placer(walls, anchors, hop)
    if not placer.anchors or placer.safe.sum() < 50:
        return None
    cols = placer.shape[1]
    from_first = np.where(placer.safe, placer.bfs(placer.anchors[0]), -1)
    far = int(np.argmax(from_first))
    from_end = placer.bfs((far // cols, far % cols))
    goal = max(placer.anchors, key=lambda a: (int(from_end[a]), -a[0], -a[1]))
    start_flat = int(np.argmax(np.where(placer.safe, placer.bfs(goal), -1)))
    start = (start_flat // cols, start_flat % cols)
    chosen = [goal, *placer.chain(start, [goal])]
    if len(chosen) + 1 > max_via:
        return None
    target = int(np.clip(round(np.sqrt(walls.size) / 3), MIN_VIA, max_via - 1))
    d_set = placer.bfs_set([*chosen, start])
    # Fill with anchors that join the chosen set in one hop, best first, kept apart.
    for a in placer.anchors:
        if len(chosen) >= target:
            break
        if not 6 <= d_set[a] <= hop:
            continue
        if min(np.hypot(a[0] - b[0], a[1] - b[1]) for b in [*chosen, start]) < 6:
            continue
        chosen.append(a)
        d_set = np.minimum(d_set, placer.bfs(a))
    # Too few meaningful cells: add the safe cells farthest from the others, one hop out.
    while len(chosen) < MIN_VIA:
        ok = placer.safe & (d_set > 0) & (d_set <= hop)
        if not ok.any():
            return None
        flat = int(np.argmax(np.where(ok, d_set * 10 + placer.dist, -1.0)))
        cell = (flat // cols, flat % cols)
        chosen.append(cell)
        d_set = np.minimum(d_set, placer.bfs(cell))
    return start, goal, chosen


def check_sides(what: str, rows: object, cols: object, low: int, high: int) -> None:
    """Refuse a grid side that is not an integer in ``[low, high]``, naming ``what`` and the
    side (the map styles and the building floors share the rule)."""
    for label, side in (("rows", rows), ("cols", cols)):
        if not isinstance(side, (int, np.integer)) or not low <= side <= high:
            raise ValueError(f"{what}: {label}={side!r} outside [{low}, {high}]")


def reachable(
    gmap: GridMap,
    walls: np.ndarray,
    max_via: int,
    clearance: float,
    option_range: float,
    speed: float,
) -> tuple[GridMap, OptionModel] | None:
    """``gmap`` repaired (at most four times, :func:`_fix`) until options reach its goal from
    every via point, with its option model; ``None`` when a repair finds no way."""
    safe, dist = _safe_main(walls)
    for _ in range(4):
        model = build_option_model(gmap, clearance, option_range, speed)
        reach = goal_reachers(model)
        if reach.all():
            return gmap, model
        fixed = _fix(gmap, reach, ~safe, dist, max_via)
        if fixed is None:
            return None
        gmap = fixed
    return None


def _fix(
    gmap: GridMap, reach: np.ndarray, blocked: np.ndarray, dist: np.ndarray, max_via: int
) -> GridMap | None:
    """A map with midpoints added towards the goal for via points that cannot reach it.

    ``None`` when the budget is spent and ``start`` is among them; other unreachable via
    points are dropped when there is no room for a midpoint.
    """
    cells = dict(gmap.via_points)
    names = gmap.via_names
    good = [gmap.via_points[n] for n, ok in zip(names, reach, strict=True) if ok]
    for name, ok in zip(names, reach, strict=True):
        if ok:
            continue
        cell = gmap.via_points[name]
        d_cell = bfs_distances(blocked, cell)
        target = min(good, key=lambda g: int(d_cell[g]))
        d_t = bfs_distances(blocked, target)
        total = int(d_cell[target])
        if len(cells) < max_via and total >= 2:
            ok_mid = (d_cell == total // 2) & (d_t == total - total // 2)
            mid = max(np.argwhere(ok_mid), key=lambda rc: (dist[rc[0], rc[1]], -rc[0], -rc[1]))
            mid_cell = (int(mid[0]), int(mid[1]))
            if mid_cell not in cells.values():
                cells[f"mid-{len(cells)}"] = mid_cell
                continue
        if name == gmap.start:
            return None
        del cells[name]
    start = cells.pop(gmap.start)
    goal_cell = gmap.via_points[gmap.goal]
    others = sorted(cells.values())
    if len(others) < MIN_VIA:
        return None
    return _named(gmap.name, gmap.walls, start, goal_cell, others)


def _named(name: str, walls: np.ndarray, start: Cell, goal: Cell, others: list[Cell]) -> GridMap:
    """A map with ``start`` first, then ``via-000``... in raster order."""
    cells = sorted(set(others) | {goal})
    names = {cell: f"via-{k:03d}" for k, cell in enumerate(cells)}
    return GridMap(
        name=name,
        walls=walls,
        via_points={"start": start, **{v: cell for cell, v in names.items()}},
        start="start",
        goal=names[goal],
    )


# ----------------------------------------------------------------------------- public API


@functools.lru_cache(maxsize=1024)
def generate_styled_map(
    style: str,
    rows: int,
    cols: int,
    seed: int,
    *,
    max_via: int = 16,
    name: str | None = None,
    clearance: float = 1.0,
    option_range: float = 30.0,
    speed: float = 1.0,
) -> GridMap:
    """A seeded map of a named style whose goal the option model reaches from every via point.

    ``max_via`` bounds *all* via points including ``start`` (the slots of
    :class:`envs.deep_nav.DeepNavEnv`); there are at least :data:`MIN_VIA` besides ``start``.
    The option model is built with ``clearance``, ``option_range`` and ``speed`` (the
    defaults of ``ugrl.config.EnvConfig``); a draw whose goal is not reachable from some via
    point gets midpoints on shortest paths, and if that does not fit it is redrawn from a
    stream derived from ``(seed, style, attempt)``. Same arguments, same map: the one map
    object, memoised (maps are frozen), so a config that lists its maps again (leave one style
    out, several seeds) does not redraw them.

    :raises ValueError: unknown style, a side outside ``[MIN_SIDE, MAX_SIDE]``, ``max_via``
        below ``MIN_VIA + 1``, or a style that cannot fit its route into ``max_via`` points.
    """
    if style not in _LAYOUTS:
        raise ValueError(f"unknown map style {style!r}; known: {', '.join(STYLES)}")
    check_sides(f"map style {style!r}", rows, cols, MIN_SIDE, MAX_SIDE)
    if max_via < MIN_VIA + 1:
        raise ValueError(f"max_via={max_via} must be at least {MIN_VIA + 1} (start + {MIN_VIA})")
    rows, cols = int(rows), int(cols)
    label = name or f"{style}-{rows}x{cols}-s{seed}"
    salt = zlib.crc32(style.encode())
    fallback: GridMap | None = None
    for attempt in range(ATTEMPTS):
        rng = np.random.default_rng([int(seed) & 0xFFFFFFFF, salt, attempt])
        layout = _flipped(_LAYOUTS[style](rows, cols, rng, attempt), rng)
        walls = _connect(layout.walls | _bordered(rows, cols))
        hop = HOP if attempt < ATTEMPTS // 2 else HOP - 4
        placed = _place(walls, layout.anchors, max_via, hop)
        if placed is None:
            continue
        start, goal, others = placed
        repaired = reachable(
            _named(label, walls, start, goal, others),
            walls,
            max_via,
            clearance,
            option_range,
            speed,
        )
        if repaired is None:
            continue
        gmap, model = repaired
        validate(gmap, source=f"generate_styled_map({style!r}, {rows}, {cols}, {seed})")
        if attempt >= DIRECT_ATTEMPTS or not _direct(model):
            return gmap
        fallback = fallback or gmap
    if fallback is not None:
        return fallback
    raise ValueError(
        f"map style {style!r} found no {rows}x{cols} map (seed {seed}) whose route fits "
        f"max_via={max_via} via points; raise max_via"
    )


def styled_maps(
    styles: Sequence[str],
    count_per_style: int,
    size_range: tuple[int, int],
    first_seed: int,
    max_via: int = 16,
) -> list[GridMap]:
    """``count_per_style`` maps of each style, seeds ``first_seed, first_seed + 1, ...``.

    Rows and cols are drawn independently in ``size_range`` (inclusive) from the seed and the
    style, and differ whenever the range allows, so most maps are not square. Names are
    ``<style>-<rows>x<cols>-s<seed>``. Same arguments, same maps (the config-facing form).
    """
    lo, hi = (int(v) for v in size_range)
    if not MIN_SIDE <= lo <= hi <= MAX_SIDE:
        raise ValueError(f"size_range {size_range!r} must lie within [{MIN_SIDE}, {MAX_SIDE}]")
    if count_per_style < 0:
        raise ValueError(f"count_per_style must be >= 0, got {count_per_style}")
    unknown = [s for s in styles if s not in _LAYOUTS]
    if unknown:
        raise ValueError(f"unknown map style(s) {unknown}; known: {', '.join(STYLES)}")
    out: list[GridMap] = []
    for style in styles:
        for k in range(count_per_style):
            seed = first_seed + k
            rng = np.random.default_rng([seed & 0xFFFFFFFF, zlib.crc32(style.encode()), 999])
            rows, cols = (int(v) for v in rng.integers(lo, hi + 1, 2))
            if rows == cols and lo < hi:
                cols = cols + 1 if cols < hi else cols - 1
            out.append(generate_styled_map(style, rows, cols, seed, max_via=max_via))
    return out


# ------------------------------------------------------------------------------ the world

MAX_DOOR_SPAN = 8
"""Widest passage (free cells across, wall to wall) :func:`furnish` puts a door in."""
DOOR_VIA_GAP = 2.5
"""Fewest cells between a door cell and a via point, so a shut door leaves its via points
safe at clearance 1.0 (and never sits on one)."""


def _route_cells(gmap: GridMap, model: OptionModel, gamma: float = 0.99) -> np.ndarray:
    """The cells along the task-optimal option route from ``start``, in order."""
    rollout = greedy_rollout(model, task_q_values(model, gamma), model.start, gamma)
    pieces = [
        model.paths[(s, a)] for s, a in zip(rollout.states[:-1], rollout.actions, strict=True)
    ]
    cells = np.floor(np.vstack(pieces) + 0.5).astype(np.int64)
    keep = np.ones(len(cells), dtype=bool)
    keep[1:] = (np.diff(cells, axis=0) != 0).any(axis=1)
    return cells[keep]


def _span(walls: np.ndarray, cell: np.ndarray, axis: int) -> list[Cell] | None:
    """Free cells through ``cell`` along ``axis`` up to the walls on both sides, ``None`` when
    wider than :data:`MAX_DOOR_SPAN`."""
    step = np.eye(2, dtype=np.int64)[axis]
    out = [(int(cell[0]), int(cell[1]))]
    for sign in (1, -1):
        here = cell + sign * step
        while 0 <= here[0] < walls.shape[0] and 0 <= here[1] < walls.shape[1]:
            if walls[here[0], here[1]]:
                break
            out.append((int(here[0]), int(here[1])))
            if len(out) > MAX_DOOR_SPAN:
                return None
            here = here + sign * step
        else:
            return None  # open to the edge: not a passage
    return out


def furnish(gmap: GridMap, seed: int, *, doors: int = 1, rugs: int = 2) -> GridMap:
    """``gmap`` with a world: up to ``doors`` doors across the narrowest passages of its
    task-optimal route (wall to wall, at most :data:`MAX_DOOR_SPAN` cells, at least
    :data:`DOOR_VIA_GAP` from every via point, ten route cells apart, and only where the
    options go round them: with the doors shut the goal stays reachable from every via point
    at the defaults of ``ugrl.config.EnvConfig``) and ``rugs`` discs of
    slow floor (radius 2..3), the first on the route, the others anywhere on free floor.
    Same arguments, same map; the plan (walls, via points) is ``gmap``'s own."""
    rng = np.random.default_rng([int(seed) & 0xFFFFFFFF, zlib.crc32(b"world")])
    model = build_option_model(gmap)
    route = _route_cells(gmap, model)
    vias = np.array(list(gmap.via_points.values()), dtype=np.float64)
    door_mask = np.zeros(gmap.shape, dtype=bool)
    candidates = []
    for i in range(2, len(route) - 2):
        heading = np.abs(route[i + 2] - route[i - 2])
        span = _span(gmap.walls, route[i], int(heading[0] >= heading[1]))
        if span is None or gmap.zones[tuple(np.array(span).T)].any():
            continue
        gap = np.hypot(*(np.array(span, dtype=np.float64)[:, None, :] - vias[None]).T).min()
        if gap >= DOOR_VIA_GAP:
            candidates.append((len(span), i, span))
    taken: list[int] = []
    spans: list[list[Cell]] = []
    cells = tuple(np.array(list(gmap.via_points.values())).T)
    for _, i, span in sorted(candidates):
        if len(taken) >= doors or any(abs(i - j) < 10 for j in taken):
            continue
        trial = door_mask.copy()
        trial[tuple(np.array(span).T)] = True
        labels, _ = ndimage.label(~(gmap.walls | trial))
        if len(set(labels[cells].tolist())) == 1:  # every via point goes round it when shut
            taken.append(i)
            spans.append(span)
            door_mask = trial
    rr, cc = np.indices(gmap.shape)
    slow = np.zeros(gmap.shape, dtype=bool)
    free = np.argwhere(~(gmap.walls | door_mask))
    for k in range(rugs):
        if k == 0:
            centre = route[int(rng.integers(len(route) // 4, max(len(route) * 3 // 4, 1) + 1))]
        else:
            centre = free[int(rng.integers(len(free)))]
        radius = float(rng.uniform(2.0, 3.0))
        slow |= np.hypot(rr - centre[0], cc - centre[1]) <= radius
    while True:
        door_mask = np.zeros(gmap.shape, dtype=bool)
        for span in spans:
            door_mask[tuple(np.array(span).T)] = True
        out = GridMap(
            name=f"{gmap.name}-world",
            walls=gmap.walls,
            via_points=dict(gmap.via_points),
            start=gmap.start,
            goal=gmap.goal,
            zones=gmap.zones,
            slow=slow & ~(gmap.walls | gmap.zones | door_mask),
            doors=door_mask,
        )
        validate(out, source=f"furnish({gmap.name!r}, {seed})")
        world = World(out, model, 1.0, 1.0, WorldSettings())
        if not spans or np.isfinite(world.exact.durations(0.99)).all():
            return out  # the options go round every door from every via point
        spans.pop()


def slow_route(gmap: GridMap, cover: float, width: float = 1.5) -> GridMap:
    """``gmap`` with slow floor laid along the middle ``cover`` of its plan's task-optimal
    route from ``start`` (the free cells within ``width`` of it): a map built so that the
    floor plan's best route is wrong, where the world's optimum may go round. Named
    ``<name>-rug<percent>``; ``cover`` 0 gives ``gmap`` itself."""
    if not 0.0 <= cover <= 1.0:
        raise ValueError(f"slow_route: cover must be in [0, 1], got {cover}")
    if cover == 0.0:
        return gmap
    route = _route_cells(gmap, build_option_model(gmap))
    lo = int(len(route) * (1.0 - cover) / 2.0)
    middle = route[lo : max(len(route) - lo, lo + 1)]
    rr, cc = np.indices(gmap.shape)
    near = np.zeros(gmap.shape, dtype=bool)
    for r, c in middle:
        near |= np.hypot(rr - r, cc - c) <= width
    out = dataclasses.replace(
        gmap,
        name=f"{gmap.name}-rug{round(cover * 100)}",
        slow=gmap.slow | (near & ~(gmap.walls | gmap.zones | gmap.doors)),
    )
    validate(out, source=f"slow_route({gmap.name!r}, {cover})")
    return out


@functools.lru_cache(maxsize=1024)
def generate_world_map(
    style: str, rows: int, cols: int, seed: int, *, max_via: int = 16, doors: int = 1, rugs: int = 2
) -> GridMap:
    """The styled map of these arguments (:func:`generate_styled_map`) with slow floor and
    doors (:func:`furnish`), named ``<style>-<rows>x<cols>-s<seed>-world``."""
    return furnish(
        generate_styled_map(style, rows, cols, seed, max_via=max_via), seed, doors=doors, rugs=rugs
    )
