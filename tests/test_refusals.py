"""Experiments say what they refused: via points that no option reaches are refused when the
config is read (exit 2, named), a command refused at run time is in ``metrics.json`` and
makes ``ugrl reproduce`` exit 3, ``ugrl guarantee`` lists the via points it claims nothing
of, and map errors found after parsing (clearance, no option) name the file and line."""

from __future__ import annotations

import json
from pathlib import Path
from typing import Any

import pytest
import yaml

from algos.guided import run_episode
from algos.tabular import SMDPQLearner
from envs.maps import MapError, load_map
from envs.navigation import ViaPointNavEnv
from envs.users import NoUser
from tests.conftest import config_path
from ugrl.cli import PREMISE_FAILED, main
from ugrl.config import ConfigError, RunConfig
from ugrl.config_checks import load_config
from ugrl.experiments.common import premise_failed
from ugrl.experiments.loop import run_loop
from ugrl.experiments.subgoal import run_subgoal

DATA = Path(__file__).parent / "data"
PAPER = yaml.safe_load(Path(config_path("paper.yaml")).read_text(encoding="utf-8"))
QUICK = {
    "subgoal": {"train_episodes": 5, "after_episodes": 3},
    "loop": {"train_episodes": 5, "commanded_episodes": 1, "after_episodes": 3},
}

CLOSET = (DATA / "closet.txt").read_text(encoding="utf-8").removesuffix("\n")
"""A room with a walled-in closet: ``closet`` and ``closet2`` reach each other, nothing else."""


def _corridor(path: Path, vias: dict[str, int], width: int = 70) -> Path:
    """A 9-row corridor with via points at row 4 (name -> column); ``start`` to ``goal``.
    Header lines 1-3, via point k (in order) on line 4 + k."""
    lines = ["name: corridor", "start: start", "goal: goal"]
    lines += [f"via: {name} 4 {col}" for name, col in vias.items()]
    lines.append("grid:")
    lines += ["#" * width] + ["#" + "." * (width - 2) + "#"] * 7 + ["#" * width]
    path.write_text("\n".join(lines) + "\n", encoding="utf-8")
    return path


def _config(tmp_path: Path, map_path: Path | None = None, **sections: Any) -> Path:
    data = json.loads(json.dumps(PAPER))
    for key, quick in QUICK.items():
        data[key].update(quick)
    if map_path is not None:
        data["map"] = {"path": str(map_path)}
    for key, value in sections.items():
        data[key].update(value)
    path = tmp_path / "run.yaml"
    path.write_text(yaml.safe_dump(data), encoding="utf-8")
    return path


def _unchecked(path: Path) -> RunConfig:
    """The config as the schema reads it, without the via-point check of ``load_config``:
    what an experiment meets at run time when a command is refused anyway."""
    return load_config(path, check_via_points=False)


# ------------------------------------------------------------------ refused at load


@pytest.mark.parametrize(
    ("sections", "named"),
    [
        ({"subgoal": {"subgoal": "via-999"}}, ["subgoal.subgoal: unknown via point 'via-999'"]),
        ({"subgoal": {"subgoal": "start"}}, ["subgoal.subgoal: 'start' is the map's start"]),
        ({"loop": {"loop": ["via-003", "via-998"]}}, ["loop.loop: unknown via point 'via-998'"]),
        ({"loop": {"loop": ["via-003", "via-005"]}}, ["loop.loop: 'via-005' is the goal"]),
        ({"loop": {"loop": ["via-003", "via-003"]}}, ["two different via points"]),
    ],
)
def test_unknown_or_impossible_via_points_are_refused_at_load(
    tmp_path: Path, sections: dict[str, Any], named: list[str]
) -> None:
    path = _config(tmp_path, **sections)
    with pytest.raises(ConfigError) as err:
        load_config(path)
    assert str(err.value).startswith(f"{path}: ")
    for text in named:
        assert text in str(err.value)


def test_via_points_no_route_reaches_are_refused_at_load_with_file_and_line(
    tmp_path: Path, capsys: pytest.CaptureFixture[str]
) -> None:
    closet = tmp_path / "closet.txt"
    closet.write_text(CLOSET + "\n", encoding="utf-8")
    path = _config(
        tmp_path, closet, subgoal={"subgoal": "closet"}, loop={"loop": ["mid", "closet"]}
    )
    out = tmp_path / "out"
    assert main(["reproduce", "subgoal", "--config", str(path), "--out", str(out)]) == 2
    err = capsys.readouterr().err
    assert err.startswith(f"ugrl: error: {path}: ")
    assert f"subgoal.subgoal: no route of options from 'start' to 'closet' ({closet}:7)" in err
    assert "loop.loop: no route of options from 'mid' to 'closet'" in err
    assert "env.option_range = 30" in err and "Traceback" not in err
    assert not out.exists(), "refused before anything is written"


def test_a_start_with_no_option_is_refused_at_load_naming_distance_and_range(
    tmp_path: Path,
) -> None:
    corridor = _corridor(tmp_path / "corridor.txt", {"start": 3, "near": 45, "goal": 65})
    path = _config(
        tmp_path, corridor, subgoal={"subgoal": "near"}, loop={"loop": ["near", "start"]}
    )
    with pytest.raises(ConfigError) as err:
        load_config(path)
    message = str(err.value)
    assert f"map: {corridor}:4: no applicable option at via point 'start'" in message
    assert "the nearest via point, 'near', is 42.0 cells away" in message
    assert "beyond env.option_range = 30" in message


def test_a_clearance_error_names_the_map_file_and_line(tmp_path: Path) -> None:
    tight = tmp_path / "tight.txt"
    _corridor(tight, {"start": 3, "near": 20, "goal": 40})
    tight.write_text(tight.read_text().replace("via: near 4 20", "via: near 1 20"))
    with pytest.raises(MapError, match=rf"^{tight}:5: via point 'near' at \(1, 20\) .*clearance"):
        ViaPointNavEnv(load_map(tight))
    with pytest.raises(ConfigError, match=rf"map: {tight}:5: via point 'near'"):
        load_config(_config(tmp_path, tight, subgoal={"subgoal": "near"}))


# ------------------------------------------------------------------ no option at run time


def test_no_applicable_option_names_the_via_point_distance_and_range(tmp_path: Path) -> None:
    corridor = _corridor(tmp_path / "corridor.txt", {"start": 3, "near": 45, "goal": 65})
    env = ViaPointNavEnv(load_map(corridor))
    learner = SMDPQLearner(env.model.mask, gamma=0.99, alpha=1.0, epsilon=0.0, seed=0)
    with pytest.raises(ValueError) as err:
        run_episode(env, learner, NoUser(), learner, 0)
    assert str(err.value) == (
        f"{corridor}:4: no applicable option at via point 'start': the nearest via point, "
        "'near', is 42.0 cells away (straight line), beyond env.option_range = 30"
    )


def test_random_starts_skip_via_points_with_no_option(tmp_path: Path) -> None:
    corridor = _corridor(
        tmp_path / "nook.txt", {"start": 3, "a": 20, "goal": 40, "nook": 100}, width=110
    )
    env = ViaPointNavEnv(load_map(corridor), random_start=True)
    nook = env.model.state_index("nook")
    assert env.model.stranded == (nook,)
    env.reset(seed=0)
    starts = {int(env.reset()[0]) for _ in range(200)}
    assert starts == {env.model.state_index("start"), env.model.state_index("a")}


# ------------------------------------------------------------------ refused at run time


def test_a_refused_subgoal_is_in_the_metrics_and_reproduce_exits_3(
    tmp_path: Path, capsys: pytest.CaptureFixture[str], monkeypatch: pytest.MonkeyPatch
) -> None:
    path = _config(tmp_path, subgoal={"subgoal": "start"})
    metrics = run_subgoal(_unchecked(path), tmp_path / "api")
    assert metrics == json.loads((tmp_path / "api" / "metrics.json").read_text())
    (refused,) = metrics["refused_commands"]
    assert refused["command"] == {"kind": "subgoal", "target": "start"}
    assert refused["state"] == "start" and "already is" in refused["reason"]
    assert "path_changed says nothing of it" in metrics["premise_failed"]

    monkeypatch.setattr("ugrl.config_checks._check_via_points", lambda config, path: None)
    argv = ["reproduce", "subgoal", "--config", str(path), "--out", str(tmp_path / "cli")]
    assert main(argv) == PREMISE_FAILED == 3
    assert "ugrl: premise failed: 1 command(s) refused" in capsys.readouterr().err
    assert main([*argv[:-1], str(tmp_path / "seeds"), "--seeds", "0", "1"]) == 3
    err = capsys.readouterr().err
    assert "seed 0: 1 command(s) refused" in err and "seed 1: " in err


def test_refused_loop_commands_are_in_the_metrics(tmp_path: Path) -> None:
    closet = tmp_path / "closet.txt"
    closet.write_text(CLOSET + "\n", encoding="utf-8")
    path = _config(tmp_path, closet, loop={"loop": ["mid", "closet"]})
    metrics = run_loop(_unchecked(path), tmp_path / "out")
    for key in ("refused_commands", "unbounded_refused_commands"):
        assert metrics[key], key
        assert all("no route from mid to closet" in r["reason"] for r in metrics[key])
    assert "the loop was not commanded as configured" in metrics["premise_failed"]


def test_an_accepted_run_claims_its_premise(small_config: RunConfig, tmp_path: Path) -> None:
    assert premise_failed([], "anything") is None
    assert small_config.subgoal is not None
    quick = small_config.model_copy(
        update={
            "subgoal": small_config.subgoal.model_copy(
                update={"train_episodes": 5, "after_episodes": 3}
            )
        }
    )
    metrics = run_subgoal(quick, tmp_path)
    assert metrics["refused_commands"] == [] and metrics["premise_failed"] is None


# ------------------------------------------------------------------ ugrl guarantee


def test_guarantee_lists_the_via_points_it_claims_nothing_of(
    tmp_path: Path, capsys: pytest.CaptureFixture[str]
) -> None:
    corridor = _corridor(tmp_path / "corridor.txt", {"start": 3, "near": 45, "goal": 65})
    assert main(["guarantee", str(_config(tmp_path, corridor))]) == 0
    out = capsys.readouterr().out
    assert "task value kept from every start but the 1 below: >= 0.1667" in out
    assert (
        f"  not claimed: {corridor}:4: no applicable option at via point 'start': the nearest "
        "via point, 'near', is 42.0 cells away (straight line), beyond env.option_range = 30"
    ) in out
    closet = tmp_path / "closet.txt"
    closet.write_text(CLOSET + "\n", encoding="utf-8")
    assert main(["guarantee", str(_config(tmp_path, closet))]) == 0
    out = capsys.readouterr().out
    assert "every start but the 2 below" in out
    assert f"{closet}:7: no route of options from via point 'closet' reaches the goal" in out
    assert main(["guarantee", config_path("paper.yaml")]) == 0
    assert "task value kept from every start: >= 0.1667" in capsys.readouterr().out


def test_smdp_guarantee_lists_states_with_no_option(
    tmp_path: Path, capsys: pytest.CaptureFixture[str]
) -> None:
    spec = {
        "gamma": 0.9,
        "lam": 0.1,
        "kappa": 0.6,
        "goal": "g",
        "options": [
            {"state": "a", "name": "go", "outcomes": [{"next": "g", "p": 1, "duration": 1}]},
            {"state": "a", "name": "trap", "outcomes": [{"next": "dead", "p": 1, "duration": 1}]},
        ],
    }
    path = tmp_path / "smdp.json"
    path.write_text(json.dumps(spec))
    assert main(["guarantee", "--smdp", str(path), "--json"]) == 0
    out = json.loads(capsys.readouterr().out)
    assert out["no_option"] == ["dead"] and out["uncovered"] == ["dead"]
    assert main(["guarantee", "--smdp", str(path)]) == 0
    assert "not claimed from 1 state(s) of optimal task value 0:\n  dead: no applicable option" in (
        capsys.readouterr().out
    )
