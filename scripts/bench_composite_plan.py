"""The guided deep learner acting on its planned composite optimum vs its composite critic.

Usage: ``python scripts/bench_composite_plan.py [CONFIG] [--methods deep_ours] [--seeds 3]``
(default ``configs/eval_deep_imitation.yaml``: every deep method from scratch, maps cave and
offices, users none, helpful, adversarial, conflicting and loop). Each cell of the config's
grid runs twice with the same seed, once with ``learner.deep.composite: plan`` (the default)
and once with ``critic`` (the ablation), and a markdown table goes to stdout
(``docs/results/composite_plan.md``): per map, user and method, the seeds whose final greedy
routes loop from some start, the worst start's task value kept (``value_min``, mean and
minimum over seeds, against the guarantee), the start's value, adherence and commands.
"""

from __future__ import annotations

import argparse
import statistics
import time
from typing import Any

from ugrl.evaluation.runs import run_grid
from ugrl.evaluation.schema import EvalConfig, load_eval_config


def with_composite(config: EvalConfig, composite: str) -> EvalConfig:
    deep = config.learner.deep.model_copy(update={"composite": composite})
    return config.model_copy(update={"learner": config.learner.model_copy(update={"deep": deep})})


def summary(runs: list[dict[str, Any]]) -> str:
    """``loops/seeds | value_min mean (min) | value | adherence | commands`` of one cell."""
    loops = sum(bool(r["loops"]) for r in runs)
    worst = [r["value_min"] for r in runs]
    adherence = [r["adherence"] for r in runs if r["adherence"] is not None]
    commands = statistics.mean(r["commands"] for r in runs)
    return " | ".join(
        [
            f"{loops}/{len(runs)}",
            f"{statistics.mean(worst):.3f} ({min(worst):.3f})",
            f"{statistics.mean(r['value'] for r in runs):.3f}",
            f"{statistics.mean(adherence):.2f}" if adherence else "-",
            f"{commands:.0f}",
        ]
    )


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("config", nargs="?", default="configs/eval_deep_imitation.yaml")
    parser.add_argument("--methods", nargs="+", default=["deep_ours"])
    parser.add_argument("--seeds", type=int, default=None, help="override the config's seeds")
    parser.add_argument("--workers", type=int, default=None)
    args = parser.parse_args()
    config = load_eval_config(args.config)
    update: dict[str, Any] = {"methods": args.methods}
    if args.seeds is not None:
        update["seeds"] = args.seeds
    config = config.model_copy(update=update)
    started = time.perf_counter()
    results = {c: run_grid(with_composite(config, c), args.workers) for c in ("plan", "critic")}
    wall = time.perf_counter() - started
    guarantee = results["plan"][0]["guarantee"]
    print(
        f"`python scripts/bench_composite_plan.py {args.config} --methods "
        f"{' '.join(args.methods)}` ({config.seeds} seeds, {config.episodes} episodes, "
        f"{config.command_episodes} commanded; {wall:.0f} s). The guarantee: {guarantee:.3f}.\n"
    )
    print(
        "| map | user | method | acts on | seeds looping | worst start's value kept, mean "
        "(min) | value at the start | adherence | commands |"
    )
    print("|---|---|---|---|---|---|---|---|---|")
    for spec in config.maps:
        for user in config.user_labels:
            for method in config.grid_methods:
                for composite, runs in results.items():
                    cell = [
                        r
                        for r in runs
                        if (r["map"], r["user"], r["method"]) == (spec.label, user, method)
                    ]
                    print(f"| {spec.label} | {user} | {method} | {composite} | {summary(cell)} |")
    for composite, runs in results.items():
        loops = sum(bool(r["loops"]) for r in runs)
        worst = min(r["value_min"] for r in runs)
        print(f"\n{composite}: {loops} of {len(runs)} runs loop; worst value kept {worst:.3f}.")


if __name__ == "__main__":
    main()
