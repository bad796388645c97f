"""Fit the basket's colour table on rendered frames and write it as a versioned artifact.

The frames come from the randomised generator (``perception.dataset_config.hard_config``) plus the
project's original set, with seeds (1000-1002 fitting, 1500-1501 validation) disjoint from
the report's test sets (seeds 6000-6001 and 7000-7001, ``scripts/make_basket_dataset.py
--hard``). A small grid of settings is scored on the validation frames by the frame-level
errors (false positives plus misses), then pixel F1; the best is saved. ``--camera-share``
puts that share of the fitting and validation frames through a cheap-camera model
(``perception.camera_model.camera_model``) first.

Example (about five minutes on one core):
``python scripts/fit_basket_colour.py --version 2 --out perception/models/basket_colour_v2.npz``
"""

from __future__ import annotations

import argparse
import itertools
import time
from collections.abc import Iterable, Iterator
from datetime import datetime, timezone
from pathlib import Path

import numpy as np

from envs.basket_frames import LabelledFrame, labelled_frames
from perception.basket import BasketDetector
from perception.camera_model import camera_model
from perception.colour_model import ColourModel, count_colours, fit_table
from perception.dataset_config import DatasetConfig, hard_config
from perception.detector_config import DetectorConfig
from perception.image_set import Sample
from perception.metrics import evaluate

FIT_SEED = 1000
"""Seeds FIT_SEED.. are fitting frames, FIT_SEED + 500.. validation; the test set uses 6000.."""


def fitting_sets(n: int, seed: int) -> list[DatasetConfig]:
    """Hard frames at both camera sizes and a share of the original set."""
    return [
        hard_config(n, 128, 128, seed=seed),
        hard_config(max(1, n // 4), 320, 240, seed=seed + 1),
        DatasetConfig(n_images=max(1, n // 4), seed=seed + 2),
    ]


def camera_frames(
    frames: Iterable[LabelledFrame], share: float, seed: int
) -> Iterator[LabelledFrame]:
    """The frames, a ``share`` of them through :func:`perception.camera_model.camera_model` with
    its strength drawn per frame (white balance up to 15 %, blur up to 0.8 px, noise up to
    6 grey levels, JPEG quality 60-95), so that the table learns what a cheap camera does to
    colours: edges bleeding into each other, a tinted room. The mask stays the render's."""
    rng = np.random.default_rng(seed)
    for f in frames:
        if rng.random() < share:
            rgb = camera_model(
                f.rgb,
                rng,
                white_balance=float(rng.uniform(0.0, 0.15)),
                blur_sigma=float(rng.uniform(0.0, 0.8)),
                noise=float(rng.uniform(0.0, 6.0)),
                jpeg_quality=int(rng.integers(60, 96)),
            )
            f = f._replace(rgb=rgb)
        yield f


def main(argv: list[str] | None = None) -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--out", type=Path, default=Path("perception/models/basket_colour_v2.npz"))
    ap.add_argument("--frames", type=int, default=3000, help="hard 128x128 fitting frames")
    ap.add_argument("--val-frames", type=int, default=2000, help="hard validation frames")
    ap.add_argument("--seed", type=int, default=FIT_SEED)
    ap.add_argument(
        "--bins", type=int, nargs=3, default=(90, 32, 32), help="hue, saturation, value cells"
    )
    ap.add_argument("--version", type=int, default=2)
    ap.add_argument(
        "--camera-share",
        type=float,
        default=0.0,
        help="share of frames through a camera model (0.5 was tried: see docs/perception.md)",
    )
    args = ap.parse_args(argv)
    t0 = time.perf_counter()
    pairs = [
        (f.rgb, f.mask)
        for i, cfg in enumerate(fitting_sets(args.frames, args.seed))
        for f in camera_frames(labelled_frames(cfg), args.camera_share, args.seed + 9000 + i)
    ]
    n_fit = len(pairs)
    bins = (int(args.bins[0]), int(args.bins[1]), int(args.bins[2]))
    pos, neg = count_colours(pairs, bins)
    del pairs[:]
    val_cfgs = [
        hard_config(args.val_frames, 128, 128, seed=args.seed + 500),
        hard_config(max(1, args.val_frames // 4), 320, 240, seed=args.seed + 501),
    ]
    val_frames = [
        f
        for i, c in enumerate(val_cfgs)
        for f in camera_frames(labelled_frames(c), args.camera_share, args.seed + 9500 + i)
    ]
    val = [Sample(f.rgb, f.depth, f.label) for f in val_frames]
    print(
        f"{n_fit} fitting frames ({int(pos.sum())} basket pixels), {len(val)} validation "
        f"frames, {time.perf_counter() - t0:.0f} s"
    )
    best: tuple[tuple[int, float], dict[str, float], np.ndarray] | None = None
    for neg_weight, sigma in itertools.product((1.0, 2.0, 3.0, 5.0, 10.0), (0.7, 1.0, 1.5, 2.0)):
        settings = {"neg_weight": neg_weight, "sigma": sigma, "min_count": 1.0}
        table = fit_table(pos, neg, **settings)
        model = ColourModel(table, {"name": "candidate"})
        rep = evaluate(BasketDetector(DetectorConfig(), model), val)
        tp = fp = fn = 0
        for f in val_frames:
            m = model.mask(f.rgb) > 0
            tp += int((m & f.mask).sum())
            fp += int((m & ~f.mask).sum())
            fn += int((~m & f.mask).sum())
        px_f1 = 2.0 * tp / max(1, 2 * tp + fp + fn)
        score = (-(rep.fp + rep.fn), px_f1)
        print(
            f"neg_weight {neg_weight:<4} sigma {sigma:<3}: frames precision {rep.precision:.3f} "
            f"recall {rep.recall:.3f}; pixels F1 {px_f1:.3f} ({int(table.sum())} pink cells)"
        )
        if best is None or score > best[0]:
            chosen = {**settings, "val_precision": rep.precision, "val_recall": rep.recall}
            best = (score, {**chosen, "val_pixel_f1": px_f1}, table)
    assert best is not None
    _, chosen, table = best
    meta = {
        "name": args.out.stem.rsplit("_v", 1)[0],
        "version": args.version,
        "space": "hsv",
        "bins": list(bins),
        "script": "scripts/fit_basket_colour.py",
        "command": f"python scripts/fit_basket_colour.py --frames {args.frames} "
        f"--val-frames {args.val_frames} --seed {args.seed} --bins {' '.join(map(str, bins))} "
        f"--version {args.version} --camera-share {args.camera_share} --out {args.out}",
        "seed": args.seed,
        "camera_share": args.camera_share,
        "fitting_frames": n_fit,
        "validation_frames": len(val),
        "basket_pixels": int(pos.sum()),
        "other_pixels": int(neg.sum()),
        "created": datetime.now(timezone.utc).strftime("%Y-%m-%dT%H:%M:%SZ"),
        **chosen,
    }
    path = ColourModel(table, meta).save(args.out)
    print(f"chose {chosen}; wrote {path} ({path.stat().st_size} bytes)")


if __name__ == "__main__":
    main()
