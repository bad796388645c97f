"""Seeded floors of whole buildings: corridors with many rooms, wards, open-plan offices, wings.

:mod:`envs.map_styles` draws flats and small buildings (sides 20..48, at most ``max_via`` via
points for the deep agent's slots). Assistive robots are deployed in care homes, hospital
wards and office floors: grids of 150..1000 cells a side with hundreds of via points. This
module draws those (:data:`BUILDING_STYLES`), from blocks that real floors are made of:

* a *double-loaded corridor* (rooms on both sides of a corridor, one door each; or open bays
  with beds, in a ward), the block of ``corridor_rooms``, ``ward`` and ``wings``;
* an open floor with desk clusters and meeting rooms round it (``open_plan``).

Via points are the cells that mean something on a floor (the layout's *anchors*: corridor
junctions, the corridor in front of each door, doorways, room and bay centres, aisle
crossings), chosen by growing a tree from the goal: an anchor joins when it is within one
option's reach (:data:`envs.map_styles.HOP` cells of 4-connected path through the via-safe
set) of a via point already chosen, until the budget is spent, and ``start`` is the chosen
via point farthest from the goal. The option model (:func:`envs.smdp.build_option_model`)
then checks that the goal is reachable from every via point, and the helpers of
:mod:`envs.map_styles` (``goal_reachers``, the midpoint fix, the connection of the via-safe
set) are reused, not copied. Same arguments, same map. Description and numbers:
``docs/maps.md``, "Building floors".
"""

from __future__ import annotations

import dataclasses
import functools
import itertools
import zlib
from collections import deque
from collections.abc import Callable

import numpy as np
from scipy import ndimage

from envs.map_styles import (
    HOP,
    _bordered,
    _connect,
    _flipped,
    _Layout,
    _named,
    _safe_main,
    _splits,
    check_sides,
    reachable,
)
from envs.maps import Cell, GridMap, bfs_distances, validate

MIN_SIDE = 50
"""Smallest side :func:`generate_building` accepts (building scale is 150 and up; smaller
floors serve the scale benchmark's small end)."""
MAX_SIDE = 1000
"""Largest side :func:`generate_building` accepts."""
MIN_VIA = 8
"""Fewest via points (``start`` included) of a floor."""
MAX_VIA = 256
"""Most via points (``start`` included) of a floor."""
ATTEMPTS = 4
"""Deterministic redraws (seed-derived streams) before a style gives up on a size."""
SPACING = 4
"""Via points are at least this many cells apart (Chebyshev), so none is a near twin."""
CORRIDOR_STEP = 15
"""Anchors along corridors and halls every this many cells, so no stretch of corridor is
longer than one hop without a via point."""


def default_via(rows: int, cols: int) -> int:
    """Via points of a floor when not given: ``sqrt(rows * cols) / 4`` clipped to 50..256
    (50 at 150 a side, 250 at 1000)."""
    return int(np.clip(round(np.sqrt(rows * cols) / 4), 50, MAX_VIA))


# ------------------------------------------------------------------------------ blocks


@dataclasses.dataclass
class _Anchors:
    """The meaningful cells of a floor by kind; :meth:`ordered` gives them best first."""

    junctions: list[Cell] = dataclasses.field(default_factory=list)
    fronts: list[Cell] = dataclasses.field(default_factory=list)
    doors: list[Cell] = dataclasses.field(default_factory=list)
    rooms: list[Cell] = dataclasses.field(default_factory=list)
    corridor: list[Cell] = dataclasses.field(default_factory=list)

    def ordered(self) -> list[Cell]:
        return [*self.junctions, *self.fronts, *self.doors, *self.rooms, *self.corridor]


def _block(
    walls: np.ndarray,
    box: tuple[int, int, int, int],
    along_rows: bool,
    corridor: int,
    rng: np.random.Generator,
    anchors: _Anchors,
    bays: bool = False,
) -> None:
    """Carve a double-loaded corridor into ``box`` (``r0, c0, r1, c1`` inclusive, all wall).

    The corridor runs the box's whole length (so both ends open onto whatever is carved next
    to the box: a spine, a hall); rooms 8..14 cells wide lie on both sides, each with one
    5-cell door onto it, and one wall cell at each end of the box so that rooms open only
    onto the corridor. ``bays``: open bays (the whole width open but for a one-cell stub at
    each side) with beds (1x3 or 2x4 blocks) along the back wall, as in a hospital ward.
    ``along_rows``: the corridor runs along the box's rows (top to bottom).
    """
    r0, c0, r1, c1 = box
    view = walls[r0 : r1 + 1, c0 : c1 + 1]
    local = view.T if along_rows else view  # local frame: corridor along axis 1

    def out(r: int, c: int) -> Cell:
        return (r0 + c, c0 + r) if along_rows else (r0 + r, c0 + c)

    height, length = local.shape
    depth_a = (height - corridor - 2) // 2
    lo, hi = depth_a + 1, depth_a + corridor  # corridor rows (local)
    local[lo : hi + 1, :] = False
    mid = (lo + hi) // 2
    for c in range(CORRIDOR_STEP // 2, length, CORRIDOR_STEP):
        anchors.corridor.append(out(mid, c))
    anchors.junctions += [out(mid, 0), out(mid, length - 1)]
    for band, door_row in (((0, depth_a - 1), depth_a), ((hi + 2, height - 1), hi + 1)):
        if band[1] - band[0] < 4:
            continue
        for a, b in _splits(rng, 1, length - 2, (8, 14), (1, 1)):
            local[band[0] : band[1] + 1, a : b + 1] = False
            centre = ((band[0] + band[1]) // 2, (a + b) // 2)
            if bays:
                local[door_row, a + 1 : b] = False
                back = band[0] if door_row > band[1] else band[1]
                bed = (2, 4) if band[1] - band[0] >= 9 else (1, 3)
                for k in range(a + 1, b - bed[0], bed[0] + 3):
                    rows = (
                        slice(back, back + bed[1])
                        if back == band[0]
                        else slice(back - bed[1] + 1, back + 1)
                    )
                    local[rows, k : k + bed[0]] = True
                front = band[1] - 2 if door_row > band[1] else band[0] + 2
                centre = (front, (a + b) // 2)
            elif b - a + 1 >= 7:
                d0 = int(rng.integers(a + 1, b - 5 + 2))
                local[door_row, d0 : d0 + 5] = False
                anchors.doors.append(out(door_row, d0 + 2))
                anchors.fronts.append(out(mid, d0 + 2))
            else:
                continue
            if bays:
                anchors.fronts.append(out(mid, (a + b) // 2))
            anchors.rooms.append(out(*centre))


def _stacked(
    rows: int, cols: int, rng: np.random.Generator, attempt: int, *, bays: bool, spine_every: int
) -> _Layout:
    """Double-loaded corridor blocks stacked across the floor, one wall apart, joined by
    vertical spines at both ends and every ``spine_every`` cells between."""
    corridor = int(rng.integers(5, 8)) + (2 if bays else 0) + attempt // 2
    spine = corridor
    walls = np.ones((rows, cols), dtype=bool)
    anchors = _Anchors()
    inner = cols - 2
    n_spines = max(2, round(inner / spine_every) + 1)
    lefts = np.linspace(1, cols - 1 - spine, n_spines).round().astype(int)
    lefts += rng.integers(-spine_every // 8, spine_every // 8 + 1, n_spines) * (
        np.arange(n_spines) % (n_spines - 1) != 0
    )
    for x in lefts:
        walls[1:-1, x : x + spine] = False
        for r in range(CORRIDOR_STEP // 2, rows - 1, CORRIDOR_STEP):
            anchors.corridor.append((r, int(x) + spine // 2))
    lowest = 2 * 8 + corridor + 2
    for top, bottom in _splits(rng, 1, rows - 2, (lowest, 2 * 14 + corridor + 2), (1, 1)):
        for left, right in itertools.pairwise(lefts):
            box = (top, int(left) + spine, bottom, int(right) - 1)
            if box[3] - box[1] >= 10:
                _block(walls, box, False, corridor, rng, anchors, bays=bays)
    walls |= _bordered(rows, cols)
    return _Layout(walls, anchors.ordered())


def _corridor_rooms(rows: int, cols: int, rng: np.random.Generator, attempt: int) -> _Layout:
    """Corridors with rooms on both sides, stacked, joined by spines every 120..200 cells."""
    return _stacked(rows, cols, rng, attempt, bays=False, spine_every=int(rng.integers(120, 201)))


def _ward(rows: int, cols: int, rng: np.random.Generator, attempt: int) -> _Layout:
    """Long wards: wide corridors with open bays of beds on both sides, joined only at the
    ends (and every 400..600 cells on the longest floors)."""
    return _stacked(rows, cols, rng, attempt, bays=True, spine_every=int(rng.integers(400, 601)))


def _open_plan(rows: int, cols: int, rng: np.random.Generator, attempt: int) -> _Layout:
    """An office floor: meeting rooms along the top and bottom, solid cores (lifts, stairs)
    and clusters of desks (two rows back to back) on a jittered grid of 5..7-cell aisles."""
    walls = _bordered(rows, cols)
    anchors = _Anchors()
    depth = int(rng.integers(9, 13))
    for band, door_row in (
        ((1, depth), depth + 1),
        ((rows - 1 - depth, rows - 2), rows - 2 - depth),
    ):
        walls[door_row, 1:-1] = True
        for a, b in _splits(rng, 1, cols - 2, (9, 16), (1, 1)):
            if b + 1 < cols - 1:
                walls[band[0] : band[1] + 1, b + 1] = True
            d0 = int(rng.integers(a + 1, b - 5 + 2))
            walls[door_row, d0 : d0 + 5] = False
            anchors.doors.append((door_row, d0 + 2))
            anchors.rooms.append(((band[0] + band[1]) // 2, (a + b) // 2))
            step = 3 if door_row > band[1] else -3
            anchors.fronts.append((door_row + step, d0 + 2))
    top, bottom = depth + 2, rows - 3 - depth
    aisle = int(rng.integers(5, 8)) + attempt // 2
    desk_rows, desk_cols = 2 * int(rng.integers(1, 3)), int(rng.integers(6, 11))
    cores = np.zeros_like(walls)
    for _ in range(max(1, (rows * cols) // 90_000)):
        h, w = int(rng.integers(14, 25)), int(rng.integers(18, 33))
        if bottom - top - h - 2 * aisle < 1 or cols - w - 2 * aisle - 2 < 1:
            break
        r = int(rng.integers(top + aisle, bottom - aisle - h + 1))
        c = int(rng.integers(1 + aisle, cols - 1 - aisle - w + 1))
        cores[r : r + h, c : c + w] = True
        anchors.junctions += [
            (r - aisle // 2 - 1, c - aisle // 2 - 1),
            (r + h + aisle // 2, c + w + aisle // 2),
        ]
    keep_off = ndimage.binary_dilation(cores, iterations=aisle)
    for r in range(top + aisle, bottom - aisle - desk_rows + 2, desk_rows + aisle):
        for c in range(1 + aisle, cols - 1 - aisle - desk_cols + 1, desk_cols + aisle):
            anchors.junctions.append((r - (aisle + 1) // 2, c - (aisle + 1) // 2))
            jr, jc = (int(v) for v in rng.integers(-1, 2, 2))
            piece = (slice(r + jr, r + jr + desk_rows), slice(c + jc, c + jc + desk_cols))
            if rng.random() < 0.1 or keep_off[piece].any():
                continue
            walls[piece] = True
    walls |= cores
    return _Layout(walls, anchors.ordered())


def _wings(rows: int, cols: int, rng: np.random.Generator, attempt: int) -> _Layout:
    """Wings (double-loaded corridors) off both sides of a central hall, courtyards between
    them, and on the longest floors a second hall across the wings' far ends."""
    hall = int(rng.integers(9, 14)) + attempt // 2
    corridor = int(rng.integers(5, 8))
    walls = np.ones((rows, cols), dtype=bool)
    anchors = _Anchors()
    h0 = int(rng.integers(int(rows * 0.35), int(rows * 0.65) - hall + 1))
    walls[h0 : h0 + hall, 1:-1] = False
    mid = h0 + hall // 2
    anchors.corridor += [(mid, c) for c in range(CORRIDOR_STEP // 2, cols - 1, CORRIDOR_STEP)]
    far_halls = rows >= 400
    x = 1 + int(rng.integers(0, 6))
    while True:
        width = int(rng.integers(2 * 8 + corridor + 2, 2 * 13 + corridor + 3))
        if x + width > cols - 1:
            break
        for upper in (True, False):
            # the far halls take the outer rows; a wing's corridor opens onto both halls
            if upper:
                first = hall + 1 if far_halls else 2
                room = h0 - first
            else:
                last = rows - 2 - hall if far_halls else rows - 3
                room = last - (h0 + hall) + 1
            if room < 20:
                continue
            reach = room if far_halls else int(room * rng.uniform(0.5, 1.0))
            if upper:
                box = (h0 - reach, x, h0 - 1, x + width - 1)
            else:
                box = (h0 + hall, x, h0 + hall + reach - 1, x + width - 1)
            _block(walls, box, True, corridor, rng, anchors)
        x += width + int(rng.integers(6, 31))
    if far_halls:  # halls across the wings' far ends, one cell in from the outer wall
        for r in (1, rows - 1 - hall):
            walls[r : r + hall, 1:-1] = False
            anchors.corridor += [
                (r + hall // 2, c) for c in range(CORRIDOR_STEP // 2, cols - 1, CORRIDOR_STEP)
            ]
    walls |= _bordered(rows, cols)
    return _Layout(walls, anchors.ordered())


_LAYOUTS: dict[str, Callable[[int, int, np.random.Generator, int], _Layout]] = {
    "corridor_rooms": _corridor_rooms,
    "ward": _ward,
    "open_plan": _open_plan,
    "wings": _wings,
}

BUILDING_STYLES: tuple[str, ...] = tuple(_LAYOUTS)
"""Registered floor styles, in the order ``docs/maps.md`` shows them."""


# ------------------------------------------------------------------------ via placement


def _grow(
    walls: np.ndarray, anchors: list[Cell], n_via: int, hop: int
) -> tuple[Cell, Cell, list[Cell]] | None:
    """``(start, goal, other via cells)``, or ``None`` if fewer than :data:`MIN_VIA` fit.

    The goal is the anchor farthest from one end of the floor's diameter; ``start`` the
    anchor whose route to it fills about a third of the budget with a chain of hops (the
    farthest one on a floor small enough); then a tree grows breadth first from the chain,
    each anchor joining one chosen within ``hop`` safe-set cells. Distances are BFS through
    the via-safe set, one BFS per via point and none kept (a 1000x1000 BFS is 8 MB).
    """
    safe, dist = _safe_main(walls)
    if safe.sum() < 100:
        return None
    blocked = ~safe
    _, idx = ndimage.distance_transform_edt(~safe, return_indices=True)
    taken = np.zeros(walls.shape, dtype=bool)
    snapped: list[Cell] = []
    for r, c in anchors:
        if not (0 <= r < walls.shape[0] and 0 <= c < walls.shape[1]):
            continue
        near = (int(idx[0][r, c]), int(idx[1][r, c]))
        if abs(near[0] - r) + abs(near[1] - c) > 3 or taken[near]:
            continue
        snapped.append(near)
        taken[near] = True
    if len(snapped) < MIN_VIA:
        return None
    cells = np.array(snapped)

    def bfs(cell: Cell) -> np.ndarray:
        return bfs_distances(blocked, cell)

    def cell_of(i: int) -> Cell:
        return (int(cells[i, 0]), int(cells[i, 1]))

    from_first = bfs(snapped[0])
    end = np.unravel_index(int(np.argmax(np.where(safe, from_first, -1))), walls.shape)
    goal = int(np.argmax(bfs((int(end[0]), int(end[1])))[cells[:, 0], cells[:, 1]]))
    from_goal = bfs(cell_of(goal))
    to_goal = from_goal[cells[:, 0], cells[:, 1]]
    wanted = (hop * 2 // 3) * max(1, n_via // 3)  # a chain point every ~2/3 hop
    start = int(np.argmin(np.abs(np.where(to_goal >= 0, to_goal, 10**9) - wanted)))
    chosen_cells: list[Cell] = [cell_of(goal)]
    spaced = np.zeros(walls.shape, dtype=bool)

    def mark(cell: Cell) -> None:
        r, c = cell
        spaced[max(r - SPACING + 1, 0) : r + SPACING, max(c - SPACING + 1, 0) : c + SPACING] = True

    mark(cell_of(goal))
    # the chain from start towards the goal: the anchor in one hop that gets closest to it,
    # or, when none gets half a hop closer, the most open cell a hop along a shortest path
    chain = [cell_of(start)]
    mark(chain[0])
    while int(from_goal[chain[-1]]) > hop and len(chain) + 1 < n_via:
        here = chain[-1]
        d_here = bfs(here)
        at = d_here[cells[:, 0], cells[:, 1]]
        ok = (at > 0) & (at <= hop) & (to_goal >= 0) & (from_goal[here] - to_goal >= hop // 2)
        if ok.any():
            nxt = cell_of(int(np.flatnonzero(ok)[np.argmin(to_goal[ok])]))
        else:
            ring = (d_here == hop) & (from_goal == from_goal[here] - hop)
            options = np.argwhere(ring)
            best = int(np.argmax(dist[options[:, 0], options[:, 1]]))
            nxt = (int(options[best, 0]), int(options[best, 1]))
        chain.append(nxt)
        mark(nxt)
    if int(from_goal[chain[-1]]) > hop:
        return None
    chosen_cells += chain
    used = np.zeros(len(cells), dtype=bool)
    for cell in chosen_cells:
        used[(cells[:, 0] == cell[0]) & (cells[:, 1] == cell[1])] = True
    queue = deque(chosen_cells)
    while queue and len(chosen_cells) < n_via:
        at = bfs(queue.popleft())[cells[:, 0], cells[:, 1]]
        for j in np.flatnonzero((at > 0) & (at <= hop) & ~used):
            used[j] = True
            if spaced[cells[j, 0], cells[j, 1]]:
                continue
            chosen_cells.append(cell_of(int(j)))
            mark(chosen_cells[-1])
            queue.append(chosen_cells[-1])
            if len(chosen_cells) >= n_via:
                break
    if len(chosen_cells) < MIN_VIA:
        return None
    return chain[0], chosen_cells[0], chosen_cells[2:]


@functools.lru_cache(maxsize=64)
def generate_building(
    style: str,
    rows: int,
    cols: int,
    seed: int,
    *,
    n_via: int | None = None,
    name: str | None = None,
    option_range: float = 30.0,
    speed: float = 1.0,
) -> GridMap:
    """A seeded building floor of a named style whose goal the option model reaches from
    every via point.

    :param n_via: via points in all, ``start`` included (:data:`MIN_VIA`..:data:`MAX_VIA`;
        default :func:`default_via`). The floor has that many unless the option check drops
        a via point that no option leads on from (a few at most), or the layout has fewer
        anchors within reach.
    :param option_range: and ``speed``: those of the option model the check builds
        (clearance 1.0: every via point is farther than 1.5 cells from every wall).
    :raises ValueError: unknown style, a side outside :data:`MIN_SIDE`..:data:`MAX_SIDE`,
        ``n_via`` outside its range, or no draw that fits.
    """
    if style not in _LAYOUTS:
        raise ValueError(f"unknown building style {style!r}; known: {', '.join(BUILDING_STYLES)}")
    check_sides(f"building style {style!r}", rows, cols, MIN_SIDE, MAX_SIDE)
    rows, cols = int(rows), int(cols)
    budget = default_via(rows, cols) if n_via is None else int(n_via)
    if not MIN_VIA <= budget <= MAX_VIA:
        raise ValueError(f"n_via={budget} outside [{MIN_VIA}, {MAX_VIA}]")
    label = name or f"{style}-{rows}x{cols}-v{budget}-s{seed}"
    source = f"generate_building({style!r}, {rows}, {cols}, {seed}, n_via={budget})"
    salt = zlib.crc32(style.encode())
    for attempt in range(ATTEMPTS):
        rng = np.random.default_rng([int(seed) & 0xFFFFFFFF, salt, attempt])
        layout = _flipped(_LAYOUTS[style](rows, cols, rng, attempt), rng)
        walls = _connect(layout.walls | _bordered(rows, cols))
        placed = _grow(walls, layout.anchors, budget, HOP)
        if placed is None:
            continue
        start, goal, others = placed
        repaired = reachable(
            _named(label, walls, start, goal, others), walls, budget, 1.0, option_range, speed
        )
        if repaired is not None:
            gmap = dataclasses.replace(repaired[0], source=source)
            validate(gmap)
            return gmap
    raise ValueError(
        f"building style {style!r} found no {rows}x{cols} floor (seed {seed}) with "
        f"{budget} via points whose goal every via point reaches"
    )


def building_maps(
    styles: tuple[str, ...] | list[str],
    count_per_style: int,
    size_range: tuple[int, int],
    via_range: tuple[int, int],
    first_seed: int,
) -> list[GridMap]:
    """``count_per_style`` floors of each style, seeds ``first_seed, first_seed + 1, ...``;
    rows, cols and via points drawn from the seed and the style within ``size_range`` and
    ``via_range`` (inclusive). Same arguments, same floors (the config-facing form)."""
    lo, hi = (int(v) for v in size_range)
    vlo, vhi = (int(v) for v in via_range)
    if not MIN_SIDE <= lo <= hi <= MAX_SIDE:
        raise ValueError(f"size_range {size_range!r} must lie within [{MIN_SIDE}, {MAX_SIDE}]")
    if not MIN_VIA <= vlo <= vhi <= MAX_VIA:
        raise ValueError(f"via_range {via_range!r} must lie within [{MIN_VIA}, {MAX_VIA}]")
    unknown = [s for s in styles if s not in _LAYOUTS]
    if unknown:
        raise ValueError(
            f"unknown building style(s) {unknown}; known: {', '.join(BUILDING_STYLES)}"
        )
    out: list[GridMap] = []
    for style in styles:
        for k in range(count_per_style):
            seed = first_seed + k
            rng = np.random.default_rng([seed & 0xFFFFFFFF, zlib.crc32(style.encode()), 999])
            rows, cols = (int(v) for v in rng.integers(lo, hi + 1, 2))
            n_via = int(rng.integers(vlo, vhi + 1))
            out.append(generate_building(style, rows, cols, seed, n_via=n_via))
    return out
