"""The deep agent in a world beside its plan: the edge model, evaluate-deep's world rows."""

from __future__ import annotations

import numpy as np
import pytest
import torch as th

from envs.maps import parse_map
from tests.conftest import config_path
from ugrl.cli import main
from ugrl.deep.build import make_agent, make_env, make_vec_env
from ugrl.deep.evaluate import zero_shot
from ugrl.deep.rollouts import greedy_route
from ugrl.deep.run_config import DeepRunConfig, held_out_maps, load_deep_config, train_maps_of

# The plan's best route s -> g runs straight through a wide rug (15 of its 18 cells slow);
# the way round by m crosses it only at its corners.
RUG = """\
name: rug
start: s
goal: g
via: s 3 2
via: m 9 11
via: g 3 20
grid:
#######################
#...~~~~~~~~~~~~~~~...#
#...~~~~~~~~~~~~~~~...#
#...~~~~~~~~~~~~~~~...#
#...~~~~~~~~~~~~~~~...#
#...~~~~~~~~~~~~~~~...#
#.....................#
#.....................#
#.....................#
#.....................#
#.....................#
#######################
"""

# A band of slow floor across the top: the straight line s -> g (along row 2, columns 2 to
# 20) has 11 slow cells (columns 6..16) and 7 free ones.
BAND = """\
name: band
start: s
goal: g
via: s 2 2
via: m 10 11
via: g 2 20
grid:
#######################
#.....~~~~~~~~~~~.....#
#.....~~~~~~~~~~~.....#
#.....~~~~~~~~~~~.....#
#.....................#
#.....................#
#.....................#
#.....................#
#.....................#
#.....................#
#.....................#
#.....................#
#######################
"""

# Two rooms joined by a door (the plan's route s -> g) and, further right, a gap.
DOORED = """\
name: doored
start: s
goal: g
via: s 2 2
via: a 2 12
via: b 8 12
via: g 8 2
grid:
#################
#...............#
#...............#
#...............#
#...............#
###+++#####...###
#...............#
#...............#
#...............#
#...............#
#################
"""


def small_run(steps: int, **env: object) -> DeepRunConfig:
    return DeepRunConfig.model_validate(
        {
            "maps": {"train": [{"name": "default"}]},
            "env": {
                "option_graph": True,
                "max_via": 4,
                "grid_size": 8,
                "random_start": True,
                "max_options": 10,
                **env,
            },
            "agent": {
                "value_iteration": True,
                "graph_rounds": 0,
                "grid_encoder": False,
                "learning_starts": 64,
                "batch_size": 32,
                "train_freq": 1,
                "buffer_size": 1000,
                "exploration_fraction": 0.5,
            },
            "user_reward": {"bounded": False},
            "train": {"total_timesteps": steps, "n_envs": 4},
        }
    )


def route_names(agent: object, text: str, run: DeepRunConfig) -> list[str]:
    gmap = parse_map(text)
    env = make_env(run, [gmap], random_start=False)
    steps, info = greedy_route(agent, env, 0, env.model.start)  # type: ignore[arg-type]
    assert info["is_success"] and not info["looped"]
    return [env.model.action_name(a) for _, a in steps]


@pytest.mark.parametrize("graph", [True, "sparse"])
def test_a_trained_deep_agent_goes_round_the_slow_patch_on_its_plans_route(graph: object) -> None:
    """The untrained agent follows the plan (straight through the rug); a few hundred
    seeded samples teach its edge model what slow floor costs, and it goes round by m (on
    the dense option graph and on the edge list)."""
    th.set_num_threads(1)
    run = small_run(400, option_graph=graph)
    gmap = parse_map(RUG)
    agent = make_agent(run, make_vec_env(run, [gmap]))
    assert route_names(agent, RUG, run) == ["line->g"]
    agent.learn(run.train.total_timesteps)
    assert route_names(agent, RUG, run) == ["line->m", "line->g"]
    # what it learned is a property of slow floor, not of this map: half a path on slow
    # floor at half speed takes 1.5 times as long
    assert agent.q_net.edge_model is not None
    with th.no_grad():
        m, _, _ = agent.q_net.edge_model(th.tensor([[0.5, 0.0, 0.0]]), th.tensor([0.4]))[0]
    assert float(m.exp()) == pytest.approx(1.5, abs=0.2)


def test_the_untrained_edge_model_is_the_plan() -> None:
    """Before any sample the edge model changes no value: the prior is the floor plan's."""
    run = small_run(1)
    gmap = parse_map(RUG)
    agent = make_agent(run, make_vec_env(run, [gmap]))
    obs = agent.policy.obs_to_tensor(make_env(run, [gmap]).encoded_model(0).stacked())[0]
    net = agent.q_net
    assert net.edge_model is not None and net.prior is not None
    with th.no_grad():
        corrected = net.prior(obs, net.edge_model.durations(obs, net.prior))
        plan = net.prior(obs)
    assert th.allclose(corrected, plan, rtol=2e-3, atol=1e-6)


def test_a_shut_door_never_traps_the_deep_agent() -> None:
    """With the plan's door shut the untrained agent tries it, turns back, and goes round
    (a door seen shut is no edge); the turn back is no loop."""
    run = small_run(1)
    gmap = parse_map(DOORED)
    agent = make_agent(run, make_vec_env(run, [gmap]))
    env = make_env(run, [gmap], random_start=False)
    shut = np.ones(env.worlds[0].n_doors, dtype=bool)  # type: ignore[union-attr]
    steps, info = greedy_route(agent, env, 0, env.model.start, doors_shut=shut)
    assert info["is_success"] and not info["looped"]
    assert [env.model.state_names[s] for s, _ in steps] == ["s", "s", "a", "b"]
    open_steps, _ = greedy_route(agent, env, 0, env.model.start, doors_shut=~shut)
    assert [env.model.state_names[s] for s, _ in open_steps] == ["s"]


def test_plan_ratio_on_a_tiny_world_map_equals_a_hand_computation() -> None:
    """From s the plan drives the straight line: 7 free cells and 11 slow cells at half
    speed, 7 + 22 = 29; the world's optimum from s is the harmonic path round the band
    (its plan duration: no slow cell on it). From m the plan's line to g crosses no slow
    cell, so there the plan is the optimum. plan_ratio averages the two starts."""
    run = small_run(1)
    gmap = parse_map(BAND)
    agent = make_agent(run, make_vec_env(run, [gmap]))
    env = make_env(run, [gmap], random_start=False)
    model = env.model
    s, m = model.state_index("s"), model.state_index("m")
    round_band = float(model.duration[s, model.action_index("harmonic", "g")])
    assert env.worlds[0].exact.durations(0.99)[s] == pytest.approx(round_band)  # type: ignore[union-attr]
    assert env.worlds[0].exact.durations(0.99)[m] == pytest.approx(  # type: ignore[union-attr]
        float(model.duration[m, model.action_index("line", "g")])
    )
    block = zero_shot(agent, env)
    (row,) = block["per_map"]
    assert row["plan_ratio"] == pytest.approx((29.0 / round_band + 1.0) / 2.0)
    assert row["crossing_starts"] == 1
    assert block["per_world"]["crosses"]["plan_ratio"] == pytest.approx(29.0 / round_band)
    assert block["per_world"]["clear"]["plan_ratio"] == pytest.approx(1.0)


def test_the_world_config_validates_and_holds_out_two_sets() -> None:
    config = load_deep_config(config_path("deep_world.yaml"))
    assert config.agent.value_iteration and config.env.option_graph
    assert config.env.world_channels
    train = train_maps_of(config)
    held = held_out_maps(config, train)  # refuses a held-out map that is a training map
    assert all(m.has_world for m in train + held)
    styled = config.maps.train_styled
    held_styled = config.maps.held_out_styled
    assert styled is not None and held_styled is not None
    assert not set(styled.styles) & set(held_styled.styles)
    assert any("handmade_world" in str(m.path) for m in config.maps.held_out)
    assert config.train.total_timesteps <= 10_000 and config.train.torch_threads == 1


def test_a_command_on_a_world_observation_is_learned_with_what_the_robot_saw() -> None:
    """The reward net keeps ``obs["world"]`` with a command, as it keeps the graph."""
    run = small_run(1)
    gmap = parse_map(DOORED)
    agent = make_agent(run, make_vec_env(run, [gmap]))
    obs, _ = make_env(run, [gmap], random_start=False).reset(seed=0)
    agent.add_command(obs, int(np.flatnonzero(obs["action_mask"])[0]))
    assert "world" in agent.commands.observations
    assert np.isfinite(agent.fit_user_reward(steps=2))


def test_adapt_needs_a_checkpoint(capsys: pytest.CaptureFixture[str]) -> None:
    assert main(["evaluate-deep", config_path("deep_world.yaml"), "--adapt"]) == 2
    assert "--adapt needs --checkpoint" in capsys.readouterr().err


def test_the_edge_model_on_the_sparse_graph_equals_the_dense_one() -> None:
    """``obs["world"]`` per row of the edge list (``option_graph: sparse``) and the edge model
    on it give the dense graph's corrected durations, values, critics and regression loss, to
    float tolerance, with the same weights (perturbed from the plan's, so the corrections
    are not the identity) and doors seen shut."""
    th.manual_seed(0)
    maps = [parse_map(RUG), parse_map(DOORED)]
    runs = {graph: small_run(1, option_graph=graph) for graph in (True, "sparse")}
    agents = {g: make_agent(r, make_vec_env(r, maps)) for g, r in runs.items()}
    dense, sparse = agents[True].q_net, agents["sparse"].q_net
    with th.no_grad():
        for p in dense.parameters():
            p.add_(0.3 * th.randn_like(p))
    sparse.load_state_dict(dense.state_dict())
    batches: dict[object, list[dict[str, np.ndarray]]] = {}
    steps: dict[object, list[tuple[int, float, dict[str, np.ndarray]]]] = {}
    for graph, run in runs.items():
        env = make_env(run, maps, random_start=False)
        batches[graph], steps[graph] = [], []
        for index, gmap in enumerate(maps):
            for start in env.maps[index].model.state_names:
                if start == gmap.goal:
                    continue
                shut = np.ones(env.worlds[index].n_doors, dtype=bool)  # type: ignore[union-attr]
                opts = {"map": index, "start": start, "doors_shut": shut}
                obs, _ = env.reset(seed=0, options=opts)
                action = int(np.flatnonzero(obs["action_mask"])[-1])
                after, _, _, _, info = env.step(action)
                batches[graph].append(obs)
                steps[graph].append((action, float(info["duration"]), after))
        batches[graph] += [after for _, _, after in steps[graph]]  # some saw a door shut
    assert "world" in batches["sparse"][0] and batches["sparse"][0]["world"].shape[1] == 3
    obs = {
        g: {k: th.as_tensor(np.stack([o[k] for o in b])) for k in b[0]} for g, b in batches.items()
    }
    with th.no_grad():
        model_d, model_s = dense.edge_model, sparse.edge_model
        assert model_d is not None and model_s is not None
        assert dense.prior is not None and sparse.prior is not None
        per_pair = model_d.durations(obs[True], dense.prior)  # (B, K, K, P)
        per_option = model_s.durations(obs["sparse"], sparse.prior)  # (B, E)
        edges = obs["sparse"]["edges"].long()
        rows, at = th.nonzero(edges[..., 0] > 0, as_tuple=True)
        options = edges[rows, at]
        on_edges = per_pair[rows, options[:, 1], options[:, 2], options[:, 3]]
        assert th.allclose(per_option[rows, at], on_edges, rtol=1e-5)
        assert int(th.isfinite(per_pair).sum()) == int(th.isfinite(per_option).sum())
        applicable, planned = model_s.planned(obs["sparse"])
        assert not th.allclose(per_option[applicable], planned[applicable], rtol=0.05)
        world = obs["sparse"]["world"]
        assert (world[..., 0] > 0).any() and (world[..., 2] > 0).any()  # slow, seen shut
        values_d = dense.prior.log_values(None, obs[True]["slots"][:, :, 8] > 0.5, per_pair)
        values_s = sparse.prior.log_values(edges, obs["sparse"]["slots"][:, :, 8] > 0.5, per_option)
        assert th.allclose(values_s, values_d, rtol=1e-5)
        for q_d, q_s in zip(dense.q_values(obs[True]), sparse.q_values(obs["sparse"]), strict=True):
            assert th.allclose(q_s, q_d, rtol=1e-5, atol=1e-7)
    losses = []
    for graph, model in ((True, model_d), ("sparse", model_s)):
        actions = th.tensor([[a] for a, _, _ in steps[graph]])
        durations = th.tensor([d for _, d, _ in steps[graph]]) / 30.0
        after = {k: th.as_tensor(np.stack([o[k] for _, _, o in steps[graph]])) for k in obs[graph]}
        first = {k: v[: len(actions)] for k, v in obs[graph].items()}
        losses.append(model.loss(first, actions, durations, after))
    assert th.allclose(losses[1], losses[0], rtol=1e-5)
