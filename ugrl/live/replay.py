"""``ugrl replay LOG``: rerun a live session from its command log and check it exactly.

A live session's folder holds the log (``commands.jsonl``), the resolved config
(``config.yaml``) and ``session.json`` (each completed episode's start and the Q-table
digest after it). The replay rebuilds the run from the config, runs the same episodes with
:class:`envs.users.ReplayUser` (each logged command at the decision it was given, refused
ones included: the loop refuses them again), and compares the digests. An episode cut short
by stopping the server is not in ``session.json`` and is not replayed.

Before the digests, the replay checks the log itself: the strict reader verifies every
record's schema and the SHA-256 chain (a deleted, duplicated, reordered or edited record is
named by ``file:line``); every record must name via points and options of the map and an
episode the session ran; and the commands the replayed loop receives, with its verdicts
(accepted or refused, and why), must be the log's records one for one, so a record at a
decision the episode never reached, or a flipped ``accepted``, is named too.
"""

from __future__ import annotations

import argparse
from dataclasses import dataclass
from pathlib import Path
from typing import Any

from pydantic import ValidationError

from algos.guided import option_index, run_episode
from envs.command_log import (
    GENESIS,
    CommandLog,
    CommandRecord,
    read_log_extending,
    strict_json,
)
from envs.files import UnreadableFileError, read_regular
from envs.smdp import OptionModel
from envs.user_commands import ActionCommand, CommandError, Discourage, Subgoal, command_to_dict
from envs.users import ReplayUser
from ugrl.config import ConfigError, MapConfig
from ugrl.config_checks import load_config
from ugrl.experiments.common import Setup, next_map_setup
from ugrl.live.session import LOG_NAME, SESSION_NAME, q_digest

MAX_SESSION_BYTES = 64 << 20
"""The largest ``session.json`` read (a digest and a start per episode)."""


@dataclass(frozen=True)
class ReplayResult:
    episodes: int
    commands: int
    digest: str
    recorded: str
    mismatch: int | None
    """The first episode whose digest differs from the recorded one (``None``: all equal)."""

    @property
    def ok(self) -> bool:
        return self.mismatch is None and self.digest == self.recorded


class ReplayError(ConfigError):
    """A log or session record that the replay cannot trust, named by file (and line)."""


def _session_record(path: Path) -> dict[str, Any]:
    try:
        session = strict_json(
            read_regular(path, MAX_SESSION_BYTES, "the session record").decode("utf-8")
        )
    except UnreadableFileError as err:
        raise ReplayError(str(err)) from None
    except (UnicodeDecodeError, ValueError, RecursionError) as err:
        raise ReplayError(f"cannot read the session record {path}: {err}") from None
    if not isinstance(session, dict):
        raise ReplayError(f"{path}: a session record is a JSON object")
    episodes = session.get("episodes")
    if not isinstance(episodes, list) or not isinstance(session.get("config"), str):
        raise ReplayError(f"{path}: needs 'config' (a file name) and 'episodes' (a list)")
    for i, entry in enumerate(episodes):
        ok = (
            isinstance(entry, dict)
            and type(entry.get("episode")) is int
            and entry["episode"] == i
            and isinstance(entry.get("start"), str)
            and isinstance(entry.get("digest"), str)
        )
        if not ok:
            raise ReplayError(f"{path}: episodes[{i}] must be {{episode: {i}, start, digest}}")
    maps = session.setdefault("maps", [])
    if not isinstance(maps, list):
        raise ReplayError(f"{path}: 'maps' must be a list of map configs")
    last = 0
    for i, entry in enumerate(episodes):
        index = entry.setdefault("map", 0)
        if type(index) is not int or not last <= index < max(1, len(maps)):
            raise ReplayError(
                f"{path}: episodes[{i}].map must be the index of one of the session's "
                f"{max(1, len(maps))} map(s), in order, got {index!r}"
            )
        last = index
    if not isinstance(session.get("digest"), str):
        raise ReplayError(f"{path}: needs 'digest'")
    records, head = session.get("log_records"), session.get("log_head")
    if type(records) is not int or records < 0 or not isinstance(head, str):
        raise ReplayError(
            f"{path}: needs 'log_records' and 'log_head' (the command log the session wrote)"
        )
    if len(head) != len(GENESIS):
        raise ReplayError(f"{path}: 'log_head' is not a SHA-256 digest")
    return session


def _check_references(model: OptionModel, records: list[CommandRecord], path: Path) -> None:
    """Every record names a via point of the map; an accepted one, options and targets it
    has (a refused one may name anything: the loop refuses it again)."""
    for line, record in enumerate(records, start=1):
        where = f"{path}:{line}"
        if record.map is not None:
            raise ReplayError(f"{where}: a live navigation log has no 'map' key")
        if record.state not in model.state_names:
            raise ReplayError(f"{where}: state {record.state!r} is not a via point of the map")
        if not record.accepted:
            continue
        command = record.command
        try:
            if isinstance(command, Subgoal):
                model.state_index(command.target)
            elif isinstance(command, ActionCommand | Discourage):
                option_index(model, command.option)
        except (KeyError, CommandError) as err:
            message = err.args[0] if err.args else err
            raise ReplayError(f"{where}: an accepted command names {message}") from None


def replay_session(log_path: str | Path) -> ReplayResult:
    """Replay the session whose command log is ``log_path``; a log or record that does not
    hold up raises :class:`ReplayError` naming the file and line."""
    log_path = Path(log_path)
    if log_path.is_dir():  # the session's folder
        log_path = log_path / LOG_NAME
    if not log_path.is_file():
        raise ReplayError(
            f"{log_path}: no such command log (give a live session's {LOG_NAME}, or its folder)"
        )
    record_path = log_path.parent / SESSION_NAME
    session = _session_record(record_path)
    if session.get("task", "navigation") != "navigation":
        raise ConfigError(
            f"{record_path} is a {session['task']} session: its episodes ran in PyBullet, "
            "which ugrl replay does not rerun (see docs/live.md); only navigation sessions replay"
        )
    config = load_config(log_path.parent / session["config"])
    # the records the session had written when it saved session.json, or more (an episode
    # cut short by a stop): a log cut, emptied or edited below that is named here
    records, _head = read_log_extending(log_path, session["log_records"], session["log_head"])
    try:
        sequence = [MapConfig.model_validate(m) for m in session["maps"]] or [config.map]
    except ValidationError as err:
        raise ReplayError(f"{record_path}: 'maps': {err.errors()[0]['msg']}") from None
    episodes = session["episodes"]
    # the map of each episode, and of the one a stop cut short (the session's current map)
    current = session.get("map", 0)
    if type(current) is not int or not 0 <= current < len(sequence):
        raise ReplayError(f"{record_path}: 'map' must be the index of the session's map")
    on_map = [e["map"] for e in episodes] + [current]
    setups: list[Setup] = []

    def setup_of(index: int) -> Setup:
        """Map ``index``'s setup, built when the session built it: after the episodes before
        it, its learner carried from the previous map's (:meth:`LiveSession.next_map`)."""
        while len(setups) <= index:
            built = next_map_setup(config, sequence[len(setups)], setups[-1] if setups else None)
            mine = [r for r in records if on_map[min(r.episode, len(episodes))] == len(setups)]
            _check_references(built.model, mine, log_path)
            setups.append(built)
        return setups[index]

    setup_of(0)
    for line, record in enumerate(records, start=1):
        if record.episode > len(episodes):  # len(episodes): the one cut short by a stop
            raise ReplayError(
                f"{log_path}:{line}: episode {record.episode}, but the session ran "
                f"{len(episodes)} complete episode(s)"
            )
    user = ReplayUser(records)
    replayed = CommandLog()
    mismatch = None
    for entry in episodes:
        setup = setup_of(entry["map"])
        try:
            run_episode(
                setup.env,
                setup.learner,
                user,
                setup.bias,
                entry["episode"],
                replayed,
                start=entry["start"],
            )
        except CommandError as err:
            raise ReplayError(f"{log_path}: {err}") from None
        if mismatch is None and q_digest(setup.learner) != entry["digest"]:
            mismatch = int(entry["episode"])
    logged = [r for r in records if r.episode < len(episodes)]
    for line, (want, got) in enumerate(zip(logged, replayed.records, strict=False), start=1):
        if want != got:
            raise ReplayError(
                f"{log_path}:{line}: the replay gave {_describe(got)}, the log says "
                f"{_describe(want)}"
            )
    if len(logged) != len(replayed.records):
        line = min(len(logged), len(replayed.records)) + 1
        if len(logged) > len(replayed.records):
            want = logged[line - 1]
            raise ReplayError(
                f"{log_path}:{line}: episode {want.episode} never reached a decision at step "
                f"{want.step} in {want.state!r} (the replay gave no command there)"
            )
        raise ReplayError(
            f"{log_path}: the replay gave {len(replayed.records)} commands, the log holds "
            f"{len(logged)}; records were deleted from its end"
        )
    final = setup_of(current)  # the learner the session saved its digest of
    return ReplayResult(
        len(episodes), len(logged), q_digest(final.learner), session["digest"], mismatch
    )


def _describe(record: CommandRecord) -> str:
    verdict = "accepted" if record.accepted else f"refused ({record.reason})"
    return (
        f"episode {record.episode} step {record.step} in {record.state!r}: "
        f"{command_to_dict(record.command)} {verdict}"
    )


def replay_command(args: argparse.Namespace) -> int:
    result = replay_session(args.log)
    print(f"replayed {result.episodes} episodes with {result.commands} logged commands")
    print(f"Q digest: {result.digest}")
    print(f"recorded: {result.recorded}")
    if result.ok:
        print("OK: the replay reproduces the live session exactly")
        return 0
    where = "" if result.mismatch is None else f" (first at episode {result.mismatch})"
    print(f"MISMATCH: the replay differs from the live session{where}")
    return 1
