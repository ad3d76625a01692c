"""The scripted policy of MoveToPoint (2022 stage 3 / 2020 stage 4): drive to the target the observation gives
(attack frame) by the pose belief of the observation (``policies.scripted.estimator``), facing the field
lines the target sees best, watch at the target, stop.

States (``MoveState``)
----------------------
look     turn in place (towards the goal once it is seen or estimated, from ``look_min_distance`` to
         ``localise_distance`` away, while the pose is not known) until the pose has been known for
         ``look_known_time`` s with a std of at most ``look_sigma`` (at most ``look_budget`` s; then go with
         the pose there is);
explore  neither a known pose nor the goal after a full turn: drive a leg of a star around the start point
         (``SearchParams.star_legs``), turn again at its end;
drive    to the target, facing the heading from which the target sees the most field lines
         (``view_heading``; the holonomic base drives in any direction), slowing to stop at it; held still
         for ``blocked_time`` while driving on (a wall: the pose is wrong), look again;
settle   at the target by the pose (within ``arrive_distance``): stand still facing that way and watch;
         after ``settle_time`` s (and until the std is at most ``settle_sigma``, at most ``settle_budget`` s),
         if the target by the pose averaged over the watch is farther than ``correct_distance``, drive
         there by the odometry (at most ``max_corrections`` times), then settle again; else done;
done     zero command to the end of the trial (the rules end it 10 s after the robot stopped).
"""

from __future__ import annotations

import math
from enum import Enum
from typing import Any

import numpy as np

from perception.action import RobotCommand, command_to_action
from perception.field import FieldGeometry
from perception.observation import decode
from policies.scripted.estimator import Estimator
from policies.scripted.geometry import Pose2D, clip, wrap
from policies.scripted.params import ScriptedParams


def _line_samples(field: FieldGeometry, spacing: float = 0.2) -> list[tuple[float, float, int]]:
    """Points every ``spacing`` (m) of the field lines (attack frame) with their direction: 0 along x, 1
    along y, 2 on the centre circle (both)."""
    pts = []
    for a, b in field.field_lines():
        n = max(1, int(math.hypot(*(b - a)) / spacing))
        kind = 0 if abs(b[1] - a[1]) < abs(b[0] - a[0]) else 1
        pts += [(float(a[0] + (b[0] - a[0]) * k / n), float(a[1] + (b[1] - a[1]) * k / n), kind) for k in range(n + 1)]
    r = field.centre_circle_radius
    a0, a1 = field.centre_arc()
    n = max(1, int(r * (a1 - a0) / spacing))
    pts += [(r * math.cos(a0 + (a1 - a0) * k / n), r * math.sin(a0 + (a1 - a0) * k / n), 2) for k in range(n)]
    return pts


def view_heading(field: FieldGeometry, x: float, y: float, hfov: float, near: float = 0.5,
                 far: float = 3.0) -> float:
    """The heading (attack frame, rad; 24 candidates) from which a robot at (x, y) sees the most field-line
    points between ``near`` and ``far`` (m) inside 0.8 of the camera's field of view ``hfov``, counting
    lines of both directions: the localiser needs lines across each other to fix the position."""
    pts = _line_samples(field)
    best, best_score = 0.0, -1.0
    half = 0.4 * hfov
    for k in range(24):
        h = k * math.pi / 12
        counts = [0, 0, 0]
        for px, py, kind in pts:
            dx, dy = px - x, py - y
            d = math.hypot(dx, dy)
            if near <= d <= far and abs(wrap(math.atan2(dy, dx) - h)) <= half:
                counts[kind] += 1
        score = 2.0 * min(counts[0], counts[1]) + 2.0 * counts[2] + 0.3 * (counts[0] + counts[1])
        if score > best_score:
            best, best_score = wrap(h), score
    return best


class MoveState(str, Enum):
    LOOK = "look"
    EXPLORE = "explore"
    DRIVE = "drive"
    SETTLE = "settle"
    DONE = "done"


class MoveToPointPolicy:
    """``action = policy(observation)`` for MoveToPoint; ``reset()`` between trials, ``info`` for debugging.

    The observation must carry a target (``target_given``); without one the robot stays still."""

    def __init__(self, params: ScriptedParams) -> None:
        if not isinstance(params, ScriptedParams):
            raise ValueError(f"params must be a ScriptedParams, got {type(params).__name__}")
        self.params = params
        self.task = "move_to_point"
        self._est = Estimator(params.estimator, params.field, params.robot)
        self.reset()

    def reset(self) -> None:
        self._est.reset()
        self._state = MoveState.LOOK
        self._since = 0.0
        self._turned = 0.0
        self._corrections = 0
        self._star = list(self.params.search.star_legs)
        self._leg: np.ndarray | None = None  # start-frame waypoint of the current explore leg
        self._legs_done = 0
        self._blocked = 0.0
        self._target: np.ndarray | None = None
        self._settle_sum = (0.0, 0.0, 0)  # the target in the odometry frame summed over the settle steps
        self._odom_target: tuple[float, float] | None = None  # a correction's target, odometry frame
        self._view: float | None = None  # the heading to face at the target (attack frame)
        self._commanded = 0.0  # the speed asked for in the last drive step (m/s)

    @property
    def state(self) -> MoveState:
        return self._state

    @property
    def info(self) -> dict[str, Any]:
        est = self._est
        pose = est.pose_estimate
        return {
            "state": self._state.value,
            "state_since": self._since,
            "time": est.time,
            "pose": None if est.pose is None else (est.pose.x, est.pose.y, est.pose.theta),
            "pose_sigma": None if pose is None else float(est.pose_sigma),
            "target": None if self._target is None else tuple(self._target),
            "distance_estimate": None if pose is None or self._target is None
            else float(np.hypot(*(self._target - (pose.x, pose.y)))),
            "corrections": self._corrections,
        }

    def __call__(self, observation: np.ndarray) -> np.ndarray:
        return self.act(observation)

    def act(self, observation: np.ndarray) -> np.ndarray:
        slots, proprio, belief = decode(observation)  # raises ValueError for a wrong shape or non-finite values
        est = self._est
        est.update(slots, proprio, belief, take_remembered_ball=False)
        self._turned += abs(est.motion.omega) * est.dt
        target = None if proprio.target is None else np.array(proprio.target, dtype=float)
        if target is None or self._target is None or float(np.hypot(*(target - self._target))) > 1e-6:
            self._view = None  # a new target: a new view
        self._target = target
        cmd = self._step(slots)
        return command_to_action(cmd, self.params.limits)

    # ------------------------------------------------------------------ the machine
    def _go(self, state: MoveState) -> None:
        if state is not self._state:
            self._state = state
            self._since = self._est.time
            self._turned = 0.0
            if state is MoveState.SETTLE:
                self._settle_sum = (0.0, 0.0, 0)
                self._odom_target = None

    def _step(self, slots) -> RobotCommand:
        p, est = self.params.move, self._est
        if self._target is None or self._state is MoveState.DONE:
            return RobotCommand()
        s = self._state
        watched = est.time - self._since
        if s is MoveState.LOOK and (
                est.pose is not None and est.known_time >= p.look_known_time
                and (est.pose_sigma <= p.look_sigma or watched >= p.look_budget)
                or est.pose_estimate is not None and watched >= 2 * p.look_budget):
            self._go(MoveState.DRIVE)  # with the pose there is, however rough, rather than stand still
        elif s is MoveState.EXPLORE and est.pose is not None:
            self._go(MoveState.DRIVE)
        s = self._state
        if s is MoveState.LOOK:
            return self._look(slots)
        if s is MoveState.EXPLORE:
            return self._explore(slots)
        # Driving or settling: by the pose, or once it has grown too rough (the goal out of the camera's
        # range behind the robot) by the map's estimate carried by the odometry.
        pose = est.pose if est.pose is not None else est.pose_estimate
        if pose is None:  # the belief is gone: look again
            self._go(MoveState.LOOK)
            return self._look(slots)
        if s is MoveState.DRIVE:
            if self._odom_target is not None:  # a correction: to the settled estimate, by the odometry
                local = np.array(est.odom.point_to_local(*self._odom_target))
            else:
                local = pose.to_local(self._target)
            dist = float(np.hypot(*local))
            if dist <= p.arrive_distance:
                self._go(MoveState.SETTLE)
                return RobotCommand(omega=self._face_view(pose))
            m = est.motion
            self._blocked = self._blocked + est.dt if self._commanded > 0.3 and math.hypot(m.vx, m.vy) < 0.05 else 0.0
            if self._blocked > p.blocked_time:  # against a wall, so the pose is wrong: look again
                self._blocked = 0.0
                self._odom_target = None
                self._go(MoveState.LOOK)
                return RobotCommand(omega=p.look_omega)
            cmd = self._drive(local, dist, pose)
            self._commanded = math.hypot(cmd.vx, cmd.vy)
            return cmd
        # settle: each step's pose puts the target somewhere in the odometry frame (the robot stands still,
        # so the odometry does not drift); their mean is the estimate the correction drives to.
        tx, ty = est.odom.point_to_parent(*pose.point_to_local(float(self._target[0]), float(self._target[1])))
        sx, sy, n = self._settle_sum
        self._settle_sum = (sx + tx, sy + ty, n + 1)
        if watched < p.settle_time or est.pose_sigma > p.settle_sigma and watched < p.settle_budget:
            return RobotCommand(omega=self._face_view(pose))
        sx, sy, n = self._settle_sum
        mean = (sx / n, sy / n)
        local = np.array(est.odom.point_to_local(*mean))
        dist = float(np.hypot(*local))
        if dist > p.correct_distance and self._corrections < p.max_corrections:
            self._corrections += 1
            self._odom_target = mean
            self._go(MoveState.DRIVE)
            return self._drive(local, dist, pose)
        self._go(MoveState.DONE)
        return RobotCommand()

    def _face_view(self, pose: Pose2D) -> float:
        """Turn rate towards the heading that sees the most of the field lines from the target (attack
        frame; ``view_heading``), small near alignment."""
        if self._view is None:
            self._view = view_heading(self.params.field, float(self._target[0]), float(self._target[1]),
                                      self.params.estimator.camera_hfov)
        err = wrap(self._view - pose.theta)
        m = self.params.motion
        om = clip(m.heading_gain * err, m.max_omega)
        return 0.0 if abs(err) < self.params.move.face_tolerance else om

    def _drive(self, local: np.ndarray, dist: float, pose: Pose2D) -> RobotCommand:
        p = self.params.move
        v = min(p.drive_speed, math.sqrt(2.0 * p.decel * dist), p.final_gain * dist + p.min_speed)
        ux, uy = local / dist
        return RobotCommand(vx=v * ux, vy=v * uy, omega=self._face_view(pose))

    def _look(self, slots) -> RobotCommand:
        """Known: turn on the spot (``look_known_time``). Otherwise turn until the goal is seen or estimated,
        then face it from ``look_min_distance`` to
        ``localise_distance`` away; without a pose after ``2 look_budget`` s (or no goal in a full turn),
        explore."""
        est, p = self._est, self.params
        if est.pose is not None:  # known: turn on the spot while the localiser confirms it
            return RobotCommand(omega=p.move.look_omega)
        if self._turned > p.search.search_turn and est.raw_goal(slots) is None \
                or est.time - self._since > 2 * p.move.look_budget:
            self._go(MoveState.EXPLORE)
            self._leg = None
            return self._explore(slots)
        goal = est.raw_goal(slots)
        if goal is None:
            return RobotCommand(omega=p.move.look_omega)
        err = math.atan2(goal[1], goal[0])
        omega = clip(p.motion.heading_gain * err, p.localise.look_omega)
        dist = float(np.hypot(*goal))
        if dist < p.move.look_min_distance:  # too near to see both posts: back off, facing it
            v = min(p.localise.localise_speed, 2.0 * (p.move.look_min_distance - dist) + 0.1)
            return RobotCommand(vx=-v * goal[0] / dist, vy=-v * goal[1] / dist, omega=omega)
        if dist <= p.localise.localise_distance:
            return RobotCommand(omega=omega)
        # From afar, drive closer (beyond the camera's range the goal fades from the map).
        v = min(p.localise.localise_speed, math.sqrt(2 * p.move.decel * (dist - p.localise.localise_distance)))
        v *= max(0.0, math.cos(err)) ** 2
        return RobotCommand(vx=v * goal[0] / dist, vy=v * goal[1] / dist, omega=omega)

    def _explore(self, slots) -> RobotCommand:
        """Drive out along the next leg of a star around the start point, then look again."""
        est, p = self._est, self.params
        if est.goal_in_view(slots):
            self._go(MoveState.LOOK)
            return self._look(slots)
        if self._leg is None:
            if not self._star:
                self._star = list(p.search.star_legs)
            length = self._star.pop(0)
            k = self._legs_done
            a = 2 * math.pi * k / p.search.star_directions
            self._legs_done += 1
            self._leg = np.array([length * math.cos(a), length * math.sin(a)])
        local = est.odom.to_local(self._leg)
        dist = float(np.hypot(*local))
        m = est.motion
        self._blocked = self._blocked + est.dt if math.hypot(m.vx, m.vy) < 0.05 and est.time - self._since > 1.0 else 0.0
        if dist < 0.15 or self._blocked > 0.5:  # there, or against a wall
            self._blocked = 0.0
            self._leg = None
            self._go(MoveState.LOOK)
            return RobotCommand()
        v = min(p.search.explore_speed, math.sqrt(2.0 * p.move.decel * dist))
        err = math.atan2(local[1], local[0])
        return RobotCommand(vx=v * local[0] / dist * max(0.25, math.cos(err)), vy=v * local[1] / dist * max(0.25, math.cos(err)),
                            omega=clip(p.motion.heading_gain * err, p.motion.max_omega))
