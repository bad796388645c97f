"""Where the runs execute: in this process, a local process pool, or Ray tasks.

Results come back in job order whatever the backend and the number of workers, so the
numbers do not depend on them.
"""

from __future__ import annotations

import os
from collections.abc import Callable, Sequence
from concurrent.futures import ProcessPoolExecutor
from typing import Any, TypeVar

from ugrl.evaluation.schema import Backend

T = TypeVar("T")
RAY_EXTRA = "pip install -c constraints.txt -e '.[ray]'"


class MissingExtraError(ImportError):
    """An optional integration was asked for but its extra is not installed."""


def _import_ray() -> Any:
    try:
        import ray
    except ImportError:
        raise MissingExtraError(
            f"backend 'ray' needs the optional extra 'ray', not installed: {RAY_EXTRA}"
        ) from None
    return ray


def _call(job: tuple[Callable[..., Any], tuple[Any, ...]]) -> Any:
    return job[0](*job[1])


def run_parallel(
    fn: Callable[..., T],
    jobs: Sequence[tuple[Any, ...]],
    backend: Backend = "local",
    workers: int = 1,
    ray_address: str | None = None,
) -> list[T]:
    """``[fn(*job) for job in jobs]`` on the backend, results in job order (independent of
    the backend and of the number of workers): ``local`` is a process pool of ``workers``
    (in this process for one worker or one job); ``ray`` runs Ray tasks on a Ray started
    here (``workers`` CPUs, shut down again) or joined at ``ray_address``. ``fn`` must be
    importable (a module-level function) for both."""
    if backend == "ray":
        ray = _import_ray()
        started = not ray.is_initialized()
        if started:
            options: dict[str, Any] = {"include_dashboard": False}
            if not ray_address and not os.environ.get("RAY_ADDRESS"):
                options["num_cpus"] = workers  # only a Ray started here takes a CPU count
            ray.init(address=ray_address or None, **options)
        try:
            task = ray.remote(num_cpus=1)(fn)
            return list(ray.get([task.remote(*job) for job in jobs]))
        finally:
            if started:
                ray.shutdown()
    if workers <= 1 or len(jobs) <= 1:
        return [fn(*job) for job in jobs]
    with ProcessPoolExecutor(max_workers=workers) as pool:
        chunk = max(1, len(jobs) // (4 * workers))
        return list(pool.map(_call, [(fn, tuple(job)) for job in jobs], chunksize=chunk))
