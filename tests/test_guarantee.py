"""The theorem of theory.md section 4, on random SMDPs and adversarial users."""

import numpy as np
from hypothesis import HealthCheck, given, settings
from hypothesis import strategies as st

from algos.bias import BiasTable
from algos.bounds import UserRewardBounds
from algos.user_reward import TabularUserReward
from envs.smdp import OptionModel, masked_max
from envs.smdp_values import greedy_rollout, q_values, task_horizon, task_q_values
from tests.strategies import command_sequences, make_model, option_models


def composite_policy_check(
    model: OptionModel, bias: BiasTable, bounds: UserRewardBounds | None, gamma: float, beta: float
) -> list[tuple[int, bool, bool, float, float]]:
    """(start, reached, looped, task value kept, optimum) of the composite-optimal policy."""
    q_task = task_q_values(model, gamma)
    r_user = TabularUserReward(bias, beta, bounds).rewards(q_task)
    q_comp = q_values(model, gamma, model.task_reward(gamma) + r_user)
    v_task = masked_max(q_task, model.mask)
    out = []
    for start in range(model.n_states):
        if start == model.goal or v_task[start] <= 0:
            continue
        rollout = greedy_rollout(model, q_comp, start, gamma)
        out.append((start, rollout.reached_goal, rollout.looped, rollout.task_value, v_task[start]))
    return out


def loop_commands(model: OptionModel, q_task: np.ndarray, bias: BiasTable, repeats: int) -> bool:
    """Command a two-state loop as often as ``repeats``; False when the model has none."""
    for s in range(model.n_states):
        for a in np.flatnonzero(model.mask[s]):
            t = int(model.next_state[s, a])
            back = [b for b in np.flatnonzero(model.mask[t]) if model.next_state[t, b] == s]
            if back:
                for _ in range(repeats):
                    bias.encourage(s, int(a))
                    bias.encourage(t, int(back[0]))
                return True
    return False


def penalise_goalward(
    model: OptionModel, q_task: np.ndarray, bias: BiasTable, repeats: int
) -> None:
    """Discourage every task-optimal option, in every state."""
    for s in range(model.n_states):
        if model.mask[s].any():
            best = int(np.argmax(np.where(model.mask[s], q_task[s], -np.inf)))
            for _ in range(repeats):
                bias.discourage(s, best)


params = st.tuples(
    st.floats(0.0, 0.9), st.floats(0.05, 1.0), st.floats(0.9, 0.995), st.floats(0.1, 50.0)
)


@settings(max_examples=150, deadline=None, suppress_health_check=[HealthCheck.too_slow])
@given(
    data=st.data(),
    model=option_models(),
    p=params,
    adversary=st.sampled_from(["random", "loop", "penalise"]),
)
def test_composite_policy_keeps_guaranteed_task_value(
    data: st.DataObject, model: OptionModel, p: tuple[float, float, float, float], adversary: str
) -> None:
    lam_frac, kappa, gamma, beta = p
    lam = lam_frac * kappa * 0.95
    q_task = task_q_values(model, gamma)
    bounds = UserRewardBounds(lam, kappa, task_horizon(model, q_task, gamma))
    bias = BiasTable(model.mask)
    if adversary == "random":
        for s, a, sign in data.draw(command_sequences(model)):
            (bias.encourage if sign > 0 else bias.discourage)(s, a)
    elif adversary == "loop":
        loop_commands(model, q_task, bias, repeats=data.draw(st.integers(1, 100)))
    else:
        penalise_goalward(model, q_task, bias, repeats=data.draw(st.integers(1, 100)))
    fraction = 1 - lam / kappa
    for start, reached, looped, kept, optimum in composite_policy_check(
        model, bias, bounds, gamma, beta
    ):
        assert reached and not looped, f"start {start} does not reach the goal"
        assert kept >= fraction * optimum - 1e-9, (start, kept, optimum, fraction)


def test_without_the_clamp_commanded_loops_are_followed_forever() -> None:
    """The bounds are necessary: the same loop commands, unclamped, trap the greedy policy."""
    found = 0
    for seed in range(40):
        rng = np.random.default_rng(seed)
        n = int(rng.integers(4, 9))
        model = make_model(rng.random((n, 2 * n)) < 0.4, rng.uniform(1, 25, (n, 2 * n)), goal=n - 1)
        q_task = task_q_values(model, 0.98)
        bias = BiasTable(model.mask)
        if not loop_commands(model, q_task, bias, repeats=10):
            continue
        bounded = composite_policy_check(
            model, bias, UserRewardBounds(0.3, 0.6, model.n_states), 0.98, 1.0
        )
        unbounded = composite_policy_check(model, bias, None, 0.98, 1.0)
        assert all(reached for _, reached, *_ in bounded)
        found += any(looped for _, _, looped, *_ in unbounded)
    assert found >= 10


@settings(max_examples=8, deadline=None)
@given(
    size=st.integers(24, 48),
    map_seed=st.integers(0, 10_000),
    adversary=st.sampled_from(["loop", "penalise"]),
    repeats=st.integers(1, 50),
)
def test_guarantee_on_generated_maps(
    size: int, map_seed: int, adversary: str, repeats: int
) -> None:
    """The same property on option models planned by the controllers on generated homes."""
    from envs.maps import generate_map
    from envs.smdp import build_option_model

    model = build_option_model(generate_map(size, seed=map_seed), clearance=1.0, option_range=30.0)
    gamma, lam, kappa = 0.99, 0.5, 0.6
    q_task = task_q_values(model, gamma)
    bounds = UserRewardBounds(lam, kappa, task_horizon(model, q_task, gamma))
    bias = BiasTable(model.mask)
    if adversary == "loop":
        loop_commands(model, q_task, bias, repeats)
    else:
        penalise_goalward(model, q_task, bias, repeats)
    checks = composite_policy_check(model, bias, bounds, gamma, beta=5.0)
    assert checks, "the generated map has no start from which the goal is reachable"
    for start, reached, looped, kept, optimum in checks:
        assert reached and not looped, f"start {model.state_names[start]} does not reach the goal"
        assert kept >= (1 - lam / kappa) * optimum - 1e-9


class _LooseUpper(UserRewardBounds):
    """The upper bound without its ``(1 - kappa)`` margin, raised past the best task action."""

    def upper(self, q_task, v_task):  # type: ignore[no-untyped-def]
        return 1.5 * (v_task - q_task)


def test_loosening_the_upper_bound_breaks_the_guarantee() -> None:
    """The upper bound's margin is necessary too: without it, the same loop commands win."""
    gamma, lam, kappa = 0.98, 0.3, 0.6
    violations = 0
    for seed in range(40):
        rng = np.random.default_rng(seed)
        n = int(rng.integers(4, 9))
        model = make_model(rng.random((n, 2 * n)) < 0.4, rng.uniform(1, 25, (n, 2 * n)), goal=n - 1)
        q_task = task_q_values(model, gamma)
        bias = BiasTable(model.mask)
        if not loop_commands(model, q_task, bias, repeats=20):
            continue
        loose = _LooseUpper(lam, kappa, task_horizon(model, q_task, gamma))
        for _, reached, looped, kept, optimum in composite_policy_check(
            model, bias, loose, gamma, 5.0
        ):
            violations += looped or not reached or kept < (1 - lam / kappa) * optimum - 1e-9
    assert violations > 0


@settings(max_examples=60, deadline=None, suppress_health_check=[HealthCheck.too_slow])
@given(
    data=st.data(),
    model=option_models(),
    p=params,
    adversary=st.sampled_from(["random", "loop", "penalise"]),
)
def test_the_planning_learner_keeps_guaranteed_task_value(
    data: st.DataObject, model: OptionModel, p: tuple[float, float, float, float], adversary: str
) -> None:
    """The same theorem for the learner itself with planning (``algos.planning``): it has
    executed every option once, planned to convergence through its own update (the clamp from
    its current ``Q_T``), and its composite-greedy policy keeps the guaranteed value."""
    from algos.tabular import SMDPQLearner
    from algos.transition import Transition

    lam_frac, kappa, gamma, beta = p
    lam = lam_frac * kappa * 0.95
    q_task = task_q_values(model, gamma)
    bounds = UserRewardBounds(lam, kappa, task_horizon(model, q_task, gamma))
    bias = BiasTable(model.mask)
    if adversary == "random":
        for s, a, sign in data.draw(command_sequences(model)):
            (bias.encourage if sign > 0 else bias.discourage)(s, a)
    elif adversary == "loop":
        loop_commands(model, q_task, bias, repeats=data.draw(st.integers(1, 100)))
    else:
        penalise_goalward(model, q_task, bias, repeats=data.draw(st.integers(1, 100)))
    reward = TabularUserReward(bias, beta, bounds)
    learner = SMDPQLearner(
        model.mask, gamma, alpha=1.0, epsilon=0.0, user_reward=reward, planning=1000
    )
    learner.enable_planning(1000, threshold=1e-12)
    for s, a in zip(*np.nonzero(model.mask), strict=True):
        nxt = int(model.next_state[s, a])
        goal = nxt == model.goal
        learner.update(
            Transition(
                int(s), int(a), float(goal), float(model.duration[s, a]), nxt, model.mask[nxt], goal
            )
        )
    assert learner.planner is not None
    while learner.planner.sweep():
        pass
    np.testing.assert_allclose(learner.q_task[model.mask], q_task[model.mask], atol=1e-9)
    v_task = masked_max(q_task, model.mask)
    for start in range(model.n_states):
        if start == model.goal or v_task[start] <= 0:
            continue
        rollout = greedy_rollout(model, learner.q_comp, start, gamma)
        assert rollout.reached_goal and not rollout.looped, f"start {start}"
        assert rollout.task_value >= (1 - lam / kappa) * v_task[start] - 1e-6
