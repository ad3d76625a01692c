"""The ideal sensor of the state observation mode: what the onboard camera could measure, from true state.

An object is *visible* when its reference point lies inside the camera image (``CameraModel``), no farther
than ``max_range`` (3.5 m, the detector's range) from the robot, and the line of sight from the camera is
not blocked by another robot. Measured positions get Gaussian noise whose standard deviation grows with
the distance (``NoiseModel``; radial and lateral parts), and the percept's covariance says so.

Detection (``DetectionModel``, one per object kind: ball, goal, robot; part of ``NoiseModel``): a visible
object is measured with probability ``p(d, e)`` falling off with the distance ``d`` and with ``e`` = |bearing|
/ half the horizontal field of view, misses are correlated over consecutive frames (``persistence``), and
an object out of view is reported at a random spot in view at ``false_positive_rate`` per frame. The fitted
values (``scripts/fit_noise_model.py`` against the real pipeline) ship in ``noise_model.json`` next to this
module and are the defaults of ``NoiseModel()``; ``NoiseModel.zero()`` / ``enabled=False`` still switches
every kind of noise off, and ``NoiseModel.unfitted()`` gives the hand-set defaults (perfect detection).

Reference points (robot frame, x forward, y left, z up): the ball centre (z = ball radius), the target
goal's centre and inner post corners on the floor (z = 0), another robot's centre at half its height.

Landmarks for the self-localiser (``IdealSensor.landmarks``, built with ``field=``): the white field lines
seen this step as points, and both goals' posts. Line points are drawn from the true lines (straight lines
and the centre circle, sampled every ``LINE_SAMPLE_SPACING``) inside the camera's floor view, within the
line percept's range (``FieldLineConfig().max_range``) and not behind another robot, each kept with the
probability the fitted density of the real percept (``perception.field_lines``) gives at its distance, moved
by the fitted radial/lateral noise plus one common camera-pitch error per frame, with false points at the
fitted rate (``NoiseModel.line_*``, fitted by ``scripts/fit_line_noise.py``). Their random numbers come from a
generator of their own, spawned from the env's seed, so the slots' draws are the same with or without them.

Speed: for a pinhole camera the image rectangle is the intersection of five half-spaces through the
camera centre (four image edges and the plane in front of the optical centre), so on each horizontal
plane the field of view is five half-planes, precomputed once; ``in_fov`` agrees with
``CameraModel.in_view`` (a test checks it). With lens distortion the sensor falls back on ``in_view``.
"""

from __future__ import annotations

import json
import math
from dataclasses import dataclass, fields
from pathlib import Path

import numpy as np

from perception.camera import CameraModel
from perception.field import BALL, ROBOT, BallSpec, FieldGeometry, RobotSpec
from perception.field_lines import FieldLineConfig
from perception.landmarks import FrameLandmarks, LinePoints
from perception.observation import SLOTS
from perception.percept import Percept
from perception.tracker import GoalMeasurement

DETECTION_RANGE = 3.5
LINE_RANGE = FieldLineConfig().max_range
"""Line points farther than this (m) are not seen: the line percept's own range."""
LINE_SAMPLE_SPACING = 0.04
"""Spacing (m) of the samples on the true lines that the line points are drawn from."""
_CHUNK = 12  # samples per chunk of line for the visibility pre-check
_KINDS = ("ball", "goal", "robot")
_GOAL_SLOTS = ("goal_centre", "goal_post_left", "goal_post_right")


@dataclass(frozen=True)
class DetectionModel:
    """Whether a visible object of one kind is measured in a frame, false positives, error scale.

    ``probability(d, e) = p_max / (1 + exp((d - d50) / d_scale)) / (1 + exp((near50 - d) / near_scale))
    / (1 + exp((e - edge50) / edge_scale))`` with ``d`` the distance (m) and ``e`` = |bearing| / half the
    horizontal FOV (0 centre, 1 image edge); the ``near`` term is for objects too big to see whole up close
    (a goal).
    ``persistence`` in [0, 1): lag-1 correlation of misses (after a miss the probability is
    ``p (1 - persistence)``, after a hit ``p + persistence (1 - p)``, so ``p`` stays the marginal).
    ``false_positive_rate``: probability per frame that an object not in view is reported anyway, at a
    random spot in view. Position noise of this kind: radial std ``sqrt((radial_scale * r(d))^2 +
    radial_floor^2)`` with ``r(d)`` the radial std of ``NoiseModel.sigmas``, and the same for lateral. The
    defaults mean perfect detection and the ``NoiseModel`` curves unchanged.
    """

    p_max: float = 1.0
    d50: float = 50.0
    d_scale: float = 1.0
    edge50: float = 50.0
    edge_scale: float = 1.0
    near50: float = -50.0
    near_scale: float = 1.0
    persistence: float = 0.0
    false_positive_rate: float = 0.0
    radial_scale: float = 1.0
    lateral_scale: float = 1.0
    radial_floor: float = 0.0
    lateral_floor: float = 0.0

    def __post_init__(self) -> None:
        for f in fields(self):
            v = getattr(self, f.name)
            if not (isinstance(v, (int, float)) and not isinstance(v, bool) and math.isfinite(v)):
                raise ValueError(f"DetectionModel.{f.name} must be a finite number, got {v!r}")
        if not 0.0 <= self.p_max <= 1.0:
            raise ValueError(f"DetectionModel.p_max must be in [0, 1], got {self.p_max}")
        if self.d_scale <= 0 or self.edge_scale <= 0 or self.near_scale <= 0:
            raise ValueError("DetectionModel.d_scale, near_scale and edge_scale must be > 0")
        if not 0.0 <= self.persistence < 1.0:
            raise ValueError(f"DetectionModel.persistence must be in [0, 1), got {self.persistence}")
        if not 0.0 <= self.false_positive_rate <= 1.0:
            raise ValueError(f"DetectionModel.false_positive_rate must be in [0, 1], got {self.false_positive_rate}")
        for name in ("radial_scale", "lateral_scale", "radial_floor", "lateral_floor"):
            if getattr(self, name) < 0:
                raise ValueError(f"DetectionModel.{name} must be >= 0, got {getattr(self, name)}")
        object.__setattr__(self, "_perfect", self.p_max >= 1.0 and self.d50 >= 50.0 and self.edge50 >= 50.0
                           and self.near50 <= -50.0)

    @property
    def perfect(self) -> bool:
        """True when every visible object is measured (no random draw needed)."""
        return self._perfect

    def probability(self, distance: float, edge: float) -> float:
        a = min((distance - self.d50) / self.d_scale, 700.0)
        n = min((self.near50 - distance) / self.near_scale, 700.0)
        b = min((edge - self.edge50) / self.edge_scale, 700.0)
        return self.p_max / (1.0 + math.exp(a)) / (1.0 + math.exp(n)) / (1.0 + math.exp(b))


FITTED_PATH = Path(__file__).with_name("noise_model.json")


def _fitted_values(path: Path = FITTED_PATH) -> dict:
    """The fitted parameters in ``noise_model.json`` (empty when the file is absent)."""
    if not path.is_file():
        return {}
    try:
        data = json.loads(path.read_text())
    except (OSError, json.JSONDecodeError) as exc:
        raise ValueError(f"{path}: not a readable noise-model JSON file: {exc}") from None
    if not isinstance(data, dict):
        raise ValueError(f"{path}: expected a JSON object of NoiseModel fields")
    return {k: v for k, v in data.items() if not k.startswith("_")}


_FITTED = _fitted_values()


def _fitted_float(name: str, default: float) -> float:
    v = _FITTED.get(name, default)
    if not isinstance(v, (int, float)) or isinstance(v, bool):
        raise ValueError(f"{FITTED_PATH}: '{name}' must be a number, got {v!r}")
    return float(v)


def _fitted_detection(name: str) -> DetectionModel:
    v = _FITTED.get(name, {})
    if not isinstance(v, dict):
        raise ValueError(f"{FITTED_PATH}: '{name}' must be an object of DetectionModel fields")
    try:
        return DetectionModel(**v)
    except (TypeError, ValueError) as exc:
        raise ValueError(f"{FITTED_PATH}: '{name}': {exc}") from None


@dataclass(frozen=True)
class NoiseModel:
    """Measurement and odometry noise (standard deviations; metres, radians, seconds).

    Position noise of a percept at distance ``d`` (m) from the robot:
    radial (along the line of sight) ``radial_base + radial_per_m * d + radial_per_m2 * d**2``,
    lateral (across it) ``lateral_base + lateral_per_m * d``. Odometry: the motion over one control step
    gets noise ``odom_translation`` x its length (per component) and ``odom_rotation`` x its angle plus
    ``odom_rotation_per_m`` x its length; the odometry velocity reading gets ``odom_velocity`` (m/s)
    and ``odom_omega`` (rad/s). ``ball``, ``goal``, ``robot``: the ``DetectionModel`` of each kind (detection
    probability, dropouts, false positives, error scale). Field-line points (``IdealSensor.landmarks``): a
    point at distance ``d`` has radial std ``line_radial_base + line_radial_per_m * d + line_radial_per_m2 *
    d**2`` and lateral std ``line_lateral_base + line_lateral_per_m * d`` of its own, plus a camera-pitch
    error common to the frame (std ``line_pitch_sigma``, rad; it moves a point ``(d^2 + h^2) / h`` times that
    along the line of sight); a visible line gives ``line_density * d**-line_density_power / (1 + exp((d -
    line_density_d50) / line_density_d_scale))`` points per metre of its length at distance ``d``;
    ``line_false_rate`` false points per frame (mean) lie anywhere in view. ``enabled=False`` (or
    ``NoiseModel.zero()``) switches everything off. The position and detection defaults are those fitted to
    the real pipeline (``noise_model.json``, written by ``scripts/fit_noise_model.py``; the ``line_*`` values
    by ``scripts/fit_line_noise.py``) where that file exists.
    """

    enabled: bool = True
    radial_base: float = _fitted_float("radial_base", 0.01)
    radial_per_m: float = _fitted_float("radial_per_m", 0.02)
    radial_per_m2: float = _fitted_float("radial_per_m2", 0.01)
    lateral_base: float = _fitted_float("lateral_base", 0.005)
    lateral_per_m: float = _fitted_float("lateral_per_m", 0.01)
    odom_translation: float = 0.03
    odom_rotation: float = 0.03
    odom_rotation_per_m: float = 0.01
    odom_velocity: float = 0.01
    odom_omega: float = 0.02
    ball: DetectionModel = _fitted_detection("ball")
    goal: DetectionModel = _fitted_detection("goal")
    robot: DetectionModel = _fitted_detection("robot")
    line_radial_base: float = _fitted_float("line_radial_base", 0.005)
    line_radial_per_m: float = _fitted_float("line_radial_per_m", 0.0)
    line_radial_per_m2: float = _fitted_float("line_radial_per_m2", 0.01)
    line_lateral_base: float = _fitted_float("line_lateral_base", 0.005)
    line_lateral_per_m: float = _fitted_float("line_lateral_per_m", 0.003)
    line_pitch_sigma: float = _fitted_float("line_pitch_sigma", math.radians(0.3))
    line_density: float = _fitted_float("line_density", 20.0)
    line_density_power: float = _fitted_float("line_density_power", 1.0)
    line_density_d50: float = _fitted_float("line_density_d50", 50.0)
    line_density_d_scale: float = _fitted_float("line_density_d_scale", 1.0)
    line_false_rate: float = _fitted_float("line_false_rate", 0.0)

    def __post_init__(self) -> None:
        if not isinstance(self.enabled, bool):
            raise ValueError(f"NoiseModel.enabled must be a bool, got {self.enabled!r}")
        for f in fields(self):
            if f.name == "enabled":
                continue
            if f.name in _KINDS:
                if not isinstance(getattr(self, f.name), DetectionModel):
                    raise ValueError(f"NoiseModel.{f.name} must be a DetectionModel, got {getattr(self, f.name)!r}")
                continue
            v = getattr(self, f.name)
            if not (isinstance(v, (int, float)) and math.isfinite(v) and v >= 0):
                raise ValueError(f"NoiseModel.{f.name} must be a finite number >= 0, got {v!r}")
        if self.line_density_d_scale <= 0:
            raise ValueError(f"NoiseModel.line_density_d_scale must be > 0, got {self.line_density_d_scale!r}")

    @staticmethod
    def zero() -> "NoiseModel":
        return NoiseModel(enabled=False)

    @staticmethod
    def unfitted() -> "NoiseModel":
        """The hand-set model before any fit: the original position noise and perfect detection."""
        return NoiseModel(radial_base=0.01, radial_per_m=0.02, radial_per_m2=0.01, lateral_base=0.005,
                          lateral_per_m=0.01, ball=DetectionModel(), goal=DetectionModel(), robot=DetectionModel(),
                          line_radial_base=0.005, line_radial_per_m=0.0, line_radial_per_m2=0.01,
                          line_lateral_base=0.005, line_lateral_per_m=0.003, line_pitch_sigma=math.radians(0.3),
                          line_density=20.0, line_density_power=1.0, line_density_d50=50.0,
                          line_density_d_scale=1.0, line_false_rate=0.0)

    def to_dict(self) -> dict:
        """Plain JSON-ready values (detection models as nested objects)."""
        out: dict = {}
        for f in fields(self):
            v = getattr(self, f.name)
            out[f.name] = {g.name: getattr(v, g.name) for g in fields(v)} if isinstance(v, DetectionModel) else v
        return out

    @staticmethod
    def from_dict(values: dict) -> "NoiseModel":
        """Inverse of ``to_dict``; unknown keys (except ``_``-prefixed notes) are an error."""
        known = {f.name for f in fields(NoiseModel)}
        unknown = [k for k in values if k not in known and not k.startswith("_")]
        if unknown:
            raise ValueError(f"unknown NoiseModel fields {unknown}")
        kw = {k: (DetectionModel(**v) if k in _KINDS and isinstance(v, dict) else v)
              for k, v in values.items() if k in known}
        return NoiseModel(**kw)

    def detection(self, kind: str) -> DetectionModel:
        """The ``DetectionModel`` of ``kind`` (``ball``, ``goal`` or ``robot``)."""
        if kind not in _KINDS:
            raise KeyError(f"unknown object kind {kind!r}; choose from {_KINDS}")
        return getattr(self, kind)

    def sigmas(self, distance: float) -> tuple[float, float]:
        """(radial, lateral) standard deviation (m) at ``distance`` (m); zero when disabled."""
        if not self.enabled:
            return 0.0, 0.0
        d = distance
        return (self.radial_base + self.radial_per_m * d + self.radial_per_m2 * d * d,
                self.lateral_base + self.lateral_per_m * d)

    def line_sigmas(self, distance: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        """(radial, lateral) std (m) of a field-line point's own noise at ``distance`` (m), arrays; zero when
        disabled (the frame's common pitch error comes on top)."""
        d = np.asarray(distance, dtype=float)
        if not self.enabled:
            return np.zeros_like(d), np.zeros_like(d)
        return (self.line_radial_base + self.line_radial_per_m * d + self.line_radial_per_m2 * d * d,
                self.line_lateral_base + self.line_lateral_per_m * d)

    def line_points_per_metre(self, distance: np.ndarray) -> np.ndarray:
        """Expected field-line points per metre of visible line at ``distance`` (m)."""
        d = np.maximum(np.asarray(distance, dtype=float), 0.05)
        return self.line_density * d ** -self.line_density_power / (
            1.0 + np.exp(np.minimum((d - self.line_density_d50) / self.line_density_d_scale, 700.0)))


class NormalStream:
    """Standard normal numbers drawn in blocks from one generator (cheap to take one at a time)."""

    def __init__(self, rng: np.random.Generator, block: int = 4096) -> None:
        self.reset(rng, block)

    @property
    def generator(self) -> np.random.Generator:
        """The generator the numbers come from."""
        return self._rng

    def reset(self, rng: np.random.Generator, block: int = 4096) -> None:
        self._rng = rng
        self._block = block
        self._buf: list[float] = []
        self._i = 0

    def next(self) -> float:
        if self._i >= len(self._buf):
            self._buf = self._rng.standard_normal(self._block).tolist()
            self._i = 0
        v = self._buf[self._i]
        self._i += 1
        return v


class FieldOfView:
    """The camera's view on horizontal planes as half-planes ``a x + b y + c >= 0`` (robot frame)."""

    def __init__(self, camera: CameraModel, max_range: float = DETECTION_RANGE) -> None:
        if not (math.isfinite(max_range) and max_range > 0):
            raise ValueError(f"max_range must be a positive finite number, got {max_range!r}")
        self.camera = camera
        self.max_range = float(max_range)
        self.exact = not camera.has_distortion
        w, h = camera.width - 1, camera.height - 1
        corners = np.array([[0.0, 0.0], [w, 0.0], [w, h], [0.0, h]])
        rays = camera.pixel_rays(corners)
        centre_ray = camera.pixel_rays(np.array([[w / 2, h / 2]]))[0]
        normals = []
        for i in range(4):
            n = np.cross(rays[i], rays[(i + 1) % 4])
            if n @ centre_ray < 0:
                n = -n
            normals.append((n, 0.0))
        axis = camera.rotation_robot_from_camera[:, 2]  # optical axis in the robot frame
        normals.append((axis, 1e-6))
        self._normals = normals
        self._c = camera.centre_robot
        self._planes: dict[float, tuple[tuple[float, float, float], ...]] = {}

    @property
    def centre(self) -> tuple[float, float, float]:
        return float(self._c[0]), float(self._c[1]), float(self._c[2])

    def half_planes(self, z: float) -> tuple[tuple[float, float, float], ...]:
        """The (a, b, c) of each half-plane on the plane at height ``z``."""
        planes = self._planes.get(z)
        if planes is None:
            cx, cy, cz = self._c
            planes = tuple(
                (float(n[0]), float(n[1]), float(n[2] * (z - cz) - n[0] * cx - n[1] * cy - eps)) for n, eps in self._normals
            )
            self._planes[z] = planes
        return planes

    def in_image(self, x: float, y: float, z: float) -> bool:
        """Whether the robot-frame point projects inside the image (as ``CameraModel.in_view``)."""
        if not self.exact:
            return bool(self.camera.in_view(np.array([x, y, z])))
        for a, b, c in self.half_planes(z):
            if a * x + b * y + c < 0.0:
                return False
        return True

    def in_fov(self, x: float, y: float, z: float) -> bool:
        """In the image and within ``max_range`` of the robot centre (ground distance)."""
        return x * x + y * y <= self.max_range * self.max_range and self.in_image(x, y, z)


class IdealSensor:
    """Measures the observation slots from the true state once per control step.

    After ``measure`` the attribute ``slots`` maps each visible slot to a tuple
    ``(x, y, cxx, cxy, cyy, sigma)`` (robot frame, m, m^2); invisible slots are absent, and ``landmarks()``
    gives that step's field lines and goals (it needs the ``field``).
    """

    def __init__(
        self,
        camera: CameraModel,
        noise: NoiseModel | None = None,
        max_range: float = DETECTION_RANGE,
        robot_spec: RobotSpec = ROBOT,
        ball_spec: BallSpec = BALL,
        field: FieldGeometry | None = None,
    ) -> None:
        if field is not None and not isinstance(field, FieldGeometry):
            raise ValueError(f"field must be a FieldGeometry, got {type(field).__name__}")
        self.field = field
        self.fov = FieldOfView(camera, max_range)
        self.noise = noise if noise is not None else NoiseModel()
        self.robot_spec = robot_spec
        self.ball_spec = ball_spec
        self.slots: dict[str, tuple[float, float, float, float, float, float]] = {}
        self._z = {"ball": ball_spec.radius, "goal": 0.0, "robot": robot_spec.height / 2}
        n = self.noise
        def scales(d: DetectionModel) -> tuple[float, float, float, float]:
            return d.radial_scale, d.lateral_scale, d.radial_floor, d.lateral_floor

        self._scale = {"ball": scales(n.ball), "robot": scales(n.robot), **{s: scales(n.goal) for s in _GOAL_SLOTS}}
        self._detection_on = n.enabled and not all(
            d.perfect and d.false_positive_rate == 0.0 for d in (n.ball, n.goal, n.robot))
        self._half_fov = camera.hfov / 2
        self._hit_prev = {k: True for k in _KINDS}
        self._lines = _LineSampler(self)
        self._state: tuple | None = None  # (pose, robot-frame robot centres, target goal side) of the last measure

    def reset(self) -> None:
        """Start a new episode: forget the previous frame's hits and misses (dropout persistence)."""
        self._hit_prev = {k: True for k in _KINDS}
        self._lines.reset()

    def landmarks(self) -> FrameLandmarks:
        """The field landmarks of the latest ``measure``'s step (robot frame): the visible field-line points with
        the fitted line noise model, and each goal of the field whose posts are in view as a
        ``GoalMeasurement`` (the target goal: the measured goal slots of this step; the other goal: the same
        detection and noise model, drawn from the landmarks' own generator). Computed once per step."""
        if self.field is None:
            raise ValueError("IdealSensor.landmarks: the sensor has no field; build it with field=<the env's FieldGeometry>")
        if self._state is None:
            raise ValueError("IdealSensor.landmarks: call measure() first")
        return self._lines.landmarks(*self._state)

    def visible_line_samples(self) -> np.ndarray:
        """Robot-frame (K, 2) samples (every ``LINE_SAMPLE_SPACING``) of the true field lines that the latest
        ``measure``'s step could see: in the camera's floor view, within ``LINE_RANGE``, not behind a robot."""
        if self.field is None:
            raise ValueError("IdealSensor.visible_line_samples: the sensor has no field; build it with field=...")
        if self._state is None:
            raise ValueError("IdealSensor.visible_line_samples: call measure() first")
        pose, occ, _ = self._state
        return self._lines.visible(self.field, pose, occ)

    def measure(
        self,
        pose: tuple[float, float, float],
        ball_xy: tuple[float, float],
        goal_points: tuple[tuple[float, float], tuple[float, float], tuple[float, float]],
        robots: tuple[tuple[float, float, float], ...],
        normals: NormalStream,
    ) -> dict[str, tuple[float, float, float, float, float, float]]:
        """Field-frame true state -> visible slots (see ``slots``). ``goal_points`` = target goal centre,
        left post, right post; ``robots`` = poses of the other robots."""
        px, py, th = pose
        c, s = math.cos(th), math.sin(th)
        occ = []
        for rx, ry, _ in robots:
            dx, dy = rx - px, ry - py
            occ.append((c * dx + s * dy, -s * dx + c * dy))
        self._lines.step(normals)
        out: dict[str, tuple[float, float, float, float, float, float]] = {}
        fov = self.fov
        dx, dy = ball_xy[0] - px, ball_xy[1] - py
        self._add(out, "ball", c * dx + s * dy, -s * dx + c * dy, self._z["ball"], occ, -1, normals, fov)
        for slot, (gx, gy) in zip(("goal_centre", "goal_post_left", "goal_post_right"), goal_points):
            dx, dy = gx - px, gy - py
            self._add(out, slot, c * dx + s * dy, -s * dx + c * dy, 0.0, occ, -1, normals, fov)
        best = None
        zr = self._z["robot"]
        for i, (ox, oy) in enumerate(occ):
            if fov.in_fov(ox, oy, zr) and not self._occluded(ox, oy, zr, occ, i):
                d2 = ox * ox + oy * oy
                if best is None or d2 < best[0]:
                    best = (d2, ox, oy)
        if best is not None:
            self._noisy(out, "robot", best[1], best[2], normals)
        if self._detection_on:
            self._detect(out, normals)
        self.slots = out
        self._state = (pose, occ, 1 if goal_points[0][0] >= 0 else -1)
        return out

    @staticmethod
    def _uniform(normals: NormalStream) -> float:
        return 0.5 * (1.0 + math.erf(normals.next() / math.sqrt(2.0)))

    def _detect(self, out: dict, normals: NormalStream) -> None:
        """Drop visible objects the pipeline would miss and add its false positives (``DetectionModel``)."""
        for kind in _KINDS:
            dm: DetectionModel = getattr(self.noise, kind)
            slots = _GOAL_SLOTS if kind == "goal" else (kind,)
            present = [s for s in slots if s in out]
            if present:
                if dm.perfect:
                    self._hit_prev[kind] = True
                    continue
                x, y = out[present[0]][:2]
                p = dm.probability(math.hypot(x, y), abs(math.atan2(y, x)) / self._half_fov)
                rho = dm.persistence
                p = p + rho * (1.0 - p) if self._hit_prev[kind] else p * (1.0 - rho)
                hit = self._uniform(normals) < p
                self._hit_prev[kind] = hit
                if not hit:
                    for s in present:
                        del out[s]
            elif dm.false_positive_rate > 0.0 and self._uniform(normals) < dm.false_positive_rate:
                # A spurious measurement somewhere in view (a goal's only as its centre).
                d = 0.3 + (self.fov.max_range - 0.3) * self._uniform(normals)
                b = (2.0 * self._uniform(normals) - 1.0) * self._half_fov
                self._noisy(out, slots[0], d * math.cos(b), d * math.sin(b), normals)

    def _add(self, out, slot, x, y, z, occ, skip, normals, fov) -> None:
        if fov.in_fov(x, y, z) and not self._occluded(x, y, z, occ, skip):
            self._noisy(out, slot, x, y, normals)

    def _noisy(self, out, slot, x, y, normals: NormalStream) -> None:
        d = math.hypot(x, y)
        sr, sl = self.noise.sigmas(d)
        if sr == 0.0 and sl == 0.0:
            out[slot] = (x, y, 0.0, 0.0, 0.0, 0.0)
            return
        kr, kl, fr, fl = self._scale[slot]
        sr, sl = sr * kr, sl * kl
        if fr or fl:
            sr, sl = math.sqrt(sr * sr + fr * fr), math.sqrt(sl * sl + fl * fl)
        ux, uy = (x / d, y / d) if d > 1e-9 else (1.0, 0.0)
        nr, nl = normals.next() * sr, normals.next() * sl
        mx = x + ux * nr - uy * nl
        my = y + uy * nr + ux * nl
        vr, vl = sr * sr, sl * sl
        cxx = ux * ux * vr + uy * uy * vl
        cxy = ux * uy * (vr - vl)
        cyy = uy * uy * vr + ux * ux * vl
        out[slot] = (mx, my, cxx, cxy, cyy, max(sr, sl))

    def _occluded(self, x: float, y: float, z: float, occ, skip: int) -> bool:
        """Whether another robot (robot-frame centres ``occ``, all but index ``skip``) blocks the line
        of sight from the camera to (x, y, z): the ray passes through the robot's cylinder."""
        if not occ:
            return False
        cx, cy, cz = self.fov.centre
        r = self.robot_spec.radius
        hr = self.robot_spec.height
        dx, dy = x - cx, y - cy
        l2 = dx * dx + dy * dy
        if l2 < 1e-12:
            return False
        for i, (qx, qy) in enumerate(occ):
            if i == skip:
                continue
            wx, wy = qx - cx, qy - cy
            t = (wx * dx + wy * dy) / l2
            perp2 = wx * wx + wy * wy - t * t * l2
            if perp2 >= r * r:
                continue
            half = math.sqrt(r * r - perp2) / math.sqrt(l2)
            t_in, t_out = t - half, t + half
            if t_out <= 0.0 or t_in >= 1.0:
                continue
            # The ray descends (or climbs) linearly from the camera; it is lowest inside the cylinder at
            # its exit for a target below the camera.
            t_low = min(t_out, 1.0) if z <= cz else max(t_in, 0.0)
            if cz + (z - cz) * t_low < hr:
                return True
        return False

    def percepts(self) -> dict[str, Percept]:
        """The last measurement as ``Percept`` objects (visible slots only)."""
        return {
            slot: Percept(x=v[0], y=v[1], cov=np.array([[v[2], v[3]], [v[3], v[4]]]), visible=True, age=0.0)
            for slot, v in self.slots.items()
        }


class _LineSampler:
    """The landmarks of ``IdealSensor``: true line samples in view -> noisy line points; both goals."""

    def __init__(self, sensor: "IdealSensor") -> None:
        self.sensor = sensor
        self._samples: np.ndarray | None = None
        self._field: FieldGeometry | None = None
        self._parent: np.random.Generator | None = None
        self.rng = np.random.default_rng(0)
        self._step = 0
        self._cached: tuple[int, FrameLandmarks] | None = None
        self._other_hit = True
        fov = sensor.fov
        self._planes = np.array(fov.half_planes(0.0))  # (5, 3) on the floor
        self._perp = np.array([-1.0, 1.0])  # (ux, uy) reversed times this: the unit vector to the left
        self._eye2 = np.eye(2)
        # expected line points per sample against the distance (m), tabulated every cm
        self._density_d = np.linspace(0.0, LINE_RANGE + 0.1, int(100 * (LINE_RANGE + 0.1)) + 1)
        self._density_p = sensor.noise.line_points_per_metre(self._density_d) * LINE_SAMPLE_SPACING
        self._plane_scale = np.hypot(self._planes[:, 0], self._planes[:, 1])
        # robot-frame homogeneous (x, y, 1) -> (x, y, the half-plane values)
        self._xy_planes = np.column_stack([np.eye(3)[:, :2], self._planes.T])
        self._cam = np.array(fov.centre)

    def reset(self) -> None:
        self._other_hit = True
        self._cached = None

    def step(self, normals: "NormalStream") -> None:
        """A new step; a new generator behind ``normals`` (the env was seeded) spawns the landmarks' own."""
        self._step += 1
        g = normals.generator
        if g is not self._parent:
            self._parent = g
            seq = getattr(g.bit_generator, "seed_seq", None)
            self.rng = np.random.default_rng(seq.spawn(1)[0] if seq is not None else 0)

    def samples(self, field: FieldGeometry) -> np.ndarray:
        """Samples on the field's true lines every ``LINE_SAMPLE_SPACING``: field-frame (x, y, 1, tx, ty) (M, 5)
        with (tx, ty) the line's direction there times the sample spacing; in chunks of ``_CHUNK`` samples
        (``self._chunks``: each chunk's centre (x, y, 1) (C, 3) and radius (C,))."""
        if self._samples is None or self._field is not field:
            pieces = []
            for a, b in field.field_lines():
                length = float(np.hypot(*(b - a)))
                n = max(1, int(math.ceil(length / LINE_SAMPLE_SPACING)))
                t = (np.arange(n) + 0.5) / n
                tangent = np.tile((b - a) / n, (n, 1))
                pieces.append(np.column_stack([a + t[:, None] * (b - a), np.ones(n), tangent]))
            a0, a1 = field.centre_arc()
            r = field.centre_circle_radius
            n = max(8, int(math.ceil(r * (a1 - a0) / LINE_SAMPLE_SPACING)))
            ang = a0 + (np.arange(n) + 0.5) / n * (a1 - a0)
            step = r * (a1 - a0) / n
            pieces.append(np.column_stack([r * np.cos(ang), r * np.sin(ang), np.ones(n), -step * np.sin(ang),
                                           step * np.cos(ang)]))
            chunks, centres, radii, owner = [], [], [], []
            for piece in pieces:
                for k in range(0, len(piece), _CHUNK):
                    part = piece[k:k + _CHUNK]
                    c = part[:, :2].mean(axis=0)
                    centres.append((c[0], c[1], 1.0))
                    radii.append(float(np.hypot(*(part[:, :2] - c).T).max()) + 1e-6)
                    owner.append(np.full(len(part), len(chunks)))
                    chunks.append(part)
            self._samples = np.concatenate(chunks)
            self._owner = np.concatenate(owner)
            self._chunks = (np.array(centres), np.array(radii))
            self._goals = {side: (tuple(map(float, field.goal_centre(side))),
                                  *(tuple(map(float, q)) for q in field.goal_posts(side))) for side in field.goal_sides}
            self._field = field
        return self._samples

    def visible(self, field: FieldGeometry, pose, occ, tangents: bool = False) -> np.ndarray:
        """Robot-frame (K, 2) of the true line samples in the camera's floor view within ``LINE_RANGE`` and
        not hidden behind another robot; with ``tangents`` (K, 4): also the line's direction times the sample
        spacing (robot frame)."""
        samples = self.samples(field)
        px, py, th = pose
        c, s = math.cos(th), math.sin(th)
        # (x, y, 1) -> (robot x, y, the five half-plane values); (tx, ty) -> robot (tx, ty)
        m = np.zeros((5, 9))
        m[:3, :7] = np.array([[c, -s, 0.0], [s, c, 0.0], [-(c * px + s * py), s * px - c * py, 1.0]]) @ self._xy_planes
        m[3:, 7:] = ((c, -s), (s, c))
        # whole chunks out of range or out of view first (a chunk's radius as margin), then their samples
        centres, radii = self._chunks
        w = centres @ m[:3, :7]
        cx, cy = w[:, 0], w[:, 1]
        reach = LINE_RANGE + radii
        near = cx * cx + cy * cy <= reach * reach
        for k in range(5):
            near &= w[:, 2 + k] >= -radii * self._plane_scale[k]
        if not near.any():
            return np.zeros((0, 4 if tangents else 2))
        v = samples[near[self._owner]] @ m
        x, y = v[:, 0], v[:, 1]
        keep = x * x + y * y <= LINE_RANGE * LINE_RANGE
        fov = self.sensor.fov
        if fov.exact:
            for k in range(2, 7):
                keep &= v[:, k] >= 0.0
        else:
            keep &= fov.camera.in_view(np.stack([x, y, np.zeros(len(x))], axis=1))
        v = v[keep]
        if occ and len(v):
            v = v[self._unoccluded(v[:, 0], v[:, 1], occ)]
        return v[:, [0, 1, 7, 8]] if tangents else v[:, :2]

    def _unoccluded(self, x: np.ndarray, y: np.ndarray, occ) -> tuple[np.ndarray, np.ndarray]:
        """Whether the line of sight from the camera to each floor point misses every robot's cylinder (as
        ``IdealSensor._occluded`` for z = 0)."""
        cx, cy, cz = self._cam
        spec = self.sensor.robot_spec
        r, hr = spec.radius, spec.height
        dx, dy = x - cx, y - cy
        hidden = None
        for qx, qy in occ:
            wx, wy = qx - cx, qy - cy
            if wx < -r or wx * wx + wy * wy > (LINE_RANGE + r) ** 2:
                continue  # behind the camera or beyond every point
            if hidden is None:
                l2 = np.maximum(dx * dx + dy * dy, 1e-12)
                hidden = np.zeros(len(x), bool)
            t = (wx * dx + wy * dy) / l2
            perp2 = wx * wx + wy * wy - t * t * l2
            inside = perp2 < r * r
            if not inside.any():
                continue
            half = np.sqrt(np.maximum(r * r - perp2, 0.0) / l2)
            t_out = t + half
            # the ray is lowest inside the cylinder where it leaves it (or at the point)
            hidden |= inside & (t_out > 0.0) & (t - half < 1.0) & (cz * (1.0 - np.minimum(t_out, 1.0)) < hr)
        return np.ones(len(x), bool) if hidden is None else ~hidden

    def landmarks(self, pose, occ, target_side: int) -> FrameLandmarks:
        if self._cached is not None and self._cached[0] == self._step:
            return self._cached[1]
        sensor = self.sensor
        field = sensor.field
        lines = self._lines(self.visible(field, pose, occ, tangents=True))
        goals = []
        for side in field.goal_sides:
            g = self._target_goal() if side == target_side else self._other_goal(field, side, pose, occ)
            if g is not None:
                goals.append(g)
        out = FrameLandmarks(lines, tuple(goals))
        self._cached = (self._step, out)
        return out

    def _lines(self, samples: np.ndarray) -> LinePoints:
        """Noisy line points from the visible true samples (K, 4): x, y, tangent x, y (robot frame)."""
        nm = self.sensor.noise
        if not nm.enabled:
            xy = samples[:: max(1, int(round(0.1 / LINE_SAMPLE_SPACING))), :2]
            return LinePoints(xy, np.broadcast_to(np.eye(2) * 1e-6, (len(xy), 2, 2)))
        rng = self.rng
        m = len(samples)
        d = np.hypot(samples[:, 0], samples[:, 1])
        # expected points per sample; near lines give several, spread along the line over the sample's span
        u = rng.random(2 * m)
        count = (np.interp(d, self._density_d, self._density_p) + u[:m]).astype(np.int64)
        idx = np.repeat(np.arange(m), count) if count.max(initial=0) > 1 else np.flatnonzero(count)
        sub = samples[idx]
        off = (u[m: m + len(idx)] if len(idx) <= m else rng.random(len(idx))) - 0.5
        xy = sub[:, :2] + off[:, None] * sub[:, 2:]
        d = d[idx]
        n_false = int(rng.poisson(nm.line_false_rate)) if nm.line_false_rate > 0 else 0
        if n_false:
            fd = 0.3 + (LINE_RANGE - 0.3) * rng.random(n_false)
            fb = (2.0 * rng.random(n_false) - 1.0) * self.sensor._half_fov
            xy = np.concatenate([xy, np.stack([fd * np.cos(fb), fd * np.sin(fb)], axis=1)])
            d = np.concatenate([d, fd])
        n = len(d)
        if not n:
            return LinePoints.empty()
        h = float(self._cam[2])
        ray = xy - self._cam[:2]
        rd2 = ray[:, 0] * ray[:, 0] + ray[:, 1] * ray[:, 1]
        ur = ray / np.sqrt(np.maximum(rd2, 1e-18))[:, None]  # unit, along the line of sight
        sr = nm.line_radial_base + (nm.line_radial_per_m + nm.line_radial_per_m2 * d) * d
        sl = nm.line_lateral_base + nm.line_lateral_per_m * d
        k = (rd2 + h * h) * (nm.line_pitch_sigma / h)  # floor shift along the ray per pitch std
        z = rng.standard_normal((3, n))
        nr = sr * z[0] + k * z[2, 0]  # one pitch error for the whole frame
        nl = sl * z[1]
        out = xy + ur * nr[:, None] + ur[:, ::-1] * (nl[:, None] * self._perp)
        vl = sl * sl
        uu = ur[:, :, None] * ur[:, None, :]
        cov = vl[:, None, None] * self._eye2 + (sr * sr + k * k - vl)[:, None, None] * uu
        return LinePoints(out, cov)

    def _target_goal(self) -> GoalMeasurement | None:
        """The target goal as this step's measured goal slots have it (none when its posts were not measured)."""
        slots = self.sensor.slots
        posts = [slots.get(k) for k in ("goal_post_left", "goal_post_right")]
        if posts[0] is None and posts[1] is None:
            return None
        left, right = (None if v is None else Percept(v[0], v[1], cov=np.array([[v[2], v[3]], [v[3], v[4]]]))
                       for v in posts)
        return GoalMeasurement(post_left=left, post_right=right)

    def _other_goal(self, field: FieldGeometry, side: int, pose, occ) -> GoalMeasurement | None:
        """The non-target goal: its posts through the sensor's visibility, noise and goal detection model,
        with the landmarks' own random numbers."""
        sensor = self.sensor
        px, py, th = pose
        c, s = math.cos(th), math.sin(th)
        self.samples(field)
        names = ("goal_centre", "goal_post_left", "goal_post_right")
        pts = {}
        for name, (gx, gy) in zip(names, self._goals[side]):
            dx, dy = gx - px, gy - py
            x, y = c * dx + s * dy, -s * dx + c * dy
            if sensor.fov.in_fov(x, y, 0.0) and not sensor._occluded(x, y, 0.0, occ, -1):
                pts[name] = (x, y)
        if "goal_post_left" not in pts and "goal_post_right" not in pts:
            self._other_hit = True
            return None
        nm = sensor.noise
        stream = _GeneratorNormals(self.rng)
        if nm.enabled and not nm.goal.perfect:
            first = next(pts[k] for k in names if k in pts)
            dm = nm.goal
            p = dm.probability(math.hypot(*first), abs(math.atan2(first[1], first[0])) / sensor._half_fov)
            rho = dm.persistence
            p = p + rho * (1.0 - p) if self._other_hit else p * (1.0 - rho)
            self._other_hit = bool(self.rng.random() < p)
            if not self._other_hit:
                return None
        out: dict = {}
        for name in ("goal_post_left", "goal_post_right"):
            if name in pts:
                sensor._noisy(out, name, pts[name][0], pts[name][1], stream)
        left, right = (None if name not in out else
                       Percept(out[name][0], out[name][1],
                               cov=np.array([[out[name][2], out[name][3]], [out[name][3], out[name][4]]]))
                       for name in ("goal_post_left", "goal_post_right"))
        return GoalMeasurement(post_left=left, post_right=right)


class _GeneratorNormals:
    """``NormalStream.next`` straight from a generator (few numbers)."""

    def __init__(self, rng: np.random.Generator) -> None:
        self._rng = rng

    def next(self) -> float:
        return float(self._rng.standard_normal())


__all__ = ["DETECTION_RANGE", "LINE_RANGE", "LINE_SAMPLE_SPACING", "DetectionModel", "FITTED_PATH", "NoiseModel", "NormalStream", "FieldOfView", "IdealSensor", "SLOTS"]
