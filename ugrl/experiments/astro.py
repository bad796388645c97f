"""Paper section 4.2, Figure 6: multi-level guidance of the walking robot "Astro".

Goal ``via-005``. The first run replays the paper's sequence through the ordinary guided
loop (:func:`algos.guided.run_episode`), with a scripted user:

1. at the start Astro proposes ``line->via-003``; the user discourages it (too close to the
   wall), and Astro chooses again: ``line->via-005``, straight at the goal;
2. the safety supervisor refuses that option before the robot moves (the segment hits the
   partition wall; its verdict is in the metrics): the robot stays, and the learner sees a
   failed option of ``env.refusal_duration`` with no reward (the env's refusal semantics);
3. Astro proposes ``harmonic->via-001``; the user pushes the joystick straight at ``via-001``
   ("flattens" it); the executed path is learned as the closer primitive;
4. at ``via-001`` Astro again heads straight for ``via-005`` (refused: the corner), then
   takes ``harmonic->via-003`` (the curved motion of the paper);
5. at ``via-003`` Astro proposes ``harmonic->via-004``; the user flattens it to a line;
6. from ``via-004`` it walks straight (``line->via-005``) to the goal.

**Modelling choice.** The paper reports Astro's choices, not the learner state that produced
them; an untrained learner's first choices are ties broken at random. So the first run's
*proposals* come from that script (:class:`ScriptedProposals`, a learner wrapper); everything
the user says and everything executed goes through ``run_episode`` and trains the learner.

Then Astro practises alone (``practice_episodes`` exploring episodes, no user) and repeats
the task ``repetitions`` times from the start, greedily, with a simulated user who gives the
same high- and low-level feedback (discourages the options of ``too_close``; flattens curved
harmonic options where a line is applicable; or the config's ``user:``, a rule user or a
plugin, ``docs/guidance.md``): the interventions per run fall as the bias
and the learned values take over. A last repetition without any user input is the "repeated
run" of the paper. Durations are compared with the exact shortest (value iteration).

Every refused command is listed in the metrics with its reason (``refused_commands``); a
refused intervention of the first run sets ``premise_failed``: that run is then not the
paper's sequence.
"""

from __future__ import annotations

from collections.abc import Sequence
from pathlib import Path
from typing import Any

import numpy as np

from algos.guided import EpisodeResult, run_episode
from algos.protocols import Learner
from algos.transition import Transition
from envs.command_log import CommandLog
from envs.joystick_users import StraightLineJoystickUser
from envs.line import LineController
from envs.smdp_values import greedy_rollout
from envs.user_commands import Command, Discourage, Joystick
from envs.users import Decision, NoUser, User
from ugrl.config import AstroExperiment, RunConfig
from ugrl.experiments.common import (
    Setup,
    build_setup,
    plot_map,
    premise_failed,
    refused_commands,
    save_figure,
    write_json,
)

#: The paper's first run: Astro's proposals in order, and the user's answer at each decision
#: (decision index -> command; "flatten" means a joystick push at the proposal's target).
PAPER_PROPOSALS: tuple[str, ...] = (
    "line->via-003",
    "line->via-005",
    "harmonic->via-001",
    "line->via-005",
    "harmonic->via-003",
    "harmonic->via-004",
    "line->via-005",
)
PAPER_USER: dict[int, str] = {0: "discourage", 1: "flatten", 4: "flatten"}


class ScriptedProposals:
    """A learner whose proposals come from a script, then from ``inner``; it learns as ``inner``.

    Script entries need not be applicable: an inapplicable proposal is refused by the env.
    """

    def __init__(self, inner: Learner, script: Sequence[int]) -> None:
        self.inner = inner
        self.script = list(script)
        self.gamma = inner.gamma
        self.mask = inner.mask

    def act(self, state: int, mask: np.ndarray | None = None, explore: bool = True) -> int:
        return self.script.pop(0) if self.script else self.inner.act(state, mask, explore)

    def update(self, t: Transition) -> float:
        return self.inner.update(t)

    def greedy(self, state: int) -> int:
        return self.inner.greedy(state)


class PaperUser:
    """The scripted user of the first run; it records every decision it saw."""

    def __init__(self, script: dict[int, str]) -> None:
        self.script = script
        self.decisions: list[Decision] = []

    def command(self, decision: Decision) -> Command | None:
        self.decisions.append(decision)
        what = self.script.get(decision.step) if decision.episode == 0 else None
        if what == "discourage":
            return Discourage(decision.proposed)
        if what == "flatten":
            model = decision.model
            state = model.state_index(decision.state)
            path = model.paths[(state, model.action_index(*decision.proposed.split("->")))]
            d = path[-1] - path[0]
            return Joystick(float(d[0]), float(d[1]), 1.0)
        return None


class AstroUser:
    """The same feedback without a script: discourages any option of a ``too_close`` pair,
    and flattens curved harmonic options where the line applies (the straight-line user)."""

    def __init__(self, too_close: Sequence[tuple[str, str]], tolerance: float) -> None:
        self.too_close = {tuple(pair) for pair in too_close}
        self.straight = StraightLineJoystickUser(tolerance)

    def command(self, decision: Decision) -> Command | None:
        target = decision.proposed.partition("->")[2]
        if (decision.state, target) in self.too_close:
            return Discourage(decision.proposed)
        return self.straight.command(decision)


def run_astro(config: RunConfig, out: Path) -> dict[str, Any]:
    """Run the scenario; write ``metrics.json``, ``figure.png`` and ``commands.jsonl``."""
    if config.astro is None:
        raise ValueError("the config has no 'astro' section")
    spec: AstroExperiment = config.astro
    setup = build_setup(config)
    model, env = setup.model, setup.env
    start = env.gmap.start
    log = CommandLog(out / "commands.jsonl")
    shortest = greedy_rollout(model, setup.optimal_q_task, model.start, config.learner.gamma)

    # Run 1: the paper's sequence.
    script = [model.action_index(*name.split("->")) for name in PAPER_PROPOSALS]
    paper_user = PaperUser(PAPER_USER)
    scripted = ScriptedProposals(setup.learner, script)
    first = run_episode(
        env, scripted, paper_user, setup.learner, 0, log, explore=False, start=start
    )
    sequence = _sequence(setup, first, paper_user.decisions, log)

    # Practice alone, then repeat the task with the same kind of feedback; last: no user.
    user: User = (
        AstroUser(spec.too_close, spec.straight_tolerance)
        if config.user is None
        else config.user.build(config.seed)
    )
    episode = 1
    runs: list[EpisodeResult] = []
    for repetition in range(spec.repetitions + 1):
        practice = setup.budget(spec.practice_episodes)
        setup.train(NoUser(), range(episode, episode + practice))
        episode += practice
        final = repetition == spec.repetitions
        runs.append(
            run_episode(
                env,
                setup.learner,
                NoUser() if final else user,
                setup.learner,
                episode,
                log,
                explore=False,
                start=start,
            )
        )
        episode += 1
    repeated = runs[-1]
    refused = refused_commands(log)
    metrics: dict[str, Any] = {
        "first_run": sequence,
        "first_run_duration": first.duration,
        "first_run_reached_goal": first.reached_goal,
        "first_run_interventions": first.commands,
        "repeated_run_duration": repeated.duration,
        "repeated_run_reached_goal": repeated.reached_goal,
        "repeated_run_route": [model.state_names[s] for s in repeated.states],
        "repeated_run_options": [model.action_name(a) for a in repeated.actions],
        "repetition_interventions": [r.commands for r in runs[:-1]],
        "repetition_durations": [r.duration for r in runs[:-1]],
        "repetition_reached_goal": [r.reached_goal for r in runs[:-1]],
        "shortest_duration": shortest.duration,
        "shortest_route": [model.state_names[s] for s in shortest.states],
        "repetition_duration_over_shortest": [r.duration / shortest.duration for r in runs[:-1]],
        "repeated_run_duration_over_shortest": repeated.duration / shortest.duration,
        "first_run_duration_over_shortest": first.duration / shortest.duration,
        "more_efficient_on_repetition": repeated.duration < first.duration,
        "practice_episodes": setup.budget(spec.practice_episodes),
        "clamp_rate": setup.learner.clamp_rate,
        "learner": setup.kind,
        "user": "paper" if config.user is None else config.user.kind,
        "seed": config.seed,
        "refused_commands": refused,
        "premise_failed": premise_failed(
            [r for r in refused if r["episode"] == 0],
            "the first run is not the paper's sequence: its metrics say nothing of it",
        ),
    }
    write_json(out / "metrics.json", metrics)
    _figure(setup, first, repeated, out / "figure.png")
    return metrics


def _sequence(
    setup: Setup, result: EpisodeResult, decisions: list[Decision], log: CommandLog
) -> list[dict[str, Any]]:
    """(choice, primitive, user intervention, outcome) of each decision of the first run."""
    model, env = setup.model, setup.env
    by_step = {r.step: r for r in log.records if r.episode == 0}
    line = LineController(env.supervisor)
    rows = []
    for decision, state, action, nxt in zip(
        decisions, result.states, result.actions, result.states[1:], strict=False
    ):
        primitive, _, target = decision.proposed.partition("->")
        record = by_step.get(decision.step)
        executed = model.action_name(action)
        if not model.mask[state, action]:
            source, goal = model.state_names[state], executed.partition("->")[2]
            why = line.check(env.gmap.via_points[source], env.gmap.via_points[goal]).reason
            outcome = f"{executed} refused by the safety supervisor ({why}); stays at {source}"
        else:
            outcome = f"{executed} executed; reached {model.state_names[nxt]}"
        rows.append(
            {
                "state": decision.state,
                "choice": target,
                "primitive": primitive,
                "intervention": None if record is None else record.command.kind,
                "intervention_accepted": None if record is None else record.accepted,
                "intervention_reason": None if record is None else record.reason,
                "executed": executed,
                "outcome": outcome,
            }
        )
    return rows


def _figure(setup: Setup, first: EpisodeResult, repeated: EpisodeResult, path: Path) -> None:
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    figure, axes = plt.subplots(1, 2, figsize=(11, 5.2))
    for ax, result, title in (
        (axes[0], first, f"run 1 (guided): duration {first.duration:.1f}"),
        (axes[1], repeated, f"repeated, no user: duration {repeated.duration:.1f}"),
    ):
        moving = [p for p in result.paths if len(p) > 1]
        joined = np.concatenate(moving) if moving else np.zeros((0, 2))
        plot_map(ax, setup.env.gmap, [("executed path", joined)], title)
        for p, commanded in zip(result.paths, result.commanded, strict=False):
            if commanded and len(p) > 1:
                ax.plot(p[:, 1], p[:, 0], color="tab:orange", linewidth=1.2)
    save_figure(figure, path)
    plt.close(figure)
