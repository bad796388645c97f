"""Summarise the maps with a world (slow floor, doors): the plan's optimum against the truth.

Usage: ``python scripts/world_maps.py [--seeds 3] [--render DIR]``. Prints the table of
``docs/maps.md`` ("The world"): for the hand-made world maps (``envs/maps/handmade_world/``)
and the world variants of every map style (``generate_world_map(style, 32, 40, seed,
doors=2)``), the doors and slow cells, the states of the exact model (via points x known
doors), the floor plan's optimal duration from ``start``, the world's true expected optimum
(``WorldModel.durations``) and their ratio, ``H_w`` of the plan and of the world, and the
process seconds to build the world and solve it. Env defaults: clearance 1, option range 30,
speed 1, ``slow_speed`` 0.5, ``door_shut_p`` 0.5, ``door_sight`` 3, gamma 0.99.
"""

from __future__ import annotations

import argparse
import time
from importlib import resources
from pathlib import Path

from envs.map_styles import STYLES, generate_world_map
from envs.maps import GridMap, load_map
from envs.rendering import render_rgb
from envs.smdp import build_option_model
from envs.smdp_values import shortest_durations, weighted_horizon
from envs.world import World, WorldSettings
from ugrl.experiments.common import write_png

GAMMA = 0.99


def row(gmap: GridMap) -> str:
    plan = build_option_model(gmap)
    started = time.process_time()
    world = World(gmap, plan, 1.0, 1.0, WorldSettings())
    exact = world.exact
    truth = float(exact.durations(GAMMA)[plan.start])
    seconds = time.process_time() - started
    planned = float(shortest_durations(plan, GAMMA)[plan.start])
    return (
        f"| `{gmap.name}` | {world.n_doors} | {int(gmap.slow.sum())} | {exact.model.n_states} "
        f"| {planned:.1f} | {truth:.1f} | {truth / planned:.3f} "
        f"| {weighted_horizon(plan, GAMMA):.3g} | {weighted_horizon(exact.model, GAMMA):.3g} "
        f"| {seconds:.2f} |"
    )


def main(argv: list[str] | None = None) -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--seeds", type=int, default=3, help="styled maps per style")
    parser.add_argument("--render", type=Path, default=None, help="write one PNG per map here")
    args = parser.parse_args(argv)
    folder = Path(str(resources.files("envs") / "maps" / "handmade_world"))
    maps = [load_map(path) for path in sorted(folder.glob("*.txt"))]
    maps += [
        generate_world_map(style, 32, 40, seed, doors=2)
        for style in STYLES
        for seed in range(args.seeds)
    ]
    print(
        "| map | doors | slow cells | exact states | plan optimum | world optimum | ratio "
        "| H_w plan | H_w world | seconds |"
    )
    print("|---|---|---|---|---|---|---|---|---|---|")
    for gmap in maps:
        print(row(gmap))
        if args.render is not None:
            args.render.mkdir(parents=True, exist_ok=True)
            write_png(args.render / f"{gmap.name}.png", render_rgb(gmap))


if __name__ == "__main__":
    main()
