"""What the scripted policy believes beyond the current observation: its clock, its dead-reckoned pose in the
start frame, its own ball, and its pose in the attack frame as the observation's pose group gives it.

``Estimator.update(slots, proprio, belief, take_remembered_ball)`` once per observation, before the policy
decides; it replaces ``slots["ball"]`` by the estimator's ball. Plain floats (it runs every step, on the
robot too).

* The *start frame* (the odometry frame) is the robot's pose at reset, integrated from the odometry
  velocities (dead reckoning, midpoint heading; the velocities are end-of-step readings, so the motion over
  a step is the trapezoid mean of two readings).
* The pose in the attack frame is the self-localiser's (``perception.self_localiser``), read from the
  observation's pose group (``perception.observation.decode_pose``): ``pose`` while the localiser calls it
  known and its std is below ``max_pose_sigma``, ``pose_estimate`` (its best hypothesis however uncertain)
  otherwise. The target goal's slots, when seen, check it: a pose under which they lie far from the target
  goal (``goal_check_*``) is no pose (``contradicted``). A two-goal field looks the same from both halves, and the localiser's belief may hold two
  mirrored hypotheses (or lock on the wrong one): the target goal's slots, when seen, tell which is right
  (the one that puts them at the target goal; known then, too). While the belief is not known but sharp,
  the best hypothesis or its mirror image also counts as the pose if it agrees with the last known pose
  carried by the odometry (``track_*``). A jump of the belief against the odometry (another hypothesis
  won) sets ``switched``.
* The ball is the estimator's own (robot frame, carried by odometry): a new detection counts after
  ``ball_confirm_frames`` agreeing frames, since the sensor reports occasional false positives.
"""

from __future__ import annotations

import math

from perception.field import FieldGeometry, RobotSpec
from perception.observation import MAX_SIGMA, PoseView, Proprioception, SlotView
from policies.scripted.geometry import Pose2D, wrap
from policies.scripted.params import EstimatorParams

NO_BALL = SlotView(False, False, 0.0, 0.0, 60.0, 5.0)
"""The ball slot when the estimator has no ball."""

_GOAL_SLOTS = ("goal_centre", "goal_post_left", "goal_post_right")


class Estimator:
    """The policy's clock, odometry, ball memory and pose (see the module docstring).

    ``field`` and ``robot`` are the field played on and the robot."""

    def __init__(self, params: EstimatorParams, field: FieldGeometry, robot: RobotSpec) -> None:
        self.params = params
        self.field = field
        self.robot = robot
        self.reset()

    def reset(self) -> None:
        self.time = 0.0  # s since reset, by the observations' time_left
        self.dt = 0.0  # the last step's duration (s)
        self.motion = Proprioception()  # the last step's mean odometry velocity (robot frame)
        self.switched = False  # whether the belief jumped in the last update (another hypothesis won)
        self._prev_time_left: float | None = None
        self._prev_velocity: tuple[float, float, float] | None = None
        self._odom = Pose2D(0.0, 0.0, 0.0)  # start frame
        self._ball_unseen_in_view = 0.0
        self._ball_track: tuple[float, float] | None = None
        self._ball_age = 0.0
        self._ball_hits = 0
        self._ball_candidate: tuple[float, float] | None = None
        self._pose: Pose2D | None = None
        self._pose_est: Pose2D | None = None
        self._pose_sigma = math.inf
        self._heading_sigma = math.inf
        self._known_time = 0.0
        self._track: Pose2D | None = None  # the last known pose, carried by the odometry
        self._track_travel = 0.0  # odometry travel since then (m, and 0.1 m per rad turned)
        self.held = False  # whether the last update took the pose as known though the belief was not
        self.flipped = False  # whether the last update took the mirror image of the belief's best hypothesis
        self.mirrored = False  # whether the pose is now the mirror image of the last one (the half decided)
        self.contradicted = False  # whether the goal seen in the last update contradicted the belief
        self._steady = 0  # consecutive sharp beliefs that agree with the odometry

    # ------------------------------------------------------------------ what it knows
    @property
    def odom(self) -> Pose2D:
        """The robot's pose in the start frame (dead reckoning)."""
        return self._odom

    @property
    def pose(self) -> Pose2D | None:
        """The robot's pose in the attack frame, when the localiser calls it known and its std is below
        ``max_pose_sigma``; else None."""
        return self._pose

    @property
    def pose_estimate(self) -> Pose2D | None:
        """The belief's best hypothesis however uncertain, or None without one."""
        return self._pose_est

    @property
    def pose_sigma(self) -> float:
        """Std (m) of the believed position; inf without a hypothesis."""
        return self._pose_sigma

    @property
    def heading_sigma(self) -> float:
        """Std (rad) of the believed heading; inf without a hypothesis."""
        return self._heading_sigma

    @property
    def known_time(self) -> float:
        """How long (s) the pose has been known without a break (0 while it is not)."""
        return self._known_time

    def goal_by_pose(self) -> tuple[float, float] | None:
        """The target goal's centre (robot frame) by the pose estimate, or None without one."""
        est = self._pose_est
        return None if est is None else est.point_to_local(self.field.half_length, 0.0)

    def raw_goal(self, slots: dict[str, SlotView]) -> tuple[float, float] | None:
        """The target goal centre in the robot frame: by the pose estimate, else from the goal slots
        themselves (the centre if known, else the mean of the known posts); None if none is known or all are
        older than ``raw_goal_max_age``."""
        mapped = self.goal_by_pose()
        if mapped is not None:
            return mapped
        max_age = self.params.raw_goal_max_age
        c = slots["goal_centre"]
        if c.known and c.age < max_age:
            return c.x, c.y
        pts = [(slots[n].x, slots[n].y) for n in ("goal_post_left", "goal_post_right")
               if slots[n].known and slots[n].age < max_age]
        if not pts:
            return None
        return sum(q[0] for q in pts) / len(pts), sum(q[1] for q in pts) / len(pts)

    @staticmethod
    def goal_in_view(slots: dict[str, SlotView]) -> bool:
        return any(slots[n].visible for n in _GOAL_SLOTS)

    # ------------------------------------------------------------------ what the policy tells it
    def drop_ball(self) -> None:
        """Forget the ball (it was the one on the dribbler, and it is gone)."""
        self._ball_track = None

    # ------------------------------------------------------------------ the update
    def update(self, slots: dict[str, SlotView], proprio: Proprioception, belief: PoseView | None,
               take_remembered_ball: bool) -> None:
        """Advance the clock, the odometry, the pose and the ball by one observation (``slots``,
        ``proprio`` and ``belief`` as ``perception.observation.decode`` gives them; ``belief`` None: no
        localiser); ``slots["ball"]`` becomes the estimator's ball. ``take_remembered_ball``: with no ball of
        its own, take the observation's remembered (not now visible) ball up to ``known_ball_max_age`` old
        (the policy is searching)."""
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
        self._update_pose(belief, slots, motion, dt)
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

    @staticmethod
    def _carried(pose: Pose2D, motion: Proprioception, dt: float) -> Pose2D:
        """``pose`` moved by this step's odometry (midpoint heading)."""
        mid = pose.theta + 0.5 * motion.omega * dt
        c, s = math.cos(mid), math.sin(mid)
        return Pose2D(pose.x + (c * motion.vx - s * motion.vy) * dt, pose.y + (s * motion.vx + c * motion.vy) * dt,
                      wrap(pose.theta + motion.omega * dt))

    def _goal_fit(self, pose: Pose2D, slots: dict[str, SlotView]) -> tuple[float, float] | None:
        """How far (in their own stds, mean) the target goal's points seen now (the goal slots, within
        ``goal_check_range``) lie from the target goal's points under ``pose`` and under its mirror image
        (turned 180 degrees about the centre mark); None without such a point."""
        f = self.field
        g = f.goal_width / 2
        here = there = 0.0
        n = 0
        for name, ry in (("goal_centre", 0.0), ("goal_post_left", g), ("goal_post_right", -g)):
            sl = slots[name]
            if not sl.visible or math.hypot(sl.x, sl.y) > self.params.goal_check_range:
                continue
            ax, ay = pose.point_to_parent(sl.x, sl.y)
            sigma = max(sl.sigma, self.params.goal_check_sigma)
            here += math.hypot(ax - f.half_length, ay - ry) / sigma
            there += math.hypot(-ax - f.half_length, -ay - ry) / sigma  # the point under the mirrored pose
            n += 1
        return None if n == 0 else (here / n, there / n)

    def _target_goal_side(self, pose: Pose2D, slots: dict[str, SlotView]) -> int:
        """+1 when the target goal's points seen now lie at the target goal under ``pose`` (within
        ``goal_check_stds`` of their stds), -1 when they lie there under its mirror image only (a two-goal
        field), -2 when they lie at neither (the pose is wrong), 0 without such a point."""
        fit = self._goal_fit(pose, slots)
        if fit is None:
            return 0
        here, there = fit
        k = self.params.goal_check_stds
        if here <= k and (here <= there or self.field.goals == 1):
            return 1
        if self.field.goals == 2 and there <= k:
            return -1
        return -2

    def _update_pose(self, belief: PoseView | None, slots: dict[str, SlotView], motion: Proprioception,
                     dt: float) -> None:
        """The pose from the belief. On a two-goal field the target goal's slots, when seen, tell the belief's
        best hypothesis from its mirror image (``_target_goal_side``): the one that puts them at the target
        goal is the pose, known or not; unseen, of two mirrored hypotheses trading places the one that
        continues the last estimate is kept. While the belief is not known but sharp, the pose also counts
        as known after ``hold_steps`` steps within ``hold_sigma`` that agree with the odometry, or when it (or
        its mirror image) agrees with the last known pose carried by the odometry (``track_*``)."""
        p = self.params
        prev = self._pose_est
        track = None if self._track is None else self._carried(self._track, motion, dt)
        self._track_travel += (math.hypot(motion.vx, motion.vy) + 0.1 * abs(motion.omega)) * dt
        if track is not None and self._track_travel > p.track_max_travel:
            track = None  # dead reckoning too long: no longer a reference
        self.held = False
        self.flipped = False
        self.contradicted = False
        self.switched = False
        self.mirrored = False
        if belief is None or belief.position_sigma >= MAX_SIGMA:  # no hypothesis
            self._pose = self._pose_est = None
            self._pose_sigma = self._heading_sigma = math.inf
            self._known_time = 0.0
            self._track = track
            return
        est = Pose2D(belief.x, belief.y, belief.theta)
        sharp = belief.position_sigma <= p.max_pose_sigma
        known = belief.known and sharp
        two = self.field.goals == 2
        last = None if prev is None else self._carried(prev, motion, dt)
        side = self._target_goal_side(est, slots) if sharp else 0
        if side == -2:  # the target goal is seen where this pose cannot be: the pose is wrong
            known, sharp = False, False
            self.contradicted = True
        elif side == -1:  # the goal seen as the target lies at the other end under this pose: its mirror is right
            est = _mirror(est)
            self.flipped = True
        elif side == 0 and two and not known and last is not None and _near(_mirror(est), last, 0.3, 0.35) \
                and not _near(est, last, 0.3, 0.35):
            est = _mirror(est)  # two mirrored hypotheses whose weights trade places: stay with the same one
            self.flipped = True
        steady = last is not None and belief.position_sigma <= p.hold_sigma and _near(est, last, 0.15, 0.2)
        self._steady = self._steady + 1 if steady else 0
        if not known and sharp:
            if side in (1, -1) and two or self._steady >= p.hold_steps:
                known = True
            elif track is not None:
                gate = p.track_gate + p.track_gate_per_m * self._track_travel
                for q in ((est, _mirror(est)) if two else (est,)):
                    if _near(q, track, gate, p.track_gate_angle):
                        est, known = q, True
                        break
            self.held = known
        self._pose_est = None if self.contradicted else est
        self._pose_sigma = math.inf if self.contradicted else belief.position_sigma
        self._heading_sigma = belief.heading_sigma
        self._pose = est if known else None
        self._known_time = self._known_time + dt if known else 0.0
        if known:
            track, self._track_travel = est, 0.0
        self._track = track
        self.mirrored = two and last is not None and _near(_mirror(est), last, 0.3, 0.35) and not _near(est, last, 0.3, 0.35)
        if last is not None:
            # The previous estimate carried by this step's odometry, against the new one.
            self.switched = not _near(est, last, p.jump_distance, p.jump_angle)

    def _inside(self, x: float, y: float, margin: float) -> bool:
        """Whether (x, y), attack frame, lies within the field lines grown by ``margin`` (a half field: from
        the halfway line, x = 0, to the goal line)."""
        f = self.field
        return f.x_min - margin <= x <= f.x_max + margin and abs(y) <= f.half_width + margin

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
            track = (c * px + s_ * py, -s_ * px + c * py)
            self._ball_age += dt
        visible_now = False
        if ball.visible:
            bx, by = ball.x, ball.y
            tol = 0.2 + 0.15 * math.hypot(bx, by)
            prev = self._ball_candidate
            agree_prev = prev is not None and math.hypot(bx - prev[0], by - prev[1]) < tol
            self._ball_hits = self._ball_hits + 1 if agree_prev else 1
            self._ball_candidate = (bx, by)
            inside = True
            pose = self._pose
            if pose is not None and self._pose_sigma < 0.5:
                ax, ay = pose.point_to_parent(bx, by)
                inside = self._inside(ax, ay, self.field.boundary_width + 0.05)  # within the walls
            agree_track = track is not None and math.hypot(bx - track[0], by - track[1]) < tol
            if inside and (agree_track or self._ball_hits >= p.ball_confirm_frames):
                track = (bx, by)
                self._ball_age = 0.0
                visible_now = True
                self._ball_unseen_in_view = 0.0
        else:
            self._ball_hits = 0
            self._ball_candidate = None
            if track is None and ball.known and ball.age <= p.known_ball_max_age and take_remembered_ball:
                # Seen too briefly to confirm here (a fast search turn), but the observation still carries
                # it (the perception pipeline's tracker confirms its own tracks): take it.
                track = (ball.x, ball.y)
                self._ball_age = ball.age
        if track is not None and not visible_now:
            d = math.hypot(track[0], track[1])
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
            slots["ball"] = SlotView(visible_now, True, track[0], track[1], self._ball_age, ball.sigma)


__all__ = ["NO_BALL", "Estimator"]


def _mirror(q: Pose2D) -> Pose2D:
    """``q`` turned 180 degrees about the centre mark (where a two-goal field looks the same)."""
    return Pose2D(-q.x, -q.y, wrap(q.theta + math.pi))


def _near(a: Pose2D, b: Pose2D, distance: float, angle: float) -> bool:
    return math.hypot(a.x - b.x, a.y - b.y) <= distance and abs(wrap(a.theta - b.theta)) <= angle
