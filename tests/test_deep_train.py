"""Deep runs: config validation, learning, checkpoints, resume, corrupt checkpoints, CLI."""

from __future__ import annotations

import json
from pathlib import Path
from typing import Any

import numpy as np
import pytest
import torch as th
import yaml

from algos.deep import CommandDataset
from ugrl.cli import main
from ugrl.config import ConfigError
from ugrl.deep import (
    CheckpointError,
    DeepRunConfig,
    build,
    held_out_maps,
    load_checkpoint,
    load_deep_config,
    make_env,
    run_dir,
    train,
    train_maps_of,
)
from ugrl.deep.build import make_agent, make_vec_env

TINY = {
    "seed": 0,
    "maps": {
        "train": [{"generate": {"size": 24, "seed": 0}}],
        "held_out": [{"generate": {"size": 20, "seed": 3}}],
    },
    "env": {"max_options": 12, "random_start": True, "max_via": 8, "grid_size": 12},
    "agent": {"buffer_size": 2000, "learning_starts": 100, "target_update_interval": 200},
    "train": {"total_timesteps": 300, "checkpoint_every": 150, "log_interval": 5},
    "evaluate": {"eval_every": 150},
}


def write_config(tmp_path: Path, **overrides: object) -> Path:
    data = {**TINY, **overrides}
    data["train"] = {**TINY["train"], "out": str(tmp_path / "runs")}  # type: ignore[dict-item]
    path = tmp_path / "deep.yaml"
    path.write_text(yaml.safe_dump(data), encoding="utf-8")
    return path


def test_bundled_config_validates() -> None:
    config = load_deep_config(Path(__file__).resolve().parent.parent / "configs" / "deep_nav.yaml")
    assert config.maps.train and config.env.max_via >= 2


def test_unknown_key_is_a_clear_error(tmp_path: Path) -> None:
    path = write_config(tmp_path, agent={"learning_rat": 0.1})
    with pytest.raises(ConfigError, match=r"agent\.learning_rat"):
        load_deep_config(path)


def test_the_device_is_configured_and_auto_means_the_gpu_only_where_there_is_one(
    tmp_path: Path, monkeypatch: pytest.MonkeyPatch
) -> None:
    config = load_deep_config(write_config(tmp_path))
    assert config.train.device == "cpu"
    auto = config.model_copy(update={"train": config.train.model_copy(update={"device": "auto"})})
    asked: list[str] = []
    agent_class = build.SMDPDQN

    def recording(*args: Any, **kwargs: Any) -> Any:
        asked.append(kwargs["device"])
        return agent_class(*args, **kwargs)

    monkeypatch.setattr(build, "SMDPDQN", recording)
    agent = make_agent(auto, make_vec_env(auto, train_maps_of(auto)))
    assert asked == ["auto"]  # the config's device reaches the agent
    assert agent.device.type == ("cuda" if th.cuda.is_available() else "cpu")
    data = {**TINY, "train": {**TINY["train"], "device": "tpu"}}
    (tmp_path / "bad.yaml").write_text(yaml.safe_dump(data), encoding="utf-8")
    with pytest.raises(ConfigError, match=r"train\.device"):
        load_deep_config(tmp_path / "bad.yaml")


def test_train_checkpoint_resume_and_round_trip(tmp_path: Path) -> None:
    config = load_deep_config(write_config(tmp_path))
    agent = train(config)
    assert agent.num_timesteps == 300
    _assert_policy_image_logged(run_dir(config) / "tb")
    assert agent.replay_buffer.observations["grid"].dtype == np.uint8
    folder = run_dir(config) / "checkpoint"
    loaded = load_checkpoint(folder)
    assert loaded.num_timesteps == 300
    env = make_env(config, [g for g in (_map(config),)], random_start=False)
    obs, _ = env.reset(seed=0)
    for _ in range(5):
        a1, _ = agent.predict(obs, deterministic=True)
        a2, _ = loaded.predict(obs, deterministic=True)
        assert int(a1) == int(a2)
        obs, _, term, trunc, _ = env.step(int(a1))
        if term or trunc:
            obs, _ = env.reset()
    # a command survives the checkpoint with the reward net
    obs, _ = env.reset(seed=0)
    loaded.add_command(obs, int(np.flatnonzero(obs["action_mask"])[0]))
    loaded.fit_user_reward(5)
    from ugrl.deep import save_checkpoint

    save_checkpoint(loaded, folder, config)
    again = load_checkpoint(folder)
    assert again.commands.n_commands == 1
    for p, q in zip(again.reward_net.parameters(), loaded.reward_net.parameters(), strict=True):
        assert np.allclose(p.detach().numpy(), q.detach().numpy())
    # resume continues the same run to the new total, keeping the step count
    longer = config.model_copy(
        update={"train": config.train.model_copy(update={"total_timesteps": 400})}
    )
    resumed = train(longer, resume=True)
    assert resumed.num_timesteps == 400  # SB3 rounds to train_freq=4
    assert resumed.commands.n_commands == 1
    assert load_checkpoint(folder).num_timesteps == 400
    assert resumed.replay_buffer.pos == 400


def _assert_policy_image_logged(tb: Path) -> None:
    """The greedy route on the fixed evaluation map reaches TensorBoard as an image, with the
    evaluation scalars at the same steps."""
    from tensorboard.backend.event_processing.event_accumulator import EventAccumulator

    (events,) = tb.rglob("events.out.tfevents.*")
    acc = EventAccumulator(str(events), size_guidance={"images": 0, "scalars": 0})
    acc.Reload()
    assert "eval/policy_path" in acc.Tags()["images"]
    images = acc.Images("eval/policy_path")
    assert len(images) >= 2 and images[0].width > 0 and images[0].encoded_image_string
    steps = [e.step for e in acc.Scalars("eval/success_rate")]
    assert [i.step for i in images] == steps


def test_resume_replays_commands_logged_after_the_checkpoint(tmp_path: Path) -> None:
    """A crash after commands were logged but before the next checkpoint: on resume the log's
    newer records are replayed into the reward net's data, once."""
    from algos.deep.guide import MapCommandLog
    from envs.command_log import CommandRecord, read_command_log
    from envs.user_commands import Discourage, Subgoal

    path = write_config(tmp_path, user={"kind": "random", "probability": 0.2})
    config = load_deep_config(path)
    agent = train(config)
    log = run_dir(config) / "commands.jsonl"
    logged = read_command_log(log)
    assert logged and agent.command_log_records == len(logged)
    saved = load_checkpoint(run_dir(config) / "checkpoint")
    assert saved.commands.n_commands == agent.commands.n_commands
    # commands given after the last checkpoint (then the process died)
    env = make_env(config, [_map(config)])
    model = env.maps[0].model
    start = model.state_names[model.start]
    target = next(n for i, n in enumerate(model.state_names) if i not in (model.start, model.goal))
    route = model.route(model.start, model.state_index(target))
    vetoed = model.action_name(int(np.flatnonzero(model.mask[model.start])[0]))
    late, name = MapCommandLog(log), env.maps[0].gmap.name
    late.append_on_map(CommandRecord(99, 0, start, Subgoal(target), True), name)
    late.append_on_map(CommandRecord(99, 1, start, Discourage(vetoed), True), name)
    late.append_on_map(CommandRecord(99, 2, start, Subgoal(start), False, "here"), name)
    quiet = config.model_copy(update={"user": config.user.model_copy(update={"kind": "none"})})
    resumed = train(quiet, resume=True)
    assert resumed.command_log_records == len(logged) + 3
    assert resumed.commands.n_commands == saved.commands.n_commands + len(route) + 1
    obs, _ = env.reset(options={"map": 0, "start": start})
    first = env.to_slot_action(route[0])
    probe = CommandDataset.from_state_dict(resumed.commands.state_dict())
    rows = len(probe)
    probe.add(obs, first, +1)  # the commanded observation is already there: no new row
    assert len(probe) == rows
    again = train(quiet, resume=True)  # the checkpoint is unchanged: replayed once, not twice
    assert again.commands.n_commands == resumed.commands.n_commands


def _map(config: DeepRunConfig):  # type: ignore[no-untyped-def]
    from ugrl.config import map_from_config

    return map_from_config(config.maps.train[0])


def test_corrupt_checkpoint_fails_clearly(tmp_path: Path) -> None:
    config = load_deep_config(write_config(tmp_path))
    train(config)
    from ugrl.deep.checkpoint import latest_checkpoint

    current = latest_checkpoint(run_dir(config) / "checkpoint")
    assert current is not None
    model = current / "tensors.pt"
    data = bytearray(model.read_bytes())
    data[len(data) // 2] ^= 0xFF
    model.write_bytes(bytes(data))
    with pytest.raises(CheckpointError, match=r"tensors\.pt is corrupt"):
        load_checkpoint(run_dir(config) / "checkpoint")
    path = write_config(tmp_path)
    config_path_run = run_dir(config, path) / "checkpoint"
    assert main(["train", str(path)]) == 0
    current = latest_checkpoint(config_path_run)
    assert current is not None
    (current / "tensors.pt").write_bytes(b"torn")
    assert main(["train", str(path), "--resume"]) == 2
    (current / "manifest.json").write_text("{", encoding="utf-8")
    with pytest.raises(CheckpointError, match="manifest"):
        load_checkpoint(current)


def test_evaluate_deep_cli_smoke(tmp_path: Path) -> None:
    maps = {**TINY["maps"], "held_out_generated": {"count": 2, "size_range": [20, 24]}}  # type: ignore[dict-item]
    path = write_config(
        tmp_path,
        maps=maps,
        user={"kind": "random", "probability": 0.1},
        evaluate={"eval_every": 150, "seeds": [0, 1], "command_fit_steps": 20},
    )
    out = tmp_path / "eval"
    assert main(["evaluate-deep", str(path), "--out", str(out)]) == 0
    report = (out / "report.md").read_text(encoding="utf-8")
    for text in (
        "| deep |",
        "| tabular |",
        "## 3 held-out maps",
        "| deep (zero-shot) |",
        "## One command, another map",
        "guarantee",
        "clamp rate",
        "| 1 | held_out | tabular |",
    ):
        assert text in report, text
    assert (out / "learning_curves.png").stat().st_size > 0
    metrics = json.loads((out / "metrics.json").read_text(encoding="utf-8"))
    assert len(metrics["held_out_maps"]) == 3 and len(metrics["runs"]) == 2
    seen = metrics["runs"][0]["seen"]
    assert 0 <= seen["deep"]["clamp_rate"] <= 1 and 0 <= seen["tabular"]["clamp_rate"] <= 1
    assert metrics["guarantee"] == pytest.approx(1 - 0.5 / 0.6)


def test_generated_held_out_maps_are_validated(tmp_path: Path) -> None:
    maps = {**TINY["maps"], "held_out_generated": {"count": 3, "size_range": [30, 24]}}  # type: ignore[dict-item]
    with pytest.raises(ConfigError, match="size_range"):
        load_deep_config(write_config(tmp_path, maps=maps))
    maps["held_out_generated"] = {"count": 3, "size_range": [24, 32], "first_seed": 5}
    config = load_deep_config(write_config(tmp_path, maps=maps))
    held = held_out_maps(config)
    assert [m.shape for m in held[1:]] == [(24, 24), (28, 28), (32, 32)]
    assert held[1].name == "gen-24x24-s5"


def test_generated_training_maps_and_disjoint_held_out(tmp_path: Path) -> None:
    maps = {
        "train": [],
        "train_generated": {"count": 3, "size_range": [24, 28], "first_seed": 1000},
        "held_out_generated": {"count": 2, "size_range": [24, 28], "first_seed": 100},
    }
    config = load_deep_config(write_config(tmp_path, maps=maps))
    assert [m.name for m in train_maps_of(config)] == [
        "gen-24x24-s1000",
        "gen-26x26-s1001",
        "gen-28x28-s1002",
    ]
    assert len(held_out_maps(config)) == 2
    maps["held_out_generated"] = {"count": 1, "size_range": [24, 24], "first_seed": 1000}
    with pytest.raises(ValueError, match="also a training map"):
        held_out_maps(load_deep_config(write_config(tmp_path, maps=maps)))
    with pytest.raises(ConfigError, match="train_generated"):
        load_deep_config(write_config(tmp_path, maps={"train": []}))
