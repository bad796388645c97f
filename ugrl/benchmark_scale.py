"""``ugrl benchmark --scale``: how the cost of each stack grows with the building, in one run.

A flat has 10-20 via points; a care home, a ward or an office floor has hundreds, on grids of
200 to 1000 cells a side. This benchmark draws building floors (:mod:`envs.buildings`,
``corridor_rooms``) for a sweep of via-point counts at one side and a sweep of sides at one
count, and measures on each, side by side:

* **tabular**: the option model's build (harmonic controller included; planned afresh, not
  read from the cache), the exact task values (:func:`envs.smdp_values.scaled_task`;
  route values far below 1e-12 are exact in per-state units), and SMDP Q-learning
  (:class:`algos.tabular.SMDPQLearner`, with and without prioritised sweeping) until its
  greedy route from ``start`` is task-optimal: samples and seconds;
* **deep**, through the deep stack's public API only (``ugrl.deep.build``,
  ``ugrl.deep.throughput``, ``SMDPDQN.predict``/``learn``, ``ugrl.deep.training.train``) on
  the shipped ``configs/deep_building.yaml`` with ``env.max_via`` set to the floor's via
  points: a greedy decision's time, samples per second while learning, the bytes of one
  observation and of the replay buffer at the shipped ``buffer_size``, and the peak RSS of a
  short training run (a child process: its own ``ru_maxrss``). A floor the deep stack cannot
  take yet is reported as ``not yet`` with the reason, never with a number.

:func:`growth_exponent` fits ``log y = k log x + c`` (least squares) for every column over
each sweep; times are process CPU seconds, so other load on a shared machine inflates every
row alike. ``QUICK`` runs in a few minutes; ``FULL`` is the benchmark of
``docs/results/scale.md``.
"""

from __future__ import annotations

import dataclasses
import importlib
import json
import math
import platform
import resource
import shutil
import subprocess
import sys
import time
from collections.abc import Callable, Sequence
from pathlib import Path
from typing import Any

import numpy as np

from envs.buildings import generate_building
from envs.maps import GridMap, save_map
from envs.smdp import OptionModel, build_option_model
from ugrl.experiments.common import write_json, write_text
from ugrl.package_data import CONFIG_DIR

GAMMA = 0.99
"""Discount of the tabular columns (the deep ones use the config's ``agent.gamma``)."""
LOW_GAMMA = 0.9
"""A second discount for the exact values, at which building routes are worth far below 1e-12."""


@dataclasses.dataclass(frozen=True)
class ScaleSettings:
    """What the scale benchmark measures, and how long it spends on each measure."""

    vias: tuple[int, ...] = (16, 64, 128, 256)
    """Via-point counts of the via sweep (``start`` included), at side :attr:`via_side`."""
    via_side: int = 200
    sides: tuple[int, ...] = (50, 200, 1000)
    """Sides of the side sweep, at :attr:`side_via` via points."""
    side_via: int = 16
    extra: tuple[tuple[int, int], ...] = ((256, 1000),)
    """More ``(via points, side)`` floors (the building-scale corner)."""
    style: str = "corridor_rooms"
    seed: int = 0
    tabular_budget: int = 1_000_000
    """Samples (options executed) a tabular learner gets to reach the optimal route."""
    planning: int = 30
    """Planned backups per option of the planning learner (``configs/eval_peers.yaml``)."""
    deep: bool = True
    deep_config: Path = CONFIG_DIR / "deep_building.yaml"
    deep_samples: int = 1_000
    """Samples timed while learning (after a warm-up past ``agent.learning_starts``)."""
    decisions: int = 200
    """Greedy decisions timed (single observations, one torch thread)."""
    rss_samples: int = 1_000
    """Samples of the training run whose peak RSS is measured."""
    replay_limit: float = 8e9
    """Replay buffers allocated larger than this (bytes) are not filled: ``not yet``."""


FULL = ScaleSettings()
QUICK = ScaleSettings(
    vias=(16, 32, 64),
    via_side=100,
    sides=(50, 100, 200),
    extra=(),
    tabular_budget=50_000,
    deep_samples=200,
    decisions=50,
    rss_samples=300,
)


def growth_exponent(x: Sequence[float], y: Sequence[float]) -> float:
    """The slope ``k`` of ``log y = k log x + c`` by least squares over the pairs where both
    are finite and positive; ``nan`` with fewer than two distinct ``x``."""
    xs, ys = np.asarray(x, dtype=np.float64), np.asarray(y, dtype=np.float64)
    ok = np.isfinite(xs) & np.isfinite(ys) & (xs > 0) & (ys > 0)
    if np.unique(xs[ok]).size < 2:
        return math.nan
    slope, _ = np.polyfit(np.log(xs[ok]), np.log(ys[ok]), 1)
    return float(slope)


def scale_points(settings: ScaleSettings) -> list[tuple[int, int]]:
    """``(via points, side)`` of every floor measured, each once, via sweep first."""
    points = [(v, settings.via_side) for v in settings.vias]
    points += [(settings.side_via, s) for s in settings.sides]
    points += list(settings.extra)
    return list(dict.fromkeys(points))


# ------------------------------------------------------------------------------ tabular


def _timed(fn: Callable[[], Any]) -> tuple[Any, float]:
    started = time.process_time()
    value = fn()
    return value, time.process_time() - started


def learn_to_optimal(
    gmap: GridMap, model: OptionModel, budget: int, planning: int, seed: int
) -> dict[str, Any]:
    """Samples, episodes and CPU seconds until the greedy route of an SMDP Q-learner (no
    user, exploring starts, alpha 1, epsilon 0.3; ``planning`` backups per option) from
    ``start`` is task-optimal; ``reached`` false when ``budget`` samples do not do it."""
    from algos.guided import run_episode
    from algos.tabular import SMDPQLearner
    from envs.navigation import ViaPointNavEnv
    from envs.smdp_values import greedy_rollout, shortest_durations
    from envs.users import NoUser

    best = float(shortest_durations(model, GAMMA)[model.start])
    route = greedy_rollout(model, _task_q(model), model.start, GAMMA)
    env = ViaPointNavEnv(gmap, max_options=max(50, 4 * len(route.actions)), random_start=True)
    env.reset(seed=seed)
    learner = SMDPQLearner(env.model.mask, GAMMA, 1.0, 0.3, seed=seed, planning=planning)
    user = NoUser()
    samples = episodes = 0
    started = time.process_time()
    while samples < budget:
        result = run_episode(env, learner, user, learner.bias, episodes)
        samples += len(result.actions)
        episodes += 1
        greedy = greedy_rollout(env.model, learner.q_comp, env.model.start, GAMMA)
        if greedy.reached_goal and greedy.duration <= best * (1 + 1e-9):
            break
    else:
        return {"reached": False, "samples": samples, "episodes": episodes, "seconds": None}
    seconds = time.process_time() - started
    return {"reached": True, "samples": samples, "episodes": episodes, "seconds": seconds}


def _task_q(model: OptionModel) -> np.ndarray:
    from envs.smdp_values import scaled_task

    return scaled_task(model, GAMMA).q


def tabular_columns(gmap: GridMap, settings: ScaleSettings) -> dict[str, Any]:
    """Option-model build, exact values and tabular learning on one floor."""
    from envs.smdp_values import greedy_rollout, scaled_task

    model, build_s = _timed(lambda: build_option_model(gmap, cached=False))
    task, values_s = _timed(lambda: scaled_task(model, GAMMA))
    route = greedy_rollout(model, task.q, model.start, GAMMA)
    log10 = task.log_scale[task.reaching] / math.log(10)
    # the goal-only value of a deterministic route is gamma ** duration: at a smaller gamma
    # the same routes are worth far below 1e-12, and the per-state scales must still say so
    low = scaled_task(model, LOW_GAMMA)
    low_route = greedy_rollout(model, low.q, model.start, LOW_GAMMA)
    expected = low_route.duration * math.log(LOW_GAMMA)
    return {
        "log10_value_start_low_gamma": float(low.log_scale[model.start] / math.log(10)),
        "low_gamma_exact": bool(
            low_route.reached_goal
            and abs(low.log_scale[model.start] - expected) <= 1e-9 * abs(expected)
        ),
        "options": int(model.mask.sum()),
        "build_s": build_s,
        "values_s": values_s,
        "route_options": len(route.actions),
        "route_duration": route.duration,
        "log10_value_start": float(task.log_scale[model.start] / math.log(10)),
        "log10_value_min": float(log10.min()) if log10.size else 0.0,
        "one_step": learn_to_optimal(gmap, model, settings.tabular_budget, 0, settings.seed),
        "planning": learn_to_optimal(
            gmap, model, settings.tabular_budget, settings.planning, settings.seed
        ),
    }


# --------------------------------------------------------------------------------- deep


def _array_bytes(obj: Any, seen: set[int] | None = None) -> int:
    """Bytes of every NumPy array reachable from ``obj`` through attributes and dicts (a
    replay buffer's storage, whatever layout it has)."""
    seen = set() if seen is None else seen
    if id(obj) in seen:
        return 0
    seen.add(id(obj))
    if isinstance(obj, np.ndarray):
        return int(obj.nbytes)
    if isinstance(obj, dict):
        return sum(_array_bytes(v, seen) for v in obj.values())
    if isinstance(obj, (list, tuple)):
        return sum(_array_bytes(v, seen) for v in obj)
    if hasattr(obj, "__dict__") and type(obj).__module__.split(".")[0] in (
        "algos",
        "stable_baselines3",
    ):
        return sum(_array_bytes(v, seen) for v in vars(obj).values())
    return 0


def deep_run(settings: ScaleSettings, map_file: Path, n_via: int, out: Path) -> Any:
    """The shipped deep config on one floor file (``env.max_via`` = its via points)."""
    config = importlib.import_module("ugrl.deep.run_config")
    base = config.load_deep_config(settings.deep_config)
    return config.with_overrides(
        base,
        {
            "maps": {
                "train": [{"path": str(map_file)}],
                "train_generated": None,
                "train_styled": None,
                "train_building": None,
                "held_out": [],
                "held_out_generated": None,
                "held_out_styled": None,
                "held_out_building": None,
            },
            "env": {"max_via": n_via},
            "train": {
                "total_timesteps": settings.rss_samples,
                "checkpoint_every": 10**9,
                "progress_lines": False,
                "out": str(out),
                "run_name": map_file.stem,
            },
            "evaluate": {"eval_every": 10**9},
        },
    )


def deep_columns(
    gmap: GridMap, map_file: Path, settings: ScaleSettings, out: Path
) -> dict[str, Any]:
    """Greedy-decision time, observation and replay bytes, samples/s, training peak RSS."""
    build = importlib.import_module("ugrl.deep.build")
    throughput = importlib.import_module("ugrl.deep.throughput")
    run = deep_run(settings, map_file, len(gmap.via_points), out / "runs")
    build.set_torch_threads(run)
    env = build.make_env(run, [gmap])
    names = list(gmap.via_points)[: min(16, len(gmap.via_points))]
    observations = [
        env.reset(seed=settings.seed, options={"start": n})[0] for n in names if n != gmap.goal
    ]
    obs_bytes = sum(int(np.asarray(v).nbytes) for v in observations[0].values())
    config = importlib.import_module("ugrl.deep.run_config")
    single = config.with_overrides(run, {"train": {"n_envs": 1}})
    agent = build.make_agent(single, build.make_vec_env(single, [gmap]))
    replay_bytes = _array_bytes(agent.replay_buffer)
    row: dict[str, Any] = {"obs_bytes": obs_bytes, "replay_bytes": replay_bytes}
    scale = importlib.import_module("ugrl.deep.scale")
    row["decision_ms"] = scale.median_decision_ms(agent, observations, settings.decisions)
    if replay_bytes > settings.replay_limit:
        reason = f"not yet: replay buffer of {replay_bytes / 1e9:.1f} GB at buffer_size"
        return {**row, "samples_per_s": reason, "train_rss_bytes": reason}
    warmup = run.agent.learning_starts + run.train.n_envs
    (measured,) = throughput.measure(
        run, settings.deep_samples, warmup=warmup, variants=[throughput.SHIPPED]
    )
    row["samples_per_s"] = float(measured["samples_per_s_cpu"])
    row["train_rss_bytes"] = train_rss(run, out / "runs" / f"{map_file.stem}.yaml")
    return row


def train_rss(run: Any, config_file: Path) -> int:
    """Peak RSS (bytes) of ``ugrl.deep.training.train`` on ``run`` in a child process."""
    import yaml

    shutil.rmtree(Path(run.train.out) / run.train.run_name, ignore_errors=True)  # a rerun's
    config_file.parent.mkdir(parents=True, exist_ok=True)
    write_text(config_file, yaml.safe_dump(run.model_dump(mode="json"), sort_keys=False))
    done = subprocess.run(
        [sys.executable, "-m", "ugrl.benchmark_scale", "train-rss", str(config_file)],
        capture_output=True,
        text=True,
        check=False,
    )
    if done.returncode != 0:
        raise RuntimeError(f"training child failed: {done.stderr.strip().splitlines()[-1:]}")
    return int(json.loads(done.stdout.strip().splitlines()[-1])["max_rss_bytes"])


def _not_yet(err: BaseException) -> str:
    return f"not yet: {type(err).__name__}: {str(err).splitlines()[0][:160]}"


# ------------------------------------------------------------------------------- the run


def measure_floor(n_via: int, side: int, settings: ScaleSettings, out: Path) -> dict[str, Any]:
    """Every column on one floor (``not yet: ...`` in the deep ones where it fails)."""
    gmap, made_s = _timed(
        lambda: generate_building(settings.style, side, side, settings.seed, n_via=n_via)
    )
    map_file = out / "maps" / f"{gmap.name}.txt"
    map_file.parent.mkdir(parents=True, exist_ok=True)
    save_map(gmap, map_file, comment=f"ugrl benchmark --scale: {gmap.where()}")
    row: dict[str, Any] = {
        "via_target": n_via,
        "side": side,
        "via": len(gmap.via_points),
        "map": gmap.name,
        "generate_s": made_s,
        **tabular_columns(gmap, settings),
    }
    if not settings.deep:
        row["deep"] = {"status": "skipped", "reason": "deep not requested"}
        return row
    try:
        row["deep"] = {"status": "ok", **deep_columns(gmap, map_file, settings, out)}
    except ImportError as err:
        row["deep"] = {"status": "skipped", "reason": f"deep stack unavailable: {err}"}
    except (ValueError, RuntimeError, MemoryError) as err:
        row["deep"] = {"status": "not yet", "reason": _not_yet(err)}
    return row


COLUMNS: dict[str, Callable[[dict[str, Any]], Any]] = {
    "option model build s": lambda r: r["build_s"],
    "exact values s": lambda r: r["values_s"],
    "tabular samples (one-step)": lambda r: (
        r["one_step"]["samples"] if r["one_step"]["reached"] else None
    ),
    "tabular s (one-step)": lambda r: r["one_step"]["seconds"],
    "tabular samples (+ps)": lambda r: (
        r["planning"]["samples"] if r["planning"]["reached"] else None
    ),
    "tabular s (+ps)": lambda r: r["planning"]["seconds"],
    "deep decision ms": lambda r: r["deep"].get("decision_ms"),
    "deep samples/s": lambda r: r["deep"].get("samples_per_s"),
    "observation bytes": lambda r: r["deep"].get("obs_bytes"),
    "replay bytes": lambda r: r["deep"].get("replay_bytes"),
    "training peak RSS bytes": lambda r: r["deep"].get("train_rss_bytes"),
}
"""The measured columns, each fitted for growth over both sweeps."""
DEEP = tuple(list(COLUMNS)[-5:])
"""The deep stack's columns (``not yet`` where it cannot take the floor)."""


def _number(value: Any) -> float:
    return float(value) if isinstance(value, (int, float)) and value is not None else math.nan


def fits(rows: list[dict[str, Any]], settings: ScaleSettings) -> dict[str, dict[str, float]]:
    """Growth exponent of every column: over via points and over options (via sweep, side
    :attr:`ScaleSettings.via_side`), and over the side (side sweep)."""
    via_rows = [
        r for r in rows if r["side"] == settings.via_side and r["via_target"] in settings.vias
    ]
    side_rows = [
        r for r in rows if r["via_target"] == settings.side_via and r["side"] in settings.sides
    ]
    out: dict[str, dict[str, float]] = {}
    for name, get in COLUMNS.items():
        out[name] = {
            "via": growth_exponent(
                [r["via"] for r in via_rows], [_number(get(r)) for r in via_rows]
            ),
            "options": growth_exponent(
                [r["options"] for r in via_rows], [_number(get(r)) for r in via_rows]
            ),
            "side": growth_exponent(
                [r["side"] for r in side_rows], [_number(get(r)) for r in side_rows]
            ),
        }
    return out


def run_scale_benchmark(out: Path, settings: ScaleSettings = FULL) -> dict[str, Any]:
    """Measure every floor of :func:`scale_points`; writes ``out/scale.json``, ``out/scale.md``."""
    out = Path(out)
    out.mkdir(parents=True, exist_ok=True)
    rows = []
    for n_via, side in scale_points(settings):
        rows.append(measure_floor(n_via, side, settings, out))
        print(f"scale: {rows[-1]['map']} measured", flush=True)
    settings_data = {
        k: (str(v) if isinstance(v, Path) else v) for k, v in dataclasses.asdict(settings).items()
    }
    results = {
        "machine": {"python": platform.python_version(), "processor": platform.machine()},
        "settings": settings_data,
        "rows": rows,
        "fits": fits(rows, settings),
    }
    write_json(out / "scale.json", results)
    write_text(out / "scale.md", format_scale(results) + "\n")
    return results


def _shown(value: Any, name: str) -> str:
    if value is None:
        return "not reached"
    if isinstance(value, str):
        return value
    if "bytes" in name:
        return f"{value / 1e6:,.2f} MB" if value >= 1e5 else f"{value:,.0f} B"
    if isinstance(value, float) and value < 10:
        return f"{value:.3g}"
    return f"{value:,.0f}"


def _table(
    rows: list[dict[str, Any]], head: dict[str, Callable[[dict[str, Any]], str]]
) -> list[str]:
    lines = ["| " + " | ".join(head) + " |", "|" + "---|" * len(head)]
    lines += ["| " + " | ".join(cell(r) for cell in head.values()) + " |" for r in rows]
    return lines


def _cell(name: str) -> Callable[[dict[str, Any]], str]:
    return lambda r: _shown(COLUMNS[name](r), name)


def _deep_cell(name: str) -> Callable[[dict[str, Any]], str]:
    def cell(r: dict[str, Any]) -> str:
        deep = r["deep"]
        if deep["status"] == "not yet":
            return str(deep["reason"])
        if deep["status"] != "ok":
            return f"skipped ({deep['reason']})"
        return _shown(COLUMNS[name](r), name)

    return cell


def format_scale(results: dict[str, Any]) -> str:
    """Two tables (tabular, deep; one row per floor) and the fitted exponents, markdown."""
    floor: dict[str, Callable[[dict[str, Any]], str]] = {
        "floor": lambda r: f"`{r['map']}`",
        "via": lambda r: str(r["via"]),
        "side": lambda r: str(r["side"]),
        "options": lambda r: f"{r['options']:,}",
    }
    tabular: dict[str, Callable[[dict[str, Any]], str]] = {
        **floor,
        "route options": lambda r: str(r["route_options"]),
        "log10 V(start)": lambda r: f"{r['log10_value_start']:.1f}",
        f"log10 V(start), gamma {LOW_GAMMA}": lambda r: (
            f"{r['log10_value_start_low_gamma']:.1f}"
            + (" (= gamma^T)" if r["low_gamma_exact"] else " (NOT gamma^T)")
        ),
        **{name: _cell(name) for name in COLUMNS if name not in DEEP},
    }
    deep = {**floor, **{name: _deep_cell(name) for name in DEEP}}
    rows = results["rows"]
    lines = [*_table(rows, tabular), "", *_table(rows, deep), ""]
    lines += ["| growth exponent of | over via points | over options | over side |"]
    lines += ["|---|---|---|---|"]
    for name in COLUMNS:
        fit = results["fits"][name]
        shown = ["-" if math.isnan(fit[k]) else f"{fit[k]:.2f}" for k in ("via", "options", "side")]
        lines.append(f"| {name} | " + " | ".join(shown) + " |")
    return "\n".join(lines)


def _train_rss_child(config_file: str) -> None:
    """Child of :func:`train_rss`: train, then print this process's peak RSS as JSON."""
    from ugrl.deep.run_config import load_deep_config
    from ugrl.deep.training import train

    train(load_deep_config(config_file), source=config_file)
    print(json.dumps({"max_rss_bytes": peak_rss_bytes()}), flush=True)


def peak_rss_bytes() -> int:
    """This process's peak RSS: ``VmHWM`` of ``/proc/self/status`` where there is one (the
    high-water mark of this program alone: ``ru_maxrss`` also counts the parent's RSS at the
    fork before ``exec``), else ``ru_maxrss`` (kilobytes on Linux)."""
    status = Path("/proc/self/status")
    if status.is_file():
        for line in status.read_text().splitlines():
            if line.startswith("VmHWM:"):
                return int(line.split()[1]) * 1024
    return resource.getrusage(resource.RUSAGE_SELF).ru_maxrss * 1024


if __name__ == "__main__":
    if len(sys.argv) == 3 and sys.argv[1] == "train-rss":
        _train_rss_child(sys.argv[2])
    else:
        print("usage: python -m ugrl.benchmark_scale train-rss CONFIG", file=sys.stderr)
        sys.exit(2)
