"""The guarantee under stochastic outcomes, measured (``docs/theory.md``, "Stochastic outcomes").

1. The retry example (``configs/smdp/retry.json``): the worst kept fraction with the old
   horizons (number of states; longest greedy task-optimal path) and with ``H_w``.
2. Random SMDPs with heavy self-loops (every option a retry that comes back with
   probability 0.5-0.95): how many violate the bound with the old horizons and with ``H_w``.
3. The retrieval task model with its calibrated failures: ``H``, ``lam / H`` and the
   largest task gap a user can still make the robot accept (``lam / (H kappa)`` of the state
   value, first order), with the old ``H`` and with ``H_w``.

Every check is exact (value iteration, policy iteration, linear solves); the adversary
searches the corners of the ``[l, u]`` box (:func:`algos.certify.certify`).

Example: ``python scripts/guarantee_stochastic.py --models 300 --seed 0 \
--out results/guarantee_stochastic.json``
"""

from __future__ import annotations

import argparse
import time
from pathlib import Path
from typing import Any

import numpy as np

from algos.bounds import UserRewardBounds
from algos.certify import certify
from envs.random_smdp import random_model
from envs.retrieval_task import PICKUP_FAIL_P, SEARCH_FAIL_P, build_task_model
from envs.smdp import OptionModel
from envs.smdp_values import task_horizon, task_q_values, uncovered_states, weighted_horizon
from ugrl.cli import CONFIG_DIR
from ugrl.config import UserRewardConfig, map_from_config
from ugrl.experiments.common import write_json
from ugrl.smdp_guarantee import read_smdp


def old_horizons(model: OptionModel, gamma: float) -> dict[str, float]:
    """The horizons used before ``H_w``: the number of states and the longest greedy
    task-optimal path (along nominal outcomes)."""
    return {
        "n_states": float(model.n_states),
        "greedy_path": float(task_horizon(model, task_q_values(model, gamma), gamma)),
        "h_w": weighted_horizon(model, gamma),
    }


def retry_example() -> dict[str, Any]:
    spec = read_smdp(CONFIG_DIR / "smdp" / "retry.json")
    model = spec.model()
    out: dict[str, Any] = {}
    for name, horizon in old_horizons(model, spec.gamma).items():
        cert = certify(model, spec.gamma, UserRewardBounds(spec.lam, spec.kappa, horizon))
        out[name] = {"horizon": horizon, "worst_kept": cert.worst_kept, "holds": cert.holds}
    out["bound"] = 1 - spec.lam / spec.kappa
    return out


def random_self_loops(n_models: int, seed: int, gamma: float, lam: float, kappa: float) -> dict:
    rng = np.random.default_rng(seed)
    violations = {"n_states": 0, "greedy_path": 0, "h_w": 0}
    worst = dict.fromkeys(violations, 1.0)
    bound = 1 - lam / kappa
    no_route = 0
    for _ in range(n_models):
        model = random_model(
            rng, int(rng.integers(3, 7)), density=0.4, retry_fraction=1.0, self_loop=(0.5, 0.95)
        )
        if len(uncovered_states(model, gamma)) == model.n_states - 1:
            no_route += 1  # nothing to certify: no state reaches the goal
            continue
        for name, horizon in old_horizons(model, gamma).items():
            bounds = UserRewardBounds(lam, kappa, max(1.0, horizon))
            kept = certify(model, gamma, bounds, exhaustive=6, restarts=1, seed=seed).worst_kept
            violations[name] += kept < bound - 1e-9
            worst[name] = min(worst[name], kept)
    return {
        "models": n_models,
        "no_route": no_route,
        "gamma": gamma,
        "lam": lam,
        "kappa": kappa,
        "bound": bound,
        "violations": violations,
        "worst_kept": worst,
    }


def retrieval_cost(config: str) -> dict[str, Any]:
    from ugrl.config_checks import load_config

    run = load_config(config)
    gamma = run.learner.gamma
    reward: UserRewardConfig = run.user_reward
    gmap = map_from_config(run.map)
    env = run.env
    spec = run.retrieval
    object_via = spec.object_via if spec is not None else "via-005"

    def task_model(search: float, pickup: float) -> OptionModel:
        return build_task_model(
            gmap,
            object_via,
            env.clearance,
            env.option_range,
            env.speed,
            env.goal_reward,
            search_fail_p=search,
            pickup_fail_p=pickup,
        ).option_model()

    before = task_model(0.0, 0.0)
    after = task_model(SEARCH_FAIL_P, PICKUP_FAIL_P)
    rows = {
        "before (deterministic task model, longest task-optimal path)": task_horizon(
            before, task_q_values(before, gamma), gamma
        ),
        "after (calibrated failures, H_w)": weighted_horizon(after, gamma),
    }
    return {
        "lam": reward.lam,
        "kappa": reward.kappa,
        "search_fail_p": SEARCH_FAIL_P,
        "pickup_fail_p": PICKUP_FAIL_P,
        "rows": {
            name: {
                "H": float(h),
                "lam_over_H": reward.lam / h,
                "adoptable_gap": reward.lam / (h * reward.kappa),
            }
            for name, h in rows.items()
        },
    }


def main(argv: list[str] | None = None) -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--models", type=int, default=300)
    ap.add_argument("--seed", type=int, default=0)
    ap.add_argument("--retrieval-config", default=str(CONFIG_DIR / "retrieval.yaml"))
    ap.add_argument("--out", type=Path, default=Path("results/guarantee_stochastic.json"))
    args = ap.parse_args(argv)
    started = time.perf_counter()
    result = {
        "retry_example": retry_example(),
        "random_self_loops": random_self_loops(args.models, args.seed, 0.99, 0.3, 0.6),
        "retrieval": retrieval_cost(args.retrieval_config),
    }
    result["wall_s"] = time.perf_counter() - started
    write_json(args.out, result)
    retry = result["retry_example"]
    print(f"retry example (bound {retry['bound']:.4f}):")
    for name in ("n_states", "greedy_path", "h_w"):
        row = retry[name]
        print(f"  H = {row['horizon']:.4g} ({name}): worst kept {row['worst_kept']:.4f}")
    loops = result["random_self_loops"]
    print(f"{loops['models']} random heavy-self-loop SMDPs (bound {loops['bound']:.4f}):")
    for name, count in loops["violations"].items():
        print(
            f"  H = {name}: {count} violate; worst kept {max(loops['worst_kept'][name], 0.0):.4f}"
        )
    cost = result["retrieval"]
    print(f"retrieval model (lam {cost['lam']}, kappa {cost['kappa']}):")
    for name, row in cost["rows"].items():
        print(
            f"  {name}: H = {row['H']:.4g}, lam/H = {row['lam_over_H']:.4f}, "
            f"largest adoptable gap {row['adoptable_gap']:.4f} of the state value"
        )
    print(f"({result['wall_s']:.0f} s)")


if __name__ == "__main__":
    main()
