"""Checkpoints of a deep run that survive a kill at any instant and run no code on load.

Layout: ``<run>/checkpoint/ckpt-<seq>-step-<N>/`` holds

* ``tensors.pt``: every ``state_dict`` of the agent (:meth:`SMDPDQN.get_parameters`: the
  policy with both critics and their targets, its optimizer, the user-reward net and its
  optimizer), read back with ``torch.load(weights_only=True)``;
* ``replay_buffer.npz`` and ``commands.npz``: the replay buffer and the reward net's
  :class:`algos.deep.reward_net.CommandDataset` as plain arrays, read with
  ``numpy.load(allow_pickle=False)``;
* ``state.json``: the run's config and the counters of :data:`COUNTERS`;
* ``manifest.json`` (written last): size and SHA-256 of each file above.

Each checkpoint is written whole into ``.partial-<seq>``, every file and the folder
fsynced, then made current by one ``rename``; only then are older checkpoints removed. A
kill at any write step therefore leaves the previous checkpoint intact (or none, when it was
the first): :func:`latest_checkpoint` ignores partial folders. SB3's own ``model.zip``
cloudpickles part of its ``data`` and its replay buffer is a pickle, so neither is used
here; a file that would need unpickling is refused.

The agent's state is declared, not discovered: :data:`COUNTERS` are saved, the tensors and
arrays above are saved, and :data:`REBUILT` names every other attribute, rebuilt from the
config by :func:`ugrl.deep.build.make_agent`. ``tests/test_deep_checkpoint.py`` fails when
:class:`SMDPDQN` gains an attribute that is in none of them.
"""

from __future__ import annotations

import hashlib
import io
import json
import math
import os
import random
import re
import shutil
from collections.abc import Callable
from pathlib import Path
from typing import Any

import numpy as np
import torch as th
from stable_baselines3.common.callbacks import BaseCallback
from stable_baselines3.common.monitor import Monitor
from stable_baselines3.common.vec_env import DummyVecEnv, VecEnv

from algos.deep.guide import UserGuide
from algos.deep.reward_net import CommandDataset
from algos.deep.smdp_dqn import SMDPDQN
from envs.command_log import GENESIS
from envs.files import UnreadableFileError, read_regular, regular_size
from ugrl.deep.run_config import DeepRunConfig

FORMAT = 2
"""2: ``state.json`` pins the command log (format 1 did not: refused, start the run again)."""
FILES = ("tensors.pt", "replay_buffer.npz", "commands.npz", "state.json")
MANIFEST = "manifest.json"

COUNTERS: tuple[str, ...] = (
    "num_timesteps",
    "_episode_num",
    "_n_updates",
    "_n_calls",
    "exploration_rate",
    "_current_progress_remaining",
    "command_log_records",
    "user_reward_uses",
    "user_reward_clamped",
)
"""Scalar attributes of :class:`SMDPDQN` saved in ``state.json``."""

PINS: tuple[str, ...] = ("command_log_head",)
"""Text attributes of :class:`SMDPDQN` saved in ``state.json``: the chain digest of the last
command log record the checkpoint holds (with ``command_log_records``, the log it pins)."""

MAX_COUNT = 2**53
"""The largest counter a checkpoint may hold (exact in a float; far past any run)."""

MAX_JSON_BYTES = 16 << 20
"""The largest ``manifest.json`` or ``state.json`` read."""

MAX_FILE_BYTES = 1 << 40
"""The largest checkpoint file read (each must also have the size its manifest gives)."""

ZIP_MAGIC = b"PK\x03\x04"
"""How ``torch.save``'s archive begins: any other ``tensors.pt`` (a raw pickle) is refused
before ``torch.load`` sees it."""

SAVED: tuple[str, ...] = (
    "policy",
    "q_net",
    "q_net_target",
    "reward_net",
    "reward_optimizer",
    "replay_buffer",
    "commands",
)
"""Attributes saved as tensors (``tensors.pt``) or arrays (the ``.npz`` files)."""

REBUILT: tuple[str, ...] = (
    # hyperparameters and spaces: make_agent(config) sets them again
    "action_noise", "action_space", "batch_norm_stats", "batch_norm_stats_target",
    "batch_size", "beta", "bounds", "buffer_size", "device", "edge_gradient_steps", "env",
    "exploration_final_eps",
    "exploration_fraction", "exploration_initial_eps", "exploration_schedule", "gamma",
    "gradient_steps", "learning_rate", "learning_starts", "lr_schedule", "max_grad_norm",
    "n_envs", "n_steps", "observation_space", "optimize_memory_usage", "policy_class",
    "policy_kwargs", "replay_buffer_class", "replay_buffer_kwargs", "reward_gradient_steps",
    "reward_learning_rate", "reward_net_kwargs", "sde_sample_freq", "seed",
    "target_update_interval", "tau", "train_freq", "use_sde", "use_sde_at_warmup", "verbose",
    "_stats_window_size",
    # per-process: set by the caller or by SB3's learn() again
    "guide", "tensorboard_log", "_custom_logger", "_logger", "start_time", "_total_timesteps",
    "_num_timesteps_at_start", "_last_obs", "_last_original_obs", "_last_episode_starts",
    "_vec_normalize_env", "ep_info_buffer", "ep_success_buffer",
    # what the reward net is fitted on: a guided run sets them from learner.deep
    # (ugrl.deep.build_guided), a trained run keeps SMDPDQN's defaults
    "command_targets", "silence",
)  # fmt: skip
"""Attributes rebuilt from the config (or per process) rather than saved."""

WRITE_STEPS: tuple[str, ...] = (
    "clean",
    "mkdir",
    *(f"write {name}" for name in FILES),
    f"write {MANIFEST}",
    "fsync folder",
    "rename",
    "fsync parent",
    "retire previous",
)
"""The steps of :func:`save_checkpoint`, in order; :data:`fault_hook` sees each name."""

fault_hook: Callable[[str], None] | None = None
"""Called after each step of :data:`WRITE_STEPS` (tests crash a run there)."""

_NAME = re.compile(r"^ckpt-(\d+)-step-(\d+)$")


class CheckpointError(ValueError):
    """A checkpoint that is missing, incomplete, corrupt or would need unpickling."""


def _reached(step: str) -> None:
    if fault_hook is not None:
        fault_hook(step)


def _sha256(path: Path) -> str:
    digest = hashlib.sha256()
    with open(path, "rb") as handle:
        for block in iter(lambda: handle.read(1 << 20), b""):
            digest.update(block)
    return digest.hexdigest()


def _fsync_dir(folder: Path) -> None:
    fd = os.open(folder, os.O_RDONLY)
    try:
        os.fsync(fd)
    finally:
        os.close(fd)


def _write(path: Path, writer: Callable[[Any], None]) -> None:
    with open(path, "wb") as handle:
        writer(handle)
        handle.flush()
        os.fsync(handle.fileno())


def _json_bytes(data: Any) -> bytes:
    return (json.dumps(data, indent=2, sort_keys=True, allow_nan=False) + "\n").encode()


def _checkpoints(root: Path) -> list[tuple[int, int, Path]]:
    """``(seq, step, folder)`` of every complete checkpoint under ``root``, oldest first."""
    if not root.is_dir():
        return []
    found = []
    for child in root.iterdir():
        match = _NAME.match(child.name)
        if match and child.is_dir():
            found.append((int(match[1]), int(match[2]), child))
    return sorted(found)


def latest_checkpoint(root: Path) -> Path | None:
    """The newest complete checkpoint folder under ``root`` (``None``: there is none)."""
    found = _checkpoints(root)
    return found[-1][2] if found else None


def _buffer_arrays(agent: SMDPDQN) -> dict[str, np.ndarray]:
    buf = agent.replay_buffer
    arrays = {f"observations.{k}": v for k, v in buf.observations.items()}
    arrays |= {f"next_observations.{k}": v for k, v in buf.next_observations.items()}
    arrays |= {
        "actions": buf.actions,
        "rewards": buf.rewards,
        "dones": buf.dones,
        "timeouts": buf.timeouts,
        "durations": buf.durations,
    }
    # the values of the keys stored once (the sparse option graph): as many as were met
    arrays |= {f"shared.{k}": v for k, v in buf.shared.items()}
    return arrays


def _savez(handle: Any, arrays: dict[str, Any]) -> None:
    np.savez(handle, **arrays)


def _rng_state() -> dict[str, Any]:
    """The global random streams (numpy's legacy one, Python's, torch's CPU one) as JSON."""
    name, keys, pos, has_gauss, gauss = np.random.get_state(legacy=True)  # noqa: NPY002
    version, internal, gauss_next = random.getstate()
    return {
        "numpy": [name, np.asarray(keys).tolist(), pos, has_gauss, gauss],
        "python": [version, list(internal), gauss_next],
        "torch": th.get_rng_state().tolist(),
    }


def _set_rng_state(state: dict[str, Any]) -> None:
    name, keys, pos, has_gauss, gauss = state["numpy"]
    np.random.set_state((name, np.array(keys, dtype=np.uint32), pos, has_gauss, gauss))  # noqa: NPY002
    version, internal, gauss_next = state["python"]
    random.setstate((version, tuple(internal), gauss_next))
    th.set_rng_state(th.tensor(state["torch"], dtype=th.uint8))


def _runtime_state(agent: SMDPDQN) -> dict[str, Any]:
    """What a run is doing between two samples, beyond the agent's tensors and counters: the
    random streams, each env's episode in progress, and the guide's (user's) state. With it
    a resumed run goes on exactly as the stopped one would have (see :func:`load_checkpoint`)."""
    vec = agent.get_env()
    assert vec is not None
    guide = agent.guide
    return {
        "rng": _rng_state(),
        "envs": vec.env_method("runtime_state"),
        "episode_starts": [bool(x) for x in np.asarray(agent._last_episode_starts).reshape(-1)],
        "guide": guide.runtime_state() if isinstance(guide, UserGuide) else None,
    }


def _restore_runtime(agent: SMDPDQN, runtime: dict[str, Any]) -> None:
    """Put the agent's envs back into their episodes (no reset: SB3's ``learn`` goes on from
    ``_last_obs``) and the random streams where they were; the guide: :func:`restore_guide`."""
    vec = agent.get_env()
    if not isinstance(vec, DummyVecEnv):
        raise ValueError(f"resume needs the run's DummyVecEnv, got {type(vec).__name__}")
    envs, starts = runtime["envs"], runtime["episode_starts"]
    if not (isinstance(envs, list) and len(envs) == vec.num_envs == len(starts)):
        raise ValueError(f"runtime state of {len(envs)} envs, the run has {vec.num_envs}")
    for i, (wrapped, state) in enumerate(zip(vec.envs, envs, strict=True)):
        inner = wrapped.unwrapped
        inner.set_runtime_state(state)  # type: ignore[attr-defined]
        vec._save_obs(i, inner.encode())  # type: ignore[attr-defined]
        if isinstance(wrapped, Monitor):
            wrapped.needs_reset = False  # the episode goes on
    agent._last_obs = vec._obs_from_buf()  # type: ignore[assignment]  # a dict space: a dict
    agent._last_episode_starts = np.array([bool(s) for s in starts])
    _set_rng_state(runtime["rng"])


def restore_guide(guide: UserGuide, folder: Path) -> None:
    """Give ``guide`` the state the checkpoint ``folder`` (loaded just before) saved of the
    run's guide: episode numbers, queued routes, the user's random stream. A run saved
    without a user leaves ``guide`` as it is."""
    state = _read_json(folder / "state.json").get("runtime", {}).get("guide")
    if state is not None:
        try:
            guide.set_runtime_state(state)
        except (KeyError, TypeError, ValueError) as err:
            raise CheckpointError(f"checkpoint {folder}: bad guide state ({err})") from None


def save_checkpoint(agent: SMDPDQN, root: Path, config: DeepRunConfig) -> Path:
    """Write a new checkpoint of ``agent`` (trained from ``config``) under ``root`` and make
    it current atomically; returns its folder. See the module docstring for the steps."""
    root.mkdir(parents=True, exist_ok=True)
    for stale in root.glob(".partial-*"):  # a write killed before its rename
        shutil.rmtree(stale, ignore_errors=True)
    _reached("clean")
    previous = _checkpoints(root)
    seq = previous[-1][0] + 1 if previous else 1
    partial = root / f".partial-{seq}"
    partial.mkdir()
    _reached("mkdir")
    _write(partial / "tensors.pt", lambda f: th.save(agent.get_parameters(), f))
    _reached("write tensors.pt")
    _write(partial / "replay_buffer.npz", lambda f: _savez(f, _buffer_arrays(agent)))
    _reached("write replay_buffer.npz")
    commands = agent.commands.state_dict()
    arrays = {f"observations.{k}": v for k, v in commands["observations"].items()}
    arrays["counts"] = commands["counts"]
    _write(partial / "commands.npz", lambda f: _savez(f, arrays))
    _reached("write commands.npz")
    state = {
        "format": FORMAT,
        "config": json.loads(config.model_dump_json()),
        "counters": {name: getattr(agent, name) for name in COUNTERS},
        "pins": {name: getattr(agent, name) for name in PINS},
        "replay_buffer": {"pos": agent.replay_buffer.pos, "full": agent.replay_buffer.full},
        "commands": {"n_commands": commands["n_commands"]},
        "runtime": _runtime_state(agent),
    }
    _write(partial / "state.json", lambda f: f.write(_json_bytes(state)))
    _reached("write state.json")
    files = {
        name: {"sha256": _sha256(partial / name), "bytes": (partial / name).stat().st_size}
        for name in FILES
    }
    manifest = {"format": FORMAT, "num_timesteps": agent.num_timesteps, "files": files}
    _write(partial / MANIFEST, lambda f: f.write(_json_bytes(manifest)))
    _reached(f"write {MANIFEST}")
    _fsync_dir(partial)
    _reached("fsync folder")
    final = root / f"ckpt-{seq}-step-{agent.num_timesteps}"
    os.rename(partial, final)
    _reached("rename")
    _fsync_dir(root)
    _reached("fsync parent")
    for old_seq, _step, folder in previous:
        retired = root / f".partial-retired-{old_seq}"  # never mistaken for a checkpoint
        os.rename(folder, retired)
        shutil.rmtree(retired, ignore_errors=True)
    _reached("retire previous")
    return final


def _read_json(path: Path) -> dict[str, Any]:
    def finite(text: str) -> float:
        value = float(text)
        if not math.isfinite(value):
            raise ValueError(f"non-finite number {text}")
        return value

    def refuse(text: str) -> float:
        raise ValueError(f"non-finite number {text}")

    text = read_regular(path, MAX_JSON_BYTES, path.name).decode("utf-8")
    try:
        data = json.loads(text, parse_float=finite, parse_constant=refuse)
    except RecursionError:
        raise ValueError("nested too deeply") from None
    if not isinstance(data, dict):
        raise ValueError("not a JSON object")
    return data


def _verify(folder: Path) -> dict[str, Any]:
    """The folder's ``state.json`` after checking the manifest, the file set and the hashes."""
    try:
        manifest = _read_json(folder / MANIFEST)
        files = manifest["files"]
        if manifest.get("format") != FORMAT or not isinstance(files, dict):
            raise ValueError(f"format {manifest.get('format')!r}, expected {FORMAT}")
    except (ValueError, KeyError, TypeError) as err:
        raise CheckpointError(f"checkpoint {folder}: unreadable {MANIFEST} ({err})") from None
    present = {p.name for p in folder.iterdir()} - {MANIFEST}
    if present != set(FILES) or set(files) != set(FILES):
        raise CheckpointError(
            f"checkpoint {folder}: holds {sorted(present)}, its manifest lists {sorted(files)}; "
            f"expected exactly {list(FILES)} (a file of another format, e.g. a pickle, is "
            "refused)"
        )
    for name in FILES:
        entry = files[name]
        size = entry.get("bytes") if isinstance(entry, dict) else None
        if isinstance(size, bool) or not isinstance(size, int):
            raise CheckpointError(f"checkpoint {folder}: {MANIFEST} gives no size of {name}")
        try:  # before hashing: a link to /dev/zero would be read for ever
            actual = regular_size(folder / name, MAX_FILE_BYTES, "the file")
        except UnreadableFileError as err:
            raise CheckpointError(f"checkpoint {folder}: {err}") from None
        if actual != size:
            raise CheckpointError(
                f"checkpoint {folder}: {name} is corrupt ({actual} bytes, {MANIFEST} says {size})"
            )
        if _sha256(folder / name) != entry.get("sha256"):
            raise CheckpointError(
                f"checkpoint {folder}: {name} is corrupt (its SHA-256 does not match {MANIFEST})"
            )
    try:
        return _read_json(folder / "state.json")
    except ValueError as err:
        raise CheckpointError(f"checkpoint {folder}: unreadable state.json ({err})") from None


def _load_npz(path: Path) -> dict[str, np.ndarray]:
    try:
        with np.load(path, allow_pickle=False) as data:
            arrays = {key: data[key] for key in data.files}
    except ValueError as err:  # object arrays need pickle: refused
        raise CheckpointError(f"{path}: refused ({err})") from None
    for key, array in arrays.items():
        if array.dtype.kind in "fc" and not np.isfinite(array).all():
            raise CheckpointError(f"{path}: {key} holds NaN or infinite values")
    return arrays


def _load_tensors(path: Path) -> dict[str, Any]:
    """``tensors.pt`` as plain tensors, every float of them finite; anything else refused."""
    data = read_regular(path, MAX_FILE_BYTES, path.name)
    if not data.startswith(ZIP_MAGIC):
        raise CheckpointError(f"{path}: refused, it is not a torch.save archive (a raw pickle?)")
    try:
        params = th.load(io.BytesIO(data), map_location="cpu", weights_only=True)
    except Exception as err:  # weights_only refuses any pickled code
        raise CheckpointError(
            f"{path}: refused, it is not plain tensors ({type(err).__name__})"
        ) from None
    _check_finite(params, path, "")
    return params


def _check_finite(value: Any, path: Path, where: str) -> None:
    """Refuse a NaN or infinite weight anywhere in ``value`` (nested dicts and lists)."""
    if isinstance(value, th.Tensor):
        if value.is_floating_point() and not bool(th.isfinite(value).all()):
            raise CheckpointError(f"{path}: {where or 'a tensor'} holds NaN or infinite values")
    elif isinstance(value, dict):
        for key, item in value.items():
            _check_finite(item, path, f"{where}.{key}" if where else str(key))
    elif isinstance(value, list | tuple):
        for i, item in enumerate(value):
            _check_finite(item, path, f"{where}[{i}]")
    elif isinstance(value, float) and not math.isfinite(value):
        raise CheckpointError(f"{path}: {where} is {value}")


def _check_counters(counters: Any, pins: Any, step: int | None) -> None:
    """The counters mean a run: whole numbers from 0 to :data:`MAX_COUNT` (the folder's step
    for ``num_timesteps``), an exploration rate in [0, 1], a pinned log digest."""
    if not isinstance(counters, dict) or set(counters) != set(COUNTERS):
        got = sorted(counters) if isinstance(counters, dict) else counters
        raise ValueError(f"counters {got!r}, expected {sorted(COUNTERS)}")
    for name, value in counters.items():
        if isinstance(value, bool) or not isinstance(value, int | float):
            raise ValueError(f"counter {name} is {value!r}, not a number")
        if isinstance(value, int) and not 0 <= value <= MAX_COUNT:
            raise ValueError(f"counter {name} is {value}, not between 0 and 2**53")
    if not 0.0 <= counters["exploration_rate"] <= 1.0:
        raise ValueError(f"exploration_rate is {counters['exploration_rate']}, not in [0, 1]")
    if step is not None and counters["num_timesteps"] != step:
        raise ValueError(f"num_timesteps is {counters['num_timesteps']}, the folder says {step}")
    head = pins.get("command_log_head") if isinstance(pins, dict) else None
    if not (isinstance(head, str) and len(head) == len(GENESIS)):
        raise ValueError(f"pins.command_log_head is {head!r}, not a SHA-256 digest")


def _restore_arrays(agent: SMDPDQN, folder: Path, state: dict[str, Any]) -> None:
    buf = agent.replay_buffer
    arrays = _load_npz(folder / "replay_buffer.npz")
    expected = _buffer_arrays(agent)
    if set(arrays) != set(expected):
        raise CheckpointError(
            f"{folder / 'replay_buffer.npz'}: arrays {sorted(arrays)}, expected {sorted(expected)}"
        )
    for key, target in expected.items():
        shape = arrays[key].shape[key.startswith("shared.") :]  # shared: any number of values
        if shape != target.shape[key.startswith("shared.") :] or arrays[key].dtype != target.dtype:
            raise CheckpointError(
                f"{folder / 'replay_buffer.npz'}: {key} is {arrays[key].dtype}"
                f"{list(arrays[key].shape)}, the config gives {target.dtype}{list(target.shape)}"
            )
        if key.startswith("shared."):
            buf.set_shared(key.split(".", 1)[1], arrays[key])
        else:
            target[...] = arrays[key]
    for key, values in buf.shared.items():
        for stored in (buf.observations[key], buf.next_observations[key]):
            if stored.size and not 0 <= stored.min() <= stored.max() < max(len(values), 1):
                raise CheckpointError(
                    f"{folder / 'replay_buffer.npz'}: observations.{key} index a value "
                    f"outside the {len(values)} of shared.{key}"
                )
    pos, full = state["replay_buffer"]["pos"], state["replay_buffer"]["full"]
    if not (isinstance(pos, int) and 0 <= pos < buf.buffer_size and isinstance(full, bool)):
        raise CheckpointError(f"{folder / 'state.json'}: bad replay_buffer {pos=} {full=}")
    buf.pos, buf.full = pos, full
    commands = _load_npz(folder / "commands.npz")
    observations = {key.split(".", 1)[1]: value for key, value in commands.items() if "." in key}
    agent.commands = CommandDataset.from_state_dict(
        {
            "observations": observations,
            "counts": commands["counts"],
            "n_commands": int(state["commands"]["n_commands"]),
        }
    )


def pinned_log(folder: Path) -> tuple[int, str]:
    """``(records, head)`` of the command log the checkpoint ``folder`` was written with:
    the count of its records whose commands the agent holds and the chain digest of the
    last one (:func:`envs.command_log.read_log_extending` checks a log against them)."""
    state = _verify(folder)
    match = _NAME.match(folder.name)
    try:
        _check_counters(state.get("counters"), state.get("pins"), int(match[2]) if match else None)
    except ValueError as err:
        raise CheckpointError(f"checkpoint {folder}: cannot load ({err})") from None
    return int(state["counters"]["command_log_records"]), str(state["pins"]["command_log_head"])


def load_checkpoint(
    root: Path, env: VecEnv | None = None, resume: bool = False, acting: bool = False
) -> SMDPDQN:
    """Verify and load the newest complete checkpoint under ``root`` (a run folder, its
    ``checkpoint`` folder, or one checkpoint's folder). The agent is built from the config
    saved with it, on ``env`` (default: a new env of that config). With ``resume`` (``env``
    then holds the run's own maps) the envs' episodes in progress and the random streams are
    restored too, so training goes on as if it had never stopped. With ``acting`` only the
    weights and counters are loaded, into an agent with a one-transition replay buffer and no
    reward data: enough to act greedily, and ``env`` may then have other caps (``max_via``,
    ``max_edges``) than the run, since no weight's shape depends on them (``docs/deep.md``)."""
    from ugrl.deep.build import make_agent, make_vec_env
    from ugrl.deep.run_config import train_maps_of

    if (root / "checkpoint").is_dir():  # a run folder
        root = root / "checkpoint"
    folder = root if (root / MANIFEST).exists() else latest_checkpoint(root)
    if folder is None:
        raise CheckpointError(f"{root} holds no complete checkpoint")
    state = _verify(folder)
    try:
        config = DeepRunConfig.model_validate(state["config"])
        counters, pins = state["counters"], state.get("pins")
        match = _NAME.match(folder.name)
        _check_counters(counters, pins, int(match[2]) if match else None)
        params = _load_tensors(folder / "tensors.pt")
        if acting and resume:
            raise ValueError("an acting agent (no replay buffer) cannot resume training")
        if env is None:
            env = make_vec_env(config, train_maps_of(config))
        built = config
        if acting:  # no transition is stored: the run's buffer would be allocated for nothing
            built = config.model_copy(
                update={"agent": config.agent.model_copy(update={"buffer_size": 1})}
            )
        agent = make_agent(built, env)
        agent.set_parameters(params, exact_match=True, device="cpu")
        if not acting:
            _restore_arrays(agent, folder, state)
        for name, value in counters.items():
            kind = type(getattr(agent, name))
            if kind is int and not isinstance(value, int):
                raise ValueError(f"counter {name} is {value!r}, not an integer")
            setattr(agent, name, kind(value))
        for name in PINS:
            setattr(agent, name, state["pins"][name])  # checked by _check_counters
        if resume:
            _restore_runtime(agent, state["runtime"])
    except CheckpointError:
        raise
    except Exception as err:  # a checkpoint that does not fit its own config
        raise CheckpointError(
            f"checkpoint {folder}: cannot load ({type(err).__name__}: {err})"
        ) from None
    return agent


class CheckpointCallback(BaseCallback):
    """A checkpoint every ``every`` env steps and at the end of training.

    Saved when a rollout starts, not in ``_on_step``: SB3 calls ``on_step`` after counting a
    step but before storing its transition and counting its call, so a checkpoint taken there
    held ``_n_calls`` and the buffer one transition short, which each resume then lost. At the
    start of a rollout every transition collected is stored and trained on."""

    def __init__(self, root: Path, every: int, config: DeepRunConfig) -> None:
        super().__init__()
        self.root = root
        self.every = every
        self.config = config
        self._last = 0

    def _on_training_start(self) -> None:
        self._last = self.num_timesteps

    def _on_rollout_start(self) -> None:
        if self.num_timesteps - self._last >= self.every:
            save_checkpoint(self.model, self.root, self.config)  # type: ignore[arg-type]
            self._last = self.num_timesteps

    def _on_step(self) -> bool:
        return True

    def _on_training_end(self) -> None:
        save_checkpoint(self.model, self.root, self.config)  # type: ignore[arg-type]
