"""Dense against sparse option graphs at 16 to 256 via points (``docs/results/sparse_graph.md``).

python scripts/bench_sparse_graph.py --out results/bench/sparse_graph.json

One thread; lattice maps (``ugrl.deep.scale.lattice_map``, via points 10 cells apart); the
shipped generalisation agent (``ugrl.deep.scale.scale_config``). Per size and graph: the
observation's bytes, the replay buffer's observation bytes at the shipped 5000 transitions,
the median greedy decision (ms; also with 3 rounds of message passing), and CPU samples/s
while learning, without and with 50 user commands in the reward data.
"""

from __future__ import annotations

import argparse
import time
from pathlib import Path
from typing import Any

from envs.deep_nav import OptionGraph, default_max_edges, observation_bytes
from envs.smdp import build_option_model
from ugrl.deep.run_config import with_overrides
from ugrl.deep.scale import (
    decision_ms,
    lattice_map,
    learning_samples_per_s,
    replay_observation_bytes,
    scale_config,
)
from ugrl.experiments.common import write_json


def row(n_via: int, option_graph: OptionGraph, samples: int) -> dict[str, Any]:
    gmap = lattice_map(n_via)
    config = with_overrides(scale_config(n_via, option_graph), {"agent": {"buffer_size": 2000}})
    model = build_option_model(gmap)
    passing = with_overrides(config, {"agent": {"graph_rounds": 3}})
    out: dict[str, Any] = {
        "via_points": n_via,
        "graph": "sparse" if option_graph == "sparse" else "dense",
        "options": int(model.mask.sum()),
        "max_edges": default_max_edges(n_via) if option_graph == "sparse" else None,
        "obs_bytes": observation_bytes(n_via, option_graph=option_graph)["total"],
        "replay_obs_bytes_5000": replay_observation_bytes(n_via, option_graph, 5000),
        "decision_ms": round(decision_ms(config, gmap), 3),
        "decision_ms_3_rounds": round(decision_ms(passing, gmap), 3),
    }
    out["samples_per_s_cpu"] = round(learning_samples_per_s(config, gmap, samples), 1)
    with_commands = learning_samples_per_s(config, gmap, samples, commands=50)
    out["samples_per_s_cpu_50_commands"] = round(with_commands, 1)
    print(out, flush=True)
    return out


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--sizes", type=int, nargs="+", default=[16, 64, 128, 256])
    parser.add_argument("--samples", type=int, default=2000)
    parser.add_argument("--out", type=Path, default=Path("results/bench/sparse_graph.json"))
    args = parser.parse_args()
    started = time.time()
    rows = [row(n, graph, args.samples) for n in args.sizes for graph in (True, "sparse")]
    write_json(args.out, {"samples": args.samples, "rows": rows, "wall_s": time.time() - started})


if __name__ == "__main__":
    main()
