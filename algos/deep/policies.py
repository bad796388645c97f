"""Masked, slot-shared Q-networks for :class:`envs.deep_nav.DeepNavEnv` observations.

The option space is ``primitive x via-point slot``. One encoder reads the map tensor
(a small CNN, pooled to a fixed size so any ``grid_size`` works) and every slot's features;
a head shared by all slots scores each slot's primitives. The same weights therefore
score the options of maps with any number of via points (DeepSets-style weight sharing,
Zaheer et al. 2017), which is what lets one agent move to maps it has never seen.

Masking happens inside the network: inapplicable options get ``MASKED_VALUE``, so both the
greedy choice and the bootstrap ``max`` of the target run over applicable options only.
A state with no applicable option (the goal) gets 0 everywhere, as ``algos.bounds.masked_max``.
"""

from __future__ import annotations

import math
import warnings
from typing import Any

import torch as th
from gymnasium import spaces
from stable_baselines3.common.policies import BasePolicy
from stable_baselines3.common.torch_layers import BaseFeaturesExtractor, create_mlp
from stable_baselines3.common.type_aliases import PyTorchObs
from stable_baselines3.dqn.policies import DQNPolicy
from torch import nn
from torch.nn import functional as F

from algos.deep.value_iteration import UNREACHABLE, GraphValueIteration, robot_options

MASKED_VALUE = -1.0e9
"""Value of an inapplicable option: finite, so ``0 * value`` stays 0 (no NaN)."""


def apply_mask(q: th.Tensor, mask: th.Tensor) -> th.Tensor:
    """``q`` where ``mask``, else ``MASKED_VALUE``; all 0 in a row with no applicable option."""
    allowed = mask > 0.5
    masked = th.where(allowed, q, th.full_like(q, MASKED_VALUE))
    return th.where(allowed.any(dim=-1, keepdim=True), masked, th.zeros_like(q))


class DeepNavExtractor(BaseFeaturesExtractor):
    """Per-slot embeddings ``(batch, max_via, features_dim)`` of a DeepNav observation.

    :param map_dim: size of the CNN's map embedding, broadcast to every slot.
    :param channels: conv channels of the two stride-2 layers.
    :param graph_rounds: rounds of message passing over the option graph when the
        observation has a ``graph`` key (``DeepNavEnv(option_graph=True)``) or an ``edges``
        key (``option_graph="sparse"``): slot ``i`` aggregates ``W h_j`` over the slots ``j``
        it has an option to, once per edge feature (applicability, duration), so
        ``graph_rounds`` hops of reachability reach every slot (0: none, as with the
        value-iteration prior, which reaches every hop itself). Both observations give the
        same embeddings (to float rounding): batched matmuls over the dense graph, scatter
        sums over the edge list (``O(E F)`` a round).
    :param grid_encoder: read the map tensor with the CNN; ``False`` leaves the map embedding
        out (the option graph then carries the topology), about 2x faster per batch.

    With an observation key ``paths`` (``DeepNavEnv(option_paths=True)``), each slot's input
    also has the path features of the robot's options to it, so a critic or the reward net
    can score an option by how its path looks (:mod:`envs.path_features`).

    With the sparse graph and no message passing (:attr:`selects`), each slot's embedding
    depends on its own inputs alone, so :meth:`forward` embeds only the slots the robot has an
    option to (``chosen``): on a floor of 256 via points a few dozen of them, not 256.
    """

    def __init__(
        self,
        observation_space: spaces.Dict,
        features_dim: int = 64,
        map_dim: int = 64,
        channels: tuple[int, int] = (16, 32),
        graph_rounds: int = 4,
        grid_encoder: bool = True,
    ) -> None:
        super().__init__(observation_space, features_dim)
        grid_shape = observation_space["grid"].shape
        slot_shape = observation_space["slots"].shape
        assert grid_shape is not None and slot_shape is not None
        # a uint8 grid (envs.deep_nav.GRID_SCALE) is scaled back to [0, 1] here, so every
        # caller (SB3, the reward net, a command's observation) may pass it as is
        grid_space = observation_space["grid"]
        self.grid_scale = 1.0 / 255.0 if str(grid_space.dtype) == "uint8" else 1.0
        c1, c2 = channels
        map_dim = map_dim if grid_encoder else 0
        self.cnn: nn.Module | None = None
        if grid_encoder:
            self.cnn = nn.Sequential(
                nn.Conv2d(grid_shape[0], c1, 3, stride=2, padding=1),
                nn.ReLU(),
                nn.Conv2d(c1, c2, 3, stride=2, padding=1),
                nn.ReLU(),
                nn.AdaptiveAvgPool2d(4),
                nn.Flatten(),
                nn.Linear(c2 * 16, map_dim),
                nn.ReLU(),
            )
        n_feat = slot_shape[1]
        paths_shape = getattr(observation_space.spaces.get("paths"), "shape", None)
        self.n_path_features = 0 if paths_shape is None else int(paths_shape[-1])
        world_shape = getattr(observation_space.spaces.get("world"), "shape", None)
        mask_shape = observation_space["action_mask"].shape
        assert mask_shape is not None
        self.n_primitives = int(mask_shape[0]) // int(slot_shape[0])
        # the world features (envs.deep_nav.EDGE_WORLD_FEATURES) of the robot's options to
        # each slot: a row of the dense graph's, or one per option of the edge list (sparse)
        self.n_world_features = 0
        if world_shape is not None and "edges" in observation_space.spaces:
            self.n_world_features = self.n_primitives * int(world_shape[-1])
        elif world_shape is not None:
            self.n_world_features = int(world_shape[-1]) // slot_shape[0]
        # slot features, the robot's own slot features, the robot's options to the slot
        # (their path features, when observed: what a rule over paths reads), the map
        self.slot_mlp = nn.Sequential(
            nn.Linear(
                2 * n_feat + self.n_path_features + self.n_world_features + map_dim, features_dim
            ),
            nn.ReLU(),
            nn.Linear(features_dim, features_dim),
            nn.ReLU(),
        )
        graph_space = observation_space.spaces.get("graph")
        self.sparse = "edges" in observation_space.spaces
        observed = graph_space is not None or self.sparse
        self.graph_rounds = graph_rounds if observed else 0
        if observed and self.graph_rounds:
            n_edge = 2 * self.n_primitives  # applicable, duration
            dense = graph_space is not None and str(graph_space.dtype) == "uint8"
            self.graph_scale = 1.0 / 255.0 if dense or self.sparse else 1.0
            self.edge_in = nn.Linear(n_edge * features_dim, features_dim)
            self.node_in = nn.Linear(features_dim, features_dim)
            self.update = nn.Sequential(nn.Linear(2 * features_dim, features_dim), nn.ReLU())

    def message_passing(self, h: th.Tensor, graph: th.Tensor) -> th.Tensor:
        """``graph_rounds`` residual rounds of mean aggregation over the option graph, one
        channel per edge feature (applicable, duration; per primitive): batched matmuls, a
        few ms per batch on one CPU thread (an elementwise max over all slot pairs is ~10x
        slower)."""
        b, k = graph.shape[0], graph.shape[1]
        edges = graph.float().reshape(b, k, k, -1) * self.graph_scale  # (B, i, j, E): i -> j
        n_p = edges.shape[-1] // 2
        degree = edges[..., :n_p].sum(dim=(2, 3)).clamp(min=1.0).unsqueeze(-1)  # (B, K, 1)
        adjacency = edges.permute(0, 3, 1, 2).reshape(-1, k, k)  # (B * E, i, j)
        n_e = edges.shape[-1]
        for _ in range(self.graph_rounds):
            node = self.node_in(h)  # (B, K, F)
            node = node.unsqueeze(1).expand(-1, n_e, -1, -1).reshape(-1, k, node.shape[-1])
            msg = th.bmm(adjacency, node).reshape(b, n_e, k, -1).permute(0, 2, 1, 3)
            msg = msg.reshape(b, k, -1) / degree  # (B, K, E * F)
            h = h + self.update(th.cat([h, self.edge_in(msg)], dim=-1))
        return h

    def edge_message_passing(self, h: th.Tensor, edges: th.Tensor) -> th.Tensor:
        """:meth:`message_passing` over option edge lists ``(B, E, 5)``
        (:data:`envs.deep_nav.EDGE_COLUMNS`): the same sums as sparse-dense products, one
        sparse ``(B K) x (B K)`` matrix per edge feature holding the options that exist,
        so a round costs ``O(E F)``, not ``O(K^2 F)``."""
        b, k, f = h.shape
        n_e = self.edge_in.in_features // f
        n_p = n_e // 2
        adjacency = edge_matrices(edges, n_p, b * k, self.graph_scale, h.dtype)
        count = th.zeros(b * k, dtype=h.dtype, device=h.device)
        for matrix in adjacency[:n_p]:  # options from each slot (applicability entries are 1)
            count = count + (matrix.crow_indices()[1:] - matrix.crow_indices()[:-1]).to(h.dtype)
        degree = count.clamp(min=1.0).reshape(b, k, 1)
        for _ in range(self.graph_rounds):
            node = self.node_in(h).reshape(b * k, f)
            msg = th.stack([th.sparse.mm(matrix, node) for matrix in adjacency], dim=1)
            msg = msg.reshape(b, k, n_e * f) / degree  # (B, K, E * F)
            h = h + self.update(th.cat([h, self.edge_in(msg)], dim=-1))
        return h

    @property
    def reads(self) -> tuple[str, ...]:
        """The observation keys :meth:`forward` and :func:`option_slots` read (the others may
        be left out of a batch)."""
        graph = ("edges",) if self.sparse else ("graph",)
        return (
            "slots",
            "action_mask",
            *(("grid",) if self.cnn is not None else ()),
            *(("paths",) if self.n_path_features else ()),
            *(("world",) if self.n_world_features else ()),
            *(graph if self.graph_rounds or (self.sparse and self.n_world_features) else ()),
        )

    @property
    def selects(self) -> bool:
        """Whether :meth:`forward` embeds the ``chosen`` slots only (sparse graph observed,
        no message passing); dense observations keep every slot, and their numbers."""
        return self.sparse and not self.graph_rounds

    def forward(
        self, observations: dict[str, th.Tensor], chosen: th.Tensor | None = None
    ) -> th.Tensor:
        """``(batch, K, features_dim)`` embeddings; with ``chosen`` (``(batch, K)`` bool,
        needs :attr:`selects`) those of the chosen slots only, ``(n_chosen, features_dim)``."""
        if chosen is not None and not self.selects:
            raise ValueError("chosen slots need the sparse graph and graph_rounds=0")
        slots = observations["slots"]
        k = slots.shape[1]
        robot = (slots * slots[:, :, 7:8]).sum(dim=1, keepdim=True).expand(-1, k, -1)
        parts = [slots, robot]
        if self.n_path_features:
            parts.append(observations["paths"].float())
        if self.n_world_features and self.sparse:
            robot = slots[:, :, 7].argmax(dim=1)  # (B, E, F) per option: the robot's
            world = observations["world"].float()
            own = robot_options(observations["edges"], world, robot, k, self.n_primitives, 0.0)
            parts.append(own.reshape(world.shape[0], k, self.n_world_features))
        elif self.n_world_features:
            world = observations["world"].float()  # (B, i, j * P * F): the robot's row
            own = (world * slots[:, :, 7:8]).sum(dim=1)
            parts.append(own.reshape(world.shape[0], k, self.n_world_features))
        if self.cnn is not None:
            map_emb = self.cnn(observations["grid"].float() * self.grid_scale)
            parts.append(map_emb.unsqueeze(1).expand(-1, k, -1))
        joined = th.cat(parts, dim=-1)
        h = self.slot_mlp(joined if chosen is None else joined[chosen])
        if self.graph_rounds and self.sparse:
            h = self.edge_message_passing(h, observations["edges"])
        elif self.graph_rounds:
            h = self.message_passing(h, observations["graph"])
        return h


def edge_matrices(
    edges: th.Tensor, n_primitives: int, n_slots: int, scale: float, dtype: th.dtype
) -> list[th.Tensor]:
    """The option edge lists ``(B, E, 5)`` of a batch as ``2 * n_primitives`` sparse CSR
    matrices over its ``n_slots = B * K`` slots, in ``GRAPH_FEATURES`` order: the options of
    each primitive (entries 1), then their durations (codes times ``scale``); entry
    ``(b K + i, b K + j)`` for the option ``i -> j`` of row ``b``. The observed edges come
    sorted by source, then target (``envs.deep_nav.MapEncoding``), which is CSR order; other
    edge lists are sorted first."""
    rows, at = th.nonzero(edges[..., 0] > 0, as_tuple=True)
    options = edges[rows, at].long()  # (M, 5): valid, source, target, primitive, code
    k = n_slots // max(edges.shape[0], 1)
    source, target = rows * k + options[:, 1], rows * k + options[:, 2]
    key = source * n_slots + target
    if len(key) > 1 and bool((key[1:] < key[:-1]).any()):
        order = th.argsort(key, stable=True)
        options, source, target = options[order], source[order], target[order]
    matrices: list[th.Tensor] = []
    for feature in range(2 * n_primitives):
        of = options[:, 3] == feature % n_primitives
        values = th.ones(int(of.sum()), dtype=dtype, device=edges.device)
        if feature >= n_primitives:
            values = options[of, 4].to(dtype) * scale
        counts = th.bincount(source[of], minlength=n_slots)
        crow = th.cat([counts.new_zeros(1), counts.cumsum(0)])
        with warnings.catch_warnings():  # "CSR support is in beta": the product is all we use
            warnings.filterwarnings("ignore", "Sparse CSR tensor support is in beta")
            size = (n_slots, n_slots)  # valid by construction: rows counted, columns sorted
            matrix = th.sparse_csr_tensor(crow, target[of], values, size, check_invariants=False)
        matrices.append(matrix)
    return matrices


def slot_head(
    features_dim: int, n_out: int, net_arch: list[int], activation: type[nn.Module]
) -> nn.Sequential:
    return nn.Sequential(*create_mlp(features_dim, n_out, net_arch, activation))


def slots_to_actions(per_slot: th.Tensor) -> th.Tensor:
    """``(batch, K, n_primitives)`` -> ``(batch, n_primitives * K)`` with ``a = p * K + k``."""
    return per_slot.permute(0, 2, 1).reshape(per_slot.shape[0], -1)


def option_slots(encoder: DeepNavExtractor, obs: dict[str, th.Tensor]) -> th.Tensor | None:
    """The slots an encoder embeds (:attr:`DeepNavExtractor.selects`): those with an
    applicable option in ``obs["action_mask"]``, ``(batch, K)``; ``None``: every slot."""
    if not encoder.selects:
        return None
    mask = obs["action_mask"]
    k = obs["slots"].shape[1]
    return (mask.reshape(mask.shape[0], -1, k) > 0.5).any(dim=1)


def head_actions(head: nn.Module, features: th.Tensor, chosen: th.Tensor | None) -> th.Tensor:
    """A slot head's ``(batch, n_primitives * K)`` outputs on ``features`` (those of the
    ``chosen`` slots, or of every slot where ``None``), 0 on slots not chosen: they have no
    applicable option, so masks set or drop them downstream."""
    out = head(features)
    if chosen is not None:
        out = out.new_zeros((*chosen.shape, out.shape[-1])).index_put((chosen,), out)
    return slots_to_actions(out)


SHUT_FEATURE = 2
"""Index of ``door_shut`` in :data:`envs.deep_nav.EDGE_WORLD_FEATURES`."""
SURE = 0.01
"""Failure chance below which an edge counts as sure (what is left after a failure)."""


class EdgeModel(nn.Module):
    """What the plan's durations miss, learned per option from what its path crosses.

    Reads each option's :data:`envs.deep_nav.EDGE_WORLD_FEATURES` (slow fraction, an unseen
    door on it, a door seen shut) and its planned duration ``d``, and predicts three things
    the world makes of it: the duration multiplier when the option arrives (``exp(m)``), the
    chance it does not (``sigmoid(f)``: a shut door), and the time of the turn back then
    (``d * exp(b)``). :meth:`durations` turns them into the effective duration of every
    edge for :class:`GraphValueIteration` (the same value iteration, on corrected edges), so
    a correction learned on one map's rugs and doors applies to every option of every map,
    on every hop of a route. Trained by regression on the options the agent executed
    (:meth:`loss`), never by the critics' TD error; starts as the plan (``m = b = 0``,
    ``sigmoid(f) = 3e-4``).
    """

    FAIL_BIAS = -8.0
    """Initial ``f``: the plan's view that an option always arrives."""

    def __init__(self, n_primitives: int, n_features: int = 3, hidden: int = 32) -> None:
        super().__init__()
        self.n_primitives = n_primitives
        self.n_features = n_features
        self.net = nn.Sequential(
            nn.Linear(n_features + 1, hidden), nn.ReLU(), nn.Linear(hidden, hidden), nn.ReLU()
        )
        self.out = nn.Linear(hidden, 3)
        nn.init.zeros_(self.out.weight)
        with th.no_grad():
            self.out.bias.copy_(th.tensor([0.0, self.FAIL_BIAS, 0.0]))

    def forward(self, features: th.Tensor, planned: th.Tensor) -> th.Tensor:
        """``(..., 3)``: ``m``, ``f``, ``b`` of options with ``features`` ``(..., F)`` and
        normalised planned durations ``planned`` ``(...)``."""
        return self.out(self.net(th.cat([features, planned.unsqueeze(-1)], dim=-1)))

    def planned(self, obs: PyTorchObs) -> tuple[th.Tensor, th.Tensor]:
        """``(applicable, d)`` of every edge: ``(B, K, K, P)`` per slot pair of the dense
        graph, or ``(B, E)`` per row of the edge list (``obs["edges"]``); the graph's
        durations, the robot's own options at the slots' full precision."""
        slots = obs["slots"]  # type: ignore[index]
        b, k, p = slots.shape[0], slots.shape[1], self.n_primitives
        robot = slots[:, :, 7].argmax(dim=1)
        own = slots[:, :, 10 + p : 10 + 2 * p]  # (B, K, P): the robot's options to each slot
        if "edges" in obs:
            edges = obs["edges"]  # type: ignore[index]
            applicable = edges[..., 0] > 0
            planned = edges[..., 4].float() / 255.0
            source, target, primitive = (edges[..., c].long() for c in (1, 2, 3))
            robots = applicable & (source == robot.unsqueeze(1))
            exact = own[th.arange(b, device=slots.device).unsqueeze(1), target, primitive]
            return applicable, th.where(robots, exact, planned)
        graph = obs["graph"].float().reshape(b, k, k, 2 * p)  # type: ignore[index]
        applicable = graph[..., :p] > 127.0
        planned = graph[..., p:] / 255.0
        planned[th.arange(b, device=slots.device), robot] = own
        return applicable, planned

    def features(self, obs: PyTorchObs) -> th.Tensor:
        """:data:`envs.deep_nav.EDGE_WORLD_FEATURES` of every edge, in :meth:`planned`'s
        layout with the features last."""
        world = obs["world"].float()  # type: ignore[index]
        if "edges" in obs:  # a replay sample's edge list may come without its padding rows
            return world[:, : obs["edges"].shape[1]]  # type: ignore[index]
        b, k = world.shape[0], world.shape[1]
        return world.reshape(b, k, k, self.n_primitives, self.n_features)

    @staticmethod
    def ends(obs: PyTorchObs, values: th.Tensor) -> tuple[th.Tensor, th.Tensor]:
        """Per-slot ``values`` ``(B, K)`` at each edge's source and target, broadcastable
        to :meth:`planned`'s layout."""
        if "edges" in obs:
            edges = obs["edges"]  # type: ignore[index]
            source, target = edges[..., 1].long(), edges[..., 2].long()
            return values.gather(1, source), values.gather(1, target)
        return values[:, :, None, None], values[:, None, :, None]

    def durations(self, obs: PyTorchObs, prior: GraphValueIteration) -> th.Tensor:
        """Effective normalised duration of every edge, in :meth:`planned`'s layout
        (``(B, K, K, P)`` or ``(B, E)``; ``inf``: none).

        An edge that may fail (``q = 1 - sigmoid(f)`` it arrives) is worth trying from ``i``
        for ``q g^(d e^m) V(j) + (1 - q) g^(back) V_alt(i)``, ``V`` the values with every
        edge tried once (``g^(d e^m) q``, no fallback), ``V_alt`` with the edges that fail
        with less than :data:`SURE` only (what is left when it fails);
        its effective duration is the one that gives ``g^(d_eff) V(j)`` that value, never
        below ``d e^m``. An edge through a door seen shut is no edge (the plan with that
        door a wall, as the robot sees it). Outside autograd: the critics' TD error does not
        reach this model.
        """
        with th.no_grad():
            applicable, planned = self.planned(obs)
            features = self.features(obs)
            # a door seen shut is a wall: what the robot sees, not a chance to learn
            applicable = applicable & (features[..., SHUT_FEATURE] < 0.5)
            m, f, back = self(features, planned).unbind(-1)
            arrive = planned * m.exp()
            log_fail = F.logsigmoid(f)
            log_arrive = F.logsigmoid(-f)
            goal = obs["slots"][:, :, 8] > 0.5  # type: ignore[index]
            inf = th.full_like(arrive, float("inf"))
            rate = prior.log_rate.exp()
            once = th.where(applicable, arrive - log_arrive / rate, inf)  # tried once, no return
            sure = th.where(applicable & (log_fail < math.log(SURE)), arrive, inf)
            edges = obs.get("edges")  # type: ignore[union-attr]
            log_v = prior.log_values(edges, goal, once)  # (B, K)
            log_alt = prior.log_values(edges, goal, sure)
            alt_source, _ = self.ends(obs, log_alt)
            _, v_target = self.ends(obs, log_v)
            fallback = alt_source - v_target  # V_alt(i) / V(j)
            tried = th.logaddexp(
                log_arrive - rate * arrive,
                log_fail - rate * planned * back.exp() + fallback.clamp(max=-UNREACHABLE),
            )
            effective = th.maximum(arrive, -tried / rate)
            return th.where(applicable, effective, inf)

    def loss(
        self,
        obs: PyTorchObs,
        actions: th.Tensor,
        durations: th.Tensor,
        next_obs: PyTorchObs,
    ) -> th.Tensor:
        """Regression on executed options: ``actions`` ``(B, 1)``, their normalised world
        durations ``(B,)``; arrived when the robot's slot in ``next_obs`` is the target,
        turned back when it is the start."""
        slots = obs["slots"]  # type: ignore[index]
        b, k = slots.shape[0], slots.shape[1]
        rows = th.arange(b, device=slots.device)
        primitive = actions.reshape(-1).long().div(k, rounding_mode="floor")
        target = actions.reshape(-1).long() % k
        robot = slots[:, :, 7].argmax(dim=1)
        after = next_obs["slots"][:, :, 7].argmax(dim=1)  # type: ignore[index]
        if "edges" in obs:  # the executed option's row of the edge list
            edges = obs["edges"]  # type: ignore[index]
            executed = (
                (edges[..., 0] > 0)
                & (edges[..., 1].long() == robot.unsqueeze(1))
                & (edges[..., 2].long() == target.unsqueeze(1))
                & (edges[..., 3].long() == primitive.unsqueeze(1))
            )
            features = self.features(obs)[rows, executed.float().argmax(dim=1)]
        else:
            features = self.features(obs)[rows, robot, target, primitive]
        planned = slots[rows, target, 10 + self.n_primitives + primitive].clamp(min=1e-4)
        m, f, back = self(features, planned).unbind(-1)
        arrived, turned = after == target, after == robot
        ratio = (durations / planned).clamp(min=1e-4).log()
        loss = F.binary_cross_entropy_with_logits(f, (~arrived).float())
        if arrived.any():
            loss = loss + F.mse_loss(m[arrived], ratio[arrived])
        if turned.any():
            loss = loss + F.mse_loss(back[turned], ratio[turned])
        return loss


class SlotQNetwork(BasePolicy):
    """Task critic ``Q_T`` and composite critic ``Q_C`` on one shared encoder, both masked.

    ``forward`` returns the masked ``Q_C`` (what SB3's ``DQN`` machinery and ``predict``
    use); :meth:`q_values` returns ``(Q_T, Q_C)``. With ``value_prior`` (the kwargs of
    :class:`algos.deep.value_iteration.GraphValueIteration`; needs ``obs["graph"]`` or
    ``obs["edges"]``) both
    critics are ``Q_prior * exp(head(features))``: value iteration over the observed option
    graph times a learned relative residual whose last layer starts at zero.
    """

    action_space: spaces.Discrete

    def __init__(
        self,
        observation_space: spaces.Space,
        action_space: spaces.Discrete,
        features_extractor: BaseFeaturesExtractor,
        features_dim: int,
        net_arch: list[int] | None = None,
        activation_fn: type[nn.Module] = nn.ReLU,
        normalize_images: bool = True,
        value_prior: dict[str, Any] | None = None,
    ) -> None:
        super().__init__(
            observation_space,
            action_space,
            features_extractor=features_extractor,
            normalize_images=normalize_images,
        )
        slot_space = observation_space["slots"]  # type: ignore[index]
        self.max_via = int(slot_space.shape[0])
        n_actions = int(action_space.n)
        if n_actions % self.max_via:
            raise ValueError(f"{n_actions} actions are not a multiple of {self.max_via} slots")
        self.n_primitives = n_actions // self.max_via
        self.net_arch = [64] if net_arch is None else net_arch
        self.activation_fn = activation_fn
        self.features_dim = features_dim
        self.task_head = slot_head(features_dim, self.n_primitives, self.net_arch, activation_fn)
        self.comp_head = slot_head(features_dim, self.n_primitives, self.net_arch, activation_fn)
        self.value_prior = value_prior
        self.prior: GraphValueIteration | None = None
        self.edge_model: EdgeModel | None = None
        """The learned per-edge correction of the plan (with ``value_prior`` and an observed
        world, ``obs["world"]``)."""
        if value_prior is not None:
            keys = observation_space.spaces  # type: ignore[attr-defined]
            if "graph" not in keys and "edges" not in keys:
                raise ValueError(
                    "value_prior needs the option graph: env option_graph=True or 'sparse'"
                )
            self.prior = GraphValueIteration(n_primitives=self.n_primitives, **value_prior)
            if "world" in keys:  # per option of the dense graph or of the edge list
                self.edge_model = EdgeModel(self.n_primitives)
            for head in (self.task_head, self.comp_head):
                last = [m for m in head if isinstance(m, nn.Linear)][-1]
                nn.init.zeros_(last.weight)
                nn.init.zeros_(last.bias)

    def q_values(
        self, obs: PyTorchObs, same: th.Tensor | None = None
    ) -> tuple[th.Tensor, th.Tensor]:
        """Masked ``(Q_T, Q_C)``, each ``(batch, n_actions)``; ``same``: the rows' edge-list
        ids where known (a replay sample's ``edge_ids``,
        :class:`algos.deep.buffers.SMDPReplayBufferSamples`), so that the prior finds the
        rows of one map without comparing them."""
        encoder = self.features_extractor
        assert isinstance(obs, dict)
        if isinstance(encoder, DeepNavExtractor):
            # as observed: the encoder reads each key in its own dtype (it scales a uint8 grid
            # itself), where SB3's preprocessing would copy every key, the edge list too, to float
            chosen = option_slots(encoder, obs)
            features = encoder(obs, chosen)
        else:
            chosen, features = None, self.extract_features(obs, encoder)
        mask = obs["action_mask"]
        q_task = head_actions(self.task_head, features, chosen)
        q_comp = head_actions(self.comp_head, features, chosen)
        if self.prior is not None:
            # relative residuals: the bounds, and so the user reward, scale with V_T, and
            # values far from the goal are small, where an additive error would reorder them
            edges = self.edge_model
            durations = None if edges is None else edges.durations(obs, self.prior)
            prior = self.prior(obs, durations, same)
            q_task, q_comp = prior * th.exp(q_task), prior * th.exp(q_comp)
        return apply_mask(q_task, mask), apply_mask(q_comp, mask)

    def forward(self, obs: PyTorchObs) -> th.Tensor:
        return self.q_values(obs)[1]

    def _predict(self, observation: PyTorchObs, deterministic: bool = True) -> th.Tensor:
        return self(observation).argmax(dim=1).reshape(-1)

    def _get_constructor_parameters(self) -> dict[str, Any]:
        data = super()._get_constructor_parameters()
        data.update(
            dict(
                net_arch=self.net_arch,
                features_dim=self.features_dim,
                activation_fn=self.activation_fn,
                features_extractor=self.features_extractor,
                value_prior=self.value_prior,
            )
        )
        return data


class DeepNavQPolicy(DQNPolicy):
    """``DQNPolicy`` whose online and target networks are :class:`SlotQNetwork` s.

    ``net_arch`` is the hidden layers of the per-slot heads; the encoder is
    ``features_extractor_class`` (default :class:`DeepNavExtractor`) with its kwargs;
    ``value_prior`` as in :class:`SlotQNetwork`.
    """

    q_net: SlotQNetwork  # type: ignore[assignment]
    q_net_target: SlotQNetwork  # type: ignore[assignment]

    def __init__(
        self,
        observation_space: spaces.Space,
        action_space: spaces.Discrete,
        lr_schedule: Any,
        net_arch: list[int] | None = None,
        activation_fn: type[nn.Module] = nn.ReLU,
        features_extractor_class: type[BaseFeaturesExtractor] = DeepNavExtractor,
        features_extractor_kwargs: dict[str, Any] | None = None,
        normalize_images: bool = False,
        optimizer_class: type[th.optim.Optimizer] = th.optim.Adam,
        optimizer_kwargs: dict[str, Any] | None = None,
        value_prior: dict[str, Any] | None = None,
    ) -> None:
        self.value_prior = value_prior
        if optimizer_kwargs is None and optimizer_class is th.optim.Adam:
            # many small tensors: one multi-tensor update, the same numbers as one per tensor
            optimizer_kwargs = {"foreach": True}
        super().__init__(
            observation_space,
            action_space,
            lr_schedule,
            net_arch=[64] if net_arch is None else net_arch,
            activation_fn=activation_fn,
            features_extractor_class=features_extractor_class,
            features_extractor_kwargs=features_extractor_kwargs,
            normalize_images=normalize_images,
            optimizer_class=optimizer_class,
            optimizer_kwargs=optimizer_kwargs,
        )

    def make_q_net(self) -> SlotQNetwork:  # type: ignore[override]
        net_args = self._update_features_extractor(self.net_args, features_extractor=None)
        return SlotQNetwork(**net_args, value_prior=self.value_prior).to(self.device)

    def _get_constructor_parameters(self) -> dict[str, Any]:
        return {**super()._get_constructor_parameters(), "value_prior": self.value_prior}
