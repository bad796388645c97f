"""The evaluation harness end to end on a tiny grid, its config, CLI and determinism."""

from __future__ import annotations

import json
import sys
from pathlib import Path

import numpy as np
import pytest

from envs.simulated_users import AdversarialUser, HelpfulUser, NoisyUser, SparseUser
from envs.users import Decision
from ugrl.cli import main
from ugrl.config import ConfigError, RunConfig
from ugrl.evaluation.backends import MissingExtraError
from ugrl.evaluation.report import write_report
from ugrl.evaluation.runs import run_evaluation, run_grid
from ugrl.evaluation.schema import RUN_METRICS, EvalConfig, load_eval_config
from ugrl.evaluation.statistics import check_run_record, mean_ci
from ugrl.experiments.common import build_setup

TINY = {
    "seeds": 2,
    "episodes": 40,
    "command_episodes": 15,
    "workers": 1,
    "methods": ["ours", "unbounded"],
    "users": ["helpful", "adversarial"],
    "maps": [
        {
            "label": "default",
            "map": {"name": "default"},
            "preferred": "via-007",
            "loop": ["via-003", "via-004"],
        }
    ],
}


def test_tiny_grid_end_to_end(tmp_path: Path) -> None:
    config = EvalConfig.model_validate(TINY)
    report = run_evaluation(config, tmp_path, command="pytest")
    text = report.read_text()
    assert "| ours | tabular | helpful |" in text
    assert "| unbounded | tabular | adversarial |" in text
    for user in config.users:
        assert (tmp_path / f"curves_default_{user}.png").stat().st_size > 0
    runs = json.loads((tmp_path / "results.json").read_text())["runs"]
    assert len(runs) == 2 * 2 * 1 * 2
    ours = [r for r in runs if r["method"] == "ours"]
    assert all(r["value"] >= r["guarantee"] for r in ours)


def test_deep_records_stand_beside_the_tabular_methods(tmp_path: Path) -> None:
    """A deep method's runs, as records with the shared metrics, join the same tables."""
    config = EvalConfig.model_validate({**TINY, "episodes": 10, "command_episodes": 3})
    runs = run_grid(config)
    deep = [
        {
            "map": "default",
            "method": "deep_tamer",
            "title": "Deep TAMER",
            "user": "helpful",
            "seed": k,
            "family": "deep",
            **dict.fromkeys(RUN_METRICS),
            "success": True,
            "value": 0.9,
            "value_min": 0.8,
            "loops": False,
            "commands": 4,
        }
        for k in range(2)
    ]
    text = write_report(config, runs + deep, tmp_path, 0.0, "pytest").read_text()
    assert (
        "| deep_tamer | deep | helpful | 1.00 ± 0.00 | 0.900 ± 0.000 | 0.800 ± 0.000 "
        "| 0.00 ± 0.00 |" in text
    )
    assert "`deep_tamer` = Deep TAMER" in text
    pivot = text.split("### Task value kept")[1].split("###")[0]
    assert "| ours | tabular |" in pivot
    assert "| deep_tamer | deep | 0.900 ± 0.000 | - |" in pivot  # not run under adversarial
    with pytest.raises(ValueError, match="lacks value_min"):
        check_run_record({k: v for k, v in deep[0].items() if k != "value_min"})
    with pytest.raises(ValueError, match="family"):
        check_run_record({**deep[0], "family": "neural"})


def test_results_do_not_depend_on_the_number_of_workers() -> None:
    config = EvalConfig.model_validate({**TINY, "episodes": 20, "command_episodes": 5})
    serial = run_grid(config, workers=1)
    parallel = run_grid(config, workers=2)
    assert json.dumps(serial, sort_keys=True) == json.dumps(parallel, sort_keys=True)


def test_ray_backend_missing_names_the_extra(
    monkeypatch: pytest.MonkeyPatch, tmp_path: Path, capsys: pytest.CaptureFixture[str]
) -> None:
    import yaml

    monkeypatch.setitem(sys.modules, "ray", None)  # `import ray` now raises ImportError
    config = EvalConfig.model_validate(
        {**TINY, "seeds": 1, "episodes": 2, "command_episodes": 1, "backend": "ray"}
    )
    with pytest.raises(MissingExtraError, match=r"pip install -c constraints.txt -e '\.\[ray\]'"):
        run_grid(config)
    path = tmp_path / "tiny.yaml"
    path.write_text(yaml.safe_dump({**TINY, "seeds": 1, "episodes": 2, "command_episodes": 1}))
    assert main(["evaluate", str(path), "--out", str(tmp_path / "o"), "--backend", "ray"]) == 2
    assert "'.[ray]'" in capsys.readouterr().err
    assert EvalConfig().backend == "local"


def test_ray_backend_gives_the_local_results() -> None:
    pytest.importorskip("ray")
    config = EvalConfig.model_validate(
        {**TINY, "users": ["helpful"], "episodes": 20, "command_episodes": 5, "workers": 2}
    )
    local = run_grid(config, backend="local")
    remote = run_grid(config, backend="ray")
    assert [(r["method"], r["seed"]) for r in remote] == [
        ("ours", 0),
        ("ours", 1),
        ("unbounded", 0),
        ("unbounded", 1),
    ]
    assert json.dumps(remote, sort_keys=True) == json.dumps(local, sort_keys=True)


def test_bundled_config_validates_and_bad_keys_are_named(tmp_path: Path) -> None:
    config = load_eval_config(Path(__file__).parent.parent / "configs" / "eval_peers.yaml")
    assert config.seeds >= 10
    bad = tmp_path / "bad.yaml"
    bad.write_text("seeds: 0\nmethods: [ours, nope]\n")
    with pytest.raises(ConfigError, match="seeds") as err:
        load_eval_config(bad)
    assert "methods" in str(err.value)


def test_cli_evaluate_smoke(tmp_path: Path) -> None:
    import yaml

    path = tmp_path / "tiny.yaml"
    path.write_text(yaml.safe_dump({**TINY, "seeds": 1, "episodes": 10, "command_episodes": 3}))
    assert main(["evaluate", str(path), "--out", str(tmp_path / "out")]) == 0
    assert (tmp_path / "out" / "report.md").exists()


def test_mean_ci() -> None:
    mean, half = mean_ci([1.0, 2.0, 3.0])
    assert mean == pytest.approx(2.0)
    assert half == pytest.approx(4.302652729911275 / np.sqrt(3))
    assert np.isnan(mean_ci([1.0])[1])


def _decision(setup, episode: int, step: int, state: str) -> Decision:
    model = setup.model
    s = model.state_index(state)
    proposed = model.action_name(int(np.flatnonzero(model.mask[s])[0]))
    return Decision(episode, step, state, proposed, model, setup.env.gmap)


def test_simulated_users() -> None:
    setup = build_setup(RunConfig())
    d0 = _decision(setup, 0, 0, "start")
    assert HelpfulUser("via-007", {0}).command(d0).target == "via-007"  # type: ignore[union-attr]
    assert HelpfulUser("via-007", {1}).command(d0) is None
    wrong = [NoisyUser("via-007", {0}, error=1.0, seed=s).command(d0) for s in range(5)]
    assert all(c is not None and c.target not in ("via-007", "via-005") for c in wrong)  # type: ignore[union-attr]
    answers = [SparseUser("via-007", {0}, rate=0.5, seed=s).command(d0) for s in range(40)]
    assert 5 < sum(a is not None for a in answers) < 35
    adversary = AdversarialUser("via-003", "via-004", {0})
    assert adversary.command(_decision(setup, 0, 3, "via-003")).target == "via-004"  # type: ignore[union-attr]
    model = setup.model
    s = model.state_index("via-002")
    toward = model.action_index("line", "via-004")
    if model.mask[s, toward]:
        command = adversary.command(
            Decision(0, 1, "via-002", model.action_name(toward), model, setup.env.gmap)
        )
        assert command is not None and command.kind == "discourage"


def test_cli_benchmark_fast(tmp_path: Path) -> None:
    # harmonic and deep have their own tests; here only the wiring and the tabular rows
    assert main(["benchmark", "--fast", "--skip", "harmonic,deep", "--out", str(tmp_path)]) == 0
    results = json.loads((tmp_path / "benchmark.json").read_text())
    assert results["env"]["options_per_s"] > 0
    assert results["learners"]["methods"]["ours"]["ratio_to_ours"] == pytest.approx(1.0)
    assert results["deep"]["status"] == "skipped"


def test_new_peers_run_in_the_harness_and_the_report_counts_commands(tmp_path: Path) -> None:
    """The learning-from-interventions peers, COACH and PIES run through the grid; the
    report gives every method's commands received, with intervals, beside the numbers of
    the users who react to the learner."""
    methods = ["hg_dagger", "iwr", "coach", "pies"]
    config = EvalConfig.model_validate(
        {**TINY, "episodes": 12, "command_episodes": 4, "methods": methods}
    )
    text = run_evaluation(config, tmp_path, command="pytest").read_text()
    runs = json.loads((tmp_path / "results.json").read_text())["runs"]
    assert len(runs) == len(methods) * 2 * 2
    counts = text.split("### Commands received")[1].split("###")[0]
    reactive = text.split("### Users who react to the learner")[1].split("###")[0]
    for method in methods:
        cells = [r["commands"] for r in runs if r["method"] == method and r["user"] == "helpful"]
        assert f"| {method} | tabular | {np.mean(cells):.0f} ± " in counts
        adversarial = [
            r["commands"] for r in runs if r["method"] == method and r["user"] == "adversarial"
        ]
        assert min(adversarial) > 0
        assert f"| {method} | tabular | adversarial |" in reactive
        assert f" {np.mean(adversarial):.0f} ± " in reactive
        assert f"`{method}` = " in text
    assert "| helpful |" not in reactive  # the helpful user does not react to proposals


def test_cli_reduces_the_grid_and_refuses_a_bad_override(tmp_path: Path, capsys) -> None:
    import yaml

    path = tmp_path / "grid.yaml"
    path.write_text(yaml.safe_dump(TINY))
    out = tmp_path / "out"
    flags = ["--seeds", "1", "--episodes", "8", "--command-episodes", "2", "--users", "helpful"]
    assert main(["evaluate", str(path), "--out", str(out), *flags, "--methods", "pies"]) == 0
    runs = json.loads((out / "results.json").read_text())["runs"]
    assert [(r["method"], r["user"], r["seed"], r["episodes"]) for r in runs] == [
        ("pies", "helpful", 0, 8)
    ]
    assert runs[0]["options"] >= 8  # every episode executes at least one option
    assert "Seeds 0..0 (1 per cell); 8 episodes" in (out / "report.md").read_text()
    bad = ["--episodes", "5", "--command-episodes", "6", "--force"]
    assert main(["evaluate", str(path), "--out", str(out), *bad]) == 2
    assert "command_episodes must be <= episodes" in capsys.readouterr().err
