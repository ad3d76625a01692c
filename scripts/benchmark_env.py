"""Speed of the environments: env steps per second, reset time and render FPS, printed as a table.

Run on one core: ``taskset -c 0 python scripts/benchmark_env.py``. Random actions (drawn beforehand) from a
fixed seed; episodes reset when they end. Each number is the best of ``--repeats`` runs (wall clock), since
other processes on a shared machine only ever slow a run down; the CPU-time rate is printed beside it.
"""

from __future__ import annotations

import argparse
import os
import platform
import time

import gymnasium as gym
import numpy as np

import ssl_blackout_env


def _steps(env, actions: np.ndarray) -> tuple[float, float]:
    env.reset(seed=0)
    w0, c0 = time.perf_counter(), time.process_time()
    for a in actions:
        _, _, terminated, truncated, _ = env.step(a)
        if terminated or truncated:
            env.reset()
    return time.perf_counter() - w0, time.process_time() - c0


def bench_steps(env_id: str, n: int, repeats: int, wrapped: bool, **kwargs) -> tuple[float, float]:
    env = gym.make(env_id, **kwargs)
    if not wrapped:
        env = env.unwrapped
    actions = np.random.default_rng(0).uniform(-1, 1, (n, 5)).astype(np.float32)
    _steps(env, actions[: min(n, 2000)])  # warm up
    runs = [_steps(env, actions) for _ in range(repeats)]
    wall = min(r[0] for r in runs)
    cpu = min(r[1] for r in runs)
    return n / wall, n / max(cpu, 1e-9)


def bench_reset(env_id: str, n: int, repeats: int) -> float:
    env = gym.make(env_id)
    env.reset(seed=0)
    best = float("inf")
    for _ in range(repeats):
        t = time.perf_counter()
        for i in range(n):
            env.reset(seed=i)
        best = min(best, (time.perf_counter() - t) / n)
    return best * 1e3


def bench_render(env_id: str, n: int, repeats: int, mode: str) -> float | None:
    env = gym.make(env_id, render_mode=mode)
    env.reset(seed=0)
    try:
        env.render()
    except RuntimeError:
        return None  # the onboard renderer is not installed
    best = float("inf")
    for _ in range(repeats):
        t = time.perf_counter()
        for _ in range(n):
            env.step(env.action_space.sample())
            env.render()
        best = min(best, time.perf_counter() - t)
    return n / best


def main(argv: list[str] | None = None) -> int:
    p = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    p.add_argument("--steps", type=int, default=20000, help="env steps per run (default 20000)")
    p.add_argument("--repeats", type=int, default=3, help="runs per number, the best is kept (default 3)")
    p.add_argument("--renders", type=int, default=200, help="frames per render run (default 200)")
    p.add_argument("--ids", nargs="*", default=list(ssl_blackout_env.ENV_IDS), help="env ids (default: all)")
    p.add_argument("--physics-hz", type=float, nargs="*", default=[None], help="also measure these substep rates")
    p.add_argument("--onboard", action="store_true", help="also time render_mode='rgb_array_onboard'")
    args = p.parse_args(argv)
    if args.steps < 1 or args.repeats < 1:
        raise SystemExit("--steps and --repeats must be positive")
    cores = sorted(os.sched_getaffinity(0)) if hasattr(os, "sched_getaffinity") else "?"
    print(f"python {platform.python_version()}, {platform.processor() or platform.machine()}, cores allowed: {cores}, "
          f"load average {os.getloadavg()[0]:.2f}" if hasattr(os, "getloadavg") else "")
    header = (f"{'env id':34s} {'physics_hz':>10s} {'steps/s (make)':>15s} {'cpu-time':>9s} {'steps/s (raw)':>14s} "
              f"{'reset ms':>9s} {'render FPS':>10s}")
    if args.onboard:
        header += f" {'onboard FPS':>11s}"
    print(header)
    print("-" * len(header))
    for env_id in args.ids:
        for hz in args.physics_hz:
            kwargs = {} if hz is None else {"physics_hz": hz}
            shown_hz = hz if hz is not None else gym.make(env_id).unwrapped.physics.physics_hz
            made, made_cpu = bench_steps(env_id, args.steps, args.repeats, True, **kwargs)
            raw, _ = bench_steps(env_id, args.steps, args.repeats, False, **kwargs)
            reset_ms = bench_reset(env_id, 200, args.repeats)
            fps = bench_render(env_id, args.renders, args.repeats, "rgb_array")
            line = (f"{env_id:34s} {shown_hz:>10.0f} {made:>15,.0f} {made_cpu:>9,.0f} {raw:>14,.0f} {reset_ms:>9.3f} "
                    f"{fps:>10.0f}")
            if args.onboard:
                ofps = bench_render(env_id, max(20, args.renders // 10), 1, "rgb_array_onboard")
                line += f" {ofps:>11.1f}" if ofps is not None else f" {'n/a':>11s}"
            print(line, flush=True)
    print("steps/s (make): gym.make(id) with its wrappers (TimeLimit, OrderEnforcing, PassiveEnvChecker); "
          "raw: env.unwrapped; state observation mode, random actions.")
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
