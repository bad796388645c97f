"""``user_reward.horizon: learned``: H from the learner's own experience, never below H_w
where outcomes are deterministic, exact once every option was tried."""

from __future__ import annotations

from importlib import resources
from pathlib import Path

import numpy as np
import pytest

from algos.learned_horizon import LearnedHorizon, LearnedHorizonLearner, fallback_horizon
from algos.transition import Transition
from envs.smdp import OptionModel
from envs.smdp_values import weighted_horizon
from ugrl.config import EnvConfig, LearnerConfig, MapConfig, RunConfig, UserRewardConfig
from ugrl.evaluation.runs import run_one
from ugrl.evaluation.schema import EvalConfig
from ugrl.experiments.common import build_env, build_setup

GAMMA = 0.99
HANDMADE = sorted(Path(str(resources.files("envs") / "maps" / "handmade")).glob("*.txt"))


def _transitions(model: OptionModel) -> list[Transition]:
    """Every applicable option of ``model`` once, as the robot would execute it."""
    out = []
    for s, a in zip(*np.nonzero(model.mask), strict=True):
        nxt = int(model.next_state[s, a])
        done = nxt == model.goal
        out.append(
            Transition(
                int(s),
                int(a),
                model.goal_reward if done else 0.0,
                float(model.duration[s, a]),
                nxt,
                model.mask[nxt],
                done,
            )
        )
    return out


def _model(path: Path) -> OptionModel:
    return build_env(RunConfig(map=MapConfig(path=path), env=EnvConfig())).model


@pytest.mark.parametrize("path", HANDMADE, ids=lambda p: p.stem)
def test_fallback_is_never_below_h_w_and_coverage_gives_it_exactly(path: Path) -> None:
    model = _model(path)
    assert model.deterministic
    exact = weighted_horizon(model, GAMMA)
    assert fallback_horizon(model.n_states) >= exact
    estimate = LearnedHorizon(model.mask, GAMMA)
    steps = _transitions(model)
    for t in steps[:-1]:
        assert not estimate.observe(t) or estimate.refined
        assert estimate.horizon == fallback_horizon(model.n_states)  # partial: the fallback
    estimate.observe(steps[-1])
    assert estimate.refined and estimate.deterministic
    assert estimate.horizon == exact


def test_states_keeps_the_fallback_and_two_outcomes_are_flagged() -> None:
    spiral = next(p for p in HANDMADE if p.stem == "spiral")
    model = _model(spiral)  # H_w = n_states - 1: the fallback is tight
    assert weighted_horizon(model, GAMMA) == fallback_horizon(model.n_states)
    estimate = LearnedHorizon(model.mask, GAMMA, refine=False)
    steps = _transitions(model)
    for t in steps:
        estimate.observe(t)
    assert not estimate.refined and estimate.horizon == fallback_horizon(model.n_states)
    estimate.observe(steps[0]._replace(duration=steps[0].duration + 1.0))
    assert not estimate.deterministic


def test_the_learner_clamps_with_the_current_estimate() -> None:
    config = RunConfig(
        map=MapConfig(name="default"),
        env=EnvConfig(),
        learner=LearnerConfig(alpha=1.0, epsilon=0.3),
        user_reward=UserRewardConfig(horizon="learned"),
    )
    setup = build_setup(config)
    learner = setup.learner
    assert isinstance(learner, LearnedHorizonLearner)
    assert learner.user_reward is not None and learner.user_reward.bounds is not None
    assert learner.user_reward.bounds.horizon == setup.bounds.horizon == setup.model.n_states - 1
    for t in _transitions(setup.model):
        learner.update(t)
    assert learner.user_reward.bounds.horizon == weighted_horizon(setup.model, GAMMA) == 4.0
    deep = config.model_copy(update={"learner": LearnerConfig(kind="deep")})
    with pytest.raises(ValueError, match="estimated by the tabular learner"):
        build_setup(deep)


def test_ours_exact_h_is_the_ablation_row() -> None:
    grid = EvalConfig.model_validate(
        {
            "seeds": 1,
            "episodes": 5,
            "command_episodes": 2,
            "workers": 1,
            "methods": ["ours", "ours_exact_h"],
            "users": ["helpful"],
            "user_reward": {"horizon": "learned"},
        }
    )
    learned = run_one(grid, 0, "ours", "helpful", 0)
    exact = run_one(grid, 0, "ours_exact_h", "helpful", 0)
    assert learned["horizon"] == 10.0  # 11 via points, options not all tried in 5 episodes
    assert exact["horizon"] == 4.0
    with pytest.raises(ValueError, match="deep_ours need 'auto' or a number"):
        EvalConfig.model_validate({**grid.model_dump(), "methods": ["ours", "deep_ours"]})


def test_a_stochastic_world_is_refused() -> None:
    doors = Path(str(resources.files("envs") / "maps" / "handmade_world")) / "offices_door.txt"
    config = RunConfig(
        map=MapConfig(path=doors), env=EnvConfig(), user_reward=UserRewardConfig(horizon="learned")
    )
    with pytest.raises(ValueError, match="a bound only with deterministic outcomes"):
        build_setup(config)
