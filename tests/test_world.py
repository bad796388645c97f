"""The world beside the plan: slow floor, doors, the envs' execution and the exact model."""

from __future__ import annotations

from importlib import resources
from pathlib import Path

import numpy as np
import pytest

from algos.world_learning import learn_in_world
from envs.deep_nav import WORLD_CHANNELS, DeepNavEnv, grid_channels
from envs.map_styles import generate_styled_map, generate_world_map
from envs.maps import MapError, format_map, load_map, parse_map
from envs.navigation import ViaPointNavEnv
from envs.smdp import build_option_model
from envs.smdp_values import (
    scaled_task,
    shortest_durations,
    task_q_values,
    weighted_horizon,
)
from envs.supervisor import SafetySupervisor, round_cells
from envs.world import World, WorldSettings, build_world_model, door_only_warning
from ugrl.cli import main

GAMMA = 0.99

# Two ways from the top room to the bottom one: a door on the left (s -> g directly) and a
# slow gap on the right (s -> a -> b -> g).
TINY = """\
name: tiny
start: s
goal: g
via: s 2 2
via: a 2 12
via: b 8 12
via: g 8 2
grid:
#################
#...............#
#...............#
#...............#
#.........~~~~~.#
###+++#####~~~###
#.........~~~~~.#
#...............#
#...............#
#...............#
#################
"""

# The same rooms joined only by the door.
DOOR_ONLY = TINY.replace("#####~~~###", "###########").replace("tiny", "door_only")


def world_of(text: str, **settings: float) -> World:
    gmap = parse_map(text)
    return World(gmap, build_option_model(gmap), 1.0, 1.0, WorldSettings(**settings))


def env_of(text: str, **kwargs: float) -> ViaPointNavEnv:
    return ViaPointNavEnv(parse_map(text), max_options=30, **kwargs)  # type: ignore[arg-type]


# ---------------------------------------------------------------------------- the format


def test_parse_format_round_trip_keeps_slow_floor_and_doors() -> None:
    gmap = parse_map(TINY)
    assert int(gmap.slow.sum()) == 13 and int(gmap.doors.sum()) == 3
    assert [cells.tolist() for cells in gmap.door_groups()] == [[[5, 3], [5, 4], [5, 5]]]
    again = parse_map(format_map(gmap))
    assert (again.slow == gmap.slow).all() and (again.doors == gmap.doors).all()
    assert gmap.has_world and not parse_map(TINY.replace("~", ".").replace("+", ".")).has_world


@pytest.mark.parametrize(
    ("text", "message"),
    [
        (
            TINY.replace("#...............#\n#.........~", "#..x............#\n#.........~", 1),
            "'x'",
        ),
        (TINY.replace("via: g 8 2", "via: g 5 4"), "is on a door"),
    ],
)
def test_bad_cells_are_refused_naming_them(text: str, message: str) -> None:
    with pytest.raises(MapError, match=message):
        parse_map(text, source="tiny.txt")


@pytest.mark.parametrize(
    ("setting", "value"),
    [("slow_speed", 0.0), ("slow_speed", 1.5), ("door_shut_p", -0.1), ("door_shut_p", 1.1)],
)
def test_settings_out_of_range_are_refused(setting: str, value: float) -> None:
    with pytest.raises(ValueError, match=f"env.{setting}"):
        env_of(TINY, **{setting: value})
    with pytest.raises(ValueError, match=setting):
        from ugrl.config import EnvConfig

        EnvConfig.model_validate({setting: value})


# ---------------------------------------------------------------------------- execution


def test_slow_floor_slows_the_robot_on_its_cells_only() -> None:
    world = world_of(TINY, slow_speed=0.25)
    plan = world.model
    a = plan.action_index("line", "b")
    source = plan.state_index("a")
    run = world.execute(source, a, np.zeros(1, dtype=bool))
    # the straight line a -> b crosses rows 4..6 (3 cells of slow floor, at a quarter speed)
    assert run.next_state == plan.state_index("b") and not run.turned
    assert run.duration == pytest.approx(plan.duration[source, a] + 3 * (4 - 1), abs=0.3)
    fast = world_of(TINY, slow_speed=1.0).execute(source, a, np.zeros(1, dtype=bool))
    assert fast.duration == pytest.approx(plan.duration[source, a])


def test_a_door_shut_with_probability_one_is_a_wall() -> None:
    env = env_of(TINY, door_shut_p=1.0)
    world = env.world
    assert world is not None
    walled = SafetySupervisor(env.gmap.walls | env.gmap.doors, env.clearance)
    through = env.model.action_index("harmonic", "g")
    turned = 0
    for seed, start in enumerate(env.model.starts):
        name = env.model.state_names[start]
        for action in map(int, np.flatnonzero(env.model.mask[start])):
            env.reset(seed=seed, options={"start": name})
            assert env.doors_shut.all()
            _, _, _, _, info = env.step(action)
            cells = round_cells(info["path"])
            assert walled.safe[cells[:, 0], cells[:, 1]].all()  # never near the shut door
            turned += info["turned"]
    assert turned == 4  # s -> g, s -> b, a -> g, b -> s: the options through the door
    env.reset(seed=0)
    _, _, terminated, _, info = env.step(through)
    assert info["turned"] and not terminated and env.state == env.model.start
    assert env.doors_known.all()  # it saw the door shut


def test_a_door_shut_with_probability_zero_is_floor() -> None:
    world = world_of(TINY, door_shut_p=0.0, slow_speed=1.0)
    exact = build_world_model(world)
    plan_values = np.where(world.model.mask, task_q_values(world.model, GAMMA), 0).max(axis=1)
    np.testing.assert_allclose(exact.values(GAMMA), plan_values, rtol=1e-9)
    assert weighted_horizon(exact.model, GAMMA) == weighted_horizon(world.model, GAMMA)


def test_maps_without_a_world_draw_nothing_and_keep_their_plan() -> None:
    env = ViaPointNavEnv("default")
    assert env.world is None
    env.reset(seed=3)
    state = env.np_random.bit_generator.state
    env.step(int(np.flatnonzero(env.action_masks())[0]))
    assert env.np_random.bit_generator.state == state


# ----------------------------------------------------------------------- exact reference


def brute_force_values(world: World, gamma: float) -> np.ndarray:
    """Optimal ``E[gamma ** T]`` from every via point of a one-door world by enumeration: an
    open-loop simple route until the door is seen, then the best simple route in the world
    whose door is known (computed by executing options, not from the model's outcomes)."""
    plan, p = world.model, world.settings.door_shut_p

    def known_best(state: int, shut: np.ndarray, visited: frozenset[int]) -> float:
        if state == plan.goal:
            return 1.0
        best = 0.0
        for a in map(int, np.flatnonzero(plan.mask[state])):
            run = world.execute(state, a, shut)
            if run.next_state not in visited:
                ahead = known_best(run.next_state, shut, visited | {run.next_state})
                best = max(best, gamma**run.duration * ahead)
        return best

    def open_loop(state: int, visited: frozenset[int]) -> float:
        best = 0.0
        for a in map(int, np.flatnonzero(plan.mask[state])):
            runs = [world.execute(state, a, np.array([shut])) for shut in (True, False)]
            assert runs[0].revealed[0] == runs[1].revealed[0]  # seen in both worlds or neither
            if runs[0].revealed[0]:
                value = sum(
                    q * gamma**run.duration * known_best(run.next_state, np.array([shut]), visited)
                    for q, run, shut in ((p, runs[0], True), (1 - p, runs[1], False))
                )
            elif runs[1].next_state == plan.goal:
                value = gamma ** runs[1].duration
            elif runs[1].next_state in visited:
                continue
            else:
                nxt = runs[1].next_state
                value = gamma ** runs[1].duration * open_loop(nxt, visited | {nxt})
            best = max(best, value)
        return best

    out = np.zeros(plan.n_states)
    for via in range(plan.n_states):
        if via == plan.goal:
            continue
        if world.in_sight(via)[0]:
            out[via] = sum(
                q * known_best(via, np.array([shut]), frozenset({via}))
                for q, shut in ((p, True), (1 - p, False))
            )
        else:
            out[via] = open_loop(via, frozenset({via}))
    return out


@pytest.mark.parametrize(("p", "sight"), [(0.5, 3.0), (0.2, 6.0), (0.9, 0.0)])
def test_the_exact_model_equals_brute_force(p: float, sight: float) -> None:
    world = world_of(TINY, door_shut_p=p, door_sight=sight, slow_speed=0.3)
    exact = build_world_model(world)
    np.testing.assert_allclose(exact.values(GAMMA), brute_force_values(world, GAMMA), rtol=1e-9)
    assert weighted_horizon(exact.model, GAMMA) >= 1.0


def test_executed_durations_match_the_exact_expectation() -> None:
    """The env follows the exact model's optimal policy over 3000 seeded episodes; its mean
    duration lies within 4 standard errors of the model's expected duration (a false alarm
    once in about 16000 runs; the seed fixes it)."""
    env = env_of(TINY, door_shut_p=0.4, door_sight=3.0, slow_speed=0.3)
    assert env.world is not None
    exact = env.world.exact
    policy = scaled_task(exact.model, GAMMA).policy
    durations = []
    for episode in range(3000):
        env.reset(seed=12345 + episode)
        total, done = 0.0, False
        while not done:
            state = exact.state(env.state, env.doors_shut, env.doors_known)
            _, _, terminated, truncated, info = env.step(int(policy[state]))
            total += info["duration"]
            done = terminated or truncated
        assert terminated
        durations.append(total)
    mean, error = float(np.mean(durations)), float(np.std(durations) / np.sqrt(len(durations)))
    expected = float(exact.durations(GAMMA)[env.model.start])
    assert error > 0 and abs(mean - expected) < 4 * error
    # the plan's route (through the door) is shorter than the world's expected optimum
    assert expected > float(shortest_durations(env.model, GAMMA)[env.model.start])


def test_door_only_goal_is_warned_with_its_door() -> None:
    world = world_of(DOOR_ONLY)
    warning = door_only_warning(world)
    assert warning is not None and "door 0 at (5, 3)" in warning and "truncated" in warning
    assert door_only_warning(world_of(TINY)) is None
    exact = build_world_model(world)
    assert np.isinf(exact.durations(GAMMA)[world.model.start])  # may never succeed
    assert exact.values(GAMMA)[world.model.start] > 0


# ------------------------------------------------------------------------ the deep env


def test_the_deep_env_executes_the_world_and_shows_it() -> None:
    gmap = parse_map(TINY)
    env = DeepNavEnv(gmap, max_via=6, grid_size=16, door_shut_p=1.0, max_options=5)
    assert env.world_channels and env.observation_space["grid"].shape[0] == 8
    assert grid_channels(False, True)[-3:] == WORLD_CHANNELS
    obs, _ = env.reset(seed=0)
    shut = grid_channels(False, True).index("door_shut")
    assert obs["grid"][shut].max() == 0 and obs["grid"][shut - 1].max() > 0
    through = env.to_slot_action(env.model.action_index("harmonic", "g"))
    obs, _, terminated, _, info = env.step(through)
    assert info["turned"] and not terminated and obs["grid"][shut].max() > 0
    plain = DeepNavEnv("default", max_via=16, grid_size=16)
    assert not plain.world_channels and plain.observation_space["grid"].shape[0] == 5


# ---------------------------------------------------------------------- maps and the CLI

HANDMADE_WORLD = sorted(Path(str(resources.files("envs") / "maps" / "handmade_world")).glob("*"))


@pytest.mark.parametrize("path", HANDMADE_WORLD, ids=lambda p: p.stem)
def test_handmade_world_maps_go_round_their_doors(path: Path) -> None:
    gmap = load_map(path)
    assert gmap.has_world and gmap.doors.any() and gmap.slow.any()
    world = World(gmap, build_option_model(gmap), 1.0, 1.0, WorldSettings())
    exact = world.exact
    plan = shortest_durations(world.model, GAMMA)[world.model.start]
    assert np.isfinite(exact.durations(GAMMA)).all() and door_only_warning(world) is None
    assert exact.durations(GAMMA)[world.model.start] > 1.2 * plan  # the plan is wrong there


@pytest.mark.parametrize("style", ["blocks", "pillars", "ring"])
def test_world_variants_of_map_styles(style: str) -> None:
    gmap = generate_world_map(style, 32, 40, 2, doors=2)
    assert gmap is generate_world_map(style, 32, 40, 2, doors=2)
    base = generate_styled_map(style, 32, 40, 2)
    assert (gmap.walls == base.walls).all() and gmap.via_points == base.via_points
    assert len(gmap.door_groups()) == 2 and gmap.slow.any()
    world = World(gmap, build_option_model(gmap), 1.0, 1.0, WorldSettings())
    assert np.isfinite(world.exact.durations(GAMMA)).all()  # a way round every door


def world_config(tmp_path: Path, text: str, **env: object) -> Path:
    (tmp_path / "world.txt").write_text(text)
    settings = {"max_options": 30, **env}
    lines = "\n".join(f"  {key}: {value}" for key, value in settings.items())
    config = tmp_path / "world.yaml"
    config.write_text(f"seed: 0\nmap:\n  path: {tmp_path / 'world.txt'}\nenv:\n{lines}\n")
    return config


def test_guarantee_reports_the_worlds_h_w(
    tmp_path: Path, capsys: pytest.CaptureFixture[str]
) -> None:
    assert main(["guarantee", str(world_config(tmp_path, TINY, door_shut_p=0.4))]) == 0
    out = capsys.readouterr().out
    exact = world_of(TINY, door_shut_p=0.4).exact
    assert f"H_w of its exact model: {weighted_horizon(exact.model, GAMMA):.6g}" in out
    assert "1 door(s)" in out and "WARNING" not in out


def test_guarantee_warns_of_a_goal_behind_doors(
    tmp_path: Path, capsys: pytest.CaptureFixture[str]
) -> None:
    assert main(["guarantee", str(world_config(tmp_path, DOOR_ONLY))]) == 0
    out = capsys.readouterr().out
    assert "WARNING: map 'door_only'" in out and "door 0 at (5, 3)" in out and "H_w = " in out


@pytest.mark.parametrize(
    ("setting", "value"), [("slow_speed", 0), ("door_shut_p", 2), ("plan", "best")]
)
def test_guarantee_refuses_world_settings_out_of_range(
    tmp_path: Path, capsys: pytest.CaptureFixture[str], setting: str, value: object
) -> None:
    assert main(["guarantee", str(world_config(tmp_path, TINY, **{setting: value}))]) == 2
    assert setting in capsys.readouterr().err


def test_a_joystick_path_through_a_shut_door_turns_back() -> None:
    env = env_of(TINY, door_shut_p=1.0, slow_speed=0.5)
    env.reset(seed=0)
    action = env.model.action_index("harmonic", "g")
    path = env.model.paths[(env.model.start, action)]
    _, _, terminated, _, info = env.execute_path(action, path)
    assert info["turned"] and not terminated and env.state == env.model.start
    open_env = env_of(TINY, door_shut_p=0.0, slow_speed=0.5)
    open_env.reset(seed=0)
    _, _, terminated, _, info = open_env.execute_path(action, path)
    assert terminated and info["duration"] == pytest.approx(
        open_env.world.execute(env.model.start, action, np.zeros(1, dtype=bool)).duration
    )


# -------------------------------------------------------------- the tabular baseline


def test_tabular_from_scratch_goes_round_a_shut_door_only_when_it_sees_doors() -> None:
    path = HANDMADE_WORLD[[p.stem for p in HANDMADE_WORLD].index("u_turn_shortcut")]
    runs = {
        know: learn_in_world(
            ViaPointNavEnv(path, random_start=True, max_options=40),
            know_doors=know,
            budget=12_000,
            every=2_000,
            seed=0,
        )
        for know in (True, False)
    }
    assert runs[True][0].value_fraction == 0.0 and len(runs[True]) == 7
    assert runs[True][-1].value_fraction > 0.95 and runs[True][-1].duration_ratio < 1.1
    # on the via point alone it retries the shortcut when shut: it may never arrive
    assert runs[False][-1].value_fraction < 0.8 and np.isinf(runs[False][-1].duration_ratio)


def test_the_true_expected_plan_times_each_option_as_the_world_does() -> None:
    floor, expected = env_of(TINY), env_of(TINY, plan="true_expected")
    assert expected.world is not None and floor.world is not None
    assert (expected.model.mask == floor.model.mask).all()
    through = (floor.model.start, floor.model.action_index("harmonic", "g"))
    nothing = np.zeros(1, dtype=np.int8)
    runs = list(floor.world.outcomes(*through, nothing))
    assert len(runs) == 2  # the door shut (turned back) or open (through, on floor)
    mean = sum(p * run.duration for p, run, _ in runs)
    assert expected.model.duration[through] == pytest.approx(mean)
    assert sorted(run.turned for _, run, _ in runs) == [False, True]
    plain = env_of(TINY, plan="true_expected", door_shut_p=0.0, slow_speed=1.0)
    np.testing.assert_allclose(plain.model.duration, floor.model.duration)


def test_the_deep_env_reports_the_worlds_optimum() -> None:
    env = DeepNavEnv(parse_map(TINY), max_via=6, grid_size=16, door_shut_p=0.4, slow_speed=0.3)
    world = env.worlds[0]
    assert world is not None
    env.reset(seed=1)
    done, info = False, {}
    while not done:
        _, _, terminated, truncated, info = env.step(int(np.flatnonzero(env.action_masks())[0]))
        done = terminated or truncated
    assert info["shortest_duration"] == pytest.approx(world.exact.durations(GAMMA)[0])
    encoded = env.encoded_model()  # as planned: no door seen, whatever this episode saw
    shut = grid_channels(False, True).index("door_shut")
    assert all(obs["grid"][shut].max() == 0 for obs in encoded.observations)


def test_styled_map_lists_of_a_config_may_be_furnished() -> None:
    from ugrl.deep.run_config import StyledMapsConfig

    spec = {"styles": ["blocks"], "count": 2, "size_range": (24, 30)}
    plain = StyledMapsConfig.model_validate(spec).maps(12)
    world = StyledMapsConfig.model_validate({**spec, "doors": 2, "rugs": 1}).maps(12)
    assert not any(m.has_world for m in plain) and all(m.slow.any() for m in world)
    assert [m.name for m in world] == [f"{m.name}-world" for m in plain]
    assert all((w.walls == p.walls).all() for w, p in zip(world, plain, strict=True))
