"""Draw the hand-made building floors of ``envs/maps/handmade_building/`` (no generator).

Usage: ``python scripts/draw_building_maps.py [--out DIR] [--check]``. Each floor below is a
plan written by hand: rectangles carved out of solid rock at hand-picked coordinates (rooms,
corridors, halls, doors), furniture and cores put back as wall, and via points placed by
hand at room centres, doorways and along corridors (a point drawn within 1.5 cells of a wall
is moved to the nearest cell farther away, as for ``envs/maps/handmade``). Nothing here calls
``envs.maps.generate_map``, ``envs.map_styles`` or ``envs.buildings``: these floors are the
test set of another process than the generators. ``--check`` builds each option model
(clearance 1.0, range 30, speed 1) and prints the table of ``docs/maps.md``; it exits 1 if
some via point cannot reach the goal.
"""

from __future__ import annotations

import argparse
import sys
from importlib import resources
from pathlib import Path

import numpy as np

from envs.maps import VIA_MIN_WALL_DISTANCE, Cell, GridMap, save_map, wall_distance


class Plan:
    """A floor being drawn: solid at first; :meth:`carve` opens rectangles (inclusive)."""

    def __init__(self, name: str, rows: int, cols: int, about: str) -> None:
        self.name, self.about = name, about
        self.walls = np.ones((rows, cols), dtype=bool)
        self.vias: dict[str, Cell] = {}

    def carve(self, r0: int, c0: int, r1: int, c1: int) -> None:
        self.walls[r0 : r1 + 1, c0 : c1 + 1] = False

    def fill(self, r0: int, c0: int, r1: int, c1: int) -> None:
        self.walls[r0 : r1 + 1, c0 : c1 + 1] = True

    def via(self, name: str, r: int, c: int) -> None:
        self.vias[name] = (r, c)

    def room(self, name: str, r0: int, c0: int, r1: int, c1: int) -> None:
        """A room carved out, with a via point at its centre."""
        self.carve(r0, c0, r1, c1)
        self.via(name, (r0 + r1) // 2, (c0 + c1) // 2)

    def door(self, name: str | None, r: int, c: int, horizontal: bool, width: int = 5) -> None:
        """A ``width``-cell gap centred on ``(r, c)`` in a horizontal (or vertical) wall."""
        half = width // 2
        if horizontal:
            self.carve(r, c - half, r, c + half)
        else:
            self.carve(r - half, c, r + half, c)
        if name is not None:
            self.via(name, r, c)

    def finish(self, start: str, goal: str) -> GridMap:
        """The map, with every via point moved off the walls' 1.5-cell margin."""
        self.walls[[0, -1], :] = True
        self.walls[:, [0, -1]] = True
        dist = wall_distance(self.walls)
        ok = np.argwhere(dist > VIA_MIN_WALL_DISTANCE)
        cells: dict[str, Cell] = {}
        for name, (r, c) in self.vias.items():
            if dist[r, c] <= VIA_MIN_WALL_DISTANCE:
                k = int(np.argmin(np.abs(ok[:, 0] - r) + np.abs(ok[:, 1] - c)))
                r, c = int(ok[k, 0]), int(ok[k, 1])
            cells[name] = (r, c)
        order = [start, *(n for n in cells if n != start)]
        return GridMap(
            name=self.name,
            walls=self.walls,
            via_points={n: cells[n] for n in order},
            start=start,
            goal=goal,
        )


def care_home() -> tuple[GridMap, str]:
    p = Plan(
        "care_home",
        150,
        200,
        "A care home: two corridors of residents' rooms (12 wide, one door each) joined by a\n"
        "west and an east corridor; a lounge with two tables and a dining room along the\n"
        "north. start in the last room of the south-east row, goal at the lounge's far table.",
    )
    p.carve(10, 8, 40, 98)  # lounge
    p.fill(20, 30, 23, 44)  # table
    p.fill(26, 60, 29, 74)  # table
    p.carve(10, 100, 40, 190)  # dining room
    p.door(None, 25, 99, horizontal=False, width=7)
    p.carve(10, 8, 140, 15)  # west corridor, through the lounge
    p.carve(68, 183, 125, 190)  # east corridor
    for name, row in (("n", 68), ("s", 118)):
        p.carve(row, 16, row + 6, 182)  # a corridor of rooms
        for c in range(24, 182, 26):
            p.via(f"{name}corr-{c}", row + 3, c)
        for k, c0 in enumerate(range(17, 170, 13)):
            p.room(f"{name}up-{k:02d}", row - 13, c0, row - 2, c0 + 11)
            p.door(f"{name}updoor-{k:02d}", row - 1, c0 + 6, horizontal=True)
            p.room(f"{name}dn-{k:02d}", row + 8, c0, row + 19, c0 + 11)
            p.door(f"{name}dndoor-{k:02d}", row + 7, c0 + 6, horizontal=True)
    for r in range(20, 140, 20):
        p.via(f"west-{r}", r, 11)
    p.via("east-96", 96, 186)
    p.via("dining-door", 25, 99)
    p.via("dining-w", 25, 115)
    p.via("dining-m", 25, 145)
    p.via("dining-e", 25, 175)
    for r, c in ((15, 40), (33, 40), (15, 65), (35, 62), (20, 85)):
        p.via(f"lounge-{r}-{c}", r, c)
    p.via("lounge-w", 15, 22)
    return p.finish("sdn-11", "lounge-w"), p.about


def hospital_ward() -> tuple[GridMap, str]:
    p = Plan(
        "hospital_ward",
        140,
        260,
        "A Nightingale ward: one long hall with beds (3x8) against both long walls and a\n"
        "nurses' station in the middle, a day room at the west end, a corridor of side rooms\n"
        "along the north and a corridor of single rooms down the east. start in the last\n"
        "east room, goal in the day room.",
    )
    p.carve(40, 30, 110, 230)  # the ward
    for c in range(36, 226, 12):
        p.fill(40, c, 47, c + 2)  # beds along the north wall
        p.fill(103, c, 110, c + 2)  # and the south wall
    p.fill(72, 120, 78, 140)  # nurses' station
    p.carve(45, 6, 105, 25)  # day room
    p.carve(71, 26, 79, 29)  # the day room's wide doorway
    p.carve(22, 30, 28, 236)  # north corridor
    for k, c0 in enumerate(range(32, 222, 14)):
        p.room(f"side-{k:02d}", 6, c0, 20, c0 + 12)
        p.door(f"sidedoor-{k:02d}", 21, c0 + 6, horizontal=True)
    for c in (70, 190):
        p.carve(29, c - 3, 39, c + 3)  # passages from the corridor into the ward
    p.carve(10, 237, 132, 244)  # east corridor
    for k, r0 in enumerate(range(12, 120, 13)):
        p.room(f"single-{k:02d}", r0, 246, r0 + 11, 257)
        p.door(f"singledoor-{k:02d}", r0 + 6, 245, horizontal=False)
    p.carve(72, 231, 78, 236)  # the ward's east doorway
    for c in range(44, 226, 24):
        p.via(f"aisle-{c}", 62, c)
        p.via(f"aisle2-{c}", 90, c)
    for c in range(40, 236, 20):
        p.via(f"ncorr-{c}", 25, c)
    for r in range(20, 130, 20):
        p.via(f"ecorr-{r}", r, 240)
    p.via("station-w", 75, 110)
    p.via("station-e", 75, 150)
    p.via("ward-e", 75, 225)
    p.via("ward-w", 75, 35)
    p.via("dayroom", 60, 12)
    p.via("dayroom-door", 75, 27)
    p.via("dayroom-mid", 75, 15)
    p.via("dayroom-s", 95, 15)
    p.via("passage-w", 34, 70)
    p.via("passage-e", 34, 190)
    return p.finish("single-08", "dayroom"), p.about


def office_floor() -> tuple[GridMap, str]:
    p = Plan(
        "office_floor",
        180,
        240,
        "An open-plan office: meeting rooms along the north wall, a core (lifts, stairs) in\n"
        "the middle, clusters of desks (two rows back to back) on 6-cell aisles, a kitchen\n"
        "behind a wall with a wide opening in the south-west. start in the north-east\n"
        "meeting room, goal in the kitchen.",
    )
    p.carve(20, 2, 177, 237)  # open floor
    for k, c0 in enumerate(range(2, 224, 16)):
        p.room(f"meet-{k:02d}", 2, c0, 17, c0 + 14)
        p.door(f"meetdoor-{k:02d}", 18, c0 + 7, horizontal=True)
        p.carve(18, c0 + 5, 19, c0 + 9)
    p.fill(80, 100, 111, 139)  # the core
    p.fill(140, 2, 140, 90)  # the kitchen walls
    p.fill(140, 90, 177, 90)
    p.carve(140, 30, 140, 50)  # its opening
    for r in range(32, 132, 12):
        for c in range(12, 230, 18):
            if 70 <= r <= 118 and 84 <= c <= 150:
                continue  # aisles round the core
            p.fill(r, c, r + 3, c + 9)
    for r in range(26, 140, 24):  # aisle crossings
        for c in range(26, 230, 18):
            p.via(f"aisle-{r}-{c}", r, c)
    p.via("core-n", 75, 120)
    p.via("core-s", 116, 120)
    p.via("core-w", 95, 92)
    p.via("core-e", 95, 146)
    p.via("kitchen", 160, 40)
    p.via("kitchen-w", 165, 12)
    p.via("kitchen-door", 140, 40)
    for c in (130, 200):
        p.via(f"south-{c}", 160, c)
        p.via(f"southn-{c}", 140, c)
    return p.finish("meet-13", "kitchen-w"), p.about


def school() -> tuple[GridMap, str]:
    p = Plan(
        "school",
        200,
        210,
        "A school on an H plan: two wings of classrooms (16 deep, one door each) on both\n"
        "sides of a corridor, joined by an assembly hall across the middle. start in the\n"
        "south-east classroom, goal in the north-west one.",
    )
    for name, c in (("w", 40), ("e", 168)):
        p.carve(6, c - 3, 193, c + 3)  # the wing's corridor
        for r in range(12, 192, 20):
            p.via(f"{name}corr-{r}", r, c)
        for k, r0 in enumerate(range(6, 180, 15)):
            for side, c0, door in (("left", c - 20, c - 4), ("right", c + 5, c + 4)):
                if 77 <= r0 <= 110 and (side == "right") == (name == "w"):
                    continue  # the hall's side of the wing, where it meets the hall
                p.room(f"{name}{side}-{k:02d}", r0, c0, r0 + 13, c0 + 15)
                p.door(f"{name}{side}door-{k:02d}", r0 + 7, door, horizontal=False)
    p.carve(90, 44, 110, 164)  # the hall, opening onto both corridors
    p.fill(97, 95, 103, 113)  # the stage
    for c in (56, 78, 100, 122, 144):
        p.via(f"hall-{c}", 93, c)
        p.via(f"hall2-{c}", 107, c)
    return p.finish("eright-11", "wleft-00"), p.about


def clinic_ring() -> tuple[GridMap, str]:
    p = Plan(
        "clinic_ring",
        240,
        240,
        "A clinic round a courtyard: a 7-wide ring corridor with consulting rooms outside it,\n"
        "treatment rooms inside it on the north and south, the courtyard solid; a wall across\n"
        "the east side closes the ring, so there is one way round. An entrance hall in the south.\n"
        "start next to the divider on one side, goal right across it on the other.",
    )
    lo, hi = 30, 209  # outer edge of the ring corridor
    p.carve(lo, lo, lo + 6, hi)
    p.carve(hi - 6, lo, hi, hi)
    p.carve(lo, lo, hi, lo + 6)
    p.carve(lo, hi - 6, hi, hi)
    p.fill(118, hi - 6, 119, hi)  # the divider
    for k, x0 in enumerate(range(lo + 2, hi - 14, 15)):
        p.room(f"out-n-{k:02d}", lo - 16, x0, lo - 2, x0 + 13)
        p.door(f"out-ndoor-{k:02d}", lo - 1, x0 + 7, horizontal=True)
        p.room(f"out-w-{k:02d}", x0, lo - 16, x0 + 13, lo - 2)
        p.door(f"out-wdoor-{k:02d}", x0 + 7, lo - 1, horizontal=False)
        p.room(f"out-e-{k:02d}", x0, hi + 2, x0 + 13, hi + 16)
        p.door(f"out-edoor-{k:02d}", x0 + 7, hi + 1, horizontal=False)
        if x0 >= lo + 8:  # treatment rooms inside the ring, north and south
            p.room(f"in-n-{k:02d}", lo + 8, x0, lo + 21, x0 + 13)
            p.door(f"in-ndoor-{k:02d}", lo + 7, x0 + 7, horizontal=True)
            p.room(f"in-s-{k:02d}", hi - 21, x0, hi - 8, x0 + 13)
            p.door(f"in-sdoor-{k:02d}", hi - 7, x0 + 7, horizontal=True)
    p.carve(hi + 1, 100, 235, 139)  # entrance hall
    p.fill(220, 112, 224, 127)  # reception desk
    for x in range(lo + 3, hi, 20):
        p.via(f"ring-n-{x}", lo + 3, x)
        p.via(f"ring-s-{x}", hi - 3, x)
        if x > lo + 3:  # the corners are the north and south points'
            p.via(f"ring-w-{x}", x, lo + 3)
            p.via(f"ring-e-{x}", x, hi - 3)
    p.via("hall", 228, 105)
    p.via("hall-e", 215, 134)
    return p.finish("ring-e-113", "ring-e-133"), p.about


DRAWINGS = (care_home, hospital_ward, office_floor, school, clinic_ring)
"""The floors, in the order of ``docs/maps.md``."""


def check(gmap: GridMap) -> tuple[str, bool]:
    """The ``docs/maps.md`` row of a floor and whether every via point reaches the goal."""
    from envs.map_styles import goal_reachers
    from envs.maps import bfs_distances
    from envs.smdp import build_option_model
    from envs.smdp_values import greedy_rollout, task_q_values

    model = build_option_model(gmap, clearance=1.0, option_range=30.0, speed=1.0)
    reach = goal_reachers(model)
    route = greedy_rollout(model, task_q_values(model, 0.99), model.start, 0.99)
    start, goal = gmap.via_points[gmap.start], gmap.via_points[gmap.goal]
    bfs = bfs_distances(gmap.walls, start)[goal]
    rows, cols = gmap.shape
    options = len(route.actions) if route.reached_goal else "not reached"
    row = f"| `{gmap.name}` | {rows}x{cols} | {len(gmap.via_points)} | {bfs} | {options} |"
    if not reach.all():
        stuck = [model.state_names[s] for s in np.flatnonzero(~reach)]
        row += f" cannot reach the goal: {', '.join(stuck)}"
    return row, bool(reach.all())


def main(argv: list[str] | None = None) -> int:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    default = Path(str(resources.files("envs") / "maps" / "handmade_building"))
    parser.add_argument("--out", type=Path, default=default, help="folder for the map files")
    parser.add_argument("--check", action="store_true", help="build option models, print rows")
    args = parser.parse_args(argv)
    args.out.mkdir(parents=True, exist_ok=True)
    ok = True
    if args.check:
        print("| map | size | via points | start-goal BFS | options start->goal |")
        print("|---|---|---|---|---|")
    for draw in DRAWINGS:
        gmap, about = draw()
        comment = f"Hand-made building floor (docs/maps.md): {gmap.name}.\n{about}"
        save_map(gmap, args.out / f"{gmap.name}.txt", comment=comment)
        if args.check:
            row, good = check(gmap)
            print(row, flush=True)
            ok &= good
    return 0 if ok else 1


if __name__ == "__main__":
    sys.exit(main())
