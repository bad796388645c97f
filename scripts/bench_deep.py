"""Deep agent throughput while learning, variants side by side (``docs/deep.md``).

python scripts/bench_deep.py configs/deep_generalise.yaml --out results/bench/deep.json
"""

from __future__ import annotations

import argparse
from pathlib import Path

from ugrl.deep.run_config import load_deep_config
from ugrl.deep.throughput import measure, prior_pass_ms
from ugrl.experiments.common import write_json


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("config", type=Path)
    parser.add_argument("--samples", type=int, default=2000)
    parser.add_argument("--out", type=Path, default=Path("results/bench/deep.json"))
    parser.add_argument(
        "--variants", nargs="+", default=None, help="these rows of VARIANTS only (default: all)"
    )
    parser.add_argument(
        "--prior", action="store_true", help="time the value-iteration prior's pass only"
    )
    args = parser.parse_args()
    if args.prior:
        ms = prior_pass_ms(load_deep_config(args.config))
        print(f"value-iteration prior, forward + backward, batch of 128: {ms:.2f} ms")
        return
    rows = measure(load_deep_config(args.config), args.samples, variants=args.variants)
    write_json(args.out, {"config": str(args.config), "samples": args.samples, "rows": rows})
    for row in rows:
        print(f"{row['variant']}: {row['samples_per_s_cpu']} samples/s (x{row['ratio']})")


if __name__ == "__main__":
    main()
