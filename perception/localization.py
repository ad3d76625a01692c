"""Ground-aware localisation: a detection box -> where the object stands relative to the robot.

Two ways from a box to a floor position (robot frame: x forward, y left, metres):

- ``regression`` (the paper's): a per-class linear map predicts the pixel where the object touches the
  floor; that pixel is back-projected onto the floor (z = 0).
- ``geometric``: no fitted map. The ball's box centre is cast onto the plane z = ball radius (the ball
  centre's height). A robot's box bottom-centre is cast onto the floor, which gives the nearest point
  of its body, and moved one robot radius further along the viewing direction (this measured better
  than casting the box centre onto z = robot height / 2, which lands ~5 cm short: see
  docs/localization.md). For both, the small perspective/distortion offset between the box and the
  object's centre is then removed by iterating on the box the model (sphere; upright cylinder)
  predicts for the estimate. A goal's box bottom-centre is cast onto the floor.

``method="auto"`` uses, per class and distance band, the method whose held-out floor error on the
fitted samples was smaller in that band (the regression only when it is better by more than one
standard error) (``fit_ground_regression`` records the choice; a box's band is
the distance of its geometric estimate from the camera). Regression files without per-band figures
fall back to the class-wide contact-pixel residuals; without a regression, geometric.

Covariance: each box coordinate gets independent pixel noise (``PixelNoise``); it is propagated
linearly into the contact pixel, the regression's held-out residual covariance is added, and the sum
is pushed through the Jacobian of the back-projection (central differences).
"""

from __future__ import annotations

import math
from dataclasses import dataclass
from typing import Iterable

import numpy as np

from perception.camera import CameraModel
from perception.detection import Detection
from perception.field import BALL, ROBOT, BallSpec, RobotSpec
from perception.ground_regression import GroundRegression, class_name
from perception.percept import ObjectClass, Percept

METHODS = ("auto", "regression", "geometric")

_CENTRE = np.array([[0.5, 0.0, 0.5, 0.0], [0.0, 0.5, 0.0, 0.5]])
_BOTTOM_CENTRE = np.array([[0.5, 0.0, 0.5, 0.0], [0.0, 0.0, 0.0, 1.0]])


@dataclass(frozen=True)
class PixelNoise:
    """Standard deviation of each box coordinate (px): ``box_sigma_px`` plus ``box_sigma_frac`` of the
    box's larger side, combined in quadrature. Defaults describe a good detector on a 640x480 frame."""

    box_sigma_px: float = 1.0
    box_sigma_frac: float = 0.02

    def __post_init__(self) -> None:
        for name in ("box_sigma_px", "box_sigma_frac"):
            v = getattr(self, name)
            if not (isinstance(v, (int, float)) and math.isfinite(v) and v >= 0):
                raise ValueError(f"PixelNoise.{name} must be a finite number >= 0, got {v!r}")

    def sigma(self, box: tuple[float, float, float, float]) -> float:
        size = max(box[2] - box[0], box[3] - box[1])
        return math.hypot(self.box_sigma_px, self.box_sigma_frac * size)


@dataclass(frozen=True)
class Localization:
    """One localised detection: the Percept plus how it was obtained (``method``, the back-projected
    ``pixel`` and the ``plane_z`` it was cast onto)."""

    percept: Percept
    cls: ObjectClass
    method: str
    pixel: tuple[float, float]
    plane_z: float

    @property
    def distance(self) -> float:
        return self.percept.distance

    @property
    def bearing(self) -> float:
        return self.percept.bearing


class GroundLocalizer:
    """Locate detections on the floor with a calibrated, mounted camera.

    ``camera``: intrinsics and mount (its resolution must be the detection boxes' frame size).
    ``regression``: optional per-class ground-point regression for the same resolution.
    ``method``: ``"auto"`` | ``"regression"`` | ``"geometric"`` (see the module docstring).
    """

    def __init__(
        self,
        camera: CameraModel,
        regression: GroundRegression | None = None,
        method: str = "auto",
        noise: PixelNoise = PixelNoise(),
        ball: BallSpec = BALL,
        robot: RobotSpec = ROBOT,
    ) -> None:
        if method not in METHODS:
            raise ValueError(f"method must be one of {METHODS}, got {method!r}")
        if method == "regression" and regression is None:
            raise ValueError("method='regression' needs a ground regression (run calibrate ground-regression)")
        if regression is not None and (regression.image_width, regression.image_height) != (camera.width, camera.height):
            raise ValueError(
                f"ground regression was fitted on {regression.image_width}x{regression.image_height} frames "
                f"but the camera delivers {camera.width}x{camera.height}"
            )
        self.camera = camera
        self.regression = regression
        self.method = method
        self.noise = noise
        self.ball = ball
        self.robot = robot

    def method_for(self, cls: ObjectClass, box: Iterable[float] | None = None) -> str:
        """The method used for a box of class ``cls`` (with ``auto`` and a per-band choice the box's
        distance band decides; without ``box`` the class-wide choice)."""
        cls = ObjectClass(cls)
        if self.method == "regression":
            if not self.regression.has(cls):
                raise ValueError(f"method='regression' but the ground regression has no fit for '{class_name(cls)}'")
            return "regression"
        if self.method == "geometric" or self.regression is None or not self.regression.has(cls):
            return "geometric"
        fit = self.regression.fits[cls]
        if fit.band_methods and box is not None:
            d = self._band_distance(cls, np.asarray(box, dtype=float))
            if d is not None:
                return fit.method_at(d)
        if not math.isnan(fit.geometric_rmse_px) and fit.geometric_rmse_px < fit.cv_rmse_px:
            return "geometric"
        return "regression"

    def _band_distance(self, cls: ObjectClass, box: np.ndarray) -> float | None:
        """Distance (m) from the point below the camera of the box's geometric estimate (the
        regression's where the geometric one fails), as ``fit_ground_regression`` measures it."""
        for method in ("geometric", "regression"):
            est = self._estimate(cls, method, box)
            if est is not None:
                return float(np.hypot(*(est[4] - self.camera.centre_robot[:2])))
        return None

    def floor_from_camera(self, pixels: np.ndarray) -> np.ndarray:
        """Floor pixels (n, 2) -> floor positions (n, 2, m) relative to the point below the camera (the
        ``floor`` argument of ``fit_ground_regression``)."""
        return self.camera.pixel_to_plane(np.asarray(pixels, dtype=float), 0.0)[..., :2] - self.camera.centre_robot[:2]

    # --- the two maps: box -> pixel (+ its Jacobian in the box) and pixel -> robot-frame xy -------------
    def _pixel(self, cls: ObjectClass, method: str, box: np.ndarray) -> tuple[np.ndarray, np.ndarray, np.ndarray, float]:
        """Contact pixel, d(pixel)/d(box) (2, 4), model covariance (2, 2) px^2 and the plane height."""
        if method == "regression":
            fit = self.regression.fits[cls]
            return fit.predict(box), fit.box_jacobian, np.asarray(fit.cv_cov_px2), 0.0
        if cls == ObjectClass.BALL:
            return _CENTRE @ box, _CENTRE, np.zeros((2, 2)), self.ball.radius
        return _BOTTOM_CENTRE @ box, _BOTTOM_CENTRE, np.zeros((2, 2)), 0.0

    def _to_xy(self, cls: ObjectClass, method: str, pixels: np.ndarray, z: float) -> np.ndarray:
        """Pixels (..., 2) -> object positions (..., 2) in the robot frame."""
        p = self.camera.pixel_to_plane(pixels, z)[..., :2]
        if method == "geometric" and cls == ObjectClass.ROBOT:
            # The bottom edge shows the body's nearest point; the centre lies one radius further away.
            d = p - self.camera.centre_robot[:2]
            p = p + self.robot.radius * d / np.linalg.norm(d, axis=-1, keepdims=True)
        return p

    def _predicted_box(self, cls: ObjectClass, xy: np.ndarray) -> np.ndarray:
        if cls == ObjectClass.BALL:
            r = self.ball.radius
            return np.asarray(sphere_box(self.camera, np.array([xy[0], xy[1], r]), r, n=96))
        return np.asarray(cylinder_box(self.camera, xy, self.robot.radius, self.robot.height, n=96))

    def _refine(self, cls: ObjectClass, box: np.ndarray, px: np.ndarray, xy: np.ndarray, iterations: int = 4):
        """Correct the perspective (and distortion) offset between the box point the geometric method
        casts (ball: centre; robot: bottom-centre) and the image of the object's centre (ball) or nearest
        floor point (robot): move the cast pixel until the box predicted for the estimate (sphere;
        cylinder for robots) has the observed point there. Returns (pixel, xy), or (None, None) when
        the estimate leaves the camera's view."""
        a = _CENTRE if cls == ObjectClass.BALL else _BOTTOM_CENTRE
        z = self.ball.radius if cls == ObjectClass.BALL else 0.0
        target = a @ box
        for _ in range(iterations):
            try:
                pred = self._predicted_box(cls, xy)
            except ValueError:
                return None, None
            step = target - a @ pred
            px = px + step
            xy = self._to_xy(cls, "geometric", px, z)
            if not np.all(np.isfinite(xy)):
                return None, None
            if float(np.max(np.abs(step))) < 1e-4:
                break
        return px, xy

    def _estimate(self, cls: ObjectClass, method: str, box: np.ndarray):
        """(pixel cast, d(pixel)/d(box), model covariance, plane z, xy), or None above the horizon."""
        px, a, model_cov, z = self._pixel(cls, method, box)
        xy = self._to_xy(cls, method, px, z)
        if not np.all(np.isfinite(xy)):
            return None
        if method == "geometric" and cls in (ObjectClass.BALL, ObjectClass.ROBOT):
            px, xy = self._refine(cls, box, px, xy)
            if px is None:
                return None
        return px, a, model_cov, z, xy

    def contact_pixels(self, cls: ObjectClass, boxes: np.ndarray, method: str = "geometric") -> np.ndarray:
        """For each box (n, 4): the floor pixel below the object's centre as ``method`` estimates it
        (the estimated floor position projected back into the image). NaN above the horizon."""
        cls = ObjectClass(cls)
        b = np.asarray(boxes, dtype=float).reshape(-1, 4)
        out = np.full((b.shape[0], 2), np.nan)
        for i, box in enumerate(b):
            est = self._estimate(cls, method, box)
            if est is not None:
                xy = est[4]
                out[i] = self.camera.project(np.array([xy[0], xy[1], 0.0]))
        return out

    # --- public API ---------------------------------------------------------------------------------------
    def locate_detailed(self, det: Detection) -> Localization | None:
        """Localise one detection; None when its pixel lies at or above the horizon of its plane."""
        cls = ObjectClass(det.cls)
        method = self.method_for(cls, det.box)
        est = self._estimate(cls, method, np.asarray(det.box, dtype=float))
        if est is None:
            return None
        px, a, model_cov, z, xy = est
        h = 1e-3
        jac = np.empty((2, 2))
        for k in range(2):
            step = np.zeros(2)
            step[k] = h
            jac[:, k] = (self._to_xy(cls, method, px + step, z) - self._to_xy(cls, method, px - step, z)) / (2 * h)
        if not np.all(np.isfinite(jac)):
            return None
        s = self.noise.sigma(det.box)
        pixel_cov = (s * s) * (a @ a.T) + model_cov
        cov = jac @ pixel_cov @ jac.T
        cov = 0.5 * (cov + cov.T)
        percept = Percept(x=float(xy[0]), y=float(xy[1]), cov=cov, visible=True, age=0.0, confidence=det.score)
        return Localization(percept, cls, method, (float(px[0]), float(px[1])), z)

    def locate(self, det: Detection) -> Percept | None:
        """The detection's position relative to the robot, or None above the horizon."""
        loc = self.locate_detailed(det)
        return None if loc is None else loc.percept

    def locate_many(self, dets: Iterable[Detection]) -> list[Percept]:
        """``locate`` for each detection, dropping those that cannot be placed on the floor."""
        out = []
        for det in dets:
            p = self.locate(det)
            if p is not None:
                out.append(p)
        return out


def floor_sensitivity(camera: CameraModel, distance: float) -> float:
    """Analytic ground-plane sensitivity (m per px) along the optical axis's vertical plane at a floor
    point ``distance`` m (horizontal) from the camera: (d^2 + h^2) / (f h), exact where the point's ray
    passes through the principal point and approximate elsewhere."""
    h = camera.mount.height
    return (distance**2 + h**2) / (camera.K[1, 1] * h)


def cylinder_box(
    camera: CameraModel, centre_xy: np.ndarray, radius: float, height: float, n: int = 256
) -> tuple[float, float, float, float]:
    """The image box (px) of an upright cylinder standing on the floor at ``centre_xy`` (robot frame, m):
    the extent of its bottom and top rims."""
    t = np.linspace(0, 2 * math.pi, n, endpoint=False)
    ring = np.stack([centre_xy[0] + radius * np.cos(t), centre_xy[1] + radius * np.sin(t)], axis=1)
    pts = np.concatenate([np.c_[ring, np.zeros(n)], np.c_[ring, np.full(n, height)]])
    if np.any(camera.robot_to_camera(pts)[:, 2] <= 1e-6):
        raise ValueError("the cylinder is not entirely in front of the camera")
    uv = camera.project(pts)
    return (float(uv[:, 0].min()), float(uv[:, 1].min()), float(uv[:, 0].max()), float(uv[:, 1].max()))


def sphere_box(camera: CameraModel, centre_robot: np.ndarray, radius: float, n: int = 256) -> tuple[float, float, float, float]:
    """The image box (xmin, ymin, xmax, ymax, px) of a sphere at ``centre_robot`` (robot frame, m): the
    extent of its silhouette, the circle where rays from the camera centre touch the sphere."""
    c = camera.centre_robot
    s = np.asarray(centre_robot, dtype=float)
    d = c - s
    dist = float(np.linalg.norm(d))
    if dist <= radius:
        raise ValueError("the camera is inside the sphere")
    axis = d / dist
    centre = s + axis * radius**2 / dist
    rho = radius * math.sqrt(dist**2 - radius**2) / dist
    a = np.cross(axis, [0.0, 0.0, 1.0])
    if np.linalg.norm(a) < 1e-9:
        a = np.cross(axis, [1.0, 0.0, 0.0])
    a /= np.linalg.norm(a)
    b = np.cross(axis, a)
    t = np.linspace(0, 2 * math.pi, n, endpoint=False)[:, None]
    pts = centre + rho * (np.cos(t) * a + np.sin(t) * b)
    uv = camera.project(pts)
    if not np.all(np.isfinite(uv)):
        raise ValueError("the sphere is not entirely in front of the camera")
    return (float(uv[:, 0].min()), float(uv[:, 1].min()), float(uv[:, 0].max()), float(uv[:, 1].max()))


__all__ = ["GroundLocalizer", "Localization", "PixelNoise", "METHODS", "floor_sensitivity", "sphere_box", "cylinder_box"]
