"""``ugrl tune-peers``: every method tuned by one protocol, then evaluated with the harness.

The protocol (``docs/evaluation.md``, "Tuning every method"), the same for every method, ours
included:

1. Each method's own hyperparameters (:data:`SPACES`; the shared learner settings ``alpha``,
   ``epsilon`` and ``gamma`` stay the config's) are searched by Optuna's TPE sampler, seeded,
   with ``--trials`` trials per method; the first trial of every study is the method's
   configured default, so tuning never reports a point worse than the default on its own
   objective. A method without hyperparameters of its own runs one trial.
2. A trial runs the method on ``tuning.maps`` x ``tuning.users`` x ``tuning.seeds`` seeds
   (from ``tuning.seed_offset``) with the evaluation harness
   (:func:`ugrl.evaluation.runs.run_grid`) and scores it with the objective fixed before any run:
   ``J = mean over users of value kept - loop_penalty * mean over users of the looping
   seeds' share + adherence_weight * adherence under the helpful user`` (each a mean over
   the tuning maps and seeds).
3. The tuning maps and seeds must be disjoint from the evaluation ones (``maps``, ``seeds``
   from ``seed_offset``): a config where they overlap is refused, naming them.
4. Every method is then run on the evaluation grid twice, with its defaults and with its
   tuned parameters (once where its best trial is its default: the runs are seeded, so its
   tuned rows are its default rows); ``report.md`` has both rows (``<method>@tuned``), the
   tuned parameters, and for TAMER and dynamic advice the trade-off over their tuned
   parameter (loops and adherence over the tuned parameter, swept with the others at their
   tuned values, beside every trial: ``tradeoff.png``); ``metrics.json`` the same numbers,
   ``results.json`` every run's record.

Studies are stored (``--storage``, default ``sqlite:///DIR/studies.db``), one per method, so
a rerun loads them, runs only the missing trials and yields the same best parameters.
"""

from __future__ import annotations

import argparse
import math
import sys
import time
from collections.abc import Sequence
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import numpy as np
from pydantic import Field, ValidationError, model_validator

from ugrl.config import ConfigError, Section, load_yaml_model
from ugrl.deep.tune import _optuna, load_study
from ugrl.evaluation.report import write_report
from ugrl.evaluation.runs import run_grid
from ugrl.evaluation.schema import EvalConfig, MapSpec, UserName, method_title
from ugrl.evaluation.statistics import mean_ci
from ugrl.experiments.common import save_figure, write_json, write_text

TUNED = "@tuned"
"""Suffix of a tuned method's rows in the report."""


@dataclass(frozen=True)
class Param:
    """One searched hyperparameter: a key of ``peers`` or ``user_reward`` (``lam_share``:
    ``lam / kappa``, the share of task value the guarantee ``1 - lam/kappa`` gives up)."""

    key: str
    low: float = 0.0
    high: float = 1.0
    log: bool = False
    choices: tuple[str, ...] = ()
    section: str = "peers"


_OURS = (
    Param("kappa", 0.3, 1.0, section="user_reward"),
    Param("lam_share", 0.05, 0.95, section="user_reward"),
)
_TAMER = (
    Param("tamer_decay", 0.98, 0.9999),
    Param("tamer_weight", 0.01, 10.0, log=True),
    Param("tamer_credit_window", 0.5, 3.0),
)
_DEEP_IMITATION = (
    Param("deep_imitation_temperature", 1e-4, 1.0, log=True),
    Param("deep_imitation_learning_rate", 1e-3, 1e-1, log=True),
)
SPACES: dict[str, tuple[Param, ...]] = {
    "ours": (*_OURS, Param("horizon", choices=("learned", "states"), section="user_reward")),
    "ours_exact_h": _OURS,
    "q_learning": (),
    "unbounded": (Param("unbounded_beta", 0.01, 10.0, log=True),),
    "advise": (Param("advise_consistency", 0.55, 0.99),),
    "lookahead": (Param("lookahead_scale", 1e-3, 10.0, log=True),),
    "dynamic": (
        Param("dynamic_scale", 1e-3, 10.0, log=True),
        Param("dynamic_alpha_phi", 0.05, 1.0),
    ),
    "tamer": _TAMER,
    "tamer_control": _TAMER,
    "tamer_shaping": _TAMER,
    "hg_dagger": (),
    "iwr": (Param("iwr_share", 0.05, 1.0),),
    "coach": (Param("coach_alpha_theta", 0.01, 2.0, log=True),),
    "pies": (
        Param("pies_scale", 1e-3, 10.0, log=True),
        Param("pies_xi", 0.0, 2.0),
        Param("pies_anneal", 100.0, 10000.0, log=True),
    ),
    "deep_ours": _OURS,
    "deep_unbounded": (Param("unbounded_beta", 0.01, 10.0, log=True),),
    "deep_tamer": (*_TAMER, Param("deep_tamer_learning_rate", 1e-4, 1e-2, log=True)),
    "deep_advise": (
        Param("advise_consistency", 0.55, 0.99),
        Param("deep_advise_temperature", 1e-4, 1.0, log=True),
    ),
    "deep_coach": (
        Param("deep_coach_temperature", 1e-4, 1.0, log=True),
        Param("deep_coach_learning_rate", 1e-2, 1.0, log=True),
        Param("deep_coach_entropy", 0.0, 0.1),
    ),
    "deep_hg_dagger": _DEEP_IMITATION,
    "deep_iwr": (Param("iwr_share", 0.05, 1.0), *_DEEP_IMITATION),
}
"""Each method's own hyperparameters and their ranges (``docs/evaluation.md``)."""
USER_REWARD_KEYS = frozenset(
    p.key for space in SPACES.values() for p in space if p.section == "user_reward"
)
"""Searched keys of ``user_reward`` (the rest are ``peers`` keys)."""
OURS = ("ours", "ours_exact_h", "deep_ours")
"""The methods whose bounds have a horizon ``H`` (the report's H column)."""
UNGUIDED = ("q_learning",)
"""The baseline that hears no user: not a peer."""
TRADEOFFS: dict[str, str] = {"tamer": "tamer_decay", "dynamic": "dynamic_scale"}
"""Methods whose trade-off (loops vs adherence over one tuned parameter) the report plots."""


DEFAULT_TUNING_USERS: tuple[UserName, ...] = ("helpful", "adversarial", "conflicting", "loop")


class TuningSection(Section):
    """Where and how every method is tuned (disjoint from the evaluation grid)."""

    maps: list[MapSpec] = Field(min_length=1, description="tuning maps (not the evaluation's)")
    seeds: int = Field(2, ge=1, description="seeds per trial, from seed_offset")
    seed_offset: int = Field(1000, ge=0)
    episodes: int = Field(100, ge=1, description="episodes per tuning run")
    command_episodes: int = Field(40, ge=0)
    users: list[UserName] = Field(
        default_factory=lambda: list(DEFAULT_TUNING_USERS),
        min_length=1,
        description="the users the objective averages over",
    )
    loop_penalty: float = Field(1.0, ge=0, description="objective: per unit share of loops")
    adherence_weight: float = Field(1.0, ge=0, description="objective: helpful adherence")
    study_prefix: str = Field("tune-peers", description="studies are PREFIX-METHOD")
    sampler_seed: int = Field(0, ge=0)
    tradeoff_points: int = Field(
        5, ge=0, description="points of the TAMER and dynamic advice sweeps (0: trials only)"
    )

    @model_validator(mode="after")
    def _check(self) -> TuningSection:
        if self.command_episodes > self.episodes:
            raise ValueError("tuning.command_episodes must be <= tuning.episodes")
        return self


class TunePeersConfig(EvalConfig):
    """``configs/tune_peers.yaml``: the evaluation grid of :class:`EvalConfig` and ``tuning``."""

    tuning: TuningSection

    @model_validator(mode="after")
    def _disjoint(self) -> TunePeersConfig:
        if self.planned_methods:
            raise ValueError("tune-peers tunes the one-step methods: planned_methods must be []")
        unknown = [m for m in self.methods if m not in SPACES]
        if unknown:
            raise ValueError(f"no search space for {', '.join(unknown)}")
        problems = []
        shared = [
            f"{t.label} (as {e.label})"
            for t in self.tuning.maps
            for e in self.maps
            if t.label == e.label or t.map == e.map
        ]
        if shared:
            problems.append(f"tuning.maps and maps share {', '.join(shared)}")
        tuning = set(_seed_range(self.tuning.seed_offset, self.tuning.seeds))
        both = sorted(tuning & set(_seed_range(self.seed_offset, self.seeds)))
        if both:
            problems.append(
                f"tuning seeds {_span(self.tuning.seed_offset, self.tuning.seeds)} and "
                f"evaluation seeds {_span(self.seed_offset, self.seeds)} share "
                f"{', '.join(map(str, both))}"
            )
        if problems:
            raise ValueError("tuning must be disjoint from evaluation: " + "; ".join(problems))
        return self

    def evaluation(self) -> EvalConfig:
        """The evaluation grid alone (the config less ``tuning``)."""
        return EvalConfig.model_validate(self.model_dump(exclude={"tuning"}))

    def tuning_grid(self, method: str, params: dict[str, Any]) -> EvalConfig:
        """The grid of one trial: ``method`` with ``params`` on the tuning maps and seeds."""
        t = self.tuning
        return with_params(
            self.evaluation().model_copy(
                update={
                    "maps": t.maps,
                    "seeds": t.seeds,
                    "seed_offset": t.seed_offset,
                    "episodes": t.episodes,
                    "command_episodes": t.command_episodes,
                    "users": list(t.users),
                    "custom_users": {},
                    "methods": [method],
                }
            ),
            params,
        )


def _seed_range(offset: int, count: int) -> range:
    return range(offset, offset + count)


def _span(offset: int, count: int) -> str:
    return f"{offset}..{offset + count - 1}"


def with_params(config: EvalConfig, params: dict[str, Any]) -> EvalConfig:
    """``config`` with a trial's ``peers`` and ``user_reward`` keys set, validated again."""
    data = config.model_dump()
    for key, value in params.items():
        if key == "lam_share":
            continue
        section = "user_reward" if key in USER_REWARD_KEYS else "peers"
        data[section][key] = value
    if "lam_share" in params:
        data["user_reward"]["lam"] = params["lam_share"] * data["user_reward"]["kappa"]
    return EvalConfig.model_validate(data)


def defaults(config: EvalConfig, method: str) -> dict[str, Any]:
    """The configured value of each of ``method``'s searched parameters (its first trial)."""
    values: dict[str, Any] = {}
    for p in SPACES[method]:
        if p.key == "lam_share":
            values[p.key] = config.user_reward.lam / config.user_reward.kappa
        elif p.section == "user_reward":
            current = getattr(config.user_reward, p.key)
            if not p.choices or current in p.choices:
                values[p.key] = current
        else:
            values[p.key] = getattr(config.peers, p.key)
    return values


def sample(trial: Any, method: str) -> dict[str, Any]:
    """One point of ``method``'s search space."""
    return {
        p.key: trial.suggest_categorical(p.key, list(p.choices))
        if p.choices
        else trial.suggest_float(p.key, p.low, p.high, log=p.log)
        for p in SPACES[method]
    }


def score(runs: Sequence[dict[str, Any]], tuning: TuningSection) -> dict[str, Any]:
    """The objective of one trial's runs and its terms per user (module docstring)."""
    users = list(dict.fromkeys(r["user"] for r in runs))
    value = {u: float(np.mean([r["value"] for r in runs if r["user"] == u])) for u in users}
    loops = {u: float(np.mean([r["loops"] for r in runs if r["user"] == u])) for u in users}
    helpful = [
        r["adherence"] for r in runs if r["user"] == "helpful" and r["adherence"] is not None
    ]
    adherence = float(np.mean(helpful)) if helpful else 0.0
    objective = (
        float(np.mean(list(value.values())))
        - tuning.loop_penalty * float(np.mean(list(loops.values())))
        + tuning.adherence_weight * adherence
    )
    return {"objective": objective, "value": value, "loops": loops, "adherence": adherence}


def objective_text(tuning: TuningSection) -> str:
    """The objective as the report and the docs state it."""
    return (
        "J = mean over users of value kept - "
        f"{tuning.loop_penalty:g} x mean over users of the share of looping seeds + "
        f"{tuning.adherence_weight:g} x adherence under the helpful user "
        f"(users {', '.join(tuning.users)}; means over the tuning maps and seeds)"
    )


def tune_method(config: TunePeersConfig, method: str, trials: int, storage: str) -> Any:
    """Run ``method``'s study to ``trials`` finished trials (one without parameters of its
    own), those already in ``storage`` counting; returns the study."""
    optuna = _optuna()
    optuna.logging.set_verbosity(optuna.logging.WARNING)
    t = config.tuning
    study = load_study(storage, f"{t.study_prefix}-{method}", t.sampler_seed)
    wanted = trials if SPACES[method] else 1
    if not study.trials:
        study.enqueue_trial(defaults(config, method), skip_if_exists=True)

    def objective(trial: Any) -> float:
        runs = run_grid(config.tuning_grid(method, sample(trial, method)))
        result = score(runs, t)
        for key in ("value", "loops", "adherence"):
            trial.set_user_attr(key, result[key])
        return float(result["objective"])

    # one process runs a method's study: a running trial is a killed one (failed and
    # enqueued again by load_study, or by the next trial once its heartbeat is stale)
    missing = wanted - sum(tr.state == optuna.trial.TrialState.COMPLETE for tr in study.trials)
    if missing > 0:
        study.optimize(objective, n_trials=missing)
    return study


def default_objective(study: Any, params: dict[str, Any]) -> float | None:
    """``J`` of the study's default trial: the first complete one with the default
    ``params`` (the first trial, or its rerun when that one was killed)."""
    states = _optuna().trial.TrialState
    return next(
        (t.value for t in study.trials if t.state == states.COMPLETE and t.params == params),
        None,
    )


def best_params(study: Any) -> dict[str, Any]:
    """The best trial's parameters (``{}`` for a method without any)."""
    return dict(study.best_trial.params)


def _row(runs: Sequence[dict[str, Any]]) -> dict[str, dict[str, float | None]]:
    """Per user: value kept, share of looping seeds and commands received (each a mean with
    its 95% Student-t half-width ``<key>_ci`` over the runs: maps x seeds), adherence and
    the final ``H``."""
    out: dict[str, dict[str, float | None]] = {}
    for user in dict.fromkeys(r["user"] for r in runs):
        mine = [r for r in runs if r["user"] == user]
        adherence = [r["adherence"] for r in mine if r["adherence"] is not None]
        row: dict[str, float | None] = {
            "adherence": float(np.mean(adherence)) if adherence else None,
            "horizon": float(np.mean([r["horizon"] for r in mine])),
        }
        for key in ("value", "loops", "commands"):
            row[key], row[f"{key}_ci"] = mean_ci([float(r[key]) for r in mine])
        out[user] = row
    return out


def sweep(config: TunePeersConfig, method: str, best: dict[str, Any]) -> list[dict[str, float]]:
    """The trade-off of ``method`` over its :data:`TRADEOFFS` parameter: that parameter at
    ``tuning.tradeoff_points`` values over its range (evenly, or evenly in log where the
    range is searched in log), the others at their tuned values, each point scored on the
    tuning grid (share of looping seeds over users, helpful adherence, ``J``)."""
    key = TRADEOFFS[method]
    param = next(p for p in SPACES[method] if p.key == key)
    spread = np.geomspace if param.log else np.linspace
    points = []
    for value in spread(param.low, param.high, config.tuning.tradeoff_points).tolist():
        runs = run_grid(config.tuning_grid(method, {**best, key: value}))
        result = score(runs, config.tuning)
        points.append(
            {
                key: value,
                "loops": float(np.mean(list(result["loops"].values()))),
                "adherence": float(result["adherence"]),
                "objective": float(result["objective"]),
            }
        )
    return points


def plot_tradeoffs(
    studies: dict[str, Any], sweeps: dict[str, list[dict[str, float]]], path: Path
) -> bool:
    """One panel per method of :data:`TRADEOFFS` that was tuned: its sweep as lines (loops,
    helpful adherence) and every trial of its study as faint points (their other parameters
    vary too); False when no such method was tuned."""
    shown = [m for m in TRADEOFFS if m in studies]
    if not shown:
        return False
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    figure, axes = plt.subplots(1, len(shown), figsize=(5.5 * len(shown), 4), squeeze=False)
    for ax, method in zip(axes[0], shown, strict=True):
        key = TRADEOFFS[method]
        trials = [t for t in studies[method].trials if t.value is not None and key in t.params]
        x = [t.params[key] for t in trials]
        loops = [float(np.mean(list(t.user_attrs["loops"].values()))) for t in trials]
        adherence = [t.user_attrs["adherence"] for t in trials]
        ax.scatter(x, loops, color="tab:red", alpha=0.3, label="loops, trials")
        ax.scatter(x, adherence, color="tab:blue", alpha=0.3, marker="s", label="adherence, trials")
        line = sweeps.get(method, [])
        if line:
            sx = [p[key] for p in line]
            ax.plot(sx, [p["loops"] for p in line], "o-", color="tab:red", label="loops, sweep")
            ax.plot(
                sx, [p["adherence"] for p in line], "s-", color="tab:blue", label="adherence, sweep"
            )
        if next(p for p in SPACES[method] if p.key == key).log:
            ax.set_xscale("log")
        ax.set_xlabel(key)
        ax.set_ylim(-0.05, 1.05)
        ax.set_ylabel("loops: share of seeds (mean over users); helpful adherence", fontsize=8)
        ax.set_title(f"{method}: sweep (other parameters tuned) and trials", fontsize=9)
        ax.legend(fontsize=7)
    save_figure(figure, path)
    plt.close(figure)
    return True


def _cell(value: float | None, digits: int = 3) -> str:
    return "-" if value is None or math.isnan(value) else f"{value:.{digits}f}"


def _ci(row: dict[str, float | None], key: str, digits: int) -> str:
    """``mean ± half-width`` of ``row[key]`` (the mean alone where the half-width is nan)."""
    half = row[f"{key}_ci"]
    mean = _cell(row[key], digits)
    return mean if half is None or math.isnan(half) else f"{mean} ± {half:.{digits}f}"


def with_overrides(config: TunePeersConfig, **overrides: Any) -> TunePeersConfig:
    """``config`` with evaluation keys and ``tuning_<key>`` keys replaced (``None``: kept),
    validated again (a reduced run is checked as its YAML would be)."""
    data = config.model_dump()
    for key, value in overrides.items():
        if value is None:
            continue
        if key.startswith("tuning_"):
            data["tuning"][key.removeprefix("tuning_")] = value
        else:
            data[key] = value
    try:
        return TunePeersConfig.model_validate(data)
    except ValidationError as err:
        problems = "; ".join(f"{'.'.join(map(str, e['loc']))}: {e['msg']}" for e in err.errors())
        raise ConfigError(f"invalid override: {problems}") from None


def tune_peers(config: TunePeersConfig, trials: int, out: Path, storage: str | None = None) -> Path:
    """Tune every method of the config, evaluate default and tuned, write the report."""
    if trials < 1:
        raise ConfigError(f"--trials must be >= 1, got {trials}")
    out = Path(out)
    storage = storage or f"sqlite:///{out / 'studies.db'}"
    started = time.perf_counter()
    studies: dict[str, Any] = {m: tune_method(config, m, trials, storage) for m in config.methods}
    sweeps = {
        m: sweep(config, m, best_params(studies[m]))
        for m in TRADEOFFS
        if m in studies and config.tuning.tradeoff_points
    }
    tuned_at = time.perf_counter()
    evaluation = config.evaluation()
    default_runs = run_grid(evaluation)
    tuned_runs: list[dict[str, Any]] = []
    for method, study in studies.items():
        tuned = best_params(study)
        # the runs are seeded: a method whose best trial is its default has its default runs
        records = (
            [r for r in default_runs if r["method"] == method]
            if tuned == defaults(evaluation, method)
            else run_grid(with_params(evaluation, tuned).model_copy(update={"methods": [method]}))
        )
        tuned_runs += [
            r | {"method": method + TUNED, "title": method_title(method) + ", tuned"}
            for r in records
        ]
    wall = time.perf_counter() - started
    command = "ugrl " + " ".join(sys.argv[1:])
    grid_report = write_report(evaluation, default_runs + tuned_runs, out, wall, command)
    has_plot = plot_tradeoffs(studies, sweeps, out / "tradeoff.png")
    optuna_states = _optuna().trial.TrialState
    metrics: dict[str, Any] = {
        "command": command,
        "objective": objective_text(config.tuning),
        "trials": trials,
        "storage": storage,
        "tuning": {
            "maps": [m.label for m in config.tuning.maps],
            "seeds": _span(config.tuning.seed_offset, config.tuning.seeds),
            "episodes": config.tuning.episodes,
        },
        "evaluation": {
            "maps": [m.label for m in evaluation.maps],
            "seeds": _span(evaluation.seed_offset, evaluation.seeds),
            "episodes": evaluation.episodes,
        },
        "wall_s": {"tuning": tuned_at - started, "total": wall},
        "tradeoff": sweeps,
        "methods": {
            m: {
                "study": s.study_name,
                "trials": sum(t.state == optuna_states.COMPLETE for t in s.trials),
                "default": defaults(config, m),
                "default_objective": default_objective(s, defaults(config, m)),
                "tuned": best_params(s),
                "tuned_objective": s.best_value,
                "default_rows": _row([r for r in default_runs if r["method"] == m]),
                "tuned_rows": _row([r for r in tuned_runs if r["method"] == m + TUNED]),
            }
            for m, s in studies.items()
        },
    }
    write_json(out / "metrics.json", metrics)
    write_json(out / "results.json", {"wall_s": wall, "runs": default_runs + tuned_runs})
    lines = [
        "# Every method tuned by one protocol",
        "",
        f"Command: `{command}`  ",
        f"Objective (fixed before tuning): {objective_text(config.tuning)}.  ",
        f"Tuning: {trials} trials per method (one for a method without hyperparameters of its "
        f"own; the first trial is the default), maps {', '.join(metrics['tuning']['maps'])}, "
        f"seeds {metrics['tuning']['seeds']}, {config.tuning.episodes} episodes "
        f"({config.tuning.command_episodes} commanded). Evaluation: maps "
        f"{', '.join(metrics['evaluation']['maps'])}, seeds {metrics['evaluation']['seeds']}, "
        f"{evaluation.episodes} episodes. Studies in `{storage}`. Wall time: tuning "
        f"{tuned_at - started:.0f} s, in all {wall:.0f} s.",
        "",
        "## Tuned parameters (objective J on the tuning grid)",
        "",
        "| method | trials | J default | J tuned | tuned parameters |",
        "|---|---|---|---|---|",
    ]
    for m, entry in metrics["methods"].items():
        params = ", ".join(f"{k}={_fmt_param(v)}" for k, v in entry["tuned"].items()) or "(none)"
        lines.append(
            f"| {m} | {entry['trials']} | {_cell(entry['default_objective'])} "
            f"| {_cell(entry['tuned_objective'])} | {params} |"
        )
    ours = next((m for m in OURS if m in metrics["methods"]), None)
    if ours is not None and len(metrics["methods"]) > 1:
        lines += [
            "",
            f"## {ours} against the tuned peers (means over maps and seeds)",
            "",
            *ours_against_peers(metrics["methods"], ours),
        ]
    lines += [
        "",
        "## Default and tuned on the evaluation grid (means over maps and seeds)",
        "",
        "Value kept, loops (share of runs whose final policy loops) and commands received: "
        "mean ± 95% Student-t half-width over the runs (maps x seeds).",
        "",
        "| method | user | value kept default | tuned | loops default | tuned "
        "| adherence default | tuned | commands default | tuned | H (final) default | tuned |",
        "|---|---|---|---|---|---|---|---|---|---|---|---|",
    ]
    for m, entry in metrics["methods"].items():
        for user, d in entry["default_rows"].items():
            t = entry["tuned_rows"][user]
            h = (d["horizon"], t["horizon"]) if m in OURS else (None, None)
            lines.append(
                f"| {m} | {user} | {_ci(d, 'value', 3)} | {_ci(t, 'value', 3)} "
                f"| {_ci(d, 'loops', 2)} | {_ci(t, 'loops', 2)} "
                f"| {_cell(d['adherence'], 2)} | {_cell(t['adherence'], 2)} "
                f"| {_ci(d, 'commands', 0)} | {_ci(t, 'commands', 0)} "
                f"| {_cell(h[0], 1)} | {_cell(h[1], 1)} |"
            )
    if has_plot:
        lines += [
            "",
            "## Trade-off over the tuned parameter (tuning grid)",
            "",
            "Lines: the parameter swept over its range, the method's other parameters at their "
            "tuned values; points: every trial of the study.",
            "",
            "![trade-off](tradeoff.png)",
        ]
        for method, points in sweeps.items():
            key = TRADEOFFS[method]
            lines += [
                "",
                f"| {method}: {key} | loops (share of seeds, mean over users) "
                "| adherence, helpful | J |",
                "|---|---|---|---|",
                *(
                    f"| {p[key]:.4g} | {p['loops']:.2f} | {p['adherence']:.2f} "
                    f"| {p['objective']:.3f} |"
                    for p in points
                ),
            ]
    grid = grid_report.read_text(encoding="utf-8").replace("# Peers side by side", "# The grid")
    text = "\n".join(lines) + "\n\n#" + grid.replace("\n#", "\n##")
    write_text(grid_report, text)
    return grid_report


def ours_against_peers(methods: dict[str, Any], ours: str) -> list[str]:
    """Markdown rows, per user, of ``ours`` tuned against the tuned peers (the methods of
    ``methods``, a ``metrics.json``'s ``methods``, other than :data:`OURS` and the learner
    without a user): the best peer on value kept, and the best among the peers that loop
    under no user and adhere at least as much as ours (users with a subgoal). A subgoal
    costs task value, so a peer that ignores it keeps more: the second column compares at
    equal guidance and equal safety."""
    mine = methods[ours]["tuned_rows"]
    peers = {m: e["tuned_rows"] for m, e in methods.items() if m not in (*OURS, *UNGUIDED)}
    safe = {m for m, rows in peers.items() if all(r["loops"] == 0 for r in rows.values())}
    lines = [
        f"| user | {ours} tuned: value kept, loops, adherence | best tuned peer on value kept "
        "| best tuned peer that loops under no user and adheres at least as much |",
        "|---|---|---|---|",
    ]

    def cell(method: str, row: dict[str, Any]) -> str:
        value, loops, adherence = row["value"], row["loops"], row["adherence"]
        return f"{method} {_cell(value)}, {_cell(loops, 2)}, {_cell(adherence, 2)}"

    for user, row in mine.items():
        rows = {m: r[user] for m, r in peers.items() if user in r}
        if not rows:
            continue
        best = max(rows, key=lambda m: rows[m]["value"])
        fair = "-"  # a user without a subgoal: no adherence to hold equal
        if row["adherence"] is not None:
            equal = {
                m: r
                for m, r in rows.items()
                if m in safe
                and r["adherence"] is not None
                and r["adherence"] >= row["adherence"] - 1e-9
            }
            top = max(equal, key=lambda m: equal[m]["value"], default=None)
            fair = "none" if top is None else cell(top, equal[top])
        lines.append(f"| {user} | {cell(ours, row)} | {cell(best, rows[best])} | {fair} |")
    return lines


def _fmt_param(value: Any) -> str:
    return f"{value:.4g}" if isinstance(value, float) else str(value)


def tune_peers_command(args: argparse.Namespace) -> int:
    """``ugrl tune-peers CONFIG --trials N --out DIR [--storage URL]``."""
    config = with_overrides(
        load_yaml_model(args.config, TunePeersConfig),
        methods=args.methods,
        users=args.users,
        seeds=args.seeds,
        episodes=args.episodes,
        command_episodes=args.command_episodes,
        tuning_seeds=args.tuning_seeds,
        tuning_episodes=args.tuning_episodes,
        tuning_command_episodes=args.tuning_command_episodes,
    )
    report = tune_peers(config, args.trials, Path(args.out), args.storage)
    print(f"report: {report}")
    return 0
