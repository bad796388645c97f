from pathlib import Path

import pytest

from tests.conftest import config_path
from ugrl.config import ConfigError
from ugrl.config_checks import load_config


def write(tmp_path: Path, text: str) -> Path:
    path = tmp_path / "run.yaml"
    path.write_text(text, encoding="utf-8")
    return path


def test_the_bundled_configs_validate() -> None:
    config = load_config(config_path("paper.yaml"))
    assert config.subgoal is not None and config.loop is not None


@pytest.mark.parametrize(
    ("text", "message"),
    [
        ("learner: {gamma: 1.5}", "learner.gamma"),
        ("learner: {gama: 0.9}", "learner.gama"),
        ("user_reward: {lam: 0.7, kappa: 0.6}", "lam < kappa"),
        ("user_reward: {horizon: 0}", "horizon"),
        ("map: {name: default, path: x.txt}", "exactly one of"),
        ("surprise: 1", "surprise"),
        ("env: [1, 2]", "env"),
        ("- just a list", "top level must be a mapping"),
        ("learner: {gamma: [0.9", "not valid YAML"),
        ("", "the config is empty"),
        ("# only a comment\n", "the config is empty"),
        ("seed: true", "seed: Input should be a valid integer"),
        ("seed: '3'", "seed: Input should be a valid integer"),
        ("seed: 1.0", "seed: Input should be a valid integer"),
    ],
)
def test_bad_configs_name_the_problem(tmp_path: Path, text: str, message: str) -> None:
    with pytest.raises(ConfigError, match=message):
        load_config(write(tmp_path, text))


def test_missing_file_is_named(tmp_path: Path) -> None:
    with pytest.raises(ConfigError, match="cannot read config"):
        load_config(tmp_path / "absent.yaml")


def test_a_device_or_folder_as_config_is_refused_at_once(tmp_path: Path) -> None:
    """/dev/zero would be read for ever: only regular files are read, with a size cap."""
    link = tmp_path / "zero.yaml"
    link.symlink_to("/dev/zero")
    with pytest.raises(ConfigError, match=r"not a regular file \(a device, pipe or socket\)"):
        load_config(link)
    with pytest.raises(ConfigError, match=r"not a regular file \(a folder\)"):
        load_config(tmp_path)


def test_an_explicit_empty_mapping_takes_every_default(tmp_path: Path) -> None:
    assert load_config(write(tmp_path, "{}"), check_via_points=False).seed == 0
