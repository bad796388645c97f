"""An example user from one's own code: ``user: {kind: plugin, path: THIS FILE, class: ...}``.

The person does not want the robot in the left hallway of the default map (say the dog
sleeps there): when the robot proposes an option whose planned path enters the columns left
of ``min_col``, they discourage it, or send the robot by the subgoal ``instead`` when that
via point lies outside the strip; at most ``patience`` commands an episode. It reads only
the :class:`envs.users.Decision` it is given and answers with an ``envs.user_commands`` command or
``None``, as every user does (``docs/guidance.md``, "Users from your own code").
"""

from __future__ import annotations

from envs.user_commands import Command, Discourage, Subgoal
from envs.users import Decision


class HallwayShyUser:
    def __init__(self, min_col: int = 10, instead: str | None = None, patience: int = 3) -> None:
        self.min_col = min_col
        self.instead = instead
        self.patience = patience
        self.episode = -1
        self.spent = 0

    def command(self, decision: Decision) -> Command | None:
        if decision.episode != self.episode:
            self.episode, self.spent = decision.episode, 0
        if self.spent >= self.patience or decision.path[:, 1].min() >= self.min_col:
            return None
        self.spent += 1
        via = decision.map.via_points.get(self.instead or "")
        if via is not None and via[1] >= self.min_col and decision.state != self.instead:
            return Subgoal(str(self.instead))
        return Discourage(decision.proposed)
