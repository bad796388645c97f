"""The deep agent in a world beside its plan: zero-shot, the plan alone, untrained, adaptation.

Usage: ``python scripts/bench_deep_world.py [CONFIG] [--seeds 0 1] [--out DIR] [--leave-one-
style-out | --only-leave-one-style-out]`` (default ``configs/deep_world.yaml``). Runs ``ugrl
evaluate-deep CONFIG --out DIR`` (its ``metrics.json`` and ``report.md`` land in ``DIR``),
then, per seed, the same agent untrained (made with that seed, no sample) zero-shot on the
same held-out maps, and prints the tables of ``docs/results/deep_world.md``: per kind of
start (the floor plan's route crosses slow floor or a door and is worse than the optimum,
crosses with no way round, crosses neither), per style and per map, the duration ratio
against the true expected optimum of the plan alone (``plan_ratio``), the untrained agent
and the trained one, success and loops (summed over seeds), then samples to 95% of the true
optimum per held-out map for deep fine-tuning and the tabular learner from scratch, and
leave-one-style-out (``--only-leave-one-style-out``: that alone).
"""

from __future__ import annotations

import argparse
import statistics
from pathlib import Path
from typing import Any

import numpy as np
from stable_baselines3.common.utils import set_random_seed

from ugrl.deep.build import make_agent, make_env, make_vec_env, set_torch_threads
from ugrl.deep.evaluate import evaluate_deep, leave_one_style_out, zero_shot
from ugrl.deep.report import adaptation_table
from ugrl.deep.run_config import held_out_maps, load_deep_config, train_maps_of
from ugrl.package_data import CONFIG_DIR


def untrained(config: Any, seed: int) -> dict[str, Any]:
    """Zero-shot of the agent as made with ``seed``, before any sample."""
    run = config.model_copy(update={"seed": seed})
    set_torch_threads(run)
    train = train_maps_of(run)
    set_random_seed(seed)
    agent = make_agent(run, make_vec_env(run, train))
    return zero_shot(agent, make_env(run, held_out_maps(run, train), random_start=False))


def mean(values: list[float]) -> str:
    finite = [v for v in values if np.isfinite(v)]
    if not finite:
        return "-"
    if len(finite) == 1:
        return f"{finite[0]:.3f}"
    return f"{statistics.mean(finite):.3f} ({min(finite):.3f}-{max(finite):.3f})"


def block_table(title: str, learned: list[dict[str, Any]], before: list[dict[str, Any]]) -> None:
    print(
        f"| {title} | maps | starts | plan alone | untrained | deep zero-shot "
        "| deep success | deep loops | untrained success | untrained loops |"
    )
    print("|---|---|---|---|---|---|---|---|---|---|")
    for key in sorted({k for b in learned for k in b}):
        rows = [b[key] for b in learned if key in b]
        zero = [b[key] for b in before if key in b]
        print(
            f"| {key} | {rows[0]['maps']} | {rows[0]['starts']} | {rows[0]['plan_ratio']:.3f} "
            f"| {mean([r['duration_ratio'] for r in zero])} "
            f"| {mean([r['duration_ratio'] for r in rows])} "
            f"| {mean([r['success'] for r in rows])} | {sum(r['loops'] for r in rows)} "
            f"| {mean([r['success'] for r in zero])} | {sum(r['loops'] for r in zero)} |"
        )
    print()


def main(argv: list[str] | None = None) -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("config", nargs="?", default=str(CONFIG_DIR / "deep_world.yaml"))
    parser.add_argument("--seeds", nargs="+", type=int, default=None)
    parser.add_argument("--out", type=Path, default=Path("results/deep_world"))
    parser.add_argument(
        "--leave-one-style-out", action="store_true", help="evaluate.leave_one_style_out: true"
    )
    parser.add_argument(
        "--only-leave-one-style-out",
        action="store_true",
        help="run leave-one-style-out alone (per seed), nothing else",
    )
    args = parser.parse_args(argv)
    config = load_deep_config(args.config)
    update: dict[str, Any] = {"seeds": args.seeds} if args.seeds else {}
    if args.leave_one_style_out:
        update["leave_one_style_out"] = True
    config = config.model_copy(update={"evaluate": config.evaluate.model_copy(update=update)})
    if args.only_leave_one_style_out:
        set_torch_threads(config)
        runs = [
            leave_one_style_out(config.model_copy(update={"seed": s}))
            for s in config.evaluate.seeds
        ]
        print(f"seeds {config.evaluate.seeds}\n")
        loso_table(runs)
        return
    metrics = evaluate_deep(config, args.out)
    held = [r["held_out"] for r in metrics["runs"]]
    before = [untrained(config, s) for s in config.evaluate.seeds]
    print(f"seeds {config.evaluate.seeds}; evaluate-deep wall {metrics['wall_s']} s\n")
    block_table("starts", [h["per_world"] for h in held], [b["per_world"] for b in before])
    block_table("style", [h["per_style"] for h in held], [b["per_style"] for b in before])
    print("\n".join(adaptation_table(held, config.evaluate.adapt_budget)) + "\n")
    print(
        "| map | plan alone | untrained | deep zero-shot | success | loops | deep samples "
        "| tabular samples |"
    )
    print("|---|---|---|---|---|---|---|---|")
    for row, zero in zip(held[0]["per_map"], before[0]["per_map"], strict=True):
        print(
            f"| {row['map']} | {row.get('plan_ratio', 1.0):.3f} | {zero['duration_ratio']:.3f} "
            f"| {row['duration_ratio']:.3f} | {row['success']:.2f} | {row['loops']} "
            f"| {row['deep_samples_to_threshold']} | {row['tabular_samples_to_threshold']} |"
        )
    print()
    loso = [r["leave_one_style_out"] for r in metrics["runs"] if "leave_one_style_out" in r]
    if loso:
        loso_table(loso)


def loso_table(loso: list[dict[str, dict[str, Any]]]) -> None:
    print("| style left out | starts | success | loops | duration / shortest | plan alone |")
    print("|---|---|---|---|---|---|")
    for style in loso[0]:
        rows = [b[style] for b in loso]
        print(
            f"| {style} | {rows[0]['starts']} | {mean([r['success'] for r in rows])} "
            f"| {sum(r['loops'] for r in rows)} "
            f"| {mean([r['duration_ratio'] for r in rows])} "
            f"| {rows[0]['plan_ratio']:.3f} |"
        )


if __name__ == "__main__":
    main()
