"""The self-localiser in the simulator's state mode: the ideal sensor's landmarks (the fitted line and goal
noise models) and the env's noisy odometry, while a policy plays the task; pose error against the truth.

    python scripts/localiser_in_env.py --field division_b --task grab_ball --episodes 5
    python scripts/localiser_in_env.py --field challenge_2021 --task all --episodes 3

The localiser starts each episode from the goal hint (the true target-goal centre in the robot frame plus
Gaussian noise of ``--hint-sigma`` per axis, as the perception mode's hint). Prints per task: pose error over
the steps where the belief is ``known`` (median, p90), heading error median, the share of steps known, the
share known but more than 0.5 m off, and the localiser's CPU ms per step (median, p90; one thread).
"""

from __future__ import annotations

import os

for _var in ("OMP_NUM_THREADS", "OPENBLAS_NUM_THREADS", "MKL_NUM_THREADS"):
    os.environ[_var] = "1"

import argparse  # noqa: E402
import math  # noqa: E402
import sys  # noqa: E402
import time  # noqa: E402
from pathlib import Path  # noqa: E402

import numpy as np  # noqa: E402

sys.path.insert(0, str(Path(__file__).resolve().parents[1]))

from perception.camera import field_to_robot  # noqa: E402
from perception.self_localiser import PosePrior, SelfLocaliser, config_for_task  # noqa: E402
from policies.benchmark import expand_tasks, load_policy, make_env  # noqa: E402


def run_episode(env, policy, loc: SelfLocaliser, seed: int, hint_sigma: float) -> dict:
    obs, _ = env.reset(seed=seed)
    policy.reset()
    e = env.unwrapped
    if e.sensor.field is None:
        e.sensor.field = e.field  # the ideal sensor's landmarks need the field
    scene = e.scene()
    rng = np.random.default_rng(seed)
    hint = field_to_robot(scene.field.goal_centre(scene.target_side), scene.ego)[:2] + rng.normal(0, hint_sigma, 2)
    loc.reset(PosePrior.from_goal_hint(hint, hint_sigma), seed=seed)
    errs, herrs, times, known, wrong, steps = [], [], [], 0, 0, 0
    first = True
    while True:
        lm = e.sensor.landmarks()
        odo = e.last_odometry
        t0 = time.process_time()
        b = loc.step(lm, odo, 0.0 if first else e.dt)
        times.append(time.process_time() - t0)
        first = False
        steps += 1
        if b.known:
            x, y, th = e.true_pose_attack()
            h = b.best
            err = math.hypot(h.x - x, h.y - y)
            errs.append(err)
            herrs.append(abs(math.atan2(math.sin(h.theta - th), math.cos(h.theta - th))))
            known += 1
            wrong += err > 0.5
        obs, _, terminated, truncated, _ = env.step(policy(obs))
        if terminated or truncated:
            break
    return {"errs": errs, "herrs": herrs, "times": times, "known": known, "wrong": wrong, "steps": steps}


def main(argv: list[str] | None = None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--field", default="division_b")
    ap.add_argument("--task", default="grab_ball", help="a task, or 'all'")
    ap.add_argument("--rules", default=None)
    ap.add_argument("--policy", default="scripted")
    ap.add_argument("--episodes", type=int, default=5)
    ap.add_argument("--seed", type=int, default=0)
    ap.add_argument("--hint-sigma", type=float, default=0.5)
    args = ap.parse_args(argv)
    print(f"{'task':16s} {'steps':>6s} {'err med':>8s} {'err p90':>8s} {'head med':>8s} {'known':>6s} {'wrong':>6s} "
          f"{'ms med':>7s} {'ms p90':>7s}")
    for task in expand_tasks(args.task, args.rules):
        env = make_env(task, "state", args.field, rules=args.rules)
        policy = load_policy(args.policy, task, args.field)
        loc = SelfLocaliser(env.unwrapped.field, config_for_task(task))  # as the env builds it
        rs = [run_episode(env, policy, loc, args.seed + i, args.hint_sigma) for i in range(args.episodes)]
        env.close()
        steps = sum(r["steps"] for r in rs)
        e = np.concatenate([r["errs"] for r in rs]) if any(r["errs"] for r in rs) else np.array([np.nan])
        h = np.degrees(np.concatenate([r["herrs"] for r in rs])) if any(r["herrs"] for r in rs) else e
        t = np.concatenate([r["times"] for r in rs]) * 1e3
        print(f"{task:16s} {steps:6d} {np.median(e):8.3f} {np.percentile(e, 90):8.3f} {np.median(h):8.2f} "
              f"{sum(r['known'] for r in rs) / steps:6.2f} {sum(r['wrong'] for r in rs) / steps:6.3f} "
              f"{np.median(t):7.2f} {np.percentile(t, 90):7.2f}", flush=True)
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
