"""The statistics of run records: means with 95% confidence intervals over seeds, grouped
by (map, method, user)."""

from __future__ import annotations

import math
from collections.abc import Sequence
from typing import Any, get_args

import numpy as np

from ugrl.evaluation.schema import RUN_KEYS, RUN_METRICS, Family


def mean_ci(values: Sequence[float]) -> tuple[float, float]:
    """Mean and 95% confidence half-width (Student t); half-width nan for one value."""
    from scipy import stats

    data = np.asarray([v for v in values if v is not None and not math.isnan(v)], dtype=float)
    if data.size == 0:
        return float("nan"), float("nan")
    if data.size == 1:
        return float(data[0]), float("nan")
    half = stats.t.ppf(0.975, data.size - 1) * data.std(ddof=1) / math.sqrt(data.size)
    return float(data.mean()), float(half)


def check_run_record(record: dict[str, Any]) -> None:
    """Raise ``ValueError`` naming what a run record lacks (``RUN_KEYS``, ``RUN_METRICS``)."""
    missing = [key for key in (*RUN_KEYS, *RUN_METRICS) if key not in record]
    if missing:
        name = "/".join(str(record.get(k, "?")) for k in ("map", "method", "user", "seed"))
        raise ValueError(f"run record {name} lacks {', '.join(missing)}")
    if record["family"] not in get_args(Family):
        raise ValueError(f"run record family must be tabular or deep, got {record['family']!r}")


def method_rows(results: Sequence[dict[str, Any]], map_label: str) -> list[tuple[str, str]]:
    """``(family, method)`` of a map's runs in order of first appearance: the config's
    tabular methods, then any deep methods whose records were added to the results."""
    rows: dict[tuple[str, str], None] = {}
    for r in results:
        if r["map"] == map_label:
            rows.setdefault((r.get("family", "tabular"), r["method"]), None)
    return list(rows)


def summarise(results: list[dict[str, Any]]) -> dict[tuple[str, str, str], dict[str, Any]]:
    groups: dict[tuple[str, str, str], list[dict[str, Any]]] = {}
    for r in results:
        groups.setdefault((r["map"], r["method"], r["user"]), []).append(r)
    return {
        key: {
            "n": len(runs),
            "success": mean_ci([float(r["success"]) for r in runs]),
            "value": mean_ci([r["value"] for r in runs]),
            "value_min": mean_ci([r["value_min"] for r in runs]),
            "loops": float(np.mean([r["loops"] for r in runs])),
            "episodes_to_criterion": [r["episodes_to_criterion"] for r in runs],
            "samples_to_criterion": [r["samples_to_criterion"] for r in runs],
            "adherence": [r["adherence"] for r in runs],
            "commands": [r["commands"] for r in runs],
            "duration": [r["duration"] for r in runs],
            "runs": runs,
        }
        for key, runs in groups.items()
    }
