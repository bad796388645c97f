"""The learning-curve figures of the evaluation report."""

from __future__ import annotations

import math
from pathlib import Path
from typing import Any

import numpy as np

from ugrl.evaluation.schema import EvalConfig
from ugrl.experiments.common import save_figure


def _band(curves: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    from scipy import stats

    mean = curves.mean(axis=0)
    n = curves.shape[0]
    if n < 2:
        return mean, np.zeros_like(mean)
    return mean, stats.t.ppf(0.975, n - 1) * curves.std(axis=0, ddof=1) / math.sqrt(n)


def plot_curves(
    summary: dict[tuple[str, str, str], dict[str, Any]],
    map_label: str,
    user: str,
    config: EvalConfig,
    path: Path,
) -> None:
    """The value-kept and criterion curves of every grid method under ``user`` on a map,
    with 95% bands over seeds, as one PNG at ``path``."""
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    figure, axes = plt.subplots(1, 2, figsize=(12, 4.2))
    for method in config.grid_methods:  # per-episode curves: the grid's methods
        runs = summary[(map_label, method, user)]["runs"]
        for ax, key in zip(axes, ("curve_value", "curve_criterion"), strict=True):
            mean, half = _band(np.array([r[key] for r in runs], dtype=float))
            episodes = np.arange(1, mean.size + 1)  # deep runs: fewer autonomous episodes
            (line,) = ax.plot(episodes, mean, label=method, linewidth=1.4)
            ax.fill_between(
                episodes,
                np.clip(mean - half, 0, 1),
                np.clip(mean + half, 0, 1),
                color=line.get_color(),
                alpha=0.18,
            )
    guarantee = summary[(map_label, config.methods[0], user)]["runs"][0]["guarantee"]
    axes[0].axhline(guarantee, color="k", linestyle=":", linewidth=1, label="guarantee (ours)")
    for ax, title in zip(axes, ("task value kept, greedy route", "criterion met"), strict=True):
        if config.command_episodes:
            ax.axvline(config.command_episodes, color="0.5", linestyle="--", linewidth=1)
        ax.set_xlabel("episode")
        ax.set_title(f"{title} (user: {user}, map {map_label})", fontsize=9)
        ax.set_ylim(-0.05, 1.05)
    axes[0].legend(fontsize=7, loc="lower right")
    save_figure(figure, path)
    plt.close(figure)
