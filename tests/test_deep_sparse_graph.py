"""The sparse option graph: an edge list of the options that exist, for maps of any size."""

from __future__ import annotations

from pathlib import Path

import numpy as np
import pytest
import torch as th
import yaml

from algos.deep.policies import DeepNavExtractor
from algos.deep.value_iteration import GraphValueIteration, dense_to_edges, first_equal_rows
from envs.deep_nav import DeepNavEnv, default_max_edges, observation_bytes
from envs.map_styles import styled_maps
from ugrl.deep import checkpoint as ckpt
from ugrl.deep import load_deep_config, run_dir, train
from ugrl.deep.build import make_env
from ugrl.deep.checkpoint import load_checkpoint
from ugrl.deep.evaluate import train_deep, zero_shot
from ugrl.deep.run_config import DeepRunConfig, with_overrides
from ugrl.deep.scale import lattice_map, replay_observation_bytes, scale_config

GAMMA = 0.99


def stacked(env: DeepNavEnv, index: int) -> dict[str, th.Tensor]:
    """Every state of map ``index`` as one batch."""
    return {k: th.as_tensor(v) for k, v in env.encoded_model(index).stacked().items()}


@pytest.fixture(scope="module")
def maps() -> list:
    """The paper's default map, maps of the shipped generalisation config's styles (16 via
    points at most) and a 40-via-point lattice, more than any shipped ``max_via``."""
    small = styled_maps(["rooms", "spiral", "serpentine", "hall"], 1, (20, 48), 1000, 16)
    return ["default", *small, lattice_map(40)]


@pytest.fixture(scope="module")
def envs(maps: list) -> tuple[DeepNavEnv, DeepNavEnv]:
    kwargs = {"max_via": 48, "grid_size": 16, "gamma": GAMMA, "random_start": True}
    return (
        DeepNavEnv(maps, option_graph=True, **kwargs),
        DeepNavEnv(maps, option_graph="sparse", **kwargs),
    )


def test_edges_are_the_dense_graphs_options(envs: tuple[DeepNavEnv, DeepNavEnv]) -> None:
    dense, sparse = envs
    for index, data in enumerate(sparse.maps):
        converted = dense_to_edges(stacked(dense, index)["graph"][:1], 2)[0]
        edges = stacked(sparse, index)["edges"][0]
        n = data.n_edges
        assert n == int(data.model.mask.sum()) == int(edges[:, 0].sum())
        assert th.equal(edges[:n], converted[:n])  # same rows, same order
        assert not edges[n:].any()  # padding


@pytest.mark.parametrize("max_rounds", [None, 2])
def test_sparse_prior_equals_the_dense_one(
    envs: tuple[DeepNavEnv, DeepNavEnv], max_rounds: int | None
) -> None:
    """Value iteration on the edge list gives the dense graph's values on every state of
    every map, the rounds it reports too."""
    dense, sparse = envs
    layer = GraphValueIteration(GAMMA, 30.0, max_rounds=max_rounds)
    for index in range(len(sparse.maps)):
        with th.no_grad():
            from_dense = layer(stacked(dense, index))
            rounds = layer.rounds_used
            from_edges = layer(stacked(sparse, index))
        assert th.equal(from_dense, from_edges)
        assert layer.rounds_used == rounds
        assert (from_edges > 0).any()


def test_edge_message_passing_equals_the_dense_one(envs: tuple[DeepNavEnv, DeepNavEnv]) -> None:
    dense, sparse = envs
    th.manual_seed(0)
    on_graph = DeepNavExtractor(dense.observation_space, features_dim=16, graph_rounds=3)
    on_edges = DeepNavExtractor(sparse.observation_space, features_dim=16, graph_rounds=3)
    on_edges.load_state_dict(on_graph.state_dict())
    for index in (0, len(sparse.maps) - 1):
        from_dense = on_graph(stacked(dense, index))
        from_edges = on_edges(stacked(sparse, index))
        np.testing.assert_allclose(from_edges.detach(), from_dense.detach(), atol=1e-5)
        # the same gradient reaches the weights
        on_graph.zero_grad()
        on_edges.zero_grad()
        from_dense.square().sum().backward()
        from_edges.square().sum().backward()
        for (name, a), b in zip(on_graph.named_parameters(), on_edges.parameters(), strict=True):
            assert a.grad is not None and b.grad is not None, name
            np.testing.assert_allclose(b.grad, a.grad, rtol=1e-4, atol=1e-5, err_msg=name)


def test_observation_bytes_are_the_observations(envs: tuple[DeepNavEnv, DeepNavEnv]) -> None:
    for env in envs:
        obs, _ = env.reset(seed=0)
        sizes = observation_bytes(48, 16, env.option_graph)
        assert sizes["total"] == sum(v.nbytes for v in obs.values())
    # at 256 slots the edge list holds 64 options a slot: smaller than the dense graph
    assert default_max_edges(16) == 2 * 16 * 15  # every option of a complete graph
    assert observation_bytes(256)["total"] < observation_bytes(256, option_graph=True)["total"]


def test_more_via_points_than_the_cap_are_refused() -> None:
    gmap = lattice_map(40)
    with pytest.raises(
        ValueError, match=r"'lattice-40-s10' has 40 via points, more than max_via=32"
    ):
        DeepNavEnv(gmap, max_via=32, option_graph="sparse")


def test_more_options_than_max_edges_are_refused() -> None:
    gmap = lattice_map(40)
    options = int(DeepNavEnv(gmap, max_via=40, option_graph="sparse").maps[0].n_edges)
    message = (
        rf"'lattice-40-s10' has {options} options .* more than max_edges=1000; raise env.max_edges"
    )
    with pytest.raises(ValueError, match=message):
        DeepNavEnv(gmap, max_via=40, option_graph="sparse", max_edges=1000)
    with pytest.raises(ValueError, match="option_graph must be one of"):
        DeepNavEnv(gmap, max_via=40, option_graph="edges")  # type: ignore[arg-type]


def test_a_map_with_40_via_points_trains_and_evaluates() -> None:
    """The deep pipeline (config, vector envs, SMDP DQN with the value-iteration prior,
    greedy evaluation) on a map with more via points than any shipped ``max_via``."""
    gmap = lattice_map(40)
    config = with_overrides(
        scale_config(40),
        {
            "agent": {"learning_starts": 100, "batch_size": 32, "buffer_size": 1000},
            "train": {"n_envs": 10, "total_timesteps": 300},
            "evaluate": {"eval_every": 300},
        },
    )
    assert isinstance(config, DeepRunConfig) and config.env.option_graph == "sparse"
    env = make_env(config, [gmap], random_start=False)
    agent, _, final = train_deep(config, [gmap], env)
    assert agent.num_timesteps >= 300 and agent._n_updates > 0
    buf = agent.replay_buffer
    assert len(buf.shared["edges"]) == 1  # the map's edges, stored once
    stored = sum(
        a.nbytes for part in (buf.observations, buf.next_observations) for a in part.values()
    )
    assert stored + buf.shared["edges"].nbytes == replay_observation_bytes(40, "sparse", 1000)
    result = zero_shot(agent, env)
    assert result["starts"] == 39
    assert result["success"] == pytest.approx(1.0)
    assert result["loops"] == 0
    assert final.success == pytest.approx(1.0)


class Crash(BaseException):
    """Stands for a kill (no handler of the code under test catches it)."""


def test_a_sparse_run_resumes_as_if_uninterrupted(
    tmp_path: Path, monkeypatch: pytest.MonkeyPatch
) -> None:
    """A checkpoint holds the edges stored once per map (``shared.edges``) and the indices of
    every transition; killed after its first checkpoint and resumed, a run equals an
    uninterrupted one: buffer, weights, reward data (commands of a random user, keyed by
    observations that hold the edge list)."""
    data = {
        "seed": 0,
        "maps": {"train": [{"generate": {"size": 20, "seed": 0}}, {"name": "default"}]},
        "env": {"max_options": 8, "random_start": True, "max_via": 12, "grid_size": 8},
        "agent": {"buffer_size": 100, "learning_starts": 8, "value_iteration": True},
        "user": {"kind": "random", "probability": 0.3},
        "train": {"total_timesteps": 48, "checkpoint_every": 16, "out": str(tmp_path)},
        "evaluate": {"eval_every": 1000},
    }
    data["env"] = {**data["env"], "option_graph": "sparse"}  # type: ignore[dict-item]
    paths = [tmp_path / f"{name}.yaml" for name in ("cut", "whole")]
    for path in paths:
        path.write_text(yaml.safe_dump(data), encoding="utf-8")
    cut, whole = (load_deep_config(path) for path in paths)

    def kill(step: str) -> None:  # just after the first checkpoint is complete
        if step == "retire previous":
            raise Crash(step)

    monkeypatch.setattr(ckpt, "fault_hook", kill)
    with pytest.raises(Crash):
        train(cut, source=paths[0])
    monkeypatch.setattr(ckpt, "fault_hook", None)
    resumed = train(cut, resume=True, source=paths[0])
    uninterrupted = train(whole, source=paths[1])
    loaded = load_checkpoint(run_dir(cut, paths[0]) / "checkpoint")
    assert len(resumed.replay_buffer.shared["edges"]) == 2  # one per map
    for agent in (resumed, loaded):
        assert agent.num_timesteps == uninterrupted.num_timesteps == 48
        mine, theirs = ckpt._buffer_arrays(agent), ckpt._buffer_arrays(uninterrupted)
        assert mine.keys() == theirs.keys() and "shared.edges" in mine
        for key, array in mine.items():
            assert np.array_equal(array, theirs[key]), key
        for part in ("policy", "reward_net"):
            for name, tensor in agent.get_parameters()[part].items():
                assert th.equal(tensor, uninterrupted.get_parameters()[part][name]), name
    assert resumed.commands.n_commands == uninterrupted.commands.n_commands > 0


def test_replay_samples_carry_the_edges_without_their_padding(
    envs: tuple[DeepNavEnv, DeepNavEnv],
) -> None:
    """A sample's edge lists are cut to the most rows its values use, ``s'`` shares ``s``'s,
    padded back they are the observed ones, and a command given in an observed state is
    found in a sample of it (the reward net's key ignores the padding)."""
    from algos.deep.buffers import SMDPReplayBuffer, pad_rows, used_rows
    from algos.deep.reward_net import CommandDataset

    env = envs[1]
    buf = SMDPReplayBuffer(16, env.observation_space, env.action_space, "cpu", n_envs=2)
    observed = []
    for map_index in (0, 5):  # the default map and the 40-via-point lattice
        obs, _ = env.reset(seed=0, options={"map": map_index})
        observed.append(obs)
    batch = {k: np.stack([o[k] for o in observed]) for k in observed[0]}
    for _ in range(4):
        buf.add(batch, batch, np.zeros((2, 1)), np.zeros(2), np.zeros(2), [{"duration": 1.0}] * 2)
    assert len(buf.shared["edges"]) == 2
    sample = buf.sample(64)  # both maps drawn (all but surely)
    edges = sample.observations["edges"]
    assert sample.next_observations["edges"] is edges
    assert edges.shape[1] == max(used_rows(o["edges"]) for o in observed) < env.max_edges
    full = pad_rows(edges, env.max_edges).numpy()
    for row in full:
        assert any(np.array_equal(row, o["edges"]) for o in observed)
    # the rows' indices of their stored edge lists group them as comparing them does
    assert sample.edge_ids is not None and sample.next_edge_ids is not None
    ids = sample.edge_ids.numpy()
    assert np.array_equal(full, buf.shared["edges"][ids])
    goal = sample.observations["slots"][:, :, 8].numpy() > 0.5
    by_id = first_equal_rows(edges.numpy(), goal, ids)
    assert np.array_equal(by_id, first_equal_rows(edges.numpy(), goal))
    assert len(set(by_id.tolist())) == 2
    data = CommandDataset()
    data.add(observed[1], int(np.flatnonzero(observed[1]["action_mask"])[0]), +1)
    rows = data.rows_of(sample.observations)
    is_lattice = [np.array_equal(row, observed[1]["edges"]) for row in full]
    assert rows.tolist() == [0 if hit else -1 for hit in is_lattice]
