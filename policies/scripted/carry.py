"""With the ball: carry it to the kick spot, aim and kick.

A ball taken near a wall or behind a goal line (by the pose, however uncertain) is first dragged out: the
robot, which faces the wall it took the ball from, backs off straight with the dribbler on, since turning
about a ball against a wall pushes it along the wall. Then, localised, the ball goes to the kick spot (at
most ``kick_distance`` from the goal, outside the defense area)
while the robot turns about the ball to face the aim point: the goal centre, or in ScoreDefendedGoal the
middle of the wider gap between the defender and a post; the flat kick comes once aligned and settled. Not
yet localised, the robot dribbles towards the seen goal."""

from __future__ import annotations

import math
from dataclasses import dataclass
from typing import Callable

import numpy as np

from perception.action import RobotCommand
from perception.observation import Proprioception, SlotView
from policies.scripted.estimator import Estimator
from policies.scripted.geometry import clip, defense_rects, open_gaps, widest_gap, wrap
from policies.scripted.motion import Motion
from policies.scripted.params import ScriptedParams
from policies.scripted.states import State


@dataclass(frozen=True)
class Aim:
    """Where the carry aims: the error of the robot's kick line (rad, counter-clockwise positive), the
    open window's half-width (rad; 0 unlocalised), the distance to the aim point (m) and the distance the
    ball still has to go to the kick spot (m)."""

    error: float
    window: float
    distance: float
    to_spot: float


class Carry:
    """The ``carry`` state and the kick. ``defended``: the task has a defender to aim past; ``go(state,
    reason)`` is the state machine's transition.

    Its state: the current ``aim`` (None outside ``carry``), the number of ``kicks``, and how long the robot
    has been settled before a narrow window."""

    def __init__(self, params: ScriptedParams, defended: bool, estimator: Estimator, motion: Motion,
                 go: Callable[[State, str], None]) -> None:
        self.params = params
        self.defended = bool(defended)
        self._est = estimator
        self._motion = motion
        self._go = go
        self.reset()

    def reset(self) -> None:
        self.aim: Aim | None = None
        self.kicks = 0
        self._narrow_for = 0.0
        self._drag_since: float | None = None
        self._dragged = False
        self._spot_cache: tuple | None = None  # (ball, defender key, kick spot) of the last spot search

    def forget_aim(self) -> None:
        """Leaving ``carry``: the aim, and whether the ball was dragged out, start afresh next time."""
        self.aim = None
        self._spot_cache = None
        self._drag_since = None
        self._dragged = False

    def _near_wall(self, ball_attack: np.ndarray, clear: float) -> bool:
        """Whether a ball at ``ball_attack`` lies within ``clear`` of the walls or behind a goal line."""
        f = self.params.field
        m = f.boundary_width - clear
        x, y = float(ball_attack[0]), float(ball_attack[1])
        inside = f.x_min - m <= x <= f.x_max + m and abs(y) <= f.half_width + m
        return not inside or abs(x) > f.half_length

    def _drag(self) -> RobotCommand | None:
        """The drag-out command while the ball (on the dribbler, by the pose or its estimate) is near a wall;
        None once it is clear, after ``drag_time``, or without any pose."""
        c, t = self.params.carry, self._est.time
        pose = self._est.pose or self._est.pose_estimate
        if self._dragged or pose is None:
            return None
        ball = pose.to_parent((self.params.ball_offset, 0.0))
        if self._drag_since is None:
            if not self._near_wall(ball, c.drag_clear):
                return None
            self._drag_since = t
        if t - self._drag_since > c.drag_time or not self._near_wall(ball, c.drag_clear + 0.1):
            self._dragged = True
            return None
        return RobotCommand(vx=-c.drag_speed, dribbler=True)

    def _defender(self, slots: dict[str, SlotView]) -> tuple[float, float] | None:
        """The defender's position (attack frame) where the task has one and it is seen, else None."""
        pose = self._est.pose
        if self.defended and slots["robot"].known and pose is not None:
            return pose.point_to_parent(float(slots["robot"].x), float(slots["robot"].y))
        return None

    def _window(self, x: float, y: float, defender: tuple[float, float] | None) -> tuple[float, float] | None:
        """The widest open window (low, high bearing, rad) into the goal seen from (x, y) (attack frame)."""
        posts, post_clear, defender_clear = self._goal_posts
        return widest_gap(open_gaps(posts, defender, (x, y), post_clear, defender_clear))

    @property
    def _goal_posts(self) -> tuple[tuple[tuple[float, float], tuple[float, float]], float, float]:
        """The target goal's posts (attack frame) and the clearances of ``open_gaps``: from a post and from
        the defender's centre."""
        p, f, c = self.params, self.params.field, self.params.carry
        rb = p.ball.radius
        return (((f.half_length, f.goal_width / 2), (f.half_length, -f.goal_width / 2)), rb + c.post_margin,
                p.robot.radius + rb + c.defender_margin)

    def _aim_point(self, slots: dict[str, SlotView], from_attack: np.ndarray) -> tuple[np.ndarray, float]:
        """The aim point (attack frame) and the half-width (rad) of its open window, seen from
        ``from_attack`` (the ball's position, attack frame)."""
        f = self.params.field
        window = self._window(float(from_attack[0]), float(from_attack[1]), self._defender(slots))
        if window is None:
            return np.array([f.half_length, 0.0]), 0.0
        lo, hi = window
        mid = 0.5 * (lo + hi)
        dx = f.half_length - from_attack[0]
        dist = dx / max(math.cos(mid), 1e-3)
        return from_attack + dist * np.array([math.cos(mid), math.sin(mid)]), 0.5 * (hi - lo)

    def _kick_spot(self, slots: dict[str, SlotView], ball_attack: np.ndarray) -> tuple[np.ndarray, tuple | None]:
        """Where to kick from (attack frame, ball position): the current ball position if it is within
        the kick distance and clear of the defense areas and the lines, else the nearest such point
        (task 3: on an arc that keeps the wider gap open); with ``_aim_point`` of the spot where it was
        computed on the way (else None)."""
        p, f, c = self.params, self.params.field, self.params.carry
        kick_distance = c.kick_distance_defended if self.defended else c.kick_distance_empty
        goal = np.array([f.half_length, 0.0])
        clearance = p.robot.radius + p.ball_offset + p.shield.defense_margin + 0.1
        rects = defense_rects(f, clearance)

        x_lo, x_hi, y_hi = f.x_min + 0.3, f.x_max - 0.3, f.half_width - 0.3

        def ok(q) -> bool:
            # inside the margins and strictly outside every grown defense area
            x, y = q[0], q[1]
            if not (x_lo <= x <= x_hi and abs(y) <= y_hi):
                return False
            return all(x < r[0] or x > r[1] or y < r[2] or y > r[3] for r in rects)

        defender_xy = self._defender(slots)
        bx, by = float(ball_attack[0]), float(ball_attack[1])
        posts, post_clear, defender_clear = self._goal_posts

        def score(q) -> float:
            # the aim point's window half-width (as _aim_point), less a cost of moving the ball there
            window = widest_gap(open_gaps(posts, defender_xy, q, post_clear, defender_clear))
            half = 0.5 * (window[1] - window[0]) if window is not None else 0.0
            return half - 0.05 * math.hypot(q[0] - bx, q[1] - by)

        rel = ball_attack - goal
        r = float(np.hypot(*rel))
        if r <= kick_distance and ok(ball_attack):
            aimed = self._aim_point(slots, ball_attack)
            if aimed[1] >= c.min_gap:
                return ball_attack, aimed
        # The search below costs ~40 aim evaluations: its spot is kept until the ball or the defender moved.
        defender, pose = slots["robot"], self._est.pose
        dx, dy = pose.point_to_parent(defender.x, defender.y) if defender.known and pose is not None else (0.0, 0.0)
        key = (float(ball_attack[0]), float(ball_attack[1]), dx, dy, defender.known)
        cached = self._spot_cache
        # Far from its spot the ball may move farther before the spot is looked for again.
        moved = 0.0 if cached is None else math.hypot(key[0] - cached[0][0], key[1] - cached[0][1])
        if cached is not None and moved < max(0.3, 0.5 * math.hypot(key[0] - cached[1][0], key[1] - cached[1][1])) \
                and math.hypot(key[2] - cached[0][2], key[3] - cached[0][3]) < 0.05 and key[4] == cached[0][4]:
            return cached[1], None
        spot = self._search_kick_spot(slots, ball_attack, ok, score, kick_distance, goal, rel)
        self._spot_cache = (key, spot)
        return spot, None

    def _search_kick_spot(self, slots, ball_attack, ok, score, kick_distance, goal, rel) -> np.ndarray:
        angle0 = math.atan2(rel[1], rel[0])
        gx, gy = float(goal[0]), float(goal[1])
        step, widest = math.radians(10.0), math.radians(70.0)
        angles = [a for a in (angle0 + step * k for k in range(-6, 7)) if abs(wrap(a - math.pi)) <= widest]
        units = [(math.cos(a), math.sin(a)) for a in angles]
        candidates = []
        for dist in (kick_distance, 0.8 * kick_distance, 0.65 * kick_distance):
            for cs, sn in units:
                q = (gx + dist * cs, gy + dist * sn)
                if ok(q):
                    candidates.append(q)
        if not candidates:
            return ball_attack
        if not self.defended:
            bx, by = float(ball_attack[0]), float(ball_attack[1])
            return np.array(min(candidates, key=lambda q: math.hypot(q[0] - bx, q[1] - by)))
        return np.array(max(candidates, key=score))

    def carry_towards(self, goal: np.ndarray, proprio: Proprioception) -> RobotCommand:
        """Not localised but the goal (robot frame) seen: dribble the ball towards it (turning in place to
        face it) until ``raw_stop_distance`` from it; the localised carry takes over once the pose is known.
        Still without a pose there, kick once aimed within a quarter of the goal's width and settled."""
        p, m, c = self.params, self.params.motion, self.params.carry
        to_goal = np.asarray(goal, dtype=float) - np.array([p.ball_offset, 0.0])
        dist = float(np.hypot(*to_goal))
        aim_err = math.atan2(to_goal[1], to_goal[0])
        self.aim = Aim(error=aim_err, window=0.0, distance=dist, to_spot=max(dist - c.raw_stop_distance, 0.0))
        speed = math.hypot(proprio.vx, proprio.vy)
        if dist <= c.raw_stop_distance + 0.3 and abs(aim_err) < math.atan2(0.25 * p.field.goal_width, dist) \
                and abs(proprio.omega) < c.settle_omega and speed < c.settle_speed:
            self._go(State.KICK, f"aimed at the seen goal (error {math.degrees(aim_err):.1f} deg), no pose")
            self.kicks += 1
            return RobotCommand(dribbler=True, kick_speed=c.kick_fraction * p.limits.max_kick_speed)
        omega = clip(m.carry_heading_gain * aim_err, m.hold_omega)
        v = 0.0
        if dist > c.raw_stop_distance:
            v = min(m.hold_speed, math.sqrt(2 * m.hold_accel * (dist - c.raw_stop_distance))) * max(0.0, math.cos(aim_err)) ** 2
        # Towards the goal (not along the heading, which is still turning), and turning in place rather
        # than about the ball: unlocalised, a defense area or a line may be just beside the robot.
        ux, uy = to_goal / max(dist, 1e-6)
        est, f = self._est.pose_estimate, p.field
        if est is not None and est.x < -(f.half_length - f.defense_depth) + 0.1 \
                and abs(est.y) < f.defense_width / 2 + 0.4:
            # Beside the own defense area (by the pose estimate, however uncertain): the straight line to
            # the goal cuts the area's corner, so first along the area's side (the estimate's heading is
            # far better than its position there).
            ux, uy = est.vector_to_local((1.0, 0.0))
        return RobotCommand(vx=v * ux, vy=v * uy, omega=omega, dribbler=True)

    def carry(self, slots: dict[str, SlotView], proprio: Proprioception) -> RobotCommand | None:
        """One step of ``carry`` (or the kick); None when the goal is lost (neither localised nor seen)."""
        p, m, c = self.params, self.params.motion, self.params.carry
        drag = self._drag()
        if drag is not None:
            return drag
        pose = self._est.pose
        if pose is None:
            goal = self._est.raw_goal(slots)
            if goal is None:
                return None
            return self.carry_towards(goal, proprio)
        ball_attack = pose.to_parent((p.ball_offset, 0.0))
        spot, aimed = self._kick_spot(slots, ball_attack)
        aim, half = aimed if aimed is not None else self._aim_point(slots, spot)
        aim_local = pose.to_local(aim)
        ball_local = np.array([p.ball_offset, 0.0])
        aim_err = math.atan2(aim_local[1], aim_local[0] - p.ball_offset)
        aim_dist = float(np.hypot(aim_local[0] - p.ball_offset, aim_local[1]))
        to_spot = pose.to_local(spot) - ball_local
        far = float(np.hypot(*to_spot))
        self.aim = Aim(error=aim_err, window=half, distance=aim_dist, to_spot=far)
        speed = math.hypot(proprio.vx, proprio.vy)
        tol = min(math.atan2(c.aim_tolerance, aim_dist), c.aim_window_fraction * half) if half > 0 else 0.0
        tol = max(tol, math.radians(0.5))
        settled = far < 0.1 and abs(aim_err) < tol and abs(proprio.omega) < c.settle_omega and speed < c.settle_speed
        if settled and half < c.min_gap:
            self._narrow_for += self._est.dt  # the best spot found has a narrow gap only: kick after a while
        else:
            self._narrow_for = 0.0
        if settled and (half >= c.min_gap or (half > 0 and self._narrow_for > c.narrow_gap_wait)):
            self._go(State.KICK, f"aligned (error {math.degrees(aim_err):.1f} deg, window {math.degrees(half):.1f})")
            self.kicks += 1
            return RobotCommand(dribbler=True, kick_speed=c.kick_fraction * p.limits.max_kick_speed)
        if abs(aim_err) > c.in_place_turn and aim_dist >= p.approach.far_ball_distance:
            return RobotCommand(omega=clip(m.carry_heading_gain * aim_err, m.hold_omega), dribbler=True)
        if far < 0.1:
            omega = clip(m.carry_heading_gain * aim_err, m.hold_omega)
            if abs(aim_err) < 4 * tol:
                omega = clip(omega, 0.8)
            return self._motion.orbit(omega)
        # Move the ball towards the kick spot, turning about it towards the aim.
        v = min(m.hold_speed, math.sqrt(2 * m.hold_accel * far))
        omega = clip(m.carry_heading_gain * aim_err, m.hold_omega)
        ux, uy = to_spot / far
        return RobotCommand(vx=v * ux, vy=v * uy - omega * p.ball_offset, omega=omega, dribbler=True)
