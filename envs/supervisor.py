"""The safety supervisor: the paper's a-priori safety constraints.

The robot must never collide with a wall and must keep a clearance from walls. Both
controllers plan inside the supervisor's safe set, and every path (and every joystick-style
user command) is checked here before it is executed. When a command breaks a constraint
the supervisor overrides it (refuses it or stops it short) and says why, so the user and the
logs can be told what happened.

The rule (``docs/architecture.md``): a cell is *safe* when the Euclidean distance from its
centre to the nearest wall cell centre is strictly greater than ``clearance``; everything
outside the grid is a wall; a continuous ``(row, col)`` point is safe when the cell it
rounds to is safe.
"""

from __future__ import annotations

import math
from collections.abc import Callable
from dataclasses import dataclass

import numpy as np
from numba import njit
from scipy import ndimage

#: Longest step (in cells) between two points the supervisor checks along a path. A
#: quarter cell means no cell a segment passes through the middle of can be skipped.
MAX_CHECK_STEP = 0.25


@dataclass(frozen=True)
class Verdict:
    """The supervisor's judgement of a path.

    :param ok: ``True`` when every point of the (densely sampled) path is safe.
    :param reason: human-readable explanation; names the first unsafe point when not ok.
    :param index: where the first unsafe point is: on the segment ``path[index] ->
        path[index + 1]`` or ``path[index]`` itself; ``None`` when ok (or, for a
        controller's verdict, when there is no path to point into).
    """

    ok: bool
    reason: str
    index: int | None


@dataclass(frozen=True)
class Motion:
    """What the supervisor lets a joystick-style command do.

    :param path: ``(k, 2)`` float64 points actually allowed, starting at the start point.
    :param refused: not even the first step was safe (``path`` is just the start).
    :param corrected: the motion was stopped short of the commanded distance.
    :param reason: why it was refused or corrected (or that it was within the limits).
    """

    path: np.ndarray
    refused: bool
    corrected: bool
    reason: str


def round_cells(points: np.ndarray) -> np.ndarray:
    """Cells (int64 ``(k, 2)``) that continuous points round to (halves round up)."""
    return np.floor(np.asarray(points, dtype=np.float64) + 0.5).astype(np.int64)


def densify(path: np.ndarray, max_step: float = MAX_CHECK_STEP) -> tuple[np.ndarray, np.ndarray]:
    """Sample every segment of ``path`` at ``<= max_step`` cells.

    Returns the dense points and, for each one, the index of the path vertex that starts
    its segment (the last vertex has its own index), so a failure can be traced back.
    This is the sampling :meth:`SafetySupervisor.check_path` walks point by point, with the
    same arithmetic, without building the arrays (tests compare the two).
    """
    pts = np.asarray(path, dtype=np.float64)
    if len(pts) == 1:
        return pts.copy(), np.zeros(1, dtype=np.int64)
    seg = np.diff(pts, axis=0)
    n = np.maximum(1, np.ceil(np.hypot(seg[:, 0], seg[:, 1]) / max_step).astype(np.int64))
    seg_of = np.repeat(np.arange(len(seg)), n)
    starts = np.concatenate([[0], np.cumsum(n)[:-1]])
    t = (np.arange(int(n.sum())) - np.repeat(starts, n)) / np.repeat(n, n)
    dense = pts[seg_of] + t[:, None] * seg[seg_of]
    dense = np.vstack([dense, pts[-1:]])
    return dense, np.append(seg_of, len(pts) - 1)


def _first_unsafe_rows(
    pts: np.ndarray, safe: np.ndarray, max_step: float
) -> tuple[int, float, float]:
    """The first point of ``densify(pts, max_step)`` whose cell is not ``safe``: its segment
    index and the point, or ``(-1, 0, 0)`` when every point is safe.

    Point ``j`` of a segment split in ``n`` is ``p + (j / n) * (q - p)``, rounded to a cell
    by ``floor(x + 0.5)``, as in :func:`densify` and :func:`round_cells`.
    """
    rows, cols = safe.shape
    last = len(pts) - 1
    for i in range(last + 1):
        r, c = pts[i, 0], pts[i, 1]  # the last vertex is a point as it is (its sign of 0 too)
        dr = dc = 0.0
        n = 1
        if i < last:
            dr, dc = pts[i + 1, 0] - pts[i, 0], pts[i + 1, 1] - pts[i, 1]
            n = max(1, math.ceil(math.hypot(dr, dc) / max_step))
        for j in range(n):
            if i < last:
                t = j / n
                r, c = pts[i, 0] + t * dr, pts[i, 1] + t * dc
            cr, cc = math.floor(r + 0.5), math.floor(c + 0.5)
            if not (0 <= cr < rows and 0 <= cc < cols and safe[cr, cc]):
                return i, r, c
    return -1, 0.0, 0.0


#: Compiled once per machine (``cache=True``): a check costs microseconds, not the ~15 NumPy
#: calls of building the dense arrays (option models check tens of thousands of paths).
_first_unsafe: Callable[[np.ndarray, np.ndarray, float], tuple[int, float, float]] = njit(
    cache=True
)(_first_unsafe_rows)


def _fmt_point(p: np.ndarray) -> str:
    return f"({round(float(p[0]), 3)}, {round(float(p[1]), 3)})"


class SafetySupervisor:
    """Enforces collision-freedom and wall clearance on paths and user commands.

    :param walls: ``bool`` occupancy grid, ``True`` for an obstacle.
    :param clearance: required distance (cells, ``>= 0``) from a cell centre to the
        nearest wall cell centre; a cell is safe when its distance is strictly greater.

    Attributes: ``walls``; ``clearance``; ``distance`` (float64, distance from each cell
    centre to the nearest wall cell centre, outside-the-grid counted as walls); ``safe``
    (``bool``, ``distance > clearance``).
    """

    def __init__(self, walls: np.ndarray, clearance: float) -> None:
        walls = np.asarray(walls)
        if walls.ndim != 2 or walls.dtype != np.bool_:
            raise ValueError(
                f"walls must be a 2-D bool array, got dtype {walls.dtype} shape {walls.shape}"
            )
        if not math.isfinite(clearance) or clearance < 0:
            raise ValueError(f"clearance must be finite and >= 0 cells, got {clearance!r}")
        self.walls = walls
        self.clearance = float(clearance)
        # One ring of padding is enough: cells further out are further from every centre.
        padded = np.pad(walls, 1, constant_values=True)
        self.distance: np.ndarray = ndimage.distance_transform_edt(~padded)[1:-1, 1:-1]
        self.safe: np.ndarray = self.distance > self.clearance

    @property
    def shape(self) -> tuple[int, int]:
        return (int(self.walls.shape[0]), int(self.walls.shape[1]))

    def _safe_mask(self, cells: np.ndarray) -> np.ndarray:
        rows, cols = self.shape
        inside = (
            (cells[:, 0] >= 0) & (cells[:, 0] < rows) & (cells[:, 1] >= 0) & (cells[:, 1] < cols)
        )
        ok = np.zeros(len(cells), dtype=bool)
        ok[inside] = self.safe[cells[inside, 0], cells[inside, 1]]
        return ok

    def is_safe(self, point: np.ndarray | tuple[float, float]) -> bool:
        """Whether a continuous ``(row, col)`` point is safe (its rounded cell is)."""
        p = np.asarray(point, dtype=np.float64).reshape(1, 2)
        if not np.isfinite(p).all():
            return False
        return _first_unsafe(p, self.safe, MAX_CHECK_STEP)[0] < 0  # a one-point path

    def explain(self, point: np.ndarray | tuple[float, float]) -> str:
        """Why a point is unsafe (collision or clearance), or that it is safe."""
        p = np.asarray(point, dtype=np.float64).reshape(2)
        r, c = (int(v) for v in round_cells(p[None])[0])
        rows, cols = self.shape
        where = _fmt_point(p)
        if not (0 <= r < rows and 0 <= c < cols):
            return f"collision at {where}: cell ({r}, {c}) is outside the map"
        if self.walls[r, c]:
            return f"collision at {where}: cell ({r}, {c}) is a wall"
        d = float(self.distance[r, c])
        if d <= self.clearance:
            return (
                f"clearance violated at {where}: {d:.3g} cells from a wall, "
                f"need > {self.clearance!r}"
            )
        return f"{where} is safe: {d:.3g} cells from a wall, need > {self.clearance!r}"

    def check_path(self, path: np.ndarray) -> Verdict:
        """Check a path densely (every segment sampled at <= 0.25 cells)."""
        pts = np.asarray(path, dtype=np.float64)
        if pts.ndim != 2 or pts.shape[1] != 2 or len(pts) == 0:
            raise ValueError(f"path must be a non-empty (k, 2) array, got shape {pts.shape}")
        if not np.all(np.isfinite(pts)):
            bad = int(np.flatnonzero(~np.all(np.isfinite(pts), axis=1))[0])
            return Verdict(False, f"path point {bad} is not finite: {pts[bad].tolist()}", bad)
        seg, r, c = _first_unsafe(np.ascontiguousarray(pts), self.safe, MAX_CHECK_STEP)
        if seg < 0:
            return Verdict(
                True, f"path is collision-free with clearance > {self.clearance!r}", None
            )
        return Verdict(False, self.explain(np.array([r, c])), int(seg))

    def limit_motion(
        self,
        start: np.ndarray | tuple[float, float],
        direction: np.ndarray | tuple[float, float],
        distance: float,
    ) -> Motion:
        """Execute a joystick-style command only as far as it stays safe.

        Moves from ``start`` along ``direction`` (normalised here) for ``distance`` cells in
        steps of <= 0.25 and stops at the last safe point before the first unsafe one.
        """
        d = np.asarray(direction, dtype=np.float64).reshape(2)
        norm = float(np.hypot(d[0], d[1]))
        if not np.all(np.isfinite(d)) or norm == 0.0:
            raise ValueError(f"direction must be a finite non-zero (row, col) vector, got {d}")
        if not math.isfinite(distance) or distance <= 0:
            raise ValueError(f"distance must be finite and > 0 cells, got {distance!r}")
        p0 = np.asarray(start, dtype=np.float64).reshape(2)
        if not np.all(np.isfinite(p0)):
            raise ValueError(f"start must be a finite (row, col) point, got {p0}")
        n = max(1, math.ceil(distance / MAX_CHECK_STEP))
        pts = p0 + (np.arange(n + 1) / n * distance)[:, None] * (d / norm)
        ok = self._safe_mask(round_cells(pts))
        if ok.all():
            return Motion(pts, False, False, "command within the safety limits")
        first = int(np.argmin(ok))
        why = self.explain(pts[first])
        if first == 0:
            return Motion(pts[:1], True, False, f"command refused: start is unsafe: {why}")
        if first == 1:
            return Motion(pts[:1], True, False, f"command refused: {why}")
        done = distance * (first - 1) / n
        return Motion(
            pts[:first],
            False,
            True,
            f"command stopped after {done:.3g} of {distance:.3g} cells: {why}",
        )
