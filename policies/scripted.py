"""Scripted state-machine policies for the three Vision Blackout tasks.

They read only the observation vector (``perception.observation``), never the simulator, so the same
object drives the simulated robot and the real one: ``action = policy(observation)``, ``policy.reset()``
between trials, ``policy.info`` for debugging.

Frames and units: observation positions are in the robot frame (x forward, y left, m); angles in rad,
counter-clockwise; the clock is the observation's ``time_left`` (s). Two more frames are kept internally:

* the *start frame*: the robot's pose at reset, integrated from the odometry velocities (dead reckoning);
* the *attack frame*: origin at the field centre, x towards the target goal (the field frame when the
  target is the positive goal). The robot localises itself in it from the target-goal points mapped in
  the odometry frame (``policies.goal_map``; used once its std is below ``max_pose_sigma``); then it
  knows where the field lines and both defense areas are.

The ball is the policy's own estimate (carried by odometry): a new detection counts after two agreeing
frames, since the sensor reports occasional false positives.

States (``State``)
------------------
search      turn in place at ``search_omega`` for a full turn, looking for the ball (holding the ball: the
            goal, at ``hold_omega`` so that the dribbler keeps it);
explore     drive to the next exploration waypoint, then search again. Localised: a grid over the field,
            nearest unvisited point first, never near a defense area or a field line. Not localised: a
            star of out-and-back legs of growing length around the start point (the field's position is
            unknown, so every leg is a risk; going back to the start point is not);
localise    (scoring tasks) about to approach the ball without a pose, or with a pose too rough for a ball
            near a defense area: turn to the goal's mapped position (and drive towards it while it is
            farther than ``localise_distance``) and watch it until the pose is good enough (at most
            ``look_budget`` / ``precise_look_budget`` s per trial), since the defense areas are invisible
            until then;
approach    drive to the ball facing it, slowing down as it gets near; a ball far from the target goal (near
            the own defense area) from the goal side, or from the field's side beside that area; otherwise,
            localised, from a direction that keeps the robot out of the defense areas and inside the field;
capture     dribbler on, creep onto the ball with the flat front centred on it until the break-beam fires,
            then on for ``secure_time`` (slower before a line or defense area: ``secure_min_speed``);
hold        (GrabBall) stop with the ball on the dribbler;
carry       holding the ball, goal known: localised, move the ball to the kick spot (at most
            ``kick_distance`` from the goal, outside the defense area) while turning about the ball to face
            the aim point: the goal centre, or in ScoreDefendedGoal the middle of the wider gap between the
            defender and a post; not yet localised, dribble towards the seen goal;
kick        flat kick at ``kick_fraction`` of the maximum kick speed once aligned and settled;
follow      after the kick: stop and wait; if the trial goes on, look for the ball again.
"""

from __future__ import annotations

import math
from dataclasses import dataclass, fields
from dataclasses import field as dc_field
from enum import Enum
from typing import Any

import numpy as np

from perception.field import BALL, DIVISION_B, ROBOT, BallSpec, FieldGeometry, RobotSpec
from perception.observation import OBS_SIZE, Proprioception, SlotView, decode
from policies.goal_map import GOAL_POINTS, GoalMap, PoseFit
from ssl_blackout_env.action import CommandLimits, RobotCommand, action_to_command, command_to_action

TASK_NAMES: tuple[str, ...] = ("grab_ball", "empty_goal", "defended_goal")
_TASK_ALIASES: dict[str, str] = {
    "grab_ball": "grab_ball",
    "grabball": "grab_ball",
    "sslblackout/grabball_v0": "grab_ball",
    "empty_goal": "empty_goal",
    "score_empty_goal": "empty_goal",
    "scoreemptygoal": "empty_goal",
    "sslblackout/scoreemptygoal_v0": "empty_goal",
    "defended_goal": "defended_goal",
    "score_defended_goal": "defended_goal",
    "scoredefendedgoal": "defended_goal",
    "sslblackout/scoredefendedgoal_v0": "defended_goal",
}


def canonical_task(name: str) -> str:
    """``grab_ball`` / ``empty_goal`` / ``defended_goal`` from a task name, the env's task name or an env id."""
    key = str(name).strip().lower().replace("-", "_")
    try:
        return _TASK_ALIASES[key]
    except KeyError:
        raise ValueError(f"unknown task {name!r}; choose one of {list(TASK_NAMES)}") from None


class State(str, Enum):
    SEARCH = "search"
    EXPLORE = "explore"
    APPROACH = "approach"
    CAPTURE = "capture"
    HOLD = "hold"
    CARRY = "carry"
    KICK = "kick"
    FOLLOW = "follow"
    LOCALISE = "localise"


@dataclass(frozen=True)
class ScriptedParams:
    """Tuning of the scripted policies. Speeds in m/s, angular speeds in rad/s, accelerations in m/s^2,
    distances in m, angles in rad, times in s. ``field`` must be the field the robot plays on."""

    field: FieldGeometry = DIVISION_B
    limits: CommandLimits = dc_field(default_factory=CommandLimits)
    robot: RobotSpec = ROBOT
    ball: BallSpec = BALL
    camera_hfov: float = math.radians(53.0)
    """Horizontal field of view; a remembered ball inside it that is not seen is stale."""
    detection_range: float = 3.5

    search_omega: float = 3.5
    search_turn: float = 2.0 * math.pi + 0.3
    explore_speed: float = 1.8
    star_directions: int = 3
    star_legs: tuple[float, ...] = (1.5, 3.0, 4.5)
    """Blind exploration: out-and-back legs of these lengths in ``star_directions`` directions."""
    grid_spacing: float = 2.2
    """Localised exploration: spacing of the waypoint grid."""
    line_margin: float = 0.5
    """Localised: keep the robot this far inside the field lines."""
    defense_margin: float = 0.06
    """Localised: keep the robot's footprint this far from the defense areas."""
    pose_gate: float = 4.0
    """A goal-point measurement farther than this many stds (Mahalanobis) from its mapped estimate is
    rejected (a false detection) once the point has ``pose_gate_after`` measurements' worth of
    information; ``pose_reset_after`` rejections of one point in a row clear the map."""
    pose_gate_after: float = 4.0
    pose_reset_after: int = 8
    max_localise_distance: float = 3.5
    """Goal points farther than this are not mapped."""
    goal_sigma_floor: float = 0.2
    """Goal points count as at least this uncertain (m): the perception pipeline's tracker reports its own,
    smaller, filtered std, while its real error (the fitted noise model) is 0.14-0.35 m."""
    goal_lateral_ratio: float = 0.4
    """A goal point's std across the line of sight, as a fraction of its reported ``sigma`` (taken as the
    std along it): cameras measure bearings better than ranges."""
    map_forget_distance: float = 6.0
    map_forget_turn: float = 12.0
    """The goal map's information fades by exp(-(distance / map_forget_distance + turn / map_forget_turn))
    with the motion (m, rad), so that odometry drift does not pile up."""
    max_pose_sigma: float = 0.35
    """The pose is used (barriers, planning, kicking) only while its std is below this."""
    mirror_decay: float = 0.97
    mirror_margin: float = 4.0
    """See ``ScriptedPolicy._update_pose``: the mirrored goal reading takes over when its decayed count of
    contradictions with the field is this much lower."""
    look_budget: float = 3.0
    """Scoring tasks: at most this long per trial in ``localise`` (watching the goal before an approach)."""
    look_omega: float = 2.0
    """The turn rate limit (rad/s) in ``localise``."""
    precise_ball_distance: float = 0.5
    """Scoring tasks: a ball this near a defense area (m, by the pose estimate) needs a sharper pose: the
    robot's footprint must pass within centimetres of the area while the pose's error is ~``pose_sigma``."""
    precise_sigma: float = 0.2
    precise_enter_sigma: float = 0.3
    """Approaching such a ball with a pose std above ``precise_enter_sigma`` (m), the robot goes back to
    ``localise`` until the std is below ``precise_sigma`` (the gap keeps it from flip-flopping)."""
    precise_look_budget: float = 8.0
    """At most this long per trial in ``localise`` in all (s), counting the sharpening."""
    untrusted_own_area_distance: float = 0.3
    """A pose trusted from outside (``trust_pose``) counts as untrusted while the ball lies this near the
    own defense area (m, by the pose estimate): the pose, fixed from the far target goal, is roughest there
    and the robot's footprint must pass within centimetres of the area."""
    far_ball_distance: float = 2.8
    """Scoring tasks: a ball at least this far (m) from the mapped target goal (near the own defense area,
    where the goal gives the worst pose) is approached from the goal side, and from the outside of the
    field when it lies near a side of the own defense area (see ``_goal_side_target``)."""
    in_place_turn: float = math.radians(70.0)
    """Carrying a ball at least ``far_ball_distance`` from the aim point with an aim error above this, turn
    in place rather than about the ball (the footprint stays put instead of sweeping a half-circle round
    the ball, e.g. into the own defense area behind it)."""
    localise_distance: float = 2.0
    localise_speed: float = 1.0
    """In ``localise``, drive towards the mapped goal (facing it) until it is this near (m): far away, the
    goal's posts are too close together in the image to fix the heading, and a heading error moves the
    position on an arc round the goal."""
    ball_confirm_frames: int = 2
    """A newly seen ball is trusted after this many consecutive detections (false positives are single)."""
    known_ball_max_age: float = 0.5
    """Searching with no ball of its own, the policy takes the observation's remembered ball up to this age (s)."""
    pose_settle_measurements: int = 20
    pose_settle_omega: float = 0.8
    """Scoring tasks: the search turn slows to this while the goal is in view and the pose has fewer than
    ``pose_settle_measurements`` looks."""
    barrier_gain: float = 2.5
    """Localised: speed (m/s) allowed towards a field line or defense area per metre of clearance."""
    barrier_margin: float = 0.08
    line_margin_hard: float = 0.15
    """Localised: the barrier keeps the robot centre this far inside (field line + robot radius)."""
    max_uncertainty_margin: float = 0.2
    """Localised: the pose's std (up to this) is added to the margins of the barriers."""
    stuck_time: float = 1.0
    """After this long held still by the barriers while wanting to move, the uncertainty margin is dropped
    and the barrier margin shrinks to ``relaxed_margin`` (until the next capture)."""
    no_progress_time: float = 3.0
    """Approaching, the ball no nearer (by 5 cm) for this long: also relax the margins (the robot is
    dithering between barriers)."""
    distrust_time: float = 8.0
    """Approaching, the ball no nearer for this long (relaxed margins and all): the goal maps are cleared."""
    relaxed_margin: float = 0.02

    approach_speed: float = 2.2
    approach_decel: float = 2.0
    """Deceleration used to plan the approach speed, v <= sqrt(2 * decel * distance)."""
    heading_gain: float = 5.0
    max_omega: float = 5.0
    capture_distance: float = 0.2
    """Switch from approach to capture when the ball centre is this far beyond the dribbler face."""
    capture_bearing: float = math.radians(10.0)
    capture_speed: float = 0.5
    lateral_gain: float = 4.0
    standoff: float = 0.35
    """Localised: when the direct approach is not allowed, first go to a point this far behind the ball."""
    stale_time: float = 0.4
    secure_time: float = 0.2
    """Keep creeping forward this long after the break-beam fires (it sees the ball before contact)."""
    secure_min_speed: float = 0.3
    """That creep is limited like a barrier (by the pose, else the pose estimate; ``relaxed_margin``) but
    never below this speed (m/s) towards a line or defense area: a ball within a robot radius of an area
    needs the push to seat it, and at ``capture_speed`` the robot's own momentum carried it into the area."""
    hold_retry_time: float = 0.6
    """GrabBall: if the trial has not ended this long after stopping, creep onto the ball again."""

    hold_omega: float = 2.5
    hold_speed: float = 1.2
    hold_accel: float = 1.5
    carry_heading_gain: float = 4.0
    kick_distance_empty: float = 2.5
    kick_distance_defended: float = 2.0
    aim_tolerance: float = 0.08
    """Allowed miss (m) of the kick line at the aim point, before the window limit."""
    aim_window_fraction: float = 0.35
    """The kick line may deviate by at most this fraction of the open window's half-width."""
    settle_omega: float = 0.3
    settle_speed: float = 0.15
    kick_fraction: float = 1.0
    post_margin: float = 0.04
    defender_margin: float = 0.03
    min_gap: float = math.radians(3.0)
    narrow_gap_wait: float = 0.5
    """Settled at the kick spot with an open window narrower than ``min_gap``: kick anyway after this long."""
    follow_time: float = 1.2
    raw_goal_max_age: float = 15.0
    raw_stop_distance: float = 1.8
    """Not localised: dribble towards the seen goal until this close to it (m), then wait for the pose."""

    def __post_init__(self) -> None:
        for f in fields(self):
            v = getattr(self, f.name)
            if isinstance(v, (int, float)) and not isinstance(v, bool):
                if not math.isfinite(v) or v < 0:
                    raise ValueError(f"ScriptedParams.{f.name} must be a non-negative finite number, got {v!r}")
        if not isinstance(self.field, FieldGeometry):
            raise ValueError(f"ScriptedParams.field must be a FieldGeometry, got {type(self.field).__name__}")
        if not 0 < self.secure_min_speed <= self.capture_speed:
            raise ValueError(f"ScriptedParams.secure_min_speed must be in (0, capture_speed], "
                             f"got {self.secure_min_speed}")
        if not 0 < self.kick_fraction <= 1:
            raise ValueError(f"ScriptedParams.kick_fraction must be in (0, 1], got {self.kick_fraction}")
        if not 0 < self.camera_hfov < math.pi:
            raise ValueError(f"ScriptedParams.camera_hfov must be in (0, pi), got {self.camera_hfov}")
        for name in ("hold_omega", "max_omega", "search_omega"):
            if getattr(self, name) > self.limits.max_angular_speed:
                raise ValueError(f"ScriptedParams.{name} exceeds limits.max_angular_speed")
        for name in ("explore_speed", "approach_speed", "hold_speed"):
            if getattr(self, name) > self.limits.max_speed:
                raise ValueError(f"ScriptedParams.{name} exceeds limits.max_speed")
        if self.star_directions < 1 or not self.star_legs or any(not (L > 0) for L in self.star_legs):
            raise ValueError("ScriptedParams.star_directions must be >= 1 and star_legs positive lengths")
        if self.grid_spacing <= 0.2:
            raise ValueError("ScriptedParams.grid_spacing must exceed 0.2 m")

    @property
    def ball_offset(self) -> float:
        """Distance from the robot centre to the centre of a ball on the dribbler (m)."""
        return self.robot.front_distance + self.ball.radius


# ------------------------------------------------------------------------------------------- geometry
def wrap(angle: float) -> float:
    return math.atan2(math.sin(angle), math.cos(angle))


def _clip(v: float, lim: float) -> float:
    return max(-lim, min(lim, v))


@dataclass(frozen=True)
class Pose2D:
    """A pose (x, y, theta): m, m, rad."""

    x: float
    y: float
    theta: float

    def to_local(self, point) -> np.ndarray:
        """A point of the pose's parent frame (2,) in the pose's own frame."""
        c, s = math.cos(self.theta), math.sin(self.theta)
        dx, dy = float(point[0]) - self.x, float(point[1]) - self.y
        return np.array([c * dx + s * dy, -s * dx + c * dy])

    def to_parent(self, point) -> np.ndarray:
        """A point of the pose's own frame (2,) in the parent frame."""
        c, s = math.cos(self.theta), math.sin(self.theta)
        px, py = float(point[0]), float(point[1])
        return np.array([self.x + c * px - s * py, self.y + s * px + c * py])

    def vector_to_local(self, v) -> np.ndarray:
        c, s = math.cos(self.theta), math.sin(self.theta)
        return np.array([c * v[0] + s * v[1], -s * v[0] + c * v[1]])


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


def defense_rects(f: FieldGeometry, grow: float) -> list[tuple[float, float, float, float]]:
    """Both defense areas, the target's then the own, as (x_lo, x_hi, y_lo, y_hi) in the attack frame, grown
    by ``grow`` (m)."""
    hl, d, w = f.half_length, f.defense_depth, f.defense_width / 2
    return [
        (hl - d - grow, hl + grow, -w - grow, w + grow),
        (-hl - grow, -hl + d + grow, -w - grow, w + grow),
    ]


def _point_rect_distance(p, rect) -> float:
    x_lo, x_hi, y_lo, y_hi = rect
    dx = max(x_lo - p[0], 0.0, p[0] - x_hi)
    dy = max(y_lo - p[1], 0.0, p[1] - y_hi)
    return math.hypot(dx, dy)


def _segment_hits_rect(a, b, rect, samples: int = 24) -> bool:
    for t in np.linspace(0.0, 1.0, samples):
        p = (a[0] + t * (b[0] - a[0]), a[1] + t * (b[1] - a[1]))
        if _point_rect_distance(p, rect) == 0.0:
            return True
    return False


def open_gaps(
    posts: tuple[tuple[float, float], tuple[float, float]],
    defender: tuple[float, float] | None,
    origin: tuple[float, float],
    params: ScriptedParams,
) -> list[tuple[float, float]]:
    """Open angular intervals (low, high), rad, of directions from ``origin`` into the goal between the
    left post ``posts[0]``, the right post ``posts[1]`` and the defender's disc (any one frame; angles in
    that frame), each edge shrunk by the ball radius plus a margin. Empty when the goal is not open."""
    ox, oy = origin
    rb = params.ball.radius

    def bearing_halfwidth(p, radius: float) -> tuple[float, float]:
        d = max(math.hypot(p[0] - ox, p[1] - oy), 1e-6)
        return math.atan2(p[1] - oy, p[0] - ox), math.asin(min(1.0, radius / d))

    bl, hl = bearing_halfwidth(posts[0], rb + params.post_margin)
    br, hr = bearing_halfwidth(posts[1], rb + params.post_margin)
    lo = br + hr
    hi = lo + wrap(bl - hl - lo)  # the left post is counter-clockwise of the right one
    if hi <= lo:
        return []
    intervals = [(lo, hi)]
    if defender is not None:
        bd, hd = bearing_halfwidth(defender, params.robot.radius + rb + params.defender_margin)
        bd = lo + wrap(bd - lo)
        if bd + hd > lo and bd - hd < hi:
            intervals = [(a, b) for a, b in ((lo, bd - hd), (bd + hd, hi)) if b > a]
    return intervals


# ------------------------------------------------------------------------------------------- the policy
class ScriptedPolicy:
    """State machine for one task; callable: ``action = policy(observation)``.

    ``task`` is ``grab_ball``, ``empty_goal`` or ``defended_goal`` (or an alias / env id). The action is a
    float32 array (5,) in the layout of ``ssl_blackout_env.action``.
    """

    def __init__(self, task: str, params: ScriptedParams | None = None) -> None:
        self.task = canonical_task(task)
        self.params = params or ScriptedParams()
        if not isinstance(self.params, ScriptedParams):
            raise ValueError(f"params must be a ScriptedParams, got {type(self.params).__name__}")
        f = self.params.field
        g = f.goal_width / 2
        self._goal_refs = {"goal_centre": (f.half_length, 0.0), "goal_post_left": (f.half_length, g),
                           "goal_post_right": (f.half_length, -g)}  # attack frame
        self.reset()

    # ------------------------------------------------------------------ interface
    def reset(self) -> None:
        p = self.params
        self._state = State.SEARCH
        self._state_since = 0.0
        self._last_transition: tuple[str, str, str, float] | None = None
        self._t = 0.0
        self._prev_time_left: float | None = None
        self._prev_velocity: tuple[float, float, float] | None = None
        self._odom = Pose2D(0.0, 0.0, 0.0)  # start frame
        self._turned = 0.0
        self._ball_unseen_in_view = 0.0
        self._ball_track: np.ndarray | None = None
        self._ball_age = 0.0
        self._ball_hits = 0
        self._ball_candidate: np.ndarray | None = None
        self._star: list[tuple[float, float, bool]] = self._star_plan()
        self._scanned: list[np.ndarray] = []  # attack-frame points where a search turn was made
        self._waypoint: tuple[str, np.ndarray, bool] | None = None  # (frame, point, turn there)
        self._pose: Pose2D | None = None
        self._pose_est: Pose2D | None = None
        self._pose_fit: PoseFit | None = None
        self._goal_maps = [GoalMap(p.goal_lateral_ratio, p.map_forget_distance, p.map_forget_turn, p.pose_gate,
                                   p.pose_gate_after, p.pose_reset_after) for _ in range(2)]
        self._active = 0  # which goal map is believed: as read (0) or mirrored (1)
        self._inconsistency = np.zeros(2)
        self._pose_measurements = 0
        self._blocked_for = 0.0
        self._narrow_for = 0.0
        self._relaxed = False
        self._closest: tuple[float, float] | None = None  # (nearest gap to the ball, when) of this approach
        self._dt = 0.0
        self._approach_plan: dict | None = None
        self._aim: dict[str, float] | None = None
        self._kicks = 0
        self._look_time = 0.0
        self._pose_trusted = False
        self._search_dir = 1.0
        self._search_with_ball = False
        self._sensor_since: float | None = None

    @property
    def state(self) -> State:
        return self._state

    @property
    def info(self) -> dict[str, Any]:
        """State, time in it, the last transition (from, to, reason, time), clock (s since reset),
        localised pose (attack frame) if any, the current aim, the number of kicks, the pose's position std
        (m; None without a fit), the time spent in ``localise`` and whether the pose is trusted
        (``trust_pose``)."""
        return {
            "state": self._state.value,
            "state_since": self._state_since,
            "last_transition": self._last_transition,
            "time": self._t,
            "pose": None if self._pose is None else (self._pose.x, self._pose.y, self._pose.theta),
            "aim": self._aim,
            "kicks": self._kicks,
            "pose_sigma": None if self._pose_fit is None else float(self._pose_fit.position_sigma),
            "look_time": self._look_time,
            "pose_trusted": self._pose_trusted,
        }

    def trust_pose(self) -> bool:
        """Approach the ball with the pose the policy has, however rough, without (more) ``localise``: a
        decision taken from outside (``policies.residual``'s learned gate). Taken in approach or localise
        only and with a pose (returns whether it was): without one the robot would drive blind past the
        defense areas and lines. It holds until the state leaves approach / localise / capture, and counts
        for nothing while the ball lies within ``untrusted_own_area_distance`` of the own defense area."""
        if self._state not in (State.APPROACH, State.LOCALISE) or self._pose is None:
            return False
        self._pose_trusted = True
        return True

    def __call__(self, observation: np.ndarray) -> np.ndarray:
        return self.act(observation)

    def act(self, observation: np.ndarray) -> np.ndarray:
        obs = np.asarray(observation)
        if obs.shape != (OBS_SIZE,):
            raise ValueError(f"observation must have shape ({OBS_SIZE},), got {obs.shape}")
        slots, proprio = decode(obs)
        dt = self._advance_clock(proprio)
        self._dt = dt
        # The velocities are end-of-step readings; the motion over the step is their trapezoid mean
        # (exact under constant acceleration; the end readings alone bias the heading at every turn).
        prev = self._prev_velocity or (proprio.vx, proprio.vy, proprio.omega)
        self._prev_velocity = (proprio.vx, proprio.vy, proprio.omega)
        motion = Proprioception(0.5 * (prev[0] + proprio.vx), 0.5 * (prev[1] + proprio.vy),
                                0.5 * (prev[2] + proprio.omega), proprio.ball_sensor, proprio.time_left)
        self._integrate_odometry(motion, dt)
        self._update_pose(slots, motion, dt)
        self._update_ball_memory(slots, motion, dt)
        cmd = self._step(slots, proprio)
        if self._state is State.CAPTURE and proprio.ball_sensor:
            # The ball at the dribbler lies in the field and outside the defense areas, the robot centre
            # behind it: the push only needs to stay slow enough that the robot stops short of an area.
            cmd, _ = self._limit_to_barriers(cmd, self._pose or self._pose_est, margin=self.params.relaxed_margin,
                                             min_speed=self.params.secure_min_speed)
        else:
            cmd = self._safe(cmd)
        return command_to_action(cmd, self.params.limits)

    def _barriers(self, here: np.ndarray) -> list[tuple[np.ndarray, float]]:
        """(outward normal, clearance m) of each boundary the robot centre at attack-frame ``here`` must not
        cross: the field lines (+ robot radius - ``line_margin_hard``) and, in the scoring tasks, both
        defense areas grown by the robot radius; all moved in by the pose uncertainty."""
        p, f = self.params, self.params.field
        r = p.robot.radius
        extra = min(self.pose_sigma, p.max_uncertainty_margin)  # a less certain pose keeps farther off
        if self._relaxed:
            extra = 0.0  # was blocked for a while (a ball in a tight corner): accept the risk
        lim_x = f.half_length + r - p.line_margin_hard - extra
        lim_y = f.half_width + r - p.line_margin_hard - extra
        barriers = [(np.array([-1.0, 0.0]), lim_x - here[0]), (np.array([1.0, 0.0]), here[0] + lim_x),
                    (np.array([0.0, -1.0]), lim_y - here[1]), (np.array([0.0, 1.0]), here[1] + lim_y)]
        if self.task != "grab_ball":
            for rect in defense_rects(f, r + extra):
                x_lo, x_hi, y_lo, y_hi = rect
                nearest = np.array([min(max(here[0], x_lo), x_hi), min(max(here[1], y_lo), y_hi)])
                d = here - nearest
                dist = float(np.hypot(*d))
                if dist > 1e-9:
                    barriers.append((d / dist, dist))
                else:  # inside: push out through the nearest side
                    gaps = [(here[0] - x_lo, np.array([-1.0, 0.0])), (x_hi - here[0], np.array([1.0, 0.0])),
                            (here[1] - y_lo, np.array([0.0, -1.0])), (y_hi - here[1], np.array([0.0, 1.0]))]
                    depth, n = min(gaps, key=lambda g: g[0])
                    barriers.append((n, -depth))
        return barriers

    def _margins(self) -> tuple[float, float]:
        """(barrier margin, extra margin of a standing spot), m; smaller once the robot got stuck."""
        p = self.params
        return (p.relaxed_margin, 0.0) if self._relaxed else (p.barrier_margin, p.defense_margin)

    def _limit_to_barriers(self, cmd: RobotCommand, pose: Pose2D | None = None,
                           floor: RobotCommand | None = None, margin: float | None = None,
                           min_speed: float | None = None) -> tuple[RobotCommand, bool]:
        """``cmd`` with its velocity towards each barrier (``_barriers`` around ``pose``, default the
        localised pose) limited to ``barrier_gain`` x (clearance - ``margin``, default the barrier
        margin), so that the robot stops before its footprint crosses it, but never below the velocity
        towards it of ``floor`` nor (if given) below ``min_speed`` (m/s); and whether it was limited.
        Without a pose: ``cmd`` as it is."""
        pose = pose or self._pose
        if pose is None:
            return cmd, False
        p = self.params
        c, s = math.cos(pose.theta), math.sin(pose.theta)
        v = np.array([c * cmd.vx - s * cmd.vy, s * cmd.vx + c * cmd.vy])  # attack frame
        v_floor = None if floor is None else np.array([c * floor.vx - s * floor.vy, s * floor.vx + c * floor.vy])
        changed = False
        margin = self._margins()[0] if margin is None else margin
        for n, clearance in self._barriers(np.array([pose.x, pose.y])):
            if clearance > 1.0:
                continue
            towards = -float(v @ n)
            allowed = p.barrier_gain * (clearance - margin)
            if min_speed is not None:
                allowed = max(allowed, min_speed)
            if v_floor is not None:
                allowed = max(allowed, -float(v_floor @ n))
            if towards > allowed:
                v = v + (towards - allowed) * n
                changed = True
        if not changed:
            return cmd, False
        return RobotCommand(vx=float(c * v[0] + s * v[1]), vy=float(-s * v[0] + c * v[1]), omega=cmd.omega,
                            dribbler=cmd.dribbler, kick_speed=cmd.kick_speed), True

    def _safe(self, cmd: RobotCommand) -> RobotCommand:
        """``_limit_to_barriers``, and a robot that a barrier keeps from moving in approach, capture or
        explore for ``stuck_time`` relaxes its margins."""
        p = self.params
        limited, changed = self._limit_to_barriers(cmd)
        wanted = math.hypot(cmd.vx, cmd.vy)
        got = math.hypot(limited.vx, limited.vy)
        if changed and wanted > 0.2 and got < 0.1 and self._state in (State.APPROACH, State.CAPTURE, State.EXPLORE):
            self._blocked_for += self._dt
            if self._blocked_for > p.stuck_time:
                self._relaxed = True
        elif got > 0.2:
            self._blocked_for = 0.0
        return limited

    def shield(self, action: np.ndarray, own_action: np.ndarray) -> np.ndarray:
        """``action`` (e.g. ``own_action``, this policy's action, plus a learned correction) limited so
        that it drives the robot no faster towards a field line or (scoring tasks) a defense area than this
        policy's own limits allow (``_limit_to_barriers``) or than ``own_action`` does, whichever is more.
        By the localised pose, else by the pose estimate however uncertain (its std widens the margins).
        Call it after ``act`` on the same observation; it changes no state. Actions in the layout of
        ``ssl_blackout_env.action``; returns a new array."""
        out = np.array(action, dtype=np.float32, copy=True)
        limits = self.params.limits
        cmd, changed = self._limit_to_barriers(action_to_command(out, limits), self._pose or self._pose_est,
                                               action_to_command(own_action, limits))
        if changed:
            out[:3] = command_to_action(cmd, limits)[:3]
        return out

    def _update_pose(self, slots: dict[str, SlotView], proprio: Proprioception, dt: float) -> None:
        """Attack-frame pose from the goal points mapped in the odometry frame (``policies.goal_map``): every
        visible goal point within ``max_localise_distance`` is added to the map (false detections are
        gated), the map fades with the motion, and the pose is the map's fit to the goal geometry.

        A camera cannot always tell which post of an obliquely seen goal is the nearer one; a wrong guess
        mirrors the posts' ranges and with them the pose. So a second map takes the mirrored reading (the two
        posts' ranges swapped along their bearings), and the field decides: a hypothesis that puts the robot
        outside the field, a seen ball outside it or (task 3) the defender outside the defense area
        collects inconsistency (decaying by ``mirror_decay`` per frame); the other takes over when it has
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
        if fits[other] is not None and self._inconsistency[self._active] - self._inconsistency[other] > p.mirror_margin:
            self._active = other
            self._approach_plan = None
        fit = fits[self._active]
        self._pose_fit = fit
        self._pose_est = None if fit is None else Pose2D(fit.x, fit.y, fit.theta)
        self._pose = self._pose_est if fit is not None and fit.position_sigma <= p.max_pose_sigma else None

    @property
    def _goal_map(self) -> GoalMap:
        return self._goal_maps[self._active]

    def _field_inconsistency(self, pose: Pose2D, slots: dict[str, SlotView]) -> float:
        """How many of this frame's facts the attack-frame ``pose`` contradicts (0..3)."""
        f, r = self.params.field, self.params.robot.radius
        bad = 0.0
        if abs(pose.x) > f.half_length + r + 0.1 or abs(pose.y) > f.half_width + r + 0.1:
            bad += 1.0
        ball = slots["ball"]
        if ball.visible:
            b = pose.to_parent((ball.x, ball.y))
            if abs(b[0]) > f.half_length + 0.25 or abs(b[1]) > f.half_width + 0.25:
                bad += 1.0
        robot = slots["robot"]
        if self.task == "defended_goal" and robot.visible:
            d = pose.to_parent((robot.x, robot.y))
            if d[0] < f.half_length - f.defense_depth - 0.4 or abs(d[1]) > f.defense_width / 2 + 0.4:
                bad += 1.0
        return bad

    @property
    def pose_sigma(self) -> float:
        """Std (m) of the localised position; inf if none."""
        return float("inf") if self._pose_fit is None else self._pose_fit.position_sigma

    # ------------------------------------------------------------------ bookkeeping
    def _advance_clock(self, proprio: Proprioception) -> float:
        tl = proprio.time_left
        dt = 0.0 if self._prev_time_left is None else self._prev_time_left - tl
        if not 0.0 <= dt <= 1.0:  # time_left jumped: a new trial without reset, or a clamp
            dt = 0.0
        self._prev_time_left = tl
        self._t += dt
        return dt

    def _integrate_odometry(self, motion: Proprioception, dt: float) -> None:
        """Dead reckoning in the start frame (midpoint heading)."""
        self._turned += abs(motion.omega) * dt
        o = self._odom
        mid = o.theta + 0.5 * motion.omega * dt
        c, s = math.cos(mid), math.sin(mid)
        self._odom = Pose2D(
            o.x + (c * motion.vx - s * motion.vy) * dt,
            o.y + (s * motion.vx + c * motion.vy) * dt,
            wrap(o.theta + motion.omega * dt),
        )

    def _go(self, state: State, reason: str) -> None:
        if state is self._state:
            return
        self._last_transition = (self._state.value, state.value, reason, round(self._t, 3))
        self._state = state
        self._state_since = self._t
        if state not in (State.APPROACH, State.CAPTURE, State.LOCALISE):
            self._pose_trusted = False
        if state not in (State.APPROACH, State.CAPTURE):
            self._relaxed = False
            self._blocked_for = 0.0
            self._closest = None
        self._turned = 0.0
        if state is not State.CAPTURE:
            self._approach_plan = None
        if state is not State.CARRY:
            self._aim = None

    def _update_ball_memory(self, slots: dict[str, SlotView], proprio: Proprioception, dt: float) -> None:
        """Keep the policy's own estimate of the ball (robot frame, carried by odometry) and put it in
        ``slots["ball"]``. A detection is accepted when it agrees with the current estimate, or after
        ``ball_confirm_frames`` consecutive agreeing detections (a false positive is a single frame at a
        random spot, and it would otherwise replace the remembered ball); localised, a ball outside the
        field is rejected. An estimate that should be in view but is not seen for ``stale_time`` is
        forgotten (the ball moved, or the estimate drifted)."""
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
                f = p.field
                inside = abs(b[0]) < f.half_length + 0.3 and abs(b[1]) < f.half_width + 0.3
            agree_track = track is not None and float(np.hypot(*(xy - track))) < tol
            if inside and (agree_track or self._ball_hits >= p.ball_confirm_frames):
                track = xy
                self._ball_age = 0.0
                visible_now = True
                self._ball_unseen_in_view = 0.0
        else:
            self._ball_hits = 0
            self._ball_candidate = None
            if track is None and ball.known and ball.age <= p.known_ball_max_age and \
                    self._state in (State.SEARCH, State.EXPLORE):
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
            slots["ball"] = SlotView(False, False, 0.0, 0.0, 60.0, 5.0)
        else:
            slots["ball"] = SlotView(visible_now, True, float(track[0]), float(track[1]), self._ball_age, ball.sigma)

    def _ball_known(self, slots: dict[str, SlotView]) -> bool:
        return slots["ball"].known

    def _goal_known(self, slots: dict[str, SlotView]) -> bool:
        return self._pose is not None or self._raw_goal(slots) is not None

    # ------------------------------------------------------------------ the machine
    def _step(self, slots: dict[str, SlotView], proprio: Proprioception) -> RobotCommand:
        p = self.params
        holding = proprio.ball_sensor
        s = self._state
        if s is State.KICK:
            self._go(State.FOLLOW, "kicked")
            return RobotCommand()
        if s is State.FOLLOW:
            if self._t - self._state_since < p.follow_time:
                return RobotCommand()
            self._go(State.SEARCH, "no goal after the kick")
        s = self._state
        scoring = self.task != "grab_ball"
        if not holding:
            self._sensor_since = None
        elif self._sensor_since is None:
            self._sensor_since = self._t
        secured = holding and self._t - self._sensor_since >= p.secure_time
        if s is State.HOLD and self._t - self._state_since > p.hold_retry_time:
            self._go(State.CAPTURE, "not yet holding the ball")  # the break-beam fires before contact
            self._sensor_since = self._t
            secured = False
        s = self._state
        if holding and s in (State.APPROACH, State.SEARCH, State.EXPLORE) and not self._with_ball_search():
            self._go(State.CAPTURE, "ball at the dribbler")
        s = self._state
        if secured and s is State.CAPTURE:
            if not scoring:
                self._go(State.HOLD, "ball on the dribbler")
            elif self._goal_known(slots):
                self._go(State.CARRY, "ball on the dribbler, goal known")
            else:
                self._go(State.SEARCH, "ball on the dribbler, looking for the goal")
                self._search_with_ball = True
        elif not holding and (s in (State.HOLD, State.CARRY) or self._with_ball_search()):
            self._search_with_ball = False
            if not slots["ball"].visible:  # the remembered ball was the one on the dribbler: gone
                self._ball_track = None
                slots["ball"] = SlotView(False, False, 0.0, 0.0, 60.0, 5.0)
            self._go(State.APPROACH if self._ball_known(slots) else State.SEARCH, "ball lost from the dribbler")

        s = self._state
        with_ball = self._with_ball_search()
        if s in (State.SEARCH, State.EXPLORE):
            if with_ball and self._goal_known(slots):
                self._search_with_ball = False
                self._go(State.CARRY, "goal found")
            elif not with_ball and self._ball_known(slots) and not self._scanning(slots):
                self._go(State.APPROACH, "ball known")
        elif s in (State.APPROACH, State.CAPTURE, State.LOCALISE) and not self._ball_known(slots):
            self._go(State.SEARCH, "ball lost from sight")

        s = self._state
        trusted = self._pose_trusted and not self._ball_near_defense_area(slots, p.untrusted_own_area_distance,
                                                                          own_only=True)
        if s is State.APPROACH and scoring and self._mapped_goal() is not None and not trusted:
            if self._pose is None and self._look_time < p.look_budget:
                self._go(State.LOCALISE, "no pose: watch the goal before approaching")
            elif self._look_time < p.precise_look_budget and self.pose_sigma > p.precise_enter_sigma \
                    and self._ball_near_defense_area(slots):
                self._go(State.LOCALISE, "ball near a defense area: sharpen the pose before approaching")
        elif s is State.LOCALISE and trusted:
            self._go(State.APPROACH, "pose trusted (from outside)")
        elif s is State.LOCALISE:
            precise = self._ball_near_defense_area(slots)
            budget = p.precise_look_budget if precise else p.look_budget
            if self._pose is not None and (not precise or self.pose_sigma <= p.precise_sigma):
                self._go(State.APPROACH, "localised")
            elif self._look_time >= budget or self._mapped_goal() is None:
                self._go(State.APPROACH, "look budget spent, approaching without a" + (" sharp" if self._pose else "") + " pose")
        s = self._state
        if s is State.LOCALISE:
            self._look_time += self._dt
            return self._localise()
        if s is State.SEARCH:
            return self._search(slots, with_ball)
        if s is State.EXPLORE:
            return self._explore(slots, with_ball)
        if s is State.CAPTURE and holding:
            return RobotCommand(vx=p.capture_speed, dribbler=True)  # straight on until the ball is secured
        if s in (State.APPROACH, State.CAPTURE):
            return self._approach(slots)
        if s is State.HOLD:
            return RobotCommand(dribbler=True)
        return self._carry(slots, proprio)

    def _localise(self) -> RobotCommand:
        """Face the mapped goal and watch it; farther than ``localise_distance``, drive towards it."""
        p = self.params
        goal = self._mapped_goal()
        bearing = math.atan2(goal[1], goal[0])
        omega = _clip(p.heading_gain * bearing, p.look_omega)
        dist = float(np.hypot(*goal))
        if dist <= p.localise_distance:
            return RobotCommand(omega=omega)
        v = min(p.localise_speed, math.sqrt(2 * p.approach_decel * (dist - p.localise_distance)))
        v *= max(0.0, math.cos(bearing)) ** 2
        return RobotCommand(vx=v * goal[0] / dist, vy=v * goal[1] / dist, omega=omega)

    def _ball_near_defense_area(self, slots: dict[str, SlotView], distance: float | None = None,
                                own_only: bool = False) -> bool:
        """Scoring tasks: whether the known ball is within ``distance`` (default ``precise_ball_distance``)
        of a defense area (``own_only``: of the own one), by the pose estimate (used however uncertain;
        False without one)."""
        est = self._pose_est
        ball = slots["ball"]
        if est is None or not ball.known or self.task == "grab_ball":
            return False
        b = est.to_parent((ball.x, ball.y))
        distance = self.params.precise_ball_distance if distance is None else distance
        rects = defense_rects(self.params.field, 0.0)
        return any(_point_rect_distance(b, r) < distance for r in (rects[1:] if own_only else rects))

    def _mapped_goal(self) -> np.ndarray | None:
        """The target goal's centre (robot frame) from the goal map (the mean of the mapped posts if the
        centre is not mapped), or None."""
        o = self._odom
        est = self._goal_map.estimate("goal_centre")
        if est is not None:
            return o.to_local(est[0])
        posts = [self._goal_map.estimate(n) for n in ("goal_post_left", "goal_post_right")]
        posts = [e[0] for e in posts if e is not None]
        return None if not posts else o.to_local(np.mean(posts, axis=0))

    def _scanning(self, slots: dict[str, SlotView]) -> bool:
        """Scoring tasks: the first search turn continues after the ball is seen until the goal is known or
        the turn is complete, so that the robot knows where the defense areas are before it moves."""
        return (self.task != "grab_ball" and self._state is State.SEARCH and self._last_transition is None
                and self._pose is None and self._turned <= self.params.search_turn)

    def _with_ball_search(self) -> bool:
        return self._search_with_ball and self._state in (State.SEARCH, State.EXPLORE)

    # ------------------------------------------------------------------ search and explore
    def _search(self, slots: dict[str, SlotView], with_ball: bool) -> RobotCommand:
        p = self.params
        if self._turned > p.search_turn:
            if self._pose is not None:
                self._scanned.append(np.array([self._pose.x, self._pose.y]))
            self._search_dir = -self._search_dir
            self._go(State.EXPLORE, "full turn without finding the " + ("goal" if with_ball else "ball"))
            self._waypoint = None
            return self._explore(slots, with_ball)
        if with_ball:
            # In place, not about the ball: the footprint stays where it is (a defense area may be near).
            return RobotCommand(omega=self._search_dir * p.hold_omega, dribbler=True)
        omega = p.search_omega
        goal_in_view = any(slots[n].visible for n in ("goal_centre", "goal_post_left", "goal_post_right"))
        if self.task != "grab_ball" and goal_in_view and self._pose_measurements < p.pose_settle_measurements:
            omega = p.pose_settle_omega  # more looks at the goal: the pose estimate averages them
        return RobotCommand(omega=self._search_dir * omega)

    def _star_plan(self) -> list[tuple[float, float, bool]]:
        """Blind exploration waypoints in the start frame: (x, y, search turn there)."""
        p = self.params
        plan = []
        for length in p.star_legs:
            for k in range(p.star_directions):
                a = 2 * math.pi * (k + 0.5 * (len(plan) // (2 * p.star_directions) % 2)) / p.star_directions
                plan.append((length * math.cos(a), length * math.sin(a), True))
                plan.append((0.0, 0.0, False))
        return plan

    def _grid_waypoint(self) -> np.ndarray | None:
        """The nearest unscanned point of the exploration grid (attack frame), or None."""
        p, f = self.params, self.params.field
        pose = self._pose
        assert pose is not None
        mx = f.half_length - p.line_margin
        my = f.half_width - p.line_margin
        nx = max(2, math.ceil(2 * mx / p.grid_spacing))
        ny = max(2, math.ceil(2 * my / p.grid_spacing))
        xs = np.linspace(-mx, mx, nx + 1)
        ys = np.linspace(-my, my, ny + 1)
        rects = defense_rects(f, p.robot.radius + p.defense_margin + 0.3)
        best, best_d = None, float("inf")
        here = np.array([pose.x, pose.y])
        for x in xs:
            for y in ys:
                q = np.array([x, y])
                if any(_point_rect_distance(q, r) == 0.0 for r in rects):
                    continue
                if any(np.hypot(*(q - s)) < 0.6 * p.grid_spacing for s in self._scanned):
                    continue
                d = float(np.hypot(*(q - here)))
                if d < best_d:
                    best, best_d = q, d
        return best

    def _explore(self, slots: dict[str, SlotView], with_ball: bool) -> RobotCommand:
        p = self.params
        if self._pose is not None:
            if self._waypoint is None or self._waypoint[0] != "attack":
                q = self._grid_waypoint()
                if q is None:
                    self._scanned.clear()
                    q = self._grid_waypoint()
                if q is None:  # a field too small for the grid's margins: its centre
                    q = np.zeros(2)
                self._waypoint = ("attack", q, True)
            target = self._pose.to_local(self._waypoint[1])
        else:
            if self._waypoint is None or self._waypoint[0] != "start":
                if not self._star:
                    self._star = self._star_plan()
                x, y, turn = self._star.pop(0)
                self._waypoint = ("start", np.array([x, y]), turn)
            target = self._odom.to_local(self._waypoint[1])
        dist = float(np.hypot(*target))
        if dist < 0.15:
            turn = self._waypoint[2]
            self._waypoint = None
            if turn:
                self._go(State.SEARCH, "reached an exploration point")
                return RobotCommand(dribbler=with_ball)
            return self._explore(slots, with_ball)
        speed = p.hold_speed if with_ball else p.explore_speed
        return self._drive(target, speed, face=math.atan2(target[1], target[0]), with_ball=with_ball)

    # ------------------------------------------------------------------ motion primitives
    def _drive(self, target: np.ndarray, speed: float, face: float, with_ball: bool, decel: float | None = None,
               final_speed: float = 0.0) -> RobotCommand:
        """Move towards ``target`` (robot frame) at up to ``speed``, turning to the bearing ``face``;
        localised, around the defense areas. With the ball, the ball (not the centre) follows the path."""
        p = self.params
        target = self._avoid_defense_areas(target)
        dist = float(np.hypot(*target))
        decel = decel if decel is not None else (p.hold_accel if with_ball else p.approach_decel)
        v = min(speed, math.sqrt(2 * decel * dist) + final_speed)
        heading_error = wrap(face)
        omega_max = p.hold_omega if with_ball else p.max_omega
        omega = _clip((p.carry_heading_gain if with_ball else p.heading_gain) * heading_error, omega_max)
        v *= max(0.25, math.cos(heading_error)) if not with_ball else max(0.0, math.cos(heading_error)) ** 2
        ux, uy = (target / dist) if dist > 1e-6 else (0.0, 0.0)
        vx, vy = v * ux, v * uy
        if with_ball:
            vy -= omega * p.ball_offset  # turn about the ball
        return RobotCommand(vx=vx, vy=vy, omega=omega, dribbler=with_ball)

    def _avoid_defense_areas(self, target: np.ndarray) -> np.ndarray:
        """Localised: replace a target (robot frame) whose straight path crosses a grown defense area by a
        detour corner of that area."""
        pose = self._pose
        if pose is None or self.task == "grab_ball":  # only the scoring tasks forbid the defense areas
            return target
        p = self.params
        grow = p.robot.radius + (p.relaxed_margin if self._relaxed else p.defense_margin)
        here = (pose.x, pose.y)
        # Where the robot centre ends up: behind the ball by the dribbler offset.
        n = max(float(np.hypot(*target)), 1e-6)
        goal = pose.to_parent(np.asarray(target) * max(n - p.ball_offset, 0.0) / n)
        for rect in defense_rects(p.field, grow):
            if _point_rect_distance(goal, rect) == 0.0 and _point_rect_distance(here, rect) > 0.0:
                continue  # no detour reaches it; the barriers decide how near the robot may go
            if _point_rect_distance(here, rect) == 0.0:
                # Inside the grown area (odometry drift or a push): leave it the shortest way.
                x_lo, x_hi, y_lo, y_hi = rect
                exits = [(x_lo - 0.1, here[1]), (x_hi + 0.1, here[1]), (here[0], y_lo - 0.1), (here[0], y_hi + 0.1)]
                f = p.field
                inside = [e for e in exits if abs(e[0]) < f.half_length - 0.2 and abs(e[1]) < f.half_width - 0.2]
                exits = inside or exits
                best = min(exits, key=lambda e: math.hypot(e[0] - here[0], e[1] - here[1]))
                return pose.to_local(best)
            if _segment_hits_rect(here, goal, rect):
                x_lo, x_hi, y_lo, y_hi = rect
                m = 0.15
                front_x = x_lo - m if x_hi > 0 and x_lo > 0 else x_hi + m
                corners = [(front_x, y_lo - m), (front_x, y_hi + m)]
                best = min(corners, key=lambda c: math.hypot(c[0] - here[0], c[1] - here[1]) +
                           math.hypot(goal[0] - c[0], goal[1] - c[1]))
                return pose.to_local(best)
        return target

    def _orbit(self, omega: float) -> RobotCommand:
        """Turn about the ball on the dribbler (not the robot centre): vy = -omega * ball_offset."""
        return RobotCommand(vy=-omega * self.params.ball_offset, omega=omega, dribbler=True)

    # ------------------------------------------------------------------ approach and capture
    def _allowed_robot_spot(self, q) -> bool:
        """Localised: whether the robot centre may stand at attack-frame ``q``: every barrier at least
        ``barrier_margin + defense_margin`` away."""
        need = sum(self._margins())
        return all(clearance >= need for _, clearance in self._barriers(np.asarray(q, dtype=float)))

    def _approach_direction(self, slots: dict[str, SlotView]) -> tuple[np.ndarray, float] | None:
        """Localised: (unit approach direction in the robot frame, standoff distance) for which the capture
        spot and the standoff point behind the ball are allowed, nearest to the direct approach (longest
        standoff first); None for the direct approach (also when nothing is allowed)."""
        pose = self._pose
        if pose is None:
            return None
        p = self.params
        ball = slots["ball"]
        b = pose.to_parent((ball.x, ball.y))
        direct = math.atan2(ball.y, ball.x) + pose.theta
        for k in range(0, 13):
            for sign in ((1,) if k == 0 else (1, -1)):
                a = direct + sign * k * math.radians(15.0)
                u = np.array([math.cos(a), math.sin(a)])
                if not self._allowed_robot_spot(b - u * p.ball_offset):
                    continue
                for standoff in (p.standoff, 0.6 * p.standoff, 0.3 * p.standoff):
                    if self._allowed_robot_spot(b - u * (p.ball_offset + standoff)):
                        return None if k == 0 else (pose.vector_to_local(u), standoff)
        return None

    def _standoff_target(self, slots: dict[str, SlotView]) -> np.ndarray | None:
        """The standoff point (robot frame) to reach before the final approach, or None to approach the ball
        directly. A plan (attack frame) is kept until it is reached or the ball moves, so that the choice
        does not flip from step to step."""
        pose = self._pose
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
        the mapped goal: the robot takes the ball from the goal side, so that its footprint is never between
        the ball and the own defense area (which a pose fixed from the far goal places only to a few
        decimetres), and then turns in place towards the goal. When the pose estimate (however uncertain)
        puts the ball beside the own defense area (wider than its half-width less 0.1 m), the approach comes
        from the field's side, 60 deg from the goal direction, instead. The final approach is direct once the
        robot is in a 20 deg cone round that direction; from elsewhere it goes round the ball."""
        p = self.params
        goal = self._mapped_goal()
        ball = slots["ball"]
        if self.task == "grab_ball" or goal is None or not ball.known:
            return False, None
        b = np.array([ball.x, ball.y])
        to_goal = goal - b
        dist = float(np.hypot(*to_goal))
        if dist < p.far_ball_distance:
            return False, None
        u = to_goal / dist
        est = self._pose_est
        if est is not None:
            ba = est.to_parent(b)
            if abs(ba[1]) > p.field.defense_width / 2 - 0.1:
                out = np.array([0.5, 0.866 * math.copysign(1.0, ba[1])])  # attack frame
                u = est.vector_to_local(out)
        rel = -b  # the robot relative to the ball
        along = float(rel @ u)
        n = np.array([-u[1], u[0]])
        across = float(rel @ n)
        if along > p.ball_offset + 0.05 and abs(across) < math.tan(math.radians(20.0)) * along:
            return True, None
        if along < p.ball_offset + 0.1 and abs(across) < p.ball_offset + 0.2:
            side = 1.0 if across >= 0 else -1.0
            return True, b + n * side * (p.ball_offset + p.standoff)  # round the ball first
        return True, b + u * (p.ball_offset + p.standoff)

    def _approach(self, slots: dict[str, SlotView]) -> RobotCommand:
        p = self.params
        ball = slots["ball"]
        bearing = ball.bearing
        gap = ball.distance - p.ball_offset  # how far the ball centre is beyond its held position
        if self._closest is None or gap < self._closest[0] - 0.05:
            self._closest = (gap, self._t)
        elif self._t - self._closest[1] > p.distrust_time and self._pose_fit is not None:
            # Still held off the ball with relaxed margins: the pose itself must be wrong. Map the goal again.
            for gm in self._goal_maps:
                gm.clear()
            self._inconsistency[:] = 0.0
            self._pose = self._pose_est = self._pose_fit = None
            self._closest = (gap, self._t)
        elif self._t - self._closest[1] > p.no_progress_time:
            self._relaxed = True  # the barriers keep the robot from a ball in a tight spot: accept the risk
        if self._state is State.APPROACH:
            far, goal_side = self._goal_side_target(slots)
            standoff = goal_side if far else self._standoff_target(slots)
            if standoff is not None and gap > 0.1:
                # Go round to the standoff point first, facing the ball.
                return self._drive(standoff, p.approach_speed, face=bearing, with_ball=False)
            if gap < p.capture_distance and abs(bearing) < p.capture_bearing:
                self._go(State.CAPTURE, "close and facing the ball")
        elif gap > 2.5 * p.capture_distance or abs(bearing) > 3.0 * p.capture_bearing:
            self._go(State.APPROACH, "ball moved away from the dribbler")

        omega = _clip(p.heading_gain * bearing, p.max_omega)
        if self._state is State.CAPTURE:
            vy = _clip(p.lateral_gain * ball.y, 0.4)
            vx = p.capture_speed * max(0.0, math.cos(bearing))
            return RobotCommand(vx=vx, vy=vy, omega=omega, dribbler=True)
        # Planned to arrive at the capture distance at the capture speed.
        dist = max(gap - p.capture_distance, 0.0)
        speed = min(p.approach_speed, math.sqrt(2 * p.approach_decel * dist) + p.capture_speed)
        speed *= max(0.0, math.cos(bearing)) ** 2 if ball.distance < 1.0 else max(0.3, math.cos(bearing))
        target = self._avoid_defense_areas(np.array([ball.x, ball.y]))
        n = max(float(np.hypot(*target)), 1e-6)
        return RobotCommand(vx=speed * target[0] / n, vy=speed * target[1] / n, omega=omega,
                            dribbler=gap < 3 * p.capture_distance)

    # ------------------------------------------------------------------ with the ball
    def _aim_point(self, slots: dict[str, SlotView], from_attack: np.ndarray) -> tuple[np.ndarray, float]:
        """The aim point (attack frame) and the half-width (rad) of its open window, seen from
        ``from_attack`` (the ball's position, attack frame)."""
        p, f = self.params, self.params.field
        posts = ((f.half_length, f.goal_width / 2), (f.half_length, -f.goal_width / 2))
        defender = None
        if self.task == "defended_goal" and slots["robot"].known and self._pose is not None:
            d = self._pose.to_parent((slots["robot"].x, slots["robot"].y))
            defender = (float(d[0]), float(d[1]))
        gaps = open_gaps(posts, defender, (float(from_attack[0]), float(from_attack[1])), p)
        if not gaps:
            return np.array([f.half_length, 0.0]), 0.0
        lo, hi = max(gaps, key=lambda g: g[1] - g[0])
        mid = 0.5 * (lo + hi)
        dx = f.half_length - from_attack[0]
        dist = dx / max(math.cos(mid), 1e-3)
        return from_attack + dist * np.array([math.cos(mid), math.sin(mid)]), 0.5 * (hi - lo)

    def _kick_spot(self, slots: dict[str, SlotView], ball_attack: np.ndarray) -> np.ndarray:
        """Where to kick from (attack frame, ball position): the current ball position if it is within
        the kick distance and clear of the defense areas and the lines, else the nearest such point
        (task 3: on an arc that keeps the wider gap open)."""
        p, f = self.params, self.params.field
        kick_distance = p.kick_distance_defended if self.task == "defended_goal" else p.kick_distance_empty
        goal = np.array([f.half_length, 0.0])
        clearance = p.robot.radius + p.ball_offset + p.defense_margin + 0.1
        rects = defense_rects(f, clearance)

        def ok(q) -> bool:
            if abs(q[0]) > f.half_length - 0.3 or abs(q[1]) > f.half_width - 0.3:
                return False
            return all(_point_rect_distance(q, r) > 0.0 for r in rects)

        def score(q) -> float:
            _, half = self._aim_point(slots, q)
            move = float(np.hypot(*(q - ball_attack)))
            return half - 0.05 * move

        rel = ball_attack - goal
        r = float(np.hypot(*rel))
        if r <= kick_distance and ok(ball_attack):
            _, half = self._aim_point(slots, ball_attack)
            if half >= p.min_gap:
                return ball_attack
        angle0 = math.atan2(rel[1], rel[0])
        candidates = []
        for dist in (kick_distance, 0.8 * kick_distance, 0.65 * kick_distance):
            for k in range(-6, 7):
                a = angle0 + math.radians(10.0) * k
                if abs(wrap(a - math.pi)) > math.radians(70.0):
                    continue
                q = goal + dist * np.array([math.cos(a), math.sin(a)])
                if ok(q):
                    candidates.append(q)
        if not candidates:
            return ball_attack
        if self.task != "defended_goal":
            return min(candidates, key=lambda q: float(np.hypot(*(q - ball_attack))))
        return max(candidates, key=score)

    def _raw_goal(self, slots: dict[str, SlotView]) -> np.ndarray | None:
        """The target goal centre in the robot frame without localisation: from the goal map (its gate keeps
        false detections out), else from the goal slots themselves (the centre if known, else the mean of
        the known posts); None if none is known or all are stale."""
        mapped = self._mapped_goal()
        if mapped is not None:
            return mapped
        pts = [np.array([slots[n].x, slots[n].y]) for n in ("goal_centre",)
               if slots[n].known and slots[n].age < self.params.raw_goal_max_age]
        if not pts:
            pts = [np.array([slots[n].x, slots[n].y]) for n in ("goal_post_left", "goal_post_right")
                   if slots[n].known and slots[n].age < self.params.raw_goal_max_age]
        return None if not pts else np.mean(pts, axis=0)

    def _carry_towards(self, goal: np.ndarray, proprio: Proprioception) -> RobotCommand:
        """Not localised but the goal seen: dribble the ball towards it (turning in place to face it) until
        the robot is near enough to localise itself; the localised carry then takes over."""
        p = self.params
        to_goal = goal - np.array([p.ball_offset, 0.0])
        dist = float(np.hypot(*to_goal))
        aim_err = math.atan2(to_goal[1], to_goal[0])
        self._aim = {"error": aim_err, "window": 0.0, "distance": dist, "to_spot": max(dist - p.raw_stop_distance, 0.0)}
        omega = _clip(p.carry_heading_gain * aim_err, p.hold_omega)
        v = 0.0
        if dist > p.raw_stop_distance:
            v = min(p.hold_speed, math.sqrt(2 * p.hold_accel * (dist - p.raw_stop_distance))) * max(0.0, math.cos(aim_err)) ** 2
        # Towards the goal (not along the heading, which is still turning), and turning in place rather
        # than about the ball: unlocalised, a defense area or a line may be just beside the robot.
        ux, uy = to_goal / max(dist, 1e-6)
        est, f = self._pose_est, p.field
        if est is not None and est.x < -(f.half_length - f.defense_depth) + 0.1 \
                and abs(est.y) < f.defense_width / 2 + 0.4:
            # Beside the own defense area (by the pose estimate, however uncertain): the straight line to
            # the goal cuts the area's corner, so first along the area's side (the estimate's heading is
            # far better than its position there).
            ux, uy = est.vector_to_local((1.0, 0.0))
        return RobotCommand(vx=v * ux, vy=v * uy, omega=omega, dribbler=True)

    def _carry(self, slots: dict[str, SlotView], proprio: Proprioception) -> RobotCommand:
        p = self.params
        pose = self._pose
        if pose is None:
            goal = self._raw_goal(slots)
            if goal is None:
                self._search_with_ball = True
                self._go(State.SEARCH, "goal lost")
                return self._orbit(0.0)
            return self._carry_towards(goal, proprio)
        ball_attack = pose.to_parent((p.ball_offset, 0.0))
        spot = self._kick_spot(slots, ball_attack)
        aim, half = self._aim_point(slots, spot)
        aim_local = pose.to_local(aim)
        ball_local = np.array([p.ball_offset, 0.0])
        aim_err = math.atan2(aim_local[1], aim_local[0] - p.ball_offset)
        aim_dist = float(np.hypot(aim_local[0] - p.ball_offset, aim_local[1]))
        to_spot = pose.to_local(spot) - ball_local
        far = float(np.hypot(*to_spot))
        self._aim = {"error": aim_err, "window": half, "distance": aim_dist, "to_spot": far}
        speed = math.hypot(proprio.vx, proprio.vy)
        tol = min(math.atan2(p.aim_tolerance, aim_dist), p.aim_window_fraction * half) if half > 0 else 0.0
        tol = max(tol, math.radians(0.5))
        settled = far < 0.1 and abs(aim_err) < tol and abs(proprio.omega) < p.settle_omega and speed < p.settle_speed
        if settled and half < p.min_gap:
            self._narrow_for += self._dt  # the best spot found has a narrow gap only: kick after a while
        else:
            self._narrow_for = 0.0
        if settled and (half >= p.min_gap or (half > 0 and self._narrow_for > p.narrow_gap_wait)):
            self._go(State.KICK, f"aligned (error {math.degrees(aim_err):.1f} deg, window {math.degrees(half):.1f})")
            self._kicks += 1
            return RobotCommand(dribbler=True, kick_speed=p.kick_fraction * p.limits.max_kick_speed)
        if abs(aim_err) > p.in_place_turn and aim_dist >= p.far_ball_distance:
            return RobotCommand(omega=_clip(p.carry_heading_gain * aim_err, p.hold_omega), dribbler=True)
        if far < 0.1:
            omega = _clip(p.carry_heading_gain * aim_err, p.hold_omega)
            if abs(aim_err) < 4 * tol:
                omega = _clip(omega, 0.8)
            return self._orbit(omega)
        # Move the ball towards the kick spot, turning about it towards the aim.
        v = min(p.hold_speed, math.sqrt(2 * p.hold_accel * far))
        omega = _clip(p.carry_heading_gain * aim_err, p.hold_omega)
        ux, uy = to_spot / far
        return RobotCommand(vx=v * ux, vy=v * uy - omega * p.ball_offset, omega=omega, dribbler=True)


def make_scripted_policy(task_name: str, params: ScriptedParams | None = None) -> ScriptedPolicy:
    """The scripted policy for ``task_name`` (``grab_ball``, ``empty_goal``, ``defended_goal`` or an env id)."""
    return ScriptedPolicy(task_name, params)
