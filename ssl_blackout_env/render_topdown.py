"""Top-down view of the field (RGB uint8), drawn from the same geometry constants as the physics.

Image frame: field x to the right, field y up; ``px_per_m`` pixels per metre; the image covers the field
(a half field: from the wall behind the halfway line to the wall behind the goal) plus the boundary margin. Headless (OpenCV drawing only).
"""

from __future__ import annotations

import math

import cv2
import numpy as np

from perception.camera import CameraModel
from perception.field import FieldGeometry
from ssl_blackout_env.scene import Scene
from ssl_blackout_env.sensor import DETECTION_RANGE, FieldOfView

GREEN = (22, 110, 40)
DARK = (12, 70, 25)
WHITE = (245, 245, 245)
GOAL_COLOR = (230, 230, 230)
BALL_COLOR = (255, 130, 0)
ROBOT_COLOR = (30, 30, 30)
EGO_MARK = (0, 120, 255)
DEFENDER_MARK = (255, 230, 0)
FOV_COLOR = (255, 255, 140)
TARGET_COLOR = (255, 60, 60)

_SHIFT = 4  # sub-pixel bits for OpenCV drawing
_S = 1 << _SHIFT


class TopDownRenderer:
    """Draws a ``Scene``: field, lines, goals, defense areas, robots with heading, the camera's view cone
    (its footprint on the floor within the detection range) and the ball."""

    def __init__(self, field: FieldGeometry, camera: CameraModel, max_range: float = DETECTION_RANGE, px_per_m: float = 80.0) -> None:
        if not (math.isfinite(px_per_m) and px_per_m > 0):
            raise ValueError(f"px_per_m must be a positive number, got {px_per_m!r}")
        self.field = field
        self.camera = camera
        self.px_per_m = float(px_per_m)
        self.fov = FieldOfView(camera, max_range)
        (x1, hy), (x0, _) = field.boundary()[:2].tolist()
        self._x0, self._hy = x0, hy
        self.width = int(math.ceil((x1 - x0) * self.px_per_m))
        self.height = int(math.ceil(2 * hy * self.px_per_m))
        self._background = self._draw_field()
        self._fov_polygon = self._fov_outline()

    def to_px(self, xy: np.ndarray) -> np.ndarray:
        """Field (x, y) points (..., 2) -> fixed-point pixel coordinates (int32, ``_SHIFT`` fraction bits)."""
        xy = np.asarray(xy, dtype=float)
        u = (xy[..., 0] - self._x0) * self.px_per_m
        v = (self._hy - xy[..., 1]) * self.px_per_m
        return np.round(np.stack([u, v], axis=-1) * _S).astype(np.int32)

    def _draw_field(self) -> np.ndarray:
        f = self.field
        img = np.empty((self.height, self.width, 3), dtype=np.uint8)
        img[:] = DARK
        inner = np.array([[f.x_min, -f.half_width], [f.x_max, f.half_width]])
        margin = 0.25
        outer = inner + np.array([[-margin, -margin], [margin, margin]])
        a, b = self.to_px(outer)
        cv2.rectangle(img, tuple(a), tuple(b), GREEN, -1, cv2.LINE_AA, _SHIFT)
        lw = max(1, round(f.line_width * self.px_per_m))
        for p, q in f.field_lines():
            cv2.line(img, tuple(self.to_px(p)), tuple(self.to_px(q)), WHITE, lw, cv2.LINE_AA, _SHIFT)
        c = self.to_px(np.zeros(2))
        r = round(f.centre_circle_radius * self.px_per_m * _S)
        a0, a1 = (math.degrees(a) for a in f.centre_arc())
        # image y points down: the arc's angles flip sign
        cv2.ellipse(img, tuple(c), (r, r), 0.0, -a1, -a0, WHITE, lw, cv2.LINE_AA, _SHIFT)
        ww = max(1, round(f.wall_thickness * self.px_per_m))
        for side in f.goal_sides:
            for p, q in f.goal_walls(side):
                cv2.line(img, tuple(self.to_px(p)), tuple(self.to_px(q)), GOAL_COLOR, ww, cv2.LINE_AA, _SHIFT)
        corners = self.to_px(f.boundary())
        cv2.polylines(img, [corners], True, (90, 60, 30), max(1, ww), cv2.LINE_AA, _SHIFT)
        return img

    def _fov_outline(self) -> np.ndarray:
        """The floor footprint of the camera within the detection range, robot frame (n, 2)."""
        r = self.fov.max_range
        xs = np.linspace(0.0, r, 71)
        ys = np.linspace(-r, r, 141)
        gx, gy = np.meshgrid(xs, ys)
        pts = []
        for x, y in zip(gx.ravel(), gy.ravel()):
            if self.fov.in_fov(float(x), float(y), 0.0):
                pts.append((x, y))
        if len(pts) < 3:
            return np.zeros((0, 2))
        hull = cv2.convexHull(np.array(pts, dtype=np.float32))
        return hull.reshape(-1, 2).astype(float)

    def _robot_polygon(self, pose: np.ndarray, spec) -> np.ndarray:
        outline = spec.outline()
        x, y, th = (float(v) for v in pose)
        c, s = math.cos(th), math.sin(th)
        return np.stack([x + c * outline[:, 0] - s * outline[:, 1], y + s * outline[:, 0] + c * outline[:, 1]], axis=1)

    def render(self, scene: Scene, ball_held: bool = False) -> np.ndarray:
        """RGB uint8 image (height, width, 3) of ``scene``."""
        img = self._background.copy()
        f = scene.field
        # Target goal mark.
        left, right = f.goal_posts(scene.target_side)
        cv2.line(img, tuple(self.to_px(left)), tuple(self.to_px(right)), TARGET_COLOR, 2, cv2.LINE_AA, _SHIFT)
        ego = np.asarray(scene.ego, dtype=float)
        x, y, th = ego
        c, s = math.cos(th), math.sin(th)
        if len(self._fov_polygon):
            poly = self._fov_polygon
            world = np.stack([x + c * poly[:, 0] - s * poly[:, 1], y + s * poly[:, 0] + c * poly[:, 1]], axis=1)
            overlay = img.copy()
            cv2.fillPoly(overlay, [self.to_px(world)], FOV_COLOR, cv2.LINE_AA, _SHIFT)
            cv2.addWeighted(overlay, 0.25, img, 0.75, 0, dst=img)
        for pose in scene.robots:
            self._draw_robot(img, np.asarray(pose, dtype=float), scene.robot_spec, DEFENDER_MARK)
        self._draw_robot(img, ego, scene.robot_spec, EGO_MARK)
        if scene.target is not None:
            t = np.asarray(scene.target, dtype=float)[:2]
            arm = 0.08
            for d in (np.array([arm, arm]), np.array([arm, -arm])):
                cv2.line(img, tuple(self.to_px(t - d)), tuple(self.to_px(t + d)), TARGET_COLOR, 2, cv2.LINE_AA, _SHIFT)
        if not scene.ball_in_play:
            return img
        b = self.to_px(np.asarray(scene.ball, dtype=float)[:2])
        radius = max(2.0, scene.ball_spec.radius * self.px_per_m)
        cv2.circle(img, tuple(b), round(radius * _S), BALL_COLOR, -1, cv2.LINE_AA, _SHIFT)
        if ball_held:
            cv2.circle(img, tuple(b), round((radius + 2) * _S), WHITE, 1, cv2.LINE_AA, _SHIFT)
        return img

    def _draw_robot(self, img: np.ndarray, pose: np.ndarray, spec, mark) -> None:
        poly = self.to_px(self._robot_polygon(pose, spec))
        cv2.fillPoly(img, [poly], ROBOT_COLOR, cv2.LINE_AA, _SHIFT)
        x, y, th = pose
        tip = np.array([x + math.cos(th) * spec.front_distance, y + math.sin(th) * spec.front_distance])
        cv2.line(img, tuple(self.to_px(pose[:2])), tuple(self.to_px(tip)), mark, 2, cv2.LINE_AA, _SHIFT)
        cv2.circle(img, tuple(self.to_px(pose[:2])), round(spec.radius * 0.35 * self.px_per_m * _S), mark, -1, cv2.LINE_AA, _SHIFT)


__all__ = ["TopDownRenderer"]
