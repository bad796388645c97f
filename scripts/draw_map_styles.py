"""Draw one map per style of ``envs.map_styles`` and print the table of ``docs/maps.md``.

Usage: ``python scripts/draw_map_styles.py [--out docs/img] [--rows 32] [--cols 40] [--seed 0]``,
or ``--smallest-max-via N`` to print instead, per style, the smallest ``max_via`` (6..16) with
which seeds ``0..N-1`` all yield a map of that size.
Writes ``OUT/map-style-<style>.png``: the map (walls dark, via points blue, goal red) with the
task-optimal option route from ``start`` drawn in orange (option model: clearance 1.0, option
range 30, speed 1, gamma 0.99). The table gives per style the via points (start not counted),
the 4-connected BFS distance from start to goal, the options on that route, and the seconds
(process time) to generate the map and build its option model.
"""

from __future__ import annotations

import argparse
import time
from pathlib import Path

import numpy as np

from envs.map_styles import STYLES, generate_styled_map
from envs.maps import bfs_distances
from envs.rendering import render_rgb
from envs.smdp import build_option_model
from envs.smdp_values import greedy_rollout, task_q_values
from ugrl.experiments.common import write_png

GAMMA = 0.99


def _smallest_max_via(style: str, rows: int, cols: int, seeds: int) -> int | None:
    """Smallest via budget for which every seed yields a map (``None``: not even 16)."""
    for max_via in range(6, 17):
        try:
            for seed in range(seeds):
                generate_styled_map(style, rows, cols, seed, max_via=max_via)
        except ValueError:
            continue
        return max_via
    return None


def main(argv: list[str] | None = None) -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--out", type=Path, default=Path("docs/img"))
    parser.add_argument("--rows", type=int, default=32)
    parser.add_argument("--cols", type=int, default=40)
    parser.add_argument("--seed", type=int, default=0)
    parser.add_argument("--max-via", type=int, default=16)
    parser.add_argument("--scale", type=int, default=5, help="pixels per cell")
    parser.add_argument("--styles", nargs="*", default=list(STYLES))
    parser.add_argument("--smallest-max-via", type=int, default=0, metavar="SEEDS")
    args = parser.parse_args(argv)
    if args.smallest_max_via:
        for style in args.styles:
            print(
                f"{style}: {_smallest_max_via(style, args.rows, args.cols, args.smallest_max_via)}"
            )
        return
    args.out.mkdir(parents=True, exist_ok=True)
    print("| style | size | via points | start-goal BFS | options start->goal | seconds |")
    print("|---|---|---|---|---|---|")
    for style in args.styles:
        t0 = time.process_time()
        gmap = generate_styled_map(style, args.rows, args.cols, args.seed, max_via=args.max_via)
        model = build_option_model(gmap, clearance=1.0, option_range=30.0, speed=1.0)
        seconds = time.process_time() - t0
        route = greedy_rollout(model, task_q_values(model, GAMMA), model.start, GAMMA)
        steps = zip(route.states, route.actions, strict=False)
        paths = [model.paths[(state, action)] for state, action in steps]
        start, goal = gmap.via_points[gmap.start], gmap.via_points[gmap.goal]
        bfs = bfs_distances(gmap.walls, start)[goal]
        options = len(route.actions) if route.reached_goal else "not reached"
        vias = len(gmap.via_points) - 1
        print(
            f"| `{style}` | {args.rows}x{args.cols} | {vias} | {bfs} | {options} | {seconds:.2f} |"
        )
        image = render_rgb(gmap, paths=[np.concatenate(paths)] if paths else [], scale=args.scale)
        write_png(args.out / f"map-style-{style}.png", image)


if __name__ == "__main__":
    main()
