"""``ugrl tune``: Optuna over the deep agent's learning hyperparameters.

Each trial trains the config's agent with sampled ``agent`` learning keys (never the safety
parameters ``lam``, ``kappa``, ``H``: the ``user_reward`` section stays the config's) and
no user in the loop, evaluates the greedy policy on the training maps every
``evaluate.eval_every`` samples and reports the task value kept to the study, whose median
pruner stops unpromising trials there. The study lives in ``--storage`` (any Optuna URL,
e.g. ``sqlite:///runs/tune.db``): a rerun loads it and runs only the trials still missing,
and several processes (``--workers``, or several ``ugrl tune`` commands) share it. The best
trial's config is written as a YAML that ``ugrl train`` accepts (``docs/deep.md``).
"""

from __future__ import annotations

import argparse
import json
import multiprocessing
import time
import warnings
from pathlib import Path
from typing import Any

import yaml
from stable_baselines3.common.callbacks import BaseCallback
from stable_baselines3.common.utils import set_random_seed

from ugrl.config import ConfigError
from ugrl.deep.build import make_agent, make_env, make_vec_env, set_torch_threads
from ugrl.deep.rollouts import evaluate_deep_agent
from ugrl.deep.run_config import DeepRunConfig, load_deep_config, train_maps_of
from ugrl.experiments.common import write_text

TUNED_KEYS: tuple[str, ...] = (
    "learning_rate",
    "batch_size",
    "train_freq",
    "gradient_steps",
    "target_update_interval",
    "exploration_fraction",
    "exploration_final_eps",
    "features_dim",
    "reward_learning_rate",
)
"""``agent`` keys a trial samples; everything else is the config's."""


def _optuna() -> Any:
    try:
        import optuna
    except ImportError:  # pragma: no cover - the dev extra installs it
        raise ConfigError(
            "ugrl tune needs Optuna: pip install -c constraints.txt -e '.[tune]'"
        ) from None
    return optuna


def sample_agent(trial: Any) -> dict[str, Any]:
    """One point of the search space (:data:`TUNED_KEYS`)."""
    return {
        "learning_rate": trial.suggest_float("learning_rate", 1e-4, 3e-3, log=True),
        "batch_size": trial.suggest_categorical("batch_size", [32, 64, 128]),
        "train_freq": trial.suggest_categorical("train_freq", [1, 2, 4, 8]),
        "gradient_steps": trial.suggest_categorical("gradient_steps", [1, 2]),
        "target_update_interval": trial.suggest_int("target_update_interval", 100, 2000, log=True),
        "exploration_fraction": trial.suggest_float("exploration_fraction", 0.1, 0.6),
        "exploration_final_eps": trial.suggest_float("exploration_final_eps", 0.01, 0.2),
        "features_dim": trial.suggest_categorical("features_dim", [32, 64, 128]),
        "reward_learning_rate": trial.suggest_float("reward_learning_rate", 1e-4, 1e-2, log=True),
    }


def with_agent(config: DeepRunConfig, agent: dict[str, Any]) -> DeepRunConfig:
    """``config`` with ``agent`` keys replaced, validated as a fresh config."""
    data = json.loads(config.model_dump_json())
    data["agent"].update(agent)
    return DeepRunConfig.model_validate(data)


class PruningEvalCallback(BaseCallback):
    """Every ``every`` samples: the greedy task value kept on ``env``, reported to ``trial``;
    stops training when the pruner says so (then :attr:`pruned`)."""

    def __init__(self, trial: Any, env: Any, every: int) -> None:
        super().__init__()
        self.trial, self.env, self.every = trial, env, every
        self._next = every
        self.pruned = False
        self.last_value = 0.0

    def evaluate(self) -> float:
        stats = evaluate_deep_agent(self.model, self.env)  # type: ignore[arg-type]
        self.last_value = float(stats.value_mean)
        return self.last_value

    def _on_step(self) -> bool:
        if self.num_timesteps < self._next:
            return True
        self._next += self.every
        self.trial.report(self.evaluate(), self.num_timesteps)
        if self.trial.should_prune():
            self.pruned = True
            return False
        return True


def objective(config: DeepRunConfig, timesteps: int, trial: Any) -> float:
    """Train one trial's agent for ``timesteps`` samples; its final greedy task value kept
    (mean over the training maps' starts)."""
    trial_config = with_agent(config, sample_agent(trial))
    set_torch_threads(trial_config)
    maps = train_maps_of(trial_config)
    env = make_vec_env(trial_config, maps)
    set_random_seed(trial_config.seed)
    agent = make_agent(trial_config, env)
    callback = PruningEvalCallback(
        trial, make_env(trial_config, maps, random_start=False), trial_config.evaluate.eval_every
    )
    agent.learn(timesteps, callback=callback)
    if callback.pruned:
        raise _optuna().TrialPruned()
    return callback.evaluate()


def _finished(study: Any) -> int:
    states = _optuna().trial.TrialState
    return sum(t.state in (states.COMPLETE, states.PRUNED) for t in study.trials)


HEARTBEAT_S = 10
"""How often a running trial tells the storage it is alive (Optuna's heartbeat)."""
STALE_AFTER_S = 30
"""A running trial silent this long belongs to a process that died: it is failed and run again."""


def load_study(storage: str, name: str, seed: int) -> Any:
    """The study ``name`` in ``storage``, created on first use (maximise the value kept).

    Running trials beat a heartbeat into the storage; on load, a trial whose heartbeat
    stopped (its process was killed) is failed and enqueued again with its parameters
    (Optuna's ``RetryHeartbeatStaleTrialCallback``), so a killed study's last trial is run
    again instead of being counted as done. A trial of a live process (another worker)
    keeps beating and is left alone."""
    optuna = _optuna()
    if storage.startswith("sqlite:///"):
        Path(storage.removeprefix("sqlite:///")).parent.mkdir(parents=True, exist_ok=True)
    with warnings.catch_warnings():  # Optuna marks its heartbeat experimental
        warnings.simplefilter("ignore", optuna.exceptions.ExperimentalWarning)
        rdb = optuna.storages.RDBStorage(
            storage,
            heartbeat_interval=HEARTBEAT_S,
            grace_period=STALE_AFTER_S,
            heartbeat_stale_trial_callback=optuna.storages.RetryHeartbeatStaleTrialCallback(
                max_retry=1
            ),
        )
        study = optuna.create_study(
            study_name=name,
            storage=rdb,
            load_if_exists=True,
            direction="maximize",
            sampler=optuna.samplers.TPESampler(seed=seed, n_startup_trials=4),
            pruner=optuna.pruners.MedianPruner(n_startup_trials=2, n_warmup_steps=0),
        )
        optuna.storages.fail_stale_trials(study)
    return study


def _worker(
    config_path: str, storage: str, name: str, trials: int, timesteps: int, seed: int
) -> None:
    optuna = _optuna()
    optuna.logging.set_verbosity(optuna.logging.WARNING)
    config = load_deep_config(config_path)
    study = load_study(storage, name, seed)
    # running trials count too: a worker that stops only on finished ones starts one more
    # while the others' last trials run (workers x 1 trials too many)
    states = (
        optuna.trial.TrialState.COMPLETE,
        optuna.trial.TrialState.PRUNED,
        optuna.trial.TrialState.RUNNING,
    )
    study.optimize(
        lambda trial: objective(config, timesteps, trial),
        n_trials=trials,
        callbacks=[optuna.study.MaxTrialsCallback(trials, states=states)],
    )


def best_config_yaml(config: DeepRunConfig, study: Any) -> str:
    """The config with the best trial's agent keys, as YAML for ``ugrl train``."""
    best = study.best_trial
    tuned = with_agent(config, {k: best.params[k] for k in TUNED_KEYS if k in best.params})
    header = (
        f"# ugrl tune: study {study.study_name!r}, best of {_finished(study)} trials: "
        f"trial {best.number}, task value kept {best.value:.4f}\n"
    )
    return header + yaml.safe_dump(json.loads(tuned.model_dump_json()), sort_keys=False)


def tune(
    config_path: str | Path,
    trials: int,
    storage: str,
    study_name: str | None = None,
    timesteps: int | None = None,
    workers: int = 1,
    out: Path | None = None,
) -> tuple[Any, Path]:
    """Run the study to ``trials`` finished trials (complete or pruned, counting those already
    in ``storage``) on ``workers`` processes; write the best config; ``(study, its path)``."""
    if trials < 1 or workers < 1:
        raise ConfigError(f"--trials and --workers must be >= 1, got {trials} and {workers}")
    config = load_deep_config(config_path)
    name = study_name or f"{Path(config_path).stem}-tune"
    budget = timesteps or config.train.total_timesteps
    study = load_study(storage, name, config.seed)  # created once, before the workers race
    args = (str(config_path), storage, name, trials, budget)
    if workers == 1:
        _worker(*args, config.seed)
    else:
        ctx = multiprocessing.get_context("spawn")
        procs = [ctx.Process(target=_worker, args=(*args, config.seed + k)) for k in range(workers)]
        for p in procs:
            p.start()
        for p in procs:
            p.join()
        failed = [p.exitcode for p in procs if p.exitcode != 0]
        if failed:
            raise RuntimeError(f"{len(failed)} tuning worker(s) failed (exit codes {failed})")
    study = load_study(storage, name, config.seed)
    path = out or config.train.out / "tune" / f"{name}.yaml"
    write_text(path, best_config_yaml(config, study))
    return study, path


def tune_command(args: argparse.Namespace) -> int:
    """``ugrl tune CONFIG --trials N --storage URL``: prints the trials and the best one."""
    started = time.perf_counter()
    study, path = tune(
        args.config, args.trials, args.storage, args.study, args.timesteps, args.workers, args.out
    )
    states = _optuna().trial.TrialState
    for t in study.trials:
        value = "-" if t.value is None else f"{t.value:.4f}"
        print(f"trial {t.number:>3}  {t.state.name:<8}  value {value}  {t.params}")
    print(
        f"study {study.study_name!r}: {sum(t.state == states.COMPLETE for t in study.trials)} "
        f"complete, {sum(t.state == states.PRUNED for t in study.trials)} pruned; best trial "
        f"{study.best_trial.number} value {study.best_value:.4f}; "
        f"{time.perf_counter() - started:.0f} s; best config {path}"
    )
    return 0
