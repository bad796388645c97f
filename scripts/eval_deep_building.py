"""Zero-shot on held-out building floors: trained runs beside the untrained agent
(``docs/results/deep_building.md``).

python scripts/eval_deep_building.py --config configs/deep_building.yaml \\
    --train results/deep_building_runs --out results/bench/deep_building.json

``--train DIR`` first trains the runs of :data:`VARIANTS` (the config, edited as each says)
into ``DIR``; ``--run LABEL=RUN_DIR`` adds a run trained elsewhere. The held-out maps are the
config's (``maps.held_out`` files, ``maps.held_out_*`` generated floors). Each run acts
through spaces sized for them (:func:`ugrl.deep.evaluate.checkpoint_zero_shot`), whatever
caps it was trained with; the row ``untrained`` is a fresh agent of the config (seed
``config.seed``): its residual's last layer starts at zero, so it is the value-iteration
prior alone. Per map: side, via points, options, starts, then per agent success over every
start that can reach the goal, loops and duration / shortest (failed starts at the cap).

Beside them, in the same run, the tabular stack on the same maps (``--tabular-budget 0``
leaves it out): the option model's build (harmonic controller included, planned afresh,
process CPU seconds) and SMDP Q-learning from scratch until its greedy route from ``start``
is task-optimal (``ugrl.benchmark_scale.learn_to_optimal``, as ``ugrl benchmark --scale``:
one-step and with ``--tabular-planning`` backups an option; seed ``config.seed``).
"""

from __future__ import annotations

import argparse
import time
from pathlib import Path
from typing import Any

from envs.smdp import build_option_model
from ugrl.benchmark_scale import learn_to_optimal
from ugrl.deep.build import make_agent, make_env, make_vec_env, set_torch_threads
from ugrl.deep.evaluate import acting_config, checkpoint_zero_shot, zero_shot
from ugrl.deep.run_config import DeepRunConfig, held_out_maps, load_deep_config, train_maps_of
from ugrl.deep.training import run_dir, train
from ugrl.experiments.common import write_json, write_text


def table(maps: list[dict[str, Any]], agents: dict[str, dict[str, Any]]) -> str:
    """Markdown: one row per map, ``success / loops / ratio`` per agent, then the totals."""
    labels = list(agents)
    lines = [
        "| map | side | via | options | starts |" + "".join(f" {a} |" for a in labels),
        "|" + "---|" * (5 + len(labels)),
    ]

    def cell(row: dict[str, Any]) -> str:
        return f"{row['success']:.3f} / {row['loops']} / {row['duration_ratio']:.4f}"

    for i, info in enumerate(maps):
        cells = [
            info["map"],
            f"{info['rows']}x{info['cols']}",
            str(info["via_points"]),
            str(info["options"]),
            str(agents[labels[0]]["per_map"][i]["starts"]),
        ]
        cells += [cell(agents[label]["per_map"][i]) for label in labels]
        lines.append("| " + " | ".join(cells) + " |")
    total = ["**all**", "", "", "", str(agents[labels[0]]["zero_shot"]["starts"])]
    total += [cell(agents[label]["zero_shot"]) for label in labels]
    lines.append("| " + " | ".join(total) + " |")
    return "\n".join(lines) + "\n"


VARIANTS: dict[str, dict[str, dict[str, Any]]] = {
    "seed0": {"top": {"seed": 0}},
    "seed1": {"top": {"seed": 1}},
    "seed2": {"top": {"seed": 2}},
    "no_user": {"user": {"kind": "none"}},
    "small_only": {
        "train_building": {"size_range": [50, 120], "via_range": [8, 16]},
        "env": {"max_via": 16},
    },
}
"""Runs of ``--train``: ``top`` keys, ``maps.train_building`` keys, other sections' keys."""


def train_variants(config: DeepRunConfig, out: Path) -> dict[str, Path]:
    """Train every run of :data:`VARIANTS` under ``out``; their run folders by label."""
    folders = {}
    for label, edits in VARIANTS.items():
        data = config.model_dump(mode="json")
        data.update(edits.get("top", {}))
        data["maps"]["train_building"] = {
            **data["maps"]["train_building"],
            **edits.get("train_building", {}),
        }
        for section, values in edits.items():
            if section not in ("top", "train_building"):
                data[section] = {**data[section], **values}
        data["train"] = {**data["train"], "out": str(out), "run_name": label}
        run = DeepRunConfig.model_validate(data)
        begun = time.perf_counter()
        train(run)
        print(f"trained {label} in {time.perf_counter() - begun:.0f} s", flush=True)
        folders[label] = run_dir(run)
    return folders


def totals(agents: dict[str, dict[str, Any]]) -> str:
    """Markdown: one row per agent, its caps (trained, acting) and its totals."""
    lines = [
        "| agent | max_via trained / acting | starts | success | loops | duration / shortest "
        "| value kept (mean, worst) | eval s |",
        "|---|---|---|---|---|---|---|---|",
    ]
    for label, agent in agents.items():
        caps = agent.get("caps")
        via = f"{caps['trained']['max_via']} / {caps['acting']['max_via']}" if caps else "-"
        z = agent["zero_shot"]
        lines.append(
            f"| {label} | {via} | {z['starts']} | {z['success']:.3f} | {z['loops']} "
            f"| {z['duration_ratio']:.4f} | {z['value_kept']:.3f}, {z['value_kept_worst']:.3f} "
            f"| {agent['wall_s']:.1f} |"
        )
    return "\n".join(lines) + "\n"


def tabular(gmaps: list[Any], config: DeepRunConfig, budget: int, planning: int) -> list[dict]:
    """Per map: the option model's build (CPU s, planned afresh) and the tabular learners'
    samples, episodes and CPU seconds until their greedy route from ``start`` is optimal."""
    e = config.env
    rows = []
    for gmap in gmaps:
        began = time.process_time()
        model = build_option_model(
            gmap, e.clearance, e.option_range, e.speed, e.goal_reward, cached=False
        )
        row: dict[str, Any] = {"map": gmap.name, "build_s": time.process_time() - began}
        row["one_step"] = learn_to_optimal(gmap, model, budget, 0, config.seed)
        if planning:
            row["planning"] = learn_to_optimal(gmap, model, budget, planning, config.seed)
        rows.append(row)
        print("tabular", row, flush=True)
    return rows


def tabular_table(rows: list[dict], agents: dict[str, dict[str, Any]]) -> str:
    """Markdown: per map, the tabular build and learning beside each agent's zero-shot
    duration / shortest (0 samples on the map)."""
    labels = list(agents)
    learners = [k for k in ("one_step", "planning") if k in rows[0]]
    head = ["map", "option model build s"]
    head += [f"tabular {k}: samples / episodes / CPU s to optimal" for k in learners]
    head += [f"{a} zero-shot" for a in labels]
    lines = ["| " + " | ".join(head) + " |", "|" + "---|" * len(head)]

    def learned(result: dict[str, Any]) -> str:
        if not result["reached"]:
            return f"not reached in {result['samples']:,}"
        return f"{result['samples']:,} / {result['episodes']:,} / {result['seconds']:.2f}"

    for i, row in enumerate(rows):
        cells = [row["map"], f"{row['build_s']:.2f}", *(learned(row[k]) for k in learners)]
        cells += [f"{agents[a]['per_map'][i]['duration_ratio']:.4f}" for a in labels]
        lines.append("| " + " | ".join(cells) + " |")
    return "\n".join(lines) + "\n"


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--config", type=Path, default=Path("configs/deep_building.yaml"))
    parser.add_argument("--run", nargs="*", default=[], metavar="LABEL=RUN_DIR")
    parser.add_argument("--train", type=Path, default=None, metavar="DIR")
    parser.add_argument("--out", type=Path, default=Path("results/bench/deep_building.json"))
    parser.add_argument("--tabular-budget", type=int, default=1_000_000, help="0: no tabular")
    parser.add_argument("--tabular-planning", type=int, default=30, help="0: one-step only")
    args = parser.parse_args()
    started = time.time()
    config = load_deep_config(args.config)
    set_torch_threads(config)
    runs = {label: Path(folder) for label, _, folder in (r.partition("=") for r in args.run)}
    if args.train is not None:
        runs = train_variants(config, args.train) | runs
    maps = held_out_maps(config, train_maps_of(config))
    e = config.env
    infos = []
    for gmap in maps:
        model = build_option_model(gmap, e.clearance, e.option_range, e.speed, e.goal_reward)
        rows, cols = gmap.shape
        infos.append(
            {
                "map": gmap.name,
                "rows": rows,
                "cols": cols,
                "via_points": model.n_states,
                "options": int(model.mask.sum()),
            }
        )
    acting = acting_config(config, maps)
    agents: dict[str, dict[str, Any]] = {}
    begun = time.perf_counter()
    untrained = make_agent(acting, make_vec_env(acting, maps))
    block = zero_shot(untrained, make_env(acting, maps, random_start=False))
    parts = {key: block.pop(key) for key in ("per_map", "per_style", "per_world")}
    agents["untrained"] = {"zero_shot": block, **parts}
    agents["untrained"]["wall_s"] = time.perf_counter() - begun
    for label, folder in runs.items():
        begun = time.perf_counter()
        agents[label] = checkpoint_zero_shot(folder, maps)
        agents[label]["wall_s"] = time.perf_counter() - begun
        print(label, agents[label]["zero_shot"], flush=True)
    text = totals(agents) + "\n" + table(infos, agents)
    rows = []
    if args.tabular_budget:
        rows = tabular(maps, config, args.tabular_budget, args.tabular_planning)
        text += "\n" + tabular_table(rows, agents)
    print(text)
    write_json(
        args.out,
        {
            "config": str(args.config),
            "runs": {label: str(folder) for label, folder in runs.items()},
            "maps": infos,
            "agents": agents,
            "tabular": rows,
            "wall_s": round(time.time() - started, 1),
        },
    )
    write_text(args.out.with_suffix(".md"), text)


if __name__ == "__main__":
    main()
