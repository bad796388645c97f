"""The learned user reward ``r_U^psi(s, a)`` and the commands it is trained on.

``theory.md`` section 6: the tabular bias (``algos.bias.BiasTable``: ``+(n-1)/n`` on the
commanded option, ``-1/n`` on each other applicable one) becomes a regression target. Every
distinct commanded observation is one "state" of a :class:`CommandDataset` whose bias rows
are computed by ``BiasTable`` itself, so the targets are exactly the tabular ones. The
network's outputs are projected to zero sum over the applicable options of each state
(``out - mean_applicable(out)``, 0 on masked options), so the zero-sum property holds for
every state, commanded or not, and a command shifts the reward of similar states through
the shared weights. The last layer starts at zero: with no commands, ``r_U = 0``.

The clamp to ``[l, u]`` is not here: it needs the task critic's target network at the
moment the reward is used (``SMDPDQN.compute_targets``).
"""

from __future__ import annotations

import hashlib
from typing import Any

import numpy as np
import torch as th
from gymnasium import spaces
from torch import nn

from algos.bias import BiasTable
from algos.deep.buffers import SHARED_KEYS, pad_rows, used_rows
from algos.deep.policies import DeepNavExtractor, head_actions, option_slots, slot_head
from algos.deep.value_iteration import first_equal_rows

OBS_KEYS = ("grid", "slots", "action_mask")
OPTIONAL_KEYS = ("graph", "edges", "paths", "world")
"""Observation keys kept when present (``DeepNavEnv(option_graph=True or "sparse",
option_paths=True)``, and ``world`` with ``world_channels`` and an option graph)."""


def _keys(obs: Any) -> tuple[str, ...]:
    return OBS_KEYS + tuple(k for k in OPTIONAL_KEYS if k in obs)


def _row_keys(batch: Any, keys: tuple[str, ...]) -> list[bytes]:
    """The dataset's key of every observation of a batch: its values as float32 bytes, so a
    uint8 grid and the same grid as a float tensor (a replay sample) are the same state; a
    key that is the map's (:data:`algos.deep.buffers.SHARED_KEYS`, the edge list) by the
    SHA-256 digest of its integers, one per distinct row (:func:`_digests`)."""
    arrays = [
        np.ascontiguousarray(np.asarray(batch[k]), dtype=np.float32)
        for k in keys
        if k not in SHARED_KEYS
    ]
    digests = [_digests(np.asarray(batch[k])) for k in keys if k in SHARED_KEYS]
    return [
        b"".join([*(a[i].tobytes() for a in arrays), *(d[i] for d in digests)])
        for i in range(len(arrays[0]))
    ]


def _digests(values: np.ndarray) -> list[bytes]:
    """SHA-256 of each row's integers (int64) without its padding rows
    (:func:`algos.deep.buffers.used_rows`: an observation and a replay sample, which is cut,
    are the same state), hashed once per distinct row: the states of a map share it, and a
    replayed batch holds few maps."""
    rows = np.ascontiguousarray(values)
    first = first_equal_rows(rows, np.zeros((len(rows), 0), dtype=bool))
    digests: dict[int, bytes] = {}
    for b in np.unique(first):
        whole = np.ascontiguousarray(rows[b, : used_rows(rows[b])], dtype=np.int64)
        digests[int(b)] = hashlib.sha256(whole.tobytes()).digest()
    return [digests[int(b)] for b in first]


def _key(obs: Any, keys: tuple[str, ...]) -> bytes:
    """:func:`_row_keys` of one observation."""
    return _row_keys({k: np.asarray(obs[k])[None] for k in keys}, keys)[0]


def zero_sum(values: th.Tensor, mask: th.Tensor) -> th.Tensor:
    """Subtract the mean over applicable options; 0 on inapplicable ones."""
    allowed = (mask > 0.5).to(values.dtype)
    n = allowed.sum(dim=-1, keepdim=True).clamp(min=1.0)
    mean = (values * allowed).sum(dim=-1, keepdim=True) / n
    return (values - mean) * allowed


class UserRewardNet(nn.Module):
    """``r_U^psi``: a DeepNav encoder and a slot-shared head, zero-sum per state.

    It has no layer that acts differently in training and evaluation (no dropout, no batch
    norm), so the agent never switches its mode between a fit and a use.

    :param features_dim: per-slot embedding size of the encoder.
    :param net_arch: hidden layers of the per-slot head.
    :param encoder_kwargs: more kwargs of its :class:`algos.deep.policies.DeepNavExtractor`
        (``graph_rounds``, ``grid_encoder``, ``map_dim``; default ``map_dim=32``).
    """

    def __init__(
        self,
        observation_space: spaces.Dict,
        features_dim: int = 32,
        net_arch: list[int] | None = None,
        encoder_kwargs: dict[str, Any] | None = None,
    ) -> None:
        super().__init__()
        slots = observation_space["slots"].shape
        mask = observation_space["action_mask"].shape
        assert slots is not None and mask is not None
        self.n_primitives = int(mask[0]) // int(slots[0])
        self.encoder = DeepNavExtractor(
            observation_space,
            features_dim=features_dim,
            **{"map_dim": 32, **(encoder_kwargs or {})},
        )
        self.head = slot_head(features_dim, self.n_primitives, net_arch or [32], nn.ReLU)
        last = self.head[-1]
        assert isinstance(last, nn.Linear)
        nn.init.zeros_(last.weight)
        nn.init.zeros_(last.bias)

    def forward(self, obs: dict[str, th.Tensor]) -> th.Tensor:
        """Raw (unscaled, unclamped) zero-sum user reward, ``(batch, n_actions)``.

        Keys may keep their observation dtypes (uint8 grid and graph, int8 mask): the encoder
        scales what it reads, so no key is copied to float that the encoder does not use."""
        obs = {**obs, "slots": obs["slots"].float()}
        chosen = option_slots(self.encoder, obs)
        raw = head_actions(self.head, self.encoder(obs, chosen), chosen)
        return zero_sum(raw, obs["action_mask"])


class CommandDataset:
    """Distinct commanded observations with their net command counts per option.

    Counts are kept as in ``BiasTable`` (``+1`` encourage, ``-1`` discourage); the bias
    targets are ``BiasTable``'s zero-sum rows.
    """

    def __init__(self) -> None:
        self.observations: dict[str, list[np.ndarray]] = {k: [] for k in OBS_KEYS}
        self.counts: np.ndarray = np.zeros((0, 0), dtype=np.int64)
        self._index: dict[bytes, int] = {}
        self.n_commands = 0
        self._cache: dict[str, Any] = {}
        """``batch`` tensors and ``targets`` until the next command (one fit per train call)."""

    def __len__(self) -> int:
        return len(self._index)

    def add(self, obs: dict[str, np.ndarray], action: int, sign: int) -> None:
        """One command for (``sign=+1``) or against (``-1``) ``action`` in observation ``obs``."""
        mask = np.asarray(obs["action_mask"]).reshape(-1)
        if not mask[action]:
            raise ValueError(f"action {action} is not applicable in the commanded state")
        keys = _keys(obs)
        key = _key(obs, keys)
        if key not in self._index:
            self._index[key] = len(self._index)
            for k in keys:
                self.observations.setdefault(k, []).append(np.array(obs[k]))
            grown = np.zeros((len(self._index), mask.size), dtype=np.int64)
            grown[: self.counts.shape[0], : self.counts.shape[1]] = self.counts
            self.counts = grown
        self.counts[self._index[key], action] += sign
        self.n_commands += 1
        self._cache.clear()

    def masks(self) -> np.ndarray:
        return np.asarray(self.observations["action_mask"], dtype=bool)

    def targets(self) -> np.ndarray:
        """Zero-sum bias rows, computed by :class:`algos.bias.BiasTable`."""
        if "targets" not in self._cache:
            table = BiasTable(self.masks())
            table.counts = self.counts.copy()
            self._cache["targets"] = table.bias()
        return self._cache["targets"]

    def rows_of(self, obs: dict[str, th.Tensor]) -> np.ndarray:
        """The dataset row of each observation of a batch (a replay sample), ``-1`` for an
        observation no command was given in."""
        keys = _keys(obs)
        masks = np.ascontiguousarray(obs["action_mask"].cpu().numpy(), dtype=np.float32)
        if "masks" not in self._cache:
            commanded = np.asarray(self.observations["action_mask"], dtype=np.float32)
            self._cache["masks"] = {m.tobytes() for m in commanded}
        # a state's key holds its mask: only rows with a commanded state's mask can match
        maybe = np.array([m.tobytes() in self._cache["masks"] for m in masks], dtype=bool)
        rows = np.full(len(masks), -1, dtype=np.int64)
        if maybe.any():
            batch = {k: obs[k].cpu().numpy()[maybe] for k in keys}
            rows[maybe] = [self._index.get(key, -1) for key in _row_keys(batch, keys)]
        return rows

    def batch(self, device: th.device | str = "cpu") -> dict[str, th.Tensor]:
        """The commanded observations as tensors, each key in its observation dtype."""
        key = f"batch:{device}"
        if key not in self._cache:
            self._cache[key] = {
                k: th.as_tensor(np.asarray(v), device=device) for k, v in self.observations.items()
            }
        return self._cache[key]

    def state_dict(self) -> dict[str, Any]:
        return {
            "observations": {k: np.asarray(v) for k, v in self.observations.items()},
            "counts": self.counts.copy(),
            "n_commands": self.n_commands,
        }

    @classmethod
    def from_state_dict(cls, state: dict[str, Any]) -> CommandDataset:
        data = cls()
        n = int(state["counts"].shape[0])
        keys = _keys(state["observations"])
        if n:
            rows = _row_keys(state["observations"], keys)
            data._index = {key: i for i, key in enumerate(rows)}
            for k in keys:
                data.observations[k] = [np.array(row) for row in state["observations"][k]]
        counts = np.asarray(state["counts"], dtype=np.int64)
        data.counts = counts.reshape(n, -1) if n else np.zeros((0, 0), dtype=np.int64)
        data.n_commands = int(state["n_commands"])
        return data


SILENCES = ("all", "executed", "accepted")
"""What a visited state no command touched teaches the reward net (:func:`fit_reward_net`)."""

COMMAND_TARGETS = ("row", "commanded")
"""Which options of a commanded state the reward net is fitted on (:func:`fit_reward_net`)."""


def check_fit_targets(silence: str, command_targets: str) -> None:
    """Refuse a ``silence`` not in :data:`SILENCES` or ``command_targets`` not in
    :data:`COMMAND_TARGETS`, naming the setting."""
    if silence not in SILENCES:
        raise ValueError(f"silence must be one of {', '.join(SILENCES)}, got {silence!r}")
    if command_targets not in COMMAND_TARGETS:
        raise ValueError(
            f"command_targets must be one of {', '.join(COMMAND_TARGETS)}, got {command_targets!r}"
        )


def fit_reward_net(
    net: UserRewardNet,
    optimizer: th.optim.Optimizer,
    data: CommandDataset,
    steps: int,
    device: th.device | str = "cpu",
    batch_size: int | None = None,
    visited: dict[str, th.Tensor] | None = None,
    executed: th.Tensor | None = None,
    silence: str = "all",
    command_targets: str = "row",
) -> float:
    """``steps`` steps of MSE to the bias targets on applicable options: full-batch, or on
    ``batch_size`` commanded observations drawn anew each step (``torch``'s generator) once
    the dataset is larger, so a step's cost does not grow with the number of commands.

    ``command_targets`` says which options of a commanded state are fitted: ``"row"``, every
    applicable one, to ``BiasTable``'s zero-sum row (``-(n-1)/n`` on a discouraged option,
    ``+1/n`` on each other one); ``"commanded"``, only the options a command named, to the
    same values: a discourage says that option is bad, not that every other option of its
    state is good (to a rule user, the other options of the rule's kind are not), and the
    other options keep what the commands generalise to (the output stays zero-sum).

    ``visited`` (observations the agent met, e.g. a replay sample) join every step with their
    own targets: the commanded row's, on the same options, where
    :meth:`CommandDataset.rows_of` finds one; elsewhere the user was silent, and ``silence``
    says what that teaches. ``"all"``: 0 on every applicable option, as the tabular bias is 0
    in every state no command touched. ``"executed"``: 0 on the option the agent executed
    there only (``executed``, the sample's network actions, ``(batch,)`` or ``(batch, 1)``):
    a user who watched and said nothing accepted that option, and said nothing of the
    others, which keep what the commanded states generalise to (a rule's dislike of the
    options not taken is not unlearned in every quiet state). ``"accepted"``: the same
    option, one-sided: only ``r_U < 0`` on it is penalised (accepted is not "worth 0": where
    the rule pushes the options not taken below 0, the zero-sum projection lifts the
    accepted ones above it). Without ``visited`` the output outside the commanded states is
    whatever they generalise to."""
    check_fit_targets(silence, command_targets)
    if len(data) == 0 or steps <= 0:
        return 0.0
    # the keys its encoder reads: the edge list of every observation is not copied when no
    # message passing reads it
    all_obs = {k: v for k, v in data.batch(device).items() if k in net.encoder.reads}
    all_target = th.as_tensor(data.targets(), dtype=th.float32, device=device)
    all_weight = all_obs["action_mask"].to(th.float32)
    if command_targets == "commanded":
        all_weight = all_weight * th.as_tensor(data.counts != 0, device=device)
    all_one_sided = th.zeros_like(all_weight, dtype=th.bool)
    if visited is not None:
        seen = {k: visited[k].to(device=device, dtype=all_obs[k].dtype) for k in all_obs}
        # a replay sample's shared keys come without their padding rows (SMDPReplayBuffer)
        seen |= {k: pad_rows(seen[k], all_obs[k].shape[1]) for k in SHARED_KEYS if k in seen}
        rows_seen = th.as_tensor(data.rows_of(visited), device=device)
        commanded = (rows_seen >= 0).unsqueeze(-1)
        seen_target = th.where(
            commanded, all_target[rows_seen.clamp(min=0)], th.zeros((), device=device)
        )
        seen_weight = seen["action_mask"].to(th.float32)
        row_weight = all_weight[rows_seen.clamp(min=0)]
        seen_one_sided = th.zeros_like(seen_weight, dtype=th.bool)
        if silence != "all":
            if executed is None:
                raise ValueError(f"silence {silence!r} needs the visited samples' executed options")
            taken = th.zeros_like(seen_weight).scatter_(
                1, executed.to(device=device, dtype=th.long).reshape(-1, 1), 1.0
            )
            seen_weight = seen_weight * taken
            if silence == "accepted":
                seen_one_sided = ~commanded & (taken > 0)
        seen_weight = th.where(commanded, row_weight, seen_weight)
    loss = th.zeros(())
    for _ in range(steps):
        if batch_size is not None and len(data) > batch_size:
            rows = th.randint(len(data), (batch_size,), device=device)
            obs = {k: v[rows] for k, v in all_obs.items()}
            target, weight = all_target[rows], all_weight[rows]
            one_sided = all_one_sided[rows]
        else:
            obs, target, weight, one_sided = all_obs, all_target, all_weight, all_one_sided
        if visited is not None:
            obs = {k: th.cat([obs[k], seen[k]]) for k in obs}
            target = th.cat([target, seen_target])
            weight = th.cat([weight, seen_weight])
            one_sided = th.cat([one_sided, seen_one_sided])
        pred = net(obs)
        error = th.where(one_sided, (pred - target).clamp(max=0.0), pred - target)
        loss = ((error**2) * weight).sum() / weight.sum().clamp(min=1.0)
        optimizer.zero_grad()
        loss.backward()
        optimizer.step()
    return float(loss.item())
