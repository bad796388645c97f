"""``ugrl benchmark``: throughput of the pieces the experiments spend their time in.

One run measures, side by side and on the same machine:

* the navigation env: options executed per second (random applicable options);
* every tabular learner of the evaluation (ours and the peers): updates per second, and
  each as a ratio to ours;
* the harmonic solver: direct factorisation against SOR (``envs.harmonic_bench``, reused,
  not copied), with the SOR/direct time ratio per map size;
* the deep options agent (samples per second) and the basket detector (frames per
  second), only when their modules import; otherwise the row says why it was skipped.

``fast=True`` is sized for CI (seconds); the full mode is for the report.
"""

from __future__ import annotations

import importlib
import platform
import time
from collections.abc import Callable, Collection
from pathlib import Path
from typing import Any

import numpy as np

from algos.transition import Transition
from ugrl.config import CONFIG_DIR, RunConfig
from ugrl.experiments.common import build_setup, write_json


def _rate(count: int, seconds: float) -> float:
    return count / seconds if seconds > 0 else float("inf")


def bench_env(steps: int, seed: int = 0) -> dict[str, Any]:
    """Options per second of :class:`envs.navigation.ViaPointNavEnv` on the default map."""
    from envs.navigation import ViaPointNavEnv

    env = ViaPointNavEnv("default", random_start=True)
    rng = np.random.default_rng(seed)
    applicable = [np.flatnonzero(row).tolist() for row in env.model.mask]
    draws = rng.random(steps).tolist()  # the policy's randomness, drawn before the clock
    state, _ = env.reset(seed=seed)
    started = time.perf_counter()
    for u in draws:
        options = applicable[int(state)]
        state, _, terminated, truncated, _ = env.step(options[int(u * len(options))])
        if terminated or truncated:
            state, _ = env.reset()
    return {"options": steps, "options_per_s": _rate(steps, time.perf_counter() - started)}


#: Planned backups per option of the ``+ps`` learner rows (as ``configs/eval_peers.yaml``).
PLANNING_BUDGET = 30


def bench_learners(updates: int, seed: int = 0) -> dict[str, Any]:
    """Updates per second of every tabular evaluation method on the same random transitions,
    and of ours and plain Q-learning planning ``PLANNING_BUDGET`` backups per update (``+ps``)."""
    from ugrl.evaluation.factories import make_learner
    from ugrl.evaluation.schema import PLANNED, EvalConfig

    config = EvalConfig()
    setup = build_setup(RunConfig(map=config.maps[0].map, env=config.env, learner=config.learner))
    model = setup.model
    rng = np.random.default_rng(seed)
    states = [s for s in range(model.n_states) if model.mask[s].any()]
    transitions = []
    for _ in range(updates):
        s = int(rng.choice(states))
        a = int(rng.choice(np.flatnonzero(model.mask[s])))
        nxt = int(model.next_state[s, a])
        transitions.append(
            Transition(
                s,
                a,
                float(nxt == model.goal),
                float(model.duration[s, a]),
                nxt,
                model.mask[nxt],
                nxt == model.goal,
            )
        )
        if rng.random() < 0.2:  # some commands, so the advice terms are not all zero
            setup.bias.encourage(s, a)
    planned = build_setup(
        RunConfig(
            map=config.maps[0].map,
            env=config.env,
            learner=config.learner.model_copy(update={"planning": PLANNING_BUDGET}),
        )
    )
    planned.bias.counts = setup.bias.counts
    rows: dict[str, Any] = {}
    for method in [*config.methods, *(m + PLANNED for m in ("ours", "q_learning"))]:
        on = planned if method.endswith(PLANNED) else setup
        learner = make_learner(method, on, config.peers, seed)
        started = time.perf_counter()
        for t in transitions:
            learner.update(t)
        rows[method] = {"updates_per_s": _rate(updates, time.perf_counter() - started)}
    base = rows["ours"]["updates_per_s"]
    for row in rows.values():
        row["ratio_to_ours"] = row["updates_per_s"] / base
    return {"updates": updates, "methods": rows}


def bench_harmonic(fast: bool) -> dict[str, Any]:
    """Direct against SOR on generated mazes, with the SOR/direct time ratio."""
    from envs.harmonic_bench import benchmark_harmonic

    sizes = (50,) if fast else (50, 200, 1000)
    rows = benchmark_harmonic(
        sizes=sizes, n_targets=1 if fast else 2, sor_time_budget=2.0 if fast else 10.0
    )
    ratios = {}
    for size in sizes:
        direct = next(r for r in rows if r["size"] == size and r["method"] == "direct")
        sor = next((r for r in rows if r["size"] == size and r["method"] == "sor"), None)
        if sor is not None:
            ratios[str(size)] = sor["per_target_s"] / max(direct["per_target_s"], 1e-12)
    return {"rows": rows, "sor_over_direct_time": ratios}


def bench_deep(steps: int) -> dict[str, Any]:
    """CPU samples per second of the deep options agent while it learns (env steps, action
    choice and gradient steps), as shipped in ``configs/deep_generalise.yaml``: the
    :data:`ugrl.deep.throughput.SHIPPED` row of ``scripts/bench_deep.py``."""
    config = importlib.import_module("ugrl.deep.run_config")
    throughput = importlib.import_module("ugrl.deep.throughput")
    run = config.load_deep_config(CONFIG_DIR / "deep_generalise.yaml")
    (row,) = throughput.measure(run, steps, variants=[throughput.SHIPPED])
    return {"samples": steps, "samples_per_s": row["samples_per_s_cpu"]}


def bench_detector(frames: int, seed: int = 0) -> dict[str, Any]:
    """Frames per second of the basket detector on synthetic 240x320 frames."""
    basket = importlib.import_module("perception.basket")
    rng = np.random.default_rng(seed)
    images = []
    for _ in range(8):
        img = rng.integers(0, 120, size=(240, 320, 3), dtype=np.uint8)
        r, c = int(rng.integers(40, 180)), int(rng.integers(40, 260))
        img[r : r + 30, c : c + 40] = (255, 105, 180)
        images.append(img)
    detector = basket.BasketDetector()
    started = time.perf_counter()
    for k in range(frames):
        detector.detect(images[k % len(images)])
    return {"frames": frames, "fps": _rate(frames, time.perf_counter() - started)}


def _optional(
    name: str, run: Callable[[], dict[str, Any]], skipped: bool = False
) -> dict[str, Any]:
    if skipped:
        return {"status": "skipped", "reason": f"{name} not requested"}
    try:
        return {"status": "ok", **run()}
    except ImportError as err:
        return {"status": "skipped", "reason": f"{name} unavailable: {err}"}
    except Exception as err:  # a module being written concurrently may fail in any way
        return {"status": "skipped", "reason": f"{name} failed: {type(err).__name__}: {err}"}


def run_benchmark(out: Path, fast: bool = False, skip: Collection[str] = ()) -> dict[str, Any]:
    """Run every benchmark but ``skip`` (of ``harmonic``, ``deep``, ``detector``); writes
    ``out/benchmark.json`` and ``out/benchmark.md``."""
    scale = 1 if fast else 10
    results: dict[str, Any] = {
        "mode": "fast" if fast else "full",
        "machine": {"python": platform.python_version(), "processor": platform.machine()},
        "env": bench_env(2_000 * scale),
        "learners": bench_learners(5_000 * scale),
        "harmonic": _optional(
            "harmonic benchmark", lambda: bench_harmonic(fast), "harmonic" in skip
        ),
        "deep": _optional("deep agent", lambda: bench_deep(200 if fast else 2_000), "deep" in skip),
        "detector": _optional(
            "basket detector", lambda: bench_detector(50 * scale), "detector" in skip
        ),
    }
    out = Path(out)
    write_json(out / "benchmark.json", results)
    (out / "benchmark.md").write_text(format_benchmark(results) + "\n", encoding="utf-8")
    return results


def format_benchmark(results: dict[str, Any]) -> str:
    """The results as markdown tables."""
    env, learners = results["env"], results["learners"]
    lines = [
        f"# Benchmark ({results['mode']} mode)",
        "",
        "| what | throughput |",
        "|---|---|",
        f"| navigation env | {env['options_per_s']:,.0f} options/s |",
    ]
    deep, det = results["deep"], results["detector"]
    lines.append(
        f"| deep options agent (CPU, learn) | {deep['samples_per_s']:,.0f} samples/s |"
        if deep["status"] == "ok"
        else f"| deep options agent | skipped: {deep['reason']} |"
    )
    lines.append(
        f"| basket detector (240x320) | {det['fps']:,.0f} frames/s |"
        if det["status"] == "ok"
        else f"| basket detector | skipped: {det['reason']} |"
    )
    lines += ["", "| tabular learner | updates/s | ratio to ours |", "|---|---|---|"]
    for method, row in learners["methods"].items():
        lines.append(f"| {method} | {row['updates_per_s']:,.0f} | {row['ratio_to_ours']:.2f} |")
    harmonic = results["harmonic"]
    if harmonic["status"] == "ok":
        lines += [
            "",
            "| maze size | method | factor s | per target s | reach | SOR/direct time |",
            "|---|---|---|---|---|---|",
        ]
        for r in harmonic["rows"]:
            factor = "-" if r["factor_s"] is None else f"{r['factor_s']:.3f}"
            if r.get("log_prepare_s") is not None:
                factor += f" (+{r['log_prepare_s']:.3f} log-space factors)"
            ratio = harmonic["sor_over_direct_time"].get(str(r["size"]))
            shown = f"{ratio:.1f}" if r["method"] == "sor" and ratio is not None else ""
            lines.append(
                f"| {r['size']} | {r['method']} | {factor} | {r['per_target_s']:.3f} "
                f"| {r['reach_fraction']:.4f} | {shown} |"
            )
    else:
        lines += ["", f"harmonic: skipped: {harmonic['reason']}"]
    ratio = env["options_per_s"] / learners["methods"]["ours"]["updates_per_s"]
    lines += ["", f"env options/s over our tabular updates/s: {ratio:.2f}"]
    return "\n".join(lines)
