"""Velocity barriers: the scripted policy's robot never drives faster towards a defense area (scoring tasks)
than its clearance allows, by the localised pose. The field lines have none: the rules let the robot and the
ball go anywhere within the walls (RULES.md), and the walls stop both.

``Shield.limit`` is the barrier itself; ``Shield.safe`` applies it to the policy's own command and relaxes
the margins of a robot the barriers keep from moving; ``Shield.shield_action`` limits another action (a
learned correction) the same way, but never below the policy's own action."""

from __future__ import annotations

import math

import numpy as np

from policies.scripted.estimator import Estimator
from policies.scripted.geometry import Pose2D, defense_rects
from policies.scripted.params import ScriptedParams
from perception.action import RobotCommand, action_to_command, command_to_action


class Shield:
    """The barriers around the robot at the ``estimator``'s pose: in the scoring tasks the defense areas (none
in GrabBall).

    Its state is whether the margins are relaxed (``relaxed``: after the robot was held still or made no
    progress for a while, the uncertainty margin is dropped and the barrier margin shrinks to
    ``relaxed_margin``); ``reset_margins`` ends that."""

    def __init__(self, params: ScriptedParams, scoring: bool, estimator: Estimator) -> None:
        self.params = params
        self.scoring = bool(scoring)
        self._est = estimator
        self.reset_margins()

    def reset_margins(self) -> None:
        self.relaxed = False
        self._blocked_for = 0.0

    def relax(self) -> None:
        """Accept the risk: the barriers keep the robot from a ball in a tight spot."""
        self.relaxed = True

    def barriers(self, here) -> list[tuple[tuple[float, float], float]]:
        """(outward normal, clearance m) of each boundary the robot centre at attack-frame ``here`` must not
        cross: in the scoring tasks both defense areas grown by the robot radius and by the pose
        uncertainty; none in GrabBall."""
        if not self.scoring:
            return []
        p, f, s = self.params, self.params.field, self.params.shield
        r = p.robot.radius
        extra = min(self._est.pose_sigma, s.max_uncertainty_margin)  # a less certain pose keeps farther off
        if self.relaxed:
            extra = 0.0  # was blocked for a while (a ball in a tight corner): accept the risk
        hx, hy = float(here[0]), float(here[1])
        barriers: list[tuple[tuple[float, float], float]] = []
        for x_lo, x_hi, y_lo, y_hi in defense_rects(f, r + extra):
            dx = hx - min(max(hx, x_lo), x_hi)
            dy = hy - min(max(hy, y_lo), y_hi)
            dist = math.hypot(dx, dy)
            if dist > 1e-9:
                barriers.append(((dx / dist, dy / dist), dist))
            else:  # inside: push out through the nearest side
                gaps = [(hx - x_lo, (-1.0, 0.0)), (x_hi - hx, (1.0, 0.0)), (hy - y_lo, (0.0, -1.0)),
                        (y_hi - hy, (0.0, 1.0))]
                depth, n = min(gaps, key=lambda g: g[0])
                barriers.append((n, -depth))
        return barriers

    def margins(self) -> tuple[float, float]:
        """(barrier margin, extra margin of a standing spot), m; smaller once the robot got stuck."""
        s = self.params.shield
        return (s.relaxed_margin, 0.0) if self.relaxed else (s.barrier_margin, s.defense_margin)

    def allows_spot(self, q) -> bool:
        """Localised: whether the robot centre may stand at attack-frame ``q``: every barrier at least
        ``barrier_margin + defense_margin`` away."""
        need = sum(self.margins())
        return all(clearance >= need for _, clearance in self.barriers(q))

    def limit(self, cmd: RobotCommand, pose: Pose2D | None = None, floor: RobotCommand | None = None,
              margin: float | None = None, min_speed: float | None = None) -> tuple[RobotCommand, bool]:
        """``cmd`` with its velocity towards each barrier (``barriers`` around ``pose``, default the
        localised pose) limited to ``barrier_gain`` x (clearance - ``margin``, default the barrier
        margin), so that the robot stops before its footprint crosses it, but never below the velocity
        towards it of ``floor`` nor (if given) below ``min_speed`` (m/s); and whether it was limited.
        Without a pose: ``cmd`` as it is."""
        pose = pose or self._est.pose
        if pose is None:
            return cmd, False
        barriers = [b for b in self.barriers((pose.x, pose.y)) if b[1] <= 1.0]
        if not barriers:
            return cmd, False
        s = self.params.shield
        c, sn = math.cos(pose.theta), math.sin(pose.theta)
        vx, vy = c * cmd.vx - sn * cmd.vy, sn * cmd.vx + c * cmd.vy  # attack frame
        fx = fy = 0.0
        if floor is not None:
            fx, fy = c * floor.vx - sn * floor.vy, sn * floor.vx + c * floor.vy
        changed = False
        margin = self.margins()[0] if margin is None else margin
        for (nx, ny), clearance in barriers:
            towards = -(vx * nx + vy * ny)
            allowed = s.barrier_gain * (clearance - margin)
            if min_speed is not None:
                allowed = max(allowed, min_speed)
            if floor is not None:
                allowed = max(allowed, -(fx * nx + fy * ny))
            if towards > allowed:
                vx += (towards - allowed) * nx
                vy += (towards - allowed) * ny
                changed = True
        if not changed:
            return cmd, False
        return RobotCommand(vx=c * vx + sn * vy, vy=-sn * vx + c * vy, omega=cmd.omega,
                            dribbler=cmd.dribbler, kick_speed=cmd.kick_speed), True

    def safe(self, cmd: RobotCommand, may_get_stuck: bool, dt: float) -> RobotCommand:
        """``limit``, and a robot that a barrier keeps from moving for ``stuck_time`` while
        ``may_get_stuck`` (approach, capture or explore) relaxes its margins."""
        limited, changed = self.limit(cmd)
        wanted = math.hypot(cmd.vx, cmd.vy)
        got = math.hypot(limited.vx, limited.vy)
        if changed and wanted > 0.2 and got < 0.1 and may_get_stuck:
            self._blocked_for += dt
            if self._blocked_for > self.params.shield.stuck_time:
                self.relaxed = True
        elif got > 0.2:
            self._blocked_for = 0.0
        return limited

    def limit_secure_push(self, cmd: RobotCommand) -> RobotCommand:
        """The push after the break-beam fired: the ball at the dribbler lies in the field and outside the
        defense areas, the robot centre behind it, so the push only needs to stay slow enough that the robot
        stops short of an area (``relaxed_margin``, at least ``secure_min_speed``; by the pose, else the pose
        estimate)."""
        s = self.params.shield
        cmd, _ = self.limit(cmd, self._est.pose or self._est.pose_estimate, margin=s.relaxed_margin,
                            min_speed=s.secure_min_speed)
        return cmd

    def shield_action(self, action: np.ndarray, own_action: np.ndarray) -> np.ndarray:
        """``action`` limited so that it drives the robot no faster towards a defense area (scoring tasks)
        than ``limit`` allows or than ``own_action`` does, whichever is more. By the localised pose, else by
        the pose estimate however uncertain (its std widens the margins). Changes no state.
        Actions in the layout of ``perception.action``; returns a new array."""
        out = np.array(action, dtype=np.float32, copy=True)
        limits = self.params.limits
        cmd, changed = self.limit(action_to_command(out, limits), self._est.pose or self._est.pose_estimate,
                                  action_to_command(own_action, limits))
        if changed:
            out[:3] = command_to_action(cmd, limits)[:3]
        return out
