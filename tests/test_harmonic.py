"""The harmonic controller: completeness on mazes, exactness of the one-factorisation
solve, the rescaled re-solves, collision-freedom, unreachable targets and the cache."""

from __future__ import annotations

import math
from typing import Any

import numpy as np
import pytest

import envs.harmonic as harmonic
from envs.harmonic import (
    HarmonicController,
    HarmonicPlanner,
    ascent_successors,
    harmonic_direct,
    laplacian,
)
from envs.harmonic_bench import benchmark_harmonic, format_table, generate_maze
from envs.supervisor import SafetySupervisor

ORTHO = ((-1, 0), (1, 0), (0, -1), (0, 1))


def shift(grid: np.ndarray, dr: int, dc: int, fill: float) -> np.ndarray:
    """``grid[r + dr, c + dc]`` at every cell, ``fill`` outside."""
    p = np.pad(grid, 1, constant_values=fill)
    rows, cols = grid.shape
    return p[1 + dr : 1 + dr + rows, 1 + dc : 1 + dc + cols]


@pytest.fixture(scope="module")
def maze() -> np.ndarray:
    return ~generate_maze(200, 3, seed=1)


@pytest.fixture(scope="module")
def maze_planner(maze: np.ndarray) -> HarmonicPlanner:
    return HarmonicPlanner(maze)


def free_cells(free: np.ndarray, n: int, seed: int) -> list[tuple[int, int]]:
    cells = np.argwhere(free)
    pick = np.random.default_rng(seed).choice(len(cells), size=n, replace=False)
    return [(int(cells[k, 0]), int(cells[k, 1])) for k in pick]


def test_maze_generator_is_connected_and_deterministic() -> None:
    walls = generate_maze(60, 3, seed=4)
    assert walls.shape == (60, 60)
    labels = HarmonicPlanner(~walls).labels
    assert labels.max() == 1
    np.testing.assert_array_equal(walls, generate_maze(60, 3, seed=4))
    assert not np.array_equal(walls, generate_maze(60, 3, seed=5))


@pytest.mark.parametrize("target", [(1, 1), (101, 97), (195, 195)])
def test_ascent_reaches_target_from_every_free_cell(
    maze: np.ndarray, maze_planner: HarmonicPlanner, target: tuple[int, int]
) -> None:
    assert maze[target]
    log_u = maze_planner.log_potential(target)
    # the maze is deep enough that plain float64 u underflows: rescaling is exercised
    assert log_u[maze].min() < -300 * math.log(10)
    assert maze_planner.levels[target] >= 1
    assert maze_planner.reach_mask(target)[maze].all()
    # independent of the successor code: every free non-target cell has a 4-neighbour
    # with strictly larger u (no plateaus, no local maxima)
    best = np.max([shift(log_u, dr, dc, -np.inf) for dr, dc in ORTHO], axis=0)
    others = maze.copy()
    others[target] = False
    assert np.all(best[others] > log_u[others])


def test_log_potential_is_harmonic_to_relative_precision(
    maze: np.ndarray, maze_planner: HarmonicPlanner
) -> None:
    """sum_n u_n / u_c == 4 at every free non-target cell, even where u ~ 1e-800."""
    target = (101, 97)
    log_u = maze_planner.log_potential(target)
    assert np.all(np.isfinite(log_u[maze]))
    assert log_u[target] == 0.0 and np.all(log_u[maze] <= 0.0)
    centre = np.where(np.isfinite(log_u), log_u, 0.0)
    ratio = sum(np.exp(shift(log_u, dr, dc, -np.inf) - centre) for dr, dc in ORTHO)
    others = maze.copy()
    others[target] = False
    assert np.abs(ratio[others] - 4.0).max() < 1e-8


def test_one_factorisation_equals_per_target_solve(maze: np.ndarray) -> None:
    planner = HarmonicPlanner(maze)
    for target in [(1, 1), (101, 97)]:
        log_u = planner.log_potential(target)
        u_ref = harmonic_direct(maze, target)
        ok = u_ref > 1e-280  # where the reference has not underflowed
        assert ok.sum() > 1000
        np.testing.assert_allclose(log_u[ok], np.log(u_ref[ok]), rtol=0, atol=1e-9)


def test_one_factorisation_equals_per_target_solve_on_a_room() -> None:
    free = np.ones((40, 50), dtype=bool)
    free[10:30, 20] = False
    free[25, 5:40] = False
    planner = HarmonicPlanner(free)
    for target in [(5, 5), (35, 45), (20, 21)]:
        u = np.exp(planner.log_potential(target))
        u_ref = harmonic_direct(free, target)
        np.testing.assert_allclose(u, u_ref, rtol=1e-10, atol=0)
        assert planner.levels[target] == 0


def test_rescaled_resolves_agree_with_each_other(maze: np.ndarray) -> None:
    """Rescaling every 1e-20 (about 40 re-solves) gives the same log u as every 1e-200."""
    target = (1, 1)
    coarse = HarmonicPlanner(maze).log_potential(target)
    fine_planner = HarmonicPlanner(maze, rescale_below=1e-20)
    fine = fine_planner.log_potential(target)
    assert fine_planner.levels[target] >= 20
    np.testing.assert_allclose(fine[maze], coarse[maze], rtol=1e-12, atol=1e-9)


def test_one_splu_per_map_even_when_rescaling(
    maze: np.ndarray, monkeypatch: pytest.MonkeyPatch
) -> None:
    calls: list[int] = []
    real = harmonic.splu_laplacian

    def counting(matrix: Any) -> Any:
        calls.append(matrix.shape[0])
        return real(matrix)

    monkeypatch.setattr(harmonic, "splu_laplacian", counting)
    room = np.ones((30, 30), dtype=bool)
    planner = HarmonicPlanner(room)
    for target in [(0, 0), (15, 15), (29, 3), (7, 22)]:
        planner.log_potential(target)
    assert calls == [900]  # one factorisation serves every target
    calls.clear()
    deep = HarmonicPlanner(maze)
    deep.log_potential((1, 1))
    deep.log_potential((195, 195))
    assert deep.levels[(1, 1)] >= 1 and deep.levels[(195, 195)] >= 1
    assert calls == [int(maze.sum())]  # u below 1e-200: the same factors, in log space


def test_the_answer_does_not_depend_on_which_targets_came_first(
    maze: np.ndarray, monkeypatch: pytest.MonkeyPatch
) -> None:
    """Once a map has needed log space its targets are solved there first (the linear solve
    skipped where it would fail its range test): the same ``log u`` and levels as a fresh
    planner's, for targets deep in the maze and for one in a small separate room."""
    free = np.zeros((maze.shape[0], maze.shape[1] + 20), dtype=bool)
    free[:, : maze.shape[1]] = maze
    free[5:15, -15:-5] = True  # a room of its own: u never leaves the linear range there
    targets = [(1, 1), (8, free.shape[1] - 10), *free_cells(maze, 2, seed=3)]
    linear: list[HarmonicPlanner] = []
    real = HarmonicPlanner._linear

    def counting(self: HarmonicPlanner, *args: Any) -> np.ndarray:
        linear.append(self)
        return real(self, *args)

    monkeypatch.setattr(HarmonicPlanner, "_linear", counting)
    shared = HarmonicPlanner(free)
    for target in targets:
        alone = HarmonicPlanner(free)
        np.testing.assert_array_equal(shared.log_potential(target), alone.log_potential(target))
        assert shared.levels[target] == alone.levels[target]
    assert shared.levels[targets[1]] == 0 and min(shared.levels[t] for t in targets[2:]) >= 1
    assert linear.count(shared) == 2  # the first target and the room's; the maze's skip it


def test_paths_are_valid_ascents(maze: np.ndarray, maze_planner: HarmonicPlanner) -> None:
    target = (195, 195)
    log_u = maze_planner.log_potential(target)
    for start in free_cells(maze, 30, seed=0):
        path = maze_planner.path(start, target)
        assert path is not None and path.dtype == np.float64
        np.testing.assert_array_equal(path[0], start)
        np.testing.assert_array_equal(path[-1], target)
        cells = path.astype(int)
        assert maze[cells[:, 0], cells[:, 1]].all()
        steps = np.diff(cells, axis=0)
        assert np.abs(steps).max() == 1 and np.all(np.abs(steps).sum(axis=1) >= 1)
        diag = np.flatnonzero(np.abs(steps).sum(axis=1) == 2)
        for k in diag:  # no corner cutting
            (r, c), (dr, dc) = cells[k], steps[k]
            assert maze[r + dr, c] and maze[r, c + dc]
        assert np.all(np.diff(log_u[cells[:, 0], cells[:, 1]]) > 0)


def test_path_to_itself_is_one_point(maze_planner: HarmonicPlanner) -> None:
    path = maze_planner.path((1, 1), (1, 1))
    assert path is not None
    np.testing.assert_array_equal(path, [[1.0, 1.0]])


def test_controller_paths_pass_the_supervisor() -> None:
    walls = generate_maze(120, 5, seed=3)
    sup = SafetySupervisor(walls, 1.0)
    ctl = HarmonicController(sup)
    safe = sup.safe
    assert HarmonicPlanner(safe).labels.max() == 1
    cells = free_cells(safe, 12, seed=2)
    for start, target in zip(cells[::2], cells[1::2], strict=True):
        path, verdict = ctl.plan_with_verdict(start, target)
        assert verdict.ok, verdict.reason
        assert path is not None and sup.check_path(path).ok


def test_diagonal_moves_never_cut_corners() -> None:
    # an L-shaped free region; the diagonal (1,1)->(2,2) would cross the wall corner
    free = np.zeros((5, 5), dtype=bool)
    free[1, 1:4] = True
    free[1:4, 3] = True
    free[2, 1] = True
    path = HarmonicPlanner(free).path((2, 1), (3, 3))
    assert path is not None
    cells = [tuple(int(v) for v in p) for p in path]
    assert cells == [(2, 1), (1, 1), (1, 2), (1, 3), (2, 3), (3, 3)]
    steps = np.diff(path, axis=0)
    for k in np.flatnonzero(np.abs(steps).sum(axis=1) == 2):
        r, c = path[k].astype(int)
        dr, dc = steps[k].astype(int)
        assert free[r + dr, c] and free[r, c + dc]


def test_unreachable_targets() -> None:
    walls = np.zeros((20, 20), dtype=bool)
    walls[:, 10] = True
    sup = SafetySupervisor(walls, 1.0)
    ctl = HarmonicController(sup)
    assert ctl.planner.path((5, 3), (5, 16)) is None
    path, verdict = ctl.plan_with_verdict((5, 3), (5, 16))
    assert path is None and not verdict.ok and "not reachable" in verdict.reason
    assert ctl.plan((5, 3), (8, 6)) is not None
    log_u = ctl.planner.log_potential((5, 16))
    assert np.all(np.isneginf(log_u[:, :10]))
    assert np.all(np.isfinite(log_u[sup.safe & (np.arange(20) > 10)[None, :]]))
    # unsafe start or target: named, no path
    path, verdict = ctl.plan_with_verdict((5, 9), (5, 3))
    assert path is None and verdict.reason.startswith("start is not in the safe set")
    assert "clearance violated" in verdict.reason
    assert ctl.planner.path((5, 3), (5, 10)) is None
    assert ctl.planner.path((5, 3), (50, 3)) is None
    with pytest.raises(ValueError, match="not a free cell"):
        ctl.planner.log_potential((5, 10))


def test_cache_returns_identical_read_only_arrays(maze_planner: HarmonicPlanner) -> None:
    a = maze_planner.log_potential((1, 1))
    b = maze_planner.log_potential((1, 1))
    assert a is b
    assert maze_planner.log_potential(np.array([1, 1])) is a
    assert not a.flags.writeable
    with pytest.raises(ValueError):
        a[1, 1] = 5.0
    assert maze_planner.successors((1, 1)) is maze_planner.successors((1, 1))


def test_laplacian_is_symmetric_m_matrix() -> None:
    mask = np.ones((4, 5), dtype=bool)
    mask[1, 2] = False
    a, idx = laplacian(mask)
    dense = a.toarray()
    np.testing.assert_array_equal(dense, dense.T)
    assert np.all(np.diag(dense) == 4.0)
    assert idx[1, 2] == -1 and idx.max() == mask.sum() - 1
    off = dense - np.diag(np.diag(dense))
    assert np.all(off <= 0) and np.all(np.isin(off, [0.0, -1.0]))


def test_ascent_successors_handle_plateaus_as_stalls() -> None:
    free = np.ones((3, 3), dtype=bool)
    flat = np.zeros((3, 3))
    assert np.all(ascent_successors(flat, free) == -1)


def test_ascent_successors_take_the_first_steepest_allowed_move() -> None:
    rng = np.random.default_rng(3)
    free = rng.random((9, 11)) < 0.8
    log_u = np.round(rng.normal(size=free.shape), 1)  # ties between moves
    log_u[rng.random(free.shape) < 0.1] = -np.inf
    rows, cols = free.shape
    want = np.full(free.size, -1)
    for r, c in np.argwhere(free & np.isfinite(log_u)):
        best = 0.0
        for dr, dc in harmonic.MOVES:
            rr, cc = r + dr, c + dc
            inside = 0 <= rr < rows and 0 <= cc < cols
            if not inside or not free[rr, cc] or not np.isfinite(log_u[rr, cc]):
                continue
            if dr and dc and not (free[rr, c] and free[r, cc]):
                continue
            gain = (log_u[rr, cc] - log_u[r, c]) / math.hypot(dr, dc)
            if gain > best:
                best, want[r * cols + c] = gain, rr * cols + cc
    np.testing.assert_array_equal(ascent_successors(log_u, free), want)


def test_benchmark_smoke() -> None:
    rows = benchmark_harmonic([50], seed=0, n_targets=1, sor_time_budget=0.5)
    assert [r["method"] for r in rows] == ["direct", "sor"]
    assert rows[0]["reach_fraction"] == 1.0
    assert rows[0]["factor_s"] > 0 and rows[1]["sor_iterations"] >= 1
    table = format_table(rows)
    assert "direct" in table and "sor" in table


def test_log_space_solve_matches_the_linear_solve() -> None:
    """``envs.log_triangular``: the same factors in log space give ``log`` of the solution."""
    from envs.harmonic import laplacian, splu_laplacian
    from envs.log_triangular import LogTriangularSolver

    free = np.ones((30, 40), dtype=bool)
    free[5:25, 12] = False
    a, _ = laplacian(free)
    lu = splu_laplacian(a)
    solver = LogTriangularSolver.from_lu(lu)
    b = np.zeros(a.shape[0])
    b[[3, 500]] = [1.0, 2.5]
    np.testing.assert_allclose(solver.solve(b), np.log(lu.solve(b)), rtol=0, atol=1e-12)
    with pytest.raises(ValueError, match="non-negative"):
        solver.solve(-b)


def test_log_space_solve_far_below_the_float_range() -> None:
    """A 1-wide corridor of ``N`` cells, source at one end: ``4 x_i - x_{i-1} - x_{i+1} =
    [i = 0]`` with ``x_N = 0`` has ``x_i = sinh((N - i) theta) / (4 sinh(N theta) -
    sinh((N - 1) theta))``, ``cosh theta = 2``: down to ``log x`` of about -2600, far below
    the smallest float (about -745), with zeros in the right-hand side."""
    from envs.harmonic import laplacian, splu_laplacian
    from envs.log_triangular import LogTriangularSolver

    n = 2000
    free = np.zeros((3, n + 2), dtype=bool)
    free[1, 1 : n + 1] = True
    a, _ = laplacian(free)
    solver = LogTriangularSolver.from_lu(splu_laplacian(a))
    b = np.zeros(n)
    b[0] = 1.0
    theta = np.arccosh(2.0)

    def log_sinh(m: np.ndarray) -> np.ndarray:
        return m * theta + np.log1p(-np.exp(-2 * m * theta)) - np.log(2.0)

    i = np.arange(n)
    denominator = np.log(4 * np.exp(log_sinh(np.array(n)) - log_sinh(np.array(n - 1))) - 1)
    exact = log_sinh(n - i) - log_sinh(np.array(n - 1)) - denominator
    got = solver.solve(b)
    assert got.min() < -2500
    np.testing.assert_allclose(got, exact, rtol=1e-12)
