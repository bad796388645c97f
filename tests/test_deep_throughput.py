"""The deep agent's throughput measure: the variants it names, side by side in one run."""

from __future__ import annotations

from pathlib import Path

import pytest

from ugrl.deep.ablation import run_ablation
from ugrl.deep.run_config import load_deep_config, with_overrides
from ugrl.deep.throughput import SHIPPED, VARIANTS, measure, prior_pass_ms

CONFIG = Path(__file__).resolve().parent.parent / "configs" / "deep_nav.yaml"


def test_measure_rates_the_named_variants_against_the_first() -> None:
    config = load_deep_config(CONFIG)
    eight = next(name for name in VARIANTS if name.startswith("8 envs"))
    rows = measure(config, samples=64, warmup=64, commands=2, variants=[eight, SHIPPED])
    assert [row["variant"] for row in rows] == [eight, SHIPPED]
    assert all(row["samples_per_s_cpu"] > 0 for row in rows)
    assert rows[0]["ratio"] == 1.0
    assert rows[1]["ratio"] == pytest.approx(
        rows[1]["samples_per_s_cpu"] / rows[0]["samples_per_s_cpu"], abs=0.01
    )


def test_unknown_variants_are_refused_by_name(tmp_path: Path) -> None:
    config = load_deep_config(CONFIG)
    with pytest.raises(ValueError, match="unknown throughput variant 'GPU'"):
        measure(config, samples=8, variants=["GPU"])
    with pytest.raises(ValueError, match=r"unknown ablation variant\(s\) \['nope'\]"):
        run_ablation(config, tmp_path, only=["nope"])


def test_the_prior_pass_is_timed_where_there_is_a_prior() -> None:
    config = load_deep_config(CONFIG)
    with pytest.raises(ValueError, match="no value-iteration prior"):
        prior_pass_ms(config, batch=8, repeats=1)
    with_prior = with_overrides(
        config, {"agent": {"value_iteration": True}, "env": {"option_graph": True}}
    )
    assert prior_pass_ms(with_prior, batch=16, repeats=3) > 0
