"""Retrieval success rate and mean duration over seeds (random basket pose per seed).

Example: ``python scripts/retrieval_success.py --config configs/retrieval.yaml --seeds 20
--learner deep --out results/retrieval_success_deep.json`` (``--learner`` overrides the
config's ``learner.kind``).
"""

from __future__ import annotations

import argparse
from pathlib import Path

from ugrl.config import LEARNER_KINDS
from ugrl.config_checks import load_config
from ugrl.experiments.common import write_json
from ugrl.experiments.retrieval import success_rate


def main(argv: list[str] | None = None) -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--config", default="configs/retrieval.yaml")
    ap.add_argument("--seeds", type=int, default=None, help="default: retrieval.success_seeds")
    ap.add_argument("--first-seed", type=int, default=0)
    ap.add_argument("--learner", choices=LEARNER_KINDS, default=None)
    ap.add_argument("--out", type=Path, default=Path("results/retrieval_success.json"))
    args = ap.parse_args(argv)
    config = load_config(args.config, args.learner)
    n = args.seeds or (config.retrieval.success_seeds if config.retrieval else 20)
    result = success_rate(config, list(range(args.first_seed, args.first_seed + n)))
    write_json(args.out, result)
    print(
        f"{result['learner']}: success {result['success_rate']:.2f} over {n} seeds; "
        f"mean duration (successes) {result['mean_duration_success']}; "
        f"{result['sim_steps_per_s']:.0f} sim steps/s"
    )


if __name__ == "__main__":
    main()
