"""Ours against the tuned peers, per user, from a ``ugrl tune-peers`` run's ``metrics.json``:
the best tuned peer on value kept, and the best among the tuned peers that never loop and
adhere to the helpful, noisy, sparse or conflicting user's subgoal at least as much as ours
(``ugrl.tune_peers.ours_against_peers``; the same table as the run's ``report.md``).

Usage: ``python scripts/ours_against_peers.py results/tune_peers_mid/metrics.json --ours ours``
"""

from __future__ import annotations

import argparse
import json
from pathlib import Path

from ugrl.tune_peers import OURS, ours_against_peers


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("metrics", type=Path, help="a tune-peers run's metrics.json")
    parser.add_argument("--ours", choices=OURS, default="ours")
    args = parser.parse_args()
    methods = json.loads(args.metrics.read_text(encoding="utf-8"))["methods"]
    if args.ours not in methods:
        parser.error(f"{args.metrics} has no method {args.ours!r} (it has {', '.join(methods)})")
    print("\n".join(ours_against_peers(methods, args.ours)))


if __name__ == "__main__":
    main()
