"""A replay buffer that stores each option's duration and returns ``gamma ** tau``.

SMDP Q-learning (Bradtke & Duff 1995) discounts an option of duration ``tau`` by
``gamma ** tau``; the task reward arrives when the option ends, so it is worth
``gamma ** tau * r`` at the option's start (``envs.smdp.OptionModel.task_reward``). SB3 2.9's
``ReplayBufferSamples.discounts`` replaces ``gamma`` in ``DQN.train`` when present, so a buffer
that returns

* ``rewards = gamma ** tau * r_T`` (the raw ``r_T`` is what is stored), and
* ``discounts = gamma ** tau``

gives the target ``gamma**tau * r_T + (1 - done) * gamma**tau * max_a' Q(s', a')`` from
SB3's own update, and the same from :class:`algos.deep.smdp_dqn.SMDPDQN`'s two-critic update.
``tau`` is read from ``infos[i]["duration"]`` in :meth:`add`, before the parent advances ``pos``.

Observation keys that are a function of the map alone (:data:`SHARED_KEYS`: the sparse option
graph, ``obs["edges"]``, the same in every state of a map) are stored once per distinct value
(``shared``) and each transition keeps its index: a map of 256 via points has ~160 KB of
edges, which a plain buffer would copy twice into every transition. A sample carries them cut
to the longest of its rows' values without their padding (:func:`used_rows`: trailing
all-zero rows, ``obs["edges"]`` rows that are no option), ``s`` and ``s'`` alike, so a batch
that is copied, concatenated and searched moves the options, not ``max_edges`` rows.
"""

from __future__ import annotations

from typing import Any, NamedTuple

import numpy as np
import torch as th
from gymnasium import spaces
from stable_baselines3.common.buffers import DictReplayBuffer
from stable_baselines3.common.type_aliases import TensorDict
from stable_baselines3.common.vec_env import VecNormalize

SHARED_KEYS: tuple[str, ...] = ("edges",)
"""Observation keys stored once per distinct value (``SMDPReplayBuffer.shared``)."""


def used_rows(values: np.ndarray) -> int:
    """Rows of ``values`` (an observation's value of a :data:`SHARED_KEYS` key) up to its last
    row that is not all zero: the rest is padding."""
    used = np.flatnonzero(values.reshape(len(values), -1).any(axis=1))
    return int(used[-1]) + 1 if used.size else 0


def pad_rows(values: th.Tensor, rows: int) -> th.Tensor:
    """``(batch, n, ...)`` values of a :data:`SHARED_KEYS` key with zero rows appended up to
    ``rows`` (what the buffer's samples cut off), to join observations of the full size."""
    if values.shape[1] >= rows:
        return values
    tail = values.new_zeros((values.shape[0], rows - values.shape[1], *values.shape[2:]))
    return th.cat([values, tail], dim=1)


class SMDPReplayBufferSamples(NamedTuple):
    """SB3's ``DictReplayBufferSamples`` (the same fields, in its order), and the sampled
    rows' indices of their edge lists in ``SMDPReplayBuffer.shared["edges"]``: rows with one
    index hold one edge list, so the prior finds the rows of one map without reading them
    (:func:`algos.deep.value_iteration.first_equal_rows`)."""

    observations: TensorDict
    actions: th.Tensor
    next_observations: TensorDict
    dones: th.Tensor
    rewards: th.Tensor
    discounts: th.Tensor | None = None
    edge_ids: th.Tensor | None = None
    """``(batch,)`` of ``observations["edges"]``; ``None`` without a sparse graph."""
    next_edge_ids: th.Tensor | None = None
    """``(batch,)`` of ``next_observations["edges"]``."""


class SMDPReplayBuffer(DictReplayBuffer):
    """``DictReplayBuffer`` plus per-transition durations.

    :param gamma: discount per unit of time.
    :param default_duration: ``tau`` used when an info carries no ``"duration"`` (an
        env that is not an SMDP); ``None`` (default) makes a missing duration an error.

    ``observations[key]`` of a :data:`SHARED_KEYS` key holds ``(buffer_size, n_envs, 1)``
    int32 indices into ``shared[key]`` (its distinct values, in the order first stored);
    samples carry the values themselves, without the padding rows that every sampled value
    has (:func:`used_rows`; :func:`pad_rows` restores the observed size).
    """

    def __init__(
        self,
        buffer_size: int,
        observation_space: spaces.Dict,
        action_space: spaces.Space,
        device: th.device | str = "auto",
        n_envs: int = 1,
        optimize_memory_usage: bool = False,
        handle_timeout_termination: bool = True,
        gamma: float = 0.99,
        default_duration: float | None = None,
    ) -> None:
        self.shared_spaces = {
            k: observation_space[k] for k in SHARED_KEYS if k in observation_space.spaces
        }
        stored = spaces.Dict(
            {
                key: spaces.Box(0, np.iinfo(np.int32).max, (1,), np.int32)
                if key in self.shared_spaces
                else space
                for key, space in observation_space.spaces.items()
            }
        )
        super().__init__(
            buffer_size,
            stored,
            action_space,
            device=device,
            n_envs=n_envs,
            optimize_memory_usage=optimize_memory_usage,
            handle_timeout_termination=handle_timeout_termination,
        )
        if not 0.0 < gamma < 1.0:
            raise ValueError(f"gamma must be in (0, 1), got {gamma}")
        self.gamma = gamma
        self.default_duration = default_duration
        self.durations = np.zeros((self.buffer_size, self.n_envs), dtype=np.float32)
        self.shared: dict[str, np.ndarray] = {
            key: np.zeros((0, *space.shape), dtype=space.dtype)  # type: ignore[misc]
            for key, space in self.shared_spaces.items()
        }
        self._shared_index: dict[str, dict[bytes, int]] = {k: {} for k in self.shared_spaces}
        self._shared_rows: dict[str, np.ndarray] = {
            k: np.zeros(0, dtype=np.int64) for k in self.shared_spaces
        }
        """:func:`used_rows` of each value of ``shared[key]``."""
        self._last: dict[str, np.ndarray] = {
            k: np.full(self.n_envs, -1, dtype=np.int64) for k in self.shared_spaces
        }
        """The index each env's last value had: a map's states share it, so most values are
        compared with one stored value, not hashed."""

    def set_shared(self, key: str, values: np.ndarray) -> None:
        """Replace ``shared[key]`` (a checkpoint's), reindexing its values."""
        self.shared[key] = np.ascontiguousarray(values)
        self._shared_index[key] = {row.tobytes(): i for i, row in enumerate(self.shared[key])}
        self._shared_rows[key] = np.array([used_rows(v) for v in self.shared[key]], np.int64)
        self._last[key][:] = -1

    def _intern(self, key: str, values: np.ndarray) -> np.ndarray:
        """``(n_envs, 1)`` indices of ``values`` (one per env) in ``shared[key]``, adding the
        values not stored yet."""
        index, last = self._shared_index[key], self._last[key]
        space = self.shared_spaces[key]
        rows = np.ascontiguousarray(values, dtype=space.dtype).reshape(-1, *space.shape)  # type: ignore[misc]
        out = np.empty((len(rows), 1), dtype=np.int32)
        for i, row in enumerate(rows):
            if last[i] >= 0 and np.array_equal(self.shared[key][last[i]], row):
                out[i] = last[i]
                continue
            found = index.get(row.tobytes())
            if found is None:
                found = index[row.tobytes()] = len(self.shared[key])
                self.shared[key] = np.concatenate([self.shared[key], row[None]])
                self._shared_rows[key] = np.append(self._shared_rows[key], used_rows(row))
            out[i] = last[i] = found
        return out

    def _stored(self, obs: dict[str, np.ndarray]) -> dict[str, np.ndarray]:
        return {k: self._intern(k, v) if k in self.shared else v for k, v in obs.items()}

    def _values(
        self, obs: dict[str, np.ndarray], next_obs: dict[str, np.ndarray]
    ) -> tuple[dict[str, np.ndarray], dict[str, np.ndarray]]:
        """The sampled indices' values of the shared keys, cut to the most rows any of them
        uses (one cut for ``s`` and ``s'``, which are joined for one target pass); ``s'``
        takes ``s``'s array where both index the same values (a transition stays on its map)."""
        obs, next_obs = dict(obs), dict(next_obs)
        for key, values in self.shared.items():
            now, then = obs[key][:, 0], next_obs[key][:, 0]
            rows = max(int(self._shared_rows[key][np.concatenate([now, then])].max()), 1)
            obs[key] = values[:, :rows][now]
            next_obs[key] = obs[key] if np.array_equal(now, then) else values[:, :rows][then]
        return obs, next_obs

    def add(  # type: ignore[override]
        self,
        obs: dict[str, np.ndarray],
        next_obs: dict[str, np.ndarray],
        action: np.ndarray,
        reward: np.ndarray,
        done: np.ndarray,
        infos: list[dict[str, Any]],
    ) -> None:
        taus = []
        for i, info in enumerate(infos):
            tau = info.get("duration", self.default_duration)
            if tau is None:
                raise KeyError(
                    f"SMDPReplayBuffer: info of env {i} has no 'duration'; the env must report "
                    "each option's duration tau (or pass default_duration)"
                )
            taus.append(float(tau))
        self.durations[self.pos] = np.asarray(taus, dtype=np.float32)
        super().add(self._stored(obs), self._stored(next_obs), action, reward, done, infos)

    def _get_samples(  # type: ignore[override]
        self, batch_inds: np.ndarray, env: VecNormalize | None = None
    ) -> SMDPReplayBufferSamples:
        # SB3's buffers draw from the global generator, seeded by set_random_seed
        env_indices = np.random.randint(0, high=self.n_envs, size=(len(batch_inds),))  # noqa: NPY002
        stored = {k: o[batch_inds, env_indices, :] for k, o in self.observations.items()}
        next_stored = {k: o[batch_inds, env_indices, :] for k, o in self.next_observations.items()}
        ids = [
            None if "edges" not in self.shared else th.as_tensor(s["edges"][:, 0], dtype=th.int64)
            for s in (stored, next_stored)
        ]
        values = self._values(stored, next_stored)
        obs_, next_obs_ = (self._normalize_obs(v, env) for v in values)
        assert isinstance(obs_, dict) and isinstance(next_obs_, dict)
        discounts = self.gamma ** self.durations[batch_inds, env_indices].astype(np.float64)
        discounts = discounts.astype(np.float32).reshape(-1, 1)
        raw_reward = self._normalize_reward(
            self.rewards[batch_inds, env_indices].reshape(-1, 1), env
        )
        dones = self.dones[batch_inds, env_indices] * (1 - self.timeouts[batch_inds, env_indices])
        # the sampled observations are fresh arrays (fancy indexing): tensors share them
        tensors = {
            id(o): th.as_tensor(o, device=self.device)
            for o in (*obs_.values(), *next_obs_.values())
        }
        return SMDPReplayBufferSamples(
            observations={key: tensors[id(o)] for key, o in obs_.items()},
            actions=self.to_torch(self.actions[batch_inds, env_indices]),
            next_observations={key: tensors[id(o)] for key, o in next_obs_.items()},
            dones=self.to_torch(dones).reshape(-1, 1),
            rewards=self.to_torch(discounts * raw_reward),
            discounts=self.to_torch(discounts),
            edge_ids=ids[0],
            next_edge_ids=ids[1],
        )
