"""SMDP DQN with masked options, a task and a composite critic, and a bounded user reward.

DQN (Mnih et al. 2015, arXiv:1312.5602) in its SMDP form (Bradtke & Duff 1995): an option
of duration ``tau`` is discounted by ``gamma ** tau``, and the task reward, arriving when the
option ends, by ``gamma ** tau`` too (:class:`algos.deep.buffers.SMDPReplayBuffer` returns
both through SB3's ``ReplayBufferSamples.discounts``). Two critics learn from every batch
(``theory.md`` sections 2 and 6), each with its own target network head:

    y_T = g r_T +         (1 - d) g max_{a' applicable} Q_T^-(s', a')
    y_C = g r_T + r_U   + (1 - d) g max_{a' applicable} Q_C^-(s', a'),     g = gamma ** tau

with ``r_U = clip(beta * r_U^psi(s, a), l(s, a), u(s, a))``: the user-reward network's
output clamped by :class:`algos.bounds.UserRewardBounds` computed from the task critic's
TARGET network ``Q_T^-`` at the moment the batch is used. The buffer stores ``r_T`` only,
so new commands and a better ``Q_T`` reach old transitions too.

Masks travel in the observation and are applied inside the networks
(:mod:`algos.deep.policies`), so the greedy choice and both bootstrap maxima ignore
inapplicable options; exploration (warm-up and epsilon-greedy) samples uniformly among the
applicable ones. Behaviour is greedy on ``Q_C``.

Defaults follow SB3's DQN except where the SMDP is small and deterministic: a hard target
update every 500 steps, 1000 warm-up steps, and exploration decaying over 30% of training.
"""

from __future__ import annotations

import math
from collections.abc import Callable
from typing import Any, ClassVar, NamedTuple

import numpy as np
import torch as th
from stable_baselines3.common.buffers import ReplayBuffer
from stable_baselines3.common.policies import BasePolicy
from stable_baselines3.common.type_aliases import DictReplayBufferSamples, GymEnv, Schedule
from stable_baselines3.dqn import DQN
from torch.nn import functional as F

from algos.bounds import UserRewardBounds
from algos.deep.buffers import SMDPReplayBuffer
from algos.deep.policies import DeepNavQPolicy, SlotQNetwork
from algos.deep.reward_net import (
    CommandDataset,
    UserRewardNet,
    check_fit_targets,
    fit_reward_net,
)
from envs.command_log import GENESIS

Guide = Callable[["SMDPDQN", dict[str, np.ndarray], np.ndarray], np.ndarray]
"""``guide(agent, observations, proposed_actions) -> executed_actions``: a user in the loop."""


class TargetBatch(NamedTuple):
    """The targets of one batch and the user reward that went into ``y_C``."""

    target_task: th.Tensor
    target_comp: th.Tensor
    discounts: th.Tensor
    user_reward: th.Tensor
    """Clamped ``r_U`` (0 when there are no commands)."""
    raw_user_reward: th.Tensor
    """``beta * r_U^psi(s, a)`` before the clamp."""
    lower: th.Tensor
    upper: th.Tensor
    clamp_active: th.Tensor


def masked_random_actions(mask: np.ndarray, rng: Any = np.random) -> np.ndarray:
    """One uniformly random applicable option per row of ``mask`` (any option if none)."""
    mask = np.asarray(mask).reshape(-1, mask.shape[-1]) > 0.5
    actions = np.empty(mask.shape[0], dtype=np.int64)
    for i, row in enumerate(mask):
        choices = np.flatnonzero(row)
        actions[i] = rng.choice(choices) if choices.size else rng.randint(row.size)
    return actions


class SMDPDQN(DQN):
    """SMDP-correct, masked, two-critic DQN with a clamped learned user reward.

    Takes every :class:`stable_baselines3.DQN` argument, plus:

    :param bounds: the clamp of ``theory.md`` section 4 (``None``: unbounded, the peer that
        shows why the bounds matter).
    :param beta: scale of the user reward, ``r_U = beta * r_U^psi`` before the clamp.
    :param reward_net_kwargs: kwargs of :class:`algos.deep.reward_net.UserRewardNet`.
    :param reward_learning_rate: Adam step size of the user-reward network.
    :param reward_gradient_steps: reward-net steps per ``train`` call while commands exist.
    :param silence: what a replayed state no command touched teaches the reward net:
        ``"all"``, 0 on every option; ``"executed"``, 0 on the executed option only;
        ``"accepted"``, at least 0 on it (:func:`algos.deep.reward_net.fit_reward_net`).
    :param command_targets: which options of a commanded state the reward net is fitted on:
        ``"row"``, every applicable one (``BiasTable``'s row); ``"commanded"``, the commanded
        ones only (:func:`algos.deep.reward_net.fit_reward_net`).
    :param edge_gradient_steps: edge-model steps per critic step, when the policy has one
        (:class:`algos.deep.policies.EdgeModel`).
    """

    policy_aliases: ClassVar[dict[str, type[BasePolicy]]] = {"DeepNavQPolicy": DeepNavQPolicy}
    policy: DeepNavQPolicy
    q_net: SlotQNetwork  # type: ignore[assignment]
    q_net_target: SlotQNetwork  # type: ignore[assignment]
    replay_buffer: SMDPReplayBuffer

    def __init__(
        self,
        policy: str | type[DeepNavQPolicy],
        env: GymEnv | str,
        learning_rate: float | Schedule = 5e-4,
        buffer_size: int = 100_000,
        learning_starts: int = 1000,
        batch_size: int = 64,
        tau: float = 1.0,
        gamma: float = 0.99,
        train_freq: int | tuple[int, str] = 4,
        gradient_steps: int = 1,
        replay_buffer_class: type[ReplayBuffer] | None = None,
        replay_buffer_kwargs: dict[str, Any] | None = None,
        target_update_interval: int = 500,
        exploration_fraction: float = 0.3,
        exploration_initial_eps: float = 1.0,
        exploration_final_eps: float = 0.05,
        max_grad_norm: float = 10,
        stats_window_size: int = 100,
        tensorboard_log: str | None = None,
        policy_kwargs: dict[str, Any] | None = None,
        verbose: int = 0,
        seed: int | None = None,
        device: th.device | str = "auto",
        bounds: UserRewardBounds | None = None,
        beta: float = 1.0,
        reward_net_kwargs: dict[str, Any] | None = None,
        reward_learning_rate: float = 1e-3,
        reward_gradient_steps: int = 4,
        silence: str = "all",
        command_targets: str = "row",
        edge_gradient_steps: int = 8,
        _init_setup_model: bool = True,
    ) -> None:
        if beta < 0:
            raise ValueError(f"beta must be >= 0, got {beta}")
        self.bounds = bounds
        self.beta = beta
        self.reward_net_kwargs = reward_net_kwargs or {}
        self.reward_learning_rate = reward_learning_rate
        self.reward_gradient_steps = reward_gradient_steps
        check_fit_targets(silence, command_targets)
        self.silence, self.command_targets = silence, command_targets
        if edge_gradient_steps < 1:
            raise ValueError(f"edge_gradient_steps must be >= 1, got {edge_gradient_steps}")
        self.edge_gradient_steps = edge_gradient_steps
        self.commands = CommandDataset()
        self.command_log_records = 0
        """Records of the run's command log whose commands are in ``commands`` (resume)."""
        self.command_log_head = GENESIS
        """The log's chain digest after those records: with their count, it pins the log a
        checkpoint belongs to (``--resume`` refuses a log that does not extend it)."""
        self.user_reward_uses = 0
        self.user_reward_clamped = 0
        self.guide: Guide | None = None
        buffer_kwargs = {"gamma": gamma, **(replay_buffer_kwargs or {})}
        super().__init__(
            policy=policy,
            env=env,
            learning_rate=learning_rate,
            buffer_size=buffer_size,
            learning_starts=learning_starts,
            batch_size=batch_size,
            tau=tau,
            gamma=gamma,
            train_freq=train_freq,
            gradient_steps=gradient_steps,
            replay_buffer_class=replay_buffer_class or SMDPReplayBuffer,
            replay_buffer_kwargs=buffer_kwargs,
            target_update_interval=target_update_interval,
            exploration_fraction=exploration_fraction,
            exploration_initial_eps=exploration_initial_eps,
            exploration_final_eps=exploration_final_eps,
            max_grad_norm=max_grad_norm,
            stats_window_size=stats_window_size,
            tensorboard_log=tensorboard_log,
            policy_kwargs=policy_kwargs,
            verbose=verbose,
            seed=seed,
            device=device,
            _init_setup_model=False,
        )
        if _init_setup_model:
            self._setup_model()

    def _setup_model(self) -> None:
        super()._setup_model()
        self.reward_net = UserRewardNet(self.observation_space, **self.reward_net_kwargs).to(  # type: ignore[arg-type]
            self.device
        )
        self.reward_optimizer = th.optim.Adam(
            self.reward_net.parameters(), lr=self.reward_learning_rate, foreach=True
        )

    # ----------------------------------------------------------------- commands

    def add_command(
        self, observation: dict[str, np.ndarray], action: int, kind: str = "encourage"
    ) -> None:
        """Record a user command for (``"encourage"``) or against (``"discourage"``) an option
        in one (unbatched) observation; the reward net learns it at the next ``train``."""
        if kind not in ("encourage", "discourage"):
            raise ValueError(f"unknown command kind {kind!r}; known: encourage, discourage")
        self.commands.add(observation, int(action), +1 if kind == "encourage" else -1)

    def fit_user_reward(
        self,
        steps: int | None = None,
        visited: dict[str, th.Tensor] | None = None,
        executed: th.Tensor | None = None,
    ) -> float:
        """Train ``r_U^psi`` on the logged commands (and on ``visited`` observations, whose
        ``executed`` options, or all with ``silence="all"``, have target 0 where no command
        was given); returns the last loss."""
        return fit_reward_net(
            self.reward_net,
            self.reward_optimizer,
            self.commands,
            self.reward_gradient_steps if steps is None else steps,
            self.device,
            batch_size=self.batch_size,
            visited=visited,
            executed=executed,
            silence=self.silence,
            command_targets=self.command_targets,
        )

    def user_reward(
        self,
        observations: dict[str, th.Tensor],
        actions: th.Tensor,
        q_task: th.Tensor | None = None,
    ) -> tuple[th.Tensor, th.Tensor, th.Tensor, th.Tensor]:
        """``(clamped r_U, raw beta * r_U^psi, l, u)`` for a batch, each ``(batch, 1)``.

        The bounds come from the task critic's target network, as ``theory.md`` section 6
        requires (``q_task``: its masked ``Q_T^-`` of ``observations``, if already computed);
        with ``bounds=None`` the raw reward passes unclamped.
        """
        with th.no_grad():
            if q_task is None:
                q_task = self.q_net_target.q_values(observations)[0]
            v_task = q_task.max(dim=1, keepdim=True).values
            q_act = th.gather(q_task, 1, actions.long())
            raw = th.gather(self.raw_user_reward(observations, q_task), 1, actions.long())
            if self.bounds is None:
                inf = th.full_like(raw, float("inf"))
                return raw, raw, -inf, inf
            lower = self.bounds.lower(v_task).expand_as(raw)
            upper = self.bounds.upper(q_act, v_task)
            return self.bounds.clamp(raw, q_act, v_task), raw, lower, upper

    def raw_user_reward(self, observations: dict[str, th.Tensor], like: th.Tensor) -> th.Tensor:
        """``beta * r_U^psi`` of every padded action, unclamped; 0 (shaped as ``like``) before
        any command, when the net has nothing to say."""
        if len(self.commands) == 0:
            return th.zeros_like(like)
        return self.beta * self.reward_net(observations)

    def user_reward_table(
        self,
        observations: dict[str, th.Tensor],
        q_task: th.Tensor | None = None,
        raw: th.Tensor | None = None,
    ) -> tuple[np.ndarray, np.ndarray]:
        """``(clamped r_U, Q_T^-)`` of every padded action of a batch, each
        ``(batch, n_actions)``: :meth:`user_reward` for all options at once, with the task
        critic's target network it is clamped by (``algos.composite_plan`` plans on both).
        ``q_task`` (the masked ``Q_T^-`` of ``observations``) and ``raw``
        (:meth:`raw_user_reward` of them), if already computed, spare their passes: the
        guided learner keeps each until its network changes."""
        with th.no_grad():
            if q_task is None:
                q_task = self.q_net_target.q_values(observations)[0]
            if raw is None:
                raw = self.raw_user_reward(observations, q_task)
            if self.bounds is not None:
                raw = self.bounds.clamp(raw, q_task, q_task.max(dim=1, keepdim=True).values)
        return raw.numpy().astype(np.float64), q_task.numpy().astype(np.float64)

    # ----------------------------------------------------------------- update

    def compute_targets(self, replay_data: DictReplayBufferSamples) -> TargetBatch:
        """SMDP targets of both critics for a sampled batch (see the module docstring)."""
        discounts = (
            replay_data.discounts
            if replay_data.discounts is not None
            else th.full_like(replay_data.rewards, self.gamma)
        )
        with th.no_grad():
            # one target-network pass over s and s' (the bounds need Q_T^-(s), the backups s')
            obs, next_obs = replay_data.observations, replay_data.next_observations
            both = {key: th.cat([obs[key], next_obs[key]]) for key in obs}
            now, then = (getattr(replay_data, k, None) for k in ("edge_ids", "next_edge_ids"))
            same = None if now is None or then is None else th.cat([now, then])
            all_task, all_comp = self.q_net_target.q_values(both, same)
            n = replay_data.rewards.shape[0]
            next_task, next_comp = all_task[n:], all_comp[n:]
            boot = (1 - replay_data.dones) * discounts
            target_task = replay_data.rewards + boot * next_task.max(dim=1, keepdim=True).values
            r_user, raw, lower, upper = self.user_reward(obs, replay_data.actions, all_task[:n])
            target_comp = (
                replay_data.rewards + r_user + boot * next_comp.max(dim=1, keepdim=True).values
            )
        return TargetBatch(
            target_task, target_comp, discounts, r_user, raw, lower, upper, r_user != raw
        )

    def train(self, gradient_steps: int, batch_size: int = 100) -> None:
        self.policy.set_training_mode(True)
        self._update_learning_rate(self.policy.optimizer)
        reward_loss = 0.0
        losses_task, losses_comp, losses_edge, user, clamped = [], [], [], [], []
        for step in range(gradient_steps):
            replay_data = self.replay_buffer.sample(batch_size, env=self._vec_normalize_env)
            if step == 0 and len(self.commands):
                # the first batch's states teach the reward net where no command was given
                reward_loss = self.fit_user_reward(
                    visited=replay_data.observations, executed=replay_data.actions
                )
            targets = self.compute_targets(replay_data)
            same = getattr(replay_data, "edge_ids", None)  # an SMDPReplayBuffer's sample
            q_task, q_comp = self.q_net.q_values(replay_data.observations, same)
            actions = replay_data.actions.long()
            loss_task = F.smooth_l1_loss(th.gather(q_task, 1, actions), targets.target_task)
            loss_comp = F.smooth_l1_loss(th.gather(q_comp, 1, actions), targets.target_comp)
            loss = loss_task + loss_comp
            self.policy.optimizer.zero_grad()
            loss.backward()
            th.nn.utils.clip_grad_norm_(self.policy.parameters(), self.max_grad_norm)
            self.policy.optimizer.step()
            if self.q_net.edge_model is not None:
                losses_edge.append(self.fit_edge_model(replay_data, batch_size))
            losses_task.append(loss_task.item())
            losses_comp.append(loss_comp.item())
            user.append(targets.user_reward.flatten())
            clamped.append(targets.clamp_active.flatten())
        self._n_updates += gradient_steps
        r_user = th.cat(user)
        active = th.cat(clamped)
        self.user_reward_uses += int(active.numel())
        self.user_reward_clamped += int(active.sum())
        self.logger.record("train/n_updates", self._n_updates, exclude="tensorboard")
        self.logger.record("train/loss", float(np.mean(losses_task) + np.mean(losses_comp)))
        self.logger.record("train/loss_task", float(np.mean(losses_task)))
        self.logger.record("train/loss_comp", float(np.mean(losses_comp)))
        self.logger.record("train/loss_user_reward", reward_loss)
        if losses_edge:
            self.logger.record("train/loss_edge", float(np.mean(losses_edge)))
        self.logger.record("user_reward/clamp_rate", float(active.float().mean()))
        self.logger.record("user_reward/mean", float(r_user.mean()))
        self.logger.record("user_reward/min", float(r_user.min()))
        self.logger.record("user_reward/max", float(r_user.max()))
        self.logger.record("user_reward/commands", self.commands.n_commands)

    def fit_edge_model(self, replay_data: DictReplayBufferSamples, batch_size: int) -> float:
        """``edge_gradient_steps`` regression steps of the edge model (the first on the
        critics' batch, the others on fresh ones): supervised on every executed option, it
        may take more steps than the critics; the policy's optimizer holds its weights, and
        only it has gradients here. Returns the last loss."""
        loss = th.zeros(())
        for step in range(self.edge_gradient_steps):
            if step:
                replay_data = self.replay_buffer.sample(batch_size, env=self._vec_normalize_env)
            loss = self.edge_loss(replay_data)
            self.policy.optimizer.zero_grad()
            loss.backward()
            self.policy.optimizer.step()
        return float(loss.item())

    def edge_loss(self, replay_data: DictReplayBufferSamples) -> th.Tensor:
        """The edge model's regression loss on a batch (:meth:`EdgeModel.loss`): each
        option's world duration, ``log(gamma ** tau) / log(gamma)``, over ``option_range /
        speed`` as the observation normalises it."""
        assert self.q_net.edge_model is not None and self.q_net.value_prior is not None
        assert replay_data.discounts is not None  # an SMDPReplayBuffer's
        scale = math.log(self.gamma) * self.q_net.value_prior["max_duration"]
        durations = th.log(replay_data.discounts.clamp(min=1e-30)).reshape(-1) / scale
        return self.q_net.edge_model.loss(
            replay_data.observations,
            replay_data.actions,
            durations,
            replay_data.next_observations,
        )

    @property
    def clamp_rate(self) -> float:
        """Fraction of all sampled transitions so far where the clamp changed ``r_U``."""
        return self.user_reward_clamped / self.user_reward_uses if self.user_reward_uses else 0.0

    # ----------------------------------------------------------------- acting

    def predict(
        self,
        observation: np.ndarray | dict[str, np.ndarray],
        state: tuple[np.ndarray, ...] | None = None,
        episode_start: np.ndarray | None = None,
        deterministic: bool = False,
    ) -> tuple[np.ndarray, tuple[np.ndarray, ...] | None]:
        """Greedy on the masked ``Q_C``; with ``deterministic=False``, epsilon-greedy with
        the random option drawn among the applicable ones."""
        if not deterministic and np.random.rand() < self.exploration_rate:  # noqa: NPY002 (SB3's seeding)
            assert isinstance(observation, dict)
            mask = np.asarray(observation["action_mask"])
            actions = masked_random_actions(mask)
            vectorized = self.policy.is_vectorized_observation(observation)
            return (actions if vectorized else actions[0]), state
        return self.policy.predict(observation, state, episode_start, deterministic)

    def _sample_action(
        self, learning_starts: int, action_noise: Any = None, n_envs: int = 1
    ) -> tuple[np.ndarray, np.ndarray]:
        assert isinstance(self._last_obs, dict), "SMDPDQN needs Dict observations with a mask"
        if self.num_timesteps < learning_starts:
            actions = masked_random_actions(self._last_obs["action_mask"])
        else:
            actions, _ = self.predict(self._last_obs, deterministic=False)
        if self.guide is not None:
            actions = self.guide(self, self._last_obs, np.asarray(actions))
        return actions, actions

    # ----------------------------------------------------------------- checkpoint

    def _excluded_save_params(self) -> list[str]:
        return [*super()._excluded_save_params(), "reward_net", "reward_optimizer", "guide"]

    def _get_torch_save_params(self) -> tuple[list[str], list[str]]:
        return ["policy", "policy.optimizer", "reward_net", "reward_optimizer"], []
