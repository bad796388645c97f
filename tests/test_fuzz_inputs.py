"""Fuzz and fault suite of the files a run keeps and the moments it can be stopped: a deep
checkpoint with a value swapped (its manifest re-hashed, as a careful tamperer would) or its
bytes damaged, a command log cut or edited against the record count and digest a
checkpoint or session pinned, Ctrl-C at a random moment from the start of ugrl's imports
on, and a run crashed after a random checkpoint then resumed, against the uninterrupted run.

Each example must give the reader's own clear error or a true answer. ``UGRL_FUZZ_EXAMPLES``
(default 60, ``make fuzz``: 600) scales the examples; the targets that start processes or
train run a twentieth of them (at least 2).
"""

from __future__ import annotations

import json
import shutil
from pathlib import Path
from typing import Any

import pytest
import yaml
from hypothesis import given
from hypothesis import strategies as st

from envs.command_log import (
    CommandError,
    CommandLog,
    CommandRecord,
    line_digest,
    read_command_log,
    read_log_extending,
)
from envs.user_commands import Subgoal
from tests.test_deep_checkpoint import KILL, Crash, _rehash, assert_same_run
from tests.test_fuzz import EXAMPLES, FUZZ, _leaves, _swapped, json_values
from tests.test_robustness import interrupted
from ugrl.deep import checkpoint as ckpt
from ugrl.deep import load_deep_config, run_dir, train
from ugrl.deep.checkpoint import CheckpointError, latest_checkpoint, load_checkpoint

SLOW_FUZZ = FUZZ.__class__(parent=FUZZ, max_examples=max(2, EXAMPLES // 20))
"""Settings of the targets whose examples take seconds (a process, a training run)."""


def _config(folder: Path, **train_section: Any) -> Path:
    """The tiny deep run of ``tests/test_deep_checkpoint.py``, its runs under ``folder``."""
    folder.mkdir(parents=True, exist_ok=True)
    data = {**KILL, "train": {**KILL["train"], **train_section, "out": str(folder / "runs")}}
    path = folder / "run.yaml"
    path.write_text(yaml.safe_dump(data), encoding="utf-8")
    return path


# ------------------------------------------------------------------ checkpoints


@pytest.fixture(scope="module")
def checkpoint(tmp_path_factory: pytest.TempPathFactory) -> Path:
    """One trained run's checkpoint folder, copied by each example before it is damaged."""
    path = _config(tmp_path_factory.mktemp("trained"))
    train(load_deep_config(path), source=path)
    current = latest_checkpoint(run_dir(load_deep_config(path), path) / "checkpoint")
    assert current is not None
    return current


def _copy(checkpoint: Path, tmp_path: Path, n: int) -> Path:
    target = tmp_path / f"{n}" / checkpoint.name
    shutil.copytree(checkpoint, target)
    return target


def _loads_or_refuses(folder: Path) -> None:
    """The checkpoint loads, and then means a run, or it is refused with a message."""
    try:
        agent = load_checkpoint(folder, resume=True)  # the runtime state restored too
    except CheckpointError as err:
        assert str(err).startswith(("checkpoint ", str(folder))), err
        return
    assert agent._n_calls >= 0 and 0 <= agent.num_timesteps <= 2**53
    assert 0 <= agent.replay_buffer.pos < agent.replay_buffer.buffer_size


STATE_SECTIONS = ("counters", "pins", "replay_buffer", "commands", "format", "runtime")
"""The parts of ``state.json`` swapped (not the config: a valid but huge config would build
a huge agent, which is the config loader's business and fuzzed there)."""


@SLOW_FUZZ
@given(section=st.sampled_from(STATE_SECTIONS), index=st.integers(0, 50), value=json_values)
def test_a_checkpoint_with_a_state_value_swapped_is_refused_or_sane(
    checkpoint: Path, tmp_path: Path, section: str, index: int, value: Any
) -> None:
    folder = _copy(checkpoint, tmp_path, len(list(tmp_path.iterdir())))
    state = json.loads((folder / "state.json").read_text(encoding="utf-8"))
    state[section] = _swapped(state[section], index, value)
    (folder / "state.json").write_text(json.dumps(state), encoding="utf-8")
    _rehash(folder, "state.json")
    _loads_or_refuses(folder)


@FUZZ
@given(
    name=st.sampled_from(["tensors.pt", "replay_buffer.npz", "commands.npz", "state.json"]),
    cut=st.floats(0, 1),
    junk=st.binary(max_size=64),
    rehash=st.booleans(),
)
def test_a_checkpoint_file_cut_or_padded_is_refused(
    checkpoint: Path, tmp_path: Path, name: str, cut: float, junk: bytes, rehash: bool
) -> None:
    folder = _copy(checkpoint, tmp_path, len(list(tmp_path.iterdir())))
    data = (folder / name).read_bytes()
    damaged = data[: int(len(data) * cut)] + junk
    if damaged == data:
        return
    (folder / name).write_bytes(damaged)
    if rehash:  # re-hashed: a file that still parses (a zip with junk after it) may load
        _rehash(folder, name)
        _loads_or_refuses(folder)
        return
    with pytest.raises(CheckpointError, match="corrupt"):
        load_checkpoint(folder)


# ------------------------------------------------------------------ command logs vs their pin


def _records(n: int) -> list[CommandRecord]:
    return [
        CommandRecord(i // 3, i % 3, "start", Subgoal(f"via-{i:03d}"), i % 2 == 0) for i in range(n)
    ]


@FUZZ
@given(
    n=st.integers(0, 8),
    data=st.data(),
    edit=st.sampled_from(["cut bytes", "delete line", "edit line", "append", "none"]),
)
def test_a_log_extends_its_pin_exactly_when_its_pinned_lines_are_untouched(
    tmp_path: Path, n: int, data: st.DataObject, edit: str
) -> None:
    """The oracle: the pinned lines are there byte for byte and the whole file is a valid
    log. ``read_log_extending`` must accept exactly then, and refuse with a named error
    otherwise."""
    path = tmp_path / f"log-{len(list(tmp_path.iterdir()))}.jsonl"
    path.touch()
    log = CommandLog(path)
    for record in _records(n):
        log.append(record)
    text = original = path.read_text(encoding="utf-8")
    lines = text.splitlines(keepends=True)
    pinned = data.draw(st.integers(0, n), label="pinned")
    head = line_digest(lines[pinned - 1].rstrip("\n")) if pinned else "0" * 64
    if edit == "cut bytes":
        text = text[: data.draw(st.integers(0, len(text)), label="cut")]
    elif edit == "delete line" and lines:
        del lines[data.draw(st.integers(0, len(lines) - 1), label="line")]
        text = "".join(lines)
    elif edit == "edit line" and lines:
        i = data.draw(st.integers(0, len(lines) - 1), label="line")
        record = json.loads(lines[i])
        record["reason"] = data.draw(st.text(max_size=5), label="reason")
        lines[i] = json.dumps(record, sort_keys=True) + "\n"
        text = "".join(lines)
    elif edit == "append":
        for record in _records(2):
            log.append(record)
        text = path.read_text(encoding="utf-8")
    path.write_text(text, encoding="utf-8")
    try:
        read_command_log(path)
        valid = True
    except CommandError:
        valid = False
    kept = text.splitlines(keepends=True)[:pinned] == original.splitlines(keepends=True)[:pinned]
    expected = valid and kept
    try:
        records, _ = read_log_extending(path, pinned, head)
    except CommandError as err:
        assert not expected and str(err).startswith(str(path)), err
        return
    assert expected and len(records) >= pinned


# ------------------------------------------------------------------ a signal at any moment


@SLOW_FUZZ
@given(delay=st.floats(0, 2.5), command=st.sampled_from(["train", "reproduce"]))
def test_ctrl_c_at_a_random_moment_exits_130_without_a_traceback(
    tmp_path: Path, delay: float, command: str
) -> None:
    out = tmp_path / f"{len(list(tmp_path.iterdir()))}"
    if command == "train":
        argv = ["train", str(_config(out, total_timesteps=10**6))]
    else:
        argv = ["reproduce", "loop", "--out", str(out / "loop")]
    rc, output = interrupted(argv, delay)
    assert rc == 130 and output.strip().splitlines()[-1] == "ugrl: interrupted", output
    assert "Traceback" not in output


# ------------------------------------------------------------------ resume = uninterrupted


@pytest.fixture(scope="module")
def uninterrupted(tmp_path_factory: pytest.TempPathFactory) -> Any:
    """The uninterrupted run (its checkpoints, however often, do not change it)."""
    path = _config(tmp_path_factory.mktemp("whole"))
    return train(load_deep_config(path), source=path)


@SLOW_FUZZ
@given(every=st.sampled_from([4, 8, 12, 16]), crash=st.integers(1, 5))
def test_a_run_crashed_after_any_checkpoint_resumes_to_the_same_run(
    tmp_path: Path, every: int, crash: int, uninterrupted: Any
) -> None:
    crash = min(crash, 48 // every)  # 48 steps: this many checkpoints, the last at the end
    path = _config(tmp_path / f"{len(list(tmp_path.iterdir()))}", checkpoint_every=every)
    config = load_deep_config(path)
    seen = [0]

    def hook(step: str) -> None:
        seen[0] += step == "retire previous"
        if step == "retire previous" and seen[0] == crash:
            raise Crash(step)

    ckpt.fault_hook = hook
    try:
        with pytest.raises(Crash):
            train(config, source=path)
    finally:
        ckpt.fault_hook = None
    assert_same_run(train(config, resume=True, source=path), uninterrupted)


def test_fuzz_helpers_see_every_leaf() -> None:
    assert len(_leaves({"a": [1, {"b": 2}], "c": 3})) == 3
