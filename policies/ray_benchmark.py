"""The benchmark's trials as Ray tasks: ``ssl-blackout benchmark ... --ray [ADDRESS]``.

Each trial of ``policies.benchmark`` (one policy, task and seed) is one Ray task running the benchmark's own
trial function, so its result is the serial run's. The driver keeps a few tasks per CPU of the cluster in
flight (more as nodes join), takes results as they finish (the progress bar and ``on_result`` see them
then) and builds the same report as ``run_benchmark``. A task whose worker process or node dies is run again
by Ray (``max_retries``); results are keyed by (policy, task, seed), so a trial is counted once whatever
happened to its first attempt. An exception inside a trial is not retried: it stops the benchmark.

Ray is imported only here and only when called; ``pip install -e ".[ray]"`` installs it.
"""

from __future__ import annotations

import logging
import time
from typing import Any, Callable, Iterator, Sequence

from policies.benchmark import (
    BenchmarkConfig,
    TrialResult,
    _Job,
    _run_job,
    _worker_init,
    build_report,
    trial_jobs,
)

MAX_RETRIES = 3
"""Attempts after the first of a trial whose worker or node died."""
TASKS_PER_CPU = 4
"""Trials in flight per CPU of the cluster: enough that no worker waits for the driver."""

_worker_ready = False


def _trial(job: _Job) -> tuple[TrialResult, str]:
    """One trial on a Ray worker, and the id of the node it ran on."""
    global _worker_ready
    import ray

    if not _worker_ready:
        _worker_init()
        _worker_ready = True
    return _run_job(job), ray.get_runtime_context().get_node_id()


def import_ray():
    """The ``ray`` module, or a one-line error saying how to install it."""
    try:
        import ray
    except ImportError:
        raise ValueError('--ray needs Ray: pip install -e ".[ray]"') from None
    return ray


def connect(address: str | None, num_cpus: int | None = None) -> bool:
    """Start a local Ray (``address`` None or empty; ``num_cpus`` None: all cores) or connect to a cluster
    (``auto``, ``HOST:PORT``, ``ray://HOST:10001``). Returns whether this call did it (False if Ray was
    already initialised in this process, which is then used as it is)."""
    ray = import_ray()
    if ray.is_initialized():
        return False
    kwargs: dict[str, Any] = {"logging_level": logging.WARNING}
    if address:
        ray.init(address=address, **kwargs)
    else:
        ray.init(address="local", num_cpus=num_cpus, include_dashboard=False, **kwargs)
    return True


def stream_trials(jobs: Sequence[_Job], max_retries: int = MAX_RETRIES) -> Iterator[tuple[_Job, TrialResult, str]]:
    """Run ``jobs`` as Ray tasks on the connected cluster; yield (job, result, node id) as each finishes,
    every job exactly once."""
    import ray

    remote = ray.remote(num_cpus=1, max_retries=max_retries)(_trial)
    todo = list(reversed(jobs))
    in_flight: dict[Any, _Job] = {}
    window, checked = 0, 0.0
    try:
        while todo or in_flight:
            if time.monotonic() - checked > 1.0:  # nodes may join or leave
                window = max(2, TASKS_PER_CPU * int(ray.cluster_resources().get("CPU", 1)))
                checked = time.monotonic()
            while todo and len(in_flight) < window:
                job = todo.pop()
                in_flight[remote.remote(job)] = job
            done, _ = ray.wait(list(in_flight), num_returns=1)
            for ref in done:
                job = in_flight.pop(ref)
                try:
                    result, node = ray.get(ref)
                except ray.exceptions.RayError as exc:
                    raise RuntimeError(f"trial {job.spec} / {job.task} / seed {job.seed} failed: "
                                       f"{str(exc).strip().splitlines()[-1]}") from exc
                yield job, result, node
    finally:
        for ref in in_flight:
            ray.cancel(ref, force=True)


def run_benchmark_ray(
    config: BenchmarkConfig,
    address: str | None = None,
    progress: bool = True,
    on_result: Callable[[TrialResult], None] | None = None,
    max_retries: int = MAX_RETRIES,
) -> dict[str, Any]:
    """``policies.benchmark.run_benchmark`` with the trials as Ray tasks (see the module docstring). A local
    Ray started here gets ``config.workers`` CPUs (0: all cores) and is shut down at the end."""
    ray = import_ray()
    started = connect(address, num_cpus=config.workers or None)
    jobs = trial_jobs(config)
    bar = None
    if progress:
        from tqdm import tqdm

        bar = tqdm(total=len(jobs), desc="trials (ray)", unit="trial", dynamic_ncols=True)
    seen: dict[tuple[str, str, int], TrialResult] = {}
    try:
        for job, result, _ in stream_trials(jobs, max_retries):
            key = (job.spec, job.task, job.seed)
            if key in seen:
                continue
            seen[key] = result
            if on_result is not None:
                on_result(result)
            if bar is not None:
                bar.update(1)
    finally:
        if bar is not None:
            bar.close()
        if started:
            ray.shutdown()
    missing = [(j.spec, j.task, j.seed) for j in jobs if (j.spec, j.task, j.seed) not in seen]
    if missing:
        raise RuntimeError(f"{len(missing)} trials got no result, the first {missing[0]}")
    results: dict[tuple[str, str], list[TrialResult]] = {}
    for (spec, task, _), result in seen.items():
        results.setdefault((spec, task), []).append(result)
    return build_report(config, results)
