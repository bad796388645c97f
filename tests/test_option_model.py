"""The option model of a map: skipping targets beyond the range changes no option."""

from __future__ import annotations

import numpy as np
import pytest

from envs.harmonic import HarmonicController
from envs.line import LineController
from envs.map_styles import generate_styled_map
from envs.maps import GridMap
from envs.smdp import PRIMITIVES, OptionModel, build_option_model, path_length
from envs.supervisor import SafetySupervisor


def every_option_planned(gmap: GridMap, clearance: float, option_range: float) -> OptionModel:
    """The model with both controllers asked for every (source, target) pair."""
    sup = SafetySupervisor(gmap.walls, clearance)
    controllers: dict[str, HarmonicController | LineController] = {
        "harmonic": HarmonicController(sup),
        "line": LineController(sup),
    }
    names = gmap.via_names
    n, goal = len(names), gmap.index_of(gmap.goal)
    mask = np.zeros((n, 2 * n), dtype=bool)
    next_state = np.full((n, 2 * n), -1, dtype=np.int64)
    duration = np.zeros((n, 2 * n))
    paths = {}
    for s in range(n):
        for p, primitive in enumerate(PRIMITIVES):
            for t in range(n):
                if s == goal or t == s:
                    continue
                cells = gmap.via_points[names[s]], gmap.via_points[names[t]]
                path = controllers[primitive].plan(*cells)
                if path is not None and path_length(path) <= option_range:
                    a = p * n + t
                    mask[s, a], next_state[s, a] = True, t
                    duration[s, a] = path_length(path)
                    paths[(s, a)] = path
    return OptionModel(names, mask, next_state, duration, 0, goal, 1.0, paths)


def open_room() -> GridMap:
    """Via points exactly 10 cells apart in a straight line, and 10 apart on a 6-8 slant."""
    walls = np.zeros((20, 20), dtype=bool)
    walls[[0, -1], :] = walls[:, [0, -1]] = True
    cells = {"start": (5, 5), "east": (5, 15), "slant": (11, 13), "goal": (15, 5)}
    return GridMap("open-room", walls, cells, "start", "goal")


@pytest.mark.parametrize(
    ("gmap", "option_range"),
    [
        (open_room(), 10.0),
        (generate_styled_map("rooms", 30, 34, 0), 12.0),
        (generate_styled_map("caves", 40, 26, 1), 30.0),
    ],
    ids=["open-room", "rooms", "caves"],
)
def test_model_equals_planning_every_option(gmap: GridMap, option_range: float) -> None:
    model = build_option_model(gmap, 1.0, option_range)
    ref = every_option_planned(gmap, 1.0, option_range)
    cells = np.array([gmap.via_points[name] for name in gmap.via_names], dtype=float)
    gap = np.hypot(*(cells[:, None] - cells[None]).transpose(2, 0, 1))
    assert (gap > option_range).any(), "no target is out of range: nothing was skipped"
    np.testing.assert_array_equal(model.mask, ref.mask)
    np.testing.assert_array_equal(model.next_state, ref.next_state)
    np.testing.assert_array_equal(model.duration, ref.duration)
    assert model.paths.keys() == ref.paths.keys()
    for key, path in ref.paths.items():
        np.testing.assert_array_equal(model.paths[key], path)


def test_an_option_exactly_at_the_range_is_kept() -> None:
    gmap = open_room()
    model = build_option_model(gmap, 1.0, 10.0)
    a = model.action_index("line", "east")
    assert model.mask[model.start, a] and model.duration[model.start, a] == 10.0
