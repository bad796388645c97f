"""A hostile but bounded user for ``ugrl transfer``: it discourages whatever the robot
proposes, up to ``patience`` times an episode. It is the adversary of the guarantee: every
option the task needs is pushed down as far as the bounds let it (``docs/guidance.md``)."""

from __future__ import annotations

from envs.user_commands import Command, Discourage
from envs.users import Decision


class ContrarianUser:
    def __init__(self, patience: int = 20) -> None:
        self.patience = patience
        self.episode = -1
        self.spent = 0

    def command(self, decision: Decision) -> Command | None:
        if decision.episode != self.episode:
            self.episode, self.spent = decision.episode, 0
        if self.spent >= self.patience:
            return None
        self.spent += 1
        return Discourage(decision.proposed)
