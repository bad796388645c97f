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
* ``success``: the share of starts whose route reaches the goal; ``loops``: routes that loop;
* ``r_user_disliked``, ``r_user_accepted``: the mean clamped user reward the learner acts
  on over the applicable options the rule dislikes and over those it accepts (whether the
  learned reward holds the rule, apart from what the planner makes of it);
* ``task_error``: the largest ``|Q_T - Q_T*|`` over the map's options (the bounds are
  computed from the learner's ``Q_T``, and the guarantee is stated for an exact one).

A fresh tabular table knows nothing of a map, where the deep agent's planner prior routes
optimally from the start: with ``transfer.tabular_practice_episodes`` it learns the task
with no user first (zero-initialised, its ``Q_T`` is 0 on every untried option, so the
upper bound ``(1 - kappa)(V_T - Q_T)`` there is far too loose and a user's positive reward
can pay for a loop), and with ``transfer.tabular_settle_episodes`` it keeps running, the
commands kept, until its one-step ``Q_C`` has caught up with them; the row measured just
before settling is kept as ``after_user``. Each zero-shot map starts from the learner as
the last guided map left it, and ``transfer.zero_shot_family`` is a second held-out set.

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
    """The rule ``disliked`` is measured with: the rule user's own, or a plugin's reaction
    (a fresh instance: each map is probed by a plugin in the same state, its patience full)."""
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
    tables = setup.learner.tables()
    q_task = tables.q_task
    accepted = model.mask & ~disliked
    return {
        "map": setup.env.gmap.name,
        "task_error": float(np.abs(np.where(model.mask, q_task - setup.optimal_q_task, 0)).max()),
        "r_user_disliked": float(tables.r_user[disliked].mean()) if disliked.any() else 0.0,
        "r_user_accepted": float(tables.r_user[accepted].mean()) if accepted.any() else 0.0,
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


ZERO_SHOT_SETS = ("zero_shot", "zero_shot_family")
"""The held-out sets of ``DIR/metrics.json``: ``transfer.zero_shot_maps`` and
``transfer.zero_shot_family`` (maps of a family the sequence never drew from)."""

ROW_SETS = ("per_map", *ZERO_SHOT_SETS)
"""Every list of measured rows of a learner in ``DIR/metrics.json``: the guided maps, then
the held-out sets."""

SETTLED_KEYS = ("disliked", "value_kept", "success", "loops")
"""What ``after_user`` keeps of a tabular row measured before its settle episodes."""


def unwatched(setup: Setup) -> None:
    """No person watches ``setup``'s episodes: what was learned of the person is kept as it
    is. TAMER+RL's ``H`` is frozen (``end_training_session``), and our reward network is not
    refit: each fit joins visited states with a target of 0 where no command was given (the
    tabular bias of a state no one commented on), and silence is a label only when someone
    is there to speak; refit on a map no one watched, it unlearned the rule there
    (``docs/guidance.md``)."""
    end_training_session(setup.learner)
    if setup.kind == "deep":
        from algos.deep.guided_agent import DeepLearner

        assert isinstance(setup.learner, DeepLearner)
        setup.learner.agent.reward_gradient_steps = 0


def _run_map(
    config: RunConfig,
    kind: str,
    spec: MapConfig,
    seed: int,
    previous: Setup | None,
    user: User,
    refit_unwatched: bool = False,
) -> tuple[Setup, dict[str, Any]]:
    """Learner ``kind`` on map ``spec``, carried from ``previous``, guided by ``user``, and its
    measured row. A tabular table practises the task first and settles after the user
    (``transfer.tabular_practice_episodes``, ``tabular_settle_episodes``); its row is then
    measured settled, with ``after_user``: the same measures right after the user's last
    episode, so a mid-way failure is counted, not hidden."""
    transfer = config.transfer
    assert transfer is not None
    tabular = kind == "tabular"
    practice = transfer.tabular_practice_episodes if tabular else 0
    settle = transfer.tabular_settle_episodes if tabular else 0
    setup = _setup(config, kind, spec, seed)
    carry(setup, previous)
    if isinstance(user, NoUser) and not refit_unwatched:
        unwatched(setup)
    elif isinstance(user, NoUser):
        end_training_session(setup.learner)
    setup.train(NoUser(), range(practice))
    guided = range(practice, practice + transfer.episodes_per_map)
    results = setup.train(user, guided)
    row = measure(setup, user_rule(config))
    if settle:
        setup.train(NoUser(), range(guided.stop, guided.stop + settle))
        after_user = {key: row[key] for key in SETTLED_KEYS}
        row = {**measure(setup, user_rule(config)), "after_user": after_user}
    return setup, {**row, "interventions": sum(r.commands for r in results)}


def run_sequence(
    config: RunConfig, kind: str, user: bool = True, refit_unwatched: bool = False
) -> dict[str, Any]:
    """``{per_map, zero_shot, zero_shot_family}`` of one learner kind; ``user=False`` runs
    the guided maps with no user too (the untrained comparison). Every zero-shot map starts
    from the learner as the last guided map left it: no held-out map learns from another.
    ``refit_unwatched`` (an ablation) refits the reward network where no one watches too."""
    transfer = config.transfer
    assert transfer is not None and config.user is not None
    out: dict[str, Any] = {"per_map": []}
    previous: Setup | None = None
    for index, spec in enumerate(transfer.maps):
        person = config.user.build(config.seed + index) if user else NoUser()
        previous, row = _run_map(
            config, kind, spec, config.seed + index, previous, person, refit_unwatched
        )
        out["per_map"].append(row)
    index = len(transfer.maps)
    for key, maps in zip(ZERO_SHOT_SETS, _zero_shot_maps(config), strict=True):
        out[key] = []
        for spec in maps:
            _, row = _run_map(
                config, kind, spec, config.seed + index, previous, NoUser(), refit_unwatched
            )
            del row["interventions"]
            out[key].append(row)
            index += 1
    return out


def _zero_shot_maps(config: RunConfig) -> tuple[list[MapConfig], list[MapConfig]]:
    """The maps of each set of :data:`ZERO_SHOT_SETS`."""
    transfer = config.transfer
    assert transfer is not None
    return transfer.zero_shot_maps, transfer.zero_shot_family


def prior_alone(config: RunConfig, kind: str) -> dict[str, list[dict[str, Any]]]:
    """A deep learner's untouched planner prior on each held-out map: a fresh agent, no
    episode, no gradient step (its critics are the value-iteration prior times ``exp(0)``):
    what the agent routes with before anything is learned."""
    out: dict[str, list[dict[str, Any]]] = {}
    for key, maps in zip(ZERO_SHOT_SETS, _zero_shot_maps(config), strict=True):
        out[key] = [
            measure(_setup(config, kind, spec, config.seed), user_rule(config)) for spec in maps
        ]
    return out


def run_transfer(
    config: RunConfig, out: Path, kinds: list[str], refit_unwatched: bool = False
) -> dict[str, Any]:
    """Every learner kind through the sequence; ``DIR/metrics.json`` and ``DIR/figure.png``.
    Per kind: the guided run, the same learner with no user (``untrained``,
    ``untrained_family``) and, for the deep kinds, the prior alone (``prior``,
    ``prior_family``) on the held-out sets. ``refit_unwatched``: see :func:`run_sequence`."""
    if config.transfer is None:
        raise ConfigError("ugrl transfer needs a transfer: section (maps, zero_shot_maps)")
    if config.user is None:
        raise ConfigError("ugrl transfer needs a user: (a rule user or a plugin)")
    learners: dict[str, Any] = {}
    for kind in kinds:
        data = run_sequence(config, kind, refit_unwatched=refit_unwatched)
        unguided = run_sequence(config, kind, user=False, refit_unwatched=refit_unwatched)
        data["untrained"] = unguided["zero_shot"]
        data["untrained_family"] = unguided["zero_shot_family"]
        if kind != "tabular":
            prior = prior_alone(config, kind)
            data["prior"], data["prior_family"] = prior["zero_shot"], prior["zero_shot_family"]
        learners[kind] = data
    transfer = config.transfer
    metrics = {
        "user": config.user.model_dump(mode="json", by_alias=True),
        "episodes_per_map": transfer.episodes_per_map,
        "tabular_practice_episodes": transfer.tabular_practice_episodes,
        "tabular_settle_episodes": transfer.tabular_settle_episodes,
        "seed": config.seed,
        "refit_unwatched": refit_unwatched,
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
