"""``ssl-blackout demo``: one episode of each task with a built-in controller, a video or PNG strip.

The controller (``TrueStateController``) reads the simulator's TRUE state: it exists to show and test the
environment, not to solve the challenge (the real policies, which see only observations, live in
``policies/``). The observation mode (``obs_mode``) still runs every step, so its self-localiser's belief
is what the pictures show: ``view`` ``topdown`` (the env's top-down render), ``onboard`` or ``both`` (see
``ssl_blackout_env.demo_views``).
"""

from __future__ import annotations

import argparse
import math

import numpy as np

from perception.action import CommandLimits, RobotCommand, command_to_action


def _wrap(a: float) -> float:
    return math.atan2(math.sin(a), math.cos(a))


class TrueStateController:
    """Drive to the ball facing it with the dribbler on; then stop (GrabBall) or turn towards the goal
    and kick (scoring tasks), aiming at the side of the goal the defender leaves open. MoveToPoint: drive
    to the target, slowing down near it, and stop there."""

    def __init__(self, kick_distance: float = 2.5, approach_speed: float = 1.5, turn_gain: float = 4.0) -> None:
        self.kick_distance = kick_distance
        self.approach_speed = approach_speed
        self.turn_gain = turn_gain

    def command(self, env) -> RobotCommand:
        env = env.unwrapped
        w, f, task = env.world, env.field, env.task
        rx, ry, th = w.robot_x, w.robot_y, w.robot_theta
        if not task.has_ball:
            return self._to_target(task.target, rx, ry, th)
        if not w.ball_held:
            dx, dy = w.ball_x - rx, w.ball_y - ry
            dist = math.hypot(dx, dy)
            err = _wrap(math.atan2(dy, dx) - th)
            omega = self.turn_gain * err
            gap = dist - env.robot_spec.front_distance - env.ball_spec.radius
            speed = min(self.approach_speed, 0.3 + 1.5 * max(gap, 0.0)) if abs(err) < 0.5 else 0.0
            # Robot-frame velocity towards the ball, also correcting the lateral offset.
            norm = dist or 1.0
            vx, vy = self._avoid_defense_areas(env, speed * dx / norm, speed * dy / norm)
            c, s = math.cos(th), math.sin(th)
            return RobotCommand(c * vx + s * vy, -s * vx + c * vy, omega, True, 0.0)
        if task.name == "grab_ball":
            return RobotCommand(0.0, 0.0, 0.0, True, 0.0)
        side = task.target_side
        gx = side * f.half_length
        aim_y = self._aim(env, gx)
        dx, dy = gx - rx, aim_y - ry
        err = _wrap(math.atan2(dy, dx) - th)
        dist = math.hypot(dx, dy)
        keep_out = f.defense_depth + env.robot_spec.radius + 0.25
        forward = 0.0
        if abs(err) < 0.3 and abs(gx - rx) > keep_out + 0.05 and dist > self.kick_distance:
            forward = 0.8
        omega = max(-2.5, min(2.5, self.turn_gain * err))
        kick = 6.5 if abs(err) < 0.03 and dist <= self.kick_distance + 0.5 else 0.0
        if abs(err) < 0.03 and abs(gx - rx) <= keep_out + 0.05:
            kick = 6.5
        return RobotCommand(forward, 0.0, omega, True, kick)

    def _to_target(self, target, rx: float, ry: float, th: float) -> RobotCommand:
        dx, dy = target[0] - rx, target[1] - ry
        dist = math.hypot(dx, dy)
        if dist < 0.01:
            return RobotCommand(0.0, 0.0, 0.0, False, 0.0)
        # Brake in time: v = sqrt(2 a d) with a margin under the 3 m/s^2 acceleration limit.
        speed = min(self.approach_speed, math.sqrt(2.0 * 1.5 * dist), 2.0 * dist)
        c, s = math.cos(th), math.sin(th)
        vx, vy = speed * dx / dist, speed * dy / dist
        return RobotCommand(c * vx + s * vy, -s * vx + c * vy, 0.0, False, 0.0)

    def _avoid_defense_areas(self, env, vx: float, vy: float) -> tuple[float, float]:
        """Field-frame velocity with the part towards a nearby defense area removed (scoring tasks)."""
        if not env.task.scores_defense_zones:
            return vx, vy
        f, w = env.field, env.world
        clearance = env.robot_spec.radius + 0.15
        for side in f.goal_sides:
            x_lo, x_hi = sorted((side * f.half_length, side * (f.half_length - f.defense_depth)))
            qx = min(max(w.robot_x, x_lo), x_hi)
            qy = min(max(w.robot_y, -f.defense_width / 2), f.defense_width / 2)
            nx, ny = w.robot_x - qx, w.robot_y - qy
            d = math.hypot(nx, ny)
            if 0 < d < clearance:
                nx, ny = nx / d, ny / d
                towards = vx * nx + vy * ny
                if towards < 0:
                    vx, vy = vx - towards * nx, vy - towards * ny
        return vx, vy

    def _aim(self, env, gx: float) -> float:
        f = env.field
        ball = (env.world.ball_x, env.world.ball_y)
        half = f.goal_width / 2 - env.ball_spec.radius - 0.03
        candidates = np.linspace(-half, half, 11)
        if not env.world.obstacles:
            return 0.0
        best, best_clear = 0.0, -1.0
        for y in candidates:
            clear = min(_point_segment_distance((ox, oy), ball, (gx, y)) for ox, oy, _ in env.world.obstacles)
            if clear > best_clear:
                best, best_clear = float(y), clear
        return best

    def action(self, env, limits: CommandLimits | None = None) -> np.ndarray:
        return command_to_action(self.command(env), limits or env.unwrapped.limits)


def _point_segment_distance(p, a, b) -> float:
    ax, ay = a
    bx, by = b
    px, py = p
    vx, vy = bx - ax, by - ay
    l2 = vx * vx + vy * vy
    t = 0.0 if l2 == 0 else max(0.0, min(1.0, ((px - ax) * vx + (py - ay) * vy) / l2))
    return math.hypot(px - ax - t * vx, py - ay - t * vy)


def run_episode(env_id: str, seed: int, controller: str = "scripted", record: bool = True, max_steps: int | None = None,
                rules: str | None = None, field: str | None = None, view: str = "topdown", obs_mode: str = "state",
                obs_options: dict | None = None):
    """One episode (``rules`` and ``field``: None for the env's defaults; ``view``: see
    ``ssl_blackout_env.demo_views.VIEWS``); returns (frames, summary dict)."""
    import gymnasium as gym

    import ssl_blackout_env  # noqa: F401  (registers the ids)
    from ssl_blackout_env.demo_views import DemoViews

    kwargs = {k: v for k, v in (("rules", rules), ("field", field), ("obs_options", obs_options)) if v is not None}
    env = gym.make(env_id, render_mode="rgb_array" if record else None, obs_mode=obs_mode, **kwargs)
    try:
        views = DemoViews(env, view) if record and view != "topdown" else None
        render = views.frame if views is not None else env.render
        obs, info = env.reset(seed=seed)
        ctrl = TrueStateController()
        frames = [render()] if record else []
        total = 0.0
        steps = 0
        terminated = truncated = False
        while not (terminated or truncated):
            if controller == "random":
                action = env.action_space.sample()
            else:
                action = ctrl.action(env)
            obs, reward, terminated, truncated, info = env.step(action)
            total += float(reward)
            steps += 1
            if record:
                frames.append(render())
            if max_steps is not None and steps >= max_steps:
                break
        summary = {
            "env_id": env_id,
            "seed": seed,
            "steps": steps,
            "elapsed": info["elapsed"],
            "success": info["success"],
            "failure": info["failure"],
            "points": info["points"],
            "rules": info["rules"],
            "distance": info.get("distance"),
            "return": total,
            "truncated": truncated,
        }
        return frames, summary
    finally:
        env.close()


OBS_MODES = ("state", "perception")


def demo(task: str = "all", out: str = "demo", seed: int = 0, controller: str = "scripted", fmt: str = "gif",
         max_steps: int | None = None, rules: str | None = None, field: str | None = None, view: str = "topdown",
         obs_mode: str = "state", detector: str | None = None) -> list[dict]:
    """Run the demo episodes, write ``<out>/<task>.<fmt>`` (gif, mp4 or png strip); returns the summaries.
    ``task="all"`` with ``rules``: the tasks that edition has a stage of. ``obs_mode`` ``perception``:
    ``detector`` is the ONNX model's path or ``ground_truth`` (None: the shipped model)."""
    from pathlib import Path

    from ssl_blackout_env import ENV_IDS
    from ssl_blackout_env.demo_views import VIEWS
    from ssl_blackout_env.rules import STAGES, check_edition
    from ssl_blackout_env.video import png_strip, write_video

    if view not in VIEWS:
        raise ValueError(f"view must be one of {VIEWS}, got {view!r}")
    if obs_mode not in OBS_MODES:
        raise ValueError(f"obs_mode must be one of {OBS_MODES}, got {obs_mode!r}")
    if detector is not None and obs_mode != "perception":
        raise ValueError("--detector is for --obs-mode perception")
    obs_options = None
    if obs_mode == "perception":
        if detector not in (None, "ground_truth") and not Path(detector).is_file():
            raise ValueError(f"detector model not found: {detector}")
        obs_options = {} if detector is None else {"model": detector}

    ids = {t: eid for eid, t in ENV_IDS.items()}
    if rules is not None:
        check_edition(rules)
    if task == "all":
        chosen = [eid for eid, t in ENV_IDS.items() if rules is None or t in STAGES[rules]]
    elif task in ids:
        chosen = [ids[task]]
    elif task in ENV_IDS:
        chosen = [task]
    else:
        raise ValueError(f"unknown task {task!r}; choose 'all', one of {sorted(ids)} or an env id {sorted(ENV_IDS)}")
    if controller not in ("scripted", "random"):
        raise ValueError(f"controller must be 'scripted' or 'random', got {controller!r}")
    if fmt not in ("gif", "mp4", "png"):
        raise ValueError(f"format must be gif, mp4 or png, got {fmt!r}")
    if fmt == "mp4":
        from ssl_blackout_env.video import check_mp4_writer

        check_mp4_writer()  # before any episode runs or any folder is made
    out_dir = Path(out)
    summaries = []
    for env_id in chosen:
        frames, summary = run_episode(env_id, seed, controller, max_steps=max_steps, rules=rules, field=field,
                                      view=view, obs_mode=obs_mode, obs_options=obs_options)
        name = ENV_IDS[env_id]
        if fmt == "png":
            path = png_strip(frames, out_dir / f"{name}.png")
        else:
            # Every other frame keeps GIFs small; the video still plays at the real speed.
            fps = 30.0 if fmt == "mp4" else 15.0
            path = write_video(frames if fmt == "mp4" else frames[::2], out_dir / f"{name}.{fmt}", fps=fps)
        summary["file"] = str(path)
        summaries.append(summary)
    return summaries


def _handler(args: argparse.Namespace) -> int:
    summaries = demo(args.task, args.out, args.seed, args.controller, args.format, args.max_steps, args.rules, args.field,
                     args.view, args.obs_mode, args.detector)
    print(f"{'env id':34s} {'outcome':32s} {'points':>6s} {'time s':>7s} {'return':>8s}  file")
    for s in summaries:
        if s["success"]:
            outcome = "success"
        elif s["failure"]:
            outcome = f"failure: {s['failure']}"
        else:
            outcome = "time out" if s["truncated"] else "stopped"
        if s["distance"] is not None:
            outcome += f" ({s['distance']:.3f} m from the target)"
        print(f"{s['env_id']:34s} {outcome:32s} {s['points']:>6d} {s['elapsed']:>7.2f} {s['return']:>8.2f}  {s['file']}")
    return 0


def register(groups) -> None:
    p = groups[None].add_parser(
        "demo",
        help="run one episode of each task with a built-in controller and write a top-down video",
        description="Run one episode per task (a controller that reads the true state, or random actions), "
        "write a video (gif/mp4) or a PNG strip per task and print the outcome. --view both: the top-down view "
        "with the self-localiser's belief beside the onboard camera frame with what perception found in it.",
    )
    p.add_argument("--task", default="all", help="all (default), grab_ball, score_empty_goal, score_defended_goal, move_to_point or an env id")
    p.add_argument("--out", default="demo", help="output folder (default: demo)")
    p.add_argument("--seed", type=int, default=0, help="reset seed (default: 0)")
    p.add_argument("--controller", choices=("scripted", "random"), default="scripted")
    p.add_argument("--format", choices=("gif", "mp4", "png"), default="gif", help="gif (default), mp4 (needs imageio-ffmpeg) or png strip")
    p.add_argument("--max-steps", type=int, default=None, help="stop an episode after this many steps")
    p.add_argument("--field", default=None,
                   help="field name or a lab field's .toml (default: the env's, division_b)")
    p.add_argument("--rules", default=None, choices=("2020", "2021", "2022"),
                   help="rules edition (default: the field's, see docs/env.md)")
    p.add_argument("--view", choices=("topdown", "onboard", "both"), default="topdown",
                   help="topdown (default): the field from above; onboard: the camera frame with the detections and "
                   "line points; both: the top-down view with the belief (ellipse, particles, line points) beside it")
    p.add_argument("--obs-mode", choices=OBS_MODES, default="state",
                   help="the observation mode that runs (and localises) each step: state (default; its onboard "
                   "frame is rendered for the picture only) or perception (the detector on rendered frames)")
    p.add_argument("--detector", default=None,
                   help="--obs-mode perception: the ONNX detector (default: the shipped model) or ground_truth")
    p.set_defaults(func=_handler)


__all__ = ["TrueStateController", "run_episode", "demo", "register"]
