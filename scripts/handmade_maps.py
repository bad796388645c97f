"""Summarise (and optionally draw) the hand-made test maps in ``envs/maps/handmade/``.

Usage: ``python scripts/handmade_maps.py [--render DIR]``. Prints the table of
``docs/maps.md`` ("Hand-made test maps"): size, via points (start not counted), the 4-connected
BFS distance from start to goal, and the options on the task-optimal greedy route from start
in the option model (clearance 1.0, option range 30, speed 1, gamma 0.99). ``--render DIR``
writes ``DIR/<map>.png`` with that route drawn, to check by eye that a map shows its name.
"""

from __future__ import annotations

import argparse
from importlib import resources
from pathlib import Path

from envs.maps import bfs_distances, load_map
from envs.rendering import render_rgb
from envs.smdp import build_option_model
from envs.smdp_values import greedy_rollout, task_q_values
from ugrl.experiments.common import write_png

GAMMA = 0.99


def main(argv: list[str] | None = None) -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--render", type=Path, default=None, help="write one PNG per map here")
    args = parser.parse_args(argv)
    folder = Path(str(resources.files("envs") / "maps" / "handmade"))
    if args.render is not None:
        args.render.mkdir(parents=True, exist_ok=True)
    print("| map | size | via points | start-goal BFS | options start->goal |")
    print("|---|---|---|---|---|")
    for path in sorted(folder.glob("*.txt")):
        grid_map = load_map(path)
        model = build_option_model(grid_map, clearance=1.0, option_range=30.0, speed=1.0)
        route = greedy_rollout(model, task_q_values(model, GAMMA), model.start, GAMMA)
        start, goal = grid_map.via_points[grid_map.start], grid_map.via_points[grid_map.goal]
        bfs = bfs_distances(grid_map.walls, start)[goal]
        rows, cols = grid_map.shape
        options = len(route.actions) if route.reached_goal else "not reached"
        vias = len(grid_map.via_points) - 1
        print(f"| `{grid_map.name}` | {rows}x{cols} | {vias} | {bfs} | {options} |")
        if args.render is not None:
            steps = zip(route.states, route.actions, strict=False)
            paths = [model.paths[(state, action)] for state, action in steps]
            write_png(args.render / f"{path.stem}.png", render_rgb(grid_map, paths=paths, scale=10))


if __name__ == "__main__":
    main()
