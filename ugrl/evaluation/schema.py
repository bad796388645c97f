"""The evaluation grid's config: its methods, users, maps and the peers' parameters."""

from __future__ import annotations

from pathlib import Path
from typing import Literal, get_args

import yaml
from pydantic import Field, ValidationError, model_validator

from algos.peers.tamer import Technique
from ugrl.config import (
    ConfigError,
    EnvConfig,
    GuidedUserConfig,
    LearnerConfig,
    MapConfig,
    Section,
    UserRewardConfig,
)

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
    "deep_hg_dagger",
    "deep_iwr",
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
    "deep_hg_dagger": "deep HG-DAgger, imitating interventions (Kelly 2019)",
    "deep_iwr": "deep intervention weighted regression (Mandlekar 2020)",
}
DEEP_METHODS: tuple[str, ...] = (
    "deep_ours",
    "deep_unbounded",
    "deep_tamer",
    "deep_advise",
    "deep_coach",
    "deep_hg_dagger",
    "deep_iwr",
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
    deep_imitation_temperature: float = Field(
        0.02, gt=0, description="deep HG-DAgger and IWR: T of the critic's prior exp(Q_T / T)"
    )
    deep_imitation_learning_rate: float = Field(
        1e-2, gt=0, description="deep HG-DAgger and IWR: Adam on g"
    )
    deep_imitation_gradient_steps: int = Field(
        8, ge=1, description="deep HG-DAgger and IWR: steps on the data after it changes"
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
