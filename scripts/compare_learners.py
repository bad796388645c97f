"""Each experiment, tabular vs deep learner, over seeds: headline metrics and time per run.

Runs ``ugrl reproduce EXPERIMENT --learner KIND`` in-process for every (experiment, kind,
seed), one run at a time, and writes ``OUT/comparison.json`` (every run's metrics, wall and
CPU seconds) and ``OUT/comparison.md`` (per experiment and kind: the mean of each headline
metric over the seeds, ``True`` counted as 1, and the mean wall and CPU time).

Example: ``python scripts/compare_learners.py --experiments subgoal loop astro --seeds 0 1 2
--learners tabular deep --out results/learners``
"""

from __future__ import annotations

import argparse
import time
from pathlib import Path
from typing import Any

import numpy as np

from ugrl.cli import CONFIG_DIR, EXPERIMENTS, _experiment
from ugrl.config import LEARNER_KINDS
from ugrl.config_checks import load_config
from ugrl.experiments.common import write_json, write_text
from ugrl.experiments.demo import HEADLINES


def _mean(values: list[Any]) -> str:
    numbers = [float(v) for v in values if isinstance(v, (bool, int, float))]
    if not numbers:
        return "-"
    return f"{np.mean(numbers):.3f}" + (
        f" ({len(numbers)}/{len(values)})" if len(numbers) < len(values) else ""
    )


def table(runs: list[dict[str, Any]]) -> str:
    """Markdown: one row per (experiment, kind), mean over seeds of each headline metric."""
    lines = []
    for name in dict.fromkeys(r["experiment"] for r in runs):
        keys = HEADLINES.get(name, ())
        lines += [
            f"### {name}",
            "",
            "| learner | seeds | " + " | ".join(keys) + " | wall s | CPU s |",
            "|---|---|" + "---|" * (len(keys) + 2),
        ]
        for kind in dict.fromkeys(r["learner"] for r in runs if r["experiment"] == name):
            mine = [r for r in runs if r["experiment"] == name and r["learner"] == kind]
            cells = [_mean([r["metrics"].get(k) for r in mine]) for k in keys]
            cells += [_mean([r["wall_s"] for r in mine]), _mean([r["cpu_s"] for r in mine])]
            seeds = ",".join(str(r["seed"]) for r in mine)
            lines.append(f"| {kind} | {seeds} | " + " | ".join(cells) + " |")
        lines.append("")
    return "\n".join(lines)


def main(argv: list[str] | None = None) -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--experiments", nargs="+", default=["subgoal", "loop", "astro"])
    ap.add_argument("--learners", nargs="+", choices=LEARNER_KINDS, default=list(LEARNER_KINDS))
    ap.add_argument("--seeds", type=int, nargs="+", default=list(range(10)))
    ap.add_argument("--out", type=Path, default=Path("results/learners"))
    args = ap.parse_args(argv)
    runs: list[dict[str, Any]] = []
    for name in args.experiments:
        for kind in args.learners:
            config = load_config(CONFIG_DIR / EXPERIMENTS[name][1], kind)
            for seed in args.seeds:
                wall, cpu = time.perf_counter(), time.process_time()
                folder = args.out / name / kind / f"seed-{seed}"
                metrics = _experiment(name)(config.model_copy(update={"seed": seed}), folder)
                runs.append(
                    {
                        "experiment": name,
                        "learner": kind,
                        "seed": seed,
                        "wall_s": round(time.perf_counter() - wall, 2),
                        "cpu_s": round(time.process_time() - cpu, 2),
                        "metrics": metrics,
                    }
                )
                print(name, kind, seed, runs[-1]["wall_s"], "s", flush=True)
                write_json(args.out / "comparison.json", runs)
                write_text(args.out / "comparison.md", table(runs))
    print(table(runs))


if __name__ == "__main__":
    main()
