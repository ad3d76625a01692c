#!/usr/bin/env python
"""Benchmark the field-line percept (perception.field_lines.FieldLineDetector) and the state mode's landmarks
(ssl_blackout_env.sensor.IdealSensor.landmarks) on one core.

Percept: renders ``--frames`` 640x480 frames at random poses (ssl_blackout_env.synthetic_frames.random_scene,
domain randomisation on with the perception mode's pose jitter), runs the detector ``--repeats`` times over
them with OpenCV and the BLAS pools at one thread, and prints the milliseconds per frame (median, p90) and
the points per frame. Target (issue 19): <= 5 ms per frame. Accuracy on the same scenes rendered without
the pose jitter (colours, light, blur, noise, JPEG still randomised; the percept cannot know a per-frame
camera jitter): distance of each point, moved to the field with the true pose, to the nearest true line
(median, p90), the share within 3 of its sigmas + 1 cm, and the share farther than 10 cm.

State mode (``--sensor-steps`` > 0): the ideal sensor on Division B with the shipped noise model at random
poses with 0-5 other robots: microseconds per step of ``measure`` alone and of ``measure`` + ``landmarks``
(best of 5 passes, to keep other processes' load out). Target: landmarks < 100 us per step.

    OMP_NUM_THREADS=1 python scripts/bench_field_lines.py --frames 100 --repeats 3 --sensor-steps 2000
"""

from __future__ import annotations

import os

for _var in ("OMP_NUM_THREADS", "OPENBLAS_NUM_THREADS", "MKL_NUM_THREADS"):
    os.environ.setdefault(_var, "1")

import argparse  # noqa: E402
import time  # noqa: E402

import numpy as np  # noqa: E402


def main(argv: list[str] | None = None) -> dict:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[1])
    ap.add_argument("--frames", type=int, default=100)
    ap.add_argument("--repeats", type=int, default=3)
    ap.add_argument("--seed", type=int, default=0)
    ap.add_argument("--field", default="division_b")
    ap.add_argument("--sensor-steps", type=int, default=2000)
    args = ap.parse_args(argv)
    if args.frames < 1 or args.repeats < 1:
        ap.error("--frames and --repeats must be >= 1")

    import cv2

    from perception.camera import DEFAULT_CAMERA
    from perception.field import get_field
    from perception.field_lines import FieldLineDetector
    from ssl_blackout_env.onboard import DomainRandomization, OnboardRenderer, RenderConfig
    from ssl_blackout_env.perception_obs import scaled_pose_jitter
    from ssl_blackout_env.synthetic_frames import random_scene

    cv2.setNumThreads(1)
    field = get_field(args.field)
    rng = np.random.default_rng(args.seed)
    renderer = OnboardRenderer(DEFAULT_CAMERA, RenderConfig(randomization=scaled_pose_jitter(DomainRandomization(), 0.5)))
    scenes = [random_scene(rng, field) for _ in range(args.frames)]
    frames = [renderer.render(s, rng)[0] for s in scenes]
    t0 = time.perf_counter()
    detector = FieldLineDetector(DEFAULT_CAMERA)
    setup_ms = (time.perf_counter() - t0) * 1e3
    detector.detect(frames[0])  # warm-up
    times, counts = [], []
    for _ in range(args.repeats):
        for frame in frames:
            t = time.perf_counter()
            pts = detector.detect(frame)
            times.append((time.perf_counter() - t) * 1e3)
            counts.append(len(pts))
    t = np.array(times)
    out = {"frames": args.frames, "repeats": args.repeats, "median_ms": float(np.median(t)),
           "p90_ms": float(np.percentile(t, 90)), "max_ms": float(t.max()), "points_per_frame": float(np.mean(counts)),
           "setup_ms": setup_ms}
    print(f"field lines on {args.frames} rendered 640x480 frames x {args.repeats}, one thread: "
          f"median {out['median_ms']:.2f} ms, p90 {out['p90_ms']:.2f} ms, max {out['max_ms']:.2f} ms per frame; "
          f"{out['points_per_frame']:.1f} points per frame; detector setup {setup_ms:.0f} ms")
    out.update(accuracy(detector, scenes, field, args.seed))
    if args.sensor_steps > 0:
        out.update(bench_sensor(field, args.sensor_steps, args.seed))
    return out


def accuracy(detector, scenes, field, seed: int) -> dict:
    from dataclasses import replace

    from perception.camera import DEFAULT_CAMERA, robot_to_field
    from perception.field_lines import nearest_on_lines
    from ssl_blackout_env.onboard import DomainRandomization, OnboardRenderer, RenderConfig

    still = replace(DomainRandomization(), pitch_jitter_deg=0.0, roll_jitter_deg=0.0, yaw_jitter_deg=0.0,
                    height_jitter=0.0)
    renderer = OnboardRenderer(DEFAULT_CAMERA, RenderConfig(randomization=still))
    rng = np.random.default_rng(seed + 1)
    err, ok = [], []
    for s in scenes:
        pts = detector.detect(renderer.render(s, rng)[0])
        if len(pts):
            e = nearest_on_lines(field, robot_to_field(pts.xy, s.ego)[:, :2])[1]
            err.append(e)
            ok.append(e <= 3 * pts.sigma + 0.01)
    e, k = np.concatenate(err), np.concatenate(ok)
    out = {"error_median_m": float(np.median(e)), "error_p90_m": float(np.percentile(e, 90)),
           "within_3_sigma": float(k.mean()), "beyond_10cm": float((e > 0.1).mean())}
    print(f"accuracy (no pose jitter), {len(e)} points: error to the true line median {100 * out['error_median_m']:.2f} cm, "
          f"p90 {100 * out['error_p90_m']:.2f} cm; {100 * out['within_3_sigma']:.1f} % within 3 sigma + 1 cm, "
          f"{100 * out['beyond_10cm']:.2f} % beyond 10 cm")
    return out


def bench_sensor(field, steps: int, seed: int) -> dict:
    import math

    from perception.camera import DEFAULT_CAMERA
    from ssl_blackout_env.sensor import IdealSensor, NoiseModel, NormalStream

    rng = np.random.default_rng(seed)
    hx, hy = field.half_length, field.half_width
    poses = [(float(rng.uniform(field.x_min, hx)), float(rng.uniform(-hy, hy)), float(rng.uniform(-math.pi, math.pi)))
             for _ in range(steps)]
    robots = [tuple((float(rng.uniform(field.x_min, hx)), float(rng.uniform(-hy, hy)), 0.0)
                    for _ in range(int(rng.integers(0, 6)))) for _ in range(steps)]
    goal = tuple(map(tuple, (field.goal_centre(1), *field.goal_posts(1))))
    sensor = IdealSensor(DEFAULT_CAMERA, NoiseModel(), field=field)
    normals = NormalStream(np.random.default_rng(seed))
    ball = (0.0, 0.0)
    best_m = best_l = math.inf
    points = 0
    for _ in range(5):
        t0 = time.perf_counter()
        for p, r in zip(poses, robots):
            sensor.measure(p, ball, goal, r, normals)
        t1 = time.perf_counter()
        points = 0
        for p, r in zip(poses, robots):
            sensor.measure(p, ball, goal, r, normals)
            points += len(sensor.landmarks().lines)
        t2 = time.perf_counter()
        best_m, best_l = min(best_m, (t1 - t0) / steps), min(best_l, (t2 - t1) / steps)
    out = {"sensor_measure_us": best_m * 1e6, "sensor_landmarks_us": (best_l - best_m) * 1e6,
           "sensor_points_per_step": points / steps}
    print(f"state-mode sensor on {field.name}, {steps} random poses, best of 5: measure {out['sensor_measure_us']:.1f} us, "
          f"landmarks {out['sensor_landmarks_us']:.1f} us per step on top; {out['sensor_points_per_step']:.1f} line points "
          "per step")
    return out


if __name__ == "__main__":
    main()
