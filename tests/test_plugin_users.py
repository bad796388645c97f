"""Users from the user's own code (envs.plugin_users, user: {kind: plugin, ...}): the example
plugin runs, and every way a plugin goes wrong is a ``ugrl: error:`` naming its file and line
that loses nothing a run already wrote."""

import json
from pathlib import Path

import numpy as np
import pytest
import yaml

from algos.guided import run_episode
from envs.command_log import read_command_log
from envs.plugin_users import PluginError, PluginUser, load_plugin_user
from envs.user_commands import Discourage, Subgoal
from envs.users import Decision
from tests.conftest import config_path
from ugrl.cli import main
from ugrl.config import CONFIG_DIR, RunConfig, load_yaml_model
from ugrl.experiments.common import build_setup

EXAMPLE = Path(config_path("plugins/hallway_shy.py"))


def example_user(args: dict[str, object]) -> dict[str, object]:
    return {"kind": "plugin", "path": str(EXAMPLE), "class": "HallwayShyUser", "args": args}


def test_the_example_plugin_guides_a_tabular_run_on_the_default_map(tmp_path: Path) -> None:
    path = tmp_path / "run.yaml"
    path.write_text(yaml.safe_dump({"user": example_user({"min_col": 10, "patience": 2})}))
    config = load_yaml_model(path, RunConfig)
    assert config.user is not None and config.user.kind == "plugin"
    setup = build_setup(config)
    user = config.user.build(0)
    seen: list[tuple[Decision, object]] = []

    class Spy:
        def command(self, decision: Decision) -> object:
            answer = user.command(decision)
            seen.append((decision, answer))
            return answer

    for episode in range(5):
        run_episode(setup.env, setup.learner, Spy(), setup.learner, episode)  # type: ignore[arg-type]
    commands = [(d, c) for d, c in seen if c is not None]
    assert commands, "the hallway is on the default map's shorter route"
    for decision, command in commands:
        assert isinstance(command, Discourage)  # no `instead`: it only discourages
        assert decision.path[:, 1].min() < 10  # the path it answered enters the strip
    for episode in range(5):  # patience: at most 2 commands an episode
        assert sum(d.episode == episode for d, _ in commands) <= 2
    quiet = [d for d, c in seen if c is None and d.path[:, 1].min() >= 10]
    assert quiet, "options that keep out of the strip are left alone"


def test_the_decision_carries_what_a_person_sees() -> None:
    setup = build_setup(RunConfig())
    model, gmap = setup.model, setup.env.gmap
    state = model.start
    option = int(np.flatnonzero(model.mask[state])[0])
    decision = Decision(3, 4, "start", model.action_name(option), model, gmap)
    assert decision.map is gmap and decision.robot_cell == gmap.via_points["start"]
    assert f"{decision.primitive}->{decision.target}" == decision.proposed
    assert np.array_equal(decision.path, model.paths[(state, option)])
    assert decision.path.ndim == 2 and decision.path.shape[1] == 2
    assert (decision.episode, decision.step, decision.model) == (3, 4, model)
    # every path from the start (column 20) enters columns < 21; via-007 (column 42) does not
    shy = load_plugin_user(EXAMPLE, "HallwayShyUser", {"min_col": 21, "instead": "via-007"})
    assert shy.command(decision) == Subgoal("via-007")


BAD = {
    "no_class.py": ("class Other:\n    def command(self, decision):\n        return None\n", 0),
    "no_command.py": ("import math\n\n\nclass Shy:\n    pass\n", 4),
    "import_fails.py": ("x = 1\nraise RuntimeError('no robot here')\n", 2),
    "init_fails.py": (
        "class Shy:\n    def __init__(self, margin):\n        self.m = 1 / 0\n\n"
        "    def command(self, decision):\n        return None\n",
        3,
    ),
}


def astro_config(tmp_path: Path, user: dict[str, object]) -> Path:
    data = yaml.safe_load((CONFIG_DIR / "astro.yaml").read_text())
    data["astro"].update({"practice_episodes": 5, "repetitions": 2})
    data["user"] = user
    path = tmp_path / f"astro-{len(list(tmp_path.iterdir()))}.yaml"
    path.write_text(yaml.safe_dump(data))
    return path


def test_bad_plugins_are_clear_errors_and_lose_no_log(tmp_path: Path, capsys) -> None:
    out = tmp_path / "out"
    good = astro_config(tmp_path, example_user({"min_col": 9, "instead": "via-004"}))
    assert main(["reproduce", "astro", "--config", str(good), "--out", str(out)]) == 0
    metrics = yaml.safe_load((out / "metrics.json").read_text())
    assert metrics["user"] == "plugin" and all(n > 0 for n in metrics["repetition_interventions"])
    before = {p.name: p.read_bytes() for p in out.iterdir()}
    capsys.readouterr()

    def fails(user: dict[str, object]) -> str:
        config = astro_config(tmp_path, user)
        code = main(["reproduce", "astro", "--config", str(config), "--out", str(out), "--force"])
        err = capsys.readouterr().err
        assert code == 2 and err.startswith("ugrl: error:"), err
        return err

    missing = tmp_path / "missing.py"
    assert f"{missing}: no such plugin file" in fails(
        {"kind": "plugin", "path": str(missing), "class": "Shy"}
    )
    for name, (source, line) in BAD.items():
        file = tmp_path / name
        file.write_text(source)
        err = fails({"kind": "plugin", "path": str(file), "class": "Shy", "args": {"margin": 1}})
        where = f"{file.resolve()}:{line}:" if line else f"{file.resolve()}:"
        assert where in err, err
    assert "defines no class 'Shy' (user.class; classes there: Other)" in fails(
        {"kind": "plugin", "path": str(tmp_path / "no_class.py"), "class": "Shy"}
    )
    data = yaml.safe_load((CONFIG_DIR / "paper.yaml").read_text())
    (tmp_path / "paper.yaml").write_text(yaml.safe_dump({**data, "user": {"kind": "avoid_zone"}}))
    code = main(
        [
            "reproduce",
            "subgoal",
            "--config",
            str(tmp_path / "paper.yaml"),
            "--out",
            str(out),
            "--force",
        ]
    )
    assert code == 2 and "the subgoal experiment has its own user" in capsys.readouterr().err
    # nothing was written: the folder holds the good run's files, byte for byte
    assert {p.name: p.read_bytes() for p in out.iterdir()} == before

    # an exception inside command(): raised at the plugin's line, mid-run; the command log
    # keeps every record (the good run's, then this run's first run) and its chain holds
    raises = tmp_path / "raises.py"
    raises.write_text(
        "class Shy:\n    def command(self, decision):\n"
        "        if decision.episode > 0:\n            raise KeyError(decision.state)\n"
    )
    err = fails({"kind": "plugin", "path": str(raises), "class": "Shy"})
    assert f"{raises.resolve()}:4: Shy.command raised KeyError" in err
    log = (out / "commands.jsonl").read_bytes()
    assert log.startswith(before["commands.jsonl"]) and len(log) > len(before["commands.jsonl"])
    assert len(read_command_log(out / "commands.jsonl")) > 0
    assert (out / "metrics.json").read_bytes() == before["metrics.json"]


def test_a_command_that_returns_no_command_is_an_error(tmp_path: Path) -> None:
    file = tmp_path / "wrong.py"
    file.write_text("class Shy:\n    def command(self, decision):\n        return 'left'\n")
    user = load_plugin_user(file, "Shy")
    setup = build_setup(RunConfig())
    with pytest.raises(PluginError, match=r"wrong.py:1: Shy.command returned 'left'"):
        run_episode(setup.env, setup.learner, user, setup.learner, 0)


def test_ugrl_train_and_evaluate_take_a_plugin_user(tmp_path: Path) -> None:
    from ugrl.deep.build import make_user
    from ugrl.deep.run_config import DeepRunConfig
    from ugrl.evaluation.runs import run_one
    from ugrl.evaluation.schema import EvalConfig

    plugin = example_user({"min_col": 10, "patience": 1})
    deep = DeepRunConfig.model_validate({"maps": {"train": [{"name": "default"}]}, "user": plugin})
    assert isinstance(make_user(deep.user, 0), PluginUser)
    for user in (plugin, {"kind": "avoid_zone", "patience": 2}):  # a run folder's saved config
        config = DeepRunConfig.model_validate(
            {"maps": {"train": [{"name": "default"}]}, "user": user}
        )
        saved = json.loads(config.model_dump_json())
        assert saved["user"] == {**saved["user"], **user}  # as written: `class`, not a renamed key
        assert DeepRunConfig.model_validate(saved) == config
    config = EvalConfig.model_validate(
        {
            "seeds": 1,
            "episodes": 6,
            "command_episodes": 3,
            "methods": ["ours"],
            "users": ["none"],
            "custom_users": {"hallway": plugin},
        }
    )
    assert config.user_labels == ["none", "hallway"]
    record = run_one(config, 0, "ours", "hallway", 0)
    assert record["user"] == "hallway" and 1 <= record["commands"] <= 3  # patience 1, 3 episodes
    with pytest.raises(ValueError, match="a built-in user's name"):
        EvalConfig.model_validate({"custom_users": {"noisy": plugin}})
