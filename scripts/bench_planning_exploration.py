"""Cost of the planner's optimistic exploration per new outcome, by option-space size.

Random SMDPs (``--states`` via points, ``2 * states`` options, 15 % applicable, seeded): every
applicable option is executed once, each followed by an exploring choice, which reruns the
optimistic value iteration on the learned model (``algos.planning``, ``docs/planning.md``).

python scripts/bench_planning_exploration.py --states 16 48 100
"""

from __future__ import annotations

import argparse
import time

import numpy as np

from algos.tabular import SMDPQLearner
from algos.transition import Transition


def cost_per_new_outcome(n_states: int, seed: int = 0, planning: int = 30) -> tuple[int, float]:
    """``(new outcomes, seconds per new outcome)`` on one random SMDP."""
    rng = np.random.default_rng(seed)
    mask = rng.random((n_states, 2 * n_states)) < 0.15
    mask[n_states - 1] = False  # the goal
    targets = rng.integers(0, n_states, size=mask.shape)
    learner = SMDPQLearner(mask, 0.99, 1.0, 0.0, planning=planning)
    started, outcomes = time.perf_counter(), 0
    for s in range(n_states - 1):
        for a in np.flatnonzero(mask[s]).tolist():
            k = int(targets[s, a])
            goal = k == n_states - 1
            learner.update(Transition(s, a, float(goal), 1.0, k, mask[k], goal))
            learner.act(s)
            outcomes += 1
    return outcomes, (time.perf_counter() - started) / max(outcomes, 1)


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--states", type=int, nargs="+", default=[16, 48, 100])
    parser.add_argument("--seed", type=int, default=0)
    args = parser.parse_args()
    for n in args.states:
        outcomes, per = cost_per_new_outcome(n, args.seed)
        print(f"{n} states: {outcomes} new outcomes, {per * 1e3:.1f} ms per new outcome")


if __name__ == "__main__":
    main()
