"""``ugrl transfer``: does a person's guidance carry over to maps the robot never saw?

A user (a rule user or a plugin, ``user:``) guides the robot through ``transfer.maps`` in
order, ``transfer.episodes_per_map`` episodes each; then the robot runs the same number of
episodes with no user on each of ``transfer.zero_shot_maps``. The deep learner keeps its
networks and its record of commands from map to map (so its reward network can carry the
user's rule to the next map); the tabular learner starts a fresh table on every map: it has
nothing to carry, which is the point of the comparison. The deep peers run the same
sequence on the same agent: the unbounded reward net (``deep_unbounded``), Deep TAMER and
deep Advise (:data:`PEERS`). After each map, the greedy composite
route from every start is measured:

* ``interventions``: commands the user gave on the map (guided maps only);
* ``disliked``: the share of the routes' options the user's rule dislikes;
* ``disliked_ceiling``: the same share under the exact optimum of the clamped composite
  reward of a user who discouraged every disliked option until the clamp binds
  (:func:`algos.adherence.disliked_ceiling`): the most a bounded learner can adhere;
* ``value_kept``: the worst start's task value over the optimum (the guarantee's measure);
* ``success``: the share of starts whose route reaches the goal; ``loops``: routes that loop.

A plugin user's "dislike" is its own reaction: an option is disliked where it would say
something (``command(decision)`` is not ``None``) on the decision the robot proposes it in.
"""

from __future__ import annotations

from dataclasses import dataclass
from pathlib import Path
from typing import Any

import numpy as np

from algos.adherence import disliked_ceiling, disliked_fraction
from algos.protocols import policy_table
from envs.rule_users import Rule, disliked_table
from envs.smdp_values import greedy_rollout
from envs.users import Decision, NoUser, User
from ugrl.config import ConfigError, MapConfig, PluginUserConfig, RunConfig
from ugrl.evaluation.factories import end_training_session, make_deep_learner
from ugrl.evaluation.schema import PeerParams
from ugrl.experiments.common import Setup, build_setup, carry, save_figure, write_json

PEERS = ("deep_tamer", "deep_advise")
"""Deep peers: the deep agent with a peer's own use of the commands (``ugrl.evaluation``)."""


@dataclass(frozen=True)
class ReactionRule:
    """A user's own reaction as a rule: it dislikes what it would comment on."""

    user: User
    kind: str = "plugin"

    def dislikes(self, decision: Decision) -> bool:
        return self.user.command(decision) is not None


def user_rule(config: RunConfig) -> Rule:
    """The rule ``disliked`` is measured with: the rule user's own, or a plugin's reaction."""
    user = config.user
    assert user is not None
    if isinstance(user, PluginUserConfig):
        return ReactionRule(user.build(config.seed))
    return user.rule()


def measure(setup: Setup, rule: Rule) -> dict[str, Any]:
    """The learner's greedy routes from every start of ``setup``'s map, against ``rule``."""
    model, gamma = setup.model, setup.config.learner.gamma
    policy = policy_table(setup.learner)
    disliked = disliked_table(setup.env.gmap, model, rule)
    states: list[int] = []
    actions: list[int] = []
    kept, reached, loops = [], 0, 0
    v_star = np.where(model.mask, setup.optimal_q_task, -np.inf).max(axis=1)
    for start in model.starts:
        route = greedy_rollout(model, policy, start, gamma)
        states += route.states[: len(route.actions)]
        actions += route.actions
        reached += route.reached_goal
        loops += route.looped
        if v_star[start] > 0:
            kept.append(route.task_value / v_star[start])
    ceiling = disliked_ceiling(
        model, disliked, gamma, setup.bounds, setup.config.user_reward.beta, starts=model.starts
    )
    return {
        "map": setup.env.gmap.name,
        "disliked": disliked_fraction(disliked, states, actions),
        "disliked_ceiling": ceiling,
        "value_kept": float(min(kept)) if kept else 1.0,
        "success": reached / max(1, len(model.starts)),
        "loops": int(loops),
    }


def _setup(config: RunConfig, kind: str, spec: MapConfig, seed: int) -> Setup:
    """The run of learner ``kind`` (``tabular``, ``deep``, ``deep_unbounded`` or a peer of
    :data:`PEERS`) on map ``spec``."""
    family = "tabular" if kind == "tabular" else "deep"
    reward = config.user_reward
    if kind == "deep_unbounded":
        reward = reward.model_copy(update={"bounded": False, "beta": PeerParams().unbounded_beta})
    run = config.model_copy(
        update={
            "map": spec,
            "seed": seed,
            "user_reward": reward,
            "learner": config.learner.model_copy(update={"kind": family}),
        }
    )
    setup = build_setup(run)
    if kind in PEERS:
        setup.learner = make_deep_learner(kind, setup, PeerParams(), seed)
        setup.bias = setup.learner.bias
    return setup


def run_sequence(
    config: RunConfig, kind: str, user: bool = True
) -> tuple[list[dict[str, Any]], list[dict[str, Any]]]:
    """``(per_map, zero_shot)`` of one learner kind; ``user=False`` runs the guided maps
    with no user too (the untrained comparison)."""
    transfer = config.transfer
    assert transfer is not None and config.user is not None
    rule = user_rule(config)
    per_map: list[dict[str, Any]] = []
    zero_shot: list[dict[str, Any]] = []
    previous: Setup | None = None
    episodes = range(transfer.episodes_per_map)
    for index, spec in enumerate([*transfer.maps, *transfer.zero_shot_maps]):
        setup = _setup(config, kind, spec, config.seed + index)
        carry(setup, previous)
        guided = index < len(transfer.maps) and user
        if not guided:
            end_training_session(setup.learner)  # TAMER+RL: H is frozen without a person
        person = config.user.build(config.seed + index) if guided else NoUser()
        results = setup.train(person, episodes)
        row = measure(setup, rule)
        if index < len(transfer.maps):
            per_map.append({**row, "interventions": sum(r.commands for r in results)})
        else:
            zero_shot.append(row)
        previous = setup
    return per_map, zero_shot


def run_transfer(config: RunConfig, out: Path, kinds: list[str]) -> dict[str, Any]:
    """Every learner kind through the sequence; ``DIR/metrics.json`` and ``DIR/figure.png``."""
    if config.transfer is None:
        raise ConfigError("ugrl transfer needs a transfer: section (maps, zero_shot_maps)")
    if config.user is None:
        raise ConfigError("ugrl transfer needs a user: (a rule user or a plugin)")
    learners: dict[str, Any] = {}
    for kind in kinds:
        per_map, zero_shot = run_sequence(config, kind)
        _, untrained = run_sequence(config, kind, user=False)
        learners[kind] = {"per_map": per_map, "zero_shot": zero_shot, "untrained": untrained}
    metrics = {
        "user": config.user.model_dump(mode="json", by_alias=True),
        "episodes_per_map": config.transfer.episodes_per_map,
        "seed": config.seed,
        "learners": learners,
    }
    write_json(out / "metrics.json", metrics)
    _figure(learners, out / "figure.png")
    return metrics


def _figure(learners: dict[str, Any], path: Path) -> None:
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    figure, (left, right) = plt.subplots(1, 2, figsize=(10, 3.8))
    for kind, data in learners.items():
        rows = data["per_map"]
        x = np.arange(1, len(rows) + 1)
        left.plot(x, [r["interventions"] for r in rows], marker="o", label=kind)
        right.plot(x, [r["disliked"] for r in rows], marker="o", label=kind)
    if learners:
        first = next(iter(learners.values()))["per_map"]
        x = np.arange(1, len(first) + 1)
        right.plot(x, [r["disliked_ceiling"] for r in first], "k--", label="ceiling")
    left.set(xlabel="map in the sequence", ylabel="interventions", title="commands per map")
    right.set(xlabel="map in the sequence", ylabel="disliked share", title="disliked options")
    for ax in (left, right):
        ax.legend()
        ax.grid(alpha=0.3)
    save_figure(figure, path)
    plt.close(figure)
