"""Values at any scale: the certificate and ``H_w`` do not depend on how small task values are.

Every value here is a product of ``gamma ** tau`` terms, so a long route is worth far less
than any absolute tolerance (``0.99 ** 3000 = 8e-14``) and a longer one underflows. The
checks: the counterexample a cut-off at ``1e-12`` got wrong, the same models shifted to
value scale ``1e-300``, and an independent brute force in 50-digit arithmetic.
"""

from __future__ import annotations

import itertools
import json
import math
from pathlib import Path

import mpmath
import numpy as np
import pytest
from hypothesis import assume, given, settings
from hypothesis import strategies as st

from algos.bounds import UserRewardBounds
from algos.certify import certify
from envs.smdp import OptionModel, model_from_options
from envs.smdp_values import (
    ScaleError,
    scaled_task,
    task_q_values,
    weighted_horizon,
)
from ugrl.cli import main

Option = tuple[str, str, list[tuple[str, float, float]]]

mpmath.mp.dps = 50


def hop_chain(direct: float, hop: float, fin: float, stochastic: bool = False) -> list[Option]:
    """Two hops and a finish beside a direct option in each of the first two states: the
    best route is hop-hop-fin, and lowering both hops makes the direct option look best."""
    finish = [("G", 1.0, fin)] if not stochastic else [("G", 0.95, fin), ("s0", 0.05, hop)]
    return [
        ("s0", "direct", [("G", 1.0, direct)]),
        ("s0", "hop", [("s1", 1.0, hop)]),
        ("s1", "direct", [("G", 1.0, direct)]),
        ("s1", "hop", [("s2", 1.0, hop)]),
        ("s2", "fin", finish),
    ]


def build(options: list[Option]) -> OptionModel:
    states = list(dict.fromkeys([o[0] for o in options] + ["G"]))
    return model_from_options(states, "G", options)


def shifted(options: list[Option], shift: float) -> list[Option]:
    """Every outcome that arrives at the goal ``shift`` time units longer: every route's
    value times ``gamma ** shift``, nothing else changes."""
    return [
        (s, name, [(nxt, p, tau + shift if nxt == "G" else tau) for nxt, p, tau in outcomes])
        for s, name, outcomes in options
    ]


# --- an independent reference: every policy and every corner, 50 digits -----------------


def _outcomes(model: OptionModel, s: int, a: int) -> list[tuple[float, int, float]]:
    """The possible ``(p, next state, duration)`` of option ``a`` in ``s``."""
    out = model.outcome_table
    rows = zip(out.prob[s, a], out.next_state[s, a], out.duration[s, a], strict=True)
    return [(float(p), int(nxt), float(tau)) for p, nxt, tau in rows if p > 0]


def _policy_values(model: OptionModel, policy: dict[int, int], gamma: float, reward) -> list:
    """``V^policy`` by one mpmath linear solve; ``reward(s, a)`` is an mpf."""
    matrix = mpmath.eye(model.n_states)
    rhs = mpmath.matrix(model.n_states, 1)
    for s, a in policy.items():
        rhs[s] = reward(s, a)
        for p, nxt, tau in _outcomes(model, s, a):
            if nxt != model.goal:
                matrix[s, nxt] -= mpmath.mpf(p) * mpmath.power(gamma, tau)
    return list(mpmath.lu_solve(matrix, rhs))


def _task_reward(model: OptionModel, gamma: float):
    def reward(s: int, a: int):
        return mpmath.fsum(
            mpmath.mpf(p) * mpmath.power(gamma, tau)
            for p, nxt, tau in _outcomes(model, s, a)
            if nxt == model.goal
        )

    return reward


def brute_force(model: OptionModel, gamma: float, lam: float, kappa: float, horizon: float):
    """(H_w, least kept fraction over every corner): enumerating every stationary policy."""
    acting = [s for s in range(model.n_states) if model.mask[s].any()]
    choices = [np.flatnonzero(model.mask[s]).tolist() for s in acting]
    policies = [dict(zip(acting, pick, strict=True)) for pick in itertools.product(*choices)]
    r_task = _task_reward(model, gamma)
    values = [_policy_values(model, pi, gamma, r_task) for pi in policies]
    v_star = [max(v[s] for v in values) for s in range(model.n_states)]
    q = {}
    for v in values:  # Q*(s, a) from the policy that is optimal after a
        if all(v[s] >= v_star[s] * (1 - mpmath.mpf(10) ** -30) for s in acting):
            optimal_values = v
    for s in acting:
        for a in np.flatnonzero(model.mask[s]).tolist():
            q[s, a] = r_task(s, a) + _expected(model, s, a, gamma, optimal_values)
    reaching = [s for s in acting if v_star[s] > 0]
    best = {s: max(q[s, a] for a in np.flatnonzero(model.mask[s]).tolist()) for s in acting}
    optimal_sets = {
        s: [a for a in np.flatnonzero(model.mask[s]).tolist() if q[s, a] >= best[s] * (1 - 1e-30)]
        for s in acting
    }
    h_w = mpmath.inf  # the task-optimal policy with the fewest weighted decisions
    for pick in itertools.product(*(optimal_sets[s] for s in acting)):
        pi = dict(zip(acting, pick, strict=True))
        w = _policy_values(model, pi, gamma, lambda s, a: v_star[s])
        h_w = min(h_w, max([mpmath.mpf(1), *(w[s] / v_star[s] for s in reaching)]))
    options = [(s, a) for s in acting for a in np.flatnonzero(model.mask[s]).tolist()]
    worst = mpmath.mpf(1)
    for corner in itertools.product((False, True), repeat=len(options)):
        up = dict(zip(options, corner, strict=True))

        def composite(s: int, a: int, up=up):
            bound = (1 - kappa) * (best[s] - q[s, a]) if up[s, a] else -(lam / horizon) * best[s]
            return r_task(s, a) + bound

        comp = [_policy_values(model, pi, gamma, composite) for pi in policies]
        top = [max(c[s] for c in comp) for s in range(model.n_states)]
        for c, v in zip(comp, values, strict=True):
            if all(c[s] >= top[s] - abs(top[s]) * 1e-30 for s in acting):
                worst = min(worst, min(v[s] / v_star[s] for s in reaching))
    return float(h_w), float(worst)


def _expected(model: OptionModel, s: int, a: int, gamma: float, values: list):
    return mpmath.fsum(
        mpmath.mpf(p) * mpmath.power(gamma, tau) * values[nxt]
        for p, nxt, tau in _outcomes(model, s, a)
        if nxt != model.goal
    )


# --- the counterexample and its variants ------------------------------------------------


@pytest.mark.parametrize(
    ("gamma", "durations", "stochastic"),
    [(0.99, (4000, 1, 2800), False), (0.5, (60, 1, 41), False), (0.99, (4000, 1, 2800), True)],
)
def test_the_tiny_value_counterexample_gets_the_true_verdict(
    gamma: float, durations: tuple[float, float, float], stochastic: bool
) -> None:
    model = build(hop_chain(*durations, stochastic=stochastic))
    h_w_ref, _ = brute_force(model, gamma, 0.3, 0.6, 1.0)
    h_w = weighted_horizon(model, gamma)
    assert h_w == pytest.approx(h_w_ref, rel=1e-9)
    assert h_w > 3 - 1e-9  # three decisions on the best route (and retries)
    at_h_w = certify(model, gamma, UserRewardBounds(0.3, 0.6, h_w))
    assert at_h_w.holds and at_h_w.exhaustive
    at_one = certify(model, gamma, UserRewardBounds(0.3, 0.6, 1.0))
    _, worst_ref = brute_force(model, gamma, 0.3, 0.6, 1.0)
    assert not at_one.holds
    assert at_one.worst_kept == pytest.approx(worst_ref, rel=1e-9)
    assert at_one.worst_kept < 0.5


def test_the_counterexample_value_is_exact() -> None:
    model = build(hop_chain(4000, 1, 2800))
    task = scaled_task(model, 0.99)
    assert task.log_scale[0] == pytest.approx(2802 * math.log(0.99), rel=1e-12)
    # absolute values are the same numbers where they are representable
    assert task_q_values(model, 0.99)[0].max() == pytest.approx(0.99**2802, rel=1e-12)
    at_one = certify(model, 0.99, UserRewardBounds(0.3, 0.6, 1.0))
    # the worst user: from s0 one hop, then direct (4001 time units against 2802)
    assert at_one.worst_kept == pytest.approx(0.99**1199, rel=1e-9)


def test_a_fixed_horizon_just_above_h_w_holds(tmp_path: Path) -> None:
    spec = {
        "gamma": 0.99,
        "lam": 0.3,
        "kappa": 0.6,
        "horizon": 3.06,
        "goal": "G",
        "options": [
            {"state": s, "name": name, "outcomes": [{"next": n, "p": p, "duration": d}]}
            for s, name, [(n, p, d)] in hop_chain(4000, 1, 2800)
        ],
    }
    path = tmp_path / "chain.json"
    path.write_text(json.dumps(spec))
    assert main(["guarantee", "--smdp", str(path)]) == 0
    spec["horizon"] = 1
    path.write_text(json.dumps(spec))
    assert main(["guarantee", "--smdp", str(path)]) == 1


def test_an_option_whose_discount_rounds_to_one_is_refused() -> None:
    model = build([("s0", "wait", [("s0", 1.0, 1e-20)]), ("s0", "go", [("G", 1.0, 1.0)])])
    with pytest.raises(ScaleError, match=r"'wait' in state 's0'.*rounds to 1\.0"):
        weighted_horizon(model, 0.99)


def test_a_discount_that_underflows_is_exact_in_log_space() -> None:
    """``0.5 ** 2000 == 0.0`` in floating point; the scaled solve still ranks and counts."""
    model = build(hop_chain(2100, 1, 2000))
    assert 0.5**2001 == 0.0
    task = scaled_task(model, 0.5)
    assert task.log_scale[0] == pytest.approx(2002 * math.log(0.5), rel=1e-12)
    assert weighted_horizon(model, 0.5) == 3
    assert not certify(model, 0.5, UserRewardBounds(0.3, 0.6, 1.0)).holds


# --- the same model at value scales 1 and 1e-300 ----------------------------------------


@st.composite
def small_models(draw: st.DrawFn) -> tuple[list[Option], float]:
    """Random 2-3 state SMDPs (some stochastic) with durations up to 10^4, gamma in [0.5, 1);
    the last state's first option can reach the goal, so the goal is always a state."""
    gamma = draw(st.sampled_from([0.5, 0.8, 0.95, 0.99, 0.999]))
    n = draw(st.integers(2, 3))
    states = [f"s{i}" for i in range(n)]
    duration = st.floats(1.0, 1e4) if gamma > 0.9 else st.floats(0.5, 60.0)
    options: list[Option] = []
    for s in states:
        names = draw(st.lists(st.sampled_from(["a", "b"]), min_size=1, max_size=2, unique=True))
        for name in names:
            targets = draw(st.lists(st.sampled_from([*states, "G"]), min_size=1, max_size=2))
            if s == states[-1] and name == names[0]:
                targets = ["G", *targets[:1]]
            weights = [draw(st.floats(0.1, 1.0)) for _ in targets]
            outcomes = [
                (t, w / sum(weights), draw(duration)) for t, w in zip(targets, weights, strict=True)
            ]
            options.append((s, name, outcomes))
    return options, gamma


def _normalised(options: list[Option]) -> list[Option]:
    out = []
    for s, name, outcomes in options:
        merged: dict[str, tuple[float, float]] = {}
        for nxt, p, tau in outcomes:
            q, t = merged.get(nxt, (0.0, tau))
            merged[nxt] = (q + p, t)
        total = sum(p for p, _ in merged.values())
        out.append((s, name, [(n, p / total, t) for n, (p, t) in merged.items()]))
    return out


LAM, KAPPA = 0.3137, 0.6271
"""Bounds for the random models: round numbers make exact ties between composite values
(a gap of 0.5 raised by 0.4 of it equals 1 lowered by 0.3), where either policy is optimal."""


@settings(max_examples=40, deadline=None)
@given(case=small_models())
def test_scale_1e300_gets_the_same_certificate(case: tuple[list[Option], float]) -> None:
    options, gamma = case
    options = _normalised(options)
    base = build(options)
    assume(scaled_task(base, gamma).reaching.any())
    shift = 300 * math.log(10) / -math.log(gamma)
    tiny = build(_normalised(shifted(options, shift)))
    h_base, h_tiny = weighted_horizon(base, gamma), weighted_horizon(tiny, gamma)
    assert h_tiny == pytest.approx(h_base, rel=1e-6)
    for horizon in (1.0, h_base):
        bounds = UserRewardBounds(LAM, KAPPA, horizon)
        one, small = certify(base, gamma, bounds), certify(tiny, gamma, bounds)
        assert small.worst_kept == pytest.approx(one.worst_kept, rel=1e-6, abs=1e-9)
        assert small.holds == one.holds or abs(one.worst_kept - one.bound) < 1e-6


@settings(max_examples=10, deadline=None)
@given(case=small_models(), scale=st.sampled_from([0.0, 30.0, 300.0]))
def test_the_certifier_equals_a_brute_force_at_every_scale(
    case: tuple[list[Option], float], scale: float
) -> None:
    options, gamma = case
    shift = scale * math.log(10) / -math.log(gamma)
    model = build(_normalised(shifted(_normalised(options), shift)))
    assume(scaled_task(model, gamma).reaching.any() and int(model.mask.sum()) <= 5)
    h_w_ref, _ = brute_force(model, gamma, LAM, KAPPA, 1.0)
    assert weighted_horizon(model, gamma) == pytest.approx(h_w_ref, rel=1e-6)
    for horizon in (1.0, max(1.0, h_w_ref)):
        _, worst = brute_force(model, gamma, LAM, KAPPA, horizon)
        cert = certify(model, gamma, UserRewardBounds(LAM, KAPPA, horizon))
        assert cert.worst_kept == pytest.approx(worst, rel=1e-6, abs=1e-9)
