"""``ugrl live --maps``: a person guides the robot on one map after another, the deep
learner's networks carried over, the page told how many commands each map took."""

from __future__ import annotations

import json
from pathlib import Path

import pytest
import torch as th

from envs.user_commands import CommandError
from tests.test_live import Scripted, _deep
from ugrl.config import GeneratedMapConfig, MapConfig, RunConfig
from ugrl.live.replay import ReplayError, replay_session
from ugrl.live.server import handle_message
from ugrl.live.session import LOG_NAME, SESSION_NAME, LiveSession

SECOND = MapConfig(generate=GeneratedMapConfig(size=24, seed=3))


@pytest.mark.parametrize("kind", ["tabular", "deep"])
def test_a_session_over_two_maps_counts_commands_per_map_and_replays(
    small_config: RunConfig, tmp_path: Path, kind: str
) -> None:
    config = _deep(small_config) if kind == "deep" else small_config
    session = LiveSession(config, tmp_path, pace=0, maps=[SECOND])
    script = Scripted(session)
    script.plan = {(0, 0): "discourage", (1, 0): "discourage", (1, 1): "discourage"}
    session.run_one()
    first = session.learner
    weights = (
        {k: v.clone() for k, v in first.agent.reward_net.state_dict().items()}
        if (kind == "deep")
        else None
    )
    handle_message(session, json.dumps({"type": "next_map"}))
    assert session.map_event()["name"] == "gen-24x24-s3"
    if kind == "deep":  # the reward net and the command data came along
        carried = session.learner.agent.reward_net.state_dict()
        assert all(th.equal(carried[k], v) for k, v in weights.items())
        assert session.learner.agent.commands.n_commands == first.agent.commands.n_commands
    else:
        assert not session.setup.bias.counts.any(), "the tabular learner starts afresh"
    session.run_one()
    status = session.status_event()
    assert status["map"] == 1
    assert [m["commands"] for m in status["maps"]] == [1, 2]
    record = json.loads((tmp_path / SESSION_NAME).read_text())
    assert [e["map"] for e in record["episodes"]] == [0, 1] and len(record["maps"]) == 2
    with pytest.raises(CommandError, match="last map"):
        session.next_map()
    result = replay_session(tmp_path / LOG_NAME)
    assert result.ok, result


def test_a_session_record_with_maps_out_of_order_is_refused(
    small_config: RunConfig, tmp_path: Path
) -> None:
    session = LiveSession(small_config, tmp_path, pace=0, maps=[SECOND])
    session.next_map()
    session.run_one()
    record = json.loads((tmp_path / SESSION_NAME).read_text())
    record["episodes"][0]["map"] = 5
    (tmp_path / SESSION_NAME).write_text(json.dumps(record))
    with pytest.raises(ReplayError, match=r"episodes\[0\]\.map"):
        replay_session(tmp_path / LOG_NAME)
