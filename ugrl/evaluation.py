"""Peers side by side: every method under every simulated user, same maps, same seeds.

``run_evaluation(config, out)`` runs the grid ``methods x users x maps x seeds`` of an
:class:`EvalConfig` (``configs/eval_peers.yaml``) and writes ``out/report.md`` (tables of
mean and 95% confidence interval over seeds), ``out/results.json`` (every run's metrics and
curves), ``out/config.json`` (the resolved config and command line) and one PNG of learning
curves with confidence bands per (map, user).

One run, for seed ``k``:

1. build the map, env, bias table and exact ``Q_T`` (for evaluation only) from the config
   with seed ``k``, and the method's learner on that bias table (commands reach every
   learner only through the bias table and the options they make the robot execute);
2. ``command_episodes`` episodes from the map's start with the user active, then
   autonomous episodes from random starts up to ``episodes`` in all (``q_learning`` is run
   with no user at all: it is the reference);
3. after every episode, the greedy route from the start is rolled out on the exact model.

Metrics (``theory.md`` section 4 for the guarantee ``1 - lam/kappa``):

* ``episodes``/``samples`` to criterion: the first episode (options executed so far) after
  which the greedy route reaches the goal -- through the preferred subgoal for the
  helpful, noisy and sparse users -- at every later evaluation;
* ``success``/``value``: whether the final greedy route reaches the goal, and the task value
  it keeps as a fraction of the optimum (``value_min``: the worst over all start states);
* ``loops``: the final greedy policy loops from some start; ``loop_rate``: fraction of
  evaluations whose route from the start looped;
* ``adherence``: fraction of the evaluations after the commands stop whose route passes the
  user's preferred (or, for the conflicting user, insisted-on) subgoal;
* ``commands`` given; ``duration``: the final route's duration over the shortest.

Runs are independent and seeded only by ``(seed, map, method, user)``, and results are
collected in job order, so the numbers do not depend on the number of worker processes nor
on the backend: ``local`` (a process pool on this machine, the default) or ``ray`` (the same
jobs as Ray tasks, on a local Ray or a cluster; the optional extra ``ray``,
``docs/evaluation.md``).
"""

from __future__ import annotations

import math
import os
import sys
import time
from collections.abc import Callable, Container, Mapping, Sequence
from concurrent.futures import ProcessPoolExecutor
from pathlib import Path
from typing import TYPE_CHECKING, Any, Literal, TypeVar, get_args

import numpy as np
import yaml
from pydantic import Field, ValidationError, model_validator

from algos.guided import run_episode
from algos.learned_horizon import LearnedHorizonLearner
from algos.learner import GuidedLearner, Learner, policy_table
from algos.peers import (
    AdviseLearner,
    CoachLearner,
    DynamicAdviceLearner,
    HGDaggerLearner,
    IWRLearner,
    LookAheadAdviceLearner,
    PiesLearner,
    TamerRLLearner,
    plain_q_learner,
    unbounded_bias_learner,
)
from algos.peers.tamer import Technique
from algos.tabular import MaskedEpsilonGreedy
from envs.simulated_users import (
    AdversarialUser,
    ConflictingUser,
    HelpfulUser,
    NoisyUser,
    SparseUser,
)
from envs.smdp_values import greedy_rollout
from envs.users import ActiveIn, LoopCommander, NoUser, RandomContradictoryUser, User
from ugrl.config import (
    ConfigError,
    EnvConfig,
    GuidedUserConfig,
    LearnerConfig,
    MapConfig,
    RunConfig,
    Section,
    UserRewardConfig,
)
from ugrl.experiments.common import Setup, build_setup, save_figure, write_json, write_text

if TYPE_CHECKING:  # the deep stack imports torch: only runs with a deep method load it
    from algos.deep.learner import DeepLearner

Method = Literal[
    "ours",
    "ours_exact_h",
    "q_learning",
    "unbounded",
    "advise",
    "lookahead",
    "dynamic",
    "tamer",
    "tamer_control",
    "tamer_shaping",
    "hg_dagger",
    "iwr",
    "coach",
    "pies",
    "deep_ours",
    "deep_unbounded",
    "deep_tamer",
    "deep_advise",
    "deep_coach",
]
Backend = Literal["local", "ray"]
UserName = Literal[
    "none", "helpful", "noisy", "sparse", "adversarial", "random", "conflicting", "loop"
]
METHOD_TITLES: dict[str, str] = {
    "ours": "ours (bounded bias reward)",
    "ours_exact_h": "ours, H = H_w of the exact option model (ablation)",
    "q_learning": "Q-learning, no user",
    "unbounded": "unbounded bias reward",
    "advise": "Advise (Griffith 2013)",
    "lookahead": "look-ahead advice (Wiewiora 2003)",
    "dynamic": "dynamic PB advice (Harutyunyan 2015)",
    "tamer": "TAMER+RL action biasing (Knox 2010)",
    "tamer_control": "TAMER+RL control sharing (Knox 2010)",
    "tamer_shaping": "TAMER+RL reward shaping (Knox 2010)",
    "hg_dagger": "HG-DAgger, imitating interventions (Kelly 2019)",
    "iwr": "intervention weighted regression (Mandlekar 2020; Spencer 2020)",
    "coach": "COACH, feedback as advantage (MacGlashan 2017)",
    "pies": "PIES, policy invariant explicit shaping (Behboudian 2020)",
    "deep_ours": "ours, deep (bounded user-reward network)",
    "deep_unbounded": "deep, unbounded user-reward network",
    "deep_tamer": "Deep TAMER + action biasing (Warnell 2018; Knox 2010)",
    "deep_advise": "deep Advise, softmax P_Q (Griffith 2013)",
    "deep_coach": "Deep COACH, feedback as advantage (Arumugam 2019)",
}
DEEP_METHODS: tuple[str, ...] = (
    "deep_ours",
    "deep_unbounded",
    "deep_tamer",
    "deep_advise",
    "deep_coach",
)
"""Methods on the deep options agent (``docs/evaluation.md``, "Deep methods"); the others
are tabular."""
TAMER_TECHNIQUES: dict[str, Technique] = {
    "tamer": "action_biasing",
    "tamer_control": "control_sharing",
    "tamer_shaping": "reward_shaping",
}
PREFERENCE_USERS = ("helpful", "noisy", "sparse")
REACTIVE_USERS = ("adversarial", "random")
"""Users whose commands depend on the learner's proposals (the adversarial one discourages
each goal-ward proposal, the random one answers at each decision), so their command counts
differ by method: the report shows them beside their numbers."""
PLANNED = "+ps"
"""Suffix of a method run with planning (``planned_methods``): prioritised sweeping over the
option model it learned, ``learner.planning`` backups per option (:mod:`algos.planning`)."""


def method_family(method: str) -> Family:
    """``"deep"`` for a method on the deep options agent, else ``"tabular"``."""
    return "deep" if split_method(method)[0] in DEEP_METHODS else "tabular"


def method_title(method: str) -> str:
    """The report's name for a grid method, planned ones marked."""
    base, planned = split_method(method)
    title = METHOD_TITLES.get(base, base)
    return f"{title} + prioritised sweeping" if planned else title


def split_method(method: str) -> tuple[str, bool]:
    """``("advise", True)`` for ``"advise+ps"``; ``(method, False)`` for a one-step method."""
    if method.endswith(PLANNED):
        return method[: -len(PLANNED)], True
    return method, False


Family = Literal["tabular", "deep"]
RUN_KEYS: tuple[str, ...] = ("map", "method", "user", "seed", "family")
"""What identifies a run record: its cell of the grid and its family of learner."""
RUN_METRICS: tuple[str, ...] = (
    "success",
    "value",
    "value_min",
    "loops",
    "episodes_to_criterion",
    "samples_to_criterion",
    "adherence",
    "commands",
    "duration",
)
"""The metrics every run record carries, tabular or deep (``None`` where a metric does not
apply): the report's columns, so a deep method's runs stand in the same tables as the
tabular peers' (``docs/evaluation.md``, "Run records")."""


# --- config ------------------------------------------------------------------------------
class MapSpec(Section):
    """A map and the via points its users refer to (``auto``: chosen from the exact model)."""

    label: str
    map: MapConfig
    preferred: str = Field("auto", description="the helpful users' subgoal, off the optimal route")
    conflicting: str = Field("auto", description="the conflicting user's subgoal: a long detour")
    loop: tuple[str, str] | Literal["auto"] = Field("auto", description="the loop users' pair")


class UserParams(Section):
    noisy_error: float = Field(0.3, ge=0, le=1, description="probability of a wrong subgoal")
    sparse_rate: float = Field(0.3, ge=0, le=1, description="probability of answering at all")
    random_probability: float = Field(0.3, ge=0, le=1, description="command rate, random user")
    loop_laps: int = Field(3, ge=1, description="round trips per episode, loop user")


class PeerParams(Section):
    unbounded_beta: float = Field(1.0, gt=0)
    advise_consistency: float = Field(0.8, gt=0.5, lt=1)
    lookahead_scale: float = Field(1.0, ge=0)
    dynamic_scale: float = Field(1.0, ge=0)
    dynamic_alpha_phi: float = Field(0.5, gt=0, le=1)
    tamer_weight: float = Field(1.0, ge=0)
    tamer_decay: float = Field(0.999, gt=0, le=1)
    tamer_alpha_h: float = Field(0.5, gt=0, le=1)
    tamer_credit_window: float = Field(
        2.0, gt=0, description="TAMER's uniform feedback-delay density, in options"
    )
    iwr_share: float = Field(
        0.5, gt=0, le=1, description="IWR: the share of the loss the intervention samples carry"
    )
    coach_alpha_theta: float = Field(0.5, gt=0, description="COACH: the actor's step size")
    pies_scale: float = Field(1.0, ge=0, description="PIES: R_dag = scale * bias")
    pies_alpha_phi: float = Field(0.5, gt=0, le=1, description="PIES: step size of Phi")
    pies_xi: float = Field(1.0, ge=0, description="PIES: xi_0, the initial weight of Phi")
    pies_anneal: float = Field(
        2000.0, gt=0, description="PIES: options over which xi decays linearly to 0"
    )
    deep_advise_temperature: float = Field(
        0.02, gt=0, description="deep Advise: T of P_Q = softmax(Q_T / T)"
    )
    deep_tamer_learning_rate: float = Field(1e-3, gt=0, description="Deep TAMER: Adam on H")
    deep_tamer_gradient_steps: int = Field(
        4, ge=1, description="Deep TAMER: minibatch steps on the feedback replay per new signals"
    )
    deep_tamer_batch_size: int = Field(32, ge=1, description="Deep TAMER: events per minibatch")
    deep_coach_temperature: float = Field(
        0.02, gt=0, description="Deep COACH: T of the critic's prior exp(Q_T / T)"
    )
    deep_coach_learning_rate: float = Field(0.1, gt=0, description="Deep COACH: SGD on g")
    deep_coach_gradient_steps: int = Field(
        4, ge=1, description="Deep COACH: minibatch steps on the feedback replay per new events"
    )
    deep_coach_batch_size: int = Field(32, ge=1, description="Deep COACH: events per minibatch")
    deep_coach_entropy: float = Field(
        0.01, ge=0, description="Deep COACH: beta, the weight of the entropy bonus"
    )


class EvalConfig(Section):
    """``configs/eval_peers.yaml``: the grid and the shared env/learner/bound settings."""

    seeds: int = Field(10, ge=1, description="seeds 0..seeds-1 (plus seed_offset)")
    seed_offset: int = Field(0, ge=0)
    episodes: int = Field(300, ge=1, description="episodes per run, commanded ones included")
    command_episodes: int = Field(100, ge=0, description="first episodes with the user active")
    workers: int = Field(2, ge=1, description="worker processes (local Ray: its CPUs)")
    backend: Backend = Field("local", description="local: a process pool; ray: Ray tasks")
    ray_address: str | None = Field(
        None, description="Ray cluster to join (e.g. ray://head:10001, auto); none: a local Ray"
    )
    methods: list[Method] = Field(
        default_factory=lambda: [m for m in get_args(Method) if m not in DEEP_METHODS],
        description="rows of the grid (default: the tabular methods; deep ones by name)",
    )
    planned_methods: list[Method] = Field(
        default_factory=list,
        description="methods also run with planning, as rows '<method>+ps' "
        "(learner.planning backups per option); the rows of methods stay one-step",
    )
    users: list[UserName] = Field(default_factory=lambda: list(get_args(UserName)))
    custom_users: dict[str, GuidedUserConfig] = Field(
        default_factory=dict,
        description="more columns of the grid: label -> a rule user or a plugin "
        "(user: {kind: keep_clear, ...} or {kind: plugin, path, class, args}; docs/guidance.md)",
    )
    maps: list[MapSpec] = Field(
        default_factory=lambda: [MapSpec(label="default", map=MapConfig(name="default"))]
    )
    env: EnvConfig = EnvConfig(random_start=True)
    learner: LearnerConfig = LearnerConfig(alpha=1.0, epsilon=0.3)
    user_reward: UserRewardConfig = UserRewardConfig()
    user_params: UserParams = UserParams()
    peers: PeerParams = PeerParams()
    deep_pretrained: Path | None = Field(
        None,
        description="a trained deep run (ugrl train) whose critics' and reward network's "
        "weights every deep method starts from; its replay buffer and commands stay behind",
    )

    @model_validator(mode="after")
    def _check(self) -> EvalConfig:
        if self.command_episodes > self.episodes:
            raise ValueError("command_episodes must be <= episodes")
        if not self.methods or not self.user_labels or not self.maps:
            raise ValueError("methods, users and maps must be non-empty")
        taken = sorted(set(self.custom_users) & set(get_args(UserName)))
        if taken:
            raise ValueError(f"custom_users: {', '.join(taken)} is a built-in user's name")
        if self.planned_methods and self.learner.planning < 1:
            raise ValueError("planned_methods need learner.planning >= 1 (backups per option)")
        deep = [m for m in self.planned_methods if m in DEEP_METHODS]
        if deep:
            raise ValueError(f"planned_methods: {', '.join(deep)} cannot plan (deep methods)")
        estimating = [m for m in self.methods if m in DEEP_METHODS and self.user_reward.estimated]
        if estimating:
            raise ValueError(
                f"user_reward.horizon: {self.user_reward.horizon!r} is the tabular learner's "
                f"estimate; {', '.join(estimating)} need 'auto' or a number"
            )
        return self

    @property
    def user_labels(self) -> list[str]:
        """The grid's user columns: ``users``, then the labels of ``custom_users``."""
        return [*self.users, *self.custom_users]

    @property
    def grid_methods(self) -> list[str]:
        """The grid's rows: ``methods`` (one-step), then ``planned_methods`` with ``+ps``."""
        return [*self.methods, *(m + PLANNED for m in self.planned_methods)]


def load_eval_config(path: str | Path) -> EvalConfig:
    """Read and validate an evaluation YAML; errors name the file and each bad key."""
    try:
        data = yaml.safe_load(Path(path).read_text(encoding="utf-8")) or {}
    except OSError as err:
        raise ConfigError(f"cannot read config {path}: {err.strerror}") from None
    except yaml.YAMLError as err:
        raise ConfigError(f"{path}: not valid YAML: {err}") from None
    try:
        return EvalConfig.model_validate(data)
    except ValidationError as err:
        problems = "; ".join(
            f"{'.'.join(str(p) for p in e['loc']) or '(top)'}: {e['msg']}" for e in err.errors()
        )
        raise ConfigError(f"{path}: invalid config: {problems}") from None


# --- one run -----------------------------------------------------------------------------
def resolve_targets(setup: Setup, spec: MapSpec) -> dict[str, Any]:
    """The preferred and conflicting subgoals and the loop pair of a map (``auto`` resolved).

    ``auto``: the preferred subgoal is the via point off the optimal route with the smallest
    task-value gap of going by it; the conflicting one the largest finite gap; the loop pair
    the two closest mutually reachable via points (neither start nor goal).
    """
    model, gamma = setup.model, setup.config.learner.gamma
    v_star = np.where(model.mask, setup.optimal_q_task, -np.inf).max(axis=1)
    v_star = np.where(np.isfinite(v_star), v_star, 0.0)
    start, goal = model.start, model.goal
    optimal = greedy_rollout(model, setup.optimal_q_task, start, gamma)
    gaps: dict[int, float] = {}
    for v in range(model.n_states):
        if v in (start, goal) or v_star[v] <= 0:
            continue
        try:
            route = model.route(start, v)
        except ValueError:
            continue
        node, duration = start, 0.0
        for action in route:
            duration += float(model.duration[node, action])
            node = int(model.next_state[node, action])
        gaps[v] = 1.0 - gamma**duration * v_star[v] / v_star[start]
    off_route = {v: g for v, g in gaps.items() if v not in optimal.states}
    names = model.state_names
    preferred = spec.preferred
    if preferred == "auto":
        preferred = names[min(off_route, key=lambda v: off_route[v])] if off_route else names[goal]
    conflicting = spec.conflicting
    if conflicting == "auto":
        conflicting = names[max(gaps, key=lambda v: gaps[v])] if gaps else names[goal]
    loop = spec.loop
    if loop == "auto":
        pairs = [
            (float(model.duration[a, b] + model.duration[b, a]), a, b)
            for a in range(model.n_states)
            for b in range(a + 1, model.n_states)
            if {a, b}.isdisjoint({start, goal}) and model.mask[a, b] and model.mask[b, a]
        ]
        if not pairs:
            raise ValueError(f"map {spec.label}: no pair of via points for a loop")
        _, a, b = min(pairs)
        loop = (names[a], names[b])
    for name in (preferred, conflicting, *loop):
        model.state_index(name)
    return {
        "preferred": preferred,
        "conflicting": conflicting,
        "loop": tuple(loop),
        "gaps": {names[v]: g for v, g in gaps.items()},
    }


def make_learner(method: str, setup: Setup, peers: PeerParams, seed: int) -> Learner:
    """The learner of ``method`` on ``setup``'s mask and bias table; ``<method>+ps`` plans
    ``setup.config.learner.planning`` backups per option with the same planner for every
    method (``ours`` is ``setup.learner``, built with that setting). A deep method needs a
    deep ``setup``."""
    base, planned = split_method(method)
    if base in DEEP_METHODS:
        return make_deep_learner(base, setup, peers, seed)
    learner = _make_one_step(base, setup, peers, seed)
    if planned and isinstance(learner, MaskedEpsilonGreedy) and learner.planner is None:
        budget = setup.config.learner.planning
        if budget < 1:
            raise ValueError(f"{method} needs learner.planning >= 1, got {budget}")
        learner.enable_planning(budget)
    return learner


def _make_one_step(method: str, setup: Setup, peers: PeerParams, seed: int) -> Learner:
    mask, bias, cfg = setup.model.mask, setup.bias, setup.config.learner
    g, al, ep = cfg.gamma, cfg.alpha, cfg.epsilon
    if method in ("ours", "ours_exact_h"):  # run_traced sets the latter's horizon
        return setup.learner
    if method == "q_learning":
        return plain_q_learner(mask, gamma=g, alpha=al, epsilon=ep, seed=seed)
    if method == "unbounded":
        return unbounded_bias_learner(
            mask, bias, beta=peers.unbounded_beta, gamma=g, alpha=al, epsilon=ep, seed=seed
        )
    if method == "advise":
        return AdviseLearner(
            mask,
            bias,
            consistency=peers.advise_consistency,
            gamma=g,
            alpha=al,
            epsilon=ep,
            seed=seed,
        )
    if method == "lookahead":
        return LookAheadAdviceLearner(
            mask, bias, scale=peers.lookahead_scale, gamma=g, alpha=al, epsilon=ep, seed=seed
        )
    if method == "dynamic":
        return DynamicAdviceLearner(
            mask,
            bias,
            scale=peers.dynamic_scale,
            alpha_phi=peers.dynamic_alpha_phi,
            gamma=g,
            alpha=al,
            epsilon=ep,
            seed=seed,
        )
    if method == "hg_dagger":
        return HGDaggerLearner(mask, bias, gamma=g, alpha=al, epsilon=ep, seed=seed)
    if method == "iwr":
        return IWRLearner(
            mask, bias, share=peers.iwr_share, gamma=g, alpha=al, epsilon=ep, seed=seed
        )
    if method == "coach":
        return CoachLearner(
            mask,
            bias,
            alpha_theta=peers.coach_alpha_theta,
            gamma=g,
            alpha=al,
            epsilon=ep,
            seed=seed,
        )
    if method == "pies":
        return PiesLearner(
            mask,
            bias,
            scale=peers.pies_scale,
            alpha_phi=peers.pies_alpha_phi,
            xi0=peers.pies_xi,
            anneal=peers.pies_anneal,
            gamma=g,
            alpha=al,
            epsilon=ep,
            seed=seed,
        )
    if method in TAMER_TECHNIQUES:
        return TamerRLLearner(
            mask,
            bias,
            weight=peers.tamer_weight,
            decay=peers.tamer_decay,
            alpha_h=peers.tamer_alpha_h,
            gamma=g,
            alpha=al,
            epsilon=ep,
            seed=seed,
            technique=TAMER_TECHNIQUES[method],
            credit_window=peers.tamer_credit_window,
        )
    raise ValueError(f"unknown method {method!r}; known: {', '.join(METHOD_TITLES)}")


def make_deep_learner(method: str, setup: Setup, peers: PeerParams, seed: int) -> DeepLearner:
    """The learner of a deep ``method`` on ``setup``'s deep agent (``learner.kind: deep``; for
    ``deep_unbounded`` built with ``user_reward.bounded: false``): ours is that learner, a
    peer wraps the same agent."""
    from algos.deep.learner import DeepLearner
    from algos.deep.peers import DeepAdviseLearner, DeepCoachLearner, DeepTamerLearner

    built = setup.learner
    if not isinstance(built, DeepLearner):
        raise ValueError(f"{method} needs a deep setup (learner.kind: deep), got {setup.kind}")
    if method in ("deep_ours", "deep_unbounded"):
        return built
    agent, encoded = built.agent, built.encoded_model()
    epsilon = setup.config.learner.deep.epsilon
    if method == "deep_tamer":
        return DeepTamerLearner(
            agent,
            encoded,
            epsilon,
            seed,
            weight=peers.tamer_weight,
            decay=peers.tamer_decay,
            credit_window=peers.tamer_credit_window,
            learning_rate=peers.deep_tamer_learning_rate,
            gradient_steps=peers.deep_tamer_gradient_steps,
            batch_size=peers.deep_tamer_batch_size,
        )
    if method == "deep_advise":
        return DeepAdviseLearner(
            agent,
            encoded,
            epsilon,
            seed,
            consistency=peers.advise_consistency,
            temperature=peers.deep_advise_temperature,
        )
    if method == "deep_coach":
        return DeepCoachLearner(
            agent,
            encoded,
            epsilon,
            seed,
            temperature=peers.deep_coach_temperature,
            learning_rate=peers.deep_coach_learning_rate,
            gradient_steps=peers.deep_coach_gradient_steps,
            batch_size=peers.deep_coach_batch_size,
            entropy=peers.deep_coach_entropy,
        )
    raise ValueError(f"unknown deep method {method!r}; known: {', '.join(DEEP_METHODS)}")


def final_horizon(learner: Learner, setup: Setup) -> float:
    """The ``H`` of ``learner``'s bounds at the end of its run: the setup's, or the estimate
    a learner with a learned horizon reached (:mod:`algos.learned_horizon`)."""
    if isinstance(learner, LearnedHorizonLearner):
        return learner.horizon_estimate.horizon
    return setup.bounds.horizon


def end_training_session(learner: Learner) -> None:
    """Tell a learner whose protocol has a training session (TAMER+RL: ``H`` is learned
    first; IWR: the person watches) that the person's commands are over; a no-op for every
    other learner."""
    hook = getattr(learner, "end_training_session", None)
    if callable(hook):
        hook()


def make_user(
    name: str,
    targets: dict[str, Any],
    episodes: Container[int],
    params: UserParams,
    seed: int,
    custom: Mapping[str, GuidedUserConfig] | None = None,
) -> User:
    """A simulated user by name (a built-in one, or a label of ``custom``), active in
    ``episodes``, with its own seeded generator."""
    a, b = targets["loop"]
    if custom is not None and name in custom:
        return ActiveIn(custom[name].build(seed), episodes)
    if name == "none":
        return NoUser()
    if name == "helpful":
        return HelpfulUser(targets["preferred"], episodes)
    if name == "noisy":
        return NoisyUser(targets["preferred"], episodes, params.noisy_error, seed)
    if name == "sparse":
        return SparseUser(targets["preferred"], episodes, params.sparse_rate, seed)
    if name == "conflicting":
        return ConflictingUser(targets["conflicting"], episodes)
    if name == "adversarial":
        return AdversarialUser(a, b, episodes)
    if name == "loop":
        return LoopCommander(a, b, params.loop_laps, episodes)
    if name == "random":
        return ActiveIn(RandomContradictoryUser(params.random_probability, seed), episodes)
    raise ValueError(f"unknown user {name!r}")


def _user_seed(seed: int, map_index: int, user: str, custom: Sequence[str] = ()) -> int:
    names = [*get_args(UserName), *custom]
    return int(np.random.SeedSequence([seed, map_index, names.index(user)]).generate_state(1)[0])


def run_one(
    config: EvalConfig, map_index: int, method: str, user_name: str, seed: int
) -> dict[str, Any]:
    """One (map, method, user, seed) run: its metrics and per-episode curves."""
    return run_traced(config, map_index, method, user_name, seed)[0]


def run_traced(
    config: EvalConfig, map_index: int, method: str, user_name: str, seed: int
) -> tuple[dict[str, Any], Learner, Setup]:
    """:func:`run_one`'s record with the learner it trained and its setup (to diagnose a
    run: ``scripts/diagnose_eval_run.py``)."""
    spec = config.maps[map_index]
    base, planned = split_method(method)
    family = method_family(method)
    planning = config.learner.planning if planned else 0  # plain rows are one-step
    user_reward = config.user_reward
    if base == "deep_unbounded":
        user_reward = user_reward.model_copy(
            update={"bounded": False, "beta": config.peers.unbounded_beta}
        )
    if base == "ours_exact_h":  # the ablation: H from the map's exact option model
        user_reward = user_reward.model_copy(update={"horizon": "auto"})
    learner_config = config.learner.model_copy(update={"planning": planning, "kind": family})
    if family == "deep" and config.deep_pretrained is not None:
        # the guided runs' own start from a trained run (weights only)
        deep = learner_config.deep.model_copy(update={"checkpoint": config.deep_pretrained})
        learner_config = learner_config.model_copy(update={"deep": deep})
    run_config = RunConfig(
        seed=seed, map=spec.map, env=config.env, learner=learner_config, user_reward=user_reward
    )
    setup = build_setup(run_config)
    model, env, gamma = setup.model, setup.env, config.learner.gamma
    targets = resolve_targets(setup, spec)
    learner = make_learner(method, setup, config.peers, seed)
    feedback = learner.bias if isinstance(learner, GuidedLearner) else setup.bias
    autonomous = config.episodes - config.command_episodes
    n_episodes = config.command_episodes + (setup.budget(autonomous) if autonomous else 0)
    commanded = range(config.command_episodes)
    active = "none" if base == "q_learning" else user_name
    user = make_user(
        active,
        targets,
        commanded,
        config.user_params,
        _user_seed(seed, map_index, user_name, list(config.custom_users)),
        config.custom_users,
    )
    preferred_name = (
        targets["conflicting"]
        if user_name == "conflicting"
        else targets["preferred"]
        if user_name in PREFERENCE_USERS
        else None
    )
    preferred = None if preferred_name is None else model.state_index(preferred_name)
    wants_pref = user_name in PREFERENCE_USERS
    optimal = greedy_rollout(model, setup.optimal_q_task, model.start, gamma)

    value, criterion, looped, through = [], [], [], []
    samples: list[int] = []
    commands = 0
    for episode in range(n_episodes):
        if episode == config.command_episodes:
            end_training_session(learner)
        start = env.gmap.start if episode < config.command_episodes else None
        result = run_episode(env, learner, user, feedback, episode, start=start)
        commands += result.commands
        samples.append((samples[-1] if samples else 0) + len(result.actions))
        route = greedy_rollout(model, policy_table(learner), model.start, gamma)
        passes = preferred is not None and preferred in route.states
        value.append(route.task_value / optimal.task_value)
        looped.append(route.looped)
        through.append(passes)
        criterion.append(route.reached_goal and (passes or not wants_pref))

    table = policy_table(learner)
    kept, loops_anywhere = [], False
    for s in range(model.n_states):
        best = setup.optimal_q_task[s][model.mask[s]]
        if s == model.goal or best.size == 0 or best.max() <= 0:
            continue
        rollout = greedy_rollout(model, table, s, gamma)
        loops_anywhere |= rollout.looped
        kept.append(rollout.task_value / best.max())
    final = greedy_rollout(model, table, model.start, gamma)
    hit = [e for e in range(n_episodes) if all(criterion[e:])]
    after = slice(config.command_episodes, None)
    record = {
        "map": spec.label,
        "method": method,
        "user": user_name,
        "seed": seed,
        "family": family,
        "title": method_title(method),
        "episodes": n_episodes,
        "options": samples[-1],
        "targets": {k: targets[k] for k in ("preferred", "conflicting", "loop")},
        "success": final.reached_goal,
        "value": final.task_value / optimal.task_value,
        "value_min": float(min(kept)) if kept else float("nan"),
        "loops": loops_anywhere,
        "loop_rate": float(np.mean(looped)),
        "episodes_to_criterion": hit[0] + 1 if hit else None,
        "samples_to_criterion": samples[hit[0]] if hit else None,
        "adherence": float(np.mean(through[after]))
        if preferred is not None and through[after]
        else None,
        "commands": commands,
        "duration": final.duration / optimal.duration if final.reached_goal else None,
        "route": [model.state_names[s] for s in final.states],
        "guarantee": setup.bounds.guarantee(gamma).value_fraction,
        "horizon": final_horizon(learner, setup),
        "curve_value": value,
        "curve_criterion": [float(c) for c in criterion],
    }
    return record, learner, setup


Job = tuple[EvalConfig, int, str, str, int]
T = TypeVar("T")
RAY_EXTRA = "pip install -c constraints.txt -e '.[ray]'"


class MissingExtraError(ImportError):
    """An optional integration was asked for but its extra is not installed."""


def _import_ray() -> Any:
    try:
        import ray
    except ImportError:
        raise MissingExtraError(
            f"backend 'ray' needs the optional extra 'ray', not installed: {RAY_EXTRA}"
        ) from None
    return ray


def _call(job: tuple[Callable[..., Any], tuple[Any, ...]]) -> Any:
    return job[0](*job[1])


def run_parallel(
    fn: Callable[..., T],
    jobs: Sequence[tuple[Any, ...]],
    backend: Backend = "local",
    workers: int = 1,
    ray_address: str | None = None,
) -> list[T]:
    """``[fn(*job) for job in jobs]`` on the backend, results in job order (independent of
    the backend and of the number of workers): ``local`` is a process pool of ``workers``
    (in this process for one worker or one job); ``ray`` runs Ray tasks on a Ray started
    here (``workers`` CPUs, shut down again) or joined at ``ray_address``. ``fn`` must be
    importable (a module-level function) for both."""
    if backend == "ray":
        ray = _import_ray()
        started = not ray.is_initialized()
        if started:
            options: dict[str, Any] = {"include_dashboard": False}
            if not ray_address and not os.environ.get("RAY_ADDRESS"):
                options["num_cpus"] = workers  # only a Ray started here takes a CPU count
            ray.init(address=ray_address or None, **options)
        try:
            task = ray.remote(num_cpus=1)(fn)
            return list(ray.get([task.remote(*job) for job in jobs]))
        finally:
            if started:
                ray.shutdown()
    if workers <= 1 or len(jobs) <= 1:
        return [fn(*job) for job in jobs]
    with ProcessPoolExecutor(max_workers=workers) as pool:
        chunk = max(1, len(jobs) // (4 * workers))
        return list(pool.map(_call, [(fn, tuple(job)) for job in jobs], chunksize=chunk))


def run_grid(
    config: EvalConfig, workers: int | None = None, backend: Backend | None = None
) -> list[dict[str, Any]]:
    """Every run of the grid, in job order (independent of the number of workers and of
    the backend; ``workers``/``backend`` override the config's)."""
    jobs: list[Job] = [
        (config, m, method, user, config.seed_offset + k)
        for m in range(len(config.maps))
        for method in config.grid_methods
        for user in config.user_labels
        for k in range(config.seeds)
    ]
    n = workers if workers is not None else config.workers
    return run_parallel(run_one, jobs, backend or config.backend, n, config.ray_address)


# --- statistics and report ---------------------------------------------------------------
def mean_ci(values: Sequence[float]) -> tuple[float, float]:
    """Mean and 95% confidence half-width (Student t); half-width nan for one value."""
    from scipy import stats

    data = np.asarray([v for v in values if v is not None and not math.isnan(v)], dtype=float)
    if data.size == 0:
        return float("nan"), float("nan")
    if data.size == 1:
        return float(data[0]), float("nan")
    half = stats.t.ppf(0.975, data.size - 1) * data.std(ddof=1) / math.sqrt(data.size)
    return float(data.mean()), float(half)


def _fmt(values: Sequence[Any], digits: int = 2, count: bool = False) -> str:
    present = [float(v) for v in values if v is not None]
    if not present:
        return "never" if count else "-"
    mean, half = mean_ci(present)
    text = f"{mean:.{digits}f}" if math.isnan(half) else f"{mean:.{digits}f} ± {half:.{digits}f}"
    if count and len(present) < len(values):
        text += f" ({len(present)}/{len(values)})"
    return text


def check_run_record(record: dict[str, Any]) -> None:
    """Raise ``ValueError`` naming what a run record lacks (``RUN_KEYS``, ``RUN_METRICS``)."""
    missing = [key for key in (*RUN_KEYS, *RUN_METRICS) if key not in record]
    if missing:
        name = "/".join(str(record.get(k, "?")) for k in ("map", "method", "user", "seed"))
        raise ValueError(f"run record {name} lacks {', '.join(missing)}")
    if record["family"] not in get_args(Family):
        raise ValueError(f"run record family must be tabular or deep, got {record['family']!r}")


def method_rows(results: Sequence[dict[str, Any]], map_label: str) -> list[tuple[str, str]]:
    """``(family, method)`` of a map's runs in order of first appearance: the config's
    tabular methods, then any deep methods whose records were added to the results."""
    rows: dict[tuple[str, str], None] = {}
    for r in results:
        if r["map"] == map_label:
            rows.setdefault((r.get("family", "tabular"), r["method"]), None)
    return list(rows)


def summarise(results: list[dict[str, Any]]) -> dict[tuple[str, str, str], dict[str, Any]]:
    groups: dict[tuple[str, str, str], list[dict[str, Any]]] = {}
    for r in results:
        groups.setdefault((r["map"], r["method"], r["user"]), []).append(r)
    return {
        key: {
            "n": len(runs),
            "success": mean_ci([float(r["success"]) for r in runs]),
            "value": mean_ci([r["value"] for r in runs]),
            "value_min": mean_ci([r["value_min"] for r in runs]),
            "loops": float(np.mean([r["loops"] for r in runs])),
            "episodes_to_criterion": [r["episodes_to_criterion"] for r in runs],
            "samples_to_criterion": [r["samples_to_criterion"] for r in runs],
            "adherence": [r["adherence"] for r in runs],
            "commands": [r["commands"] for r in runs],
            "duration": [r["duration"] for r in runs],
            "runs": runs,
        }
        for key, runs in groups.items()
    }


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
            _plot_curves(summary, spec.label, user, config, out / name)
            lines.append(f"![{user}]({name})")
    path = out / "report.md"
    write_text(path, "\n".join(lines) + "\n")
    return path


def _band(curves: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    from scipy import stats

    mean = curves.mean(axis=0)
    n = curves.shape[0]
    if n < 2:
        return mean, np.zeros_like(mean)
    return mean, stats.t.ppf(0.975, n - 1) * curves.std(axis=0, ddof=1) / math.sqrt(n)


def _plot_curves(
    summary: dict[tuple[str, str, str], dict[str, Any]],
    map_label: str,
    user: str,
    config: EvalConfig,
    path: Path,
) -> None:
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    figure, axes = plt.subplots(1, 2, figsize=(12, 4.2))
    for method in config.grid_methods:  # per-episode curves: the grid's methods
        runs = summary[(map_label, method, user)]["runs"]
        for ax, key in zip(axes, ("curve_value", "curve_criterion"), strict=True):
            mean, half = _band(np.array([r[key] for r in runs], dtype=float))
            episodes = np.arange(1, mean.size + 1)  # deep runs: fewer autonomous episodes
            (line,) = ax.plot(episodes, mean, label=method, linewidth=1.4)
            ax.fill_between(
                episodes,
                np.clip(mean - half, 0, 1),
                np.clip(mean + half, 0, 1),
                color=line.get_color(),
                alpha=0.18,
            )
    guarantee = summary[(map_label, config.methods[0], user)]["runs"][0]["guarantee"]
    axes[0].axhline(guarantee, color="k", linestyle=":", linewidth=1, label="guarantee (ours)")
    for ax, title in zip(axes, ("task value kept, greedy route", "criterion met"), strict=True):
        if config.command_episodes:
            ax.axvline(config.command_episodes, color="0.5", linestyle="--", linewidth=1)
        ax.set_xlabel("episode")
        ax.set_title(f"{title} (user: {user}, map {map_label})", fontsize=9)
        ax.set_ylim(-0.05, 1.05)
    axes[0].legend(fontsize=7, loc="lower right")
    save_figure(figure, path)
    plt.close(figure)


def run_evaluation(config: EvalConfig, out: Path, command: str | None = None) -> Path:
    """Run the grid and write the report; returns the path of ``report.md``."""
    out = Path(out)
    command = command if command is not None else " ".join(sys.argv)
    started = time.perf_counter()
    results = run_grid(config)
    wall = time.perf_counter() - started
    write_json(out / "config.json", {"config": config.model_dump(mode="json"), "command": command})
    write_json(out / "results.json", {"wall_s": wall, "runs": results})
    return write_report(config, results, out, wall, command)
