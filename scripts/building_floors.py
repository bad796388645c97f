"""Summarise (and draw) generated building floors: the table of ``docs/maps.md``.

Usage: ``python scripts/building_floors.py [--sides 150 300] [--seed 0] [--render DIR]``.
One floor per style and side (square, ``n_via`` the default of ``envs.buildings``); prints via
points (``start`` included), the 4-connected BFS distance from start to goal, the options on
the task-optimal route from start (clearance 1.0, option range 30, speed 1, gamma 0.99) and
the process seconds to generate the floor (its option model check included). ``--render DIR``
writes ``DIR/building-<style>.png`` of the first side with that route drawn.
"""

from __future__ import annotations

import argparse
import time
from pathlib import Path

from envs.buildings import BUILDING_STYLES, generate_building
from envs.maps import bfs_distances
from envs.rendering import render_rgb
from envs.smdp import build_option_model
from envs.smdp_values import greedy_rollout, task_q_values
from ugrl.experiments.common import write_png

GAMMA = 0.99


def main(argv: list[str] | None = None) -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--sides", type=int, nargs="+", default=[150, 300])
    parser.add_argument("--seed", type=int, default=0)
    parser.add_argument("--render", type=Path, default=None, help="write one PNG per style here")
    args = parser.parse_args(argv)
    print("| style | size | via points | start-goal BFS | options start->goal | seconds |")
    print("|---|---|---|---|---|---|")
    for style in BUILDING_STYLES:
        for k, side in enumerate(args.sides):
            started = time.process_time()
            floor = generate_building(style, side, side, args.seed)
            seconds = time.process_time() - started
            model = build_option_model(floor)
            route = greedy_rollout(model, task_q_values(model, GAMMA), model.start, GAMMA)
            start, goal = floor.via_points[floor.start], floor.via_points[floor.goal]
            bfs = bfs_distances(floor.walls, start)[goal]
            print(
                f"| `{style}` | {side}x{side} | {len(floor.via_points)} | {bfs} "
                f"| {len(route.actions)} | {seconds:.1f} |",
                flush=True,
            )
            if args.render is not None and k == 0:
                steps = zip(route.states, route.actions, strict=False)
                paths = [model.paths[(state, action)] for state, action in steps]
                image = render_rgb(floor, paths=paths, scale=max(1, 600 // side))
                write_png(args.render / f"building-{style}.png", image)


if __name__ == "__main__":
    main()
