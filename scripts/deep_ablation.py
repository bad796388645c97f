"""The deep agent's design, one change at a time (``docs/deep.md``, "Ablation").

    python scripts/deep_ablation.py configs/deep_generalise.yaml --held-out-per-style 5 \
        --out results/deep_ablation
"""

from __future__ import annotations

import argparse
from pathlib import Path

from ugrl.deep.ablation import run_ablation
from ugrl.deep.run_config import load_deep_config


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("config", type=Path)
    parser.add_argument("--out", type=Path, default=Path("results/deep_ablation"))
    parser.add_argument("--seed", type=int, default=0)
    parser.add_argument(
        "--held-out-per-style", type=int, default=None, help="fewer held-out maps per style"
    )
    parser.add_argument("--only", nargs="+", default=None, help="run these variants only")
    args = parser.parse_args()
    config = load_deep_config(args.config)
    if args.held_out_per_style is not None and config.maps.held_out_styled is not None:
        styled = config.maps.held_out_styled.model_copy(update={"count": args.held_out_per_style})
        config = config.model_copy(
            update={"maps": config.maps.model_copy(update={"held_out_styled": styled})}
        )
    run_ablation(config, args.out, args.seed, args.only)
    print((args.out / "ablation.md").read_text(encoding="utf-8"))


if __name__ == "__main__":
    main()
