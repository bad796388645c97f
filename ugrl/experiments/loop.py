"""Paper section 4.1, Figure 5: commanded loops are followed, then overridden.

After learning the task, a user commands a loop between two via points for several
episodes. While commanded, the robot follows the loop. Once the commands stop, the robot
must return to a goal-reaching policy: the bounds keep any user reward from making a loop
worthwhile. The same run with the clamp removed (the unbounded bias reward) shows the loop
persisting after the commands stop.

Refused loop commands are listed in the metrics with their reasons (``refused_commands``,
``unbounded_refused_commands``); ``premise_failed`` then says the loop was not commanded.
"""

from __future__ import annotations

from dataclasses import dataclass
from pathlib import Path
from typing import Any

import matplotlib

matplotlib.use("Agg")
import matplotlib.pyplot as plt
import numpy as np

from envs.command_log import CommandLog
from envs.smdp_values import Rollout
from envs.users import LoopCommander, NoUser
from ugrl.config import LoopExperiment, RunConfig
from ugrl.experiments.common import (
    Setup,
    build_setup,
    plot_map,
    premise_failed,
    refused_commands,
    rollout_path,
    route_names,
    save_figure,
    settles_after,
    write_json,
)


@dataclass
class LoopRun:
    """One variant (bounded or clamp removed) of the loop experiment."""

    setup: Setup
    log: CommandLog
    """The variant's commands, accepted and refused."""
    followed: bool
    """The robot followed the commanded loop in every commanded episode."""
    final: Rollout
    greedy_reaches: list[bool]
    """After each episode once the commands stopped: does the greedy route reach the goal?"""
    loop_path: np.ndarray
    trained: int = 0
    """Episodes learned before the commands (the learner kind's budget)."""
    commanded: int = 0

    @property
    def episodes_to_revert(self) -> int | None:
        return settles_after(self.greedy_reaches)

    @property
    def episodes(self) -> int:
        """Episodes the variant ran: before, during and after the commands."""
        return self.trained + self.commanded + len(self.greedy_reaches)


def run_loop(config: RunConfig, out: Path) -> dict[str, Any]:
    """Run the bounded and the clamp-removed variants; write figure and metrics to ``out``."""
    if config.loop is None:
        raise ValueError("the config has no 'loop' section")
    spec: LoopExperiment = config.loop
    bounded = _run_variant(config, spec, bounded=True, log=CommandLog(out / "commands.jsonl"))
    unbounded = _run_variant(config, spec, bounded=False, log=CommandLog())
    refused = refused_commands(bounded.log)
    unbounded_refused = refused_commands(unbounded.log)
    metrics = {
        "loop": list(spec.loop),
        "followed_loop_while_commanded": bounded.followed,
        "reverted_to_goal": bounded.final.reached_goal and not bounded.final.looped,
        "episodes_to_revert": bounded.episodes_to_revert,
        "path_after": route_names(bounded.setup, bounded.final),
        "unbounded_followed_loop_while_commanded": unbounded.followed,
        "unbounded_loop_persists": unbounded.final.looped,
        "unbounded_path_after": route_names(unbounded.setup, unbounded.final),
        "unbounded_beta": spec.unbounded_beta,
        "clamp_rate": bounded.setup.learner.clamp_rate,
        "learner": bounded.setup.kind,
        "goal_rate_after": float(np.mean(bounded.greedy_reaches)),
        "unbounded_goal_rate_after": float(np.mean(unbounded.greedy_reaches)),
        "episodes": bounded.episodes,
        "seed": config.seed,
        "refused_commands": refused,
        "unbounded_refused_commands": unbounded_refused,
        "premise_failed": premise_failed(
            refused + unbounded_refused,
            "the loop was not commanded as configured: followed_loop_while_commanded and "
            "unbounded_loop_persists say nothing of it",
        ),
    }
    write_json(out / "metrics.json", metrics)
    _figure(bounded, unbounded, spec, out / "figure.png")
    return metrics


def _run_variant(
    config: RunConfig, spec: LoopExperiment, bounded: bool, log: CommandLog
) -> LoopRun:
    setup = build_setup(config, bounded=bounded, beta=None if bounded else spec.unbounded_beta)
    for name in spec.loop:
        setup.model.state_index(name)
    first = setup.budget(spec.train_episodes)
    setup.train(NoUser(), range(first))
    commanded = range(first, first + spec.commanded_episodes)
    user = LoopCommander(spec.loop[0], spec.loop[1], spec.laps, episodes=commanded)
    results = setup.train(user, commanded, log, from_start=True)
    names = setup.model.state_names
    followed = all(
        _contains_loop([names[s] for s in r.states], spec.loop, spec.laps) for r in results
    )
    greedy_reaches = []
    for episode in range(commanded.stop, commanded.stop + setup.budget(spec.after_episodes)):
        setup.train(NoUser(), range(episode, episode + 1))
        greedy_reaches.append(setup.greedy().reached_goal)
    last = results[-1]
    return LoopRun(
        setup,
        log,
        followed,
        setup.greedy(),
        greedy_reaches,
        rollout_path(setup.model, last.states, last.actions),
        first,
        len(commanded),
    )


def _contains_loop(states: list[str], loop: tuple[str, str], laps: int) -> bool:
    """Whether the visited states contain ``a, b, a, b, ...`` (``laps`` round trips) in order."""
    wanted = [loop[0]] + [loop[1], loop[0]] * laps
    position = 0
    for state in states:
        if position < len(wanted) and state == wanted[position]:
            position += 1
    return position == len(wanted)


def _figure(bounded: LoopRun, unbounded: LoopRun, spec: LoopExperiment, path: Path) -> None:
    setup = bounded.setup
    figure, axes = plt.subplots(1, 3, figsize=(15, 4.8))
    plot_map(axes[0], setup.env.gmap, [("commanded episode", bounded.loop_path)], "while commanded")
    plot_map(
        axes[1],
        setup.env.gmap,
        [
            (
                "bounded: after commands",
                rollout_path(setup.model, bounded.final.states, bounded.final.actions),
            ),
            (
                "clamp removed: after commands",
                rollout_path(setup.model, unbounded.final.states, unbounded.final.actions),
            ),
        ],
        f"after the commands stop (loop {spec.loop[0]} <-> {spec.loop[1]})",
    )
    episodes = np.arange(1, len(bounded.greedy_reaches) + 1)
    axes[2].step(episodes, np.array(bounded.greedy_reaches, float), label="bounded r_U")
    axes[2].step(episodes, np.array(unbounded.greedy_reaches, float) - 0.03, label="clamp removed")
    axes[2].set_yticks([0, 1], ["loops / fails", "reaches goal"])
    axes[2].set_xlabel("episodes after the commands stop")
    axes[2].set_title("greedy composite policy")
    axes[2].legend(fontsize=8)
    save_figure(figure, path)
    plt.close(figure)
