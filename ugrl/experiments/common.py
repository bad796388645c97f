"""Wiring shared by every experiment: config -> map -> env -> bias -> user reward -> learner.

``learner.kind`` picks the learner: the tabular :class:`algos.tabular.SMDPQLearner` or the
deep options agent (:class:`algos.deep.guided_agent.DeepLearner`, built by
:mod:`ugrl.deep.build_guided`). Both are :class:`algos.protocols.GuidedLearner`: the experiments
drive either through the same :class:`Setup`.
"""

from __future__ import annotations

import json
import math
import os
import tempfile
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import numpy as np

from algos.bias import BiasTable
from algos.bounds import UserRewardBounds
from algos.guided import EpisodeResult, run_episode
from algos.learned_horizon import LearnedHorizonLearner, fallback_horizon
from algos.protocols import GuidedLearner
from algos.tabular import SMDPQLearner
from algos.user_reward import TabularUserReward
from envs.command_log import CommandLog
from envs.maps import GridMap
from envs.navigation import ViaPointNavEnv
from envs.smdp import OptionModel
from envs.smdp_values import Rollout, greedy_rollout, task_q_values, uncovered_states
from envs.user_commands import command_to_dict
from envs.users import User
from ugrl.config import MapConfig, RunConfig, map_from_config


@dataclass
class Setup:
    """Everything one guided-learning run needs, built from a config."""

    config: RunConfig
    env: ViaPointNavEnv
    bias: BiasTable
    """The learner's record of the commands (``learner.bias``)."""
    user_reward: TabularUserReward | None
    """The tabular user reward (``None`` for the deep learner: its reward is a network)."""
    learner: GuidedLearner
    bounds: UserRewardBounds
    optimal_q_task: np.ndarray
    """Exact ``Q_T`` by value iteration: for the horizon and for evaluation only."""

    @property
    def model(self) -> OptionModel:
        return self.env.model

    @property
    def kind(self) -> str:
        """The learner's kind, ``"tabular"`` or ``"deep"``."""
        return self.learner.kind

    def budget(self, episodes: int) -> int:
        """An experiment's autonomous episode count for this learner: as configured for the
        tabular learner, ``learner.deep.episode_scale`` of it (at least 1) for the deep one."""
        if self.kind == "tabular":
            return episodes
        return max(1, round(episodes * self.config.learner.deep.episode_scale))

    def greedy(self, start: int | None = None) -> Rollout:
        """The composite-greedy route from ``start`` (default: the map's), no exploration."""
        return greedy_rollout(
            self.model,
            self.learner.tables().q_comp,
            self.model.start if start is None else start,
            self.config.learner.gamma,
        )

    def optimal_value(self) -> float:
        return greedy_rollout(
            self.model, self.optimal_q_task, self.model.start, self.config.learner.gamma
        ).task_value

    def train(
        self,
        user: User,
        episodes: range,
        log: CommandLog | None = None,
        from_start: bool = False,
    ) -> list[EpisodeResult]:
        """Guided episodes; ``from_start`` begins each at the map's start (not a random one)."""
        start = self.env.gmap.start if from_start else None
        return [
            run_episode(self.env, self.learner, user, self.learner, episode, log, start=start)
            for episode in episodes
        ]


def build_env(config: RunConfig) -> ViaPointNavEnv:
    """The navigation env of a run config (its ``map`` and ``env`` sections)."""
    env_cfg = config.env
    return ViaPointNavEnv(
        map_from_config(config.map),
        clearance=env_cfg.clearance,
        option_range=env_cfg.option_range,
        speed=env_cfg.speed,
        goal_reward=env_cfg.goal_reward,
        max_options=env_cfg.max_options,
        random_start=env_cfg.random_start,
        **env_cfg.world_kwargs(),
    )


def build_setup(config: RunConfig, bounded: bool | None = None, beta: float | None = None) -> Setup:
    """Build a run; ``bounded``/``beta`` override the config (for the clamp-removed peer)."""
    learn_cfg, reward_cfg = config.learner, config.user_reward
    env = build_env(config)
    env.reset(seed=config.seed)
    optimal_q = task_q_values(env.model, learn_cfg.gamma)
    # the guarantee must hold where the robot acts: in the world's exact model too
    models = [env.model] if env.world is None else [env.model, env.world.exact.model]
    if reward_cfg.estimated and learn_cfg.kind == "tabular":  # the learner's own estimate
        if not all(m.deterministic for m in models):
            raise ValueError(
                f"user_reward.horizon: {reward_cfg.horizon!r} is a bound only with deterministic "
                "outcomes (docs/theory.md), and this map's are stochastic: use 'auto'"
            )
        bounds = reward_cfg.bounds(fallback_horizon(max(m.n_states for m in models)))
    else:
        bounds = reward_cfg.bounds(reward_cfg.resolve_horizon(models, learn_cfg.gamma))
    is_bounded = reward_cfg.bounded if bounded is None else bounded
    scale = reward_cfg.beta if beta is None else beta
    if learn_cfg.kind == "deep":
        from ugrl.deep.build_guided import build_deep_learner

        deep = build_deep_learner(config, env.gmap, env.model, is_bounded, scale)
        return Setup(config, env, deep.bias, None, deep, bounds, optimal_q)
    bias = BiasTable(env.model.mask)
    user_reward = TabularUserReward(bias, scale, bounds if is_bounded else None)
    kwargs: dict[str, Any] = {
        "gamma": learn_cfg.gamma,
        "alpha": learn_cfg.alpha,
        "epsilon": learn_cfg.epsilon,
        "user_reward": user_reward,
        "seed": config.seed,
        "planning": learn_cfg.planning,
    }
    if reward_cfg.estimated and is_bounded:
        refine = reward_cfg.horizon == "learned"
        learner: SMDPQLearner = LearnedHorizonLearner(env.model.mask, refine=refine, **kwargs)
    else:
        learner = SMDPQLearner(env.model.mask, **kwargs)
    return Setup(config, env, bias, user_reward, learner, bounds, optimal_q)


def carry(setup: Setup, previous: Setup | None) -> None:
    """Start ``setup``'s deep learner from ``previous``'s networks and commands, so guidance
    given on one map carries to the next (``ugrl transfer``, ``ugrl live --maps``). The
    tabular learner carries nothing: each map gets a fresh table. A deep peer carries the
    agent and, Deep TAMER, its human model ``H``; Advise's feedback is per state."""
    if previous is None or setup.kind != "deep":
        return
    from algos.deep.guided_agent import DeepLearner
    from algos.deep.peers import DeepTamerLearner
    from algos.deep.reward_net import CommandDataset
    from ugrl.deep.build_guided import start_from

    assert isinstance(setup.learner, DeepLearner) and isinstance(previous.learner, DeepLearner)
    agent, before = setup.learner.agent, previous.learner.agent
    start_from(agent, before, f"the previous map {previous.env.gmap.name!r}")
    agent.commands = CommandDataset.from_state_dict(before.commands.state_dict())
    agent.num_timesteps = before.num_timesteps
    setup.learner.invalidate()
    if isinstance(setup.learner, DeepTamerLearner):
        assert isinstance(previous.learner, DeepTamerLearner)
        setup.learner.h_net.load_state_dict(previous.learner.h_net.state_dict())


def next_map_setup(config: RunConfig, spec: MapConfig, previous: Setup | None) -> Setup:
    """The run of ``config`` on map ``spec``, its learner carried from ``previous``."""
    setup = build_setup(config.model_copy(update={"map": spec}))
    carry(setup, previous)
    return setup


def describe_map(spec: MapConfig) -> str:
    """A short name of a map config (before the map is read)."""
    if spec.name is not None:
        return spec.name
    if spec.path is not None:
        return Path(spec.path).stem
    assert spec.generate is not None
    return f"gen-{spec.generate.size}x{spec.generate.size}-s{spec.generate.seed}"


def via_point_problems(config: RunConfig) -> list[str]:
    """What makes the config's experiments impossible on its option model, one line each: a
    start where no option applies, and subgoal or loop via points that are unknown, the
    goal of a loop (terminal), or out of reach of every route of options. Read when the
    config is loaded (:func:`ugrl.config_checks.load_config`), so a run never starts on them."""
    env = build_env(config)
    model = env.model
    problems = []
    if model.start in model.stranded:
        problems.append(f"map: {env.no_option_reason(model.start)}")
    start = model.state_names[model.start]
    if config.subgoal is not None:
        target = config.subgoal.subgoal
        if target == start:
            problems.append(
                f"subgoal.subgoal: {target!r} is the map's start, where the subgoal is given: "
                "a subgoal where the robot already is is refused"
            )
        else:
            problems += _route_problems(env, "subgoal.subgoal", [(start, target)])
    if config.loop is not None:
        a, b = config.loop.loop
        key = "loop.loop"
        if a == b:
            problems.append(f"{key}: a loop needs two different via points, got {a!r} twice")
        elif model.state_names[model.goal] in (a, b):
            problems.append(
                f"{key}: {model.state_names[model.goal]!r} is the goal, where an episode ends: "
                "a loop cannot pass through it"
            )
        else:
            legs = [(a, b), (b, a)] if start in (a, b) else [(start, a), (a, b), (b, a)]
            problems += _route_problems(env, key, legs)
    return problems


def _route_problems(env: ViaPointNavEnv, key: str, legs: list[tuple[str, str]]) -> list[str]:
    """Unknown via points of ``legs`` (once each), else the legs no route of options covers."""
    model = env.model
    unknown = [
        n for n in dict.fromkeys(v for leg in legs for v in leg) if n not in model.state_names
    ]
    if unknown:
        known = ", ".join(model.state_names)
        return [f"{key}: unknown via point {name!r} (known: {known})" for name in unknown]
    problems = []
    for source, target in legs:
        try:
            model.route(model.state_index(source), model.state_index(target))
        except ValueError:
            problems.append(
                f"{key}: no route of options from {source!r} to {target!r} "
                f"({env.gmap.where(f'via {target}')}) within env.option_range = "
                f"{env.option_range:g} and env.clearance = {env.clearance:g}"
            )
    return problems


def uncovered_starts(setup: Setup) -> list[str]:
    """The via points the guarantee says nothing of, one line each with why: those where no
    option applies (:meth:`ViaPointNavEnv.no_option_reason`) and those from which no route of
    options reaches the goal (:func:`envs.smdp_values.uncovered_states`)."""
    env, model = setup.env, setup.model
    goal = model.state_names[model.goal]
    stranded = set(model.stranded)  # a property that scans the mask
    return [
        env.no_option_reason(s)
        if s in stranded
        else f"{env.gmap.where(f'via {model.state_names[s]}')}: no route of options from via "
        f"point {model.state_names[s]!r} reaches the goal {goal!r}"
        for s in uncovered_states(model, setup.config.learner.gamma)
    ]


def refused_commands(log: CommandLog) -> list[dict[str, Any]]:
    """The refused commands of a run, for its ``metrics.json``: when, where, what and why."""
    return [
        {
            "episode": r.episode,
            "step": r.step,
            "state": r.state,
            "command": command_to_dict(r.command),
            "reason": r.reason,
        }
        for r in log.records
        if not r.accepted
    ]


def premise_failed(refused: list[dict[str, Any]], claim: str) -> str | None:
    """``metrics["premise_failed"]``: ``None`` when no command was refused, else how many were
    (the first one's reason) and what the experiment cannot claim; ``ugrl reproduce`` exits 3."""
    if not refused:
        return None
    first = refused[0]
    return (
        f"{len(refused)} command(s) refused (first: {first['command']['kind']} at "
        f"{first['state']}, episode {first['episode']}: {first['reason']}): {claim}"
    )


def settles_after(flags: list[bool]) -> int | None:
    """Episodes after which every flag is true for good (``None`` if the last is false)."""
    for index in range(len(flags), 0, -1):
        if not flags[index - 1]:
            return None if index == len(flags) else index + 1
    return 1 if flags else None


def route_names(setup: Setup, rollout: Rollout) -> list[str]:
    return [setup.model.state_names[s] for s in rollout.states]


def _umask() -> int:
    mask = os.umask(0o022)
    os.umask(mask)
    return mask


def write_bytes(path: Path, data: bytes) -> None:
    """Atomic write: a temp file in the same folder, then ``os.replace``, so a crash leaves
    either the old file or the new one, never half of one. The file gets the mode a plain
    ``open`` would (``0o666`` less the umask), not ``mkstemp``'s private ``0o600``."""
    path.parent.mkdir(parents=True, exist_ok=True)
    handle, tmp = tempfile.mkstemp(dir=path.parent, prefix=f".{path.name}.", suffix=".tmp")
    try:
        os.fchmod(handle, 0o666 & ~_umask())
        with os.fdopen(handle, "wb") as out:
            out.write(data)
        os.replace(tmp, path)
    except BaseException:
        Path(tmp).unlink(missing_ok=True)
        raise


def write_text(path: Path, text: str) -> None:
    """Atomic UTF-8 text write (see :func:`write_bytes`)."""
    write_bytes(path, text.encode("utf-8"))


def write_png(path: Path, image_rgb: Any) -> None:
    """Atomic PNG write of an RGB ``uint8`` image (see :func:`write_bytes`)."""
    import cv2

    ok, data = cv2.imencode(".png", image_rgb[..., ::-1], [cv2.IMWRITE_PNG_COMPRESSION, 9])
    if not ok:
        raise OSError(f"could not encode {path} as PNG")
    write_bytes(path, data.tobytes())


def json_text(data: Any, indent: int | None = 2, default: Any = None) -> str:
    """``data`` as strict JSON (``allow_nan=False``). A NaN, the project's "undefined" (a
    duration ratio over no success), is written ``null``; an infinite number is a
    ``ValueError`` naming where it is. ``json.dumps`` alone would write ``NaN`` and
    ``Infinity``, which no strict JSON reader takes."""
    return json.dumps(
        _nan_as_null(data), indent=indent, sort_keys=True, allow_nan=False, default=default
    )


def _nan_as_null(data: Any, where: str = "") -> Any:
    """``data`` with each NaN float replaced by ``None``; an infinite one raises."""
    if isinstance(data, np.floating):
        data = float(data)
    if isinstance(data, float):
        if math.isinf(data):
            raise ValueError(f"{where or 'the value'} is {data}, not a finite number")
        return None if math.isnan(data) else data
    if isinstance(data, dict):
        return {k: _nan_as_null(v, f"{where}.{k}" if where else str(k)) for k, v in data.items()}
    if isinstance(data, list | tuple):
        return [_nan_as_null(v, f"{where}.{i}" if where else str(i)) for i, v in enumerate(data)]
    return data


def write_json(path: Path, data: Any) -> None:
    """Atomic strict JSON write (see :func:`write_text` and :func:`json_text`)."""
    try:
        text = json_text(data)
    except ValueError as err:
        raise ValueError(f"cannot write {path}: {err}") from None
    write_text(path, text + "\n")


def save_figure(figure: Any, path: Path) -> None:
    """Atomic PNG write of a matplotlib figure."""
    path.parent.mkdir(parents=True, exist_ok=True)
    tmp = path.with_name(f".{path.name}.tmp.png")
    figure.tight_layout()
    figure.savefig(tmp, dpi=110, bbox_inches="tight")
    os.replace(tmp, path)


def rollout_path(model: OptionModel, states: list[int], actions: list[int]) -> np.ndarray:
    """The geometric path of a route: its options' paths joined end to end."""
    pieces = [model.paths[(s, a)] for s, a in zip(states, actions, strict=False)]
    return np.concatenate(pieces) if pieces else np.zeros((0, 2))


def plot_map(ax: Any, gmap: GridMap, paths: list[tuple[str, np.ndarray]], title: str) -> None:
    """The map (its zone shaded amber, slow floor pale green, doors brown), its via points and
    labelled paths on a matplotlib axis."""
    ax.imshow(gmap.walls, cmap="Greys", interpolation="nearest")
    if gmap.has_zone or gmap.has_world:
        shade = np.zeros((*gmap.shape, 4))
        shade[gmap.zones] = (0.98, 0.75, 0.3, 0.45)
        shade[gmap.slow] = (0.45, 0.75, 0.35, 0.45)
        shade[gmap.doors] = (0.59, 0.37, 0.18, 0.9)
        ax.imshow(shade, interpolation="nearest")
    for (label, path), style in zip(paths, ("-", "--", ":", "-."), strict=False):
        if len(path):
            ax.plot(path[:, 1], path[:, 0], style, linewidth=2.5, label=label)
    for name, (r, c) in gmap.via_points.items():
        marker = "X" if name == gmap.goal else "o"
        ax.plot(c, r, marker, color="tab:red" if name == gmap.goal else "tab:blue", markersize=7)
        ax.annotate(
            name.replace("via-", ""), (c, r), xytext=(3, 3), textcoords="offset points", fontsize=7
        )
    ax.set_title(title)
    ax.set_xticks([])
    ax.set_yticks([])
    if paths:
        ax.legend(loc="lower left", fontsize=7)
