"""Episodes for the tabular learner to converge on a map, with no user and a preference user.

Usage: ``python scripts/bench_tabular.py --config configs/paper.yaml --seeds 10 --out out.json``
(``--planning 30``: the learner with prioritised sweeping).
The logic is :func:`ugrl.experiments.convergence.measure_convergence`.
"""

from __future__ import annotations

import argparse
import json
from pathlib import Path

from ugrl.config_checks import load_config
from ugrl.experiments.common import write_json
from ugrl.experiments.convergence import measure_convergence


def main(argv: list[str] | None = None) -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--config", default="configs/paper.yaml")
    parser.add_argument("--seeds", type=int, default=10, help="seeds 0..N-1")
    parser.add_argument("--episodes", type=int, default=1500, help="budget per run")
    parser.add_argument("--subgoal", default="via-007", help="the preference user's subgoal")
    parser.add_argument("--planning", type=int, default=None, help="backups per option")
    parser.add_argument("--out", type=Path, default=None)
    args = parser.parse_args(argv)
    config = load_config(args.config)
    if args.planning is not None:
        learner = config.learner.model_copy(update={"planning": args.planning})
        config = config.model_copy(update={"learner": learner})
    summary = measure_convergence(config, list(range(args.seeds)), args.episodes, args.subgoal)
    print(json.dumps({k: v for k, v in summary.items() if k != "runs"}, indent=2, allow_nan=False))
    if args.out is not None:
        write_json(args.out, summary)


if __name__ == "__main__":
    main()
