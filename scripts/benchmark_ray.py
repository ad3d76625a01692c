"""Benchmark throughput (trials/s): the multiprocessing path against Ray, on this machine.

    python scripts/benchmark_ray.py --episodes 100 --workers 2 --repeats 2

Runs the same scripted benchmark (``--episodes`` trials of each task, state mode) with
``run_benchmark(workers=W)`` and with ``run_benchmark_ray`` on a local Ray of W CPUs, alternating, and
prints trials/s of each (wall time from the call to the report, the pool's or Ray's start included) and
trials per CPU-second (every process of the run counted, read from /proc: on a shared machine the wall
time depends on the other load, the CPU time much less). Then, unless ``--no-cluster``, a simulated cluster
(``ray.cluster_utils.Cluster``, each node ``--node-cpus`` CPUs on this machine): the same trials on the head
node alone and on the head plus one worker node. Also checks that every run's trials equal the first's.
"""

from __future__ import annotations

import argparse
import os
import sys
import time
from pathlib import Path

ROOT = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(ROOT))

from policies.benchmark import BenchmarkConfig, run_benchmark  # noqa: E402
from policies.scripted import TASK_NAMES  # noqa: E402


def _cpu_seconds() -> float:
    """CPU time (user + system, s) of this process, its finished children and every live descendant."""
    tick = os.sysconf("SC_CLK_TCK")
    parent, times = {}, {}
    for entry in Path("/proc").iterdir():
        if not entry.name.isdigit():
            continue
        try:
            fields = (entry / "stat").read_text().rsplit(")", 1)[1].split()
        except OSError:
            continue
        parent[int(entry.name)] = int(fields[1])
        times[int(entry.name)] = sum(int(v) for v in fields[11:15]) / tick  # utime stime cutime cstime
    me, total = os.getpid(), 0.0
    for pid in times:
        p = pid
        while p in parent and p != me:
            p = parent[p]
        if p == me:
            total += times[pid]
    return total


def _timed_ray(config: BenchmarkConfig, address: str | None = None, num_cpus: int | None = None):
    """The report, wall time, wall time after connecting, CPU seconds (Ray's processes included)."""
    import ray

    from policies.ray_benchmark import connect, run_benchmark_ray

    cpu0, t0 = _cpu_seconds(), time.perf_counter()
    if address is None:
        connect(None, num_cpus=num_cpus)
    else:
        ray.init(address=address, logging_level="WARNING")
    t_up = time.perf_counter()
    report = run_benchmark_ray(config, progress=False)
    t1 = time.perf_counter()
    cpu = _cpu_seconds() - cpu0  # before the shutdown: Ray's processes are alive and counted
    ray.shutdown()
    return report, t1 - t0, t1 - t_up, cpu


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

    def check(report) -> None:
        nonlocal reference
        if reference is None:
            reference = report["trials"]
        elif report["trials"] != reference:
            raise SystemExit("trials differ between runs")

    print(f"{n} trials ({', '.join(config.tasks)}; {config.episodes} each), {args.workers} workers / CPUs")
    print("wall: from the call to the report; CPU: user + system of every process of the run (the pool's workers,\n"
          "Ray's workers, raylet and GCS), so trials per CPU-second do not depend on what else the machine runs")
    best: dict[str, list[float]] = {"mp": [], "ray": [], "mp_cpu": [], "ray_cpu": []}
    for r in range(args.repeats):
        cpu0, t0 = _cpu_seconds(), time.perf_counter()
        report = run_benchmark(config, progress=False)
        wall, cpu = time.perf_counter() - t0, _cpu_seconds() - cpu0
        check(report)
        best["mp"].append(n / wall)
        best["mp_cpu"].append(n / cpu)
        print(f"  run {r + 1}  multiprocessing --workers {args.workers}: {wall:6.1f} s  {n / wall:5.2f} trials/s  "
              f"{cpu:6.1f} CPU-s  {n / cpu:5.2f} trials/CPU-s", flush=True)
        report, wall, steady, cpu = _timed_ray(config, num_cpus=args.workers)
        check(report)
        best["ray"].append(n / wall)
        best["ray_cpu"].append(n / cpu)
        print(f"  run {r + 1}  ray local (num_cpus={args.workers}):       {wall:6.1f} s  {n / wall:5.2f} trials/s  "
              f"{cpu:6.1f} CPU-s  {n / cpu:5.2f} trials/CPU-s  (Ray's start {wall - steady:.1f} s)", flush=True)
    print(f"load average now: {', '.join(f'{v:.1f}' for v in os.getloadavg())}")
    print(f"best of {args.repeats}: multiprocessing {max(best['mp']):.2f} trials/s, {max(best['mp_cpu']):.2f} trials/CPU-s; "
          f"ray local {max(best['ray']):.2f} trials/s, {max(best['ray_cpu']):.2f} trials/CPU-s")
    print(f"ray / multiprocessing: {100 * max(best['ray']) / max(best['mp']):.0f} % by wall time, "
          f"{100 * max(best['ray_cpu']) / max(best['mp_cpu']):.0f} % by CPU time")

    if not args.no_cluster:
        from ray.cluster_utils import Cluster

        for nodes in (1, 2):
            cluster = Cluster(initialize_head=True, head_node_args={"num_cpus": args.node_cpus,
                                                                    "include_dashboard": False})
            for _ in range(nodes - 1):
                cluster.add_node(num_cpus=args.node_cpus)
            cluster.wait_for_nodes()
            try:
                report, wall, steady, cpu = _timed_ray(config, address=cluster.address)
            finally:
                cluster.shutdown()
            check(report)
            print(f"simulated cluster, {nodes} node(s) x {args.node_cpus} CPU: {n / steady:5.2f} trials/s "
                  f"({steady:.1f} s after connecting), {n / cpu:5.2f} trials/CPU-s "
                  f"(load average {os.getloadavg()[0]:.1f})", flush=True)
    print("trials identical in every run: yes")
    return 0


if __name__ == "__main__":
    sys.exit(main())
