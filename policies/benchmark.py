"""Benchmark of a policy on the tasks, scored by a rules edition (``ssl_blackout_env.rules``).

For every task, ``episodes`` seeded trials (trial ``i`` resets the env with ``seed + i``, so every policy
faces the same start states) run in worker processes; each trial records success, the time to success
(the env's ``info["elapsed"]``, s), the rules' points and their maximum, and why it ended. The summary per
task holds the mean points (of the maximum), the success rate with its Wilson 95 % interval, the median and
90th-percentile time to success, and the failure reasons; move_to_point trials also record the final distance
to the target, summarised as ``median_distance_m``, ``p90_distance_m`` and ``mean_distance_m``. Pose quality:
at every observation of a trial (the reset's and each step's) the observation mode's self-localiser belief
(``observation_type.belief``) is compared with the simulator's truth (``env.true_pose_attack()``, attack
frame); the summary's ``pose_error_m`` and ``heading_error_deg`` (each ``{"median", "p90"}``, None without
a known step) pool the steps where the belief is ``known`` over all trials of the task, and
``pose_known_share`` is the share of steps that are known (0 where the mode has no localiser). ``rank``
orders policies by the challenge's rule: more points first, then the shorter time (move_to_point: the
shorter final distance first). ``run_scenarios`` runs the starts of a scenario file instead
(``ssl_blackout_env.scenarios``), each ``repeats`` times.
"""

from __future__ import annotations

import json
import math
import multiprocessing as mp
import os
from collections import Counter
from dataclasses import asdict, dataclass
from pathlib import Path
from typing import Any, Callable, Protocol, Sequence

import numpy as np

from perception.field import CHALLENGE_FIELD
from policies.scripted import TASK_NAMES, canonical_task

_ENV_TASK: dict[str, str] = {"grab_ball": "grab_ball", "empty_goal": "score_empty_goal",
                             "defended_goal": "score_defended_goal", "move_to_point": "move_to_point"}
"""A benchmark task name -> the env's task name."""

ENV_IDS: dict[str, str] = {
    "grab_ball": "SSLBlackout/GrabBall-v0",
    "empty_goal": "SSLBlackout/ScoreEmptyGoal-v0",
    "defended_goal": "SSLBlackout/ScoreDefendedGoal-v0",
    "move_to_point": "SSLBlackout/MoveToPoint-v0",
}
OBS_MODES: tuple[str, ...] = ("state", "perception")


class Policy(Protocol):
    def __call__(self, observation: np.ndarray) -> np.ndarray: ...

    def reset(self) -> None: ...


def wilson_interval(successes: int, trials: int, z: float = 1.959963984540054) -> tuple[float, float]:
    """Wilson score interval for a binomial proportion (default 95 %). ``trials == 0`` gives (0, 1)."""
    if trials < 0 or successes < 0 or successes > trials:
        raise ValueError(f"need 0 <= successes <= trials, got {successes} of {trials}")
    if trials == 0:
        return 0.0, 1.0
    p = successes / trials
    z2 = z * z
    denom = 1.0 + z2 / trials
    centre = (p + z2 / (2 * trials)) / denom
    half = z * math.sqrt(p * (1 - p) / trials + z2 / (4 * trials * trials)) / denom
    return max(0.0, centre - half), min(1.0, centre + half)


# ---------------------------------------------------------------------------------------------- policies
def resolve_policy_path(spec: str, task: str) -> Path | None:
    """The model file a policy spec names for ``task``: None for ``scripted``; a ``.onnx``/``.zip`` file as
    is; a directory gives ``<dir>/<task>.onnx`` (or ``.zip``). Missing files raise FileNotFoundError."""
    if spec == "scripted":
        return None
    path = Path(spec)
    if path.is_dir():
        for suffix in (".onnx", ".zip"):
            candidate = path / f"{task}{suffix}"
            if candidate.is_file():
                return candidate
        raise FileNotFoundError(f"policy directory {path} has no {task}.onnx or {task}.zip")
    if path.suffix not in (".onnx", ".zip"):
        raise ValueError(f"policy must be 'scripted', a .onnx or .zip file, or a directory of them; got {spec!r}")
    if not path.is_file():
        raise FileNotFoundError(f"policy file not found: {path}")
    return path


def policy_label(spec: str) -> str:
    if spec == "scripted":
        return "scripted"
    p = Path(spec)
    return f"{p.parent.name}/{p.name}" if p.is_file() else p.name or str(p)


def load_policy(spec: str, task: str, field_name: str = CHALLENGE_FIELD) -> Policy:
    """A policy object for ``task`` from a spec (see ``resolve_policy_path``)."""
    task = canonical_task(task)
    path = resolve_policy_path(spec, task)
    if path is None:
        from perception.field import get_field
        from policies.scripted import ScriptedParams, make_scripted_policy

        return make_scripted_policy(task, ScriptedParams(field=get_field(field_name)))
    if path.suffix == ".onnx":
        from perception.field import get_field
        from policies.loader import load_onnx_policy

        return load_onnx_policy(path, field=get_field(field_name), task=task)
    from policies.sb3_policy import SB3Policy

    return SB3Policy(path)


# ---------------------------------------------------------------------------------------------- trials
@dataclass(frozen=True)
class TrialResult:
    """One trial: ``time_s`` is the elapsed time at the end (at success, if it succeeded), s;
    ``distance_m`` the final distance to the target (move_to_point; None in the other tasks)."""

    task: str
    seed: int
    success: bool
    time_s: float
    points: float
    outcome: str
    steps: int
    max_points: float | None = None
    scenario: str | None = None
    distance_m: float | None = None
    pose_steps: int = 0
    """Observations of the trial (the reset's and each step's)."""
    pose_errors_m: tuple[float, ...] = ()
    """Position error (m) of the known belief's best hypothesis at each observation where it was known."""
    heading_errors_deg: tuple[float, ...] = ()
    """Its heading error (degrees, absolute), at the same observations."""


def _failure_reason(info: dict[str, Any], terminated: bool, truncated: bool) -> str:
    failure = info.get("failure")
    if isinstance(failure, str) and failure:
        return failure
    if failure:
        return "failure"
    if truncated:
        return "timeout"
    return "terminated"


def load_noise_model(path: str | Path):
    """A ``NoiseModel`` from a JSON file in the format of ``ssl_blackout_env/noise_model.json``."""
    from ssl_blackout_env.sensor import NoiseModel

    path = Path(path)
    if not path.is_file():
        raise FileNotFoundError(f"noise model file not found: {path}")
    try:
        values = json.loads(path.read_text())
    except json.JSONDecodeError as exc:
        raise ValueError(f"{path}: not a JSON noise model: {exc}") from None
    if not isinstance(values, dict):
        raise ValueError(f"{path}: expected a JSON object of NoiseModel fields")
    return NoiseModel.from_dict(values)


def make_env(task: str, obs_mode: str, field_name: str, noise: bool | None = None, noise_model: str | None = None,
             reward=None, rules: str | None = None, early_end: bool = False):
    """The env of ``task``; ``noise`` switches the observation noise (None: the env's default),
    ``noise_model`` names a noise-model JSON file to use instead of the shipped one, ``reward`` (a
    ``ssl_blackout_env.tasks.RewardConfig``) replaces the default reward weights, ``rules`` is the rules
    edition (None: the field's) and ``early_end`` the training option of the old early ends (not the rules)."""
    import gymnasium as gym

    import ssl_blackout_env  # noqa: F401  (registers the ids)
    from ssl_blackout_env import ENV_IDS as TASK_OF_ID
    from ssl_blackout_env.tasks import TASKS

    kwargs: dict[str, Any] = {"obs_mode": obs_mode, "field": field_name, "rules": rules}
    if early_end:
        kwargs["early_end"] = True
    if reward is not None:
        kwargs["task"] = TASKS[TASK_OF_ID[ENV_IDS[task]]](reward=reward)
    if noise_model is not None:
        model = load_noise_model(noise_model)
        kwargs["noise"] = model if noise is None or noise else type(model)(enabled=False)
    elif noise is not None:
        kwargs["noise"] = noise
    return gym.make(ENV_IDS[task], **kwargs)


def pose_error(belief, truth: Sequence[float]) -> tuple[float, float] | None:
    """(position error m, absolute heading error deg) of ``belief``'s best hypothesis (a
    ``perception.pose_belief.PoseBelief``) against the true pose ``truth`` (x, y, theta; the same attack
    frame); None when there is no belief or it is not ``known``."""
    if belief is None or not belief.known:
        return None
    best = belief.best
    d = best.theta - truth[2]
    return math.hypot(best.x - truth[0], best.y - truth[1]), abs(math.degrees(math.atan2(math.sin(d), math.cos(d))))


def run_trial(env, policy: Policy, task: str, seed: int, scenario: dict | None = None) -> TrialResult:
    """Run one trial of ``policy`` in ``env`` reset with ``seed`` (and from ``scenario``, a scenario file's
    entry, if given)."""
    obs, info = env.reset(seed=seed, options=None if scenario is None else {"scenario": scenario})
    policy.reset()
    base = env.unwrapped
    errors: list[tuple[float, float]] = []

    def record() -> None:
        e = pose_error(getattr(base.observation_type, "belief", None), base.true_pose_attack())
        if e is not None:
            errors.append(e)

    record()
    steps = 0
    terminated = truncated = False
    while True:
        action = policy(obs)
        obs, _, terminated, truncated, info = env.step(action)
        steps += 1
        record()
        if terminated or truncated:
            break
    success = bool(info.get("success", False))
    outcome = "success" if success else _failure_reason(info, terminated, truncated)
    return TrialResult(
        task=task,
        seed=int(seed),
        success=success,
        time_s=float(info.get("elapsed", float("nan"))),
        points=float(info.get("points", 0.0)),
        outcome=outcome,
        steps=steps,
        max_points=info.get("max_points"),
        scenario=None if scenario is None else scenario.get("name"),
        distance_m=None if info.get("distance") is None else float(info["distance"]),
        pose_steps=steps + 1,
        pose_errors_m=tuple(round(e[0], 5) for e in errors),
        heading_errors_deg=tuple(round(e[1], 4) for e in errors),
    )


@dataclass(frozen=True)
class _Job:
    spec: str
    task: str
    seed: int
    obs_mode: str
    field_name: str
    noise: bool | None
    noise_model: str | None = None
    rules: str | None = None
    scenario: dict | None = None


_WORKER_CACHE: dict[tuple, tuple[Any, Policy]] = {}


def _run_job(job: _Job) -> TrialResult:
    key = (job.spec, job.task, job.obs_mode, job.field_name, job.noise, job.noise_model, job.rules)
    if key not in _WORKER_CACHE:
        _WORKER_CACHE.clear()
        env = make_env(job.task, job.obs_mode, job.field_name, job.noise, job.noise_model, rules=job.rules)
        _WORKER_CACHE[key] = (env, load_policy(job.spec, job.task, job.field_name))
    env, policy = _WORKER_CACHE[key]
    return run_trial(env, policy, job.task, job.seed, job.scenario)


def _worker_init() -> None:
    os.environ.setdefault("OMP_NUM_THREADS", "1")
    try:
        import torch

        torch.set_num_threads(1)
    except ImportError:
        pass


# ---------------------------------------------------------------------------------------------- summary
def summarise(results: Sequence[TrialResult]) -> dict[str, Any]:
    """Statistics of one task's trials (see the module docstring)."""
    n = len(results)
    k = sum(r.success for r in results)
    times = np.array([r.time_s for r in results if r.success], dtype=float)
    points = np.array([r.points for r in results], dtype=float)
    lo, hi = wilson_interval(k, n)
    reasons = Counter(r.outcome for r in results if not r.success)
    max_points = next((r.max_points for r in results if r.max_points is not None), None)
    return {
        "episodes": n,
        "successes": k,
        "success_rate": k / n if n else 0.0,
        "ci95": [lo, hi],
        "median_time_s": float(np.median(times)) if times.size else None,
        "p90_time_s": float(np.percentile(times, 90)) if times.size else None,
        "mean_time_s": float(times.mean()) if times.size else None,
        "mean_points": float(points.mean()) if n else 0.0,
        "max_points": max_points,
        "points_fraction": float(points.mean()) / max_points if n and max_points else None,
        "total_points": float(points.sum()),
        "failure_reasons": dict(sorted(reasons.items(), key=lambda kv: (-kv[1], kv[0]))),
        "seeds": [r.seed for r in results],
        **_distance_summary(results),
        **_pose_summary(results),
    }


def _median_p90(values: np.ndarray) -> dict[str, float | None]:
    if not values.size:
        return {"median": None, "p90": None}
    return {"median": float(np.median(values)), "p90": float(np.percentile(values, 90))}


def _pose_summary(results: Sequence[TrialResult]) -> dict[str, Any]:
    """The pose quality of a task's trials: errors pooled over all known steps, and the share known."""
    pos = np.array([e for r in results for e in r.pose_errors_m], dtype=float)
    head = np.array([e for r in results for e in r.heading_errors_deg], dtype=float)
    steps = sum(r.pose_steps for r in results)
    return {"pose_error_m": _median_p90(pos), "heading_error_deg": _median_p90(head),
            "pose_known_share": pos.size / steps if steps else 0.0}


def trial_record(r: TrialResult) -> dict[str, Any]:
    """A trial as the report's JSON keeps it: the per-step pose errors give way to their count and median."""
    d = asdict(r)
    pos, head = d.pop("pose_errors_m"), d.pop("heading_errors_deg")
    d["pose_known_steps"] = len(pos)
    d["pose_error_median_m"] = float(np.median(pos)) if pos else None
    d["heading_error_median_deg"] = float(np.median(head)) if head else None
    return d


def _distance_summary(results: Sequence[TrialResult]) -> dict[str, Any]:
    """move_to_point: the median, 90th percentile and mean of the final distance to the target (m)."""
    d = np.array([r.distance_m for r in results if r.distance_m is not None], dtype=float)
    if not d.size:
        return {}
    return {"median_distance_m": float(np.median(d)), "p90_distance_m": float(np.percentile(d, 90)),
            "mean_distance_m": float(d.mean())}


def rank(entries: Sequence[dict[str, Any]]) -> list[dict[str, Any]]:
    """Entries (each with ``mean_points`` and ``median_time_s``) ordered by the challenge's rule: more
    points first, then the shorter time (no successful time counts as the slowest); move_to_point (entries
    with ``median_distance_m``) by the final distance first (closer is better)."""

    def key(e: dict[str, Any]) -> tuple[float, float, float]:
        t = e.get("median_time_s")
        return (float(e.get("median_distance_m", 0.0)), -float(e["mean_points"]), float("inf") if t is None else float(t))

    return sorted(entries, key=key)


@dataclass(frozen=True)
class BenchmarkConfig:
    """What to run: policy specs, tasks, trials per task, obs mode, field, first seed, processes."""

    policies: tuple[str, ...] = ("scripted",)
    tasks: tuple[str, ...] = TASK_NAMES
    episodes: int = 100
    obs_mode: str = "state"
    field_name: str = CHALLENGE_FIELD
    rules: str | None = None
    """The rules edition; None: the field's (``ssl_blackout_env.rules.default_edition``)."""
    seed: int = 0
    workers: int = 0
    """0: one process per CPU core; 1: run in this process."""
    noise: bool | None = None
    """None: the env's default noise."""
    noise_model: str | None = None
    """A noise-model JSON file instead of the shipped ``ssl_blackout_env/noise_model.json``."""

    def __post_init__(self) -> None:
        if not self.policies:
            raise ValueError("BenchmarkConfig.policies must name at least one policy")
        tasks = tuple(canonical_task(t) for t in self.tasks)
        object.__setattr__(self, "tasks", tasks)
        if not tasks:
            raise ValueError("BenchmarkConfig.tasks must name at least one task")
        if not (isinstance(self.episodes, int) and self.episodes >= 1):
            raise ValueError(f"BenchmarkConfig.episodes must be a positive integer, got {self.episodes!r}")
        if self.obs_mode not in OBS_MODES:
            raise ValueError(f"unknown obs mode {self.obs_mode!r}; choose one of {list(OBS_MODES)}")
        if not (isinstance(self.workers, int) and self.workers >= 0):
            raise ValueError(f"BenchmarkConfig.workers must be a non-negative integer, got {self.workers!r}")
        if not isinstance(self.seed, int) or self.seed < 0:
            raise ValueError(f"BenchmarkConfig.seed must be a non-negative integer, got {self.seed!r}")
        from perception.field import get_field

        field = get_field(self.field_name)
        if self.rules is not None:
            from ssl_blackout_env.rules import rules_for

            for task in tasks:
                rules_for(self.rules, _ENV_TASK[task])
        from ssl_blackout_env.rules import default_edition

        for task in tasks:
            default_edition(field, _ENV_TASK[task])
        if self.noise_model is not None:
            load_noise_model(self.noise_model)
        for spec in self.policies:  # fail early on missing files and on a model of another task
            for task in tasks:
                path = resolve_policy_path(spec, task)
                if path is not None and path.suffix == ".onnx":
                    from policies.onnx_policy import OnnxNetwork, PolicyFileError, check_task

                    try:
                        network = OnnxNetwork(path)
                    except PolicyFileError:
                        continue  # an unreadable file fails in its trials, which name it
                    check_task(network, task)


def run_benchmark(
    config: BenchmarkConfig,
    progress: bool = True,
    on_result: Callable[[TrialResult], None] | None = None,
) -> dict[str, Any]:
    """Run every policy x task of ``config``; returns the report (see ``write_report`` for its files)."""
    jobs = trial_jobs(config)
    results: dict[tuple[str, str], list[TrialResult]] = {}

    def collect(job: _Job, res: TrialResult) -> None:
        results.setdefault((job.spec, job.task), []).append(res)
        if on_result is not None:
            on_result(res)

    _run_jobs(jobs, config.workers, config.episodes, progress, collect)
    return build_report(config, results)


def trial_jobs(config: BenchmarkConfig) -> list[_Job]:
    """The trials of ``config``, policy by policy, task by task, seed by seed."""
    return [
        _Job(spec, task, config.seed + i, config.obs_mode, config.field_name, config.noise, config.noise_model,
             config.rules)
        for spec in config.policies
        for task in config.tasks
        for i in range(config.episodes)
    ]


def build_report(config: BenchmarkConfig, results: dict[tuple[str, str], list[TrialResult]]) -> dict[str, Any]:
    """The report of ``config`` from its trial results, keyed by (policy spec, task), in any order."""
    from perception.field import get_field
    from ssl_blackout_env.rules import default_edition

    field = get_field(config.field_name)
    report: dict[str, Any] = {
        "config": {
            "policies": list(config.policies),
            "tasks": list(config.tasks),
            "episodes": config.episodes,
            "obs_mode": config.obs_mode,
            "field": config.field_name,
            "rules": {t: config.rules or default_edition(field, _ENV_TASK[t]) for t in config.tasks},
            "seed": config.seed,
            "noise": config.noise,
            "noise_model": config.noise_model,
        },
        "results": {},
        "trials": {},
        "ranking": {},
    }
    for spec in config.policies:
        label = policy_label(spec)
        report["results"][label] = {}
        report["trials"][label] = {}
        for task in config.tasks:
            trials = sorted(results.get((spec, task), []), key=lambda r: r.seed)
            report["results"][label][task] = summarise(trials)
            report["trials"][label][task] = [trial_record(r) for r in trials]
    for task in config.tasks:
        entries = [{"policy": label, **report["results"][label][task]} for label in report["results"]]
        report["ranking"][task] = [e["policy"] for e in rank(entries)]
    return report


def _run_jobs(jobs: list[_Job], workers: int, per_group: int, progress: bool,
              collect: Callable[[_Job, TrialResult], None]) -> None:
    """Run ``jobs`` (in worker processes unless ``workers`` is 1), calling ``collect`` with each result."""
    workers = workers or (os.cpu_count() or 1)
    workers = min(workers, len(jobs))
    bar = None
    if progress:
        from tqdm import tqdm

        bar = tqdm(total=len(jobs), desc="trials", unit="trial", dynamic_ncols=True)
    try:
        if workers <= 1:
            for job in jobs:
                collect(job, _run_job(job))
                if bar is not None:
                    bar.update(1)
        else:
            ctx = mp.get_context("spawn")
            with ctx.Pool(workers, initializer=_worker_init) as pool:
                # Keep one policy x task per worker chunk so the env and policy are built once per chunk.
                chunk = max(1, min(16, per_group // (2 * workers) or 1))
                for job, res in zip(jobs, pool.imap(_run_job, jobs, chunksize=chunk)):
                    collect(job, res)
                    if bar is not None:
                        bar.update(1)
    finally:
        if bar is not None:
            bar.close()
        _WORKER_CACHE.clear()


# ---------------------------------------------------------------------------------------------- scenarios
def run_scenarios(spec: str, path: "str | Path", repeats: int = 3, obs_mode: str = "state", seed: int = 0,
                  workers: int = 0, noise: bool | None = None, noise_model: str | None = None,
                  progress: bool = True) -> dict[str, Any]:
    """Run every scenario of the file at ``path`` ``repeats`` times with policy ``spec`` (repeat ``i`` resets
    with ``seed + i``: the seed varies the sensor noise, not the start). The whole file is validated first.

    Returns ``{"scenarios": [{"name", "task", "trials", "mean_points", "max_points", "success_rate",
    "median_time_s"}, ...], "stages": {task: {"trials", "total_points", "mean_points", "max_points"}}}``
    (``max_points``: the most points one trial can earn; a stage's total is what the competition ranks by)
    plus ``"config"``."""
    from ssl_blackout_env.scenarios import load_scenarios

    if not (isinstance(repeats, int) and repeats >= 1):
        raise ValueError(f"repeats must be a positive integer, got {repeats!r}")
    if obs_mode not in OBS_MODES:
        raise ValueError(f"unknown obs mode {obs_mode!r}; choose one of {list(OBS_MODES)}")
    sf = load_scenarios(path)
    for task in sf.tasks():
        resolve_policy_path(spec, task)
    jobs = [
        _Job(spec, s.task, seed + i, obs_mode, sf.field_spec, noise, noise_model, sf.edition(s.task), entry)
        for s, entry in zip(sf.scenarios, sf.entries)
        for i in range(repeats)
    ]
    per_scenario: dict[str, list[TrialResult]] = {}

    def collect(job: _Job, res: TrialResult) -> None:
        per_scenario.setdefault(job.scenario["name"], []).append(res)

    _run_jobs(jobs, workers, repeats, progress, collect)
    rows = []
    for s in sf.scenarios:
        trials = per_scenario[s.name]
        summary = summarise(trials)
        rows.append({"name": s.name, "task": s.task, "trials": summary["episodes"],
                     "mean_points": summary["mean_points"], "max_points": summary["max_points"],
                     "success_rate": summary["success_rate"], "median_time_s": summary["median_time_s"]})
    stages: dict[str, dict[str, Any]] = {}
    for task in sf.tasks():
        trials = [r for s in sf.scenarios if s.task == task for r in per_scenario[s.name]]
        total = float(sum(r.points for r in trials))
        stages[task] = {"trials": len(trials), "total_points": total, "mean_points": total / len(trials),
                        "max_points": next((r.max_points for r in trials if r.max_points is not None), None)}
    return {
        "config": {"policy": spec, "scenarios": sf.path, "field": sf.field.name,
                   "rules": {t: sf.edition(t) for t in sf.tasks()}, "repeats": repeats, "obs_mode": obs_mode,
                   "seed": seed},
        "scenarios": rows,
        "stages": stages,
    }


def scenarios_table(report: dict[str, Any]) -> str:
    """The scenario report as markdown: one row per scenario, then one per stage."""
    cfg = report["config"]
    lines = [f"Policy `{cfg['policy']}`, `{cfg['scenarios']}` on `{cfg['field']}`, rules "
             + ", ".join(f"{t} {e}" for t, e in cfg["rules"].items()) + f", {cfg['obs_mode']} mode.", "",
             "| scenario | task | trials | mean points (of max) | success | median time (s) |", "|---|---|---:|---:|---:|---:|"]
    for r in report["scenarios"]:
        lines.append(f"| {r['name']} | {r['task']} | {r['trials']} | {_points(r['mean_points'], r['max_points'])} "
                     f"| {100 * r['success_rate']:.0f} % | {_fmt(r['median_time_s'])} |")
    lines += ["", "| stage | trials | total points | mean points (of max) |", "|---|---:|---:|---:|"]
    for task, st in report["stages"].items():
        lines.append(f"| {task} | {st['trials']} | {st['total_points']:g} | {_points(st['mean_points'], st['max_points'])} |")
    return "\n".join(lines) + "\n"


def _points(mean: float, most: float | None) -> str:
    return f"{mean:.2f}" if not most else f"{mean:.2f} / {most:g} ({100 * mean / most:.0f} %)"


# ---------------------------------------------------------------------------------------------- output
def _fmt(v: float | None, digits: int = 1) -> str:
    return "-" if v is None else f"{v:.{digits}f}"


def pose_cells(s: dict[str, Any]) -> str:
    """The three pose-quality cells of a task summary: position error, heading error (median / p90) and the
    share of steps known ("-" for an error without a known step)."""
    pos, head = s.get("pose_error_m") or {}, s.get("heading_error_deg") or {}
    cell = lambda e, d: "-" if e.get("median") is None else f"{e['median']:.{d}f} / {e['p90']:.{d}f}"  # noqa: E731
    return f"{cell(pos, 3)} | {cell(head, 1)} | {100 * s.get('pose_known_share', 0.0):.0f} %"


def markdown_table(report: dict[str, Any]) -> str:
    """One row per policy x task: mean points (of the maximum), success rate (95 % CI), median / p90 time,
    median / p90 final distance to the target (move_to_point), pose error, heading error (median / p90 over
    the known steps) and the share known, failures."""
    mode = report["config"]["obs_mode"]
    lines = [
        "| policy | task | rules | obs mode | mean points (of max) | success | 95 % CI | median time (s) | p90 time (s) "
        "| final distance median / p90 (m) | pose error median / p90 (m) | heading error median / p90 (deg) "
        "| pose known | failures |",
        "|---|---|---|---|---|---|---|---|---|---|---|---|---|---|",
    ]
    for task in report["config"]["tasks"]:
        for label in report["ranking"][task]:
            s = report["results"][label][task]
            lo, hi = s["ci95"]
            failures = ", ".join(f"{k} {v}" for k, v in s["failure_reasons"].items()) or "-"
            rules = report["config"].get("rules", {}).get(task, "-")
            distance = "-"
            if "median_distance_m" in s:
                distance = f"{s['median_distance_m']:.3f} / {s['p90_distance_m']:.3f}"
            lines.append(
                f"| {label} | {task} | {rules} | {mode} | {_points(s['mean_points'], s.get('max_points'))} "
                f"| {100 * s['success_rate']:.0f} % ({s['successes']}/{s['episodes']}) "
                f"| {100 * lo:.0f}-{100 * hi:.0f} % | {_fmt(s['median_time_s'])} | {_fmt(s['p90_time_s'])} "
                f"| {distance} | {pose_cells(s)} | {failures} |"
            )
    return "\n".join(lines) + "\n"


def plot_success_vs_time(report: dict[str, Any], path: Path, max_time: float = 60.0) -> None:
    """Fraction of trials succeeded by time t, one curve per policy x task (matplotlib Agg)."""
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    fig, ax = plt.subplots(figsize=(7, 4.5))
    t = np.linspace(0.0, max_time, 601)
    for label, per_task in report["trials"].items():
        for task, trials in per_task.items():
            if not trials:
                continue
            times = np.array([r["time_s"] for r in trials if r["success"]])
            frac = (times[None, :] <= t[:, None]).sum(axis=1) / len(trials)
            ax.step(t, frac, where="post", label=f"{label} / {task}")
    ax.set_xlabel("time (s)")
    ax.set_ylabel("fraction of trials succeeded")
    ax.set_ylim(0, 1.02)
    ax.set_xlim(0, max_time)
    ax.grid(alpha=0.3)
    ax.set_title(f"success vs time ({report['config']['obs_mode']} mode)")
    ax.legend(fontsize=8, loc="lower right")
    fig.tight_layout()
    fig.savefig(path, dpi=120)
    plt.close(fig)


def write_report(report: dict[str, Any], out_dir: Path) -> dict[str, Path]:
    """Write ``benchmark.json``, ``benchmark.md`` and ``success_vs_time.png`` into ``out_dir``."""
    out_dir = Path(out_dir)
    out_dir.mkdir(parents=True, exist_ok=True)
    paths = {
        "json": out_dir / "benchmark.json",
        "markdown": out_dir / "benchmark.md",
        "plot": out_dir / "success_vs_time.png",
    }
    paths["json"].write_text(json.dumps(report, indent=2) + "\n")
    paths["markdown"].write_text(markdown_table(report))
    plot_success_vs_time(report, paths["plot"])
    return paths


def expand_tasks(task: str, rules: str | None = None) -> tuple[str, ...]:
    """``"all"``: every task (with ``rules``: those the edition has a stage of); else the one task."""
    if task != "all":
        return (canonical_task(task),)
    if rules is None:
        return TASK_NAMES
    from ssl_blackout_env.rules import STAGES, check_edition

    return tuple(t for t in TASK_NAMES if _ENV_TASK[t] in STAGES[check_edition(rules)])
