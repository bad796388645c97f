"""Exact values of a known SMDP: value iteration, policy evaluation, ``W`` and ``H_w``.

Used where the theory needs an exact ``Q_T`` (the guarantee tests, the evaluation's shortest
paths, the horizon ``H``); the learners never see it.

    Q(s, a) = r(s, a) + sum_k p_k gamma ** tau_k * max_{a' applicable in s'_k} Q(s'_k, a')

with the goal terminal (value 0 after arrival); a deterministic model is the one-outcome
case (:attr:`envs.smdp.OptionModel.outcome_table`).

``W`` and ``H_w`` are ``theory.md`` section 4a: ``W(s) = E[gamma**T * N]`` along a
task-optimal policy (``N`` options before arrival at time ``T``) solves
``W(s) = V_T(s) + E[gamma**tau * W(s')]``, and the bound's ``H`` must be at least
``H_w = max_s W(s) / V_T(s)``.
"""

from __future__ import annotations

import math
from collections.abc import Sequence
from dataclasses import dataclass

import numpy as np

from algos.bounds import masked_max
from envs.smdp import OptionModel


def q_values(
    model: OptionModel,
    gamma: float,
    reward: np.ndarray,
    tol: float = 1e-12,
    max_iter: int = 100_000,
) -> np.ndarray:
    """Value iteration for a reward table ``reward[s, a]``; 0 on inapplicable options.

    With stochastic outcomes a self-loop slows the contraction, so the iterate is polished:
    the greedy policy's values are solved exactly (:func:`policy_values`) and backed up once,
    which makes ``Q`` exact to rounding instead of to ``tol / (1 - contraction)``.
    Deterministic models are returned as iterated (bit-identical to the one-outcome code).
    """
    discount, nxt = discounted_outcomes(model, gamma)
    q = np.zeros(model.mask.shape)
    for _ in range(max_iter):
        v = masked_max(q, model.mask)
        v[model.goal] = 0.0
        new_q = np.where(model.mask, reward + (discount * v[nxt]).sum(axis=-1), 0.0)
        if np.max(np.abs(new_q - q)) <= tol:
            if model.deterministic:
                return new_q
            v = policy_values(model, greedy_policy(model, new_q), gamma, reward)
            return np.where(model.mask, reward + (discount * v[nxt]).sum(axis=-1), 0.0)
        q = new_q
    raise RuntimeError(f"value iteration did not converge in {max_iter} iterations")


def discounted_outcomes(model: OptionModel, gamma: float) -> tuple[np.ndarray, np.ndarray]:
    """``p_k * gamma ** tau_k`` per (s, a, k) (0 on padding) and the next states (0 on padding)."""
    out = model.outcome_table
    possible = out.prob > 0
    discount = np.where(possible, out.prob * gamma ** np.where(possible, out.duration, 0.0), 0.0)
    return discount, np.where(possible, out.next_state, 0)


def transition_matrix(model: OptionModel, policy: np.ndarray, gamma: float) -> np.ndarray:
    """``P[s, s'] = E[gamma ** tau; s' | s, policy(s)]``, 0 in the goal and where nothing applies.

    ``policy[s]`` is the option taken in ``s`` (ignored where no option applies).
    """
    discount, nxt = discounted_outcomes(model, gamma)
    n = model.n_states
    matrix = np.zeros((n, n))
    for s in range(n):
        if s == model.goal or not model.mask[s].any():
            continue
        np.add.at(matrix[s], nxt[s, policy[s]], discount[s, policy[s]])
    return matrix


def policy_values(
    model: OptionModel, policy: np.ndarray, gamma: float, reward: np.ndarray
) -> np.ndarray:
    """Exact ``V^policy`` for a reward table, by one linear solve ``(I - P) V = r_policy``.

    Every duration is > 0, so ``P`` is strictly sub-stochastic and the solve is well posed,
    also for policies that never reach the goal (their value is discounted to 0).
    """
    matrix = transition_matrix(model, policy, gamma)
    acting = np.array(model.mask.any(axis=1))
    acting[model.goal] = False
    r = np.where(acting, reward[np.arange(model.n_states), policy], 0.0)
    return np.linalg.solve(np.eye(model.n_states) - matrix, r)


def greedy_policy(model: OptionModel, q: np.ndarray) -> np.ndarray:
    """``argmax_a q`` over applicable options per state (ties: lowest index; 0 if none)."""
    return np.argmax(np.where(model.mask, q, -np.inf), axis=1)


def task_optimal(model: OptionModel, q_task: np.ndarray, rtol: float = 1e-9) -> np.ndarray:
    """Applicable options whose ``Q_T`` equals ``V_T`` to ``rtol`` (ties of value iteration)."""
    v = masked_max(q_task, model.mask)[:, None]
    return model.mask & (q_task >= v - rtol * np.maximum(np.abs(v), 1e-300))


def w_values(
    model: OptionModel,
    gamma: float,
    q_task: np.ndarray | None = None,
    tol: float = 1e-13,
    max_iter: int = 1_000_000,
) -> np.ndarray:
    """``W(s) = E[gamma**T * N]`` along the task-optimal policy with the least ``W``.

    The second Bellman equation of ``theory.md`` section 4a,
    ``W(s) = V_T(s) + min over task-optimal a of E[gamma**tau W(s') | s, a]``, ``W(goal) = 0``:
    any task-optimal policy serves the proof, so ties take the one with the fewest weighted
    decisions. A contraction (every duration > 0), iterated to ``tol``; then the linear
    equation of the minimising policy is solved exactly.
    """
    q = task_q_values(model, gamma) if q_task is None else q_task
    v = masked_max(q, model.mask)
    v[model.goal] = 0.0
    optimal = task_optimal(model, q)
    discount, nxt = discounted_outcomes(model, gamma)
    w = np.zeros(model.n_states)
    for _ in range(max_iter):
        ahead = np.where(optimal, (discount * w[nxt]).sum(axis=-1), np.inf)
        new_w = v + np.where(optimal.any(axis=1), ahead.min(axis=1), 0.0)
        new_w[model.goal] = 0.0
        if np.max(np.abs(new_w - w)) <= tol * max(1.0, float(np.max(np.abs(new_w)))):
            policy = np.argmin(np.where(optimal, (discount * new_w[nxt]).sum(axis=-1), np.inf), 1)
            matrix = transition_matrix(model, policy, gamma)
            return np.linalg.solve(np.eye(model.n_states) - matrix, v)
        w = new_w
    raise RuntimeError(f"the W iteration did not converge in {max_iter} iterations")


def weighted_horizon(model: OptionModel, gamma: float, q_task: np.ndarray | None = None) -> float:
    """``H_w = max over s with V_T(s) > 0 of W(s) / V_T(s)`` (at least 1).

    With deterministic outcomes this is the longest task-optimal path in options; a value
    within ``1e-9`` of an integer is returned as that integer, so rounding never puts ``H``
    a hair below the true count.
    """
    q = task_q_values(model, gamma) if q_task is None else q_task
    v = masked_max(q, model.mask)
    v[model.goal] = 0.0
    w = w_values(model, gamma, q)
    reach = v > 0
    ratio = max([1.0, *(w[reach] / v[reach]).tolist()])
    nearest = round(ratio)
    return float(nearest) if abs(ratio - nearest) <= 1e-9 * ratio else ratio


class HorizonError(ValueError):
    """A fixed horizon ``H`` below ``H_w``: the guarantee would not hold."""


def resolve_horizon(configured: float | str, models: Sequence[OptionModel], gamma: float) -> float:
    """The bounds' ``H`` for an agent that acts on ``models``: ``"auto"`` gives the largest
    ``H_w`` over them; a number is checked against it and raises :class:`HorizonError`
    naming both when it is smaller (the bound of ``theory.md`` section 4a needs ``H >= H_w``).
    """
    if not models:
        raise ValueError("the horizon needs at least one option model")
    needed = max(weighted_horizon(model, gamma) for model in models)
    if configured == "auto":
        return int(needed) if float(needed).is_integer() else needed
    if isinstance(configured, str):
        raise ValueError(f"horizon must be a number or 'auto', got {configured!r}")
    if not math.isfinite(configured) or configured < needed * (1.0 - 1e-9):
        raise HorizonError(
            f"horizon {configured:g} is below H_w = {needed:.6g}, the value-weighted number of "
            f"decisions the guarantee needs (theory.md 4a); use horizon >= {needed:.6g} or 'auto'"
        )
    return configured


def task_q_values(model: OptionModel, gamma: float) -> np.ndarray:
    """Exact ``Q_T`` for the goal-only task reward."""
    return q_values(model, gamma, model.task_reward(gamma))


def uncovered_states(model: OptionModel, q_task: np.ndarray) -> tuple[int, ...]:
    """Non-goal states whose optimal task value is 0: no option applies there, or no route of
    options reaches the goal. A fraction of the optimum "from every start" says nothing of
    them, so the guarantee's reports list them instead."""
    v_star = masked_max(q_task, model.mask)
    return tuple(s for s in range(model.n_states) if s != model.goal and not v_star[s] > 0)


@dataclass(frozen=True)
class Rollout:
    """A greedy rollout: the states visited and what it achieved."""

    states: list[int]
    actions: list[int]
    reached_goal: bool
    looped: bool
    duration: float
    task_value: float
    """Discounted task return ``R * gamma ** duration`` if the goal was reached, else 0."""


def greedy_rollout(
    model: OptionModel, q: np.ndarray, start: int, gamma: float, max_options: int | None = None
) -> Rollout:
    """Follow ``argmax_a q`` over applicable options from ``start`` (ties: lowest index).

    Deterministic transitions and a deterministic policy: revisiting a state means the
    policy loops forever, so the rollout stops there with ``looped=True``. A stochastic
    model is followed along its nominal outcomes; its exact values are
    :func:`policy_values`.
    """
    limit = max_options if max_options is not None else model.n_states
    states: list[int] = [start]
    actions: list[int] = []
    duration = 0.0
    state = start
    while state != model.goal and len(actions) < limit:
        if not model.mask[state].any():
            break
        action = int(np.argmax(np.where(model.mask[state], q[state], -np.inf)))
        duration += float(model.duration[state, action])
        state = int(model.next_state[state, action])
        actions.append(action)
        if state in states:
            states.append(state)
            return Rollout(states, actions, False, True, duration, 0.0)
        states.append(state)
    reached = state == model.goal
    value = model.goal_reward * gamma**duration if reached else 0.0
    return Rollout(states, actions, reached, False, duration, value)


def shortest_durations(model: OptionModel, gamma: float) -> np.ndarray:
    """Duration of the task-optimal route from every state (``inf`` where the goal is out of
    reach, 0 at the goal): the yardstick of every duration ratio."""
    q_task = task_q_values(model, gamma)
    shortest = np.full(model.n_states, np.inf)
    for s in range(model.n_states):
        rollout = greedy_rollout(model, q_task, s, gamma)
        if rollout.reached_goal:
            shortest[s] = rollout.duration
    shortest[model.goal] = 0.0
    return shortest


def task_horizon(model: OptionModel, q_task: np.ndarray, gamma: float) -> int:
    """The longest greedy task-optimal path, in options, over all start states (at least 1).

    The ``H`` of deterministic models; :func:`weighted_horizon` (``H_w``) is the ``H`` that
    holds for stochastic outcomes too, and equals this where outcomes are deterministic.
    """
    lengths = [
        len(rollout.actions)
        for start in range(model.n_states)
        if (rollout := greedy_rollout(model, q_task, start, gamma)).reached_goal
    ]
    return max([1, *lengths])
