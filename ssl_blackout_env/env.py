"""The Vision Blackout Gymnasium environment: one robot with an onboard camera, the ball, a task."""

from __future__ import annotations

import copy
import math
from dataclasses import replace
from pathlib import Path

from typing import Mapping

import gymnasium as gym
import numpy as np
from gymnasium import spaces
from gymnasium.error import ResetNeeded

from perception import observation as layout
from perception.action import ACTION_SIZE, CommandLimits, RobotCommand, validate_action
from perception.ball_model import BallModel, load_ball_model
from perception.camera import DEFAULT_CAMERA, CameraModel
from perception.field import BALL, ROBOT, BallSpec, FieldGeometry, RobotSpec, get_field
from perception.memory import OdometryDelta
from perception.observation import Proprioception
from perception.percept import Percept
from ssl_blackout_env.obs_modes import load_obs_mode
from ssl_blackout_env.physics import PhysicsConfig, World
from ssl_blackout_env.rules import check_edition
from ssl_blackout_env.scenarios import scenario_start
from ssl_blackout_env.scene import Scene
from ssl_blackout_env.sensor import DETECTION_RANGE, IdealSensor, NoiseModel, NormalStream
from ssl_blackout_env.tasks import StartState, Task, make_task

RENDER_MODES = ("rgb_array", "rgb_array_onboard")
RESET_OPTION_KEYS: tuple[str, ...] = ("start", "scenario")
"""The keys ``reset(options=...)`` accepts; any other key is refused. ``start``: a ``StartState``;
``scenario``: an entry of a scenario file (``ssl_blackout_env.scenarios``)."""


def _positive(name: str, value: float, low: float = 0.0) -> float:
    if isinstance(value, bool) or not isinstance(value, (int, float)) or not math.isfinite(value) or value <= low:
        raise ValueError(f"{name} must be a finite number > {low}, got {value!r}")
    return float(value)


def _reset_options(options) -> dict:
    """``options`` of ``reset`` as a dict, refused (ValueError, one line) unless None or a dict of
    ``RESET_OPTION_KEYS``."""
    if options is None:
        return {}
    if not isinstance(options, Mapping):
        raise ValueError(f"reset options must be a dict or None, got {type(options).__name__} {options!r}")
    unknown = [k for k in options if k not in RESET_OPTION_KEYS]
    if unknown:
        raise ValueError(f"unknown reset option(s) {unknown}; accepted: {list(RESET_OPTION_KEYS)}")
    return dict(options)


class SSLBlackoutEnv(gym.Env):
    # The docstring is assembled below from ``_DOC`` and the observation layout.
    metadata = {"render_modes": list(RENDER_MODES), "render_fps": 30}

    def __init__(
        self,
        task: "str | Task" = "grab_ball",
        field: "str | FieldGeometry" = "division_b",
        obs_mode: str = "state",
        obs_options: dict | None = None,
        render_mode: str | None = None,
        control_hz: float = 30.0,
        physics_hz: float | None = None,
        camera: CameraModel | None = None,
        limits: CommandLimits | None = None,
        noise: "NoiseModel | bool" = True,
        physics: PhysicsConfig | None = None,
        max_acceleration: float | None = None,
        ball_model: "BallModel | str | Path | None" = None,
        trial_time: float = 60.0,
        sensor_range: float = DETECTION_RANGE,
        robot_spec: RobotSpec = ROBOT,
        ball_spec: BallSpec = BALL,
        rules: str | None = None,
        early_end: bool = False,
    ) -> None:
        super().__init__()
        # A copy: a Task holds the state of one trial, and one kwargs dict may build several envs.
        self.task: Task = copy.deepcopy(make_task(task))
        self.field: FieldGeometry = get_field(field)
        self.control_hz = _positive("control_hz", control_hz)
        self.dt = 1.0 / self.control_hz
        self.trial_time = _positive("trial_time", trial_time)
        if render_mode is not None and render_mode not in RENDER_MODES:
            raise ValueError(f"render_mode must be None or one of {RENDER_MODES}, got {render_mode!r}")
        self.render_mode = render_mode
        if camera is not None and not isinstance(camera, CameraModel):
            raise ValueError(f"camera must be a CameraModel, got {type(camera).__name__}")
        self.camera: CameraModel = camera if camera is not None else DEFAULT_CAMERA
        if limits is not None and not isinstance(limits, CommandLimits):
            raise ValueError(f"limits must be a CommandLimits, got {type(limits).__name__}")
        self.limits = limits or CommandLimits()
        if isinstance(noise, bool):
            noise = NoiseModel(enabled=noise)
        if not isinstance(noise, NoiseModel):
            raise ValueError(f"noise must be a NoiseModel or a bool, got {type(noise).__name__}")
        self.noise = noise
        if physics is not None and not isinstance(physics, PhysicsConfig):
            raise ValueError(f"physics must be a PhysicsConfig, got {type(physics).__name__}")
        physics = physics or PhysicsConfig()
        changes = {}
        if physics_hz is not None:
            changes["physics_hz"] = _positive("physics_hz", physics_hz)
        if max_acceleration is not None:
            changes["max_acceleration"] = _positive("max_acceleration", max_acceleration)
        if ball_model is not None:
            if isinstance(ball_model, (str, Path)):
                ball_model = load_ball_model(ball_model)
            if not isinstance(ball_model, BallModel):
                raise ValueError(f"ball_model must be a BallModel or the path of a model file, got {type(ball_model).__name__}")
            changes["ball"] = ball_model
        self.physics = replace(physics, **changes) if changes else physics
        if self.physics.physics_hz < self.control_hz:
            raise ValueError(f"physics_hz ({self.physics.physics_hz}) must be at least control_hz ({self.control_hz})")
        if not isinstance(robot_spec, RobotSpec) or not isinstance(ball_spec, BallSpec):
            raise ValueError("robot_spec and ball_spec must be RobotSpec and BallSpec")
        self.robot_spec, self.ball_spec = robot_spec, ball_spec
        self.metadata = {**type(self).metadata, "render_fps": self.control_hz}

        if rules is not None:
            check_edition(rules)
        self.task.bind(self.field, robot_spec, ball_spec, rules, early_end)
        self.rules = self.task.rules
        self.task.trial_time = self.trial_time
        self.world = World(self.field, self.physics, robot_spec, ball_spec)
        self.sensor = IdealSensor(self.camera, noise, sensor_range, robot_spec, ball_spec, field=self.field)
        self._normals = NormalStream(np.random.default_rng(0))
        self.pose_rng: np.random.Generator | None = None

        self.action_space = spaces.Box(-1.0, 1.0, shape=(ACTION_SIZE,), dtype=np.float32)
        if obs_options is not None and not isinstance(obs_options, dict):
            raise ValueError(f"obs_options must be a dict or None, got {type(obs_options).__name__}")
        self.obs_mode = obs_mode
        self.observation_type = load_obs_mode(obs_mode)(self, **(obs_options or {}))
        self.observation_space = self.observation_type.space()

        self.elapsed = 0.0
        self.step_count = 0
        self.start: StartState | None = None
        self.odometry_floats = (0.0, 0.0, 0.0)
        self.proprio_floats = (0.0, 0.0, 0.0, False, self.trial_time)
        self.target_obs: tuple[float, float] | None = None
        self._goal_points = ((0.0, 0.0), (0.0, 0.0), (0.0, 0.0))
        self._reward_keys = {name: f"reward_{name}" for name in self.task.reward_terms}
        self._renderer = None
        self._onboard = None
        self._needs_reset = True

    # --- Gymnasium API --------------------------------------------------------------------------------------
    def reset(self, *, seed: int | None = None, options: dict | None = None):
        """Start a trial. ``options={"start": StartState(...)}`` places everything as given instead of
        sampling it from the task; ``options={"scenario": {...}}`` starts from one entry of a scenario file
        (``ssl_blackout_env.scenarios``: field-frame positions, validated against this env's field)."""
        options = _reset_options(options)
        super().reset(seed=seed)
        if seed is not None or self.pose_rng is None:
            # The self-localiser's prior and seed: a stream of its own (from the env's seed), so that the
            # start, the noise and the perception mode's draws stay as they were without it.
            base = self.np_random_seed
            self.pose_rng = np.random.default_rng((base, 19) if base >= 0 else None)
        self._normals.reset(self.np_random)
        start = options.get("start")
        scenario = options.get("scenario")
        if start is not None and scenario is not None:
            raise ValueError("reset options 'start' and 'scenario' exclude each other")
        if scenario is not None:
            start = scenario_start(scenario, self.task.name, self.field, self.robot_spec, self.ball_spec)
        if start is None:
            start = self.task.sample_start(self.np_random)
        elif not isinstance(start, StartState):
            raise ValueError(f"options['start'] must be a StartState, got {type(start).__name__}")
        self.start = start
        self.world.reset(start.robot, start.ball, start.defenders)
        self.task.reset(self.world, start)
        side = start.target_side
        # The observation gives a target in the attack frame (x towards the target goal).
        self.target_obs = None if start.target is None else (side * start.target[0], side * start.target[1])
        goal = self.field.goal_centre(side)
        left, right = self.field.goal_posts(side)
        self._goal_points = (
            (float(goal[0]), float(goal[1])),
            (float(left[0]), float(left[1])),
            (float(right[0]), float(right[1])),
        )
        self.elapsed = 0.0
        self.step_count = 0
        self.odometry_floats = (0.0, 0.0, 0.0)
        self.sensor.reset()
        self._measure()
        self.observation_type.reset()
        obs = self.observation_type.observe()
        self._needs_reset = False
        return obs, self._info(False, None, {})

    def step(self, action):
        if self._needs_reset:
            raise ResetNeeded("step() called after the episode terminated (or before the first reset); call "
                              "reset() first")
        w = self.world
        x0, y0, t0 = w.robot_x, w.robot_y, w.robot_theta
        w.step_values(*self._command_values(action), self.dt)
        self.elapsed += self.dt
        self.step_count += 1
        # Odometry: true motion in the previous robot frame, with noise proportional to it.
        c, s = math.cos(t0), math.sin(t0)
        ddx, ddy = w.robot_x - x0, w.robot_y - y0
        dx, dy = c * ddx + s * ddy, -s * ddx + c * ddy
        dth = w.robot_theta - t0
        dth = math.atan2(math.sin(dth), math.cos(dth))
        if self.noise.enabled:
            n = self._normals
            travel = math.hypot(dx, dy)
            st = self.noise.odom_translation * travel
            sr = self.noise.odom_rotation * abs(dth) + self.noise.odom_rotation_per_m * travel
            dx += st * n.next()
            dy += st * n.next()
            dth += sr * n.next()
        self.odometry_floats = (dx, dy, dth)
        self._measure()
        result = self.task.step(w, self.dt)
        obs = self.observation_type.observe()
        terms = result.terms
        reward = 0.0
        for v in terms.values():
            reward += v
        self._needs_reset = result.terminated
        return obs, reward, result.terminated, False, self._info(result.success, result.failure, terms)

    def _command(self, action) -> RobotCommand:
        """The ``RobotCommand`` of ``action`` (as ``action_to_command``)."""
        return RobotCommand(*self._command_values(action))

    def _command_values(self, action) -> tuple[float, float, float, bool, float]:
        """``action_to_command`` without numpy in the hot path (same values; a test checks it)."""
        if type(action) is np.ndarray and action.shape == (ACTION_SIZE,):
            a0, a1, a2, a3, a4 = action.tolist()
        else:
            a0, a1, a2, a3, a4 = validate_action(action).tolist()
        if not (math.isfinite(a0) and math.isfinite(a1) and math.isfinite(a2) and math.isfinite(a3) and math.isfinite(a4)):
            validate_action(action)  # raises the ValueError naming the bad components
        lim = self.limits
        speed_max = lim.max_speed
        vx = (1.0 if a0 > 1.0 else -1.0 if a0 < -1.0 else a0) * speed_max
        vy = (1.0 if a1 > 1.0 else -1.0 if a1 < -1.0 else a1) * speed_max
        omega = (1.0 if a2 > 1.0 else -1.0 if a2 < -1.0 else a2) * lim.max_angular_speed
        speed = math.hypot(vx, vy)
        if speed > speed_max:
            k = speed_max / speed
            vx, vy = vx * k, vy * k
        kick = (1.0 if a4 > 1.0 else a4 if a4 > 0.0 else 0.0) * lim.max_kick_speed
        return vx, vy, omega, a3 > 0.0, kick

    def _measure(self) -> None:
        w = self.world
        self.sensor.measure(w.robot_pose, (w.ball_x, w.ball_y), self._goal_points, w.obstacles, self._normals)
        c, s = math.cos(w.robot_theta), math.sin(w.robot_theta)
        vx = c * w.robot_vx + s * w.robot_vy
        vy = -s * w.robot_vx + c * w.robot_vy
        om = w.robot_omega
        if self.noise.enabled:
            n, nm = self._normals, self.noise
            vx += nm.odom_velocity * n.next()
            vy += nm.odom_velocity * n.next()
            om += nm.odom_omega * n.next()
        self.proprio_floats = (vx, vy, om, w.ball_in_dribbler_zone(), max(self.trial_time - self.elapsed, 0.0))

    def _info(self, success: bool, failure: str | None, terms: dict) -> dict:
        t = self.task
        info = {
            "points": t.points,
            "max_points": t.rules.max_points,
            "criteria": t.criteria(),
            "rules": t.rules.edition,
            "success": success,
            "failure": failure,
            "elapsed": self.elapsed,
            "trial_time": self.elapsed,
            "ball_on_dribbler": self.world.ball_held,
            "touched": t.touched,
            "touched_with_dribbler": t.touched_with_dribbler,
            "kicked": self.world.kicked_step,
        }
        keys = self._reward_keys
        for name in t.reward_terms:
            info[keys[name]] = terms.get(name, 0.0)
        info.update(t.extra_info())
        return info

    # --- what other components read ------------------------------------------------------------------------
    def scene(self) -> Scene:
        """True poses now (field frame)."""
        w = self.world
        return Scene(
            ego=np.array([w.robot_x, w.robot_y, w.robot_theta]),
            ball=np.array([w.ball_x, w.ball_y, self.ball_spec.radius]),
            robots=tuple(np.array(o) for o in w.obstacles),
            target_side=self.task.target_side,
            field=self.field,
            ball_spec=self.ball_spec,
            robot_spec=self.robot_spec,
            ball_in_play=self.task.has_ball,
            target=None if self.start is None or self.start.target is None else np.array(self.start.target),
        )

    def true_pose_attack(self) -> tuple[float, float, float]:
        """The robot's true pose (x, y in m, heading in rad in (-pi, pi]) in the attack frame: the field frame
        turned so that x points at the target goal (target side -1: turned 180 degrees), as the observation's
        target and pose group are given. For evaluation and the ``pose="truth"`` oracle only."""
        w = self.world
        side = self.task.target_side
        theta = w.robot_theta if side > 0 else w.robot_theta + math.pi
        return side * w.robot_x, side * w.robot_y, math.atan2(math.sin(theta), math.cos(theta))

    def proprioception(self) -> Proprioception:
        """Odometry velocity (robot frame, noisy), break-beam, time left, the target (attack frame) or None."""
        vx, vy, om, sensor, left = self.proprio_floats
        return Proprioception(vx=vx, vy=vy, omega=om, ball_sensor=bool(sensor), time_left=left, target=self.target_obs)

    @property
    def last_odometry(self) -> OdometryDelta:
        """Noisy odometry motion over the last control step (previous robot frame); zero after reset."""
        dx, dy, dth = self.odometry_floats
        return OdometryDelta(dx, dy, dth)

    def ideal_percepts(self) -> dict[str, Percept]:
        """The ideal sensor's measurements of this step (visible slots only)."""
        return self.sensor.percepts()

    # --- rendering -------------------------------------------------------------------------------------------
    def render(self):
        if self.render_mode is None:
            gym.logger.warn("render() called without a render_mode; pass render_mode='rgb_array' to the env")
            return None
        from ssl_blackout_env.render_topdown import TopDownRenderer

        if self._renderer is None:
            self._renderer = TopDownRenderer(self.field, self.camera, self.sensor.fov.max_range)
        top = self._renderer.render(self.scene(), ball_held=self.world.ball_held)
        if self.render_mode == "rgb_array":
            return top
        if self._onboard is None:
            try:
                from ssl_blackout_env.onboard import OnboardRenderer
            except ModuleNotFoundError as exc:
                if exc.name == "ssl_blackout_env.onboard":
                    raise RuntimeError(
                        "render_mode 'rgb_array_onboard' needs ssl_blackout_env.onboard (the onboard camera renderer), "
                        "which is not installed in this checkout"
                    ) from None
                raise
            self._onboard = OnboardRenderer(self.camera)
        frame_bgr, _ = self._onboard.render(self.scene())
        return _side_by_side(top, frame_bgr[..., ::-1])

    def close(self) -> None:
        self._renderer = None
        self._onboard = None

    def __getstate__(self) -> dict:
        state = self.__dict__.copy()
        state["_renderer"] = None
        state["_onboard"] = None
        return state


def _side_by_side(left: np.ndarray, right: np.ndarray) -> np.ndarray:
    """Both images at the same height (the right one resized), left then right; RGB uint8."""
    import cv2

    h = left.shape[0]
    scale = h / right.shape[0]
    right = cv2.resize(np.ascontiguousarray(right), (max(1, round(right.shape[1] * scale)), h), interpolation=cv2.INTER_AREA)
    return np.ascontiguousarray(np.concatenate([left, right], axis=1))


def _observation_table() -> str:
    meanings = {
        "visible": "visible now (flag)",
        "known": "ever seen (flag)",
        "x": "x forward (robot frame)",
        "y": "y left (robot frame)",
        "age": "time since last seen",
        "sigma": "largest position std",
    }
    proprio = {
        "odom_vx": "odometry vx, forward (robot frame)",
        "odom_vy": "odometry vy, left (robot frame)",
        "odom_omega": "odometry angular velocity (CCW)",
        "ball_sensor": "dribbler break-beam sees the ball",
        "time_left": "time left in the trial",
        "target_given": "the task has a target (MoveToPoint)",
        "target_x": "target x (attack frame: x to the target goal)",
        "target_y": "target y (attack frame)",
    }
    pose = {
        "x": "own x (attack frame)",
        "y": "own y (attack frame)",
        "cos_heading": "cos of own heading (attack frame)",
        "sin_heading": "sin of own heading (attack frame)",
        "position_sigma": "own position std",
        "heading_sigma": "own heading std",
        "known": "the localiser trusts the pose (flag)",
    }
    items = []
    for idx, name, unit, lo, hi in layout.describe():
        slot, _, field = name.partition(".")
        if slot == "pose":
            text = pose[field]
        else:
            text = f"{slot} {meanings[field]}" if field else proprio.get(name, name)
        items.append((idx, text, unit, lo, hi))
    w = max(len(t) for _, t, *_ in items)
    rows = [f"    | index | {'element':<{w}} | unit  |     low |    high |",
            f"    |-------|-{'-' * w}-|-------|---------|---------|"]
    for idx, text, unit, lo, hi in items:
        rows.append(f"    | {idx:>5} | {text:<{w}} | {unit:<5} | {lo:>7g} | {hi:>7g} |")
    return "\n".join(rows)


_DOC = """
    ## Description
    The RoboCup SSL Vision Blackout challenge (2020-2022 technical challenges): one robot without the
    global vision system sees the world only through its onboard camera and must grab the ball, score into
    an empty goal, score past a static defender, or (MoveToPoint, no ball) drive to a position it is told.
    The world is a 2-D pymunk simulation
    (``ssl_blackout_env.physics``) of an SSL field (Division B by default; ``challenge_2021`` is the 2021
    half field with one goal), the ball and the robots; the task (``ssl_blackout_env.tasks``) samples the
    start, scores the trial by a rules edition (``ssl_blackout_env.rules``) and shapes the reward.

    ## Action Space
    ``Box(-1, 1, (5,), float32)``: vx, vy (robot frame, x ``limits.max_speed`` m/s, norm clipped),
    angular velocity (x ``limits.max_angular_speed`` rad/s), dribbler (> 0: on), kick (> 0: flat kick at that
    fraction of ``limits.max_kick_speed``, only with the ball on the dribbler). Values outside [-1, 1] are
    clipped; non-finite values raise ``ValueError``. The commanded velocity is reached with at most
    ``max_acceleration`` (3 m/s^2 by default).

    ## Observation Space
    Mode ``"state"`` (default): ``Box((45,), float32)``, observation layout version 3, egocentric, only
    what the onboard camera could know and what the robot is told (``perception.observation``; the robot
    builds the same vector from real percepts and its config). Each slot is
    visible when its point is inside the camera image, within 3.5 m and not hidden behind a robot; out of
    view it keeps the last estimate carried along by the (noisy) odometry, with its age and uncertainty.
    Slots: the ball, the target goal's centre and posts (left/right as seen facing the goal), the nearest
    other robot. Positions are relative to the robot: x forward, y left. Unknown slots read x = y = 0,
    age = 60, sigma = 5. Then three task elements: MoveToPoint's target in the attack frame (the field
    frame turned so that x points at the target goal), 0 without a target. The last seven are the robot's
    own pose in the attack frame from the self-localiser (``perception.self_localiser``, on the ideal
    sensor's field-line points and goals and the noisy odometry; ``ssl_blackout_env.pose_source``): its most
    probable hypothesis, the stds, and ``known``; no hypothesis reads x = y = 0, heading 0, sigma 5 m and pi,
    known 0. At reset it starts from what the robot is told: a goal hint (the target goal's centre in the
    robot frame, +-0.5 m per axis), in MoveToPoint under the 2022 rules the start seed (within 0.5 m, any
    heading); hint, seed and the localiser's random seed come from ``pose_rng``, a generator of their own
    seeded from the reset's seed (the other random streams stay as they were). Option
    ``obs_options={"pose": "truth"}`` puts the true pose there instead (known, sigma 1 cm / 0.5 deg): an
    oracle for ablations, not what the rules allow. A model trained on layout 1 or 2 (the first 35 or 38
    elements) gets that prefix (``policies.onnx_policy``). Modes ``"camera"`` and ``"perception"`` come from
    their own modules.

{table}

    ## Rewards
    The sum of the terms in ``info["reward_<name>"]`` (weights in ``tasks.RewardConfig``):
    ``approach`` +1 per metre the dribbler centre gets closer to the ball; ``face`` +0.2 per unit increase
    of the cosine of the ball's bearing; ``ball_progress`` (scoring tasks) +2 per metre the ball gets
    closer to the target goal centre; ``points`` +1 per rule point gained (-1 per point lost);
    ``time`` -0.1 per second; ``success`` +10 on success; ``failure`` -5 on a failure. MoveToPoint:
    ``approach`` pays per metre the robot centre gets closer to the target; no ``face`` nor ``points``;
    ``hold`` (training only, 0 by default) costs motion within twice the tolerance of the target; ``still``
    (training only, 0 by default) pays for being within the tolerance, the more the slower.

    ## Starting State
    Sampled by the task from ``np_random``: a robot pose and a stationary ball anywhere on the field (at
    least 0.3 m inside the lines, ball at least 0.5 m from the robot, outside the defense areas in the
    scoring tasks), the target goal side at random (a half field's one goal). ScoreDefendedGoal puts the
    robot on the target goal's half and a static defender 0.02-0.35 m from the goal line, up to 0.95 m
    aside, facing the field. MoveToPoint: no ball, a target inside the field, the robot within 0.5 m of a
    random start seed with a random heading (2022 stage 3). ``reset(options={"start": StartState(...)})``
    places everything as given; ``reset(options={"scenario": {...}})`` starts from a scenario file's entry
    (``ssl_blackout_env.scenarios``); other option keys (and options that are not a dict) are refused.

    ## Episode End
    By the rules edition (docs/env.md): terminated on success (GrabBall: the ball on the dribbler and the
    robot stopped; the scoring tasks: the ball fully in a goal that counts, in 2021 stage 3 by a flat kick)
    or on the rules' failures (``info["failure"]``: ``goal_not_kicked`` in 2021 stage 3, ``idle`` after 10 s
    without moving in 2022 stage 1); MoveToPoint ends 10 s without moving after moving, or at the time
    limit, a success within 0.1 m of the target, else the failure ``off_target``. Leaving the field lines or entering a defense zone does not end a trial
    unless ``early_end=True`` (a training option: ``ball_left_field``, ``robot_left_field``,
    ``robot_in_defense_area``). Truncated by the registration's ``max_episode_steps`` = 60 s x control rate
    (1800 at 30 Hz); with another ``control_hz`` pass ``max_episode_steps=round(trial_time * control_hz)``.
    ``step`` after a termination (or before the first ``reset``) raises ``gymnasium.error.ResetNeeded``.

    ## Info
    ``points`` (the rules' points so far), ``max_points``, ``criteria`` (each criterion of the stage: met
    so far), ``rules`` (the edition), ``success``, ``failure`` (None or a reason), ``elapsed`` and
    ``trial_time`` (s), ``reward_<term>`` for each reward term, ``ball_on_dribbler``, ``touched`` and
    ``touched_with_dribbler`` (since reset), ``kicked`` (a kick this step); MoveToPoint adds ``target``,
    ``distance``, ``score`` (minus the distance), ``moved``, ``still_time``, ``end`` and ``trial_time`` (10 s
    less at a still end).

    ## Arguments
    ``task`` (name or ``Task``), ``field`` (``division_b``, ``division_a``, ``challenge_2021``, a lab field's
    ``.toml`` or a ``FieldGeometry``), ``obs_mode`` (``state``, ``camera``, ``perception``), ``obs_options`` (passed to the
    observation class), ``render_mode`` (None, ``rgb_array``: top-down view, ``rgb_array_onboard``:
    top-down beside the onboard camera view), ``control_hz`` (30), ``physics_hz`` (base substep rate,
    default ``PhysicsConfig.physics_hz``), ``camera`` (``CameraModel``, default the paper's camera),
    ``limits`` (``CommandLimits``), ``noise`` (``NoiseModel`` or bool; False: exact measurements and
    odometry), ``physics`` (``PhysicsConfig``), ``max_acceleration``, ``ball_model`` (a
    ``perception.ball_model.BallModel`` or the path of a model file from ``ssl-blackout calibrate ball``;
    these two override the physics config), ``trial_time`` (60 s), ``sensor_range`` (3.5 m), ``rules``
    (``"2020"``, ``"2021"``, ``"2022"`` or None: the field's edition), ``early_end`` (False; True: the old
    ends at the lines and defense areas, a training option, not the rules).

    ## Version History
    * v0: initial version.
"""

SSLBlackoutEnv.__doc__ = "Gymnasium environment of the SSL Vision Blackout challenge.\n" + _DOC.replace(
    "{table}", _observation_table()
)

__all__ = ["SSLBlackoutEnv", "RENDER_MODES"]
