"""Tuning of the scripted policies: one frozen dataclass per part, nested in ``ScriptedParams``.

Speeds in m/s, angular speeds in rad/s, accelerations in m/s^2, distances in m, angles in rad, times in s.
Every number must be non-negative and finite; each part checks its own ranges, ``ScriptedParams`` the ranges
that tie parts together (speeds within the command limits)."""

from __future__ import annotations

import math
from dataclasses import dataclass, fields
from dataclasses import field as dc_field

from perception.action import CommandLimits
from perception.field import BALL, ROBOT, BallSpec, FieldGeometry, RobotSpec


def _check_numbers(obj) -> None:
    """Every int / float field of the dataclass ``obj`` is a non-negative finite number."""
    for f in fields(obj):
        v = getattr(obj, f.name)
        if isinstance(v, (int, float)) and not isinstance(v, bool):
            if not math.isfinite(v) or v < 0:
                raise ValueError(f"{type(obj).__name__}.{f.name} must be a non-negative finite number, got {v!r}")


@dataclass(frozen=True)
class EstimatorParams:
    """The policy's own estimates (``policies.scripted.estimator``): the ball memory and how the pose belief
    is used."""

    camera_hfov: float = math.radians(53.0)
    """Horizontal field of view; a remembered ball inside it that is not seen is stale."""
    detection_range: float = 3.5
    max_pose_sigma: float = 0.35
    """The pose is used (barriers, planning, kicking) only while the localiser calls it known and its
    position std is below this (m)."""
    jump_distance: float = 0.3
    jump_angle: float = math.radians(20.0)
    """A belief that moved this much (m, rad) more than the odometry in one step has switched to another
    hypothesis: plans made on the old one are dropped."""
    goal_check_stds: float = 3.0
    goal_check_sigma: float = 0.2
    goal_check_range: float = 4.0
    """The target goal's slots seen within ``goal_check_range`` (m) check the belief: they must lie within
    ``goal_check_stds`` of their stds (at least ``goal_check_sigma`` m each, mean over the points) of the
    target goal's points under the pose, else the pose counts as wrong; on a two-goal field, fitting under
    its mirror image instead, the mirror image is the pose."""
    hold_sigma: float = 0.1
    hold_steps: int = 10
    """A belief not known but within ``hold_sigma`` (m) that moved with the odometry for ``hold_steps``
    steps in a row counts as known (e.g. two sharp mirrored hypotheses of a two-goal field: the walls and
    both defense areas are the same under either)."""
    track_gate: float = 0.3
    track_gate_per_m: float = 0.1
    track_gate_angle: float = math.radians(20.0)
    track_max_travel: float = 8.0
    """A belief not known but sharp counts as the pose when its best hypothesis (or on a two-goal field its
    mirror image) lies within ``track_gate`` + ``track_gate_per_m`` x the travel (m) and ``track_gate_angle``
    (rad) of the last known pose carried by the odometry, for up to ``track_max_travel`` of travel (m; a
    radian turned counts 0.1 m)."""
    ball_confirm_frames: int = 2
    """A newly seen ball is trusted after this many consecutive detections (false positives are single)."""
    known_ball_max_age: float = 0.5
    """Searching with no ball of its own, the policy takes the observation's remembered ball up to this age (s)."""
    stale_time: float = 0.4
    """A remembered ball that should be in view but is not seen for this long is forgotten."""
    raw_goal_max_age: float = 15.0
    """Without a pose estimate: goal slots older than this do not count as the seen goal."""

    def __post_init__(self) -> None:
        _check_numbers(self)
        if not 0 < self.camera_hfov < math.pi:
            raise ValueError(f"EstimatorParams.camera_hfov must be in (0, pi), got {self.camera_hfov}")


@dataclass(frozen=True)
class ShieldParams:
    """The velocity barriers before the defense areas (scoring tasks; ``policies.scripted.shield``), and the
    margins of the spots the robot plans to stand on."""

    defense_margin: float = 0.06
    """Localised: keep the robot's footprint this far from the defense areas."""
    barrier_gain: float = 2.5
    """Localised: speed (m/s) allowed towards a defense area per metre of clearance."""
    barrier_margin: float = 0.08
    max_uncertainty_margin: float = 0.2
    """Localised: the pose's std (up to this) is added to the margins of the barriers."""
    stuck_time: float = 1.0
    """After this long held still by the barriers while wanting to move, the uncertainty margin is dropped
    and the barrier margin shrinks to ``relaxed_margin`` (until the next capture)."""
    relaxed_margin: float = 0.02
    secure_min_speed: float = 0.3
    """The creep after the break-beam fires is limited like a barrier (by the pose, else the pose estimate;
    ``relaxed_margin``) but never below this speed (m/s) towards a defense area: a ball within a
    robot radius of an area needs the push to seat it, and at ``capture_speed`` the robot's own momentum
    carried it into the area."""

    def __post_init__(self) -> None:
        _check_numbers(self)


@dataclass(frozen=True)
class MotionParams:
    """The motion primitives shared by the behaviours (``policies.scripted.motion``): driving to a point
    without and with the ball."""

    heading_gain: float = 5.0
    max_omega: float = 5.0
    approach_decel: float = 2.0
    """Deceleration used to plan the approach speed, v <= sqrt(2 * decel * distance)."""
    hold_omega: float = 2.5
    hold_speed: float = 1.2
    hold_accel: float = 1.5
    carry_heading_gain: float = 4.0

    def __post_init__(self) -> None:
        _check_numbers(self)


@dataclass(frozen=True)
class SearchParams:
    """Looking for the ball or the goal (``policies.scripted.search``)."""

    search_omega: float = 3.5
    search_turn: float = 2.0 * math.pi + 0.3
    explore_speed: float = 1.8
    star_directions: int = 3
    star_legs: tuple[float, ...] = (1.5, 3.0, 4.5)
    """Blind exploration: out-and-back legs of these lengths in ``star_directions`` directions."""
    coverage_cell: float = 0.5
    """Localised exploration: the cell size (m) of the grid of places looked at."""
    coverage_range: float = 2.8
    """A cell counts as looked at once a point of the camera's view cone up to this range (m) fell in it."""
    wall_margin: float = 0.35
    """Exploration waypoints keep the robot centre this far (m) inside the walls ..."""
    defense_clearance: float = 0.3
    """... and (scoring tasks) this far beyond its radius from the defense areas."""
    pose_settle_omega: float = 0.8
    """Scoring tasks: the search turn slows to this while the goal is in view and the pose is not known."""
    blocked_time: float = 0.7
    """Exploring: a waypoint the robot makes no headway to for this long (s; odometry speed under 0.05 m/s
    while it drives at more than 0.3 m/s: a wall is in the way) is given up."""

    def __post_init__(self) -> None:
        _check_numbers(self)
        if self.star_directions < 1 or not self.star_legs or any(not (L > 0) for L in self.star_legs):
            raise ValueError("SearchParams.star_directions must be >= 1 and star_legs positive lengths")
        if self.coverage_cell <= 0.1:
            raise ValueError("SearchParams.coverage_cell must exceed 0.1 m")


@dataclass(frozen=True)
class LocaliseParams:
    """When and how the scoring tasks stop to watch the goal before an approach (``localise``)."""

    look_budget: float = 3.0
    """At most this long per trial in ``localise`` (watching the goal before an approach)."""
    look_omega: float = 2.0
    """The turn rate limit (rad/s) in ``localise``."""
    precise_ball_distance: float = 0.5
    """A ball this near a defense area (m, by the pose estimate) needs a sharper pose: the robot's
    footprint must pass within centimetres of the area while the pose's error is ~``pose_sigma``."""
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
    localise_distance: float = 2.0
    localise_speed: float = 1.0
    """In ``localise``, drive towards the goal (facing it) until it is this near (m): far away, the
    goal's posts are too close together in the image to fix the heading, and a heading error moves the
    position on an arc round the goal."""

    def __post_init__(self) -> None:
        _check_numbers(self)


@dataclass(frozen=True)
class ApproachParams:
    """Approaching and capturing the ball (``policies.scripted.approach``)."""

    approach_speed: float = 2.2
    capture_distance: float = 0.2
    """Switch from approach to capture when the ball centre is this far beyond the dribbler face."""
    capture_bearing: float = math.radians(10.0)
    capture_speed: float = 0.5
    lateral_gain: float = 4.0
    standoff: float = 0.35
    """Localised: when the direct approach is not allowed, first go to a point this far behind the ball."""
    sidestep_distance: float = 0.6
    """No progress towards a ball nearer than this (m) that lies off the robot's centre line (against a
    wall the robot's side touches): go round to approach it at ``sidestep_angle`` more nearly facing the
    wall, without needing a pose."""
    sidestep_angle: float = math.radians(45.0)
    wall_tolerance: float = 0.005
    """Localised: a capture or standoff spot is reachable when the robot's disc there keeps this far (m) from
    the walls; a ball against a wall is taken from a direction that allows it (in a corner: the one that
    keeps the robot farthest from the walls, about the diagonal)."""
    far_ball_distance: float = 2.8
    """Scoring tasks: a ball at least this far (m) from the target goal (by the pose estimate; near the own defense area,
    where the goal gives the worst pose) is approached from the goal side, and from the outside of the
    field when it lies near a side of the own defense area (see ``Approach.goal_side_target``)."""
    no_progress_time: float = 3.0
    """Approaching, the ball no nearer (by 5 cm) for this long: relax the barriers' margins (the robot is
    dithering between barriers)."""
    secure_time: float = 0.2
    """Keep creeping forward this long after the break-beam fires (it sees the ball before contact)."""
    hold_retry_time: float = 0.6
    """GrabBall: if the trial has not ended this long after stopping, creep onto the ball again."""

    def __post_init__(self) -> None:
        _check_numbers(self)


@dataclass(frozen=True)
class CarryParams:
    """With the ball: to the kick spot, aim and kick (``policies.scripted.carry``)."""

    in_place_turn: float = math.radians(70.0)
    """Carrying a ball at least ``far_ball_distance`` from the aim point with an aim error above this, turn
    in place rather than about the ball (the footprint stays put instead of sweeping a half-circle round
    the ball, e.g. into the own defense area behind it)."""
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
    raw_stop_distance: float = 1.8
    """Not localised: dribble towards the seen goal until this close to it (m), then wait for the pose."""
    drag_clear: float = 0.25
    """A ball taken this near a wall (m; or behind a goal line) is first dragged out: the robot backs off
    straight with it ..."""
    drag_speed: float = 0.5
    """... at this speed (m/s) ..."""
    drag_time: float = 2.0
    """... until the ball is ``drag_clear`` + 0.1 m from the walls and in front of the goal lines, for at
    most this long (s)."""

    def __post_init__(self) -> None:
        _check_numbers(self)
        if not 0 < self.kick_fraction <= 1:
            raise ValueError(f"CarryParams.kick_fraction must be in (0, 1], got {self.kick_fraction}")


@dataclass(frozen=True)
class MoveParams:
    """MoveToPoint (``policies.scripted.move_to_point``): how to get to the target and stop there."""

    look_sigma: float = 0.1
    """Drive once the pose's position std (m) is at most this ..."""
    look_budget: float = 4.0
    """... or after watching the goal this long (s)."""
    look_omega: float = 2.0
    """Turn rate (rad/s) while looking for the goal."""
    look_known_time: float = 1.0
    """Drive only once the pose has been known this long (s), turning on the spot meanwhile: a pose known at
    once from a single view may be a wrong lock that more of the field's lines correct."""
    blocked_time: float = 1.0
    """Driving at more than 0.3 m/s while the odometry says under 0.05 m/s for this long (s): look again."""
    look_min_distance: float = 1.2
    """Nearer to the goal than this (m) the posts leave the image: back off while looking."""
    drive_speed: float = 1.5
    decel: float = 1.2
    """Planned braking (m/s^2), under the 3 m/s^2 the robot can do, so it stops where it means to."""
    final_gain: float = 2.0
    min_speed: float = 0.05
    """Near the target the speed is ``final_gain`` x distance + ``min_speed`` (m/s)."""
    arrive_distance: float = 0.01
    """At the target by the pose (m): settle."""
    settle_time: float = 2.0
    """Watch the goal this long (s) at the target before judging the pose ..."""
    settle_sigma: float = 0.05
    """... and until its std is at most this (m), at most ``settle_budget`` s."""
    settle_budget: float = 5.0
    correct_distance: float = 0.03
    """After settling, drive again if the target is farther than this (m) by the refined pose ..."""
    max_corrections: int = 3
    """... at most this many times."""
    face_tolerance: float = 0.05
    """Heading error (rad) to the goal that needs no turn (a turn counts as moving for the rules' end)."""

    def __post_init__(self) -> None:
        _check_numbers(self)


@dataclass(frozen=True)
class ScriptedParams:
    """Tuning of the scripted policies, one part per job. ``field`` must be the field the robot plays on
    (required: a default would plan silently against another field's lines and defense areas)."""

    field: FieldGeometry
    limits: CommandLimits = dc_field(default_factory=CommandLimits)
    robot: RobotSpec = ROBOT
    ball: BallSpec = BALL
    estimator: EstimatorParams = dc_field(default_factory=EstimatorParams)
    shield: ShieldParams = dc_field(default_factory=ShieldParams)
    motion: MotionParams = dc_field(default_factory=MotionParams)
    search: SearchParams = dc_field(default_factory=SearchParams)
    localise: LocaliseParams = dc_field(default_factory=LocaliseParams)
    approach: ApproachParams = dc_field(default_factory=ApproachParams)
    carry: CarryParams = dc_field(default_factory=CarryParams)
    move: MoveParams = dc_field(default_factory=MoveParams)

    def __post_init__(self) -> None:
        if not isinstance(self.field, FieldGeometry):
            raise ValueError(f"ScriptedParams.field must be a FieldGeometry, got {type(self.field).__name__}")
        for name, kind in (("estimator", EstimatorParams), ("shield", ShieldParams), ("motion", MotionParams),
                           ("search", SearchParams), ("localise", LocaliseParams), ("approach", ApproachParams),
                           ("carry", CarryParams), ("move", MoveParams)):
            if not isinstance(getattr(self, name), kind):
                raise ValueError(f"ScriptedParams.{name} must be a {kind.__name__}, "
                                 f"got {type(getattr(self, name)).__name__}")
        if not 0 < self.shield.secure_min_speed <= self.approach.capture_speed:
            raise ValueError(f"ScriptedParams.shield.secure_min_speed must be in (0, approach.capture_speed], "
                             f"got {self.shield.secure_min_speed}")
        for part, name in (("motion", "hold_omega"), ("motion", "max_omega"), ("search", "search_omega")):
            if getattr(getattr(self, part), name) > self.limits.max_angular_speed:
                raise ValueError(f"ScriptedParams.{part}.{name} exceeds limits.max_angular_speed")
        for part, name in (("search", "explore_speed"), ("approach", "approach_speed"), ("motion", "hold_speed")):
            if getattr(getattr(self, part), name) > self.limits.max_speed:
                raise ValueError(f"ScriptedParams.{part}.{name} exceeds limits.max_speed")

    @property
    def ball_offset(self) -> float:
        """Distance from the robot centre to the centre of a ball on the dribbler (m)."""
        return self.robot.front_distance + self.ball.radius
