"""Why does a learner's final policy loop? Rerun cells of an evaluation grid and compare the
learner's greedy policy with the exact optimum of what it learned.

For each seed, the run of ``--method`` under ``--user`` on map ``--map`` (a label of the
config) is repeated (``ugrl.evaluation.runs.run_traced``: the same record, seed for seed), and
then, on the exact option model:

* the start states from which the learner's final greedy policy loops;
* the start states from which the exact composite optimum of the learner's own clamped
  user reward loops (value iteration on ``r_T + r_U``, ``r_U`` from ``learner.tables()``):
  empty means the bounds did their job and a loop is the critic's approximation error;
* ``max |Q_C - Q_C*|`` (the learner's composite critic against that optimum) and
  ``max |Q_T - Q_T*|`` (its task critic against the exact task values: the clamp's input).

Usage: ``python scripts/diagnose_eval_run.py configs/eval_deep_peers.yaml --map offices
--method deep_ours --user loop --seeds 0 1 2`` (about a minute a seed on 2 CPU cores).
"""

from __future__ import annotations

import argparse
import json

import numpy as np

from algos.protocols import GuidedLearner, policy_table
from envs.smdp import OptionModel
from envs.smdp_values import greedy_rollout, q_values
from ugrl.evaluation.runs import run_traced
from ugrl.evaluation.schema import load_eval_config


def looping_starts(model: OptionModel, table: np.ndarray, gamma: float) -> list[str]:
    """The via points from which the greedy policy of ``table`` loops."""
    return [
        model.state_names[s]
        for s in range(model.n_states)
        if model.mask[s].any() and greedy_rollout(model, table, s, gamma).looped
    ]


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("config")
    parser.add_argument("--map", required=True, help="a map label of the config")
    parser.add_argument("--method", required=True)
    parser.add_argument("--user", required=True)
    parser.add_argument("--seeds", type=int, nargs="+", default=[0])
    args = parser.parse_args()
    config = load_eval_config(args.config)
    labels = [spec.label for spec in config.maps]
    if args.map not in labels:
        parser.error(f"--map {args.map!r} is not in {args.config}: {', '.join(labels)}")
    for seed in args.seeds:
        record, learner, setup = run_traced(
            config, labels.index(args.map), args.method, args.user, seed
        )
        if not isinstance(learner, GuidedLearner):
            parser.error(f"{args.method} shows no critics (not a GuidedLearner)")
        model, gamma, tables = setup.model, learner.gamma, learner.tables()
        q_comp = q_values(model, gamma, model.task_reward(gamma) + tables.r_user)
        row = {
            "seed": seed,
            "value": round(record["value"], 4),
            "value_min": round(record["value_min"], 4),
            "learner_loops_from": looping_starts(model, policy_table(learner), gamma),
            "optimum_of_its_r_U_loops_from": looping_starts(model, q_comp, gamma),
            "max_abs_q_comp_error": round(
                float(np.abs(np.where(model.mask, tables.q_comp - q_comp, 0)).max()), 4
            ),
            "max_abs_q_task_error": round(
                float(np.abs(np.where(model.mask, tables.q_task - setup.optimal_q_task, 0)).max()),
                4,
            ),
            "clamp_rate": round(learner.clamp_rate, 3),
        }
        print(json.dumps(row, allow_nan=False), flush=True)


if __name__ == "__main__":
    main()
