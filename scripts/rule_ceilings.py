"""How much of each rule the bounds let a user get: the ``disliked`` ceiling per map and rule.

Usage: ``python scripts/rule_ceilings.py [--lam 0.5] [--kappa 0.6] [--gamma 0.99]``. For the
bundled maps and the hand-made ones (``envs/maps/handmade/``), and each rule of
``docs/guidance.md``, prints the share of options the rule dislikes on the task-optimal greedy
routes (no user) and under the exact optimum of the clamped composite reward of a user who
discouraged every disliked option everywhere (:func:`algos.adherence.disliked_ceiling`),
pooled over the routes from every start; option model at clearance 1.0, range 30, speed 1,
``H`` = ``H_w`` of the map. ``--causes`` prints, instead of the shares, the disliked options
on the ceiling's routes as ``forced / clamped``: in a state where every applicable option is
disliked (the zero-sum bias is 0 there) / where an acceptable one existed (the clamp kept the
disliked one). Deterministic: no seed.
"""

from __future__ import annotations

import argparse
from importlib import resources
from pathlib import Path

import numpy as np

from algos.adherence import disliked_ceiling, disliked_fraction, rule_user_reward
from algos.bounds import UserRewardBounds
from envs.maps import GridMap, bundled_map, load_map
from envs.rule_users import KeepClear, PreferPrimitive, Rule, disliked_table
from envs.smdp import OptionModel, build_option_model
from envs.smdp_values import greedy_rollout, q_values, task_q_values, weighted_horizon

RULES: dict[str, Rule] = {
    "keep_clear 3": KeepClear(3.0),
    "keep_clear 2": KeepClear(2.0),
    "prefer_primitive line": PreferPrimitive("line"),
    "prefer_primitive line > 15": PreferPrimitive("line", 15.0),
    "prefer_primitive harmonic": PreferPrimitive("harmonic"),
}


def maps() -> list[GridMap]:
    folder = Path(str(resources.files("envs") / "maps" / "handmade"))
    return [bundled_map("default"), bundled_map("astro")] + [
        load_map(p) for p in sorted(folder.glob("*.txt"))
    ]


def causes(model: OptionModel, table: np.ndarray, gamma: float, bounds: UserRewardBounds) -> str:
    """``forced / clamped`` disliked options on the ceiling's routes (module docstring)."""
    reward = model.task_reward(gamma) + rule_user_reward(model, table, gamma, bounds)
    q_comp = q_values(model, gamma, reward)
    forced = clamped = 0
    for start in model.starts:
        route = greedy_rollout(model, q_comp, start, gamma)
        for s, a in zip(route.states, route.actions, strict=False):
            if table[s, a]:
                every = bool((table[s] == model.mask[s]).all())
                forced, clamped = forced + every, clamped + (not every)
    return f"{forced} / {clamped}"


def main(argv: list[str] | None = None) -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--lam", type=float, default=0.5)
    parser.add_argument("--kappa", type=float, default=0.6)
    parser.add_argument("--gamma", type=float, default=0.99)
    parser.add_argument("--causes", action="store_true", help="forced / clamped counts instead")
    args = parser.parse_args(argv)
    print("| map | " + " | ".join(RULES) + " |")
    print("|---|" + "---|" * len(RULES))
    for gmap in maps():
        model = build_option_model(gmap)
        bounds = UserRewardBounds(args.lam, args.kappa, weighted_horizon(model, args.gamma))
        q_task = task_q_values(model, args.gamma)
        starts = list(model.starts)
        cells = []
        for rule in RULES.values():
            table = disliked_table(gmap, model, rule)
            if args.causes:
                cells.append(causes(model, table, args.gamma, bounds))
                continue
            states, actions = [], []
            for start in starts:
                route = greedy_rollout(model, q_task, start, args.gamma)
                states += route.states[: len(route.actions)]
                actions += route.actions
            alone = disliked_fraction(table, states, actions)
            ceiling = disliked_ceiling(model, table, args.gamma, bounds, starts=starts)
            cells.append(f"{alone:.2f} -> {ceiling:.2f}")
        print(f"| {gmap.name} | " + " | ".join(cells) + " |")


if __name__ == "__main__":
    main()
