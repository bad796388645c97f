"""The ``ugrl`` command line: guarantee, reproduce, demo."""

from __future__ import annotations

import os
import signal
import sys
import threading


def _on_sigint(handler: object) -> None:
    """Install a SIGINT handler (only the main thread may; elsewhere the caller's stays)."""
    if handler is not None and threading.current_thread() is threading.main_thread():
        signal.signal(signal.SIGINT, handler)  # type: ignore[arg-type]


def _interrupted_at_start(signum: int, frame: object) -> None:
    """Ctrl-C while modules load (numpy, scipy, pydantic, torch: a second or more): exit 130
    at once with one line. Nothing is written yet, so there is nothing to clean up; unwinding
    an import half done would print tracebacks from inside it instead."""
    sys.stderr.write("ugrl: interrupted\n")
    sys.stderr.flush()
    os._exit(130)


def _armed() -> None:
    """The imports are done: Ctrl-C raises ``KeyboardInterrupt`` again, which :func:`main`
    turns into exit 130 after the ``finally`` blocks of the command ran (locks, temp files)."""
    _on_sigint(signal.default_int_handler)


_BEFORE_IMPORT = signal.getsignal(signal.SIGINT)
_on_sigint(_interrupted_at_start)  # first, before any heavy import; restored at the end

import argparse  # noqa: E402
import importlib  # noqa: E402
from collections.abc import Callable, Sequence  # noqa: E402
from pathlib import Path  # noqa: E402
from typing import Any  # noqa: E402

from ugrl import __version__  # noqa: E402
from ugrl.config import (  # noqa: E402
    CONFIG_DIR,
    LEARNER_KINDS,
    TRANSFER_LEARNERS,
    ConfigError,
    RunConfig,
)
from ugrl.config_checks import load_config  # noqa: E402

DEFAULT_CONFIG = CONFIG_DIR / "paper.yaml"


def _guarantee(args: argparse.Namespace) -> int:
    if args.smdp is not None:
        from ugrl.smdp_guarantee import smdp_guarantee_command

        return smdp_guarantee_command(args)
    from envs.smdp_values import weighted_horizon
    from ugrl.experiments.common import build_setup, uncovered_starts

    config = load_config(args.config, check_via_points=False)  # listed below, not refused
    setup = build_setup(config)
    gamma = config.learner.gamma
    guarantee = setup.bounds.guarantee(gamma)
    bounds = setup.bounds
    print(
        f"map {setup.env.gmap.name}: {setup.model.n_states} via points, gamma={gamma} per time unit"
    )
    print(
        f"bounds: lam={bounds.lam}, kappa={bounds.kappa}, H={bounds.horizon:.6g} "
        f"(H_w of the map: {weighted_horizon(setup.model, gamma):.6g}), "
        f"beta={config.user_reward.beta}"
    )
    world = setup.env.world
    if world is not None:
        from envs.world import door_only_warning

        exact = world.exact.model
        h_world = weighted_horizon(exact, gamma)
        print(
            f"world: {int(setup.env.gmap.slow.sum())} slow cells (env.slow_speed="
            f"{config.env.slow_speed:g}), {world.n_doors} door(s) (env.door_shut_p="
            f"{config.env.door_shut_p:g}); H_w of its exact model: {h_world:.6g} "
            f"({exact.n_states} states: via points x known doors)"
        )
        warning = door_only_warning(world)
        if warning is not None:
            print(f"WARNING: {warning}; H_w = {h_world:.6g} counts the episodes that succeed")
    if not config.user_reward.bounded:
        print("WARNING: bounded=false: the clamp is removed and NOTHING below holds")
    uncovered = uncovered_starts(setup)
    starts = f"every start but the {len(uncovered)} below" if uncovered else "every start"
    print(f"task value kept from {starts}: >= {guarantee.value_fraction:.4f} of the optimum")
    for line in uncovered:
        print(f"  not claimed: {line}")
    print(f"extra path duration at most:      {guarantee.extra_duration:.2f} time units")
    print(
        "a user-preferred option is adopted when its task gap is below "
        f"{guarantee.adoptable_gap:.4f} of the state value (first order)"
    )
    return 0


#: experiment -> (its function, the bundled config that has its section)
EXPERIMENTS: dict[str, tuple[str, str]] = {
    "subgoal": ("ugrl.experiments.subgoal:run_subgoal", "paper.yaml"),
    "loop": ("ugrl.experiments.loop:run_loop", "paper.yaml"),
    "astro": ("ugrl.experiments.astro:run_astro", "astro.yaml"),
    "retrieval": ("ugrl.experiments.retrieval:run_retrieval", "retrieval.yaml"),
}
USER_EXPERIMENTS = ("astro",)
"""Experiments whose guided runs take the config's ``user:`` (the others script their user)."""
DEMO_CONFIGS = list(dict.fromkeys(CONFIG_DIR / config for _, config in EXPERIMENTS.values()))


def _experiment(name: str) -> Callable[[RunConfig, Path], dict[str, Any]]:
    module, function = EXPERIMENTS[name][0].split(":")
    run = getattr(importlib.import_module(module), function)
    _armed()
    return run


def _reproduce(args: argparse.Namespace) -> int:
    from ugrl.experiments.demo import headline_table

    path = args.config or CONFIG_DIR / EXPERIMENTS[args.experiment][1]
    config = load_config(path, args.learner)
    if config.user is not None and args.experiment not in USER_EXPERIMENTS:
        raise ConfigError(
            f"{path}: user: the {args.experiment} experiment has its own user; a rule user or a "
            f"plugin guides {', '.join(USER_EXPERIMENTS)} (docs/guidance.md)"
        )
    if args.planning is not None:
        learner = config.learner.model_copy(update={"planning": args.planning})
        config = config.model_copy(update={"learner": learner})
    run = _experiment(args.experiment)
    if not args.seeds:
        metrics = run(config, Path(args.out))
        for key, value in metrics.items():
            print(f"{key}: {value}")
        return _premise(metrics, "")
    per_seed = {
        seed: run(config.model_copy(update={"seed": seed}), Path(args.out) / f"seed-{seed}")
        for seed in args.seeds
    }
    print(headline_table(args.experiment, per_seed))
    return max(_premise(metrics, f"seed {seed}: ") for seed, metrics in per_seed.items())


PREMISE_FAILED = 3
"""Exit status of ``ugrl reproduce`` when the experiment ran but its premise failed (a
refused command: ``metrics.json`` names it); 2 is bad input, refused before any run."""


def _premise(metrics: dict[str, Any], label: str) -> int:
    """0, or :data:`PREMISE_FAILED` after saying on stderr what the metrics cannot claim."""
    failed = metrics.get("premise_failed")
    if not failed:
        return 0
    print(f"ugrl: premise failed: {label}{failed}", file=sys.stderr)
    return PREMISE_FAILED


def _transfer(args: argparse.Namespace) -> int:
    from ugrl.experiments.transfer import run_transfer

    config = load_config(args.config)
    if args.checkpoint is not None:
        deep = config.learner.deep.model_copy(update={"checkpoint": Path(args.checkpoint)})
        learner = config.learner.model_copy(update={"deep": deep})
        config = config.model_copy(update={"learner": learner})
    metrics = run_transfer(config, Path(args.out), list(dict.fromkeys(args.learner)))
    for kind, data in metrics["learners"].items():
        print(f"{kind}:")
        for row in data["per_map"]:
            print(
                f"  {row['map']}: interventions {row['interventions']}, disliked "
                f"{row['disliked']:.3f} (ceiling {row['disliked_ceiling']:.3f}), value kept "
                f"{row['value_kept']:.3f}, success {row['success']:.2f}, loops {row['loops']}"
            )
        for row in data["zero_shot"] + data["zero_shot_family"]:
            print(
                f"  zero-shot {row['map']}: disliked {row['disliked']:.3f} (ceiling "
                f"{row['disliked_ceiling']:.3f}), value kept {row['value_kept']:.3f}, "
                f"loops {row['loops']}"
            )
    return 0


def _demo(args: argparse.Namespace) -> int:
    from ugrl.experiments.demo import run_demo

    configs = [load_config(path) for path in args.config]
    experiments = {name: _experiment(name) for name in EXPERIMENTS}
    print(run_demo(configs, Path(args.out), experiments, args.learner))
    return 0


def _port(text: str) -> int:
    """``--port``: 0 (any free port) to 65535."""
    try:
        value = int(text)
    except ValueError:
        raise argparse.ArgumentTypeError(f"not a port number: {text!r}") from None
    if not 0 <= value <= 65535:
        raise argparse.ArgumentTypeError(f"a port is 0 (any free one) to 65535, got {value}")
    return value


def _bounded(kind: type[int] | type[float], low: float, high: float) -> Callable[[str], Any]:
    """An argparse type: a finite number of ``kind`` in ``[low, high]`` (no nan, no inf)."""

    def parse(text: str) -> Any:
        try:
            value = kind(text)
        except ValueError:
            raise argparse.ArgumentTypeError(f"not a {kind.__name__}: {text!r}") from None
        if not low <= value <= high:  # false for nan
            raise argparse.ArgumentTypeError(f"must be between {low:g} and {high:g}, got {text}")
        return value

    return parse


SEED = _bounded(int, 0, 2**32 - 1)


def _add_force(parser: argparse.ArgumentParser) -> None:
    parser.add_argument(
        "--force", action="store_true", help="write into a non-empty --out (replacing its files)"
    )


def _check_out(args: argparse.Namespace) -> None:
    """Refuse a non-empty ``--out`` unless ``--force``: results are never overwritten silently."""
    out = getattr(args, "out", None)
    if out is None or getattr(args, "force", True):
        return
    folder = Path(out)
    if folder.is_dir() and any(folder.iterdir()):
        raise ConfigError(f"--out {folder} is not empty; pass --force to write into it")
    if folder.exists() and not folder.is_dir():
        raise ConfigError(f"--out {folder} is a file, not a folder")


def build_parser() -> argparse.ArgumentParser:
    parser = argparse.ArgumentParser(prog="ugrl", description="User-guided reinforcement learning")
    parser.add_argument("--version", action="version", version=f"%(prog)s {__version__}")
    sub = parser.add_subparsers(dest="command", required=True)

    guarantee = sub.add_parser("guarantee", help="print the guarantee a configuration gives")
    guarantee.add_argument("config", nargs="?", default=DEFAULT_CONFIG)
    guarantee.add_argument(
        "--smdp",
        help="certify a small SMDP in JSON instead (exact, adversary over the [l, u] corners); "
        "exit 0 if the guarantee holds, 1 if not, 2 on bad input",
    )
    guarantee.add_argument("--json", action="store_true", help="with --smdp: one JSON object")
    guarantee.set_defaults(run=_guarantee)

    reproduce = sub.add_parser("reproduce", help="reproduce one of the paper's experiments")
    reproduce.add_argument("experiment", choices=sorted(EXPERIMENTS))
    reproduce.add_argument("--config", help="default: the bundled config of the experiment")
    reproduce.add_argument("--out", required=True, help="folder for figure.png and metrics.json")
    reproduce.add_argument(
        "--seeds", type=SEED, nargs="+", help="run once per seed into OUT/seed-N, print a table"
    )
    reproduce.add_argument(
        "--planning",
        type=int,
        metavar="N",
        help="tabular: N planned backups per option (prioritised sweeping); 0: the paper's "
        "one-step learner (default: the config's learner.planning)",
    )
    _learner_flag(reproduce)
    _add_force(reproduce)
    reproduce.set_defaults(run=_reproduce)

    transfer = sub.add_parser(
        "transfer", help="a user guides the robot over new maps in turn, then none: what carries"
    )
    transfer.add_argument("config", help="a run config with transfer: and user: sections")
    transfer.add_argument("--out", required=True, help="folder for metrics.json and figure.png")
    transfer.add_argument(
        "--learner",
        nargs="+",
        choices=TRANSFER_LEARNERS,
        default=list(LEARNER_KINDS),
        help="the learners to run: tabular, deep, and the deep peers (default: tabular deep)",
    )
    transfer.add_argument(
        "--checkpoint",
        help="the deep learner starts from this trained run (ugrl train's folder); default: "
        "the config's learner.deep.checkpoint",
    )
    _add_force(transfer)
    transfer.set_defaults(run=_transfer)

    demo = sub.add_parser("demo", help="reproduce every experiment and print a summary table")
    demo.add_argument(
        "--config", nargs="+", default=DEMO_CONFIGS, help="configs whose experiments to run"
    )
    demo.add_argument("--out", default="results")
    demo.add_argument(
        "--learner",
        nargs="+",
        choices=LEARNER_KINDS,
        default=list(LEARNER_KINDS),
        help="learner kinds to run, side by side (default: both)",
    )
    _add_force(demo)
    demo.set_defaults(run=_demo)

    evaluate = sub.add_parser("evaluate", help="peers x users x maps x seeds, with a report")
    evaluate.add_argument("config", nargs="?", default=CONFIG_DIR / "eval_peers.yaml")
    evaluate.add_argument("--out", required=True, help="folder for report.md, results and PNGs")
    evaluate.add_argument(
        "--workers", type=_bounded(int, 1, 1024), default=None, help="override the config's workers"
    )
    _add_force(evaluate)
    evaluate.add_argument(
        "--backend", choices=("local", "ray"), help="override the config's backend"
    )
    for flag, what in (("--methods", "methods"), ("--users", "users")):
        evaluate.add_argument(flag, nargs="+", default=None, help=f"override the config's {what}")
    for flag, what in (
        ("--seeds", "seeds"),
        ("--episodes", "episodes per run"),
        ("--command-episodes", "commanded episodes"),
    ):
        evaluate.add_argument(
            flag, type=_bounded(int, 0, 10**6), default=None, help=f"override the config's {what}"
        )
    evaluate.set_defaults(run=_lazy("ugrl.evaluation.commands:evaluate_command"))

    bench = sub.add_parser("benchmark", help="throughput of env, learners, solver and detector")
    bench.add_argument("--out", required=True, help="folder for benchmark.json and benchmark.md")
    bench.add_argument("--fast", action="store_true", help="small sizes for CI")
    _add_force(bench)
    bench.add_argument("--skip", default="", help="comma list of harmonic,deep,detector to skip")
    bench.add_argument(
        "--scale",
        action="store_true",
        help="the scale table instead: building floors of 16..256 via points and sides "
        "50..1000, tabular and deep side by side (with --fast: the quick sizes)",
    )
    bench.set_defaults(run=_lazy("ugrl.evaluation.commands:benchmark_command"))

    train = sub.add_parser("train", help="train the deep options agent from a YAML config")
    train.add_argument("config", nargs="?", default=CONFIG_DIR / "deep_nav.yaml")
    train.add_argument("--resume", action="store_true", help="continue the run from its checkpoint")
    train.add_argument("--progress-bar", action="store_true", help="show SB3's progress bar")
    train.add_argument(
        "--drop-torn-line",
        action="store_true",
        help="--resume: drop the command log's torn last line (a crash mid-write)",
    )
    train.set_defaults(run=_lazy("ugrl.deep.commands:train_command"))

    tune = sub.add_parser("tune", help="Optuna over the deep agent's learning hyperparameters")
    tune.add_argument("config", help="deep run config (lam, kappa and H stay as it sets them)")
    tune.add_argument("--trials", type=_bounded(int, 1, 100_000), required=True)
    tune.add_argument(
        "--storage", required=True, help="Optuna storage, e.g. sqlite:///runs/tune.db"
    )
    tune.add_argument("--study", help="study name (default: the config's stem + '-tune')")
    tune.add_argument("--timesteps", type=_bounded(int, 1, 10**9), help="samples per trial")
    tune.add_argument("--workers", type=_bounded(int, 1, 64), default=1, help="processes")
    tune.add_argument("--out", type=Path, help="best config YAML (default runs/tune/STUDY.yaml)")
    tune.set_defaults(run=_lazy("ugrl.deep.tune:tune_command"))

    peers = sub.add_parser(
        "tune-peers", help="every method tuned by one protocol, then default vs tuned evaluated"
    )
    peers.add_argument("config", nargs="?", default=CONFIG_DIR / "tune_peers.yaml")
    peers.add_argument("--trials", type=_bounded(int, 1, 100_000), required=True)
    peers.add_argument("--out", required=True, help="folder for report.md, metrics.json, PNGs")
    peers.add_argument(
        "--storage", help="Optuna storage (default sqlite:///OUT/studies.db): a rerun reloads it"
    )
    _add_force(peers)
    for flag, what in (("--methods", "methods"), ("--users", "evaluation users")):
        peers.add_argument(flag, nargs="+", default=None, help=f"override the config's {what}")
    for flag, what in (
        ("--seeds", "evaluation seeds"),
        ("--episodes", "evaluation episodes per run"),
        ("--command-episodes", "evaluation commanded episodes"),
        ("--tuning-seeds", "tuning.seeds"),
        ("--tuning-episodes", "tuning.episodes"),
        ("--tuning-command-episodes", "tuning.command_episodes"),
    ):
        peers.add_argument(
            flag, type=_bounded(int, 0, 10**6), default=None, help=f"override the config's {what}"
        )
    peers.set_defaults(run=_lazy("ugrl.tune_peers:tune_peers_command"))

    deep = sub.add_parser("evaluate-deep", help="deep agent vs tabular baseline: report + plots")
    deep.add_argument("config", nargs="?", help="run config (default configs/deep_nav.yaml)")
    deep.add_argument("--out", default="results/deep", help="folder for report.md, PNG and JSON")
    _add_force(deep)
    deep.add_argument(
        "--checkpoint", metavar="RUN_DIR", help="evaluate this trained run zero-shot (no training)"
    )
    deep.add_argument("--maps", nargs="+", metavar="FILE", help="map files for --checkpoint")
    for flag, what in (("--max-via", "via-point slots"), ("--max-edges", "edge-list rows")):
        deep.add_argument(
            flag,
            type=_bounded(int, 1, 10**6),
            default=None,
            help=f"{what} the --checkpoint run acts with (default: enough for --maps)",
        )
    deep.add_argument(
        "--adapt",
        action="store_true",
        help="with --checkpoint: also fine-tune it and train the tabular learner from scratch "
        "on each map (samples to the threshold; evaluate.adapt_budget of the run)",
    )
    deep.add_argument(
        "--seeds", nargs="+", type=int, metavar="K", help="override evaluate.seeds of CONFIG"
    )
    deep.set_defaults(run=_lazy("ugrl.deep.commands:evaluate_deep_command"))

    live = sub.add_parser("live", help="serve the live-guidance page: a person guides the robot")
    live.add_argument("config", help="run config (map, env, learner, user reward, seed)")
    _learner_flag(live)
    live.add_argument(
        "--host",
        default="127.0.0.1",
        help="address to bind (default 127.0.0.1); any other than loopback requires a token",
    )
    live.add_argument("--port", type=_port, default=8765, help="port (0: any free one)")
    live.add_argument(
        "--maps",
        nargs="+",
        metavar="MAP",
        help="map files guided after the config's map, in turn ('Next map' on the page): the "
        "deep learner carries its networks from map to map",
    )
    live.add_argument("--out", help="folder for the log and record (default results/live/TIME)")
    live.add_argument(
        "--pace",
        type=_bounded(float, 0, 60),
        default=0.6,
        help="seconds the robot waits at each decision, and shows each option's motion",
    )
    live.add_argument(
        "--token",
        help="access token (default on a non-loopback address: a random one, printed); "
        "given on a loopback address, it is required there too",
    )
    live.set_defaults(run=_lazy("ugrl.live.server:live_command"))

    replay = sub.add_parser("replay", help="replay a live session's command log exactly")
    replay.add_argument("log", help="the session's commands.jsonl (config and record beside it)")
    replay.set_defaults(run=_lazy("ugrl.live.replay:replay_command"))

    calib = sub.add_parser("calibrate-basket", help="measure the basket's size from one photo")
    calib.add_argument("image", help="RGB image with the whole basket in view, seen square-on")
    calib.add_argument("--distance", type=float, help="camera to basket centre, metres")
    calib.add_argument("--depth", help="or: a depth image (uint16 millimetres) of the same view")
    calib.add_argument("--pitch", type=float, default=-20.0, help="camera pitch, degrees")
    calib.add_argument("--yaw", type=float, default=0.0, help="basket yaw to the view, degrees")
    calib.add_argument("--fov", type=float, default=60.0, help="vertical field of view, degrees")
    calib.set_defaults(run=_lazy("perception.calibrate:calibrate_command"))
    return parser


def _learner_flag(parser: argparse.ArgumentParser) -> None:
    parser.add_argument(
        "--learner",
        choices=LEARNER_KINDS,
        help="override the config's learner.kind (tabular: SMDP Q-learning; deep: the SMDP DQN "
        "options agent with its user-reward network)",
    )


def _lazy(target: str) -> Callable[[argparse.Namespace], int]:
    """A handler imported only when its command runs (torch, SB3 and the server are heavy)."""

    def run(args: argparse.Namespace) -> int:
        module, function = target.split(":")
        handler = getattr(importlib.import_module(module), function)
        _armed()
        return int(handler(args))

    return run


def main(argv: Sequence[str] | None = None) -> int:
    before = signal.getsignal(signal.SIGINT)
    _on_sigint(_interrupted_at_start)  # until the command's modules are imported: _armed
    try:
        return _main(argv)
    finally:
        _on_sigint(before)  # the caller's again (a test, a notebook)


def _main(argv: Sequence[str] | None) -> int:
    args = build_parser().parse_args(argv)
    try:
        _check_out(args)
        return int(args.run(args))
    except (ConfigError, KeyError, ValueError, OSError) as err:
        message = err.args[0] if isinstance(err, KeyError) and err.args else err
        print(f"ugrl: error: {message}", file=sys.stderr)
        return 2
    except KeyboardInterrupt:
        print("ugrl: interrupted", file=sys.stderr)
        return 130


_on_sigint(_BEFORE_IMPORT)  # imported, not run: a notebook's or test's Ctrl-C stays theirs

if __name__ == "__main__":
    sys.exit(main())
