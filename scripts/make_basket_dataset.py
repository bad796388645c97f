"""Render a labelled pink-basket image set (thin wrapper over ``envs.basket_frames``).

Example: ``python scripts/make_basket_dataset.py results/basket128 --n 300 --size 128x128``;
``--hard`` draws the randomised set (other pinks, rooms, lights, occluders, sizes): the
report's test set is ``--hard --n 4000 --seed 7000`` (128x128) and ``--hard --n 1500 --seed
7001`` (320x240), seeds that ``scripts/fit_basket_colour.py`` never uses (it fits on
1000-1002 and validates on 1500-1501).
"""

from __future__ import annotations

import argparse
import time

from envs.basket_frames import generate_dataset
from perception.dataset_config import DatasetConfig, hard_config


def main(argv: list[str] | None = None) -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("out_dir", help="output directory (rgb/, depth/, labels.jsonl)")
    ap.add_argument("--n", type=int, default=300, help="number of frames")
    ap.add_argument("--size", default="128x128", help="WIDTHxHEIGHT in pixels")
    ap.add_argument("--fov", type=float, default=60.0, help="vertical field of view, degrees")
    ap.add_argument("--seed", type=int, default=0)
    ap.add_argument("--shadow-prob", type=float, default=0.2)
    ap.add_argument("--absent-prob", type=float, default=0.15, help="share of basket-free frames")
    ap.add_argument("--hard", action="store_true", help="the randomised set (hard_config)")
    args = ap.parse_args(argv)
    try:
        width, height = (int(v) for v in args.size.lower().split("x"))
    except ValueError:
        ap.error(f"--size must be WIDTHxHEIGHT, got {args.size!r}")
    common = {
        "fov_deg": args.fov,
        "shadow_prob": args.shadow_prob,
        "absent_prob": args.absent_prob,
    }
    if args.hard:
        cfg = hard_config(args.n, width, height, args.seed, **common)
    else:
        cfg = DatasetConfig(n_images=args.n, width=width, height=height, seed=args.seed, **common)
    t0 = time.perf_counter()
    labels = generate_dataset(args.out_dir, cfg)
    n_vis = sum(lab.visible for lab in labels)
    n_neg = sum(lab.visible_px == 0 for lab in labels)
    print(
        f"wrote {len(labels)} frames to {args.out_dir} in {time.perf_counter() - t0:.1f} s: "
        f"{n_vis} with the basket visible, {n_neg} without"
    )


if __name__ == "__main__":
    main()
