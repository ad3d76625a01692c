"""Move to specific coordinates (2022 stage 3, 2020 stage 4 of the Vision Blackout challenge): no ball."""

from __future__ import annotations

import math

import numpy as np

from ssl_blackout_env.rules import STILL_OMEGA, STILL_SPEED
from ssl_blackout_env.tasks.base import FAIL_ROBOT_LEFT_FIELD, HOLD_CAP, StartState, Task, TaskStep

PARKED_BALL: tuple[float, float] = (0.0, -1000.0)
"""Where the ball lies in this task: far outside the walls, so no sensor sees it and nothing touches it."""
FAIL_OFF_TARGET = "off_target"
END_STILL = "still"
END_TIME = "time"


class MoveToPoint(Task):
    """Drive to a target position given in field coordinates; there is no ball.

    Start (2022 stage 3): a target uniformly inside the field (``start_margin`` inside the lines); a start
    seed uniformly inside the field; the robot uniformly within ``seed_radius`` (0.5 m) of the seed, at
    least ``min_ball_distance`` (here: from the target, 0.5 m) away from the target and ``start_margin``
    inside the lines, with a random heading; the target goal side at random on a two-goal field (it fixes the
    attack frame in which the observation gives the target), the one goal on a half field.

    End: ``still_time`` (10 s) without moving once the robot has moved, or ``trial_time`` (the env's, 60 s).
    Not moving: the robot's speed below ``still_speed`` and its turn rate below ``still_omega`` (default the
    rules' ``STILL_SPEED`` 0.05 m/s and ``STILL_OMEGA`` 0.2 rad/s, as for 2022 stage 1); moving: either at or
    above its threshold. The ``early_end`` training option also ends a trial when the robot leaves the field
    lines (``robot_left_field``). The trial is scored when it ends: score = minus
    the straight-line distance (m) from the robot centre to the target (2022), time = the trial time with the
    10 s of standing still subtracted (2020). Success: the final distance at most ``tolerance`` (0.1 m);
    otherwise the trial ends with the failure ``off_target``. There are no rule points.

    Reward terms: ``approach`` (per metre the robot centre gets closer to the target), ``time``, ``hold``
    (training only, off by default: motion within twice the tolerance of the target, ``RewardConfig.hold``),
    ``still`` (training only, off by default: a bonus within the tolerance, the more the slower,
    ``RewardConfig.still``), ``close`` (training only, off by default: per second, the nearer the more,
    ``RewardConfig.close``), ``success``, ``failure``.

    ``info`` (via ``extra_info``): ``target`` (field frame), ``distance`` (m, now), ``score`` (minus the
    distance), ``moved``, ``still_time`` (s without moving since the last motion), ``end`` (None, ``still``
    or ``time``), ``trial_time`` (s; at a still end the 10 s are subtracted).
    """

    name = "move_to_point"
    stage = 3
    reward_terms = ("approach", "time", "hold", "still", "close", "success", "failure")
    has_ball = False

    def __init__(self, *args, tolerance: float = 0.1, still_speed: float = STILL_SPEED, still_omega: float = STILL_OMEGA,
                 still_time: float = 10.0, seed_radius: float = 0.5, **kwargs) -> None:
        super().__init__(*args, **kwargs)
        for key, value in (("tolerance", tolerance), ("still_speed", still_speed), ("still_omega", still_omega),
                           ("still_time", still_time)):
            if isinstance(value, bool) or not isinstance(value, (int, float)) or not (math.isfinite(value) and value > 0):
                raise ValueError(f"MoveToPoint {key} must be a finite number > 0, got {value!r}")
        if isinstance(seed_radius, bool) or not isinstance(seed_radius, (int, float)) or not (
                math.isfinite(seed_radius) and seed_radius >= 0):
            raise ValueError(f"MoveToPoint seed_radius must be a finite number >= 0, got {seed_radius!r}")
        self.tolerance = float(tolerance)
        self.still_speed = float(still_speed)
        self.still_omega = float(still_omega)
        self.still_time = float(still_time)
        self.seed_radius = float(seed_radius)

    @property
    def hold_radius(self) -> float:
        """The distance (m) from the target within which ``RewardConfig.hold`` costs motion: twice the tolerance."""
        return 2.0 * self.tolerance

    def _clear(self) -> None:
        super()._clear()
        self.target: tuple[float, float] | None = None
        self.elapsed = 0.0
        self.moved = False
        self.still_for = 0.0
        self.distance = math.inf
        self.end: str | None = None

    def sample_start(self, rng: np.random.Generator) -> StartState:
        side = self._sample_side(rng)
        f, m = self.field, self.start_margin
        for _ in range(1000):
            target = self._uniform_point(rng, m)
            sx, sy = self._uniform_point(rng, m)
            r = self.seed_radius * math.sqrt(float(rng.random()))
            a = float(rng.uniform(-math.pi, math.pi))
            rx, ry = sx + r * math.cos(a), sy + r * math.sin(a)
            if not f.in_field((rx, ry), -m):
                continue
            if math.hypot(target[0] - rx, target[1] - ry) < self.min_ball_distance:
                continue
            th = float(rng.uniform(-math.pi, math.pi))
            return StartState(robot=(rx, ry, th), ball=PARKED_BALL, target_side=side, target=target)
        raise RuntimeError("could not sample a start state; the field is too small for the margins")

    def reset(self, world, start: StartState) -> None:
        if start.target is None:
            raise ValueError("MoveToPoint needs a start with a target: StartState(..., target=(x, y))")
        super().reset(world, start)
        self.target = start.target
        self.distance = self._distance(world)

    def _distance(self, world) -> float:
        return math.hypot(world.robot_x - self.target[0], world.robot_y - self.target[1])

    def _potentials(self, world) -> tuple[float, float, float]:
        return (self._distance(world), 0.0, 0.0) if self.target is not None else (0.0, 0.0, 0.0)

    def step(self, world, dt: float) -> TaskStep:
        self.elapsed += dt
        if world.robot_speed >= self.still_speed or abs(world.robot_omega) >= self.still_omega:
            self.moved = True
            self.still_for = 0.0
        elif self.moved:
            self.still_for += dt
        d_prev = self.distance
        self.distance = self._distance(world)
        success, failure = False, None
        if self.moved and self.still_for >= self.still_time - 1e-6:
            self.end = END_STILL
        elif self.elapsed >= self.trial_time - 1e-6:
            self.end = END_TIME
        if self.end is not None:
            success = self.distance <= self.tolerance
            failure = None if success else FAIL_OFF_TARGET
        elif self.early_end and not self.field.in_field((world.robot_x, world.robot_y), self.robot_spec.radius):
            failure = FAIL_ROBOT_LEFT_FIELD
        w = self.reward
        hold = still = 0.0
        in_hold = w.hold and self.distance <= self.hold_radius
        in_still = w.still and self.distance <= self.tolerance
        if in_hold or in_still:
            motion = world.robot_speed / self.still_speed + abs(world.robot_omega) / self.still_omega
            if in_hold:
                hold = -w.hold * dt * min(motion, HOLD_CAP)
            if in_still:
                still = w.still * dt / (1.0 + motion)
        terms = {
            "approach": w.approach * (d_prev - self.distance),
            "time": w.time * dt,
            "hold": hold,
            "still": still,
            "close": w.close * dt / (1.0 + self.distance / self.tolerance) if w.close else 0.0,
            "success": w.success if success else 0.0,
            "failure": w.failure if failure is not None else 0.0,
        }
        return TaskStep(terms, success, failure)

    def extra_info(self) -> dict:
        trial_time = self.elapsed - (self.still_time if self.end == END_STILL else 0.0)
        return {
            "target": self.target,
            "distance": self.distance,
            "score": -self.distance,
            "moved": self.moved,
            "still_time": self.still_for,
            "end": self.end,
            "trial_time": max(trial_time, 0.0),
        }
