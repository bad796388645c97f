"""``make demo``: every experiment of the paper on its bundled map, and a summary table.

Each config runs every experiment whose section it has (``subgoal``, ``loop``, ...) once per
learner kind (``learner.kind`` overridden: ``tabular`` into ``out/<experiment>/``, ``deep``
into ``out/<experiment>-deep/``); the table lists each experiment's headline metrics and wall
time with one column per kind, side by side.
"""

from __future__ import annotations

import time
from collections.abc import Callable, Mapping, Sequence
from pathlib import Path
from typing import Any

from ugrl.config import LEARNER_KINDS, RunConfig, with_learner
from ugrl.experiments.common import write_json, write_text

Experiment = Callable[[RunConfig, Path], dict[str, Any]]


HEADLINES: dict[str, tuple[str, ...]] = {
    "subgoal": ("path_changed", "goal_reached", "subgoal_on_path_after", "task_value_kept"),
    "loop": (
        "followed_loop_while_commanded",
        "reverted_to_goal",
        "episodes_to_revert",
        "unbounded_loop_persists",
    ),
    "astro": (
        "first_run_reached_goal",
        "first_run_interventions",
        "first_run_duration_over_shortest",
        "repeated_run_duration_over_shortest",
        "more_efficient_on_repetition",
    ),
    "retrieval": ("success", "duration"),
}


def _cell(value: Any) -> str:
    return f"{value:.3f}" if isinstance(value, float) else str(value)


def headline_table(name: str, per_seed: Mapping[int, dict[str, Any]]) -> str:
    """One row per seed with the experiment's headline metrics (markdown)."""
    keys = [key for key in HEADLINES.get(name, ()) if all(key in m for m in per_seed.values())]
    rows = ["| seed | " + " | ".join(keys) + " |", "|---" * (len(keys) + 1) + "|"]
    rows += [
        f"| {seed} | " + " | ".join(_cell(metrics[key]) for key in keys) + " |"
        for seed, metrics in per_seed.items()
    ]
    return "\n".join(rows)


def run_demo(
    configs: Sequence[RunConfig],
    out: Path,
    experiments: Mapping[str, Experiment],
    learners: Sequence[str] = LEARNER_KINDS,
) -> str:
    """Run each configured experiment with each learner kind; return (and save) a markdown
    summary table with one column per kind. ``summary.json`` maps experiment -> kind ->
    metrics (with ``wall_s``)."""
    rows = [
        "| experiment | metric | " + " | ".join(learners) + " |",
        "|---|---|" + "---|" * len(learners),
    ]
    summary: dict[str, dict[str, Any]] = {}
    for config in configs:
        for name, run in experiments.items():
            if getattr(config, name, None) is None:
                continue
            results: dict[str, Any] = {}
            for kind in learners:
                folder = out / (name if kind == "tabular" else f"{name}-{kind}")
                began = time.perf_counter()
                metrics = run(with_learner(config, kind), folder)
                results[kind] = {**metrics, "wall_s": round(time.perf_counter() - began, 1)}
            summary[name] = results
            for key in (*HEADLINES.get(name, ()), "wall_s"):
                cells = [_demo_cell(results[kind], key) for kind in learners]
                if any(cells):
                    rows.append(f"| {name} | {key} | " + " | ".join(cells) + " |")
    table = "\n".join(rows)
    write_json(out / "summary.json", summary)
    write_text(out / "summary.md", table + "\n")
    return table


def _demo_cell(metrics: dict[str, Any], key: str) -> str:
    return _cell(metrics[key]) if key in metrics else ""
