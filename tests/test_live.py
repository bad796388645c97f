"""Live guidance without a browser: the session, exact replay, the server's access checks,
and the retrieval session's camera frames."""

from __future__ import annotations

import json
import socket
import threading
import urllib.error
import urllib.request
from pathlib import Path

import numpy as np
import pytest
from starlette.testclient import TestClient
from starlette.websockets import WebSocketDisconnect

from envs.command_log import read_command_log
from envs.user_commands import ActionCommand, CommandError, Discourage, Joystick, Subgoal
from tests.conftest import config_path
from ugrl.cli import build_parser, main
from ugrl.config import ConfigError, MapConfig, RunConfig
from ugrl.config_checks import load_config
from ugrl.live.replay import replay_session
from ugrl.live.retrieval import RetrievalSession
from ugrl.live.server import LiveServer, TokenMiddleware, create_app, make_session
from ugrl.live.session import LOG_NAME, SESSION_NAME, Event, LiveSession


class Scripted:
    """Subscribes to a session and answers chosen decisions with commands: ``plan`` is keyed
    by (episode, how many decisions came before in it); a subgoal's route asks no one."""

    def __init__(self, session: LiveSession) -> None:
        self.session = session
        self.events: list[Event] = []
        self.plan: dict[tuple[int, int], object] = {}
        self.asked: dict[int, int] = {}
        session.subscribers.append(self)

    def __call__(self, event: Event) -> None:
        self.events.append(event)
        if event["type"] == "decision":
            key = (event["episode"], event["step"])
            nth = self.asked.get(key[0], 0)
            self.asked[key[0]] = nth + 1
            command = self.plan.get((key[0], nth))
            if command == "discourage":
                command = Discourage(event["proposed"])
            if command is not None:
                self.session.submit(command, key)  # type: ignore[arg-type]


def _session(config: RunConfig, out: Path) -> tuple[LiveSession, Scripted]:
    session = LiveSession(config, out, pace=0)
    return session, Scripted(session)


def test_commands_reach_the_learner_and_the_log_and_replay_exactly(
    small_config: RunConfig, tmp_path: Path
) -> None:
    session, script = _session(small_config, tmp_path)
    script.plan = {
        (0, 0): "discourage",
        (0, 1): Subgoal("via-007"),
        (0, 2): ActionCommand("line->no-such-point"),
        (1, 0): Joystick(0.0, 1.0),
        (1, 1): Subgoal("via-003"),
    }
    for _ in range(3):
        session.run_one()
    records = read_command_log(tmp_path / LOG_NAME)
    kinds = [(r.episode, r.step, r.command.kind) for r in records]
    assert (0, 0, "discourage") in kinds and (0, 1, "subgoal") in kinds
    assert (1, 0, "joystick") in kinds
    refused = [r for r in records if not r.accepted]
    assert any("no-such-point" in r.reason for r in refused)
    shown = [e for e in script.events if e["type"] == "command" and not e["accepted"]]
    assert shown and all(e["reason"] for e in shown), "refusals reach the page with the reason"
    assert session.setup.bias.bias().any(), "commands reached the learner through the bias"
    decisions = [e for e in script.events if e["type"] == "decision"]
    assert {"q_task", "r_user", "q_comp"} <= set(decisions[0]["options"][0])
    assert any(e["type"] == "step" and len(e["path"]) >= 2 for e in script.events)

    result = replay_session(tmp_path / LOG_NAME)
    assert result.ok and result.episodes == 3 and result.commands == len(records)
    assert main(["replay", str(tmp_path / LOG_NAME)]) == 0

    record = json.loads((tmp_path / SESSION_NAME).read_text())
    record["episodes"][1]["digest"] = "0" * 64
    (tmp_path / SESSION_NAME).write_text(json.dumps(record))
    assert replay_session(tmp_path / LOG_NAME).mismatch == 1
    assert main(["replay", str(tmp_path / LOG_NAME)]) == 1


def test_late_discourage_is_dropped_and_told(small_config: RunConfig, tmp_path: Path) -> None:
    session, script = _session(small_config, tmp_path)
    session.submit(Discourage("line->via-000"), (0, 5))  # meant for a decision not this one
    session.run_one()
    assert any(e["type"] == "dropped" for e in script.events)
    assert not read_command_log(tmp_path / LOG_NAME)


def test_pause_holds_the_robot_at_a_decision(small_config: RunConfig, tmp_path: Path) -> None:
    session, script = _session(small_config, tmp_path)
    ended = threading.Event()
    session.subscribers.append(lambda e: ended.set() if e["type"] == "episode_end" else None)
    session.start()
    try:
        session.set_paused(True)
        session.request_task()
        assert not ended.wait(0.3)
        assert [e["type"] for e in script.events].count("decision") == 1
        assert not any(e["type"] == "step" for e in script.events)
        session.set_paused(False)
        assert ended.wait(10)
    finally:
        session.close()


def test_an_existing_log_is_not_overwritten(small_config: RunConfig, tmp_path: Path) -> None:
    (tmp_path / LOG_NAME).write_text('{"x": 1}\n')
    with pytest.raises(ValueError, match="already holds a session"):
        LiveSession(small_config, tmp_path, pace=0)


def test_at_rest_the_robot_is_shown_at_the_start_with_its_options(
    small_config: RunConfig, tmp_path: Path
) -> None:
    session = LiveSession(small_config, tmp_path, pace=0)
    env, model = session.setup.env, session.setup.model
    start = model.state_index(env.gmap.start)
    env.state = next(s for s in range(model.n_states) if s not in (start, model.goal))
    status = session.status_event()
    assert status["robot"] == env.gmap.start, "not where pre-training left the robot"
    applicable = {model.action_name(int(a)) for a in np.flatnonzero(model.mask[start])}
    assert {row["option"] for row in status["options"]} == applicable
    best = max(status["options"], key=lambda row: row["q_comp"])
    assert status["proposed"] == best["option"]


@pytest.fixture
def app_session(small_config: RunConfig, tmp_path: Path) -> LiveSession:
    return LiveSession(small_config, tmp_path, pace=0)


def test_token_is_required_on_every_request_and_websocket(app_session: LiveSession) -> None:
    app = create_app(app_session, "s3cret", {"testserver"})
    with TestClient(app) as client:
        assert client.get("/").status_code == 403
        assert client.get("/static/app.js").status_code == 403
        assert client.get("/?token=wrong").status_code == 403
        with pytest.raises(WebSocketDisconnect), client.websocket_connect("/ws") as ws:
            ws.receive_json()
        page = client.get("/?token=s3cret")
        assert page.status_code == 200 and "canvas" in page.text
        assert "ugrl_token=s3cret" in page.headers["set-cookie"]
        assert client.get("/static/app.js").status_code == 200  # the cookie now
    with TestClient(app) as fresh:
        bearer = {"Authorization": "Bearer s3cret"}
        assert fresh.get("/api/state", headers=bearer).status_code == 200
        with fresh.websocket_connect("/ws?token=s3cret") as ws:
            assert ws.receive_json()["type"] == "map"
    with pytest.raises(ValueError):
        TokenMiddleware(app, "")


def test_bad_host_and_cross_origin_websocket_are_refused(app_session: LiveSession) -> None:
    app = create_app(app_session, None, {"testserver"})
    with TestClient(app) as client:
        assert client.get("/").status_code == 200
        assert client.get("/", headers={"host": "evil.example"}).status_code == 400
        evil = {"origin": "http://evil.example"}
        with (
            pytest.raises(WebSocketDisconnect),
            client.websocket_connect("/ws", headers=evil) as ws,
        ):
            ws.receive_json()


def test_malformed_messages_get_an_error_and_the_server_goes_on(app_session: LiveSession) -> None:
    app = create_app(app_session, None, {"testserver"})
    bad = [
        "not json",
        "[1, 2]",
        '{"type": "bogus"}',
        '{"type": "command"}',
        '{"type": "command", "command": {"kind": "teleport"}}',
        '{"type": "command", "command": {"kind": "joystick", "d_row": "up", "d_col": 0}}',
        '{"type": "command", "command": {"kind": "subgoal", "target": ""}}',
        '{"type": "command", "command": {"kind": "subgoal", "target": "via-001"}, "decision": 3}',
        "x" * 10000,
    ]
    with TestClient(app) as client, client.websocket_connect("/ws") as ws:
        assert ws.receive_json()["type"] == "map"
        assert ws.receive_json()["type"] == "status"
        for text in bad:
            ws.send_text(text)
            reply = ws.receive_json()
            assert reply["type"] == "error" and reply["message"], text
        ws.send_text('{"type": "pause"}')
        assert ws.receive_json() == {**app_session.status_event(), "paused": True}
        ws.send_text('{"type": "command", "command": {"kind": "subgoal", "target": "via-007"}}')
        assert ws.receive_json() == {"type": "queue", "queued": 1}
        assert client.get("/").status_code == 200
    assert app_session.control.commands[0][0] == Subgoal("via-007")


def test_a_non_loopback_server_refuses_requests_without_the_token(
    small_config: RunConfig, tmp_path: Path
) -> None:
    server = LiveServer(small_config, tmp_path, host="127.0.0.2", port=0, pace=0)
    assert server.token and f"token={server.token}" in server.url
    server.start()
    try:
        bare = f"http://127.0.0.2:{server.port}/"
        with pytest.raises(urllib.error.HTTPError) as refused:
            urllib.request.urlopen(bare, timeout=5)
        assert refused.value.code == 403
        with urllib.request.urlopen(server.url, timeout=5) as page:
            assert page.status == 200
    finally:
        server.stop()


def test_cli_registers_live_and_replay() -> None:
    parser = build_parser()
    args = parser.parse_args(
        ["live", config_path("paper.yaml"), "--host", "127.0.0.2", "--pace", "0"]
    )
    assert args.host == "127.0.0.2" and args.pace == 0
    assert parser.parse_args(["replay", "x/commands.jsonl"]).log == "x/commands.jsonl"


@pytest.fixture
def retrieval_config() -> RunConfig:
    return load_config(config_path("retrieval.yaml"))


def test_a_retrieval_fetch_publishes_camera_frames_with_detections(
    retrieval_config: RunConfig, small_config: RunConfig, tmp_path: Path
) -> None:
    session = make_session(retrieval_config, tmp_path / "fetch", pace=0)
    assert isinstance(session, RetrievalSession)
    events: list[Event] = []
    session.subscribers.append(events.append)

    def answer(event: Event) -> None:  # a joystick push is refused with the reason
        if event["type"] == "decision" and event["step"] == 0:
            session.submit(Joystick(0.0, 1.0), (0, 0))

    session.subscribers.append(answer)
    try:
        assert session.map_event()["task"] == "retrieval"
        record = session.run_one()
    finally:
        session.close()
    frames = [e for e in events if e["type"] == "frame"]
    assert frames and all(e["image"].startswith("data:image/jpeg;base64,") for e in frames)
    assert max(e["width"] for e in frames) <= 160 and max(len(e["image"]) for e in frames) < 40000
    found = [e for e in frames if e["detection"]["found"]]
    assert found and found[0]["detection"]["distance_m"] > 0
    assert {e["option"] for e in found} <= {"search", "pickup"}
    steps = [e for e in events if e["type"] == "step"]
    assert [e["option"] for e in steps][:1] and all(len(e["path"]) >= 2 for e in steps)
    assert {e["phase"] for e in steps} >= {"found", "carry"}, "the phases are shown"
    assert record.reached_goal, [e["to_state"] for e in steps]
    refused = read_command_log(tmp_path / "fetch" / LOG_NAME)
    assert refused and not refused[0].accepted and "joystick" in refused[0].reason
    with pytest.raises(ConfigError, match="retrieval session"):
        replay_session(tmp_path / "fetch" / LOG_NAME)

    nav, script = _session(small_config, tmp_path / "nav")
    assert nav.map_event()["task"] == "navigation"
    nav.run_one()
    assert not any(e["type"] == "frame" for e in script.events)


@pytest.mark.parametrize("kind", ["tabular", "deep"])
def test_retrieval_commands_go_through_the_bias_and_the_log(
    retrieval_config: RunConfig, tmp_path: Path, kind: str
) -> None:
    from ugrl.config import with_learner

    config = with_learner(retrieval_config, kind)
    assert config.retrieval is not None
    config = config.model_copy(  # the command flow, not the learning, is under test
        update={"retrieval": config.retrieval.model_copy(update={"deep_episodes": 5})}
    )
    session = RetrievalSession(config, tmp_path, pace=0)
    assert session.map_event()["learner"] == kind
    model = session.model
    start = model.state(model.start, 0)
    navigation = model.mask[start].copy()
    navigation[[model.search, model.pickup]] = False
    proposed = session.learner.act(start, navigation, explore=False)
    assert session._resolve(Subgoal("via-003"), start, proposed)[1]
    choice, commanded, _ = session._resolve(
        Discourage(model.action_name(proposed)), start, proposed
    )
    assert choice != proposed and not commanded and session.bias.bias().any()
    assert session.learner.bias is session.bias
    start_row = session._decision(0, 0, start, proposed)["options"]
    assert {o["option"] for o in start_row} == {
        model.action_name(int(a)) for a in np.flatnonzero(model.mask[start])
    }
    with pytest.raises(CommandError, match="only navigation options"):
        session._resolve(Discourage("search"), start, proposed)
    with pytest.raises(CommandError, match="unknown via point"):
        session._resolve(Subgoal("nowhere"), start, proposed)
    session.close()


def _deep(config: RunConfig) -> RunConfig:
    """``config`` with the deep learner at test size, training at every option."""
    from ugrl.config import with_learner

    config = with_learner(config, "deep")
    agent = {**config.learner.deep.agent, "learning_starts": 0, "train_freq": 1}
    agent |= {"batch_size": 8, "features_dim": 16}
    deep = config.learner.deep.model_copy(update={"agent": agent})
    return config.model_copy(update={"learner": config.learner.model_copy(update={"deep": deep})})


def test_a_deep_session_shows_the_reward_net_and_replays_exactly(
    small_config: RunConfig, tmp_path: Path
) -> None:
    session, script = _session(_deep(small_config), tmp_path)
    assert session.map_event()["learner"] == "deep"
    script.plan = {(0, 0): Subgoal("via-007")}
    session.run_one()
    session.run_one()
    decisions = [e for e in script.events if e["type"] == "decision"]
    first = {o["option"]: o["r_user"] for o in decisions[0]["options"]}
    again = next(d for d in decisions if d["episode"] == 1 and d["step"] == 0)
    after = {o["option"]: o["r_user"] for o in again["options"]}
    assert all(v == 0 for v in first.values()), "no command yet: r_U = 0"
    assert any(v != 0 for v in after.values()), "the command trained the reward network"
    assert session.learner.agent.commands.n_commands >= 2  # type: ignore[attr-defined]
    result = replay_session(tmp_path / LOG_NAME)
    assert result.ok, result


def _made_session(config: RunConfig, out: Path, episodes: int = 3) -> Path:
    session = LiveSession(config, out, pace=0)
    for target in ("via-007", "via-003", "via-005")[:episodes]:
        session.submit(Subgoal(target))
        session.run_one()
    return out / LOG_NAME


@pytest.mark.parametrize("change", ["last record deleted", "emptied", "last record edited"])
def test_replay_refuses_a_log_that_does_not_extend_the_session(
    small_config: RunConfig, tmp_path: Path, change: str, capsys: pytest.CaptureFixture[str]
) -> None:
    """session.json pins the log (record count and chain digest): cutting or editing its end
    is named by file and line, not reported as a Q-table mismatch."""
    log = _made_session(small_config, tmp_path)
    lines = log.read_text(encoding="utf-8").splitlines(keepends=True)
    assert len(lines) >= 2
    if change == "last record deleted":
        log.write_text("".join(lines[:-1]), encoding="utf-8")
    elif change == "emptied":
        log.write_text("", encoding="utf-8")
    else:
        record = json.loads(lines[-1])
        record["reason"] = "edited"
        log.write_text("".join(lines[:-1]) + json.dumps(record) + "\n", encoding="utf-8")
    assert main(["replay", str(log)]) == 2
    err = capsys.readouterr().err
    expected = f"{log}:{len(lines)}:" if change == "last record edited" else f"{log}:"
    assert err.startswith(f"ugrl: error: {expected}") and "restore the log" in err


def test_replay_of_a_folder_or_a_missing_file_names_that_path(
    small_config: RunConfig, tmp_path: Path, capsys: pytest.CaptureFixture[str]
) -> None:
    log = _made_session(small_config, tmp_path / "s", episodes=1)
    assert main(["replay", str(log.parent)]) == 0  # the session's folder: its log
    missing = tmp_path / "s" / "nope.jsonl"
    assert main(["replay", str(missing)]) == 2
    err = capsys.readouterr().err
    assert f"{missing}: no such command log" in err and SESSION_NAME not in err


def test_a_port_in_use_leaves_nothing_in_out(
    tmp_path: Path, capsys: pytest.CaptureFixture[str]
) -> None:
    with socket.socket() as taken:
        taken.bind(("127.0.0.1", 0))
        taken.listen()
        port = taken.getsockname()[1]
        out = tmp_path / "out"
        assert main(["live", "configs/paper.yaml", "--port", str(port), "--out", str(out)]) == 2
    assert f"cannot listen on 127.0.0.1:{port}" in capsys.readouterr().err
    assert not out.exists()


def test_a_frame_of_17_mb_gets_an_error_event(small_config: RunConfig, tmp_path: Path) -> None:
    """Past uvicorn's default 16 MiB frame limit, below the server's: an answer, not a 1009."""
    from websockets.sync.client import connect

    server = LiveServer(small_config, tmp_path, port=0, pace=0)
    server.start()
    try:
        with connect(f"ws://127.0.0.1:{server.port}/ws", max_size=None) as ws:
            ws.send("x" * (17 << 20))
            while (event := json.loads(ws.recv(timeout=30)))["type"] != "error":
                pass
            assert "longer than" in event["message"]
            ws.send('{"type": "pause"}')  # the connection goes on
            assert ws.recv(timeout=30)
    finally:
        server.stop()


def test_the_page_is_sent_the_world_cells_of_the_map(
    small_config: RunConfig, tmp_path: Path
) -> None:
    world_map = MapConfig(path=Path("envs/maps/handmade_world/offices_door.txt"))
    session = LiveSession(small_config.model_copy(update={"map": world_map}), tmp_path, pace=0)
    rows = session.map_event()["walls"]
    gmap = session.setup.env.gmap
    assert [[ch == "~" for ch in row] for row in rows] == gmap.slow.tolist()
    assert [[ch == "+" for ch in row] for row in rows] == gmap.doors.tolist()
    assert [[ch == "#" for ch in row] for row in rows] == gmap.walls.tolist()
