"""Failure probabilities of ``search`` and ``pickup`` at the basket's via point, measured
in PyBullet, for the retrieval task model (``docs/retrieval.md``).

Each seed learns the task model and executes one greedy episode physically (random basket
pose, as ``scripts/retrieval_success.py``); every ``search`` and ``pickup`` attempted at the
object's via point is counted with its outcome. The estimate is the Laplace rule
``(failures + 1) / (attempts + 2)``: never 0 from a finite sample, so the model keeps a
retry, and close to the observed rate once attempts are many.

Example: ``python scripts/calibrate_retrieval.py --seeds 30 \
--out results/retrieval_calibration.json``
"""

from __future__ import annotations

import argparse
from pathlib import Path
from typing import Any

from ugrl.config_checks import load_config
from ugrl.experiments.common import write_json
from ugrl.experiments.retrieval import execute, learn_task_model, make_env


def calibrate(config_path: str, seeds: list[int]) -> dict[str, Any]:
    """Attempts and failures of ``search`` / ``pickup`` at the object via point, per seed."""
    config = load_config(config_path)
    spec = config.retrieval
    object_via = spec.object_via if spec is not None else "via-005"
    alpha = spec.physical_alpha if spec is not None else 0.2
    counts = {"search": [0, 0], "pickup": [0, 0]}  # [attempts, failures]
    runs = []
    for seed in seeds:
        cfg = config.model_copy(update={"seed": seed})
        learner, _ = learn_task_model(cfg)
        env = make_env(cfg, physics=True)
        try:
            result = execute(env, learner, seed, alpha)
        finally:
            env.close()
        tried = [
            o
            for o in result["options"]
            if o["option"] in counts and o["from"].startswith(f"{object_via}/")
        ]
        for option in tried:
            counts[option["option"]][0] += 1
            counts[option["option"]][1] += not option["success"]
        runs.append(
            {
                "seed": seed,
                "success": result["success"],
                "attempts": [(o["option"], o["success"], o["reason"]) for o in tried],
            }
        )
    return {
        "config": config_path,
        "seeds": seeds,
        "object_via": object_via,
        **{
            f"{name}_{key}": value
            for name, (attempts, failures) in counts.items()
            for key, value in (
                ("attempts", attempts),
                ("failures", failures),
                ("fail_p", (failures + 1) / (attempts + 2)),
            )
        },
        "runs": runs,
    }


def main(argv: list[str] | None = None) -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--config", default="configs/retrieval.yaml")
    ap.add_argument("--seeds", type=int, default=30)
    ap.add_argument("--first-seed", type=int, default=0)
    ap.add_argument("--out", type=Path, default=Path("results/retrieval_calibration.json"))
    args = ap.parse_args(argv)
    result = calibrate(args.config, list(range(args.first_seed, args.first_seed + args.seeds)))
    write_json(args.out, result)
    for name in ("search", "pickup"):
        print(
            f"{name}: {result[f'{name}_failures']} failures in {result[f'{name}_attempts']} "
            f"attempts -> fail_p {result[f'{name}_fail_p']:.3f}"
        )


if __name__ == "__main__":
    main()
