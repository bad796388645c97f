"""``report.md`` of an evaluation: the tables of every map, method and user, and the curves."""

from __future__ import annotations

import math
from collections.abc import Sequence
from pathlib import Path
from typing import Any

from ugrl.evaluation.plots import plot_curves
from ugrl.evaluation.schema import METHOD_TITLES, REACTIVE_USERS, EvalConfig
from ugrl.evaluation.statistics import check_run_record, mean_ci, method_rows, summarise
from ugrl.experiments.common import write_text


def _fmt(values: Sequence[Any], digits: int = 2, count: bool = False) -> str:
    present = [float(v) for v in values if v is not None]
    if not present:
        return "never" if count else "-"
    mean, half = mean_ci(present)
    text = f"{mean:.{digits}f}" if math.isnan(half) else f"{mean:.{digits}f} ± {half:.{digits}f}"
    if count and len(present) < len(values):
        text += f" ({len(present)}/{len(values)})"
    return text


def _headline(
    summary: dict[tuple[str, str, str], dict[str, Any]], map_label: str, config: EvalConfig
) -> list[str]:
    lines = [
        "| method | family | user | success | value kept | worst start | loops "
        "| episodes to criterion | samples to criterion | adherence | commands | duration ratio |",
        "|---|---|---|---|---|---|---|---|---|---|---|---|",
    ]
    runs = [r for s in summary.values() for r in s["runs"]]
    for family, method in method_rows(runs, map_label):
        for user in config.user_labels:
            s = summary.get((map_label, method, user))
            if s is None:
                continue
            lines.append(
                f"| {method} | {family} | {user} "
                f"| {_fmt([float(r['success']) for r in s['runs']])} "
                f"| {_fmt([r['value'] for r in s['runs']], 3)} "
                f"| {_fmt([r['value_min'] for r in s['runs']], 3)} | {_loops(s)} "
                f"| {_fmt(s['episodes_to_criterion'], 0, count=True)} "
                f"| {_fmt(s['samples_to_criterion'], 0, count=True)} "
                f"| {_fmt(s['adherence'])} | {_fmt(s['commands'], 0)} "
                f"| {_fmt(s['duration'], 3)} |"
            )
    return lines


def _pivot(
    summary: dict[tuple[str, str, str], dict[str, Any]],
    map_label: str,
    config: EvalConfig,
    cell: Any,
) -> list[str]:
    users = config.user_labels
    lines = ["| method | family | " + " | ".join(users) + " |", "|---|---|" + "---|" * len(users)]
    runs = [r for s in summary.values() for r in s["runs"]]
    for family, method in method_rows(runs, map_label):
        cells = [
            "-"
            if (map_label, method, user) not in summary
            else cell(summary[(map_label, method, user)])
            for user in users
        ]
        lines.append(f"| {method} | {family} | " + " | ".join(cells) + " |")
    return lines


def _loops(s: dict[str, Any]) -> str:
    """The fraction of seeds whose final policy loops, with its 95% interval."""
    return _fmt([float(r["loops"]) for r in s["runs"]])


def _reactive(
    summary: dict[tuple[str, str, str], dict[str, Any]], map_label: str, config: EvalConfig
) -> list[str]:
    """The users who react to the learner's proposals (adversarial, random, and the rule and
    plugin users of ``custom_users``, which answer what they see proposed) send each method a
    different number of commands: their value kept and loops beside the commands each method
    received."""
    users = [u for u in config.user_labels if u in REACTIVE_USERS or u in config.custom_users]
    if not users:
        return []
    lines = [
        "",
        "### Users who react to the learner: value kept and loops with the commands received",
        "",
        "| method | family | user | value kept | loops | commands received |",
        "|---|---|---|---|---|---|",
    ]
    runs = [r for s in summary.values() for r in s["runs"]]
    for family, method in method_rows(runs, map_label):
        for user in users:
            s = summary.get((map_label, method, user))
            if s is not None:
                lines.append(
                    f"| {method} | {family} | {user} "
                    f"| {_fmt([r['value'] for r in s['runs']], 3)} | {_loops(s)} "
                    f"| {_fmt(s['commands'], 0)} |"
                )
    return lines


def _deep_note(config: EvalConfig, results: list[dict[str, Any]]) -> list[str]:
    """The deep rows' episode budget and starting point, if the grid has deep rows."""
    deep = [r for r in results if r["family"] == "deep" and "episodes" in r]
    if not deep:
        return []
    start = (
        f"starting from the weights of `{config.deep_pretrained}` (trained on other maps)"
        if config.deep_pretrained is not None
        else "starting from scratch"
    )
    return [
        f"Deep methods (family `deep`): {deep[0]['episodes']} episodes per run, the same "
        f"{config.command_episodes} commanded ones and `learner.deep.episode_scale` = "
        f"{config.learner.deep.episode_scale} of the autonomous ones, {start}."
    ]


def _where(config: EvalConfig) -> str:
    if config.backend == "local":
        return f"{config.workers} workers"
    return f"Ray at {config.ray_address}" if config.ray_address else "a local Ray"


def write_report(
    config: EvalConfig, results: list[dict[str, Any]], out: Path, wall_s: float, command: str
) -> Path:
    """``report.md`` and the learning-curve PNGs from the runs: the grid's, and any deep
    method's records appended to them (``RUN_METRICS``), row beside row."""
    for record in results:
        check_run_record(record)
    summary = summarise(results)
    titles = {
        r["method"]: METHOD_TITLES.get(r["method"], r.get("title", r["method"])) for r in results
    }
    seeds = f"{config.seed_offset}..{config.seed_offset + config.seeds - 1}"
    lines = [
        "# Peers side by side",
        "",
        f"Command: `{command}`  ",
        f"Seeds {seeds} ({config.seeds} per cell); {config.episodes} episodes per run, the "
        f"first {config.command_episodes} from the start with the user active, the rest "
        f"autonomous from random starts; wall time {wall_s:.1f} s with {_where(config)}.",
        "Cells: mean ± 95% confidence half-width (Student t) over seeds, in every table "
        "(loops: the fraction of seeds, as a mean of 0/1); "
        "`(k/n)`: only k of n seeds reached the criterion (the mean is over those).",
        "",
        "Methods: " + "; ".join(f"`{m}` = {title}" for m, title in titles.items()) + ".",
        "`q_learning` never hears the user: its rows are the reference without advice.",
        *_deep_note(config, results),
        "",
        "Criterion: the greedy route from the start reaches the goal (for helpful, noisy and "
        "sparse users: through the preferred subgoal) and keeps doing so to the end of the run. "
        "Value kept: task value of the final greedy route over the optimum (worst start: the "
        "minimum over all start states). Loops: seeds whose final greedy policy loops from some "
        "start. Adherence: fraction of evaluations after the commands stop whose route passes "
        "the user's subgoal (conflicting user: the subgoal it insists on). Commands: those "
        "the user gave in the run (the adversarial and random users react to the learner's "
        "proposals, so each method receives a different number).",
    ]
    for spec in config.maps:
        runs = [r for r in results if r["map"] == spec.label]
        first = runs[0]  # the map's targets: the same for every method
        lines += [
            "",
            f"## Map `{spec.label}`",
            "",
            f"Preferred subgoal `{first['targets']['preferred']}`, conflicting subgoal "
            f"`{first['targets']['conflicting']}`, "
            f"loop `{' <-> '.join(first['targets']['loop'])}`; "
            f"H = {first['horizon']}, guarantee for `ours`: value kept >= "
            f"{first['guarantee']:.4f} (1 - lam/kappa, lam={config.user_reward.lam}, "
            f"kappa={config.user_reward.kappa}).",
            "",
            "### Headline",
            "",
            *_headline(summary, spec.label, config),
            "",
            "### Task value kept (final greedy route from the start)",
            "",
            *_pivot(
                summary, spec.label, config, lambda s: _fmt([r["value"] for r in s["runs"]], 3)
            ),
            "",
            "### Final policy loops (fraction of seeds)",
            "",
            *_pivot(summary, spec.label, config, _loops),
            "",
            "### Commands received",
            "",
            *_pivot(summary, spec.label, config, lambda s: _fmt(s["commands"], 0)),
            *_reactive(summary, spec.label, config),
            "",
            "### Episodes to criterion",
            "",
            *_pivot(
                summary,
                spec.label,
                config,
                lambda s: _fmt(s["episodes_to_criterion"], 0, count=True),
            ),
            "",
            "### Learning curves",
            "",
        ]
        for user in config.user_labels:
            name = f"curves_{spec.label}_{user}.png"
            plot_curves(summary, spec.label, user, config, out / name)
            lines.append(f"![{user}]({name})")
    path = out / "report.md"
    write_text(path, "\n".join(lines) + "\n")
    return path
