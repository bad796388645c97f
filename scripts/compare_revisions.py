"""Before/after throughput and learning speed of two revisions, measured in the same run.

Usage: ``python scripts/compare_revisions.py --before be3cd05 --seeds 5 --out out.json``
(``--only env,learners,convergence,adoption,harmonic,deep_scale,deep_learners`` picks
measurements;
``--repeats N`` alternates N before/after pairs, for a noisy machine). The revision
``--before`` is exported with ``git archive`` to a temporary folder; each measurement runs
in a subprocess whose imports come from one tree (``PYTHONPATH``), with the same harness
code (this file) for both, so the ratios compare code, not measuring methods. Only public
APIs that both revisions have are used; a measurement that a revision lacks is skipped.
"""

from __future__ import annotations

import argparse
import json
import os
import subprocess
import sys
import tarfile
import tempfile
import time
from io import BytesIO
from pathlib import Path
from typing import Any

MEASURES = ("env", "learners", "convergence", "adoption", "harmonic", "deep_scale", "deep_learners")
HERE = Path(__file__).resolve()
ROOT = HERE.parent.parent


# --- measurements (run inside one tree) ---------------------------------------------------
def measure_env(steps: int) -> dict[str, Any]:
    """Options per second of the navigation env under a random applicable-option policy."""
    import numpy as np

    from envs.navigation import ViaPointNavEnv

    env = ViaPointNavEnv("default", random_start=True)
    applicable = [np.flatnonzero(row).tolist() for row in env.model.mask]
    draws = np.random.default_rng(0).random(steps).tolist()
    state, _ = env.reset(seed=0)
    started = time.perf_counter()
    for u in draws:
        options = applicable[int(state)]
        state, _, terminated, truncated, _ = env.step(options[int(u * len(options))])
        if terminated or truncated:
            state, _ = env.reset()
    return {"options_per_s": steps / (time.perf_counter() - started)}


def measure_learners(updates: int) -> dict[str, Any]:
    """Updates per second of every learner row of ``ugrl.benchmark.bench_learners``."""
    from ugrl.benchmark import bench_learners

    rows = bench_learners(updates)["methods"]
    return {m: r["updates_per_s"] for m, r in rows.items()}


def _with_planning(config: Any, planning: int) -> Any:
    return config.model_copy(
        update={"learner": config.learner.model_copy(update={"planning": planning})}
    )


def measure_convergence(seeds: int, budget: int, planning: list[int]) -> dict[str, Any]:
    """Episodes until the greedy route from the start is and stays task-optimal, no user
    (``configs/paper.yaml``), per seed, for each planning budget the tree knows."""
    from envs.users import NoUser
    from ugrl.config import LearnerConfig

    try:
        from ugrl.config_checks import load_config
    except ImportError:  # a revision from before the checks moved out of the schema
        from ugrl.config import load_config  # type: ignore[attr-defined,no-redef]
    from ugrl.experiments.common import build_setup
    from ugrl.experiments.convergence import episodes_to_converge

    config = load_config("configs/paper.yaml")
    out: dict[str, Any] = {}
    for budget_k in planning:
        if budget_k and "planning" not in LearnerConfig.model_fields:
            continue
        run = _with_planning(config, budget_k) if budget_k else config
        out[f"planning={budget_k}"] = [
            episodes_to_converge(
                build_setup(run.model_copy(update={"seed": s})), NoUser(), budget, "optimal"
            )
            for s in range(seeds)
        ]
    return out


def measure_adoption(seeds: int) -> dict[str, Any]:
    """Episodes to criterion under the helpful user of ``configs/eval_peers.yaml`` (the
    preferred subgoal adopted for good), every method of the tree, its '+ps' rows too."""
    from concurrent.futures import ProcessPoolExecutor

    config = _eval_harness()[0]("configs/eval_peers.yaml")
    methods = list(getattr(config, "grid_methods", config.methods))
    jobs = [(method, seed) for method in methods for seed in range(seeds)]
    with ProcessPoolExecutor(max_workers=2) as pool:
        done = list(pool.map(_adoption_run, jobs))
    return {m: [e for (mm, _), e in zip(jobs, done, strict=True) if mm == m] for m in methods}


def _eval_harness() -> tuple[Any, Any]:
    """``load_eval_config`` and ``run_one`` of the tree: a package's since the harness was
    split by concern, one module's before."""
    try:
        from ugrl.evaluation.runs import run_one
        from ugrl.evaluation.schema import load_eval_config
    except ImportError:
        from ugrl.evaluation import load_eval_config, run_one  # type: ignore[attr-defined,no-redef]
    return load_eval_config, run_one


def _adoption_run(job: tuple[str, int]) -> int | None:
    load_eval_config, run_one = _eval_harness()
    method, seed = job
    config = load_eval_config("configs/eval_peers.yaml")
    result: int | None = run_one(config, 0, method, "helpful", seed)["episodes_to_criterion"]
    return result


def measure_harmonic(size: int) -> dict[str, Any]:
    """Factorisation and per-target time of the direct planner on a ``size`` maze, one
    target (seed 0, as ``scripts/bench_harmonic.py``), and the fraction reaching it."""
    from envs.harmonic_bench import benchmark_harmonic

    (row,) = benchmark_harmonic(sizes=(size,), n_targets=1, sor=False)
    keys = (
        "factor_s",
        "log_prepare_s",
        "per_target_s",
        "reach_fraction",
        "rescale_levels_max",
        "min_log10_u",
    )
    return {k: row.get(k) for k in keys}


def measure_deep_scale(n_via: int, side: int, samples: int) -> dict[str, Any]:
    """CPU samples/s of the deep agent learning on a ``corridor_rooms`` floor (seed 0), as the
    ``deep samples/s`` column of ``ugrl benchmark --scale`` measures it (the shipped
    ``configs/deep_building.yaml``, ``env.max_via`` = the floor's via points, 50 commands)."""
    import tempfile as tmp

    from envs.buildings import generate_building
    from envs.maps import save_map
    from ugrl.benchmark_scale import FULL, deep_run
    from ugrl.deep import throughput

    gmap = generate_building("corridor_rooms", side, side, 0, n_via=n_via)
    with tmp.TemporaryDirectory(prefix="ugrl-scale-") as folder:
        map_file = Path(folder) / f"{gmap.name}.txt"
        save_map(gmap, map_file)
        run = deep_run(FULL, map_file, len(gmap.via_points), Path(folder) / "runs")
        warmup = run.agent.learning_starts + run.train.n_envs
        (row,) = throughput.measure(run, samples, warmup=warmup, variants=[throughput.SHIPPED])
    return {"floor": gmap.name, "samples_per_s_cpu": row["samples_per_s_cpu"]}


def _meter_acting() -> dict[str, float]:
    """Running totals of what the guided deep learner's decisions and tables cost: CPU
    seconds inside ``DeepLearner.scores`` and ``tables`` (outermost calls), and the network
    passes (critic or reward net) and plans made there. A whole run's CPU time on a shared
    machine varies by more than this part of it."""
    from algos.deep import guided_agent
    from algos.deep.policies import SlotQNetwork
    from algos.deep.reward_net import UserRewardNet

    totals = {"act_cpu_s": 0.0, "passes": 0, "plans": 0}
    depth = [0]

    def timed(fn: Any) -> Any:
        def wrapper(*args: Any, **kwargs: Any) -> Any:
            depth[0] += 1
            start = time.process_time()
            try:
                return fn(*args, **kwargs)
            finally:
                depth[0] -= 1
                if not depth[0]:
                    totals["act_cpu_s"] += time.process_time() - start

        return wrapper

    def counted(fn: Any, key: str) -> Any:
        def wrapper(*args: Any, **kwargs: Any) -> Any:
            totals[key] += depth[0] > 0
            return fn(*args, **kwargs)

        return wrapper

    learner = guided_agent.DeepLearner
    learner.scores = timed(learner.scores)  # type: ignore[method-assign]
    learner.tables = timed(learner.tables)  # type: ignore[method-assign]
    SlotQNetwork.q_values = counted(SlotQNetwork.q_values, "passes")  # type: ignore[method-assign]
    UserRewardNet.forward = counted(UserRewardNet.forward, "passes")  # type: ignore[method-assign]
    guided_agent.plan_composite = counted(guided_agent.plan_composite, "plans")
    return totals


def measure_deep_learners(seeds: int, experiments: list[str]) -> dict[str, Any]:
    """CPU and wall seconds of each ``ugrl reproduce EXPERIMENT --learner deep`` run, seeds
    ``0..seeds-1``, as ``scripts/compare_learners.py`` times them, the part of it spent
    deciding (:func:`_meter_acting`), and a digest of each run's metrics (equal digests: the
    same routes and numbers). The networks' compiled kernels are built before the first
    timed run, so neither tree pays for compiling them."""
    import hashlib
    import tempfile as tmp

    from ugrl.cli import CONFIG_DIR, EXPERIMENTS, _experiment
    from ugrl.config_checks import load_config
    from ugrl.experiments.common import build_setup

    totals = _meter_acting()
    out: dict[str, Any] = {}
    with tmp.TemporaryDirectory(prefix="ugrl-learners-") as folder:
        for name in experiments:
            config = load_config(CONFIG_DIR / EXPERIMENTS[name][1], "deep")
            build_setup(config).learner.tables()
            rows: dict[str, list[Any]] = {"cpu_s": [], "wall_s": [], "metrics": []}
            rows |= {key: [] for key in totals}
            for seed in range(seeds):
                totals.update(dict.fromkeys(totals, 0))
                wall, cpu = time.perf_counter(), time.process_time()
                run = config.model_copy(update={"seed": seed})
                metrics = _experiment(name)(run, Path(folder) / name / str(seed))
                rows["cpu_s"].append(round(time.process_time() - cpu, 2))
                rows["wall_s"].append(round(time.perf_counter() - wall, 2))
                for key, value in totals.items():
                    rows[key].append(round(value, 2))
                text = json.dumps(metrics, sort_keys=True, default=str).encode()
                rows["metrics"].append(hashlib.sha256(text).hexdigest()[:12])
            out[name] = rows
    return out


def run_measure(name: str, args: argparse.Namespace) -> dict[str, Any]:
    if name == "env":
        return measure_env(args.env_steps)
    if name == "learners":
        return measure_learners(args.updates)
    if name == "convergence":
        return measure_convergence(args.seeds, args.budget, [0, args.planning])
    if name == "adoption":
        return measure_adoption(args.seeds)
    if name == "harmonic":
        return measure_harmonic(args.harmonic_size)
    if name == "deep_scale":
        return measure_deep_scale(args.scale_via, args.scale_side, args.scale_samples)
    if name == "deep_learners":
        return measure_deep_learners(args.seeds, args.experiments.split(","))
    raise ValueError(f"unknown measurement {name!r}; known: {', '.join(MEASURES)}")


# --- driver ------------------------------------------------------------------------------
def export_revision(ref: str, into: Path) -> Path:
    """``git archive REF`` unpacked into ``into`` (the revision's tracked files)."""
    data = subprocess.run(
        ["git", "archive", "--format=tar", ref], cwd=ROOT, capture_output=True, check=True
    ).stdout
    with tarfile.open(fileobj=BytesIO(data)) as archive:
        archive.extractall(into, filter="data")
    return into


def in_tree(tree: Path, name: str, argv: list[str]) -> dict[str, Any]:
    """One measurement in a subprocess whose imports resolve to ``tree``."""
    env = {**os.environ, "PYTHONPATH": str(tree)}
    cmd = [sys.executable, str(HERE), "--measure", name, *argv]
    done = subprocess.run(cmd, cwd=tree, env=env, capture_output=True, text=True)
    if done.returncode != 0:
        return {"error": done.stderr.strip().splitlines()[-1:]}
    result: dict[str, Any] = json.loads(done.stdout.strip().splitlines()[-1])
    return result


def main(argv: list[str] | None = None) -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--before", default="be3cd05", help="git revision to compare against")
    parser.add_argument("--only", default=",".join(MEASURES))
    parser.add_argument("--seeds", type=int, default=5)
    parser.add_argument("--budget", type=int, default=1500, help="episodes, convergence")
    parser.add_argument("--planning", type=int, default=30, help="backups per option")
    parser.add_argument("--updates", type=int, default=20_000)
    parser.add_argument("--env-steps", type=int, default=50_000)
    parser.add_argument("--harmonic-size", type=int, default=1000)
    parser.add_argument("--scale-via", type=int, default=256, help="via points, deep_scale")
    parser.add_argument("--scale-side", type=int, default=200, help="floor side, deep_scale")
    parser.add_argument("--scale-samples", type=int, default=1000, help="timed, deep_scale")
    parser.add_argument(
        "--experiments", default="subgoal,loop,astro", help="deep runs timed, deep_learners"
    )
    parser.add_argument("--repeats", type=int, default=1, help="before/after pairs, alternated")
    parser.add_argument("--out", type=Path, default=None)
    parser.add_argument("--measure", default=None, help=argparse.SUPPRESS)
    args = parser.parse_args(argv)
    if args.measure:
        print(json.dumps(run_measure(args.measure, args)))
        return
    forward = [
        f"--seeds={args.seeds}",
        f"--budget={args.budget}",
        f"--planning={args.planning}",
        f"--updates={args.updates}",
        f"--env-steps={args.env_steps}",
        f"--harmonic-size={args.harmonic_size}",
        f"--scale-via={args.scale_via}",
        f"--scale-side={args.scale_side}",
        f"--scale-samples={args.scale_samples}",
        f"--experiments={args.experiments}",
    ]
    results: dict[str, Any] = {"before": args.before, "after": "working tree"}
    with tempfile.TemporaryDirectory(prefix="ugrl-before-") as tmp:
        before = export_revision(args.before, Path(tmp))
        for name in args.only.split(","):
            started = time.perf_counter()
            pairs = [
                (in_tree(before, name, forward), in_tree(ROOT, name, forward))
                for _ in range(args.repeats)
            ]
            results[name] = {
                "before": pairs[0][0] if args.repeats == 1 else [b for b, _ in pairs],
                "after": pairs[0][1] if args.repeats == 1 else [a for _, a in pairs],
                "wall_s": time.perf_counter() - started,
            }
            print(json.dumps({name: results[name]}), flush=True)
    if args.out is not None:
        from ugrl.experiments.common import write_json

        write_json(args.out, results)


if __name__ == "__main__":
    main()
