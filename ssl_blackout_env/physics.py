"""The 2-D physics world (pymunk 7): one driven robot, the ball, static robots and the walls.

Field frame (see ``perception.field``): x towards the positive goal, y left, metres, radians.

* The robot is a dynamic body pulled by a kinematic *control body* through a pivot joint and a gear
  joint with ``max_bias = 0`` (pymunk's "tank" example): the control body carries the commanded
  velocity, the joints transmit it with bounded force, so walls, the ball and other robots push back.
  The commanded velocity is ramped in the field frame at ``max_acceleration`` (and the angular velocity at
  ``max_angular_acceleration``) once per substep.
* The free ball follows the two-phase ``perception.ball_model.BallModel`` (slides at ``a_slide`` down to
  ``k_switch`` of its kick speed, then rolls at ``a_roll``; stops at zero, never reverses). Before each
  substep its pymunk velocity is set to the substep's *mean* velocity of the closed form, so a free ball
  lands exactly on the closed form at every substep, whatever ``physics_hz``; after the substep, a
  velocity that differs from the one set means a contact: the new velocity is the contact's, and a
  contact that changed it by more than ``hard_hit_speed`` starts a new sliding phase (a struck ball
  slides), a gentler one (a push) leaves the phase as it was. A ball released from the dribbler rolls.
* Contacts: restitution ball-robot ``ball_robot_restitution``, ball-wall ``ball_wall_restitution``,
  ball-goal wall ``ball_goal_restitution`` (ER-Force's simulator), set per pair in the collision callbacks.
* The dribbler: when it is on and the ball touches the flat front face (contact within the chord) at a
  relative speed below ``dribbler_capture_speed``, the ball is pinned to the front by a pivot joint; it is
  released when the dribbler goes off, when the robot turns faster than ``dribbler_release_omega``, when
  the dribbler's lateral acceleration over a control step exceeds ``dribbler_max_lateral_acceleration``,
  or by a kick.
* The flat kick: only with the ball on the dribbler; the ball leaves with the velocity of the dribbler
  point (the robot's motion) plus ``min(command, max_kick_speed)`` along the heading, the total capped at
  the rule's 6.5 m/s, and slides first.
* Substeps: ``physics_hz / control_hz`` per control step, refined so that the ball never moves more than
  ``max_ball_travel`` in one substep (no tunnelling through the 0.02 m goal walls even at 6.5 m/s).

Deterministic: fixed solver settings, no randomness at all (the env places things with its own rng),
and the pymunk space is rebuilt at every ``reset`` so nothing carries over between episodes.
"""

from __future__ import annotations

import math
from dataclasses import dataclass, fields

import pymunk

# pymunk's cffi binding of Chipmunk: the hot loop calls it directly, skipping pymunk's Python wrappers.
from pymunk._chipmunk import lib as _cp

from perception.action import RULE_MAX_KICK_SPEED, RobotCommand
from perception.ball_model import BallModel
from perception.field import BALL, ROBOT, BallSpec, FieldGeometry, RobotSpec

ROBOT_TYPE = 1
BALL_TYPE = 2
WALL_TYPE = 3
OBSTACLE_TYPE = 4
GOAL_WALL_TYPE = 5

_HELD_GROUP = 1  # shape-filter group of the robot and of the ball while it is held (no self-collision)


@dataclass(frozen=True)
class PhysicsConfig:
    """Physical parameters (SI units). All values are validated. Sources and reasoning: docs/env.md."""

    physics_hz: float = 120.0
    """Base substep rate (Hz); rounded to a whole number of substeps per control step."""
    max_acceleration: float = 3.0
    """Ramp limit of the commanded linear velocity (m/s^2), field frame."""
    max_angular_acceleration: float = 40.0
    """Ramp limit of the commanded angular velocity (rad/s^2)."""
    ball: BallModel = BallModel()
    """Two-phase deceleration of the free ball (TIGERs Mannheim's measured parameters by default)."""
    hard_hit_speed: float = 0.5
    """A contact that changes the ball's velocity by more than this (m/s) in one substep makes it slide."""
    drive_force: float = 20.0
    """Largest force (N) the drive applies to follow the control body (pivot joint ``max_force``)."""
    drive_torque: float = 5.0
    """Largest torque (N m) of the drive (gear joint ``max_force``)."""
    dribbler_release_omega: float = 5.0
    """The held ball is lost when the robot turns faster than this (rad/s)."""
    dribbler_capture_speed: float = 1.5
    """The dribbler captures a ball only below this speed (m/s) relative to the dribbler; faster ones bounce."""
    dribbler_max_lateral_acceleration: float = 8.0
    """The held ball is lost when the dribbler accelerates sideways faster than this (m/s^2, control-step mean)."""
    dribbler_capture_margin: float = 0.004
    """How far (m) the ball centre may lie beyond the touching distance and still count as on the face."""
    max_kick_speed: float = RULE_MAX_KICK_SPEED
    """Cap of the kicker's own speed (m/s); with the robot's motion added the ball is capped at the rule's 6.5."""
    kick_recapture_delay: float = 0.1
    """After a kick the dribbler cannot capture the ball for this long (s)."""
    max_ball_travel: float = 0.02
    """Largest ball travel (m) in one substep; faster balls get extra substeps."""
    ball_robot_restitution: float = 0.6
    """Restitution of the ball on robots (ER-Force's simulator, measured)."""
    ball_wall_restitution: float = 0.3
    """Restitution of the ball on the boundary wall (ER-Force's simulator)."""
    ball_goal_restitution: float = 0.1
    """Restitution of the ball on the goal walls (ER-Force's simulator: the goal's back wall)."""
    ball_robot_friction: float = 0.06
    """Friction coefficient ball-robot (no published figure; a parameter)."""
    ball_wall_friction: float = 0.2
    """Friction coefficient ball-wall and ball-goal wall (no published figure; a parameter)."""
    robot_elasticity: float = 0.1
    """Restitution of robots on the walls and on other robots (pymunk multiplies the shapes' values)."""
    robot_friction: float = 0.3
    """Friction coefficient of robots on the walls."""
    iterations: int = 10
    """Constraint-solver iterations per substep."""

    def __post_init__(self) -> None:
        for f in fields(self):
            v = getattr(self, f.name)
            if f.name == "iterations":
                if not (isinstance(v, int) and v >= 1):
                    raise ValueError(f"PhysicsConfig.iterations must be a positive integer, got {v!r}")
                continue
            if f.name == "ball":
                if not isinstance(v, BallModel):
                    raise ValueError(f"PhysicsConfig.ball must be a BallModel, got {type(v).__name__}")
                continue
            if isinstance(v, bool) or not (isinstance(v, (int, float)) and math.isfinite(v)):
                raise ValueError(f"PhysicsConfig.{f.name} must be a finite number, got {v!r}")
            if f.name in _UNIT_INTERVAL and not 0 <= v <= 1:
                raise ValueError(f"PhysicsConfig.{f.name} must lie in [0, 1], got {v!r}")
            if f.name in _NON_NEGATIVE:
                if v < 0:
                    raise ValueError(f"PhysicsConfig.{f.name} must not be negative, got {v!r}")
            elif v <= 0:
                raise ValueError(f"PhysicsConfig.{f.name} must be positive, got {v!r}")
        if self.max_kick_speed > RULE_MAX_KICK_SPEED:
            raise ValueError(f"PhysicsConfig.max_kick_speed {self.max_kick_speed} exceeds the rule limit of 6.5 m/s")
        if not 30.0 <= self.physics_hz <= 5000.0:
            raise ValueError(f"PhysicsConfig.physics_hz must be within [30, 5000], got {self.physics_hz}")


_UNIT_INTERVAL = ("ball_robot_restitution", "ball_wall_restitution", "ball_goal_restitution", "robot_elasticity")
_NON_NEGATIVE = _UNIT_INTERVAL + ("ball_robot_friction", "ball_wall_friction", "robot_friction",
                                  "kick_recapture_delay", "dribbler_capture_margin")


class World:
    """The pymunk world of one trial. Call ``reset`` before ``step``.

    State is exposed as plain floats (field frame) after every ``step``/``reset``: ``robot_x``,
    ``robot_y``, ``robot_theta``, ``robot_vx``, ``robot_vy``, ``robot_omega``, ``ball_x``, ``ball_y``,
    ``ball_vx``, ``ball_vy``, ``ball_held``, ``ball_sliding``; events of the last control step:
    ``touched_step`` (any robot-ball contact), ``captured_step`` (the dribbler took the ball), ``kicked_step``.
    """

    def __init__(
        self,
        field: FieldGeometry,
        config: PhysicsConfig | None = None,
        robot_spec: RobotSpec = ROBOT,
        ball_spec: BallSpec = BALL,
    ) -> None:
        self.field = field
        self.config = config or PhysicsConfig()
        self.robot_spec = robot_spec
        self.ball_spec = ball_spec
        self._outline = [tuple(map(float, p)) for p in robot_spec.outline()]
        fd = robot_spec.front_distance
        self._front = fd
        self._half_chord = robot_spec.dribbler_chord / 2
        self._hold_dist = fd + ball_spec.radius
        self._touch_dist = fd + ball_spec.radius + self.config.dribbler_capture_margin
        self._contact_dist = robot_spec.radius + ball_spec.radius
        self.obstacles: tuple[tuple[float, float, float], ...] = ()
        self.space: pymunk.Space | None = None
        self._init_state()

    # --- construction --------------------------------------------------------------------------------
    def _init_state(self) -> None:
        self.robot_x = self.robot_y = self.robot_theta = 0.0
        self.robot_vx = self.robot_vy = self.robot_omega = 0.0
        self.ball_x = self.ball_y = self.ball_vx = self.ball_vy = 0.0
        self.ball_held = False
        self.dribbler_on = False
        self.touched_step = False
        self.captured_step = False
        self.kicked_step = False
        self.time = 0.0
        self._cmd_vx = self._cmd_vy = self._cmd_omega = 0.0  # ramped field-frame control velocity
        self._no_capture_until = -1.0
        self._touch_flag = False
        self._switch_speed = math.inf  # the free ball slides while faster than this (inf: rolling)
        self._lat_vx = self._lat_vy = 0.0  # held ball's velocity at the start of the step (lateral acceleration)

    def _build(self) -> None:
        cfg = self.config
        space = pymunk.Space()
        if hasattr(space, "solver_mode"):  # pymunk >= 7: pin the solver instead of AUTO
            space.solver_mode = type(space.solver_mode)["BASELINE"]
        space.iterations = cfg.iterations
        space.gravity = (0.0, 0.0)
        space.damping = 1.0
        space.sleep_time_threshold = float("inf")
        space.collision_slop = 0.0005
        space.collision_bias = pow(1.0 - 0.3, 120.0)
        space.collision_persistence = 3
        static = space.static_body
        self._add_walls(space, static)

        rs = self.robot_spec
        moment = pymunk.moment_for_poly(rs.mass, self._outline)
        robot = pymunk.Body(rs.mass, moment)
        robot_shape = pymunk.Poly(robot, self._outline)
        robot_shape.collision_type = ROBOT_TYPE
        robot_shape.elasticity = cfg.robot_elasticity
        robot_shape.friction = cfg.robot_friction
        robot_shape.filter = pymunk.ShapeFilter(group=_HELD_GROUP)
        control = pymunk.Body(body_type=pymunk.Body.KINEMATIC)
        pivot = pymunk.PivotJoint(control, robot, (0.0, 0.0), (0.0, 0.0))
        pivot.max_bias = 0.0
        pivot.max_force = cfg.drive_force
        gear = pymunk.GearJoint(control, robot, 0.0, 1.0)
        gear.max_bias = 0.0
        gear.max_force = cfg.drive_torque
        space.add(robot, robot_shape, control, pivot, gear)

        bs = self.ball_spec
        ball = pymunk.Body(bs.mass, pymunk.moment_for_circle(bs.mass, 0.0, bs.radius))
        ball_shape = pymunk.Circle(ball, bs.radius)
        ball_shape.collision_type = BALL_TYPE
        # Walls have elasticity and friction 1 (pymunk multiplies the two shapes' values); the ball's
        # contacts with robots and goal walls get their own values in the collision callbacks.
        ball_shape.elasticity = cfg.ball_wall_restitution
        ball_shape.friction = cfg.ball_wall_friction
        space.add(ball, ball_shape)

        for ox, oy, oth in self.obstacles:
            body = pymunk.Body(body_type=pymunk.Body.STATIC)
            body.position = (ox, oy)
            body.angle = oth
            shape = pymunk.Poly(body, self._outline)
            shape.collision_type = OBSTACLE_TYPE
            shape.elasticity = cfg.robot_elasticity
            shape.friction = cfg.robot_friction
            space.add(body, shape)

        space.on_collision(ROBOT_TYPE, BALL_TYPE, pre_solve=self._on_robot_ball)
        space.on_collision(OBSTACLE_TYPE, BALL_TYPE, pre_solve=self._on_obstacle_ball)
        space.on_collision(GOAL_WALL_TYPE, BALL_TYPE, pre_solve=self._on_goal_wall_ball)
        self.space = space
        self._robot, self._robot_shape, self._control = robot, robot_shape, control
        self._ball, self._ball_shape = ball, ball_shape
        self._hold_joint: pymunk.PivotJoint | None = None
        self._free_filter = ball_shape.filter
        self._held_filter = pymunk.ShapeFilter(group=_HELD_GROUP)

    def _add_walls(self, space: pymunk.Space, static: pymunk.Body) -> None:
        f = self.field
        # Boundary: four thick boxes whose inner faces are the boundary wall's inner face (on a half field
        # the wall behind the halfway line too); the goals' walls only where the field has a goal.
        (hx, hy), (lx, _) = f.boundary()[:2].tolist()
        t = 0.5
        boxes = [
            ((hx, -hy - t), (hx + t, -hy - t), (hx + t, hy + t), (hx, hy + t)),
            ((lx - t, -hy - t), (lx, -hy - t), (lx, hy + t), (lx - t, hy + t)),
            ((lx, hy), (hx, hy), (hx, hy + t), (lx, hy + t)),
            ((lx, -hy - t), (hx, -hy - t), (hx, -hy), (lx, -hy)),
        ]
        r = f.wall_thickness / 2
        for side in f.goal_sides:
            for a, b in f.goal_walls(side):
                ax, ay, bx, by = float(a[0]), float(a[1]), float(b[0]), float(b[1])
                seg = pymunk.Segment(static, (ax, ay), (bx, by), r)
                seg.collision_type = GOAL_WALL_TYPE
                seg.elasticity = 1.0
                seg.friction = 1.0
                space.add(seg)
        for verts in boxes:
            shape = pymunk.Poly(static, verts)
            shape.collision_type = WALL_TYPE
            shape.elasticity = 1.0
            shape.friction = 1.0
            space.add(shape)

    def _on_robot_ball(self, arbiter: pymunk.Arbiter, space: pymunk.Space, data) -> None:
        self._touch_flag = True
        arbiter.restitution = self.config.ball_robot_restitution
        arbiter.friction = self.config.ball_robot_friction

    def _on_obstacle_ball(self, arbiter: pymunk.Arbiter, space: pymunk.Space, data) -> None:
        arbiter.restitution = self.config.ball_robot_restitution
        arbiter.friction = self.config.ball_robot_friction

    def _on_goal_wall_ball(self, arbiter: pymunk.Arbiter, space: pymunk.Space, data) -> None:
        arbiter.restitution = self.config.ball_goal_restitution

    # --- episode ---------------------------------------------------------------------------------------
    def reset(
        self,
        robot_pose: tuple[float, float, float],
        ball_xy: tuple[float, float],
        obstacles: tuple[tuple[float, float, float], ...] = (),
        ball_velocity: tuple[float, float] = (0.0, 0.0),
        robot_velocity: tuple[float, float, float] = (0.0, 0.0, 0.0),
        ball_rolling: bool = False,
    ) -> None:
        """Rebuild the space with the robot at ``robot_pose`` (x, y, theta), the ball at ``ball_xy``,
        static robots at ``obstacles`` (x, y, theta each); velocities in the field frame. A moving ball
        slides first as if just kicked, or rolls with ``ball_rolling``."""
        values = [*robot_pose, *ball_xy, *ball_velocity, *robot_velocity]
        if len(robot_pose) != 3 or len(ball_xy) != 2 or not all(math.isfinite(float(v)) for v in values):
            raise ValueError(f"World.reset needs finite robot_pose (x, y, theta) and ball_xy (x, y), got {robot_pose}, {ball_xy}")
        self.obstacles = tuple((float(o[0]), float(o[1]), float(o[2])) for o in obstacles)
        self._init_state()
        self._build()
        self._robot.position = (float(robot_pose[0]), float(robot_pose[1]))
        self._robot.angle = float(robot_pose[2])
        self._robot.velocity = (float(robot_velocity[0]), float(robot_velocity[1]))
        self._robot.angular_velocity = float(robot_velocity[2])
        self._cmd_vx, self._cmd_vy, self._cmd_omega = (float(v) for v in robot_velocity)
        self._control.velocity = (self._cmd_vx, self._cmd_vy)
        self._control.angular_velocity = self._cmd_omega
        self._ball.position = (float(ball_xy[0]), float(ball_xy[1]))
        self._ball.velocity = (float(ball_velocity[0]), float(ball_velocity[1]))
        self._set_phase(math.hypot(*self._ball.velocity), ball_rolling)
        self.space.reindex_shapes_for_body(self._robot)
        self.space.reindex_shapes_for_body(self._ball)
        self._read_state()

    def substeps(self, dt: float) -> int:
        """Base number of substeps for a control period ``dt``."""
        return max(1, round(dt * self.config.physics_hz))

    def step(self, command: RobotCommand, dt: float) -> None:
        """Advance by one control period ``dt`` (s) under ``command`` (robot frame, already clamped)."""
        self.step_values(command.vx, command.vy, command.omega, bool(command.dribbler), command.kick_speed, dt)

    def step_values(self, cvx: float, cvy: float, com: float, dribbler: bool, kick_speed: float, dt: float) -> None:
        """``step`` with the command's fields as plain values (m/s, m/s, rad/s, on/off, m/s)."""
        cfg = self.config
        rb, bb, cb, sp = self._robot._body, self._ball._body, self._control._body, self.space._space
        self.touched_step = self.captured_step = self.kicked_step = False
        self.dribbler_on = dribbler
        bvx, bvy = self.ball_vx, self.ball_vy
        if self.ball_held and (not dribbler or kick_speed > 0.0):
            self._release()
            if kick_speed > 0.0:
                bvx, bvy = self._kick(kick_speed)
        held = held_all_step = self.ball_held
        n = self.substeps(dt)
        h = dt / n
        # Refine the substeps so that the ball travels at most max_ball_travel per substep; near the robot
        # bound its speed by what a hit from the robot could add.
        s = math.hypot(bvx, bvy)
        vb = s
        if not held:
            reach = self.robot_spec.radius * max(abs(self.robot_omega), abs(com))
            vr = max(math.hypot(self.robot_vx, self.robot_vy), math.hypot(cvx, cvy)) + reach
            gap = math.hypot(self.ball_x - self.robot_x, self.ball_y - self.robot_y) - self._contact_dist
            if gap < (vr + vb) * dt + 0.01:
                vb += (1.0 + cfg.ball_robot_restitution) * vr
        if vb * h > cfg.max_ball_travel:
            n *= math.ceil(vb * h / cfg.max_ball_travel)
            h = dt / n
        dv_max = cfg.max_acceleration * h
        dw_max = cfg.max_angular_acceleration * h
        release_omega = cfg.dribbler_release_omega
        # The free ball: speed s along the unit vector (ux, uy), sliding while faster than sw; (sx, sy) is
        # the velocity set for the current substep (its closed-form mean), se the speed at its end.
        sw = self._switch_speed
        ds, dr = -cfg.ball.a_slide, -cfg.ball.a_roll
        moving = not held and s > 0.0
        ux = uy = sx = sy = se = 0.0
        if moving:
            ux, uy = bvx / s, bvy / s
        vx, vy, om = self._cmd_vx, self._cmd_vy, self._cmd_omega
        t = self.time
        get_angle, get_omega, get_vel = _cp.cpBodyGetAngle, _cp.cpBodyGetAngularVelocity, _cp.cpBodyGetVelocity
        set_vel, set_omega, space_step = _cp.cpBodySetVelocity, _cp.cpBodySetAngularVelocity, _cp.cpSpaceStep
        cos, sin, hypot = math.cos, math.sin, math.hypot
        for _ in range(n):
            th = get_angle(rb)
            c, si = cos(th), sin(th)
            ex = c * cvx - si * cvy - vx
            ey = si * cvx + c * cvy - vy
            ew = com - om
            if ex != 0.0 or ey != 0.0 or ew != 0.0:
                e = hypot(ex, ey)
                if e > dv_max:
                    k = dv_max / e
                    vx += ex * k
                    vy += ey * k
                else:
                    vx += ex
                    vy += ey
                om += max(-dw_max, min(dw_max, ew))
                set_vel(cb, (vx, vy))
                set_omega(cb, om)
            if moving:
                # advance(s, sw, h) of perception.ball_model, inlined: the substep's mean speed m.
                if s > sw and s - ds * h >= sw:
                    se = s - ds * h
                    m = 0.5 * (s + se)
                else:
                    d0 = 0.0
                    r = h
                    s1 = s
                    if s > sw:
                        t1 = (s - sw) / ds
                        d0 = 0.5 * t1 * (s + sw)
                        r = h - t1
                        s1 = sw
                    if s1 > dr * r:
                        se = s1 - dr * r
                        m = (d0 + 0.5 * r * (s1 + se)) / h
                    else:
                        se = 0.0
                        m = (d0 + 0.5 * s1 * s1 / dr) / h
                sx, sy = ux * m, uy * m
                set_vel(bb, (sx, sy))
            # Safe without pymunk's Space.step bookkeeping: the collision callbacks only set a flag and the
            # arbiter's coefficients, nothing is added or removed during the step.
            space_step(sp, h)
            t += h
            touched = self._touch_flag
            if touched:
                self._touch_flag = False
                self.touched_step = True
                if self.dribbler_on and not self.ball_held and t >= self._no_capture_until:
                    self._try_capture(sx, sy)
            if self.ball_held:
                moving = False
                w = get_omega(rb)
                if w > release_omega or w < -release_omega:
                    self._release()  # it rolls on with the dribbler point's velocity
                    held_all_step = False
                    v = get_vel(bb)
                    s, sw, sx, sy = hypot(v.x, v.y), math.inf, v.x, v.y
                    moving = s > 0.0
                    if moving:
                        ux, uy = v.x / s, v.y / s
            elif moving or touched:
                v = get_vel(bb)
                if v.x == sx and v.y == sy:
                    s = se
                else:  # a contact: the velocity is the contact's
                    s_new = hypot(v.x, v.y)
                    if hypot(v.x - sx, v.y - sy) > cfg.hard_hit_speed:
                        sw = cfg.ball.k_switch * s_new
                    elif s <= sw or s_new <= sw:
                        sw = math.inf  # a push: a rolling ball rolls on, a sliding one slowed below sw rolls
                    s = s_new
                    if s > 0.0:
                        ux, uy = v.x / s, v.y / s
                moving = s > 0.0
                if not moving:
                    set_vel(bb, (0.0, 0.0))
                    sx = sy = 0.0
        self._cmd_vx, self._cmd_vy, self._cmd_omega = vx, vy, om
        self.time = t
        if moving:
            set_vel(bb, (ux * s, uy * s))  # the true velocity at the end of the step, not the last mean
        self._switch_speed = sw if not self.ball_held else math.inf
        self._read_state()
        if self.ball_held:
            if held_all_step:
                self._check_lateral_loss(dt)
            self._lat_vx, self._lat_vy = self.ball_vx, self.ball_vy

    def _set_phase(self, speed: float, rolling: bool) -> None:
        """The free ball moving at ``speed`` rolls (``rolling``) or slides first as if just kicked."""
        self._switch_speed = math.inf if rolling else self.config.ball.k_switch * speed

    def _kick(self, kick_speed: float) -> tuple[float, float]:
        """Kick the (just released) ball: the dribbler point's velocity plus the kick along the heading,
        the total capped at the rule's limit; it slides first. Returns the ball velocity."""
        cfg = self.config
        speed = min(kick_speed, cfg.max_kick_speed)
        th = self.robot_theta
        c, s = math.cos(th), math.sin(th)
        d = self._hold_dist
        w = self.robot_omega
        bvx = self.robot_vx - w * s * d + speed * c
        bvy = self.robot_vy + w * c * d + speed * s
        total = math.hypot(bvx, bvy)
        if total > RULE_MAX_KICK_SPEED:
            k = RULE_MAX_KICK_SPEED / total
            bvx, bvy, total = bvx * k, bvy * k, RULE_MAX_KICK_SPEED
        _cp.cpBodySetVelocity(self._ball._body, (bvx, bvy))
        self._set_phase(total, rolling=False)
        self.kicked_step = True
        self._no_capture_until = self.time + cfg.kick_recapture_delay
        return bvx, bvy

    def _check_lateral_loss(self, dt: float) -> None:
        """Release the held ball (rolling) if the dribbler point's mean lateral acceleration over the last
        control step exceeded ``dribbler_max_lateral_acceleration``. The held ball moves with the dribbler
        point, so its velocity change is the point's; the lateral direction is the mid-step heading's left
        normal (the centripetal part of a turn lies along the heading and is not lateral)."""
        th = self.robot_theta - 0.5 * self.robot_omega * dt
        ax = (self.ball_vx - self._lat_vx) / dt
        ay = (self.ball_vy - self._lat_vy) / dt
        if abs(-math.sin(th) * ax + math.cos(th) * ay) > self.config.dribbler_max_lateral_acceleration:
            self._release()
            self._read_state()

    # --- dribbler ----------------------------------------------------------------------------------------
    def _ball_in_robot_frame(self) -> tuple[float, float]:
        rx, ry = self._robot.position
        bx, by = self._ball.position
        th = self._robot.angle
        c, s = math.cos(th), math.sin(th)
        dx, dy = bx - rx, by - ry
        return c * dx + s * dy, -s * dx + c * dy

    def _try_capture(self, ball_vx: float, ball_vy: float) -> None:
        """Capture the ball touching the flat face if its velocity before the contact (``ball_vx``,
        ``ball_vy``) is within ``dribbler_capture_speed`` of the dribbler point's velocity."""
        cfg = self.config
        if abs(self._robot.angular_velocity) > cfg.dribbler_release_omega:
            return
        xr, yr = self._ball_in_robot_frame()
        if xr < self._front or xr > self._touch_dist or abs(yr) > self._half_chord:
            return
        robot, ball = self._robot, self._ball
        th = robot.angle
        c, s = math.cos(th), math.sin(th)
        d = self._hold_dist
        rvx, rvy = robot.velocity
        w = robot.angular_velocity
        px, py = rvx - w * s * d, rvy + w * c * d
        if math.hypot(ball_vx - px, ball_vy - py) > cfg.dribbler_capture_speed:
            return
        rx, ry = robot.position
        ball.position = (rx + c * d, ry + s * d)
        ball.velocity = (px, py)
        self.space.reindex_shapes_for_body(ball)
        joint = pymunk.PivotJoint(robot, ball, (d, 0.0), (0.0, 0.0))
        self.space.add(joint)
        self._hold_joint = joint
        self._ball_shape.filter = self._held_filter
        self.ball_held = True
        self.captured_step = True

    def _release(self) -> None:
        """Free the ball from the dribbler (it rolls on with the dribbler point's velocity)."""
        if self._hold_joint is not None:
            self.space.remove(self._hold_joint)
            self._hold_joint = None
        self._ball_shape.filter = self._free_filter
        self.ball_held = False
        self._switch_speed = math.inf

    # --- state -------------------------------------------------------------------------------------------
    def _read_state(self) -> None:
        rb, bb = self._robot._body, self._ball._body
        p = _cp.cpBodyGetPosition(rb)
        v = _cp.cpBodyGetVelocity(rb)
        self.robot_x, self.robot_y = p.x, p.y
        self.robot_vx, self.robot_vy = v.x, v.y
        self.robot_theta = _cp.cpBodyGetAngle(rb)
        self.robot_omega = _cp.cpBodyGetAngularVelocity(rb)
        p = _cp.cpBodyGetPosition(bb)
        v = _cp.cpBodyGetVelocity(bb)
        self.ball_x, self.ball_y = p.x, p.y
        self.ball_vx, self.ball_vy = v.x, v.y

    def ball_in_dribbler_zone(self) -> bool:
        """Break-beam: the ball is held, or its centre lies in the box in front of the flat face."""
        if self.ball_held:
            return True
        c, s = math.cos(self.robot_theta), math.sin(self.robot_theta)
        dx, dy = self.ball_x - self.robot_x, self.ball_y - self.robot_y
        xr = c * dx + s * dy
        yr = -s * dx + c * dy
        return self._front <= xr <= self._front + 2 * self.ball_spec.diameter and abs(yr) <= self._half_chord

    @property
    def robot_pose(self) -> tuple[float, float, float]:
        return (self.robot_x, self.robot_y, self.robot_theta)

    @property
    def robot_speed(self) -> float:
        return math.hypot(self.robot_vx, self.robot_vy)

    @property
    def ball_speed(self) -> float:
        return math.hypot(self.ball_vx, self.ball_vy)

    @property
    def ball_sliding(self) -> bool:
        """The free ball is in its sliding phase (faster than its switch speed)."""
        return not self.ball_held and self.ball_speed > self._switch_speed

    def set_ball(self, xy: tuple[float, float], velocity: tuple[float, float] = (0.0, 0.0), rolling: bool = False) -> None:
        """Place the free ball (releases it from the dribbler); for tests and scripted setups. A moving ball
        slides first as if just kicked, or rolls with ``rolling``."""
        self._release()
        self._ball.position = (float(xy[0]), float(xy[1]))
        self._ball.velocity = (float(velocity[0]), float(velocity[1]))
        self._set_phase(math.hypot(*self._ball.velocity), rolling)
        self.space.reindex_shapes_for_body(self._ball)
        self._read_state()

    # --- pickling: rebuild the space from a snapshot of the state ---------------------------------------
    def __getstate__(self) -> dict:
        state = {k: v for k, v in self.__dict__.items() if not k.startswith("_") or k in _PLAIN_PRIVATE}
        state.pop("space", None)
        state["_built"] = self.space is not None
        if self.space is not None:
            r, b = self._robot, self._ball
            state["_snapshot"] = (
                tuple(r.position), r.angle, tuple(r.velocity), r.angular_velocity,
                tuple(b.position), tuple(b.velocity), b.angle, b.angular_velocity,
                tuple(self._control.position), self._control.angle,
            )
        return state

    def __setstate__(self, state: dict) -> None:
        built = state.pop("_built")
        snap = state.pop("_snapshot", None)
        held = state.get("ball_held", False)
        self.__dict__.update(state)
        self.space = None
        if built:
            self._build()
            r, b = self._robot, self._ball
            r.position, r.angle, r.velocity, r.angular_velocity = snap[0], snap[1], snap[2], snap[3]
            b.position, b.velocity, b.angle, b.angular_velocity = snap[4], snap[5], snap[6], snap[7]
            self._control.position, self._control.angle = snap[8], snap[9]
            self._control.velocity = (self._cmd_vx, self._cmd_vy)
            self._control.angular_velocity = self._cmd_omega
            self.space.reindex_shapes_for_body(r)
            self.space.reindex_shapes_for_body(b)
            if held:
                joint = pymunk.PivotJoint(r, b, (self._hold_dist, 0.0), (0.0, 0.0))
                self.space.add(joint)
                self._hold_joint = joint
                self._ball_shape.filter = self._held_filter


_PLAIN_PRIVATE = (
    "_outline", "_front", "_half_chord", "_hold_dist", "_touch_dist", "_contact_dist", "_cmd_vx", "_cmd_vy", "_cmd_omega",
    "_no_capture_until", "_touch_flag", "_switch_speed", "_lat_vx", "_lat_vy",
)

__all__ = ["PhysicsConfig", "World"]
