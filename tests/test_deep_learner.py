"""The deep options agent behind the learner interface (algos.deep.guided_agent and
ugrl.deep.build_guided)."""

from pathlib import Path

import numpy as np
import pytest

from algos.composite_plan import plan_composite
from algos.deep import guided_agent
from algos.deep.guided_agent import DeepLearner
from algos.protocols import GuidedLearner, policy_table
from algos.transition import Transition
from envs.simulated_users import AdversarialUser
from envs.smdp_values import greedy_rollout
from envs.users import NoUser
from tests.conftest import config_path
from ugrl.cli import main
from ugrl.config import ConfigError, DeepLearnerConfig, RunConfig, with_learner
from ugrl.config_checks import load_config
from ugrl.experiments.common import Setup, build_setup

SMALL_AGENT = {"learning_starts": 16, "batch_size": 16, "train_freq": 4, "features_dim": 16}


def with_deep(config: RunConfig, deep: DeepLearnerConfig) -> RunConfig:
    return config.model_copy(update={"learner": config.learner.model_copy(update={"deep": deep})})


def deep_config(config: RunConfig, **agent: object) -> RunConfig:
    config = with_learner(config, "deep")
    deep = config.learner.deep.model_copy(
        update={"agent": {**config.learner.deep.agent, **SMALL_AGENT, **agent}}
    )
    return with_deep(config, deep)


@pytest.fixture(scope="module")
def paper() -> RunConfig:
    return load_config(config_path("paper.yaml"))


def test_both_kinds_are_guided_learners(paper: RunConfig) -> None:
    tabular = build_setup(paper)
    deep = build_setup(deep_config(paper))
    assert isinstance(tabular.learner, GuidedLearner) and tabular.kind == "tabular"
    assert isinstance(deep.learner, DeepLearner) and isinstance(deep.learner, GuidedLearner)
    assert deep.kind == "deep" and deep.user_reward is None
    tables = deep.learner.tables()
    assert tables.q_task.shape == tables.r_user.shape == deep.model.mask.shape
    assert np.all(tables.r_user == 0), "no command yet: r_U = 0"


def test_a_command_trains_the_reward_net_and_its_reward_is_clamped(paper: RunConfig) -> None:
    setup = build_setup(deep_config(paper))
    learner = setup.learner
    assert isinstance(learner, DeepLearner)
    setup.train(NoUser(), range(15))  # past learning_starts: the critics have trained
    state = setup.model.start
    options = np.flatnonzero(setup.model.mask[state])
    commanded = int(options[-1])
    learner.encourage(state, commanded)
    assert learner.agent.commands.n_commands == 1 and learner.bias.counts[state, commanded] == 1
    learner.agent.fit_user_reward(200)
    learner.invalidate()
    raw = learner.agent.reward_net(learner._batch)[state].detach().numpy()[learner.slots[state]]
    assert raw[commanded] == raw[options].max() > 0
    tables = learner.tables()
    bounds = setup.bounds
    v = tables.q_task[state][options].max()
    # the critics' Q_T and its target may differ by a training step: allow that slack
    upper = (1 - bounds.kappa) * (v - tables.q_task[state, commanded]) + 0.05
    assert -bounds.lam / bounds.horizon * max(v, 0) - 0.05 <= tables.r_user[state, commanded]
    assert tables.r_user[state, commanded] <= upper


def test_without_the_clamp_the_reward_net_output_passes(paper: RunConfig) -> None:
    setup = build_setup(deep_config(paper), bounded=False)
    learner = setup.learner
    assert isinstance(learner, DeepLearner)
    state = setup.model.start
    commanded = int(np.flatnonzero(setup.model.mask[state])[-1])
    learner.encourage(state, commanded)
    learner.agent.fit_user_reward(200)
    assert learner.tables().r_user[state, commanded] > 0.3


def test_a_refused_option_is_not_stored(paper: RunConfig) -> None:
    setup = build_setup(deep_config(paper))
    learner = setup.learner
    assert isinstance(learner, DeepLearner)
    state = setup.model.start
    refused = int(np.flatnonzero(~setup.model.mask[state])[0])
    t = Transition(state, refused, 0.0, 1.0, state, setup.model.mask[state], False)
    assert learner.update(t) == 0.0
    assert learner.updates == 0 and learner.agent.replay_buffer.size() == 0


def test_deep_settings_are_validated_and_named(tmp_path: Path) -> None:
    bad = tmp_path / "bad.yaml"
    bad.write_text("learner: {kind: deep, deep: {agent: {learnig_rate: 1}}}\n", encoding="utf-8")
    with pytest.raises(ConfigError, match="learnig_rate"):
        load_config(bad)
    bad.write_text("learner: {kind: deep, deep: {env: {clearance: 2}}}\n", encoding="utf-8")
    with pytest.raises(ConfigError, match="clearance"):
        load_config(bad)
    with pytest.raises(ConfigError, match="unknown learner"):
        load_config(config_path("paper.yaml"), "neural")
    assert load_config(config_path("paper.yaml"), "deep").learner.kind == "deep"


@pytest.mark.slow
def test_reproduce_with_the_deep_learner_records_it(tmp_path: Path) -> None:
    config = tmp_path / "tiny.yaml"
    config.write_text(
        "map: {name: default}\n"
        "env: {random_start: true}\n"
        "learner: {alpha: 1.0, epsilon: 0.3, deep: {episode_scale: 1.0, agent: "
        "{learning_starts: 16, batch_size: 16, train_freq: 4, features_dim: 16}}}\n"
        "subgoal: {train_episodes: 8, subgoal: via-007, after_episodes: 4}\n",
        encoding="utf-8",
    )
    out = tmp_path / "out"
    argv = ["reproduce", "subgoal", "--config", str(config), "--out", str(out)]
    assert main([*argv, "--learner", "deep"]) == 0
    import json

    metrics = json.loads((out / "metrics.json").read_text())
    assert metrics["learner"] == "deep" and metrics["episodes"] == 13
    assert (out / "figure.png").is_file()


def test_a_guided_run_starts_from_a_trained_checkpoint(paper: RunConfig, tmp_path: Path) -> None:
    from ugrl.deep import DeepRunConfig, run_dir, train
    from ugrl.deep.build_guided import deep_run_config

    guided = deep_config(paper)
    trained = deep_run_config(guided, bounded=True, beta=1.0).model_dump()
    trained["train"] = {
        **trained["train"],
        "total_timesteps": 60,
        "checkpoint_every": 60,
        "out": str(tmp_path / "runs"),
        "run_name": "guided",
        "n_envs": 2,  # its replay buffer has 2 envs, a guided run's 1: only weights carry over
    }
    trained["evaluate"] = {**trained["evaluate"], "eval_every": 1000}
    run = DeepRunConfig.model_validate(trained)
    agent = train(run)
    folder = run_dir(run)
    deep = guided.learner.deep.model_copy(update={"checkpoint": folder})
    learner = build_setup(with_deep(guided, deep)).learner
    assert isinstance(learner, DeepLearner)
    for mine, theirs in zip(
        learner.agent.q_net.parameters(), agent.q_net.parameters(), strict=True
    ):
        assert np.array_equal(mine.detach().numpy(), theirs.detach().numpy())
    other = deep.model_copy(update={"agent": {**deep.agent, "features_dim": 8}})
    with pytest.raises(ConfigError, match=r"learner\.deep\.checkpoint .*do not fit"):
        build_setup(with_deep(guided, other))


def adversarial_routes(setup: Setup) -> list[bool]:
    """Whether the greedy route loops, from every state, after an adversarial session."""
    model = setup.model
    names = [n for n in model.state_names if n not in ("start", "goal")]
    user = AdversarialUser(names[0], names[1], range(6))
    setup.train(user, range(6))
    table = policy_table(setup.learner)
    return [
        greedy_rollout(model, table, s, setup.config.learner.gamma).looped
        for s in range(model.n_states)
        if model.mask[s].any()
    ]


def test_the_planned_composite_is_the_optimum_of_the_learners_own_reward(paper: RunConfig) -> None:
    setup = build_setup(deep_config(paper))
    learner = setup.learner
    assert isinstance(learner, DeepLearner) and learner.successors is not None
    assert not any(adversarial_routes(setup)), "the planned composite never loops"
    tables = learner.tables()
    q_target = np.take_along_axis(
        learner.agent.user_reward_table(learner._batch)[1], learner.slots, axis=1
    )
    model = setup.model
    expected = plan_composite(q_target, tables.r_user, model.next_state, model.mask, model.goal)
    assert np.array_equal(tables.q_comp, np.where(model.mask, expected, 0.0))
    assert np.any(tables.r_user != 0), "the adversary's commands reached r_U"


def test_the_plan_is_rebuilt_only_when_its_networks_change(
    paper: RunConfig, monkeypatch: pytest.MonkeyPatch
) -> None:
    setup = build_setup(deep_config(paper, train_freq=1, target_update_interval=25))
    learner = setup.learner
    assert isinstance(learner, DeepLearner)
    plans = 0

    def counted(*args: np.ndarray | int) -> np.ndarray:
        nonlocal plans
        plans += 1
        return plan_composite(*args)  # type: ignore[arg-type]

    monkeypatch.setattr(guided_agent, "plan_composite", counted)
    setup.train(NoUser(), range(20))
    agent = learner.agent
    assert agent.num_timesteps > agent.learning_starts + 20, "the online critics trained"
    # no command (r_U = 0): only a target update moves the plan, however often the critics train
    assert plans <= agent.num_timesteps // agent.target_update_interval + 1

    def checked(t: Transition) -> float:
        reward = update(t)
        fresh = DeepLearner(agent, learner.encoded_model())  # nothing cached
        mine, theirs = learner.tables(), fresh.tables()
        for table in ("q_task", "r_user", "q_comp"):
            assert np.array_equal(getattr(mine, table), getattr(theirs, table)), table
        return reward

    update = learner.update
    monkeypatch.setattr(learner, "update", checked)
    names = [n for n in setup.model.state_names if n not in ("start", "goal")]
    setup.train(AdversarialUser(names[0], names[1], range(20, 23)), range(20, 23))
    assert agent.commands.n_commands > 0 and np.any(learner.tables().r_user != 0)


def test_the_composite_critic_is_the_ablation(paper: RunConfig) -> None:
    config = deep_config(paper)
    deep = config.learner.deep.model_copy(update={"composite": "critic"})
    setup = build_setup(with_deep(config, deep))
    learner = setup.learner
    assert isinstance(learner, DeepLearner) and learner.successors is None
    q_comp = learner._q_values()[1]
    assert np.array_equal(learner.tables().q_comp, np.where(setup.model.mask, q_comp, 0.0))
    with pytest.raises(ValueError, match="composite must be one of"):
        DeepLearner(learner.agent, learner.encoded_model(), composite="dream")
