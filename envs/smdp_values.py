"""Exact values of a known SMDP at any value scale: task values, policy values, ``W``, ``H_w``.

Used where the theory needs an exact ``Q_T`` (the guarantee, the evaluation's shortest
paths, the horizon ``H``); the learners never see it.

    Q(s, a) = r(s, a) + sum_k p_k gamma ** tau_k * max_{a' applicable in s'_k} Q(s'_k, a')

with the goal terminal (value 0 after arrival); a deterministic model is the one-outcome
case (:attr:`envs.smdp.OptionModel.outcome_table`).

**Scale.** A route of 3,000 time units at ``gamma = 0.99`` is worth ``8e-14`` and one of
100,000 underflows to 0, so nothing here works on absolute values. Every state ``s`` with
``V_T*(s) > 0`` carries its own scale ``S(s) = V_T*(s)``, kept as ``log S(s)``
(:class:`ScaledTask`), and every table is solved in units of it:
``Q~(s, a) = Q(s, a) / S(s)``, with the scaled discount
``p_k * exp(tau_k ln gamma + log S(s'_k) - log S(s))``, which is at most 1 wherever the
scale is exact. Task values are then 1 on their optimal options, the user reward's bounds
are ``-lam / H`` and ``(1 - kappa) (1 - Q~_T)``, and every stopping rule and tie is relative
to the value it compares. States with ``V_T* = 0`` (no route to the goal) form a closed set
and keep scale 1.

The task values come from a Dijkstra tree over the outcomes (``-ln(p gamma**tau)`` per
edge: exact for deterministic models) followed by policy iteration with sparse linear
solves, so memory and time grow with the number of outcomes, not with ``n_states ** 2``.

``W`` and ``H_w`` are ``theory.md`` section 4a: ``W(s) = E[gamma**T * N]`` along a
task-optimal policy (``N`` options before arrival at time ``T``) solves
``W(s) = V_T(s) + E[gamma**tau * W(s')]``, and the bound's ``H`` must be at least
``H_w = max_s W(s) / V_T(s)``; in scaled units ``W~ = W / V_T`` and ``H_w = max W~``.
"""

from __future__ import annotations

import math
import weakref
from collections.abc import Sequence
from dataclasses import dataclass

import numpy as np
import scipy.sparse as sp
from scipy.sparse.csgraph import breadth_first_order, dijkstra
from scipy.sparse.linalg import spsolve

from envs.smdp import OptionModel, masked_max

IMPROVEMENT_RTOL = 1e-14
"""Policy iteration switches an option only where another is better by more than this
fraction of the value (scaled values are of order 1, so this is relative). It must be near
rounding: a one-step look-ahead sees a policy's gain times ``1 - gamma ** tau``, so a loose
threshold stops short of the optimum where options are short (a 1e-12 cut-off missed a
self-loop better by 5e-11 of the value)."""

OPTIMAL_RTOL = 1e-9
"""Options whose scaled ``Q~_T`` is within this of 1 are task-optimal (ties)."""

MAX_POLICY_ITERATIONS = 10_000

DENSE_SOLVE = 256
"""Blocks of at most this many states are solved densely (faster when small), larger ones
with a sparse LU: memory grows with the number of outcomes, not with ``n_states ** 2``."""


class ScaleError(ValueError):
    """A model whose discounts cannot be represented: ``gamma ** tau`` rounds to 1."""


def log_discounts(model: OptionModel, gamma: float) -> tuple[np.ndarray, np.ndarray]:
    """``ln(p_k) + tau_k ln(gamma)`` per (s, a, k) (``-inf`` on padding) and the next states
    (0 on padding). Finite however long the option: ``gamma ** tau`` is never formed.

    Raises :class:`ScaleError` naming the option where ``gamma ** tau`` rounds to 1.0: such
    an option takes no time in floating point, so a loop of it has no finite value.
    """
    if not 0.0 < gamma < 1.0:
        raise ValueError(f"value iteration needs 0 < gamma < 1, got {gamma}")
    out = model.outcome_table
    possible = out.prob > 0
    rounds_to_one = possible & (gamma ** np.where(possible, out.duration, 1.0) == 1.0)
    if rounds_to_one.any():
        s, a, k = np.argwhere(rounds_to_one)[0]
        raise ScaleError(
            f"option {model.action_name(int(a))!r} in state {model.state_names[s]!r}: "
            f"gamma ** duration rounds to 1.0 (duration {out.duration[s, a, k]:g}, "
            f"gamma {gamma}); such an option takes no time, use a longer duration"
        )
    with np.errstate(divide="ignore"):
        log_d = np.where(possible, np.log(out.prob) + out.duration * math.log(gamma), -np.inf)
    return log_d, np.where(possible, out.next_state, 0)


def _reaching(model: OptionModel, nxt: np.ndarray, possible: np.ndarray) -> np.ndarray:
    """States from which some sequence of possible outcomes reaches the goal (goal excluded)."""
    sources = np.nonzero(possible)[0]
    graph = sp.csr_matrix(
        (np.ones(len(sources), dtype=np.int8), (nxt[possible], sources)),
        shape=(model.n_states, model.n_states),
    )
    order = breadth_first_order(graph, model.goal, return_predecessors=False)
    reach = np.zeros(model.n_states, dtype=bool)
    reach[order] = True
    reach[model.goal] = False
    return reach


@dataclass(frozen=True, eq=False)
class ScaledTask:
    """A model's exact task solution in per-state units (see the module docstring).

    ``log_scale[s] = ln V_T*(s)`` where the goal is reachable, 0 elsewhere (and at the
    goal); ``q`` is ``Q_T / S`` (1 on task-optimal options, 0 on inapplicable ones and where
    the goal is out of reach); ``discount`` and ``reward`` are the scaled transition
    weights and task reward every other solve of the model reuses.
    """

    model: OptionModel
    gamma: float
    log_scale: np.ndarray
    reaching: np.ndarray
    q: np.ndarray
    policy: np.ndarray
    """A task-optimal option per state (0 where none applies)."""
    discount: np.ndarray
    """``p_k gamma**tau_k S(s'_k) / S(s)`` per (s, a, k); 0 into the goal and on padding."""
    next_state: np.ndarray
    reward: np.ndarray
    """``r_T(s, a) / S(s)``: the scaled goal-only task reward."""

    @property
    def values(self) -> np.ndarray:
        """``V_T* / S``: 1 where the goal is reachable, 0 elsewhere (to rounding)."""
        return masked_max(self.q, self.model.mask) * self.reaching

    def scale(self, table: np.ndarray) -> np.ndarray:
        """An absolute per-state table (``(n,)`` or ``(n, a)``) in units of ``S``."""
        factor = np.exp(-self.log_scale)
        factor = factor[:, None] if table.ndim == 2 else factor
        with np.errstate(over="ignore", invalid="ignore"):
            return np.where(table == 0, 0.0, table * factor)

    def absolute(self, table: np.ndarray) -> np.ndarray:
        """A scaled table back in absolute units (values below ~1e-308 underflow to 0)."""
        factor = np.exp(self.log_scale)
        return table * (factor[:, None] if table.ndim == 2 else factor)

    def backup(self, reward: np.ndarray, values: np.ndarray) -> np.ndarray:
        """``r~ + sum_k d~_k x(s'_k)`` per (s, a), 0 on inapplicable options (all scaled)."""
        ahead = values[self.next_state]
        with np.errstate(invalid="ignore"):  # inf weight into a zero-valued state: no term
            terms = np.where(ahead == 0, 0.0, self.discount * ahead)
        return np.where(self.model.mask, reward + terms.sum(axis=-1), 0.0)

    def evaluate(self, policy: np.ndarray, reward: np.ndarray) -> np.ndarray:
        """Exact scaled values of ``policy`` for a scaled reward: ``(I - P~) x = r~``."""
        return _solve(self.model, self.discount, self.next_state, policy, reward, self.reaching)


def _improved(
    policy: np.ndarray, better: np.ndarray, choice: np.ndarray, seen: set[bytes]
) -> np.ndarray | None:
    """Policy iteration's next policy, or ``None`` at the fixed point: nothing is better, or
    the switch returns to a policy already visited (options equal to rounding)."""
    if not better.any():
        return None
    seen.add(policy.tobytes())
    nxt = np.where(better, choice, policy)
    return None if nxt.tobytes() in seen else nxt


def _acting(model: OptionModel) -> np.ndarray:
    acting = np.asarray(model.mask.any(axis=1)).copy()
    acting[model.goal] = False
    return acting


def _solve(
    model: OptionModel,
    discount: np.ndarray,
    nxt: np.ndarray,
    policy: np.ndarray,
    reward: np.ndarray,
    reaching: np.ndarray,
) -> np.ndarray:
    """``(I - P) x = r`` along ``policy`` with sparse solves, the closed set of states that
    cannot reach the goal first, then the rest with its values folded in (so a weight into
    that set, which may be huge in scaled units, only meets a value that is 0 or finite)."""
    n = model.n_states
    acting = _acting(model)
    rows = np.arange(n)
    weights = np.where(acting[:, None], discount[rows, policy], 0.0)
    targets = nxt[rows, policy]
    r = np.where(acting, reward[rows, policy], 0.0)
    x = np.zeros(n)
    for block in (~reaching, reaching):
        index = np.flatnonzero(block & acting)
        if not index.size:
            continue
        local = np.full(n, -1)
        local[index] = np.arange(index.size)
        w, t = weights[index], targets[index]
        inside = (local[t] >= 0) & (w != 0)
        solved = np.where(inside | (x[t] == 0), 0.0, x[t])
        with np.errstate(invalid="ignore"):
            rhs = r[index] + np.where(solved == 0, 0.0, w * solved).sum(axis=1)
        i, k = np.nonzero(inside)
        if index.size <= DENSE_SOLVE:
            dense = np.eye(index.size)
            np.add.at(dense, (i, local[t[i, k]]), -w[i, k])
            x[index] = np.linalg.solve(dense, rhs)
        else:
            matrix = sp.csr_matrix((-w[i, k], (i, local[t[i, k]])), (index.size, index.size))
            x[index] = spsolve((matrix + sp.identity(index.size, format="csr")).tocsc(), rhs)
    return x


def _dijkstra_start(
    model: OptionModel, log_d: np.ndarray, nxt: np.ndarray, reaching: np.ndarray, log_r: float
) -> tuple[np.ndarray, np.ndarray]:
    """The most valuable single chain of outcomes to the goal from every state: a lower
    bound on ``ln V_T*`` (exact when deterministic) and a policy that reaches the goal with
    positive probability from every reaching state (it follows the chain's first option)."""
    n = model.n_states
    s, a, k = np.nonzero(np.isfinite(log_d))
    cost = -log_d[s, a, k]
    dst = nxt[s, a, k]
    order = np.lexsort((cost, dst, s))
    s, dst, cost = s[order], dst[order], cost[order]
    first = np.ones(len(s), dtype=bool)
    first[1:] = (s[1:] != s[:-1]) | (dst[1:] != dst[:-1])
    # csgraph drops explicit zeros; every cost is > 0 (gamma ** tau < 1 is checked).
    graph = sp.csr_matrix((cost[first], (dst[first], s[first])), shape=(n, n))
    dist = dijkstra(graph, directed=True, indices=model.goal)
    log_v = np.where(reaching, log_r - dist, 0.0)
    arrive = np.where(np.arange(n) == model.goal, log_r, log_v)
    chain = np.where(np.isfinite(log_d), log_d + arrive[nxt], -np.inf)
    chain = np.where(reaching[nxt] | (nxt == model.goal), chain, -np.inf)
    policy = np.argmax(chain.max(axis=-1), axis=1)
    return log_v, policy


def _scaled_tables(
    model: OptionModel,
    log_d: np.ndarray,
    nxt: np.ndarray,
    log_scale: np.ndarray,
    log_r: float,
) -> tuple[np.ndarray, np.ndarray]:
    """Scaled discount (0 into the goal) and scaled task reward for a given ``log_scale``."""
    into_goal = nxt == model.goal
    with np.errstate(over="ignore"):
        discount = np.where(
            into_goal | ~np.isfinite(log_d),
            0.0,
            np.exp(log_d + log_scale[nxt] - log_scale[:, None, None]),
        )
        arrival = np.where(
            into_goal & np.isfinite(log_d), np.exp(log_d + log_r - log_scale[:, None, None]), 0.0
        )
    return discount, np.where(model.mask, arrival.sum(axis=-1), 0.0)


_SOLVED: weakref.WeakKeyDictionary[OptionModel, dict[float, ScaledTask]] = (
    weakref.WeakKeyDictionary()
)


def scaled_task(model: OptionModel, gamma: float) -> ScaledTask:
    """The exact task solution of ``model`` at ``gamma`` in scaled units (cached per model).

    Policy iteration from the Dijkstra chain: evaluate the policy exactly in the current
    scale, take its values as the new scale, switch options that are better by more than
    :data:`IMPROVEMENT_RTOL`; stops at a true optimum (every step improves, finitely many
    policies).
    """
    cached = _SOLVED.get(model, {}).get(gamma)
    if cached is not None:
        return cached
    if not model.goal_reward > 0:
        raise ValueError(f"the task reward must be > 0, got {model.goal_reward}")
    log_d, nxt = log_discounts(model, gamma)
    log_r = math.log(model.goal_reward)
    reaching = _reaching(model, nxt, np.isfinite(log_d))
    log_scale, policy = _dijkstra_start(model, log_d, nxt, reaching, log_r)
    acting = _acting(model)
    seen: set[bytes] = set()
    for _ in range(MAX_POLICY_ITERATIONS):
        discount, reward = _scaled_tables(model, log_d, nxt, log_scale, log_r)
        x = _solve(model, discount, nxt, policy, reward, reaching)
        log_scale = np.where(reaching, log_scale + np.log(np.where(reaching, x, 1.0)), 0.0)
        discount, reward = _scaled_tables(model, log_d, nxt, log_scale, log_r)
        ahead = np.where(reaching[nxt], discount, 0.0)
        q = np.where(model.mask, reward + ahead.sum(axis=-1), 0.0)
        q = np.where(reaching[:, None], q, 0.0)
        best = np.argmax(np.where(model.mask, q, -np.inf), axis=1)
        rows = np.arange(model.n_states)
        better = reaching & acting & (q[rows, best] > q[rows, policy] * (1 + IMPROVEMENT_RTOL))
        improved = _improved(policy, better, best, seen)
        if improved is None:
            solved = ScaledTask(model, gamma, log_scale, reaching, q, policy, discount, nxt, reward)
            _SOLVED.setdefault(model, {})[gamma] = solved
            return solved
        policy = improved
    raise RuntimeError(f"policy iteration did not converge in {MAX_POLICY_ITERATIONS} steps")


def optimal_scaled_policy(task: ScaledTask, reward: np.ndarray) -> np.ndarray:
    """An exactly optimal stationary policy for a scaled reward table (policy iteration).

    Starts from the task-optimal policy and switches an option only where another is better
    by more than :data:`IMPROVEMENT_RTOL` of the larger value, so it stops at a true optimum.
    """
    model = task.model
    acting = _acting(model)
    rows = np.arange(model.n_states)
    policy = task.policy.copy()
    seen: set[bytes] = set()
    for _ in range(MAX_POLICY_ITERATIONS):
        q = task.backup(reward, task.evaluate(policy, reward))
        q = np.where(model.mask, q, -np.inf)
        best = np.argmax(q, axis=1)
        top = np.where(acting, q[rows, best], 0.0)
        current = np.where(acting, q[rows, policy], 0.0)
        better = acting & (top > current + IMPROVEMENT_RTOL * np.maximum(1.0, np.abs(top)))
        improved = _improved(policy, better, best, seen)
        if improved is None:
            return policy
        policy = improved
    raise RuntimeError(f"policy iteration did not converge in {MAX_POLICY_ITERATIONS} steps")


def q_values(model: OptionModel, gamma: float, reward: np.ndarray) -> np.ndarray:
    """Exact optimal ``Q`` for an absolute reward table ``reward[s, a]``; 0 on inapplicable
    options. Solved in the task's scale (values far below 1e-300 cannot be given as an
    absolute table: use :func:`scaled_task` and :func:`optimal_scaled_policy` for those)."""
    task = scaled_task(model, gamma)
    scaled = task.scale(reward)
    policy = optimal_scaled_policy(task, scaled)
    return task.absolute(task.backup(scaled, task.evaluate(policy, scaled)))


def policy_values(
    model: OptionModel, policy: np.ndarray, gamma: float, reward: np.ndarray
) -> np.ndarray:
    """Exact ``V^policy`` for an absolute reward table (sparse linear solves).

    Every ``gamma ** tau < 1``, so the solve is well posed also for policies that never
    reach the goal (their value is discounted to 0). ``policy[s]`` is ignored where no
    option applies.
    """
    task = scaled_task(model, gamma)
    return task.absolute(task.evaluate(np.asarray(policy), task.scale(reward)))


def greedy_policy(model: OptionModel, q: np.ndarray) -> np.ndarray:
    """``argmax_a q`` over applicable options per state (ties: lowest index; 0 if none).
    The same for a table in absolute or in scaled units (the scale is per state)."""
    return np.argmax(np.where(model.mask, q, -np.inf), axis=1)


def task_optimal(model: OptionModel, q_task: np.ndarray, rtol: float = OPTIMAL_RTOL) -> np.ndarray:
    """Applicable options whose ``Q_T`` equals ``V_T`` to ``rtol`` (ties of the solve);
    ``q_task`` in absolute or scaled units."""
    v = masked_max(q_task, model.mask)[:, None]
    return model.mask & (q_task >= v - rtol * np.abs(v))


def scaled_w(task: ScaledTask) -> np.ndarray:
    """``W / V_T`` per state (0 where the goal is out of reach, and at the goal).

    The second Bellman equation of ``theory.md`` section 4a in scaled units,
    ``W~(s) = 1 + min over task-optimal a of sum_k d~_k W~(s'_k)``: any task-optimal policy
    serves the proof, so ties take the one with the fewest weighted decisions (policy
    iteration for the minimum, from the task policy).
    """
    model = task.model
    optimal = task_optimal(model, task.q) & task.reaching[:, None]
    ones = np.where(optimal, 1.0, 0.0)
    rows = np.arange(model.n_states)
    policy = task.policy.copy()
    seen: set[bytes] = set()
    for _ in range(MAX_POLICY_ITERATIONS):
        w = task.evaluate(policy, ones)
        ahead = np.where(optimal, task.backup(ones, w), np.inf)
        least = np.argmin(ahead, axis=1)
        current = ahead[rows, policy]
        better = task.reaching & (ahead[rows, least] < current * (1 - IMPROVEMENT_RTOL))
        improved = _improved(policy, better, least, seen)
        if improved is None:
            return np.where(task.reaching, w, 0.0)
        policy = improved
    raise RuntimeError(f"the W iteration did not converge in {MAX_POLICY_ITERATIONS} steps")


def w_values(model: OptionModel, gamma: float) -> np.ndarray:
    """``W(s) = E[gamma**T * N]`` along the task-optimal policy with the least ``W``, in
    absolute units (see :func:`scaled_w`)."""
    task = scaled_task(model, gamma)
    return task.absolute(scaled_w(task))


def weighted_horizon(model: OptionModel, gamma: float) -> float:
    """``H_w = max over s with V_T(s) > 0 of W(s) / V_T(s)`` (at least 1), at any scale.

    With deterministic outcomes this is the longest task-optimal path in options; a value
    within ``1e-9`` of an integer is returned as that integer, so rounding never puts ``H``
    a hair below the true count.
    """
    task = scaled_task(model, gamma)
    ratio = max([1.0, *(scaled_w(task) / np.where(task.reaching, task.values, 1.0)).tolist()])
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
    """Exact ``Q_T`` for the goal-only task reward, in absolute units."""
    task = scaled_task(model, gamma)
    return task.absolute(task.q)


def uncovered_states(model: OptionModel, gamma: float) -> tuple[int, ...]:
    """Non-goal states whose optimal task value is 0: no option applies there, or no route
    of options reaches the goal. A fraction of the optimum "from every start" says nothing
    of them, so the guarantee's reports list them instead. Exact at any scale."""
    reaching = scaled_task(model, gamma).reaching
    return tuple(s for s in range(model.n_states) if s != model.goal and not reaching[s])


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
    :func:`policy_values`. ``q`` may be absolute or scaled (the argmax is the same).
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
    q_task = scaled_task(model, gamma).q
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
