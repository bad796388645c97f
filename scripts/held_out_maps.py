"""A second held-out set for ``ugrl transfer``, of a family its sequences never drew from.

The transfer sequences (``configs/transfer.yaml``, ``configs/transfer_zone.yaml``) are
hand-made maps and maps of the room generator (``envs.maps.generate_map``); their first
zero-shot set is more of the same two kinds. This script draws the second one with the
style generator (``envs.map_styles``), in styles that no map of either sequence has: city
blocks, a serpentine, a ring with dividers, a random-walk tunnel and a spiral. It writes them
to ``envs/maps/styled/`` and their zoned variants (``scripts/zoned_maps.py``'s zone on the
busiest optimal-route cell) to ``envs/maps/zoned_styled/``, each file with a comment naming
this script. Same arguments, same maps.

Example: ``python scripts/held_out_maps.py``
"""

from __future__ import annotations

import argparse
from pathlib import Path

from envs.map_styles import generate_styled_map
from envs.maps import save_map
from scripts.zoned_maps import zoned

HELD_OUT: tuple[tuple[str, int, int], ...] = (
    ("blocks", 32, 21),
    ("serpentine", 30, 22),
    ("ring", 34, 23),
    ("cave_walk", 32, 24),
    ("spiral", 32, 27),
)
"""``(style, side, seed)`` of each held-out map."""


def main(argv: list[str] | None = None) -> int:
    parser = argparse.ArgumentParser(description=__doc__)
    parser.add_argument("--out", type=Path, default=Path("envs/maps/styled"))
    parser.add_argument("--zoned-out", type=Path, default=Path("envs/maps/zoned_styled"))
    parser.add_argument("--radius", type=float, default=3.5, help="zone radius (cells)")
    args = parser.parse_args(argv)
    args.out.mkdir(parents=True, exist_ok=True)
    args.zoned_out.mkdir(parents=True, exist_ok=True)
    for style, side, seed in HELD_OUT:
        gmap = generate_styled_map(style, side, side, seed)
        drawn = f"generate_styled_map({style!r}, {side}, {side}, {seed})"
        comment = f"{drawn}: python scripts/held_out_maps.py"
        save_map(gmap, args.out / f"{style}.txt", comment=comment)
        zone = zoned(gmap, args.radius)
        comment = f"{drawn} with a zone: python scripts/held_out_maps.py --radius {args.radius:g}"
        save_map(zone, args.zoned_out / f"{style}.txt", comment=comment)
        print(f"{style}: {len(gmap.via_points)} via points, {int(zone.zones.sum())} zone cells")
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
