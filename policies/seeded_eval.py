"""Model selection on fixed seeds: every evaluation runs the same start states, so two evaluations differ
only by the policy (SB3's ``EvalCallback`` draws new starts each time, and on a 20-trial evaluation that
noise is larger than most improvements).

``SeededEvaluation`` is an SB3 callback: every ``eval_freq`` calls (one call = one step of all envs) it runs
the deterministic policy on trials ``seeds`` of a plain env, logs ``eval/success_rate`` and
``eval/median_time_s``, appends a row to ``<log_dir>/evaluations.jsonl`` and saves the model to
``<best_dir>/best_model.zip`` when it beats the best so far: more successes, or as many in less median time
(the benchmark's statistic; a mean over the successful trials alone penalises a model that rescues slow
trials). With ``success_floor=True`` (for a model that starts good, like a residual at zero) the first
evaluation's successes are a floor instead: a later model is kept if it reaches the floor in less median
time. ``on_evaluation(timesteps, score, best)`` (optional) is called after every evaluation with the best
score so far.
"""

from __future__ import annotations

import json
from dataclasses import asdict, dataclass
from pathlib import Path
from typing import Callable, Sequence

import numpy as np
from stable_baselines3.common.callbacks import BaseCallback


@dataclass(frozen=True)
class EvalScore:
    """``successes`` of ``trials``; ``median_time_s`` and ``mean_time_s`` over the successful ones (inf when
    none); ``mean_return``."""

    successes: int
    trials: int
    median_time_s: float
    mean_time_s: float
    mean_return: float

    def beats(self, other: "EvalScore | None", floor: int | None = None) -> bool:
        """Better than ``other``: more successes, or as many in less median time; with ``floor``, at least
        ``floor`` successes and less median time (as fast: more successes, then less mean time)."""
        if other is None:
            return True
        faster = (self.median_time_s, self.mean_time_s) < (other.median_time_s, other.mean_time_s)
        if floor is not None:
            if self.successes < floor:
                return False
            if self.median_time_s != other.median_time_s:
                return self.median_time_s < other.median_time_s
            if self.successes != other.successes:
                return self.successes > other.successes
            return faster
        if self.successes != other.successes:
            return self.successes > other.successes
        return faster


def evaluate_on_seeds(model, make_env: Callable[[], object], seeds: Sequence[int]) -> EvalScore:
    """Deterministic trials of ``model`` on a fresh env, one per seed (a recurrent model's state carried
    through each trial); time from ``info["elapsed"]``."""
    env = make_env()
    successes, times, returns = 0, [], []
    try:
        for seed in seeds:
            obs, info = env.reset(seed=int(seed))
            total = 0.0
            state, start = None, np.ones(1, dtype=bool)  # a recurrent model's state, zeroed per trial
            while True:
                action, state = model.predict(obs, state=state, episode_start=start, deterministic=True)
                start = np.zeros(1, dtype=bool)
                obs, reward, terminated, truncated, info = env.step(action)
                total += float(reward)
                if terminated or truncated:
                    break
            returns.append(total)
            if info.get("success"):
                successes += 1
                times.append(float(info["elapsed"]))
    finally:
        env.close()
    inf = float("inf")
    return EvalScore(successes, len(seeds), float(np.median(times)) if times else inf,
                     float(np.mean(times)) if times else inf, float(np.mean(returns)) if returns else 0.0)


class SeededEvaluation(BaseCallback):
    """See the module docstring."""

    def __init__(self, make_env: Callable[[], object], seeds: Sequence[int], eval_freq: int, best_dir: str | Path,
                 log_dir: str | Path, success_floor: bool = False, verbose: int = 0,
                 on_evaluation: Callable[[int, EvalScore, EvalScore], None] | None = None) -> None:
        super().__init__(verbose)
        if not seeds:
            raise ValueError("SeededEvaluation needs at least one seed")
        if eval_freq < 1:
            raise ValueError(f"eval_freq must be >= 1, got {eval_freq}")
        self.make_env = make_env
        self.seeds = list(seeds)
        self.eval_freq = int(eval_freq)
        self.best_dir = Path(best_dir)
        self.log_dir = Path(log_dir)
        self.best: EvalScore | None = None
        self.best_timesteps: int | None = None
        """Training steps at which the best model was saved."""
        self.success_floor = bool(success_floor)
        self.floor: int | None = None
        self.on_evaluation = on_evaluation

    def evaluate_and_keep(self, model, timesteps: int) -> EvalScore:
        """Evaluate ``model`` now; save it as the best if it is; log the row."""
        score = evaluate_on_seeds(model, self.make_env, self.seeds)
        improved = score.beats(self.best, self.floor)
        if self.success_floor and self.floor is None:
            self.floor = score.successes
        if improved:
            self.best = score
            self.best_timesteps = int(timesteps)
            self.best_dir.mkdir(parents=True, exist_ok=True)
            model.save(str(self.best_dir / "best_model.zip"))
        self.log_dir.mkdir(parents=True, exist_ok=True)
        row = {"timesteps": int(timesteps), **asdict(score), "best": improved}
        with open(self.log_dir / "evaluations.jsonl", "a") as fh:
            fh.write(json.dumps(row) + "\n")
        if getattr(self, "model", None) is not None:  # inside model.learn (not for the first evaluation)
            self.logger.record("eval/success_rate", score.successes / score.trials)
            if np.isfinite(score.median_time_s):
                self.logger.record("eval/median_time_s", score.median_time_s)
                self.logger.record("eval/mean_time_s", score.mean_time_s)
            self.logger.record("eval/mean_return", score.mean_return)
        if self.on_evaluation is not None:
            self.on_evaluation(int(timesteps), score, self.best)
        return score

    def continue_from(self, rows: Sequence[dict]) -> None:
        """Continue an earlier run's selection from its ``evaluations.jsonl`` rows: its best (the last row
        marked best) must be beaten, and with ``success_floor`` its first evaluation sets the floor."""
        fields = EvalScore.__dataclass_fields__
        kept = [r for r in rows if r.get("best")]
        if kept:
            self.best = EvalScore(**{k: kept[-1][k] for k in fields})
            self.best_timesteps = int(kept[-1]["timesteps"])
        if self.success_floor and rows:
            self.floor = int(rows[0]["successes"])

    def _on_step(self) -> bool:
        if self.n_calls % self.eval_freq == 0:
            self.evaluate_and_keep(self.model, self.num_timesteps)
        return True
