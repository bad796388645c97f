"""Live guidance end to end in a real browser (headless Debian chromium, Playwright).

Skipped when ``/usr/bin/chromium`` or Playwright is missing (CI installs chromium with
``apt-get install -y chromium``). Playwright drives the system browser; it downloads none.
"""

from __future__ import annotations

import os
from collections.abc import Iterator
from pathlib import Path
from typing import Any

import pytest

from algos.guided import run_episode
from envs.command_log import read_command_log
from envs.user_commands import Discourage
from envs.users import NoUser
from tests.conftest import config_path
from ugrl.config import RunConfig
from ugrl.config_checks import load_config
from ugrl.experiments.common import build_setup
from ugrl.live.replay import replay_session
from ugrl.live.server import LiveServer
from ugrl.live.session import LOG_NAME

CHROMIUM = "/usr/bin/chromium"
CHROMIUM_ARGS = [
    "--headless",
    "--no-sandbox",
    "--disable-gpu",
    "--disable-quic",
    "--no-first-run",
    "--disable-background-networking",
    "--disable-component-update",
    "--disable-sync",
]
SUBGOAL = "via-007"


@pytest.fixture
def browser_page(tmp_path: Path) -> Iterator[Any]:
    if not os.path.exists(CHROMIUM):
        pytest.skip(f"{CHROMIUM} is missing (apt-get install -y chromium)")
    sync_api = pytest.importorskip("playwright.sync_api", reason="playwright is not installed")
    profile = tmp_path / "profile"
    profile.mkdir()
    with sync_api.sync_playwright() as playwright:
        context = playwright.chromium.launch_persistent_context(
            str(profile),
            executable_path=CHROMIUM,
            headless=True,
            args=CHROMIUM_ARGS,
            viewport={"width": 1200, "height": 820},
            bypass_csp=True,  # the page forbids eval; the test's probes need it
        )
        try:
            yield context.pages[0] if context.pages else context.new_page()
        finally:
            context.close()


def _wait(page: Any, script: str, timeout: float = 15000) -> None:
    page.wait_for_function(script, timeout=timeout)


def test_a_person_guides_the_robot_from_the_page(
    browser_page: Any,
    small_config: RunConfig,
    tmp_path: Path,
) -> None:
    page = browser_page
    shots = Path(os.environ.get("UGRL_SCREENSHOTS", tmp_path))  # to look at them
    shots.mkdir(parents=True, exist_ok=True)
    out = tmp_path / "session"
    server = LiveServer(small_config, out, host="127.0.0.1", port=0, pace=0.1)
    server.start()
    try:
        page.goto(server.url)
        _wait(page, "window.ugrl && window.ugrl.view.map !== null")
        page.click("#pause")
        _wait(page, "window.ugrl.view.paused")
        page.click("#task")
        _wait(page, "window.ugrl.view.decision !== null")
        first = page.evaluate("window.ugrl.view.decision")
        assert first["episode"] == 0 and first["step"] == 0 and first["options"]

        page.click("#discourage")  # the pending decision's proposal
        x, y = page.evaluate(f"window.ugrl.viaPointClient('{SUBGOAL}')")
        page.mouse.click(x, y)  # tap a via point: subgoal
        page.keyboard.press("ArrowRight")  # joystick
        _wait(page, "document.getElementById('queued').textContent === '3'")
        page.screenshot(path=str(shots / "paused.png"))

        page.click("#pause")  # resume
        _wait(page, "window.ugrl.view.events.some(e => e.type === 'episode_end')", 30000)
        page.screenshot(path=str(shots / "after.png"))
        shown = page.eval_on_selector_all("#log li", "items => items.map(i => i.textContent)")
    finally:
        server.stop()

    records = read_command_log(out / LOG_NAME)
    kinds = [r.command.kind for r in records]
    assert kinds[:3] == ["discourage", "subgoal", "joystick"], records
    assert (records[0].episode, records[0].step) == (0, 0)
    assert records[0].command == Discourage(first["proposed"])
    assert records[1].accepted and records[1].command.target == SUBGOAL  # type: ignore[union-attr]
    assert any(text.startswith(("✓ subgoal", "✗ subgoal")) for text in shown)
    assert server.session.setup.bias.bias().any(), "the commands reached the learner"

    live_route = [step["option"] for step in server.session.steps]
    assert any(step["to"] == SUBGOAL for step in server.session.steps)
    alone = build_setup(small_config)
    unguided = run_episode(
        alone.env, alone.learner, NoUser(), alone.bias, 0, start=alone.env.gmap.start
    )
    assert live_route != [alone.model.action_name(a) for a in unguided.actions]
    assert replay_session(out / LOG_NAME).ok
    assert (shots / "paused.png").stat().st_size > 1000


def test_the_camera_panel_shows_the_detector_during_a_fetch(
    browser_page: Any, tmp_path: Path
) -> None:
    page = browser_page
    shots = Path(os.environ.get("UGRL_SCREENSHOTS", tmp_path))
    shots.mkdir(parents=True, exist_ok=True)
    config = load_config(config_path("retrieval.yaml"))
    server = LiveServer(config, tmp_path / "fetch", host="127.0.0.1", port=0, pace=0.15)
    server.start()
    try:
        page.goto(server.url)
        _wait(page, "window.ugrl && window.ugrl.view.map !== null")
        assert page.is_visible("#camera-panel")
        page.click("#task")
        found = (
            "window.ugrl.view.frame && window.ugrl.view.frame.detection.found &&"
            " document.getElementById('camera').complete &&"
            " document.getElementById('camera').naturalWidth > 0"
        )
        _wait(page, found, 30000)
        assert page.text_content("#det-found") == "found"
        assert page.text_content("#det-distance").endswith(" m")
        page.screenshot(path=str(shots / "retrieval.png"))
        _wait(page, "window.ugrl.view.events.some(e => e.type === 'episode_end')", 30000)
        page.screenshot(path=str(shots / "retrieval_end.png"))
    finally:
        server.stop()
    assert server.session.episodes and server.session.episodes[0].reached_goal
    assert (shots / "retrieval.png").stat().st_size > 1000


def test_the_camera_panel_is_hidden_for_navigation(
    browser_page: Any, small_config: RunConfig, tmp_path: Path
) -> None:
    server = LiveServer(small_config, tmp_path / "nav", host="127.0.0.1", port=0, pace=0)
    server.start()
    try:
        browser_page.goto(server.url)
        _wait(browser_page, "window.ugrl && window.ugrl.view.map !== null")
        assert not browser_page.is_visible("#camera-panel")
    finally:
        server.stop()


@pytest.mark.slow  # the deep agent trains at every option: a minute or more on 2 busy cores
def test_a_person_guides_the_deep_agent_and_its_reward_net_learns(
    browser_page: Any, small_config: RunConfig, tmp_path: Path
) -> None:
    from ugrl.config import with_learner

    config = with_learner(small_config, "deep")
    agent = {**config.learner.deep.agent, "learning_starts": 0, "train_freq": 1, "batch_size": 8}
    deep = config.learner.deep.model_copy(update={"agent": agent})
    config = config.model_copy(update={"learner": config.learner.model_copy(update={"deep": deep})})
    page = browser_page
    shots = Path(os.environ.get("UGRL_SCREENSHOTS", tmp_path))
    shots.mkdir(parents=True, exist_ok=True)
    out = tmp_path / "deep"
    server = LiveServer(config, out, host="127.0.0.1", port=0, pace=0.1)
    server.start()
    shown = (  # the r_U column of the options table
        "Array.from(document.querySelectorAll('#values tbody tr'))"
        ".map(r => r.children[2].textContent)"
    )
    try:
        page.goto(server.url)
        _wait(page, "window.ugrl && window.ugrl.view.map !== null")
        assert page.text_content("#learner") == "deep"
        page.click("#pause")
        _wait(page, "window.ugrl.view.paused")
        page.click("#task")
        _wait(page, "window.ugrl.view.decision !== null", 30000)
        before = page.evaluate(shown)
        x, y = page.evaluate(f"window.ugrl.viaPointClient('{SUBGOAL}')")
        page.mouse.click(x, y)  # a subgoal: its route's options are encouraged
        _wait(page, "document.getElementById('queued').textContent === '1'")
        page.click("#pause")  # resume
        _wait(page, "window.ugrl.view.events.some(e => e.type === 'episode_end')", 180000)
        page.click("#task")
        _wait(page, "window.ugrl.view.decision && window.ugrl.view.decision.episode === 1", 180000)
        after = page.evaluate(shown)
        page.screenshot(path=str(shots / "deep.png"))
    finally:
        server.stop()
    assert before and all(float(v) == 0 for v in before), "no command yet: r_U = 0"
    assert any(float(v) != 0 for v in after), "the command changed the displayed r_U"
    assert server.session.learner.agent.commands.n_commands > 0  # type: ignore[attr-defined]
    assert replay_session(out / LOG_NAME).ok
