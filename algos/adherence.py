"""How far a robot follows a rule user: the ``disliked`` fraction and its bounded ceiling.

A rule (``envs.rule_users``) gives a ``disliked`` table over a map's option model (``True``
where the rule dislikes an applicable option, :func:`envs.rule_users.disliked_table`).
:func:`disliked_fraction` is the share of executed options the rule dislikes. The bounds
limit how far any user reward can move the robot, so even a user who discouraged every
disliked option in every state, as often as it takes, cannot bring that share to 0 where
the task needs a disliked option: :func:`disliked_ceiling` is the share under the exact
optimum of the clamped composite reward with that user's bias (the most a bounded learner
can adhere), by value iteration on the option model.
"""

from __future__ import annotations

from collections.abc import Sequence

import numpy as np

from algos.bias import BiasTable
from algos.bounds import UserRewardBounds
from envs.smdp import OptionModel, masked_max
from envs.smdp_values import greedy_rollout, q_values, task_q_values

SATURATED = 1e9
"""Raw user reward magnitude that the clamp always cuts to a bound (``commands=None``)."""


def disliked_fraction(disliked: np.ndarray, states: Sequence[int], actions: Sequence[int]) -> float:
    """Share of the executed options ``(states[i], actions[i])`` that ``disliked`` marks (0 for
    no option)."""
    if not len(actions):
        return 0.0
    return float(np.mean([disliked[s, a] for s, a in zip(states, actions, strict=False)]))


def rule_user_reward(
    model: OptionModel,
    disliked: np.ndarray,
    gamma: float,
    bounds: UserRewardBounds,
    beta: float = 1.0,
    commands: int | None = None,
) -> np.ndarray:
    """``r_U`` of a user who discouraged every disliked option of every state ``commands``
    times (``None``: so often that the clamp binds: ``l`` on the disliked options, ``u`` on
    the others of a state where some are disliked, 0 where none or all are), clamped with
    the exact ``Q_T`` as the tabular learner clamps (``algos.user_reward``)."""
    disliked = disliked & model.mask
    bias = BiasTable(model.mask)
    bias.counts = -disliked.astype(np.int64) * (1 if commands is None else commands)
    raw = np.sign(bias.bias()) * SATURATED if commands is None else beta * bias.bias()
    q_task = task_q_values(model, gamma)
    v_task = masked_max(q_task, model.mask)[:, None]
    return np.where(model.mask, bounds.clamp(raw, q_task, v_task), 0.0)


def disliked_ceiling(
    model: OptionModel,
    disliked: np.ndarray,
    gamma: float,
    bounds: UserRewardBounds,
    beta: float = 1.0,
    commands: int | None = None,
    starts: Sequence[int] | None = None,
) -> float:
    """Share of executed options that ``disliked`` marks along the greedy routes of the exact
    composite optimum (``r_T + r_U``, :func:`rule_user_reward`) from ``starts`` (default:
    the model's start), pooled over the routes. Ties go to the lowest option index, as in
    every greedy rollout (``envs.smdp_values.greedy_rollout``)."""
    reward = model.task_reward(gamma) + rule_user_reward(
        model, disliked, gamma, bounds, beta, commands
    )
    q_comp = q_values(model, gamma, reward)
    states: list[int] = []
    actions: list[int] = []
    for start in [model.start] if starts is None else starts:
        route = greedy_rollout(model, q_comp, start, gamma)
        states += route.states[: len(route.actions)]
        actions += route.actions
    return disliked_fraction(disliked, states, actions)
