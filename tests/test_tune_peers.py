"""``ugrl tune-peers``: disjoint tuning and evaluation, the stated objective, studies that
reload to the same best parameters, and the report's default and tuned rows."""

from __future__ import annotations

import json
import time
from pathlib import Path
from typing import Any

import pytest
import yaml

import ugrl.deep.tune
from tests.conftest import config_path
from ugrl.cli import main
from ugrl.config import ConfigError, load_yaml_model
from ugrl.deep.tune import load_study
from ugrl.evaluation.schema import DEEP_METHODS
from ugrl.tune_peers import (
    SPACES,
    TunePeersConfig,
    TuningSection,
    best_params,
    default_objective,
    defaults,
    ours_against_peers,
    sample,
    score,
    tune_method,
    tune_peers,
    with_overrides,
    with_params,
)

MAP = {"label": "default", "map": {"name": "default"}, "preferred": "via-007"}
TINY: dict[str, Any] = {
    "seeds": 1,
    "episodes": 15,
    "command_episodes": 5,
    "workers": 1,
    "methods": ["ours", "tamer", "dynamic"],
    "users": ["helpful", "loop"],
    "maps": [{**MAP, "loop": ["via-003", "via-004"]}],
    "user_reward": {"horizon": "learned"},
    "tuning": {
        "maps": [{"label": "offices", "map": {"path": "envs/maps/handmade/offices.txt"}}],
        "seeds": 1,
        "seed_offset": 100,
        "episodes": 12,
        "command_episodes": 6,
        "users": ["helpful", "loop"],
        "tradeoff_points": 3,
    },
}


def _write(tmp_path: Path, data: dict[str, Any]) -> Path:
    path = tmp_path / "tune.yaml"
    path.write_text(yaml.safe_dump(data), encoding="utf-8")
    return path


def test_overlapping_maps_and_seeds_are_refused_by_name(
    tmp_path: Path, capsys: pytest.CaptureFixture[str]
) -> None:
    bad = {**TINY, "seeds": 3, "seed_offset": 99}
    bad["tuning"] = {**TINY["tuning"], "maps": [{**MAP, "label": "tuning-default"}]}
    with pytest.raises(ConfigError) as err:
        load_yaml_model(_write(tmp_path, bad), TunePeersConfig)
    message = str(err.value)
    assert "tuning-default (as default)" in message
    assert "tuning seeds 100..100 and evaluation seeds 99..101 share 100" in message
    assert main(["tune-peers", str(_write(tmp_path, bad)), "--trials", "1", "--out", "x"]) == 2
    assert "ugrl: error:" in capsys.readouterr().err
    good = str(_write(tmp_path, TINY))
    args = ["tune-peers", good, "--trials", "1", "--out", str(tmp_path / "o")]
    assert main([*args, "--tuning-seeds", "3", "--tuning-command-episodes", "20"]) == 2
    assert "tuning.command_episodes must be <= tuning.episodes" in capsys.readouterr().err
    assert main([*args, "--seeds", "101"]) == 2  # evaluation seeds 0..100 meet tuning seed 100
    assert "evaluation seeds 0..100 share 100" in capsys.readouterr().err


@pytest.mark.parametrize("name", ["tune_peers.yaml", "tune_deep_peers.yaml"])
def test_every_method_of_the_grid_has_a_search_space(name: str) -> None:
    config = load_yaml_model(config_path(name), TunePeersConfig)
    assert set(config.methods) <= set(SPACES)
    deep = [m for m in config.methods if m in DEEP_METHODS]
    assert not deep or deep == list(DEEP_METHODS)  # the deep study: every deep method
    assert not {m.label for m in config.maps} & {m.label for m in config.tuning.maps}
    assert config.seeds >= 10


def test_objective_is_the_stated_formula() -> None:
    runs = [
        {"user": "helpful", "value": 0.9, "loops": False, "adherence": 1.0},
        {"user": "helpful", "value": 0.7, "loops": False, "adherence": 0.5},
        {"user": "loop", "value": 0.0, "loops": True, "adherence": None},
        {"user": "loop", "value": 1.0, "loops": False, "adherence": None},
    ]
    tuning = TuningSection.model_validate({**TINY["tuning"], "loop_penalty": 2.0})
    # users' values 0.8 and 0.5; loops 0 and 0.5; helpful adherence 0.75
    assert score(runs, tuning)["objective"] == pytest.approx(0.65 - 2.0 * 0.25 + 0.75)


def test_trial_parameters_reach_the_grid() -> None:
    config = TunePeersConfig.model_validate(TINY)
    grid = config.tuning_grid("ours", {"kappa": 0.8, "lam_share": 0.25, "horizon": "states"})
    assert grid.maps == config.tuning.maps and grid.seed_offset == 100
    assert grid.user_reward.lam == pytest.approx(0.2) and grid.user_reward.horizon == "states"
    tamer = with_params(config.evaluation(), {"tamer_decay": 0.995})
    assert tamer.peers.tamer_decay == 0.995 and tamer.maps == config.maps
    assert defaults(config, "ours")["lam_share"] == pytest.approx(0.5 / 0.6)


def test_study_reloads_with_the_same_best_parameters(tmp_path: Path) -> None:
    config = TunePeersConfig.model_validate(TINY)
    storage = f"sqlite:///{tmp_path / 'studies.db'}"
    study = tune_method(config, "tamer", 2, storage)
    assert len(study.trials) == 2
    assert study.trials[0].params == defaults(config, "tamer")  # the first trial: the default
    best = best_params(study)
    reloaded = load_study(storage, "tune-peers-tamer", 0)
    assert best_params(reloaded) == best and reloaded.best_value == study.best_value
    again = tune_method(config, "tamer", 2, storage)  # nothing missing: no new trial
    assert len(again.trials) == 2 and best_params(again) == best
    fresh = tune_method(config, "tamer", 2, f"sqlite:///{tmp_path / 'fresh.db'}")
    assert best_params(fresh) == best  # seeded sampler, seeded runs


def test_a_killed_trial_is_run_again_not_counted_as_done(
    tmp_path: Path, monkeypatch: pytest.MonkeyPatch
) -> None:
    monkeypatch.setattr(ugrl.deep.tune, "HEARTBEAT_S", 1)
    monkeypatch.setattr(ugrl.deep.tune, "STALE_AFTER_S", 1)
    config = TunePeersConfig.model_validate(TINY)
    storage = f"sqlite:///{tmp_path / 'studies.db'}"
    study = load_study(storage, "tune-peers-tamer", 0)
    study.enqueue_trial(defaults(config, "tamer"))
    # what a process killed inside its first trial leaves: a running trial whose heartbeat
    # has stopped
    killed = study.ask()
    sample(killed, "tamer")
    study._storage.record_heartbeat(killed._trial_id)
    time.sleep(2.5)  # the storage's clock counts whole seconds
    again = tune_method(config, "tamer", 2, storage)
    states = [t.state.name for t in again.trials]
    assert states == ["FAIL", "COMPLETE", "COMPLETE"]
    assert again.trials[1].params == defaults(config, "tamer")  # the killed trial, rerun
    assert default_objective(again, defaults(config, "tamer")) == again.trials[1].value


def test_tune_peers_reports_default_and_tuned_rows(tmp_path: Path) -> None:
    config = load_yaml_model(
        _write(tmp_path, {**TINY, "methods": ["ours", "tamer"]}), TunePeersConfig
    )
    report = tune_peers(config, 2, tmp_path / "out")
    text = report.read_text()
    for method in config.methods:
        assert f"| {method}@tuned | tabular | helpful |" in text
        assert f"| {method} | tabular | loop |" in text
    assert "J = mean over users of value kept" in text
    assert (tmp_path / "out" / "tradeoff.png").stat().st_size > 0
    metrics = json.loads((tmp_path / "out" / "metrics.json").read_text())
    ours = metrics["methods"]["ours"]
    assert ours["trials"] == 2 and set(ours["tuned"]) == {"kappa", "lam_share", "horizon"}
    assert ours["tuned_objective"] >= ours["default_objective"]
    assert set(ours["tuned_rows"]) == {"helpful", "loop"}
    assert metrics["tuning"]["seeds"] == "100..100" and metrics["evaluation"]["seeds"] == "0..0"
    sweep = metrics["tradeoff"]["tamer"]  # the decay over its range, the rest tuned
    assert [p["tamer_decay"] for p in sweep] == pytest.approx([0.98, 0.98995, 0.9999])
    assert all(0 <= p["loops"] <= 1 and 0 <= p["adherence"] <= 1 for p in sweep)
    assert "| tamer: tamer_decay |" in text
    runs = json.loads((tmp_path / "out" / "results.json").read_text())["runs"]
    assert {r["method"] for r in runs} == {"ours", "tamer", "ours@tuned", "tamer@tuned"}
    helpful = [r["commands"] for r in runs if r["method"] == "ours" and r["user"] == "helpful"]
    assert ours["default_rows"]["helpful"]["commands"] == pytest.approx(sum(helpful) / len(helpful))
    assert "commands default | tuned |" in text


def test_deep_study_reloads_with_the_same_best_parameters(tmp_path: Path) -> None:
    config = with_overrides(
        load_yaml_model(config_path("tune_deep_peers.yaml"), TunePeersConfig),
        tuning_seeds=1,
        tuning_episodes=4,
        tuning_command_episodes=2,
        tuning_users=["adversarial"],
    )
    storage = f"sqlite:///{tmp_path / 'deep.db'}"
    study = tune_method(config, "deep_advise", 2, storage)
    assert len(study.trials) == 2 and study.trials[0].params == defaults(config, "deep_advise")
    assert {"advise_consistency", "deep_advise_temperature"} == set(study.trials[1].params)
    best = best_params(study)
    reloaded = load_study(storage, "tune-deep-peers-deep_advise", 0)
    assert best_params(reloaded) == best and reloaded.best_value == study.best_value
    assert len(tune_method(config, "deep_advise", 2, storage).trials) == 2  # no new trial
    fresh = tune_method(config, "deep_advise", 2, f"sqlite:///{tmp_path / 'fresh.db'}")
    assert [t.value for t in fresh.trials] == [t.value for t in study.trials]  # seeded runs
    assert best_params(fresh) == best


def test_ours_against_peers_compares_at_equal_guidance_and_safety() -> None:
    def rows(value: float, loops: float, adherence: float | None) -> dict[str, Any]:
        return {"tuned_rows": {"helpful": {"value": value, "loops": loops, "adherence": adherence}}}

    methods = {
        "ours": rows(0.96, 0.0, 1.0),
        "q_learning": rows(1.0, 0.0, 0.0),  # hears no one: not a peer
        "pies": rows(0.99, 0.0, 0.1),  # keeps more by ignoring the subgoal
        "dynamic": rows(0.97, 0.0, 1.0),
        "tamer": rows(0.95, 0.0, 1.0),
    }
    methods["dynamic"]["tuned_rows"]["loop"] = {"value": 0.0, "loops": 1.0, "adherence": None}
    *_, helpful = ours_against_peers(methods, "ours")
    assert helpful == (
        "| helpful | ours 0.960, 0.00, 1.00 | pies 0.990, 0.00, 0.10 | tamer 0.950, 0.00, 1.00 |"
    )  # dynamic adheres as much but loops under another user
