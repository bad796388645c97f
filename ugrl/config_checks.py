"""The checks of a run config that its schema cannot make, in one step after reading it.

:func:`ugrl.config.read_config` validates the schema only, so reading a config builds no
option model and imports no torch. :func:`check_config` then checks what needs more: the
deep agent's ``agent`` and ``env`` sections against the deep run's schema
(:mod:`ugrl.deep.run_config`, which imports torch: imported only to check a deep learner), and
the map's via points against its option model
(:func:`ugrl.experiments.common.via_point_problems`). Both live above the schema, so the
schema imports neither. :func:`load_config` is read and check together: what every command
reads.
"""

from __future__ import annotations

from pathlib import Path
from typing import Any

from pydantic import BaseModel, ValidationError

from ugrl.config import ConfigError, DeepLearnerConfig, RunConfig, read_config, with_learner
from ugrl.experiments.common import via_point_problems

DEEP_ENV_KEYS = (
    "max_via", "grid_size", "option_graph", "max_edges", "zone_channel", "world_channels"
)  # fmt: skip
"""``learner.deep.env`` keys: the rest of the deep observation comes from the run's env."""


def load_config(
    path: str | Path, learner: str | None = None, *, check_via_points: bool = True
) -> RunConfig:
    """Read a run config and check it (:func:`check_config`); ``learner`` (``"tabular"`` or
    ``"deep"``, the CLI's ``--learner``) overrides ``learner.kind``.

    With ``check_via_points`` a config whose experiments cannot run on its map's option model
    is refused here, naming the via points, not at run time. ``ugrl guarantee`` reads without
    it: it lists such via points instead.
    """
    config = check_config(read_config(path), path, via_points=check_via_points)
    if learner is None:
        return config
    return check_config(with_learner(config, learner), path, via_points=False)


def check_config(config: RunConfig, source: str | Path, *, via_points: bool = True) -> RunConfig:
    """``config`` if it passes the checks its schema cannot make, else a :class:`ConfigError`
    naming ``source`` and the problem: the deep sections of a deep learner and, with
    ``via_points``, the experiments' via points on the map's option model."""
    if config.learner.kind == "deep":
        try:
            check_deep_sections(config.learner.deep)
        except ValueError as err:
            raise ConfigError(f"{source}: invalid config: {err}") from None
    if via_points:
        _check_via_points(config, source)
    return config


def check_deep_sections(deep: DeepLearnerConfig) -> None:
    """Check ``agent`` and ``env`` against the deep run's schema; a :class:`ValueError`
    names the key. Imports the deep schema (and so torch) only here, for a deep learner."""
    from ugrl.deep.run_config import AgentConfig, DeepEnvConfig

    if "gamma" in deep.agent:
        raise ValueError("learner.deep.agent.gamma: set learner.gamma instead")
    _validate(AgentConfig, deep.agent, "learner.deep.agent")
    extra = set(deep.env) - set(DEEP_ENV_KEYS)
    if extra:
        raise ValueError(
            f"learner.deep.env: unknown keys {sorted(extra)}; known: {', '.join(DEEP_ENV_KEYS)} "
            "(the rest comes from the run's env section)"
        )
    _validate(DeepEnvConfig, deep.env, "learner.deep.env")


def _validate(schema: type[BaseModel], data: dict[str, Any], key: str) -> None:
    try:
        schema.model_validate(data)
    except ValidationError as err:
        problems = "; ".join(
            ".".join([key, *(str(p) for p in e["loc"])]) + f": {e['msg']}" for e in err.errors()
        )
        raise ValueError(problems) from None


def _check_via_points(config: RunConfig, source: str | Path) -> None:
    try:
        problems = via_point_problems(config)
    except (KeyError, ValueError) as err:  # the map cannot be read or built
        message = err.args[0] if isinstance(err, KeyError) and err.args else err
        raise ConfigError(f"{source}: map: {message}") from None
    if problems:
        raise ConfigError(
            f"{source}: the map cannot run this config's experiments:\n  " + "\n  ".join(problems)
        )
