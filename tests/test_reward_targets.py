"""What the reward net is fitted on: a user's silence (``learner.deep.silence``) and the
other options of a commanded state (``learner.deep.command_targets``).

A rule user who dislikes the straight-line controller discourages the line options of one
state; in the states it watched and said nothing, the robot executed a harmonic option.
With ``silence: executed`` that silence constrains the executed option only (to 0;
``accepted``: to at least 0), so the rule learned from the commands still holds for the
line options not taken there; with ``all`` every option of a silent state is pulled to 0 and
the rule is unlearned there. A discourage of one line option fits, with ``command_targets:
row``, ``+1/n`` on every other option of its state, the other line options too; with
``commanded`` only the discouraged option is fitted, and the others follow it.
"""

from __future__ import annotations

from typing import get_args

import numpy as np
import pytest
import torch as th
from gymnasium import spaces

from algos.deep.guided_agent import DeepLearner
from algos.deep.reward_net import (
    COMMAND_TARGETS,
    SILENCES,
    CommandDataset,
    UserRewardNet,
    fit_reward_net,
)
from envs.deep_nav import DeepNavEnv
from envs.maps import generate_map
from envs.users import NoUser
from tests.conftest import config_path
from ugrl.config import DeepLearnerConfig
from ugrl.config_checks import load_config
from ugrl.experiments.common import build_setup

MAX_VIA = 8


pytestmark = pytest.mark.usefixtures("one_torch_thread")


@pytest.fixture(scope="module")
def env() -> DeepNavEnv:
    return DeepNavEnv(generate_map(24, seed=0), max_via=MAX_VIA, grid_size=12, option_paths=True)


@pytest.fixture(scope="module")
def states(env: DeepNavEnv) -> list[dict[str, np.ndarray]]:
    """The observation of every start of a small map with a line and a harmonic option."""
    model = env.maps[0].model
    out = []
    for name in model.state_names:
        obs, _ = env.reset(options={"start": name})
        mask = obs["action_mask"].astype(bool)
        if mask[:MAX_VIA].any() and mask[MAX_VIA:].sum() >= 2:
            out.append(obs)
    assert len(out) >= 4
    return out


def _stack(states: list[dict[str, np.ndarray]]) -> dict[str, th.Tensor]:
    return {k: th.as_tensor(np.stack([o[k] for o in states])) for k in states[0]}


def _fit(
    env: DeepNavEnv,
    states: list[dict[str, np.ndarray]],
    silence: str,
    executed: bool = True,
    command_targets: str = "row",
) -> np.ndarray:
    """The fitted net's raw ``r_U`` of every state, after the line options of the first one
    were discouraged and the others were visited with a harmonic option executed
    (``executed=False``: the fit is not told which)."""
    th.manual_seed(0)
    assert isinstance(env.observation_space, spaces.Dict)
    net = UserRewardNet(env.observation_space, encoder_kwargs={"grid_encoder": False})
    data = CommandDataset()
    for action in np.flatnonzero(states[0]["action_mask"][MAX_VIA:]):
        data.add(states[0], MAX_VIA + int(action), -1)
    silent = states[1:]
    taken = th.as_tensor([int(np.flatnonzero(o["action_mask"][:MAX_VIA])[0]) for o in silent])
    optimizer = th.optim.Adam(net.parameters(), lr=1e-2)
    fit_reward_net(
        net,
        optimizer,
        data,
        100 if executed else 1,
        visited=_stack(silent),
        executed=taken if executed else None,
        silence=silence,
        command_targets=command_targets,
    )
    with th.no_grad():
        return net(_stack(states)).numpy()


def _silent_lines(states: list[dict[str, np.ndarray]], reward: np.ndarray) -> np.ndarray:
    """``r_U`` of the line options of the silent states (none of them was executed)."""
    lines = np.stack([o["action_mask"] for o in states]).astype(bool)
    lines[:, :MAX_VIA] = False
    lines[0] = False
    return reward[lines]


def _executed(states: list[dict[str, np.ndarray]], reward: np.ndarray) -> np.ndarray:
    """``r_U`` of the option executed in each silent state."""
    taken = [int(np.flatnonzero(o["action_mask"][:MAX_VIA])[0]) for o in states[1:]]
    return reward[np.arange(1, len(states)), taken]


@pytest.mark.parametrize("silence", ["executed", "accepted"])
def test_silence_on_the_executed_option_keeps_the_rule_on_the_others(
    env, states, silence: str
) -> None:
    reward = _fit(env, states, silence)
    assert (reward[0, MAX_VIA:][states[0]["action_mask"][MAX_VIA:] > 0] < 0).all()
    lines = _silent_lines(states, reward)
    print(f"silence {silence}: line r_U of silent states {lines.min():.3f} .. {lines.max():.3f}")
    assert lines.max() < -0.05, "every unexecuted line option of a silent state is disliked"
    # the executed harmonic options are what the silence constrains: near 0, or above it
    taken = _executed(states, reward)
    if silence == "executed":
        assert np.abs(taken).max() < 0.1
    else:
        assert taken.min() > -0.05 and taken.mean() > 0.05


def test_silence_on_every_option_unlearns_the_rule_where_nothing_was_said(env, states) -> None:
    lines = _silent_lines(states, _fit(env, states, "all"))
    print(f"silence all: line r_U of silent states {lines.min():.3f} .. {lines.max():.3f}")
    assert np.abs(lines).max() < 0.05


def test_silence_needs_the_executed_options_and_a_known_name(env, states) -> None:
    with pytest.raises(ValueError, match="executed options"):
        _fit(env, states, "executed", executed=False)
    with pytest.raises(ValueError, match="silence must be one of"):
        _fit(env, states, "some")
    with pytest.raises(ValueError, match="command_targets must be one of"):
        _fit(env, states, "all", command_targets="some")


def _one_discourage(env: DeepNavEnv, state: dict[str, np.ndarray], targets: str) -> np.ndarray:
    """The fitted net's raw ``r_U`` of ``state`` after one line option of it was discouraged
    (the first); no visited samples."""
    th.manual_seed(0)
    assert isinstance(env.observation_space, spaces.Dict)
    net = UserRewardNet(env.observation_space, encoder_kwargs={"grid_encoder": False})
    data = CommandDataset()
    data.add(state, MAX_VIA + int(np.flatnonzero(state["action_mask"][MAX_VIA:])[0]), -1)
    optimizer = th.optim.Adam(net.parameters(), lr=1e-2)
    fit_reward_net(net, optimizer, data, 100, command_targets=targets)
    with th.no_grad():
        return net(_stack([state]))[0].numpy()


def test_a_discourage_fits_the_other_options_only_with_the_whole_row(env, states) -> None:
    state = states[0]
    lines = MAX_VIA + np.flatnonzero(state["action_mask"][MAX_VIA:])
    n = int(state["action_mask"].sum())
    row = _one_discourage(env, state, "row")
    assert row[lines[0]] == pytest.approx(-(n - 1) / n, abs=0.02)
    np.testing.assert_allclose(row[lines[1:]], 1 / n, atol=0.02)  # "the other lines are good"
    commanded = _one_discourage(env, state, "commanded")
    assert commanded[lines[0]] == pytest.approx(-(n - 1) / n, abs=0.02)
    print(f"other line options: row {row[lines[1:]]}, commanded {commanded[lines[1:]]}")
    assert (commanded[lines[1:]] < row[lines[1:]] - 0.05).all()


def test_the_config_key_reaches_the_agent_and_its_fits() -> None:
    config = load_config(config_path("paper.yaml"))
    deep = config.learner.deep.model_copy(
        update={
            "silence": "accepted",
            "command_targets": "commanded",
            "agent": {**config.learner.deep.agent, "learning_starts": 16, "batch_size": 16},
        }
    )
    config = config.model_copy(
        update={"learner": config.learner.model_copy(update={"kind": "deep", "deep": deep})}
    )
    setup = build_setup(config)
    learner = setup.learner
    assert isinstance(learner, DeepLearner) and learner.agent.silence == "accepted"
    assert learner.agent.command_targets == "commanded"
    state = setup.model.start
    learner.encourage(state, int(np.flatnonzero(setup.model.mask[state])[-1]))
    before = learner.digest()
    setup.train(NoUser(), range(3))  # each update fits on a replay sample and its actions
    assert learner.digest() != before
    with pytest.raises(ValueError, match="silence"):
        DeepLearnerConfig(silence="some")  # type: ignore[arg-type]
    assert get_args(DeepLearnerConfig.model_fields["silence"].annotation) == SILENCES
    assert get_args(DeepLearnerConfig.model_fields["command_targets"].annotation) == (
        COMMAND_TARGETS
    )
