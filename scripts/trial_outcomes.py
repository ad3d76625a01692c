"""How a policy's trials end: per trial the outcome, how many kicks it made and where the ball lay at the end,
counted over seeds (the benchmark gives success rates; this says what the failures are).

    python scripts/trial_outcomes.py --policy models/policies/scratch/defended_goal.onnx --task defended_goal \
        --episodes 40
    python scripts/trial_outcomes.py --policy models/policies/scratch/move_to_point.onnx --task move_to_point \
        --field division_b --rules 2022 --episodes 20

``--policy`` takes what ``ssl-blackout benchmark --policy`` takes (``scripted``, an ONNX file or a folder of
them). State mode; the field's own rules unless ``--rules`` is given. The ball's end: ``past the goal line``
(beyond the target goal's line: in the goal, beside it or behind it), ``in the field`` otherwise.
MoveToPoint: per trial the outcome, how it ended (``still``: the rules' 10 s without moving; ``time``) and
the final distance to the target; then, over every step within the task's ``hold_radius`` (twice the
tolerance) of the target, the robot's median speed and turn rate and the share of those steps below the
rules' still thresholds.

``--stop-gate G`` (an experiment, not a policy of the project): the policy's move and turn commands (action
channels vx, vy, omega) whose magnitude is below G of full scale are set to zero before the env gets them,
to see whether a dead zone would let a learned policy stand still (docs/learning.md, the seventh sitting).
"""

from __future__ import annotations

import argparse
import collections
import sys
from pathlib import Path

ROOT = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(ROOT))

from policies.benchmark import load_policy, make_env  # noqa: E402
from policies.scripted import TASK_NAMES  # noqa: E402


def kicks_band(kicks: int) -> str:
    return "0" if kicks == 0 else "1-3" if kicks <= 3 else "4+"


def gated(action, gate: float):
    """``action`` with its move and turn channels (vx, vy, omega) below ``gate`` in magnitude set to zero."""
    import numpy as np

    out = np.array(action, dtype=np.float32)
    move = out[:3]
    move[np.abs(move) < gate] = 0.0
    return out


def _trials(policy_spec: str, task: str, field: str, rules: str | None, seeds: range, progress: bool, on_step,
            gate: float = 0.0):
    """Plays one state-mode trial per seed, calling ``on_step(base_env, info)`` after every step; yields each
    trial's outcome (``success``, its failure, or ``timeout``), its last ``info`` and the base env. ``gate`` > 0:
    the policy's actions go through ``gated``."""
    from tqdm import tqdm

    env = make_env(task, "state", field, rules=rules)
    policy = load_policy(policy_spec, task, field)
    try:
        for seed in tqdm(seeds, desc=task, unit="trial", disable=not progress):
            obs, info = env.reset(seed=seed)
            policy.reset()
            while True:
                action = policy(obs)
                obs, _, terminated, truncated, info = env.step(gated(action, gate) if gate else action)
                on_step(env.unwrapped, info)
                if terminated or truncated:
                    break
            yield ("success" if info.get("success") else (info.get("failure") or "timeout")), info, env.unwrapped
    finally:
        env.close()


def run(policy_spec: str, task: str, field: str, rules: str | None, seeds: range,
        progress: bool = True, gate: float = 0.0) -> collections.Counter:
    """(outcome, kicks band, where the ball ended) -> trials."""
    kicks = [0]

    def count_kicks(base, info) -> None:
        kicks[0] += base.world.kicked_step

    counts: collections.Counter = collections.Counter()
    for outcome, _, base in _trials(policy_spec, task, field, rules, seeds, progress, count_kicks, gate):
        past = base.world.ball_x * base.task.target_side > base.field.half_length
        counts[(outcome, kicks_band(kicks[0]), "past the goal line" if past else "in the field")] += 1
        kicks[0] = 0
    return counts


def distance_band(d: float) -> str:
    return "<= 0.1 m" if d <= 0.1 else "0.1-0.2 m" if d <= 0.2 else "0.2-0.5 m" if d <= 0.5 else "> 0.5 m"


def run_move_to_point(policy_spec: str, field: str, rules: str | None, seeds: range,
                      progress: bool = True, gate: float = 0.0) -> tuple[collections.Counter, dict]:
    """(outcome, end, final distance band) -> trials, and the motion within the task's ``hold_radius`` of the
    target: ``radius``, ``steps``, ``speed`` and ``turn_rate`` (medians, m/s and rad/s), ``still_share``."""
    import numpy as np

    speeds, turns = [], []

    def near_motion(base, info) -> None:
        if info["distance"] <= base.task.hold_radius:
            speeds.append(base.world.robot_speed)
            turns.append(abs(base.world.robot_omega))

    counts: collections.Counter = collections.Counter()
    for outcome, info, base in _trials(policy_spec, "move_to_point", field, rules, seeds, progress, near_motion,
                                     gate):
        counts[(outcome, info.get("end") or "-", distance_band(info["distance"]))] += 1
        mtp = base.task
    s, t = np.array(speeds), np.array(turns)
    near = {"radius": mtp.hold_radius, "steps": len(s), "speed": float(np.median(s)) if len(s) else float("nan"),
            "turn_rate": float(np.median(t)) if len(t) else float("nan"),
            "still_share": float(np.mean((s < mtp.still_speed) & (t < mtp.still_omega))) if len(s) else float("nan")}
    return counts, near


def main(argv: list[str] | None = None) -> int:
    p = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    p.add_argument("--policy", required=True, help="scripted, an ONNX policy file or a folder of <task>.onnx")
    p.add_argument("--task", required=True, choices=list(TASK_NAMES))
    p.add_argument("--field", default="challenge_2021")
    p.add_argument("--rules", default=None, help="rules edition (default: the field's)")
    p.add_argument("--episodes", type=int, default=40)
    p.add_argument("--seed", type=int, default=0, help="first seed (default 0, the benchmark's)")
    p.add_argument("--stop-gate", type=float, default=0.0, metavar="G",
                   help="set the move and turn commands below G of full scale to zero (an experiment; default 0: off)")
    p.add_argument("--no-progress", action="store_true")
    args = p.parse_args(argv)
    if args.episodes < 1:
        p.error("--episodes must be at least 1")
    if not 0.0 <= args.stop_gate < 1.0:
        p.error(f"--stop-gate must be in [0, 1), got {args.stop_gate}")
    seeds = range(args.seed, args.seed + args.episodes)
    try:
        if args.task == "move_to_point":
            counts, near = run_move_to_point(args.policy, args.field, args.rules, seeds, progress=not args.no_progress,
                                             gate=args.stop_gate)
        else:
            counts = run(args.policy, args.task, args.field, args.rules, seeds, progress=not args.no_progress,
                         gate=args.stop_gate)
    except (FileNotFoundError, ValueError) as exc:
        print(f"trial_outcomes.py: {exc}", file=sys.stderr)
        return 2
    gate = f", stop gate {args.stop_gate:g}" if args.stop_gate else ""
    print(f"{args.task} on {args.field}, {args.episodes} trials from seed {args.seed}: {args.policy}{gate}")
    second, third = ("end", "final distance") if args.task == "move_to_point" else ("kicks", "ball at the end")
    print(f"{'outcome':<18} {second:>5}  {third:<20} {'trials':>6}")
    for (outcome, kicks, where), n in sorted(counts.items(), key=lambda kv: (-kv[1], kv[0])):
        print(f"{outcome:<18} {kicks:>5}  {where:<20} {n:>6}")
    if args.task == "move_to_point":
        print(f"within {near['radius']:g} m of the target: {near['steps']} steps, median speed {near['speed']:.3f} m/s, median turn "
              f"rate {near['turn_rate']:.3f} rad/s, below the still thresholds in {100 * near['still_share']:.0f} %")
    return 0


if __name__ == "__main__":
    sys.exit(main())
