"""SB3 callbacks of a deep run: episode metrics, greedy evaluation, evaluation curves."""

from __future__ import annotations

import time

from stable_baselines3.common.callbacks import BaseCallback
from stable_baselines3.common.logger import Image, TensorBoardOutputFormat

from algos.deep.smdp_dqn import SMDPDQN
from envs.deep_nav import DeepNavEnv
from ugrl.deep.rollouts import Curve, evaluate_deep_agent, policy_path_image


class NavMetricsCallback(BaseCallback):
    """Episode metrics into the SB3 logger: success, discounted return, duration ratio."""

    def __init__(self, gamma: float, config_text: str = "") -> None:
        super().__init__()
        self.gamma = gamma
        self.config_text = config_text

    def _on_training_start(self) -> None:
        for fmt in self.logger.output_formats:
            if isinstance(fmt, TensorBoardOutputFormat) and self.config_text:
                fmt.writer.add_text(
                    "config", f"```yaml\n{self.config_text}\n```", self.num_timesteps
                )
                fmt.writer.flush()

    def _on_step(self) -> bool:
        for info in self.locals.get("infos", []):
            if "episode_duration" not in info:
                continue
            success = bool(info["is_success"])
            self.logger.record_mean("rollout/success", float(success))
            self.logger.record_mean(
                "rollout/discounted_return",
                self.gamma ** info["episode_duration"] if success else 0.0,
            )
            if "duration_ratio" in info:
                self.logger.record_mean("rollout/duration_ratio", float(info["duration_ratio"]))
        return True


class GreedyEvalCallback(BaseCallback):
    """Every ``every`` env steps and once at the end of training: the greedy policy's success
    rate, loops, duration ratio and task value kept on every (map, start) of ``env``
    (``eval/...``), and an image of its route from the start of map ``image_map``
    (``eval/policy_path``, TensorBoard only); then a dump. With ``echo``, one progress line
    on stdout per evaluation (samples, success, loops, loss, samples/s)."""

    def __init__(self, env: DeepNavEnv, every: int, image_map: int = 0, echo: bool = False) -> None:
        super().__init__()
        self.env, self.every, self.image_map, self.echo = env, every, image_map, echo
        self._next = 0
        self._logged_at = -1
        self._t0, self._steps0 = 0.0, 0

    def _on_training_start(self) -> None:
        self._next = self.num_timesteps
        self._t0, self._steps0 = time.perf_counter(), self.num_timesteps

    def _on_step(self) -> bool:
        if self.num_timesteps >= self._next:
            self.log_now()
            self._next = self.num_timesteps + self.every
        return True

    def _on_training_end(self) -> None:
        if self._logged_at != self.num_timesteps:
            self.log_now()

    def log_now(self) -> None:
        agent: SMDPDQN = self.model  # type: ignore[assignment]
        stats = evaluate_deep_agent(agent, self.env)
        loss = self.logger.name_to_value.get("train/loss")
        self.logger.record("eval/success_rate", stats.success)
        self.logger.record("eval/loops", stats.loops)
        self.logger.record("eval/duration_ratio", stats.ratio)
        self.logger.record("eval/duration_ratio_capped", stats.ratio_capped)
        self.logger.record("eval/value_kept", stats.value_mean)
        self.logger.record("eval/value_kept_worst", stats.value_min)
        image = policy_path_image(agent, self.env, self.image_map)
        self.logger.record(
            "eval/policy_path", Image(image, "HWC"), exclude=("stdout", "log", "json", "csv")
        )
        self.logger.dump(self.num_timesteps)
        self._logged_at = self.num_timesteps
        if self.echo:
            elapsed = max(time.perf_counter() - self._t0, 1e-9)
            rate = (self.num_timesteps - self._steps0) / elapsed
            loss_text = "-" if loss is None else f"{loss:.4f}"
            print(
                f"samples {self.num_timesteps:>7}  eval success {stats.success:.3f}  "
                f"loops {stats.loops}  duration/shortest {stats.ratio_capped:.3f}  "
                f"loss {loss_text}  {rate:.0f} samples/s",
                flush=True,
            )


class CurveCallback(BaseCallback):
    """Greedy evaluation every ``every`` samples; the clock excludes evaluation time."""

    def __init__(
        self,
        env: DeepNavEnv,
        every: int,
        curve: Curve,
        stop_at: float | None = None,
        stop_ratio: float | None = None,
    ) -> None:
        super().__init__()
        self.env, self.every, self.curve, self._next = env, every, curve, 0
        self.stop_at = stop_at
        """Stop training once the greedy success reaches this (adaptation runs)..."""
        self.stop_ratio = stop_ratio
        """... and its duration ratio is at most this (``None``: any)."""
        self._t0, self._eval_s = 0.0, 0.0

    def _on_training_start(self) -> None:
        self._t0 = time.perf_counter()

    def train_seconds(self) -> float:
        return time.perf_counter() - self._t0 - self._eval_s

    def _on_step(self) -> bool:
        if self.num_timesteps >= self._next:
            wall, started = self.train_seconds(), time.perf_counter()
            stats = evaluate_deep_agent(self.model, self.env)  # type: ignore[arg-type]
            self._eval_s += time.perf_counter() - started
            self.curve.add(self.num_timesteps, stats.success, stats.ratio, wall)
            self._next += self.every
            reached = self.stop_at is not None and stats.success >= self.stop_at
            if reached and (self.stop_ratio is None or stats.ratio <= self.stop_ratio):
                return False
        return True
