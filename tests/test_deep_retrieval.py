"""The retrieval task for the deep options agent: its observation, its padded options, and
the same training and execution loop as the tabular learner's."""

from __future__ import annotations

import json
from pathlib import Path

import numpy as np
import pytest
from gymnasium.utils.env_checker import check_env

from algos.deep.guided_agent import DeepLearner
from algos.protocols import GuidedLearner
from algos.tabular import SMDPQLearner
from algos.transition import Transition
from envs.deep_nav import SLOT_FEATURES
from envs.deep_retrieval import PICKUP, SEARCH, DeepRetrievalEnv
from envs.retrieval import RetrievalEnv
from envs.retrieval_task import CARRY, FOUND, SEEK
from envs.smdp_values import greedy_rollout
from ugrl.config import ConfigError, RunConfig, with_learner
from ugrl.experiments.retrieval import RetrievalExperiment, learn_task_model, task_learner

IS_GOAL = SLOT_FEATURES.index("is_goal")
PHASE = SLOT_FEATURES.index("phase")


@pytest.fixture(scope="module")
def observed() -> DeepRetrievalEnv:
    return DeepRetrievalEnv(RetrievalEnv(physics=False), max_via=12, grid_size=16)


def test_env_checker(observed: DeepRetrievalEnv) -> None:
    check_env(observed, skip_render_check=True)


def test_search_and_pickup_act_only_in_the_robots_slot(observed: DeepRetrievalEnv) -> None:
    model, k = observed.task.model, observed.max_via
    obj = model.object_via
    for phase, option, primitive in ((SEEK, model.search, SEARCH), (FOUND, model.pickup, PICKUP)):
        state = model.state(obj, phase)
        mask = observed._padded_mask(state)
        assert mask[primitive * k + obj]
        assert not mask[primitive * k : (primitive + 1) * k][np.arange(k) != obj].any()
        assert observed.task_action(state, primitive * k + obj) == option
        assert observed.task_action(state, primitive * k + (obj + 1) % k) is None
    # every applicable task option has exactly one padded action, and back
    for state in range(model.n_states):
        for option in np.flatnonzero(model.mask[state]):
            assert observed.task_action(state, int(observed.slot_actions[state, option])) == option
        assert observed._padded_mask(state).sum() == model.mask[state].sum()


def test_the_goal_slot_and_phase_follow_the_task(observed: DeepRetrievalEnv) -> None:
    model = observed.task.model
    via = model.object_via
    for phase, goal, value in ((SEEK, model.object_via, 0.0), (FOUND, model.object_via, 0.5)):
        slots = observed.observe(model.state(via, phase))["slots"]
        assert np.flatnonzero(slots[:, IS_GOAL]).tolist() == [goal]
        assert slots[0, PHASE] == value
    carried = observed.observe(model.state(via, CARRY))["slots"]
    assert np.flatnonzero(carried[:, IS_GOAL]).tolist() == [model.start]
    assert carried[0, PHASE] == 1.0


def test_an_option_the_task_lacks_is_refused_by_name(observed: DeepRetrievalEnv) -> None:
    observed.reset(seed=0)
    model, k = observed.task.model, observed.max_via
    padded = PICKUP * k + model.start  # pickup before the basket is found
    _, reward, _, _, info = observed.step(padded)
    assert info["refused"] and reward == 0.0
    assert info["option"] == f"pickup->{model.via_names[model.start]}"
    assert "not applicable at start/seek" in info["reason"]


@pytest.mark.parametrize("kind", ["tabular", "deep"])
def test_both_learner_kinds_solve_the_task_model(kind: str) -> None:
    config = with_learner(
        RunConfig(retrieval=RetrievalExperiment(train_episodes=200, deep_episodes=150)), kind
    )
    learner, model = learn_task_model(config)
    assert isinstance(learner, GuidedLearner) and learner.kind == kind
    option_model = model.option_model()
    table = np.where(model.mask, learner.tables().q_comp, 0.0)
    route = greedy_rollout(option_model, table, option_model.start, config.learner.gamma)
    assert route.reached_goal
    names = [model.action_name(a) for a in route.actions]
    assert names.count("search") == 1 and names.count("pickup") == 1
    assert names.index("search") < names.index("pickup")
    # after a failed pickup (back to seek at the basket's via point) it searches again
    assert learner.greedy(model.state(model.object_via, SEEK)) == model.search


def test_a_failed_pickup_is_a_transition_the_deep_agent_stores() -> None:
    config = with_learner(RunConfig(retrieval=RetrievalExperiment()), "deep")
    env = RetrievalEnv(physics=False)
    learner = task_learner(config, env)
    assert isinstance(learner, DeepLearner) and not isinstance(learner, SMDPQLearner)
    model = env.model
    found = model.state(model.object_via, FOUND)
    seek = model.state(model.object_via, SEEK)
    buffer = learner.agent.replay_buffer
    before = buffer.size()
    learner.update(Transition(found, model.pickup, 0.0, 12.0, seek, model.mask[seek], False))
    assert buffer.size() == before + 1
    stored = int(buffer.actions[before].item())
    assert stored == PICKUP * 12 + model.object_via
    phase = buffer.next_observations["slots"][before, 0, model.object_via, PHASE]
    assert phase == 0.0  # back to seek


def test_the_retrieval_agent_plans_without_the_option_graph() -> None:
    config = with_learner(RunConfig(retrieval=RetrievalExperiment()), "deep")
    assert config.learner.deep.agent["value_iteration"]  # the guided runs' default
    learner = task_learner(config, RetrievalEnv(physics=False))
    assert isinstance(learner, DeepLearner) and learner.agent.q_net.prior is None
    assert "graph" not in learner.observations[0]
    with_checkpoint = config.learner.deep.model_copy(update={"checkpoint": Path("runs/x")})
    config = config.model_copy(
        update={"learner": config.learner.model_copy(update={"deep": with_checkpoint})}
    )
    with pytest.raises(ConfigError, match="2 primitives per slot"):
        task_learner(config, RetrievalEnv(physics=False))


@pytest.mark.slow
def test_reproduce_retrieval_with_the_deep_agent(tmp_path: Path) -> None:
    from ugrl.experiments.retrieval import run_retrieval

    config = with_learner(RunConfig(retrieval=RetrievalExperiment(camera_size=96)), "deep")
    metrics = run_retrieval(config, tmp_path)
    saved = json.loads((tmp_path / "metrics.json").read_text())
    assert saved["learner"] == "deep" and metrics["success"], metrics["options"]
    assert saved["route"][0] == "start/seek" and saved["route"][-1] == "start/carry"
    assert (tmp_path / "strip.png").stat().st_size > 0
