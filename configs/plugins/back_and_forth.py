"""A loop user for ``ugrl transfer``, on any map: at each decision it orders the robot back to
the via point it has just left, up to ``patience`` times an episode, as the paper's loop user
commands ``A -> B`` and ``B -> A`` (``docs/guidance.md``). Every command it gives pays for the
loop the bounds must forbid; where no option leads back, it says nothing."""

from __future__ import annotations

from envs.smdp import PRIMITIVES
from envs.user_commands import ActionCommand, Command
from envs.users import Decision


class BackAndForthUser:
    def __init__(self, patience: int = 20) -> None:
        self.patience = patience
        self.episode = -1
        self.spent = 0
        self.left: str | None = None

    def command(self, decision: Decision) -> Command | None:
        if decision.episode != self.episode:
            self.episode, self.spent, self.left = decision.episode, 0, None
        back, self.left = self.left, decision.state
        if back is None or back == decision.state or self.spent >= self.patience:
            return None
        model = decision.model
        state = model.state_index(decision.state)
        # the proposed primitive first, then the other
        for primitive in sorted(PRIMITIVES, key=lambda p: p != decision.primitive):
            if model.mask[state, model.action_index(primitive, back)]:
                self.spent += 1
                return ActionCommand(f"{primitive}->{back}")
        return None
