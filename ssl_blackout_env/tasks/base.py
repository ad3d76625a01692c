"""Task base: start-state sampling, the rules' points, the trial's end, success and the shaped reward.

A task is composed with the physics world by the env (panda-gym style): the world owns actuation and
contacts, the task reads the world's state after each control step and scores it by the rules edition it
was bound with (``ssl_blackout_env.rules``). All positions are in the field frame (m), the target goal at
``x = target_side * field.length / 2``.
"""

from __future__ import annotations

import math
from dataclasses import dataclass, fields

import numpy as np

from perception.field import BALL, ROBOT, BallSpec, FieldGeometry, RobotSpec
from ssl_blackout_env.rules import STILL_OMEGA, STILL_SPEED, Rules, default_edition, rules_for

# Ends of a trial that are not a success. The rules' own: a goal that was not kicked (2021 stage 3) and
# 10 s without moving (2022 stage 1). The others are the ``early_end`` training option's, not the rules'.
FAIL_GOAL_NOT_KICKED = "goal_not_kicked"
FAIL_IDLE = "idle"
FAIL_BALL_LEFT_FIELD = "ball_left_field"
FAIL_ROBOT_LEFT_FIELD = "robot_left_field"
FAIL_ROBOT_IN_DEFENSE_AREA = "robot_in_defense_area"


@dataclass(frozen=True)
class StartState:
    """Where a trial starts: robot pose (x, y, theta), ball (x, y), static robots' poses, target goal side,
    and the target position (x, y) of MoveToPoint (None in the other tasks)."""

    robot: tuple[float, float, float]
    ball: tuple[float, float]
    target_side: int = 1
    defenders: tuple[tuple[float, float, float], ...] = ()
    target: tuple[float, float] | None = None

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
        if self.target is not None:
            target = tuple(float(v) for v in self.target)
            if len(target) != 2 or not all(math.isfinite(v) for v in target):
                raise ValueError(f"StartState.target must be None or finite (x, y), got {self.target!r}")
            object.__setattr__(self, "target", target)
        object.__setattr__(self, "robot", robot)
        object.__setattr__(self, "ball", ball)
        object.__setattr__(self, "defenders", defenders)


HOLD_CAP = 20.0
"""The most that ``RewardConfig.hold``'s motion measure counts per second (in units of the still thresholds)."""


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
    hold: float = 0.0
    """MoveToPoint, training only (0: off): per second within twice the tolerance of the target, times minus
    the robot's speed over the rules' still speed plus its turn rate over the still turn rate (the sum at most
    ``HOLD_CAP``), so that a policy learns to stop there; the rules' still end is then within reach."""
    still: float = 0.0
    """MoveToPoint, training only (0: off): per second within the tolerance of the target, its weight over one
    plus the motion measure of ``hold`` (the speed over the still speed plus the turn rate over the still turn
    rate): the full weight standing still, less the more the robot moves, never negative, so that being in the
    tolerance and slow pays, where ``hold`` made leaving the zone cheaper than standing in it."""
    close: float = 0.0
    """MoveToPoint, training only (0: off): per second, its weight over one plus the distance to the target in
    tolerances (the full weight on the target, half at the tolerance, a tenth at nine tolerances): unlike the
    potential-based ``approach``, being near pays every second, so that staying on the target outweighs the
    discounted success reward's distance."""

    def __post_init__(self) -> None:
        for f in fields(self):
            v = getattr(self, f.name)
            if not (isinstance(v, (int, float)) and math.isfinite(v)):
                raise ValueError(f"RewardConfig.{f.name} must be a finite number, got {v!r}")
        if self.hold < 0:
            raise ValueError(f"RewardConfig.hold must be >= 0 (it weighs a penalty), got {self.hold!r}")
        for name in ("still", "close"):
            if getattr(self, name) < 0:
                raise ValueError(f"RewardConfig.{name} must be >= 0 (it weighs a bonus), got {getattr(self, name)!r}")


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
    """Base class. Subclasses set ``name`` and implement ``sample_start``, ``_outcome`` and ``_terms``.

    ``bind`` gives the task its field and rules (``ssl_blackout_env.rules.Rules``; default: the field's
    edition). ``early_end=True`` (a training option, not the rules) also ends a trial when the ball or the
    robot leaves the field lines or, in the scoring tasks, the robot enters a defense area.
    """

    name: str = "task"
    stage: int = 0
    reward_terms: tuple[str, ...] = ()
    scores_defense_zones: bool = False
    """The robot entering a (counting) defense zone costs a point (the scoring tasks)."""
    has_ball: bool = True
    trial_time: float = 60.0
    """The trial's time limit (s); the env sets it to its own ``trial_time``."""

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
        self.rules: Rules | None = None
        self.early_end = False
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
        self.stopped_with_ball = False
        self.kicked_since_touch = False
        self.moved = False
        self.still_for = 0.0
        self._prev: tuple[float, float, float] | None = None

    def extra_info(self) -> dict:
        """Task-specific entries of the env's ``info`` (none by default)."""
        return {}

    def bind(self, field: FieldGeometry, robot_spec: RobotSpec, ball_spec: BallSpec, rules: "Rules | str | None" = None,
             early_end: bool = False) -> None:
        """The field, the specs and the rules (a ``Rules``, an edition such as ``"2021"``, or None: the
        field's default edition) the task scores by."""
        self.field, self.robot_spec, self.ball_spec = field, robot_spec, ball_spec
        self._front = robot_spec.front_distance
        if rules is None:
            rules = default_edition(field, self.name)
        if isinstance(rules, str):
            rules = rules_for(rules, self.name)
        if not isinstance(rules, Rules) or rules.task != self.name:
            raise ValueError(f"rules must be an edition or the Rules of {self.name}, got {rules!r}")
        if not isinstance(early_end, bool):
            raise ValueError(f"early_end must be True or False, got {early_end!r}")
        self.rules = rules
        self.early_end = early_end

    def reset(self, world, start: StartState) -> None:
        """Start a trial (the world is already placed at ``start``)."""
        self._clear()
        if start.target_side not in self.field.goal_sides:
            raise ValueError(f"target_side {start.target_side} has no goal on field {self.field.name!r}")
        self.target_side = start.target_side
        self._goal = (start.target_side * self.field.half_length, 0.0)
        self._goal_sides = self.rules.goal_sides(self.field, start.target_side)
        self._zone_sides = self.rules.zone_sides(self.field, start.target_side)
        self._prev = self._potentials(world)

    def criteria(self) -> dict[str, bool]:
        """Each rule criterion of this task's stage and whether it is met so far."""
        return {}

    # --- sampling helpers --------------------------------------------------------------------------------
    def sample_start(self, rng: np.random.Generator) -> StartState:
        raise NotImplementedError

    def _sample_side(self, rng: np.random.Generator) -> int:
        """The target goal: either at random, or the one goal of a half field (the draw is made either way)."""
        side = 1 if rng.random() < 0.5 else -1
        return side if side in self.field.goal_sides else 1

    def _uniform_point(self, rng: np.random.Generator, margin: float, x_sign: int = 0) -> tuple[float, float]:
        """A point ``margin`` inside the field lines; ``x_sign`` +1/-1: on that half of a two-goal field."""
        f = self.field
        hx, hy = f.half_length - margin, f.half_width - margin
        if f.goals == 1:
            x = float(rng.uniform(margin, hx))
        else:
            x = float(rng.uniform(0.0 if x_sign else -hx, hx))
            if x_sign:
                x *= x_sign
        return x, float(rng.uniform(-hy, hy))

    def _outside_defense_areas(self, xy: tuple[float, float], margin: float) -> bool:
        return not any(bool(self.field.in_defense_area(xy, side, margin)) for side in self.field.goal_sides)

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

    def robot_in_defense_area(self, x: float, y: float, sides: tuple[int, ...] | None = None) -> bool:
        """Whether the robot's (circular) footprint overlaps a defense area (of ``sides``, default all)."""
        f = self.field
        r = self.robot_spec.radius
        y_lo, y_hi = -f.defense_width / 2, f.defense_width / 2
        ddy = max(y_lo - y, 0.0, y - y_hi)
        for side in f.goal_sides if sides is None else sides:
            x_lo, x_hi = sorted((side * f.half_length, side * (f.half_length - f.defense_depth)))
            ddx = max(x_lo - x, 0.0, x - x_hi)
            if ddx * ddx + ddy * ddy < r * r:
                return True
        return False

    def step(self, world, dt: float) -> TaskStep:
        """Score the control step that the world just made."""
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
        if world.robot_speed >= STILL_SPEED or abs(world.robot_omega) >= STILL_OMEGA:
            self.moved = True
            self.still_for = 0.0
        elif self.moved:
            self.still_for += dt
        # The penalty counts once per trial, like every other criterion (docs/env.md).
        if self.scores_defense_zones and not self.robot_entered_defense_area \
                and self.robot_in_defense_area(world.robot_x, world.robot_y, self._zone_sides):
            self.robot_entered_defense_area = True
            self.points -= 1
        goal = self._goal_side(world)
        success, failure = self._outcome(world, goal)
        if not success and failure is None:
            idle = self.rules.idle_end
            if idle is not None and self.moved and self.still_for >= idle - 1e-9:
                failure = FAIL_IDLE
            elif self.early_end:
                failure = self._early_failure(world, goal)
        pot = self._potentials(world)
        terms = self._terms(pot, world, dt)
        self._prev = pot
        w = self.reward
        terms["points"] = w.points * (self.points - points_before)
        terms["time"] = w.time * dt
        terms["success"] = w.success if success else 0.0
        terms["failure"] = w.failure if failure is not None else 0.0
        return TaskStep(terms, success, failure)

    def _early_failure(self, world, goal: int | None) -> str | None:
        """The ``early_end`` training option's ends (not the rules): the ball (unless in a goal) or the
        robot past the field lines, the robot in a defense area (scoring tasks)."""
        f = self.field
        rb, rr = self.ball_spec.radius, self.robot_spec.radius
        if goal is None and not f.in_field((world.ball_x, world.ball_y), rb):
            return FAIL_BALL_LEFT_FIELD
        if not f.in_field((world.robot_x, world.robot_y), rr):
            return FAIL_ROBOT_LEFT_FIELD
        if self.scores_defense_zones and self.robot_in_defense_area(world.robot_x, world.robot_y):
            return FAIL_ROBOT_IN_DEFENSE_AREA
        return None

    def _goal_side(self, world) -> int | None:
        """The side of the goal the ball has fully entered (the whole ball behind the goal line), else None."""
        f = self.field
        rb = self.ball_spec.radius
        if abs(world.ball_y) >= f.goal_width / 2:
            return None
        for side in f.goal_sides:
            x = world.ball_x * side
            if f.half_length + rb < x <= f.half_length + f.goal_depth:
                return side
        return None

    def _outcome(self, world, goal: int | None) -> tuple[bool, str | None]:
        raise NotImplementedError

    def _terms(self, pot: tuple[float, float, float], world, dt: float) -> dict[str, float]:
        raise NotImplementedError
