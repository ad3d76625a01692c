"""Detector latency on this machine: milliseconds per 640x480 BGR frame end to end (letterbox + normalise +
onnxruntime inference + decode + NMS), for 1 and 2 intra-op threads, plus the model's parameters and FLOPs.

    python scripts/benchmark_detector.py [--model models/detector.onnx] [--frames 200] [--threads 1 2]

FLOPs are counted from the ONNX graph: 2 x multiply-accumulates of every Conv (and Gemm/MatMul), the usual
convention (so 1 MAC = 2 FLOPs); element-wise ops are ignored. Besides wall-clock times it prints the process CPU
time per frame and the load average: on a shared machine the wall clock includes waiting for other processes. Frames are real onboard-like renders when the
renderer is importable, random noise otherwise (latency barely depends on content: NMS sees few boxes).
"""

from __future__ import annotations

import argparse
import json
import os
import platform
import statistics
import time
from pathlib import Path

import numpy as np


def onnx_params_and_flops(path: Path) -> tuple[int, int]:
    import onnx
    from onnx import numpy_helper, shape_inference

    model = shape_inference.infer_shapes(onnx.load(str(path)))
    inits = {i.name: numpy_helper.to_array(i) for i in model.graph.initializer}
    params = int(sum(v.size for k, v in inits.items() if v.ndim >= 1 and v.size > 8 and k != "points"))
    shapes = {}
    for vi in list(model.graph.value_info) + list(model.graph.output) + list(model.graph.input):
        dims = [d.dim_value for d in vi.type.tensor_type.shape.dim]
        shapes[vi.name] = dims
    flops = 0
    for node in model.graph.node:
        if node.op_type == "Conv":
            w = inits.get(node.input[1])
            out = shapes.get(node.output[0])
            if w is None or not out:
                continue
            # per output element: (C_in / groups) * kh * kw MACs = w.shape[1] * kh * kw
            macs = int(np.prod(out)) * int(np.prod(w.shape[1:]))
            flops += 2 * macs
        elif node.op_type in ("Gemm", "MatMul"):
            w = inits.get(node.input[1])
            out = shapes.get(node.output[0])
            if w is not None and out:
                flops += 2 * int(np.prod(out)) * int(w.shape[0])
    return params, flops


def frames(n: int, seed: int) -> list[np.ndarray]:
    rng = np.random.default_rng(seed)
    try:
        from ssl_blackout_env.synthetic_frames import render_items

        items = render_items(min(n, 20), seed)
        return [items[i % len(items)].image for i in range(n)]
    except (ImportError, ValueError):
        return [rng.integers(0, 256, (480, 640, 3), dtype=np.uint8) for _ in range(n)]


def main() -> None:
    from perception.detector import DEFAULT_MODEL, Detector

    p = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    p.add_argument("--model", default=str(DEFAULT_MODEL))
    p.add_argument("--frames", type=int, default=200)
    p.add_argument("--threads", type=int, nargs="+", default=[1, 2])
    p.add_argument("--json", action="store_true")
    args = p.parse_args()

    params, flops = onnx_params_and_flops(Path(args.model))
    imgs = frames(args.frames, 0)
    result = {"model": args.model, "parameters": params, "GFLOPs": round(flops / 1e9, 3),
              "frame": "640x480", "cpu": platform.processor() or platform.machine(), "per_threads": {}}
    for t in args.threads:
        det = Detector(args.model, providers=["CPUExecutionProvider"], threads=t, score_threshold=0.3, warmup=5)
        times = []
        cpu0 = time.process_time()
        for img in imgs:
            t0 = time.perf_counter()
            det.detect(img)
            times.append((time.perf_counter() - t0) * 1e3)
        cpu_ms = (time.process_time() - cpu0) * 1e3 / len(imgs)
        times.sort()
        result["per_threads"][t] = {
            "cpu_ms": round(cpu_ms, 2),
            "median_ms": round(statistics.median(times), 2),
            "mean_ms": round(statistics.fmean(times), 2),
            "p90_ms": round(times[int(0.9 * (len(times) - 1))], 2),
            "min_ms": round(times[0], 2),
            "input": f"{det.spec.input_width}x{det.spec.input_height}",
        }
    if args.json:
        print(json.dumps(result))
        return
    print(f"{args.model}: {params / 1e6:.2f} M parameters, {flops / 1e9:.2f} GFLOPs per frame "
          f"(input {result['per_threads'][args.threads[0]]['input']}, 640x480 frames letterboxed)")
    for t, r in result["per_threads"].items():
        print(f"  {t} thread(s): median {r['median_ms']:.2f} ms, mean {r['mean_ms']:.2f}, p90 {r['p90_ms']:.2f}, "
              f"min {r['min_ms']:.2f} ms per frame end to end; process CPU time {r['cpu_ms']:.2f} ms per frame")
    print(f"load average {os.getloadavg()[0]:.2f} on {os.cpu_count()} CPUs (wall-clock numbers include waiting "
          f"for other processes; with 1 thread the CPU time is the latency of an idle machine)")


if __name__ == "__main__":
    main()
