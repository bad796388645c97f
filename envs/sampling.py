"""Seeded sampling shared by the envs and the learners' hot loops."""

from __future__ import annotations

from collections.abc import Sequence
from typing import TypeVar

import numpy as np

T = TypeVar("T")


def uniform_choice(rng: np.random.Generator, items: Sequence[T] | np.ndarray) -> T:
    """One of ``items`` drawn uniformly: the very draw of ``rng.choice(items)``.

    ``Generator.choice`` spends most of its time on argument handling (it converts and
    checks its input on every call); for a 1-D population it draws ``rng.integers(0, n)``
    and indexes, which this does directly, about five times faster, so seeded runs are
    unchanged (``tests/test_sampling.py`` checks the streams).
    """
    n = len(items)
    if n == 0:
        raise ValueError("cannot choose from an empty population")
    return items[int(rng.integers(0, n))]
