"""The exact composite optimum of a task critic and a clamped user reward.

The guarantee (``docs/theory.md`` section 4) is a property of the policy that is *optimal*
for the composite reward ``r_T + r_U`` with ``r_U`` clamped to the bounds of an exact
``Q_T``. A composite critic regressed by TD is that optimum only once it has converged: a
critic trained for a few dozen episodes under dense, contradictory commands can rank a
looping option first (measured: ``docs/results/composite_plan.md``). With deterministic
options the optimum need not be learned at all. The task critic defines an SMDP of its own,
in which it is exact by construction: option ``a`` in ``s`` reaches the model's successor
``s'`` and is worth ``Q_T(s, a)``, so its discount is ``d(s, a) = Q_T(s, a) / V_T(s')`` (the
goal is terminal and pays ``Q_T(s, a)`` itself). :func:`plan_composite` solves the composite
reward on that SMDP exactly by policy iteration (Howard 1960), so the theorem applies to the
planned policy as stated, whatever the user said: if the bounds come from the same ``Q_T``,
the planned routes reach the goal from every state the critic values above 0. How much task
value they keep in the real world is then a matter of ``Q_T``'s accuracy alone.

Only deterministic outcomes define ``d``; with stochastic ones (the retrieval task's
pickups) a learner acts on its composite critic instead.
"""

from __future__ import annotations

import numpy as np

#: Largest discount an option may have in the critic's SMDP: below 1, so every cycle
#: discounts and each policy's values solve a nonsingular linear system.
MAX_DISCOUNT = 1.0 - 1e-9

#: A policy-iteration step changes an action only where it gains more than this share of
#: the state's task value, so ties and float noise cannot make the iteration cycle.
IMPROVEMENT_RTOL = 1e-12


def critic_discounts(
    q_task: np.ndarray, successors: np.ndarray, mask: np.ndarray, goal: int
) -> np.ndarray:
    """``d(s, a) = Q_T(s, a) / V_T(s')`` on applicable options into non-goal states with a
    positive value, clipped to ``[0, MAX_DISCOUNT]``; 0 elsewhere (into the goal the option's
    own ``Q_T`` is its payoff, see :func:`plan_composite`)."""
    v_task = np.where(mask, q_task, -np.inf).max(axis=1, initial=-np.inf)
    v_next = v_task[successors]
    live = mask & (successors != goal) & (v_next > 0)
    ratio = np.divide(q_task, v_next, out=np.zeros_like(q_task), where=live)
    return np.where(live, ratio.clip(0.0, MAX_DISCOUNT), 0.0)


def plan_composite(
    q_task: np.ndarray,
    r_user: np.ndarray,
    successors: np.ndarray,
    mask: np.ndarray,
    goal: int,
    max_iterations: int = 1000,
) -> np.ndarray:
    """``Q_C`` of the composite optimum on the SMDP that ``q_task`` defines.

    :param q_task: ``(n_states, n_actions)`` task critic (only applicable entries are read).
    :param r_user: ``(n_states, n_actions)`` user reward, already clamped to the bounds.
    :param successors: ``(n_states, n_actions)`` the state each option reaches.
    :param mask: ``(n_states, n_actions)`` applicability.
    :param goal: the terminal state.
    :returns: masked ``Q_C(s, a) = r_U(s, a) + (Q_T(s, a)`` into the goal, else
        ``d(s, a) V_C(s'))``; 0 where an option is not applicable.

    Policy iteration from the task-greedy policy: each evaluation is one linear solve, and the
    iteration stops when no action gains more than :data:`IMPROVEMENT_RTOL` of its state's
    task value (a handful of iterations in practice; ``max_iterations`` is a safeguard).
    """
    n_states = q_task.shape[0]
    discount = critic_discounts(q_task, successors, mask, goal)
    into_goal = mask & (successors == goal)
    payoff = np.where(mask, r_user + np.where(into_goal, q_task, 0.0), 0.0)
    acting = mask.any(axis=1)
    v_task = np.where(mask, q_task, -np.inf).max(axis=1, initial=-np.inf)
    scale = np.where(np.isfinite(v_task), np.abs(v_task), 0.0)
    rows = np.arange(n_states)
    policy = np.where(mask, q_task, -np.inf).argmax(axis=1)
    q_comp = payoff
    for _ in range(max_iterations):
        # evaluate: V = payoff_pi + D_pi V (rows of states with no option are V = 0)
        system = np.eye(n_states)
        on = rows[acting]
        system[on, successors[on, policy[on]]] -= discount[on, policy[on]]
        values = np.linalg.solve(system, np.where(acting, payoff[rows, policy], 0.0))
        q_comp = np.where(mask, payoff + discount * values[successors], 0.0)
        best = np.where(mask, q_comp, -np.inf).argmax(axis=1)
        gain = q_comp[rows, best] - q_comp[rows, policy]
        better = acting & (gain > IMPROVEMENT_RTOL * np.maximum(scale, np.abs(values)))
        if not better.any():
            return q_comp
        policy = np.where(better, best, policy)
    raise RuntimeError(f"policy iteration did not settle in {max_iterations} iterations")
