"""The option model of a map: skipping targets beyond the range changes no option."""

from __future__ import annotations

import dataclasses
import math

import numpy as np
import pytest

from envs.map_styles import generate_styled_map
from envs.maps import GridMap
from envs.smdp import OptionModel, build_option_model


def every_option_planned(gmap: GridMap, clearance: float, option_range: float) -> OptionModel:
    """The model with no target skipped (an unlimited range: nothing is out of reach), cut to
    ``option_range`` afterwards: what planning every option and keeping those in range gives."""
    full = build_option_model(gmap, clearance, math.inf)
    mask = full.mask & (full.duration <= option_range)  # speed 1: duration is path length
    paths = {key: path for key, path in full.paths.items() if mask[key]}
    return dataclasses.replace(
        full,
        mask=mask,
        next_state=np.where(mask, full.next_state, -1),
        duration=np.where(mask, full.duration, 0.0),
        paths=paths,
    )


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
