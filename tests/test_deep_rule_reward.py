"""The user-reward network learns a rule over paths on one map and applies it on another.

A user who judges options by their paths ("not the straight-line controller", "not near the
walls") discourages what the rule dislikes on map A; the network, fitted on those commands
alone, must rank the options of map B, where nothing was said, the same way
(:func:`ugrl.deep.generalisation.rule_ranking`: the fraction of (disliked, liked) pairs of a
state of map B ranked right; 0.5 is chance).
"""

from __future__ import annotations

import pytest

from envs.maps import generate_map
from envs.rule_users import KeepClear, PreferPrimitive
from ugrl.deep.generalisation import rule_ranking

SOURCE, TARGET = generate_map(40, seed=11), generate_map(40, seed=23)


pytestmark = pytest.mark.usefixtures("one_torch_thread")


def test_discouraged_lines_on_one_map_make_harmonic_preferred_on_another() -> None:
    assert rule_ranking(PreferPrimitive("line"), SOURCE, TARGET, option_paths=False) > 0.95


@pytest.mark.parametrize("seed", [0, 1])
def test_a_clearance_rule_carries_over_only_with_path_features(seed: int) -> None:
    rule = KeepClear(2.5)
    with_paths = rule_ranking(rule, SOURCE, TARGET, option_paths=True, seed=seed)
    without = rule_ranking(rule, SOURCE, TARGET, option_paths=False, seed=seed)
    print(f"keep_clear 2.5 on an unseen map: {with_paths:.3f} with paths, {without:.3f} without")
    assert with_paths > 0.85
    assert with_paths > without + 0.1
