"""The tabular baseline in a world with doors and slow floor, measured against the exact optimum.

:class:`algos.tabular.SMDPQLearner` learns from scratch by executing options in the world of
a :class:`envs.navigation.ViaPointNavEnv` (``envs.world``). What it observes is its state:

* ``know_doors=True``: the via point with what the robot knows of the doors (the state of
  the exact model, :meth:`envs.world.WorldModel.state`), a Markov state in which a door seen
  shut changes the choice: after turning back the learner may go round;
* ``know_doors=False``: the via point alone, as the plain env observes it. A via point where
  the robot has seen a door shut looks like one where it has not, so the greedy policy can
  only take one option there: a policy through a door retries it (and loops when shut).

Every ``every`` options the greedy policy (on ``Q_T``) is valued exactly on the world's
exact model (``envs.smdp_values.policy_values``), so the curve is the truth, not an
estimate from episodes.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from algos.tabular import SMDPQLearner, best_option
from algos.transition import Transition
from envs.navigation import ViaPointNavEnv
from envs.smdp_values import policy_values
from envs.world import WorldModel, expected_durations


@dataclass(frozen=True)
class WorldPoint:
    """The greedy policy after ``samples`` options, valued exactly from the map's start."""

    samples: int
    value_fraction: float
    """Its task value over the optimal one, ``E[gamma ** T]`` both."""
    duration_ratio: float
    """Its expected duration over the optimal policy's (``inf``: it may never arrive)."""


def _lifted(exact: WorldModel, learner: SMDPQLearner, know_doors: bool) -> np.ndarray:
    """The learner's greedy policy as an option per state of the exact model."""
    q = learner.q_task
    states = range(exact.model.n_states)
    if know_doors:
        return np.array([best_option(q[s], exact.model.mask[s]) for s in states])
    via = [best_option(q[v], learner.mask[v]) for v in range(q.shape[0])]
    return np.array([via[int(exact.via[s])] for s in states])


def value_point(
    exact: WorldModel, learner: SMDPQLearner, know_doors: bool, samples: int, gamma: float
) -> WorldPoint:
    """The exact value of ``learner``'s greedy policy from the start (averaged over what
    the robot sees there), against the optimum."""
    policy = _lifted(exact, learner, know_doors)
    reward = exact.model.task_reward(gamma)
    start = exact.world.model.start
    value = exact.per_via(policy_values(exact.model, policy, gamma, reward))[start]
    duration = exact.per_via(expected_durations(exact.model, policy))[start]
    return WorldPoint(
        samples,
        float(value / exact.values(gamma)[start]),
        float(duration / exact.durations(gamma)[start]),
    )


def learn_in_world(
    env: ViaPointNavEnv,
    *,
    know_doors: bool,
    budget: int,
    every: int,
    gamma: float = 0.99,
    alpha: float = 0.2,
    epsilon: float = 0.3,
    seed: int = 0,
) -> list[WorldPoint]:
    """Tabular SMDP Q-learning from scratch for ``budget`` options in ``env``'s world
    (episodes from random starts if the env has them; env seeded with ``seed``), valued
    every ``every`` options and at the end."""
    world = env.world
    if world is None:
        raise ValueError(f"map {env.gmap.name!r} has no slow floor or doors: no world to learn")
    exact = world.exact
    mask = exact.model.mask if know_doors else env.model.mask
    learner = SMDPQLearner(mask, gamma, alpha, epsilon, seed=seed)

    def observed() -> int:
        if know_doors:
            return exact.state(env.state, env.doors_shut, env.doors_known)
        return env.state

    curve: list[WorldPoint] = []
    samples, episode = 0, 0
    while samples < budget:
        env.reset(seed=seed if episode == 0 else None)
        episode += 1
        state, done = observed(), False
        while not done and samples < budget:
            if samples % every == 0:
                curve.append(value_point(exact, learner, know_doors, samples, gamma))
            action = learner.act(state, mask[state])
            _, reward, terminated, truncated, info = env.step(action)
            nxt = observed()
            learner.update(
                Transition(state, action, reward, info["duration"], nxt, mask[nxt], terminated)
            )
            samples += 1
            state, done = nxt, terminated or truncated
    curve.append(value_point(exact, learner, know_doors, samples, gamma))
    return curve
