"""The navigation SMDP encoded for a deep agent: map tensors and a fixed-size option space.

:class:`DeepNavEnv` runs the same option model as :class:`envs.navigation.ViaPointNavEnv`
(one :class:`envs.smdp.OptionModel` per map), but observes the whole map as a tensor and
pads the option space to ``2 * max_via`` (primitive x via-point slot), so one network serves
maps of any size and any number of via points up to ``max_via``. The encoding is documented
in ``docs/deep.md``.
"""

from __future__ import annotations

import functools
import itertools
from collections.abc import Sequence
from dataclasses import dataclass
from pathlib import Path
from typing import Any, Literal

import gymnasium as gym
import numpy as np
from gymnasium import spaces

from envs.maps import GridMap, wall_distance
from envs.navigation import no_option_reason, resolve_map
from envs.path_features import PATH_FEATURES, option_path_features
from envs.sampling import uniform_choice
from envs.smdp import PRIMITIVES, OptionModel, build_option_model
from envs.smdp_values import scaled_task, shortest_durations
from envs.world import World, WorldSettings, check_world

GRID_CHANNELS: tuple[str, ...] = ("obstacle", "via_point", "robot", "goal", "phase")
"""Channels of ``obs["grid"]``, in order."""
ZONE_CHANNEL = "zone"
"""The channel after :data:`GRID_CHANNELS` when the env observes zones (``zone_channel``):
the zone fraction of each block (``GridMap.zones``). Without it the grid keeps the five
channels it had before maps had zones, so older configs and checkpoints load unchanged."""


WORLD_CHANNELS: tuple[str, ...] = ("slow", "door", "door_shut")
"""The channels after those when the env observes the world (``world_channels``): the slow
floor and door fractions of each block (``GridMap.slow``, ``GridMap.doors``), and the door
fraction of the doors the robot has seen shut this episode. Added only then, as the zone
channel is, so configs and checkpoints of maps without slow floor or doors load unchanged."""


EDGE_WORLD_FEATURES: tuple[str, ...] = ("slow", "door", "door_shut")
"""``obs["world"][i, (j * P + p) * 3 + f]`` (``world_channels``, dense ``option_graph``), or
``obs["world"][e, f]`` for the option of row ``e`` of ``obs["edges"]`` (sparse; 0 on padding
rows): of the planned path of option ``p -> j`` from slot ``i``, the fraction of its length on slow
floor, whether it meets a door (:attr:`envs.world.World.meets`) the robot has not seen, and
whether it meets one seen shut. What the deep agent's edge model reads to learn what the
plan's durations miss (``docs/deep.md``, "The world")."""


def grid_channels(zone_channel: bool, world_channels: bool = False) -> tuple[str, ...]:
    """The grid's channels, with or without :data:`ZONE_CHANNEL` and :data:`WORLD_CHANNELS`."""
    return (
        *GRID_CHANNELS,
        *((ZONE_CHANNEL,) if zone_channel else ()),
        *(WORLD_CHANNELS if world_channels else ()),
    )


def channels_of(count: int) -> tuple[str, ...]:
    """The grid's channels from their number (what a saved observation space tells)."""
    for zone, world in itertools.product((False, True), repeat=2):
        if len(channels := grid_channels(zone, world)) == count:
            return channels
    raise ValueError(f"no grid layout has {count} channels")


GRID_SCALE = 255
"""``obs["grid"]`` is uint8 by default: a value ``v`` in [0, 1] is stored as ``round(255 * v)``
(4x smaller replay buffers and checkpoints than float32); networks divide by ``GRID_SCALE``."""
GRID_DTYPES: tuple[str, ...] = ("uint8", "float32")
"""``grid_dtype`` choices: ``"float32"`` gives the same values divided by ``GRID_SCALE``, a
``Box(0, 1)`` that stock SB3 policies flatten as features (a 3-d uint8 box in 0..255 is an
image to SB3, and its NatureCNN does not fit a small grid); ``ugrl/DeepNav-v0`` uses it."""
SLOT_FEATURES: tuple[str, ...] = (
    "valid",
    "row",
    "col",
    "d_row_robot",
    "d_col_robot",
    "d_row_goal",
    "d_col_goal",
    "is_robot",
    "is_goal",
    "phase",
    *(f"applicable_{p}" for p in PRIMITIVES),
    *(f"duration_{p}" for p in PRIMITIVES),
)
"""Columns of ``obs["slots"]``, one row per via-point slot."""
GRAPH_FEATURES: tuple[str, ...] = (
    *(f"applicable_{p}" for p in PRIMITIVES),
    *(f"duration_{p}" for p in PRIMITIVES),
)
"""``obs["graph"][i, j * 4 + f]`` (``option_graph=True``): feature ``f`` of option ``p -> j``
from slot ``i``."""
EDGE_COLUMNS: tuple[str, ...] = ("valid", "source", "target", "primitive", "code")
"""``obs["edges"][e]`` (``option_graph="sparse"``): option ``primitive: source -> target`` of
the graph (slots, ``PRIMITIVES`` index) and its duration over ``option_range / speed`` times
255 (the dense graph's code); ``valid`` is 0 on the padding rows past the map's options.
What :mod:`algos.deep.value_iteration` plans on, the dense graph converted to it."""
OptionGraph = bool | Literal["sparse"]
"""``option_graph``: ``False`` (none), ``True`` (the dense ``obs["graph"]``), ``"sparse"``
(the edge list ``obs["edges"]``, whose size grows with the options, not ``max_via ** 2``)."""
OPTION_GRAPHS: tuple[OptionGraph, ...] = (False, True, "sparse")
EDGES_PER_SLOT = 64
"""Default ``max_edges`` per via-point slot (:func:`default_max_edges`): 32 targets within
``option_range`` of each via point, two primitives each."""


def default_max_edges(max_via: int) -> int:
    """``max_edges`` when none is given: every option of a complete graph up to 33 slots
    (no map a dense graph holds is refused), :data:`EDGES_PER_SLOT` per slot beyond."""
    return min(len(PRIMITIVES) * max_via * (max_via - 1), EDGES_PER_SLOT * max_via)


# ``obs["paths"][j, p * len(PATH_FEATURES) + f]`` (``option_paths=True``): feature ``f``
# (:data:`envs.path_features.PATH_FEATURES`) of the planned path of the robot's option
# ``p -> j``: what a person watching the robot judges an option by.


def downsample_walls(walls: np.ndarray, size: int) -> np.ndarray:
    """Fraction of ``True`` cells (obstacles, or zone cells) in each of ``size x size``
    blocks (nearest cell when upsampling)."""
    rows, cols = walls.shape
    r_edges = np.linspace(0, rows, size + 1)
    c_edges = np.linspace(0, cols, size + 1)
    out = np.zeros((size, size), dtype=np.float32)
    integral = np.pad(walls.astype(np.float64).cumsum(0).cumsum(1), ((1, 0), (1, 0)))
    for i in range(size):
        r0 = int(np.floor(r_edges[i]))
        r1 = max(int(np.ceil(r_edges[i + 1])), r0 + 1)
        for j in range(size):
            c0 = int(np.floor(c_edges[j]))
            c1 = max(int(np.ceil(c_edges[j + 1])), c0 + 1)
            total = integral[r1, c1] - integral[r0, c1] - integral[r1, c0] + integral[r0, c0]
            out[i, j] = total / ((r1 - r0) * (c1 - c0))
    return out


def observation_space(
    max_via: int,
    grid_size: int,
    n_actions: int,
    grid_dtype: str = "uint8",
    option_graph: OptionGraph = False,
    zone_channel: bool = False,
    option_paths: bool = False,
    world_channels: bool = False,
    max_edges: int | None = None,
) -> spaces.Dict:
    """The ``Dict`` space of :meth:`MapEncoding.observe`'s observations over ``n_actions``
    padded actions (every env that observes via-point states through it); ``max_edges``
    (default :func:`default_max_edges`) rows of ``edges`` with ``option_graph="sparse"``."""
    shape = (len(grid_channels(zone_channel, world_channels)), grid_size, grid_size)
    graph = (max_via, max_via * len(GRAPH_FEATURES))
    edges = (default_max_edges(max_via) if max_edges is None else max_edges, len(EDGE_COLUMNS))
    paths = (max_via, len(PRIMITIVES) * len(PATH_FEATURES))
    dense, sparse = option_graph is True, option_graph == "sparse"
    per_option = (max_via, max_via * len(PRIMITIVES) * len(EDGE_WORLD_FEATURES))
    if sparse:  # one row per row of obs["edges"]
        per_option = (edges[0], len(EDGE_WORLD_FEATURES))
    world = world_channels and (dense or sparse)
    return spaces.Dict(
        {
            "grid": spaces.Box(0, GRID_SCALE, shape, np.uint8)
            if grid_dtype == "uint8"
            else spaces.Box(0.0, 1.0, shape, np.float32),
            "slots": spaces.Box(-1.0, 1.0, (max_via, len(SLOT_FEATURES)), np.float32),
            "action_mask": spaces.MultiBinary(n_actions),
            **({"graph": spaces.Box(0, GRID_SCALE, graph, np.uint8)} if dense else {}),
            **(
                {"edges": spaces.Box(0, max(max_via - 1, GRID_SCALE), edges, np.int16)}
                if sparse
                else {}
            ),
            **({"paths": spaces.Box(0.0, 1.0, paths, np.float32)} if option_paths else {}),
            **({"world": spaces.Box(0.0, 1.0, per_option, np.float32)} if world else {}),
        }
    )


def observation_bytes(
    max_via: int,
    grid_size: int = 16,
    option_graph: OptionGraph = "sparse",
    max_edges: int | None = None,
    n_primitives: int = len(PRIMITIVES),
    **space: Any,
) -> dict[str, int]:
    """Bytes of one navigation observation, per key and in ``"total"``, as the env's space
    (:func:`observation_space`; ``space``: its other keywords) and a replay buffer hold it
    (an SB3 ``DictReplayBuffer`` keeps two per transition, the observation and the next)."""
    obs = observation_space(
        max_via,
        grid_size,
        n_primitives * max_via,
        option_graph=option_graph,
        max_edges=max_edges,
        **space,
    )
    sizes = {
        key: int(np.prod(box.shape)) * np.dtype(box.dtype).itemsize  # type: ignore[arg-type]
        for key, box in obs.spaces.items()
    }
    return {**sizes, "total": sum(sizes.values())}


_ENCODINGS: dict[tuple[Any, ...], MapEncoding] = {}
"""``MapEncoding.of`` per option model (by identity: an entry holds its model, so the id
stays its own) and encoding parameters, oldest dropped first past :data:`_ENCODINGS_SIZE`."""
_ENCODINGS_SIZE = 1024
"""As many as ``envs.smdp`` keeps option models: more than any config's maps."""


LOG_VALUE_FLOOR = -80.0
"""``ln V_T`` below which a deep critic cannot hold a task value: the critics compute in
float32, whose normal range ends at ``1.2e-38 = e ** -87.3``, and the learned residual
scales the prior by a few e-folds either way."""


def _check_value_range(gmap: GridMap, model: OptionModel, gamma: float) -> None:
    """Refuse a map whose smallest task value the float32 critics would flush to zero: every
    option there would look alike and the bounds would collapse to 0. The exact solve has no
    such floor (:func:`algos.value_iteration.scaled_task`)."""
    task = scaled_task(model, gamma)
    log_v = np.where(task.reaching, task.log_scale, 0.0)
    worst = int(np.argmin(log_v))
    if log_v[worst] < LOG_VALUE_FLOOR:
        raise ValueError(
            f"map {gmap.name}: the task value from via point {model.state_names[worst]!r} is "
            f"e^{log_v[worst]:.1f}, below the deep critics' float32 range (e^{LOG_VALUE_FLOOR:g});"
            f" use a gamma closer to 1 (now {gamma}) or a faster robot"
        )


class MapEncoding:
    """What the encoding needs of one map, computed once: the map tensor, via-point cells and
    the option graph of ``model`` (a navigation option model over the map's via points).

    :meth:`observe` encodes any state of a task over these via points (the robot's slot,
    the slot it heads for, the task phase), so the navigation env and the retrieval task
    (:mod:`envs.deep_retrieval`) share one encoding.
    """

    def __init__(
        self,
        gmap: GridMap,
        model: OptionModel,
        grid_size: int,
        max_duration: float,
        gamma: float,
        max_via: int,
        zone_channel: bool = False,
        world_channels: bool = False,
        max_edges: int = 0,
        world: World | None = None,
    ) -> None:
        self.gmap = gmap
        self.model = model
        self.gamma = gamma
        self.max_via = max_via
        self.max_edges = max_edges
        _check_value_range(gmap, model, gamma)
        rows, cols = gmap.shape
        cells = np.array([gmap.via_points[n] for n in model.state_names], dtype=np.float64)
        self.cells = cells
        self.norm_pos = cells / np.array([rows - 1, cols - 1], dtype=np.float64)
        self.grid_pos = np.minimum(
            (cells / np.array([rows, cols]) * grid_size).astype(np.int64), grid_size - 1
        )
        self.scale = float(np.hypot(rows, cols))
        self.duration_scale = 1.0 / max_duration
        channels = grid_channels(zone_channel, world_channels)
        base = np.zeros((len(channels), grid_size, grid_size), dtype=np.uint8)
        base[0] = np.round(downsample_walls(gmap.walls, grid_size) * GRID_SCALE).astype(np.uint8)
        if zone_channel:
            zone = downsample_walls(gmap.zones, grid_size)
            base[len(GRID_CHANNELS)] = np.round(zone * GRID_SCALE).astype(np.uint8)
        self.door_blocks: list[np.ndarray] = []
        """Per door (``GridMap.door_groups``): its fraction of each block, for ``door_shut``."""
        if world_channels:
            slow = channels.index("slow")
            base[slow] = np.round(downsample_walls(gmap.slow, grid_size) * GRID_SCALE)
            base[slow + 1] = np.round(downsample_walls(gmap.doors, grid_size) * GRID_SCALE)
            self.door_blocks = [
                downsample_walls(gmap.door_mask([d]), grid_size)
                for d in range(len(gmap.door_groups()))
            ]
        for r, c in self.grid_pos:
            base[1, r, c] = GRID_SCALE
        self.base_grid = base
        # the whole option graph (every slot's options, not only the robot's): what a
        # message-passing encoder needs to see multi-hop reachability (docs/deep.md)
        n, n_p = model.n_states, len(PRIMITIVES)
        mask = model.mask.reshape(n, n_p, n).transpose(0, 2, 1)
        dur = np.minimum(model.duration.reshape(n, n_p, n).transpose(0, 2, 1) / max_duration, 1.0)
        graph = np.zeros((max_via, max_via, 2 * n_p), dtype=np.uint8)
        graph[:n, :n, :n_p] = mask * GRID_SCALE
        graph[:n, :n, n_p:] = np.round(np.where(mask, dur, 0.0) * GRID_SCALE).astype(np.uint8)
        # flattened to (max_via, max_via * 4): a 3-d uint8 box would pass for an image in SB3
        self.graph = graph.reshape(max_via, -1)
        # the same options as an edge list, in the order (source, target, primitive)
        source, target, primitive = np.nonzero(mask)
        codes = graph[source, target, n_p + primitive]
        own = np.stack([np.ones_like(source), source, target, primitive, codes], axis=1)
        self.n_edges = len(own)
        """The map's options: ``obs["edges"]`` rows that are not padding."""
        if max_edges and self.n_edges > max_edges:
            raise ValueError(
                f"{gmap.where()}: map {gmap.name!r} has {self.n_edges} options (edges of the "
                f"option graph), more than max_edges={max_edges}; raise env.max_edges"
            )
        self.edges = np.zeros((max_edges, len(EDGE_COLUMNS)), dtype=np.int16)
        """``obs["edges"]``: the options padded to ``max_edges`` rows (none when 0)."""
        if max_edges:
            self.edges[: self.n_edges] = own
        self.world = world
        """The map's world (``None``: its floor plan), whose option paths ``obs["world"]``
        describes."""
        self.observations: dict[tuple[Any, ...], dict[str, np.ndarray]] = {}
        """Observations already built (``DeepNavEnv.encode``), by the envs sharing this one."""

    @classmethod
    def of(cls, gmap: GridMap, model: OptionModel, **params: Any) -> MapEncoding:
        """``MapEncoding(gmap, model, **params)``, made once and shared: the ``n_envs``
        copies of an env, and every run of a process on the same maps, read one (its arrays
        are never written after it is made; :meth:`observe` copies, and the
        ``observations`` cache only grows)."""
        key = (id(model), gmap.name, *sorted(params.items()))
        if key not in _ENCODINGS:
            if len(_ENCODINGS) >= _ENCODINGS_SIZE:
                _ENCODINGS.pop(next(iter(_ENCODINGS)))
            _ENCODINGS[key] = cls(gmap, model, **params)
        return _ENCODINGS[key]

    @functools.cached_property
    def path_features(self) -> np.ndarray:
        """``(n, n_primitives, n, len(PATH_FEATURES))`` of every option's planned path,
        computed once per map (:func:`envs.path_features.option_path_features`)."""
        features = option_path_features(
            self.model,
            wall_distance(self.gmap.walls),
            1.0 / self.duration_scale,
            self.gmap.zones if self.gmap.has_zone else None,
        )
        features.setflags(write=False)
        return features

    def edge_world(
        self, open_doors: Sequence[int], shut_doors: Sequence[int], sparse: bool = False
    ) -> np.ndarray:
        """``obs["world"]`` (:data:`EDGE_WORLD_FEATURES`) with the doors ``open_doors`` and
        ``shut_doors`` seen (all 0 on a map without a world): per slot pair, or with
        ``sparse`` per row of ``obs["edges"]`` (the same values: the world's features are 0
        off the options)."""
        n, n_p, n_f = self.model.n_states, len(PRIMITIVES), len(EDGE_WORLD_FEATURES)
        out = np.zeros((self.max_via, self.max_via, n_p, n_f), dtype=np.float32)
        if self.world is not None:
            meets = self.world.meets.reshape(n, n_p, n, -1).transpose(0, 2, 1, 3)
            unknown = np.ones(meets.shape[-1], dtype=bool)
            unknown[list(open_doors)] = unknown[list(shut_doors)] = False
            slow = self.world.slow_fraction.reshape(n, n_p, n).transpose(0, 2, 1)
            out[:n, :n, :, 0] = slow
            out[:n, :n, :, 1] = meets[..., unknown].any(axis=-1)
            out[:n, :n, :, 2] = meets[..., list(shut_doors)].any(axis=-1)
        if sparse:
            rows = np.zeros((self.max_edges, n_f), dtype=np.float32)
            _, source, target, primitive, _ = self.edges[: self.n_edges].T
            rows[: self.n_edges] = out[source, target, primitive]
            return rows
        return out.reshape(self.max_via, -1)

    @functools.cached_property
    def shortest(self) -> np.ndarray:
        """Duration of the task-optimal route to ``model.goal`` from every via point (read-only),
        computed once per map: the ``n_envs`` copies of an env share their encodings."""
        shortest = shortest_durations(self.model, self.gamma)
        shortest.setflags(write=False)
        return shortest

    def observe(
        self,
        robot: int,
        goal: int,
        phase: float,
        options: np.ndarray,
        durations: np.ndarray,
        action_mask: np.ndarray,
        grid_dtype: str = "uint8",
        option_graph: OptionGraph = False,
        option_paths: bool = False,
        shut_doors: Sequence[int] = (),
        open_doors: Sequence[int] | None = None,
    ) -> dict[str, np.ndarray]:
        """The observation of the robot at via point ``robot`` heading for ``goal``.

        :param phase: the task phase in [0, 1] (0 throughout navigation).
        :param options: ``(n_primitives, n_via)`` applicability of the robot's navigation
            options; ``durations`` their durations (time units).
        :param action_mask: the applicable padded actions (the env's whole option space).
        :param shut_doors: the doors the robot has seen shut (with ``world_channels``).
        :param open_doors: the doors it has seen open: with them, ``obs["world"]``
            (:meth:`edge_world`; ``None``: no such key).
        """
        n = self.model.n_states
        grid = self.base_grid.copy()
        r, c = self.grid_pos[robot]
        grid[2, r, c] = GRID_SCALE
        gr, gc = self.grid_pos[goal]
        grid[3, gr, gc] = GRID_SCALE
        grid[4] = round(phase * GRID_SCALE)
        if shut_doors:
            shut = sum(self.door_blocks[d] for d in shut_doors)
            grid[-1] = np.round(np.minimum(shut, 1.0) * GRID_SCALE).astype(np.uint8)
        slots = np.zeros((self.max_via, len(SLOT_FEATURES)), dtype=np.float32)
        slots[:n, 0] = 1.0
        slots[:n, 1:3] = self.norm_pos
        slots[:n, 3:5] = (self.cells - self.cells[robot]) / self.scale
        slots[:n, 5:7] = (self.cells - self.cells[goal]) / self.scale
        slots[robot, 7] = 1.0
        slots[goal, 8] = 1.0
        slots[:n, 9] = phase
        n_p = len(PRIMITIVES)
        slots[:n, 10 : 10 + n_p] = options.T
        slots[:n, 10 + n_p : 10 + 2 * n_p] = np.minimum(durations.T * self.duration_scale, 1.0)
        obs: dict[str, np.ndarray] = {
            "grid": grid if grid_dtype == "uint8" else grid / np.float32(GRID_SCALE),
            "slots": np.clip(slots, -1.0, 1.0),
            "action_mask": action_mask.astype(np.int8),
        }
        if option_graph is True:
            obs["graph"] = self.graph.copy()
        elif option_graph == "sparse":
            obs["edges"] = self.edges.copy()
        if option_paths:
            own = self.path_features[robot].transpose(1, 0, 2).reshape(n, -1)
            obs["paths"] = np.zeros((self.max_via, own.shape[1]), dtype=np.float32)
            obs["paths"][:n] = own
        if open_doors is not None:
            obs["world"] = self.edge_world(open_doors, shut_doors, option_graph == "sparse")
        return obs


@dataclass(frozen=True)
class EncodedModel:
    """Every state of one option model as the deep agent observes it: what
    :class:`algos.deep.learner.DeepLearner` needs to act and learn in that model's indices."""

    observations: list[dict[str, np.ndarray]]
    """The observation of each model state."""
    slot_actions: np.ndarray
    """``(n_states, n_actions)``: the padded action of each model option in each state
    (0 where the option is not applicable)."""
    mask: np.ndarray
    """``(n_states, n_actions)`` applicability of the model's options."""
    successors: np.ndarray | None = None
    """``(n_states, n_actions)``: the state each option reaches, where every outcome is
    deterministic (what :func:`algos.composite_plan.plan_composite` plans on); ``None`` when
    some option has several outcomes."""
    goal: int = -1
    """The model's terminal state (with ``successors``)."""

    def stacked(self) -> dict[str, np.ndarray]:
        """The observations as one batch (``(n_states, ...)`` per key, their own dtypes)."""
        return {key: np.stack([o[key] for o in self.observations]) for key in self.observations[0]}


class DeepNavEnv(gym.Env[dict[str, np.ndarray], np.int64]):
    """Via-point navigation observed as map tensors, with a padded option space.

    ## Description
    The navigation SMDP of :class:`envs.navigation.ViaPointNavEnv` (same option model,
    durations and goal-only reward) for agents that must generalise across maps. Each
    episode draws one map from ``maps`` (uniformly, from ``self.np_random``). The robot
    stands at a via point and picks an option ``(primitive, via-point slot)``; the option
    takes ``info["duration"]`` time units, and learners discount by ``gamma ** tau``.

    ## Action Space
    ``Discrete(2 * max_via)``: action ``a`` is primitive ``("harmonic", "line")[a // max_via]``
    towards the via point in slot ``a % max_via`` (slot ``k`` holds the map's ``k``-th via
    point; slots past the map's via-point count are padding and never applicable).
    ``obs["action_mask"]`` and ``action_masks()`` give the applicable options; an
    inapplicable one is refused (the robot stays, ``refusal_duration`` passes, no reward).

    ## Observation Space
    ``Dict``:

    | key | space | meaning |
    |---|---|---|
    | ``grid`` | ``Box(0, 255, (C, G, G), uint8)`` | obstacle, via points, robot, goal, phase |
    |  | | (and zone with ``zone_channel``; slow, door, door_shut with ``world_channels``) |
    |  | or ``Box(0, 1, (C, G, G), float32)`` | the same over 255 (``grid_dtype="float32"``) |
    | ``slots`` | ``Box(-1, 1, (max_via, 14))`` | per via-point slot (``SLOT_FEATURES``) |
    | ``action_mask`` | ``MultiBinary(2 * max_via)`` | applicable options |
    | ``graph`` | ``Box(0, 255, (max_via, 4 max_via), uint8)`` | option graph (``option_graph``) |
    | ``edges`` | ``Box(0, 255, (max_edges, 5), int16)`` | its options as an edge list |
    |  | | (``option_graph="sparse"``, ``EDGE_COLUMNS``) |
    | ``paths`` | ``Box(0, 1, (max_via, 8))`` | its options' path features (``option_paths``) |
    | ``world`` | ``Box(0, 1, (max_via, 6 max_via))`` | per option: slow, door, door seen shut |
    |  | | (``world_channels``, dense ``option_graph``; ``EDGE_WORLD_FEATURES``; sparse: |
    |  | | ``(max_edges, 3)``, a row per row of ``edges``) |

    ``G = grid_size``; the map is resampled to ``G x G`` (obstacle fraction per block), each
    value ``v`` in [0, 1] stored as ``round(255 * v)`` (``GRID_SCALE``). Slot
    features: valid, position, offsets to the robot and the goal, is-robot, is-goal, phase,
    and per primitive the applicability and normalised duration from the robot's via
    point. Full table: ``docs/deep.md``.

    On a map with slow floor or doors the options are executed and timed in the map's world
    (:class:`envs.world.World`, as in :class:`envs.navigation.ViaPointNavEnv`): the option
    model and its observed durations are the plan, ``info["duration"]`` the world's, and
    ``shortest_duration`` the world's exact expected optimum (``envs.world.WorldModel``).

    ## Rewards
    Goal-only: ``goal_reward`` when an option ends at the goal, 0 otherwise.

    ## Starting State
    The drawn map's start, or with ``random_start`` a uniformly random non-goal via point
    where some option applies.
    ``options={"map": i}`` picks map ``i``; ``options={"start": name}`` a start via point;
    ``options={"doors_shut": [...]}`` (one ``bool`` per door) the episode's doors, undrawn.

    ## Episode End
    ``terminated`` on reaching the goal; ``truncated`` after ``max_options`` options. The
    final ``info`` carries ``is_success``, ``episode_duration`` and ``shortest_duration``
    (exact, value iteration on the option model), and ``duration_ratio`` when successful.

    ## Arguments
    ``maps`` (one map or a sequence: map objects, files or bundled names), ``max_via``,
    ``grid_size``, ``clearance``, ``option_range``, ``speed``, ``goal_reward``,
    ``max_options``, ``refusal_duration``, ``random_start``, ``gamma`` (only for the exact
    shortest durations reported in ``info``), ``option_graph`` (``OPTION_GRAPHS``), ``max_edges``
    (rows of ``edges``; default :func:`default_max_edges`), ``zone_channel`` (observe the
    maps' zones, :data:`ZONE_CHANNEL`; ``None``: when some map has a zone), ``world_channels``
    (:data:`WORLD_CHANNELS`; ``None``: when some map has slow floor or doors), the world's
    ``slow_speed``, ``door_shut_p``, ``door_sight`` and ``plan`` (:mod:`envs.world`), ``grid_dtype``
    (``GRID_DTYPES``; the registered id ``ugrl/DeepNav-v0`` defaults to ``"float32"`` so
    that stock SB3 policies read it, ``docs/deep.md``).

    ## Version History
    * v0: initial version; the grid is stored as uint8 (``GRID_SCALE``) since the
      evaluation release (checkpoints with a float32 grid do not load).
    """

    metadata = {"render_modes": [], "render_fps": 4}

    def __init__(
        self,
        maps: GridMap | str | Path | Sequence[GridMap | str | Path] = "default",
        max_via: int = 16,
        grid_size: int = 32,
        clearance: float = 1.0,
        option_range: float = 30.0,
        speed: float = 1.0,
        goal_reward: float = 1.0,
        max_options: int = 50,
        refusal_duration: float = 1.0,
        random_start: bool = False,
        gamma: float = 0.99,
        option_graph: OptionGraph = False,
        grid_dtype: str = "uint8",
        zone_channel: bool | None = None,
        option_paths: bool = False,
        world_channels: bool | None = None,
        slow_speed: float = 0.5,
        door_shut_p: float = 0.5,
        door_sight: float = 3.0,
        plan: str = "floor",
        max_edges: int | None = None,
    ) -> None:
        check_world(slow_speed, door_shut_p, door_sight, plan)
        if option_graph not in OPTION_GRAPHS or not isinstance(option_graph, bool | str):
            raise ValueError(f"option_graph must be one of {OPTION_GRAPHS}, got {option_graph!r}")
        if max_edges is not None and max_edges < 1:
            raise ValueError(f"max_edges must be >= 1, got {max_edges}")
        if grid_dtype not in GRID_DTYPES:
            raise ValueError(f"grid_dtype must be one of {GRID_DTYPES}, got {grid_dtype!r}")
        if max_options < 1:
            raise ValueError(f"max_options must be >= 1, got {max_options}")
        if grid_size < 8:
            raise ValueError(f"grid_size must be >= 8, got {grid_size}")
        specs = [maps] if isinstance(maps, (GridMap, str, Path)) else list(maps)
        if not specs:
            raise ValueError("DeepNavEnv needs at least one map")
        self.max_via = max_via
        self.grid_size = grid_size
        self.max_options = max_options
        self.refusal_duration = refusal_duration
        self.random_start = random_start
        self.option_graph = option_graph
        self.max_edges = default_max_edges(max_via) if max_edges is None else max_edges
        self.option_paths = option_paths
        self.grid_dtype = grid_dtype
        self.maps: list[MapEncoding] = []
        gmaps = [resolve_map(spec) for spec in specs]
        if zone_channel is None:
            zone_channel = any(gmap.has_zone for gmap in gmaps)
        self.zone_channel = zone_channel
        if world_channels is None:
            world_channels = any(gmap.has_world for gmap in gmaps)
        self.world_channels = world_channels
        self.gamma = gamma
        self.worlds: list[World | None] = []
        """Per map: its world, ``None`` where it is its floor plan."""
        settings = WorldSettings(slow_speed, door_shut_p, door_sight, refusal_duration)
        for gmap in gmaps:
            model = build_option_model(gmap, clearance, option_range, speed, goal_reward)
            world = World.of(gmap, model, clearance, speed, settings) if gmap.has_world else None
            self.worlds.append(world)
            model = model if world is None else world.planned(plan)
            if model.n_states > max_via:
                raise ValueError(
                    f"{gmap.where()}: map {gmap.name!r} has {model.n_states} via points, more "
                    f"than max_via={max_via}; raise max_via"
                )
            stranded = [] if model.starts else [model.start]
            if not random_start and model.start in model.stranded:
                stranded = [model.start]
            if stranded:  # no episode could start: a clear error, not an empty draw
                reason = no_option_reason(gmap, model, stranded[0], option_range, clearance)
                raise ValueError(f"map {gmap.name!r}: no episode can start on it: {reason}")
            self.maps.append(
                MapEncoding.of(
                    gmap,
                    model,
                    grid_size=grid_size,
                    max_duration=option_range / speed,
                    gamma=gamma,
                    max_via=max_via,
                    zone_channel=zone_channel,
                    world_channels=world_channels,
                    max_edges=self.max_edges if option_graph == "sparse" else 0,
                    world=world,
                )
            )
        self.observation_space = observation_space(  # type: ignore[assignment]
            max_via,
            grid_size,
            2 * max_via,
            grid_dtype,
            option_graph,
            zone_channel,
            option_paths,
            world_channels,
            self.max_edges,
        )
        self.action_space = spaces.Discrete(2 * max_via)
        self.map_index = 0
        self.state = self.maps[0].model.start
        self.start_state = self.state
        self.phase = 0.0
        self.options_taken = 0
        self.elapsed = 0.0
        self.doors_shut = np.zeros(0, dtype=bool)
        self.doors_known = np.zeros(0, dtype=bool)

    # ------------------------------------------------------------------ encoding

    @property
    def current(self) -> MapEncoding:
        return self.maps[self.map_index]

    @property
    def model(self) -> OptionModel:
        """The option model of the current episode's map."""
        return self.current.model

    def to_slot_action(self, action: int) -> int:
        """Model option index (``p * n_via + t``) -> padded action (``p * max_via + t``)."""
        primitive, target = divmod(int(action), self.model.n_states)
        return primitive * self.max_via + target

    def to_model_action(self, action: int) -> int | None:
        """Padded action -> model option index, ``None`` for a padding slot."""
        primitive, slot = divmod(int(action), self.max_via)
        if slot >= self.model.n_states:
            return None
        return primitive * self.model.n_states + slot

    def action_masks(self) -> np.ndarray:
        """Applicable padded options in the current state (``bool``, ``2 * max_via``)."""
        n = self.model.n_states
        mask = np.zeros((len(PRIMITIVES), self.max_via), dtype=bool)
        mask[:, :n] = self.model.mask[self.state].reshape(len(PRIMITIVES), n)
        return mask.reshape(-1)

    def encode(self) -> dict[str, np.ndarray]:
        """The observation of the current state (see the class docstring and docs/deep.md).

        A pure function of the map, the state and the phase: built once per map
        (``MapEncoding.observations``, shared by the env copies) and copied on every call,
        as Gymnasium's API asks (a caller may keep or change what it is given).
        """
        model, s, n_p = self.model, self.state, len(PRIMITIVES)
        shut = tuple(np.flatnonzero(self.doors_shut & self.doors_known).tolist())
        seen_open = tuple(np.flatnonzero(~self.doors_shut & self.doors_known).tolist())
        per_option = self.world_channels and bool(self.option_graph)  # obs["world"]
        key: tuple[Any, ...] = (s, self.phase, self.grid_dtype, self.option_graph)
        key += (self.option_paths, shut, *((seen_open,) if per_option else ()))
        obs = self.current.observations.get(key)
        if obs is None:
            obs = self.current.observe(
                s,
                model.goal,
                self.phase,
                model.mask[s].reshape(n_p, model.n_states),
                model.duration[s].reshape(n_p, model.n_states),
                self.action_masks(),
                self.grid_dtype,
                self.option_graph,
                self.option_paths,
                shut if self.world_channels else (),
                seen_open if per_option else None,
            )
            self.current.observations[key] = obs
        return {name: array.copy() for name, array in obs.items()}

    def encoded_model(self, index: int | None = None) -> EncodedModel:
        """Every state of map ``index``'s option model as observed (``None``: the env's single
        map), for :class:`algos.deep.learner.DeepLearner` and batched greedy rollouts."""
        if index is None:
            if len(self.maps) != 1:
                raise ValueError(f"encoded_model needs one map, the env holds {len(self.maps)}")
            index = 0
        saved = self.map_index, self.state, self.doors_shut, self.doors_known
        self.map_index = index
        self.doors_shut = self.doors_known = np.zeros(0, dtype=bool)  # as planned: none seen
        model = self.model
        observations = []
        for s in range(model.n_states):
            self.state = s
            observations.append(self.encode())
        self.map_index, self.state, self.doors_shut, self.doors_known = saved
        slots = np.array([self.to_slot_action(a) for a in range(model.n_actions)])
        slot_actions = np.where(model.mask, slots, 0)
        successors = model.next_state.copy() if model.deterministic else None
        return EncodedModel(observations, slot_actions, model.mask.copy(), successors, model.goal)

    # ------------------------------------------------------------------ dynamics

    def reset(
        self, *, seed: int | None = None, options: dict[str, Any] | None = None
    ) -> tuple[dict[str, np.ndarray], dict[str, Any]]:
        super().reset(seed=seed)
        options = options or {}
        if "map" in options:
            index = int(options["map"])
            if not 0 <= index < len(self.maps):
                raise ValueError(f"map index {index} outside 0..{len(self.maps) - 1}")
            self.map_index = index
        else:
            self.map_index = int(self.np_random.integers(len(self.maps)))
        model = self.model
        if "start" in options:
            self.state = model.state_index(options["start"])
        elif self.random_start:
            self.state = uniform_choice(self.np_random, self.current.model.starts)
        else:
            self.state = model.start
        self.start_state = self.state
        self.phase = 0.0
        self.options_taken = 0
        self.elapsed = 0.0
        world = self.worlds[self.map_index]
        if world is None:
            self.doors_shut = np.zeros(0, dtype=bool)
        elif "doors_shut" in options:  # an evaluation that goes through every draw
            self.doors_shut = np.asarray(options["doors_shut"], dtype=bool).reshape(-1)
            if self.doors_shut.shape != (world.n_doors,):
                raise ValueError(
                    f"options['doors_shut'] needs {world.n_doors} values (one per door), "
                    f"got {self.doors_shut.shape[0]}"
                )
        else:
            self.doors_shut = world.draw(self.np_random)
        self.doors_known = np.zeros(0, dtype=bool) if world is None else world.in_sight(self.state)
        return self.encode(), {"map": self.current.gmap.name, "action_mask": self.action_masks()}

    def step(self, action: Any) -> tuple[dict[str, np.ndarray], float, bool, bool, dict[str, Any]]:
        action = int(action)
        if not self.action_space.contains(action):
            raise ValueError(f"action {action} outside Discrete({2 * self.max_via})")
        model = self.model
        option = self.to_model_action(action)
        info: dict[str, Any] = {"refused": False}
        world = self.worlds[self.map_index]
        if option is not None and model.mask[self.state, option] and world is not None:
            info["option"] = model.action_name(option)
            run = world.execute(self.state, option, self.doors_shut)
            self.state, info["duration"], info["turned"] = run.next_state, run.duration, run.turned
            self.doors_known = self.doors_known | run.revealed
        elif option is not None and model.mask[self.state, option]:
            info["option"] = model.action_name(option)
            self.state, info["duration"] = model.sample(self.state, option, self.np_random)
        else:
            info["option"] = "padding" if option is None else model.action_name(option)
            info["refused"] = True
            info["duration"] = self.refusal_duration
        self.options_taken += 1
        self.elapsed += info["duration"]
        terminated = self.state == model.goal
        reward = model.goal_reward if terminated else 0.0
        truncated = not terminated and self.options_taken >= self.max_options
        if terminated or truncated:
            shortest = float(
                self.current.shortest[self.start_state]
                if world is None
                else world.exact.durations(self.gamma)[self.start_state]
            )
            info["is_success"] = terminated
            info["episode_duration"] = self.elapsed
            info["shortest_duration"] = shortest
            if terminated and 0 < shortest < np.inf:
                info["duration_ratio"] = self.elapsed / shortest
        info["action_mask"] = self.action_masks()
        return self.encode(), reward, terminated, truncated, info

    def state_name(self) -> str:
        return self.model.state_names[self.state]

    def map_name(self) -> str:
        """Name of the current episode's map (logged with each user command)."""
        return self.current.gmap.name

    def guide_context(self) -> tuple[GridMap, OptionModel, int, int]:
        """``(map, option model, state, options taken)``: what a user in the loop needs to see."""
        return self.current.gmap, self.model, self.state, self.options_taken

    RUNTIME: tuple[str, ...] = (
        "map_index", "state", "start_state", "phase", "options_taken", "elapsed"
    )  # fmt: skip
    """What changes as an episode runs: with ``np_random``, what a checkpoint keeps."""

    def runtime_state(self) -> dict[str, Any]:
        """The episode in progress and the random stream, as JSON (a checkpoint resumes the
        very episode, and draws the same starts, as the run that was stopped would)."""
        state: dict[str, Any] = {name: getattr(self, name) for name in self.RUNTIME}
        state["np_random"] = self.np_random.bit_generator.state
        return state

    def set_runtime_state(self, state: dict[str, Any]) -> None:
        """Restore :meth:`runtime_state`; a state that names no map or via point of this env
        raises ``ValueError``."""
        if set(state) != {*self.RUNTIME, "np_random"}:
            raise ValueError(f"env state keys {sorted(state)}, expected {sorted(self.RUNTIME)}")
        index, at = state["map_index"], state["state"]
        if not (type(index) is int and 0 <= index < len(self.maps)):
            raise ValueError(f"env state: map_index {index!r} outside 0..{len(self.maps) - 1}")
        n = self.maps[index].model.n_states
        for name in ("state", "start_state"):
            if not (type(state[name]) is int and 0 <= state[name] < n):
                raise ValueError(f"env state: {name} {state[name]!r} outside 0..{n - 1}")
        for name in ("phase", "options_taken", "elapsed"):
            if not (isinstance(state[name], int | float) and 0 <= state[name] < float("inf")):
                raise ValueError(f"env state: {name} {state[name]!r} is not a finite count")
        self.np_random.bit_generator.state = state["np_random"]  # ValueError if not PCG64's
        self.map_index, self.state, self.start_state = index, at, state["start_state"]
        self.phase, self.options_taken = float(state["phase"]), int(state["options_taken"])
        self.elapsed = float(state["elapsed"])
