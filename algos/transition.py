"""One executed option, the unit every learner learns from.

Its own module, below the learners, the planner and the learner protocols, so that each of
them can import it without importing another.
"""

from __future__ import annotations

from typing import NamedTuple

import numpy as np


class Transition(NamedTuple):
    """One executed option, as the learners consume it."""

    state: int
    action: int
    reward: float
    """Task reward of the option, arriving when it ends (worth ``gamma ** tau * reward``)."""
    duration: float
    """``tau``: the option's duration; the discount is ``gamma ** tau``."""
    next_state: int
    next_mask: np.ndarray
    terminated: bool
