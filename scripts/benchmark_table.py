"""The README's policy table: every policy x task x obs mode, in one command.

    python scripts/benchmark_table.py --field challenge_2021 --episodes 100 --perception-episodes 20 \
        --out runs/benchmark_table

Policies: ``scripted``, the shipped learned policies (``models/policies/<task>.onnx``) and the shipped
learned residuals on the scripted policies (``models/policies/residual/<task>.onnx``); tasks without a file
are skipped. The perception mode renders and runs the detector every step, so it gets fewer
episodes (``--perception-episodes``; 0 skips it). Writes ``table.md`` and ``table.json`` in ``--out``
(plus each run's benchmark files in sub-folders) and prints the table.
"""

from __future__ import annotations

import argparse
import json
import sys
import time
from pathlib import Path

ROOT = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(ROOT))

from perception.field import CHALLENGE_FIELD  # noqa: E402
from policies.benchmark import BenchmarkConfig, run_benchmark, write_report  # noqa: E402
from policies.scripted import TASK_NAMES  # noqa: E402


def main(argv: list[str] | None = None) -> int:
    parser = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    parser.add_argument("--field", default=CHALLENGE_FIELD, help="field name (default %(default)s)")
    parser.add_argument("--episodes", type=int, default=100, help="trials per task in state mode")
    parser.add_argument("--perception-episodes", type=int, default=20, help="trials per task in perception mode")
    parser.add_argument("--models", default=str(ROOT / "models" / "policies"), help="folder with <task>.onnx")
    parser.add_argument("--residual-models", default=str(ROOT / "models" / "policies" / "residual"),
                        help="folder with the residual policies' <task>.onnx")
    parser.add_argument("--seed", type=int, default=0)
    parser.add_argument("--workers", type=int, default=0)
    parser.add_argument("--noise-model", default=None, help="noise-model JSON file instead of the shipped one")
    parser.add_argument("--out", default="runs/benchmark_table")
    parser.add_argument("--no-learned", action="store_true", help="only the scripted policies")
    args = parser.parse_args(argv)

    out = Path(args.out)
    out.mkdir(parents=True, exist_ok=True)
    runs = [("scripted", "scripted", TASK_NAMES)]  # (label, policy spec, tasks)
    if not args.no_learned:
        for label, folder in (("learned (MLP)", Path(args.models)), ("learned (residual)", Path(args.residual_models))):
            tasks = tuple(t for t in TASK_NAMES if (folder / f"{t}.onnx").is_file())
            if tasks:
                runs.append((label, str(folder), tasks))
    rows = []
    for mode, episodes in (("state", args.episodes), ("perception", args.perception_episodes)):
        if episodes <= 0:
            continue
        for label, spec, tasks in runs:
            config = BenchmarkConfig(policies=(spec,), tasks=tasks, episodes=episodes, obs_mode=mode,
                                     field_name=args.field, seed=args.seed, workers=args.workers,
                                     noise_model=args.noise_model)
            t0 = time.time()
            report = run_benchmark(config)
            wall = time.time() - t0
            write_report(report, out / f"{label.replace('learned (', '').rstrip(')').lower()}_{mode}")
            for task in tasks:
                s = next(iter(report["results"].values()))[task]
                rows.append({"policy": label, "task": task, "obs_mode": mode, "field": args.field,
                             "wall_s": wall, **{k: v for k, v in s.items() if k != "seeds"}})
    lines = [
        f"Field `{args.field}`, seeds {args.seed}..; success within the 60 s trial (Wilson 95 % CI); times over "
        "successful trials.",
        "",
        "| task | obs mode | policy | episodes | success | 95 % CI | median time (s) | p90 time (s) | mean points | failures |",
        "|---|---|---|---|---|---|---|---|---|---|",
    ]
    for task in TASK_NAMES:
        for mode in ("state", "perception"):
            for r in rows:
                if r["task"] != task or r["obs_mode"] != mode:
                    continue
                lo, hi = r["ci95"]
                fmt = lambda v: "-" if v is None else f"{v:.1f}"  # noqa: E731
                failures = ", ".join(f"{k} {v}" for k, v in r["failure_reasons"].items()) or "-"
                lines.append(
                    f"| {task} | {mode} | {r['policy']} | {r['episodes']} | {100 * r['success_rate']:.0f} % | "
                    f"{100 * lo:.0f}-{100 * hi:.0f} % | {fmt(r['median_time_s'])} | {fmt(r['p90_time_s'])} | "
                    f"{r['mean_points']:.2f} | {failures} |"
                )
    table = "\n".join(lines) + "\n"
    (out / "table.md").write_text(table)
    (out / "table.json").write_text(json.dumps(rows, indent=2) + "\n")
    print(table)
    return 0


if __name__ == "__main__":
    sys.exit(main())
