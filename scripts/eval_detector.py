"""Measure the pink-basket detector on labelled image sets: accuracy and frames per second.

Per set: precision and recall overall and per condition row (pink shade, light level,
occlusion, basket size), bearing and distance errors on clear baskets (at least
``--clear-fraction`` unoccluded, not cut by the border), box IoU, and frames per second of
the detector alone on one core. ``--baseline REV [REV ...]`` runs the detectors of older
commits (``perception/basket.py`` read with ``git show REV:...``, with the colour table
that revision used by default) on the same frames in the same process, so that before
and after are measured side by side; the row table compares the first of them. The
size-based distance uses, for each basket size in the set, the size that
``perception.calibrate`` measures on one rendered square-on frame of it (what
``ugrl calibrate-basket`` does on a photograph).

Example (the report's numbers; a few minutes on one core):
``python scripts/make_basket_dataset.py results/test7128 --hard --n 4000 --seed 7000``
``python scripts/make_basket_dataset.py results/test7320 --hard --n 1500 --seed 7001
--size 320x240``
``taskset -c 1 python scripts/eval_detector.py results/test7128 results/test7320 --baseline
6d2bfd4 be3cd05 --json results/det_test7.json --figure results/det_worst7.png``

``--changes A B`` instead compares two detectors frame by frame (``now``: this tree's): the
frames whose detection differs, those found by one only (with their visible pixels), the
clear baskets whose bearing error moved by more than ``--moved`` deg, and the bearing error
signed away from the image's middle column per apparent width (a lean outwards or
inwards), e.g. ``--changes 11ce110 57906d4`` for what the centre below the rim changed.
"""

from __future__ import annotations

import argparse
import math
import re
import subprocess
import sys
import time
import types
from pathlib import Path
from typing import Any

import cv2
import numpy as np

from envs.basket_frames import render_calibration_frame
from perception.basket import BasketDetector
from perception.calibrate import calibrate_size
from perception.detector_config import DetectorConfig
from perception.drawing import draw_detection
from perception.image_set import Sample, load_labels, load_samples
from perception.metrics import (
    DetectionReport,
    detector_fps,
    evaluate,
    evaluate_rows,
    format_report,
    is_clear,
    matches,
    worst_cases,
)
from ugrl.experiments.common import json_text, write_png

ROOT = Path(__file__).resolve().parents[1]


def _git_show(rev: str, path: str) -> str | None:
    """A file's text at ``rev``; ``None`` when the file did not exist there."""
    out = subprocess.run(
        ["git", "show", f"{rev}:{path}"], cwd=ROOT, capture_output=True, text=True, check=False
    )
    if out.returncode == 0:
        return out.stdout
    if "does not exist" in out.stderr or "exists on disk, but not in" in out.stderr:
        return None
    raise SystemExit(f"cannot read {path} at {rev}: {out.stderr.strip()}")


def _module_at(rev: str, path: str, source: str) -> types.ModuleType:
    """``source`` (``path`` at ``rev``) imported under another name.

    Its numba kernels compile in memory: numba caches a kernel beside its source file, and
    this source has none (today's file must not receive the old revision's kernels)."""
    source = source.replace("@njit(cache=True)", "@njit(cache=False)")
    module = types.ModuleType(f"{Path(path).stem}_at_{rev}")
    module.__file__ = str(ROOT / path)  # bundled files resolve next to today's
    sys.modules[module.__name__] = module  # pydantic and dataclasses resolve names through it
    exec(compile(source, f"{rev}:{path}", "exec"), module.__dict__)
    return module


def baseline_module(rev: str) -> types.ModuleType:
    """``perception/basket.py`` as it was at ``rev``, imported under another name, with the
    modules of ``perception`` it imports as they were at that revision too (the table's API
    and the detector's parts differ between revisions); one the revision lacks is today's."""
    if _git_show(rev, "perception/basket.py") is None:
        raise SystemExit(f"perception/basket.py does not exist at {rev}")
    return _perception_at(rev, "basket", {})


def _perception_at(rev: str, name: str, loaded: dict[str, types.ModuleType]) -> types.ModuleType:
    path = f"perception/{name}.py"
    source = _git_show(rev, path)
    assert source is not None
    for dep in sorted(set(re.findall(r"^from perception\.(\w+) import", source, re.MULTILINE))):
        if dep not in loaded and _git_show(rev, f"perception/{dep}.py") is not None:
            loaded[dep] = _perception_at(rev, dep, loaded)
        if dep in loaded:
            source = source.replace(
                f"from perception.{dep} import", f"from {loaded[dep].__name__} import"
            )
    return _module_at(rev, path, source)


def baseline_detector(module: types.ModuleType, rev: str, fov_deg: float) -> Any:
    """The baseline's default detector, with the colour table its revision defaulted to
    (today's default table would otherwise slip into the old detector)."""
    settings: dict[str, Any] = {"fov_deg": fov_deg}
    if "colour_model" in module.DetectorConfig.model_fields:
        source = _git_show(rev, "perception/colour_model.py") or ""
        found = re.search(r'^DEFAULT_MODEL = "([^"]+)"', source, re.MULTILINE)
        if found is None:
            raise SystemExit(f"no DEFAULT_MODEL in perception/colour_model.py at {rev}")
        settings["colour_model"] = found.group(1)
    return module.BasketDetector(module.DetectorConfig(**settings))


def calibrated_detectors(
    samples: list[Sample], base: DetectorConfig
) -> tuple[dict[tuple[float, ...], BasketDetector], dict[str, Any]]:
    """One detector per basket size of the set, its size measured on a calibration frame."""
    sizes = sorted({tuple(s.label.basket_size) for s in samples if s.label.basket_size})
    out: dict[tuple[float, ...], BasketDetector] = {}
    info: dict[str, Any] = {}
    for size in sizes:
        rgb, _, rng = render_calibration_frame((size[0], size[1], size[2]), fov_deg=base.fov_deg)
        pitch = math.radians(-20.0)
        measured = calibrate_size(rgb, rng, camera_pitch=pitch, config=base)
        out[size] = BasketDetector(measured.detector_config(base))
        info[str(list(size))] = {"width_m": measured.width_m, "height_m": measured.height_m}
    return out, info


def row_table(rows: dict[str, DetectionReport], before: dict[str, DetectionReport] | None) -> str:
    """Markdown table of precision/recall per condition row (before -> after when given)."""
    head = "| row | frames | positives | precision | recall |"
    lines = [head, "|---|---:|---:|---:|---:|"]
    for name, rep in rows.items():
        p, r = f"{rep.precision:.3f}", f"{rep.recall:.3f}"
        if before is not None and name in before:
            b = before[name]
            p, r = f"{b.precision:.3f} -> {p}", f"{b.recall:.3f} -> {r}"
        lines.append(f"| {name} | {rep.n_frames} | {rep.n_positive} | {p} | {r} |")
    return "\n".join(lines)


def worst_figure(cases: list[tuple[Sample, Any, str]], path: Path, tile: int = 160) -> None:
    """A grid of the worst cases: the detection in green, the true visible box in blue."""
    tiles = []
    for s, det, why in cases:
        img = draw_detection(s.rgb, det)
        if s.label.bbox is not None:
            x, y, w, h = s.label.bbox
            cv2.rectangle(img, (x, y), (x + w - 1, y + h - 1), (60, 120, 255), 1)
        scale = tile / max(img.shape[:2])
        img = cv2.resize(img, None, fx=scale, fy=scale, interpolation=cv2.INTER_NEAREST)
        canvas = np.full((tile + 14, tile, 3), 255, dtype=np.uint8)
        canvas[: img.shape[0], : img.shape[1]] = img
        text = f"{why} #{s.label.index} vis {s.label.visible_fraction:.2f}"
        cv2.putText(canvas, text, (2, tile + 11), cv2.FONT_HERSHEY_SIMPLEX, 0.3, (0, 0, 0), 1)
        tiles.append(canvas)
    if not tiles:
        tiles = [np.full((tile + 14, tile, 3), 255, dtype=np.uint8)]
    while len(tiles) % 4:
        tiles.append(np.full_like(tiles[0], 255))
    grid = np.vstack([np.hstack(tiles[i : i + 4]) for i in range(0, len(tiles), 4)])
    write_png(path, grid)


def best_fps(
    detectors: dict[str, Any], images: list[np.ndarray], n: int, rounds: int = 3
) -> dict[str, dict[str, float]]:
    """Frames/s of each detector on this thread, interleaved over ``rounds``; the best round
    by CPU time of the thread (what one core gives) and by wall time (what this machine,
    shared, gave)."""
    best = {name: {"cpu": 0.0, "wall": 0.0} for name in detectors}
    for _ in range(rounds):
        for name, det in detectors.items():
            best[name]["cpu"] = max(
                best[name]["cpu"], detector_fps(det, images, n, clock=time.thread_time)
            )
            best[name]["wall"] = max(best[name]["wall"], detector_fps(det, images, n))
    return best


#: Apparent widths (true box, pixels) at which the outward-lean buckets of ``--changes`` start.
WIDTH_BUCKETS = (0, 15, 30, 45)


def frame_changes(
    before: Any, after: Any, samples: list[Sample], clear_fraction: float, moved_deg: float
) -> dict[str, Any]:
    """``before`` against ``after`` on each frame (see ``--changes`` in the module docstring)."""
    changed, found, moved = 0, [], []
    lean: dict[int, list[tuple[float, float]]] = {b: [] for b in WIDTH_BUCKETS}
    for s in samples:
        lab = s.label
        a = before.detect(s.rgb, camera_pitch=lab.pitch)
        b = after.detect(s.rgb, camera_pitch=lab.pitch)
        changed += (a.found, a.bbox) != (b.found, b.bbox)
        if a.found != b.found:
            kind = "positive" if lab.visible else "negative" if lab.visible_px == 0 else "ignored"
            found.append(
                {
                    "frame": lab.index,
                    "visible_px": lab.visible_px,
                    "kind": kind,
                    "found_after": b.found,
                }
            )
        if not (is_clear(lab, clear_fraction) and matches(a, lab) and matches(b, lab)):
            continue
        assert lab.bearing is not None and lab.bbox is not None
        ea, eb = (math.degrees(d.bearing - lab.bearing) for d in (a, b))
        if abs(abs(ea) - abs(eb)) > moved_deg:
            moved.append({"frame": lab.index, "before_deg": ea, "after_deg": eb})
        away = 1.0 if lab.bearing >= 0 else -1.0  # positive: further from the middle column
        bucket = max(w for w in WIDTH_BUCKETS if lab.bbox[2] >= w)
        lean[bucket].append((away * ea, away * eb))
    both = np.abs([e for errs in lean.values() for e in errs]).reshape(-1, 2)
    return {
        "changed": changed,
        "found": found,
        "moved": moved,
        "clear_abs_deg": {  # the clear baskets both found: p95 and max, before and after
            "n": len(both),
            "p95": np.percentile(both, 95, axis=0).tolist() if len(both) else [],
            "max": both.max(axis=0).tolist() if len(both) else [],
        },
        "outward_mean_deg": {
            str(w): [float(np.mean([e[i] for e in errs])) for i in (0, 1)] + [len(errs)]
            for w, errs in lean.items()
            if errs
        },
    }


def print_changes(data_dir: str, revs: tuple[str, str], changes: dict[str, Any]) -> None:
    print(f"== {data_dir}: {revs[0]} -> {revs[1]}, {changes['changed']} detections differ")
    for f in changes["found"]:
        print(
            f"  frame {f['frame']} ({f['kind']}, {f['visible_px']} px): found "
            f"{'after only' if f['found_after'] else 'before only'}"
        )
    for m in changes["moved"]:
        print(f"  frame {m['frame']}: bearing {m['before_deg']:.2f} -> {m['after_deg']:.2f} deg")
    clear = changes["clear_abs_deg"]
    if clear["n"]:
        (p_a, p_b), (m_a, m_b) = clear["p95"], clear["max"]
        print(
            f"  clear (n={clear['n']}): bearing error p95 {p_a:.3f} -> {p_b:.3f}, "
            f"max {m_a:.2f} -> {m_b:.2f} deg"
        )
    for w, (ea, eb, n) in changes["outward_mean_deg"].items():
        print(f"  width >= {w} px (n={n}): outward lean {ea:+.3f} -> {eb:+.3f} deg")


def main(argv: list[str] | None = None) -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("data_dirs", nargs="+", help="dataset directories from make_basket_dataset")
    ap.add_argument(
        "--baseline", nargs="+", default=[], help="git revisions whose detectors to compare with"
    )
    ap.add_argument("--no-pitch", action="store_true", help="size distance without neck pitch")
    ap.add_argument("--clear-fraction", type=float, default=0.8, help="unoccluded share, errors")
    ap.add_argument("--fps-frames", type=int, default=1000, help="frames per speed measurement")
    ap.add_argument("--fps-rounds", type=int, default=3, help="interleaved speed rounds, best kept")
    ap.add_argument("--fps-only", action="store_true", help="measure frames/s only")
    ap.add_argument("--json", type=Path, default=None, help="write the results here")
    ap.add_argument("--figure", type=Path, default=None, help="PNG of the worst misses")
    ap.add_argument(
        "--changes",
        nargs=2,
        metavar=("A", "B"),
        default=None,
        help="compare two revisions' detectors frame by frame instead ('now': this tree)",
    )
    ap.add_argument("--moved", type=float, default=0.3, help="--changes: bearing moves, deg")
    args = ap.parse_args(argv)
    cv2.setNumThreads(1)  # one core, as the robot's budget assumes
    olds = {rev: baseline_module(rev) for rev in (args.changes or args.baseline) if rev != "now"}
    results: dict[str, Any] = {}
    worst: list[tuple[Sample, Any, str]] = []
    for data_dir in args.data_dirs:
        labels = load_labels(data_dir)
        base = DetectorConfig(fov_deg=labels[0].fov_deg)
        detector = BasketDetector(base)
        samples = list(load_samples(data_dir))
        w, h = labels[0].width, labels[0].height
        if args.changes is not None:
            a, b = (
                detector if rev == "now" else baseline_detector(olds[rev], rev, base.fov_deg)
                for rev in args.changes
            )
            changes = frame_changes(a, b, samples, args.clear_fraction, args.moved)
            print_changes(str(data_dir), (args.changes[0], args.changes[1]), changes)
            results[str(data_dir)] = {"changes": changes, "revisions": args.changes}
            continue
        dets: dict[str, Any] = {
            rev: baseline_detector(module, rev, labels[0].fov_deg) for rev, module in olds.items()
        }
        dets["after"] = detector
        fps = best_fps(dets, [s.rgb for s in samples], args.fps_frames, args.fps_rounds)
        fps_line = "frames/s on one core (thread CPU time; wall): " + ", ".join(
            f"{k} {v['cpu']:,.0f}; {v['wall']:,.0f}" for k, v in fps.items()
        )
        entry: dict[str, Any] = {"size": [w, h], "colour_model": detector.colour_model_name}
        if args.fps_only:
            print(f"== {data_dir} ({w}x{h}) {fps_line}")
            results[str(data_dir)] = {**entry, "fps_detector": fps}
            continue
        sized, calibration = calibrated_detectors(samples, base)
        kw = {"use_pitch": not args.no_pitch, "clear_fraction": args.clear_fraction}
        rep = evaluate(detector, samples, size_detectors=sized, **kw)
        rows = evaluate_rows(detector, samples, **kw)
        before = {rev: evaluate_rows(dets[rev], samples, **kw) for rev in olds}
        before_rows = before[args.baseline[0]] if args.baseline else None
        entry["before"] = {
            rev: {name: r.to_dict() for name, r in rows_.items()} for rev, rows_ in before.items()
        }
        print(format_report(rep, f"== {data_dir} ({w}x{h}), {detector.colour_model_name}"))
        print(
            f"box IoU: median {rep.iou.median:.3f}, mean {rep.iou.mean:.3f} (n={rep.iou.n}); "
            f"bearing max {rep.bearing_deg.max:.2f} deg; size distance with the default size: "
            f"median {100 * rep.distance_nominal_rel.median:.1f}%"
        )
        print(f"calibrated sizes: {calibration}")
        print(row_table(rows, before_rows))
        print(fps_line)
        entry.update(
            {
                "report": rep.to_dict(),
                "rows": {name: r.to_dict() for name, r in rows.items()},
                "calibration": calibration,
                "fps_detector": fps,
            }
        )
        results[str(data_dir)] = entry
        worst.extend(worst_cases(detector, samples, 8))
    if args.figure is not None:
        worst.sort(key=lambda c: -c[0].label.visible_px)
        worst_figure(worst[:16], args.figure)
    if args.json is not None:
        args.json.parent.mkdir(parents=True, exist_ok=True)
        tmp = args.json.with_name(f".{args.json.name}.tmp")
        tmp.write_text(json_text(results, default=float))
        tmp.replace(args.json)


if __name__ == "__main__":
    main()
