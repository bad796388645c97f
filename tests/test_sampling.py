"""``uniform_choice`` draws exactly what ``Generator.choice`` draws (seeded runs rely on it)."""

from __future__ import annotations

import numpy as np
import pytest
from hypothesis import given
from hypothesis import strategies as st

from envs.sampling import uniform_choice


@given(st.integers(0, 2**32 - 1), st.lists(st.integers(1, 40), min_size=1, max_size=50))
def test_same_draws_as_generator_choice(seed: int, sizes: list[int]) -> None:
    ours, numpy = np.random.default_rng(seed), np.random.default_rng(seed)
    for n in sizes:
        items = np.arange(n) * 3 + 1
        assert uniform_choice(ours, items) == numpy.choice(items)
        assert uniform_choice(ours, list(items)) == numpy.choice(list(items))
        assert ours.random() == numpy.random()  # and the streams stay in step


def test_empty_population_is_an_error() -> None:
    with pytest.raises(ValueError, match="empty population"):
        uniform_choice(np.random.default_rng(0), [])
