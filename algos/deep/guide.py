"""A user in the deep agent's loop: commands become executed options and reward-net data.

The same semantics as the tabular guided run (``algos.guided``): at each decision the user
sees the proposed option (``envs.users.Decision``); an action command or a subgoal (routed
by ``OptionModel.route``) makes the robot execute the commanded options, each recorded as
an "encourage" command; "discourage" records a command against the proposal and the agent
chooses again (greedy on ``Q_C`` among the rest). Commands that cannot be carried out are
refused and logged with the reason. Commands reach the agent only through
``SMDPDQN.add_command`` (the reward net's data) and the options executed.

Each log record also names the map (``CommandRecord.map``), so :func:`replay_command_log`
can rebuild the commanded observations: on resume, the records written after the checkpoint
(``SMDPDQN.command_log_records`` counts those already in the agent's ``CommandDataset``) are
replayed into the dataset instead of being lost. The log is read by the one strict reader,
:func:`envs.command_log.read_command_log` (schema, chain, torn last line).
"""

from __future__ import annotations

from dataclasses import replace
from pathlib import Path
from typing import Any

import numpy as np
import torch as th
from stable_baselines3.common.vec_env import VecEnv

from algos.deep.smdp_dqn import SMDPDQN
from algos.guided import option_index, resolve_command
from envs.command_log import CommandLog, CommandRecord, read_log_extending
from envs.deep_nav import DeepNavEnv
from envs.maps import GridMap
from envs.smdp import OptionModel
from envs.user_commands import CommandError, Discourage
from envs.users import Decision, User


class MapCommandLog(CommandLog):
    """A :class:`envs.command_log.CommandLog` whose records also carry the map's name."""

    def append_on_map(self, record: CommandRecord, map_name: str) -> None:
        self.append(replace(record, map=map_name))


class UserGuide:
    """``SMDPDQN.guide`` for a simulated (or replayed) user over a ``VecEnv`` of DeepNav envs."""

    def __init__(
        self, user: User, env: VecEnv, log: CommandLog | None = None, first_episode: int = 0
    ) -> None:
        self.user = user
        self.env = env
        self.log = log
        self.agent: SMDPDQN | None = None
        self.episodes = np.full(env.num_envs, first_episode - 1, dtype=np.int64)
        self.queues: list[list[int]] = [[] for _ in range(env.num_envs)]

    def __call__(
        self, agent: SMDPDQN, obs: dict[str, np.ndarray], proposed: np.ndarray
    ) -> np.ndarray:
        self.agent = agent
        actions = np.asarray(proposed).reshape(-1).copy()
        for i in range(self.env.num_envs):
            gmap, model, state, step = self.env.env_method("guide_context", indices=[i])[0]
            max_via = obs["slots"].shape[1]
            if step == 0:
                self.episodes[i] += 1
                self.queues[i] = []
            row = {k: v[i] for k, v in obs.items()}
            option: int | None
            if self.queues[i]:
                option = self.queues[i].pop(0)
            else:
                option = self._ask(
                    agent, gmap, model, state, step, int(actions[i]), max_via, row, i
                )
                if option is None:
                    continue
                if option < 0:  # discouraged: chosen again by the agent, not commanded
                    actions[i] = -option - 1
                    continue
            actions[i] = _padded(model, option, max_via)
            agent.add_command(row, int(actions[i]), "encourage")
        return actions

    def _ask(
        self,
        agent: SMDPDQN,
        gmap: GridMap,
        model: OptionModel,
        state: int,
        step: int,
        proposed: int,
        max_via: int,
        row: dict[str, np.ndarray],
        i: int,
    ) -> int | None:
        primitive, slot = divmod(proposed, max_via)
        proposed_option = primitive * model.n_states + slot
        name = model.state_names[state]
        decision = Decision(
            int(self.episodes[i]), step, name, model.action_name(proposed_option), model, gmap
        )
        command = self.user.command(decision)
        if command is None:
            return None
        try:
            if isinstance(command, Discourage):
                vetoed = option_index(model, command.option)
                if not model.mask[state, vetoed]:
                    raise CommandError(f"{command.option} is not applicable at {name}")
                padded = _padded(model, vetoed, max_via)
                agent.add_command(row, padded, "discourage")
                result = -_choose_without(agent, row, padded) - 1
            else:
                route = resolve_command(model, state, command)
                self.queues[i] = route[1:]
                result = route[0]
        except CommandError as err:
            record = CommandRecord(int(self.episodes[i]), step, name, command, False, str(err))
            self._record(record, i)
            return None
        self._record(CommandRecord(int(self.episodes[i]), step, name, command, True), i)
        return result

    def runtime_state(self) -> dict[str, Any]:
        """Each env's episode number and queued route, and the user's random stream (if it
        has one), as JSON: what a checkpoint keeps so a resumed run asks what it would have."""
        rng = getattr(self.user, "rng", None)
        return {
            "episodes": [int(e) for e in self.episodes],
            "queues": [list(q) for q in self.queues],
            "user_rng": rng.bit_generator.state if isinstance(rng, np.random.Generator) else None,
        }

    def set_runtime_state(self, state: dict[str, Any]) -> None:
        """Restore :meth:`runtime_state` (``ValueError`` if it does not fit this guide)."""
        episodes, queues = state["episodes"], state["queues"]
        n = self.env.num_envs
        if not (isinstance(episodes, list) and len(episodes) == n == len(queues)):
            raise ValueError(f"guide state for {len(episodes)} envs, this run has {n}")
        if not all(type(e) is int for e in episodes) or not all(
            isinstance(q, list) and all(type(o) is int and o >= 0 for o in q) for q in queues
        ):
            raise ValueError("guide state: episodes and queued options must be integers")
        self.episodes = np.array(episodes, dtype=np.int64)
        self.queues = [list(q) for q in queues]
        rng = getattr(self.user, "rng", None)
        if state["user_rng"] is not None and isinstance(rng, np.random.Generator):
            rng.bit_generator.state = state["user_rng"]

    def _record(self, record: CommandRecord, i: int) -> None:
        if self.log is None:
            return
        if isinstance(self.log, MapCommandLog):
            self.log.append_on_map(record, self.env.env_method("map_name", indices=[i])[0])
        else:
            self.log.append(record)
        if self.agent is not None:
            self.agent.command_log_records += 1
            self.agent.command_log_head = self.log.head


def _padded(model: OptionModel, option: int, max_via: int) -> int:
    primitive, target = divmod(option, model.n_states)
    return primitive * max_via + target


def _choose_without(agent: SMDPDQN, row: dict[str, np.ndarray], vetoed: int) -> int:
    allowed = row["action_mask"].astype(bool).copy()
    allowed[vetoed] = False
    if not allowed.any():
        return vetoed
    obs = {k: th.as_tensor(v[None], dtype=th.float32, device=agent.device) for k, v in row.items()}
    with th.no_grad():
        q_comp = agent.q_net.q_values(obs)[1][0].cpu().numpy()
    return int(np.flatnonzero(allowed)[np.argmax(q_comp[allowed])])


def replay_command_log(agent: SMDPDQN, env: DeepNavEnv, path: str | Path) -> int:
    """Add the commands of the log records past ``agent.command_log_records`` to the agent's
    ``CommandDataset``, exactly as :class:`UserGuide` adds them (a subgoal or action: every
    option of its route encouraged in the state it starts from; discourage: against the
    option). ``env`` must hold the run's maps (it is reset to each commanded state). Returns
    the number of commands added; afterwards ``command_log_records`` is the log's length.
    A log that does not extend the one the agent saw (``command_log_records`` records ending
    in ``command_log_head``: cut, emptied, deleted or edited) raises
    :class:`envs.command_log.CommandLogError`.

    A line without ``"map"`` is accepted only when ``env`` has one map; a map or via point
    the env does not know raises :class:`envs.user_commands.CommandError`. A route cut short by
    the end of its episode was logged as one record, so it is replayed whole.
    """
    path = Path(path)
    records, head = read_log_extending(path, agent.command_log_records, agent.command_log_head)
    names = [d.gmap.name for d in env.maps]
    added = 0
    for number, record in enumerate(
        records[agent.command_log_records :], agent.command_log_records
    ):
        if not record.accepted:
            continue
        map_name = record.map if record.map is not None else (names[0] if len(names) == 1 else None)
        if map_name not in names:
            raise CommandError(f"{path}:{number + 1}: map {map_name!r} is not one of {names}")
        where = f"{path}:{number + 1}"
        if record.state not in env.maps[names.index(map_name)].model.state_names:
            raise CommandError(f"{where}: map {map_name!r} has no via point {record.state!r}")
        env.reset(options={"map": names.index(map_name), "start": record.state})
        model, command = env.model, record.command
        try:
            if isinstance(command, Discourage):
                padded = env.to_slot_action(option_index(model, command.option))
                agent.add_command(env.encode(), padded, "discourage")
                added += 1
                continue
            route = resolve_command(model, env.state, command)
        except (CommandError, ValueError) as err:
            raise CommandError(f"{where}: logged as accepted, but {err}") from None
        for option in route:
            agent.add_command(env.encode(), env.to_slot_action(option), "encourage")
            env.state = int(model.next_state[env.state, option])
            added += 1
    agent.command_log_records, agent.command_log_head = len(records), head
    return added
