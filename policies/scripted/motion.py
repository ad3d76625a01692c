"""Motion primitives of the scripted behaviours: drive to a point (round the defense areas when localised),
turn about the ball on the dribbler."""

from __future__ import annotations

import math

import numpy as np

from policies.scripted.estimator import Estimator
from policies.scripted.geometry import clip, defense_rects, point_rect_distance, segment_hits_rect, wrap
from policies.scripted.params import ScriptedParams
from policies.scripted.shield import Shield
from perception.action import RobotCommand


class Motion:
    """Commands towards targets in the robot frame, by the ``estimator``'s pose and the ``shield``'s margins;
    ``scoring``: the defense areas are forbidden."""

    def __init__(self, params: ScriptedParams, scoring: bool, estimator: Estimator, shield: Shield) -> None:
        self.params = params
        self.scoring = bool(scoring)
        self._est = estimator
        self._shield = shield

    def drive(self, target: np.ndarray, speed: float, face: float, with_ball: bool, decel: float | None = None,
              final_speed: float = 0.0) -> RobotCommand:
        """Move towards ``target`` (robot frame) at up to ``speed``, turning to the bearing ``face``;
        localised, around the defense areas. With the ball, the ball (not the centre) follows the path."""
        p, m = self.params, self.params.motion
        target = self.avoid_defense_areas(target)
        dist = float(np.hypot(*target))
        decel = decel if decel is not None else (m.hold_accel if with_ball else m.approach_decel)
        v = min(speed, math.sqrt(2 * decel * dist) + final_speed)
        heading_error = wrap(face)
        omega_max = m.hold_omega if with_ball else m.max_omega
        omega = clip((m.carry_heading_gain if with_ball else m.heading_gain) * heading_error, omega_max)
        v *= max(0.25, math.cos(heading_error)) if not with_ball else max(0.0, math.cos(heading_error)) ** 2
        ux, uy = (target / dist) if dist > 1e-6 else (0.0, 0.0)
        vx, vy = v * ux, v * uy
        if with_ball:
            vy -= omega * p.ball_offset  # turn about the ball
        return RobotCommand(vx=vx, vy=vy, omega=omega, dribbler=with_ball)

    def avoid_defense_areas(self, target: np.ndarray) -> np.ndarray:
        """Localised: replace a target (robot frame) whose straight path crosses a grown defense area by a
        detour corner of that area."""
        pose = self._est.pose
        if pose is None or not self.scoring:  # only the scoring tasks forbid the defense areas
            return target
        p = self.params
        grow = p.robot.radius + (p.shield.relaxed_margin if self._shield.relaxed else p.shield.defense_margin)
        here = (pose.x, pose.y)
        # Where the robot centre ends up: behind the ball by the dribbler offset.
        n = max(float(np.hypot(*target)), 1e-6)
        goal = pose.to_parent(np.asarray(target) * max(n - p.ball_offset, 0.0) / n)
        for rect in defense_rects(p.field, grow):
            if point_rect_distance(goal, rect) == 0.0 and point_rect_distance(here, rect) > 0.0:
                continue  # no detour reaches it; the barriers decide how near the robot may go
            if point_rect_distance(here, rect) == 0.0:
                # Inside the grown area (odometry drift or a push): leave it the shortest way.
                x_lo, x_hi, y_lo, y_hi = rect
                exits = [(x_lo - 0.1, here[1]), (x_hi + 0.1, here[1]), (here[0], y_lo - 0.1), (here[0], y_hi + 0.1)]
                f = p.field
                inside = [e for e in exits if abs(e[0]) < f.half_length - 0.2 and abs(e[1]) < f.half_width - 0.2]
                exits = inside or exits
                best = min(exits, key=lambda e: math.hypot(e[0] - here[0], e[1] - here[1]))
                return pose.to_local(best)
            if segment_hits_rect(here, goal, rect):
                x_lo, x_hi, y_lo, y_hi = rect
                m = 0.15
                front_x = x_lo - m if x_hi > 0 and x_lo > 0 else x_hi + m
                corners = [(front_x, y_lo - m), (front_x, y_hi + m)]
                best = min(corners, key=lambda c: math.hypot(c[0] - here[0], c[1] - here[1]) +
                           math.hypot(goal[0] - c[0], goal[1] - c[1]))
                return pose.to_local(best)
        return target

    def orbit(self, omega: float) -> RobotCommand:
        """Turn about the ball on the dribbler (not the robot centre): vy = -omega * ball_offset."""
        return RobotCommand(vy=-omega * self.params.ball_offset, omega=omega, dribbler=True)
