"""Subcommands of the policies layer: ``ssl-blackout benchmark`` and ``ssl-blackout train policy``."""

from __future__ import annotations

import argparse
import json
import sys
from pathlib import Path

from perception.field import CHALLENGE_FIELD


def _benchmark(args: argparse.Namespace) -> int:
    from policies.benchmark import (BenchmarkConfig, expand_tasks, markdown_table, resolve_policy_path,
                                    run_benchmark, write_report)

    if args.scenarios is not None:
        return _benchmark_scenarios(args)
    if args.repeats is not None:
        raise ValueError("--repeats goes with --scenarios (use --episodes otherwise)")
    policies = tuple(args.policy or ["scripted"])
    tasks = expand_tasks(args.task, args.rules)
    if args.task == "all":  # a directory of learned policies runs the tasks it has files for

        def has(spec: str, task: str) -> bool:
            try:
                resolve_policy_path(spec, task)
            except FileNotFoundError:
                return not Path(spec).is_dir()  # a missing file is reported by BenchmarkConfig
            return True

        kept = tuple(t for t in tasks if all(has(spec, t) for spec in policies))
        if kept and kept != tasks:
            print(f"--task all: skipping {', '.join(t for t in tasks if t not in kept)} (no policy file for it)",
                  file=sys.stderr)
            tasks = kept
    config = BenchmarkConfig(
        policies=policies,
        tasks=tasks,
        episodes=args.episodes,
        obs_mode=args.obs_mode,
        field_name=args.field or CHALLENGE_FIELD,
        rules=args.rules,
        seed=args.seed,
        workers=args.workers,
        noise=None if args.noise is None else args.noise == "on",
        noise_model=args.noise_model,
    )
    progress = not args.no_progress and not args.json
    if args.ray is not None:
        from policies.ray_benchmark import run_benchmark_ray

        report = run_benchmark_ray(config, address=args.ray or None, progress=progress)
    else:
        report = run_benchmark(config, progress=progress)
    if args.out:
        paths = write_report(report, Path(args.out))
        print(f"wrote {', '.join(str(p) for p in paths.values())}", file=sys.stderr)
    if args.json:
        slim = {k: v for k, v in report.items() if k != "trials"}
        print(json.dumps(slim, indent=2))
    else:
        print(markdown_table(report), end="")
    return 0


def _benchmark_scenarios(args: argparse.Namespace) -> int:
    from policies.benchmark import run_scenarios, scenarios_table

    for flag, value in (("--field", args.field), ("--rules", args.rules), ("--out", args.out), ("--ray", args.ray)):
        if value is not None:
            raise ValueError(f"{flag} does not go with --scenarios (the scenario file names its field and rules)")
    if args.policy and len(args.policy) > 1:
        raise ValueError("--scenarios runs one --policy at a time")
    report = run_scenarios((args.policy or ["scripted"])[0], args.scenarios, repeats=args.repeats or 3,
                           obs_mode=args.obs_mode, seed=args.seed, workers=args.workers,
                           noise=None if args.noise is None else args.noise == "on", noise_model=args.noise_model,
                           progress=not args.no_progress and not args.json)
    if args.json:
        print(json.dumps({"scenarios": report["scenarios"], "stages": report["stages"]}, indent=2))
    else:
        print(scenarios_table(report), end="")
    return 0


def _train_policy(args: argparse.Namespace) -> int:
    from policies.train import config_from_args, main_train_policy

    if args.ray is not None:
        from policies.ray_train import main_sweep

        if args.resume or args.overwrite:
            raise ValueError("--resume and --overwrite are for one run; a --ray sweep needs a new, empty --out")

        return main_sweep(args, config_from_args(args))
    swept = [f"--{name.replace('_', '-')}" for name in ("sweep_seed", "sweep_learning_rate", "sweep_ent_coef",
                                                         "sweep_bc_episodes", "asha_grace") if getattr(args, name)]
    if swept:
        raise ValueError(f"{', '.join(swept)} need --ray (a sweep on Ray Tune)")
    return main_train_policy(args)


def register(groups: dict) -> None:
    top = groups[None]
    p = top.add_parser(
        "benchmark",
        help="points and success rate of a policy on the tasks (seeded trials or a scenario file)",
        description="Run N seeded trials per task and report mean points (of the maximum), success rate (Wilson "
        "95 %% CI), median and p90 time to success, the ranking (points, then time) and failure reasons (for "
        "move_to_point also the median and p90 final distance to the target); or, with --scenarios FILE, each "
        "scenario of the file --repeats times, per scenario and per stage.",
    )
    p.add_argument("--policy", action="append", default=None,
                   help="'scripted', a .onnx or SB3 .zip file, or a directory with <task>.onnx; repeat to compare")
    p.add_argument("--task", default="all", choices=["grab_ball", "empty_goal", "defended_goal", "move_to_point", "all"],
                   help="a task, or all (default; a directory of learned policies: the tasks it has a file for)")
    p.add_argument("--episodes", type=int, default=100)
    p.add_argument("--obs-mode", default="state", choices=["state", "perception"])
    p.add_argument("--seed", type=int, default=0, help="trial i uses seed S + i")
    p.add_argument("--field", default=None,
                   help=f"field name or a lab field's .toml (default {CHALLENGE_FIELD}, the 2021 challenge's half field; "
                        "division_b for the full field)")
    p.add_argument("--rules", default=None, choices=["2020", "2021", "2022"],
                   help="rules edition (default: the field's; --task all runs the tasks it has a stage of)")
    p.add_argument("--scenarios", default=None, help="a scenario file (JSON, see docs/env.md) to run instead of seeds")
    p.add_argument("--repeats", type=int, default=None, help="with --scenarios: trials per scenario (default 3)")
    p.add_argument("--noise", choices=["on", "off"], default=None, help="observation noise (default: the env's)")
    p.add_argument("--noise-model", default=None,
                   help="noise-model JSON file (format of ssl_blackout_env/noise_model.json) instead of the shipped one")
    p.add_argument("--workers", type=int, default=0, help="processes (0: one per CPU core)")
    p.add_argument("--ray", nargs="?", const="", default=None, metavar="ADDRESS",
                   help="run the trials as Ray tasks: on a local Ray of --workers CPUs (no ADDRESS) or on a cluster "
                   "(auto, HOST:PORT, ray://HOST:10001); needs pip install -e '.[ray]' (docs/scale.md)")
    p.add_argument("--json", action="store_true", help="print the JSON summary instead of the table")
    p.add_argument("--out", default=None, help="write benchmark.json, benchmark.md and success_vs_time.png here")
    p.add_argument("--no-progress", action="store_true")
    p.set_defaults(func=_benchmark)

    from policies.train import add_arguments

    t = groups["train"].add_parser("policy", help="train a PPO/RecurrentPPO/SAC policy with stable-baselines3",
                                   description="Train a policy for one task with stable-baselines3 (PPO, SAC) or "
                                   "sb3-contrib (RecurrentPPO); from-scratch recipes: docs/learning.md.")
    add_arguments(t)
    sweep = t.add_argument_group("sweep on Ray Tune (pip install -e '.[ray]'; docs/scale.md)")
    sweep.add_argument("--ray", nargs="?", const="", default=None, metavar="ADDRESS",
                       help="run a sweep, one trial per combination of the --sweep-* values, on a local Ray (no "
                       "ADDRESS) or a cluster (auto, HOST:PORT, ray://HOST:10001); the best trial's ONNX goes to --out")
    sweep.add_argument("--sweep-seed", type=int, nargs="+", help="seeds (default: --seed)")
    sweep.add_argument("--sweep-learning-rate", type=float, nargs="+", help="learning rates (default: --learning-rate)")
    sweep.add_argument("--sweep-ent-coef", type=float, nargs="+", help="entropy coefficients (default: --ent-coef)")
    sweep.add_argument("--sweep-bc-episodes", type=int, nargs="+",
                       help="warm-start sizes, the curriculum by demonstration (default: --bc-episodes)")
    sweep.add_argument("--asha-grace", type=int, default=None,
                       help="env steps before ASHA may stop a lagging trial (default: two --eval-freq)")
    sweep.add_argument("--max-concurrent", type=int, default=0, help="trials at once (0: as many as the CPUs take)")
    t.set_defaults(func=_train_policy)
