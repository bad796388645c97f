import numpy as np
import pytest
from hypothesis import given
from hypothesis import strategies as st

from algos.bias import BiasTable


def test_encourage_matches_the_update_rule() -> None:
    mask = np.array([[True, True, False, True]])
    table = BiasTable(mask)
    table.encourage(0, 1)
    np.testing.assert_allclose(table.bias(0), [-1 / 3, 2 / 3, 0.0, -1 / 3])


def test_discourage_is_the_mirror_image() -> None:
    mask = np.array([[True, True, True, True]])
    table = BiasTable(mask)
    table.discourage(0, 2)
    np.testing.assert_allclose(table.bias(0), [0.25, 0.25, -0.75, 0.25])


@given(st.lists(st.tuples(st.integers(0, 4), st.sampled_from([1, -1])), max_size=200))
def test_bias_sums_to_zero(commands: list[tuple[int, int]]) -> None:
    table = BiasTable(np.ones((1, 5), dtype=bool))
    for action, sign in commands:
        (table.encourage if sign > 0 else table.discourage)(0, action)
    assert abs(table.bias(0).sum()) < 1e-9


@given(st.integers(1, 50), st.integers(2, 7))
def test_commanding_every_action_equally_cancels_exactly(rounds: int, n: int) -> None:
    table = BiasTable(np.ones((2, n), dtype=bool))
    for _ in range(rounds):
        for action in range(n):
            table.encourage(0, action)
    assert np.all(table.bias() == 0.0)


def test_inapplicable_command_is_refused() -> None:
    table = BiasTable(np.array([[True, False]]))
    with pytest.raises(ValueError, match="not applicable"):
        table.encourage(0, 1)


def test_state_dict_round_trip() -> None:
    table = BiasTable(np.ones((2, 3), dtype=bool))
    table.encourage(1, 2)
    restored = BiasTable.from_state_dict(table.state_dict())
    np.testing.assert_array_equal(restored.bias(), table.bias())


def test_a_single_applicable_option_has_bias_zero() -> None:
    """``c - mean(c)`` over one applicable option is 0 whatever the commands."""
    table = BiasTable(np.array([[False, True, False], [True, True, False]]))
    for _ in range(3):
        table.encourage(0, 1)
    table.discourage(1, 0)
    np.testing.assert_array_equal(table.bias(0), [0.0, 0.0, 0.0])
    np.testing.assert_allclose(table.bias(1), [-0.5, 0.5, 0.0])
    assert table.value(0, 1) == 0.0 and table.value(1, 1) == 0.5
    restored = BiasTable.from_state_dict(table.state_dict())
    np.testing.assert_array_equal(restored.bias(), table.bias())
    assert restored.value(1, 1) == 0.5  # the rows the learners read follow the counts too


def test_counts_of_the_wrong_shape_are_refused() -> None:
    table = BiasTable(np.ones((2, 3), dtype=bool))
    for shape in [(3, 2), (1, 3)]:  # (1, 3) would broadcast silently without the check
        with pytest.raises(ValueError, match=r"bias counts have shape"):
            BiasTable.from_state_dict({"mask": table.mask, "counts": np.zeros(shape)})


def test_revisions_increase_with_every_change_and_never_repeat() -> None:
    """A row's revision is a cache key: it must never come back to an earlier value."""
    table = BiasTable(np.ones((2, 3), dtype=bool))
    seen = [table.revision(0)]
    table.encourage(0, 1)
    seen.append(table.revision(0))
    table.discourage(0, 2)
    seen.append(table.revision(0))
    table.counts = np.zeros((2, 3), dtype=np.int64)  # the setter changes every row
    seen.append(table.revision(0))
    table.encourage(0, 0)
    seen.append(table.revision(0))
    assert seen == sorted(set(seen)), seen
    assert table.revision(1) > 0
