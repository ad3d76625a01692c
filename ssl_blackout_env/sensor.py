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
from perception.field import BALL, ROBOT, BallSpec, RobotSpec
from perception.observation import SLOTS
from perception.percept import Percept

DETECTION_RANGE = 3.5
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
    probability, dropouts, false positives, error scale). ``enabled=False`` (or ``NoiseModel.zero()``)
    switches everything off. The position and detection defaults are those fitted to the real pipeline
    (``noise_model.json``, written by ``scripts/fit_noise_model.py``) where that file exists.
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

    @staticmethod
    def zero() -> "NoiseModel":
        return NoiseModel(enabled=False)

    @staticmethod
    def unfitted() -> "NoiseModel":
        """The hand-set model before any fit: the original position noise and perfect detection."""
        return NoiseModel(radial_base=0.01, radial_per_m=0.02, radial_per_m2=0.01, lateral_base=0.005,
                          lateral_per_m=0.01, ball=DetectionModel(), goal=DetectionModel(), robot=DetectionModel())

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


class NormalStream:
    """Standard normal numbers drawn in blocks from one generator (cheap to take one at a time)."""

    def __init__(self, rng: np.random.Generator, block: int = 4096) -> None:
        self.reset(rng, block)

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
    ``(x, y, cxx, cxy, cyy, sigma)`` (robot frame, m, m^2); invisible slots are absent.
    """

    def __init__(
        self,
        camera: CameraModel,
        noise: NoiseModel | None = None,
        max_range: float = DETECTION_RANGE,
        robot_spec: RobotSpec = ROBOT,
        ball_spec: BallSpec = BALL,
    ) -> None:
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

    def reset(self) -> None:
        """Start a new episode: forget the previous frame's hits and misses (dropout persistence)."""
        self._hit_prev = {k: True for k in _KINDS}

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


__all__ = ["DETECTION_RANGE", "DetectionModel", "FITTED_PATH", "NoiseModel", "NormalStream", "FieldOfView", "IdealSensor", "SLOTS"]
