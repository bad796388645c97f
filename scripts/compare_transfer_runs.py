"""Variants of one learner over ``ugrl transfer`` runs, side by side: the held-out adherence.

Each ``--variant LABEL=DIR`` names the run folders of one variant (``DIR/*/metrics.json``,
as ``scripts/bench_transfer.py --runs DIR`` writes them, one folder per rule and seed). Per
variant: the seeds, on each held-out map (both sets) the mean over seeds of ``disliked -
disliked_ceiling``, how many maps are more than 0.10 above their ceiling, the mean gap, the
interventions on map 1 and on maps 6 and later, the mean clamped ``r_U`` over the held-out
options the rule dislikes and accepts (where the run has them), and the worst value kept
and the loops over every map and seed. Only folders of ``--rule`` (and of ``--seeds``, when
given) count.

Example: ``python scripts/compare_transfer_runs.py --variant all=results/t --variant
accepted=results/t-accepted --rule prefer_primitive --out docs/results/transfer_silence.md``
"""

from __future__ import annotations

import argparse
import json
from pathlib import Path
from typing import Any

import numpy as np

from ugrl.experiments.common import write_text
from ugrl.experiments.transfer import ROW_SETS, ZERO_SHOT_SETS

GAP = 0.10
"""The issue's target: held-out ``disliked`` within this of the ceiling."""


def load_runs(
    folder: Path, rule: str, learner: str, seeds: list[int] | None = None
) -> dict[int, dict[str, Any]]:
    """``{seed: learners.<learner>}`` of every ``rule`` run under ``folder`` (of ``seeds``)."""
    runs = {}
    for path in sorted(folder.glob("*/metrics.json")):
        data = json.loads(path.read_text())
        if seeds is not None and int(data["seed"]) not in seeds:
            continue
        if data.get("user", {}).get("kind") == rule and learner in data["learners"]:
            runs[int(data["seed"])] = data["learners"][learner]
    if not runs:
        raise SystemExit(f"no {rule} run of learner {learner} under {folder}")
    return runs


def table(variants: dict[str, dict[int, dict[str, Any]]]) -> list[str]:
    """One row per variant: held-out gap per map, then the summary columns."""
    first = next(iter(next(iter(variants.values())).values()))
    maps = [row["map"] for part in ZERO_SHOT_SETS for row in first[part]]
    lines = [
        "| variant | seeds | "
        + " | ".join(maps)
        + f" | maps > {GAP:.2f} | mean gap | interventions map 1 / maps 6+ "
        "| held-out r_U disliked / accepted | worst kept | loops |",
        "|---|---|" + "---|" * (len(maps) + 6),
    ]
    for label, runs in variants.items():
        gaps = np.array(
            [
                [r["disliked"] - r["disliked_ceiling"] for part in ZERO_SHOT_SETS for r in m[part]]
                for m in runs.values()
            ]
        ).mean(axis=0)
        counts = np.array([[r["interventions"] for r in m["per_map"]] for m in runs.values()])
        rows = [r for m in runs.values() for part in ROW_SETS for r in m[part]]
        held_out = [r for m in runs.values() for part in ZERO_SHOT_SETS for r in m[part]]
        r_user = (
            " / ".join(
                f"{np.mean([r[key] for r in held_out]):+.3f}"
                for key in ("r_user_disliked", "r_user_accepted")
            )
            if all("r_user_disliked" in r for r in held_out)
            else "-"
        )
        lines.append(
            f"| {label} | {min(runs)}-{max(runs)} ({len(runs)}) | "
            + " | ".join(f"{g:.2f}" for g in gaps)
            + f" | {int((gaps > GAP).sum())} | {gaps.mean():.3f} | "
            f"{counts[:, 0].mean():.1f} / {counts[:, 5:].mean():.1f} | {r_user} | "
            f"{min(r['value_kept'] for r in rows):.3f} | {sum(r['loops'] for r in rows)} |"
        )
    return lines


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__)
    parser.add_argument("--variant", action="append", required=True, metavar="LABEL=DIR")
    parser.add_argument("--rule", default="prefer_primitive")
    parser.add_argument("--learner", default="deep")
    parser.add_argument("--seeds", type=int, nargs="+")
    parser.add_argument("--out", type=Path)
    args = parser.parse_args()
    variants = {}
    for spec in args.variant:
        label, sep, folder = spec.partition("=")
        if not sep:
            parser.error(f"--variant {spec!r}: expected LABEL=DIR")
        variants[label] = load_runs(Path(folder), args.rule, args.learner, args.seeds)
    lines = table(variants)
    if args.out is not None:
        write_text(args.out, "\n".join(lines) + "\n")
    print("\n".join(lines))


if __name__ == "__main__":
    main()
