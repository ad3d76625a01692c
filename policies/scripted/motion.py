"""Motion primitives of the scripted behaviours: drive to a point (round the defense areas when localised),
turn about the ball on the dribbler."""

from __future__ import annotations

import math

from policies.scripted.estimator import Estimator
from policies.scripted.geometry import clip, defense_rects, detour, point_rect_distance, segment_hits_rect, wrap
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

    def drive(self, target, speed: float, face: float, with_ball: bool, decel: float | None = None,
              final_speed: float = 0.0) -> RobotCommand:
        """Move towards ``target`` (robot frame) at up to ``speed``, turning to the bearing ``face``;
        localised, around the defense areas. With the ball, the ball (not the centre) follows the path."""
        p, m = self.params, self.params.motion
        tx, ty = self.avoid_defense_areas(target)
        dist = math.hypot(tx, ty)
        decel = decel if decel is not None else (m.hold_accel if with_ball else m.approach_decel)
        v = min(speed, math.sqrt(2 * decel * dist) + final_speed)
        heading_error = wrap(face)
        omega_max = m.hold_omega if with_ball else m.max_omega
        omega = clip((m.carry_heading_gain if with_ball else m.heading_gain) * heading_error, omega_max)
        v *= max(0.25, math.cos(heading_error)) if not with_ball else max(0.0, math.cos(heading_error)) ** 2
        vx, vy = (v * tx / dist, v * ty / dist) if dist > 1e-6 else (0.0, 0.0)
        if with_ball:
            vy -= omega * p.ball_offset  # turn about the ball
        return RobotCommand(vx=vx, vy=vy, omega=omega, dribbler=with_ball)

    def avoid_defense_areas(self, target) -> tuple[float, float]:
        """Localised: replace a target (robot frame) whose straight path crosses a grown defense area by the
        first corner of the shortest way round that area (``geometry.detour``)."""
        tx, ty = float(target[0]), float(target[1])
        pose = self._est.pose
        if pose is None or not self.scoring:  # only the scoring tasks forbid the defense areas
            return tx, ty
        p = self.params
        f = p.field
        grow = p.robot.radius + (p.shield.relaxed_margin if self._shield.relaxed else p.shield.defense_margin)
        here = (pose.x, pose.y)
        # Where the robot centre ends up: behind the ball by the dribbler offset.
        n = max(math.hypot(tx, ty), 1e-6)
        k = max(n - p.ball_offset, 0.0) / n
        goal = pose.point_to_parent(tx * k, ty * k)
        for rect in defense_rects(f, grow):
            here_in = point_rect_distance(here, rect) == 0.0
            if not here_in and point_rect_distance(goal, rect) == 0.0:
                continue  # no detour reaches it; the barriers decide how near the robot may go
            x_lo, x_hi, y_lo, y_hi = rect
            if here_in:
                # Inside the grown area (odometry drift or a push): leave it the shortest way.
                exits = [(x_lo - 0.1, here[1]), (x_hi + 0.1, here[1]), (here[0], y_lo - 0.1), (here[0], y_hi + 0.1)]
                inside = [e for e in exits if abs(e[0]) < f.half_length - 0.2 and abs(e[1]) < f.half_width - 0.2]
                exits = inside or exits
                best = min(exits, key=lambda e: math.hypot(e[0] - here[0], e[1] - here[1]))
                return pose.point_to_local(*best)
            if not segment_hits_rect(here, goal, rect):
                continue
            m, wall = 0.15, p.robot.radius + 0.05
            corners = []
            for cx, cy in ((x_lo - m, y_lo - m), (x_lo - m, y_hi + m), (x_hi + m, y_lo - m), (x_hi + m, y_hi + m)):
                cx = min(max(cx, f.x_min - f.boundary_width + wall), f.x_max + f.boundary_width - wall)
                cy = min(max(cy, -f.half_width - f.boundary_width + wall), f.half_width + f.boundary_width - wall)
                if point_rect_distance((cx, cy), rect) > 0.0:
                    corners.append((cx, cy))
            via = detour(here, goal, rect, corners)
            if via is not None:
                return pose.point_to_local(*via)
        return tx, ty

    def orbit(self, omega: float) -> RobotCommand:
        """Turn about the ball on the dribbler (not the robot centre): vy = -omega * ball_offset."""
        return RobotCommand(vy=-omega * self.params.ball_offset, omega=omega, dribbler=True)
