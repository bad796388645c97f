"""The hand-made test maps (``envs/maps/handmade/``): valid, varied, solvable from every via point.

These maps are the generalisation test set drawn apart from every generator (docs/maps.md,
"Hand-made test maps"), so the properties an evaluation relies on are checked here: each
file parses, fits the shipped option space, keeps via points clear of walls, puts the goal
far from the start, and lets the task-optimal greedy policy reach the goal from every via
point in the option model the envs use.
"""

from __future__ import annotations

from importlib import resources
from pathlib import Path

import pytest

from envs.maps import VIA_MIN_WALL_DISTANCE, bfs_distances, load_map
from envs.smdp import build_option_model
from envs.smdp_values import greedy_rollout, task_q_values

HANDMADE = Path(str(resources.files("envs") / "maps" / "handmade"))
FILES = sorted(HANDMADE.glob("*.txt"))
GAMMA = 0.99
MAX_VIA = 12
"""Via points per map, start included: the ``env.max_via`` of configs/deep_generalise.yaml."""


def test_the_set_is_complete_varied_and_uniquely_named() -> None:
    maps = [load_map(path) for path in FILES]
    assert len(maps) == 16
    names = [m.name for m in maps]
    assert len(set(names)) == len(names), names
    assert [m.name for m in maps] == [path.stem for path in FILES]  # file stem = map name
    assert sum(m.shape[0] != m.shape[1] for m in maps) >= 4
    assert len({(m.shape, m.walls.tobytes()) for m in maps}) == len(maps)  # all distinct


@pytest.mark.parametrize("path", FILES, ids=[p.stem for p in FILES])
def test_map_is_valid_sized_and_safe(path: Path) -> None:
    grid_map = load_map(path)  # parse_map validates: walls, via cells, start/goal, connectivity
    rows, cols = grid_map.shape
    assert 20 <= rows <= 48 and 20 <= cols <= 48
    assert grid_map.start == "start"
    others = [v for v in grid_map.via_names if v != "start"]
    assert 5 <= len(others) <= MAX_VIA - 1
    assert others == [f"via-{k:03d}" for k in range(len(others))]
    distance = grid_map.wall_distance()
    for via, cell in grid_map.via_points.items():
        assert distance[cell] > VIA_MIN_WALL_DISTANCE, (via, cell, distance[cell])


@pytest.mark.parametrize("path", FILES, ids=[p.stem for p in FILES])
def test_goal_is_far_from_start(path: Path) -> None:
    grid_map = load_map(path)
    from_start = bfs_distances(grid_map.walls, grid_map.via_points[grid_map.start])
    to_goal = from_start[grid_map.via_points[grid_map.goal]]
    farthest = max(from_start[cell] for cell in grid_map.via_points.values())
    assert to_goal >= 0.8 * farthest
    assert to_goal > 30  # beyond one option's range (option_range 30): routes need sequences


@pytest.mark.parametrize("path", FILES, ids=[p.stem for p in FILES])
def test_goal_is_reached_from_every_via_point(path: Path) -> None:
    grid_map = load_map(path)
    model = build_option_model(grid_map, clearance=1.0, option_range=30.0, speed=1.0)
    q_task = task_q_values(model, GAMMA)
    for state in range(model.n_states):
        if state == model.goal:
            continue
        rollout = greedy_rollout(model, q_task, state, GAMMA)
        assert rollout.reached_goal and not rollout.looped, model.state_names[state]
    from_start = greedy_rollout(model, q_task, model.start, GAMMA)
    assert len(from_start.actions) >= 2
