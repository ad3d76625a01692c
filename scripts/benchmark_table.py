"""The README's policy table: every setup (field, rules edition) x task x obs mode x policy, in one command.

    python scripts/benchmark_table.py --episodes 200 --perception-episodes 30 --workers 2 \
        --out runs/benchmark_table

Setups (``--setups``, ``FIELD:EDITION``; default ``challenge_2021:2021 division_b:2020 division_b:2022``): each
runs the tasks its edition has a stage of. Policies: ``scripted``, the shipped learned policies
(``models/policies/<task>.onnx``) and the shipped learned residuals on the scripted policies
(``models/policies/residual/<task>.onnx``) and the shipped policies learned from scratch
(``models/policies/scratch/<task>.onnx``, docs/learning.md); tasks without a file are skipped. The perception mode renders and
runs the detector every step, so it gets fewer episodes (``--perception-episodes``; 0 skips it) and can be
limited to some setups and policies (``--perception-setups``, ``--perception-policies``); ``--learned-setups``
likewise limits the learned rows, ``--other-episodes`` the state trials of the setups after the first and
``--mlp-episodes`` those of the learned MLPs (failed trials run the whole 60 s under the rules). Rows
lead with the mean points per trial (of the maximum), then success and time, then the pose quality
(``policies.benchmark``: the self-localiser's position and heading error over the steps its belief is known,
median / p90, and the share of steps known). Writes ``table.md`` and
``table.json`` in ``--out`` (plus each run's benchmark files in sub-folders) and prints the table.
"""

from __future__ import annotations

import argparse
import json
import sys
import time
from pathlib import Path

ROOT = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(ROOT))

from policies.benchmark import BenchmarkConfig, expand_tasks, pose_cells, run_benchmark, write_report  # noqa: E402
from policies.scripted import TASK_NAMES  # noqa: E402

DEFAULT_SETUPS = ("challenge_2021:2021", "division_b:2020", "division_b:2022")
POLICY_LABELS = {"scripted": "scripted", "MLP": "learned MLP", "residual": "learned residual",
                 "scratch": "learned (from scratch)"}
POLICY_KINDS = tuple(POLICY_LABELS)


def _setup(text: str) -> tuple[str, str]:
    field, sep, edition = text.partition(":")
    if not sep or not field or edition not in ("2020", "2021", "2022"):
        raise argparse.ArgumentTypeError(f"a setup is FIELD:EDITION (edition 2020, 2021 or 2022), got {text!r}")
    return field, edition


def main(argv: list[str] | None = None) -> int:
    parser = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    parser.add_argument("--setups", nargs="+", type=_setup, default=[_setup(s) for s in DEFAULT_SETUPS],
                        help="FIELD:EDITION pairs (default: %s)" % " ".join(DEFAULT_SETUPS))
    parser.add_argument("--perception-setups", nargs="*", type=_setup, default=None,
                        help="setups that also run in perception mode (default: all)")
    parser.add_argument("--learned-setups", nargs="*", type=_setup, default=None,
                        help="setups that also run the learned policies (default: all)")
    parser.add_argument("--episodes", type=int, default=100, help="trials per task in state mode (the first setup)")
    parser.add_argument("--other-episodes", type=int, default=None,
                        help="trials per task in state mode in the other setups (default: --episodes)")
    parser.add_argument("--mlp-episodes", type=int, default=None,
                        help="state trials per task of the learned MLPs (default: as the other rows; 0 skips them)")
    parser.add_argument("--perception-episodes", type=int, default=20, help="trials per task in perception mode")
    parser.add_argument("--perception-policies", nargs="*", default=None, choices=POLICY_KINDS,
                        help="policies that also run in perception mode (default: all)")
    parser.add_argument("--models", default=str(ROOT / "models" / "policies"), help="folder with <task>.onnx")
    parser.add_argument("--residual-models", default=str(ROOT / "models" / "policies" / "residual"),
                        help="folder with the residual policies' <task>.onnx")
    parser.add_argument("--scratch-models", default=str(ROOT / "models" / "policies" / "scratch"),
                        help="folder with the from-scratch policies' <task>.onnx (docs/learning.md)")
    parser.add_argument("--seed", type=int, default=0)
    parser.add_argument("--workers", type=int, default=0)
    parser.add_argument("--noise-model", default=None, help="noise-model JSON file instead of the shipped one")
    parser.add_argument("--out", default="runs/benchmark_table")
    parser.add_argument("--no-learned", action="store_true", help="only the scripted policies")
    parser.add_argument("--policies", nargs="+", default=list(POLICY_KINDS),
                        choices=POLICY_KINDS, help="which policies to run (default: all)")
    parser.add_argument("--tasks", nargs="+", default=None, choices=TASK_NAMES,
                        help="only these tasks (default: every task each setup's edition has a stage of), e.g. to "
                             "rerun the rows a change touched")
    args = parser.parse_args(argv)

    out = Path(args.out)
    out.mkdir(parents=True, exist_ok=True)
    perception_setups = args.setups if args.perception_setups is None else args.perception_setups
    learned_setups = [] if args.no_learned else args.setups if args.learned_setups is None else args.learned_setups
    rows = []
    t_start = time.time()
    for field, edition in args.setups:
        tasks = tuple(t for t in expand_tasks("all", edition) if args.tasks is None or t in args.tasks)
        if not tasks:
            continue
        runs = [("scripted", "scripted", tasks)] if "scripted" in args.policies else []  # (kind, spec, tasks)
        if (field, edition) in learned_setups:
            for kind, folder in (("MLP", args.models), ("residual", args.residual_models),
                                 ("scratch", args.scratch_models)):
                if kind not in args.policies:
                    continue
                have = tuple(t for t in tasks if (Path(folder) / f"{t}.onnx").is_file())
                if have:
                    runs.append((kind, str(folder), have))
        state_episodes = args.episodes if (field, edition) == args.setups[0] else (args.other_episodes or args.episodes)
        for mode, mode_episodes in (("state", state_episodes), ("perception", args.perception_episodes)):
            if mode_episodes <= 0 or (mode == "perception" and (field, edition) not in perception_setups):
                continue
            for kind, spec, run_tasks in runs:
                label = POLICY_LABELS[kind]
                if mode == "perception" and args.perception_policies is not None and kind not in args.perception_policies:
                    continue
                episodes = mode_episodes
                if kind == "MLP" and mode == "state" and args.mlp_episodes is not None:
                    episodes = args.mlp_episodes
                if episodes <= 0:
                    continue
                config = BenchmarkConfig(policies=(spec,), tasks=run_tasks, episodes=episodes, obs_mode=mode,
                                         field_name=field, rules=edition, seed=args.seed, workers=args.workers,
                                         noise_model=args.noise_model)
                t0 = time.time()
                report = run_benchmark(config)
                wall = time.time() - t0
                write_report(report, out / f"{field}_{edition}_{kind}_{mode}")
                for task in run_tasks:
                    s = next(iter(report["results"].values()))[task]
                    rows.append({"policy": label, "task": task, "obs_mode": mode, "field": field, "rules": edition,
                                 "wall_s": wall, **{k: v for k, v in s.items() if k != "seeds"}})
    total_wall = time.time() - t_start
    lines = [
        f"Seeds {args.seed}..; mean points per trial (of the maximum), success within the 60 s trial (Wilson 95 % "
        f"CI), times over successful trials; {total_wall / 60:.0f} min in all.",
        "",
        "| field / rules | task | obs mode | policy | trials | mean points (of max) | success | 95 % CI "
        "| median / p90 time (s) | pose error median / p90 (m) | heading error median / p90 (deg) | pose known "
        "| failures |",
        "|---|---|---|---|---:|---:|---:|---|---|---|---|---:|---|",
    ]
    fmt = lambda v: "-" if v is None else f"{v:.1f}"  # noqa: E731
    for field, edition in args.setups:
        for task in expand_tasks("all", edition):
            for mode in ("state", "perception"):
                for r in rows:
                    if (r["field"], r["rules"], r["task"], r["obs_mode"]) != (field, edition, task, mode):
                        continue
                    lo, hi = r["ci95"]
                    failures = ", ".join(f"{k} {v}" for k, v in r["failure_reasons"].items()) or "-"
                    most = r["max_points"]
                    points = f"{r['mean_points']:.2f}" + (f" / {most:g} ({100 * r['mean_points'] / most:.1f} %)" if most else "")
                    lines.append(
                        f"| {field} / {edition} | {task} | {mode} | {r['policy']} | {r['episodes']} | {points} | "
                        f"{100 * r['success_rate']:.1f} % | {100 * lo:.0f}-{100 * hi:.0f} % | "
                        f"{fmt(r['median_time_s'])} / {fmt(r['p90_time_s'])} | {pose_cells(r)} | {failures} |"
                    )
    table = "\n".join(lines) + "\n"
    (out / "table.md").write_text(table)
    (out / "table.json").write_text(json.dumps(rows, indent=2) + "\n")
    print(table)
    return 0


if __name__ == "__main__":
    sys.exit(main())
