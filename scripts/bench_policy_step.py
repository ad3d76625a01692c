"""Speed of the scripted policies' step: microseconds per ``policy(observation)`` call, median and p90, per task,
and of the whole onboard policy step: the self-localiser's ``step`` on the frame's landmarks and then the policy.

Each trial is first played (the env in the given observation mode, the policy acting) and its observations
recorded, with the localiser's inputs (its reset's prior and seed, every step's landmarks, odometry and dt);
then a fresh policy replays the observations, and a fresh localiser with it the recorded inputs, and only
their calls are timed, so the env's cost (physics, the ideal sensor) is not counted. Replaying reproduces
the decisions and beliefs (both are deterministic from their reset).
Threads are pinned to 1 (BLAS / OpenMP) and the process to one core where the OS allows it.

    PYTHONPATH=$PWD python scripts/bench_policy_step.py --field division_b --rules 2020 --episodes 5
"""

from __future__ import annotations

import os

for _var in ("OMP_NUM_THREADS", "OPENBLAS_NUM_THREADS", "MKL_NUM_THREADS", "NUMEXPR_NUM_THREADS"):
    os.environ[_var] = "1"

import argparse  # noqa: E402
import math  # noqa: E402
import time  # noqa: E402

import numpy as np  # noqa: E402

from policies.scripted import TASK_NAMES  # noqa: E402
from ssl_blackout_env.rules import EDITIONS  # noqa: E402


def record(task: str, field: str, rules: str | None, obs_mode: str, seeds: range, obs_options: dict) -> list[list]:
    import gymnasium as gym

    import ssl_blackout_env  # noqa: F401  (registers the env ids)
    from perception.field import get_field
    from policies.benchmark import ENV_IDS
    from policies.scripted import ScriptedParams, make_scripted_policy

    env = gym.make(ENV_IDS[task], obs_mode=obs_mode, field=field, rules=rules, obs_options=obs_options)
    policy = make_scripted_policy(task, ScriptedParams(field=get_field(field)))
    localiser = env.unwrapped.observation_type.localiser
    calls: list = []
    if localiser is not None:  # record the localiser's inputs as the env gives them
        reset, step = localiser.reset, localiser.step
        def record_reset(prior, seed=None):
            calls.append((prior, seed))
            return reset(prior, seed)

        def record_step(landmarks, odometry, dt):
            belief = step(landmarks, odometry, dt)
            calls.append(((landmarks, odometry, dt), belief))
            return belief

        localiser.reset, localiser.step = record_reset, record_step
    trials = []
    for seed in seeds:
        calls.clear()
        obs, _ = env.reset(seed=seed)
        policy.reset()
        observations = []
        while True:
            observations.append(obs)
            obs, _, terminated, truncated, _ = env.step(policy(obs))
            if terminated or truncated:
                break
        # env.reset resets the localiser and steps it once; each env.step steps it once more
        trials.append((observations, (calls[0], calls[1:len(observations) + 1]) if calls else None))
    env.close()
    return trials


def _same_belief(a, b) -> bool:
    return a.known == b.known and len(a.hypotheses) == len(b.hypotheses) and all(
        (h.x, h.y, h.theta, h.weight) == (g.x, g.y, g.theta, g.weight) and np.array_equal(h.cov, g.cov)
        for h, g in zip(a.hypotheses, b.hypotheses))


def time_steps(task: str, field: str, trials: list, repeats: int) -> tuple[np.ndarray, np.ndarray | None]:
    """Per-step times (s) of a fresh policy replaying ``trials``, and of the localiser's step plus the policy's
    (None without a localiser); each step's best of ``repeats`` replays."""
    from perception.field import get_field
    from perception.self_localiser import SelfLocaliser, config_for_task
    from policies.scripted import ScriptedParams, make_scripted_policy

    policy = make_scripted_policy(task, ScriptedParams(field=get_field(field)))
    with_localiser = all(inputs is not None for _, inputs in trials)
    localiser = SelfLocaliser(field, config_for_task(task)) if with_localiser else None
    n = sum(len(observations) for observations, _ in trials)
    best = np.full(n, np.inf)
    best_whole = np.full(n, np.inf)
    clock = time.perf_counter
    for _ in range(repeats):
        times = np.empty(n)
        whole = np.empty(n)
        k = 0
        for observations, inputs in trials:
            policy.reset()
            if localiser is not None:
                (prior, seed), steps = inputs
                localiser.reset(prior, seed=seed)
            for i, obs in enumerate(observations):
                t0 = clock()
                if localiser is not None:
                    belief = localiser.step(*steps[i][0])
                t1 = clock()
                if localiser is not None and not _same_belief(belief, steps[i][1]):
                    raise RuntimeError(f"{task}: the localiser's replay differs from the trial at step {i}")
                t2 = clock()
                policy(obs)
                t3 = clock()
                times[k] = t3 - t2
                whole[k] = (t1 - t0) + (t3 - t2)  # the replay check between them is not part of the step
                k += 1
        best = np.minimum(best, times)
        best_whole = np.minimum(best_whole, whole)
    return best, (best_whole if localiser is not None else None)


def cpu_reference(repeats: int = 20) -> float:
    """Microseconds of a fixed pure-Python loop (``sum(range(10000))``, the best of ``repeats``): the step
    times scale with it from one machine (or VM) to another, so compare them only together with it."""
    clock = time.perf_counter
    best = math.inf
    for _ in range(repeats):
        t = clock()
        sum(range(10000))
        best = min(best, clock() - t)
    return best * 1e6


def main(argv: list[str] | None = None) -> int:
    p = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    p.add_argument("--task", nargs="*", default=list(TASK_NAMES), choices=TASK_NAMES)
    p.add_argument("--field", default="division_b")
    p.add_argument("--rules", default=None, choices=EDITIONS, help="rules edition (default: the field's)")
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
    print(f"CPU reference: sum(range(10000)) takes {cpu_reference():.0f} us on this core "
          "(step times compare between machines only with it)")
    print(f"{'':<22} {'policy':^28}  {'localiser + policy':^28}")
    print(f"{'task':<15} {'steps':>6} {'median us':>10} {'p90 us':>8} {'mean us':>8}  "
          f"{'median us':>10} {'p90 us':>8} {'mean us':>8}")
    from policies.benchmark import expand_tasks

    played = expand_tasks("all", args.rules)
    for task in args.task:
        if task not in played:
            print(f"{task:<15} skipped: the {args.rules} rules have no {task} stage")
            continue
        trials = record(task, args.field, args.rules, args.obs_mode, range(args.seed, args.seed + args.episodes),
                        {"pose": args.pose})
        t, whole = time_steps(task, args.field, trials, args.repeats)
        t *= 1e6
        row = f"{task:<15} {t.size:>6} {np.median(t):>10.1f} {np.percentile(t, 90):>8.1f} {t.mean():>8.1f}"
        if whole is not None:
            whole *= 1e6
            row += f"  {np.median(whole):>10.1f} {np.percentile(whole, 90):>8.1f} {whole.mean():>8.1f}"
        print(row)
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
