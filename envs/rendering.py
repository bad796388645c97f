"""Drawing of maps, via points, the robot and paths; kept apart from the env dynamics."""

from __future__ import annotations

from collections.abc import Sequence

import cv2
import numpy as np

from envs.maps import GridMap

WALL = (40, 40, 40)
FREE = (245, 245, 240)
ZONE = (250, 215, 140)
SLOW = (200, 225, 190)
DOOR = (150, 95, 45)
DOOR_SHUT = (110, 20, 20)
VIA = (30, 110, 220)
GOAL = (220, 40, 40)
ROBOT = (20, 160, 60)
PATH_COLOURS = ((255, 140, 0), (140, 60, 200), (0, 160, 160))


def _pixel(point: np.ndarray | Sequence[float], scale: int) -> tuple[int, int]:
    """``(row, col)`` cell coordinates -> ``(x, y)`` pixel at the cell centre."""
    return (round((point[1] + 0.5) * scale), round((point[0] + 0.5) * scale))


def render_rgb(
    gmap: GridMap,
    robot: Sequence[float] | None = None,
    paths: Sequence[np.ndarray] = (),
    scale: int = 8,
    shut: np.ndarray | None = None,
) -> np.ndarray:
    """An ``(rows*scale, cols*scale, 3)`` uint8 image of the map (its zone in amber, slow
    floor in pale green, doors in brown, the door cells of ``shut`` (a cell mask) dark red)
    with paths and the robot."""
    kinds = [gmap.walls, gmap.zones, gmap.slow, gmap.doors]
    colours = [WALL, ZONE, SLOW, DOOR]
    if shut is not None:
        kinds, colours = [shut, *kinds], [DOOR_SHUT, *colours]
    paint = [np.array(c, np.uint8) for c in colours]
    image = np.select([k[..., None] for k in kinds], paint, np.array(FREE, np.uint8))
    image = np.ascontiguousarray(np.repeat(np.repeat(image, scale, axis=0), scale, axis=1))
    for i, path in enumerate(paths):
        points = np.array([_pixel(p, scale) for p in path], dtype=np.int32)
        cv2.polylines(
            image, [points], False, PATH_COLOURS[i % len(PATH_COLOURS)], max(1, scale // 3)
        )
    for name, cell in gmap.via_points.items():
        colour = GOAL if name == gmap.goal else VIA
        cv2.circle(image, _pixel(cell, scale), max(2, scale // 2), colour, -1)
    if robot is not None:
        cv2.circle(image, _pixel(robot, scale), max(3, scale * 3 // 4), ROBOT, -1)
    return image


CELL_SYMBOLS = "#:~+"
"""The map file's characters of walls, zone, slow floor and doors (free cells are ``.``)."""


def cell_rows(gmap: GridMap) -> list[str]:
    """The map's cells as text rows of :data:`CELL_SYMBOLS` and ``.``, without via points:
    what the text view and the live page draw."""
    symbols = np.select([gmap.walls, gmap.zones, gmap.slow, gmap.doors], list(CELL_SYMBOLS), ".")
    return ["".join(row) for row in symbols]


def render_ansi(gmap: GridMap, robot: Sequence[float] | None = None) -> str:
    """Text view: ``#`` walls, ``.`` free, ``:`` zone, ``~`` slow floor, ``+`` doors, ``o`` via
    points, ``G`` goal, ``R`` robot."""
    rows = [list(row) for row in cell_rows(gmap)]
    for name, (r, c) in gmap.via_points.items():
        rows[r][c] = "G" if name == gmap.goal else "o"
    if robot is not None:
        rows[round(robot[0])][round(robot[1])] = "R"
    return "\n".join("".join(row) for row in rows) + "\n"
