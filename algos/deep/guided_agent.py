"""The deep options agent behind the guided loop's learner interface.

:class:`DeepLearner` adapts :class:`algos.deep.smdp_dqn.SMDPDQN` to
:class:`algos.protocols.GuidedLearner`, so the guided loop (:func:`algos.guided.run_episode`),
every experiment and the live page drive the deep agent exactly as they drive the tabular
learner: the same commands, safety supervisor, command log and metrics. Only what a learner
does with a state differs:

* a state of the option model is observed as an :class:`envs.deep_nav.EncodedModel` holds it
  (map tensor, via-point slots, mask, option graph: :meth:`envs.deep_nav.DeepNavEnv.encoded_model`
  for navigation, :meth:`envs.deep_retrieval.DeepRetrievalEnv.encoded_model` for the retrieval
  task); each option maps to its padded ``(primitive, slot)`` action in that state;
* ``act`` is epsilon-greedy (own seeded generator) on the composite optimum planned from
  the task critic and the clamped user reward (:func:`algos.composite_plan.plan_composite`,
  with deterministic options and ``composite="plan"``), or on the network's composite
  critic ``Q_C`` (``composite="critic"``, and always with stochastic outcomes): the planned
  optimum is the policy the guarantee speaks of, where a critic trained for a few dozen
  episodes under contradictory commands is not;
* ``update`` stores the executed option in the SMDP replay buffer and trains both critics
  online every ``train_freq`` options (``SMDPDQN.train``, which also fits the user-reward
  network on the commands so far), with a hard target update every
  ``target_update_interval`` options, as SB3's DQN does in ``learn``; before
  ``learning_starts`` (the critics' warm-up) the user-reward network is fitted on the same
  schedule once a command exists, so a person's first commands count at once;
* ``encourage``/``discourage`` (on the learner or on its ``bias`` table: the same thing, so
  code that hands the guided loop ``setup.bias`` drives either kind) count the command in a
  :class:`algos.bias.BiasTable` and add it to ``SMDPDQN.add_command`` (the reward net's
  data, the semantics of :class:`algos.deep.guide.UserGuide`); the reward reaches ``Q_C``
  only clamped to the bounds (``SMDPDQN.user_reward``).

An option the supervisor refused (inapplicable, so the robot stayed) is not stored: the
network masks inapplicable options, so it has no value to learn for it.
"""

from __future__ import annotations

import hashlib

import numpy as np
import torch as th
from stable_baselines3.common.logger import Logger
from stable_baselines3.common.type_aliases import TrainFreq
from stable_baselines3.common.utils import polyak_update

from algos.bias import BiasTable
from algos.composite_plan import plan_composite
from algos.deep.smdp_dqn import SMDPDQN
from algos.protocols import ValueTables
from algos.tabular import best_option
from algos.transition import Transition
from envs.deep_nav import EncodedModel
from envs.sampling import uniform_choice


class CommandTable(BiasTable):
    """The deep learner's bias table: net command counts, as the tabular one keeps, and every
    command also goes to the agent's ``CommandDataset`` (what its reward network learns)."""

    def __init__(self, mask: np.ndarray, learner: DeepLearner) -> None:
        super().__init__(mask)
        self.learner = learner

    def encourage(self, state: int, action: int) -> None:
        super().encourage(state, action)
        self.learner.add_command(state, action, "encourage")

    def discourage(self, state: int, action: int) -> None:
        super().discourage(state, action)
        self.learner.add_command(state, action, "discourage")


class DeepLearner:
    """:class:`algos.protocols.GuidedLearner` over an :class:`SMDPDQN` on one map.

    :param agent: the agent (fresh from ``ugrl.deep.build.make_agent`` or a loaded run).
    :param encoded: every state of the guided env's option model as the agent observes it.
    :param epsilon: exploration probability of :meth:`act` with ``explore=True``.
    :param seed: seed of the exploration and tie-breaking generator.
    :param learn: ``False`` freezes the critics (evaluation): updates store nothing.
    :param composite: ``"plan"``: act on :func:`algos.composite_plan.plan_composite` of the
        task critic's target network and the clamped user reward (where ``encoded`` has
        deterministic ``successors``; else on the critic); ``"critic"``: on the composite
        critic ``Q_C`` (the ablation).
    """

    composites = ("plan", "critic")

    kind = "deep"

    def __init__(
        self,
        agent: SMDPDQN,
        encoded: EncodedModel,
        epsilon: float = 0.3,
        seed: int = 0,
        learn: bool = True,
        composite: str = "plan",
    ) -> None:
        if not 0 <= epsilon <= 1:
            raise ValueError(f"epsilon must be in [0, 1], got {epsilon}")
        if composite not in self.composites:
            raise ValueError(f"composite must be one of {self.composites}, got {composite!r}")
        self.agent = agent
        self.epsilon = epsilon
        self.learn = learn
        self.rng = np.random.default_rng(seed)
        self.mask = encoded.mask.copy()
        self.gamma = float(agent.gamma)
        self._bias = CommandTable(self.mask, self)
        self.updates = 0
        self.slots = encoded.slot_actions
        """``(n_states, n_actions)``: the padded action of each model option in each state."""
        self._cache: tuple[np.ndarray, np.ndarray] | None = None
        self._target: th.Tensor | None = None
        self._raw: th.Tensor | None = None
        self._plan: tuple[np.ndarray, np.ndarray | None] | None = None
        self._tables: ValueTables | None = None
        self.successors = encoded.successors if composite == "plan" else None
        """Where each option leads, when the learner plans its composite (else ``None``)."""
        self.goal = encoded.goal
        self.observations = encoded.observations
        self._batch = {
            key: th.as_tensor(rows, dtype=th.float32) for key, rows in encoded.stacked().items()
        }
        freq = agent.train_freq
        self.train_every = freq.frequency if isinstance(freq, TrainFreq) else int(freq)  # type: ignore[arg-type]
        """Options between two ``SMDPDQN.train`` calls (the agent's ``train_freq``)."""
        agent.set_logger(Logger(folder=None, output_formats=[]))

    def encoded_model(self) -> EncodedModel:
        """The states this learner observes, for another learner on the same agent (a peer)."""
        return EncodedModel(self.observations, self.slots, self.mask, self.successors, self.goal)

    # ------------------------------------------------------------------ acting

    def _q_values(self) -> tuple[np.ndarray, np.ndarray]:
        """Masked ``(Q_T, Q_C)`` of every state in the model's option space: one batched
        forward pass of the online critics, cached until they next train."""
        if self._cache is None:
            with th.no_grad():
                q_task, q_comp = self.agent.q_net.q_values(self._batch)
            self._cache = (
                np.take_along_axis(q_task.numpy(), self.slots, axis=1),
                np.take_along_axis(q_comp.numpy(), self.slots, axis=1),
            )
        return self._cache

    def _planned(self) -> tuple[np.ndarray, np.ndarray | None]:
        """The clamped ``r_U`` of every (state, option), 0 where inapplicable, and the planned
        composite values (``None`` when the learner acts on its critic). Reads neither online
        critic: the target network's pass is kept until the next target update and the
        reward net's until its next fit or the first command, so acting while only the
        online critics train costs no network pass and no plan."""
        if self._plan is None:
            agent = self.agent
            with th.no_grad():
                if self._target is None:
                    self._target = agent.q_net_target.q_values(self._batch)[0]
                if self._raw is None:
                    self._raw = agent.raw_user_reward(self._batch, self._target)
            r_user, q_target = (
                np.take_along_axis(table, self.slots, axis=1)
                for table in agent.user_reward_table(self._batch, self._target, self._raw)
            )
            zero = np.zeros(self.mask.shape)
            r_user = np.where(self.mask, r_user, zero)
            planned = None
            if self.successors is not None:
                q_comp = plan_composite(q_target, r_user, self.successors, self.mask, self.goal)
                planned = np.where(self.mask, q_comp, zero)
            self._plan = (r_user, planned)
        return self._plan

    def composite(self) -> np.ndarray:
        """The composite values the learner acts on (``tables().q_comp``), computed without
        the passes that only :meth:`tables` shows (the online ``Q_T``; in planning mode the
        online ``Q_C`` too)."""
        if self.successors is None:
            return np.where(self.mask, self._q_values()[1], np.zeros(self.mask.shape))
        planned = self._planned()[1]
        assert planned is not None  # planned wherever successors are known
        return planned

    def scores(self, state: int) -> np.ndarray:
        """What the greedy choice maximises in ``state``: the composite values of
        :meth:`composite` (a peer on the same agent reads another critic)."""
        return self.composite()[state]

    def _allowed(self, state: int, mask: np.ndarray | None) -> np.ndarray:
        allowed = self.mask[state] if mask is None else np.asarray(mask, dtype=bool)
        if not allowed.any():
            raise ValueError(f"no applicable option in state {state}")
        return allowed

    def act(self, state: int, mask: np.ndarray | None = None, explore: bool = True) -> int:
        """Epsilon-greedy on :meth:`scores` among ``mask`` (default: applicable)."""
        allowed = self._allowed(state, mask)
        if explore and self.rng.random() < self.epsilon:
            return int(uniform_choice(self.rng, np.flatnonzero(allowed)))
        return best_option(self.scores(state), allowed)

    def greedy(self, state: int) -> int:
        """The greedy option on :meth:`scores` (ties: lowest index), consuming no randomness."""
        return best_option(self.scores(state), self.mask[state])

    def invalidate(self) -> None:
        """Forget every cached value: the networks changed outside :meth:`update` (a load, a
        fit, weights carried over from another map)."""
        self._forget(critic=True, target=True, reward=True)

    def _forget(self, *, critic: bool = False, target: bool = False, reward: bool = False) -> None:
        """Forget what went stale: ``critic``, the online critics trained; ``target``, the
        target network changed; ``reward``, the reward net did (or ``r_U`` switched on). The
        plan depends on the last two, :meth:`tables` on all three."""
        if critic:
            self._cache = None
        if target:
            self._target = None
        if reward:
            self._raw = None
        if target or reward:
            self._plan = None
        self._tables = None

    # ------------------------------------------------------------------ learning

    def update(self, t: Transition) -> float:
        """Store the executed option and train online. Returns 0: the deep agent uses ``r_U``
        in its sampled batches, not per executed option (``tables().r_user`` shows it)."""
        if not self.learn or not self.mask[t.state, t.action]:
            return 0.0
        agent = self.agent
        action = int(self.slots[t.state, t.action])
        agent.replay_buffer.add(
            {k: v[None] for k, v in self.observations[t.state].items()},
            {k: v[None] for k, v in self.observations[t.next_state].items()},
            np.array([[action]]),
            np.array([t.reward], dtype=np.float32),
            np.array([t.terminated]),
            [{"duration": t.duration}],
        )
        self.updates += 1
        agent.num_timesteps += 1
        steps = agent.num_timesteps
        if steps % self.train_every == 0:
            if steps > agent.learning_starts:
                # the reward net is fitted there too, where commands exist: without one, r_U
                # is 0 whatever its weights
                agent.train(agent.gradient_steps, agent.batch_size)
                self._forget(critic=True, reward=bool(len(agent.commands)))
            elif len(agent.commands):
                # commands teach the reward net from the first one on, as the bias table
                # counts them at once: the critics' warm-up is for their replay, not for it
                sample = agent.replay_buffer.sample(agent.batch_size)
                agent.fit_user_reward(visited=sample.observations, executed=sample.actions)
                self._forget(reward=True)
        if steps % agent.target_update_interval == 0:
            polyak_update(agent.q_net.parameters(), agent.q_net_target.parameters(), agent.tau)
            self._forget(target=True)
        return 0.0

    # ------------------------------------------------------------------ commands

    @property
    def bias(self) -> BiasTable:
        """Net command counts per (state, option): what the reward network is trained on."""
        return self._bias

    def encourage(self, state: int, action: int) -> None:
        self._bias.encourage(state, action)

    def discourage(self, state: int, action: int) -> None:
        self._bias.discourage(state, action)

    def add_command(self, state: int, action: int, kind: str) -> None:
        """One command on model option ``action`` in ``state`` into the reward net's data."""
        self.agent.add_command(self.observations[state], int(self.slots[state, action]), kind)
        self._forget(reward=True)  # the first command switches r_U on

    # ------------------------------------------------------------------ inspection

    def tables(self) -> ValueTables:
        """``Q_T`` of the task critic, the clamped ``r_U`` of the reward network (bounds from
        the task critic's target network, as in training) and the composite values the
        learner acts on: planned from ``Q_T^-`` and that ``r_U``, or the composite critic's
        (see the class). Cached until the critics next change."""
        if self._tables is None:
            r_user = self._planned()[0]
            q_task = np.where(self.mask, self._q_values()[0], np.zeros(self.mask.shape))
            self._tables = ValueTables(q_task, r_user, self.composite())
        return self._tables

    @property
    def clamp_rate(self) -> float:
        return self.agent.clamp_rate

    def digest(self) -> str:
        """SHA-256 of the critics' and the reward network's parameters."""
        digest = hashlib.sha256()
        for net in (self.agent.q_net, self.agent.q_net_target, self.agent.reward_net):
            for name, tensor in sorted(net.state_dict().items()):
                digest.update(name.encode())
                digest.update(tensor.detach().cpu().numpy().tobytes())
        return digest.hexdigest()
