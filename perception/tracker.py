"""Tracking in the robot frame with odometry: what the vision pipeline remembers between frames. numpy only.

Everything lives in the *current* robot frame (x forward, y left, metres; see ``perception.camera``).
Each frame the tracker

1. **predicts** with the odometry since the previous frame (``OdometryDelta``: robot motion in the previous
   robot frame): every estimate is moved into the new robot frame (exact for known motion) and its
   covariance grows with the odometry's own uncertainty (translation and rotation drift, propagated through
   the Jacobian, so the two posts of a goal drift together) plus each object's process noise;
2. **updates** with the frame's measurements (``FrameMeasurements``: ball, robot and goal percepts from
   ground localisation), rejecting those outside a Mahalanobis gate;
3. **outputs** one ``Percept`` per observation slot (``perception.observation.SLOTS``) for
   ``perception.observation.encode`` -- the same layout as the simulator's state mode.

Objects
-------
- ``ball``: a constant-velocity Kalman filter, state (x, y, vx, vy) with the velocity the ball's velocity over
  the floor expressed in the robot frame (m/s), white-acceleration process noise and the ball's rolling
  deceleration applied to the mean. Measurements outside the gate are outliers; after
  ``ball_reacquire_frames`` consecutive frames whose ball measurements were all rejected the filter restarts
  on the latest one (a kicked or moved ball). With no measurement the prediction runs on (dropout).
- ``goal_post_left`` / ``goal_post_right``: the target goal as one static landmark, state (left x, left y,
  right x, right y) with a full 4x4 covariance; ``goal_centre`` is the posts' midpoint with its covariance.
  Left and right are as seen facing the goal from the field (``FieldGeometry.goal_posts``).
- ``robot``: static landmarks (small random walk, ``robot_random_walk``) for up to ``max_robot_tracks``
  other robots, associated to detections by nearest Mahalanobis distance; the slot shows the nearest one.

Which detected goal is the target goal
--------------------------------------
Only one goal is normally within the detector's 3.5 m range. The rule: a goal measurement belongs to the
target goal when its centre lies within ``goal_assign_radius`` (default half the length of Division B's
field, 4.5 m: nearer to the target goal's estimate than the other goal can be) of the current estimate of
the target goal's centre. The estimate is the tracked goal once seen, else the hint given to ``reset``
(e.g. "the target goal is about 3 m ahead"); with neither, the first goal seen becomes the target goal.
Measurements of the other goal are ignored. A goal box seen obliquely has two readings (which post is nearer,
``GoalMeasurement.alternative``): with a goal track the one whose posts lie nearer the tracked posts is used;
without one the track starts from the reading whose centre is nearer the hint, or with no hint once both
readings agree (a view from in front of the goal). A second track follows the other reading; since only the
true geometry stays put as the robot moves, the two swap when the other explains the measurements better.
"""

from __future__ import annotations

import math
from dataclasses import dataclass, field, replace

import numpy as np

from perception.memory import OdometryDelta
from perception.percept import Percept

_CHI2_2DOF_999 = 13.8155  # 99.9 % quantile of the chi-square distribution with 2 degrees of freedom


@dataclass(frozen=True)
class TrackerConfig:
    """Noise and gating settings of the ``Tracker`` (SI units; frames as in the module docstring)."""

    odom_drift_per_metre: float = 0.05
    """Odometry translation error std (m) per metre travelled, on each axis."""
    odom_drift_per_radian: float = 0.05
    """Odometry rotation error std (rad) per radian turned."""
    odom_rotation_per_metre: float = 0.02
    """Odometry rotation error std (rad) per metre travelled (wheel slip turns the robot)."""
    ball_accel_noise: float = 0.5
    """Ball process noise: white acceleration std (m/s^2). Small: the ball mostly lies still or rolls freely;
    kicks and collisions are caught by the gate and ``ball_reacquire_frames``."""
    ball_deceleration: float = 0.5
    """Rolling deceleration applied to the ball's predicted speed (m/s^2); 0 for a pure constant-velocity model."""
    ball_max_speed: float = 8.0
    """Predicted ball speeds are clipped to this (m/s)."""
    ball_initial_speed_sigma: float = 3.0
    """Velocity std (m/s) of a newly started ball track."""
    ball_reacquire_frames: int = 3
    """Consecutive frames with only rejected ball measurements after which the ball track restarts."""
    gate_chi2: float = _CHI2_2DOF_999
    """Mahalanobis gate (squared distance, 2 degrees of freedom) for associating measurements."""
    gate_min_distance: float = 0.15
    """Measurements nearer than this (m) to an estimate are always inside the gate (covers overconfidence)."""
    min_measurement_sigma: float = 0.005
    """Floor on a measurement's position std (m), so an overconfident percept cannot freeze a track."""
    robot_random_walk: float = 0.1
    """Process noise of other robots (m / sqrt(s)); they are static in the challenge but may be pushed."""
    max_robot_tracks: int = 4
    """At most this many other robots are remembered; the oldest is dropped first."""
    robot_merge_distance: float = 0.2
    """Two robot tracks nearer than this (m) are the same robot (robots are 0.18 m wide)."""
    goal_random_walk: float = 0.0
    """Process noise of the goal (m / sqrt(s)); the goal does not move."""
    goal_assign_radius: float = 4.5
    """A goal measurement belongs to the target goal when its centre is this close (m) to the estimate."""
    hint_sigma: float = 1.5
    """Std (m) attached to a goal hint given to ``reset`` (only used for assignment, never output)."""
    goal_ambiguity: float = 0.3
    """With no goal estimate and no hint, a goal measurement whose readings (``alternative``) place a post
    farther apart than this (m) does not start the goal track; a later, clearer view will."""
    goal_evidence_decay: float = 0.95
    goal_swap_margin: float = 6.0
    goal_swap_min_updates: int = 8
    """Mirrored goal readings: the evidence of each hypothesis decays by ``goal_evidence_decay`` per update;
    see ``Tracker._update_goal``."""

    def __post_init__(self) -> None:
        for name in (
            "odom_drift_per_metre",
            "odom_drift_per_radian",
            "odom_rotation_per_metre",
            "ball_accel_noise",
            "ball_deceleration",
            "robot_random_walk",
            "goal_random_walk",
            "min_measurement_sigma",
            "gate_min_distance",
        ):
            v = getattr(self, name)
            if not (isinstance(v, (int, float)) and math.isfinite(v) and v >= 0):
                raise ValueError(f"TrackerConfig.{name} must be a finite number >= 0, got {v!r}")
        for name in ("ball_max_speed", "ball_initial_speed_sigma", "gate_chi2", "goal_assign_radius", "hint_sigma",
                     "robot_merge_distance", "goal_ambiguity"):
            v = getattr(self, name)
            if not (isinstance(v, (int, float)) and math.isfinite(v) and v > 0):
                raise ValueError(f"TrackerConfig.{name} must be a finite number > 0, got {v!r}")
        if not 0.0 < self.goal_evidence_decay < 1.0:
            raise ValueError(f"TrackerConfig.goal_evidence_decay must be in (0, 1), got {self.goal_evidence_decay!r}")
        if not (math.isfinite(self.goal_swap_margin) and self.goal_swap_margin >= 0):
            raise ValueError(f"TrackerConfig.goal_swap_margin must be a finite number >= 0, got {self.goal_swap_margin!r}")
        for name in ("ball_reacquire_frames", "max_robot_tracks", "goal_swap_min_updates"):
            v = getattr(self, name)
            if not (isinstance(v, int) and v >= 1):
                raise ValueError(f"TrackerConfig.{name} must be an integer >= 1, got {v!r}")


@dataclass(frozen=True)
class GoalMeasurement:
    """One detected goal: its posts on the floor (robot frame). A post cut off by the image edge is None."""

    post_left: Percept | None = None
    post_right: Percept | None = None
    confidence: float = 1.0
    alternative: "GoalMeasurement | None" = None
    """Another reading of the same detection (e.g. the other post nearer); the tracker keeps the one whose
    centre is nearer its estimate, and with no estimate uses their mean when their posts agree within
    ``TrackerConfig.goal_ambiguity``."""

    def __post_init__(self) -> None:
        if self.post_left is None and self.post_right is None:
            raise ValueError("GoalMeasurement needs at least one post")
        if self.alternative is not None and self.alternative.alternative is not None:
            raise ValueError("GoalMeasurement.alternative must not have an alternative of its own")

    @property
    def centre(self) -> np.ndarray | None:
        """Midpoint of the posts (robot frame, m) when both are measured, else None."""
        if self.post_left is None or self.post_right is None:
            return None
        return (self.post_left.xy + self.post_right.xy) / 2


@dataclass(frozen=True)
class FrameMeasurements:
    """Everything measured in one frame, grouped by object kind (robot frame, m)."""

    balls: tuple[Percept, ...] = ()
    robots: tuple[Percept, ...] = ()
    goals: tuple[GoalMeasurement, ...] = ()

    def __post_init__(self) -> None:
        object.__setattr__(self, "balls", tuple(self.balls))
        object.__setattr__(self, "robots", tuple(self.robots))
        object.__setattr__(self, "goals", tuple(self.goals))


def _rot(dtheta: float) -> np.ndarray:
    """Rotation taking previous-frame vectors into the frame turned by ``dtheta``."""
    c, s = math.cos(dtheta), math.sin(dtheta)
    return np.array([[c, s], [-s, c]])


def _perp(p: np.ndarray) -> np.ndarray:
    """Derivative of a new-frame point (or vector) with respect to the odometry's rotation angle."""
    return np.array([p[1], -p[0]])


def _sym(m: np.ndarray) -> np.ndarray:
    return (m + m.T) / 2


def _measurement_cov(p: Percept, floor_sigma: float) -> np.ndarray:
    return _sym(p.cov) + np.eye(2) * floor_sigma**2


@dataclass
class _Track:
    """A tracked object: mean ``x`` and covariance ``P`` in the current robot frame."""

    x: np.ndarray
    P: np.ndarray
    age: float = 0.0
    seen_now: bool = True
    confidence: float = 1.0
    hits: int = 1
    rejected_frames: int = 0
    last: Percept | None = field(default=None)


class Tracker:
    """Ball Kalman filter, target-goal landmark and other-robot landmarks in the robot frame.

    Use ``step(measurements, odometry, dt)`` once per frame; it returns ``dict[slot, Percept]`` with only the
    slots ever measured since ``reset`` (what ``perception.observation.encode`` expects).
    """

    def __init__(self, config: TrackerConfig | None = None) -> None:
        self.config = config or TrackerConfig()
        self.reset()

    # --- lifecycle -------------------------------------------------------------------------------------
    def reset(self, goal_hint: np.ndarray | None = None) -> None:
        """Forget everything. ``goal_hint``: rough (x, y) of the target goal's centre in the robot frame (m),
        used only to tell the target goal from the other one (see the module docstring)."""
        self._ball: _Track | None = None
        self._goal: _Track | None = None
        self._goal_alt: _Track | None = None  # the mirrored reading of an oblique first view
        self._goal_evidence = np.zeros(2)  # decayed sums of normalised innovations (main, alternative)
        self._goal_alt_updates = 0
        self._robots: list[_Track] = []
        self._hint: np.ndarray | None = None
        self._hint_cov = np.eye(2) * self.config.hint_sigma**2
        if goal_hint is not None:
            hint = np.asarray(goal_hint, dtype=float).reshape(-1)
            if hint.shape != (2,) or not np.all(np.isfinite(hint)):
                raise ValueError(f"goal_hint must be a finite (x, y) pair, got {goal_hint!r}")
            self._hint = hint

    def step(self, measurements: FrameMeasurements, odometry: OdometryDelta, dt: float) -> dict[str, Percept]:
        """Predict with ``odometry`` over ``dt`` seconds, update with ``measurements``, return the slots."""
        self.predict(odometry, dt)
        self.update(measurements)
        return self.percepts()

    # --- prediction ------------------------------------------------------------------------------------
    def _odometry_cov(self, odom: OdometryDelta) -> np.ndarray:
        c = self.config
        travel = math.hypot(odom.dx, odom.dy)
        st = c.odom_drift_per_metre * travel
        sr = c.odom_drift_per_radian * abs(odom.dtheta) + c.odom_rotation_per_metre * travel
        return np.diag([st**2, st**2, sr**2])

    def predict(self, odometry: OdometryDelta, dt: float) -> None:
        """Move every estimate into the robot frame after ``odometry`` and let uncertainty grow over ``dt`` s."""
        for name in ("dx", "dy", "dtheta"):
            if not math.isfinite(getattr(odometry, name)):
                raise ValueError(f"odometry.{name} must be finite, got {getattr(odometry, name)!r}")
        if not (math.isfinite(dt) and dt >= 0):
            raise ValueError(f"dt must be a finite number of seconds >= 0, got {dt!r}")
        c = self.config
        R = _rot(odometry.dtheta)
        d = np.array([odometry.dx, odometry.dy])
        S_odo = self._odometry_cov(odometry)

        def point_jacobian(p_new: np.ndarray) -> np.ndarray:
            # d p_new / d (dx, dy, dtheta) for p_new = R(p_old - d)
            return np.column_stack([-R, _perp(p_new)])

        if self._ball is not None:
            t = self._ball
            p, v = t.x[:2], t.x[2:]
            speed = float(np.hypot(*v))
            scale = 1.0
            if speed > 0 and c.ball_deceleration > 0:
                scale = max(0.0, speed - c.ball_deceleration * dt) / speed
            if speed * scale > c.ball_max_speed:
                scale = c.ball_max_speed / speed
            # Distance rolled in dt under constant deceleration (stops when the speed reaches 0).
            travel_t = dt if scale > 0 or speed == 0 else speed / c.ball_deceleration
            roll = v * (travel_t * (1 + scale) / 2)
            F_old = np.eye(4)
            F_old[0, 2] = F_old[1, 3] = travel_t * (1 + scale) / 2
            F_old[2, 2] = F_old[3, 3] = scale
            A = np.zeros((4, 4))
            A[:2, :2] = A[2:, 2:] = R
            F = A @ F_old
            p_new = R @ (p + roll - d)
            v_new = R @ (v * scale)
            q = c.ball_accel_noise**2
            Q_cv = q * np.array(
                [[dt**3 / 3, 0, dt**2 / 2, 0], [0, dt**3 / 3, 0, dt**2 / 2], [dt**2 / 2, 0, dt, 0], [0, dt**2 / 2, 0, dt]]
            )
            J = np.zeros((4, 3))
            J[:2] = point_jacobian(p_new)
            J[2:, 2] = _perp(v_new)
            t.P = _sym(F @ t.P @ F.T + A @ Q_cv @ A.T + J @ S_odo @ J.T)
            t.x = np.concatenate([p_new, v_new])
            t.age += dt
            t.seen_now = False

        for t in (self._goal, self._goal_alt):
            if t is None:
                continue
            left = R @ (t.x[:2] - d)
            right = R @ (t.x[2:] - d)
            A = np.zeros((4, 4))
            A[:2, :2] = A[2:, 2:] = R
            J = np.vstack([point_jacobian(left), point_jacobian(right)])
            t.P = _sym(A @ t.P @ A.T + J @ S_odo @ J.T + np.eye(4) * c.goal_random_walk**2 * dt)
            t.x = np.concatenate([left, right])
            t.age += dt
            t.seen_now = False

        for t in self._robots:
            p_new = R @ (t.x - d)
            J = point_jacobian(p_new)
            t.P = _sym(R @ t.P @ R.T + J @ S_odo @ J.T + np.eye(2) * c.robot_random_walk**2 * dt)
            t.x = p_new
            t.age += dt
            t.seen_now = False

        if self._hint is not None:
            self._hint = R @ (self._hint - d)

    # --- update ----------------------------------------------------------------------------------------
    def _gated(self, innovation: np.ndarray, S: np.ndarray) -> tuple[bool, float]:
        d2 = float(innovation @ np.linalg.solve(S, innovation))
        inside = d2 <= self.config.gate_chi2 or float(np.hypot(*innovation)) <= self.config.gate_min_distance
        return inside, d2

    def update(self, measurements: FrameMeasurements) -> None:
        """Fuse one frame's measurements (after ``predict``)."""
        self._update_ball(measurements.balls)
        self._update_goal(measurements.goals)
        self._update_robots(measurements.robots)

    def _start_ball(self, m: Percept) -> None:
        c = self.config
        P = np.zeros((4, 4))
        P[:2, :2] = _measurement_cov(m, c.min_measurement_sigma)
        P[2:, 2:] = np.eye(2) * c.ball_initial_speed_sigma**2
        self._ball = _Track(x=np.array([m.x, m.y, 0.0, 0.0]), P=P, confidence=m.confidence, last=m)

    def _update_ball(self, balls: tuple[Percept, ...]) -> None:
        if not balls:
            return
        c = self.config
        if self._ball is None:
            self._start_ball(max(balls, key=lambda b: b.confidence))
            return
        t = self._ball
        H = np.zeros((2, 4))
        H[0, 0] = H[1, 1] = 1.0
        best: tuple[float, Percept, np.ndarray, np.ndarray] | None = None
        for m in balls:
            Rm = _measurement_cov(m, c.min_measurement_sigma)
            S = H @ t.P @ H.T + Rm
            innov = m.xy - t.x[:2]
            inside, d2 = self._gated(innov, S)
            if inside and (best is None or d2 < best[0]):
                best = (d2, m, innov, S)
        if best is None:
            t.rejected_frames += 1
            if t.rejected_frames >= c.ball_reacquire_frames:
                # The ball has moved beyond what the model allows (kicked, pushed, placed): start over.
                self._start_ball(min(balls, key=lambda b: float(np.hypot(*(b.xy - t.x[:2])))))
            return
        _, m, innov, S = best
        K = t.P @ H.T @ np.linalg.inv(S)
        t.x = t.x + K @ innov
        I_KH = np.eye(4) - K @ H
        t.P = _sym(I_KH @ t.P @ I_KH.T + K @ _measurement_cov(m, c.min_measurement_sigma) @ K.T)
        t.age = 0.0
        t.seen_now = True
        t.hits += 1
        t.rejected_frames = 0
        t.confidence = m.confidence
        t.last = m

    def _goal_reference(self) -> tuple[np.ndarray, np.ndarray] | None:
        """Current estimate (centre, cov) of the target goal used for assignment, or None."""
        if self._goal is not None:
            return self._centre_of(self._goal)
        if self._hint is not None:
            return self._hint, self._hint_cov
        return None

    @staticmethod
    def _centre_of(t: _Track) -> tuple[np.ndarray, np.ndarray]:
        Hc = np.hstack([np.eye(2), np.eye(2)]) / 2
        return Hc @ t.x, Hc @ t.P @ Hc.T

    def _goal_measurement_centre(self, g: GoalMeasurement) -> np.ndarray:
        centre = g.centre
        if centre is not None or self._goal is None:
            return centre if centre is not None else (g.post_left or g.post_right).xy
        # One post only: place the centre with the tracked goal's post-to-centre offset.
        est_c, _ = self._centre_of(self._goal)
        if g.post_left is not None:
            return g.post_left.xy + (est_c - self._goal.x[:2])
        return g.post_right.xy + (est_c - self._goal.x[2:])

    def _resolve(self, g: GoalMeasurement, ref: tuple[np.ndarray, np.ndarray] | None) -> GoalMeasurement | None:
        """Pick one reading of an ambiguous goal measurement (see ``GoalMeasurement.alternative``).

        With a goal track: the reading whose posts lie nearer the tracked posts. Without one: the mean when
        the readings' posts agree within ``goal_ambiguity``; else the reading whose centre is nearer the hint;
        with no hint None (wait for a clearer view). A wrong pick is corrected by later frontal views, whose
        readings agree."""
        if g.alternative is None:
            return g
        a, b = replace(g, alternative=None), g.alternative
        if self._goal is not None:
            return a if self._post_distance(a) <= self._post_distance(b) else b
        if a.post_left is None or a.post_right is None or b.post_left is None or b.post_right is None:
            return None
        spread = max(float(np.hypot(*(a.post_left.xy - b.post_left.xy))),
                     float(np.hypot(*(a.post_right.xy - b.post_right.xy))))
        if spread <= self.config.goal_ambiguity:

            def mean(p: Percept, q: Percept) -> Percept:
                diff = p.xy - q.xy
                return Percept(*((p.xy + q.xy) / 2), cov=(p.cov + q.cov) / 2 + np.outer(diff, diff) / 4,
                               confidence=p.confidence)

            return GoalMeasurement(mean(a.post_left, b.post_left), mean(a.post_right, b.post_right), g.confidence)
        if ref is None:
            return None
        da = float(np.hypot(*(self._goal_measurement_centre(a) - ref[0])))
        db = float(np.hypot(*(self._goal_measurement_centre(b) - ref[0])))
        return a if da <= db else b

    def _post_distance(self, g: GoalMeasurement, track: _Track | None = None) -> float:
        """Summed distance of ``g``'s posts to the posts of ``track`` (default: the goal track) (m)."""
        t = self._goal if track is None else track
        total = 0.0
        if g.post_left is not None:
            total += float(np.hypot(*(g.post_left.xy - t.x[:2])))
        if g.post_right is not None:
            total += float(np.hypot(*(g.post_right.xy - t.x[2:])))
        return total

    def _update_goal(self, goals: tuple[GoalMeasurement, ...]) -> None:
        """Assign the target goal's measurement and update its track. An oblique first view has two readings
        (which post is nearer); the track follows one and a second track follows the mirrored one. Only the
        true geometry stays consistent as the robot moves (the wrong reading's posts move with the viewpoint),
        so the track whose measurements keep surprising it less (decayed normalised innovations) wins: the
        tracks swap when the other's evidence is better by ``goal_swap_margin`` after
        ``goal_swap_min_updates`` joint updates."""
        if not goals:
            return
        c = self.config
        ref = self._goal_reference()
        candidates = []
        for raw in goals:
            g = self._resolve(raw, ref)
            if g is None:
                continue
            centre = self._goal_measurement_centre(g)
            dist = 0.0 if ref is None else float(np.hypot(*(centre - ref[0])))
            if dist <= c.goal_assign_radius:
                candidates.append((dist, -g.confidence, g, raw))
        if not candidates:
            return
        candidates.sort(key=lambda item: (item[0], item[1]))
        _, _, g, raw = candidates[0]
        other = self._other_reading(raw, g)
        if self._goal is None and (g.post_left is None or g.post_right is None):
            return  # a goal track starts from a fully visible goal (both posts), so the centre is right
        if self._goal is None:
            self._goal = self._new_goal_track(g)
            self._goal_alt = self._new_goal_track(other) if other is not None else None
            self._goal_evidence[:] = 0.0
            self._goal_alt_updates = 0
            self._hint = None
            return
        nis_main = self._kalman_goal(self._goal, g)
        alt = self._goal_alt
        if alt is None:
            if other is not None and other.post_left is not None and other.post_right is not None:
                self._goal_alt = self._new_goal_track(other)
                self._goal_evidence[:] = 0.0
                self._goal_alt_updates = 0
            return
        # The alternative track takes whichever reading fits it (a frontal view's single reading too).
        reading = g
        if other is not None and self._post_distance(other, alt) < self._post_distance(g, alt):
            reading = other
        nis_alt = self._kalman_goal(alt, reading)
        k = c.goal_evidence_decay
        self._goal_evidence = k * self._goal_evidence + np.array([nis_main, nis_alt])
        self._goal_alt_updates += 1
        if self._goal_alt_updates >= c.goal_swap_min_updates and \
                self._goal_evidence[1] + c.goal_swap_margin < self._goal_evidence[0]:
            self._goal, self._goal_alt = alt, self._goal
            self._goal_evidence = self._goal_evidence[::-1].copy()

    @staticmethod
    def _other_reading(raw: GoalMeasurement, chosen: GoalMeasurement) -> GoalMeasurement | None:
        """The reading of ``raw`` that was not chosen (None when ``raw`` had one reading, or the two were
        merged)."""
        if raw.alternative is None:
            return None
        a, b = replace(raw, alternative=None), raw.alternative
        same_a = chosen.post_left is a.post_left and chosen.post_right is a.post_right
        same_b = chosen.post_left is b.post_left and chosen.post_right is b.post_right
        return b if same_a else a if same_b else None

    def _new_goal_track(self, g: GoalMeasurement) -> _Track:
        c = self.config
        P = np.zeros((4, 4))
        P[:2, :2] = _measurement_cov(g.post_left, c.min_measurement_sigma)
        P[2:, 2:] = _measurement_cov(g.post_right, c.min_measurement_sigma)
        return _Track(x=np.concatenate([g.post_left.xy, g.post_right.xy]), P=P, confidence=g.confidence)

    def _kalman_goal(self, t: _Track, g: GoalMeasurement) -> float:
        """Update goal track ``t`` with ``g``'s posts; returns the normalised innovation squared per post."""
        c = self.config
        rows, zs, Rs = [], [], []
        for k, post in ((0, g.post_left), (2, g.post_right)):
            if post is None:
                continue
            H = np.zeros((2, 4))
            H[0, k] = H[1, k + 1] = 1.0
            rows.append(H)
            zs.append(post.xy)
            Rs.append(_measurement_cov(post, c.min_measurement_sigma))
        H = np.vstack(rows)
        z = np.concatenate(zs)
        Rm = np.zeros((len(z), len(z)))
        for i, r in enumerate(Rs):
            Rm[2 * i : 2 * i + 2, 2 * i : 2 * i + 2] = r
        S = H @ t.P @ H.T + Rm
        innov = z - H @ t.x
        S_inv = np.linalg.inv(S)
        K = t.P @ H.T @ S_inv
        t.x = t.x + K @ innov
        I_KH = np.eye(4) - K @ H
        t.P = _sym(I_KH @ t.P @ I_KH.T + K @ Rm @ K.T)
        t.age = 0.0
        t.seen_now = True
        t.hits += 1
        t.confidence = g.confidence
        return float(innov @ S_inv @ innov) / len(Rs)

    def _update_robots(self, robots: tuple[Percept, ...]) -> None:
        c = self.config
        unused = list(robots)
        # Greedy nearest-neighbour association, most certain pairs first.
        pairs = []
        for ti, t in enumerate(self._robots):
            for mi, m in enumerate(unused):
                S = t.P + _measurement_cov(m, c.min_measurement_sigma)
                inside, d2 = self._gated(m.xy - t.x, S)
                if inside:
                    pairs.append((d2, ti, mi))
        pairs.sort()
        used_t, used_m = set(), set()
        for _, ti, mi in pairs:
            if ti in used_t or mi in used_m:
                continue
            used_t.add(ti)
            used_m.add(mi)
            t, m = self._robots[ti], unused[mi]
            Rm = _measurement_cov(m, c.min_measurement_sigma)
            K = t.P @ np.linalg.inv(t.P + Rm)
            t.x = t.x + K @ (m.xy - t.x)
            I_K = np.eye(2) - K
            t.P = _sym(I_K @ t.P @ I_K.T + K @ Rm @ K.T)
            t.age = 0.0
            t.seen_now = True
            t.hits += 1
            t.confidence = m.confidence
        for mi, m in enumerate(unused):
            if mi in used_m:
                continue
            # A robot seen where another track sits but outside its gate replaces it (that track was wrong).
            self._robots = [t for t in self._robots if float(np.hypot(*(t.x - m.xy))) > c.robot_merge_distance]
            self._robots.append(
                _Track(x=m.xy.copy(), P=_measurement_cov(m, c.min_measurement_sigma), confidence=m.confidence)
            )
        if len(self._robots) > c.max_robot_tracks:
            self._robots.sort(key=lambda t: t.age)
            del self._robots[c.max_robot_tracks :]

    # --- output ----------------------------------------------------------------------------------------
    @staticmethod
    def _percept(xy: np.ndarray, P: np.ndarray, t: _Track) -> Percept:
        return Percept(
            x=float(xy[0]), y=float(xy[1]), cov=_sym(P).copy(), visible=t.seen_now, age=float(t.age),
            confidence=float(t.confidence),
        )

    def percepts(self) -> dict[str, Percept]:
        """The current estimate per observation slot (only slots measured since ``reset``)."""
        out: dict[str, Percept] = {}
        if self._ball is not None:
            out["ball"] = self._percept(self._ball.x[:2], self._ball.P[:2, :2], self._ball)
        if self._goal is not None:
            g = self._goal
            centre, cov = self._centre_of(g)
            out["goal_centre"] = self._percept(centre, cov, g)
            out["goal_post_left"] = self._percept(g.x[:2], g.P[:2, :2], g)
            out["goal_post_right"] = self._percept(g.x[2:], g.P[2:, 2:], g)
        if self._robots:
            nearest = min(self._robots, key=lambda t: float(np.hypot(*t.x)))
            out["robot"] = self._percept(nearest.x, nearest.P, nearest)
        return out

    @property
    def ball_velocity(self) -> np.ndarray | None:
        """Estimated ball velocity over the floor in the robot frame (m/s), or None before the ball is seen."""
        return None if self._ball is None else self._ball.x[2:].copy()

    @property
    def robot_tracks(self) -> list[Percept]:
        """All remembered other robots, nearest first."""
        ts = sorted(self._robots, key=lambda t: float(np.hypot(*t.x)))
        return [self._percept(t.x, t.P, t) for t in ts]


__all__ = ["Tracker", "TrackerConfig", "FrameMeasurements", "GoalMeasurement"]
