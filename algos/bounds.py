"""Bounds on the user reward and the task guarantee they give.

The user reward ``r_U(s, a)`` is clamped to ``[l(s, a), u(s, a)]``, computed from the task
critic ``Q_T`` (see ``docs/theory.md``, restating the bounds that Papudesi (2002) derived
for the paper):

* upper ``u(s, a) = (1 - kappa) * (V_T(s) - Q_T(s, a))``: raising an action alone never
  makes it look as good as the best task action;
* lower ``l(s, a) = -(lam / H) * max(V_T(s), 0)``: lowering costs at most ``lam / H`` of the
  state's task value.

With goal-only task reward and an exact ``Q_T``, the composite-optimal policy keeps at least
``1 - lam / kappa`` of the task value from every start, whatever the user commanded.

The arithmetic uses only elementwise operations and ``.clip``, so the same code serves numpy
arrays (the tabular learner) and torch tensors (the deep learner).
"""

from __future__ import annotations

import math
from dataclasses import dataclass
from typing import Any, TypeVar

ArrayT = TypeVar("ArrayT", bound=Any)


@dataclass(frozen=True)
class Guarantee:
    """What a bound configuration guarantees, printed by ``ugrl guarantee``."""

    value_fraction: float
    """Fraction of the optimal task value the composite-optimal policy keeps: ``1 - lam/kappa``."""
    extra_duration: float
    """Worst-case extra path duration (deterministic outcomes; with stochastic ones the
    guarantee is on the expected discounted value only):
    ``ln(kappa / (kappa - lam)) / ln(1 / gamma)``."""
    adoptable_gap: float
    """To first order, a user-preferred action is adopted when its task gap is below this
    fraction of the state value: ``lam / (H * kappa)``."""


@dataclass(frozen=True)
class UserRewardBounds:
    """Clamp of the user reward to the bounds of ``theory.md`` section 4.

    :param lam: lower-bound strength, ``0 <= lam < kappa``.
    :param kappa: upper-bound margin, ``lam < kappa <= 1``.
    :param horizon: ``H``, at least ``H_w`` of every model the agent acts on (``theory.md``
        4a; the longest task-optimal path in options where outcomes are deterministic).
        A real number: with stochastic outcomes ``H_w`` is rarely an integer.
    """

    lam: float
    kappa: float
    horizon: float

    def __post_init__(self) -> None:
        if not (0.0 <= self.lam < self.kappa <= 1.0):
            raise ValueError(
                f"bounds need 0 <= lam < kappa <= 1, got lam={self.lam}, kappa={self.kappa}"
            )
        if not (1 <= self.horizon < math.inf):
            raise ValueError(f"bounds need horizon H >= 1, got {self.horizon}")

    def upper(self, q_task: ArrayT, v_task: ArrayT) -> ArrayT:
        """``u(s, a) = (1 - kappa) (V_T(s) - Q_T(s, a))``; ``v_task`` broadcasts over actions."""
        return (1.0 - self.kappa) * (v_task - q_task)

    def lower(self, v_task: ArrayT) -> ArrayT:
        """``l(s) = -(lam / H) max(V_T(s), 0)``."""
        return -(self.lam / self.horizon) * v_task.clip(min=0.0)

    def clamp(self, raw: ArrayT, q_task: ArrayT, v_task: ArrayT) -> ArrayT:
        """Clamp a raw user reward (``beta * bias`` or a network output) to ``[l, u]``."""
        return raw.clip(self.lower(v_task), self.upper(q_task, v_task))

    def clamp_float(self, raw: float, q_task: float, v_task: float) -> float:
        """:meth:`clamp` of one Python float, with the same operations in the same order (so
        the same bits): the tabular learners clamp one reward per update, where a numpy
        scalar would pay a ufunc call per operation."""
        low = -(self.lam / self.horizon) * (0.0 if v_task < 0.0 else v_task)
        high = (1.0 - self.kappa) * (v_task - q_task)
        value = low if raw < low else raw  # numpy's clip: the lower bound first
        return high if value > high else value

    def guarantee(self, gamma: float) -> Guarantee:
        if not 0.0 < gamma < 1.0:
            raise ValueError(f"the guarantee needs 0 < gamma < 1, got {gamma}")
        extra = math.log(self.kappa / (self.kappa - self.lam)) / math.log(1.0 / gamma)
        return Guarantee(
            value_fraction=1.0 - self.lam / self.kappa,
            extra_duration=extra,
            adoptable_gap=self.lam / (self.horizon * self.kappa),
        )
