"""Bad input gets a clear error, never a traceback: the command log's schema and chain, the
tampered replay, the live server's messages and queue, the CLI's numeric options, --out."""

from __future__ import annotations

import json
import signal
import subprocess
import sys
import time
from collections.abc import Callable
from pathlib import Path

import pytest
import yaml
from starlette.testclient import TestClient

from envs.command_log import (
    GENESIS,
    CommandLog,
    CommandLogError,
    CommandRecord,
    drop_torn_line,
    line_digest,
    read_command_log,
)
from envs.user_commands import Subgoal
from tests.conftest import config_path
from ugrl.cli import main
from ugrl.config import RunConfig
from ugrl.live.replay import ReplayError, replay_session
from ugrl.live.server import create_app
from ugrl.live.session import LOG_NAME, MAX_QUEUED, LiveSession

# ------------------------------------------------------------------ the command log


def _log(tmp_path: Path, n: int = 4) -> Path:
    path = tmp_path / "commands.jsonl"
    log = CommandLog(path)
    for i in range(n):
        log.append(CommandRecord(0, i, "start", Subgoal(f"via-00{i}"), i % 2 == 0, ""))
    return path


def _lines(path: Path) -> list[str]:
    return path.read_text(encoding="utf-8").splitlines()


def _write(path: Path, lines: list[str]) -> None:
    path.write_text("".join(line + "\n" for line in lines), encoding="utf-8")


def test_records_are_chained_and_read_back(tmp_path: Path) -> None:
    path = _log(tmp_path)
    lines = _lines(path)
    assert json.loads(lines[0])["prev"] == GENESIS
    assert json.loads(lines[2])["prev"] == line_digest(lines[1])
    assert [r.step for r in read_command_log(path)] == [0, 1, 2, 3]
    CommandLog(path).append(CommandRecord(1, 0, "start", Subgoal("via-009"), True))  # continues
    assert len(read_command_log(path)) == 5


@pytest.mark.parametrize(
    ("tamper", "line"),
    [
        (lambda ls: ls[:1] + ls[2:], 2),  # deleted
        (lambda ls: ls[:2] + ls[1:], 3),  # duplicated
        (lambda ls: [ls[0], ls[2], ls[1], ls[3]], 2),  # reordered
        (lambda ls: [ls[0], ls[1].replace("via-001", "via-999"), *ls[2:]], 3),  # edited
        (lambda ls: ls[1:], 1),  # first record deleted
    ],
)
def test_a_tampered_log_is_named_by_file_and_line(
    tmp_path: Path, tamper: Callable[[list[str]], list[str]], line: int
) -> None:
    path = _log(tmp_path)
    _write(path, tamper(_lines(path)))
    with pytest.raises(CommandLogError, match=rf"commands\.jsonl:{line}: .*chain is broken"):
        read_command_log(path)


@pytest.mark.parametrize(
    ("key", "value"),
    [
        ("accepted", "false"),
        ("episode", "1"),
        ("episode", 1.9),
        ("episode", True),
        ("step", -1),
        ("state", ["start"]),
        ("command", {"kind": ["subgoal"]}),
        ("command", {"kind": "joystick", "d_row": [[1]], "d_col": 0}),
        ("reason", None),
        ("extra", 1),
    ],
)
def test_exact_types(tmp_path: Path, key: str, value: object) -> None:
    path = _log(tmp_path, 1)
    data = json.loads(_lines(path)[0])
    data[key] = value
    _write(path, [json.dumps(data)])
    with pytest.raises(CommandLogError, match=r"commands\.jsonl:1: malformed"):
        read_command_log(path)


def test_huge_numbers_and_missing_keys_are_named(tmp_path: Path) -> None:
    path = _log(tmp_path, 1)
    line = _lines(path)[0]
    _write(path, [line.replace('"step": 0', '"step": 1e400')])
    with pytest.raises(CommandLogError, match="out of range"):
        read_command_log(path)
    data = json.loads(line)
    del data["state"]
    _write(path, [json.dumps(data)])
    with pytest.raises(CommandLogError, match=r"commands\.jsonl:1: .*missing key\(s\) \['state'\]"):
        read_command_log(path)


def test_a_torn_last_line_is_named_and_dropped_exactly(tmp_path: Path) -> None:
    path = _log(tmp_path, 3)
    whole = path.read_bytes()
    path.write_bytes(whole + b'{"episode": 0, "st')
    with pytest.raises(CommandLogError, match=r"commands\.jsonl:4: torn last line") as err:
        read_command_log(path)
    assert err.value.torn
    assert drop_torn_line(path) == 4
    assert path.read_bytes() == whole
    with pytest.raises(CommandLogError, match="no torn last line"):
        drop_torn_line(path)


# ------------------------------------------------------------------ replay


def _session_with_commands(config: RunConfig, out: Path) -> Path:
    session = LiveSession(config, out, pace=0)
    session.submit(Subgoal("via-007"))
    session.run_one()
    session.submit(Subgoal("via-no-such"))
    session.run_one()
    session.submit(Subgoal("via-003"))
    session.run_one()
    return out / LOG_NAME


def test_replay_names_tampering(small_config: RunConfig, tmp_path: Path) -> None:
    log = _session_with_commands(small_config, tmp_path)
    assert replay_session(log).ok
    original = _lines(log)
    assert len(original) == 3

    def rechain(lines: list[str]) -> None:  # a careful forger recomputes the chain
        prev, out = GENESIS, []
        for line in lines:
            data = json.loads(line)
            data["prev"] = prev
            text = json.dumps(data, sort_keys=True)
            out.append(text)
            prev = line_digest(text)
        _write(log, out)

    def edited(index: int, **changes: object) -> list[str]:
        lines = list(original)
        lines[index] = json.dumps({**json.loads(lines[index]), **changes})
        return lines

    cases = {
        "deleted": [original[1], original[2]],
        "duplicated": [original[0], original[0], original[1], original[2]],
        "unknown via point": edited(0, command={"kind": "subgoal", "target": "via-999"}),
        "unreached step": edited(2, step=99),
        "flipped verdict": edited(1, accepted=True, reason=""),
        "later episode": edited(2, episode=7),
    }
    for name, lines in cases.items():
        _write(log, lines)
        with pytest.raises((ReplayError, CommandLogError), match=r"commands\.jsonl"):
            replay_session(log)  # the chain alone
        assert main(["replay", str(log)]) == 2, name
        rechain(lines)  # then the content checks or the digests find it
        assert main(["replay", str(log)]) in (1, 2), name


# ------------------------------------------------------------------ live server


def test_every_message_gets_an_answer(small_config: RunConfig, tmp_path: Path) -> None:
    session = LiveSession(small_config, tmp_path, pace=0)
    app = create_app(session, None, {"testserver"})
    bad = [
        '{"type": "command", "command": {"kind": ["subgoal"]}}',
        '{"type": "command", "command": {"kind": "joystick", "d_row": 1e400, "d_col": 0}}',
        '{"type": "command", "command": {"kind": "joystick", "d_row": [[[1]]], "d_col": 0}}',
        '{"type": "command", "command": {"kind": "joystick", "d_row": NaN, "d_col": 0}}',
        '{"type": [1, 2]}',
        "[" * 3000 + "]" * 3000,
        '{"type": "command", "command": ' + "[" * 1500 + "]" * 1500 + "}",
    ]
    with TestClient(app) as client, client.websocket_connect("/ws") as ws:
        ws.receive_json(), ws.receive_json()
        for text in bad:
            ws.send_text(text)
            reply = ws.receive_json()
            assert reply["type"] == "error" and reply["message"], text
        ws.send_bytes(b"\x00\x01")
        assert ws.receive_json()["type"] == "error"
        command = '{"type": "command", "command": {"kind": "subgoal", "target": "via-007"}}'
        for i in range(MAX_QUEUED):
            ws.send_text(command)
            assert ws.receive_json() == {"type": "queue", "queued": i + 1}
        ws.send_text(command)
        full = ws.receive_json()
        assert full["type"] == "error" and "queue is full" in full["message"]
        ws.send_text('{"type": "pause"}')
        assert ws.receive_json()["paused"] is True  # still connected


# ------------------------------------------------------------------ CLI


@pytest.mark.parametrize(
    "argv",
    [
        ["live", config_path("paper.yaml"), "--port", "70000"],
        ["live", config_path("paper.yaml"), "--port", "http"],
        ["live", config_path("paper.yaml"), "--pace", "inf"],
        ["live", config_path("paper.yaml"), "--pace", "nan"],
        ["live", config_path("paper.yaml"), "--pace", "-1"],
        ["reproduce", "subgoal", "--out", "x", "--seeds", "-5"],
        ["evaluate", "--out", "x", "--workers", "0"],
    ],
)
def test_numeric_options_are_validated(argv: list[str], capsys: pytest.CaptureFixture[str]) -> None:
    with pytest.raises(SystemExit) as exit_:
        main(argv)
    assert exit_.value.code == 2
    err = capsys.readouterr().err
    assert "error: argument" in err and "Traceback" not in err


def test_a_non_empty_out_is_refused_without_force(
    tmp_path: Path, capsys: pytest.CaptureFixture[str]
) -> None:
    (tmp_path / "keep.txt").write_text("mine", encoding="utf-8")
    assert main(["benchmark", "--fast", "--skip", "harmonic,deep", "--out", str(tmp_path)]) == 2
    assert "not empty; pass --force" in capsys.readouterr().err
    assert (tmp_path / "keep.txt").read_text(encoding="utf-8") == "mine"


def test_ctrl_c_stops_the_live_server_cleanly(tmp_path: Path) -> None:
    """SIGINT: exit 0, the replay hint printed, no traceback."""
    code = (
        "import os, signal, threading, sys\n"
        "from ugrl.cli import main\n"
        "threading.Timer(8.0, lambda: os.kill(os.getpid(), signal.SIGINT)).start()\n"
        f"sys.exit(main(['live', {config_path('paper.yaml')!r}, '--port', '0',"
        f" '--out', '{tmp_path}']))\n"
    )
    done = subprocess.run(
        [sys.executable, "-c", code], capture_output=True, text=True, timeout=120, check=False
    )
    assert done.returncode == 0, done.stderr
    assert "Traceback" not in done.stderr and "replay with" in done.stdout


def _loading_numpy(pid: int) -> bool:
    """Whether process ``pid`` has mapped numpy's core library: ugrl's own imports have begun
    (before that, the interpreter imports ``site``, where Ctrl-C is Python's business)."""
    try:
        return "_multiarray_umath" in Path(f"/proc/{pid}/maps").read_text(encoding="utf-8")
    except OSError:
        return False


def interrupted(argv: list[str], delay: float) -> tuple[int, str]:
    """Exit status and output of ``python -m ugrl.cli ARGV`` sent SIGINT ``delay`` s after
    its imports began."""
    proc = subprocess.Popen(
        [sys.executable, "-m", "ugrl.cli", *argv],
        stdout=subprocess.PIPE,
        stderr=subprocess.STDOUT,
        text=True,
    )
    while proc.poll() is None and not _loading_numpy(proc.pid):
        time.sleep(0.002)
    time.sleep(delay)
    proc.send_signal(signal.SIGINT)
    out, _ = proc.communicate(timeout=120)
    return proc.returncode, out


@pytest.mark.parametrize("delay", [0.0, 1.0])
@pytest.mark.parametrize("command", ["train", "reproduce"])
def test_ctrl_c_during_start_up_exits_130_without_a_traceback(
    tmp_path: Path, command: str, delay: float
) -> None:
    """The first seconds of a command are spent importing numpy, scipy and torch: Ctrl-C
    there is exit 130 with one line, as it is later."""
    config = yaml.safe_load(Path("configs/deep_nav.yaml").read_text(encoding="utf-8"))
    config["train"]["out"] = str(tmp_path / "runs")  # a run that gets going writes only here
    (tmp_path / "deep.yaml").write_text(yaml.safe_dump(config), encoding="utf-8")
    argv = (
        ["train", str(tmp_path / "deep.yaml")]
        if command == "train"
        else ["reproduce", "loop", "--out", str(tmp_path / "out")]
    )
    rc, out = interrupted(argv, delay)
    assert (rc, out.strip().splitlines()[-1:]) == (130, ["ugrl: interrupted"]), out
    assert "Traceback" not in out


def test_json_is_written_strict_nan_as_null_and_infinity_refused(tmp_path: Path) -> None:
    """metrics.json and the like: NaN or Infinity would make a file no strict reader takes."""
    from ugrl.experiments.common import write_json

    path = tmp_path / "metrics.json"
    with pytest.raises(ValueError, match=r"metrics\.json: per_map\.1\.success is inf, not a"):
        write_json(path, {"per_map": [{"success": 1.0}, {"success": float("inf")}]})
    assert not path.exists()
    write_json(path, {"per_map": [{"success": 1.0}, {"ratio": float("nan")}], "n": (1, 2)})
    text = path.read_text(encoding="utf-8")
    assert json.loads(text, parse_constant=lambda c: pytest.fail(f"{c} in {text}")) == {
        "per_map": [{"success": 1.0}, {"ratio": None}],
        "n": [1, 2],
    }


def test_importing_the_cli_leaves_the_callers_ctrl_c_alone() -> None:
    """The start-up handler covers ugrl's own imports only: a notebook or a test that
    imports ``ugrl.cli`` keeps its SIGINT handler, and ``main`` gives it back too."""
    code = (
        "import signal\n"
        "mine = lambda signum, frame: None\n"
        "signal.signal(signal.SIGINT, mine)\n"
        "from ugrl.cli import main\n"
        "assert signal.getsignal(signal.SIGINT) is mine\n"
        "main(['guarantee'])\n"
        "assert signal.getsignal(signal.SIGINT) is mine\n"
    )
    done = subprocess.run(
        [sys.executable, "-c", code], capture_output=True, text=True, timeout=120, check=False
    )
    assert done.returncode == 0, done.stderr
