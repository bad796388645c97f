"""The learned user reward: zero-sum, trained from commands, clamped by the task critic."""

from __future__ import annotations

import numpy as np
import pytest
import torch as th

from algos.bias import BiasTable
from algos.bounds import UserRewardBounds
from algos.deep import SMDPDQN, CommandDataset
from envs.deep_nav import DeepNavEnv
from envs.maps import generate_map

BOUNDS = UserRewardBounds(lam=0.5, kappa=0.6, horizon=4)


@pytest.fixture(scope="module")
def env() -> DeepNavEnv:
    return DeepNavEnv(
        generate_map(24, seed=0), max_via=8, grid_size=12, random_start=True, max_options=10
    )


@pytest.fixture(scope="module")
def agent(env: DeepNavEnv) -> SMDPDQN:
    model = SMDPDQN(
        "DeepNavQPolicy", env, learning_starts=0, seed=0, device="cpu", bounds=BOUNDS, beta=5.0
    )
    model.learn(64)
    return model


def test_targets_are_the_bias_tables() -> None:
    data = CommandDataset()
    obs = {
        "grid": np.zeros((5, 8, 8)),
        "slots": np.zeros((4, 14)),
        "action_mask": np.array([1, 1, 0, 1, 0, 0, 0, 0]),
    }
    data.add(obs, 0, +1)
    data.add(obs, 0, +1)
    data.add(obs, 3, -1)
    table = BiasTable(obs["action_mask"][None, :].astype(bool))
    table.encourage(0, 0)
    table.encourage(0, 0)
    table.discourage(0, 3)
    np.testing.assert_allclose(data.targets(), table.bias())
    assert data.targets().sum() == pytest.approx(0.0)


def test_no_commands_means_zero_user_reward(agent: SMDPDQN) -> None:
    data = agent.replay_buffer.sample(16)
    assert len(agent.commands) == 0
    assert (agent.compute_targets(data).user_reward == 0).all()


def test_reward_net_learns_a_command_zero_sum_and_generalises(env: DeepNavEnv) -> None:
    th.manual_seed(0)
    agent = SMDPDQN("DeepNavQPolicy", env, learning_starts=0, seed=0, device="cpu")
    obs, _ = env.reset(seed=0, options={"start": "start"})
    action = int(np.flatnonzero(obs["action_mask"])[-1])
    agent.add_command(obs, action)
    loss = agent.fit_user_reward(200)
    assert loss < 0.05
    with th.no_grad():
        out = agent.reward_net(
            {k: th.as_tensor(v[None], dtype=th.float32) for k, v in obs.items()}
        )[0]
    mask = obs["action_mask"] > 0
    assert out[action] > 0.5 and out.sum().abs() < 1e-5 and (out[~mask] == 0).all()
    # a nearby, uncommanded observation (offsets to the robot scaled) is shifted the same way
    similar = {k: v.copy() for k, v in obs.items()}
    similar["slots"][:, 3:5] *= 0.9
    with th.no_grad():
        out2 = agent.reward_net(
            {k: th.as_tensor(v[None], dtype=th.float32) for k, v in similar.items()}
        )[0]
    assert int(out2.argmax()) == action


def test_composite_reward_is_within_the_bounds_of_the_task_target_critic(agent: SMDPDQN) -> None:
    obs = {k: v[: agent.replay_buffer.pos, 0] for k, v in agent.replay_buffer.observations.items()}
    rng = np.random.default_rng(0)
    for i in rng.choice(len(obs["slots"]), 10, replace=False):
        row = {k: v[i] for k, v in obs.items()}
        for a in np.flatnonzero(row["action_mask"]):
            for _ in range(int(rng.integers(1, 4))):
                agent.add_command(row, int(a), "encourage" if rng.random() < 0.6 else "discourage")
    agent.fit_user_reward(50)
    # random task critics: perturb the target network, the bounds must follow it
    for trial in range(3):
        with th.no_grad():
            for p in agent.q_net_target.parameters():
                p.add_(0.3 * th.randn_like(p))
        data = agent.replay_buffer.sample(64)
        r_user, raw, _, _ = agent.user_reward(data.observations, data.actions)
        q_task = agent.q_net_target.q_values(data.observations)[0].detach()
        v = q_task.max(dim=1, keepdim=True).values
        qa = q_task.gather(1, data.actions.long())
        upper = (1 - BOUNDS.kappa) * (v - qa)
        lower = -(BOUNDS.lam / BOUNDS.horizon) * v.clamp(min=0)
        assert (r_user <= upper + 1e-6).all() and (r_user >= lower - 1e-6).all(), trial
        inside = (raw <= upper) & (raw >= lower)
        assert th.equal(r_user[inside], raw[inside])
        targets = agent.compute_targets(data)
        assert th.equal(targets.clamp_active, r_user != raw)
    assert targets.clamp_active.any(), "beta=5 must hit the clamp somewhere"


def test_unbounded_peer_passes_the_raw_reward(env: DeepNavEnv) -> None:
    agent = SMDPDQN("DeepNavQPolicy", env, learning_starts=0, seed=0, device="cpu", beta=100.0)
    agent.learn(32)
    obs = {k: v[0, 0] for k, v in agent.replay_buffer.observations.items()}
    agent.add_command(obs, int(np.flatnonzero(obs["action_mask"])[0]))
    agent.fit_user_reward(20)
    data = agent.replay_buffer.sample(16)
    r_user, raw, _, _ = agent.user_reward(data.observations, data.actions)
    assert th.equal(r_user, raw)


def test_visited_states_are_found_by_value_whatever_their_dtype(env: DeepNavEnv) -> None:
    commanded, _ = env.reset(seed=0, options={"start": env.model.state_names[0]})
    other, _ = env.reset(seed=0, options={"start": env.model.state_names[1]})
    data = CommandDataset()
    data.add(commanded, int(np.flatnonzero(commanded["action_mask"])[0]), +1)
    # a replay sample holds the uint8 grid as a tensor; the dataset keyed it as numpy
    batch = {k: th.as_tensor(np.stack([other[k], commanded[k]])) for k in commanded}
    assert data.rows_of(batch).tolist() == [-1, 0]
