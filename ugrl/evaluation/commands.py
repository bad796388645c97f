"""``ugrl evaluate`` and ``ugrl benchmark``: the command-line handlers over the harness.

Apart from the harness so that the harness, which :mod:`ugrl.benchmark` builds on, imports
no command handler, and the handlers import both.
"""

from __future__ import annotations

import argparse
import sys
from pathlib import Path
from typing import Any

from pydantic import ValidationError

from ugrl.benchmark import format_benchmark, run_benchmark
from ugrl.config import ConfigError
from ugrl.evaluation.backends import MissingExtraError
from ugrl.evaluation.runs import run_evaluation
from ugrl.evaluation.schema import EvalConfig, load_eval_config


def with_overrides(config: EvalConfig, **overrides: Any) -> EvalConfig:
    """``config`` with the given keys replaced (``None``: kept), validated again, so a reduced
    grid from the command line is checked as its YAML would be."""
    update = {key: value for key, value in overrides.items() if value is not None}
    if not update:
        return config
    try:
        return EvalConfig.model_validate({**config.model_dump(), **update})
    except ValidationError as err:
        problems = "; ".join(f"{'.'.join(map(str, e['loc']))}: {e['msg']}" for e in err.errors())
        raise ConfigError(f"invalid override: {problems}") from None


def evaluate_command(args: argparse.Namespace) -> int:
    config = load_eval_config(args.config)
    planned = None
    if args.methods is not None:  # the planned rows: only those of the chosen methods
        planned = [m for m in config.planned_methods if m in args.methods]
    config = with_overrides(
        config,
        planned_methods=planned,
        workers=args.workers,
        backend=args.backend,
        seeds=args.seeds,
        episodes=args.episodes,
        command_episodes=args.command_episodes,
        methods=args.methods,
        users=args.users,
    )
    command = "ugrl " + " ".join(sys.argv[1:])
    try:
        report = run_evaluation(config, Path(args.out), command=command)
    except MissingExtraError as err:
        print(f"ugrl: error: {err}", file=sys.stderr)
        return 2
    print(f"report: {report}")
    return 0


def benchmark_command(args: argparse.Namespace) -> int:
    skip = [name for name in args.skip.split(",") if name]
    if getattr(args, "scale", False):
        import dataclasses

        from ugrl.benchmark_scale import FULL, QUICK, format_scale, run_scale_benchmark

        settings = dataclasses.replace(QUICK if args.fast else FULL, deep="deep" not in skip)
        print(format_scale(run_scale_benchmark(Path(args.out), settings)))
        return 0
    results = run_benchmark(Path(args.out), fast=args.fast, skip=skip)
    print(format_benchmark(results))
    return 0
