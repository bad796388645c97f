"""The safety supervisor: the clearance rule, dense path checks and joystick limiting."""

from __future__ import annotations

import math

import numpy as np
import pytest

from envs.supervisor import Motion, SafetySupervisor, Verdict, densify, round_cells


def room(rows: int = 12, cols: int = 12) -> np.ndarray:
    """Open room; the outside of the grid is the only wall."""
    return np.zeros((rows, cols), dtype=bool)


def brute_force_safe(walls: np.ndarray, clearance: float) -> np.ndarray:
    rows, cols = walls.shape
    padded = np.pad(walls, 1, constant_values=True)
    wall_centres = np.argwhere(padded) - 1
    safe = np.zeros_like(walls)
    for r in range(rows):
        for c in range(cols):
            d = np.hypot(wall_centres[:, 0] - r, wall_centres[:, 1] - c).min()
            safe[r, c] = d > clearance
    return safe


@pytest.mark.parametrize("seed", [0, 1, 2])
@pytest.mark.parametrize("clearance", [0.0, 1.0, 1.5, 2.0])
def test_safe_set_matches_brute_force(seed: int, clearance: float) -> None:
    walls = np.random.default_rng(seed).random((9, 11)) < 0.15
    sup = SafetySupervisor(walls, clearance)
    assert sup.safe.dtype == np.bool_
    np.testing.assert_array_equal(sup.safe, brute_force_safe(walls, clearance))


def test_clearance_is_strict_and_outside_counts_as_wall() -> None:
    walls = room(9, 9)
    walls[4, 4] = True
    sup = SafetySupervisor(walls, 1.0)
    assert not sup.safe[4, 4]
    assert not sup.safe[3, 4]  # distance exactly 1: not > 1
    assert sup.safe[3, 3]  # sqrt(2) > 1
    assert not sup.safe[0, 2]  # 1 from the outside of the grid
    assert sup.safe[1, 1]
    # clearance 0: every non-wall cell, border included, is safe
    np.testing.assert_array_equal(SafetySupervisor(walls, 0.0).safe, ~walls)


def test_rejects_bad_arguments() -> None:
    with pytest.raises(ValueError, match="bool"):
        SafetySupervisor(np.zeros((3, 3), dtype=int), 1.0)
    with pytest.raises(ValueError, match="clearance"):
        SafetySupervisor(room(), -1.0)
    with pytest.raises(ValueError, match="clearance"):
        SafetySupervisor(room(), math.nan)


def test_is_safe_rounds_points_to_cells() -> None:
    walls = room()
    walls[5, 6] = True
    sup = SafetySupervisor(walls, 0.0)
    assert sup.is_safe((5.0, 5.49))
    assert not sup.is_safe((5.0, 5.5))  # halves round up, into the wall
    assert not sup.is_safe((4.6, 6.0))
    assert sup.is_safe((0.0, 0.0))
    assert sup.is_safe((-0.4, 0.0))
    assert not sup.is_safe((-0.6, 0.0))
    assert not sup.is_safe((0.0, 11.5))
    assert not sup.is_safe((math.nan, 1.0))


def test_check_path_accepts_a_safe_path() -> None:
    sup = SafetySupervisor(room(), 1.0)
    v = sup.check_path(np.array([[2.0, 2.0], [2.0, 9.0], [9.0, 9.0]]))
    assert v == Verdict(True, v.reason, None)
    assert v.ok and v.index is None


def test_check_path_samples_far_apart_points_densely() -> None:
    walls = room()
    walls[:, 6] = True  # a full-height wall
    sup = SafetySupervisor(walls, 0.0)
    path = np.array([[3.0, 2.0], [3.0, 10.0]])  # both ends safe, the segment is not
    assert sup.is_safe(path[0]) and sup.is_safe(path[1])
    v = sup.check_path(path)
    assert not v.ok
    assert v.index == 0
    assert v.reason.startswith("collision at (3.0, 5.5)")
    assert "cell (3, 6) is a wall" in v.reason


def test_check_path_names_clearance_violations() -> None:
    walls = room()
    walls[6, 6] = True
    sup = SafetySupervisor(walls, 1.0)
    path = np.array([[2.0, 2.0], [2.0, 5.0], [5.0, 5.0], [5.0, 6.0]])
    v = sup.check_path(path)
    assert not v.ok
    assert v.index == 2  # on the segment (5,5) -> (5,6); (5,5) is sqrt(2) from the wall
    assert v.reason == "clearance violated at (5.0, 5.5): 1 cells from a wall, need > 1.0"


def test_check_path_reports_the_vertex_itself_and_outside() -> None:
    sup = SafetySupervisor(room(), 0.0)
    v = sup.check_path(np.array([[0.0, 0.0], [-1.0, 0.0]]))
    assert not v.ok and v.index == 0
    assert "outside the map" in v.reason
    v = sup.check_path(np.array([[-3.0, 0.0]]))
    assert not v.ok and v.index == 0
    v = sup.check_path(np.array([[1.0, 1.0], [1.0, 2.0], [1.0, 2.0], [np.nan, 2.0]]))
    assert not v.ok and v.index == 3 and "not finite" in v.reason


def test_check_path_rejects_malformed_paths() -> None:
    sup = SafetySupervisor(room(), 0.0)
    for bad in (np.zeros((0, 2)), np.zeros(4), np.zeros((3, 3))):
        with pytest.raises(ValueError, match="path"):
            sup.check_path(bad)


def test_densify_spacing_and_segment_indices() -> None:
    path = np.array([[0.0, 0.0], [0.0, 3.0], [0.0, 3.0], [4.0, 3.0]])
    dense, seg = densify(path)
    steps = np.hypot(*np.diff(dense, axis=0).T)
    assert steps.max() <= 0.25 + 1e-12
    np.testing.assert_array_equal(dense[0], path[0])
    np.testing.assert_array_equal(dense[-1], path[-1])
    assert seg[0] == 0 and seg[-1] == 3
    assert set(seg.tolist()) == {0, 1, 2, 3}


def test_check_path_walks_the_densify_points() -> None:
    """The compiled check finds the first unsafe point of ``densify``, at the same place."""
    rng = np.random.default_rng(0)
    for _ in range(20):
        sup = SafetySupervisor(rng.random((15, 20)) < 0.08, float(rng.choice([0.0, 1.0])))
        for k in range(30):
            if k % 2:  # an 8-connected cell path, as the harmonic controller makes
                steps = rng.integers(-1, 2, (int(rng.integers(1, 20)), 2))
                path = (np.cumsum(steps, axis=0) + rng.integers(0, 15, 2)).astype(float)
            else:
                path = rng.uniform(-2.0, 22.0, (int(rng.integers(1, 6)), 2))
            dense, seg_of = densify(path)
            ok = sup._safe_mask(round_cells(dense))  # the vectorised check it replaced
            v = sup.check_path(path)
            assert v.ok == ok.all()
            if not v.ok:
                first = int(np.argmin(ok))
                assert (v.index, v.reason) == (seg_of[first], sup.explain(dense[first]))


def test_limit_motion_full_command_when_safe() -> None:
    sup = SafetySupervisor(room(), 1.0)
    m = sup.limit_motion((3.0, 3.0), (0.0, 2.0), 4.0)  # direction gets normalised
    assert isinstance(m, Motion)
    assert not m.refused and not m.corrected
    np.testing.assert_allclose(m.path[-1], [3.0, 7.0])
    assert np.hypot(*np.diff(m.path, axis=0).T).max() <= 0.25 + 1e-12


def test_limit_motion_stops_at_last_safe_point() -> None:
    walls = room()
    walls[:, 8] = True
    sup = SafetySupervisor(walls, 1.0)
    m = sup.limit_motion((3.0, 2.0), (0.0, 1.0), 10.0)
    assert m.corrected and not m.refused
    assert sup.check_path(m.path).ok
    assert m.path[-1, 1] < 6.5  # column 7 is 1 cell from the wall
    nxt = m.path[-1] + np.array([0.0, 0.25])
    assert not sup.is_safe(nxt)
    assert "clearance violated" in m.reason and "stopped after" in m.reason


def test_limit_motion_refuses_when_first_step_unsafe() -> None:
    walls = room()
    walls[3, 4] = True
    sup = SafetySupervisor(walls, 0.0)
    m = sup.limit_motion((3.0, 3.3), (0.0, 1.0), 2.0)
    assert m.refused and not m.corrected
    np.testing.assert_array_equal(m.path, [[3.0, 3.3]])
    assert "refused" in m.reason and "is a wall" in m.reason
    m = sup.limit_motion((3.0, 4.0), (1.0, 0.0), 1.0)  # start inside a wall
    assert m.refused and "start is unsafe" in m.reason


@pytest.mark.parametrize(
    ("direction", "distance", "match"),
    [
        ((0.0, 0.0), 1.0, "direction"),
        ((math.nan, 1.0), 1.0, "direction"),
        ((math.inf, 0.0), 1.0, "direction"),
        ((1.0, 0.0), 0.0, "distance"),
        ((1.0, 0.0), -2.0, "distance"),
        ((1.0, 0.0), math.inf, "distance"),
        ((1.0, 0.0), math.nan, "distance"),
    ],
)
def test_limit_motion_rejects_bad_commands(
    direction: tuple[float, float], distance: float, match: str
) -> None:
    sup = SafetySupervisor(room(), 0.0)
    with pytest.raises(ValueError, match=match):
        sup.limit_motion((3.0, 3.0), direction, distance)
