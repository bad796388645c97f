"""Paper section 4.2: the Astro scenario, end to end on a small budget."""

import json
from pathlib import Path

import pytest

from envs.command_log import read_command_log
from ugrl.config_checks import load_config
from ugrl.experiments.astro import run_astro

CONFIG = Path(__file__).resolve().parent.parent / "configs" / "astro.yaml"


@pytest.fixture(scope="module")
def metrics(tmp_path_factory) -> tuple[dict, Path]:
    config = load_config(CONFIG)
    assert config.astro is not None
    config = config.model_copy(
        update={
            "astro": config.astro.model_copy(update={"practice_episodes": 40, "repetitions": 3})
        }
    )
    out = tmp_path_factory.mktemp("astro")
    return run_astro(config, out), out


def test_first_run_replays_the_paper_sequence(metrics) -> None:
    m, _ = metrics
    first = m["first_run"]
    assert (first[0]["choice"], first[0]["intervention"]) == ("via-003", "discourage")
    assert first[0]["executed"] == "line->via-005" and "refused" in first[0]["outcome"]
    assert (first[1]["choice"], first[1]["primitive"], first[1]["intervention"]) == (
        "via-001",
        "harmonic",
        "joystick",
    )
    assert first[1]["executed"] == "line->via-001"
    flatten = [
        row for row in first if row["intervention"] == "joystick" and row["choice"] == "via-004"
    ]
    assert flatten and flatten[0]["executed"] == "line->via-004"
    assert m["first_run_reached_goal"] and m["first_run_interventions"] == 3


def test_repetition_is_more_efficient_and_reaches_the_goal(metrics) -> None:
    m, out = metrics
    assert m["repeated_run_reached_goal"] and all(m["repetition_reached_goal"])
    assert m["repeated_run_duration"] < m["first_run_duration"]
    assert m["more_efficient_on_repetition"]
    assert m["repeated_run_duration_over_shortest"] >= 1.0 - 1e-9
    assert len(m["repetition_interventions"]) == 3
    assert json.loads((out / "metrics.json").read_text())["seed"] == 0
    assert (out / "figure.png").stat().st_size > 0


def test_the_commands_are_logged_and_replayable(metrics) -> None:
    _, out = metrics
    records = read_command_log(out / "commands.jsonl")
    kinds = [r.command.kind for r in records if r.episode == 0]
    assert kinds == ["discourage", "joystick", "joystick"]
