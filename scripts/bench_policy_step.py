"""Speed of the scripted policies' step: microseconds per ``policy(observation)`` call, median and p90, per task.

Each trial is first played (the env in the given observation mode, the policy acting) and its observations
recorded; then a fresh policy replays them and only its calls are timed, so the env's cost is not counted.
Replaying a trial's observations from a reset reproduces the policy's decisions (it is deterministic).
Threads are pinned to 1 (BLAS / OpenMP) and the process to one core where the OS allows it.

    PYTHONPATH=$PWD python scripts/bench_policy_step.py --field division_b --rules 2020 --episodes 5
"""

from __future__ import annotations

import os

for _var in ("OMP_NUM_THREADS", "OPENBLAS_NUM_THREADS", "MKL_NUM_THREADS", "NUMEXPR_NUM_THREADS"):
    os.environ[_var] = "1"

import argparse  # noqa: E402
import time  # noqa: E402

import numpy as np  # noqa: E402


def record(task: str, field: str, rules: str | None, obs_mode: str, seeds: range, obs_options: dict) -> list[list]:
    import gymnasium as gym

    import ssl_blackout_env  # noqa: F401  (registers the env ids)
    from perception.field import get_field
    from policies.benchmark import ENV_IDS
    from policies.scripted import ScriptedParams, make_scripted_policy

    env = gym.make(ENV_IDS[task], obs_mode=obs_mode, field=field, rules=rules, obs_options=obs_options)
    policy = make_scripted_policy(task, ScriptedParams(field=get_field(field)))
    trials = []
    for seed in seeds:
        obs, _ = env.reset(seed=seed)
        policy.reset()
        observations = []
        while True:
            observations.append(obs)
            obs, _, terminated, truncated, _ = env.step(policy(obs))
            if terminated or truncated:
                break
        trials.append(observations)
    env.close()
    return trials


def time_steps(task: str, field: str, trials: list[list], repeats: int) -> np.ndarray:
    """Per-step times (s) of a fresh policy replaying ``trials``; each step's best of ``repeats`` replays."""
    from perception.field import get_field
    from policies.scripted import ScriptedParams, make_scripted_policy

    policy = make_scripted_policy(task, ScriptedParams(field=get_field(field)))
    n = sum(len(t) for t in trials)
    best = np.full(n, np.inf)
    clock = time.perf_counter
    for _ in range(repeats):
        times = np.empty(n)
        k = 0
        for observations in trials:
            policy.reset()
            for obs in observations:
                t0 = clock()
                policy(obs)
                times[k] = clock() - t0
                k += 1
        best = np.minimum(best, times)
    return best


def main(argv: list[str] | None = None) -> int:
    p = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    p.add_argument("--task", nargs="*", default=["grab_ball", "empty_goal", "defended_goal", "move_to_point"])
    p.add_argument("--field", default="division_b")
    p.add_argument("--rules", default=None, help="rules edition (default: the field's)")
    p.add_argument("--obs-mode", default="state", choices=("state",))
    p.add_argument("--pose", default="localiser", choices=("localiser", "truth"),
                   help="the state mode's pose group (default the localiser; truth: the oracle)")
    p.add_argument("--episodes", type=int, default=5)
    p.add_argument("--seed", type=int, default=777)
    p.add_argument("--repeats", type=int, default=3, help="replays per trial; each step keeps its best (default 3)")
    p.add_argument("--profile", action="store_true", help="print the top of a cProfile of one replay per task")
    args = p.parse_args(argv)
    try:
        os.sched_setaffinity(0, {sorted(os.sched_getaffinity(0))[0]})
    except (AttributeError, OSError):
        pass
    print(f"scripted policy step, {args.obs_mode} mode (pose: {args.pose}), field {args.field}, "
          f"rules {args.rules or 'default'}, "
          f"{args.episodes} trials from seed {args.seed}, best of {args.repeats} replays per step, 1 thread")
    print(f"{'task':<15} {'steps':>6} {'median us':>10} {'p90 us':>8} {'mean us':>8}")
    for task in args.task:
        try:
            trials = record(task, args.field, args.rules, args.obs_mode, range(args.seed, args.seed + args.episodes),
                            {"pose": args.pose})
        except Exception as exc:  # a task the rules edition has no stage of
            print(f"{task:<15} skipped: {exc}")
            continue
        t = time_steps(task, args.field, trials, args.repeats) * 1e6
        print(f"{task:<15} {t.size:>6} {np.median(t):>10.1f} {np.percentile(t, 90):>8.1f} {t.mean():>8.1f}")
        if args.profile:
            import cProfile
            import pstats

            prof = cProfile.Profile()
            prof.enable()
            time_steps(task, args.field, trials, 1)
            prof.disable()
            pstats.Stats(prof).sort_stats("tottime").print_stats(25)
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
