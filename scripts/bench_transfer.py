"""Guidance that carries over, measured: ``ugrl transfer`` for several rules and seeds, side by
side for the tabular and the deep learner, into ``docs/results/transfer.md``.

Each (rule, seed) is one ``ugrl transfer`` run of ``configs/transfer.yaml`` with that user
(its ``metrics.json`` under ``--runs``). The report gives, per learner, the interventions on
each map of the sequence, the ``disliked`` share beside its ceiling, and on the zero-shot
maps the share after the sequence beside the same learner with no user at all.

Example: ``python scripts/bench_transfer.py --rules prefer_primitive keep_clear --seeds 0 1``
"""

from __future__ import annotations

import argparse
import time
from pathlib import Path
from typing import Any

import numpy as np
from pydantic import TypeAdapter

from ugrl.config import GuidedUserConfig
from ugrl.config_checks import load_config
from ugrl.experiments.common import write_text
from ugrl.experiments.transfer import run_transfer

USERS: dict[str, dict[str, Any]] = {
    "prefer_primitive": {"kind": "prefer_primitive", "dislike": "line"},
    "keep_clear": {"kind": "keep_clear", "margin": 2.0},
    "avoid_zone": {"kind": "avoid_zone"},
    "contrarian": {  # the adversary: every proposal discouraged (a plugin user)
        "kind": "plugin",
        "path": "configs/plugins/contrarian.py",
        "class": "ContrarianUser",
        "args": {"patience": 20},
    },
}
CONFIGS: dict[str, str] = {"avoid_zone": "configs/transfer_zone.yaml"}
"""A rule's own maps (``avoid_zone`` needs zones); the others use ``--config``."""


def _mean(rows: list[list[float]]) -> list[float]:
    return [float(x) for x in np.mean(np.array(rows, dtype=float), axis=0)]


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__)
    parser.add_argument("--config", default="configs/transfer.yaml")
    parser.add_argument("--rules", nargs="+", choices=sorted(USERS), default=sorted(USERS))
    parser.add_argument("--seeds", type=int, nargs="+", default=[0, 1, 2])
    parser.add_argument("--learners", nargs="+", default=["tabular", "deep"])
    parser.add_argument("--runs", type=Path, default=Path("results/transfer"))
    parser.add_argument("--out", type=Path, default=Path("docs/results/transfer.md"))
    args = parser.parse_args()
    started = time.perf_counter()
    lines = [
        "# Guidance that carries over (`ugrl transfer`)",
        "",
        f"`python scripts/bench_transfer.py --rules {' '.join(args.rules)} --seeds "
        f"{' '.join(map(str, args.seeds))}` on `{args.config}` (`avoid_zone`: "
        f"`{CONFIGS['avoid_zone']}`; runs under `{args.runs}/`).",
        "",
    ]
    for rule in args.rules:
        base = load_config(CONFIGS.get(rule, args.config))
        per_seed = []
        for seed in args.seeds:
            user = TypeAdapter(GuidedUserConfig).validate_python(USERS[rule])
            config = base.model_copy(update={"seed": seed, "user": user})
            per_seed.append(run_transfer(config, args.runs / f"{rule}-seed{seed}", args.learners))
        lines += _rule_section(rule, USERS[rule], per_seed, args.learners, args.seeds)
    lines.insert(3, f"({time.perf_counter() - started:.0f} s on 2 shared cores.)")
    write_text(args.out, "\n".join(lines) + "\n")
    print("\n".join(lines))


def _rule_section(
    rule: str, user: dict[str, Any], runs: list[dict[str, Any]], learners: list[str], seeds
) -> list[str]:
    lines = [f"## {rule} (`user: {user}`)", ""]
    first = runs[0]["learners"][learners[0]]
    maps = [row["map"] for row in first["per_map"]]
    lines += [
        "Interventions per map of the sequence (mean over seeds "
        f"{', '.join(map(str, seeds))}), then `disliked` / `disliked_ceiling` after the map:",
        "",
        "| map | "
        + " | ".join(f"{k} interventions" for k in learners)
        + " | "
        + " | ".join(f"{k} disliked" for k in learners)
        + " | ceiling |",
        "|---|" + "---|" * (2 * len(learners) + 1),
    ]
    means = {
        k: {
            key: _mean([[row[key] for row in run["learners"][k]["per_map"]] for run in runs])
            for key in ("interventions", "disliked", "disliked_ceiling", "value_kept", "loops")
        }
        for k in learners
    }
    for i, name in enumerate(maps):
        lines.append(
            f"| {i + 1}. {name} | "
            + " | ".join(f"{means[k]['interventions'][i]:.1f}" for k in learners)
            + " | "
            + " | ".join(f"{means[k]['disliked'][i]:.2f}" for k in learners)
            + f" | {means[learners[0]]['disliked_ceiling'][i]:.2f} |"
        )
    lines += [
        "",
        "Zero-shot maps (no user): `disliked` after the sequence / with no user ever, and the "
        "ceiling:",
        "",
    ]
    lines += [
        "| map | "
        + " | ".join(f"{k} after / untrained" for k in learners)
        + " | ceiling | value kept (worst) |",
        "|---|" + "---|" * (len(learners) + 2),
    ]
    zero = first["zero_shot"]
    for i, row in enumerate(zero):
        cells = []
        kept = []
        for k in learners:
            after = np.mean([run["learners"][k]["zero_shot"][i]["disliked"] for run in runs])
            before = np.mean([run["learners"][k]["untrained"][i]["disliked"] for run in runs])
            kept.append(min(run["learners"][k]["zero_shot"][i]["value_kept"] for run in runs))
            cells.append(f"{after:.2f} / {before:.2f}")
        lines.append(
            f"| {row['map']} | "
            + " | ".join(cells)
            + f" | {row['disliked_ceiling']:.2f} | "
            + ", ".join(f"{k} {v:.3f}" for k, v in zip(learners, kept, strict=True))
            + " |"
        )

    def every(kind: str, key: str) -> list[float]:
        """``key`` of every guided and zero-shot map of every seed."""
        parts = ("per_map", "zero_shot")
        return [r[key] for run in runs for part in parts for r in run["learners"][kind][part]]

    loops = {k: sum(every(k, "loops")) for k in learners}
    worst = {k: min(every(k, "value_kept")) for k in learners}
    lines += [
        "",
        "Loops over every map and seed: "
        + ", ".join(f"{k} {v}" for k, v in loops.items())
        + "; worst value kept: "
        + ", ".join(f"{k} {v:.3f}" for k, v in worst.items())
        + " (the guarantee: 0.167).",
        "",
    ]
    return lines


if __name__ == "__main__":
    main()
