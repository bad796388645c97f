"""Paper section 4.1, Figure 3: one subgoal off the learned path changes the learned path.

The robot first learns the navigation task with no user. A preference user then gives a
single subgoal command that lies off the learned path; the robot is driven there once, the
command enters the bias, and learning goes on autonomously. The composite-greedy path
changes to pass the subgoal when the detour is within what the bounds allow, and still
reaches the goal. The figure shows both paths, and ``Q_C`` and ``r_U`` over time for the
previously best and the new best option at the state where the paths part.

A refused subgoal command is listed in the metrics (``refused_commands``) with its reason,
and ``premise_failed`` says that ``path_changed`` then says nothing of a subgoal.
"""

from __future__ import annotations

from pathlib import Path
from typing import Any

import matplotlib

matplotlib.use("Agg")
import matplotlib.pyplot as plt
import numpy as np

from envs.command_log import CommandLog
from envs.users import PreferenceUser
from ugrl.config import RunConfig, SubgoalExperiment
from ugrl.experiments.common import (
    build_setup,
    plot_map,
    premise_failed,
    refused_commands,
    rollout_path,
    route_names,
    save_figure,
    write_json,
)


def run_subgoal(config: RunConfig, out: Path) -> dict[str, Any]:
    """Run the experiment, write ``figure.png`` and ``metrics.json`` to ``out``."""
    if config.subgoal is None:
        raise ValueError("the config has no 'subgoal' section")
    spec: SubgoalExperiment = config.subgoal
    setup = build_setup(config)
    model = setup.model
    model.state_index(spec.subgoal)
    command_episode = setup.budget(spec.train_episodes)
    after_episodes = setup.budget(spec.after_episodes)
    user = PreferenceUser(spec.subgoal, episodes={command_episode})
    log = CommandLog()
    q_history, r_history = [], []
    for episode in range(command_episode + 1 + after_episodes):
        if episode == command_episode:
            before = setup.greedy()
        setup.train(user, range(episode, episode + 1), log, from_start=episode == command_episode)
        tables = setup.learner.tables()
        q_history.append(tables.q_comp)
        r_history.append(tables.r_user)
    after = setup.greedy()

    branch, old_best, new_best = _parting(
        before.states, before.actions, after.states, after.actions
    )
    optimal = setup.optimal_value()
    refused = refused_commands(log)
    metrics = {
        "path_before": route_names(setup, before),
        "path_after": route_names(setup, after),
        "path_changed": before.states != after.states,
        "goal_reached": after.reached_goal,
        "subgoal": spec.subgoal,
        "subgoal_on_path_after": spec.subgoal in route_names(setup, after),
        "episodes": command_episode + 1 + after_episodes,
        "command_episode": command_episode,
        "task_value_before": before.task_value,
        "task_value_after": after.task_value,
        "task_value_optimal": optimal,
        "task_value_kept": after.task_value / optimal if optimal > 0 else 0.0,
        "guaranteed_fraction": setup.bounds.guarantee(config.learner.gamma).value_fraction,
        "clamp_rate": setup.learner.clamp_rate,
        "learner": setup.kind,
        "seed": config.seed,
        "refused_commands": refused,
        "premise_failed": premise_failed(
            refused, f"the robot never went to {spec.subgoal!r}: path_changed says nothing of it"
        ),
    }
    if branch is not None:
        metrics["parting_state"] = model.state_names[branch]
        metrics["old_best_option"] = model.action_name(old_best)
        metrics["new_best_option"] = model.action_name(new_best)
    write_json(out / "metrics.json", metrics)

    figure, axes = plt.subplots(1, 3, figsize=(15, 4.8))
    plot_map(
        axes[0],
        setup.env.gmap,
        [
            ("before the subgoal", rollout_path(model, before.states, before.actions)),
            ("after", rollout_path(model, after.states, after.actions)),
        ],
        f"learned path, subgoal {spec.subgoal}",
    )
    episodes = np.arange(1, command_episode + 2 + after_episodes)
    if branch is not None:
        for series, ax, label in ((q_history, axes[1], "Q_C"), (r_history, axes[2], "r_U")):
            values = np.array(series)
            ax.plot(
                episodes,
                values[:, branch, old_best],
                "k-",
                label=f"previous best {model.action_name(old_best)}",
            )
            ax.plot(
                episodes,
                values[:, branch, new_best],
                color="0.6",
                label=f"new best {model.action_name(new_best)}",
            )
            ax.axvline(command_episode, color="tab:red", linestyle=":", label="subgoal command")
            ax.set_xlabel("episode")
            ax.set_title(f"{label} at {model.state_names[branch]}")
            ax.legend(fontsize=7)
    save_figure(figure, out / "figure.png")
    plt.close(figure)
    return metrics


def _parting(
    states_a: list[int], actions_a: list[int], states_b: list[int], actions_b: list[int]
) -> tuple[int | None, int, int]:
    """First state where two routes choose different options, and the two options."""
    for state_a, state_b, action_a, action_b in zip(
        states_a, states_b, actions_a, actions_b, strict=False
    ):
        if state_a != state_b:
            break
        if action_a != action_b:
            return state_a, action_a, action_b
    return None, -1, -1
