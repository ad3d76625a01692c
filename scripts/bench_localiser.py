"""Speed and accuracy of the self-localiser on synthetic runs (perception.landmark_synth), one core.

Prints, per field and configuration: ms per step (median, p90, mean), the pose error over the steps where the
belief is ``known`` (median, p90, heading median), the share of steps known, the share known but more than
0.5 m wrong, and (``--kidnap``) the time to find the pose again after the robot is carried elsewhere.

    python scripts/bench_localiser.py                       # Division B and the half field, defaults
    python scripts/bench_localiser.py --runs 20 --particles 150,300,600 --kidnap
    python scripts/bench_localiser.py --prior unknown --field division_b
    python scripts/bench_localiser.py --set particle_every=10 --set "particle_every=10 n_particles=200"

Threads are pinned to one (BLAS env variables set before numpy loads, and the process bound to one core
where the OS allows it); step times are the process's CPU time (``time.process_time``), so that other jobs on
a shared machine do not inflate them. The runs start from ``--prior``: ``hint`` (the target goal's centre in the robot
frame +- ``--hint-sigma``, as the env's goal hint), ``around`` (the start pose +- 0.2 m / 0.2 rad) or
``unknown``; on Division B with ``unknown`` the error counts the nearer of the pose and its mirror image.
"""

from __future__ import annotations

import os

for _var in ("OMP_NUM_THREADS", "OPENBLAS_NUM_THREADS", "MKL_NUM_THREADS", "NUMEXPR_NUM_THREADS"):
    os.environ[_var] = "1"

import argparse  # noqa: E402
import math  # noqa: E402
import sys  # noqa: E402
import time  # noqa: E402
from dataclasses import fields, replace  # noqa: E402
from pathlib import Path  # noqa: E402

import numpy as np  # noqa: E402

sys.path.insert(0, str(Path(__file__).resolve().parents[1]))

from perception.field import get_field  # noqa: E402
from perception.landmark_synth import LandmarkSynth, SynthConfig, random_trajectory  # noqa: E402
from perception.self_localiser import LocaliserConfig, PosePrior, SelfLocaliser  # noqa: E402

DT = 1 / 30


def _changed(base: LocaliserConfig, text: str) -> LocaliserConfig:
    """``base`` with the fields of ``text`` ("name=value ...", values as the fields' types) changed."""
    types = {f.name: type(getattr(base, f.name)) for f in fields(base)}
    changes = {}
    for item in text.split():
        name, sep, value = item.partition("=")
        if not sep or name not in types:
            raise SystemExit(f"bench_localiser: --set {item!r}: expected NAME=VALUE with NAME a LocaliserConfig "
                             f"field ({', '.join(sorted(types))})")
        kind = types[name]
        try:
            changes[name] = value.lower() in ("1", "true", "yes") if kind is bool else kind(value)
        except ValueError:
            raise SystemExit(f"bench_localiser: --set {item!r}: {value!r} is not of type {kind.__name__}") from None
    try:
        return replace(base, **changes)
    except ValueError as exc:  # LocaliserConfig's own checks
        raise SystemExit(f"bench_localiser: --set {text!r}: {exc}") from None


def _prior(kind: str, field, pose: np.ndarray, hint_sigma: float, rng: np.random.Generator) -> PosePrior:
    if kind == "unknown":
        return PosePrior.unknown()
    if kind == "around":
        return PosePrior.around(pose[0], pose[1], 0.2, pose[2], 0.2)
    g = field.goal_centre(1) - pose[:2]
    c, s = math.cos(pose[2]), math.sin(pose[2])
    hint = np.array([c * g[0] + s * g[1], -s * g[0] + c * g[1]]) + rng.normal(0.0, hint_sigma, 2)
    return PosePrior.from_goal_hint(hint, hint_sigma)


def _error(belief, pose: np.ndarray, mirror: bool) -> tuple[float, float]:
    h = belief.best
    best = (math.inf, math.inf)
    for sign in ((1, -1) if mirror else (1,)):
        e = math.hypot(sign * h.x - pose[0], sign * h.y - pose[1])
        th = h.theta + (0.0 if sign == 1 else math.pi)
        de = abs(math.atan2(math.sin(th - pose[2]), math.cos(th - pose[2])))
        best = min(best, (e, de))
    return best


def run_once(field, config: LocaliserConfig, synth_config: SynthConfig, steps: int, seed: int, prior: str,
             hint_sigma: float, kidnap: bool) -> dict:
    rng = np.random.default_rng(seed)
    synth = LandmarkSynth(field, synth_config)
    traj = random_trajectory(field, steps, DT, rng)
    loc = SelfLocaliser(field, config)
    loc.reset(_prior(prior, field, traj[0], hint_sigma, rng), seed=seed)
    mirror = prior == "unknown" and field.goals == 2
    times, errs, herrs, known, wrong = [], [], [], 0, 0
    for k in range(1, len(traj)):
        lm = synth.frame(traj[k], rng)
        odo = synth.odometry(traj[k - 1], traj[k], rng)
        t0 = time.process_time()
        b = loc.step(lm, odo, DT)
        times.append(time.process_time() - t0)
        if b.known:
            e, he = _error(b, traj[k], mirror)
            known += 1
            wrong += e > 0.5
            errs.append(e)
            herrs.append(he)
    out = {"times": times, "errs": errs, "herrs": herrs, "known": known / steps, "wrong": wrong / steps}
    if kidnap:
        after = random_trajectory(field, 600, DT, rng)
        prev = after[0]
        out["recover"] = math.inf
        for k, pose in enumerate(after):
            t0 = time.process_time()
            b = loc.step(synth.frame(pose, rng), synth.odometry(prev, pose, rng), DT)
            times.append(time.process_time() - t0)
            prev = pose
            signs = (1, -1) if field.goals == 2 else (1,)
            e = min(math.hypot(s * h.x - pose[0], s * h.y - pose[1]) for h in b.hypotheses[:2] for s in signs)
            if e < 0.1 and b.best.position_sigma < 0.25:
                out["recover"] = k * DT
                break
    return out


def main(argv: list[str] | None = None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--field", default="division_b,challenge_2021", help="comma-separated field names")
    ap.add_argument("--runs", type=int, default=5)
    ap.add_argument("--steps", type=int, default=600, help="frames per run (30 per second)")
    ap.add_argument("--seed", type=int, default=0)
    ap.add_argument("--particles", default="", help="comma-separated n_particles values to compare "
                    "(n_particles_global scaled by the same factor)")
    ap.add_argument("--every", default="", help="comma-separated particle_every values to compare")
    ap.add_argument("--iterations", default="", help="comma-separated refine_iterations values to compare")
    ap.add_argument("--pitch-sigma", default="", help="comma-separated LocaliserConfig.pitch_sigma values (deg)")
    ap.add_argument("--no-refine", action="store_true", help="also run without the refinement (refine=False)")
    ap.add_argument("--prior", choices=("hint", "around", "unknown"), default="hint")
    ap.add_argument("--hint-sigma", type=float, default=0.5)
    ap.add_argument("--false-points", type=float, default=SynthConfig().false_points)
    ap.add_argument("--pitch-jitter", type=float, default=0.0, help="per-frame camera pitch error std (deg)")
    ap.add_argument("--kidnap", action="store_true", help="after each run carry the robot elsewhere")
    ap.add_argument("--set", action="append", default=[], metavar="'FIELD=VALUE ...'",
                    help="also run the default LocaliserConfig with these fields changed (repeatable: one "
                         "configuration each)")
    args = ap.parse_args(argv)
    if hasattr(os, "sched_setaffinity"):
        try:
            os.sched_setaffinity(0, {sorted(os.sched_getaffinity(0))[0]})
        except OSError:
            pass
    base = LocaliserConfig()
    configs = [("default", base)]
    if args.particles:
        configs = []
        for n in (int(v) for v in args.particles.split(",")):
            g = max(1, round(base.n_particles_global * n / base.n_particles))
            configs.append((f"n={n}/{g}", replace(base, n_particles=n, n_particles_global=g)))
    if args.every:
        configs = [(f"{name} every={k}", replace(cfg, particle_every=k)) for name, cfg in configs
                   for k in (int(v) for v in args.every.split(","))]
    if args.iterations:
        configs = [(f"{name} it={k}", replace(cfg, refine_iterations=k)) for name, cfg in configs
                   for k in (int(v) for v in args.iterations.split(","))]
    if args.pitch_sigma:
        configs = [(f"{name} pitch={v}", replace(cfg, pitch_sigma=math.radians(float(v)))) for name, cfg in configs
                   for v in args.pitch_sigma.split(",")]
    if args.no_refine:
        configs += [(name + " no-refine", replace(cfg, refine=False)) for name, cfg in list(configs)]
    configs += [(" ".join(s.split()), _changed(base, s)) for s in args.set]
    synth_config = replace(SynthConfig(), false_points=args.false_points, pitch_jitter=math.radians(args.pitch_jitter))
    print(f"prior {args.prior}, {args.runs} runs x {args.steps} steps, false points {args.false_points}/frame, "
          f"pitch jitter {args.pitch_jitter} deg")
    print(f"{'field':16s} {'config':24s} {'ms med':>7s} {'ms p90':>7s} {'ms mean':>7s} {'err med':>8s} {'err p90':>8s} "
          f"{'head med':>8s} {'known':>6s} {'wrong':>6s}" + (f" {'recover med/max s':>18s}" if args.kidnap else ""))
    for name in args.field.split(","):
        field = get_field(name)
        SelfLocaliser(field)  # build the cached likelihood grid outside the timing
        for label, cfg in configs:
            rs = [run_once(field, cfg, synth_config, args.steps, args.seed + i, args.prior, args.hint_sigma,
                           args.kidnap) for i in range(args.runs)]
            t = np.concatenate([r["times"] for r in rs]) * 1e3
            e = np.concatenate([r["errs"] for r in rs]) if any(r["errs"] for r in rs) else np.array([np.nan])
            h = np.degrees(np.concatenate([r["herrs"] for r in rs])) if any(r["herrs"] for r in rs) else e
            line = (f"{name:16s} {label:24s} {np.median(t):7.2f} {np.percentile(t, 90):7.2f} {np.mean(t):7.2f} {np.median(e):8.3f} "
                    f"{np.percentile(e, 90):8.3f} {np.median(h):8.2f} {np.mean([r['known'] for r in rs]):6.2f} "
                    f"{np.mean([r['wrong'] for r in rs]):6.3f}")
            if args.kidnap:
                rec = np.array([r["recover"] for r in rs])
                line += f" {np.median(rec):8.1f} / {np.max(rec):5.1f}"
            print(line, flush=True)
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
