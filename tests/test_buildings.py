"""Building floors (envs.buildings), the hand-made building maps and the scale benchmark."""

from __future__ import annotations

import dataclasses
import importlib.util
import math
from importlib import resources
from pathlib import Path

import numpy as np
import pytest

from envs.buildings import (
    BUILDING_STYLES,
    MAX_VIA,
    building_maps,
    default_via,
    generate_building,
)
from envs.map_styles import goal_reachers
from envs.maps import VIA_MIN_WALL_DISTANCE, GridMap, load_map, parse_map
from envs.smdp import build_option_model
from envs.supervisor import SafetySupervisor
from ugrl.benchmark_scale import (
    QUICK,
    format_scale,
    growth_exponent,
    run_scale_benchmark,
    scale_points,
)

ROOT = Path(__file__).resolve().parents[1]
HANDMADE = Path(str(resources.files("envs") / "maps" / "handmade_building"))


def _fresh(style: str, side: int, seed: int, n_via: int | None = None) -> GridMap:
    """A floor drawn again, past the memo (determinism must not come from the cache)."""
    return generate_building.__wrapped__(style, side, side + 9, seed, n_via=n_via)


def _assert_safe_and_reachable(gmap: GridMap) -> None:
    distance = gmap.wall_distance()
    supervisor = SafetySupervisor(gmap.walls, 1.0)
    for name, cell in gmap.via_points.items():
        assert distance[cell] > VIA_MIN_WALL_DISTANCE, name
        assert supervisor.safe[cell], name
    model = build_option_model(gmap, clearance=1.0, option_range=30.0, speed=1.0)
    assert goal_reachers(model).all()
    assert model.start != model.goal


@pytest.mark.parametrize("style", BUILDING_STYLES)
def test_a_floor_is_deterministic_safe_and_its_goal_reachable_from_every_via_point(
    style: str,
) -> None:
    a, b = _fresh(style, 150, 3), _fresh(style, 150, 3)
    assert np.array_equal(a.walls, b.walls) and a.via_points == b.via_points
    assert (a.start, a.goal, a.name) == (b.start, b.goal, b.name)
    other = _fresh(style, 150, 4)
    assert not np.array_equal(a.walls, other.walls)
    assert a.shape == (150, 159)
    assert 45 <= len(a.via_points) <= default_via(150, 159) == 50
    _assert_safe_and_reachable(a)
    assert parse_map(_format(a)).via_points == a.via_points  # the file format round-trips


def _format(gmap: GridMap) -> str:
    from envs.maps import format_map

    return format_map(gmap)


def test_the_via_budget_is_kept_and_the_route_is_longer_than_one_option() -> None:
    from envs.smdp_values import greedy_rollout, task_q_values

    floor = _fresh("corridor_rooms", 150, 0, n_via=80)
    assert 72 <= len(floor.via_points) <= 80
    model = build_option_model(floor)
    route = greedy_rollout(model, task_q_values(model, 0.99), model.start, 0.99)
    assert route.reached_goal and len(route.actions) >= 5


def test_bad_arguments_are_refused_naming_them() -> None:
    with pytest.raises(ValueError, match="unknown building style 'castle'"):
        generate_building("castle", 150, 150, 0)
    with pytest.raises(ValueError, match="rows=40 outside"):
        generate_building("ward", 40, 150, 0)
    with pytest.raises(ValueError, match=f"n_via={MAX_VIA + 1} outside"):
        generate_building("ward", 150, 150, 0, n_via=MAX_VIA + 1)
    with pytest.raises(ValueError, match="via_range"):
        building_maps(["ward"], 1, (150, 160), (4, 300), 0)


def test_building_maps_draw_sizes_and_via_counts_from_the_seed() -> None:
    maps = building_maps(["wings", "open_plan"], 1, (150, 170), (20, 30), 7)
    again = building_maps(["wings", "open_plan"], 1, (150, 170), (20, 30), 7)
    assert [m.name for m in maps] == [m.name for m in again]
    for gmap in maps:
        assert all(150 <= side <= 170 for side in gmap.shape)
        assert len(gmap.via_points) <= 30
    assert [m.name.split("-")[0] for m in maps] == ["wings", "open_plan"]


def test_the_hand_made_building_maps_load_and_are_what_their_script_draws(tmp_path: Path) -> None:
    spec = importlib.util.spec_from_file_location(
        "draw", ROOT / "scripts" / "draw_building_maps.py"
    )
    assert spec is not None and spec.loader is not None
    script = importlib.util.module_from_spec(spec)
    spec.loader.exec_module(script)
    main = script.main
    files = sorted(HANDMADE.glob("*.txt"))
    assert len(files) == 5
    assert main(["--out", str(tmp_path)]) == 0
    for path in files:
        gmap = load_map(path)
        assert (tmp_path / path.name).read_text() == path.read_text(), path.name
        assert all(140 <= side <= 260 for side in gmap.shape)
        assert 64 <= len(gmap.via_points) <= MAX_VIA  # far more than any shipped max_via
        _assert_safe_and_reachable(gmap)


def test_a_fresh_option_model_equals_the_cached_one() -> None:
    floor = generate_building("ward", 150, 150, 1, n_via=20)
    cached, fresh = build_option_model(floor), build_option_model(floor, cached=False)
    assert fresh is not cached
    assert np.array_equal(fresh.mask, cached.mask)
    assert np.array_equal(fresh.duration, cached.duration)
    assert list(fresh.paths) == list(cached.paths)


def test_growth_exponent_recovers_a_power_law_and_ignores_what_is_not_a_number() -> None:
    x = [16, 64, 128, 256]
    assert growth_exponent(x, [3.0 * v**1.5 for v in x]) == pytest.approx(1.5)
    assert growth_exponent(x, [7.0] * 4) == pytest.approx(0.0, abs=1e-12)
    noisy = [2.0 * v * f for v, f in zip(x, (1.1, 0.9, 1.05, 0.95), strict=True)]
    assert growth_exponent(x, noisy) == pytest.approx(1.0, abs=0.1)
    assert growth_exponent(x, [1.0, math.nan, 0.0, 16.0]) == pytest.approx(1.0)  # 16->1, 256->16
    assert math.isnan(growth_exponent([16, 64], [1.0, math.nan]))
    assert math.isnan(growth_exponent([16, 16], [1.0, 2.0]))


def test_the_scale_benchmark_runs_at_a_tiny_size(tmp_path: Path) -> None:
    tiny = dataclasses.replace(
        QUICK, vias=(8, 12), via_side=50, sides=(50, 60), side_via=8, deep=False
    )
    assert scale_points(tiny) == [(8, 50), (12, 50), (8, 60)]
    results = run_scale_benchmark(tmp_path, tiny)
    rows = results["rows"]
    assert [(r["via_target"], r["side"]) for r in rows] == scale_points(tiny)
    for row in rows:
        assert row["via"] <= row["via_target"] and row["build_s"] > 0
        assert row["planning"]["reached"] and row["one_step"]["reached"]
        assert (
            row["low_gamma_exact"] and row["log10_value_start_low_gamma"] < row["log10_value_start"]
        )
        assert row["deep"]["status"] == "skipped"
    assert set(results["fits"]["option model build s"]) == {"via", "options", "side"}
    text = (tmp_path / "scale.md").read_text()
    assert text.strip() == format_scale(results)
    assert "growth exponent" in text and (tmp_path / "scale.json").is_file()


def test_the_building_config_validates_and_names_its_map_sources() -> None:
    from ugrl.config import ConfigError
    from ugrl.deep.run_config import DeepRunConfig, load_deep_config
    from ugrl.package_data import CONFIG_DIR

    config = load_deep_config(CONFIG_DIR / "deep_building.yaml")
    assert config.maps.train_building is not None and config.maps.held_out_building is not None
    assert (
        config.maps.train_building.via_range[1] <= 64 <= config.maps.held_out_building.via_range[0]
    )
    assert config.env.max_via >= 256
    data = config.model_dump(mode="json")
    data["maps"]["train_building"]["styles"] = ["castle"]
    with pytest.raises((ConfigError, ValueError), match="castle"):
        DeepRunConfig.model_validate(data)
