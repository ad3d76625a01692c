"""Task base: start-state sampling, the rules' points, success, failure and the shaped reward.

A task is composed with the physics world by the env (panda-gym style): the world owns actuation and
contacts, the task reads the world's state after each control step and scores it. All positions are in
the field frame (m), the target goal at ``x = target_side * field.length / 2``.
"""

from __future__ import annotations

import math
from dataclasses import dataclass, fields

import numpy as np

from perception.field import BALL, ROBOT, BallSpec, FieldGeometry, RobotSpec

FAIL_BALL_LEFT_FIELD = "ball_left_field"
FAIL_ROBOT_LEFT_FIELD = "robot_left_field"
FAIL_ROBOT_IN_DEFENSE_AREA = "robot_in_defense_area"
FAIL_GOAL_NOT_KICKED = "goal_not_kicked"


@dataclass(frozen=True)
class StartState:
    """Where a trial starts: robot pose (x, y, theta), ball (x, y), static robots' poses, target goal side."""

    robot: tuple[float, float, float]
    ball: tuple[float, float]
    target_side: int = 1
    defenders: tuple[tuple[float, float, float], ...] = ()

    def __post_init__(self) -> None:
        robot = tuple(float(v) for v in self.robot)
        ball = tuple(float(v) for v in self.ball)
        defenders = tuple(tuple(float(v) for v in d) for d in self.defenders)
        if len(robot) != 3 or len(ball) != 2 or any(len(d) != 3 for d in defenders):
            raise ValueError("StartState needs robot = (x, y, theta), ball = (x, y), defenders = ((x, y, theta), ...)")
        if not all(math.isfinite(v) for v in (*robot, *ball, *(v for d in defenders for v in d))):
            raise ValueError(f"StartState values must be finite, got {self}")
        if self.target_side not in (1, -1):
            raise ValueError(f"StartState.target_side must be +1 or -1, got {self.target_side!r}")
        object.__setattr__(self, "robot", robot)
        object.__setattr__(self, "ball", ball)
        object.__setattr__(self, "defenders", defenders)


@dataclass(frozen=True)
class RewardConfig:
    """Weights of the shaped reward terms (see each task's docstring for which terms it uses).

    Potential-based terms (``approach``, ``face``, ``ball_progress``) pay the decrease of a distance
    (or the increase of an alignment) between two control steps, so they cannot be farmed by going back
    and forth.
    """

    approach: float = 1.0
    """Per metre the dribbler centre gets closer to the ball."""
    face: float = 0.2
    """Per unit increase of cos(bearing of the ball) (facing the ball with the dribbler)."""
    ball_progress: float = 2.0
    """Per metre the ball gets closer to the target goal centre (scoring tasks)."""
    points: float = 1.0
    """Per rule point gained (negative for points lost)."""
    time: float = -0.1
    """Per second of the trial."""
    success: float = 10.0
    failure: float = -5.0

    def __post_init__(self) -> None:
        for f in fields(self):
            v = getattr(self, f.name)
            if not (isinstance(v, (int, float)) and math.isfinite(v)):
                raise ValueError(f"RewardConfig.{f.name} must be a finite number, got {v!r}")


class TaskStep:
    """What a task says about one control step: reward terms (name -> value), success, failure reason."""

    __slots__ = ("terms", "success", "failure")

    def __init__(self, terms: dict[str, float], success: bool, failure: str | None) -> None:
        self.terms = terms
        self.success = success
        self.failure = failure

    @property
    def reward(self) -> float:
        return sum(self.terms.values())

    @property
    def terminated(self) -> bool:
        return self.success or self.failure is not None


class Task:
    """Base class. Subclasses set ``name`` and implement ``sample_start`` and ``_score``."""

    name: str = "task"
    stage: int = 0
    reward_terms: tuple[str, ...] = ()
    defense_area_fails: bool = False

    def __init__(self, reward: RewardConfig | None = None, start_margin: float = 0.3, min_ball_distance: float = 0.5) -> None:
        if not (math.isfinite(start_margin) and start_margin >= 0):
            raise ValueError(f"start_margin must be a finite number >= 0, got {start_margin!r}")
        if not (math.isfinite(min_ball_distance) and min_ball_distance >= 0):
            raise ValueError(f"min_ball_distance must be a finite number >= 0, got {min_ball_distance!r}")
        self.reward = reward or RewardConfig()
        self.start_margin = float(start_margin)
        self.min_ball_distance = float(min_ball_distance)
        self.field: FieldGeometry | None = None
        self.robot_spec: RobotSpec = ROBOT
        self.ball_spec: BallSpec = BALL
        self.target_side = 1
        self._clear()

    def __repr__(self) -> str:
        return f"{type(self).__name__}(reward={self.reward!r})"

    # --- episode state ---------------------------------------------------------------------------------
    def _clear(self) -> None:
        self.points = 0
        self.touched = False
        self.touched_with_dribbler = False
        self.ball_entered_defense_area = False
        self.ball_entered_goal = False
        self.robot_entered_defense_area = False
        self.kicked_since_touch = False
        self._prev: tuple[float, float, float] | None = None

    def bind(self, field: FieldGeometry, robot_spec: RobotSpec, ball_spec: BallSpec) -> None:
        self.field, self.robot_spec, self.ball_spec = field, robot_spec, ball_spec
        self._front = robot_spec.front_distance

    def reset(self, world, start: StartState) -> None:
        """Start a trial (the world is already placed at ``start``)."""
        self._clear()
        self.target_side = start.target_side
        self._goal = (start.target_side * self.field.half_length, 0.0)
        self._prev = self._potentials(world)

    # --- sampling helpers --------------------------------------------------------------------------------
    def sample_start(self, rng: np.random.Generator) -> StartState:
        raise NotImplementedError

    def _uniform_point(self, rng: np.random.Generator, margin: float, x_sign: int = 0) -> tuple[float, float]:
        f = self.field
        hx, hy = f.half_length - margin, f.half_width - margin
        x = float(rng.uniform(0.0 if x_sign else -hx, hx))
        if x_sign:
            x *= x_sign
        return x, float(rng.uniform(-hy, hy))

    def _outside_defense_areas(self, xy: tuple[float, float], margin: float) -> bool:
        return not (bool(self.field.in_defense_area(xy, 1, margin)) or bool(self.field.in_defense_area(xy, -1, margin)))

    # --- scoring ---------------------------------------------------------------------------------------------
    def _potentials(self, world) -> tuple[float, float, float]:
        """(dribbler-centre-to-ball distance, cos of the ball's bearing, ball-to-goal distance)."""
        c, s = math.cos(world.robot_theta), math.sin(world.robot_theta)
        fx = world.robot_x + c * self._front
        fy = world.robot_y + s * self._front
        bx, by = world.ball_x, world.ball_y
        d_ball = math.hypot(bx - fx, by - fy)
        dx, dy = bx - world.robot_x, by - world.robot_y
        dist = math.hypot(dx, dy)
        cos_b = (c * dx + s * dy) / dist if dist > 1e-9 else 1.0
        d_goal = math.hypot(bx - self._goal[0], by - self._goal[1])
        return d_ball, cos_b, d_goal

    def robot_in_defense_area(self, x: float, y: float) -> bool:
        """Whether the robot's (circular) footprint overlaps either defense area."""
        f = self.field
        r = self.robot_spec.radius
        y_lo, y_hi = -f.defense_width / 2, f.defense_width / 2
        ddy = max(y_lo - y, 0.0, y - y_hi)
        for side in (1, -1):
            x_lo, x_hi = sorted((side * f.half_length, side * (f.half_length - f.defense_depth)))
            ddx = max(x_lo - x, 0.0, x - x_hi)
            if ddx * ddx + ddy * ddy < r * r:
                return True
        return False

    def step(self, world, dt: float) -> TaskStep:
        """Score the control step that the world just made."""
        f = self.field
        points_before = self.points
        if world.touched_step:
            if not self.touched:
                self.touched = True
                self.points += 1
            if not world.kicked_step:
                self.kicked_since_touch = False
        if world.captured_step or world.ball_held:
            if not self.touched:
                self.touched = True
                self.points += 1
            if not self.touched_with_dribbler:
                self.touched_with_dribbler = True
                self.points += 1
        if world.kicked_step:
            self.kicked_since_touch = True
        failure = None
        bx, by = world.ball_x, world.ball_y
        rb = self.ball_spec.radius
        goal = self._check_goal(world)
        if goal is not True and (abs(bx) > f.half_length + rb or abs(by) > f.half_width + rb):
            failure = FAIL_BALL_LEFT_FIELD
        rr = self.robot_spec.radius
        if abs(world.robot_x) > f.half_length + rr or abs(world.robot_y) > f.half_width + rr:
            failure = failure or FAIL_ROBOT_LEFT_FIELD
        if self.defense_area_fails and self.robot_in_defense_area(world.robot_x, world.robot_y):
            if not self.robot_entered_defense_area:
                self.robot_entered_defense_area = True
                self.points -= 1
            failure = failure or FAIL_ROBOT_IN_DEFENSE_AREA
        success = False
        if failure is None:
            success, failure = self._outcome(world, goal)
        pot = self._potentials(world)
        terms = self._terms(pot, world, dt)
        self._prev = pot
        w = self.reward
        terms["points"] = w.points * (self.points - points_before)
        terms["time"] = w.time * dt
        terms["success"] = w.success if success else 0.0
        terms["failure"] = w.failure if failure is not None else 0.0
        return TaskStep(terms, success, failure)

    def _check_goal(self, world) -> bool | None:
        """True when the ball is in the target goal, False in the other goal, None elsewhere."""
        return None

    def _outcome(self, world, goal: bool | None) -> tuple[bool, str | None]:
        raise NotImplementedError

    def _terms(self, pot: tuple[float, float, float], world, dt: float) -> dict[str, float]:
        raise NotImplementedError
