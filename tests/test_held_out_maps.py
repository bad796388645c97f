"""The second held-out set of ``ugrl transfer``: other styles, as their script draws them."""

from __future__ import annotations

import importlib.util
from pathlib import Path

from envs.maps import load_map
from envs.smdp import build_option_model

ROOT = Path(__file__).resolve().parents[1]


def test_the_held_out_maps_are_what_their_script_draws(tmp_path: Path) -> None:
    spec = importlib.util.spec_from_file_location("held", ROOT / "scripts" / "held_out_maps.py")
    assert spec is not None and spec.loader is not None
    script = importlib.util.module_from_spec(spec)
    spec.loader.exec_module(script)
    plain, zoned = tmp_path / "styled", tmp_path / "zoned"
    assert script.main(["--out", str(plain), "--zoned-out", str(zoned)]) == 0
    styles = [style for style, _, _ in script.HELD_OUT]
    for folder, drawn in (("styled", plain), ("zoned_styled", zoned)):
        shipped = ROOT / "envs" / "maps" / folder
        assert sorted(p.stem for p in shipped.glob("*.txt")) == sorted(styles)
        for style in styles:
            path = shipped / f"{style}.txt"
            assert (drawn / path.name).read_text() == path.read_text(), path
            gmap = load_map(path)
            assert gmap.has_zone == (folder == "zoned_styled")
            model = build_option_model(gmap)
            assert model.goal not in model.starts and len(model.starts) >= 5
