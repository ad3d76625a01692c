"""Frames per second of the onboard camera renderer.

Renders a fixed set of random scenes (ego anywhere on the field, the ball usually in front of it, a few
other robots) at 640x480 and at the RL resolution 160x120, with and without domain randomisation, and
prints wall-clock and CPU-time frames per second. Run it on one core:

    taskset -c 0 python scripts/benchmark_camera.py
"""

from __future__ import annotations

import argparse
import math
import os
import time

import numpy as np

from perception.camera import DEFAULT_CAMERA, CameraModel
from perception.field import get_field
from ssl_blackout_env.onboard import DomainRandomization, OnboardRenderer, RenderConfig
from ssl_blackout_env.scene import Scene


def random_scenes(n: int, robots: int, field_name: str, seed: int) -> list[Scene]:
    rng = np.random.default_rng(seed)
    fg = get_field(field_name)
    scenes = []
    for _ in range(n):
        ego = np.array([rng.uniform(-fg.half_length, fg.half_length), rng.uniform(-fg.half_width, fg.half_width), rng.uniform(-math.pi, math.pi)])
        d, a = rng.uniform(0.3, 3.5), rng.normal(0.0, 0.4)
        ball = np.array([ego[0] + d * math.cos(ego[2] + a), ego[1] + d * math.sin(ego[2] + a), 0.0215])
        others: list[np.ndarray] = []
        while len(others) < robots:
            p = np.array([rng.uniform(-fg.half_length, fg.half_length), rng.uniform(-fg.half_width, fg.half_width), rng.uniform(-math.pi, math.pi)])
            if all(np.hypot(*(p[:2] - q[:2])) > 0.2 for q in [ego, *others]) and np.hypot(*(p[:2] - ball[:2])) > 0.12:
                others.append(p)
        scenes.append(Scene(ego=ego, ball=ball, robots=tuple(others), field=fg))
    return scenes


def measure(renderer: OnboardRenderer, scenes: list[Scene], seed: int) -> tuple[float, float]:
    rng = np.random.default_rng(seed)
    for s in scenes[:10]:
        renderer.render(s, rng)  # warm-up: caches, maps
    t_wall, t_cpu = time.perf_counter(), time.process_time()
    for s in scenes:
        renderer.render(s, rng)
    wall, cpu = time.perf_counter() - t_wall, time.process_time() - t_cpu
    return len(scenes) / wall, len(scenes) / cpu


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    parser.add_argument("--frames", type=int, default=1000, help="frames per configuration (default 1000)")
    parser.add_argument("--robots", type=int, default=3, help="other robots in each scene (default 3)")
    parser.add_argument("--field", default="division_b")
    parser.add_argument("--seed", type=int, default=0)
    parser.add_argument("--distortion", action="store_true", help="also time a camera with lens distortion")
    args = parser.parse_args()
    if args.frames < 10:
        parser.error("--frames must be at least 10")
    scenes = random_scenes(args.frames, args.robots, args.field, args.seed)
    cams: list[tuple[str, CameraModel, int]] = [
        ("640x480", DEFAULT_CAMERA, 1),
        ("160x120", DEFAULT_CAMERA.scaled(160, 120), 1),
        ("160x120 supersample 2", DEFAULT_CAMERA.scaled(160, 120), 2),
    ]
    if args.distortion:
        dist = CameraModel(dist=np.array([-0.30, 0.10, 0.001, -0.001, -0.015]))
        cams.append(("640x480 distorted", dist, 1))
    affinity = sorted(os.sched_getaffinity(0)) if hasattr(os, "sched_getaffinity") else "?"
    print(f"onboard renderer, {args.frames} scenes, {args.robots} other robots, field {args.field}, CPUs {affinity}")
    print(f"{'camera':<24} {'randomisation':<14} {'FPS (wall)':>11} {'FPS (CPU time)':>15}")
    for name, cam, k in cams:
        for rand in (False, True):
            cfg = RenderConfig(supersample=k, randomization=DomainRandomization() if rand else None)
            wall, cpu = measure(OnboardRenderer(cam, cfg), scenes, args.seed)
            print(f"{name:<24} {'on' if rand else 'off':<14} {wall:>11.0f} {cpu:>15.0f}")


if __name__ == "__main__":
    main()
