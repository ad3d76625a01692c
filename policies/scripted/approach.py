"""Getting to the ball: watch the goal first (``localise``, scoring tasks), approach, capture.

The approach drives to the ball facing it, slowing down as it gets near. A ball far from the target goal
(near the own defense area) is taken from the goal side, or from the field's side beside that area;
otherwise, localised, from a direction that keeps the robot out of the defense areas and clear of the walls
(a ball against a wall from the field side, a ball in a corner along the diagonal). A ball the robot makes no
progress to (its side against a wall the ball touches) is approached again from 45 deg nearer the wall.
The capture creeps onto the ball with the dribbler on and the flat front centred on it."""

from __future__ import annotations

import math
from typing import Callable

import numpy as np

from perception.action import RobotCommand
from perception.observation import SlotView
from policies.scripted.estimator import Estimator
from policies.scripted.geometry import clip, wall_clearance
from policies.scripted.motion import Motion
from policies.scripted.params import ScriptedParams
from policies.scripted.shield import Shield
from policies.scripted.states import State


class Approach:
    """The ``localise``, ``approach`` and ``capture`` states. ``go(state, reason)`` is the state machine's
    transition.

    Its state: the nearest the ball has come in this approach (and when), and the approach plan (a standoff
    point behind the ball, attack frame), kept until it is reached or the ball moves."""

    def __init__(self, params: ScriptedParams, scoring: bool, estimator: Estimator, shield: Shield,
                 motion: Motion, go: Callable[[State, str], None]) -> None:
        self.params = params
        self.scoring = bool(scoring)
        self._est = estimator
        self._shield = shield
        self._motion = motion
        self._go = go
        self.reset()

    def reset(self) -> None:
        self.forget_progress()
        self.forget_plan()

    def forget_progress(self) -> None:
        self._closest: tuple[float, float] | None = None  # (nearest gap to the ball, when) of this approach
        self._goal_side_blocked = False  # the goal-side approach made no progress (a wall in the way)

    def forget_plan(self) -> None:
        self._approach_plan: dict | None = None
        self._side_plan: np.ndarray | None = None  # start-frame point of a sidestep round a blocked ball

    def localise(self, slots: dict[str, SlotView]) -> RobotCommand:
        """Face the target goal (by the pose estimate, else as last seen) and watch it while the localiser
        settles; farther than ``localise_distance``, drive towards it."""
        m, lp = self.params.motion, self.params.localise
        goal = self._est.raw_goal(slots)
        bearing = math.atan2(goal[1], goal[0])
        omega = clip(m.heading_gain * bearing, lp.look_omega)
        dist = float(np.hypot(*goal))
        if dist <= lp.localise_distance:
            return RobotCommand(omega=omega)
        v = min(lp.localise_speed, math.sqrt(2 * m.approach_decel * (dist - lp.localise_distance)))
        v *= max(0.0, math.cos(bearing)) ** 2
        return RobotCommand(vx=v * goal[0] / dist, vy=v * goal[1] / dist, omega=omega)

    def _approach_direction(self, slots: dict[str, SlotView]) -> tuple[np.ndarray, float] | None:
        """Localised: (unit approach direction in the robot frame, standoff distance) for which the capture
        spot and the standoff point behind the ball are allowed (by the barriers) and reachable (clear of
        the walls), nearest to the direct approach (longest standoff first); None for the direct approach.
        When no direction has a reachable capture spot (a ball in a corner), the one whose spot keeps the
        robot farthest from the walls; when none is allowed, the direct approach."""
        pose = self._est.pose
        if pose is None:
            return None
        p = self.params
        a_p = p.approach
        f, r = p.field, p.robot.radius
        ball = slots["ball"]
        b = pose.to_parent((ball.x, ball.y))
        direct = math.atan2(ball.y, ball.x) + pose.theta
        best: tuple[float, int, np.ndarray] | None = None  # (wall clearance, k, direction) of the best allowed spot

        def reachable(q) -> bool:
            return wall_clearance(f, q, r) >= a_p.wall_tolerance

        for k in range(0, 13):
            for sign in ((1,) if k == 0 else (1, -1)):
                a = direct + sign * k * math.radians(15.0)
                u = np.array([math.cos(a), math.sin(a)])
                spot = b - u * p.ball_offset
                if not self._shield.allows_spot(spot):
                    continue
                clearance = wall_clearance(f, spot, r)
                if best is None or clearance > best[0] + 1e-3:
                    best = (clearance, k, u)
                if clearance < a_p.wall_tolerance:
                    continue
                for standoff in (a_p.standoff, 0.6 * a_p.standoff, 0.3 * a_p.standoff):
                    q = b - u * (p.ball_offset + standoff)
                    if self._shield.allows_spot(q) and reachable(q):
                        return None if k == 0 else (pose.vector_to_local(u), standoff)
        if best is None or best[1] == 0:
            return None
        return pose.vector_to_local(best[2]), 0.3 * a_p.standoff

    def _standoff_target(self, slots: dict[str, SlotView]) -> np.ndarray | None:
        """The standoff point (robot frame) to reach before the final approach, or None to approach the ball
        directly. A plan (attack frame) is kept until it is reached or the ball moves, so that the choice
        does not flip from step to step."""
        pose = self._est.pose
        if pose is None:
            self._approach_plan = None
            return None
        ball = slots["ball"]
        b = pose.to_parent((ball.x, ball.y))
        plan = self._approach_plan
        if plan is not None and float(np.hypot(*(plan["ball"] - b))) > 0.15:
            plan = None
        if plan is None:
            choice = self._approach_direction(slots)
            if choice is None:
                plan = {"ball": b, "point": None}
            else:
                u_local, distance = choice
                u = np.array([math.cos(pose.theta) * u_local[0] - math.sin(pose.theta) * u_local[1],
                              math.sin(pose.theta) * u_local[0] + math.cos(pose.theta) * u_local[1]])
                plan = {"ball": b, "point": b - u * (self.params.ball_offset + distance)}
            self._approach_plan = plan
        if plan["point"] is None:
            return None
        target = pose.to_local(plan["point"])
        if float(np.hypot(*target)) < 0.08:
            plan["point"] = None  # reached: the final approach is direct
            return None
        return target

    def _goal_side_target(self, slots: dict[str, SlotView]) -> tuple[bool, np.ndarray | None]:
        """(whether the ball is far from the target goal, the point (robot frame) to reach before the final
        approach or None to approach directly). Scoring tasks, a ball at least ``far_ball_distance`` from
        the goal (by the pose estimate): the robot takes the ball from the goal side, so that its footprint
        is never between the ball and the own defense area (whatever the pose's error there), and then turns
        in place towards the goal. When the pose estimate (however uncertain)
        puts the ball beside the own defense area (wider than its half-width less 0.1 m), the approach comes
        from the field's side, 60 deg from the goal direction, instead. The final approach is direct once the
        robot is in a 20 deg cone round that direction; from elsewhere it goes round the ball. Not when the
        localised pose puts the robot's capture spot on that side into a wall (a ball against a wall), nor
        after this approach made no progress for ``no_progress_time`` (``approach`` skips it then)."""
        p = self.params
        goal = self._est.goal_by_pose()
        ball = slots["ball"]
        if not self.scoring or goal is None or not ball.known:
            return False, None
        b = np.array([ball.x, ball.y])
        to_goal = np.asarray(goal) - b
        dist = float(np.hypot(*to_goal))
        if dist < p.approach.far_ball_distance:
            return False, None
        u = to_goal / dist
        est = self._est.pose_estimate
        if est is not None:
            ba = est.to_parent(b)
            if abs(ba[1]) > p.field.defense_width / 2 - 0.1:
                out = np.array([0.5, 0.866 * math.copysign(1.0, ba[1])])  # attack frame
                u = est.vector_to_local(out)
        pose = self._est.pose
        if pose is not None and wall_clearance(p.field, pose.to_parent(b + u * p.ball_offset),
                                               p.robot.radius) < p.approach.wall_tolerance:
            return False, None  # a ball against a wall cannot be taken from the goal side: see _standoff_target
        rel = -b  # the robot relative to the ball
        along = float(rel @ u)
        n = np.array([-u[1], u[0]])
        across = float(rel @ n)
        if along > p.ball_offset + 0.05 and abs(across) < math.tan(math.radians(20.0)) * along:
            return True, None
        if along < p.ball_offset + 0.1 and abs(across) < p.ball_offset + 0.2:
            side = 1.0 if across >= 0 else -1.0
            return True, b + n * side * (p.ball_offset + p.approach.standoff)  # round the ball first
        return True, b + u * (p.ball_offset + p.approach.standoff)

    def _sidestep(self, ball: SlotView) -> np.ndarray:
        """A ball the robot makes no progress to, lying off its centre line: the robot's side is against
        a wall that the ball touches (the robot centre cannot come as near the wall as the ball). The point
        (start frame) from which the final approach comes at ``sidestep_angle`` to the direct one, turned
        towards the ball's side, i.e. more nearly facing the wall (in a corner: about the diagonal).
        Needs no pose."""
        p = self.params
        a = ball.bearing + math.copysign(p.approach.sidestep_angle, ball.y)
        u = np.array([math.cos(a), math.sin(a)])
        q = np.array([ball.x, ball.y]) - u * (p.ball_offset + p.approach.standoff)
        return self._est.odom.to_parent(q)

    def approach(self, slots: dict[str, SlotView], state: State) -> RobotCommand:
        """One step of ``state`` (approach or capture)."""
        p, a_p, m = self.params, self.params.approach, self.params.motion
        ball = slots["ball"]
        bearing = ball.bearing
        gap = ball.distance - p.ball_offset  # how far the ball centre is beyond its held position
        t = self._est.time
        if self._closest is None or gap < self._closest[0] - 0.05:
            self._closest = (gap, t)
        elif t - self._closest[1] > a_p.no_progress_time:
            self._shield.relax()  # the barriers keep the robot from a ball in a tight spot: accept the risk
            self._goal_side_blocked = True
            if self._side_plan is None and gap < a_p.sidestep_distance and abs(ball.y) > 0.02:
                self._side_plan = self._sidestep(ball)
                self._closest = (gap, t)
        if state is State.APPROACH and self._side_plan is not None:
            target = self._est.odom.to_local(self._side_plan)
            if float(np.hypot(*target)) > 0.08 and gap > 0.1:
                return self._motion.drive(target, a_p.capture_speed, face=bearing, with_ball=False)
            self._side_plan = None  # there: the final approach is direct
        if state is State.APPROACH:
            far, goal_side = self._goal_side_target(slots)
            if self._goal_side_blocked:  # going round the ball to its goal side led into a wall: not again
                far, goal_side = False, None
            standoff = goal_side if far else self._standoff_target(slots)
            if standoff is not None and gap > 0.1:
                # Go round to the standoff point first, facing the ball.
                return self._motion.drive(standoff, a_p.approach_speed, face=bearing, with_ball=False)
            if gap < a_p.capture_distance and abs(bearing) < a_p.capture_bearing:
                self._go(State.CAPTURE, "close and facing the ball")
                state = State.CAPTURE
        elif gap > 2.5 * a_p.capture_distance or abs(bearing) > 3.0 * a_p.capture_bearing:
            self._go(State.APPROACH, "ball moved away from the dribbler")
            state = State.APPROACH

        omega = clip(m.heading_gain * bearing, m.max_omega)
        if state is State.CAPTURE:
            vy = clip(a_p.lateral_gain * ball.y, 0.4)
            vx = a_p.capture_speed * max(0.0, math.cos(bearing))
            return RobotCommand(vx=vx, vy=vy, omega=omega, dribbler=True)
        # Planned to arrive at the capture distance at the capture speed.
        dist = max(gap - a_p.capture_distance, 0.0)
        speed = min(a_p.approach_speed, math.sqrt(2 * m.approach_decel * dist) + a_p.capture_speed)
        speed *= max(0.0, math.cos(bearing)) ** 2 if ball.distance < 1.0 else max(0.3, math.cos(bearing))
        target = self._motion.avoid_defense_areas(np.array([ball.x, ball.y]))
        n = max(float(np.hypot(*target)), 1e-6)
        return RobotCommand(vx=speed * target[0] / n, vy=speed * target[1] / n, omega=omega,
                            dribbler=gap < 3 * a_p.capture_distance)
