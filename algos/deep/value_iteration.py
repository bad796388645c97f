"""Value iteration over the observed option graph, as a differentiable network layer.

The deep agent must rank options on maps it has never seen, where the value of an option
``p -> j`` is the discounted value of its target ``j``, and ``j``'s value depends on routes of
any length. A fixed number of message-passing hops cannot represent routes longer than the
hop count (``docs/deep.md``, ablation). This layer runs Bellman-Ford in log space on the option
graph of the observation until it reaches its fixed point (at most ``K - 1`` rounds on ``K``
slots), in the spirit of Value Iteration Networks (Tamar et al. 2016) on graphs (Niu et al.
2018, "Generalized Value Iteration Networks"):

    log V(goal) = 0,   log V(i) = max_{p, j applicable} ( log V(j) - rate * d_ij,p )
    Q_prior(s, p -> j) = R * exp( log V(j) - rate * d_sj,p )

with ``d`` the option durations of the observation (normalised by ``option_range / speed``).
``rate`` and ``R`` are learned, initialised to ``-ln(gamma) * option_range / speed`` and the
goal reward, where ``Q_prior`` is the exact task value of the observed option model (to the
graph's 1/255 duration quantisation on the hops after the first). Slot order is free: the
layer is equivariant to permutations of the slots, and padding slots (no edges) stay at
``log V = -inf`` (``UNREACHABLE``).

Because ``rate`` is one scalar, the fixed point is ``log V(i) = -rate * d(i)`` with ``d(i)``
the shortest duration to the goal: :func:`shortest_codes` finds it on the graph's integer
codes in compiled code, outside autograd, and only the product with ``rate`` is
differentiated (the gradient the ``max`` of every round would pass back). That keeps the layer
at about 1 ms per batch of 128 where the same rounds as tensor operations took about 7 ms
with their backward pass (``docs/deep.md``, "Throughput").
"""

from __future__ import annotations

import math
from collections.abc import Callable
from typing import NamedTuple

import numpy as np
import torch as th
from numba import njit
from torch import nn

UNREACHABLE = -1.0e4
"""``log V`` of a slot with no route to the goal: finite, so gradients and sums stay finite."""

GRAPH_SCALE = 1.0 / 255.0
"""``obs["graph"]`` is uint8 (``envs.deep_nav.GRID_SCALE``)."""


NO_ROUTE = np.float32(2**24)
"""Duration code of a slot with no route (above any sum of K - 1 codes of at most 255)."""


class ShortestCodes(NamedTuple):
    durations: th.Tensor
    """``(batch, K)`` sums of duration codes along the shortest route, ``NO_ROUTE`` if none."""
    rounds: int
    """Bellman-Ford rounds until nothing changed (or the cap)."""


def _relax_rows(
    graph: np.ndarray, goal: np.ndarray, n_primitives: int, rounds: int, out: np.ndarray
) -> int:
    """Jacobi Bellman-Ford per batch row into ``out``; returns the most rounds a row used."""
    batch, k = goal.shape
    width = 2 * n_primitives
    step = np.empty((k, k), dtype=np.float32)
    values = np.empty(k, dtype=np.float32)
    relaxed = np.empty(k, dtype=np.float32)
    most = 0
    for b in range(batch):
        for i in range(k):
            for j in range(k):
                best = NO_ROUTE
                for p in range(n_primitives):
                    if graph[b, i, j * width + p] > 127:  # applicable: above half scale
                        code = np.float32(graph[b, i, j * width + n_primitives + p])
                        best = min(best, code)
                step[i, j] = best
            values[i] = 0.0 if goal[b, i] else NO_ROUTE
        used = 0
        for _ in range(rounds):
            used += 1
            changed = False
            for i in range(k):
                if goal[b, i]:
                    relaxed[i] = 0.0
                    continue
                best = NO_ROUTE
                for j in range(k):
                    best = min(best, step[i, j] + values[j])
                relaxed[i] = best
                changed = changed or best != values[i]
            values[:] = relaxed
            if not changed:
                break
        out[b] = values
        most = max(most, used)
    return most


#: Compiled once per machine (``cache=True``): three Python loops over slots.
_relax: Callable[..., int] = njit(cache=True)(_relax_rows)


def shortest_codes(
    graph: th.Tensor, goal: th.Tensor, n_primitives: int, max_rounds: int | None = None
) -> ShortestCodes:
    """Shortest route to the goal from every slot of an option graph, in duration codes.

    ``graph`` is ``(batch, K, K * 2P)`` (uint8 codes, or the same codes as floats:
    applicability of each primitive ``i -> j``, then its duration); an edge is applicable above
    half scale. Integer codes sum exactly in float32, so the result does not depend on the
    order of the relaxations. Rounds are synchronous, so ``max_rounds = r`` keeps the routes of
    at most ``r`` options, as ``r`` rounds of value iteration do.
    """
    b, k = graph.shape[0], graph.shape[1]
    codes = graph.detach().to(device="cpu", dtype=th.uint8).reshape(b, k, -1).numpy()
    targets = goal.detach().cpu().numpy()
    out = np.empty((b, k), dtype=np.float32)
    rounds = k - 1 if max_rounds is None else max_rounds
    used = _relax(codes, targets, n_primitives, rounds, out)
    return ShortestCodes(th.from_numpy(out).to(graph.device), int(used))


class GraphValueIteration(nn.Module):
    """``Q_prior`` of the robot's options, ``(batch, n_primitives * K)``, from the observation.

    :param gamma: discount per time unit of the env.
    :param max_duration: ``option_range / speed``, the env's duration normaliser.
    :param goal_reward: the env's goal reward ``R``.
    :param n_primitives: primitives per slot (the graph holds applicability then durations).
    :param max_rounds: cap on Bellman-Ford rounds (default ``K - 1``: the fixed point).
    """

    def __init__(
        self,
        gamma: float,
        max_duration: float,
        goal_reward: float = 1.0,
        n_primitives: int = 2,
        max_rounds: int | None = None,
    ) -> None:
        super().__init__()
        if not 0 < gamma < 1 or max_duration <= 0 or goal_reward <= 0:
            raise ValueError(
                "GraphValueIteration needs 0 < gamma < 1, max_duration > 0, goal_reward > 0; "
                f"got {gamma}, {max_duration}, {goal_reward}"
            )
        self.n_primitives = n_primitives
        self.max_rounds = max_rounds
        self.log_rate = nn.Parameter(th.tensor(math.log(-math.log(gamma) * max_duration)))
        self.log_reward = nn.Parameter(th.tensor(math.log(goal_reward)))
        self.rounds_used = 0
        """Rounds the last forward pass needed to reach the fixed point (diagnostics)."""

    def log_values(self, graph: th.Tensor, goal: th.Tensor) -> th.Tensor:
        """``log V`` of every slot, ``(batch, K)``, iterated to the fixed point.

        ``rate`` is one scalar, so the best route of the log-space Bellman-Ford is the
        shortest one and ``log V = -rate * d(route)``: the shortest durations are found once,
        without autograd, on the graph's integer duration codes (exact sums, any order),
        and only the product with ``rate`` is differentiated, the same gradient as through
        the ``max`` of every round.
        """
        codes = shortest_codes(graph, goal, self.n_primitives, self.max_rounds)
        self.rounds_used = codes.rounds
        reachable = codes.durations < float(NO_ROUTE)
        scaled = -self.log_rate.exp() * (codes.durations * GRAPH_SCALE)
        return th.where(reachable, scaled.clamp(min=UNREACHABLE), th.full_like(scaled, UNREACHABLE))

    def forward(self, observations: dict[str, th.Tensor]) -> th.Tensor:
        slots, graph = observations["slots"], observations["graph"]
        goal = slots[:, :, 8] > 0.5
        values = self.log_values(graph, goal)  # (B, K)
        p = self.n_primitives
        # the robot's own options (slot features: from the robot's via point), full precision
        applicable = slots[:, :, 10 : 10 + p] > 0.5  # (B, K, P): option p -> k
        durations = slots[:, :, 10 + p : 10 + 2 * p]
        log_q = values.unsqueeze(-1) - self.log_rate.exp() * durations
        reachable = applicable & (values.unsqueeze(-1) > UNREACHABLE / 2)
        q = th.where(reachable, th.exp(self.log_reward + log_q), th.zeros_like(log_q))
        return q.permute(0, 2, 1).reshape(q.shape[0], -1)  # a = p * K + k
