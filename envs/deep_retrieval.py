"""The retrieval task (:class:`envs.retrieval.RetrievalEnv`) observed as the deep agent observes
navigation, with ``search`` and ``pickup`` in its padded option space.

The deep options agent reads a via-point state through :class:`envs.deep_nav.MapEncoding`:
the map tensor and one row of features per via-point slot. The retrieval task adds a phase
(``seek``, ``found``, ``carry``) and two options that act where the robot stands. Here the
phase is the encoding's ``phase`` channel and slot feature (0, 0.5, 1); the slot the robot
heads for (``is_goal`` and the offsets to it) is the basket's via point until the basket is
carried and the start after; and the option space is ``4 * max_via``:
``(harmonic, line, search, pickup) x slot``, where ``search`` and ``pickup`` exist only in the
robot's own slot. The per-slot heads of :class:`algos.deep.policies.SlotQNetwork` score the
four primitives of every slot with the same weights, as they score the two navigation ones.

The wrapped env does the work: with ``physics=False`` the task model (the agent trains there
in seconds), with ``physics=True`` PyBullet, where search and pickup read the detector's
bearing and range from camera frames. Either way this env only translates actions and
observations.
"""

from __future__ import annotations

from typing import Any

import gymnasium as gym
import numpy as np
from gymnasium import spaces

from envs.deep_nav import EncodedModel, MapEncoding, observation_space
from envs.retrieval import RetrievalEnv
from envs.retrieval_task import CARRY, PHASES, SEEK
from envs.smdp import PRIMITIVES, OptionModel

RETRIEVAL_PRIMITIVES: tuple[str, ...] = (*PRIMITIVES, "search", "pickup")
"""Primitives of the padded option space, in order: action ``p * max_via + slot``."""
SEARCH, PICKUP = len(PRIMITIVES), len(PRIMITIVES) + 1


class DeepRetrievalEnv(gym.Env[dict[str, np.ndarray], np.int64]):
    """Fetch the pink basket, observed as map tensors, with a padded option space.

    ## Description
    :class:`envs.retrieval.RetrievalEnv` (same task model or physics, same reward, same
    episode end), for the deep options agent. ``info`` is the wrapped env's, with
    ``info["option"]`` naming the padded action when it has no option of the task.

    ## Action Space
    ``Discrete(4 * max_via)``: ``a = p * max_via + slot`` with ``p`` in
    ``RETRIEVAL_PRIMITIVES``; ``harmonic``/``line`` towards the via point in ``slot``, and
    ``search``/``pickup`` only in the robot's own slot. ``action_masks()`` gives the
    applicable ones; any other action is refused (the robot stays, the wrapped env's
    ``refusal_duration`` passes).

    ## Observation Space
    ``Dict`` as :class:`envs.deep_nav.DeepNavEnv` (``grid``, ``slots``, ``action_mask`` of
    ``4 * max_via``), with ``phase`` = ``phase index / 2`` and the goal slot the basket's via
    point before ``carry``, the start in ``carry``. No option graph: the value-iteration prior
    of the navigation agent plans over navigation options only.

    ## Arguments
    ``task`` (the wrapped env), ``max_via``, ``grid_size``, ``gamma`` (of the encoding's
    shortest durations), ``grid_dtype`` (``"uint8"`` or ``"float32"``).
    """

    metadata = {"render_modes": [], "render_fps": 4}

    def __init__(
        self,
        task: RetrievalEnv,
        max_via: int = 12,
        grid_size: int = 16,
        gamma: float = 0.99,
        grid_dtype: str = "uint8",
    ) -> None:
        model = task.model
        if model.n_via > max_via:
            raise ValueError(
                f"{task.gmap.where()}: map {task.gmap.name!r} has {model.n_via} via points, more "
                f"than max_via={max_via}; raise max_via"
            )
        self.task = task
        self.max_via = max_via
        self.grid_dtype = grid_dtype
        navigation = OptionModel(
            state_names=model.via_names,
            mask=model.nav_mask,
            next_state=model.nav_next,
            duration=model.nav_duration,
            start=model.start,
            goal=model.object_via,
            goal_reward=model.goal_reward,
        )
        self.encoding = MapEncoding(
            task.gmap, navigation, grid_size, task.option_range / task.model_speed, gamma, max_via
        )
        self.n_actions = n_actions = len(RETRIEVAL_PRIMITIVES) * max_via
        self.observation_space = observation_space(  # type: ignore[assignment]
            max_via, grid_size, n_actions, grid_dtype
        )
        self.action_space = spaces.Discrete(n_actions)
        self.slot_actions = self._slot_actions()

    def _slot_actions(self) -> np.ndarray:
        """``(n_states, n_actions)`` padded action of each task option (0 where inapplicable)."""
        model, k = self.task.model, self.max_via
        n = model.n_via
        slots = np.zeros(model.mask.shape, dtype=np.int64)
        primitive, target = np.divmod(np.arange(2 * n), n)
        for state in range(model.n_states):
            via, _ = model.split(state)
            slots[state, : 2 * n] = primitive * k + target
            slots[state, model.search] = SEARCH * k + via
            slots[state, model.pickup] = PICKUP * k + via
        return np.where(model.mask, slots, 0)

    def task_action(self, state: int, action: int) -> int | None:
        """The task option of padded ``action`` in task ``state`` (``None``: it has none)."""
        row = self.slot_actions[state]
        hits = np.flatnonzero((row == action) & self.task.model.mask[state])
        return int(hits[0]) if hits.size else None

    def action_masks(self) -> np.ndarray:
        """Applicable padded actions in the current state (``bool``, ``4 * max_via``)."""
        return self._padded_mask(self.task.state)

    def _padded_mask(self, state: int) -> np.ndarray:
        mask = np.zeros(self.n_actions, dtype=bool)
        applicable = self.task.model.mask[state]
        mask[self.slot_actions[state][applicable]] = True
        return mask

    def observe(self, state: int) -> dict[str, np.ndarray]:
        """The observation of task ``state`` (a via point and a phase)."""
        model = self.task.model
        via, phase = model.split(state)
        n, n_p = model.n_via, len(PRIMITIVES)
        goal = model.start if phase == CARRY else model.object_via
        return self.encoding.observe(
            via,
            goal,
            phase / (len(PHASES) - 1),
            model.mask[state, : n_p * n].reshape(n_p, n),
            model.duration[state, : n_p * n].reshape(n_p, n),
            self._padded_mask(state),
            self.grid_dtype,
        )

    def encoded_model(self) -> EncodedModel:
        """Every task state, for :class:`algos.deep.guided_agent.DeepLearner`."""
        model = self.task.model
        observations = [self.observe(s) for s in range(model.n_states)]
        return EncodedModel(observations, self.slot_actions.copy(), model.mask.copy())

    def reset(
        self, *, seed: int | None = None, options: dict[str, Any] | None = None
    ) -> tuple[dict[str, np.ndarray], dict[str, Any]]:
        super().reset(seed=seed)
        state, info = self.task.reset(seed=seed, options=options)
        return self.observe(int(state)), {**info, "action_mask": self.action_masks()}

    def step(self, action: Any) -> tuple[dict[str, np.ndarray], float, bool, bool, dict[str, Any]]:
        action = int(action)
        if not self.action_space.contains(action):
            raise ValueError(f"action {action} outside Discrete({self.n_actions})")
        state = self.task.state
        option = self.task_action(state, action)
        name = self.action_name(action)
        if option is None:
            # an option the task does not have here: the wrapped env refuses an inapplicable
            # one (search once found or carried, pickup before), with its refusal duration
            _, phase = self.task.model.split(state)
            model = self.task.model
            option = model.pickup if phase == SEEK else model.search
        nxt, reward, terminated, truncated, info = self.task.step(option)
        if info["refused"]:
            info["option"] = name
            info["reason"] = f"{name} is not applicable at {self.task.model.state_name(state)}"
        info["action_mask"] = self.action_masks()
        return self.observe(int(nxt)), reward, terminated, truncated, info

    def action_name(self, action: int) -> str:
        primitive, slot = divmod(int(action), self.max_via)
        names = self.task.model.via_names
        target = names[slot] if slot < len(names) else f"slot {slot}"
        return f"{RETRIEVAL_PRIMITIVES[primitive]}->{target}"

    def close(self) -> None:
        self.task.close()
