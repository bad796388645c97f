"""The zero-sum bias that user commands accumulate (``theory.md`` section 3).

A command for action ``a_u`` in a state with ``n`` applicable actions adds ``(n-1)/n`` to
``bias(s, a_u)`` and ``-1/n`` to every other applicable action; "discourage" is the mirror
image. Both are ``c(s, a_u) += +-1`` followed by ``bias = c - mean(c)`` over the applicable
actions, so the table stores integer net command counts and derives the bias from them:
the per-state sum is exactly 0, and a user who commands every action equally often leaves
every bias at exactly 0 (the paper's "the user rewards would cancel out"), with no
floating-point drift however many commands arrive.
"""

from __future__ import annotations

import numpy as np


class BiasTable:
    """Net command counts per (state, action) and the zero-sum bias derived from them.

    :param mask: ``bool`` array ``(n_states, n_actions)``, the applicable options of each state.
    """

    def __init__(self, mask: np.ndarray) -> None:
        self.mask = np.asarray(mask, dtype=bool)
        self._revisions = [0] * len(self.mask)
        self.counts = np.zeros(self.mask.shape, dtype=np.int64)

    @property
    def counts(self) -> np.ndarray:
        """Net command counts per (state, action), read-only (change them by commands)."""
        view = self._counts.view()
        view.setflags(write=False)
        return view

    @counts.setter
    def counts(self, counts: np.ndarray) -> None:
        counts = np.array(counts, dtype=np.int64, copy=True)
        if counts.shape != self.mask.shape:
            raise ValueError(f"bias counts have shape {counts.shape}, mask {self.mask.shape}")
        self._counts = counts
        self._bias = self._derive(counts, self.mask)
        self._rows: list[list[float]] = self._bias.tolist()
        self._revisions = [r + 1 for r in self._revisions]

    def _derive(self, counts: np.ndarray, mask: np.ndarray) -> np.ndarray:
        """``c - mean(c)`` over the applicable actions, 0 elsewhere (rows or the table)."""
        n = np.maximum(mask.sum(axis=-1, keepdims=True), 1)
        total = np.where(mask, counts, 0).sum(axis=-1, keepdims=True)
        return np.where(mask, counts - total / n, 0.0)

    def encourage(self, state: int, action: int) -> None:
        """A command for ``action`` in ``state`` (an action command, a subgoal route step)."""
        self._add(state, action, +1)

    def discourage(self, state: int, action: int) -> None:
        """A "discourage" command against ``action`` in ``state``."""
        self._add(state, action, -1)

    def _add(self, state: int, action: int, sign: int) -> None:
        if not self.mask[state, action]:
            raise ValueError(f"action {action} is not applicable in state {state}")
        self._counts[state, action] += sign
        # Only this row's bias changes: derive it again, not the table (commands are rare,
        # reads happen at every update).
        self._bias[state] = self._derive(self._counts[state], self.mask[state])
        self._rows[state] = self._bias[state].tolist()
        self._revisions[state] += 1

    def bias(self, state: int | None = None) -> np.ndarray:
        """The bias table (or one state's row), a copy; 0 on inapplicable actions."""
        return (self._bias if state is None else self._bias[state]).copy()

    def value(self, state: int, action: int) -> float:
        """``bias(state, action)`` without copying a row (the learners' hot path: read from
        the Python floats of the derived rows, not as a numpy scalar)."""
        return self._rows[state][action]

    def revision(self, state: int) -> int:
        """A number that changes whenever a command changes ``state``'s row."""
        return self._revisions[state]

    def state_dict(self) -> dict[str, np.ndarray]:
        return {"mask": self.mask.copy(), "counts": self.counts.copy()}

    @classmethod
    def from_state_dict(cls, state: dict[str, np.ndarray]) -> BiasTable:
        table = cls(state["mask"])
        table.counts = state["counts"]
        return table
