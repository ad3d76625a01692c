"""The scripted policy of MoveToPoint (2022 stage 3 / 2020 stage 4): drive to the target the observation gives
(attack frame) by the pose belief of the observation (``policies.scripted.estimator``), facing the target
goal, watch at the target, stop.

States (``MoveState``)
----------------------
look     the pose not known: turn in place (towards the goal once it is seen or estimated, from
         ``look_min_distance`` to ``localise_distance`` away) until the localiser calls the pose known and
         its std is at most ``look_sigma`` (at most ``look_budget`` s; then go with the pose there is);
explore  neither a known pose nor the goal after a full turn: drive a leg of a star around the start point
         (``SearchParams.star_legs``), turn again at its end;
drive    to the target, facing the goal (the holonomic base drives in any direction, so the goal stays in
         view and keeps correcting the pose), slowing to stop at it;
settle   at the target by the pose (within ``arrive_distance``): stand still facing the goal and watch;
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

from policies.scripted.estimator import Estimator
from policies.scripted.geometry import Pose2D, clip
from policies.scripted.params import ScriptedParams
from policies.scripted.reading import read
from perception.action import RobotCommand, command_to_action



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
        slots, proprio, belief = read(observation)  # raises ValueError for a wrong shape or non-finite values
        est = self._est
        est.update(slots, proprio, belief, take_remembered_ball=False)
        self._turned += abs(est.motion.omega) * est.dt
        self._target = None if proprio.target is None else np.array(proprio.target, dtype=float)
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
                est.pose is not None and (est.pose_sigma <= p.look_sigma or watched >= p.look_budget)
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
                return RobotCommand(omega=self._face_goal(pose))
            return self._drive(local, dist, pose)
        # settle: each step's pose puts the target somewhere in the odometry frame (the robot stands still,
        # so the odometry does not drift); their mean is the estimate the correction drives to.
        tx, ty = est.odom.point_to_parent(*pose.point_to_local(float(self._target[0]), float(self._target[1])))
        sx, sy, n = self._settle_sum
        self._settle_sum = (sx + tx, sy + ty, n + 1)
        if watched < p.settle_time or est.pose_sigma > p.settle_sigma and watched < p.settle_budget:
            return RobotCommand(omega=self._face_goal(pose))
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

    def _face_goal(self, pose: Pose2D) -> float:
        """Turn rate towards the target goal's centre (attack frame), small near alignment."""
        f = self.params.field
        goal = pose.to_local((f.half_length, 0.0))
        err = math.atan2(goal[1], goal[0])
        m = self.params.motion
        om = clip(m.heading_gain * err, m.max_omega)
        return 0.0 if abs(err) < self.params.move.face_tolerance else om

    def _drive(self, local: np.ndarray, dist: float, pose: Pose2D) -> RobotCommand:
        p = self.params.move
        v = min(p.drive_speed, math.sqrt(2.0 * p.decel * dist), p.final_gain * dist + p.min_speed)
        ux, uy = local / dist
        return RobotCommand(vx=v * ux, vy=v * uy, omega=self._face_goal(pose))

    def _look(self, slots) -> RobotCommand:
        """Turn until the goal is seen or estimated, then face it from ``look_min_distance`` to
        ``localise_distance`` away; without a pose after ``2 look_budget`` s (or no goal in a full turn),
        explore."""
        est, p = self._est, self.params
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
