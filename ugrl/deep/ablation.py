"""The ablation of ``docs/deep.md``: one design change at a time, zero-shot on two map sets.

Each variant is a set of overrides of a base config's sections; it trains one seed on its own
training maps and is evaluated zero-shot, without any sample there, on the held-out maps of
the base config split into sets by how they were made (``style_of``: generated styles, or
``listed`` files such as the hand-made maps), every failure counted.
"""

from __future__ import annotations

import time
from collections.abc import Sequence
from pathlib import Path
from typing import Any

from ugrl.deep.build import make_env, set_torch_threads
from ugrl.deep.evaluate import train_deep, zero_shot
from ugrl.deep.run_config import (
    DeepRunConfig,
    held_out_maps,
    style_of,
    train_maps_of,
    with_overrides,
)
from ugrl.experiments.common import write_json, write_text

ROOMS_ONLY: dict[str, Any] = {
    "train": [],
    "train_styled": None,
    "train_generated": {"count": 32, "size_range": [24, 32], "first_seed": 1000},
}
"""The earlier training set: 32 maps of the room/door generator only."""

EARLIER_LEARNER: dict[str, Any] = {"n_envs": 1, "total_timesteps": 8000}
"""How the earlier design learned: one env, a gradient step every 4 samples, 8000 samples."""
EARLIER_AGENT: dict[str, Any] = {
    "value_iteration": False,
    "graph_rounds": 3,
    "grid_encoder": True,
    "train_freq": 4,
    "reward_gradient_steps": 4,
}

VARIANTS: dict[str, dict[str, dict[str, Any]]] = {
    "before: 32 room maps, grid + 3 rounds of message passing": {
        "maps": ROOMS_ONLY,
        "agent": EARLIER_AGENT,
        "train": EARLIER_LEARNER,
    },
    "12 styles, grid + 3 rounds of message passing": {
        "agent": EARLIER_AGENT,
        "train": EARLIER_LEARNER,
    },
    "12 styles, value iteration capped at 3 rounds": {"agent": {"value_rounds": 3}},
    "12 styles, value iteration to the fixed point + grid + 3 rounds": {
        "agent": {"graph_rounds": 3, "grid_encoder": True},
    },
    "12 styles, value iteration to the fixed point (shipped)": {},
    "value iteration to the fixed point, 8 envs (a gradient step per 8 samples)": {
        "train": {"n_envs": 8}
    },
    "value iteration to the fixed point, untrained (no gradient step)": {
        "train": {"total_timesteps": 1}
    },
}


def run_ablation(
    config: DeepRunConfig, out: Path, seed: int = 0, only: Sequence[str] | None = None
) -> dict[str, Any]:
    """Every variant of :data:`VARIANTS` (or the ``only`` ones) on ``config``; writes
    ``ablation.json`` and ``ablation.md`` under ``out`` and returns the rows."""
    unknown = sorted(set(only or ()) - set(VARIANTS))
    if unknown:
        raise ValueError(f"unknown ablation variant(s) {unknown}; known: {list(VARIANTS)}")
    set_torch_threads(config)
    held = held_out_maps(config)
    sets: dict[str, list[Any]] = {}
    for gmap in held:
        sets.setdefault("hand-made" if style_of(gmap) == "listed" else "generated", []).append(gmap)
    envs = {name: make_env(config, maps, random_start=False) for name, maps in sets.items()}
    rows = []
    for name, overrides in VARIANTS.items():
        if only is not None and name not in only:
            continue
        run = with_overrides(config, overrides).model_copy(update={"seed": seed})
        train_maps = train_maps_of(run)
        started, cpu = time.perf_counter(), time.process_time()
        agent, _, _ = train_deep(run, train_maps, make_env(run, train_maps[:1], random_start=False))
        row: dict[str, Any] = {
            "variant": name,
            "train_maps": len(train_maps),
            "samples": agent.num_timesteps,
            "train_wall_s": round(time.perf_counter() - started, 1),
            "train_cpu_s": round(time.process_time() - cpu, 1),
        }
        for set_name, env in envs.items():
            block = zero_shot(agent, env)
            row[set_name] = {k: block[k] for k in ("success", "loops", "duration_ratio", "starts")}
            row[set_name]["failed_starts"] = round(block["starts"] * (1 - block["success"]))
        rows.append(row)
        print(row, flush=True)
    out.mkdir(parents=True, exist_ok=True)
    write_json(out / "ablation.json", {"seed": seed, "rows": rows})
    write_text(out / "ablation.md", ablation_table(rows, list(envs)))
    return {"rows": rows}


def ablation_table(rows: list[dict[str, Any]], sets: list[str]) -> str:
    head = "| variant | training maps | samples | train CPU s |"
    rule = "|---|---|---|---|"
    for s in sets:
        head += f" {s}: success | {s}: failed starts | {s}: loops | {s}: duration / shortest |"
        rule += "---|---|---|---|"
    lines = [head, rule]
    for r in rows:
        line = f"| {r['variant']} | {r['train_maps']} | {r['samples']} | {r['train_cpu_s']} |"
        for s in sets:
            b = r[s]
            line += (
                f" {b['success']:.3f} | {b['failed_starts']}/{b['starts']} | {b['loops']} "
                f"| {b['duration_ratio']:.3f} |"
            )
        lines.append(line)
    return "\n".join(lines) + "\n"
