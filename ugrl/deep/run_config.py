"""The deep run's YAML schema (``ugrl train``, ``ugrl evaluate-deep``) and its map lists."""

from __future__ import annotations

import functools
import re
from pathlib import Path
from typing import Annotated, Any, Literal

from pydantic import Field, model_validator

from envs.maps import GENERATOR_MIN_SIZE, GridMap, generate_map
from ugrl.config import (
    EnvConfig,
    MapConfig,
    PluginUserConfig,
    RuleUserConfig,
    Section,
    Seed,
    UserRewardConfig,
    load_yaml_model,
    map_from_config,
)


class DeepEnvConfig(EnvConfig):
    max_via: int = Field(16, ge=2, description="via-point slots of the padded option space")
    grid_size: int = Field(32, ge=8, le=256, description="side of the map tensor")
    option_graph: bool | Literal["sparse"] = Field(
        False,
        description="observe the whole option graph: true, dense (obs['graph'], max_via x "
        "4 max_via); sparse, the options as an edge list (obs['edges'], env.max_edges rows: "
        "maps with hundreds of via points); the encoder then passes messages over it "
        "(agent.graph_rounds) and value iteration plans on it",
    )
    max_edges: int | None = Field(
        None,
        ge=1,
        description="rows of obs['edges'] (option_graph: sparse): the most options of a map; "
        "default min(2 max_via (max_via - 1), 64 max_via) (envs.deep_nav.default_max_edges)",
    )
    zone_channel: bool | None = Field(
        None,
        description="observe the maps' zone as a grid channel (envs.deep_nav.ZONE_CHANNEL); "
        "default: when some map of the env has a zone (maps without one keep the old layout)",
    )
    world_channels: bool | None = Field(
        None,
        description="observe slow floor, doors and the doors seen shut as grid channels "
        "(envs.deep_nav.WORLD_CHANNELS); default: when some map of the env has slow floor "
        "or doors (maps without them keep the old layout)",
    )
    option_paths: bool = Field(
        False,
        description="observe the planned path of every option of the robot (obs['paths']: "
        "length, clearance, turning, zone; envs.path_features), which the user-reward network "
        "reads to learn a rule over paths",
    )


class GeneratedMapsConfig(Section):
    """``count`` generated maps: map ``i`` has seed ``first_seed + i`` and a side spread evenly
    over ``size_range`` (``round(lo + (hi - lo) * i / (count - 1))``)."""

    count: int = Field(20, ge=1, le=1000)
    size_range: tuple[int, int] = Field((24, 32), description="[smallest, largest] side")
    first_seed: int = Field(100, ge=0)

    @model_validator(mode="after")
    def _sizes(self) -> GeneratedMapsConfig:
        lo, hi = self.size_range
        if not max(GENERATOR_MIN_SIZE, 10) <= lo <= hi:
            raise ValueError(f"size_range needs 10 <= smallest <= largest, got {[lo, hi]}")
        return self

    def maps(self) -> list[GridMap]:
        lo, hi = self.size_range
        n = self.count
        sides = [lo if n == 1 else round(lo + (hi - lo) * i / (n - 1)) for i in range(n)]
        return [generate_map(side, seed=self.first_seed + i) for i, side in enumerate(sides)]


class StyledMapsConfig(Section):
    """``count`` maps of each style of ``styles`` (``envs.map_styles``): map ``i`` of a style
    has seed ``first_seed + i`` and rows and columns drawn from that seed in ``size_range``."""

    styles: list[str] = Field(min_length=1, description="style names (envs.map_styles.STYLES)")
    count: int = Field(4, ge=1, le=1000, description="maps per style")
    size_range: tuple[int, int] = Field((20, 48), description="[smallest, largest] side")
    first_seed: int = Field(0, ge=0)
    doors: int = Field(
        0, ge=0, le=4, description="doors per map (envs.map_styles.furnish; 0 and rugs 0: none)"
    )
    rugs: int = Field(0, ge=0, le=8, description="slow-floor rugs per map (furnish)")
    route_rug: float = Field(
        0.0,
        ge=0,
        le=1,
        description="slow floor along this fraction of the plan's best route "
        "(envs.map_styles.slow_route: maps built so that the floor plan is wrong)",
    )

    @model_validator(mode="after")
    def _known(self) -> StyledMapsConfig:
        from envs.map_styles import STYLES

        unknown = [s for s in self.styles if s not in STYLES]
        if unknown:
            raise ValueError(f"unknown map style(s) {unknown}; known: {', '.join(STYLES)}")
        lo, hi = self.size_range
        if not 20 <= lo <= hi <= 48:
            raise ValueError(f"size_range needs 20 <= smallest <= largest <= 48, got {[lo, hi]}")
        return self

    def maps(self, max_via: int) -> list[GridMap]:
        plain = [
            gmap
            for style in self.styles
            for gmap in _styled_maps(style, self.count, self.size_range, self.first_seed, max_via)
        ]
        if not (self.doors or self.rugs or self.route_rug):
            return plain
        from envs.map_styles import furnish, slow_route

        # each map furnished from its own seed (the name's -s<seed>), so the same map of a
        # style gets the same world in every list that names it
        seeds = [self.first_seed + k for _ in self.styles for k in range(self.count)]
        return [
            slow_route(furnish(gmap, seed, doors=self.doors, rugs=self.rugs), self.route_rug)
            for gmap, seed in zip(plain, seeds, strict=True)
        ]


@functools.lru_cache(maxsize=256)
def _styled_maps(
    style: str, count: int, size_range: tuple[int, int], first_seed: int, max_via: int
) -> tuple[GridMap, ...]:
    """One style's maps, made once per process: leave-one-style-out and the held-out lists
    ask for the same maps again and again (maps are immutable)."""
    from envs.map_styles import styled_maps

    return tuple(styled_maps([style], count, size_range, first_seed, max_via))


class BuildingMapsConfig(Section):
    """``count`` building floors of each style of ``styles`` (``envs.buildings``): floor ``i``
    of a style has seed ``first_seed + i``, and rows, columns and via points drawn from that
    seed within ``size_range`` and ``via_range``."""

    styles: list[str] = Field(min_length=1, description="envs.buildings.BUILDING_STYLES")
    count: int = Field(2, ge=1, le=100, description="floors per style")
    size_range: tuple[int, int] = Field((150, 300), description="[smallest, largest] side")
    via_range: tuple[int, int] = Field((50, 64), description="[fewest, most] via points")
    first_seed: int = Field(0, ge=0)

    @model_validator(mode="after")
    def _known(self) -> BuildingMapsConfig:
        from envs.buildings import BUILDING_STYLES, MAX_SIDE, MAX_VIA, MIN_SIDE, MIN_VIA

        unknown = [s for s in self.styles if s not in BUILDING_STYLES]
        if unknown:
            raise ValueError(f"unknown building style(s) {unknown}; known: {BUILDING_STYLES}")
        (lo, hi), (vlo, vhi) = self.size_range, self.via_range
        if not MIN_SIDE <= lo <= hi <= MAX_SIDE:
            raise ValueError(f"size_range needs {MIN_SIDE} <= smallest <= largest <= {MAX_SIDE}")
        if not MIN_VIA <= vlo <= vhi <= MAX_VIA:
            raise ValueError(f"via_range needs {MIN_VIA} <= fewest <= most <= {MAX_VIA}")
        return self

    def maps(self) -> list[GridMap]:
        from envs.buildings import building_maps

        return building_maps(
            self.styles, self.count, self.size_range, self.via_range, self.first_seed
        )


class DeepMapsConfig(Section):
    train: list[MapConfig] = Field(default_factory=list, description="maps the agent trains on")
    train_generated: GeneratedMapsConfig | None = Field(
        None, description="more training maps, generated (after those of train)"
    )
    train_styled: StyledMapsConfig | None = Field(
        None, description="more training maps, of the named styles (after train_generated)"
    )
    train_building: BuildingMapsConfig | None = Field(
        None, description="more training maps, building floors (after train_styled)"
    )
    held_out: list[MapConfig] = Field(default_factory=list, description="maps for evaluation only")
    held_out_generated: GeneratedMapsConfig | None = Field(
        None, description="more held-out maps, generated (after those of held_out)"
    )
    held_out_styled: StyledMapsConfig | None = Field(
        None, description="more held-out maps, of the named styles (after held_out_generated)"
    )
    held_out_building: BuildingMapsConfig | None = Field(
        None, description="more held-out maps, building floors (after held_out_styled)"
    )

    @model_validator(mode="after")
    def _some_training_map(self) -> DeepMapsConfig:
        sources = (self.train_generated, self.train_styled, self.train_building)
        if not self.train and all(source is None for source in sources):
            raise ValueError("maps needs train or train_generated (at least one training map)")
        return self


class AgentConfig(Section):
    """Keys of :class:`algos.deep.smdp_dqn.SMDPDQN` (and of its policy)."""

    gamma: float = Field(0.99, gt=0, lt=1, description="discount per time unit")
    learning_rate: float = Field(5e-4, gt=0)
    buffer_size: int = Field(100_000, ge=100)
    learning_starts: int = Field(1000, ge=0)
    batch_size: int = Field(64, ge=1)
    train_freq: int = Field(4, ge=1)
    gradient_steps: int = Field(1, ge=1)
    target_update_interval: int = Field(500, ge=1)
    exploration_fraction: float = Field(0.3, gt=0, le=1)
    exploration_final_eps: float = Field(0.05, ge=0, le=1)
    net_arch: list[int] = Field(default_factory=lambda: [64], description="per-slot head")
    features_dim: int = Field(64, ge=1, description="per-slot embedding")
    graph_rounds: int = Field(
        4, ge=0, description="message-passing rounds over the option graph (env.option_graph)"
    )
    grid_encoder: bool = Field(
        True, description="read the map tensor with a CNN (false: the option graph only)"
    )
    value_iteration: bool = Field(
        False,
        description="both critics = value iteration over the observed option graph + a learned "
        "residual (needs env.option_graph; docs/deep.md)",
    )
    value_rounds: int | None = Field(
        None, ge=1, description="cap on value-iteration rounds (default: to the fixed point)"
    )
    reward_learning_rate: float = Field(1e-3, gt=0)
    reward_gradient_steps: int = Field(4, ge=0)
    edge_gradient_steps: int = Field(
        8,
        ge=1,
        description="edge-model regression steps per critic step (a world observed with "
        "agent.value_iteration: algos.deep.policies.EdgeModel)",
    )


class UserConfig(Section):
    """A simulated user in the training loop (``none``: autonomous); a rule user or a plugin
    is a :data:`ugrl.config.GuidedUserConfig` instead (``DeepRunConfig.user``)."""

    kind: Literal["none", "preference", "random"] = "none"
    subgoal: str | None = Field(None, description="preference: the via point commanded")
    episodes: list[int] = Field(default_factory=list, description="preference: when")
    probability: float = Field(0.1, ge=0, le=1, description="random: command probability")

    @model_validator(mode="after")
    def _complete(self) -> UserConfig:
        if self.kind == "preference" and self.subgoal is None:
            raise ValueError("user.kind=preference needs user.subgoal")
        return self


class TrainConfig(Section):
    total_timesteps: int = Field(20_000, ge=1, description="options executed in total")
    checkpoint_every: int = Field(5_000, ge=1)
    log_interval: int = Field(10, ge=1, description="episodes between stdout/TensorBoard dumps")
    progress_bar: bool = False
    progress_lines: bool = Field(
        True, description="one stdout line per greedy evaluation (every evaluate.eval_every)"
    )
    n_envs: int = Field(
        1, ge=1, le=64, description="envs stepped together (SB3 DummyVecEnv); samples per step"
    )
    torch_threads: int = Field(
        1, ge=1, description="torch intra-op threads: 1 is fastest for these small networks"
    )
    device: Literal["cpu", "cuda", "auto"] = Field(
        "cpu", description="where the networks run (auto: cuda when torch sees a GPU)"
    )
    out: Path = Path("runs")
    run_name: str | None = Field(
        None, description="run folder train.out/NAME/seed<seed>; default: the config file's stem"
    )


class EvaluateConfig(Section):
    seeds: list[Seed] = Field(default_factory=lambda: [0], min_length=1)
    eval_every: int = Field(
        1_000, ge=1, description="env samples between evaluations (and TensorBoard eval/ logs)"
    )
    success_threshold: float = Field(0.95, gt=0, le=1)
    tabular_alpha: float = Field(1.0, gt=0, le=1)
    tabular_epsilon: float = Field(0.3, ge=0, le=1)
    command_fit_steps: int = Field(
        200, ge=1, description="one command, another map: reward-net steps on the command"
    )
    adapt_budget: int = Field(
        1_000, ge=1, description="samples per held-out map: deep fine-tuning, tabular from scratch"
    )
    adapt_every: int = Field(50, ge=1, description="samples between evaluations when adapting")
    leave_one_style_out: bool = Field(
        False,
        description="also train once per style of maps.train_styled without that style and "
        "evaluate zero-shot on the held-out maps of that style",
    )
    backend: Literal["local", "ray"] = Field("local", description="where seeds run in parallel")
    workers: int = Field(1, ge=1, description="seeds run at once (local processes or Ray CPUs)")


class DeepRunConfig(Section):
    seed: Seed = 0
    maps: DeepMapsConfig
    env: DeepEnvConfig = DeepEnvConfig()
    agent: AgentConfig = AgentConfig()
    user_reward: UserRewardConfig = UserRewardConfig()
    user: Annotated[UserConfig | RuleUserConfig | PluginUserConfig, Field(discriminator="kind")] = (
        UserConfig()
    )
    train: TrainConfig = TrainConfig()
    evaluate: EvaluateConfig = EvaluateConfig()

    @model_validator(mode="after")
    def _graph_for_value_iteration(self) -> DeepRunConfig:
        if self.agent.value_iteration and not self.env.option_graph:
            raise ValueError("agent.value_iteration needs env.option_graph: true or sparse")
        return self


def load_deep_config(path: str | Path) -> DeepRunConfig:
    """Read and validate a deep-run YAML; errors name the file and every offending key."""
    return load_yaml_model(path, DeepRunConfig)


def with_overrides(config: DeepRunConfig, overrides: dict[str, dict[str, Any]]) -> DeepRunConfig:
    """``config`` with some keys of some sections replaced, validated again."""
    data = config.model_dump()
    for section, values in overrides.items():
        data[section] = {**data[section], **values}
    return DeepRunConfig.model_validate(data)


def train_maps_of(config: DeepRunConfig) -> list[GridMap]:
    """``maps.train``, then the ``train_generated``, ``train_styled`` and ``train_building``
    maps."""
    maps = [map_from_config(m) for m in config.maps.train]
    if config.maps.train_generated is not None:
        maps += config.maps.train_generated.maps()
    if config.maps.train_styled is not None:
        maps += config.maps.train_styled.maps(config.env.max_via)
    if config.maps.train_building is not None:
        maps += config.maps.train_building.maps()
    return maps


def style_of(gmap: GridMap) -> str:
    """The style a map was made in: the style generator's name prefix (``envs.map_styles``),
    ``rooms`` for :func:`envs.maps.generate_map`, else ``listed`` (a file or bundled map)."""
    from envs.map_styles import STYLES

    made = re.fullmatch(r"([a-z_]+)-\d+x\d+-s\d+(?:-world(?:-rug\d+)?)?", gmap.name)
    if made is None:
        return "listed"
    prefix = made.group(1)
    if prefix in STYLES:
        return prefix
    return "rooms" if prefix == "gen" else "listed"


def _map_key(gmap: GridMap) -> tuple[bytes, tuple[Any, ...], str]:
    return gmap.walls.tobytes(), tuple(gmap.via_points.items()), gmap.goal


def held_out_maps(config: DeepRunConfig, train: list[GridMap] | None = None) -> list[GridMap]:
    """``maps.held_out``, then the ``held_out_generated``, ``held_out_styled`` and
    ``held_out_building`` maps; a held-out map that is also a training map (same name, or
    same walls, via points and goal) is an error. ``train``: the training maps, if already built."""
    maps = [map_from_config(m) for m in config.maps.held_out]
    if config.maps.held_out_generated is not None:
        maps += config.maps.held_out_generated.maps()
    if config.maps.held_out_styled is not None:
        maps += config.maps.held_out_styled.maps(config.env.max_via)
    if config.maps.held_out_building is not None:
        maps += config.maps.held_out_building.maps()
    check_disjoint(maps, train_maps_of(config) if train is None else train)
    return maps


def check_disjoint(maps: list[GridMap], train: list[GridMap]) -> None:
    """Refuse an evaluation map that is also a training map (by name, or by content)."""
    names = {m.name for m in train}
    keys = {_map_key(m) for m in train}
    for gmap in maps:
        if gmap.name in names or _map_key(gmap) in keys:
            raise ValueError(
                f"held-out map {gmap.name!r} is also a training map; use other seeds "
                "(maps.held_out_generated.first_seed, maps.held_out_styled.first_seed)"
            )
