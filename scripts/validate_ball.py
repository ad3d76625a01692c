"""Validate the simulated ball against its closed form, and the fit against the simulated ball.

1. Kicks: the robot holds the ball at rest and kicks it at each speed (1 to 6.5 m/s) along the field's long
   axis; every control step the ball's position is compared with ``BallModel.kicked`` from the kick,
   over the first ``--distance`` metres (3 m) or until it stops. Repeated at each ``--physics-hz``.
2. Fit: a kick at ``--fit-speed`` (4 m/s) is recorded at the control rate (30 Hz) with the ball at rest
   for half a second before it, written as a ``t, x, y`` CSV and fitted with ``ssl-blackout calibrate
   ball``; the recovered parameters are compared with the simulator's model.
3. Noisy fits: closed-form tracks of kicks at ``--noisy-speeds`` (2, 4, 6 m/s), 3.5 s long, sampled at
   30 Hz with a random phase and 2 mm Gaussian noise per coordinate (like SSL-Vision), ``--seeds`` each,
   fitted with ``perception.ball_fit.fit_track`` (what ``calibrate ball`` runs); the largest relative
   error of each parameter per speed.

``python scripts/validate_ball.py [--json]``. Targets (issue 18): kicks within 1 cm of the closed form
over 3 m, each fitted parameter within 5 %.
"""

from __future__ import annotations

import argparse
import contextlib
import io
import json
import math
import sys
import tempfile
from pathlib import Path

import numpy as np

from perception.action import RobotCommand
from perception.ball_model import BallModel
from perception.field import DIVISION_B, ROBOT
from ssl_blackout.cli import main as cli_main
from ssl_blackout_env.physics import PhysicsConfig, World

DT = 1 / 30
START = (-4.2, 0.0)  # the robot's position, facing +x: 8.8 m of free field ahead (y = 0.4 misses the goal)
LANE_Y = 0.4


def _held_world(physics_hz: float, model: BallModel) -> World:
    """A world with the robot at rest holding the ball, facing +x."""
    w = World(DIVISION_B, PhysicsConfig(physics_hz=physics_hz, ball=model))
    front = ROBOT.front_distance + 0.0215 + 0.002
    w.reset((START[0], LANE_Y, 0.0), (START[0] + front, LANE_Y))
    for _ in range(30):
        w.step(RobotCommand(0.2, 0.0, 0.0, True), DT)
        if w.ball_held:
            break
    if not w.ball_held:
        raise RuntimeError("the robot did not capture the ball")
    for _ in range(60):  # come to rest with the ball
        w.step(RobotCommand(0.0, 0.0, 0.0, True), DT)
    return w


def kick_error(speed: float, physics_hz: float, model: BallModel, distance: float) -> dict:
    """Largest distance (m) between the simulated and the closed-form ball over the first ``distance``
    metres after a kick at ``speed`` from rest."""
    w = _held_world(physics_hz, model)
    x0, y0 = w.ball_x, w.ball_y
    w.step(RobotCommand(0.0, 0.0, 0.0, True, speed), DT)
    if not w.kicked_step:
        raise RuntimeError("no kick")
    worst, i, travel = 0.0, 1, 0.0
    while True:
        d = float(model.kicked(speed, [i * DT])[0][0])
        worst = max(worst, math.hypot(w.ball_x - (x0 + d), w.ball_y - y0))
        travel = w.ball_x - x0
        if travel >= distance or w.ball_speed == 0.0:
            break
        w.step(RobotCommand(), DT)
        i += 1
    return {"speed": speed, "physics_hz": physics_hz, "max_error_m": worst, "travel_m": travel, "steps": i}


def simulated_track(speed: float, model: BallModel, rest: float = 0.5, duration: float = 3.0) -> np.ndarray:
    """(t, x, y) rows at the control rate: the ball at rest for ``rest`` s, then kicked at ``speed``."""
    w = _held_world(120.0, model)
    rows, t = [], 0.0
    for _ in range(round(rest / DT)):
        w.step(RobotCommand(0.0, 0.0, 0.0, True), DT)
        t += DT
        rows.append((t, w.ball_x, w.ball_y))
    w.step(RobotCommand(0.0, 0.0, 0.0, True, speed), DT)
    t += DT
    rows.append((t, w.ball_x, w.ball_y))
    for _ in range(round(duration / DT)):
        w.step(RobotCommand(), DT)
        t += DT
        rows.append((t, w.ball_x, w.ball_y))
    return np.array(rows)


def fit_simulated(speed: float, model: BallModel) -> dict:
    track = simulated_track(speed, model)
    with tempfile.TemporaryDirectory() as tmp:
        csv_path = Path(tmp) / "sim_track.csv"
        csv_path.write_text("t,x,y\n" + "".join(f"{float(t)!r},{float(x)!r},{float(y)!r}\n" for t, x, y in track))
        out = io.StringIO()
        with contextlib.redirect_stdout(out):
            rc = cli_main(["calibrate", "ball", str(csv_path), "--json", "--out", str(Path(tmp) / "fit.json")])
        if rc != 0:
            raise RuntimeError(f"calibrate ball failed ({rc})")
    fit = json.loads(out.getvalue())
    truth = {**model.to_dict(), "v0": speed}
    rel = {k: abs(fit[k] - truth[k]) / abs(truth[k]) for k in truth}
    return {"kick_speed": speed, "points": len(track), **{k: fit[k] for k in ("a_slide", "a_roll", "k_switch", "v0", "rmse_m")},
            "truth": truth, "relative_error": rel, "max_relative_error": max(rel.values())}


def noisy_fits(speed: float, model: BallModel, seeds: int, noise: float = 0.002, rate: float = 30.0) -> dict:
    from perception.ball_fit import fit_track

    worst = {"a_slide": 0.0, "a_roll": 0.0, "k_switch": 0.0, "v0": 0.0}
    truth = {**model.to_dict(), "v0": speed}
    for seed in range(seeds):
        rng = np.random.default_rng(seed)
        t = np.arange(0.0, 3.5, 1 / rate) + rng.uniform(0, 1 / rate)
        d, _ = model.kicked(speed, t - 0.3 - rng.uniform(0, 1 / rate))
        xy = np.array([-3.5, -1.5]) + np.outer(d, [math.cos(0.4), math.sin(0.4)]) + rng.normal(0, noise, (len(t), 2))
        fit = fit_track(t, xy, f"synthetic track {speed} m/s seed {seed}")
        got = {**fit.model.to_dict(), "v0": fit.v0}
        for k in worst:
            worst[k] = max(worst[k], abs(got[k] - truth[k]) / abs(truth[k]))
    return {"kick_speed": speed, "seeds": seeds, "noise_m": noise, "rate_hz": rate, "max_relative_error": worst}


def main(argv: list[str] | None = None) -> int:
    p = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    p.add_argument("--speeds", type=float, nargs="*", default=[1.0, 2.0, 3.0, 4.0, 5.0, 6.0, 6.5])
    p.add_argument("--physics-hz", type=float, nargs="*", default=[120.0, 240.0, 1000.0])
    p.add_argument("--distance", type=float, default=3.0, help="compare over this many metres (default 3)")
    p.add_argument("--fit-speed", type=float, default=4.0, help="kick speed of the fitted track (default 4)")
    p.add_argument("--noisy-speeds", type=float, nargs="*", default=[2.0, 4.0, 6.0])
    p.add_argument("--seeds", type=int, default=10, help="noisy tracks per speed (default 10)")
    p.add_argument("--json", action="store_true", help="print the results as JSON")
    args = p.parse_args(argv)
    model = PhysicsConfig().ball
    kicks = [kick_error(v, hz, model, args.distance) for hz in args.physics_hz for v in args.speeds]
    fit = fit_simulated(args.fit_speed, model)
    noisy = [noisy_fits(v, model, args.seeds) for v in args.noisy_speeds]
    result = {
        "model": model.to_dict(),
        "max_position_error_m": max(k["max_error_m"] for k in kicks),
        "kicks": kicks,
        "fit": fit,
        "noisy_fit": noisy,
        "targets_met": {
            "kicks_within_1cm": max(k["max_error_m"] for k in kicks) <= 0.01,
            "fit_within_5_percent": fit["max_relative_error"] <= 0.05,
        },
    }
    if args.json:
        print(json.dumps(result, indent=2))
        return 0
    print(f"model: {model}")
    print(f"{'speed m/s':>9s} {'physics_hz':>10s} {'travel m':>9s} {'max error mm':>13s}")
    for k in kicks:
        print(f"{k['speed']:9.1f} {k['physics_hz']:10.0f} {k['travel_m']:9.2f} {k['max_error_m'] * 1000:13.4f}")
    print(f"max_position_error_m {result['max_position_error_m']:.3g}")
    print(f"fit of a {args.fit_speed} m/s kick ({fit['points']} points at 30 Hz): " + ", ".join(
        f"{k} {fit[k]:.4f} ({100 * fit['relative_error'][k]:.2f} %)" for k in ("a_slide", "a_roll", "k_switch", "v0")))
    for nf in noisy:
        print(f"noisy fits, {nf['kick_speed']} m/s kicks, {nf['seeds']} tracks ({nf['noise_m'] * 1000:.0f} mm, "
              f"{nf['rate_hz']:.0f} Hz), largest relative error: " + ", ".join(
                  f"{k} {100 * v:.1f} %" for k, v in nf["max_relative_error"].items()))
    print(f"targets met: {result['targets_met']}")
    return 0


if __name__ == "__main__":
    sys.exit(main())
