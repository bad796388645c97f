"""The markdown report and learning-curve figure of ``ugrl evaluate-deep``."""

from __future__ import annotations

from pathlib import Path
from typing import Any

import numpy as np

from ugrl.deep.rollouts import Curve
from ugrl.deep.run_config import DeepRunConfig
from ugrl.evaluation.statistics import mean_ci
from ugrl.experiments.common import save_figure


def plot_learning_curves(
    plt: Any,
    path: Path,
    config: DeepRunConfig,
    curves: dict[str, list[Curve]],
    runs: list[dict[str, Any]],
    threshold: float,
) -> None:
    figure, axes = plt.subplots(1, 3, figsize=(15, 4))
    seeds = config.evaluate.seeds
    colours = {"deep": "tab:blue", "tabular": "tab:orange"}
    for name in ("deep", "tabular"):
        for i, curve in enumerate(curves[name]):
            label = f"{name} seed {seeds[i]}"
            axes[0].plot(curve.samples, curve.success, color=colours[name], alpha=0.7, label=label)
            axes[1].plot(curve.wall, curve.success, color=colours[name], alpha=0.7, label=label)
    axes[0].set_xlabel("env samples (options executed, all training maps)")
    axes[1].set_xlabel("training wall time, s (evaluation excluded; log scale above 0.01 s)")
    axes[1].set_xscale("symlog", linthresh=0.01)
    for i, curve in enumerate(curves["held_tabular"]):
        axes[2].plot(
            curve.samples, curve.success, color="tab:orange", alpha=0.7, label=f"tabular {seeds[i]}"
        )
        deep = runs[i]["held_out"]["deep"]["success"]
        axes[2].axhline(deep, color="tab:blue", alpha=0.7, label=f"deep zero-shot {seeds[i]}")
    axes[2].set_xlabel("env samples per held-out map (tabular from scratch)")
    titles = ("training maps", "training maps, wall time", "held-out maps")
    for ax, title in zip(axes, titles, strict=True):
        ax.axhline(threshold, color="grey", linewidth=0.8)
        ax.set_ylabel("greedy success rate (all starts)")
        ax.set_title(title)
        ax.set_ylim(-0.02, 1.02)
        ax.legend(fontsize=6)
    figure.tight_layout()
    save_figure(figure, path)
    plt.close(figure)


def _cell(values: list[Any], digits: int = 2) -> str:
    """``mean ± 95% half-width`` over seeds (Student t); ``k/n`` when some are missing."""
    present = [float(v) for v in values if v is not None and np.isfinite(float(v))]
    if not present:
        return "not reached" if values else "-"
    mean, half = mean_ci(present)
    text = (
        f"{mean:.{digits}f}" if not np.isfinite(half) else f"{mean:.{digits}f} ± {half:.{digits}f}"
    )
    return text if len(present) == len(values) else f"{text} ({len(present)}/{len(values)})"


def render_report(config: DeepRunConfig, metrics: dict[str, Any]) -> str:
    runs = metrics["runs"]
    thr = config.evaluate.success_threshold
    guarantee = metrics["guarantee"]
    g_text = "unbounded (no guarantee)" if guarantee is None else f"{guarantee:.3f}"

    def column(block: str, method: str, key: str) -> list[Any]:
        return [r[block][method].get(key) for r in runs if block in r]

    lines = [
        "# Deep agent vs tabular learner",
        "",
        f"Seeds {config.evaluate.seeds}; cells are mean ± 95% confidence half-width (Student t) "
        "over seeds, `(k/n)` when only k seeds reached the threshold. Budget "
        f"{metrics['budget']} env samples (options) for the deep agent over "
        f"{len(metrics['train_maps'])} training map(s) ({', '.join(metrics['train_maps'])}); "
        f"the tabular learner gets {metrics['per_map_budget']} per map, on every training map "
        "and, from scratch, on every held-out map. Success: the greedy policy from every "
        "non-goal via point that can reach the goal; duration ratio: its duration over the "
        "exact shortest (value iteration), successful starts only. Threshold "
        f"{thr:.0%}"
        + (
            " (on maps with slow floor or doors: also a duration ratio at most 1 / threshold "
            "against the true expected optimum, every start over every draw of the doors)"
            if metrics.get("world")
            else ""
        )
        + "; wall time is training time (greedy evaluations excluded). User in the "
        f"loop while training on the training maps: `{config.user.kind}`"
        + (f" (p = {config.user.probability})" if config.user.kind == "random" else "")
        + f". Guarantee `1 - lam/kappa` = {g_text} (lam = {config.user_reward.lam}, "
        f"kappa = {config.user_reward.kappa}, H = {metrics['horizon']}, "
        f"beta = {config.user_reward.beta}). Total evaluation wall time {metrics['wall_s']} s.",
        "",
        "## Training maps",
        "",
        "| method | success | duration / shortest | samples to threshold | wall s to threshold "
        "| value kept (mean) | value kept (worst start) | guarantee | clamp rate |",
        "|---|---|---|---|---|---|---|---|---|",
    ]
    for method in ("deep", "tabular"):
        lines.append(
            f"| {method} | {_cell(column('seen', method, 'success'))} "
            f"| {_cell(column('seen', method, 'duration_ratio'), 3)} "
            f"| {_cell(column('seen', method, 'samples_to_threshold'), 0)} "
            f"| {_cell(column('seen', method, 'wall_to_threshold'), 1)} "
            f"| {_cell(column('seen', method, 'value_kept'), 3)} "
            f"| {_cell(column('seen', method, 'value_kept_worst'), 3)} | {g_text} "
            f"| {_cell(column('seen', method, 'clamp_rate'), 3)} |"
        )
    lines += [
        "",
        "Value kept: `V_T^pi(s0) / V_T^*(s0)` of the final greedy composite policy, mean and "
        "worst over starts; the theorem promises at least the guarantee for an exact `Q_T`. "
        "Clamp rate: the fraction of user-reward uses (deep: sampled transitions; tabular: "
        "updates) where the clamp changed `r_U`. Samples for the tabular learner are summed "
        "over the training maps.",
        "",
    ]
    if any("held_out" in r for r in runs):
        lines += [
            f"## {len(metrics['held_out_maps'])} held-out maps",
            "",
            "The deep agent is evaluated zero-shot (no sample on these maps); the tabular "
            "learner starts from scratch on each map with the per-map budget. Samples and wall "
            "time to threshold are per map (mean over maps).",
            "",
            "| method | success | duration / shortest | value kept (mean) | value kept (worst) "
            "| samples to threshold (per map) | wall s to threshold (per map) |",
            "|---|---|---|---|---|---|---|",
        ]
        for method, label in (("deep", "deep (zero-shot)"), ("tabular", "tabular (from scratch)")):
            lines.append(
                f"| {label} | {_cell(column('held_out', method, 'success'))} "
                f"| {_cell(column('held_out', method, 'duration_ratio'), 3)} "
                f"| {_cell(column('held_out', method, 'value_kept'), 3)} "
                f"| {_cell(column('held_out', method, 'value_kept_worst'), 3)} "
                f"| {_cell(column('held_out', method, 'samples_to_threshold'), 0)} "
                f"| {_cell(column('held_out', method, 'wall_to_threshold'), 2)} |"
            )
        lines.append("")
        lines += held_out_style_sections(runs, thr, metrics["adapt_budget"])
    if any("leave_one_style_out" in r for r in runs):
        lines += leave_one_style_out_section(runs)
    gens = [r["one_command"] for r in runs]
    first = gens[0]["command"]
    lines += [
        "## One command, another map",
        "",
        f"One encourage command at `{first['state']}` of `{first['map']}` (seed "
        f"{runs[0]['seed']}: `{first['option']}`, instead of the greedy `{first['greedy_before']}`"
        "), the reward net fitted to it; then, on every state of the "
        f"{len(gens[0]['target_maps'])} other map(s), the shift of `beta * r_U^psi` at options "
        "with the same geometry (primitive, direction in 45-degree sectors, distance in thirds "
        "of the option range: 'similar') and at all others ('dissimilar'). Greedy choice: "
        "first order, `argmax Q_C + shift of the clamped r_U`, among states that have a "
        "similar option and whose greedy option was not already similar.",
        "",
        "| seed | commanded option | shift there | similar options | shift, similar "
        "| shift, dissimilar | clamped shift, similar | clamped shift, dissimilar "
        "| greedy moved to similar | same, unclamped r_U |",
        "|---|---|---|---|---|---|---|---|---|---|",
    ]
    for r, g in zip(runs, gens, strict=True):
        open_states = g["states_with_similar"] - g["greedy_already_similar"]
        lines.append(
            f"| {r['seed']} | `{g['command']['option']}` | {g['command']['own_shift']:+.3f} "
            f"| {g['similar_options']} | {g['similar_shift']:+.4f} "
            f"| {g['dissimilar_shift']:+.4f} | {g['similar_shift_clamped']:+.4f} "
            f"| {g['dissimilar_shift_clamped']:+.4f} | {g['greedy_moved']}/{open_states} "
            f"| {g['greedy_moved_unclamped']}/{open_states} |"
        )
    lines += [
        "",
        "Mean over seeds: shift on similar options "
        f"{_cell([g['similar_shift'] for g in gens], 4)}, on dissimilar options "
        f"{_cell([g['dissimilar_shift'] for g in gens], 4)}; fraction of open similar states "
        "whose greedy choice moved to a similar option "
        f"{_cell([g['moved_fraction'] for g in gens])} (with the unclamped reward: "
        f"{_cell([g['moved_fraction_unclamped'] for g in gens])}). The clamp lets a user raise "
        "an option by at most `(1 - kappa)` of its task gap, so a shift that generalises "
        "strongly in `r_U^psi` moves the composite choice only where options are nearly tied.",
        "",
        "## Per seed",
        "",
        "| seed | maps | method | success | duration / shortest | samples to threshold "
        "| wall s to threshold | value kept | clamp rate |",
        "|---|---|---|---|---|---|---|---|---|",
    ]
    for r in runs:
        for block in ("seen", "held_out"):
            for method, row in ((m, r[block][m]) for m in ("deep", "tabular") if block in r):
                reach = row["samples_to_threshold"]
                wall = row["wall_to_threshold"]
                clamp = row.get("clamp_rate")
                lines.append(
                    f"| {r['seed']} | {block} | {method} | {row['success']:.2f} "
                    f"| {row['duration_ratio']:.3f} | {'not reached' if reach is None else reach} "
                    f"| {'-' if wall is None else f'{wall:.2f}'} | {row['value_kept']:.3f} "
                    f"| {'-' if clamp is None else f'{clamp:.3f}'} |"
                )
    lines += ["", "![learning curves](learning_curves.png)", ""]
    return "\n".join(lines)


def _style_table(per_style: list[dict[str, dict[str, Any]]], title: str = "style") -> list[str]:
    """One row per style, cells over seeds: success, loops (summed), capped duration ratio,
    and the floor plan's planner alone (``plan_ratio``: 1 where the maps have no world)."""
    lines = [
        f"| {title} | maps | starts | success | loops (all seeds) | duration / shortest (failures "
        "at the cap) | plan alone |",
        "|---|---|---|---|---|---|---|",
    ]
    for style in sorted({s for block in per_style for s in block}):
        rows = [block[style] for block in per_style if style in block]
        lines.append(
            f"| {style} | {rows[0]['maps']} | {rows[0]['starts']} "
            f"| {_cell([r['success'] for r in rows], 3)} | {sum(r['loops'] for r in rows)} "
            f"| {_cell([r['duration_ratio'] for r in rows], 3)} "
            f"| {rows[0].get('plan_ratio', 1.0):.3f} |"
        )
    return lines


def world_table(per_world: list[dict[str, dict[str, Any]]]) -> list[str]:
    """The maps with a world by kind (the plan's route crosses slow floor or a door, or
    not), when there are some."""
    if not any(per_world):
        return []
    return [
        "",
        "Starts of the maps with slow floor or doors, by whether the floor plan's route "
        "from there crosses them and is then worse than the optimum (crosses), crosses them "
        "with no better way round (crosses_forced), or crosses neither (clear); duration / "
        "shortest against the true expected optimum:",
        "",
        *_style_table(per_world, "starts"),
    ]


def _plan(row: dict[str, Any]) -> str:
    return f"{row['plan_ratio']:.3f}" if "plan_ratio" in row else "-"


def held_out_style_sections(runs: list[dict[str, Any]], thr: float, budget: int) -> list[str]:
    """Zero-shot per style and per map, and samples to the threshold per style."""
    held = [r["held_out"] for r in runs if "held_out" in r]
    lines = ["### Zero-shot by style", ""]
    lines += _style_table([h["per_style"] for h in held])
    lines += world_table([h.get("per_world", {}) for h in held])
    lines += [
        "",
        f"### Adaptation: samples to {thr:.0%} per new map",
        "",
        "Deep: fine-tuned on the map without a user, 0 where zero-shot already reaches the "
        f"threshold; tabular: from scratch. Both get at most {budget} samples a map, evaluated "
        "at the same cadence; 'not reached' maps are counted, never dropped. Cells: median "
        "over maps and seeds.",
        "",
    ]
    lines += adaptation_table(held, budget)
    lines += [
        "",
        "### Zero-shot per held-out map (first seed)",
        "",
        "| map | style | starts | success | loops | duration / shortest | plan alone | deep "
        "samples to threshold | tabular samples to threshold |",
        "|---|---|---|---|---|---|---|---|---|",
    ]
    for row in held[0]["per_map"]:
        lines.append(
            f"| {row['map']} | {row['style']} | {row['starts']} | {row['success']:.2f} "
            f"| {row['loops']} | {row['duration_ratio']:.3f} | {_plan(row)} "
            f"| {_reach(row['deep_samples_to_threshold'])} "
            f"| {_reach(row['tabular_samples_to_threshold'])} |"
        )
    lines.append("")
    return lines


def adaptation_table(held: list[dict[str, Any]], budget: int) -> list[str]:
    """Samples to the threshold per style: median over maps and seeds, deep beside tabular,
    a map not reached counted at ``budget``."""
    lines = [
        "| style | maps x seeds | deep: median samples | deep: not reached | tabular: median "
        "samples | tabular: not reached | deep / tabular |",
        "|---|---|---|---|---|---|---|",
    ]
    by_style: dict[str, list[dict[str, Any]]] = {}
    for h in held:
        for row in h["per_map"]:
            by_style.setdefault(row["style"], []).append(row)
    for style, rows in sorted(by_style.items()):
        deep = [r["deep_samples_to_threshold"] for r in rows]
        tab = [r["tabular_samples_to_threshold"] for r in rows]
        d_med = _median([budget if v is None else v for v in deep])
        t_med = _median([budget if v is None else v for v in tab])
        ratio = f"{d_med / t_med:.3f}" if t_med else "-"
        lines.append(
            f"| {style} | {len(rows)} | {d_med:.0f} | {deep.count(None)} | {t_med:.0f} "
            f"| {tab.count(None)} | {ratio} |"
        )
    return lines


def leave_one_style_out_section(runs: list[dict[str, Any]]) -> list[str]:
    """Train on all styles but one, zero-shot on the held-out maps of the one left out."""
    blocks = [r["leave_one_style_out"] for r in runs if "leave_one_style_out" in r]
    lines = [
        "## Leave one style out",
        "",
        "For each style: the agent trains on the other styles (same budget and seed) and is "
        "evaluated zero-shot on the held-out maps of the style left out.",
        "",
        "| style left out | starts | success | loops (all seeds) | duration / shortest "
        "(failures at the cap) |",
        "|---|---|---|---|---|",
    ]
    for style in blocks[0]:
        rows = [b[style] for b in blocks]
        lines.append(
            f"| {style} | {rows[0]['starts']} | {_cell([r['success'] for r in rows], 3)} "
            f"| {sum(r['loops'] for r in rows)} "
            f"| {_cell([r['duration_ratio'] for r in rows], 3)} |"
        )
    lines.append("")
    return lines


def checkpoint_report(metrics: dict[str, Any]) -> str:
    """``report.md`` of ``evaluate-deep --checkpoint``: totals, per style, per map."""
    z = metrics["zero_shot"]
    lines = [
        f"# Zero-shot evaluation of `{metrics['checkpoint']}`",
        "",
        f"Trained for {metrics['num_timesteps']} samples; evaluated without any sample or "
        f"optimiser step from every start of {len(metrics['per_map'])} map(s) that can reach the "
        f"goal: success {z['success']:.3f} of {z['starts']} starts, loops {z['loops']}, "
        f"duration / shortest {z['duration_ratio']:.3f} (failed starts at the cap), the floor "
        f"plan's planner alone {z['plan_ratio']:.3f}.",
        "",
    ]
    caps = metrics.get("caps")
    if caps is not None:
        trained, acting = caps["trained"], caps["acting"]
        lines += [
            f"Acted with max_via {acting['max_via']}, max_edges {acting['max_edges']} "
            f"(trained with {trained['max_via']}, {trained['max_edges']}; no weight depends "
            "on them).",
            "",
        ]
    lines += _style_table([metrics["per_style"]])
    lines += world_table([metrics.get("per_world", {})])
    adapted = "deep_samples_to_threshold" in metrics["per_map"][0]
    lines += [
        "",
        "| map | style | starts | success | loops | duration / shortest | plan alone |"
        + (" deep samples to threshold | tabular samples to threshold |" if adapted else ""),
        "|---|---|---|---|---|---|---|" + ("---|---|" if adapted else ""),
    ]
    for row in metrics["per_map"]:
        lines.append(
            f"| {row['map']} | {row['style']} | {row['starts']} | {row['success']:.2f} "
            f"| {row['loops']} | {row['duration_ratio']:.3f} | {_plan(row)} |"
            + (
                f" {_reach(row['deep_samples_to_threshold'])} "
                f"| {_reach(row['tabular_samples_to_threshold'])} |"
                if adapted
                else ""
            )
        )
    lines.append("")
    return "\n".join(lines)


def _median(values: list[float]) -> float:
    return float(np.median(values)) if values else float("nan")


def _reach(value: int | None) -> str:
    return "not reached" if value is None else str(value)
