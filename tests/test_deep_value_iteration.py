"""The value-iteration layer: exact task values of the observed option model, any route length."""

from __future__ import annotations

import heapq

import numpy as np
import pytest
import torch as th

from algos.deep.value_iteration import (
    NO_ROUTE,
    GraphValueIteration,
    dense_to_edges,
    shortest_codes,
)
from envs.deep_nav import DeepNavEnv
from envs.maps import generate_map
from envs.smdp_values import task_q_values

GAMMA = 0.99


def batch(obs: dict[str, np.ndarray]) -> dict[str, th.Tensor]:
    return {k: th.as_tensor(v[None]) for k, v in obs.items()}


@pytest.fixture(scope="module")
def env() -> DeepNavEnv:
    maps = [generate_map(size, seed=seed) for size, seed in ((24, 3), (32, 5), (40, 7))]
    return DeepNavEnv(maps, max_via=16, grid_size=12, gamma=GAMMA, option_graph=True)


def test_prior_is_the_exact_task_value_on_every_state(env: DeepNavEnv) -> None:
    layer = GraphValueIteration(GAMMA, max_duration=30.0)
    for index, data in enumerate(env.maps):
        model = data.model
        exact = task_q_values(model, GAMMA)
        for s in range(model.n_states):
            if s == model.goal:
                continue
            obs, _ = env.reset(options={"map": index, "start": model.state_names[s]})
            with th.no_grad():
                prior = layer(batch(obs))[0].numpy()
            for a in np.flatnonzero(model.mask[s]):
                got = prior[env.to_slot_action(int(a))]
                # later hops read durations quantised to 1/255 of the option range
                assert got == pytest.approx(exact[s, a], rel=0.02, abs=1e-6)


def test_rounds_reach_the_fixed_point_however_long_the_route(env: DeepNavEnv) -> None:
    """A cap below the route length loses the far states; the default iterates to the end."""
    data = env.maps[2]
    model = data.model
    obs, _ = env.reset(options={"map": 2, "start": model.state_names[model.start]})
    goal = th.as_tensor(obs["slots"][None, :, 8] > 0.5)
    edges = dense_to_edges(th.as_tensor(obs["graph"][None]), 2)
    full = GraphValueIteration(GAMMA, 30.0)
    values = full.log_values(edges, goal)
    assert full.rounds_used < env.max_via
    reachable = int((values > -1e3).sum())
    assert reachable == int(np.isfinite(data.shortest).sum())
    one_hop = GraphValueIteration(GAMMA, 30.0, max_rounds=1).log_values(edges, goal)
    assert int((one_hop > -1e3).sum()) < reachable


def test_slot_permutation_permutes_the_values(env: DeepNavEnv) -> None:
    obs, _ = env.reset(options={"map": 1})
    k = env.max_via
    perm = np.random.default_rng(0).permutation(k)
    permuted = dict(obs)
    permuted["slots"] = obs["slots"][perm]
    graph = obs["graph"].reshape(k, k, -1)[perm][:, perm]
    permuted["graph"] = graph.reshape(k, -1)
    layer = GraphValueIteration(GAMMA, 30.0)
    with th.no_grad():
        q = layer(batch(obs))[0].numpy().reshape(2, k)
        q_perm = layer(batch(permuted))[0].numpy().reshape(2, k)
    np.testing.assert_allclose(q_perm, q[:, perm], rtol=1e-6)


def test_bad_parameters_are_refused() -> None:
    with pytest.raises(ValueError, match="gamma"):
        GraphValueIteration(1.0, 30.0)


def dijkstra_codes(obs: dict[str, np.ndarray], n_primitives: int) -> np.ndarray:
    """Shortest code sum to the goal slot of one observation's option graph, by Dijkstra in
    plain Python (``NO_ROUTE`` where there is none): a reference made another way."""
    k = obs["graph"].shape[0]
    graph = obs["graph"].reshape(k, k, 2 * n_primitives).astype(int)
    applicable, durations = graph[..., :n_primitives] > 127, graph[..., n_primitives:]
    goal = int(np.flatnonzero(obs["slots"][:, 8] > 0.5)[0])
    best = {goal: 0}
    frontier = [(0, goal)]
    while frontier:
        d, t = heapq.heappop(frontier)
        if d > best[t]:
            continue
        for s in range(k):  # an option s -> t, its cheapest applicable primitive
            costs = durations[s, t][applicable[s, t]]
            if costs.size and d + int(costs.min()) < best.get(s, NO_ROUTE):
                best[s] = d + int(costs.min())
                heapq.heappush(frontier, (best[s], s))
    return np.array([best.get(s, NO_ROUTE) for s in range(k)], dtype=np.float32)


def test_values_are_the_rate_times_the_shortest_codes_with_its_gradient(env: DeepNavEnv) -> None:
    """``log V = -rate * d`` on the shortest route, the same from uint8 or float codes, and
    the rate's gradient is what Bellman-Ford's max would pass back: ``-rate * d``."""
    obs, _ = env.reset(options={"map": 2})
    goal = th.as_tensor(obs["slots"][None, :, 8] > 0.5)
    graph = th.as_tensor(obs["graph"][None])
    codes = shortest_codes(graph, goal, n_primitives=2)
    assert th.equal(codes.durations, shortest_codes(graph.float(), goal, 2).durations)
    np.testing.assert_array_equal(codes.durations[0].numpy(), dijkstra_codes(obs, 2))
    layer = GraphValueIteration(GAMMA, 30.0)
    values = layer.log_values(dense_to_edges(graph, 2), goal)
    reachable = codes.durations < float(NO_ROUTE)
    rate = float(layer.log_rate.detach().exp())
    expected = -rate * codes.durations[reachable] / 255.0
    np.testing.assert_allclose(values[reachable].detach(), expected, rtol=1e-6)
    values[reachable].sum().backward()
    assert layer.log_rate.grad is not None
    assert float(layer.log_rate.grad) == pytest.approx(float(expected.sum()), rel=1e-6)
