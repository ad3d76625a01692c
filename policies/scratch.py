"""The from-scratch training options of ``ssl-blackout train policy`` (docs/learning.md): reward shaping
weight, the start-state curriculum's callback, the CSV log and the learning-curve plot of a run.

* ``shaped_reward(shaping, failure, hold)``: the env's reward with its potential-based terms (``approach``,
  ``face``, ``ball_progress`` of ``ssl_blackout_env.tasks.RewardConfig``) times ``shaping``: 1 is the env's
  default, 0 leaves only the points, time, success and failure terms; ``hold`` weighs MoveToPoint's motion
  near the target (off by default). Training only; the benchmark scores trials by the rules, never by the
  reward.
* ``CurriculumCallback``: raises the level of ``policies.curriculum.StartCurriculum`` (the start-state
  curriculum) linearly from 0 to 1 over the first ``steps`` env steps.
* ``StopTraining``: ends a run cleanly on SIGINT / SIGTERM or after ``--max-hours`` (it then saves, exports
  and plots as after its whole budget; ``--resume`` continues it).
* ``run_logger``: SB3's logger writing ``<out>/logs/progress.csv`` (and TensorBoard when asked);
  ``plot_learning_curve``: ``<out>/learning_curve.png`` from that CSV and ``eval/evaluations.jsonl``.
"""

from __future__ import annotations

import csv
import json
import math
import signal
import time
from pathlib import Path
from typing import Any

import numpy as np
from stable_baselines3.common.callbacks import BaseCallback
from stable_baselines3.common.logger import KVWriter

from ssl_blackout_env.tasks import RewardConfig


def shaped_reward(shaping: float, failure: float = RewardConfig.failure, hold: float = 0.0,
                  still: float = 0.0, close: float = 0.0) -> RewardConfig:
    """The env's reward weights with the potential-based terms scaled by ``shaping`` (>= 0), the failure
    reward ``failure`` and MoveToPoint's ``hold``, ``still`` and ``close`` weights (``RewardConfig.hold``,
    ``RewardConfig.still``, ``RewardConfig.close``, >= 0)."""
    if not (math.isfinite(shaping) and shaping >= 0):
        raise ValueError(f"reward shaping weight must be a finite number >= 0, got {shaping!r}")
    base = RewardConfig()
    return RewardConfig(approach=base.approach * shaping, face=base.face * shaping,
                        ball_progress=base.ball_progress * shaping, failure=failure, hold=hold, still=still,
                        close=close)


class CriticWarmup(BaseCallback):
    """Freezes ``params`` (the actor's: ``policies.onnx_warm_start.actor_parameters``) until the run has made
    ``steps`` env steps, so that a critic that starts fresh under a warm-started actor learns the returns
    before its advantages move the actor. Frozen parameters get no gradient, so the optimiser leaves them."""

    def __init__(self, steps: int, params: list) -> None:
        super().__init__()
        if not (isinstance(steps, int) and steps >= 1):
            raise ValueError(f"critic warm-up steps must be a positive integer, got {steps!r}")
        self.steps = steps
        self.params = list(params)
        self.frozen = False

    def _set(self, frozen: bool) -> None:
        for p in self.params:
            p.requires_grad_(not frozen)
        self.frozen = frozen

    def _on_training_start(self) -> None:
        self._set(self.num_timesteps < self.steps)

    def _on_rollout_start(self) -> None:
        if self.frozen and self.num_timesteps >= self.steps:
            self._set(False)

    def _on_training_end(self) -> None:
        self._set(False)

    def _on_step(self) -> bool:
        return True


class CurriculumCallback(BaseCallback):
    """Sets the training envs' curriculum level to ``num_timesteps / steps`` (at most 1) every rollout."""

    def __init__(self, steps: int) -> None:
        super().__init__()
        if not (isinstance(steps, int) and steps >= 1):
            raise ValueError(f"curriculum steps must be a positive integer, got {steps!r}")
        self.steps = steps

    def level(self) -> float:
        return min(1.0, self.num_timesteps / self.steps)

    def _on_rollout_start(self) -> None:
        self.training_env.env_method("set_curriculum_level", self.level())
        self.logger.record("train/curriculum_level", self.level())

    def _on_training_start(self) -> None:
        self._on_rollout_start()

    def _on_step(self) -> bool:
        return True


class StopTraining(BaseCallback):
    """Ends ``learn`` cleanly at the next env step after SIGINT / SIGTERM or once ``max_hours`` of wall time
    have passed, so that the run saves, exports and plots as after a full budget (``reason`` says why;
    ``--resume`` continues it). The previous signal handlers come back when training ends."""

    def __init__(self, max_hours: float | None = None) -> None:
        super().__init__()
        self.max_seconds = None if max_hours is None else 3600.0 * max_hours
        self.reason: str | None = None
        self._previous: dict[int, Any] = {}

    def _on_training_start(self) -> None:
        self._t0 = time.monotonic()
        for sig in (signal.SIGINT, signal.SIGTERM):
            try:
                self._previous[sig] = signal.signal(sig, self._signalled)
            except ValueError:  # not the main thread: only the wall-clock budget applies
                pass

    def _signalled(self, signum, frame) -> None:
        self.reason = signal.Signals(signum).name

    def _on_step(self) -> bool:
        if self.reason is None and self.max_seconds is not None and time.monotonic() - self._t0 >= self.max_seconds:
            self.reason = "max_hours"
        return self.reason is None

    def _on_training_end(self) -> None:
        for sig, handler in self._previous.items():
            signal.signal(sig, handler)
        self._previous.clear()


def run_logger(out: Path, tensorboard: str | None, tb_log_name: str, resume: bool):
    """SB3's logger for a run: CSV at ``out/logs/progress.csv`` (appended to on ``resume``), plus
    TensorBoard under ``tensorboard/<tb_log_name>_N`` when a directory is given."""
    from stable_baselines3.common.logger import Logger, TensorBoardOutputFormat
    from stable_baselines3.common.utils import get_latest_run_id

    logs = out / "logs"
    logs.mkdir(parents=True, exist_ok=True)
    formats = [ProgressCSV(logs / "progress.csv", keep=resume)]
    if tensorboard:
        run = get_latest_run_id(tensorboard, tb_log_name) + (0 if resume else 1)
        formats.append(TensorBoardOutputFormat(str(Path(tensorboard) / f"{tb_log_name}_{max(1, run)}")))
    return Logger(folder=str(logs), output_formats=formats)


class ProgressCSV(KVWriter):
    """SB3 logger output to a CSV file, one row per dump; a column that appears later is added by
    rewriting the file. With ``keep`` (a resumed run) the rows already in the file stay."""

    def __init__(self, path: Path, keep: bool = False) -> None:
        self.path = Path(path)
        self.keys: list[str] = []
        self.rows: list[dict] = []
        if keep and self.path.is_file():
            with open(self.path, newline="") as fh:
                reader = csv.DictReader(fh)
                self.keys = list(reader.fieldnames or [])
                self.rows = list(reader)
        self._flush()

    def write(self, key_values, key_excluded, step: int = 0) -> None:
        row = {k: v for k, v in key_values.items()
               if not (key_excluded.get(k) and "csv" in (key_excluded[k] or ()))}
        row = {k: ("" if v is None else v) for k, v in row.items() if np.isscalar(v) or v is None}
        for k in row:
            if k not in self.keys:
                self.keys.append(k)
        self.rows.append(row)
        self._flush()

    def _flush(self) -> None:
        with open(self.path, "w", newline="") as fh:
            writer = csv.DictWriter(fh, fieldnames=self.keys)
            writer.writeheader()
            writer.writerows(self.rows)

    def close(self) -> None:
        pass


def _read_csv_column(path: Path, key: str) -> tuple[np.ndarray, np.ndarray]:
    xs, ys = [], []
    if not path.is_file():
        return np.array(xs), np.array(ys)
    with open(path, newline="") as fh:
        for row in csv.DictReader(fh):
            x, y = row.get("time/total_timesteps", ""), row.get(key, "")
            if x not in ("", None) and y not in ("", None):
                xs.append(float(x))
                ys.append(float(y))
    return np.array(xs), np.array(ys)


def plot_learning_curve(out: Path, title: str) -> Path:
    """``out/learning_curve.png``: the training episodes' mean return and success rate (SB3's rollout
    statistics, from ``logs/progress.csv``) and the fixed-seed evaluations' success rate and median time
    (``eval/evaluations.jsonl``) against env steps."""
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    out = Path(out)
    progress = out / "logs" / "progress.csv"
    rows = []
    log = out / "eval" / "evaluations.jsonl"
    if log.is_file():
        rows = [json.loads(line) for line in log.read_text().splitlines() if line.strip()]
    fig, (top, bottom) = plt.subplots(2, 1, figsize=(7, 6), sharex=True)
    x, y = _read_csv_column(progress, "rollout/ep_rew_mean")
    top.plot(x, y, color="tab:blue", label="training episodes: mean return")
    if not len(x):
        top.text(0.5, 0.5, "no training episode finished yet", ha="center", va="center", transform=top.transAxes)
    top.set_ylabel("mean return")
    top.grid(alpha=0.3)
    top.legend(loc="upper left", fontsize=8)
    xs, ys = _read_csv_column(progress, "rollout/success_rate")
    bottom.plot(xs, 100 * ys, color="tab:blue", alpha=0.6, label="training episodes")
    if rows:
        ex = [r["timesteps"] for r in rows]
        bottom.plot(ex, [100 * r["successes"] / r["trials"] for r in rows], "o-", color="tab:green",
                    label=f"fixed-seed evaluation ({rows[-1]['trials']} trials)")
        times = [(r["timesteps"], r["median_time_s"]) for r in rows if math.isfinite(r["median_time_s"])]
        if times:
            twin = bottom.twinx()
            twin.plot(*zip(*times), "s--", color="tab:red", alpha=0.7, label="evaluation median time (s)")
            twin.set_ylabel("median time to success (s)")
            twin.legend(loc="lower right", fontsize=8)
    bottom.set_ylabel("success (%)")
    bottom.set_ylim(-2, 102)
    bottom.set_xlabel("env steps")
    bottom.grid(alpha=0.3)
    bottom.legend(loc="upper left", fontsize=8)
    fig.suptitle(title, fontsize=10)
    fig.tight_layout()
    path = out / "learning_curve.png"
    fig.savefig(path, dpi=90)
    plt.close(fig)
    return path
