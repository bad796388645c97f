"""Peak RSS of the option-model build on a 1000x1000 floor with 256 via points.

Usage: ``python scripts/bench_option_model_memory.py [--keep]``. The floor is
``generate_building("corridor_rooms", 1000, 1000, 0, n_via=256)`` (whose check builds the
model once, each harmonic potential dropped after its target); then the model is planned
again (``cached=False``), with ``--keep`` as before that change: every target's potential and
ascent successors kept to the end of the build (16 bytes a cell each). Prints the process
seconds of the second build and the process's peak RSS (``ru_maxrss``) after each step.
"""

from __future__ import annotations

import argparse
import resource
import time

from envs.buildings import generate_building
from envs.harmonic import HarmonicPlanner
from envs.smdp import build_option_model


def peak_mb() -> int:
    return resource.getrusage(resource.RUSAGE_SELF).ru_maxrss // 1024  # Linux: kilobytes


def main(argv: list[str] | None = None) -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--keep", action="store_true", help="keep every target's potential")
    args = parser.parse_args(argv)
    floor = generate_building("corridor_rooms", 1000, 1000, 0, n_via=256)
    print(f"generated {floor.name}: peak RSS {peak_mb()} MB", flush=True)
    if args.keep:
        HarmonicPlanner.forget = lambda self, target: None  # type: ignore[method-assign]
    started = time.process_time()
    build_option_model(floor, cached=False)
    seconds = time.process_time() - started
    print(f"build ({'kept' if args.keep else 'dropped'}): {seconds:.1f} s, peak RSS {peak_mb()} MB")


if __name__ == "__main__":
    main()
