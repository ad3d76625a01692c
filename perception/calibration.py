"""Camera calibration: intrinsics from calibration-pattern images, extrinsics (the mounting pose) from
pixel <-> field-point correspondences.

Units: metres and radians inside; pixels for image points. Frames: the field frame of
``perception.field`` (or, by default, the robot frame itself when the robot pose is the identity),
the robot frame (x forward, y left, z up, origin on the floor under the robot centre) and OpenCV's
camera frame (x right, y down, z forward).
"""

from __future__ import annotations

import csv
import math
from dataclasses import dataclass, field
from pathlib import Path
from typing import Sequence

import numpy as np

from perception.camera import CameraModel, CameraMount, angles_from_rotation, field_to_robot
from perception.csv_rows import csv_number
from perception.field import FieldGeometry, get_field

IMAGE_SUFFIXES = (".png", ".jpg", ".jpeg", ".bmp", ".tif", ".tiff", ".pgm", ".ppm")
PATTERNS = ("chessboard", "circles", "acircles")


class CalibrationError(ValueError):
    """Calibration input that cannot give a trustworthy result; the message says why."""


# ---------------------------------------------------------------------------------------------------------
# Intrinsics
# ---------------------------------------------------------------------------------------------------------


@dataclass(frozen=True)
class PatternSpec:
    """A planar calibration target.

    ``columns`` x ``rows`` counts inner corners (chessboard) or circles (grids), as OpenCV's
    ``patternSize``. ``spacing`` is the square size (chessboard), the centre distance (symmetric
    circles) or the distance between neighbouring centres in a row *of the same parity*, divided by
    two — i.e. OpenCV's sample convention where an asymmetric grid point is ``((2 c + r % 2) s, r s)``.
    """

    kind: str = "chessboard"
    columns: int = 9
    rows: int = 6
    spacing: float = 0.025

    def __post_init__(self) -> None:
        if self.kind not in PATTERNS:
            raise ValueError(f"PatternSpec.kind must be one of {PATTERNS}, got {self.kind!r}")
        for name in ("columns", "rows"):
            v = getattr(self, name)
            if not isinstance(v, (int, np.integer)) or v < 2:
                raise ValueError(f"PatternSpec.{name} must be an integer >= 2, got {v!r}")
        if not (isinstance(self.spacing, (int, float)) and math.isfinite(self.spacing) and self.spacing > 0):
            raise ValueError(f"PatternSpec.spacing must be a positive number of metres, got {self.spacing!r}")

    @property
    def size(self) -> tuple[int, int]:
        return (int(self.columns), int(self.rows))

    def object_points(self) -> np.ndarray:
        """Pattern points (columns * rows, 3) on the target plane z = 0, metres, OpenCV's detection order."""
        pts = []
        for r in range(self.rows):
            for c in range(self.columns):
                if self.kind == "acircles":
                    pts.append(((2 * c + r % 2) * self.spacing, r * self.spacing, 0.0))
                else:
                    pts.append((c * self.spacing, r * self.spacing, 0.0))
        return np.asarray(pts, dtype=np.float32)


@dataclass(frozen=True)
class IntrinsicsResult:
    """What ``calibrate_intrinsics`` found: the camera (mount left at the default), the overall RMS
    reprojection error (px), the RMS error of each used view (px), and why each other view was dropped."""

    camera: CameraModel
    rms: float
    per_view_errors: dict[str, float]
    views_used: tuple[str, ...]
    views_rejected: dict[str, str] = field(default_factory=dict)

    def summary(self) -> str:
        lines = [
            f"views used: {len(self.views_used)} (rejected {len(self.views_rejected)})",
            f"RMS reprojection error: {self.rms:.3f} px",
            "K = " + np.array2string(self.camera.K, precision=2, suppress_small=True).replace("\n", "\n    "),
            "dist = " + np.array2string(self.camera.dist, precision=5, suppress_small=True),
        ]
        for name in self.views_used:
            lines.append(f"  {name}: {self.per_view_errors[name]:.3f} px")
        for name, why in self.views_rejected.items():
            lines.append(f"  {name}: dropped ({why})")
        return "\n".join(lines)


def detect_pattern(gray: np.ndarray, pattern: PatternSpec) -> np.ndarray | None:
    """Find the pattern in a grayscale image: (n, 2) float32 pixel points in OpenCV order, or None.

    Chessboard corners are refined to sub-pixel accuracy with ``cv2.cornerSubPix``; circle centres are
    blob centroids, already sub-pixel.
    """
    import cv2

    if pattern.kind == "chessboard":
        flags = cv2.CALIB_CB_ADAPTIVE_THRESH | cv2.CALIB_CB_NORMALIZE_IMAGE
        found, corners = cv2.findChessboardCorners(gray, pattern.size, flags=flags)
        if not found:
            return None
        # Window half-size: a third of the smallest corner spacing, so it never spans two corners.
        pts = corners.reshape(-1, 2)
        grid = pts.reshape(pattern.rows, pattern.columns, 2)
        spacing = min(
            float(np.min(np.linalg.norm(np.diff(grid, axis=1), axis=2))),
            float(np.min(np.linalg.norm(np.diff(grid, axis=0), axis=2))),
        )
        win = int(max(2, min(11, spacing / 3)))
        criteria = (cv2.TERM_CRITERIA_EPS + cv2.TERM_CRITERIA_MAX_ITER, 50, 1e-4)
        corners = cv2.cornerSubPix(gray, corners, (win, win), (-1, -1), criteria)
        return corners.reshape(-1, 2).astype(np.float32)
    flags = cv2.CALIB_CB_SYMMETRIC_GRID if pattern.kind == "circles" else cv2.CALIB_CB_ASYMMETRIC_GRID
    found, centres = cv2.findCirclesGrid(gray, pattern.size, flags=flags)
    if not found:
        return None
    return centres.reshape(-1, 2).astype(np.float32)


def list_images(folder: str | Path) -> list[Path]:
    folder = Path(folder)
    if not folder.exists():
        raise FileNotFoundError(f"image folder {folder} does not exist")
    if not folder.is_dir():
        raise CalibrationError(f"{folder} is not a folder of calibration images")
    try:
        files = sorted(p for p in folder.iterdir() if p.suffix.lower() in IMAGE_SUFFIXES)
    except OSError as exc:
        raise CalibrationError(f"cannot read image folder {folder}: {exc}") from None
    if not files:
        raise CalibrationError(f"image folder {folder} holds no images ({', '.join(IMAGE_SUFFIXES)})")
    return files


def calibrate_intrinsics(
    images: str | Path | Sequence[str | Path],
    pattern: PatternSpec,
    min_views: int = 5,
    outlier_factor: float = 3.0,
    min_outlier_px: float = 0.5,
    rational_model: bool = False,
) -> IntrinsicsResult:
    """Calibrate K and the distortion from images of ``pattern`` (a folder or a list of files).

    Views where the pattern is not found are dropped. After a first calibration, views whose RMS
    reprojection error exceeds both ``outlier_factor`` times the median and ``min_outlier_px`` are
    dropped and the camera is calibrated again. Raises ``CalibrationError`` for an unreadable folder,
    images of different sizes, or fewer than ``min_views`` usable views.
    """
    import cv2

    paths = list_images(images) if isinstance(images, (str, Path)) else [Path(p) for p in images]
    if not paths:
        raise CalibrationError("no calibration images given")
    rejected: dict[str, str] = {}
    names: list[str] = []
    image_points: list[np.ndarray] = []
    size: tuple[int, int] | None = None
    size_owner = ""
    for path in paths:
        gray = cv2.imread(str(path), cv2.IMREAD_GRAYSCALE)
        if gray is None:
            rejected[path.name] = "unreadable image"
            continue
        this = (gray.shape[1], gray.shape[0])
        if size is None:
            size, size_owner = this, path.name
        elif this != size:
            raise CalibrationError(
                f"inconsistent image sizes: {path.name} is {this[0]}x{this[1]} but {size_owner} is {size[0]}x{size[1]}"
            )
        pts = detect_pattern(gray, pattern)
        if pts is None:
            rejected[path.name] = f"{pattern.kind} {pattern.columns}x{pattern.rows} not found"
            continue
        names.append(path.name)
        image_points.append(pts)
    if size is None:
        raise CalibrationError("none of the calibration images could be read")
    return calibrate_from_points(
        names, image_points, pattern.object_points(), size, rejected, min_views, outlier_factor, min_outlier_px,
        rational_model,
    )


def calibrate_from_points(
    names: Sequence[str],
    image_points: Sequence[np.ndarray],
    object_points: np.ndarray,
    image_size: tuple[int, int],
    rejected: dict[str, str] | None = None,
    min_views: int = 5,
    outlier_factor: float = 3.0,
    min_outlier_px: float = 0.5,
    rational_model: bool = False,
) -> IntrinsicsResult:
    """The calibration step of ``calibrate_intrinsics`` on already-detected points (one (n, 2) array per view)."""
    import cv2

    if min_views < 1:
        raise ValueError(f"min_views must be >= 1, got {min_views}")
    rejected = dict(rejected or {})
    names = list(names)
    views = [np.asarray(p, dtype=np.float32).reshape(-1, 1, 2) for p in image_points]
    obj = np.asarray(object_points, dtype=np.float32).reshape(-1, 1, 3)

    def too_few(n: int) -> CalibrationError:
        why = "; ".join(f"{k}: {v}" for k, v in rejected.items()) or "none rejected"
        return CalibrationError(f"too few usable views: {n} < {min_views} ({why})")

    if len(views) < min_views:
        raise too_few(len(views))
    flags = cv2.CALIB_RATIONAL_MODEL if rational_model else 0
    w, h = image_size

    def run(idx: list[int]):
        rms, K, dist, rvecs, tvecs = cv2.calibrateCamera(
            [obj] * len(idx), [views[i] for i in idx], (w, h), None, None, flags=flags
        )
        errs = []
        for j, i in enumerate(idx):
            proj, _ = cv2.projectPoints(obj, rvecs[j], tvecs[j], K, dist)
            errs.append(float(np.sqrt(np.mean(np.sum((proj - views[i]) ** 2, axis=2)))))
        return float(rms), K, dist, np.asarray(errs)

    idx = list(range(len(views)))
    rms, K, dist, errs = run(idx)
    threshold = max(outlier_factor * float(np.median(errs)), min_outlier_px)
    keep = [i for i, e in zip(idx, errs) if e <= threshold]
    if len(keep) < len(idx):
        for i, e in zip(idx, errs):
            if e > threshold:
                rejected[names[i]] = f"outlier: {e:.2f} px > {threshold:.2f} px"
        if len(keep) < min_views:
            raise too_few(len(keep))
        idx = keep
        rms, K, dist, errs = run(idx)
    n_dist = 8 if rational_model else 5
    camera = CameraModel(K=K, dist=np.asarray(dist, dtype=float).reshape(-1)[:n_dist], width=int(w), height=int(h))
    return IntrinsicsResult(
        camera=camera,
        rms=rms,
        per_view_errors={names[i]: float(e) for i, e in zip(idx, errs)},
        views_used=tuple(names[i] for i in idx),
        views_rejected=rejected,
    )


# ---------------------------------------------------------------------------------------------------------
# Extrinsics
# ---------------------------------------------------------------------------------------------------------


@dataclass(frozen=True)
class Correspondence:
    """A marked pixel (u, v) and the field point (x, y, z, metres) it shows; ``name`` is the landmark or ''."""

    u: float
    v: float
    point: tuple[float, float, float]
    name: str = ""


@dataclass(frozen=True)
class ExtrinsicsResult:
    """The mounting pose found by PnP and its quality: RMS reprojection error (px) and RMS error (m) of
    the marked pixels back-projected onto their points' planes, per point and overall."""

    mount: CameraMount
    rms_px: float
    rms_plane_m: float
    errors_px: tuple[float, ...]
    errors_plane_m: tuple[float, ...]
    names: tuple[str, ...]

    def summary(self) -> str:
        m = self.mount
        lines = [
            f"height: {m.height * 1000:.1f} mm   offset: x {m.offset_x * 1000:.1f} mm, y {m.offset_y * 1000:.1f} mm",
            f"pitch: {math.degrees(m.pitch):.2f} deg   roll: {math.degrees(m.roll):.2f} deg   yaw: {math.degrees(m.yaw):.2f} deg",
            f"reprojection error: {self.rms_px:.2f} px RMS; on the floor: {self.rms_plane_m * 1000:.1f} mm RMS",
        ]
        for i, (name, ep, em) in enumerate(zip(self.names, self.errors_px, self.errors_plane_m)):
            lines.append(f"  {name or f'point {i}'}: {ep:.2f} px, {em * 1000:.1f} mm")
        return "\n".join(lines)


def read_correspondences(path: str | Path, field_geometry: FieldGeometry) -> list[Correspondence]:
    """Read a CSV with columns ``u, v`` and either ``landmark`` (a name from ``field_geometry.landmarks()``)
    or ``x, y[, z]`` (metres; z defaults to 0) on each row. Other columns are ignored."""
    path = Path(path)
    if not path.is_file():
        raise FileNotFoundError(f"correspondence file {path} does not exist")
    landmarks = field_geometry.landmarks()
    with path.open(newline="") as fh:
        reader = csv.DictReader(fh)
        cols = {c.strip().lower() for c in (reader.fieldnames or [])}
        if not {"u", "v"} <= cols:
            raise CalibrationError(f"{path}: needs columns 'u' and 'v', found {sorted(cols)}")
        if "landmark" not in cols and not {"x", "y"} <= cols:
            raise CalibrationError(f"{path}: needs a 'landmark' column or 'x' and 'y' columns")
        out = []
        for line, raw in enumerate(reader, start=2):
            row = {(k or "").strip().lower(): (v or "").strip() for k, v in raw.items()}
            u, v = _number(row, "u", path, line), _number(row, "v", path, line)
            name = row.get("landmark", "")
            if name:
                if name not in landmarks:
                    raise CalibrationError(
                        f"{path}:{line}: unknown landmark {name!r} on field {field_geometry.name}; "
                        f"known: {', '.join(sorted(landmarks))}"
                    )
                p = tuple(float(c) for c in landmarks[name])
            else:
                z = _number(row, "z", path, line) if row.get("z", "") else 0.0
                p = (_number(row, "x", path, line), _number(row, "y", path, line), z)
                name = f"({p[0]:.3f}, {p[1]:.3f}, {p[2]:.3f})"
            out.append(Correspondence(u, v, p, name))
    return out


def read_robot_pose_columns(path: str | Path) -> tuple[float, float, float] | None:
    """The robot pose (x, y, theta rad) from optional CSV columns ``robot_x, robot_y, robot_theta_deg``
    (all rows must agree), or None when the CSV has none."""
    path = Path(path)
    with path.open(newline="") as fh:
        reader = csv.DictReader(fh)
        cols = {(c or "").strip().lower() for c in (reader.fieldnames or [])}
        keys = ("robot_x", "robot_y", "robot_theta_deg")
        if not any(k in cols for k in keys):
            return None
        if not all(k in cols for k in keys):
            raise CalibrationError(f"{path}: robot pose needs all of the columns {', '.join(keys)}")
        poses = set()
        for line, raw in enumerate(reader, start=2):
            row = {(k or "").strip().lower(): (v or "").strip() for k, v in raw.items()}
            if any(row.get(k, "") for k in keys):
                poses.add(tuple(_number(row, k, path, line) for k in keys))
    if not poses:
        return None
    if len(poses) > 1:
        raise CalibrationError(f"{path}: rows disagree on the robot pose: {sorted(poses)}")
    x, y, th = poses.pop()
    return (x, y, math.radians(th))


def _number(row: dict[str, str], key: str, path: Path, line: int) -> float:
    return csv_number(row, key, path, line, CalibrationError)


def _check_geometry(points: np.ndarray) -> bool:
    """Refuse collinear or repeated points; return whether the points are coplanar."""
    centred = points - points.mean(axis=0)
    s = np.linalg.svd(centred, compute_uv=False)
    scale = max(float(s[0]), 1e-12)
    if s[0] < 1e-6 or s[1] / scale < 1e-3:
        raise CalibrationError(
            "the points are collinear (or coincide): PnP needs points spread in two directions, "
            "e.g. not only the goal posts and the goal centre"
        )
    return bool(s[2] / scale < 1e-3)


def solve_extrinsics(
    camera: CameraModel,
    correspondences: Sequence[Correspondence],
    robot_pose: tuple[float, float, float] = (0.0, 0.0, 0.0),
) -> ExtrinsicsResult:
    """Mounting pose from >= 4 pixel <-> field-point correspondences seen by a robot at ``robot_pose``
    (x, y, theta in the field frame; the default makes the field frame the robot frame).

    Coplanar points are solved with IPPE (both of its solutions tried), others with SQPnP; the best
    one is refined with Levenberg-Marquardt (``cv2.solvePnPRefineLM``). Raises ``CalibrationError`` for
    fewer than 4 points, collinear points, or a pose that puts the camera at or below the floor or
    the points behind it.
    """
    import cv2

    if len(correspondences) < 4:
        raise CalibrationError(f"PnP needs at least 4 points, got {len(correspondences)}")
    pts_field = np.array([c.point for c in correspondences], dtype=float)
    pts = field_to_robot(pts_field, np.asarray(robot_pose, dtype=float))
    px = np.array([(c.u, c.v) for c in correspondences], dtype=float)
    if not (np.all(np.isfinite(px)) and np.all(np.isfinite(pts))):
        raise CalibrationError("pixels and points must be finite")
    planar = _check_geometry(pts)
    K = np.asarray(camera.K, dtype=float)
    dist = np.asarray(camera.dist, dtype=float)
    obj = pts.reshape(-1, 1, 3)
    img = px.reshape(-1, 1, 2)
    candidates = []
    methods = [cv2.SOLVEPNP_IPPE] if planar else [cv2.SOLVEPNP_SQPNP]
    methods.append(cv2.SOLVEPNP_ITERATIVE if planar or len(pts) >= 6 else cv2.SOLVEPNP_SQPNP)
    for method in methods:
        try:
            n, rvecs, tvecs, _ = cv2.solvePnPGeneric(obj, img, K, dist, flags=method)
        except cv2.error:
            continue
        for r, t in zip(rvecs[:n], tvecs[:n]):
            r, t = cv2.solvePnPRefineLM(obj, img, K, dist, r.copy(), t.copy())
            candidates.append((r.reshape(3), t.reshape(3)))
    if not candidates:
        raise CalibrationError("PnP found no solution for these correspondences")

    def score(rt):
        r, t = rt
        proj, _ = cv2.projectPoints(obj, r, t, K, dist)
        return float(np.sqrt(np.mean(np.sum((proj.reshape(-1, 2) - px) ** 2, axis=1))))

    def centre_and_depths(rt):
        r, t = rt
        R, _ = cv2.Rodrigues(r)
        return -R.T @ t, (pts @ R.T + t)[:, 2], R

    valid = []
    for rt in candidates:
        centre, depths, _ = centre_and_depths(rt)
        if np.all(depths > 0):
            valid.append(rt)
    if not valid:
        raise CalibrationError("PnP puts the points behind the camera; check the pixel/point pairing")
    best = min(valid, key=score)
    centre, _, R = centre_and_depths(best)
    if centre[2] <= 0:
        raise CalibrationError(
            f"PnP puts the camera {centre[2] * 1000:.0f} mm below the floor; check the pixel/point pairing and heights"
        )
    pitch, roll, yaw = angles_from_rotation(R.T)
    mount = CameraMount(
        offset_x=float(centre[0]), offset_y=float(centre[1]), height=float(centre[2]), pitch=pitch, roll=roll, yaw=yaw
    )
    fitted = camera.with_mount(mount)
    errs_px = np.linalg.norm(fitted.project(pts) - px, axis=1)
    errs_m = []
    for p, q in zip(px, pts):
        back = fitted.pixel_to_plane(p, float(q[2]))
        errs_m.append(float(np.linalg.norm(back[:2] - q[:2])) if np.all(np.isfinite(back)) else float("nan"))
    errs_m = np.asarray(errs_m)
    return ExtrinsicsResult(
        mount=mount,
        rms_px=float(np.sqrt(np.mean(errs_px**2))),
        rms_plane_m=float(np.sqrt(np.nanmean(errs_m**2))) if np.any(np.isfinite(errs_m)) else float("nan"),
        errors_px=tuple(float(e) for e in errs_px),
        errors_plane_m=tuple(float(e) for e in errs_m),
        names=tuple(c.name for c in correspondences),
    )


def load_field(name: str | None = None, path: str | Path | None = None) -> FieldGeometry:
    """A named field or a lab field's ``.toml`` (``perception.field.get_field``), or from ``path`` a lab
    field's ``.toml`` or a JSON object of the same keys (``perception.field.field_from_table``; a JSON
    ``name`` names the field)."""
    import json

    from perception.field import field_from_table
    from perception.field import load_field as load_field_toml

    if path is None:
        return get_field(name or "division_b")
    path = Path(path)
    if not path.is_file():
        raise FileNotFoundError(f"field file {path} does not exist")
    if path.suffix == ".toml":
        return load_field_toml(path)
    try:
        values = json.loads(path.read_text())
    except json.JSONDecodeError as exc:
        raise CalibrationError(f"field file {path} is not valid JSON: {exc}") from None
    if not isinstance(values, dict):
        raise CalibrationError(f"field file {path} must hold a JSON object of field sizes")
    values = dict(values)
    values["label"] = values.pop("name", path.stem)
    try:
        return field_from_table(values, f"field file {path}")
    except ValueError as exc:
        raise CalibrationError(str(exc)) from None


__all__ = [
    "CalibrationError",
    "PatternSpec",
    "IntrinsicsResult",
    "ExtrinsicsResult",
    "Correspondence",
    "detect_pattern",
    "calibrate_intrinsics",
    "calibrate_from_points",
    "read_correspondences",
    "read_robot_pose_columns",
    "solve_extrinsics",
    "load_field",
]
