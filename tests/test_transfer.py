"""``ugrl transfer``: a user guides the robot over new maps in turn, then none."""

from __future__ import annotations

import json
from pathlib import Path

import numpy as np
import pytest
import torch as th
import yaml

from ugrl.cli import main

CONFIG = {
    "seed": 0,
    "env": {"max_options": 30, "random_start": True},
    "learner": {
        "gamma": 0.99,
        "alpha": 1.0,
        "epsilon": 0.3,
        "deep": {
            "agent": {
                "learning_rate": 0.002,
                "buffer_size": 5000,
                "learning_starts": 20,
                "batch_size": 32,
                "target_update_interval": 50,
                "features_dim": 32,
                "value_iteration": True,
                "graph_rounds": 0,
                "grid_encoder": False,
            },
            "env": {"max_via": 16, "grid_size": 16, "option_graph": True, "option_paths": True},
        },
    },
    "user": {"kind": "prefer_primitive", "dislike": "line"},
    "transfer": {
        "maps": [{"generate": {"size": 24, "seed": 3}}, {"generate": {"size": 24, "seed": 5}}],
        "episodes_per_map": 4,
        "zero_shot_maps": [{"generate": {"size": 24, "seed": 7}}],
    },
}

PER_MAP = {
    "map",
    "interventions",
    "disliked",
    "disliked_ceiling",
    "value_kept",
    "success",
    "loops",
    "task_error",
    "r_user_disliked",
    "r_user_accepted",
}
ZERO_SHOT = PER_MAP - {"interventions"}
FAMILY_MAP = str(Path(__file__).resolve().parents[1] / "envs" / "maps" / "styled" / "cave_walk.txt")


pytestmark = pytest.mark.usefixtures("one_torch_thread")


def _run(tmp_path: Path, config: dict, learners: list[str]) -> dict:
    path = tmp_path / "transfer.yaml"
    path.write_text(yaml.safe_dump(config))
    out = tmp_path / "out"
    assert main(["transfer", str(path), "--out", str(out), "--learner", *learners]) == 0
    assert (out / "figure.png").stat().st_size > 1000
    return json.loads((out / "metrics.json").read_text())


def test_every_metric_for_both_kinds_and_the_rule_carries_over(tmp_path: Path) -> None:
    family = {**CONFIG["transfer"], "zero_shot_family": [{"path": FAMILY_MAP}]}
    metrics = _run(tmp_path, {**CONFIG, "transfer": family}, ["tabular", "deep"])
    for kind in ("tabular", "deep"):
        data = metrics["learners"][kind]
        assert [set(row) for row in data["per_map"]] == [PER_MAP, PER_MAP]
        held_out = ["zero_shot", "untrained", "zero_shot_family", "untrained_family"]
        if kind == "deep":  # the planner prior alone, beside what learning adds
            held_out += ["prior", "prior_family"]
        for key in held_out:
            assert [set(row) for row in data[key]] == [ZERO_SHOT], key
        assert data["zero_shot_family"][0]["map"] == "cave_walk-32x32-s24"
        for row in data["per_map"] + data["zero_shot"] + data["zero_shot_family"]:
            assert row["value_kept"] >= 1 - 0.5 / 0.6 - 1e-9 or row["success"] < 1
            assert 0 <= row["disliked_ceiling"] <= 1 and 0 <= row["disliked"] <= 1
        assert sum(row["interventions"] for row in data["per_map"]) > 0
    deep = metrics["learners"]["deep"]
    # no line option was ever discouraged on the zero-shot map: what it avoids, it carried
    assert deep["zero_shot"][0]["disliked"] <= deep["untrained"][0]["disliked"] - 0.3
    assert deep["zero_shot"][0]["loops"] == 0


def test_a_fresh_table_practises_the_task_then_settles_on_the_commands(tmp_path: Path) -> None:
    """With practice its Q_T is the exact one the guarantee is stated for; the row measured
    right after the user is kept beside the settled one."""
    transfer = {
        **CONFIG["transfer"],
        "tabular_practice_episodes": 600,
        "tabular_settle_episodes": 20,
    }
    metrics = _run(tmp_path, {**CONFIG, "transfer": transfer}, ["tabular"])
    data = metrics["learners"]["tabular"]
    assert metrics["tabular_practice_episodes"] == 600
    for row in data["per_map"] + data["zero_shot"]:
        assert set(row["after_user"]) == {"disliked", "value_kept", "success", "loops"}
        assert row["task_error"] < 1e-9
        assert row["loops"] == 0 and row["value_kept"] >= 1 - 0.5 / 0.6
    assert sum(row["interventions"] for row in data["per_map"]) > 0


def test_no_one_watching_leaves_the_reward_network_as_it_was() -> None:
    """On a map with no user the deep reward net is not refit (its fit would teach it a zero
    user reward in every state the robot visits there); the critics still learn."""
    from envs.users import NoUser
    from ugrl.config import RunConfig
    from ugrl.experiments.common import carry
    from ugrl.experiments.transfer import _setup, unwatched

    config = RunConfig.model_validate(CONFIG)
    assert config.transfer is not None and config.user is not None
    guided = _setup(config, "deep", config.transfer.maps[0], 0)
    guided.train(config.user.build(0), range(8))
    assert len(guided.learner.agent.commands) > 0

    def held_out_weights(watched: bool) -> tuple[dict[str, th.Tensor], dict[str, th.Tensor]]:
        setup = _setup(config, "deep", config.transfer.zero_shot_maps[0], 1)
        carry(setup, guided)
        if not watched:
            unwatched(setup)
        setup.train(NoUser(), range(8))
        agent = setup.learner.agent
        assert agent.num_timesteps > guided.learner.agent.num_timesteps + 10
        return agent.reward_net.state_dict(), agent.q_net.state_dict()

    before = guided.learner.agent.reward_net.state_dict()
    reward, critic = held_out_weights(watched=False)
    assert all(th.equal(before[k], reward[k]) for k in before)
    refit, _ = held_out_weights(watched=True)
    assert not all(th.equal(before[k], refit[k]) for k in before)
    q_before = guided.learner.agent.q_net.state_dict()
    assert not all(th.equal(q_before[k], critic[k]) for k in q_before)


def test_a_plugin_user_guides_the_sequence(tmp_path: Path) -> None:
    plugin = Path(__file__).resolve().parents[1] / "configs" / "plugins" / "hallway_shy.py"
    config = {
        **CONFIG,
        "user": {"kind": "plugin", "path": str(plugin), "class": "HallwayShyUser"},
        "transfer": {**CONFIG["transfer"], "episodes_per_map": 2},
    }
    metrics = _run(tmp_path, config, ["tabular"])
    assert metrics["user"]["kind"] == "plugin"
    assert len(metrics["learners"]["tabular"]["per_map"]) == 2


def test_a_config_without_a_transfer_section_is_refused(
    tmp_path: Path, capsys: pytest.CaptureFixture[str]
) -> None:
    config = {k: v for k, v in CONFIG.items() if k != "transfer"}
    path = tmp_path / "no_transfer.yaml"
    path.write_text(yaml.safe_dump(config))
    assert main(["transfer", str(path), "--out", str(tmp_path / "out")]) == 2
    assert "needs a transfer: section" in capsys.readouterr().err


def test_the_deep_peers_run_the_same_sequence(tmp_path: Path) -> None:
    config = {**CONFIG, "transfer": {**CONFIG["transfer"], "episodes_per_map": 2}}
    peers = ["deep_unbounded", "deep_tamer", "deep_advise"]
    metrics = _run(tmp_path, config, peers)
    for peer in peers:
        data = metrics["learners"][peer]
        assert [set(row) for row in data["per_map"]] == [PER_MAP, PER_MAP]
        assert [set(row) for row in data["zero_shot"]] == [ZERO_SHOT]


def test_the_contrarian_plugin_discourages_every_proposal_up_to_its_patience() -> None:
    from envs.plugin_users import load_plugin_user
    from envs.rule_users import decision_at
    from envs.user_commands import Discourage
    from ugrl.config import RunConfig
    from ugrl.experiments.common import build_env

    plugin = Path(__file__).resolve().parents[1] / "configs" / "plugins" / "contrarian.py"
    user = load_plugin_user(plugin, "ContrarianUser", {"patience": 2})
    env = build_env(RunConfig())
    state, option = (int(v) for v in np.argwhere(env.model.mask)[0])
    decision = decision_at(env.gmap, env.model, state, option)
    said = [user.command(decision) for _ in range(3)]
    assert said[:2] == [Discourage(decision.proposed)] * 2 and said[2] is None


def test_the_back_and_forth_plugin_orders_the_robot_back_up_to_its_patience() -> None:
    from envs.plugin_users import load_plugin_user
    from envs.user_commands import ActionCommand
    from envs.users import Decision
    from ugrl.config import RunConfig
    from ugrl.experiments.common import build_env

    plugin = Path(__file__).resolve().parents[1] / "configs" / "plugins" / "back_and_forth.py"
    user = load_plugin_user(plugin, "BackAndForthUser", {"patience": 1})
    env = build_env(RunConfig())
    model = env.model
    a, option = (int(v) for v in np.argwhere(model.mask)[0])
    b = int(model.next_state[a, option])
    names = model.state_names

    def at(episode: int, state: int) -> Decision:
        proposed = model.action_name(int(np.flatnonzero(model.mask[state])[0]))
        return Decision(episode, 0, names[state], proposed, model, env.gmap)

    assert user.command(at(0, a)) is None  # nothing left yet
    back = user.command(at(0, b))
    assert isinstance(back, ActionCommand) and back.option.endswith(f"->{names[a]}")
    primitive = back.option.partition("->")[0]
    assert model.mask[b, model.action_index(primitive, names[a])]
    assert user.command(at(0, a)) is None  # patience spent
    assert user.command(at(1, b)) is None  # a new episode: nothing left yet
