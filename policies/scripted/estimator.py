"""What the scripted policy believes beyond the current observation: its clock, its dead-reckoned pose in the
start frame, its own ball and its pose in the attack frame from the target goal's map.

``Estimator.update(slots, proprio, take_remembered_ball)`` once per observation, before the policy decides;
it replaces ``slots["ball"]`` by the estimator's ball. Numpy only (it runs on the robot).

* The *start frame* (the odometry frame) is the robot's pose at reset, integrated from the odometry
  velocities (dead reckoning, midpoint heading; the velocities are end-of-step readings, so the motion over
  a step is the trapezoid mean of two readings).
* The ball is the estimator's own (robot frame, carried by odometry): a new detection counts after
  ``ball_confirm_frames`` agreeing frames, since the sensor reports occasional false positives.
* The pose in the attack frame comes from the target-goal points mapped in the odometry frame
  (``policies.scripted.goal_map``; used once its std is below ``max_pose_sigma``). A camera cannot always
  tell which post of an obliquely seen goal is the nearer one, so a second map takes the mirrored reading,
  and the field decides between the two (see ``update``).
"""

from __future__ import annotations

import math

import numpy as np

from perception.field import FieldGeometry, RobotSpec
from perception.observation import Proprioception, SlotView
from policies.scripted.geometry import Pose2D, wrap
from policies.scripted.goal_map import GOAL_POINTS, GoalMap, PoseFit
from policies.scripted.params import EstimatorParams

NO_BALL = SlotView(False, False, 0.0, 0.0, 60.0, 5.0)
"""The ball slot when the estimator has no ball."""


def mirrored_reading(readings: dict[str, tuple[float, float, float]]) -> dict[str, tuple[float, float, float]]:
    """The other reading of a goal seen obliquely: both posts keep their bearings and swap their ranges, the
    centre is their midpoint (robot frame; values (x, y, sigma)). Empty unless both posts are present."""
    if "goal_post_left" not in readings or "goal_post_right" not in readings:
        return {}
    (lx, ly, ls), (rx, ry, rs) = readings["goal_post_left"], readings["goal_post_right"]
    dl, dr = math.hypot(lx, ly), math.hypot(rx, ry)
    if dl < 1e-6 or dr < 1e-6:
        return {}
    left = (lx * dr / dl, ly * dr / dl, rs)
    right = (rx * dl / dr, ry * dl / dr, ls)
    centre = ((left[0] + right[0]) / 2, (left[1] + right[1]) / 2, max(ls, rs) / 2)
    return {"goal_post_left": left, "goal_post_right": right, "goal_centre": centre}


class Estimator:
    """The policy's clock, odometry, ball memory and goal map (see the module docstring).

    ``field`` and ``robot`` are the field played on and the robot; ``defender_in_target_area``: the task
    puts a defender in the target defense area (a pose that places a seen robot elsewhere is wrong)."""

    def __init__(self, params: EstimatorParams, field: FieldGeometry, robot: RobotSpec,
                 defender_in_target_area: bool = False) -> None:
        self.params = params
        self.field = field
        self.robot = robot
        self.defender_in_target_area = bool(defender_in_target_area)
        g = field.goal_width / 2
        self._goal_refs = {"goal_centre": (field.half_length, 0.0), "goal_post_left": (field.half_length, g),
                           "goal_post_right": (field.half_length, -g)}  # attack frame
        self.reset()

    def reset(self) -> None:
        p = self.params
        self.time = 0.0  # s since reset, by the observations' time_left
        self.dt = 0.0  # the last step's duration (s)
        self.motion = Proprioception()  # the last step's mean odometry velocity (robot frame)
        self.switched = False  # whether the last update changed the goal reading believed
        self._prev_time_left: float | None = None
        self._prev_velocity: tuple[float, float, float] | None = None
        self._odom = Pose2D(0.0, 0.0, 0.0)  # start frame
        self._ball_unseen_in_view = 0.0
        self._ball_track: np.ndarray | None = None
        self._ball_age = 0.0
        self._ball_hits = 0
        self._ball_candidate: np.ndarray | None = None
        self._pose: Pose2D | None = None
        self._pose_est: Pose2D | None = None
        self._pose_fit: PoseFit | None = None
        self._goal_maps = [GoalMap(p.goal_lateral_ratio, p.map_forget_distance, p.map_forget_turn, p.pose_gate,
                                   p.pose_gate_after, p.pose_reset_after) for _ in range(2)]
        self._active = 0  # which goal map is believed: as read (0) or mirrored (1)
        self._inconsistency = np.zeros(2)
        self._pose_measurements = 0

    # ------------------------------------------------------------------ what it knows
    @property
    def odom(self) -> Pose2D:
        """The robot's pose in the start frame (dead reckoning)."""
        return self._odom

    @property
    def pose(self) -> Pose2D | None:
        """The robot's pose in the attack frame, when its std is below ``max_pose_sigma``; else None."""
        return self._pose

    @property
    def pose_estimate(self) -> Pose2D | None:
        """The goal map's pose fit however uncertain, or None without a fit."""
        return self._pose_est

    @property
    def pose_fit(self) -> PoseFit | None:
        return self._pose_fit

    @property
    def pose_sigma(self) -> float:
        """Std (m) of the localised position; inf if none."""
        return float("inf") if self._pose_fit is None else self._pose_fit.position_sigma

    @property
    def pose_measurements(self) -> int:
        """How many observations since reset had a goal point to map."""
        return self._pose_measurements

    @property
    def goal_map(self) -> GoalMap:
        """The goal map believed (as read or mirrored)."""
        return self._goal_maps[self._active]

    def mapped_goal(self) -> np.ndarray | None:
        """The target goal's centre (robot frame) from the goal map (the mean of the mapped posts if the
        centre is not mapped), or None."""
        o = self._odom
        est = self.goal_map.estimate("goal_centre")
        if est is not None:
            return o.to_local(est[0])
        posts = [self.goal_map.estimate(n) for n in ("goal_post_left", "goal_post_right")]
        posts = [e[0] for e in posts if e is not None]
        return None if not posts else o.to_local(np.mean(posts, axis=0))

    def raw_goal(self, slots: dict[str, SlotView]) -> np.ndarray | None:
        """The target goal centre in the robot frame without localisation: from the goal map (its gate keeps
        false detections out), else from the goal slots themselves (the centre if known, else the mean of
        the known posts); None if none is known or all are older than ``raw_goal_max_age``."""
        mapped = self.mapped_goal()
        if mapped is not None:
            return mapped
        pts = [np.array([slots[n].x, slots[n].y]) for n in ("goal_centre",)
               if slots[n].known and slots[n].age < self.params.raw_goal_max_age]
        if not pts:
            pts = [np.array([slots[n].x, slots[n].y]) for n in ("goal_post_left", "goal_post_right")
                   if slots[n].known and slots[n].age < self.params.raw_goal_max_age]
        return None if not pts else np.mean(pts, axis=0)

    # ------------------------------------------------------------------ what the policy tells it
    def drop_ball(self) -> None:
        """Forget the ball (it was the one on the dribbler, and it is gone)."""
        self._ball_track = None

    def forget_pose(self) -> None:
        """Clear both goal maps and the pose (the policy found the pose wrong)."""
        for gm in self._goal_maps:
            gm.clear()
        self._inconsistency[:] = 0.0
        self._pose = self._pose_est = self._pose_fit = None

    # ------------------------------------------------------------------ the update
    def update(self, slots: dict[str, SlotView], proprio: Proprioception, take_remembered_ball: bool) -> None:
        """Advance the clock, the odometry, the pose and the ball by one observation (``slots`` and
        ``proprio`` as ``perception.observation.decode`` gives them); ``slots["ball"]`` becomes the
        estimator's ball. ``take_remembered_ball``: with no ball of its own, take the observation's
        remembered (not now visible) ball up to ``known_ball_max_age`` old (the policy is searching)."""
        dt = self._advance_clock(proprio)
        self.dt = dt
        # The velocities are end-of-step readings; the motion over the step is their trapezoid mean
        # (exact under constant acceleration; the end readings alone bias the heading at every turn).
        prev = self._prev_velocity or (proprio.vx, proprio.vy, proprio.omega)
        self._prev_velocity = (proprio.vx, proprio.vy, proprio.omega)
        motion = Proprioception(0.5 * (prev[0] + proprio.vx), 0.5 * (prev[1] + proprio.vy),
                                0.5 * (prev[2] + proprio.omega), proprio.ball_sensor, proprio.time_left)
        self.motion = motion
        self._integrate_odometry(motion, dt)
        self._update_pose(slots, motion, dt)
        self._update_ball_memory(slots, motion, dt, take_remembered_ball)

    def _advance_clock(self, proprio: Proprioception) -> float:
        tl = proprio.time_left
        dt = 0.0 if self._prev_time_left is None else self._prev_time_left - tl
        if not 0.0 <= dt <= 1.0:  # time_left jumped: a new trial without reset, or a clamp
            dt = 0.0
        self._prev_time_left = tl
        self.time += dt
        return dt

    def _integrate_odometry(self, motion: Proprioception, dt: float) -> None:
        """Dead reckoning in the start frame (midpoint heading)."""
        o = self._odom
        mid = o.theta + 0.5 * motion.omega * dt
        c, s = math.cos(mid), math.sin(mid)
        self._odom = Pose2D(
            o.x + (c * motion.vx - s * motion.vy) * dt,
            o.y + (s * motion.vx + c * motion.vy) * dt,
            wrap(o.theta + motion.omega * dt),
        )

    def _update_pose(self, slots: dict[str, SlotView], proprio: Proprioception, dt: float) -> None:
        """Attack-frame pose from the goal points mapped in the odometry frame: every visible goal point
        within ``max_localise_distance`` is added to the map (false detections are gated), the map fades
        with the motion, and the pose is the map's fit to the goal geometry.

        A wrong guess of the nearer post of an obliquely seen goal mirrors the posts' ranges and with them
        the pose. So a second map takes the mirrored reading (the two posts' ranges swapped along their
        bearings), and the field decides: a hypothesis that puts the robot outside the walls, a seen ball
        outside them or (``defender_in_target_area``) the defender outside the defense area collects
        inconsistency (decaying by ``mirror_decay`` per frame); the other takes over when it has
        ``mirror_margin`` less."""
        p = self.params
        o = self._odom
        odom = (o.x, o.y, o.theta)
        for gm in self._goal_maps:
            gm.forget(math.hypot(proprio.vx, proprio.vy) * dt, proprio.omega * dt)
        readings = {n: (slots[n].x, slots[n].y, max(slots[n].sigma, p.goal_sigma_floor)) for n in GOAL_POINTS
                    if slots[n].visible and math.hypot(slots[n].x, slots[n].y) <= p.max_localise_distance}
        if readings:
            self._pose_measurements += 1
        for gm, reading in zip(self._goal_maps, (readings, mirrored_reading(readings))):
            for name, (x, y, sigma) in reading.items():
                gm.add(name, odom, x, y, sigma)
        fits = [gm.fit(odom, self._goal_refs) for gm in self._goal_maps]
        self._inconsistency *= p.mirror_decay
        for k, fit in enumerate(fits):
            if fit is not None and fit.position_sigma <= p.max_pose_sigma:
                self._inconsistency[k] += self._field_inconsistency(Pose2D(fit.x, fit.y, fit.theta), slots)
        other = 1 - self._active
        self.switched = False
        if fits[other] is not None and self._inconsistency[self._active] - self._inconsistency[other] > p.mirror_margin:
            self._active = other
            self.switched = True
        fit = fits[self._active]
        self._pose_fit = fit
        self._pose_est = None if fit is None else Pose2D(fit.x, fit.y, fit.theta)
        self._pose = self._pose_est if fit is not None and fit.position_sigma <= p.max_pose_sigma else None

    def _field_inconsistency(self, pose: Pose2D, slots: dict[str, SlotView]) -> float:
        """How many of this frame's facts the attack-frame ``pose`` contradicts (0..3)."""
        f, r = self.field, self.robot.radius
        bad = 0.0
        # The robot and the ball may go anywhere within the walls (the rules), not only inside the lines.
        if not _inside(f, pose.x, pose.y, f.boundary_width - r + 0.1):
            bad += 1.0
        ball = slots["ball"]
        if ball.visible:
            b = pose.to_parent((ball.x, ball.y))
            if not _inside(f, b[0], b[1], f.boundary_width + 0.05):
                bad += 1.0
        robot = slots["robot"]
        if self.defender_in_target_area and robot.visible:
            d = pose.to_parent((robot.x, robot.y))
            if d[0] < f.half_length - f.defense_depth - 0.4 or abs(d[1]) > f.defense_width / 2 + 0.4:
                bad += 1.0
        return bad

    def _update_ball_memory(self, slots: dict[str, SlotView], proprio: Proprioception, dt: float,
                            take_remembered_ball: bool) -> None:
        """Keep the estimate of the ball (robot frame, carried by odometry) and put it in ``slots["ball"]``.
        A detection is accepted when it agrees with the current estimate, or after ``ball_confirm_frames``
        consecutive agreeing detections (a false positive is a single frame at a random spot, and it would
        otherwise replace the remembered ball); localised, a ball outside the walls is rejected. An estimate
        that should be in view but is not seen for ``stale_time`` is forgotten (the ball moved, or the
        estimate drifted)."""
        ball = slots["ball"]
        p = self.params
        track = self._ball_track
        if track is not None:  # move with the robot: previous robot frame -> current
            dth = proprio.omega * dt
            ch, sh = math.cos(0.5 * dth), math.sin(0.5 * dth)
            dx = (ch * proprio.vx - sh * proprio.vy) * dt
            dy = (sh * proprio.vx + ch * proprio.vy) * dt
            c, s_ = math.cos(dth), math.sin(dth)
            px, py = track[0] - dx, track[1] - dy
            track = np.array([c * px + s_ * py, -s_ * px + c * py])
            self._ball_age += dt
        visible_now = False
        if ball.visible:
            xy = np.array([ball.x, ball.y])
            tol = 0.2 + 0.15 * ball.distance
            prev = self._ball_candidate
            agree_prev = prev is not None and float(np.hypot(*(xy - prev))) < tol
            self._ball_hits = self._ball_hits + 1 if agree_prev else 1
            self._ball_candidate = xy
            inside = True
            if self._pose is not None and self.pose_sigma < 0.5:
                b = self._pose.to_parent(xy)
                f = self.field
                inside = _inside(f, b[0], b[1], f.boundary_width + 0.05)  # within the walls
            agree_track = track is not None and float(np.hypot(*(xy - track))) < tol
            if inside and (agree_track or self._ball_hits >= p.ball_confirm_frames):
                track = xy
                self._ball_age = 0.0
                visible_now = True
                self._ball_unseen_in_view = 0.0
        else:
            self._ball_hits = 0
            self._ball_candidate = None
            if track is None and ball.known and ball.age <= p.known_ball_max_age and take_remembered_ball:
                # Seen too briefly to confirm here (a fast search turn), but the observation still carries
                # it (the perception pipeline's tracker confirms its own tracks): take it.
                track = np.array([ball.x, ball.y])
                self._ball_age = ball.age
        if track is not None and not visible_now:
            d = float(np.hypot(*track))
            bearing = math.atan2(track[1], track[0])
            in_view = abs(bearing) < 0.4 * p.camera_hfov and 0.6 < d < 0.85 * p.detection_range
            self._ball_unseen_in_view = self._ball_unseen_in_view + dt if in_view else 0.0
            if self._ball_unseen_in_view > p.stale_time:
                track = None  # forgotten
                self._ball_unseen_in_view = 0.0
        self._ball_track = track
        if track is None:
            slots["ball"] = NO_BALL
        else:
            slots["ball"] = SlotView(visible_now, True, float(track[0]), float(track[1]), self._ball_age, ball.sigma)


__all__ = ["NO_BALL", "Estimator", "mirrored_reading"]


def _inside(f: FieldGeometry, x: float, y: float, margin: float) -> bool:
    """Whether (x, y), attack frame, lies within the field lines grown by ``margin`` (a half field: from the
    halfway line, x = 0, to the goal line)."""
    return f.x_min - margin <= x <= f.x_max + margin and abs(y) <= f.half_width + margin
