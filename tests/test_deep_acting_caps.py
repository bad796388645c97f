"""A trained run acts on maps with more via points and options than it was trained with:
``evaluate-deep --checkpoint`` sizes the spaces for the maps, the weights stay the run's."""

from __future__ import annotations

import json
from pathlib import Path

import numpy as np
import pytest
import torch as th
import yaml

from envs.deep_nav import default_max_edges
from envs.maps import save_map
from ugrl.cli import main
from ugrl.deep import load_deep_config, run_dir, train
from ugrl.deep.build import make_agent, make_env, make_vec_env
from ugrl.deep.checkpoint import latest_checkpoint, load_checkpoint
from ugrl.deep.evaluate import acting_config
from ugrl.deep.rollouts import greedy_actions
from ugrl.deep.run_config import train_maps_of, with_overrides
from ugrl.deep.scale import lattice_map

TINY = {
    "seed": 0,
    "maps": {"train": [{"generate": {"size": 24, "seed": 0}}]},
    "env": {"max_options": 80, "random_start": True, "max_via": 16, "grid_size": 12},
    "agent": {
        "buffer_size": 500,
        "learning_starts": 32,
        "batch_size": 16,
        "target_update_interval": 50,
        "value_iteration": True,
        "graph_rounds": 0,
        "grid_encoder": False,
    },
    "user": {"kind": "none"},
    "train": {"total_timesteps": 96, "checkpoint_every": 1000, "n_envs": 4},
    "evaluate": {"eval_every": 1000},
}


@pytest.fixture(scope="module", params=["sparse", True], ids=["sparse", "dense"])
def trained(request: pytest.FixtureRequest, tmp_path_factory: pytest.TempPathFactory) -> Path:
    """The run folder of a tiny run trained with ``max_via`` 16 (sparse or dense graph)."""
    root = tmp_path_factory.mktemp("run")
    data = {
        **TINY,
        "env": {**TINY["env"], "option_graph": request.param},
        "train": {**TINY["train"], "out": str(root / "runs")},
    }
    path = root / "tiny.yaml"
    path.write_text(yaml.safe_dump(data), encoding="utf-8")
    config = load_deep_config(path)
    agent = train(config, source=path)
    assert agent._n_updates > 0
    # the learned residual has moved off its zero start: the choices below are the weights'
    heads = [p for n, p in agent.policy.named_parameters() if "head" in n]
    assert any(bool(p.abs().sum() > 0) for p in heads[-2:])
    return run_dir(config, path)


@pytest.fixture(scope="module")
def lattice_file(tmp_path_factory: pytest.TempPathFactory) -> Path:
    path = tmp_path_factory.mktemp("maps") / "lattice40.txt"
    save_map(lattice_map(40), path)
    return path


def test_a_small_run_evaluates_on_a_40_via_point_map(
    trained: Path, lattice_file: Path, tmp_path: Path
) -> None:
    out = tmp_path / "eval"
    code = main(
        [
            "evaluate-deep",
            "--checkpoint",
            str(trained),
            "--maps",
            str(lattice_file),
            "--out",
            str(out),
        ]
    )
    assert code == 0
    metrics = json.loads((out / "metrics.json").read_text(encoding="utf-8"))
    config = load_deep_config(trained / "config.yaml")
    caps = metrics["caps"]
    assert caps["trained"]["max_via"] == 16 and caps["acting"]["max_via"] == 40
    gmap = lattice_map(40)
    if config.env.option_graph == "sparse":
        options = make_env(acting_config(config, [gmap]), [gmap]).maps[0].n_edges
        assert options > default_max_edges(16)  # more than the trained cap too
        assert caps["acting"]["max_edges"] == options
    zero = metrics["zero_shot"]
    assert zero["starts"] == 39 and zero["success"] == 1.0 and zero["loops"] == 0
    assert "Acted with max_via 40" in (out / "report.md").read_text(encoding="utf-8")


def test_the_caps_do_not_change_a_choice(trained: Path) -> None:
    """The loaded run with the larger caps picks, in every state, what an agent built
    directly with those caps from the same weights picks on the 40-via-point map, and what
    the run with its own caps picks on its training map."""
    config = load_deep_config(trained / "config.yaml")
    big = lattice_map(40)
    acting = acting_config(config, [big])
    agent = load_checkpoint(trained, make_vec_env(acting, [big]), acting=True)
    assert agent.replay_buffer.buffer_size == 1  # nothing to store when only acting
    direct_config = with_overrides(acting, {"env": {}})
    direct = make_agent(direct_config, make_vec_env(direct_config, [big]))
    folder = latest_checkpoint(trained / "checkpoint")
    assert folder is not None
    tensors = th.load(folder / "tensors.pt", weights_only=True)
    direct.set_parameters(tensors, exact_match=True, device="cpu")
    env = make_env(acting, [big], random_start=False)
    assert np.array_equal(greedy_actions(agent, env, 0), greedy_actions(direct, env, 0))
    # on the training map: the same model options as the run with its own caps
    own = load_checkpoint(trained)
    small = train_maps_of(config)[0]
    own_env = make_env(config, [small], random_start=False)
    wide = acting_config(config, [small], max_via=40)
    wide_env = make_env(wide, [small], random_start=False)
    widened = load_checkpoint(trained, make_vec_env(wide, [small]), acting=True)
    theirs = [own_env.to_model_action(a) for a in greedy_actions(own, own_env, 0)]
    mine = [wide_env.to_model_action(a) for a in greedy_actions(widened, wide_env, 0)]
    assert theirs == mine


def test_caps_below_the_maps_are_refused(
    trained: Path, lattice_file: Path, tmp_path: Path, capsys: pytest.CaptureFixture[str]
) -> None:
    base = ["evaluate-deep", "--checkpoint", str(trained), "--maps", str(lattice_file)]
    assert main([*base, "--out", str(tmp_path / "a"), "--max-via", "32"]) == 2
    err = capsys.readouterr().err
    assert "'lattice-40-s10' has 40 via points, more than max_via=32" in err
    config = load_deep_config(trained / "config.yaml")
    if config.env.option_graph == "sparse":
        assert main([*base, "--out", str(tmp_path / "b"), "--max-edges", "100"]) == 2
        assert "more than max_edges=100" in capsys.readouterr().err
    assert main(["evaluate-deep", "--max-via", "40"]) == 2
    assert "--max-via needs --checkpoint" in capsys.readouterr().err
