"""Zoned variants of the hand-made maps (``envs/maps/zoned/``), for ``avoid_zone`` users.

A zone is floor a person would rather the robot kept out of. On each map it is put where it
matters: a disc of free cells (radius ``--radius``) around the cell that the task-optimal
routes from every start pass most often, so the robot alone crosses it and a user who
dislikes it has something to say. Cells within 2 of a via point stay outside the zone. The
files are written with the map format's ``:`` cells (``docs/maps.md``) and a comment naming
this script.

Example: ``python scripts/zoned_maps.py --out envs/maps/zoned``
"""

from __future__ import annotations

import argparse
from pathlib import Path

import numpy as np

from envs.maps import GridMap, load_map, save_map
from envs.smdp import build_option_model
from envs.smdp_values import greedy_rollout, scaled_task
from envs.supervisor import round_cells

HANDMADE = Path(__file__).resolve().parents[1] / "envs" / "maps" / "handmade"
GAMMA = 0.99


def zoned(gmap: GridMap, radius: float) -> GridMap:
    """``gmap`` with a zone on its busiest optimal-route cell."""
    model = build_option_model(gmap)
    q = scaled_task(model, GAMMA).q
    visits = np.zeros(gmap.shape)
    for start in model.starts:
        route = greedy_rollout(model, q, start, GAMMA)
        for s, a in zip(route.states, route.actions, strict=False):
            cells = round_cells(model.paths[(s, a)])
            visits[cells[:, 0], cells[:, 1]] += 1
    rows, cols = np.indices(gmap.shape)
    near_via = np.zeros(gmap.shape, dtype=bool)
    for r, c in gmap.via_points.values():
        near_via |= np.hypot(rows - r, cols - c) <= 2.0
    visits[near_via | gmap.walls] = 0
    r0, c0 = np.unravel_index(int(np.argmax(visits)), gmap.shape)
    zone = (np.hypot(rows - r0, cols - c0) <= radius) & ~gmap.walls & ~near_via
    return GridMap(
        name=f"{gmap.name}_zoned",
        walls=gmap.walls,
        via_points=gmap.via_points,
        start=gmap.start,
        goal=gmap.goal,
        zones=zone,
    )


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__)
    parser.add_argument("--out", type=Path, default=Path("envs/maps/zoned"))
    parser.add_argument("--radius", type=float, default=3.5)
    args = parser.parse_args()
    args.out.mkdir(parents=True, exist_ok=True)
    for path in sorted(HANDMADE.glob("*.txt")):
        gmap = zoned(load_map(path), args.radius)
        target = args.out / f"{path.stem}.txt"
        comment = f"{path.name} with a zone: python scripts/zoned_maps.py --radius {args.radius:g}"
        save_map(gmap, target, comment=comment)
        print(f"{target}: {int(gmap.zones.sum())} zone cells")


if __name__ == "__main__":
    main()
