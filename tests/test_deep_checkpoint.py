"""Deep-run checkpoints and run folders: a kill at every write step, no unpickling on load,
declared agent state, the run lock, config checks on resume."""

from __future__ import annotations

import json
import os
from collections.abc import Iterator
from pathlib import Path
from typing import Any

import numpy as np
import pytest
import torch as th
import yaml

from ugrl.cli import main
from ugrl.config import ConfigError
from ugrl.deep import checkpoint as ckpt
from ugrl.deep import load_deep_config, make_agent, make_vec_env, run_dir, train, train_maps_of
from ugrl.deep.checkpoint import CheckpointError, latest_checkpoint, load_checkpoint
from ugrl.deep.training import RunLockedError, run_lock

KILL: dict[str, Any] = yaml.safe_load(
    (Path(__file__).parent / "data" / "tiny_deep_run.yaml").read_text(encoding="utf-8")
)
"""The smallest deep run that trains, checkpoints and resumes in seconds."""


def write_kill_config(tmp_path: Path, name: str = "kill", **overrides: object) -> Path:
    data = {**KILL, **overrides}
    data["train"] = {**KILL["train"], "out": str(tmp_path / "runs")}
    path = tmp_path / f"{name}.yaml"
    path.write_text(yaml.safe_dump(data), encoding="utf-8")
    return path


class Crash(BaseException):
    """Stands for a kill: not an ``Exception``, so no handler of the code under test sees it."""


@pytest.fixture
def crash_at() -> Iterator[list[tuple[str, int]]]:
    """Arm the fault hook: ``crash_at.append((step, n))`` crashes at the ``n``-th time
    :func:`save_checkpoint` reaches ``step``."""
    armed: list[tuple[str, int]] = []
    seen: dict[str, int] = {}

    def hook(step: str) -> None:
        seen[step] = seen.get(step, 0) + 1
        if armed and armed[0] == (step, seen[step]):
            armed.clear()
            raise Crash(step)

    ckpt.fault_hook = hook
    yield armed
    ckpt.fault_hook = None


def test_agent_state_is_declared(tmp_path: Path) -> None:
    """Every attribute of the agent is saved or rebuilt from the config, by declaration: a new
    attribute of SMDPDQN must be added to one of the lists in ugrl/deep/checkpoint.py."""
    config = load_deep_config(write_kill_config(tmp_path))
    agent = make_agent(config, make_vec_env(config, train_maps_of(config)))
    declared = set(ckpt.COUNTERS) | set(ckpt.PINS) | set(ckpt.SAVED) | set(ckpt.REBUILT)
    assert not set(ckpt.COUNTERS) & set(ckpt.SAVED)
    assert sorted(set(vars(agent)) - declared) == []
    assert set(agent.get_parameters()) <= {"policy", "policy.optimizer", *ckpt.SAVED}


FAST_STEPS = ("write replay_buffer.npz", "rename")


@pytest.mark.parametrize(
    "step",
    [s if s in FAST_STEPS else pytest.param(s, marks=pytest.mark.slow) for s in ckpt.WRITE_STEPS],
)
def test_kill_at_every_write_step_resumes(
    tmp_path: Path, step: str, crash_at: list[tuple[str, int]]
) -> None:
    """A crash at each write step of the second checkpoint leaves a run that ``--resume``
    continues to the end, with the commands of the log in the reward net's data."""
    path = write_kill_config(tmp_path)
    config = load_deep_config(path)
    crash_at.append((step, 2))
    with pytest.raises(Crash):
        train(config, source=path)
    folder = run_dir(config, path)
    current = latest_checkpoint(folder / "checkpoint")
    assert current is not None and current.name.endswith(("-step-16", "-step-32"))
    resumed = train(config, resume=True, source=path)
    assert resumed.num_timesteps == 48
    final = load_checkpoint(folder / "checkpoint")
    assert final.num_timesteps == 48
    assert final.command_log_records == resumed.command_log_records
    assert final.commands.n_commands == resumed.commands.n_commands
    assert [p.name for p in (folder / "checkpoint").iterdir()] == [f"ckpt-{_seq(folder)}-step-48"]


def _seq(folder: Path) -> int:
    current = latest_checkpoint(folder / "checkpoint")
    assert current is not None
    return int(current.name.split("-")[1])


def test_kill_before_the_first_checkpoint_starts_over(
    tmp_path: Path, crash_at: list[tuple[str, int]]
) -> None:
    path = write_kill_config(tmp_path)
    config = load_deep_config(path)
    crash_at.append(("write tensors.pt", 1))
    with pytest.raises(Crash):
        train(config, source=path)
    assert latest_checkpoint(run_dir(config, path) / "checkpoint") is None
    assert train(config, resume=True, source=path).num_timesteps == 48  # not a dead end
    assert (run_dir(config, path) / "commands.jsonl.stale").exists()


def _trained(tmp_path: Path) -> tuple[Path, Path]:
    path = write_kill_config(tmp_path)
    config = load_deep_config(path)
    train(config, source=path)
    current = latest_checkpoint(run_dir(config, path) / "checkpoint")
    assert current is not None
    return path, current


def _rehash(folder: Path, name: str) -> None:
    manifest = json.loads((folder / "manifest.json").read_text(encoding="utf-8"))
    manifest["files"][name] = {
        "sha256": ckpt._sha256(folder / name),
        "bytes": (folder / name).stat().st_size,
    }
    (folder / "manifest.json").write_text(json.dumps(manifest), encoding="utf-8")


class _Payload:
    def __init__(self, marker: Path) -> None:
        self.marker = marker

    def __reduce__(self) -> tuple[object, tuple[str]]:
        return (os.system, (f"touch {self.marker}",))


def test_loading_runs_no_code_from_the_files(tmp_path: Path) -> None:
    """Files crafted to run code, with their hashes recomputed, are refused; nothing runs."""
    _path, current = _trained(tmp_path)
    marker = tmp_path / "pwned"
    params = th.load(current / "tensors.pt", weights_only=True)
    params["payload"] = _Payload(marker)
    th.save(params, current / "tensors.pt")
    _rehash(current, "tensors.pt")
    with pytest.raises(CheckpointError, match=r"tensors\.pt: refused"):
        load_checkpoint(current)
    assert not marker.exists()


def test_object_arrays_and_foreign_files_are_refused(tmp_path: Path) -> None:
    _path, current = _trained(tmp_path)
    with np.load(current / "commands.npz") as data:
        arrays = {k: data[k] for k in data.files}
    arrays["counts"] = np.array([{"a": 1}], dtype=object)
    with open(current / "commands.npz", "wb") as handle:
        np.savez(handle, **arrays)
    _rehash(current, "commands.npz")
    with pytest.raises(CheckpointError, match="refused"):
        load_checkpoint(current)
    (current / "replay_buffer.pkl").write_bytes(b"\x80\x04")
    with pytest.raises(CheckpointError, match=r"replay_buffer\.pkl"):
        load_checkpoint(current)


def test_run_folder_is_named_after_the_config_and_locked(tmp_path: Path) -> None:
    path = write_kill_config(tmp_path, name="my_run")
    config = load_deep_config(path)
    folder = run_dir(config, path)
    assert folder == tmp_path / "runs" / "my_run" / "seed0"
    with run_lock(folder):
        with pytest.raises(RunLockedError, match=f"PID {os.getpid()}"):
            train(config, source=path)
        assert main(["train", str(path)]) == 2
    assert not (folder / "config.yaml").exists()  # refused before anything was written


def test_resume_with_another_config_is_refused_before_writing(tmp_path: Path) -> None:
    path, _current = _trained(tmp_path)
    config = load_deep_config(path)
    saved = (run_dir(config, path) / "config.yaml").read_bytes()
    changed = config.model_copy(
        update={"agent": config.agent.model_copy(update={"learning_rate": 0.1})}
    )
    with pytest.raises(ConfigError, match=r"agent\.learning_rate"):
        train(changed, resume=True, source=path)
    assert (run_dir(config, path) / "config.yaml").read_bytes() == saved
    with pytest.raises(CheckpointError, match="already holds a run"):
        train(config, source=path)
    longer = config.model_copy(
        update={"train": config.train.model_copy(update={"total_timesteps": 64})}
    )
    assert train(longer, resume=True, source=path).num_timesteps == 64


def test_torn_log_line_is_named_and_dropped_on_request(tmp_path: Path) -> None:
    path, _current = _trained(tmp_path)
    log = run_dir(load_deep_config(path), path) / "commands.jsonl"
    lines = log.read_text(encoding="utf-8").count("\n")
    with open(log, "a", encoding="utf-8") as handle:
        handle.write('{"episode": 3, "state": "via-0')
    assert main(["train", str(path), "--resume"]) == 2
    assert main(["train", str(path), "--resume", "--drop-torn-line"]) == 0
    text = log.read_text(encoding="utf-8")
    assert text.count("\n") == lines and text.endswith("\n")


def test_a_resumed_run_keeps_every_transition(
    tmp_path: Path, crash_at: list[tuple[str, int]]
) -> None:
    """A crash after a mid-run checkpoint, then --resume: the counters, the replay buffer, the
    learned weights and the command log equal an uninterrupted run's, seed for seed."""
    path = write_kill_config(tmp_path, name="cut")
    config = load_deep_config(path)
    crash_at.append(("retire previous", 1))  # just after the checkpoint at step 16
    with pytest.raises(Crash):
        train(config, source=path)
    whole = write_kill_config(tmp_path, name="whole")
    uninterrupted = train(load_deep_config(whole), source=whole)
    saved = load_checkpoint(run_dir(config, path) / "checkpoint")
    assert saved.num_timesteps == saved._n_calls == saved.replay_buffer.pos == 16
    resumed = train(config, resume=True, source=path)
    for agent in (resumed, load_checkpoint(run_dir(config, path) / "checkpoint")):
        assert (agent.num_timesteps, agent._n_calls, agent.replay_buffer.pos) == (48, 48, 48)
        assert agent._n_updates == uninterrupted._n_updates
    assert_same_run(resumed, uninterrupted)
    logs = [_log_of(p).read_text(encoding="utf-8") for p in (path, whole)]
    assert logs[0] == logs[1] and logs[0]


def assert_same_run(a: Any, b: Any) -> None:
    """Two agents trained alike: equal counters, replay buffers, weights and reward data."""
    assert [getattr(a, c) for c in ckpt.COUNTERS] == [getattr(b, c) for c in ckpt.COUNTERS]
    assert a.replay_buffer.pos == b.replay_buffer.pos
    for key, array in ckpt._buffer_arrays(a).items():
        assert np.array_equal(array, ckpt._buffer_arrays(b)[key]), key
    pa, pb = a.get_parameters(), b.get_parameters()
    for part in ("policy", "reward_net"):
        for name, tensor in pa[part].items():
            assert th.equal(tensor, pb[part][name]), f"{part}.{name}"
    assert a.commands.n_commands == b.commands.n_commands


@pytest.fixture
def trained(tmp_path: Path) -> tuple[Path, Path]:
    return _trained(tmp_path)


def test_a_checkpoint_file_linked_to_a_device_is_refused_at_once(
    trained: tuple[Path, Path],
) -> None:
    _path, current = trained
    (current / "tensors.pt").unlink()
    (current / "tensors.pt").symlink_to("/dev/zero")
    with pytest.raises(CheckpointError, match="not a regular file"):
        load_checkpoint(current)


def _edit_state(folder: Path, edit: Any) -> None:
    state = json.loads((folder / "state.json").read_text(encoding="utf-8"))
    edit(state)
    (folder / "state.json").write_text(json.dumps(state), encoding="utf-8")
    _rehash(folder, "state.json")


@pytest.mark.parametrize(
    ("counter", "value", "message"),
    [
        ("num_timesteps", -5, "between 0 and 2"),
        ("num_timesteps", 10**30, "between 0 and 2"),
        ("num_timesteps", 47, "the folder says 48"),
        ("_n_calls", -1, "between 0 and 2"),
        ("exploration_rate", 3.0, r"not in \[0, 1\]"),
    ],
)
def test_counters_a_run_cannot_have_are_refused(
    trained: tuple[Path, Path], counter: str, value: object, message: str
) -> None:
    path, current = trained
    _edit_state(current, lambda state: state["counters"].update({counter: value}))
    with pytest.raises(CheckpointError, match=message):
        load_checkpoint(current)
    assert main(["train", str(path), "--resume"]) == 2


def test_non_finite_weights_and_raw_pickles_are_refused_without_a_warning(
    trained: tuple[Path, Path], recwarn: pytest.WarningsRecorder
) -> None:
    _path, current = trained
    params = th.load(current / "tensors.pt", weights_only=True)
    first = next(iter(params["policy"]))
    params["policy"][first] = th.full_like(params["policy"][first], float("nan"))
    th.save(params, current / "tensors.pt")
    _rehash(current, "tensors.pt")
    with pytest.raises(CheckpointError, match=f"policy.{first} holds NaN"):
        load_checkpoint(current)
    import pickle

    (current / "tensors.pt").write_bytes(pickle.dumps({"policy": {}}))
    _rehash(current, "tensors.pt")
    with pytest.raises(CheckpointError, match=r"not a torch\.save archive"):
        load_checkpoint(current)
    assert not [w for w in recwarn if issubclass(w.category, UserWarning)]


def _log_of(path: Path) -> Path:
    return run_dir(load_deep_config(path), path) / "commands.jsonl"


@pytest.mark.parametrize("change", ["cut", "emptied", "deleted", "edited"])
def test_resume_refuses_a_log_that_does_not_extend_the_checkpoint(
    trained: tuple[Path, Path], change: str, capsys: pytest.CaptureFixture[str]
) -> None:
    path, current = trained
    log = _log_of(path)
    lines = log.read_text(encoding="utf-8").splitlines(keepends=True)
    assert load_checkpoint(current).command_log_records == len(lines) > 2
    if change == "cut":
        log.write_text("".join(lines[:-2]), encoding="utf-8")
    elif change == "emptied":
        log.write_text("", encoding="utf-8")
    elif change == "deleted":
        log.unlink()
    else:  # the last record edited, the chain still whole (nothing after it)
        record = json.loads(lines[-1])
        record["reason"] = "edited"
        log.write_text("".join(lines[:-1]) + json.dumps(record) + "\n", encoding="utf-8")
    before = sorted(p.name for p in log.parent.iterdir())
    assert main(["train", str(path), "--resume"]) == 2
    err = capsys.readouterr().err
    assert err.startswith("ugrl: error:") and "restore the log" in err
    assert ("differ from the ones already used" in err) == (change == "edited")
    assert sorted(p.name for p in log.parent.iterdir()) == before


def test_resume_accepts_a_log_that_extends_the_checkpoint(trained: tuple[Path, Path]) -> None:
    """Records appended after the checkpoint (a kill before the next one) are replayed."""
    path, current = trained
    pinned = load_checkpoint(current).command_log_records
    config = load_deep_config(path)
    longer = config.model_copy(
        update={"train": config.train.model_copy(update={"total_timesteps": 64})}
    )
    resumed = train(longer, resume=True, source=path)
    assert resumed.command_log_records == len(_log_of(path).read_text().splitlines()) >= pinned
