"""Reproduce, as a new user trying to break it would, each robustness problem listed for
ugrl: kills during a checkpoint, two runs on one folder, tampered logs, hostile websocket
messages, bad options, crafted pickles, an unbounded queue, refused subgoals and via points
no option reaches, file modes and overwritten outputs. Each probe runs the code of
``--repo`` (its packages first on ``PYTHONPATH``) in subprocesses and records the exit
status and the last lines of output, so the same script measures a tree before and after a
change.

Usage: ``python scripts/probe_robustness.py --repo . --out results/probe.json``
(a few minutes on 2 CPU cores; ``--only inputs`` for the inputs that broke: pinned logs,
special files, impossible checkpoints, Ctrl-C during imports, resume = uninterrupted;
``--only smdp`` for ``ugrl guarantee --smdp``: tiny values, large chains, hostile JSON).
Each kill is a fault injected at the K-th ``rename`` or ``replace`` under the run's
checkpoint folder (``os._exit(137)`` right after it), not a timing-based signal, so the run
is the same every time.
"""

from __future__ import annotations

import argparse
import json
import os
import signal
import subprocess
import sys
import tempfile
import time
from pathlib import Path
from typing import Any

import yaml

DATA = Path(__file__).resolve().parent.parent / "tests" / "data"
"""Inputs this script shares with the tests (read from this checkout, not ``--repo``)."""
TINY: dict[str, Any] = yaml.safe_load((DATA / "tiny_deep_run.yaml").read_text(encoding="utf-8"))

LOAD_CONFIG = (
    "try:\n    from ugrl.config_checks import load_config\n"
    "except ImportError:  # a tree whose config module still checks\n"
    "    from ugrl.config import load_config\n"
)
"""The loader of a tree, before or after reading and checking a config were two steps."""

KILL_DRIVER = """
import os, sys
from ugrl.cli import main
count, k = [0], int(sys.argv[1])
def wrap(fn):
    def inner(src, dst, *a, **kw):
        fn(src, dst, *a, **kw)
        if "/checkpoint" in str(dst) or "/checkpoint" in str(src):
            count[0] += 1
            if count[0] == k:
                os._exit(137)
    return inner
os.replace, os.rename = wrap(os.replace), wrap(os.rename)
sys.exit(main(sys.argv[2:]))
"""

SESSION_MAKER = """
import sys
from pathlib import Path
try:
    from envs.user_commands import Subgoal
except ImportError:  # a tree from before the module was named for what it holds
    from envs.commands import Subgoal
try:
    from ugrl.config_checks import load_config
except ImportError:  # a tree whose config module still checks
    from ugrl.config import load_config
from ugrl.live.session import LiveSession
config = load_config("configs/paper.yaml")
session = LiveSession(config, Path(sys.argv[1]), pace=0)
for target in ("via-007", "via-003", "via-005"):
    session.submit(Subgoal(target))
    session.run_one()
"""

WEBSOCKET = """
import json, sys
from pathlib import Path
from starlette.testclient import TestClient
try:
    from ugrl.config_checks import load_config
except ImportError:  # a tree whose config module still checks
    from ugrl.config import load_config
from ugrl.live.server import create_app
from ugrl.live.session import LiveSession
session = LiveSession(load_config("configs/paper.yaml"), Path(sys.argv[1]), pace=0)
app = create_app(session, None, {"testserver"})
JOY = '{"type": "command", "command": {"kind": "joystick", '
frames = {
    "kind as a list": '{"type": "command", "command": {"kind": ["subgoal"]}}',
    "joystick 1e400": JOY + '"d_row": 1e400, "d_col": 0}}',
    "nested array": JOY + '"d_row": [[[1]]], "d_col": 0}}',
    "binary frame": None,
}
for name, text in frames.items():
    try:
        with TestClient(app) as client, client.websocket_connect("/ws") as ws:
            ws.receive_json(); ws.receive_json()
            ws.send_bytes(b"\\x00\\x01") if text is None else ws.send_text(text)
            reply = ws.receive_json()
            print(f"{name}: reply {reply['type']}: {reply.get('message', '')[:90]}")
    except Exception as err:
        print(f"{name}: connection closed ({type(err).__name__})")
"""

QUEUE = """
import sys
from pathlib import Path
try:
    from envs.user_commands import Subgoal
except ImportError:  # a tree from before the module was named for what it holds
    from envs.commands import Subgoal
try:
    from ugrl.config_checks import load_config
except ImportError:  # a tree whose config module still checks
    from ugrl.config import load_config
from ugrl.live.session import LiveSession
session = LiveSession(load_config("configs/paper.yaml"), Path(sys.argv[1]), pace=0)
refused = 0
for _ in range(1000):
    try:
        session.submit(Subgoal("via-007"))
    except ValueError:
        refused += 1
print(f"1000 submitted: {len(session.control.commands)} queued, {refused} refused")
"""

CRAFT = """
import hashlib, json, os, pickle, sys
from pathlib import Path
folder, marker = Path(sys.argv[1]), sys.argv[2]
class Payload:
    def __reduce__(self):
        return (os.system, (f"touch {marker}",))
names = [p.name for p in folder.iterdir()]
if "replay_buffer.pkl" in names:
    target = folder / "replay_buffer.pkl"
    target.write_bytes(pickle.dumps(Payload()))
else:
    import torch
    target = folder / "tensors.pt"
    params = torch.load(target, weights_only=True)
    params["payload"] = Payload()
    torch.save(params, target)
manifest = json.loads((folder / "manifest.json").read_text())
manifest["files"][target.name] = {
    "sha256": hashlib.sha256(target.read_bytes()).hexdigest(), "bytes": target.stat().st_size
}
(folder / "manifest.json").write_text(json.dumps(manifest, allow_nan=False))
print(f"crafted {target.name} with its hash recomputed")
"""


class Probe:
    def __init__(self, repo: Path, work: Path) -> None:
        self.repo = repo
        self.work = work
        self.env = {**os.environ, "PYTHONPATH": str(repo), "PYTHONDONTWRITEBYTECODE": "1"}
        self.results: list[dict[str, Any]] = []

    def run(self, args: list[str], timeout: float = 300, lines: int = 4) -> dict[str, Any]:
        rc: int | str
        try:
            done = subprocess.run(
                [sys.executable, *args],
                cwd=self.repo,
                env=self.env,
                capture_output=True,
                text=True,
                timeout=timeout,
                check=False,
            )
            out, rc = done.stdout + done.stderr, done.returncode
        except subprocess.TimeoutExpired as err:
            out, rc = _text(err.stdout) + _text(err.stderr), "timeout"
        return {"rc": rc, "traceback": "Traceback" in out, "tail": _tail(out, lines)}

    def ugrl(self, *args: str, timeout: float = 300, lines: int = 4) -> dict[str, Any]:
        return self.run(["-m", "ugrl.cli", *args], timeout, lines)

    def record(self, bullet: str, case: str, result: dict[str, Any]) -> None:
        self.results.append({"bullet": bullet, "case": case, **result})
        tail = result["tail"].replace("\n", " | ")
        print(f"[{bullet}] {case}: rc={result['rc']} tb={result['traceback']} :: {tail}")

    def config(self, name: str, **overrides: Any) -> Path:
        data = {**TINY, **overrides}
        out = self.work / f"runs-{name}"
        data["train"] = {**TINY["train"], **overrides.get("train", {}), "out": str(out)}
        path = self.work / f"{name}.yaml"
        path.write_text(yaml.safe_dump(data), encoding="utf-8")
        return path


def _text(data: bytes | str | None) -> str:
    return data.decode(errors="replace") if isinstance(data, bytes) else (data or "")


def _tail(text: str, lines: int = 2) -> str:
    kept = [line for line in text.strip().splitlines() if line.strip()]
    return "\n".join(line[:220] for line in kept[-lines:])


def _run_folder(config: Path) -> Path:
    """The one folder holding a ``checkpoint`` under the config's train.out."""
    out = Path(yaml.safe_load(config.read_text())["train"]["out"])
    found = sorted(p.parent for p in out.rglob("checkpoint") if p.is_dir())
    return found[0] if found else out


def _latest(folder: Path) -> Path:
    ckpt = folder / "checkpoint"
    complete = [p for p in ckpt.iterdir() if p.name.startswith("ckpt-")]
    return max(complete, key=lambda p: int(p.name.split("-")[1])) if complete else ckpt


def kills(p: Probe) -> None:
    bullet = "1 kill during a checkpoint"
    for k in range(1, 5):
        cfg = p.config(f"kill{k}")
        crashed = p.run(["-c", KILL_DRIVER, str(k), "train", str(cfg)])
        p.record(bullet, f"killed after checkpoint rename/replace #{k}", crashed)
        p.record(
            bullet, f"  then ugrl train --resume (#{k})", p.ugrl("train", str(cfg), "--resume")
        )
        p.record(bullet, f"  then ugrl train (#{k})", p.ugrl("train", str(cfg)))


def two_runs(p: Probe) -> None:
    bullet = "2 two runs on one folder"
    cfg = p.config("twice")
    procs = [
        subprocess.Popen(
            [sys.executable, "-m", "ugrl.cli", "train", str(cfg)],
            cwd=p.repo,
            env=p.env,
            stdout=subprocess.PIPE,
            stderr=subprocess.STDOUT,
            text=True,
        )
        for _ in range(2)
    ]
    for i, proc in enumerate(procs):
        out, _ = proc.communicate(timeout=300)
        p.record(
            bullet,
            f"concurrent ugrl train #{i + 1}",
            {"rc": proc.returncode, "traceback": "Traceback" in out, "tail": _tail(out)},
        )
    code = (
        "import inspect\nfrom pathlib import Path\nfrom ugrl.deep import load_deep_config, run_dir\n"  # noqa: E501
        "for name in ('deep_nav', 'deep_eval', 'deep_generalise'):\n"
        "    path = Path('configs') / f'{name}.yaml'\n"
        "    config = load_deep_config(path)\n"
        "    two = len(inspect.signature(run_dir).parameters) > 1\n"
        "    print(name, '->', run_dir(config, path) if two else run_dir(config))\n"
    )
    folders = p.run(["-c", code])
    p.record(
        bullet,
        "run folders of the 3 bundled deep configs",
        {**folders, "tail": _tail(folders["tail"], 3)},
    )
    first = p.config("first")
    data = yaml.safe_load(first.read_text())
    data["agent"]["learning_rate"] = 0.01
    second = p.work / "second.yaml"
    second.write_text(yaml.safe_dump(data))
    p.record(bullet, "train config A", p.ugrl("train", str(first)))
    p.record(bullet, "train config B (same train.out)", p.ugrl("train", str(second)))
    saved = sorted(Path(data["train"]["out"]).rglob("config.yaml"))
    before = {str(s): s.read_text() for s in saved}
    p.record(bullet, "train config B --resume", p.ugrl("train", str(second), "--resume"))
    changed = [s for s in before if Path(s).read_text() != before[s]]
    p.record(
        bullet,
        "  config.yaml of run A overwritten by that --resume",
        {"rc": "-", "traceback": False, "tail": str(bool(changed))},
    )


def replays(p: Probe) -> None:
    bullet = "3 ugrl replay of tampered logs"
    base = p.work / "session"
    p.record(
        bullet,
        "make a live session (3 episodes, 3 subgoals)",
        p.run(["-c", SESSION_MAKER, str(base)]),
    )
    log = base / "commands.jsonl"
    original = log.read_text().splitlines()
    p.record(bullet, "untouched log", p.ugrl("replay", str(log)))
    accepted = next(i for i, line in enumerate(original) if json.loads(line)["accepted"])

    def edit(index: int, **changes: Any) -> list[str]:
        lines = list(original)
        lines[index] = json.dumps(
            {**json.loads(lines[index]), **changes}, sort_keys=True, allow_nan=False
        )
        return lines

    cases = {
        "accepted command deleted": original[:accepted] + original[accepted + 1 :],
        "line duplicated": original[:1] + original,
        "subgoal -> a via point that does not exist": edit(
            accepted, command={"kind": "subgoal", "target": "via-999"}
        ),
        "record at a step never reached": edit(len(original) - 1, step=999),
        '"accepted": "false"': edit(accepted, accepted="false"),
        'episode "1"': edit(len(original) - 1, episode="1"),
        "episode 1.9": edit(len(original) - 1, episode=1.9),
        "joystick 1e400 in the log": [
            line.replace('"__BIG__"', "1e400")
            for line in edit(
                len(original) - 1,
                command={"kind": "joystick", "d_row": "__BIG__", "d_col": 0, "strength": 1},
            )
        ],
        "command kind as a list in the log": edit(
            len(original) - 1, command={"kind": ["subgoal"], "target": "via-003"}
        ),
    }
    for name, lines in cases.items():
        log.write_text("\n".join(lines) + "\n")
        p.record(bullet, name, p.ugrl("replay", str(log)))
    log.write_text("\n".join(original) + "\n")


def websocket(p: Probe) -> None:
    bullet = "4 websocket messages"
    out = p.run(["-c", WEBSOCKET, str(p.work / "ws")], timeout=60)
    p.record(bullet, "kind list / 1e400 / nested array / binary", {**out, "tail": out["tail"]})


def resume_log(p: Probe) -> None:
    bullet = "5 the log reader of train --resume"
    cfg = p.config("torn")
    p.record(bullet, "train", p.ugrl("train", str(cfg)))
    folder = _run_folder(cfg)
    log = folder / "commands.jsonl"
    good = log.read_text()
    log.write_text(good + '{"episode": 9, "step": 0, "state": "via-0')
    p.record(bullet, "torn last line, train --resume", p.ugrl("train", str(cfg), "--resume"))
    log.write_text(good)
    lines = good.splitlines()
    record = json.loads(lines[-1])
    del record["state"]
    log.write_text("\n".join([*lines[:-1], json.dumps(record, allow_nan=False)]) + "\n")
    p.record(bullet, "missing key, train --resume", p.ugrl("train", str(cfg), "--resume"))


def options(p: Probe) -> None:
    bullet = "6 tracebacks instead of messages"
    neg = p.work / "neg.yaml"
    data = yaml.safe_load((p.repo / "configs" / "paper.yaml").read_text())
    data["seed"] = -5
    data["subgoal"].update(train_episodes=20, after_episodes=10)
    neg.write_text(yaml.safe_dump(data))
    p.record(
        bullet,
        "seed: -5 (reproduce subgoal)",
        p.ugrl("reproduce", "subgoal", "--config", str(neg), "--out", str(p.work / "neg")),
    )
    p.record(
        bullet,
        "live --port 70000",
        p.ugrl(
            "live", "configs/paper.yaml", "--port", "70000", "--out", str(p.work / "l1"), timeout=30
        ),
    )
    for pace in ("inf", "nan"):
        code = (
            "import sys, time\nfrom pathlib import Path\n"
            + LOAD_CONFIG
            + "from ugrl.live.session import LiveSession\n"
            f"s = LiveSession(load_config('configs/paper.yaml'), Path(sys.argv[1]), pace=float('{pace}'))\n"  # noqa: E501
            "s.start(); s.request_task(); time.sleep(4)\n"
            "print('loop thread alive:', s._thread.is_alive(), '| episodes done:', len(s.episodes))\n"  # noqa: E501
        )
        p.record(
            bullet,
            f"LiveSession(pace={pace}) + one task",
            p.run(["-c", code, str(p.work / f"pace-{pace}")], timeout=60),
        )
        p.record(
            bullet,
            f"live --pace {pace}",
            p.ugrl(
                "live",
                "configs/paper.yaml",
                "--port",
                "0",
                "--pace",
                pace,
                "--out",
                str(p.work / f"cli-{pace}"),
                timeout=15,
            ),
        )
    proc = subprocess.Popen(
        [
            sys.executable,
            "-m",
            "ugrl.cli",
            "live",
            "configs/paper.yaml",
            "--port",
            "0",
            "--out",
            str(p.work / "ctrlc"),
        ],
        cwd=p.repo,
        env=p.env,
        stdout=subprocess.PIPE,
        stderr=subprocess.STDOUT,
        text=True,
    )
    time.sleep(12)
    proc.send_signal(signal.SIGINT)
    out, _ = proc.communicate(timeout=60)
    p.record(
        bullet,
        "Ctrl-C on ugrl live",
        {"rc": proc.returncode, "traceback": "Traceback" in out, "tail": _tail(out)},
    )


def pickles(p: Probe) -> None:
    bullet = "7 crafted pickle in a checkpoint"
    cfg = p.config("pickle")
    p.record(bullet, "train", p.ugrl("train", str(cfg)))
    folder = _run_folder(cfg)
    current = (
        folder / "checkpoint"
        if (folder / "checkpoint" / "manifest.json").exists()
        else _latest(folder)
    )
    marker = p.work / "CODE_RAN"
    p.record(bullet, "craft", p.run(["-c", CRAFT, str(current), str(marker)]))
    data = yaml.safe_load(cfg.read_text())
    data["train"]["total_timesteps"] = 64
    cfg.write_text(yaml.safe_dump(data))
    result = p.ugrl("train", str(cfg), "--resume")
    result["tail"] += f"\ncode ran on load: {marker.exists()}"
    p.record(bullet, "train --resume on the crafted checkpoint", result)


def queue(p: Probe) -> None:
    p.record(
        "8 live command queue",
        "1000 commands submitted",
        p.run(["-c", QUEUE, str(p.work / "queue")]),
    )


CLOSET = (DATA / "closet.txt").read_text(encoding="utf-8").removesuffix("\n")
"""A room with a walled-in closet: no route of options from the start reaches ``closet``."""


UNCHECKED_SUBGOAL = """
import sys
from pathlib import Path
try:
    from ugrl.config_checks import load_config
except ImportError:  # a tree whose config module still checks
    from ugrl.config import load_config
from ugrl.experiments.subgoal import run_subgoal
try:
    config = load_config(sys.argv[1], check_via_points=False)
except TypeError:  # a tree whose loader has no via-point check
    config = load_config(sys.argv[1])
metrics = run_subgoal(config, Path(sys.argv[2]))
print("refused_commands:", metrics.get("refused_commands", "absent"))
print("premise_failed:", metrics.get("premise_failed", "absent"))
"""


def _corridor(vias: str) -> str:
    """A 9x70 corridor map with ``vias`` ('via: NAME ROW COL' lines)."""
    grid = ["#" * 70] + ["#" + "." * 68 + "#"] * 7 + ["#" * 70]
    return "name: corridor\nstart: start\ngoal: goal\n" + vias + "grid:\n" + "\n".join(grid)


def _metrics_refusals(out: Path) -> str:
    """What ``out/metrics.json`` says of refusals (``-`` when none was written)."""
    if not (out / "metrics.json").exists():
        return "metrics.json: not written"
    metrics = json.loads((out / "metrics.json").read_text())
    return (
        f"metrics.json: refused_commands={metrics.get('refused_commands', 'absent')!s:.160}, "
        f"premise_failed={metrics.get('premise_failed', 'absent')!s:.160}"
    )


def refusals(p: Probe) -> None:
    bullet = "9 refusals"
    base = yaml.safe_load((p.repo / "configs" / "paper.yaml").read_text())
    base["subgoal"].update(train_episodes=20, after_episodes=10)
    del base["loop"]  # the subgoal section alone (the loop's via points are not on these maps)
    maps = {
        "closet": CLOSET + "\n",
        "nook": CLOSET.replace("via: closet2 4 17\n", "") + "\n",
        "corridor": _corridor("via: start 4 3\nvia: near 4 45\nvia: goal 4 65\n") + "\n",
        "tight": _corridor("via: start 4 3\nvia: near 1 45\nvia: goal 4 65\n") + "\n",
    }
    cases = {
        "subgoal no route reaches (closet map)": ("closet", "closet"),
        "subgoal = the start (default map)": (None, "start"),
        "a via point with no option, random starts (closet alone)": ("nook", "mid"),
        "start with no option within option_range (corridor map)": ("corridor", "near"),
        "via point within the clearance of a wall (tight map)": ("tight", "near"),
    }
    for case, (name, subgoal) in cases.items():
        data = json.loads(json.dumps(base, allow_nan=False))
        if name is not None:
            path = p.work / f"{name}.txt"
            path.write_text(maps[name], encoding="utf-8")
            data["map"] = {"path": str(path)}
        data["subgoal"]["subgoal"] = subgoal
        config = p.work / f"refuse-{name or 'default'}-{subgoal}.yaml"
        config.write_text(yaml.safe_dump(data), encoding="utf-8")
        out = p.work / f"refuse-{name}-{subgoal}"
        result = p.ugrl("reproduce", "subgoal", "--config", str(config), "--out", str(out))
        result["tail"] += "\n" + _metrics_refusals(out)
        p.record(bullet, f"reproduce subgoal: {case}", result)
        if name in ("closet", "nook", "corridor"):
            guarantee = p.ugrl("guarantee", str(config), lines=12)
            guarantee["tail"] = "\n".join(
                line
                for line in guarantee["tail"].splitlines()
                if any(word in line for word in ("every start", "claimed", "error"))
            )
            p.record(bullet, f"guarantee: {case}", guarantee)
        if name is None:
            api = p.run(["-c", UNCHECKED_SUBGOAL, str(config), str(out) + "-api"])
            p.record(bullet, f"run_subgoal without the load check: {case}", api)


def outputs(p: Probe) -> None:
    bullet = "9 outputs"
    data = yaml.safe_load((p.repo / "configs" / "paper.yaml").read_text())
    data["subgoal"].update(train_episodes=20, after_episodes=10)
    quick = p.work / "quick.yaml"
    quick.write_text(yaml.safe_dump(data))
    out = p.work / "reproduce"
    p.record(
        bullet,
        "reproduce subgoal --out DIR",
        p.ugrl("reproduce", "subgoal", "--config", str(quick), "--out", str(out)),
    )
    mode = (
        oct((out / "metrics.json").stat().st_mode & 0o777)
        if (out / "metrics.json").exists()
        else "-"
    )
    p.record(
        bullet, "  mode of metrics.json (umask 022)", {"rc": "-", "traceback": False, "tail": mode}
    )
    p.record(
        bullet,
        "the same --out again",
        p.ugrl("reproduce", "subgoal", "--config", str(quick), "--out", str(out)),
    )


EDIT_CHECKPOINT = """
import hashlib, json, pickle, sys
from pathlib import Path
folder, what = Path(sys.argv[1]), sys.argv[2]
def rehash(name):
    data = (folder / name).read_bytes()
    manifest = json.loads((folder / "manifest.json").read_text())
    manifest["files"][name] = {"sha256": hashlib.sha256(data).hexdigest(), "bytes": len(data)}
    (folder / "manifest.json").write_text(json.dumps(manifest))
if what == "nan":
    import torch
    params = torch.load(folder / "tensors.pt", weights_only=True)
    params["policy"] = {k: v.float() * float("nan") for k, v in params["policy"].items()}
    torch.save(params, folder / "tensors.pt")
    rehash("tensors.pt")
elif what == "raw pickle":
    (folder / "tensors.pt").write_bytes(pickle.dumps({"policy": {}}))
    rehash("tensors.pt")
elif what == "/dev/zero":
    (folder / "tensors.pt").unlink()
    (folder / "tensors.pt").symlink_to("/dev/zero")
else:
    state = json.loads((folder / "state.json").read_text())
    state["counters"]["num_timesteps"] = int(what)
    (folder / "state.json").write_text(json.dumps(state))
    rehash("state.json")
print("edited:", what)
"""

COUNTERS = """
import sys
from pathlib import Path
import torch
from ugrl.deep.checkpoint import load_checkpoint
a, b = (load_checkpoint(Path(p)) for p in sys.argv[1:3])
def row(x):
    return (x.num_timesteps, x._n_calls, x.replay_buffer.pos, x._n_updates, x._episode_num)
pa, pb = a.get_parameters()["policy"], b.get_parameters()["policy"]
same = all(torch.equal(pa[k], pb[k]) for k in pa)
print(f"uninterrupted {row(a)}, resumed {row(b)} (steps, _n_calls, pos, _n_updates, episodes)")
print(f"counters equal: {row(a) == row(b)}; weights equal: {same}")
"""

BIG_FRAME = """
import json, sys
from pathlib import Path
from websockets.sync.client import connect
try:
    from ugrl.config_checks import load_config
except ImportError:  # a tree whose config module still checks
    from ugrl.config import load_config
from ugrl.live.server import LiveServer
server = LiveServer(load_config("configs/paper.yaml"), Path(sys.argv[1]), port=0, pace=0)
server.start()
try:
    with connect(f"ws://127.0.0.1:{server.port}/ws", max_size=None) as ws:
        ws.send("x" * (17 << 20))
        try:
            while (event := json.loads(ws.recv(timeout=30)))["type"] != "error":
                pass
            print("reply error:", event["message"][:80])
        except Exception as err:
            print(f"connection closed without an error event ({type(err).__name__}: {err})")
finally:
    server.stop()
"""


def _interrupt(p: Probe, argv: list[str], delay: float) -> dict[str, Any]:
    """``ugrl ARGV`` sent SIGINT ``delay`` s after numpy begins to load (ugrl's imports)."""
    proc = subprocess.Popen(
        [sys.executable, "-m", "ugrl.cli", *argv],
        cwd=p.repo,
        env=p.env,
        stdout=subprocess.PIPE,
        stderr=subprocess.STDOUT,
        text=True,
    )
    maps = Path(f"/proc/{proc.pid}/maps")
    while proc.poll() is None:
        try:
            if "_multiarray_umath" in maps.read_text():
                break
        except OSError:
            break
        time.sleep(0.002)
    time.sleep(delay)
    proc.send_signal(signal.SIGINT)
    out, _ = proc.communicate(timeout=120)
    return {"rc": proc.returncode, "traceback": "Traceback" in out, "tail": _tail(out)}


def inputs(p: Probe) -> None:
    """The inputs that broke: pinned logs, special files, impossible checkpoints, Ctrl-C
    during the imports, resume = uninterrupted, a start with no option, minor ones."""
    bullet = "10 inputs that broke"
    for change in ("cut", "emptied", "deleted", "last record edited"):
        cfg = p.config(f"pin-{change.split()[0]}")
        p.ugrl("train", str(cfg))
        log = _run_folder(cfg) / "commands.jsonl"
        lines = log.read_text().splitlines(keepends=True)
        if change == "cut":
            log.write_text("".join(lines[: len(lines) // 2]))
        elif change == "emptied":
            log.write_text("")
        elif change == "deleted":
            log.unlink()
        else:
            record = json.loads(lines[-1])
            record["reason"] = "edited"
            log.write_text("".join(lines[:-1]) + json.dumps(record) + "\n")
        p.record(
            bullet, f"command log {change}, train --resume", p.ugrl("train", str(cfg), "--resume")
        )

    for what in ("/dev/zero", "-5", str(10**30), "nan", "raw pickle"):
        cfg = p.config(f"edit-{len(p.results)}")
        p.ugrl("train", str(cfg))
        current = _latest(_run_folder(cfg))
        p.run(["-c", EDIT_CHECKPOINT, str(current), what])
        name = "tensors.pt -> /dev/zero" if what == "/dev/zero" else f"checkpoint {what}"
        result = p.ugrl("train", str(cfg), "--resume", timeout=60)
        result["tail"] += f"\ntorch UserWarning shown: {'UserWarning' in result['tail']}"
        p.record(bullet, f"{name}, train --resume", result)

    whole, cut = p.config("whole"), p.config("cut")
    p.ugrl("train", str(whole))
    p.run(["-c", KILL_DRIVER, "2", "train", str(cut)])  # killed after the step-16 checkpoint
    p.ugrl("train", str(cut), "--resume")
    p.record(
        bullet,
        "resume after a kill at step 16 vs uninterrupted",
        p.run(["-c", COUNTERS, str(_run_folder(whole)), str(_run_folder(cut))]),
    )

    for argv, name in (
        (["train", "configs/deep_nav.yaml"], "train"),
        (["reproduce", "loop", "--out", str(p.work / "int")], "reproduce loop"),
    ):
        for delay in (0.0, 0.5, 1.0):
            p.record(
                bullet, f"Ctrl-C {delay} s into the imports of {name}", _interrupt(p, argv, delay)
            )

    far = p.work / "far.txt"
    far.write_text(_corridor("via: start 4 3\nvia: goal 4 65\n") + "\n")
    run = _run_folder(whole)
    p.record(
        bullet,
        "evaluate-deep --checkpoint --maps far.txt (no option from the start)",
        p.ugrl(
            "evaluate-deep",
            "--checkpoint",
            str(run),
            "--maps",
            str(far),
            "--out",
            str(p.work / "far"),
        ),
    )

    base = p.work / "pinned-session"
    p.run(["-c", SESSION_MAKER, str(base)])
    log = base / "commands.jsonl"
    original = log.read_text()
    log.write_text("".join(original.splitlines(keepends=True)[:-1]))
    p.record(bullet, "replay: live log with its last record deleted", p.ugrl("replay", str(log)))
    log.write_text("")
    p.record(bullet, "replay: live log emptied", p.ugrl("replay", str(log)))
    log.write_text(original)
    p.record(bullet, "replay DIR (the session folder)", p.ugrl("replay", str(base)))
    p.record(bullet, "replay of a missing file", p.ugrl("replay", str(base / "nope.jsonl")))

    p.record(
        bullet,
        "17 MB websocket frame",
        p.run(["-c", BIG_FRAME, str(p.work / "frame")], timeout=120),
    )
    import socket

    with socket.socket() as taken:
        taken.bind(("127.0.0.1", 0))
        taken.listen()
        out = p.work / "port-in-use"
        port = str(taken.getsockname()[1])
        result = p.ugrl("live", "configs/paper.yaml", "--port", port, "--out", str(out), timeout=60)
    files = sorted(x.name for x in out.iterdir()) if out.exists() else []
    result["tail"] += f"\nfiles left in --out: {files}"
    p.record(bullet, "live on a port in use", result)
    for name, text in (("empty YAML config", ""), ("seed: true", "seed: true\n")):
        path = p.work / f"cfg-{len(p.results)}.yaml"
        path.write_text(text)
        p.record(bullet, f"guarantee with {name}", p.ugrl("guarantee", str(path)))


def _option(state: str, name: str, nxt: str, duration: float) -> dict[str, Any]:
    return {
        "state": state,
        "name": name,
        "outcomes": [{"next": nxt, "p": 1.0, "duration": duration}],
    }


def _smdp(goal: str = "G", **option: Any) -> dict[str, Any]:
    """The tiny-value counterexample (``V*(s0) = 0.99^2802``), one option's fields changed."""
    options = [
        _option("s0", "direct", "G", 4000),
        {**_option("s0", "hop", "s1", 1), **option},
        _option("s1", "direct", "G", 4000),
        _option("s1", "hop", "s2", 1),
        _option("s2", "fin", "G", 2800),
    ]
    return {
        "gamma": 0.99,
        "lam": 0.3,
        "kappa": 0.6,
        "horizon": "auto",
        "goal": goal,
        "options": options,
    }


def smdp(p: Probe) -> None:
    """``ugrl guarantee --smdp``: tiny values, large chains, hostile JSON, special files."""
    bullet = "guarantee --smdp"

    def certify(case: str, text: str, *flags: str) -> None:
        path = p.work / f"smdp-{len(p.results)}.json"
        path.write_text(text, encoding="utf-8")
        p.record(bullet, case, p.ugrl("guarantee", "--smdp", str(path), "--json", *flags))

    certify("tiny values, horizon auto (true: H_w 3, holds)", json.dumps(_smdp()))
    fixed = {**_smdp(), "horizon": 1}
    certify("tiny values, horizon 1 (true: does not hold)", json.dumps(fixed))
    loop = {"outcomes": [{"next": "s0", "p": 1.0, "duration": 1e-20}]}
    certify("a self-loop whose discount rounds to 1", json.dumps(_smdp(**loop)))
    certify("100,000 nested [", "[" * 100_000)
    certify("a goal no state names", json.dumps(_smdp(goal="mars")))
    text = json.dumps(_smdp())
    certify('"duration": Infinity', text.replace('"duration": 4000', '"duration": Infinity', 1))
    certify('"duration": 1e400', text.replace('"duration": 4000', '"duration": 1e400', 1))
    certify('"p": "0.9"', text.replace('"p": 1.0', '"p": "0.9"', 1))
    certify('"p": true', text.replace('"p": 1.0', '"p": true', 1))
    n = 100_000
    chain = [_option(f"s{i}", "hop", f"s{i + 1}" if i + 1 < n else "g", 1) for i in range(n)]
    spec = {"gamma": 0.999, "lam": 0.3, "kappa": 0.6, "goal": "g", "options": chain}
    started = time.perf_counter()
    certify("a 100,000-state chain", json.dumps(spec))
    p.results[-1]["seconds"] = round(time.perf_counter() - started, 1)
    p.record(bullet, "/dev/zero", p.ugrl("guarantee", "--smdp", "/dev/zero", timeout=60))


PROBES = {
    "kills": kills,
    "two_runs": two_runs,
    "replays": replays,
    "websocket": websocket,
    "resume_log": resume_log,
    "options": options,
    "pickles": pickles,
    "queue": queue,
    "refusals": refusals,
    "outputs": outputs,
    "inputs": inputs,
    "smdp": smdp,
}


def main() -> int:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--repo", type=Path, default=Path("."), help="tree whose code is probed")
    parser.add_argument("--out", type=Path, required=True, help="JSON file for the results")
    parser.add_argument("--only", nargs="+", choices=sorted(PROBES), help="run only these probes")
    args = parser.parse_args()
    os.umask(0o022)
    with tempfile.TemporaryDirectory(prefix="ugrl-probe-") as work:
        probe = Probe(args.repo.resolve(), Path(work))
        for name in args.only or PROBES:
            PROBES[name](probe)
    args.out.parent.mkdir(parents=True, exist_ok=True)
    args.out.write_text(
        json.dumps(probe.results, indent=1, allow_nan=False) + "\n", encoding="utf-8"
    )
    return 0


if __name__ == "__main__":
    sys.exit(main())
