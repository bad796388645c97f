import json

import numpy as np
import pytest

from algos.guided import run_episode
from envs.command_log import CommandLog, read_command_log
from envs.user_commands import ActionCommand, CommandError, Discourage, Subgoal, command_from_dict
from envs.users import (
    Decision,
    LoopCommander,
    NoUser,
    PreferenceUser,
    RandomContradictoryUser,
    ReplayUser,
)
from ugrl.config import RunConfig, with_learner
from ugrl.experiments.common import build_setup

#: The deep agent at test size: it trains (and fits its reward net) within a few episodes.
DEEP_TEST_AGENT = {"learning_starts": 16, "batch_size": 16, "train_freq": 4, "features_dim": 16}


@pytest.fixture(params=["tabular", "deep"])
def guided_config(request: pytest.FixtureRequest, small_config: RunConfig) -> RunConfig:
    """The small paper config with each learner kind: the guided loop's tests run on both."""
    config = with_learner(small_config, request.param)
    deep = config.learner.deep.model_copy(
        update={"agent": {**config.learner.deep.agent, **DEEP_TEST_AGENT}}
    )
    return config.model_copy(update={"learner": config.learner.model_copy(update={"deep": deep})})


class Scripted:
    """Answers with a fixed command at given (episode, step)."""

    def __init__(self, commands: dict[tuple[int, int], object]) -> None:
        self.commands = commands
        self.seen: list[Decision] = []

    def command(self, decision: Decision):  # type: ignore[no-untyped-def]
        self.seen.append(decision)
        return self.commands.get((decision.episode, decision.step))


def test_subgoal_drives_the_robot_by_a_route_of_commanded_options(guided_config: RunConfig) -> None:
    setup = build_setup(guided_config)
    result = run_episode(
        setup.env, setup.learner, PreferenceUser("via-007", {0}), setup.learner, 0, start="start"
    )
    names = [setup.model.state_names[s] for s in result.states]
    assert names[: names.index("via-007") + 1] == ["start", "via-006", "via-007"]
    assert result.commanded[:2] == [True, True]
    assert setup.bias.bias(setup.model.start)[result.actions[0]] > 0


def test_action_command_is_executed_and_encouraged(guided_config: RunConfig) -> None:
    setup = build_setup(guided_config)
    option = "line->via-000"
    user = Scripted({(0, 0): ActionCommand(option)})
    result = run_episode(setup.env, setup.learner, user, setup.learner, 0, start="start")
    assert setup.model.action_name(result.actions[0]) == option and result.commanded[0]


class DiscourageFirst:
    """Discourages whatever the robot proposes at its first decision."""

    def __init__(self) -> None:
        self.vetoed: str | None = None

    def command(self, decision: Decision):  # type: ignore[no-untyped-def]
        if (decision.episode, decision.step) == (0, 0):
            self.vetoed = decision.proposed
            return Discourage(decision.proposed)
        return None


def test_discourage_vetoes_the_proposal_and_lowers_its_bias(guided_config: RunConfig) -> None:
    setup = build_setup(guided_config)
    user = DiscourageFirst()
    result = run_episode(
        setup.env, setup.learner, user, setup.learner, 0, start="start", explore=False
    )
    assert user.vetoed is not None
    vetoed = setup.model.action_index(*user.vetoed.split("->"))
    assert result.actions[0] != vetoed
    assert setup.bias.bias(setup.model.start)[vetoed] < 0


def test_refused_commands_are_logged_with_the_reason(guided_config: RunConfig, tmp_path) -> None:  # type: ignore[no-untyped-def]
    setup = build_setup(guided_config)
    log = CommandLog(tmp_path / "log.jsonl")
    user = Scripted({(0, 0): Subgoal("via-999"), (0, 1): ActionCommand("line->via-005")})
    run_episode(setup.env, setup.learner, user, setup.learner, 0, log=log, start="start")
    records = read_command_log(tmp_path / "log.jsonl")
    assert [r.accepted for r in records] == [False, False]
    assert "via-999" in records[0].reason
    assert "not applicable" in records[1].reason
    assert np.all(setup.bias.counts == 0)


def test_replaying_a_log_reproduces_the_run_bit_for_bit(guided_config: RunConfig, tmp_path) -> None:  # type: ignore[no-untyped-def]
    n = 30 if guided_config.learner.kind == "tabular" else 12  # deep: its updates train nets

    def run(user, log):  # type: ignore[no-untyped-def]
        setup = build_setup(guided_config)
        setup.train(NoUser(), range(n))
        for episode in range(n, 2 * n):
            run_episode(setup.env, setup.learner, user, setup.learner, episode, log=log)
        return setup.learner.digest(), setup.bias.counts.tobytes()

    original = run(RandomContradictoryUser(0.4, seed=5), CommandLog(tmp_path / "session.jsonl"))
    replayed = run(ReplayUser(read_command_log(tmp_path / "session.jsonl")), None)
    assert len(read_command_log(tmp_path / "session.jsonl")) > n // 2
    assert original == replayed


def test_replay_detects_divergence(guided_config: RunConfig) -> None:
    setup = build_setup(guided_config)
    from envs.command_log import CommandRecord

    user = ReplayUser([CommandRecord(0, 0, "via-003", Subgoal("via-004"), True)])
    with pytest.raises(CommandError, match="diverged"):
        run_episode(setup.env, setup.learner, user, setup.learner, 0, start="start")


def test_loop_commander_drives_laps_then_stops(guided_config: RunConfig) -> None:
    setup = build_setup(guided_config)
    user = LoopCommander("via-003", "via-004", laps=2, episodes={0})
    result = run_episode(setup.env, setup.learner, user, setup.learner, 0, start="start")
    names = [setup.model.state_names[s] for s in result.states]
    first = names.index("via-003")
    assert names[first : first + 5] == ["via-003", "via-004", "via-003", "via-004", "via-003"]
    assert result.commands == 5


def test_log_survives_a_malformed_line_with_a_clear_error(tmp_path) -> None:  # type: ignore[no-untyped-def]
    path = tmp_path / "log.jsonl"
    log = CommandLog(path)
    from envs.command_log import CommandRecord

    log.append(CommandRecord(0, 0, "start", Subgoal("via-001"), True))
    with open(path, "a", encoding="utf-8") as handle:
        handle.write('{"episode": 1, "step": oops}\n')
    with pytest.raises(CommandError, match=r"log.jsonl:2"):
        read_command_log(path)
    assert json.loads(path.read_text().splitlines()[0])["command"]["target"] == "via-001"


@pytest.mark.parametrize(
    ("data", "message"),
    [
        ({"kind": "teleport"}, "unknown command kind"),
        ({"kind": "subgoal"}, "malformed"),
        ({"kind": "action", "option": ""}, "malformed"),
    ],
)
def test_bad_command_records_are_named(data: dict, message: str) -> None:
    with pytest.raises(CommandError, match=message):
        command_from_dict(data)
