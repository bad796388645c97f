"""CLI handlers of the deep run (``ugrl train``, ``ugrl evaluate-deep``)."""

from __future__ import annotations

import argparse
import sys
from pathlib import Path

from ugrl.deep.evaluate import evaluate_checkpoint, evaluate_deep
from ugrl.deep.run_config import load_deep_config
from ugrl.deep.training import run_dir, train
from ugrl.package_data import CONFIG_DIR

DEFAULT_CONFIG = CONFIG_DIR / "deep_nav.yaml"


def train_command(args: argparse.Namespace) -> int:
    config = load_deep_config(args.config)
    if args.progress_bar:
        config = config.model_copy(
            update={"train": config.train.model_copy(update={"progress_bar": True})}
        )
    agent = train(
        config,
        resume=args.resume,
        argv=["ugrl", *sys.argv[1:]],
        source=args.config,
        drop_torn_line=getattr(args, "drop_torn_line", False),
    )
    print(f"trained to {agent.num_timesteps} steps; run folder {run_dir(config, args.config)}")
    return 0


def evaluate_deep_command(args: argparse.Namespace) -> int:
    """``evaluate-deep CONFIG`` trains and compares; ``--checkpoint RUN --maps ...`` only
    evaluates a trained run zero-shot."""
    out = Path(args.out)
    if args.checkpoint is not None:
        if args.config is not None:
            print("ugrl: error: give a CONFIG or --checkpoint, not both", file=sys.stderr)
            return 2
        maps = [Path(m) for m in args.maps or []]
        evaluate_checkpoint(
            Path(args.checkpoint), maps, out, args.adapt, args.max_via, args.max_edges
        )
    else:
        for flag in ("maps", "adapt", "max_via", "max_edges"):
            if getattr(args, flag) not in (None, False):
                print(
                    f"ugrl: error: --{flag.replace('_', '-')} needs --checkpoint", file=sys.stderr
                )
                return 2
        config = load_deep_config(args.config or DEFAULT_CONFIG)
        if args.seeds:
            config = config.model_copy(
                update={"evaluate": config.evaluate.model_copy(update={"seeds": args.seeds})}
            )
        evaluate_deep(config, out)
    print((out / "report.md").read_text(encoding="utf-8"))
    return 0
