"""Fuzzing every reader of outside input: the config loaders, the map loader, the command-log
reader and the websocket handler. Random bytes, random JSON, and the real files with one
value swapped for one of another type: each must give its clear error (the module's own
exception, with a message), never another exception (a traceback at the CLI).

``UGRL_FUZZ_EXAMPLES`` sets the examples per target (default 60); ``pytest
--hypothesis-show-statistics`` prints how many ran.
"""

from __future__ import annotations

import copy
import json
import os
from pathlib import Path
from typing import Any

import pytest
import yaml
from hypothesis import HealthCheck, given, settings
from hypothesis import strategies as st

from envs.command_log import CommandLog, CommandRecord, read_command_log
from envs.maps import MapError, parse_map
from envs.user_commands import CommandError, Subgoal
from ugrl.config import ConfigError
from ugrl.config_checks import load_config
from ugrl.deep.run_config import load_deep_config
from ugrl.live.server import answer, handle_message
from ugrl.live.session import LiveSession

ROOT = Path(__file__).resolve().parent.parent
EXAMPLES = int(os.environ.get("UGRL_FUZZ_EXAMPLES", "60"))
FUZZ = settings(
    max_examples=EXAMPLES,
    deadline=None,
    suppress_health_check=[HealthCheck.function_scoped_fixture, HealthCheck.too_slow],
)

json_values = st.recursive(
    st.none()
    | st.booleans()
    | st.integers(-(2**70), 2**70)
    | st.floats(allow_nan=False, allow_infinity=False)
    | st.text(max_size=12),
    lambda inner: (
        st.lists(inner, max_size=4) | st.dictionaries(st.text(max_size=8), inner, max_size=4)
    ),
    max_leaves=12,
)


def _leaves(data: Any, path: tuple[Any, ...] = ()) -> list[tuple[Any, ...]]:
    if isinstance(data, dict):
        return [p for k, v in data.items() for p in _leaves(v, (*path, k))] or [path]
    if isinstance(data, list):
        return [p for i, v in enumerate(data) for p in _leaves(v, (*path, i))] or [path]
    return [path]


def _swapped(data: Any, index: int, value: Any) -> Any:
    """``data`` with its ``index``-th leaf (mod the count) replaced by ``value``."""
    leaves = _leaves(data)
    path = leaves[index % len(leaves)]
    out = copy.deepcopy(data)
    if not path:
        return value
    node = out
    for key in path[:-1]:
        node = node[key]
    node[path[-1]] = value
    return out


def _load(path: Path, loader: Any, error: type[Exception]) -> None:
    try:
        loader(path)
    except error as err:
        assert str(err), "an error must say what is wrong"


# ------------------------------------------------------------------ configs

PAPER = yaml.safe_load((ROOT / "configs" / "paper.yaml").read_text(encoding="utf-8"))
DEEP = yaml.safe_load((ROOT / "configs" / "deep_nav.yaml").read_text(encoding="utf-8"))


@FUZZ
@given(raw=st.binary(max_size=300))
def test_config_loader_random_bytes(tmp_path: Path, raw: bytes) -> None:
    path = tmp_path / "fuzz.yaml"
    path.write_bytes(raw)
    _load(path, load_config, ConfigError)


@FUZZ
@given(index=st.integers(0, 10_000), value=json_values, deep=st.booleans())
def test_config_loader_type_swaps(tmp_path: Path, index: int, value: Any, deep: bool) -> None:
    path = tmp_path / "fuzz.yaml"
    path.write_text(yaml.safe_dump(_swapped(DEEP if deep else PAPER, index, value)))
    _load(path, load_deep_config if deep else load_config, ConfigError)


# ------------------------------------------------------------------ maps

MAP_TEXT = (ROOT / "envs" / "maps" / "default.txt").read_text(encoding="utf-8")


@FUZZ
@given(text=st.text(max_size=300))
def test_map_loader_random_text(text: str) -> None:
    _load(Path("fuzz.txt"), lambda _p: parse_map(text, "fuzz.txt"), MapError)


@FUZZ
@given(line=st.integers(0, 400), replacement=st.text(max_size=40))
def test_map_loader_line_swaps(line: int, replacement: str) -> None:
    lines = MAP_TEXT.splitlines()
    lines[line % len(lines)] = replacement
    _load(Path("fuzz.txt"), lambda _p: parse_map("\n".join(lines), "fuzz.txt"), MapError)


# ------------------------------------------------------------------ command log


def _good_log(path: Path) -> list[str]:
    log = CommandLog(path)
    for step in range(3):
        log.append(CommandRecord(0, step, "start", Subgoal("via-001"), step != 1, "x" * step))
    return path.read_text(encoding="utf-8").splitlines()


@FUZZ
@given(raw=st.binary(max_size=400))
def test_log_reader_random_bytes(tmp_path: Path, raw: bytes) -> None:
    path = tmp_path / "fuzz.jsonl"
    path.write_bytes(raw)
    _load(path, read_command_log, CommandError)


@FUZZ
@given(index=st.integers(0, 1000), value=json_values, line=st.integers(0, 2))
def test_log_reader_type_swaps(tmp_path: Path, index: int, value: Any, line: int) -> None:
    path = tmp_path / "fuzz.jsonl"
    path.unlink(missing_ok=True)
    lines = _good_log(path)
    lines[line] = json.dumps(_swapped(json.loads(lines[line]), index, value))
    path.write_text("\n".join(lines) + "\n", encoding="utf-8")
    _load(path, read_command_log, CommandError)


# ------------------------------------------------------------------ websocket handler


@pytest.fixture(scope="module")
def session(tmp_path_factory: pytest.TempPathFactory) -> LiveSession:
    config = load_config(ROOT / "configs" / "paper.yaml")
    return LiveSession(config, tmp_path_factory.mktemp("fuzz-live"), pace=0)


def _answered(session: LiveSession, message: dict[str, Any]) -> None:
    session.control.commands.clear()  # the queue bound is tested elsewhere
    reply = answer(session, message)
    assert reply is None or (reply["type"] == "error" and reply["message"])
    if "text" in message:
        try:
            handle_message(session, message["text"])
        except CommandError as err:
            assert str(err)


@FUZZ
@given(text=st.text(max_size=200) | st.binary(max_size=50).map(lambda b: b.decode("latin-1")))
def test_websocket_random_text(session: LiveSession, text: str) -> None:
    _answered(session, {"type": "websocket.receive", "text": text})


@FUZZ
@given(raw=st.binary(max_size=100))
def test_websocket_binary_frames(session: LiveSession, raw: bytes) -> None:
    reply = answer(session, {"type": "websocket.receive", "bytes": raw})
    assert reply is not None and reply["type"] == "error"


MESSAGES = [
    {"type": "command", "command": {"kind": "subgoal", "target": "via-003"}},
    {
        "type": "command",
        "command": {"kind": "joystick", "d_row": 0.5, "d_col": -1},
        "decision": [0, 1],
    },
    {"type": "command", "command": {"kind": "discourage", "option": "line->via-001"}},
    {"type": "pause"},
]


@FUZZ
@given(which=st.integers(0, len(MESSAGES) - 1), index=st.integers(0, 100), value=json_values)
def test_websocket_type_swaps(session: LiveSession, which: int, index: int, value: Any) -> None:
    text = json.dumps(_swapped(MESSAGES[which], index, value))
    _answered(session, {"type": "websocket.receive", "text": text})
    session.set_paused(False)
