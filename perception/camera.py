"""Pinhole camera with OpenCV distortion, mounted on the robot.

Frames (see README): robot frame x forward, y left, z up, origin on the floor below the robot centre;
camera frame as OpenCV's (x right, y down, z along the optical axis).

The mounting pose is ``offset_x`` (forward), ``offset_y`` (left), ``height`` above the floor, and the
angles ``pitch`` (positive tilts the optical axis down), ``roll`` (about the optical axis, positive
turns the image clockwise as seen by the camera... i.e. a rotation about robot +x) and ``yaw``
(about robot +z, positive turns the camera left). The camera-to-robot rotation is
``Rz(yaw) @ Ry(pitch) @ Rx(roll) @ R_BASE`` where ``R_BASE`` maps the OpenCV axes onto the robot axes
for a camera looking straight forward.

The paper (Melo & Barros) gives the pose as a rotation of omega = 106.94 degrees about the x axis of a
z-up frame; that is pitch = omega - 90 = 16.94 degrees down.
"""

from __future__ import annotations

import math
import os
from dataclasses import dataclass, field, replace
from pathlib import Path

import numpy as np

R_BASE = np.array([[0.0, 0.0, 1.0], [-1.0, 0.0, 0.0], [0.0, -1.0, 0.0]])


def rot_x(a: float) -> np.ndarray:
    c, s = math.cos(a), math.sin(a)
    return np.array([[1.0, 0.0, 0.0], [0.0, c, -s], [0.0, s, c]])


def rot_y(a: float) -> np.ndarray:
    c, s = math.cos(a), math.sin(a)
    return np.array([[c, 0.0, s], [0.0, 1.0, 0.0], [-s, 0.0, c]])


def rot_z(a: float) -> np.ndarray:
    c, s = math.cos(a), math.sin(a)
    return np.array([[c, -s, 0.0], [s, c, 0.0], [0.0, 0.0, 1.0]])


def angles_from_rotation(r_robot_from_cam: np.ndarray) -> tuple[float, float, float]:
    """Inverse of the mounting convention: (pitch, roll, yaw) in radians from a camera-to-robot rotation."""
    m = np.asarray(r_robot_from_cam, dtype=float) @ R_BASE.T  # = Rz(yaw) Ry(pitch) Rx(roll)
    pitch = math.asin(-max(-1.0, min(1.0, m[2, 0])))
    yaw = math.atan2(m[1, 0], m[0, 0])
    roll = math.atan2(m[2, 1], m[2, 2])
    return pitch, roll, yaw


class CameraFileError(ValueError):
    """A camera YAML file that cannot be used; the message names the offending key."""


@dataclass(frozen=True)
class CameraMount:
    """Where the camera sits on the robot (metres, radians)."""

    offset_x: float = 0.09
    offset_y: float = 0.0
    height: float = 0.1714
    pitch: float = math.radians(16.94)
    roll: float = math.radians(-0.43)
    yaw: float = math.radians(-0.38)

    def __post_init__(self) -> None:
        for name in ("offset_x", "offset_y", "height", "pitch", "roll", "yaw"):
            v = getattr(self, name)
            if not (isinstance(v, (int, float)) and math.isfinite(v)):
                raise ValueError(f"CameraMount.{name} must be a finite number, got {v!r}")
        if self.height <= 0:
            raise ValueError(f"CameraMount.height must be above the floor (> 0), got {self.height}")

    def rotation(self) -> np.ndarray:
        """Camera-to-robot rotation matrix (3, 3)."""
        return rot_z(self.yaw) @ rot_y(self.pitch) @ rot_x(self.roll) @ R_BASE

    def translation(self) -> np.ndarray:
        """Camera centre in the robot frame (3,)."""
        return np.array([self.offset_x, self.offset_y, self.height])


PAPER_K = np.array([[642.41, 0.0, 322.80], [0.0, 642.54, 239.76], [0.0, 0.0, 1.0]])


@dataclass(frozen=True)
class CameraModel:
    """Intrinsics (OpenCV K and distortion), resolution and mounting pose.

    ``dist`` holds OpenCV's coefficients (k1, k2, p1, p2[, k3[, k4, k5, k6]]); only the rational
    polynomial model (up to 8 coefficients) is supported.
    """

    K: np.ndarray = field(default_factory=lambda: PAPER_K.copy())
    dist: np.ndarray = field(default_factory=lambda: np.zeros(5))
    width: int = 640
    height: int = 480
    mount: CameraMount = field(default_factory=CameraMount)

    def __post_init__(self) -> None:
        K = np.asarray(self.K, dtype=float)
        dist = np.asarray(self.dist, dtype=float).reshape(-1)
        if K.shape != (3, 3) or not np.all(np.isfinite(K)):
            raise ValueError(f"camera_matrix must be a finite 3x3 matrix, got shape {K.shape}")
        if K[0, 0] <= 0 or K[1, 1] <= 0 or not np.allclose(K[2], [0, 0, 1]) or K[1, 0] != 0:
            raise ValueError("camera_matrix must have positive fx, fy and last row [0, 0, 1]")
        if dist.size not in (4, 5, 8) or not np.all(np.isfinite(dist)):
            raise ValueError(f"distortion_coefficients must be 4, 5 or 8 finite values, got {dist.size}")
        if not (isinstance(self.width, (int, np.integer)) and isinstance(self.height, (int, np.integer))):
            raise ValueError("image width and height must be integers")
        if self.width <= 0 or self.height <= 0:
            raise ValueError("image width and height must be positive")
        K.setflags(write=False)
        dist.setflags(write=False)
        object.__setattr__(self, "K", K)
        object.__setattr__(self, "dist", dist)
        object.__setattr__(self, "width", int(self.width))
        object.__setattr__(self, "height", int(self.height))
        r_rc = self.mount.rotation()
        object.__setattr__(self, "_r_rc", r_rc)
        object.__setattr__(self, "_r_cr", r_rc.T.copy())
        object.__setattr__(self, "_t", self.mount.translation())
        object.__setattr__(self, "_r_fold2", self._fold_radius() ** 2)

    def _fold_radius(self) -> float:
        """Normalised radius where the radial distortion r * radial(r) stops increasing (inf if never,
        searched up to r = 20). Beyond it the polynomial folds back and far-off points would land in the
        image, so ``in_view`` refuses them."""
        if not np.any(self.dist != 0):
            return math.inf
        r = np.linspace(0.0, 20.0, 4001)
        xd, _ = self.distort_normalized(r, np.zeros_like(r))
        # radial part only: tangential terms are tiny and would spoil the test along the x axis
        d = np.zeros(8)
        d[: self.dist.size] = self.dist
        k1, k2, _, _, k3, k4, k5, k6 = d
        r2 = r * r
        rd = r * (1 + r2 * (k1 + r2 * (k2 + r2 * k3))) / (1 + r2 * (k4 + r2 * (k5 + r2 * k6)))
        bad = np.flatnonzero((np.diff(rd) <= 0) | ~np.isfinite(rd[1:]))
        return math.inf if bad.size == 0 else float(r[bad[0]])

    # --- pose ----------------------------------------------------------------------------------------
    @property
    def rotation_robot_from_camera(self) -> np.ndarray:
        return self._r_rc.copy()

    @property
    def centre_robot(self) -> np.ndarray:
        """Camera centre in the robot frame."""
        return self._t.copy()

    def rvec_tvec(self) -> tuple[np.ndarray, np.ndarray]:
        """OpenCV (rvec, tvec) mapping robot-frame points into the camera frame."""
        import cv2

        rvec, _ = cv2.Rodrigues(self._r_cr)
        return rvec.reshape(3), (-self._r_cr @ self._t).reshape(3)

    def with_mount(self, mount: CameraMount) -> "CameraModel":
        return replace(self, mount=mount)

    def scaled(self, width: int, height: int) -> "CameraModel":
        """The same camera delivering images resized to ``width`` x ``height``."""
        sx, sy = width / self.width, height / self.height
        K = self.K.copy()
        K[0] *= sx
        K[1] *= sy
        return replace(self, K=K, width=int(width), height=int(height))

    @property
    def hfov(self) -> float:
        """Horizontal field of view in radians (pinhole, ignoring distortion)."""
        fx, cx = self.K[0, 0], self.K[0, 2]
        return math.atan2(cx, fx) + math.atan2(self.width - cx, fx)

    # --- projection ------------------------------------------------------------------------------------
    def robot_to_camera(self, points: np.ndarray) -> np.ndarray:
        """Robot-frame points (..., 3) -> camera-frame points (..., 3)."""
        p = np.asarray(points, dtype=float)
        return (p - self._t) @ self._r_rc

    def camera_to_robot(self, points: np.ndarray) -> np.ndarray:
        p = np.asarray(points, dtype=float)
        return p @ self._r_cr + self._t

    def distort_normalized(self, xn: np.ndarray, yn: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        """Apply OpenCV's distortion model to normalised image coordinates."""
        d = np.zeros(8)
        d[: self.dist.size] = self.dist
        k1, k2, p1, p2, k3, k4, k5, k6 = d
        r2 = xn * xn + yn * yn
        radial = (1 + r2 * (k1 + r2 * (k2 + r2 * k3))) / (1 + r2 * (k4 + r2 * (k5 + r2 * k6)))
        xd = xn * radial + 2 * p1 * xn * yn + p2 * (r2 + 2 * xn * xn)
        yd = yn * radial + p1 * (r2 + 2 * yn * yn) + 2 * p2 * xn * yn
        return xd, yd

    @property
    def has_distortion(self) -> bool:
        return bool(np.any(self.dist != 0))

    def project_camera(self, points_cam: np.ndarray) -> np.ndarray:
        """Camera-frame points (..., 3) -> pixels (..., 2). Points behind the camera give NaN."""
        p = np.asarray(points_cam, dtype=float)
        z = p[..., 2]
        with np.errstate(divide="ignore", invalid="ignore"):
            xn = np.where(z > 0, p[..., 0] / z, np.nan)
            yn = np.where(z > 0, p[..., 1] / z, np.nan)
        if self.has_distortion:
            xn, yn = self.distort_normalized(xn, yn)
        K = self.K
        u = K[0, 0] * xn + K[0, 1] * yn + K[0, 2]
        v = K[1, 1] * yn + K[1, 2]
        return np.stack([u, v], axis=-1)

    def project(self, points_robot: np.ndarray) -> np.ndarray:
        """Robot-frame points (..., 3) -> pixels (..., 2); NaN for points behind the camera.

        Agrees with ``cv2.projectPoints`` with ``rvec_tvec()`` for points in front of the camera.
        """
        return self.project_camera(self.robot_to_camera(points_robot))

    def project_field(self, points_field: np.ndarray, robot_pose: np.ndarray) -> np.ndarray:
        """Field-frame points (..., 3) seen from a robot at ``robot_pose`` = (x, y, theta) -> pixels."""
        return self.project(field_to_robot(points_field, robot_pose))

    # --- back-projection ---------------------------------------------------------------------------------
    def undistort_pixels(self, pixels: np.ndarray) -> np.ndarray:
        """Pixels (..., 2) -> normalised undistorted image coordinates (..., 2); NaN for a pixel no ray
        maps to (beyond the distortion polynomial's largest radius)."""
        px = np.asarray(pixels, dtype=float)
        shape = px.shape
        flat = px.reshape(-1, 2)
        K = self.K
        yd = (flat[:, 1] - K[1, 2]) / K[1, 1]
        xd = (flat[:, 0] - K[0, 2] - K[0, 1] * yd) / K[0, 0]
        if not self.has_distortion:
            return np.stack([xd, yd], axis=-1).reshape(shape)
        # Newton's method on distort(x, y) = (xd, yd), started at the distorted point; converges to
        # machine precision in a few steps for any calibrated lens (OpenCV's fixed-point loop stops ~1e-5 px).
        x, y = xd.copy(), yd.copy()
        h = 1e-7
        for _ in range(20):
            fx, fy = self.distort_normalized(x, y)
            ex, ey = fx - xd, fy - yd
            if np.nanmax(np.abs(ex) + np.abs(ey), initial=0.0) < 1e-15:
                break
            ax, ay = self.distort_normalized(x + h, y)
            bx, by = self.distort_normalized(x, y + h)
            j11, j21 = (ax - fx) / h, (ay - fy) / h
            j12, j22 = (bx - fx) / h, (by - fy) / h
            det = j11 * j22 - j12 * j21
            x = x - (j22 * ex - j12 * ey) / det
            y = y - (-j21 * ex + j11 * ey) / det
        # A pixel beyond the largest radius the lens polynomial reaches (strong barrel distortion, image
        # corners) is the image of no ray: Newton then stops anywhere. Such pixels, and solutions beyond
        # the fold radius, give NaN rather than a wrong ray.
        fx, fy = self.distort_normalized(x, y)
        with np.errstate(invalid="ignore"):
            bad = ~(np.abs(fx - xd) + np.abs(fy - yd) < 1e-10) | ~(x * x + y * y < self._r_fold2)
        x = np.where(bad, np.nan, x)
        y = np.where(bad, np.nan, y)
        return np.stack([x, y], axis=-1).reshape(shape)

    def pixel_rays(self, pixels: np.ndarray) -> np.ndarray:
        """Pixels (..., 2) -> unit-free ray directions in the robot frame (..., 3)."""
        n = self.undistort_pixels(pixels)
        rays_cam = np.concatenate([n, np.ones(n.shape[:-1] + (1,))], axis=-1)
        return rays_cam @ self._r_cr

    def pixel_to_plane(self, pixels: np.ndarray, z: float = 0.0) -> np.ndarray:
        """Back-project pixels (..., 2) onto the horizontal plane at height ``z`` (robot frame).

        Returns robot-frame points (..., 3). Pixels whose ray does not meet the plane in front of the
        camera (at or above the plane's horizon) give NaN.
        """
        rays = self.pixel_rays(pixels)
        dz = rays[..., 2]
        with np.errstate(divide="ignore", invalid="ignore"):
            s = (z - self._t[2]) / dz
        s = np.where(np.isfinite(s) & (s > 0), s, np.nan)
        return self._t + rays * s[..., None]

    def pixel_to_floor(self, pixels: np.ndarray) -> np.ndarray:
        """Back-project pixels onto the floor (z = 0): robot-frame (x, y) points (..., 2), NaN above the horizon."""
        return self.pixel_to_plane(pixels, 0.0)[..., :2]

    # --- visibility ---------------------------------------------------------------------------------------
    def in_view(self, points_robot: np.ndarray, margin_px: float = 0.0) -> np.ndarray:
        """Whether robot-frame points (..., 3) project inside the image (shrunk by ``margin_px``).

        With distortion, points beyond the radius where the distortion polynomial folds back are never in
        view (the polynomial would map some of them into the image although the lens cannot see them)."""
        pc = self.robot_to_camera(points_robot)
        uv = self.project_camera(pc)
        with np.errstate(invalid="ignore", divide="ignore"):
            rn2 = (pc[..., 0] ** 2 + pc[..., 1] ** 2) / pc[..., 2] ** 2
            return (
                (pc[..., 2] > 1e-6)
                & (rn2 < self._r_fold2)
                & (uv[..., 0] >= margin_px)
                & (uv[..., 0] <= self.width - 1 - margin_px)
                & (uv[..., 1] >= margin_px)
                & (uv[..., 1] <= self.height - 1 - margin_px)
            )

    def horizon_row(self, u: float | None = None) -> float:
        """Image row of the floor's horizon (the vanishing line of z = const) at column ``u``
        (default: the principal point's column). Pinhole, ignoring distortion."""
        u = self.K[0, 2] if u is None else float(u)
        # Horizon: rays with zero z-component in the robot frame. Ray in camera frame r = K^-1 [u, v, 1].
        Kinv = np.linalg.inv(self.K)
        a = self._r_rc[2] @ Kinv  # z-component of robot-frame ray as a linear function of (u, v, 1)
        if abs(a[1]) < 1e-12:
            return float("nan")
        return float(-(a[0] * u + a[2]) / a[1])

    # --- file I/O -----------------------------------------------------------------------------------------
    def save(self, path: str | Path) -> None:
        """Write OpenCV FileStorage YAML (as OpenCV's calibration sample does, plus the mount pose)."""
        save_camera(self, path)

    @classmethod
    def load(cls, path: str | Path) -> "CameraModel":
        return load_camera(path)


def field_to_robot(points_field: np.ndarray, robot_pose: np.ndarray) -> np.ndarray:
    """Field-frame points (..., 2 or 3) -> robot-frame points, for a robot at (x, y, theta)."""
    p = np.asarray(points_field, dtype=float)
    x, y, th = (float(v) for v in robot_pose)
    c, s = math.cos(th), math.sin(th)
    dx, dy = p[..., 0] - x, p[..., 1] - y
    out = p.copy()
    out[..., 0] = c * dx + s * dy
    out[..., 1] = -s * dx + c * dy
    return out


def robot_to_field(points_robot: np.ndarray, robot_pose: np.ndarray) -> np.ndarray:
    """Robot-frame points (..., 2 or 3) -> field-frame points, for a robot at (x, y, theta)."""
    p = np.asarray(points_robot, dtype=float)
    x, y, th = (float(v) for v in robot_pose)
    c, s = math.cos(th), math.sin(th)
    out = p.copy()
    out[..., 0] = c * p[..., 0] - s * p[..., 1] + x
    out[..., 1] = s * p[..., 0] + c * p[..., 1] + y
    return out


_MOUNT_KEYS = ("mount_offset_x", "mount_offset_y", "mount_height", "mount_pitch_deg", "mount_roll_deg", "mount_yaw_deg")


def save_camera(camera: CameraModel, path: str | Path, include_mount: bool = True) -> None:
    """Write OpenCV FileStorage YAML. The file appears complete or not at all (written beside it, then
    renamed); a path that cannot be written raises OSError naming it."""
    import cv2

    path = Path(path)
    ensure_writable(path)
    tmp = path.with_name(f".{path.name}.tmp{os.getpid()}{path.suffix}")
    try:
        fs = cv2.FileStorage(str(tmp), cv2.FILE_STORAGE_WRITE)
        if not fs.isOpened():
            raise OSError(f"cannot write camera file {path}")
        try:
            fs.write("image_width", int(camera.width))
            fs.write("image_height", int(camera.height))
            fs.write("camera_matrix", np.asarray(camera.K, dtype=np.float64))
            fs.write("distortion_coefficients", np.asarray(camera.dist, dtype=np.float64).reshape(-1, 1))
            if include_mount:
                m = camera.mount
                for key, value in zip(
                    _MOUNT_KEYS,
                    (m.offset_x, m.offset_y, m.height, math.degrees(m.pitch), math.degrees(m.roll), math.degrees(m.yaw)),
                ):
                    fs.write(key, float(value))
        finally:
            fs.release()
        os.replace(tmp, path)
    except cv2.error as exc:
        raise OSError(f"cannot write camera file {path}: {_first_line(exc)}") from None
    finally:
        if tmp.exists():
            tmp.unlink()


def ensure_writable(path: str | Path) -> Path:
    """Raise OSError naming ``path`` unless a file can be written there (creating missing parent
    folders). Calibration commands call it before the work, so a finished result is never lost."""
    path = Path(path)
    if path.is_dir():
        raise OSError(f"cannot write {path}: it is a folder; give a file name")
    parent = path.parent
    try:
        parent.mkdir(parents=True, exist_ok=True)
    except OSError as exc:
        raise OSError(f"cannot write {path}: cannot create folder {parent} ({exc.strerror or exc})") from None
    if not parent.is_dir():
        raise OSError(f"cannot write {path}: {parent} is not a folder")
    if not os.access(parent, os.W_OK | os.X_OK) or (path.exists() and not os.access(path, os.W_OK)):
        raise OSError(f"cannot write {path}: permission denied")
    return path


def has_mount(path: str | Path) -> bool:
    """Whether a camera file holds a mounting pose."""
    return "mount_height" in _read_entries(Path(path))


# Limits beyond which a value is a typo or a broken calibration, not a lens (the file is refused).
MAX_ABS_DISTORTION = 1000.0
MAX_FOCAL_PX = 1e6
MAX_IMAGE_SIDE = 100_000
_ROS_DISTORTION_MODELS = {"plumb_bob": (4, 5), "rational_polynomial": (8,)}


def _read_entries(path: Path) -> dict:
    """The camera file's keys: matrices as float arrays, numbers as float, text as str.

    Two formats: OpenCV FileStorage (YAML starting with ``%YAML:1.0`` or using ``!!opencv-matrix``, or
    XML), read with cv2; anything else is read as YAML, with matrices as ``{rows, cols, data}``
    mappings (ROS ``camera_info``, as every ROS camera driver writes it)."""
    if not path.is_file():
        raise CameraFileError(f"camera file {path} does not exist")
    try:
        text = path.read_text(encoding="utf-8-sig")
    except (UnicodeDecodeError, OSError) as exc:
        raise CameraFileError(f"camera file {path} cannot be read as text: {exc}") from None
    head = text.lstrip()
    if head.startswith("%YAML:") or head.startswith("<?xml") or "!!opencv-matrix" in text:
        return _read_opencv(path)
    return _read_yaml(path, text)


def _read_opencv(path: Path) -> dict:
    import cv2

    try:
        fs = cv2.FileStorage(str(path), cv2.FILE_STORAGE_READ)
    except (cv2.error, SystemError) as exc:  # the Python binding may surface parser errors as SystemError
        raise CameraFileError(f"camera file {path} is not valid OpenCV YAML/XML: {_first_line(exc)}") from None
    if not fs.isOpened():
        raise CameraFileError(f"camera file {path} cannot be opened as OpenCV FileStorage")
    out: dict = {}
    try:
        root = fs.root()
        if not root.isMap():
            if root.empty() or root.isNone():
                return out
            raise CameraFileError(f"camera file {path}: expected a mapping of keys at the top level")
        for key in root.keys():
            node = fs.getNode(key)
            if node.isMap():
                try:
                    m = node.mat()
                except (cv2.error, SystemError):
                    raise CameraFileError(
                        f"camera file {path}: key '{key}' is not a valid matrix (rows x cols must match the "
                        f"number of data values, and dt must be given)"
                    ) from None
                out[key] = None if m is None else np.asarray(m, dtype=float)
            elif node.isReal() or node.isInt():
                out[key] = float(node.real())
            elif node.isString():
                out[key] = node.string()
            else:
                out[key] = None
    finally:
        fs.release()
    return out


def _read_yaml(path: Path, text: str) -> dict:
    import yaml

    try:
        doc = yaml.safe_load(text)
    except yaml.YAMLError as exc:
        raise CameraFileError(f"camera file {path} is not valid YAML: {' '.join(str(exc).split())}") from None
    if not isinstance(doc, dict):
        raise CameraFileError(
            f"camera file {path}: expected a mapping of keys (ROS camera_info or OpenCV FileStorage YAML), "
            f"got {type(doc).__name__} {doc!r:.40}"
        )
    out: dict = {}
    for key, value in doc.items():
        key = str(key)
        if isinstance(value, dict) and "data" in value:
            out[key] = _yaml_matrix(path, key, value)
        elif isinstance(value, list):
            raise CameraFileError(
                f"camera file {path}: key '{key}' is a plain list; write matrices as {{rows, cols, data}} "
                f"(ROS camera_info) or as OpenCV FileStorage YAML (!!opencv-matrix)"
            )
        elif isinstance(value, str):
            v = _yaml_number(value)
            out[key] = value if v is None or key in ("camera_name", "distortion_model") else v
        else:
            out[key] = _yaml_number(value) if isinstance(value, (int, float)) else None
    return out


def _yaml_number(v) -> float | None:
    """A YAML scalar as a number; also text such as ``1e30``, which YAML 1.1 (PyYAML) reads as a string."""
    if isinstance(v, bool):
        return None
    if isinstance(v, (int, float)):
        return float(v)
    if isinstance(v, str) and v.strip():
        try:
            return float(v)
        except ValueError:
            return None
    return None


def _yaml_matrix(path: Path, key: str, node: dict) -> np.ndarray:
    """A ``{rows, cols, data}`` matrix (ROS camera_info / OpenCV layout) as a (rows, cols) array."""
    rows, cols, data = node.get("rows"), node.get("cols"), node.get("data")
    for name, v in (("rows", rows), ("cols", cols)):
        if isinstance(v, bool) or not isinstance(v, int) or v < 0:
            raise CameraFileError(f"camera file {path}: key '{key}': '{name}' must be a non-negative integer, got {v!r}")
    if not isinstance(data, list):
        raise CameraFileError(f"camera file {path}: key '{key}': 'data' must be a list of numbers")
    nums = [_yaml_number(v) for v in data]
    if any(v is None for v in nums):
        raise CameraFileError(f"camera file {path}: key '{key}': 'data' must hold only numbers")
    if len(data) != rows * cols:
        raise CameraFileError(
            f"camera file {path}: key '{key}': rows x cols = {rows} x {cols} = {rows * cols} but 'data' has {len(data)} values"
        )
    return np.asarray(nums, dtype=float).reshape(rows, cols)


def _first_line(exc: BaseException) -> str:
    lines = [ln.strip() for ln in str(exc).splitlines() if ln.strip()]
    return lines[-1] if lines else type(exc).__name__


def load_camera(path: str | Path, default_mount: CameraMount | None = None, require_mount: bool = False) -> CameraModel:
    """Read a camera file: OpenCV FileStorage YAML/XML (as ``save_camera`` and OpenCV's calibration
    sample write it) or ROS ``camera_info`` YAML. Without mount keys the mount is ``default_mount`` (or
    the paper's default); with ``require_mount`` a missing mount is an error. Every problem raises
    CameraFileError naming the file and the key."""
    path = Path(path)
    entries = _read_entries(path)

    def matrix(key: str, shapes: tuple[tuple[int, ...], ...]) -> np.ndarray:
        if key not in entries:
            raise CameraFileError(f"camera file {path}: missing key '{key}'")
        m = entries[key]
        if not isinstance(m, np.ndarray):
            raise CameraFileError(f"camera file {path}: key '{key}' is not a matrix")
        if m.shape not in shapes and m.reshape(-1).shape not in shapes:
            raise CameraFileError(f"camera file {path}: key '{key}' has shape {m.shape}, expected one of {shapes}")
        if not np.all(np.isfinite(m)):
            raise CameraFileError(f"camera file {path}: key '{key}' has non-finite values")
        return m

    def number(key: str, required: bool = True) -> float | None:
        if key not in entries:
            if required:
                raise CameraFileError(f"camera file {path}: missing key '{key}'")
            return None
        v = entries[key]
        if not isinstance(v, float):
            raise CameraFileError(f"camera file {path}: key '{key}' must be a number, got {v!r:.40}")
        if not math.isfinite(v):
            raise CameraFileError(f"camera file {path}: key '{key}' is not finite")
        return v

    K = matrix("camera_matrix", ((3, 3),))
    model = entries.get("distortion_model")
    if model is not None and str(model) not in _ROS_DISTORTION_MODELS:
        raise CameraFileError(
            f"camera file {path}: key 'distortion_model' is {model!r}; supported: {', '.join(_ROS_DISTORTION_MODELS)}"
        )
    raw = entries.get("distortion_coefficients")
    if isinstance(raw, np.ndarray) and raw.size == 0:
        dist = np.zeros(5)  # ROS drivers write an empty D for a lens without distortion
    else:
        dist = matrix("distortion_coefficients", ((4,), (5,), (8,))).reshape(-1)
    if model is not None and dist.size not in _ROS_DISTORTION_MODELS[str(model)] and np.any(dist != 0):
        raise CameraFileError(
            f"camera file {path}: key 'distortion_coefficients' has {dist.size} values but "
            f"distortion_model {model} takes {' or '.join(map(str, _ROS_DISTORTION_MODELS[str(model)]))}"
        )
    big = np.flatnonzero(np.abs(dist) > MAX_ABS_DISTORTION)
    if big.size:
        raise CameraFileError(
            f"camera file {path}: key 'distortion_coefficients' value {dist[big[0]]:g} (index {big[0]}) is beyond "
            f"+-{MAX_ABS_DISTORTION:g}; that is no lens (re-run calibrate intrinsics)"
        )
    for key in ("rectification_matrix", "projection_matrix"):  # ROS extras: checked, not used
        if key in entries:
            matrix(key, ((3, 3),) if key == "rectification_matrix" else ((3, 4),))
    w = number("image_width")
    h = number("image_height")
    for key, v in (("image_width", w), ("image_height", h)):
        if v <= 0 or v != int(v) or v > MAX_IMAGE_SIDE:
            raise CameraFileError(f"camera file {path}: key '{key}' must be a positive integer <= {MAX_IMAGE_SIDE}, got {v:g}")
    if not (0 < K[0, 0] <= MAX_FOCAL_PX and 0 < K[1, 1] <= MAX_FOCAL_PX):
        raise CameraFileError(
            f"camera file {path}: key 'camera_matrix' focal lengths fx = {K[0, 0]:g}, fy = {K[1, 1]:g} px must be in (0, {MAX_FOCAL_PX:g}]"
        )
    if not (0 <= K[0, 2] <= w and 0 <= K[1, 2] <= h):
        raise CameraFileError(
            f"camera file {path}: key 'camera_matrix' principal point ({K[0, 2]:g}, {K[1, 2]:g}) lies outside the "
            f"{int(w)}x{int(h)} image"
        )
    values = {k: number(k, required=False) for k in _MOUNT_KEYS}
    present = [k for k, v in values.items() if v is not None]
    if present and len(present) != len(_MOUNT_KEYS):
        missing = [k for k in _MOUNT_KEYS if values[k] is None]
        raise CameraFileError(f"camera file {path}: mount pose incomplete, missing key '{missing[0]}'")
    if present:
        if values["mount_height"] <= 0:
            raise CameraFileError(
                f"camera file {path}: key 'mount_height' = {values['mount_height']} puts the camera below the floor"
            )
        mount = CameraMount(
            offset_x=values["mount_offset_x"],
            offset_y=values["mount_offset_y"],
            height=values["mount_height"],
            pitch=math.radians(values["mount_pitch_deg"]),
            roll=math.radians(values["mount_roll_deg"]),
            yaw=math.radians(values["mount_yaw_deg"]),
        )
    elif require_mount:
        raise CameraFileError(f"camera file {path}: missing key 'mount_height' (no mounting pose; run calibrate extrinsics)")
    else:
        mount = default_mount or CameraMount()
    try:
        return CameraModel(K=K, dist=dist, width=int(w), height=int(h), mount=mount)
    except ValueError as exc:
        raise CameraFileError(f"camera file {path}: {exc}") from None


DEFAULT_CAMERA = CameraModel()

__all__ = [
    "CameraModel",
    "CameraMount",
    "CameraFileError",
    "DEFAULT_CAMERA",
    "PAPER_K",
    "R_BASE",
    "field_to_robot",
    "robot_to_field",
    "load_camera",
    "save_camera",
    "ensure_writable",
    "has_mount",
    "MAX_ABS_DISTORTION",
    "angles_from_rotation",
    "rot_x",
    "rot_y",
    "rot_z",
]
