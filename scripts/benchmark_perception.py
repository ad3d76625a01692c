#!/usr/bin/env python
"""Benchmark the perception pipeline and the perception observation mode on this CPU.

Prints (1) the pipeline's frames per second on 640x480 rendered frames, end to end (detector + filters +
localisation + tracker) and per stage, for each onnxruntime thread count asked for; (2) env steps per second
of ``obs_mode="perception"`` (render + pipeline + physics) with the detector and with the renderer's
ground-truth boxes, next to the state mode. Targets (issue 6): pipeline >= 30 FPS (aim 50), perception-mode
env >= 40 steps/s.

    nice -n 10 python scripts/benchmark_perception.py --frames 200 --steps 300 --threads 1 2
"""

from __future__ import annotations

import argparse
import sys
import time
from pathlib import Path

import numpy as np

ROOT = Path(__file__).resolve().parents[1]


def rendered_frames(n: int, seed: int):
    from perception.camera import DEFAULT_CAMERA
    from perception.field import DIVISION_B
    from ssl_blackout_env.onboard import DomainRandomization, OnboardRenderer, RenderConfig

    sys.path.insert(0, str(ROOT / "scripts"))
    from fit_noise_model import sample_scene

    rng = np.random.default_rng(seed)
    r = OnboardRenderer(DEFAULT_CAMERA, RenderConfig(randomization=DomainRandomization()))
    return [r.render(sample_scene(rng, DIVISION_B), rng=rng) for _ in range(n)]


def bench_pipeline(frames, model: Path | None, threads: int | None) -> dict:
    from perception.camera import DEFAULT_CAMERA
    from perception.field import DIVISION_B
    from perception.localization import GroundLocalizer
    from perception.memory import OdometryDelta
    from perception.pipeline import PerceptionPipeline, PipelineConfig

    if model is not None:
        from perception.detector import Detector

        det = Detector(model_path=model, threads=threads)
    else:
        det = None
    pipe = PerceptionPipeline(DEFAULT_CAMERA, det, GroundLocalizer(DEFAULT_CAMERA),
                              config=PipelineConfig(field=DIVISION_B))  # the field the frames are rendered on
    odom = OdometryDelta(0.01, 0.0, 0.01)
    stages = {"detect": [], "localize": [], "track": [], "total": []}
    t0 = time.perf_counter()
    for frame, boxes in frames:
        if det is None:
            out = pipe.process_detections([b.to_detection() for b in boxes], odom, 1 / 30)
        else:
            out = pipe.process(frame, odom, 1 / 30)
        for k in stages:
            stages[k].append(out.timings[k])
    wall = time.perf_counter() - t0
    return {"fps": len(frames) / wall, **{k: float(np.mean(v)) for k, v in stages.items()},
            "p95_total": float(np.percentile(stages["total"], 95))}


def bench_env(obs_mode: str, options: dict | None, steps: int, seed: int) -> float:
    import gymnasium as gym

    import ssl_blackout_env  # noqa: F401

    env = gym.make("SSLBlackout/ScoreDefendedGoal-v0", obs_mode=obs_mode, obs_options=options)
    env.reset(seed=seed)
    rng = np.random.default_rng(seed)
    actions = rng.uniform(-0.5, 0.5, (steps, 5)).astype(np.float32)
    actions[:, 3:] = -1.0
    t0 = time.perf_counter()
    for a in actions:
        _, _, term, trunc, _ = env.step(a)
        if term or trunc:
            env.reset()
    return steps / (time.perf_counter() - t0)


def main(argv=None) -> int:
    p = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    p.add_argument("--frames", type=int, default=200)
    p.add_argument("--steps", type=int, default=300)
    p.add_argument("--threads", type=int, nargs="+", default=[1, 2])
    p.add_argument("--model", type=Path, default=ROOT / "models" / "detector.onnx")
    p.add_argument("--seed", type=int, default=0)
    args = p.parse_args(argv)
    have_model = args.model.is_file()
    if not have_model:
        print(f"note: {args.model} not found; only the ground-truth-box rows are measured")
    frames = rendered_frames(args.frames, args.seed)
    print(f"pipeline on {args.frames} rendered 640x480 frames (domain randomisation on)")
    print(f"{'detector':>14s} {'threads':>7s} {'FPS':>7s} {'detect ms':>9s} {'localize':>8s} {'track':>6s} "
          f"{'total':>6s} {'p95':>6s}")
    rows = [("ground truth", None, None)] + ([("onnx", args.model, t) for t in args.threads] if have_model else [])
    for name, model, threads in rows:
        r = bench_pipeline(frames, model, threads)
        print(f"{name:>14s} {str(threads or '-'):>7s} {r['fps']:7.1f} {r['detect']:9.2f} {r['localize']:8.2f} "
              f"{r['track']:6.2f} {r['total']:6.2f} {r['p95_total']:6.2f}")
    print(f"\nenv steps/s, SSLBlackout/ScoreDefendedGoal-v0, {args.steps} steps")
    envs = [("state", "state", None), ("perception, ground-truth boxes", "perception", {"model": "ground_truth"})]
    if have_model:
        envs += [(f"perception, onnx, {t} thread(s)", "perception", {"model": str(args.model), "threads": t})
                 for t in args.threads]
    for name, mode, options in envs:
        print(f"{name:>36s} {bench_env(mode, options, args.steps, args.seed):9.1f}")
    return 0


if __name__ == "__main__":
    sys.exit(main())
