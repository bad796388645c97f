"""Zones in maps: the ':' cells of the file format, their rules, their drawing and the deep
env's zone channel (absent without a zone, so older configs and checkpoints are unchanged)."""

from __future__ import annotations

import numpy as np
import pytest

from envs.deep_nav import GRID_CHANNELS, ZONE_CHANNEL, DeepNavEnv
from envs.maps import GridMap, MapError, default_map, format_map, parse_map, validate
from envs.rendering import ZONE, render_ansi, render_rgb
from tests.test_rule_users import TINY


def test_zone_cells_parse_format_and_round_trip() -> None:
    gmap = parse_map(TINY, "tiny.txt")
    assert gmap.zones.dtype == np.bool_ and gmap.zones.shape == gmap.shape
    assert {tuple(c) for c in np.argwhere(gmap.zones)} == {
        (r, c) for r in range(4, 7) for c in range(7, 10)
    }
    assert not gmap.walls[gmap.zones].any()  # zone cells are free floor
    again = parse_map(format_map(gmap))
    assert np.array_equal(again.zones, gmap.zones) and np.array_equal(again.walls, gmap.walls)
    assert ":::" in format_map(gmap)
    assert not default_map().has_zone and not default_map().zones.any()
    with pytest.raises(ValueError, match="read-only"):
        gmap.zones[1, 1] = True


def test_the_parser_stays_strict() -> None:
    bad = TINY.replace("#......:::......#", "#......:x:......#", 1)
    with pytest.raises(MapError, match=r"tiny.txt:14: unknown grid symbol 'x' at row 4, column 8"):
        parse_map(bad, "tiny.txt")


def test_a_zone_on_a_wall_or_of_another_shape_is_refused() -> None:
    gmap = parse_map(TINY)
    zones = np.zeros(gmap.shape, dtype=bool)
    zones[0, 0] = True
    on_wall = GridMap("z", gmap.walls, gmap.via_points, gmap.start, gmap.goal, zones=zones)
    with pytest.raises(MapError, match=r"zone cell \(0, 0\) is a wall"):
        validate(on_wall)
    wrong = GridMap("z", gmap.walls, gmap.via_points, "start", "goal", zones=np.ones((3, 3), bool))
    with pytest.raises(MapError, match="zones must be a bool array of the grid's shape"):
        validate(wrong)


def test_zones_are_drawn() -> None:
    gmap = parse_map(TINY)
    image = render_rgb(gmap, scale=4)
    assert tuple(image[5 * 4 + 1, 8 * 4 + 1]) == ZONE  # a zone cell's pixel
    assert tuple(image[1 * 4 + 1, 1 * 4 + 1]) != ZONE
    assert render_ansi(gmap).splitlines()[4] == "#......:::......#"


def test_the_deep_grid_has_a_zone_channel_only_when_a_map_has_a_zone() -> None:
    zoned = parse_map(TINY)
    plain = DeepNavEnv(default_map(), max_via=12, grid_size=16)
    assert plain.observation_space["grid"].shape == (len(GRID_CHANNELS), 16, 16)
    assert plain.reset(seed=0)[0]["grid"].shape[0] == len(GRID_CHANNELS)
    env = DeepNavEnv(zoned, max_via=8, grid_size=17)  # 17: one block per column
    obs = env.reset(seed=0)[0]["grid"]
    assert env.zone_channel and obs.shape == (len(GRID_CHANNELS) + 1, 17, 17)
    zone = obs[len(GRID_CHANNELS)]
    assert zone.max() == 255 and (zone > 0).sum() >= 9  # the 3x3 zone, resampled 11 -> 17 rows
    assert zone[:, :6].sum() == 0  # nothing left of column 6
    # the setting overrides the default; the other channels are the same either way
    old = DeepNavEnv(zoned, max_via=8, grid_size=17, zone_channel=False)
    assert old.observation_space["grid"].shape == (len(GRID_CHANNELS), 17, 17)
    np.testing.assert_array_equal(old.reset(seed=0)[0]["grid"], obs[: len(GRID_CHANNELS)])
    mixed = DeepNavEnv([default_map(), zoned], max_via=12, grid_size=16)
    assert mixed.zone_channel and mixed.reset(options={"map": 0})[0]["grid"][-1].sum() == 0
    assert ZONE_CHANNEL == "zone"


def test_a_checkpoint_observed_without_zones_is_refused_on_a_zoned_run(tmp_path) -> None:
    from tests.test_deep_learner import deep_config
    from ugrl.config import ConfigError, MapConfig, RunConfig
    from ugrl.deep.build import make_agent, make_vec_env
    from ugrl.deep.build_guided import deep_run_config, start_from

    configs, agents = [], []
    for name, text in (("zoned", TINY), ("plain", TINY.replace(":::", "..."))):
        (tmp_path / f"{name}.txt").write_text(text)
        run = deep_config(RunConfig(map=MapConfig(path=tmp_path / f"{name}.txt")))
        configs.append(deep_run_config(run, True, 1.0))
        agents.append(make_agent(configs[-1], make_vec_env(configs[-1], [parse_map(text)])))
    agent, trained = agents
    with pytest.raises(ConfigError, match=r"set learner\.deep\.env\.zone_channel: false"):
        start_from(agent, trained, "learner.deep.checkpoint RUN")
