"""Map files, validation errors, the bundled maps and the seeded generator."""

from __future__ import annotations

import time
from pathlib import Path

import numpy as np
import pytest
from hypothesis import HealthCheck, given, settings
from hypothesis import strategies as st
from scipy import ndimage

from envs.maps import (
    VIA_MIN_WALL_DISTANCE,
    GridMap,
    MapError,
    bfs_distances,
    bundled_map,
    bundled_map_names,
    default_map,
    format_map,
    generate_map,
    load_map,
    parse_map,
    save_map,
    validate,
)

# Line numbers: 'name:' 2, 'start:' 3, 'goal:' 5, 'via: a' 6, 'via: b' 7, 'grid:' 8, and
# grid row r on line 9 + r.
SMALL = """\
# a comment
name: small
start: a

goal: b
via: a 1 1
via: b 3 5
grid:
#######
#.....#
#.###.#
#.....#
#######
"""


def same(a: GridMap, b: GridMap) -> bool:
    return (
        a.name == b.name
        and np.array_equal(a.walls, b.walls)
        and list(a.via_points.items()) == list(b.via_points.items())
        and (a.start, a.goal) == (b.start, b.goal)
    )


def segment_cells(m: GridMap, a: str, b: str) -> np.ndarray:
    """Cells the straight segment between two via points rounds to (4 samples per cell)."""
    pa, pb = np.array(m.via_points[a], float), np.array(m.via_points[b], float)
    n = int(np.ceil(np.linalg.norm(pb - pa) * 4)) + 1
    return np.rint(pa + np.linspace(0.0, 1.0, n)[:, None] * (pb - pa)).astype(int)


def line_clear(m: GridMap, a: str, b: str, clearance: float) -> bool:
    cells = segment_cells(m, a, b)
    return bool((m.wall_distance()[cells[:, 0], cells[:, 1]] > clearance).all())


def replace_line(text: str, number: int, new: str) -> str:
    lines = text.splitlines()
    lines[number - 1] = new
    return "\n".join(lines) + "\n"


# ------------------------------------------------------------------------------ format


def test_parse_small() -> None:
    m = parse_map(SMALL)
    assert m.name == "small" and m.shape == (5, 7)
    assert m.via_points == {"a": (1, 1), "b": (3, 5)} and (m.start, m.goal) == ("a", "b")
    assert m.walls.dtype == np.bool_ and m.walls[2, 2] and not m.walls[2, 1]


def test_a_maps_grid_is_read_only() -> None:
    walls = np.zeros((5, 7), dtype=bool)
    m = GridMap("free", walls, {"a": (1, 1), "b": (3, 5)}, "a", "b")
    with pytest.raises(ValueError, match="read-only"):
        m.walls[2, 2] = True  # a memoised map shared by every holder stays as it was made
    walls[2, 2] = True  # the maker's array is its own: the map keeps what it was given
    assert not m.walls[2, 2]
    with pytest.raises(ValueError, match="read-only"):
        default_map().walls[0, 0] = False


@pytest.mark.parametrize(
    "make", [lambda: parse_map(SMALL), default_map, lambda: bundled_map("astro")]
)
def test_round_trip_text(make) -> None:
    m = make()
    assert same(parse_map(format_map(m)), m)
    assert same(parse_map(format_map(m, comment="two\nlines")), m)


def test_save_load_round_trip_is_atomic(tmp_path: Path) -> None:
    m = generate_map((30, 45), seed=3)
    path = tmp_path / "house.txt"
    path.write_text("old contents")
    save_map(m, path, comment="generated for a test")
    assert same(load_map(path), m)
    assert path.read_text().startswith("# generated for a test\n")
    assert [p.name for p in tmp_path.iterdir()] == ["house.txt"]  # no temp file left


def test_save_refuses_invalid_map_and_keeps_old_file(tmp_path: Path) -> None:
    m = parse_map(SMALL)
    bad = GridMap(m.name, m.walls, {"a": (1, 1), "b": (0, 0)}, "a", "b")
    path = tmp_path / "house.txt"
    path.write_text("old contents")
    with pytest.raises(MapError, match="is in a wall"):
        save_map(bad, path)
    assert path.read_text() == "old contents"
    assert [p.name for p in tmp_path.iterdir()] == ["house.txt"]


# ------------------------------------------------------------------------------ errors

ERRORS = [
    # (edit of SMALL, message fragment, line the message names)
    (lambda t: replace_line(t, 11, "#.#x#.#"), "unknown grid symbol 'x' at row 2, column 3", 11),
    (lambda t: replace_line(t, 10, "#...#"), "ragged rows: row 1 has length 5, expected 7", 10),
    (lambda t: replace_line(t, 6, "via: a 0 3"), "via point 'a' at (0, 3) is in a wall", 6),
    (lambda t: replace_line(t, 7, "via: b 3 9"), "'b' at (3, 9) is outside the 5x7 grid", 7),
    (lambda t: replace_line(t, 7, "via: b -1 2"), "'b' at (-1, 2) is outside the 5x7 grid", 7),
    (
        lambda t: replace_line(t, 7, "via: a 3 5"),
        "duplicate via name 'a' (first defined on line 6)",
        7,
    ),
    (lambda t: replace_line(t, 7, "via: b 1 1"), "via points 'a' and 'b' share cell (1, 1)", 7),
    (
        lambda t: replace_line(t, 3, "start: zz"),
        "start names unknown via point 'zz' (known: a, b)",
        3,
    ),
    (
        lambda t: replace_line(t, 5, "goal: zz"),
        "goal names unknown via point 'zz' (known: a, b)",
        5,
    ),
    (lambda t: replace_line(t, 5, "goal: a"), "start and goal are the same via point 'a'", 5),
    (lambda t: replace_line(t, 11, "#######"), "unreachable goal: goal 'b' at (3, 5)", 5),
    (lambda t: replace_line(t, 5, ""), "missing header key(s) 'goal'", 8),
    (lambda t: replace_line(t, 2, "title: x"), "unknown header key 'title'", 2),
    (
        lambda t: replace_line(t, 4, "name: again"),
        "duplicate header key 'name' (first on line 2)",
        4,
    ),
    (lambda t: replace_line(t, 3, "start:"), "header key 'start' has no value", 3),
    (lambda t: replace_line(t, 4, "just words"), "expected 'key: value' or 'grid:'", 4),
    (lambda t: replace_line(t, 6, "via: a 1"), "via line must be 'via: NAME ROW COL'", 6),
    (lambda t: replace_line(t, 6, "via: a 1 x"), "via point 'a': ROW and COL must be integers", 6),
    (lambda t: replace_line(t, 11, "# note."), "unknown grid symbol ' ' at row 2, column 1", 11),
    (lambda t: t.split("grid:")[0] + "grid:\n\n\n", "empty grid: no rows after 'grid:'", 8),
    (lambda t: t.split("grid:")[0] + "grid:\n###\n#.#\n", "map is 2x3, smaller than", 8),
]


@pytest.mark.parametrize(("edit", "fragment", "line"), ERRORS)
def test_error_messages_name_file_line_and_problem(edit, fragment: str, line: int) -> None:
    with pytest.raises(MapError) as info:
        parse_map(edit(SMALL), source="house.txt")
    message = str(info.value)
    assert message.startswith(f"house.txt:{line}: "), message
    assert fragment in message


def test_missing_grid_line_and_no_via_points() -> None:
    with pytest.raises(MapError, match=r"^m.txt: missing 'grid:' line"):
        parse_map("name: x\nstart: a\ngoal: b\n", source="m.txt")
    no_vias = "\n".join(line for line in SMALL.splitlines() if not line.startswith("via"))
    with pytest.raises(MapError, match="no via points"):
        parse_map(no_vias)


def test_load_map_names_the_path(tmp_path: Path) -> None:
    path = tmp_path / "broken.txt"
    path.write_text(replace_line(SMALL, 10, "#.?...#"))
    with pytest.raises(MapError, match=rf"^{path}:10: unknown grid symbol '\?' at row 1, column 2"):
        load_map(path)


def test_validate_objects_built_in_code() -> None:
    m = parse_map(SMALL)
    with pytest.raises(MapError, match="walls must be a 2-D bool array"):
        validate(GridMap("x", m.walls.astype(int), m.via_points, "a", "b"))
    with pytest.raises(MapError, match="must be one word"):
        validate(GridMap("x", m.walls, {"a": (1, 1), "b c": (3, 5)}, "a", "b c"))
    with pytest.raises(MapError, match=r"^<map>: empty grid"):
        validate(GridMap("x", np.zeros((0, 0), bool), {}, "a", "b"))


def test_bfs_distances_are_layers_of_4_connected_growth() -> None:
    rng = np.random.default_rng(4)
    for _ in range(10):
        walls = rng.random((12, 17)) < 0.3
        r, c = np.argwhere(~walls)[0]
        source = (int(r), int(c))
        want = np.full(walls.shape, -1)
        reached = np.zeros_like(walls)
        reached[source] = True
        depth = 0
        while True:
            want[reached & (want < 0)] = depth
            grown = ndimage.binary_dilation(reached) & ~walls
            if (grown == reached).all():
                break
            reached, depth = grown, depth + 1
        np.testing.assert_array_equal(bfs_distances(walls, source), want)
    with pytest.raises(ValueError, match=r"BFS source \(0, 0\) is not a free cell"):
        bfs_distances(np.ones((3, 3), dtype=bool), (0, 0))


# -------------------------------------------------------------------------- bundled maps


def test_bundled_names_and_unknown_name() -> None:
    assert {"default", "astro"} <= set(bundled_map_names())
    with pytest.raises(KeyError, match=r"no bundled map 'nope'; available: .*default"):
        bundled_map("nope")


def cut(m: GridMap, row: int, side: str) -> np.ndarray:
    """Walls plus a wall across the leftmost or rightmost free run of ``row``."""
    walls = m.walls.copy()
    labels, n = ndimage.label(~walls[row])
    walls[row, labels == (1 if side == "left" else n)] = True
    return walls


def detour(walls: np.ndarray, m: GridMap, via: str) -> int:
    """Length of the shortest start -> via -> goal walk on ``walls``."""
    to_via = bfs_distances(walls, m.via_points[via])
    return int(to_via[m.via_points[m.start]] + to_via[m.via_points[m.goal]])


def test_default_map_layout() -> None:
    m = default_map()
    assert m.name == "default" and m.shape == (50, 50) and m.goal == "via-005"
    assert m.via_names[0] == "start" and 8 <= len(m.via_points) - 1 <= 11
    assert m.walls[[0, -1], :].all() and m.walls[:, [0, -1]].all()
    distance = m.wall_distance()
    assert all(distance[cell] >= 2.0 for cell in m.via_points.values())
    # doors: every opening in the two cross walls and the central block is >= 5 cells wide
    for line in (m.walls[13, 1:-1], m.walls[34, 1:-1], m.walls[13:35, 11], m.walls[13:35, 35]):
        labels, n = ndimage.label(~line)
        assert n >= 1 and min(np.bincount(labels)[1:]) >= 5


def test_default_goal_is_hidden_behind_a_wall() -> None:
    m = default_map()
    cells = segment_cells(m, "start", "via-005")
    assert m.walls[cells[:, 0], cells[:, 1]].any()


def test_default_two_routes_nearly_equal() -> None:
    m = default_map()
    start, goal = m.via_points[m.start], m.via_points[m.goal]
    row = 22  # crosses the hallway, the central block and the living room
    assert ndimage.label(~m.walls[row])[1] == 3
    left = bfs_distances(cut(m, row, "right"), start)[goal]
    right = bfs_distances(cut(m, row, "left"), start)[goal]
    assert left > 0 and right > 0
    assert bfs_distances(m.walls, start)[goal] == left
    assert 1.05 <= right / left <= 1.15
    # via points only on the longer route: passing them costs nothing extra on the right
    # side, more if the right corridor is closed, and more than the learned left route
    for via in ("via-006", "via-007", "via-008"):
        free = detour(m.walls, m, via)
        assert free == detour(cut(m, row, "left"), m, via) < detour(cut(m, row, "right"), m, via)
        assert free > left
    # the loop pair: two close via points on the shortest (left) route
    assert detour(m.walls, m, "via-003") == detour(m.walls, m, "via-004") == left
    assert m.grid_distances("via-003")[m.via_points["via-004"]] <= 10


def test_astro_map_matches_figure_6() -> None:
    m = bundled_map("astro")
    assert m.goal == "via-005" and set(m.via_names) == {"start"} | {
        f"via-00{k}" for k in range(1, 6)
    }
    assert 1.5 <= m.wall_distance()[m.via_points["via-003"]] <= 2.5
    assert not line_clear(m, "start", "via-005", 0.0)  # a wall in between
    assert not line_clear(m, "via-001", "via-005", 1.0)  # "leads him to the corner"
    for a, b in [("start", "via-001"), ("via-003", "via-004"), ("via-004", "via-005")]:
        assert line_clear(m, a, b, 1.0), (a, b)


# ----------------------------------------------------------------------------- generator


def check_generated(m: GridMap) -> None:
    validate(m)
    distance = m.wall_distance()
    assert all(distance[cell] > VIA_MIN_WALL_DISTANCE for cell in m.via_points.values())
    assert m.start == "start" and m.via_names[0] == "start"
    assert m.walls[[0, -1], :].all() and m.walls[:, [0, -1]].all()
    # doors wide enough: a robot at clearance 1.0 reaches every via point from the start
    labels, _ = ndimage.label(distance > 1.0)
    assert len({labels[cell] for cell in m.via_points.values()}) == 1
    # start far from the goal: the farthest safe cell that is no via point
    from_goal = m.grid_distances(m.goal)
    safe = distance > VIA_MIN_WALL_DISTANCE
    assert from_goal[m.via_points["start"]] >= 0.9 * from_goal[safe].max()
    assert 2 <= len(m.via_points) <= 30


@settings(max_examples=12, deadline=None, suppress_health_check=[HealthCheck.too_slow])
@given(rows=st.integers(6, 120), cols=st.integers(6, 120), seed=st.integers(0, 2**32 - 1))
def test_generator_valid_and_deterministic(rows: int, cols: int, seed: int) -> None:
    m = generate_map((rows, cols), seed)
    check_generated(m)
    assert same(generate_map((rows, cols), seed), m)
    assert same(parse_map(format_map(m)), m)


@pytest.mark.parametrize("seed", [0, 1, 2])
def test_generator_50_has_rooms(seed: int) -> None:
    m = generate_map(50, seed)
    check_generated(m)
    assert m.shape == (50, 50) and m.name == f"gen-50x50-s{seed}"
    assert 8 <= len(m.via_points) <= 30


def test_generator_seeds_differ_and_rooms_parameter() -> None:
    assert not np.array_equal(generate_map(60, 1).walls, generate_map(60, 2).walls)
    assert len(generate_map(100, 0, rooms=4).via_points) == 2 * 4 - 1 + 1
    assert len(generate_map(100, 0, rooms=1).via_points) == 2


def test_generator_large_map_is_fast() -> None:
    began = time.perf_counter()
    m = generate_map(1000, seed=5)
    assert time.perf_counter() - began < 10.0
    assert m.shape == (1000, 1000) and 20 <= len(m.via_points) <= 30
    check_generated(m)


def test_generator_rejects_bad_arguments() -> None:
    with pytest.raises(ValueError, match="at least 6x6, got 5x40"):
        generate_map((5, 40), seed=0)
    with pytest.raises(ValueError, match="door_width must be at least 3"):
        generate_map(50, seed=0, door_width=2)
