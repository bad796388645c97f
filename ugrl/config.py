"""Validated run configuration (YAML -> pydantic models).

Keys mirror constructor arguments (``env`` -> :class:`envs.navigation.ViaPointNavEnv`,
``learner`` -> :class:`algos.tabular.SMDPQLearner` or, with ``learner.kind: deep``, the deep
options agent :class:`algos.deep.guided_agent.DeepLearner`, ``user_reward`` -> the bounds), plus
one section per experiment. Unknown keys and bad values are errors that name the key.
"""

from __future__ import annotations

from collections.abc import Sequence
from pathlib import Path
from typing import Annotated, Any, Literal, TypeVar

import yaml
from pydantic import BaseModel, ConfigDict, Field, ValidationError, model_validator

from algos.bounds import UserRewardBounds
from envs.files import UnreadableFileError, read_regular
from envs.maps import GridMap, bundled_map, generate_map, load_map
from envs.plugin_users import load_plugin_user
from envs.rule_users import RULE_KINDS, AvoidZone, KeepClear, PreferPrimitive, Rule, RuleUser
from envs.smdp import OptionModel
from envs.smdp_values import resolve_horizon
from envs.users import User
from ugrl.package_data import CONFIG_DIR as CONFIG_DIR  # re-exported: its old home
from ugrl.package_data import data_file


class ConfigError(ValueError):
    """A configuration file that cannot be read or does not validate."""


MAX_CONFIG_BYTES = 16 << 20
"""The largest config file read (a bundled one is under 4 KB)."""


class Section(BaseModel):
    model_config = ConfigDict(extra="forbid", frozen=True)


Seed = Annotated[
    int, Field(ge=0, le=2**32 - 1, strict=True, description="random seed, 0 to 2**32 - 1")
]
"""A seed as numpy and gymnasium take it: a negative one is an error at load, not a traceback,
and so is ``true`` or ``"3"`` (strict: YAML's booleans are not seeds)."""


class GeneratedMapConfig(Section):
    size: int = Field(ge=10, le=4000, description="cells a side")
    seed: Seed = 0


class MapConfig(Section):
    """Exactly one of: a bundled map ``name``, a map file ``path``, or ``generate``."""

    name: str | None = None
    path: Path | None = None
    generate: GeneratedMapConfig | None = None

    @model_validator(mode="after")
    def _one_source(self) -> MapConfig:
        given = [k for k in ("name", "path", "generate") if getattr(self, k) is not None]
        if len(given) != 1:
            raise ValueError(f"give exactly one of name, path, generate (got {given or 'none'})")
        return self


def map_from_config(config: MapConfig) -> GridMap:
    """The map a ``map:`` section names: generated, read from a file (the working folder's, else
    the installed package's: :func:`ugrl.package_data.data_file`), or bundled."""
    if config.generate is not None:
        return generate_map(config.generate.size, seed=config.generate.seed)
    if config.path is not None:
        return load_map(data_file(config.path))
    assert config.name is not None
    return bundled_map(config.name)


class EnvConfig(Section):
    clearance: float = Field(1.0, ge=0, description="cells kept free around the robot")
    option_range: float = Field(30.0, gt=0, description="longest option path, in cells")
    speed: float = Field(1.0, gt=0, description="cells per time unit")
    goal_reward: float = Field(1.0, gt=0)
    max_options: int = Field(40, ge=1, description="options per episode before truncation")
    random_start: bool = Field(
        False, description="exploring starts: training episodes begin at a random via point"
    )
    slow_speed: float = Field(
        0.5, gt=0, le=1, description="speed on '~' slow floor, a fraction of speed (the world)"
    )
    door_shut_p: float = Field(
        0.5, ge=0, le=1, description="probability that a '+' door is shut for an episode"
    )
    door_sight: float = Field(
        3.0, ge=0, description="cells from a door within which the robot sees whether it is shut"
    )
    plan: Literal["floor", "true_expected"] = Field(
        "floor",
        description="what the option model is built from: the floor plan (doors open, full "
        "speed) or the world's true expected durations (envs.world, docs/maps.md)",
    )

    def world_kwargs(self) -> dict[str, Any]:
        """The world's settings as the envs' keyword arguments."""
        return {
            "slow_speed": self.slow_speed,
            "door_shut_p": self.door_shut_p,
            "door_sight": self.door_sight,
            "plan": self.plan,
        }


LEARNER_KINDS = ("tabular", "deep")


class DeepLearnerConfig(Section):
    """The deep options agent of a guided run (``learner.kind: deep``), trained online on the
    run's own map. ``agent`` takes the keys of ``ugrl.deep.run_config.AgentConfig`` and ``env``
    those of ``ugrl.deep.run_config.DeepEnvConfig`` beyond the run's ``env`` section (``max_via``,
    ``grid_size``, ``option_graph``); both are checked after the config is read
    (:func:`ugrl.config_checks.check_config`: that schema imports torch)."""

    agent: dict[str, Any] = Field(
        default_factory=lambda: {
            "learning_rate": 2e-3,
            "buffer_size": 20_000,
            "learning_starts": 100,
            "batch_size": 32,
            "train_freq": 1,
            "target_update_interval": 50,
            "features_dim": 32,
            # the critics as the generalising agent's (docs/deep.md): Q = Q_prior * exp(head),
            # Q_prior by value iteration over the observed option graph; a command's clamped
            # reward moves Q_C by a few per cent of V, above the residual error of these critics
            "value_iteration": True,
            "graph_rounds": 0,
            "grid_encoder": False,
        },
        description="SMDPDQN settings (gamma comes from learner.gamma)",
    )
    env: dict[str, Any] = Field(
        default_factory=lambda: {"max_via": 12, "grid_size": 16, "option_graph": True},
        description="the deep observation: max_via, grid_size, option_graph, max_edges, "
        "zone_channel, world_channels",
    )
    epsilon: float = Field(0.3, ge=0, le=1, description="exploration while guided")
    composite: Literal["plan", "critic"] = Field(
        "plan",
        description="what the guided deep learner acts on: 'plan', the composite optimum "
        "of its task critic and clamped user reward (algos.composite_plan; deterministic "
        "options), or 'critic', its composite critic Q_C (the ablation)",
    )
    silence: Literal["all", "executed", "accepted"] = Field(
        "all",
        description="what the reward net learns where the user watched and said nothing "
        "(replayed states no command touched): 'all', r_U = 0 on every applicable option "
        "(the tabular bias there); 'executed', r_U = 0 on the executed option only, the one "
        "a silent user accepted, the others left to what the commands generalise to; "
        "'accepted', r_U >= 0 on it, one-sided (docs/deep.md)",
    )
    command_targets: Literal["row", "commanded"] = Field(
        "row",
        description="which options of a commanded state the reward net is fitted on: "
        "'row', every applicable one, to the tabular bias row (-(n-1)/n on a discouraged "
        "option, +1/n on each other); 'commanded', only the options a command named, so a "
        "discourage does not say the other options are good (docs/deep.md)",
    )
    episode_scale: float = Field(
        0.3,
        gt=0,
        le=1,
        description="fraction of an experiment's autonomous episodes (training, practice, "
        "after the commands) the deep agent runs: each of its updates costs about a "
        "thousand table updates; commanded episodes are never scaled",
    )
    checkpoint: Path | None = Field(
        None, description="a trained run's checkpoint folder to start from (ugrl train)"
    )


class LearnerConfig(Section):
    """``kind`` picks the learner; ``gamma`` is both kinds' discount, ``alpha`` and
    ``epsilon`` the tabular learner's, ``deep`` the deep agent's settings."""

    kind: Literal["tabular", "deep"] = Field("tabular", description="tabular | deep")
    gamma: float = Field(0.99, gt=0, lt=1, description="discount per time unit")
    alpha: float = Field(0.5, gt=0, le=1)
    epsilon: float = Field(0.2, ge=0, le=1)
    planning: int = Field(
        0,
        ge=0,
        description="tabular: planned backups per executed option (prioritised sweeping over "
        "the option model learned from transitions); 0: the paper's one-step learner",
    )
    deep: DeepLearnerConfig = Field(default_factory=DeepLearnerConfig)


class UserRewardConfig(Section):
    beta: float = Field(1.0, ge=0, description="scale of the bias")
    lam: float = Field(0.5, ge=0, lt=1)
    kappa: float = Field(0.6, gt=0, le=1)
    horizon: int | float | Literal["auto", "learned", "states"] = Field(
        "auto",
        description="H; 'auto': H_w of the option model of every map the agent acts on (the "
        "value-weighted number of decisions, theory.md 4a); a number below H_w is an error; "
        "'learned' (tabular): estimated from the learner's own experience, n_states - 1 until "
        "every option was tried, then H_w of the learned model; 'states': n_states - 1 always",
    )
    bounded: bool = Field(True, description="false removes the clamp (the unbounded peer)")

    @model_validator(mode="after")
    def _ordered(self) -> UserRewardConfig:
        if not self.lam < self.kappa:
            raise ValueError(f"need lam < kappa, got lam={self.lam}, kappa={self.kappa}")
        if not isinstance(self.horizon, str) and not 1 <= self.horizon < float("inf"):
            raise ValueError(f"horizon must be >= 1 or 'auto', got {self.horizon}")
        return self

    def bounds(self, horizon: float) -> UserRewardBounds:
        """The bounds for a resolved ``H`` (see :func:`resolve_horizon`)."""
        return UserRewardBounds(self.lam, self.kappa, horizon)

    @property
    def estimated(self) -> bool:
        """``H`` comes from the learner's experience (``learned``/``states``), not the map."""
        return self.horizon in ("learned", "states")

    def resolve_horizon(self, models: Sequence[OptionModel], gamma: float) -> float:
        """``H`` for an agent acting on ``models``: ``auto`` = their largest ``H_w``; a fixed
        horizon below it raises :class:`~envs.smdp_values.HorizonError` naming both.
        An estimated horizon is the tabular learner's (:mod:`algos.learned_horizon`)."""
        if self.estimated:
            raise ValueError(
                f"user_reward.horizon: {self.horizon!r} is estimated by the tabular learner "
                "from its own experience; use 'auto' or a number for this learner"
            )
        return resolve_horizon(self.horizon, models, gamma)


class RuleUserConfig(Section):
    """A rule user (:class:`envs.rule_users.RuleUser`, ``docs/guidance.md``): ``kind`` names
    the rule; ``margin`` is keep_clear's, ``dislike`` and ``min_length`` prefer_primitive's."""

    kind: Literal["keep_clear", "prefer_primitive", "avoid_zone"]
    margin: float = Field(3.0, gt=0, description="keep_clear: cells kept from every wall")
    dislike: Literal["line", "harmonic"] = Field(
        "line", description="prefer_primitive: the primitive the user dislikes"
    )
    min_length: float = Field(
        0.0, ge=0, description="prefer_primitive: only paths longer than this, in cells"
    )
    alternative: Literal["none", "subgoal", "joystick"] = Field(
        "none", description="what it says instead: discourage only, a subgoal, or a push"
    )
    patience: int | None = Field(None, ge=0, description="most commands an episode (none: any)")
    error: float = Field(0.0, ge=0, le=1, description="probability of a wrong command")

    @model_validator(mode="after")
    def _own_keys(self) -> RuleUserConfig:
        # a saved config (a run folder's, a checkpoint's) holds every key at its default
        own = {"keep_clear": {"margin"}, "prefer_primitive": {"dislike", "min_length"}}
        foreign = {"margin", "dislike", "min_length"} - own.get(self.kind, set())
        fields = type(self).model_fields
        given = sorted(k for k in foreign if getattr(self, k) != fields[k].default)
        if given:
            raise ValueError(f"user.kind={self.kind} takes no {', '.join(given)}")
        return self

    def rule(self) -> Rule:
        if self.kind == "keep_clear":
            return KeepClear(self.margin)
        if self.kind == "prefer_primitive":
            return PreferPrimitive(self.dislike, self.min_length)
        return AvoidZone()

    def build(self, seed: int) -> User:
        """A fresh user of this config, its slips drawn from ``seed``."""
        return RuleUser(self.rule(), self.alternative, self.patience, self.error, seed)


class PluginUserConfig(Section):
    """A user from the user's own code: class ``class`` of the Python file ``path`` (read
    relative to the working directory, as a map ``path``), built with ``args``
    (:func:`envs.plugin_users.load_plugin_user`). It is loaded when the config is read, so a
    missing file or class, a class without ``command`` or a constructor that raises is an
    error before any run starts; each run then builds a fresh one."""

    model_config = ConfigDict(
        extra="forbid", frozen=True, populate_by_name=True, serialize_by_alias=True
    )

    kind: Literal["plugin"]
    path: Path
    class_name: str = Field(alias="class", description="the class in path")
    args: dict[str, Any] = Field(default_factory=dict, description="keyword arguments")

    @model_validator(mode="after")
    def _loads(self) -> PluginUserConfig:
        self.build(0)
        return self

    def build(self, seed: int) -> User:
        """A fresh instance of the plugin class (``seed`` is the plugin's own business: it
        may take one in ``args``)."""
        return load_plugin_user(self.path, self.class_name, self.args)


GuidedUserConfig = Annotated[RuleUserConfig | PluginUserConfig, Field(discriminator="kind")]
"""``user:`` in any config that takes a user: a rule user or a plugin (``docs/guidance.md``)."""
GUIDED_USER_KINDS: tuple[str, ...] = (*RULE_KINDS, "plugin")


class SubgoalExperiment(Section):
    """Paper Figure 3: learn, then one subgoal off the learned path."""

    train_episodes: int = Field(300, ge=1)
    subgoal: str
    after_episodes: int = Field(300, ge=1)


class LoopExperiment(Section):
    """Paper Figure 5: a commanded loop between two via points, then no commands."""

    train_episodes: int = Field(300, ge=0)
    loop: tuple[str, str]
    laps: int = Field(3, ge=1)
    commanded_episodes: int = Field(20, ge=1)
    after_episodes: int = Field(300, ge=1)
    unbounded_beta: float = Field(1.0, gt=0, description="beta of the clamp-removed comparison run")


TRANSFER_LEARNERS: tuple[str, ...] = (
    "tabular",
    "deep",
    "deep_unbounded",
    "deep_tamer",
    "deep_advise",
)
"""``ugrl transfer --learner``: our two kinds and the deep peers on the same sequence."""


class TransferExperiment(Section):
    """A user guides the robot through maps it never trained on, in order, then it runs with
    no user on others (``ugrl transfer``, ``docs/guidance.md``)."""

    maps: list[MapConfig] = Field(min_length=1, description="the guided maps, in order")
    episodes_per_map: int = Field(20, ge=1, description="guided episodes on each map")
    zero_shot_maps: list[MapConfig] = Field(
        default_factory=list, description="maps run with no user after the sequence"
    )
    zero_shot_family: list[MapConfig] = Field(
        default_factory=list,
        description="more maps run with no user after the sequence, of a family it never drew "
        "from (another generator, other styles): a second, differently made held-out set",
    )
    tabular_practice_episodes: int = Field(
        0,
        ge=0,
        description="episodes with no user that the tabular learner's fresh table runs on each "
        "map before the guided ones, to learn the task the deep agent's prior already knows "
        "(its Q_T sets the bounds, and the guarantee is stated for an exact Q_T)",
    )
    tabular_settle_episodes: int = Field(
        0,
        ge=0,
        description="episodes with no user, the commands kept, that the tabular learner runs "
        "on each map after the guided ones, before it is measured: its one-step Q_C settles "
        "on the reward it was given (the guarantee is for the composite optimum)",
    )


class AstroExperiment(Section):
    """Paper section 4.2 (the ``astro:`` section of a run config)."""

    practice_episodes: int = Field(
        100, ge=0, description="exploring episodes without a user before each repetition"
    )
    repetitions: int = Field(10, ge=1, description="guided repetitions of the task after run 1")
    too_close: list[tuple[str, str]] = Field(
        default_factory=lambda: [("start", "via-003")],
        description="(from, to) via-point pairs the user discourages (too close to the wall)",
    )
    straight_tolerance: float = Field(
        0.5, ge=0, description="path distance (cells) beyond which the user flattens a curve"
    )


class RetrievalExperiment(Section):
    """The ``retrieval:`` section of a run config (paper section 4.3)."""

    object_via: str = Field("via-005", description="via point near which the basket lies")
    train_episodes: int = Field(300, ge=1, description="tabular episodes on the task model")
    deep_episodes: int = Field(
        200, ge=1, description="deep agent's episodes on the task model (learner.kind: deep)"
    )
    deep_exploring_starts: bool = Field(
        True,
        description="the deep agent's task-model episodes start in a random non-goal task "
        "state (its gradient steps carry the goal-only reward back more slowly than the "
        "tabular learner's full backups; from every state a short route reaches the reward)",
    )
    physical_episodes: int = Field(
        1, ge=1, description="greedy episodes executed in PyBullet (the last one is reported)"
    )
    camera_size: int = Field(128, ge=32, le=512, description="head camera, square, pixels")
    basket_distance: tuple[float, float] = Field(
        (0.35, 0.7), description="basket distance from object_via, metres (random in range)"
    )
    distractors: int = Field(2, ge=0, le=6, description="non-basket coloured objects nearby")
    basket_size: tuple[float, float, float] = Field(
        (0.12, 0.12, 0.08),
        description="outer width, depth, height of the basket, metres (ugrl calibrate-basket)",
    )
    camera_depth: bool = Field(
        True, description="the head camera gives depth (else range from the basket's size)"
    )
    camera_white_balance: tuple[float, float, float] = Field(
        (1.0, 1.0, 1.0),
        description="R, G, B gains that correct the camera's white balance before detection "
        "(ugrl calibrate-basket; the rendered camera needs none)",
    )
    max_options: int = Field(40, ge=4)
    physical_alpha: float = Field(
        0.2,
        gt=0,
        le=1,
        description="learning rate on physical outcomes: one failed pickup lowers, not erases, "
        "what the task model taught (alpha=1 there made the greedy policy wander)",
    )
    sample_outcomes: bool = Field(
        False,
        description="the task model samples search and pickup failures (calibrated, "
        "docs/retrieval.md) while the learner trains; false: the nominal (successful) outcome",
    )
    success_seeds: int = Field(20, ge=1, description="seeds of scripts/retrieval_success.py")
    strip_frames: int = Field(6, ge=1, le=12, description="camera frames in strip.png")

    @model_validator(mode="after")
    def _ordered(self) -> RetrievalExperiment:
        lo, hi = self.basket_distance
        if not 0.2 <= lo <= hi:
            raise ValueError(
                f"basket_distance must be 0.2 <= low <= high, got {self.basket_distance}"
            )
        if not all(0.03 <= v <= 0.5 for v in self.basket_size):
            raise ValueError(f"basket_size must be 0.03-0.5 m a side, got {self.basket_size}")
        return self


class RunConfig(Section):
    seed: Seed = 0
    map: MapConfig = MapConfig(name="default")
    env: EnvConfig = EnvConfig()
    learner: LearnerConfig = LearnerConfig()
    user_reward: UserRewardConfig = UserRewardConfig()
    subgoal: SubgoalExperiment | None = None
    loop: LoopExperiment | None = None
    astro: AstroExperiment | None = None
    retrieval: RetrievalExperiment | None = None
    transfer: TransferExperiment | None = None
    user: GuidedUserConfig | None = Field(
        None,
        description="the user of the guided repetitions (astro: instead of the paper's "
        "too-close and straight-line feedback; transfer: the user of every guided map)",
    )


ConfigT = TypeVar("ConfigT", bound=BaseModel)


def load_yaml_model(path: str | Path, schema: type[ConfigT]) -> ConfigT:
    """Read a YAML file and validate it against ``schema``; errors name the file and every
    offending key, so one loader serves every kind of config."""
    try:
        text = read_regular(path, MAX_CONFIG_BYTES, "config").decode("utf-8")
    except UnreadableFileError as err:
        raise ConfigError(str(err)) from None
    except UnicodeDecodeError as err:
        raise ConfigError(f"{path}: not UTF-8 text (byte {err.start})") from None
    try:
        data = yaml.safe_load(text)
    except (yaml.YAMLError, RecursionError) as err:
        raise ConfigError(f"{path}: not valid YAML: {err}") from None
    if data is None:  # an empty file is a mistake, not "every default"
        raise ConfigError(f"{path}: the config is empty (write {{}} to take every default)")
    if not isinstance(data, dict):
        raise ConfigError(f"{path}: the top level must be a mapping of sections")
    try:
        return schema.model_validate(data)
    except ValidationError as err:
        problems = "; ".join(
            f"{'.'.join(str(p) for p in e['loc']) or '(top)'}: {e['msg']}" for e in err.errors()
        )
        raise ConfigError(f"{path}: invalid config: {problems}") from None


def read_config(path: str | Path) -> RunConfig:
    """Read a run config (``configs/paper.yaml`` and the like) and validate its schema. What
    the schema cannot say (the deep agent's sections, the map's via points) is checked in one
    step after it, :func:`ugrl.config_checks.check_config`; ``ugrl.config_checks.load_config``
    is the two together, what the commands read."""
    return load_yaml_model(path, RunConfig)


def with_learner(config: RunConfig, kind: str) -> RunConfig:
    """``config`` with ``learner.kind`` set to ``kind``."""
    if kind not in LEARNER_KINDS:
        raise ConfigError(f"unknown learner {kind!r}; known: {', '.join(LEARNER_KINDS)}")
    try:
        learner = LearnerConfig.model_validate({**config.learner.model_dump(), "kind": kind})
    except ValidationError as err:
        raise ConfigError(f"learner: {err}") from None
    return config.model_copy(update={"learner": learner})
