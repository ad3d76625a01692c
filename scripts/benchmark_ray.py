"""Benchmark throughput (trials/s): the multiprocessing path against Ray, on this machine.

    python scripts/benchmark_ray.py --episodes 100 --workers 2 --repeats 2

Runs the same scripted benchmark (``--episodes`` trials of each task, state mode) with
``run_benchmark(workers=W)`` and with ``run_benchmark_ray`` on a local Ray of W CPUs, alternating, and
prints trials/s of each, wall time from the call to the report (the pool's or Ray's start included), and
Ray's rate without its start. Then, unless ``--no-cluster``, a simulated cluster
(``ray.cluster_utils.Cluster``, each node ``--node-cpus`` CPUs on this machine): the same trials on the head
node alone and on the head plus one worker node. Also checks that every run's trials equal the first's.
"""

from __future__ import annotations

import argparse
import sys
import time
from pathlib import Path

ROOT = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(ROOT))

from policies.benchmark import BenchmarkConfig, run_benchmark  # noqa: E402
from policies.scripted import TASK_NAMES  # noqa: E402


def _timed_ray(config: BenchmarkConfig, address: str | None = None, num_cpus: int | None = None):
    import ray

    from policies.ray_benchmark import connect, run_benchmark_ray

    t0 = time.perf_counter()
    if address is None:
        connect(None, num_cpus=num_cpus)
    else:
        ray.init(address=address, logging_level="WARNING")
    t_up = time.perf_counter()
    report = run_benchmark_ray(config, progress=False)
    t1 = time.perf_counter()
    ray.shutdown()
    return report, t1 - t0, t1 - t_up


def main(argv: list[str] | None = None) -> int:
    parser = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    parser.add_argument("--episodes", type=int, default=100, help="trials per task")
    parser.add_argument("--tasks", nargs="+", default=list(TASK_NAMES))
    parser.add_argument("--workers", type=int, default=2, help="processes / local Ray CPUs")
    parser.add_argument("--repeats", type=int, default=2)
    parser.add_argument("--node-cpus", type=int, default=1, help="CPUs of each simulated cluster node")
    parser.add_argument("--no-cluster", action="store_true")
    args = parser.parse_args(argv)

    config = BenchmarkConfig(tasks=tuple(args.tasks), episodes=args.episodes, workers=args.workers)
    n = len(config.tasks) * config.episodes
    reference = None
    rows = []

    def check(report) -> None:
        nonlocal reference
        if reference is None:
            reference = report["trials"]
        elif report["trials"] != reference:
            raise SystemExit("trials differ between runs")

    print(f"{n} trials ({', '.join(config.tasks)}; {config.episodes} each), {args.workers} workers / CPUs")
    mp_rates, ray_rates, ray_steady = [], [], []
    for r in range(args.repeats):
        t0 = time.perf_counter()
        report = run_benchmark(config, progress=False)
        wall = time.perf_counter() - t0
        check(report)
        mp_rates.append(n / wall)
        rows.append(f"  run {r + 1}  multiprocessing --workers {args.workers}: {wall:6.1f} s  {n / wall:5.2f} trials/s")
        report, wall, steady = _timed_ray(config, num_cpus=args.workers)
        check(report)
        ray_rates.append(n / wall)
        ray_steady.append(n / steady)
        rows.append(f"  run {r + 1}  ray local (num_cpus={args.workers}):       {wall:6.1f} s  {n / wall:5.2f} trials/s"
                    f"  ({n / steady:5.2f} trials/s without Ray's {wall - steady:.1f} s start)")
    print("\n".join(rows))
    mp_best, ray_best = max(mp_rates), max(ray_rates)
    print(f"best: multiprocessing {mp_best:.2f} trials/s, ray local {ray_best:.2f} trials/s "
          f"({100 * ray_best / mp_best:.0f} %; without Ray's start {100 * max(ray_steady) / mp_best:.0f} %)")

    if not args.no_cluster:
        from ray.cluster_utils import Cluster

        for nodes in (1, 2):
            cluster = Cluster(initialize_head=True, head_node_args={"num_cpus": args.node_cpus})
            for _ in range(nodes - 1):
                cluster.add_node(num_cpus=args.node_cpus)
            cluster.wait_for_nodes()
            try:
                report, wall, steady = _timed_ray(config, address=cluster.address)
            finally:
                cluster.shutdown()
            check(report)
            print(f"simulated cluster, {nodes} node(s) x {args.node_cpus} CPU: {n / steady:5.2f} trials/s "
                  f"({steady:.1f} s after connecting)")
    print("trials identical in every run: yes")
    return 0


if __name__ == "__main__":
    sys.exit(main())
