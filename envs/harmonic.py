"""The harmonic potential-field controller (Connolly & Grupen 1993).

A harmonic function over free space has no local extrema, so following its gradient from
any free cell reaches the target: the controller is complete on a grid. We solve Laplace's
equation over the free (safe) cells with Dirichlet boundaries ``u = 0`` on walls/unsafe
cells and ``u = 1`` at the target (``u = 1 - phi`` of the textbook form, walls 1, target 0)
and climb ``log u``.

Why this form (measured, see ``envs/harmonic_bench.py``):

* In long corridors ``u`` decays exponentially with path length. The textbook ``phi``
  rounds to exactly 1.0 in float64 a few hundred cells from the target, leaving plateaus
  where greedy descent stops. ``u`` itself keeps its *relative* accuracy under a sparse
  direct LU (residual-based solvers -- SOR, CG, AMG -- do not: they turn tiny values into
  noise), so ascending ``log u`` works until ``u`` underflows.
* Past ``rescale_below`` (1e-200) the same factors are used again, in log space
  (``envs.log_triangular``): ``A`` is an M-matrix factorised without pivoting, so every
  step of forward and back substitution adds positive terms; carried as a mantissa and a
  power of two they give ``log u`` exactly (to rounding) even where ``u`` is 1e-1000 or
  smaller, at the cost of one more pass over the factors, with no re-solve and no new
  factorisation. Once a map has needed it, its later targets are solved in log space
  first, and the linear solve is skipped where ``u`` falls far below its range (the range
  test would reject it anyway: the same answer whatever order targets come in).
* One factorisation per map: with ``A`` the 5-point Dirichlet Laplacian over all free cells
  (walls grounded), ``x = A^{-1} e_t`` is harmonic at every free cell except ``t``, so
  ``u = x / x_t`` is exactly the harmonic function with ``u(t) = 1``. One ``splu`` of ``A``
  serves every target, in linear and in log space.

Ascent is over 8-neighbours (a diagonal only when both orthogonal neighbours are free, so
the diagonal never cuts a corner), the gain divided by the step length. Every non-target
cell of a harmonic function has a neighbour with strictly larger ``u``, so each step
strictly increases ``u`` and the ascent ends at the target.
"""

from __future__ import annotations

import math
import operator
import time
from collections.abc import Callable, Sequence

import numpy as np
from numba import njit
from scipy import ndimage, sparse
from scipy.sparse.linalg import SuperLU, splu

from envs.log_triangular import LogTriangularSolver
from envs.maps import Cell
from envs.supervisor import SafetySupervisor, Verdict

#: The 8 ascent moves, orthogonal first (ties go to the first, i.e. the shorter, move).
MOVES: tuple[tuple[int, int], ...] = (
    (-1, 0),
    (1, 0),
    (0, -1),
    (0, 1),
    (-1, -1),
    (-1, 1),
    (1, -1),
    (1, 1),
)


_LINEAR_SLACK = math.log(1e10)
"""How far (in ``log u``) below ``rescale_below`` the log-space minimum must lie for the linear
solve to be skipped: its relative error is far below 1e10 there, so ``u`` it would give is
below ``rescale_below`` too and the range test would pick the log-space solve anyway."""


def _as_cell(cell: Sequence[int] | np.ndarray) -> Cell:
    r, c = cell
    return (operator.index(r), operator.index(c))


def _inside(cell: Cell, shape: tuple[int, ...]) -> bool:
    return 0 <= cell[0] < shape[0] and 0 <= cell[1] < shape[1]


def _neighbour_sum(grid: np.ndarray) -> np.ndarray:
    """Sum of the 4 neighbours of every cell (zero outside the grid)."""
    p = np.pad(grid, 1)
    return p[:-2, 1:-1] + p[2:, 1:-1] + p[1:-1, :-2] + p[1:-1, 2:]


def laplacian(mask: np.ndarray) -> tuple[sparse.csc_matrix, np.ndarray]:
    """5-point Dirichlet Laplacian over the ``True`` cells of ``mask`` (others grounded).

    Returns the ``(n, n)`` matrix (diagonal 4, -1 per neighbour inside the mask) and the
    grid of unknown indices (-1 outside the mask). It is an M-matrix, nonsingular as long as
    every connected region touches a grounded cell, which the grid's outside guarantees.
    """
    n = int(mask.sum())
    idx = np.full(mask.shape, -1, dtype=np.int64)
    idx[mask] = np.arange(n)
    h = mask[:, :-1] & mask[:, 1:]
    v = mask[:-1, :] & mask[1:, :]
    a = np.concatenate([idx[:, :-1][h], idx[:-1, :][v]])
    b = np.concatenate([idx[:, 1:][h], idx[1:, :][v]])
    diag = np.arange(n)
    rows = np.concatenate([diag, a, b])
    cols = np.concatenate([diag, b, a])
    vals = np.concatenate([np.full(n, 4.0), np.full(2 * len(a), -1.0)])
    return sparse.csc_matrix((vals, (rows, cols)), shape=(n, n)), idx


def splu_laplacian(matrix: sparse.csc_matrix) -> SuperLU:
    """Sparse direct LU, fill-reducing order for a symmetric pattern, no pivoting needed.

    The Laplacian is a diagonally dominant M-matrix, so diagonal pivots are stable and
    keep the symmetric ordering intact.
    """
    return splu(
        matrix,
        permc_spec="MMD_AT_PLUS_A",
        diag_pivot_thresh=0.0,
        options={"SymmetricMode": True},
    )


def harmonic_direct(free: np.ndarray, target: Cell) -> np.ndarray:
    """Reference per-target solve: ``u`` with ``u(target) = 1``, 0 on non-free cells.

    Solves the Dirichlet problem on ``free`` minus the target directly (one LU per target).
    Accurate until underflow; used to verify :class:`HarmonicPlanner`.
    """
    t = _as_cell(target)
    if not (_inside(t, free.shape) and free[t]):
        raise ValueError(f"target {t} is not a free cell")
    mask = free.copy()
    mask[t] = False
    source = np.zeros(free.shape)
    source[t] = 1.0
    a, _ = laplacian(mask)
    u = np.zeros(free.shape)
    if a.shape[0]:
        u[mask] = splu_laplacian(a).solve(_neighbour_sum(source)[mask])
    u[t] = 1.0
    return u


def ascent_successors(log_u: np.ndarray, free: np.ndarray) -> np.ndarray:
    """Steepest-ascent successor of every cell (flat index; -1 where no move increases u).

    The gain of a move is the increase of ``log u`` divided by the step length (1 or
    sqrt 2); a diagonal is allowed only when both orthogonal neighbours are free. Cells that
    are not free or have ``log u = -inf`` have no successor, and nothing moves onto them.
    """
    centre = np.where(free & np.isfinite(log_u), log_u, -np.inf)
    out = np.empty(free.size, dtype=np.int64)
    _successors(centre, np.ascontiguousarray(free), _MOVE_STEPS, _MOVE_LENGTHS, out)
    return out


_MOVE_STEPS = np.array(MOVES, dtype=np.int64)
_MOVE_LENGTHS = np.array([math.hypot(dr, dc) for dr, dc in MOVES])


def _successors_rows(
    centre: np.ndarray, free: np.ndarray, steps: np.ndarray, lengths: np.ndarray, out: np.ndarray
) -> None:
    """In place, :func:`ascent_successors` with ``centre`` its ``log u`` (``-inf`` off the
    free cells): moves tried in ``steps`` order, a later one kept only when strictly better."""
    rows, cols = centre.shape
    for r in range(rows):
        for c in range(cols):
            here = centre[r, c]
            best_gain = -np.inf
            best = -1
            if np.isfinite(here):
                for m in range(len(steps)):
                    dr, dc = steps[m, 0], steps[m, 1]
                    rr, cc = r + dr, c + dc
                    if not (0 <= rr < rows and 0 <= cc < cols) or not np.isfinite(centre[rr, cc]):
                        continue
                    if dr != 0 and dc != 0 and not (free[rr, c] and free[r, cc]):
                        continue
                    gain = (centre[rr, cc] - here) / lengths[m]
                    if gain > best_gain:
                        best_gain = gain
                        best = rr * cols + cc
            out[r * cols + c] = best if best_gain > 0 else -1


#: Compiled once per machine (``cache=True``): one pass over the cells per target, where the
#: NumPy form takes a dozen whole-grid arrays per move.
_successors: Callable[..., None] = njit(cache=True)(_successors_rows)


def reach_mask(successors: np.ndarray, target: Cell, shape: tuple[int, int]) -> np.ndarray:
    """``bool`` grid of the cells whose ascent (following ``successors``) ends at ``target``.

    Pointer doubling: ``O(N log L)`` for paths of length ``L``, no Python loop per cell.
    """
    n = shape[0] * shape[1]
    home = np.arange(n, dtype=np.int64)
    nxt = np.where(successors >= 0, successors, home)
    while True:
        jumped = nxt[nxt]
        if np.array_equal(jumped, nxt):
            break
        nxt = jumped
    return (nxt == target[0] * shape[1] + target[1]).reshape(shape)


def _ascend_rows(successors: np.ndarray, start: int, goal: int) -> np.ndarray:
    """Flat cells from ``start`` along ``successors`` up to ``goal``; when the ascent stalls
    (no successor, or more steps than cells) they end at the last cell reached instead."""
    cells = np.empty(successors.size + 1, dtype=np.int64)
    cells[0] = start
    k = 1
    cur = start
    while cur != goal:
        nxt = successors[cur]
        if nxt < 0 or k > successors.size:
            break
        cells[k] = nxt
        k += 1
        cur = nxt
    return cells[:k].copy()


#: Compiled once per machine (``cache=True``): option models follow tens of thousands of
#: ascents, a Python step per cell each.
_ascend: Callable[[np.ndarray, int, int], np.ndarray] = njit(cache=True)(_ascend_rows)


class HarmonicPlanner:
    """Harmonic potentials and their ascent paths on one map, one factorisation per map.

    :param free: ``bool`` mask of the cells the robot may occupy (the supervisor's safe set).
    :param rescale_below: where ``u`` falls below this the potential is solved in log space
        (the linear solve's relative accuracy is not trusted further down).

    ``log_potential`` and the ascent successors are cached per target (read-only arrays).
    ``levels[target]`` counts the factors of ``1 / rescale_below`` that ``u`` spans beyond
    the first (how many rescaled re-solves a linear solver would need; 0: the linear solve
    was enough); ``factor_seconds`` is the time of the one factorisation.
    """

    def __init__(self, free: np.ndarray, rescale_below: float = 1e-200) -> None:
        free = np.asarray(free)
        if free.ndim != 2 or free.dtype != np.bool_:
            raise ValueError(f"free must be a 2-D bool array, got {free.dtype} {free.shape}")
        if not 0.0 < rescale_below < 1e-3:
            raise ValueError(f"rescale_below must be in (0, 1e-3), got {rescale_below!r}")
        self.free = free.copy()
        self.free.setflags(write=False)
        self.rescale_below = float(rescale_below)
        self._log_scale = -math.log(self.rescale_below)
        labels, _ = ndimage.label(self.free)  # 4-connectivity, as the Laplacian's
        self.labels: np.ndarray = labels
        self.factor_seconds: float | None = None
        self.levels: dict[Cell, int] = {}
        self._lu: SuperLU | None = None
        self._log_solver: LogTriangularSolver | None = None
        self.log_prepare_seconds: float | None = None
        self._index: np.ndarray | None = None
        self._log_cache: dict[Cell, np.ndarray] = {}
        self._succ_cache: dict[Cell, np.ndarray] = {}

    @property
    def shape(self) -> tuple[int, int]:
        return (int(self.free.shape[0]), int(self.free.shape[1]))

    def factorize(self) -> None:
        """Factorise the Laplacian over all free cells (once; later calls do nothing)."""
        if self._lu is not None:
            return
        t0 = time.perf_counter()
        a, self._index = laplacian(self.free)
        self._lu = splu_laplacian(a)
        self.factor_seconds = time.perf_counter() - t0

    def prepare_log_space(self) -> LogTriangularSolver:
        """The factors in log space (once per map, on the first target that needs them;
        ``log_prepare_seconds`` is its time)."""
        if self._log_solver is None:
            self.factorize()
            assert self._lu is not None
            t0 = time.perf_counter()
            self._log_solver = LogTriangularSolver.from_lu(self._lu)
            self.log_prepare_seconds = time.perf_counter() - t0
        return self._log_solver

    def _check_target(self, target: Sequence[int] | np.ndarray) -> Cell:
        t = _as_cell(target)
        if not (_inside(t, self.shape) and self.free[t]):
            raise ValueError(f"target {t} is not a free cell of the {self.shape} map")
        return t

    def log_potential(self, target: Sequence[int] | np.ndarray) -> np.ndarray:
        """``log u`` for ``target`` (float64 grid, 0 at the target, -inf off its component)."""
        t = self._check_target(target)
        cached = self._log_cache.get(t)
        if cached is not None:
            return cached
        self.factorize()
        assert self._lu is not None and self._index is not None
        comp = self.labels == self.labels[t]
        e = np.zeros(self._lu.shape[0])
        e[self._index[t]] = 1.0
        in_log = None
        if self._log_solver is not None:
            # The map has needed log space: solve there first. Where u falls far below the
            # linear range, the linear solve would fail the range test too: it is skipped
            # (the same answer either way, without its cost).
            in_log = self._log_space(e, comp, t)
        if in_log is not None and in_log.min() < -self._log_scale - _LINEAR_SLACK:
            values, logged = in_log, True
        else:
            u = self._linear(e, comp, t)
            logged = not np.all(u >= self.rescale_below)
            if logged:  # u falls below the linear solve's range: the same factors, in log space
                values = self._log_space(e, comp, t) if in_log is None else in_log
            else:
                values = np.log(u)
        level = max(1, math.ceil(-float(values.min()) / self._log_scale) - 1) if logged else 0
        log_u = np.full(self.shape, -np.inf)
        log_u[comp] = values
        log_u.setflags(write=False)
        self.levels[t] = level
        self._log_cache[t] = log_u
        return log_u

    def _linear(self, e: np.ndarray, comp: np.ndarray, t: Cell) -> np.ndarray:
        """``u`` over ``t``'s component (``comp``) from the linear solve of ``A x = e``."""
        assert self._lu is not None
        x = np.zeros(self.shape)
        x[self.free] = self._lu.solve(e)
        return x[comp] / x[t]

    def _log_space(self, e: np.ndarray, comp: np.ndarray, t: Cell) -> np.ndarray:
        """``log u`` over ``t``'s component from the log-space solve of ``A x = e``."""
        log_x = np.full(self.shape, -np.inf)
        log_x[self.free] = self.prepare_log_space().solve(e)
        values = log_x[comp] - log_x[t]
        if not np.all(np.isfinite(values)):
            raise RuntimeError(f"harmonic log-space solve lost cells of target {t}")
        return values

    def successors(self, target: Sequence[int] | np.ndarray) -> np.ndarray:
        """Flat steepest-ascent successor of every cell for ``target`` (cached, read-only)."""
        t = self._check_target(target)
        cached = self._succ_cache.get(t)
        if cached is None:
            cached = ascent_successors(self.log_potential(t), self.free)
            cached.setflags(write=False)
            self._succ_cache[t] = cached
        return cached

    def forget(self, target: Sequence[int] | np.ndarray) -> None:
        """Drop the cached potential and successors of ``target`` (16 bytes a cell: 16 MB a
        target on a 1000x1000 map), once no more paths to it are wanted; the factors and
        the log-space state stay."""
        t = _as_cell(target)
        self._log_cache.pop(t, None)
        self._succ_cache.pop(t, None)

    def reach_mask(self, target: Sequence[int] | np.ndarray) -> np.ndarray:
        """``bool`` grid of the cells whose ascent reaches ``target``."""
        t = self._check_target(target)
        return reach_mask(self.successors(t), t, self.shape)

    def path(
        self, start: Sequence[int] | np.ndarray, target: Sequence[int] | np.ndarray
    ) -> np.ndarray | None:
        """Ascent path from ``start`` to ``target`` (``(k, 2)`` float64 cells, inclusive).

        ``None`` when either cell is not free or they are not connected.
        """
        s, t = _as_cell(start), _as_cell(target)
        if not (_inside(s, self.shape) and _inside(t, self.shape)):
            return None
        if not (self.free[s] and self.free[t]) or self.labels[s] != self.labels[t]:
            return None
        cols = self.shape[1]
        goal = t[0] * cols + t[1]
        flat = _ascend(self.successors(t), s[0] * cols + s[1], goal)
        if flat[-1] != goal:
            r, c = divmod(int(flat[-1]), cols)
            raise RuntimeError(f"harmonic ascent to {t} stalled at ({r}, {c})")
        return np.stack([flat // cols, flat % cols], axis=1).astype(np.float64)


class HarmonicController:
    """Harmonic motion planned in the supervisor's safe set and checked by the supervisor."""

    def __init__(self, supervisor: SafetySupervisor, rescale_below: float = 1e-200) -> None:
        self.supervisor = supervisor
        self.planner = HarmonicPlanner(supervisor.safe, rescale_below=rescale_below)

    def plan_with_verdict(
        self, start: Sequence[int] | np.ndarray, target: Sequence[int] | np.ndarray
    ) -> tuple[np.ndarray | None, Verdict]:
        """The path (or ``None``) together with the reason it is (not) applicable."""
        s, t = _as_cell(start), _as_cell(target)
        for name, cell in (("start", s), ("target", t)):
            if not self.supervisor.is_safe(cell):
                why = self.supervisor.explain(cell)
                return None, Verdict(False, f"{name} is not in the safe set: {why}", None)
        path = self.planner.path(s, t)
        if path is None:
            return None, Verdict(
                False, f"no harmonic path: {t} is not reachable from {s} within the safe set", None
            )
        verdict = self.supervisor.check_path(path)
        return (path if verdict.ok else None), verdict

    def plan(
        self, start: Sequence[int] | np.ndarray, target: Sequence[int] | np.ndarray
    ) -> np.ndarray | None:
        """The harmonic path when it exists and the supervisor accepts it, else ``None``."""
        return self.plan_with_verdict(start, target)[0]

    def check(
        self, start: Sequence[int] | np.ndarray, target: Sequence[int] | np.ndarray
    ) -> Verdict:
        """Why the harmonic option is (not) applicable from ``start`` to ``target``."""
        return self.plan_with_verdict(start, target)[1]
