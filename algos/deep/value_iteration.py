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
the shortest duration to the goal: :func:`edge_shortest_codes` finds it on the graph's integer
codes in compiled code, outside autograd (Dijkstra over the options that exist, ``O(E log K)``
a row), and only the product with ``rate`` is differentiated (the gradient the ``max`` of
every round would pass back). That keeps the layer at about 1 ms per batch of 128 where the
same rounds as tensor operations took about 7 ms with their backward pass (``docs/deep.md``,
"Throughput"). The graph is an edge list (``obs["edges"]``, ``option_graph="sparse"``) or the
dense ``obs["graph"]``, converted to one (:func:`dense_to_edges`): one code for both.
"""

from __future__ import annotations

import math
from collections.abc import Callable
from typing import NamedTuple

import numpy as np
import torch as th
from numba import njit
from torch import nn

from envs.deep_nav import EDGE_COLUMNS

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


def _dense_to_edges(graph: np.ndarray, n_primitives: int) -> np.ndarray:
    """The options of dense ``(batch, K, K * 2P)`` uint8 graphs as edge lists
    ``(batch, E, len(EDGE_COLUMNS))`` (``E`` the most options of a row; applicable above half
    scale), so both observations go through one shortest-route code."""
    batch, k = graph.shape[0], graph.shape[1]
    width = 2 * n_primitives
    counts = np.zeros(batch, dtype=np.int64)
    for b in range(batch):
        for i in range(k):
            for j in range(k):
                for p in range(n_primitives):
                    if graph[b, i, j * width + p] > 127:
                        counts[b] += 1
    edges = np.zeros((batch, max(counts.max(), 1), 5), dtype=np.int16)
    for b in range(batch):
        e = 0
        for i in range(k):
            for j in range(k):
                for p in range(n_primitives):
                    if graph[b, i, j * width + p] > 127:
                        edges[b, e, 0] = 1
                        edges[b, e, 1] = i
                        edges[b, e, 2] = j
                        edges[b, e, 3] = p
                        edges[b, e, 4] = graph[b, i, j * width + n_primitives + p]
                        e += 1
    return edges


def _push(heap: np.ndarray, nodes: np.ndarray, size: int, key: float, node: int) -> int:
    """Push ``(key, node)`` on the binary min-heap ``heap[:size]``; returns the new size."""
    i = size
    while i > 0:
        parent = (i - 1) // 2
        if heap[parent] <= key:
            break
        heap[i], nodes[i] = heap[parent], nodes[parent]
        i = parent
    heap[i], nodes[i] = key, node
    return size + 1


def _pop(heap: np.ndarray, nodes: np.ndarray, size: int) -> int:
    """Remove the smallest key of ``heap[:size]`` (read ``heap[0], nodes[0]`` first);
    returns the new size."""
    size -= 1
    key, node = heap[size], nodes[size]
    i = 0
    while True:
        child = 2 * i + 1
        if child >= size:
            break
        if child + 1 < size and heap[child + 1] < heap[child]:
            child += 1
        if key <= heap[child]:
            break
        heap[i], nodes[i] = heap[child], nodes[child]
        i = child
    heap[i], nodes[i] = key, node
    return size


def _dijkstra_row(edges: np.ndarray, goal: np.ndarray, out: np.ndarray) -> int:
    """Shortest code sums to the goal slots of one edge list into ``out`` (Dijkstra from the
    goals over the reversed options, ``O(E log K)``); returns the hops of the longest of the
    shortest routes (the fewest hops among equally short ones): the Bellman-Ford round after
    which nothing changes."""
    k = goal.shape[0]
    n_edges = edges.shape[0]
    # options into each slot, by counting sort on the target (compressed rows)
    start = np.zeros(k + 1, dtype=np.int64)
    for e in range(n_edges):
        if edges[e, 0]:
            start[edges[e, 2] + 1] += 1
    for t in range(k):
        start[t + 1] += start[t]
    fill = start[:-1].copy()
    into = np.empty(max(int(start[k]), 1), dtype=np.int64)
    for e in range(n_edges):
        if edges[e, 0]:
            t = edges[e, 2]
            into[fill[t]] = e
            fill[t] += 1
    # keys order by duration, then hops (both exact integers in float64: hops < 2 ** 20)
    hops = np.full(k, k, dtype=np.int64)
    done = np.zeros(k, dtype=np.bool_)
    heap = np.empty(start[k] + k, dtype=np.float64)
    nodes = np.empty(start[k] + k, dtype=np.int64)
    size = 0
    for t in range(k):
        out[t] = NO_ROUTE
        if goal[t]:
            out[t] = 0.0
            hops[t] = 0
            size = _push(heap, nodes, size, 0.0, t)
    deepest = 0
    while size:
        t = nodes[0]
        size = _pop(heap, nodes, size)
        if done[t]:
            continue
        done[t] = True
        deepest = max(deepest, hops[t])
        d, h = out[t], hops[t] + 1
        for n in range(start[t], start[t + 1]):
            e = into[n]
            s = edges[e, 1]
            cost = d + np.float32(edges[e, 4])
            if not done[s] and (cost < out[s] or (cost == out[s] and h < hops[s])):
                out[s] = cost
                hops[s] = h
                size = _push(heap, nodes, size, float(cost) * 2.0**20 + h, s)
    return deepest


def _rounds_row(edges: np.ndarray, goal: np.ndarray, rounds: int, out: np.ndarray) -> int:
    """``rounds`` synchronous Bellman-Ford rounds over one edge list into ``out`` (the routes
    of at most ``rounds`` options), stopping when a round changes nothing; returns the
    rounds run."""
    k = goal.shape[0]
    for t in range(k):
        out[t] = 0.0 if goal[t] else NO_ROUTE
    relaxed = out.copy()
    used = 0
    for _ in range(rounds):
        used += 1
        for e in range(edges.shape[0]):
            s = edges[e, 1]
            if edges[e, 0] and not goal[s]:
                relaxed[s] = min(relaxed[s], np.float32(edges[e, 4]) + out[edges[e, 2]])
        changed = False
        for t in range(k):
            changed = changed or relaxed[t] != out[t]
            out[t] = relaxed[t]
        if not changed:
            break
    return used


def _edge_rows(
    edges: np.ndarray, goal: np.ndarray, first: np.ndarray, rounds: int, out: np.ndarray
) -> int:
    """Shortest code sums per batch row into ``out``; returns the most rounds a row used (as
    many as Bellman-Ford rounds to the fixed point would be, capped at ``rounds``). Row ``b``
    with ``first[b] < b`` equals that earlier row and takes its values."""
    batch, k = goal.shape
    most = 0
    for b in range(batch):
        if first[b] != b:
            out[b] = out[first[b]]
            continue
        if rounds < k - 1:  # routes of at most ``rounds`` options: the rounds themselves
            used = _rounds(edges[b], goal[b], rounds, out[b])
        else:  # the fixed point, reached on the round after the deepest route's last hop
            used = min(_dijkstra(edges[b], goal[b], out[b]) + 1, rounds)
        most = max(most, used)
    return most


def first_equal_rows(
    edges: np.ndarray, goal: np.ndarray, same: np.ndarray | None = None
) -> np.ndarray:
    """For each batch row, the first row with the same goal and edges (itself if none before
    it): the states of one map share both, so a batch needs one search per map in it. Rows
    are bucketed by goal, then compared whole (a read of the row, several times cheaper than
    a search); with ``same`` (``(batch,)`` ids, one id for rows of one edge list and
    another for every other: a replay sample's indices of its stored edge lists,
    ``SMDPReplayBuffer``), by goal and id, without reading the rows."""
    first = np.arange(len(edges))
    if same is not None:
        seen: dict[tuple[bytes, int], int] = {}
        for b in range(len(edges)):
            first[b] = seen.setdefault((goal[b].tobytes(), int(same[b])), b)
        return first
    buckets: dict[bytes, list[int]] = {}
    for b in range(len(edges)):
        bucket = buckets.setdefault(goal[b].tobytes(), [])
        twin = next((r for r in bucket if np.array_equal(edges[r], edges[b])), None)
        if twin is None:
            bucket.append(b)
        else:
            first[b] = twin
    return first


#: Compiled once per machine (``cache=True``).
_to_edges: Callable[..., np.ndarray] = njit(cache=True)(_dense_to_edges)
_push = njit(cache=True)(_push)
_pop = njit(cache=True)(_pop)
_dijkstra: Callable[..., int] = njit(cache=True)(_dijkstra_row)
_rounds: Callable[..., int] = njit(cache=True)(_rounds_row)
_shortest: Callable[..., int] = njit(cache=True)(_edge_rows)


def dense_to_edges(graph: th.Tensor, n_primitives: int) -> th.Tensor:
    """``(batch, E, 5)`` int16 edge lists (:data:`envs.deep_nav.EDGE_COLUMNS`) of dense
    option graphs ``(batch, K, K * 2P)`` (uint8 codes, or the same codes as floats)."""
    b, k = graph.shape[0], graph.shape[1]
    codes = graph.detach().to(device="cpu", dtype=th.uint8).reshape(b, k, -1).numpy()
    return th.from_numpy(_to_edges(codes, n_primitives)).to(graph.device)


def edge_shortest_codes(
    edges: th.Tensor,
    goal: th.Tensor,
    max_rounds: int | None = None,
    same: th.Tensor | None = None,
) -> ShortestCodes:
    """Shortest route to the goal from every slot over option edge lists, in duration codes.

    ``edges`` is ``(batch, E, 5)`` (:data:`envs.deep_nav.EDGE_COLUMNS`: int16 as observed,
    or any dtype holding the same integers), ``goal`` ``(batch, K)``. Integer codes sum
    exactly in float32, so the result does not depend on the order of the relaxations:
    Dijkstra (``O(E log K)`` a row)
    gives the fixed point, and a cap ``max_rounds = r`` below ``K - 1`` runs ``r`` synchronous
    Bellman-Ford rounds over the edges (``O(r E)``), keeping the routes of at most ``r``
    options, as ``r`` rounds of value iteration do. ``same``: the rows' edge-list ids, as
    :func:`first_equal_rows` takes them.
    """
    b, k = goal.shape
    rows = np.ascontiguousarray(edges.detach().to(device="cpu", dtype=th.int16).numpy())
    targets = np.ascontiguousarray(goal.detach().cpu().numpy())
    out = np.empty((b, k), dtype=np.float32)
    rounds = k - 1 if max_rounds is None else max_rounds
    rows = rows.reshape(b, -1, len(EDGE_COLUMNS))
    ids = None if same is None else same.detach().cpu().numpy()
    used = _shortest(rows, targets, first_equal_rows(rows, targets, ids), rounds, out)
    return ShortestCodes(th.from_numpy(out).to(goal.device), int(used))


def shortest_codes(
    graph: th.Tensor, goal: th.Tensor, n_primitives: int, max_rounds: int | None = None
) -> ShortestCodes:
    """:func:`edge_shortest_codes` of dense option graphs ``(batch, K, K * 2P)`` (uint8
    codes, or the same codes as floats: applicability of each primitive ``i -> j``, then its
    duration; an edge is applicable above half scale), converted by :func:`dense_to_edges`."""
    return edge_shortest_codes(dense_to_edges(graph, n_primitives), goal, max_rounds)


def shortest_float(
    durations: th.Tensor, goal: th.Tensor, max_rounds: int | None = None
) -> th.Tensor:
    """Shortest route to the goal from every slot over float edge durations, ``(batch, K)``.

    ``durations`` is ``(batch, K, K, P)``: option ``p`` from slot ``i`` to ``j`` takes
    ``durations[b, i, j, p]`` (``inf``: no such edge). Synchronous Bellman-Ford rounds as
    tensor operations, outside autograd (``inf``: no route); what the layer runs when an
    edge model corrects the observed durations (:class:`algos.deep.policies.EdgeModel`).
    """
    with th.no_grad():
        step = durations.amin(dim=-1)  # (B, i, j): the quicker primitive
        zero = th.zeros_like(step[:, :, 0])
        inf = th.full_like(zero, float("inf"))
        values = th.where(goal, zero, inf)
        for _ in range(step.shape[1] - 1 if max_rounds is None else max_rounds):
            relaxed = th.where(goal, zero, (step + values.unsqueeze(1)).amin(dim=-1))
            if th.equal(relaxed, values):
                break
            values = relaxed
    return values


def edge_shortest_float(
    edges: th.Tensor, durations: th.Tensor, goal: th.Tensor, max_rounds: int | None = None
) -> th.Tensor:
    """:func:`shortest_float` over option edge lists: ``durations`` ``(batch, E)`` of the
    options of ``edges`` ``(batch, E, 5)`` (``inf``, and padding rows: no option). The same
    synchronous rounds as scatter minima over the options that exist (``O(E)`` a round, not
    ``O(K^2)``), so the same values: ``min_p (d_p) + v`` and ``min_p (d_p + v)`` round alike."""
    with th.no_grad():
        b, k = goal.shape
        valid = edges[..., 0] > 0
        source = th.where(valid, edges[..., 1].long(), 0)
        target = th.where(valid, edges[..., 2].long(), 0)
        step = th.where(valid, durations, th.full_like(durations, float("inf")))
        zero = th.zeros((b, k), dtype=durations.dtype, device=durations.device)
        inf = th.full_like(zero, float("inf"))
        values = th.where(goal, zero, inf)
        for _ in range(k - 1 if max_rounds is None else max_rounds):
            through = step + values.gather(1, target)  # (B, E): the option, then its target's
            best = inf.scatter_reduce(1, source, through, "amin")
            relaxed = th.where(goal, zero, best)
            if th.equal(relaxed, values):
                break
            values = relaxed
    return values


def robot_options(
    edges: th.Tensor,
    values: th.Tensor,
    robot: th.Tensor,
    n_slots: int,
    n_primitives: int,
    fill: float = float("inf"),
) -> th.Tensor:
    """``(batch, K, P, ...)`` values of the options from slot ``robot`` (``(batch,)``), of
    per-option ``values`` ``(batch, E, ...)`` aligned with ``edges``: entry ``[b, j, p]``
    holds option ``p: robot -> j``'s, ``fill`` where there is none, as the robot's row of a
    dense graph does (``inf`` durations, 0 world features)."""
    b = edges.shape[0]
    own = (edges[..., 0] > 0) & (edges[..., 1].long() == robot.unsqueeze(1))
    rows, at = th.nonzero(own, as_tuple=True)
    out = values.new_full((b, n_slots, n_primitives, *values.shape[2:]), fill)
    target, primitive = edges[rows, at, 2].long(), edges[rows, at, 3].long()
    out[rows, target, primitive] = values[rows, at]
    return out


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

    def log_values(
        self,
        edges: th.Tensor | None,
        goal: th.Tensor,
        durations: th.Tensor | None = None,
        same: th.Tensor | None = None,
    ) -> th.Tensor:
        """``log V`` of every slot, ``(batch, K)``, iterated to the fixed point, over option
        edge lists ``(batch, E, 5)`` (:func:`option_edges` of an observation).

        ``durations``: normalised edge durations that replace the edges' (``inf`` where no
        edge), from a learned per-edge correction: ``(batch, K, K, P)`` per slot pair
        (:func:`shortest_float`; ``edges`` is then not read), or ``(batch, E)`` per option of
        ``edges`` (:func:`edge_shortest_float`); ``None``: the edges' own codes. ``same``:
        the rows' edge-list ids (:func:`first_equal_rows`), where known.

        ``rate`` is one scalar, so the best route of the log-space Bellman-Ford is the
        shortest one and ``log V = -rate * d(route)``: the shortest durations are found once,
        without autograd, on the graph's integer duration codes (exact sums, any order),
        and only the product with ``rate`` is differentiated, the same gradient as through
        the ``max`` of every round.
        """
        if durations is not None and durations.dim() == 2:
            assert edges is not None, "per-option durations need their edges"
            shortest = edge_shortest_float(edges, durations, goal, self.max_rounds)
            reachable = th.isfinite(shortest)
            shortest = th.where(reachable, shortest, th.zeros_like(shortest))
        elif durations is not None:
            shortest = shortest_float(durations, goal, self.max_rounds)
            reachable = th.isfinite(shortest)
            shortest = th.where(reachable, shortest, th.zeros_like(shortest))
        else:
            assert edges is not None, "log_values needs edges or durations"
            codes = edge_shortest_codes(edges, goal, self.max_rounds, same)
            self.rounds_used = codes.rounds
            reachable = codes.durations < float(NO_ROUTE)
            shortest = codes.durations * GRAPH_SCALE
        scaled = -self.log_rate.exp() * shortest
        return th.where(reachable, scaled.clamp(min=UNREACHABLE), th.full_like(scaled, UNREACHABLE))

    def option_edges(self, observations: dict[str, th.Tensor]) -> th.Tensor:
        """The observation's option edge list: ``edges`` as observed, or the dense ``graph``
        converted (:func:`dense_to_edges`), so both take one shortest-route code."""
        if "edges" in observations:
            return observations["edges"]
        return dense_to_edges(observations["graph"], self.n_primitives)

    def forward(
        self,
        observations: dict[str, th.Tensor],
        durations: th.Tensor | None = None,
        same: th.Tensor | None = None,
    ) -> th.Tensor:
        """``Q_prior`` of the robot's options; ``durations`` and ``same`` as in
        :meth:`log_values` (the robot's own options then take theirs from its row, where
        ``inf`` is no option)."""
        slots = observations["slots"]
        goal = slots[:, :, 8] > 0.5
        per_option = durations is not None and durations.dim() == 2
        edges = (
            None if durations is not None and not per_option else self.option_edges(observations)
        )
        values = self.log_values(edges, goal, durations, same)  # (B, K)
        p = self.n_primitives
        # the robot's own options (slot features: from the robot's via point), full precision
        applicable = slots[:, :, 10 : 10 + p] > 0.5  # (B, K, P): option p -> k
        if durations is None:
            own = slots[:, :, 10 + p : 10 + 2 * p]
        else:
            robot = slots[:, :, 7].argmax(dim=1)
            if per_option:
                assert edges is not None
                own = robot_options(edges, durations, robot, slots.shape[1], p)
            else:
                own = durations[th.arange(len(robot), device=robot.device), robot]  # (B, K, P)
            applicable = applicable & th.isfinite(own)
            own = th.where(applicable, own, th.zeros_like(own))
        durations = own
        log_q = values.unsqueeze(-1) - self.log_rate.exp() * durations
        reachable = applicable & (values.unsqueeze(-1) > UNREACHABLE / 2)
        q = th.where(reachable, th.exp(self.log_reward + log_q), th.zeros_like(log_q))
        return q.permute(0, 2, 1).reshape(q.shape[0], -1)  # a = p * K + k
