"""``ugrl train``: one deep run, from config to checkpoints (CleanRL order).

A run lives in ``<train.out>/<name>/seed<k>`` where ``name`` is ``train.run_name`` or the
config file's stem, so two configs never share a folder. The folder is locked for the run's
lifetime (a second ``ugrl train`` on it stops at once, naming the holder's PID), a
``--resume`` whose config differs from the run's is refused before anything is written,
and a run killed before its first checkpoint starts again from step 0.
"""

from __future__ import annotations

import contextlib
import fcntl
import json
import os
import shlex
import sys
from collections.abc import Iterator
from pathlib import Path
from typing import Any

import yaml
from stable_baselines3.common.callbacks import CallbackList
from stable_baselines3.common.utils import set_random_seed

from algos.deep.guide import MapCommandLog, UserGuide, replay_command_log
from algos.deep.smdp_dqn import SMDPDQN
from envs.command_log import (
    CommandLogError,
    drop_torn_line,
    read_command_log,
    read_log_extending,
)
from ugrl.config import ConfigError
from ugrl.deep.build import make_agent, make_env, make_user, make_vec_env, set_torch_threads
from ugrl.deep.callbacks import GreedyEvalCallback, NavMetricsCallback
from ugrl.deep.checkpoint import (
    CheckpointCallback,
    CheckpointError,
    latest_checkpoint,
    load_checkpoint,
    pinned_log,
    restore_guide,
)
from ugrl.deep.run_config import DeepRunConfig, train_maps_of
from ugrl.experiments.common import write_text

DEFAULT_NAME = "deepnav"
"""The run name when neither ``train.run_name`` nor a config file names it."""

RESUMABLE_KEYS = (
    ("train", "total_timesteps"),
    ("train", "checkpoint_every"),
    ("train", "log_interval"),
    ("train", "progress_bar"),
    ("train", "progress_lines"),
    ("train", "torch_threads"),
    ("user",),
    ("evaluate",),
)
"""Config keys ``--resume`` may change: how long and how verbosely to go on, who guides it
and how it is evaluated; everything else defines the run."""


class RunLockedError(ValueError):
    """The run folder is held by another live ``ugrl train``."""


def run_dir(config: DeepRunConfig, source: str | Path | None = None) -> Path:
    """``<train.out>/<train.run_name or the stem of source>/seed<seed>``."""
    name = config.train.run_name or (Path(source).stem if source is not None else DEFAULT_NAME)
    return config.train.out / name / f"seed{config.seed}"


@contextlib.contextmanager
def run_lock(folder: Path) -> Iterator[None]:
    """Hold ``folder/.lock`` exclusively (``flock``: released by the OS if the process dies)."""
    folder.mkdir(parents=True, exist_ok=True)
    path = folder / ".lock"
    fd = os.open(path, os.O_RDWR | os.O_CREAT, 0o666)
    try:
        try:
            fcntl.flock(fd, fcntl.LOCK_EX | fcntl.LOCK_NB)
        except BlockingIOError:
            holder = os.pread(fd, 64, 0).decode("ascii", "replace").strip() or "unknown"
            raise RunLockedError(
                f"{folder} is in use by another ugrl train (PID {holder}); wait for it to end "
                "or give this run another train.run_name"
            ) from None
        os.ftruncate(fd, 0)
        os.pwrite(fd, f"{os.getpid()}\n".encode(), 0)
        yield
    finally:
        os.close(fd)


def _flat(data: Any, prefix: tuple[str, ...] = ()) -> dict[tuple[str, ...], Any]:
    if isinstance(data, dict):
        out: dict[tuple[str, ...], Any] = {}
        for key, value in data.items():
            out |= _flat(value, (*prefix, str(key)))
        return out
    return {prefix: data}


def config_differences(saved: dict[str, Any], new: dict[str, Any]) -> list[str]:
    """Dotted keys whose values differ between two configs, except :data:`RESUMABLE_KEYS`."""
    a, b = _flat(saved), _flat(new)
    return sorted(
        ".".join(key)
        for key in set(a) | set(b)
        if a.get(key) != b.get(key) and not any(key[: len(r)] == r for r in RESUMABLE_KEYS)
    )


def _config_data(config: DeepRunConfig) -> dict[str, Any]:
    data: dict[str, Any] = json.loads(config.model_dump_json())
    return data


def _check_resumable(folder: Path, config: DeepRunConfig) -> None:
    path = folder / "config.yaml"
    if not path.is_file():
        return
    try:
        saved = yaml.safe_load(path.read_text(encoding="utf-8"))
    except (OSError, yaml.YAMLError) as err:
        raise ConfigError(f"cannot read the run's config {path}: {err}") from None
    differences = config_differences(saved if isinstance(saved, dict) else {}, _config_data(config))
    if differences:
        raise ConfigError(
            f"--resume: this config differs from the run in {folder} in {', '.join(differences)}; "
            f"only {', '.join('.'.join(k) for k in RESUMABLE_KEYS)} may change on resume "
            "(nothing was written)"
        )


def _read_log(log_path: Path, drop_torn: bool) -> None:
    """Verify the run's command log before resuming; a torn last line is dropped only when
    asked."""
    if not log_path.is_file():
        return
    try:
        read_command_log(log_path)
    except CommandLogError as err:
        if not err.torn:
            raise
        if not drop_torn:
            raise CommandLogError(
                f"{err}; rerun with --drop-torn-line to drop exactly that line",
                err.path,
                err.line,
                torn=True,
            ) from None
        line = drop_torn_line(log_path)
        print(f"dropped the torn line {log_path}:{line}", file=sys.stderr)


def train(
    config: DeepRunConfig,
    resume: bool = False,
    argv: list[str] | None = None,
    source: str | Path | None = None,
    drop_torn_line: bool = False,
) -> SMDPDQN:
    """Train (or ``resume``) the run of ``config`` (read from ``source``, which names the run
    folder: :func:`run_dir`); returns the trained agent."""
    folder = run_dir(config, source)
    with run_lock(folder):
        return _train_locked(config, folder, resume, argv, drop_torn_line)


def _train_locked(
    config: DeepRunConfig, folder: Path, resume: bool, argv: list[str] | None, drop_torn: bool
) -> SMDPDQN:
    ckpt = folder / "checkpoint"
    latest = latest_checkpoint(ckpt)
    log_path = folder / "commands.jsonl"
    if not resume and latest is not None:
        raise CheckpointError(
            f"{folder} already holds a run (checkpoint {latest.name}); pass --resume to "
            "continue it, or give this run another train.run_name"
        )
    if resume and latest is not None:
        _check_resumable(folder, config)
        _read_log(log_path, drop_torn)
        read_log_extending(log_path, *pinned_log(latest))  # the log the checkpoint saw, or more
    elif resume:
        print(f"{folder} has no complete checkpoint: starting from step 0", file=sys.stderr)
    set_torch_threads(config)
    config_text = yaml.safe_dump(_config_data(config), sort_keys=False)
    write_text(folder / "config.yaml", config_text)
    write_text(folder / "command.txt", shlex.join(argv or sys.argv) + "\n")
    maps = train_maps_of(config)
    env = make_vec_env(config, maps)
    set_random_seed(config.seed)
    if latest is not None:
        agent = load_checkpoint(ckpt, env, resume=True)
        agent.tensorboard_log = str(folder / "tb")
        # commands logged after the checkpoint would otherwise be lost from the reward net
        replay_command_log(agent, make_env(config, maps), log_path)
    else:
        agent = make_agent(config, env, tensorboard_log=str(folder / "tb"))
        if log_path.exists():  # a log of a run that never checkpointed: kept, not continued
            os.replace(log_path, log_path.with_suffix(".jsonl.stale"))
    user = make_user(config.user, config.seed)
    if user is not None:
        agent.guide = UserGuide(user, env, MapCommandLog(log_path), agent._episode_num)
        if latest is not None:
            restore_guide(agent.guide, latest)
    remaining = config.train.total_timesteps - agent.num_timesteps
    if remaining <= 0:
        return agent
    callbacks = CallbackList(
        [
            NavMetricsCallback(config.agent.gamma, config_text),
            GreedyEvalCallback(
                make_env(config, maps, random_start=False),
                config.evaluate.eval_every,
                echo=config.train.progress_lines,
            ),
            CheckpointCallback(ckpt, config.train.checkpoint_every, config),
        ]
    )
    agent.learn(
        remaining,
        callback=callbacks,
        log_interval=config.train.log_interval,
        tb_log_name="SMDPDQN",
        reset_num_timesteps=latest is None,
        progress_bar=config.train.progress_bar,
    )
    return agent
