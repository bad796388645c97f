"""The disliked fraction and its bounded ceiling (algos.adherence) against a brute-force search
over every stationary policy of tiny option models."""

from __future__ import annotations

import itertools

import numpy as np
import pytest

from algos.adherence import disliked_ceiling, disliked_fraction, rule_user_reward
from algos.bounds import UserRewardBounds
from envs.random_smdp import random_model
from envs.rule_users import AvoidZone, disliked_table
from envs.smdp import OptionModel
from envs.smdp_values import policy_values, weighted_horizon
from tests.test_rule_users import TINY

GAMMA = 0.95


def policies(model: OptionModel):
    choices = [
        np.flatnonzero(model.mask[s]) if model.mask[s].any() else np.array([0])
        for s in range(model.n_states)
    ]
    for combo in itertools.product(*choices):
        yield np.array(combo)


def best_values(model: OptionModel, reward: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """(optimal V at every state, a policy reaching it) by enumeration; the optimal policy
    of an MDP is optimal at every state at once, so the state-wise max is one policy's."""
    best_v, best_p = None, None
    for policy in policies(model):
        v = policy_values(model, policy, GAMMA, reward)
        if best_v is None or v.sum() > best_v.sum() + 1e-12:
            best_v, best_p = v, policy
    assert best_v is not None and best_p is not None
    return best_v, best_p


def brute_ceiling(model: OptionModel, disliked: np.ndarray, bounds: UserRewardBounds) -> float:
    r_task = model.task_reward(GAMMA)
    v_star, _ = best_values(model, r_task)
    v_star[model.goal] = 0.0
    discounted = GAMMA ** np.where(model.mask, model.duration, 0.0)
    q_task = np.where(model.mask, r_task + discounted * v_star[model.next_state], 0.0)
    low = -(bounds.lam / bounds.horizon) * np.maximum(v_star, 0.0)[:, None]
    up = (1 - bounds.kappa) * (v_star[:, None] - q_task)
    r_user = np.zeros(model.mask.shape)
    for s in range(model.n_states):
        d = disliked[s] & model.mask[s]
        if 0 < d.sum() < model.mask[s].sum():  # the saturated zero-sum bias: l or u
            r_user[s] = np.where(model.mask[s], np.where(d, low[s], up[s]), 0.0)
    _, policy = best_values(model, r_task + r_user)
    state, seen, hits = model.start, [], []
    while state != model.goal and state not in seen and model.mask[state].any():
        seen.append(state)
        hits.append(bool(disliked[state, policy[state]]))
        state = int(model.next_state[state, policy[state]])
    return float(np.mean(hits)) if hits else 0.0


def test_the_ceiling_equals_a_brute_force_search_over_policies() -> None:
    rng = np.random.default_rng(5)
    checked, values = 0, []
    while checked < 25:
        model = random_model(rng, 4, density=0.6, durations=(1.0, 12.0))
        if not best_values(model, model.task_reward(GAMMA))[0][model.start] > 0:
            continue  # the goal is out of reach from the start: nothing to route
        disliked = model.mask & (rng.random(model.mask.shape) < 0.5)
        bounds = UserRewardBounds(0.5, 0.6, max(1.0, weighted_horizon(model, GAMMA)))
        got = disliked_ceiling(model, disliked, GAMMA, bounds)
        assert got == pytest.approx(brute_ceiling(model, disliked, bounds), abs=1e-12)
        values.append(got)
        checked += 1
    # not a trivial agreement: some routes can shun every disliked option, some cannot
    assert min(values) == 0.0 and max(values) > 0.0


def test_the_ceiling_on_the_tiny_map_and_the_fraction_of_a_route() -> None:
    from envs.maps import parse_map
    from envs.smdp import build_option_model

    gmap = parse_map(TINY)
    model = build_option_model(gmap)
    disliked = disliked_table(gmap, model, AvoidZone())
    bounds = UserRewardBounds(0.5, 0.6, max(1.0, weighted_horizon(model, 0.99)))
    # the detour round the zone costs 1.4 of 12 cells: a bounded user can ask for it
    assert disliked_ceiling(model, disliked, 0.99, bounds) == 0.0
    r_user = rule_user_reward(model, disliked, 0.99, bounds)
    start = model.start
    assert (r_user[start][disliked[start]] < 0).all()
    assert (r_user[start][model.mask[start] & ~disliked[start]] >= 0).all()
    # one command each is weaker than the saturated user, never stronger
    one = rule_user_reward(model, disliked, 0.99, bounds, commands=1)
    assert (np.abs(one) <= np.abs(r_user) + 1e-15).all()
    line_goal = model.action_index("line", "goal")
    assert disliked_fraction(disliked, [start], [line_goal]) == 1.0
    assert disliked_fraction(disliked, [], []) == 0.0
