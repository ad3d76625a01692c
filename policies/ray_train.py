"""A training sweep on Ray Tune: ``ssl-blackout train policy ... --ray [ADDRESS] --sweep-seed 0 1 2 ...``.

Every combination of the swept values (seeds, learning rates, entropy coefficients, warm-start sizes
``bc_episodes``: the curriculum by demonstration of ``policies.train``) is one Tune trial, and each trial is
one ordinary ``policies.train.train`` run (stable-baselines3) in ``<out>/trials/<name>/``, with the outputs
of a run of its own. All trials evaluate on the same fixed starts (``eval_seed``: the base config's, else
its ``seed``), and each evaluation is reported to Tune as it happens; ASHA stops the trials whose score lags
at its rungs (``grace`` env steps, then ``reduction_factor`` times more, ...). The score Tune compares is
``successes - min(median time, 61 s) / 61 s``, which orders evaluations like ``EvalScore.beats`` (more
successes, then less median time; a trial lasts at most 60 s).

Of the trials that ran to the end, the one whose best model beats the others' (``EvalScore.beats`` on the
same starts) is the sweep's: its ONNX export (the format of ``policies.export``) is copied to
``<out>/<task>.onnx``; ``<out>/sweep.json`` lists every trial, its settings, whether ASHA stopped it and
its best evaluation; Tune's own records are in ``<out>/tune/``. On a cluster of several machines ``--out``
must be a folder that every node sees at the same path (NFS): each trial writes its run where it runs.

Ray is imported only here and only when called.
"""

from __future__ import annotations

import itertools
import json
import math
import shutil
from dataclasses import asdict, dataclass, replace
from pathlib import Path
from typing import Any

from policies.seeded_eval import EvalScore
from policies.train import TrainConfig

SWEPT = ("seed", "learning_rate", "ent_coef", "bc_episodes")
"""The ``TrainConfig`` fields a sweep varies."""


@dataclass(frozen=True)
class SweepConfig:
    """A grid over ``SWEPT`` around ``base`` (an empty tuple keeps the base's value) and its ASHA settings."""

    base: TrainConfig
    seeds: tuple[int, ...] = ()
    learning_rates: tuple[float, ...] = ()
    ent_coefs: tuple[float, ...] = ()
    bc_episodes: tuple[int, ...] = ()
    grace: int | None = None
    """Env steps a trial runs before ASHA may stop it (None: two evaluations)."""
    reduction_factor: int = 2
    max_concurrent: int = 0
    """Trials at once (0: as many as the cluster's CPUs take)."""

    def __post_init__(self) -> None:
        for name, values in (("seeds", self.seeds), ("bc_episodes", self.bc_episodes)):
            if not all(isinstance(v, int) and v >= 0 for v in values):
                raise ValueError(f"sweep {name} must be non-negative integers, got {list(values)}")
        if not all(math.isfinite(v) and v > 0 for v in self.learning_rates):
            raise ValueError(f"sweep learning rates must be positive, got {list(self.learning_rates)}")
        if not all(math.isfinite(v) and v >= 0 for v in self.ent_coefs):
            raise ValueError(f"sweep entropy coefficients must be >= 0, got {list(self.ent_coefs)}")
        if self.base.timesteps < self.base.eval_freq:
            raise ValueError(f"a sweep trial reports its evaluations: --timesteps ({self.base.timesteps}) must be "
                             f">= --eval-freq ({self.base.eval_freq})")
        if self.grace is not None and not (isinstance(self.grace, int) and 1 <= self.grace <= self.base.timesteps):
            raise ValueError(f"--asha-grace must be in 1..--timesteps ({self.base.timesteps}), got {self.grace!r}")
        if not (isinstance(self.reduction_factor, int) and self.reduction_factor >= 2):
            raise ValueError(f"the ASHA reduction factor must be an integer >= 2, got {self.reduction_factor!r}")
        if not (isinstance(self.max_concurrent, int) and self.max_concurrent >= 0):
            raise ValueError(f"--max-concurrent must be >= 0, got {self.max_concurrent!r}")
        for params in self.grid():  # every trial's config is valid
            replace(self.base, **params)

    def grid(self) -> list[dict[str, Any]]:
        """The trials' values of ``SWEPT``, in grid order."""
        axes = [self.seeds or (self.base.seed,), self.learning_rates or (self.base.learning_rate,),
                self.ent_coefs or (self.base.ent_coef,), self.bc_episodes or (self.base.bc_episodes,)]
        return [dict(zip(SWEPT, values)) for values in itertools.product(*axes)]


def trial_name(params: dict[str, Any]) -> str:
    return (f"seed{params['seed']}_lr{params['learning_rate']:g}_ent{params['ent_coef']:g}"
            f"_bc{params['bc_episodes']}")


def tune_score(score: EvalScore) -> float:
    """The scalar ASHA compares (see the module docstring)."""
    return score.successes - min(score.median_time_s, 61.0) / 61.0


def _run_trial(tune_config: dict[str, Any], base: TrainConfig, trials_dir: str) -> None:
    """One Tune trial: a ``policies.train.train`` run with ``tune_config["params"]``, reporting every
    evaluation."""
    from ray import tune

    from policies.train import train

    params = tune_config["params"]
    out = Path(trials_dir) / trial_name(params)
    if out.exists():  # a trial restarted after its worker died starts over
        shutil.rmtree(out)
    config = replace(base, **params, out=str(out), progress_bar=False)

    def report(timesteps: int, score: EvalScore, best: EvalScore) -> None:
        tune.report({"timesteps": timesteps, "score": tune_score(score), "successes": score.successes,
                     "median_time_s": score.median_time_s, "best_score": tune_score(best),
                     **{f"best_{k}": v for k, v in asdict(best).items()}})

    train(config, on_evaluation=report)


def run_sweep(sweep: SweepConfig, address: str | None = None, verbose: int = 1) -> dict[str, Any]:
    """Run ``sweep`` on Ray (see ``policies.ray_benchmark.connect`` for ``address``); returns the summary
    also written to ``<out>/sweep.json``."""
    from policies.ray_benchmark import connect, import_ray

    ray = import_ray()
    from ray import tune
    from ray.tune.schedulers import ASHAScheduler

    base = sweep.base
    out = Path(base.out).resolve()
    if out.exists() and any(out.iterdir()):
        raise ValueError(f"sweep output folder {out} is not empty: choose a new --out")
    out.mkdir(parents=True, exist_ok=True)
    base = replace(base, out=str(out), eval_seed=base.seed if base.eval_seed is None else base.eval_seed)
    grid = sweep.grid()
    cpus = base.n_envs if base.subproc else 1
    scheduler = ASHAScheduler(time_attr="timesteps", max_t=base.timesteps,
                              grace_period=sweep.grace or min(base.timesteps, 2 * base.eval_freq),
                              reduction_factor=sweep.reduction_factor, stop_last_trials=False)
    trainable = tune.with_resources(tune.with_parameters(_run_trial, base=base, trials_dir=str(out / "trials")),
                                    {"cpu": cpus})
    started = connect(address)
    try:
        tuner = tune.Tuner(
            trainable,
            param_space={"params": tune.grid_search(grid)},
            tune_config=tune.TuneConfig(metric="score", mode="max", scheduler=scheduler,
                                        max_concurrent_trials=sweep.max_concurrent or None,
                                        trial_dirname_creator=lambda trial: trial_name(trial.config["params"])),
            run_config=tune.RunConfig(name="sweep", storage_path=str(out / "tune"), verbose=verbose,
                                      failure_config=tune.FailureConfig(max_failures=1)),
        )
        results = tuner.fit()
    finally:
        if started:
            ray.shutdown()
    return summarise_sweep(base, results, out)


def summarise_sweep(base: TrainConfig, results, out: Path) -> dict[str, Any]:
    """The sweep's summary from Tune's results; copies the best finished trial's ONNX to ``out``."""
    trials = []
    for result in results:
        params = result.config["params"]
        run = out / "trials" / trial_name(params)
        metrics = result.metrics or {}
        best = None
        if "best_successes" in metrics:
            best = EvalScore(**{k: metrics[f"best_{k}"] for k in EvalScore.__dataclass_fields__})
        finished = (run / "train.json").is_file() and (run / f"{base.task}.onnx").is_file()
        trials.append({
            "name": trial_name(params), **params, "dir": str(run), "finished": finished,
            "stopped_early": not finished and result.error is None, "timesteps": metrics.get("timesteps"),
            "best_eval": asdict(best) if best else None, "error": None if result.error is None else str(result.error),
        })
    winner = None
    for trial in trials:
        if trial["finished"] and trial["best_eval"] is not None:
            score = EvalScore(**trial["best_eval"])
            if winner is None or score.beats(EvalScore(**winner["best_eval"])):
                winner = trial
    summary: dict[str, Any] = {"config": asdict(base), "trials": trials, "best": winner and winner["name"],
                               "onnx": None}
    if winner is not None:
        onnx = out / f"{base.task}.onnx"
        shutil.copyfile(Path(winner["dir"]) / f"{base.task}.onnx", onnx)
        summary["onnx"] = str(onnx)
    (out / "sweep.json").write_text(json.dumps(summary, indent=2) + "\n")
    return summary


def sweep_table(summary: dict[str, Any]) -> str:
    lines = ["| trial | finished | steps | successes | median time (s) |", "|---|---|---:|---:|---:|"]
    for t in summary["trials"]:
        best = t["best_eval"] or {}
        status = "yes" if t["finished"] else ("stopped by ASHA" if t["stopped_early"] else "failed")
        median = best.get("median_time_s")
        lines.append(f"| {t['name']}{' (best)' if t['name'] == summary['best'] else ''} | {status} "
                     f"| {t['timesteps'] if t['timesteps'] is not None else '-'} "
                     f"| {best.get('successes', '-')}/{best.get('trials', '-')} "
                     f"| {'-' if median is None or not math.isfinite(median) else f'{median:.2f}'} |")
    return "\n".join(lines) + "\n"


def main_sweep(args, base: TrainConfig) -> int:
    """``ssl-blackout train policy ... --ray``: the sweep of the parsed arguments around ``base``."""
    sweep = SweepConfig(
        base=base,
        seeds=tuple(args.sweep_seed or ()),
        learning_rates=tuple(args.sweep_learning_rate or ()),
        ent_coefs=tuple(args.sweep_ent_coef or ()),
        bc_episodes=tuple(args.sweep_bc_episodes or ()),
        grace=args.asha_grace,
        max_concurrent=args.max_concurrent,
    )
    summary = run_sweep(sweep, address=args.ray or None, verbose=0 if args.no_progress else 1)
    print(sweep_table(summary), end="")
    if summary["onnx"] is None:
        print("no trial finished: no ONNX exported", flush=True)
        return 1
    print(f"best: {summary['best']}  onnx: {summary['onnx']}  (all trials: {Path(summary['onnx']).parent}/sweep.json)")
    return 0
