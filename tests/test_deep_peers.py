"""The deep peers (algos.deep.peers) and deep methods in ``ugrl evaluate``."""

import json
from pathlib import Path

import numpy as np
import pytest
import torch as th

from algos.deep.guided_agent import DeepLearner
from algos.deep.peers import (
    DeepAdviseLearner,
    DeepCoachLearner,
    DeepHGDaggerLearner,
    DeepIWRLearner,
    DeepTamerLearner,
)
from algos.peers.tamer import credit_weights
from algos.transition import Transition
from tests.conftest import config_path
from ugrl.config import ConfigError, with_learner
from ugrl.config_checks import load_config
from ugrl.deep.build_guided import start_from, trained_agent
from ugrl.evaluation.runs import run_evaluation, run_grid, run_one
from ugrl.evaluation.schema import EvalConfig, load_eval_config
from ugrl.experiments.common import Setup, build_setup

SMALL_AGENT = {"learning_starts": 16, "batch_size": 16, "train_freq": 4, "features_dim": 16}


@pytest.fixture(scope="module")
def setup() -> Setup:
    config = with_learner(load_config(config_path("paper.yaml")), "deep")
    deep = config.learner.deep.model_copy(
        update={"agent": {**config.learner.deep.agent, **SMALL_AGENT}}
    )
    return build_setup(
        config.model_copy(update={"learner": config.learner.model_copy(update={"deep": deep})})
    )


def step(setup: Setup, state: int) -> Transition:
    """The first applicable option of ``state`` as a transition (reward 0, not terminal)."""
    model = setup.model
    action = int(np.flatnonzero(model.mask[state])[0])
    nxt = int(model.next_state[state, action])
    return Transition(
        state, action, 0.0, float(model.duration[state, action]), nxt, model.mask[nxt], False
    )


def test_tamer_credit_spreads_a_signal_over_the_recent_options(setup: Setup) -> None:
    base = setup.learner
    assert isinstance(base, DeepLearner)
    tamer = DeepTamerLearner(base.agent, base.encoded_model(), seed=0, credit_window=2.0)
    first = step(setup, setup.model.start)
    tamer.update(first)
    state = first.next_state
    action = int(np.flatnonzero(setup.model.mask[state])[-1])
    tamer.encourage(state, action)
    # event 0: the labelled option, event 1: the option executed just before it
    assert tamer.replay == [(state, action, 0.5, 1.0), (first.state, first.action, 0.5, 1.0)]
    assert tamer.bias.counts[state, action] == 1
    assert tamer.agent.commands.n_commands == 0, "a peer's command never reaches the reward net"
    tamer.update(step(setup, setup.model.start))  # a new episode: the history starts over
    tamer.replay.clear()
    tamer.discourage(setup.model.start, first.action)  # no executed option ends at the start
    assert tamer.replay == [(setup.model.start, first.action, 0.5, -1.0)]
    np.testing.assert_allclose(credit_weights(2.5), [0.4, 0.4, 0.2])


def test_tamer_h_regresses_the_feedback_and_anneals_after_the_session(setup: Setup) -> None:
    base = setup.learner
    assert isinstance(base, DeepLearner)
    tamer = DeepTamerLearner(
        base.agent, base.encoded_model(), seed=0, weight=2.0, decay=0.5, gradient_steps=50
    )
    state = setup.model.start
    options = np.flatnonzero(setup.model.mask[state])
    assert np.all(tamer.h_values() == 0), "H starts at 0 (last layer zero): ties go to Q_T"
    q_task = tamer._q_values()[0][state]
    assert tamer.greedy(state) == options[np.argmax(q_task[options])]
    liked = int(options[-1])
    tamer.encourage(state, liked)
    h = tamer.h_values()[state]
    assert h[liked] > 0.5 and h[liked] == h[options].max()
    assert tamer.greedy(state) == liked and tamer.act(state) == liked  # TAMER: greedy on H
    assert tamer.weight == 2.0
    tamer.end_training_session()
    tamer.encourage(state, int(options[0]))  # after the session: H is frozen
    assert not tamer._pending
    np.testing.assert_allclose(tamer.scores(state), tamer._q_values()[0][state] + 2.0 * h)
    for _ in range(3):
        tamer.update(step(setup, state))
    assert tamer.weight == pytest.approx(2.0 * 0.5**3)
    np.testing.assert_allclose(
        tamer.scores(state), tamer._q_values()[0][state] + 2.0 * 0.5**3 * tamer.h_values()[state]
    )


def test_advise_multiplies_the_task_softmax_by_the_feedback_policy(setup: Setup) -> None:
    base = setup.learner
    assert isinstance(base, DeepLearner)
    advise = DeepAdviseLearner(
        base.agent, base.encoded_model(), seed=0, consistency=0.8, temperature=0.5
    )
    state = setup.model.start
    allowed = setup.model.mask[state]
    options = np.flatnonzero(allowed)
    q_task = advise._q_values()[0][state][options].astype(np.float64)  # the critic's float32
    p_q = np.exp(q_task / 0.5) / np.exp(q_task / 0.5).sum()
    np.testing.assert_allclose(advise.policy(state)[options], p_q, rtol=1e-6)  # P_F uniform
    advise.encourage(state, int(options[0]))
    advise.encourage(state, int(options[0]))
    advise.discourage(state, int(options[1]))
    delta = np.zeros(options.size)
    delta[0], delta[1] = 2, -1
    p_f = 0.8**delta * 0.2 ** (delta.sum() - delta)  # Griffith et al.: C^D (1-C)^(sum others)
    expected = p_q * p_f / (p_q * p_f).sum()
    np.testing.assert_allclose(advise.policy(state)[options], expected, rtol=1e-6)
    assert advise.policy(state)[~allowed].sum() == 0
    assert advise.greedy(state) == options[np.argmax(expected)]
    assert advise.agent.commands.n_commands == 0, "feedback is not a reward for Advise"


def test_deep_coach_steps_its_policy_with_feedback_as_the_advantage(setup: Setup) -> None:
    base = setup.learner
    assert isinstance(base, DeepLearner)
    coach = DeepCoachLearner(
        base.agent,
        base.encoded_model(),
        seed=0,
        temperature=0.5,
        gradient_steps=1,
        batch_size=1,
        entropy=0.1,
    )
    state = setup.model.start
    options = np.flatnonzero(setup.model.mask[state])
    q_task = coach._q_values()[0][state][options].astype(np.float64)
    prior = np.exp(q_task / 0.5) / np.exp(q_task / 0.5).sum()  # g = 0: the critic's Boltzmann
    np.testing.assert_allclose(coach.policy(state)[options], prior, rtol=1e-6)
    assert coach.greedy(state) == options[np.argmax(q_task)]
    liked = int(options[np.argmin(q_task)])
    coach.encourage(state, liked)
    assert coach.replay == [(state, liked, 1.0, pytest.approx(prior[np.argmin(q_task)]))]
    assert coach.agent.commands.n_commands == 0, "feedback is not a reward for COACH"
    # one event, pi = pi_old: loss = -(f * pi/pi_old + beta H(pi)) = -(1 + 0.1 H(prior))
    entropy = -(prior * np.log(prior)).sum()
    assert coach.fit_policy() == pytest.approx(-(1.0 + 0.1 * entropy), rel=1e-5)
    coach._pending, coach._g = False, None
    assert coach.policy(state)[liked] > prior[np.argmin(q_task)]
    assert coach.update(step(setup, state)) == 0.0 and len(coach.replay) == 1


def test_deep_hg_dagger_imitates_the_aggregated_labels(setup: Setup) -> None:
    base = setup.learner
    assert isinstance(base, DeepLearner)
    dagger = DeepHGDaggerLearner(base.agent, base.encoded_model(), seed=0, temperature=0.5)
    state = setup.model.start
    options = np.flatnonzero(setup.model.mask[state])
    q_task = dagger._q_values()[0][state][options].astype(np.float64)
    prior = np.exp(q_task / 0.5) / np.exp(q_task / 0.5).sum()
    np.testing.assert_allclose(dagger.policy(state)[options], prior, rtol=1e-6)
    assert dagger.fit_policy() == 0.0, "no labels: nothing to imitate"
    liked = int(options[np.argmin(q_task)])
    dagger.encourage(state, liked)
    dagger.encourage(state, liked)
    dagger.discourage(state, liked)  # a veto withdraws one label: n_D = 1
    assert dagger.sample_weights()[state, liked] == 1.0
    assert dagger.sample_weights().sum() == 1.0
    # one label, g = 0: L = -log pi(liked | s) under the prior
    assert dagger.imitation_loss().item() == pytest.approx(-np.log(prior[np.argmin(q_task)]))
    assert dagger.greedy(state) == liked, "fitted on D, the novice takes the label"
    assert dagger.agent.commands.n_commands == 0, "a label is not a reward for HG-DAgger"


def test_deep_iwr_weighs_the_two_sample_sets_by_share(setup: Setup) -> None:
    base = setup.learner
    assert isinstance(base, DeepLearner)
    iwr = DeepIWRLearner(base.agent, base.encoded_model(), seed=0, share=0.75)
    state = setup.model.start
    own, commanded = step(setup, state), int(np.flatnonzero(setup.model.mask[state])[-1])
    iwr.update(own)  # the robot's own option, in the session
    assert not iwr.sample_weights().any(), "no intervention yet: nothing to imitate"
    iwr.encourage(state, commanded)
    iwr.update(own._replace(action=commanded))  # the person's, when it runs
    expected = np.zeros(setup.model.mask.shape)
    expected[state, own.action] = 0.25 * 1 / 1  # (1 - share) n_nI / |D_nI|
    expected[state, commanded] = 0.75 * 1 / 1  # share n_I / |D_I|
    np.testing.assert_allclose(iwr.sample_weights(), expected)
    assert iwr.greedy(state) == commanded
    iwr.end_training_session()
    iwr.update(own)
    np.testing.assert_allclose(iwr.sample_weights(), expected)  # no robot samples after it


def test_a_tiny_grid_with_a_deep_method(tmp_path: Path) -> None:
    config = EvalConfig.model_validate(
        {
            "seeds": 1,
            "episodes": 6,
            "command_episodes": 2,
            "workers": 1,
            "methods": ["ours", "deep_tamer", "deep_coach", "deep_hg_dagger", "deep_iwr"],
            "users": ["helpful"],
            "maps": [{"label": "default", "map": {"name": "default"}, "preferred": "via-007"}],
            "learner": {"deep": {"agent": SMALL_AGENT, "episode_scale": 0.5}},
        }
    )
    text = run_evaluation(config, tmp_path, command="pytest").read_text()
    assert "| ours | tabular | helpful |" in text
    assert "| deep_tamer | deep | helpful |" in text
    assert "| deep_coach | deep | helpful |" in text
    assert "| deep_hg_dagger | deep | helpful |" in text
    assert "| deep_iwr | deep | helpful |" in text
    assert "Deep methods (family `deep`): 4 episodes per run" in text
    runs = json.loads((tmp_path / "results.json").read_text())["runs"]
    deep = next(r for r in runs if r["method"] == "deep_tamer")
    assert deep["family"] == "deep" and len(deep["curve_value"]) == deep["episodes"] == 4
    assert deep["commands"] == 2  # the helpful user names the subgoal once per commanded episode


def test_deep_methods_cannot_plan() -> None:
    with pytest.raises(ValueError, match="deep_ours cannot plan"):
        EvalConfig.model_validate(
            {"methods": ["deep_ours"], "planned_methods": ["deep_ours"], "learner": {"planning": 5}}
        )


def test_h_starts_from_its_seed_not_the_global_generator(setup: Setup) -> None:
    base = setup.learner
    assert isinstance(base, DeepLearner)
    first = DeepTamerLearner(base.agent, base.encoded_model(), seed=3)
    th.manual_seed(123)
    second = DeepTamerLearner(base.agent, base.encoded_model(), seed=3)
    for a, b in zip(first.h_net.parameters(), second.h_net.parameters(), strict=True):
        assert th.equal(a, b)


def test_pretrained_weights_that_do_not_fit_are_named(setup: Setup, tmp_path: Path) -> None:
    with pytest.raises(ConfigError, match=r"no_run: cannot load a trained run"):
        trained_agent(tmp_path / "no_run")
    config = setup.config
    deep = config.learner.deep.model_copy(
        update={"agent": {**config.learner.deep.agent, "features_dim": 8}}
    )
    other = build_setup(
        config.model_copy(update={"learner": config.learner.model_copy(update={"deep": deep})})
    ).learner
    assert isinstance(other, DeepLearner) and isinstance(setup.learner, DeepLearner)
    with pytest.raises(ConfigError, match="deep_pretrained: its networks do not fit this run's"):
        start_from(setup.learner.agent, other.agent, "deep_pretrained")


def test_a_deep_grid_starts_every_deep_run_from_deep_pretrained(tmp_path: Path) -> None:
    config = EvalConfig.model_validate(
        {
            "seeds": 1,
            "episodes": 4,
            "command_episodes": 2,
            "methods": ["deep_ours"],
            "users": ["helpful"],
            "maps": [{"label": "default", "map": {"name": "default"}, "preferred": "via-007"}],
            "deep_pretrained": str(tmp_path / "no_run"),
        }
    )
    with pytest.raises(ConfigError, match=r"no_run: cannot load a trained run"):
        run_one(config, 0, "deep_ours", "helpful", 0)


def test_the_bundled_deep_grid_validates() -> None:
    config = load_eval_config(Path(__file__).parent.parent / "configs" / "eval_deep_peers.yaml")
    assert {"deep_ours", "deep_unbounded", "deep_tamer", "deep_advise"} <= set(config.methods)
    assert config.deep_pretrained == Path("runs/deep_generalise/seed0")


@pytest.mark.slow
def test_deep_results_do_not_depend_on_the_number_of_workers() -> None:
    config = EvalConfig.model_validate(
        {
            "seeds": 2,
            "episodes": 6,
            "command_episodes": 2,
            "methods": ["deep_ours", "deep_tamer", "deep_advise"],
            "users": ["helpful", "random"],
            "learner": {"deep": {"agent": SMALL_AGENT, "episode_scale": 0.5}},
        }
    )
    serial = run_grid(config, workers=1)
    parallel = run_grid(config, workers=2)
    assert json.dumps(serial, sort_keys=True) == json.dumps(parallel, sort_keys=True)
