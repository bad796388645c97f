"""Peers of our deep agent on the same SB3 agent: Deep TAMER+RL, deep policy shaping and
Deep COACH.

Both are :class:`algos.deep.guided_agent.DeepLearner` subclasses, so they drive the same
:class:`algos.deep.smdp_dqn.SMDPDQN` (critics, replay buffer, training schedule,
epsilon-greedy exploration) through the same guided loop, and hear the user only through
the same command stream: the learner's bias table (``encourage``/``discourage``). Only
where a command goes differs:

* ours (``DeepLearner``): into the user-reward network, whose clamped reward trains ``Q_C``
  (the unbounded peer is the same learner built with ``bounds=None``);
* a :class:`DeepPeer`: into the peer's own model of the person (:meth:`DeepPeer.feedback`),
  never into the reward network, so the peer's ``r_U`` is 0 and its composite critic learns
  the task targets too. A peer acts on the task critic ``Q_T``, which no command reaches:
  the papers' reinforcement learner learns from the environment's reward only.

:class:`DeepTamerLearner` -- Deep TAMER (Warnell, Waytowich, Lawhern & Stone 2018, "Deep
TAMER: Interactive Agent Shaping in High-Dimensional State Spaces", AAAI) as the human model
of TAMER+RL action biasing (Knox & Stone 2010, the tabular :mod:`algos.peers.tamer`):

* a network ``H(s, a)`` (the reward network's architecture, without its zero-sum
  projection: ``H`` regresses the feedback itself) is fitted to each signal ``h`` (+1 per
  command of an option, -1 per discourage) with Deep TAMER's importance weights: the events
  ``j`` before the signal (0: the labelled option, 1, 2, ...: the options executed before it
  in the episode) get credit ``w_j = integral of f_delay over event j's delays``, ``f_delay``
  uniform on ``[0, W)`` options (:func:`algos.peers.tamer.credit_weights`), and the loss is

      l(H) = w_j (H(s_j, a_j) - h) ** 2,

  averaged over minibatches drawn from a feedback replay buffer of every credited event
  ``(s_j, a_j, w_j, h)``; ``gradient_steps`` Adam steps follow each new batch of signals;
* while the person trains (TAMER's session) the agent is greedy on ``H`` (ties: ``Q_T``);
  after it, ``H`` is frozen and the agent is epsilon-greedy on
  ``Q_T(s, a) + beta_t H(s, a)``, ``beta_t = beta_0 * decay ** t`` (``t``: options since the
  session), as the tabular peer anneals.

:class:`DeepAdviseLearner` -- policy shaping with Advise (Griffith et al. 2013, the tabular
:mod:`algos.peers.advise`) on the deep agent: ``pi(a|s) ∝ P_Q(a|s) P_F(a|s)`` with
``P_F`` Advise's feedback policy of the net counts ``Delta`` (C the assumed consistency).
The deep agent has no Bayesian posterior over its values (the paper's learner is Bayesian
Q-learning), so ``P_Q`` here is a Boltzmann softmax of the task critic,
``P_Q(a|s) ∝ exp(Q_T(s, a) / T)`` with temperature ``T``: a stand-in for "the probability
that ``a`` is optimal", not that probability.

:class:`DeepCoachLearner` -- Deep COACH (Arumugam, Lee, Saskin & Littman 2019, "Deep
Reinforcement Learning from Policy-Dependent Human Feedback", arXiv:1902.04257), COACH
(MacGlashan et al. 2017, the tabular :mod:`algos.peers.coach`) with a policy network and a
replay of the feedback it has received:

* the policy is ``pi(a|s) ∝ exp(Q_T(s,a) / T + g_theta(s,a))``; **choice**: the paper's
  policy network is ``g_theta`` alone (its agent has no task reward); here the task critic's
  Boltzmann policy (as ``deep_advise``'s ``P_Q``) is its prior, so with no feedback, or from
  trained weights (``deep_pretrained``), the agent acts on the task, and the feedback moves
  ``g_theta`` only (its last layer at zero: ``g = 0`` before any feedback);
* each feedback event ``(s, a, f, pi_old)`` keeps the probability the policy gave ``a`` when
  the feedback came; a minibatch step ascends the importance-weighted policy gradient with
  an entropy bonus,

      theta <- theta + alpha * mean_j [ f_j (pi(a_j|s_j) / pi_old_j) grad log pi(a_j|s_j)
                                        + beta grad H(pi(.|s_j)) ],

  the gradient of the loss ``-mean_j [ f_j pi(a_j|s_j) / pi_old_j + beta H_j ]``;
  ``gradient_steps`` SGD steps follow each new event; **choice**: the importance weight is
  truncated at ``max_ratio`` (10), as in ACER's truncated importance sampling (Wang et al.
  2017), since an event stored when its option had become improbable otherwise weighs
  without bound;
* ``f = +1`` per command of an option, ``-1`` per veto; the labels name their option, so
  Deep COACH's eligibility window over the preceding actions is one option long. The
  learner samples ``pi`` (mixed with uniform by ``epsilon``), greedy ``argmax pi``.
"""

from __future__ import annotations

from collections.abc import Callable
from typing import Any

import numpy as np
import torch as th
from gymnasium import spaces

from algos.deep.guided_agent import DeepLearner
from algos.deep.policies import slots_to_actions
from algos.deep.reward_net import UserRewardNet
from algos.deep.smdp_dqn import SMDPDQN
from algos.peers.advise import log_feedback_policy
from algos.peers.tamer import TrainingSession
from algos.tabular import best_option
from algos.transition import Transition
from envs.deep_nav import EncodedModel
from envs.sampling import uniform_choice


class HumanModelNet(UserRewardNet):
    """Deep TAMER's ``H(s, a)`` and Deep COACH's policy logits: the reward network's encoder
    and slot head (last layer at zero, so ``H = 0`` and ``pi`` uniform before any feedback),
    with no zero-sum projection."""

    def forward(self, obs: dict[str, th.Tensor]) -> th.Tensor:
        """One value per padded action, ``(batch, n_actions)``."""
        obs = {k: v.float() for k, v in obs.items()}
        return slots_to_actions(self.head(self.encoder(obs)))


def seeded_net(agent: SMDPDQN, seed: int) -> HumanModelNet:
    """A network of the reward net's architecture (Deep TAMER's ``H``, Deep COACH's
    ``g_theta``) whose initial weights depend on ``seed`` alone, not on what the global
    generators drew before."""
    space = agent.observation_space
    assert isinstance(space, spaces.Dict), "the deep agent observes a Dict space"
    with th.random.fork_rng(devices=[]):
        th.manual_seed(seed)
        return HumanModelNet(space, **agent.reward_net_kwargs)


def _check_replay(
    learning_rate: float, gradient_steps: int, batch_size: int, buffer_size: int
) -> None:
    """The settings of a peer that fits a network on a replay of feedback events."""
    if learning_rate <= 0 or gradient_steps < 1 or batch_size < 1 or buffer_size < 1:
        raise ValueError(
            "need learning_rate > 0 and gradient_steps, batch_size, buffer_size >= 1; got "
            f"{learning_rate}, {gradient_steps}, {batch_size}, {buffer_size}"
        )


class DeepPeer(DeepLearner):
    """A deep peer: ``DeepLearner``'s agent and training; a command is counted in the bias
    table and handed to :meth:`feedback`, never to the reward network; acts epsilon-greedy on
    :meth:`scores` (``Q_T`` unless a subclass says otherwise)."""

    def add_command(self, state: int, action: int, kind: str) -> None:
        """The bias table's hook: the command goes to the peer's model, not the reward net."""
        if kind not in ("encourage", "discourage"):
            raise ValueError(f"unknown command kind {kind!r}; known: encourage, discourage")
        self.feedback(state, action, 1.0 if kind == "encourage" else -1.0)

    def feedback(self, state: int, action: int, signal: float) -> None:
        """One signal (+1 encourage, -1 discourage) on model option ``action`` in ``state``;
        a peer that reads only the bias table's counts ignores it."""

    def scores(self, state: int) -> np.ndarray:
        """What the greedy choice maximises in ``state``: the task critic ``Q_T``."""
        return self._q_values()[0][state]


class SoftmaxPeer(DeepPeer):
    """A deep peer whose policy is a softmax of :meth:`scores`: it samples it while learning
    (mixed with uniform by ``epsilon``) and takes its argmax when not exploring."""

    def policy(self, state: int, mask: np.ndarray | None = None) -> np.ndarray:
        """``pi(.|s)`` over the options allowed by ``mask`` (0 elsewhere)."""
        allowed = self._allowed(state, mask)
        logits = np.where(allowed, self.scores(state), -np.inf)
        weights = np.exp(logits - logits.max())
        return weights / weights.sum()

    def act(self, state: int, mask: np.ndarray | None = None, explore: bool = True) -> int:
        """Sample ``pi`` (mixed with uniform by ``epsilon``); ``argmax pi`` when not exploring."""
        allowed = self._allowed(state, mask)
        if not explore:
            return best_option(self.scores(state), allowed)
        if self.rng.random() < self.epsilon:
            return int(uniform_choice(self.rng, np.flatnonzero(allowed)))
        return int(self.rng.choice(len(allowed), p=self.policy(state, allowed)))


class DeepAdviseLearner(SoftmaxPeer):
    """Advise's ``pi ∝ P_Q * P_F`` with ``P_Q`` a softmax of ``Q_T`` at ``temperature``.

    :param consistency: ``C`` in (0.5, 1): how often the user is assumed right.
    :param temperature: ``T`` of ``P_Q ∝ exp(Q_T / T)``, in units of task value.
    """

    def __init__(
        self,
        agent: SMDPDQN,
        encoded: EncodedModel,
        epsilon: float = 0.3,
        seed: int = 0,
        *,
        consistency: float = 0.8,
        temperature: float = 0.02,
    ) -> None:
        super().__init__(agent, encoded, epsilon, seed)
        if not 0.5 < consistency < 1.0:
            raise ValueError(f"consistency C must be in (0.5, 1), got {consistency}")
        if temperature <= 0:
            raise ValueError(f"temperature T must be > 0, got {temperature}")
        self.consistency = consistency
        self.temperature = temperature

    def scores(self, state: int) -> np.ndarray:
        """``log(P_Q * P_F)`` up to a constant: ``Q_T / T + log P_F``."""
        log_p_q = self._q_values()[0][state] / self.temperature
        return log_p_q + log_feedback_policy(
            self.bias.counts[state], self.mask[state], self.consistency
        )


class DeepTamerLearner(TrainingSession, DeepPeer):
    """Deep TAMER's ``H`` while the person trains, then action biasing ``Q_T + beta_t H``.

    :param weight: ``beta_0``.
    :param decay: ``beta_t = beta_0 * decay ** t``, ``t`` options since the session ended.
    :param credit_window: width ``W`` of the uniform delay density, in options.
    :param learning_rate: Adam step size of ``H``.
    :param gradient_steps: minibatch steps on the feedback replay after new signals.
    :param batch_size: events per minibatch.
    :param buffer_size: credited events the feedback replay keeps (the oldest go first).
    """

    def __init__(
        self,
        agent: SMDPDQN,
        encoded: EncodedModel,
        epsilon: float = 0.3,
        seed: int = 0,
        *,
        weight: float = 1.0,
        decay: float = 0.999,
        credit_window: float = 2.0,
        learning_rate: float = 1e-3,
        gradient_steps: int = 4,
        batch_size: int = 32,
        buffer_size: int = 10_000,
    ) -> None:
        super().__init__(agent, encoded, epsilon, seed)
        self.start_session(weight, decay, credit_window)
        _check_replay(learning_rate, gradient_steps, batch_size, buffer_size)
        self.gradient_steps = gradient_steps
        self.batch_size = batch_size
        self.buffer_size = buffer_size
        self.h_net = seeded_net(agent, seed)
        self.h_optimizer = th.optim.Adam(self.h_net.parameters(), lr=learning_rate)
        self.h_rng = np.random.default_rng([seed, 1])
        self.replay: list[tuple[int, int, float, float]] = []
        """The feedback replay: credited events ``(state, option, w_j, h)``."""
        self._pending = False
        self._h_cache: np.ndarray | None = None

    # --- the human model ---------------------------------------------------------------
    def end_training_session(self) -> None:
        """Fit ``H`` on the last signals, freeze it, and start biasing ``Q_T`` with it."""
        if self.in_session:
            self.h_values()
            self.close_session()

    def feedback(self, state: int, action: int, signal: float) -> None:
        """Credit the signal over the recent events into the replay (ignored after the session)."""
        if not self.in_session:
            return
        events = [(state, action), *self._events(state)]
        for (s, a), credit in zip(events, self.credit, strict=False):
            if credit > 0:
                self.replay.append((s, a, float(credit), signal))
        del self.replay[: -self.buffer_size]
        self._pending = True

    def fit_h(self) -> float:
        """``gradient_steps`` Adam steps on ``mean w_j (H(s_j,a_j) - h)**2`` over minibatches
        of the feedback replay; returns the last loss."""
        events = np.array(self.replay, dtype=np.float64).reshape(-1, 4)
        loss = th.zeros(())
        self.h_net.train()
        for _ in range(self.gradient_steps):
            rows = events[self.h_rng.integers(len(events), size=min(self.batch_size, len(events)))]
            states = th.as_tensor(rows[:, 0], dtype=th.long)
            actions = th.as_tensor(self.slots[rows[:, 0].astype(int), rows[:, 1].astype(int)])
            obs = {key: value[states] for key, value in self._batch.items()}
            predicted = th.gather(self.h_net(obs), 1, actions.long().reshape(-1, 1)).flatten()
            credit = th.as_tensor(rows[:, 2], dtype=th.float32)
            signal = th.as_tensor(rows[:, 3], dtype=th.float32)
            loss = (credit * (predicted - signal) ** 2).mean()
            self.h_optimizer.zero_grad()
            loss.backward()
            self.h_optimizer.step()
        return float(loss.item())

    def h_values(self) -> np.ndarray:
        """``H`` of every (state, option), 0 on inapplicable options; fitted first when new
        signals arrived, cached until the next ones."""
        if self._pending:
            self.fit_h()
            self._pending = False
            self._h_cache = None
        if self._h_cache is None:
            self.h_net.eval()
            with th.no_grad():
                values = self.h_net(self._batch).numpy()
            self._h_cache = np.where(self.mask, np.take_along_axis(values, self.slots, 1), 0.0)
        return self._h_cache

    # --- acting ------------------------------------------------------------------------
    def scores(self, state: int) -> np.ndarray:
        """Action biasing after the session: ``Q_T + beta_t H``."""
        return self._q_values()[0][state] + self.weight * self.h_values()[state]

    def h_row(self, state: int) -> np.ndarray:
        return self.h_values()[state]

    def q_row(self, state: int) -> np.ndarray:
        """``Q_T``: ties of ``H`` go to the task critic."""
        return self._q_values()[0][state]

    def act(self, state: int, mask: np.ndarray | None = None, explore: bool = True) -> int:
        """Greedy on ``H`` in the session (TAMER), then epsilon-greedy on ``Q_T + beta_t H``."""
        allowed = self._allowed(state, mask)
        if self.in_session:
            return self._h_greedy(state, allowed, randomise=explore)
        return super().act(state, allowed, explore)

    def greedy(self, state: int) -> int:
        """``H``'s choice in the session, the biased ``argmax`` after it (no randomness)."""
        if self.in_session:
            return self._h_greedy(state, self.mask[state], randomise=False)
        return super().greedy(state)

    # --- learning ----------------------------------------------------------------------
    def update(self, t: Transition) -> float:
        """Train the agent on the executed option (``DeepLearner.update``) and remember it
        for credit assignment; returns ``beta_t H(s, a)``, the bias of the choice."""
        super().update(t)
        self._remember(t)
        return self.weight * float(self.h_values()[t.state, t.action])


class PriorPolicyPeer(SoftmaxPeer):
    """A softmax peer whose policy is a task prior times a learned correction,
    ``pi(a|s) ∝ exp(Q_T(s,a) / T + g_theta(s,a))``: with no feedback, or from trained weights
    (``deep_pretrained``), it acts on the task; what the person says moves ``g_theta`` only
    (its last layer at zero: ``g = 0`` before any feedback). Subclasses say how ``g_theta``
    learns (:meth:`fit_policy`): Deep COACH by feedback as the advantage, deep HG-DAgger and
    deep IWR by imitating the interventions.

    :param temperature: ``T`` of the task critic's prior ``exp(Q_T / T)``.
    :param learning_rate: step size of ``g_theta``'s optimiser.
    :param gradient_steps: steps on the feedback data after it changes.
    :param optimizer: makes ``g_theta``'s optimiser from its parameters and ``lr``.
    """

    def __init__(
        self,
        agent: SMDPDQN,
        encoded: EncodedModel,
        epsilon: float,
        seed: int,
        *,
        temperature: float,
        learning_rate: float,
        gradient_steps: int,
        optimizer: Callable[..., th.optim.Optimizer],
    ) -> None:
        super().__init__(agent, encoded, epsilon, seed)
        if temperature <= 0 or learning_rate <= 0 or gradient_steps < 1:
            raise ValueError(
                "need temperature > 0, learning_rate > 0 and gradient_steps >= 1; got "
                f"{temperature}, {learning_rate}, {gradient_steps}"
            )
        self.temperature = temperature
        self.gradient_steps = gradient_steps
        self.policy_net = seeded_net(agent, seed)
        self.pi_optimizer = optimizer(self.policy_net.parameters(), lr=learning_rate)
        self.pi_rng = np.random.default_rng([seed, 2])
        self._pending = False
        self._g: np.ndarray | None = None

    def g_values(self) -> np.ndarray:
        """``g_theta`` of every (state, option), fitted first when the data changed, cached
        until it next changes."""
        if self._pending:
            self.fit_policy()
            self._pending = False
            self._g = None
        if self._g is None:
            self.policy_net.eval()
            with th.no_grad():
                values = self.policy_net(self._batch).numpy().astype(np.float64)
            self._g = np.take_along_axis(values, self.slots, 1)
        return self._g

    def scores(self, state: int) -> np.ndarray:
        """The logits ``Q_T / T + g_theta``: the greedy choice is ``argmax pi``."""
        return self._q_values()[0][state] / self.temperature + self.g_values()[state]

    def log_policy(self, states: th.Tensor) -> th.Tensor:
        """``log pi(.|s)`` of ``states`` over their model options, differentiable in
        ``theta`` (inapplicable options at ``-1e9``, not ``-inf``: ``exp`` gives 0, and no
        ``inf * 0`` reaches the gradient)."""
        q_task = th.as_tensor(self._q_values()[0] / self.temperature, dtype=th.float32)
        obs = {key: value[states] for key, value in self._batch.items()}
        slots = th.as_tensor(self.slots)[states].long()
        logits = q_task[states] + th.gather(self.policy_net(obs), 1, slots)
        mask = th.as_tensor(self.mask)[states]
        return th.log_softmax(logits.masked_fill(~mask, -1e9), dim=1)

    def fit_policy(self) -> float:
        """Step ``g_theta`` on the data it learns from; returns the last loss."""
        raise NotImplementedError


class DeepCoachLearner(PriorPolicyPeer):
    """Deep COACH: ``pi ∝ exp(Q_T / T + g_theta)``, ``g_theta`` stepped by feedback as the
    advantage.

    :param temperature: ``T`` of the task critic's prior ``exp(Q_T / T)``.
    :param learning_rate: SGD step size of ``g_theta``.
    :param gradient_steps: minibatch steps on the feedback replay after a new event.
    :param batch_size: events per minibatch.
    :param entropy: ``beta``, the weight of the entropy bonus.
    :param buffer_size: events the feedback replay keeps (the oldest go first).
    :param max_ratio: the importance weight ``pi / pi_old`` is truncated here.
    """

    def __init__(
        self,
        agent: SMDPDQN,
        encoded: EncodedModel,
        epsilon: float = 0.3,
        seed: int = 0,
        *,
        temperature: float = 0.02,
        learning_rate: float = 0.1,
        gradient_steps: int = 4,
        batch_size: int = 32,
        entropy: float = 0.01,
        buffer_size: int = 10_000,
        max_ratio: float = 10.0,
    ) -> None:
        super().__init__(
            agent,
            encoded,
            epsilon,
            seed,
            temperature=temperature,
            learning_rate=learning_rate,
            gradient_steps=gradient_steps,
            optimizer=th.optim.SGD,
        )
        _check_replay(learning_rate, gradient_steps, batch_size, buffer_size)
        if max_ratio <= 0 or entropy < 0:
            raise ValueError(f"need max_ratio > 0 and entropy >= 0; got {max_ratio}, {entropy}")
        self.batch_size = batch_size
        self.buffer_size = buffer_size
        self.entropy = entropy
        self.max_ratio = max_ratio
        self.replay: list[tuple[int, int, float, float]] = []
        """The feedback replay: events ``(state, option, f, pi_old(option|state))``."""

    def feedback(self, state: int, action: int, signal: float) -> None:
        """A command (``f = +1``) or a veto (``f = -1``) of ``action`` in ``state``: one event
        into the replay, with ``pi_old``; the policy is fitted before the next choice."""
        self.replay.append((state, action, signal, float(self.policy(state)[action])))
        del self.replay[: -self.buffer_size]
        self._pending = True

    def fit_policy(self) -> float:
        """``gradient_steps`` SGD steps on ``-mean_j [f_j min(pi(a_j|s_j) / pi_old_j,
        max_ratio) + beta H_j]`` over minibatches of the replay; returns the last loss."""
        events = np.array(self.replay, dtype=np.float64).reshape(-1, 4)
        loss = th.zeros(())
        self.policy_net.train()
        for _ in range(self.gradient_steps):
            rows = events[self.pi_rng.integers(len(events), size=min(self.batch_size, len(events)))]
            states = th.as_tensor(rows[:, 0].astype(int))
            log_pi = self.log_policy(states)
            chosen = log_pi[th.arange(len(rows)), th.as_tensor(rows[:, 1].astype(int))]
            log_pi_old = th.as_tensor(np.log(np.maximum(rows[:, 3], 1e-12)), dtype=th.float32)
            ratio = (chosen - log_pi_old).exp().clamp(max=self.max_ratio)
            signal = th.as_tensor(rows[:, 2], dtype=th.float32)
            mask = th.as_tensor(self.mask)[states]
            entropy = -(log_pi.exp() * log_pi.masked_fill(~mask, 0.0)).sum(dim=1)
            # ascend f * pi/pi_old * grad log pi + beta grad H: descend its negative
            loss = -(signal * ratio + self.entropy * entropy).mean()
            self.pi_optimizer.zero_grad()
            loss.backward()
            self.pi_optimizer.step()
        return float(loss.item())


class DeepImitationPeer(PriorPolicyPeer):
    """Deep HG-DAgger and deep IWR: ``g_theta`` is fitted by their supervised loss on the
    intervention data, ``L = -sum_{s,a} w(s,a) log pi(a|s) / sum w`` (the sample weights
    :meth:`sample_weights`: HG-DAgger's aggregated labels, IWR's re-weighted sets), by
    ``gradient_steps`` Adam steps on the whole data set (one row per weighted state; a map has
    at most a few hundred) whenever it changed.

    The papers' novice is ``pi_theta`` alone; **choice** (as Deep COACH here): its logits add
    to the task prior ``Q_T / T``, so where the person never spoke the learned correction is
    what the network generalises from where they did, and with no data the agent acts on the
    task.
    """

    def __init__(
        self,
        agent: SMDPDQN,
        encoded: EncodedModel,
        epsilon: float = 0.3,
        seed: int = 0,
        *,
        temperature: float = 0.02,
        learning_rate: float = 1e-2,
        gradient_steps: int = 8,
    ) -> None:
        super().__init__(
            agent,
            encoded,
            epsilon,
            seed,
            temperature=temperature,
            learning_rate=learning_rate,
            gradient_steps=gradient_steps,
            optimizer=th.optim.Adam,
        )

    def sample_weights(self) -> np.ndarray:
        """``w(s, a) >= 0`` of every (state, model option): the data ``g_theta`` imitates."""
        raise NotImplementedError

    def imitation_loss(self) -> th.Tensor:
        """``-sum w log pi / sum w`` over the states with data (0 with none)."""
        weights = self.sample_weights()
        states = np.flatnonzero(weights.sum(axis=1) > 0)
        if not len(states):
            return th.zeros((), requires_grad=True)
        w = th.as_tensor(weights[states], dtype=th.float32)
        log_pi = self.log_policy(th.as_tensor(states))
        return -(w * log_pi.masked_fill(w == 0, 0.0)).sum() / w.sum()

    def fit_policy(self) -> float:
        """``gradient_steps`` Adam steps on :meth:`imitation_loss`; returns the last loss."""
        loss = th.zeros(())
        self.policy_net.train()
        for _ in range(self.gradient_steps):
            loss = self.imitation_loss()
            self.pi_optimizer.zero_grad()
            loss.backward()
            self.pi_optimizer.step()
        return float(loss.item())


class DeepHGDaggerLearner(DeepImitationPeer):
    """Deep HG-DAgger: ``pi_theta`` trained on the aggregated expert labels,
    ``pi_N = argmin_pi sum_{(s, a) in D} -log pi(a | s)`` (Kelly et al. 2019), with ``D``'s
    labels the bias table's net counts ``n_D = max(Delta, 0)`` as in the tabular
    :class:`algos.peers.hg_dagger.HGDaggerLearner` (a veto withdraws a label)."""

    def feedback(self, state: int, action: int, signal: float) -> None:
        """A command changed the labels: refit before the next choice."""
        self._pending = True

    def sample_weights(self) -> np.ndarray:
        """``n_D(s, a) = max(Delta(s, a), 0)``: each label weighs one sample."""
        return np.maximum(self.bias.counts, 0).astype(np.float64)


class DeepIWRLearner(DeepImitationPeer):
    """Deep IWR (Mandlekar et al. 2020): ``pi_theta`` trained on the intervention samples
    ``D_I`` and the robot's own samples of the session ``D_nI``, each set carrying a fixed share
    of the loss, ``w(s,a) = share n_I(s,a)/|D_I| + (1 - share) n_nI(s,a)/|D_nI|`` (the tabular
    :class:`algos.peers.iwr.IWRLearner`'s ``W``). A commanded option is an intervention sample
    when it runs; any other option executed in the session is the robot's.

    :param share: the share of the loss the intervention samples carry, in (0, 1].
    :param imitation: :class:`DeepImitationPeer`'s settings.
    """

    def __init__(
        self,
        agent: SMDPDQN,
        encoded: EncodedModel,
        epsilon: float = 0.3,
        seed: int = 0,
        *,
        share: float = 0.5,
        **imitation: Any,
    ) -> None:
        super().__init__(agent, encoded, epsilon, seed, **imitation)
        if not 0 < share <= 1:
            raise ValueError(f"share must be in (0, 1], got {share}")
        self.share = share
        self.n_intervention = np.zeros(self.mask.shape, dtype=np.int64)
        self.n_robot = np.zeros(self.mask.shape, dtype=np.int64)
        self.in_session = True
        self._commanded: set[tuple[int, int]] = set()

    def end_training_session(self) -> None:
        """The person stops watching: no more non-intervention samples."""
        self.in_session = False

    def feedback(self, state: int, action: int, signal: float) -> None:
        """An encourage marks its option as the person's when it runs (a veto runs nothing)."""
        if signal > 0:
            self._commanded.add((state, action))

    def sample_weights(self) -> np.ndarray:
        """IWR's ``w``: each set's counts over its size, weighted by ``share``, in the states
        where the person intervened (**choice**, as the tabular peer imitates only there:
        elsewhere the robot's samples are its own exploration, and cloning them would teach
        its early random choices; with no intervention there is nothing to imitate)."""
        w = np.zeros(self.mask.shape)
        total_i, total_r = int(self.n_intervention.sum()), int(self.n_robot.sum())
        if total_i:
            w += self.share * self.n_intervention / total_i
        if total_r:
            w += (1.0 - self.share) * self.n_robot / total_r
        intervened = self.n_intervention.sum(axis=1, keepdims=True) > 0
        return np.where(intervened, w, 0.0)

    def update(self, t: Transition) -> float:
        """Record the executed option in ``D_I`` or (in the session) ``D_nI``, refit before the
        next choice, and train the agent on it; returns 0 (no advice reward)."""
        if (t.state, t.action) in self._commanded:
            self._commanded.discard((t.state, t.action))
            self.n_intervention[t.state, t.action] += 1
            self._pending = True
        elif self.in_session:
            self.n_robot[t.state, t.action] += 1
            self._pending = True
        return super().update(t)
