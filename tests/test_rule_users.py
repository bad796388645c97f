"""Rule users (envs.rule_users): each rule's predicate on a tiny hand map, patience and error,
the alternatives, and a rule user guiding a short tabular and a short deep run."""

from pathlib import Path

import numpy as np
import pytest

from algos.guided import run_episode
from envs.command_log import CommandLog, read_command_log
from envs.joystick_users import push_along
from envs.maps import GridMap, parse_map
from envs.rule_users import (
    AvoidZone,
    KeepClear,
    PreferPrimitive,
    RuleUser,
    decision_at,
    disliked_table,
)
from envs.smdp import OptionModel, build_option_model
from envs.user_commands import Discourage, Joystick, Subgoal
from envs.users import Decision, NoUser
from ugrl.config import ConfigError, MapConfig, RunConfig, load_yaml_model
from ugrl.experiments.common import build_setup

# 11 x 17, no interior wall; a 3x3 zone (:) on the straight line from start to goal.
ROWS = ["#" * 17] + [
    "#" + "".join(":" if 4 <= r <= 6 and 7 <= c <= 9 else "." for c in range(1, 16)) + "#"
    for r in range(1, 10)
]
TINY = (
    "name: tiny\nstart: start\ngoal: goal\nvia: start 5 2\nvia: top 2 8\nvia: corner 2 14\n"
    "via: bottom 8 8\nvia: goal 5 14\ngrid:\n" + "\n".join([*ROWS, "#" * 17]) + "\n"
)


@pytest.fixture(scope="module")
def tiny() -> tuple[GridMap, OptionModel]:
    gmap = parse_map(TINY, "tiny.txt")
    return gmap, build_option_model(gmap)


def disliked(gmap: GridMap, model: OptionModel, rule: object) -> set[str]:
    table = disliked_table(gmap, model, rule)  # type: ignore[arg-type]
    return {f"{model.state_names[s]}:{model.action_name(a)}" for s, a in np.argwhere(table)}


def test_avoid_zone_dislikes_exactly_the_options_through_the_zone(tiny) -> None:
    gmap, model = tiny
    assert gmap.has_zone and gmap.zones.sum() == 9
    found = disliked(gmap, model, AvoidZone())
    # the straight line start -> goal runs along row 5, through the zone's columns 7-9
    assert {"start:line->goal", "start:harmonic->goal", "top:line->bottom"} <= found
    assert "start:line->top" not in found and "top:line->goal" not in found
    for key in found:  # every disliked path really has a point in the zone
        state, option = key.split(":")
        path = decision_at(gmap, model, model.state_index(state), _index(model, option)).path
        dense = np.linspace(path[:-1], path[1:], 9).reshape(-1, 2)
        cells = np.rint(dense).astype(int)
        assert gmap.zones[cells[:, 0], cells[:, 1]].any()
    no_zone = GridMap("plain", gmap.walls, gmap.via_points, gmap.start, gmap.goal)
    assert not disliked(no_zone, model, AvoidZone())


def test_keep_clear_dislikes_the_line_along_the_wall_not_its_ends(tiny) -> None:
    gmap, model = tiny
    # top (2, 8) -> corner (2, 14) runs 2 cells under the top wall; both ends are 2 from it too
    assert disliked(gmap, model, KeepClear(2.5)) == {"top:line->corner", "corner:line->top"}
    assert disliked(gmap, model, KeepClear(1.5)) == set()  # nothing comes within 1.5 cells


def test_prefer_primitive_dislikes_one_primitive_above_a_length(tiny) -> None:
    gmap, model = tiny
    every_line = disliked(gmap, model, PreferPrimitive("line"))
    assert every_line == {
        f"{model.state_names[s]}:{model.action_name(a)}"
        for s, a in np.argwhere(model.mask)
        if model.action_name(a).startswith("line")
    }
    long_lines = disliked(gmap, model, PreferPrimitive("line", min_length=7.0))
    assert "start:line->goal" in long_lines  # 12 cells
    assert "start:line->top" not in long_lines  # 6.7 cells
    assert all(k.split(":")[1].startswith("line") for k in long_lines)
    assert disliked(gmap, model, PreferPrimitive("harmonic", 100.0)) == set()
    with pytest.raises(ValueError, match="dislike must be one of"):
        PreferPrimitive("zigzag")


def _index(model: OptionModel, option: str) -> int:
    return model.action_index(*option.split("->"))


def test_patience_caps_the_commands_of_an_episode(tiny) -> None:
    gmap, model = tiny
    user = RuleUser(AvoidZone(), patience=2)
    proposal = decision_at(gmap, model, model.start, _index(model, "line->goal"))
    answers = [user.command(proposal) for _ in range(4)]
    assert answers == [Discourage("line->goal")] * 2 + [None, None]
    later = Decision(1, 0, "start", "line->goal", model, gmap)
    assert user.command(later) == Discourage("line->goal")  # a new episode, patience again
    assert user.command(Decision(1, 1, "start", "line->top", model, gmap)) is None  # accepted


def test_error_is_a_seeded_wrong_command_at_its_rate(tiny) -> None:
    gmap, model = tiny
    proposal = decision_at(gmap, model, model.start, _index(model, "line->goal"))
    runs = []
    for _ in range(2):
        user = RuleUser(AvoidZone(), error=0.3, seed=7)
        runs.append([user.command(proposal) for _ in range(2000)])
    assert runs[0] == runs[1]  # seeded
    wrong = [c for c in runs[0] if c != Discourage("line->goal")]
    assert user.errors == len(wrong)
    assert abs(len(wrong) / 2000 - 0.3) < 0.04
    applicable = {model.action_name(a) for a in np.flatnonzero(model.mask[model.start])}
    assert all(isinstance(c, Discourage) and c.option in applicable - {"line->goal"} for c in wrong)


def test_alternatives_name_an_acceptable_subgoal_or_push(tiny) -> None:
    gmap, model = tiny
    at_start = decision_at(gmap, model, model.start, _index(model, "line->goal"))
    # both routes round the zone (by top or bottom) take 13.4; the first is named
    assert RuleUser(AvoidZone(), alternative="subgoal").command(at_start) == Subgoal("top")
    # the harmonic path start -> goal crosses the zone too: no acceptable push
    assert RuleUser(AvoidZone(), alternative="joystick").command(at_start) == Discourage(
        "line->goal"
    )
    top = model.state_index("top")
    along_wall = decision_at(gmap, model, top, _index(model, "line->corner"))
    push = RuleUser(KeepClear(2.5), alternative="joystick").command(along_wall)
    harmonic = model.paths[(top, _index(model, "harmonic->corner"))]
    assert isinstance(push, Joystick) and push == push_along(harmonic)  # the path off the wall


def test_a_rule_user_config_names_its_own_keys(tmp_path: Path) -> None:
    path = tmp_path / "run.yaml"
    path.write_text("user: {kind: avoid_zone, margin: 2}\n")
    with pytest.raises(ConfigError, match="avoid_zone takes no margin"):
        load_yaml_model(path, RunConfig)
    path.write_text("user: {kind: keep_clear, margin: 2, patience: 3, alternative: joystick}\n")
    user = load_yaml_model(path, RunConfig).user
    assert user is not None and isinstance(user.build(0), RuleUser)


def _guided(config: RunConfig, user: object, episodes: int, log: CommandLog | None = None):
    setup = build_setup(config)
    commands = sum(
        run_episode(setup.env, setup.learner, user, setup.learner, e, log, start="start").commands
        for e in range(episodes)
    )
    return setup, commands


@pytest.mark.parametrize("seed", [0, 1, 2])
def test_a_rule_user_steers_a_short_tabular_run_off_the_zone(tmp_path: Path, tiny, seed) -> None:
    gmap, model = tiny
    (tmp_path / "tiny.txt").write_text(TINY)
    config = RunConfig(seed=seed, map=MapConfig(path=tmp_path / "tiny.txt"))
    table = disliked_table(gmap, model, AvoidZone())
    log = CommandLog(tmp_path / "commands.jsonl")
    setup, commands = _guided(config, RuleUser(AvoidZone(), "subgoal", seed=seed), 10, log)
    records = read_command_log(tmp_path / "commands.jsonl")
    assert commands == len(records) > 0 and all(r.accepted for r in records)
    route = setup.greedy()
    assert route.reached_goal
    assert not any(table[s, a] for s, a in zip(route.states, route.actions, strict=False))
    if seed:  # without the user these seeds learn the straight route through the zone
        alone, _ = _guided(config, NoUser(), 10)
        greedy = alone.greedy()
        assert any(table[s, a] for s, a in zip(greedy.states, greedy.actions, strict=False))


def test_a_rule_user_guides_a_short_deep_run(tmp_path: Path, tiny) -> None:
    from tests.test_deep_learner import deep_config

    gmap, model = tiny
    (tmp_path / "tiny.txt").write_text(TINY)
    config = deep_config(RunConfig(map=MapConfig(path=tmp_path / "tiny.txt")))
    log = CommandLog(tmp_path / "commands.jsonl")
    setup, commands = _guided(config, RuleUser(AvoidZone()), 6, log)
    records = read_command_log(tmp_path / "commands.jsonl")
    assert commands == len(records) > 0 and all(r.accepted for r in records)
    learner = setup.learner
    # every discourage reached the bias counts and the reward net's command data
    assert learner.agent.commands.n_commands == len(records)  # type: ignore[attr-defined]
    for record in records:
        state = model.state_index(record.state)
        option = _index(model, record.command.option)  # type: ignore[union-attr]
        assert learner.bias.counts[state, option] < 0
        assert disliked_table(gmap, model, AvoidZone())[state, option]


def test_a_rule_user_guides_the_deep_training_loop(tiny) -> None:
    from stable_baselines3.common.vec_env import DummyVecEnv

    from algos.deep import SMDPDQN
    from algos.deep.guide import UserGuide
    from envs.deep_nav import DeepNavEnv

    gmap, _ = tiny
    env = DummyVecEnv([lambda: DeepNavEnv(gmap, max_via=8, grid_size=12, max_options=8)])
    assert env.observation_space["grid"].shape[0] == 6  # type: ignore[index]  (the zone channel)
    agent = SMDPDQN("DeepNavQPolicy", env, learning_starts=0, seed=0, device="cpu")
    log = CommandLog()
    agent.guide = UserGuide(RuleUser(AvoidZone(), "subgoal", patience=2), env, log)
    agent.learn(40)
    assert log.records and all(r.accepted for r in log.records)
    assert all(isinstance(r.command, Subgoal) for r in log.records)
    per_episode = np.bincount([r.episode for r in log.records])
    assert per_episode.max() <= 2  # patience
    assert agent.commands.n_commands >= len(log.records)
