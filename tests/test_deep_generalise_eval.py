"""Deep evaluation across maps: loops counted, per-map rows that sum to the totals, zero-shot
evaluation of a trained run with no optimiser step, value-iteration configs."""

from __future__ import annotations

import json
from pathlib import Path
from types import SimpleNamespace
from typing import Any

import numpy as np
import pytest
import torch as th
import yaml

from algos.tabular import SMDPQLearner
from envs.deep_nav import DeepNavEnv
from envs.maps import generate_map
from tests.strategies import make_model
from ugrl.cli import main
from ugrl.config import ConfigError
from ugrl.deep import evaluate_deep_agent, load_deep_config, run_dir, train
from ugrl.deep.rollouts import StartOutcome, evaluate_tabular, has_revisit, summarise

HANDMADE = Path(__file__).resolve().parent.parent / "envs" / "maps" / "handmade"


class ShuttleAgent:
    """Greedy stand-in that never heads for the goal: in every state the first applicable
    option to another via point, so its routes come back to a via point (a loop) before the
    ``max_options`` cap. A function of the observation alone, as a policy is."""

    gamma = 0.99

    def __init__(self, env: DeepNavEnv) -> None:
        self.slots = env.max_via

    def predict(self, obs: dict[str, np.ndarray], deterministic: bool = True) -> tuple[Any, None]:
        masks = np.atleast_2d(obs["action_mask"])
        goals = np.atleast_3d(obs["slots"]).reshape(len(masks), self.slots, -1)[:, :, 8]
        actions = []
        for mask, goal in zip(masks, goals.argmax(axis=1), strict=True):
            allowed = [int(a) for a in np.flatnonzero(mask)]
            away = [a for a in allowed if a % self.slots != goal]
            actions.append((away or allowed or [0])[0])  # the goal: nothing applies
        return np.array(actions), None


def test_a_looping_greedy_route_is_detected_and_counted() -> None:
    env = DeepNavEnv(generate_map(24, seed=0), max_via=8, grid_size=12, max_options=10)
    stats = evaluate_deep_agent(ShuttleAgent(env), env)  # type: ignore[arg-type]
    assert stats.loops > 0
    assert stats.loops == sum(row.loops for row in stats.per_map)
    # a failed start counts at its capped duration, never dropped
    assert np.isfinite(stats.ratio_capped) and stats.ratio_capped > 1.0


def test_revisit_of_any_via_point_is_a_loop() -> None:
    assert not has_revisit(0, [(0, 5), (3, 7)])
    assert has_revisit(0, [(0, 5), (3, 7), (0, 5)])
    assert has_revisit(0, [(0, 5), (3, 7), (4, 1), (3, 2)])


def test_per_map_rows_sum_to_the_totals() -> None:
    rng = np.random.default_rng(0)
    outcomes = [
        [
            StartOutcome(bool(s), bool(lp), float(d), 1.0 + float(d) / 3)
            for s, lp, d in zip(
                rng.integers(0, 2, n), rng.integers(0, 2, n), rng.uniform(1, 9, n), strict=True
            )
        ]
        for n in (3, 5, 1)
    ]
    stats = summarise(outcomes, ["a", "b", "c"], 0.99)
    rows = stats.per_map
    assert sum(r.starts for r in rows) == 9
    assert sum(r.successes for r in rows) == round(stats.success * 9)
    assert sum(r.loops for r in rows) == stats.loops
    weighted = sum(r.duration_ratio * r.starts for r in rows) / 9
    assert weighted == pytest.approx(stats.ratio_capped)


TINY = {
    "seed": 0,
    "maps": {"train": [{"generate": {"size": 24, "seed": 0}}]},
    "env": {
        "max_options": 20,
        "random_start": True,
        "max_via": 16,
        "grid_size": 12,
        "option_graph": True,
    },
    "agent": {
        "buffer_size": 1000,
        "learning_starts": 50,
        "target_update_interval": 100,
        "value_iteration": True,
        "graph_rounds": 0,
        "grid_encoder": False,
    },
    "train": {"total_timesteps": 120, "checkpoint_every": 60, "log_interval": 5},
    "evaluate": {"eval_every": 60},
}


def test_checkpoint_is_evaluated_zero_shot_without_an_optimiser_step(
    tmp_path: Path, monkeypatch: pytest.MonkeyPatch, capsys: pytest.CaptureFixture[str]
) -> None:
    data = {**TINY, "train": {**TINY["train"], "out": str(tmp_path / "runs")}}
    path = tmp_path / "tiny.yaml"
    path.write_text(yaml.safe_dump(data), encoding="utf-8")
    config = load_deep_config(path)
    train(config, source=path)
    assert "eval success" in capsys.readouterr().out  # progress lines on stdout
    folder = run_dir(config, path)

    def no_step(*args: object, **kwargs: object) -> None:
        raise AssertionError("an optimiser step during a zero-shot evaluation")

    monkeypatch.setattr(th.optim.Adam, "step", no_step)
    maps = [str(HANDMADE / name) for name in ("spiral.txt", "zigzag.txt", "cave.txt")]
    out = tmp_path / "eval"
    code = main(["evaluate-deep", "--checkpoint", str(folder), "--maps", *maps, "--out", str(out)])
    assert code == 0
    metrics = json.loads((out / "metrics.json").read_text(encoding="utf-8"))
    zero = metrics["zero_shot"]
    assert [r["map"] for r in metrics["per_map"]] == ["spiral", "zigzag", "cave"]
    assert sum(r["starts"] for r in metrics["per_map"]) == zero["starts"]
    assert sum(r["loops"] for r in metrics["per_map"]) == zero["loops"]
    assert sum(r["successes"] for r in metrics["per_map"]) == round(
        zero["success"] * zero["starts"]
    )
    assert zero["success"] >= 0.95 and zero["loops"] == 0  # value iteration reaches every hop
    assert "| spiral |" in (out / "report.md").read_text(encoding="utf-8")


def test_value_iteration_needs_the_option_graph(tmp_path: Path) -> None:
    data = {**TINY, "env": {**TINY["env"], "option_graph": False}}
    path = tmp_path / "bad.yaml"
    path.write_text(yaml.safe_dump(data), encoding="utf-8")
    with pytest.raises(ConfigError, match="option_graph"):
        load_deep_config(path)


def test_style_of_reads_the_generators_names_only() -> None:
    from envs.map_styles import generate_styled_map
    from envs.maps import load_map
    from ugrl.deep.run_config import style_of

    assert style_of(generate_styled_map("cave_walk", 24, 30, 3)) == "cave_walk"
    assert style_of(generate_map(24, seed=1)) == "rooms"
    assert style_of(load_map(HANDMADE / "spiral.txt")) == "listed"  # named like a style


def test_a_tabular_route_into_a_state_without_options_fails_there() -> None:
    """A corridor 0 -> 1 -> 2 (goal) whose middle via point has no option: the greedy route
    from 0 stops at 1 and counts as a failed start, not an error."""
    mask = np.zeros((3, 6), dtype=bool)
    mask[0, 1] = True  # 0 -> 1; nothing applies at 1
    model = make_model(mask, np.full((3, 6), 2.0), goal=2)
    env = SimpleNamespace(model=model, max_options=10, gmap=SimpleNamespace(name="dead end"))
    learner = SMDPQLearner(mask, 0.99, 1.0, 0.0)
    stats = evaluate_tabular(learner, env, 0.99, shortest=np.array([4.0, np.inf, 0.0]))  # type: ignore[arg-type]
    assert stats.success == 0.0 and stats.per_map[0].starts == 1
