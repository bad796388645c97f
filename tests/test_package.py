"""The installable package: version, public API, bundled data from any folder, the wheel."""

from __future__ import annotations

import os
import shutil
import subprocess
import sys
import sysconfig
from importlib import metadata
from pathlib import Path

import pytest

import ugrl
from envs.maps import MapError, load_map
from ugrl.cli import main
from ugrl.config import MapConfig, map_from_config
from ugrl.package_data import CONFIG_DIR, package_dir

ROOT = Path(__file__).resolve().parents[1]


def test_version_comes_from_the_package_metadata(capsys: pytest.CaptureFixture[str]) -> None:
    with pytest.raises(SystemExit) as done:
        main(["--version"])
    assert done.value.code == 0
    assert capsys.readouterr().out.strip() == f"ugrl {metadata.version('ugrl')}"
    assert ugrl.__version__ == metadata.version("ugrl")


def test_every_public_name_resolves() -> None:
    names = set(ugrl.__all__) - {"__version__"}
    assert names == set(ugrl._EXPORTS)
    for name in sorted(names):
        value = getattr(ugrl, name)
        assert value == CONFIG_DIR if name == "CONFIG_DIR" else value.__name__ == name
    with pytest.raises(AttributeError, match="no attribute 'nothing'"):
        _ = ugrl.nothing  # type: ignore[attr-defined]


def _python(code: str, cwd: Path) -> str:
    done = subprocess.run(
        [sys.executable, "-c", code], cwd=cwd, capture_output=True, text=True, check=True
    )
    return done.stdout


def test_import_ugrl_and_the_guarantee_do_not_load_torch(tmp_path: Path) -> None:
    code = (
        "import sys, ugrl\n"
        "print('torch' in sys.modules)\n"
        "from ugrl.cli import main\n"
        "main(['guarantee'])\n"
        "print('torch' in sys.modules)\n"
    )
    out = _python(code, tmp_path).splitlines()
    assert out[0] == "False" and out[-1] == "False"
    assert "0.1667 of the optimum" in "\n".join(out)


def test_bundled_data_is_found_from_another_folder(
    tmp_path: Path, monkeypatch: pytest.MonkeyPatch
) -> None:
    monkeypatch.chdir(tmp_path)
    assert (CONFIG_DIR / "paper.yaml").is_file() and (CONFIG_DIR / "zoo" / "dqn.yml").is_file()
    assert (package_dir("ugrl.live", "static") / "index.html").is_file()
    # a config's relative map path (configs/deep_generalise.yaml) falls back to the package's
    relative = Path("envs/maps/handmade/cave.txt")
    gmap = map_from_config(MapConfig(path=relative))
    assert gmap.source == str(package_dir("envs", "maps", "handmade", "cave.txt"))
    assert gmap.name == "cave" and gmap.via_points == load_map(gmap.source).via_points
    with pytest.raises(MapError, match=r"nowhere\.txt: cannot read map file"):
        map_from_config(MapConfig(path=Path("envs/maps/handmade/nowhere.txt")))


def test_a_map_in_the_working_folder_comes_first(
    tmp_path: Path, monkeypatch: pytest.MonkeyPatch
) -> None:
    mine = tmp_path / "envs" / "maps" / "handmade" / "cave.txt"
    mine.parent.mkdir(parents=True)
    shutil.copy(package_dir("envs", "maps", "astro.txt"), mine)
    monkeypatch.chdir(tmp_path)
    gmap = map_from_config(MapConfig(path=Path("envs/maps/handmade/cave.txt")))
    assert gmap.source == "envs/maps/handmade/cave.txt"
    assert gmap.via_points == load_map(mine).via_points


def _files(folder: Path) -> list[str]:
    return sorted(
        str(f.relative_to(folder))
        for f in folder.rglob("*")
        if f.is_file() and "__pycache__" not in f.parts
    )


def _source_copy(target: Path) -> Path:
    """The files a wheel is built from (packages, configs, metadata), without the checkout's
    build leftovers: the build writes into the copy, never into the tree."""
    ignore = shutil.ignore_patterns("__pycache__", "*.egg-info", "build")
    target.mkdir()
    for item in ROOT.iterdir():
        if item.is_dir() and ((item / "__init__.py").is_file() or item.name == "configs"):
            shutil.copytree(item, target / item.name, ignore=ignore)
        elif item.name in ("pyproject.toml", "setup.py", "MANIFEST.in", "README.md", "LICENSE"):
            shutil.copy(item, target / item.name)
    return target


@pytest.mark.slow
def test_the_wheel_runs_from_another_folder(tmp_path: Path) -> None:
    """Build the wheel, install it into a fresh venv that borrows this interpreter's installed
    dependencies (no download, no torch install), and run the two README commands elsewhere."""
    source = _source_copy(tmp_path / "source")
    dist = tmp_path / "dist"
    pip = [sys.executable, "-m", "pip", "--disable-pip-version-check"]
    offline = ["--no-deps", "--no-build-isolation", "--no-index", "-q"]
    subprocess.run(
        [*pip, "wheel", *offline, "-w", dist, source],
        check=True,
        capture_output=True,
    )
    (wheel,) = dist.glob("ugrl-*.whl")
    venv = tmp_path / "venv"
    subprocess.run([sys.executable, "-m", "venv", "--without-pip", venv], check=True)
    python = venv / "bin" / "python"
    subprocess.run(
        [*pip, "--python", python, "install", "--no-deps", "--no-index", "-q", wheel],
        check=True,
        capture_output=True,
    )
    site = Path(
        subprocess.check_output(
            [python, "-c", "import sysconfig; print(sysconfig.get_paths()['purelib'])"], text=True
        ).strip()
    )
    deps = {sysconfig.get_paths()["purelib"], sysconfig.get_paths()["platlib"]}
    for source_data, installed in [
        (ROOT / "configs", site / "ugrl" / "configs"),
        (ROOT / "envs" / "maps", site / "envs" / "maps"),
        (ROOT / "perception" / "models", site / "perception" / "models"),
        (ROOT / "ugrl" / "live" / "static", site / "ugrl" / "live" / "static"),
    ]:
        assert _files(installed) == _files(source_data), f"the wheel lacks data of {source_data}"
    (site / "_ugrl_test_deps.pth").write_text("\n".join(sorted(deps)) + "\n", encoding="utf-8")

    elsewhere = tmp_path / "elsewhere"
    elsewhere.mkdir()
    env = {k: v for k, v in os.environ.items() if k != "PYTHONPATH"}
    ugrl_bin = str(venv / "bin" / "ugrl")

    def run(*argv: str) -> str:
        done = subprocess.run(
            [ugrl_bin, *argv], cwd=elsewhere, env=env, capture_output=True, text=True, check=False
        )
        assert done.returncode == 0, done.stderr
        return done.stdout

    where = subprocess.check_output(
        [python, "-c", "import ugrl, envs; print(ugrl.__file__); print(envs.__file__)"],
        cwd=elsewhere,
        env=env,
        text=True,
    )
    assert all(line.startswith(str(site)) for line in where.split()), where
    assert run("--version").strip() == f"ugrl {metadata.version('ugrl')}"
    assert "task value kept from every start: >= 0.1667 of the optimum" in run("guarantee")
    out = run("reproduce", "subgoal", "--out", "sub", "--learner", "tabular")
    assert "new_best_option: harmonic->via-006" in out
    assert (elsewhere / "sub" / "figure.png").stat().st_size > 10_000
