"""Tabular SMDP Q-learning with a task table and a composite table.

Watkins (1989) Q-learning in its SMDP form (Bradtke & Duff 1995): an option of duration
``tau`` is discounted by ``gamma ** tau`` (the task reward arrives when an option ends, so
it is discounted by ``gamma ** tau`` too), and the bootstrap max runs over the options
applicable in the next state only. Two tables learn from the same transitions
(``theory.md`` section 2):

* ``q_task`` (``Q_T``) on the task reward alone; it defines the user-reward bounds;
* ``q_comp`` (``Q_C``) on ``r_T + r_U``; it drives behaviour when no command is active.

All randomness comes from one ``numpy.random.Generator`` seeded at construction, so a
seeded run reproduces its tables bit for bit.
"""

from __future__ import annotations

import hashlib

import numpy as np
from numpy.typing import ArrayLike

from algos.bias import BiasTable
from algos.planning import LearnedOptionModel, PrioritizedSweeping
from algos.protocols import ValueTables
from algos.transition import Transition
from algos.user_reward import TabularUserReward
from envs.sampling import uniform_choice
from envs.smdp import masked_max


class MaskedEpsilonGreedy:
    """The acting half every tabular learner shares: masked epsilon-greedy over
    :meth:`scores`, with random tie breaking from one seeded generator.

    :param mask: ``(n_states, n_actions)`` applicability of the options.
    :param gamma: discount per unit of time (``gamma ** tau`` per option).
    :param alpha: learning rate.
    :param epsilon: exploration probability.
    :param seed: seed of the generator (exploration and tie breaking).
    """

    def __init__(
        self, mask: np.ndarray, gamma: float, alpha: float, epsilon: float, seed: int = 0
    ) -> None:
        if not 0 < gamma < 1:
            raise ValueError(f"gamma must be in (0, 1), got {gamma}")
        if not 0 < alpha <= 1:
            raise ValueError(f"alpha must be in (0, 1], got {alpha}")
        if not 0 <= epsilon <= 1:
            raise ValueError(f"epsilon must be in [0, 1], got {epsilon}")
        self.mask = np.asarray(mask, dtype=bool)
        self.gamma = gamma
        self.alpha = alpha
        self.epsilon = epsilon
        self.seed = seed
        self.rng = np.random.default_rng(seed)
        self.updates = 0
        self.planner: PrioritizedSweeping | None = None
        """Planning over the learned option model (``None``: the one-step learner)."""

    #: The reward at ``s`` depends on the learner's values at ``s`` (ours: the bounds come
    #: from ``Q_T(s, .)``), so planning backs up every option of ``s`` when they move.
    state_coupled_rewards = False

    def scores(self, state: int) -> np.ndarray:
        """Per-option scores in ``state`` that the policy maximises over the mask."""
        raise NotImplementedError

    def update(self, t: Transition) -> float:
        """Learn from one executed option; returns the advice or user reward it used."""
        raise NotImplementedError

    def planned_tables(self) -> tuple[np.ndarray, ...]:
        """The value tables that planning keeps consistent with the learned model."""
        raise NotImplementedError

    def state_values(self, state: int) -> tuple[float, ...]:
        """``V(state)`` of each planned table: the max over the applicable options, 0 where
        none applies (what planning watches for changes)."""
        applicable = self.mask[state]
        if not applicable.any():
            return (0.0,) * len(self.planned_tables())
        return tuple(float(table[state, applicable].max()) for table in self.planned_tables())

    def advice_table(self) -> BiasTable | None:
        """The bias table the learner reads advice from (planning re-backs-up a state whose
        row a command changed); ``None``: no advice."""
        bias = getattr(self, "bias", None)
        return bias if isinstance(bias, BiasTable) else None

    def enable_planning(self, budget: int, threshold: float = 1e-7) -> None:
        """Plan ``budget`` backups per executed option by prioritised sweeping over a model
        learned from this learner's transitions (:mod:`algos.planning`); 0: no planning."""
        if budget < 0:
            raise ValueError(f"planning must be >= 0 backups per option, got {budget}")
        self.planner = (
            None if budget == 0 else PrioritizedSweeping(self, budget, threshold, seed=self.seed)
        )

    def planned_update(
        self, state: int, action: int, model: LearnedOptionModel, rng: np.random.Generator
    ) -> None:
        """Back up ``(state, action)`` for the planner from its learned ``model``: the
        learner's own ``update`` on one outcome sampled with ``rng`` (Advise overrides it: its
        update counts evidence, a modelled transition is none)."""
        self.update(model.sample(state, action, rng))

    @property
    def backup_step(self) -> float:
        """The fraction of the way to its target that one backup moves an entry, from which
        the planner estimates what a backup still owes: ``alpha``."""
        return self.alpha

    def planned(self, t: Transition, before: tuple[float, ...]) -> None:
        """Call at the end of ``update``: hands the transition to the planner (if any), with
        the planned-table entries of ``(t.state, t.action)`` from before the update."""
        if self.planner is not None:
            self.planner.observe(t, before)

    def act(self, state: int, mask: np.ndarray | None = None, explore: bool = True) -> int:
        """Masked epsilon-greedy on :meth:`scores`; ties are broken at random."""
        allowed = self.mask[state] if mask is None else mask
        candidates = np.flatnonzero(allowed)
        if candidates.size == 0:
            raise ValueError(f"no applicable option in state {state}")
        if explore and self.rng.random() < self.epsilon:
            return int(uniform_choice(self.rng, candidates))
        values = self.scores(state)[candidates]
        if explore and self.planner is not None:
            values = self.planner.explore_scores(state, candidates, values)
        return int(uniform_choice(self.rng, candidates[values == values.max()]))

    def greedy(self, state: int) -> int:
        """The greedy option on :meth:`scores` (ties: lowest index), consuming no randomness."""
        return best_option(self.scores(state), self.mask[state])


def _read_only(table: np.ndarray) -> np.ndarray:
    """A read-only view, made at each access (a copied or unpickled learner's views are of its
    own tables)."""
    view = table.view()
    view.setflags(write=False)
    return view


def best_option(scores: np.ndarray, mask: np.ndarray) -> int:
    """Masked argmax of ``scores``, lowest index on ties."""
    return int(np.argmax(np.where(mask, scores, -np.inf)))


class SMDPQLearner(MaskedEpsilonGreedy):
    """Masked epsilon-greedy SMDP Q-learning over ``Q_T`` and ``Q_C``; acts on ``Q_C``.

    The tabular :class:`algos.protocols.GuidedLearner`: commands go to the bias table of its
    user reward (``encourage``/``discourage``).

    :param mask: ``(n_states, n_actions)`` applicability of the options.
    :param gamma: discount per unit of time (``gamma ** tau`` per option).
    :param alpha: learning rate.
    :param epsilon: exploration probability of the masked epsilon-greedy choice.
    :param user_reward: the user reward added to the composite target (``None``: no user).
    :param seed: seed of the learner's random generator (exploration and tie breaking).
    :param planning: planned backups per executed option (prioritised sweeping over the
        learned option model, :mod:`algos.planning`); 0 is the paper's one-step learner.
    """

    def __init__(
        self,
        mask: np.ndarray,
        gamma: float,
        alpha: float,
        epsilon: float,
        user_reward: TabularUserReward | None = None,
        seed: int = 0,
        planning: int = 0,
    ) -> None:
        super().__init__(mask, gamma, alpha, epsilon, seed)
        self.user_reward = user_reward
        # Q_T and Q_C side by side; outside this class they are read-only views, so the
        # state values cached below change only with them (in update and the setters).
        self._tables = np.zeros((2, *self.mask.shape))
        self._bias = BiasTable(self.mask) if user_reward is None else user_reward.bias
        self._reward_options = [np.flatnonzero(row) for row in self._bias.mask]
        self._reward_over_mask = bool(np.array_equal(self._bias.mask, self.mask))
        """``V_T`` over the reward's options is the cached ``V_T`` (the same mask)."""
        self._options: list[list[int]] = [np.flatnonzero(row).tolist() for row in self.mask]
        self._applicable: list[list[bool]] = self.mask.tolist()
        self._mask_bytes = [row.tobytes() for row in self.mask]
        """Each state's mask row as bytes: a transition's ``next_mask`` equal to it (the
        usual case) bootstraps from the cached state values."""
        self._values: list[list[float]] = []
        """``[V_T, V_C]``: per state the max over its applicable options (0 where none),
        kept up to date at every write, rescanning a row only when its maximum fell."""
        self._refresh_values()
        self.enable_planning(planning)

    def _refresh_values(self) -> None:
        self._values = masked_max(self._tables, self.mask).tolist()

    def _revalue(self, table: int, state: int, old: float, new: float) -> None:
        """Keep ``V(state)`` of ``table`` the max after its entry moved from ``old`` to
        ``new`` (an applicable option): only a fall of the maximum rescans the row."""
        values = self._values[table]
        if new >= values[state]:
            values[state] = new
        elif old == values[state]:
            row = self._tables[table, state].tolist()
            values[state] = max([row[a] for a in self._options[state]])

    @property
    def q_task(self) -> np.ndarray:
        """``Q_T``, ``(n_states, n_actions)``: learned on the task reward alone (a read-only
        view; assign a whole table to change it)."""
        return _read_only(self._tables[0])

    @q_task.setter
    def q_task(self, values: ArrayLike) -> None:
        self._tables[0] = values
        self._refresh_values()

    @property
    def q_comp(self) -> np.ndarray:
        """``Q_C``, ``(n_states, n_actions)``: learned on ``r_T + r_U``; drives behaviour (a
        read-only view; assign a whole table to change it)."""
        return _read_only(self._tables[1])

    @q_comp.setter
    def q_comp(self, values: ArrayLike) -> None:
        self._tables[1] = values
        self._refresh_values()

    @property
    def state_coupled_rewards(self) -> bool:  # type: ignore[override]
        return self.user_reward is not None and self.user_reward.bounds is not None

    def planned_tables(self) -> tuple[np.ndarray, ...]:
        return (self.q_task, self.q_comp)

    def state_values(self, state: int) -> tuple[float, ...]:
        """The cached ``(V_T(state), V_C(state))``, no row read."""
        return (self._values[0][state], self._values[1][state])

    def advice_table(self) -> BiasTable | None:
        return None if self.user_reward is None else self.user_reward.bias

    kind = "tabular"

    @property
    def bias(self) -> BiasTable:
        """The bias table that commands update: the user reward's (read at each use, so a user
        reward attached after construction counts), else a private one."""
        return self._bias if self.user_reward is None else self.user_reward.bias

    def encourage(self, state: int, action: int) -> None:
        self.bias.encourage(state, action)

    def discourage(self, state: int, action: int) -> None:
        self.bias.discourage(state, action)

    def tables(self) -> ValueTables:
        r_user = (
            np.zeros(self.mask.shape)
            if self.user_reward is None
            else self.user_reward.rewards(self.q_task)
        )
        return ValueTables(self.q_task.copy(), r_user, self.q_comp.copy())

    @property
    def clamp_rate(self) -> float:
        return 0.0 if self.user_reward is None else self.user_reward.clamp_rate

    def digest(self) -> str:
        """SHA-256 of ``Q_T`` and ``Q_C`` (their exact float64 bytes)."""
        digest = hashlib.sha256()
        for table in (self.q_task, self.q_comp):
            digest.update(np.ascontiguousarray(table, dtype=np.float64).tobytes())
        return digest.hexdigest()

    def scores(self, state: int) -> np.ndarray:
        return self.q_comp[state]

    def update(self, t: Transition) -> float:
        """One SMDP Q-learning step on both tables; returns the user reward used.

        The user reward is clamped with the bounds from ``Q_T(s, a)`` just updated and
        ``V_T(s)``, both read as scalars: the bias row is kept derived by the bias table and
        the state values by :meth:`_revalue`, so nothing per state is recomputed here
        (``docs/planning.md``, hot paths).
        """
        s, a, nxt = t.state, t.action, t.next_state
        tables, alpha = self._tables, self.alpha
        old_task, old_comp = tables.item(0, s, a), tables.item(1, s, a)
        discount = self.gamma**t.duration
        task_reward = discount * t.reward
        boot_task = boot_comp = 0.0
        if not t.terminated:
            if t.next_mask.tobytes() == self._mask_bytes[nxt]:
                boot_task = discount * self._values[0][nxt]
                boot_comp = discount * self._values[1][nxt]
            else:  # a mask of its own: the max over it
                successors = tables[:, nxt, t.next_mask]
                if successors.shape[1]:
                    best_task, best_comp = successors.max(axis=1).tolist()
                    boot_task, boot_comp = discount * best_task, discount * best_comp
        new_task = old_task + alpha * (task_reward + boot_task - old_task)
        tables[0, s, a] = new_task
        applicable = self._applicable[s][a]
        if applicable:
            self._revalue(0, s, old_task, new_task)
        r_user = 0.0
        if self.user_reward is not None:
            if self._reward_over_mask:
                v_task = self._values[0][s]
            else:
                options = self._reward_options[s]
                v_task = float(tables[0, s, options].max()) if options.size else 0.0
            r_user = self.user_reward.reward(s, a, new_task, v_task)
        new_comp = old_comp + alpha * (task_reward + r_user + boot_comp - old_comp)
        tables[1, s, a] = new_comp
        if applicable:
            self._revalue(1, s, old_comp, new_comp)
        self.updates += 1
        if self.planner is not None:
            self.planner.observe(t, (old_task, old_comp))
        return r_user
