"""The command log: one JSON object per line, chained, appended durably, read strictly.

Each record names the episode and decision index at which a command was given, the state
the robot was in, the command, whether it was carried out (with the reason if not), and
optionally the map (deep runs train on several). Each record also carries ``prev``, the
SHA-256 of the previous line (:data:`GENESIS` for the first), so a deleted, duplicated,
reordered or edited record breaks the chain and :func:`read_command_log` names it by
``file:line``. Every append is one ``write`` of a whole line, flushed and fsync'ed: a crash
loses at most the line being written, which the reader reports as a torn last line
(:func:`drop_torn_line` removes exactly that line).

The schema is exact: ``episode`` and ``step`` are non-negative integers (not ``"1"``, not
``1.9``, not ``true``), ``accepted`` is a JSON boolean, strings are strings, numbers are
finite, and no other key is allowed.
"""

from __future__ import annotations

import hashlib
import json
import math
import os
import re
from dataclasses import dataclass
from pathlib import Path
from typing import Any

from envs.files import UnreadableFileError, read_regular
from envs.user_commands import Command, CommandError, command_from_dict, command_to_dict

GENESIS = "0" * 64
"""``prev`` of a log's first record."""

_KEYS = {"episode", "step", "state", "command", "accepted", "reason", "prev"}
_OPTIONAL = {"map"}
_HEX = re.compile(r"^[0-9a-f]{64}$")


class CommandLogError(CommandError):
    """A log that breaks the schema or the chain; ``line`` is the 1-based line it names and
    ``torn`` says it is an unterminated last line (a crash mid-write)."""

    def __init__(self, message: str, path: Path, line: int, torn: bool = False) -> None:
        super().__init__(message)
        self.path = path
        self.line = line
        self.torn = torn


def strict_json(text: str) -> Any:
    """``json.loads`` that refuses ``NaN``, ``Infinity`` and numbers that overflow a float
    (``1e400``), so a value that reaches a learner is always finite."""

    def finite(token: str) -> float:
        value = float(token)
        if not math.isfinite(value):
            raise ValueError(f"number {token} is out of range")
        return value

    def refuse(token: str) -> Any:
        raise ValueError(f"{token} is not a number JSON allows")

    return json.loads(text, parse_float=finite, parse_constant=refuse)


MAX_LOG_BYTES = 1 << 30
"""The largest command log read (a person gives a few commands a second: years of them)."""


def line_digest(line: str) -> str:
    """SHA-256 of one log line (without its newline): the next record's ``prev``."""
    return hashlib.sha256(line.encode("utf-8")).hexdigest()


@dataclass(frozen=True)
class CommandRecord:
    episode: int
    step: int
    state: str
    command: Command
    accepted: bool
    reason: str = ""
    map: str | None = None
    """The map the command was given on (deep runs; ``None``: the run's only map)."""

    def to_json(self, prev: str = GENESIS) -> str:
        """The record as one log line, chained to the line whose digest is ``prev``."""
        data: dict[str, Any] = {
            "episode": self.episode,
            "step": self.step,
            "state": self.state,
            "command": command_to_dict(self.command),
            "accepted": self.accepted,
            "reason": self.reason,
            "prev": prev,
        }
        if self.map is not None:
            data["map"] = self.map
        return json.dumps(data, sort_keys=True, allow_nan=False)


def _count(data: dict[str, Any], key: str) -> int:
    value = data[key]
    if isinstance(value, bool) or not isinstance(value, int) or value < 0:
        raise ValueError(f"{key} must be a non-negative integer, got {value!r}")
    return value


def _text(data: dict[str, Any], key: str, empty: bool = False) -> str:
    value = data[key]
    if not isinstance(value, str) or (not empty and not value):
        raise ValueError(f"{key} must be a {'' if empty else 'non-empty '}string, got {value!r}")
    return value


def parse_record(line: str) -> tuple[CommandRecord, str]:
    """One log line as ``(record, prev)``; ``ValueError`` names what breaks the schema."""
    try:
        data = strict_json(line)
    except RecursionError:
        raise ValueError("nested too deeply") from None
    if not isinstance(data, dict):
        raise ValueError(f"a record is a JSON object, got {type(data).__name__}")
    missing = sorted(_KEYS - set(data))
    unknown = sorted(set(data) - _KEYS - _OPTIONAL)
    if missing or unknown:
        raise ValueError(
            "; ".join(
                ([f"missing key(s) {missing}"] if missing else [])
                + ([f"unknown key(s) {unknown}"] if unknown else [])
            )
        )
    if not isinstance(data["accepted"], bool):
        raise ValueError(f"accepted must be true or false, got {data['accepted']!r}")
    if not isinstance(data["command"], dict):
        raise ValueError(f"command must be an object, got {data['command']!r}")
    prev = _text(data, "prev")
    if not _HEX.match(prev):
        raise ValueError(f"prev must be 64 lowercase hex digits, got {prev!r}")
    record = CommandRecord(
        episode=_count(data, "episode"),
        step=_count(data, "step"),
        state=_text(data, "state"),
        command=command_from_dict(data["command"]),
        accepted=data["accepted"],
        reason=_text(data, "reason", empty=True),
        map=_text(data, "map") if "map" in data else None,
    )
    return record, prev


def _read(path: Path) -> tuple[list[CommandRecord], list[str]]:
    """The records of a log and its chain digests: ``heads[i]`` after ``i`` records (so
    ``heads[-1]`` is the ``prev`` its next record must carry)."""
    try:
        raw = read_regular(path, MAX_LOG_BYTES, "the command log")
    except UnreadableFileError as err:
        raise CommandError(str(err)) from None
    try:
        text = raw.decode("utf-8")
    except UnicodeDecodeError as err:
        at = raw[: err.start].count(b"\n") + 1
        raise CommandLogError(f"{path}:{at}: not UTF-8 text", path, at) from None
    lines = text.split("\n")
    torn = lines.pop()  # "" when the log ends with a newline
    records: list[CommandRecord] = []
    heads = [GENESIS]
    for number, line in enumerate(lines, start=1):
        try:
            record, prev = parse_record(line)
        except (ValueError, TypeError) as err:
            raise CommandLogError(
                f"{path}:{number}: malformed command record: {err}", path, number
            ) from None
        if prev != heads[-1]:
            where = (
                "records before it were deleted"
                if number == 1
                else f"line {number - 1} was edited, or a record was deleted, duplicated or "
                "moved here"
            )
            raise CommandLogError(
                f"{path}:{number}: the log's chain is broken (prev does not match the "
                f"previous record: {where})",
                path,
                number,
            )
        records.append(record)
        heads.append(line_digest(line))
    if torn:
        number = len(lines) + 1
        raise CommandLogError(
            f"{path}:{number}: torn last line (no newline: the writer was stopped mid-write); "
            "it holds no complete record and can be dropped",
            path,
            number,
            torn=True,
        )
    return records, heads


def read_command_log(path: str | Path) -> list[CommandRecord]:
    """Read and verify a log: every line against the schema and the chain. Any problem
    raises :class:`CommandLogError` naming the file and line."""
    return _read(Path(path))[0]


def read_log_extending(
    path: str | Path, records: int, head: str
) -> tuple[list[CommandRecord], str]:
    """Read and verify a log that must extend a pinned one: its first ``records`` records end
    in the chain digest ``head`` (what a checkpoint or a session saw). Returns the records
    and the log's own head. A missing file counts as an empty log. A log cut below the pin,
    emptied, deleted or with a pinned record edited raises :class:`CommandLogError`."""
    path = Path(path)
    found, heads = _read(path) if path.exists() else ([], [GENESIS])
    if len(found) < records:
        state = "is missing" if not path.exists() else f"holds {len(found)} record(s)"
        raise CommandLogError(
            f"{path}: the log {state}, but {records} record(s) of it were already used "
            "(it was cut, emptied or deleted); restore the log",
            path,
            len(found) + 1,
        )
    if heads[records] != head:
        raise CommandLogError(
            f"{path}:{records}: the log's records up to this line differ from the ones already "
            "used (a record was edited or the log replaced); restore the log",
            path,
            records,
        )
    return found, heads[-1]


def drop_torn_line(path: str | Path) -> int:
    """Remove a torn last line (only that: the rest must be a valid log); returns its line
    number. A log without a torn line raises :class:`CommandLogError` unchanged."""
    path = Path(path)
    try:
        _read(path)
    except CommandLogError as err:
        if not err.torn:
            raise
        keep = path.read_bytes().rfind(b"\n") + 1
        with open(path, "r+b") as handle:
            handle.truncate(keep)
            handle.flush()
            os.fsync(handle.fileno())
        _read(path)  # what remains is a valid log
        return err.line
    raise CommandLogError(f"{path}: no torn last line to drop", path, 0)


class CommandLog:
    """Records commands in memory and, when ``path`` is given, appends them to a file.

    An existing file is continued: it is read (and verified) first, so the chain goes on.
    """

    def __init__(self, path: str | Path | None = None) -> None:
        self.path = Path(path) if path is not None else None
        self.records: list[CommandRecord] = []
        self._head = GENESIS
        if self.path is not None:
            self.path.parent.mkdir(parents=True, exist_ok=True)
            if self.path.exists():
                self._head = _read(self.path)[1][-1]

    @property
    def head(self) -> str:
        """The chain digest of the last record (:data:`GENESIS` for an empty log)."""
        return self._head

    def append(self, record: CommandRecord) -> None:
        self.records.append(record)
        if self.path is None:
            return
        line = record.to_json(self._head)
        fd = os.open(self.path, os.O_WRONLY | os.O_APPEND | os.O_CREAT, 0o666)
        try:
            os.write(fd, (line + "\n").encode("utf-8"))
            os.fsync(fd)
        finally:
            os.close(fd)
        self._head = line_digest(line)
