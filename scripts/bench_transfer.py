"""Guidance that carries over, measured: ``ugrl transfer`` for several rules and seeds, side by
side for the tabular and the deep learner, into ``docs/results/transfer.md``.

Each (rule, seed) is one ``ugrl transfer`` run of ``configs/transfer.yaml`` with that user
(its ``metrics.json`` under ``--runs``). The report gives, per learner, the interventions on
each map of the sequence, the ``disliked`` share beside its ceiling, and on each held-out set
(``zero_shot_maps``, ``zero_shot_family``) the share after the sequence beside the same
learner never guided and the deep agent's planner prior alone; then the loops and the worst
value kept over every map, start and seed (the tabular learner's also right after the user,
before it settled) and the deep learner's interventions on maps 6-10 against map 1's and the
tabular learner's.

Example: ``python scripts/bench_transfer.py --rules prefer_primitive keep_clear --seeds 0 1``
"""

from __future__ import annotations

import argparse
import sys
import time
from pathlib import Path
from typing import Any

import numpy as np
from pydantic import TypeAdapter

from algos.deep.reward_net import COMMAND_TARGETS, SILENCES
from ugrl.config import GuidedUserConfig
from ugrl.config_checks import load_config
from ugrl.experiments.common import write_text
from ugrl.experiments.transfer import ROW_SETS, run_transfer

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
    "back_and_forth": {  # the loop user: back to the via point just left (a plugin user)
        "kind": "plugin",
        "path": "configs/plugins/back_and_forth.py",
        "class": "BackAndForthUser",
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
    parser.add_argument(
        "--refit-unwatched",
        action="store_true",
        help="ablation: refit the reward network on maps no user watches too",
    )
    parser.add_argument(
        "--alternative",
        choices=("none", "subgoal", "joystick"),
        help="what a rule user names when it dislikes a proposal (envs.rule_users.RuleUser; "
        "default: none, it discourages)",
    )
    parser.add_argument(
        "--silence",
        choices=SILENCES,
        help="ablation: learner.deep.silence for every rule (default: the config's)",
    )
    parser.add_argument(
        "--command-targets",
        choices=COMMAND_TARGETS,
        help="ablation: learner.deep.command_targets for every rule (default: the config's)",
    )
    parser.add_argument(
        "--epsilon",
        type=float,
        help="ablation: learner.deep.epsilon, the deep learner's exploration while a user "
        "watches (default: the config's)",
    )
    args = parser.parse_args()
    if args.epsilon is not None and not 0 <= args.epsilon <= 1:
        parser.error(f"--epsilon must be in [0, 1], got {args.epsilon}")
    started = time.perf_counter()
    lines = [
        "# Guidance that carries over (`ugrl transfer`)",
        "",
        f"`nice -n 19 python scripts/bench_transfer.py {' '.join(sys.argv[1:])}` on "
        f"`{args.config}` (`avoid_zone`: `{CONFIGS['avoid_zone']}`; runs under `{args.runs}/`).",
        "",
    ]
    for rule in args.rules:
        base = load_config(CONFIGS.get(rule, args.config))
        per_seed = []
        for seed in args.seeds:
            spec = USERS[rule]
            if args.alternative is not None and spec["kind"] != "plugin":
                spec = {**spec, "alternative": args.alternative}
            user = TypeAdapter(GuidedUserConfig).validate_python(spec)
            config = base.model_copy(update={"seed": seed, "user": user})
            ablation = {
                key: value
                for key, value in (
                    ("silence", args.silence),
                    ("command_targets", args.command_targets),
                    ("epsilon", args.epsilon),
                )
                if value is not None
            }
            deep = config.learner.deep.model_copy(update=ablation)
            config = config.model_copy(
                update={"learner": config.learner.model_copy(update={"deep": deep})}
            )
            run = args.runs / (
                f"{rule}-seed{seed}{'-refit' if args.refit_unwatched else ''}"
                + "".join(f"-{key}-{value}" for key, value in ablation.items())
            )
            per_seed.append(run_transfer(config, run, args.learners, args.refit_unwatched))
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
    for part, title in (
        ("zero_shot", "Zero-shot maps (`transfer.zero_shot_maps`: hand-made and room generator)"),
        ("zero_shot_family", "Zero-shot maps of another family (`transfer.zero_shot_family`)"),
    ):
        if first.get(part):
            lines += _zero_shot_table(part, title, runs, learners)

    def every(kind: str, key: str, after_user: bool = False) -> list[float]:
        """``key`` of every guided and zero-shot map of every seed (``after_user``: of the
        tabular row measured before it settled)."""
        rows = [r for run in runs for part in ROW_SETS for r in run["learners"][kind].get(part, [])]
        return [(r["after_user"] if after_user else r)[key] for r in rows]

    loops = {k: sum(every(k, "loops")) for k in learners}
    worst = {k: min(every(k, "value_kept")) for k in learners}
    lines += [
        "",
        "Loops over every map (guided and both zero-shot sets) and seed: "
        + ", ".join(f"{k} {v}" for k, v in loops.items())
        + "; worst value kept: "
        + ", ".join(f"{k} {v:.3f}" for k, v in worst.items())
        + " (the guarantee: 0.167). Largest `task_error` (`|Q_T - Q_T*|`): "
        + ", ".join(f"{k} {max(every(k, 'task_error')):.3f}" for k in learners)
        + ".",
    ]
    if "tabular" in learners and "after_user" in runs[0]["learners"]["tabular"]["per_map"][0]:
        lines += [
            "",
            "Tabular, measured right after the user's last episode, before its "
            f"{runs[0]['tabular_settle_episodes']} settle episodes (`after_user`): "
            f"{sum(every('tabular', 'loops', True))} loops, worst value kept "
            f"{min(every('tabular', 'value_kept', True)):.3f}.",
        ]
    if "deep" in learners and "tabular" in learners and len(maps) >= 6:
        deep, tab = means["deep"]["interventions"], means["tabular"]["interventions"]
        late = float(np.mean(deep[5:]))
        lines += [
            "",
            f"Deep interventions on maps 6-{len(maps)}: {late:.1f} a map, "
            f"{late / max(deep[0], 1e-9):.0%} of its map 1 ({deep[0]:.1f}) and "
            f"{late / max(float(np.mean(tab[5:])), 1e-9):.0%} of the tabular learner's on the "
            f"same maps ({float(np.mean(tab[5:])):.1f} a map).",
        ]
    return [*lines, ""]


def _zero_shot_table(
    part: str, title: str, runs: list[dict[str, Any]], learners: list[str]
) -> list[str]:
    """One held-out set: per map and learner the ``disliked`` share after the sequence, the
    same learner never guided and (deep kinds) its prior alone; the ceiling; the worst value
    kept over the seeds."""
    suffix = "" if part == "zero_shot" else "_family"
    deep = [k for k in learners if k != "tabular"]
    lines = [
        "",
        f"{title}, no user: `disliked` after the sequence / the same learner never guided"
        + (" / the planner prior alone (no episode)" if deep else "")
        + ", the ceiling, the worst value kept and loops over the seeds"
        + (
            ", and the mean clamped `r_U` after the sequence on the options the rule dislikes"
            " / accepts"
            if deep
            else ""
        )
        + ":",
        "",
        "| map | "
        + " | ".join(
            f"{k} after / untrained" + (" / prior" if k != "tabular" else "") for k in learners
        )
        + " | ceiling | value kept (worst) | loops |"
        + "".join(f" {k} r_U disliked / accepted |" for k in deep),
        "|---|" + "---|" * (len(learners) + 3 + len(deep)),
    ]
    for i, row in enumerate(runs[0]["learners"][learners[0]][part]):
        cells, kept, loops = [], [], []
        for k in learners:
            data = [run["learners"][k] for run in runs]
            shares = [np.mean([d[part][i]["disliked"] for d in data])]
            shares.append(np.mean([d[f"untrained{suffix}"][i]["disliked"] for d in data]))
            if k != "tabular":
                shares.append(np.mean([d[f"prior{suffix}"][i]["disliked"] for d in data]))
            cells.append(" / ".join(f"{v:.2f}" for v in shares))
            kept.append(min(d[part][i]["value_kept"] for d in data))
            loops.append(sum(d[part][i]["loops"] for d in data))
        lines.append(
            f"| {row['map']} | "
            + " | ".join(cells)
            + f" | {row['disliked_ceiling']:.2f} | "
            + ", ".join(f"{k} {v:.3f}" for k, v in zip(learners, kept, strict=True))
            + " | "
            + ", ".join(f"{k} {v}" for k, v in zip(learners, loops, strict=True))
            + " |"
            + "".join(
                " "
                + " / ".join(
                    f"{np.mean([run['learners'][k][part][i][key] for run in runs]):+.3f}"
                    for key in ("r_user_disliked", "r_user_accepted")
                )
                + " |"
                for k in deep
            )
        )
    return lines


if __name__ == "__main__":
    main()
