"""Top-down view of the field (RGB uint8), drawn from the same geometry constants as the physics.

Image frame: field x to the right, field y up; ``px_per_m`` pixels per metre; the image covers the field
(a half field: from the wall behind the halfway line to the wall behind the goal) plus the boundary margin. Headless (OpenCV drawing only).

Over a rendered scene, ``draw_belief`` draws the self-localiser's ``PoseBelief`` (its attack-frame poses turned
into the field frame: the best hypothesis with its 2-sigma position ellipse, heading and +-2-sigma heading
wedge; the other hypotheses faint; the particles, where the localiser has them, as dots) and ``draw_points``
draws field points such as one frame's line points moved to the field by a pose (``robot_points_to_field``).
"""

from __future__ import annotations

import math

import cv2
import numpy as np

from perception.camera import CameraModel
from perception.field import FieldGeometry
from perception.pose_belief import PoseBelief, PoseHypothesis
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
BELIEF_COLOR = (255, 0, 220)        # the best hypothesis (magenta)
BELIEF_LOST_COLOR = (255, 150, 60)  # the best hypothesis while the localiser does not call it known
PARTICLE_COLOR = (255, 170, 255)
TRUE_POINTS_COLOR = (255, 255, 0)   # line points placed by the true pose (yellow)
BELIEF_POINTS_COLOR = (0, 235, 255)  # line points placed by the belief (cyan)
TEXT_COLOR = (255, 255, 255)
ELLIPSE_SIGMAS = 2.0
MAX_PARTICLES_DRAWN = 600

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


def attack_to_field(pose, target_side: int) -> np.ndarray:
    """An attack-frame pose (x, y, theta; x towards the target goal) -> the field frame (target goal at
    ``target_side`` * x): the identity for side +1, a half turn about the centre mark for side -1."""
    x, y, th = (float(v) for v in np.asarray(pose, dtype=float)[:3])
    if target_side >= 0:
        return np.array([x, y, th])
    return np.array([-x, -y, math.atan2(-math.sin(th), -math.cos(th))])


def robot_points_to_field(xy_robot, pose_field) -> np.ndarray:
    """Robot-frame floor points (N, 2) -> field-frame points (N, 2) for a robot at ``pose_field``."""
    xy = np.asarray(xy_robot, dtype=float).reshape(-1, 2)
    x, y, th = (float(v) for v in np.asarray(pose_field, dtype=float)[:3])
    c, s = math.cos(th), math.sin(th)
    return np.stack([x + c * xy[:, 0] - s * xy[:, 1], y + s * xy[:, 0] + c * xy[:, 1]], axis=1)


def ellipse_axes(cov_xy, sigmas: float = ELLIPSE_SIGMAS) -> tuple[float, float, float]:
    """Semi-axes (m) and the angle of the major axis (rad, from x) of the ``sigmas`` ellipse of a 2x2
    position covariance."""
    cov = np.asarray(cov_xy, dtype=float)[:2, :2]
    cov = 0.5 * (cov + cov.T)
    vals, vecs = np.linalg.eigh(cov)
    vals = np.maximum(vals, 0.0)
    major = vecs[:, 1]
    return sigmas * math.sqrt(vals[1]), sigmas * math.sqrt(vals[0]), math.atan2(major[1], major[0])


def _draw_hypothesis(r: "TopDownRenderer", img: np.ndarray, h: PoseHypothesis, target_side: int, color,
                     thickness: int, wedge: bool) -> None:
    pose = attack_to_field(h.pose, target_side)
    # A half turn leaves a covariance unchanged (R = -I), so the attack-frame covariance is the field's.
    a, b, angle = ellipse_axes(h.cov)
    min_px = 2.0 / r.px_per_m
    axes = (round(max(a, min_px) * r.px_per_m * _S), round(max(b, min_px) * r.px_per_m * _S))
    centre = tuple(r.to_px(pose[:2]))
    cv2.ellipse(img, centre, axes, -math.degrees(angle), 0.0, 360.0, color, thickness, cv2.LINE_AA, _SHIFT)
    arm = max(0.25, a)
    th = pose[2]
    tip = pose[:2] + arm * np.array([math.cos(th), math.sin(th)])
    cv2.line(img, centre, tuple(r.to_px(tip)), color, thickness, cv2.LINE_AA, _SHIFT)
    if wedge:
        spread = min(ELLIPSE_SIGMAS * h.heading_sigma, math.pi)
        for side in (-1.0, 1.0):
            t = th + side * spread
            end = pose[:2] + 0.7 * arm * np.array([math.cos(t), math.sin(t)])
            cv2.line(img, centre, tuple(r.to_px(end)), color, 1, cv2.LINE_AA, _SHIFT)


def draw_belief(r: "TopDownRenderer", img: np.ndarray, belief: PoseBelief | None, target_side: int,
                particles: tuple[np.ndarray, np.ndarray] | None = None) -> np.ndarray:
    """Draw ``belief`` (attack frame, see ``perception.pose_belief``) on the top-down image ``img`` in place
    and return it: particles ((N, 3) poses, (N,) weights; at most ``MAX_PARTICLES_DRAWN``, the heaviest)
    as dots, the hypotheses after the first faint, the first with its ``ELLIPSE_SIGMAS`` ellipse, heading
    and heading wedge (magenta when known, orange when not)."""
    if particles is not None:
        poses = np.asarray(particles[0], dtype=float).reshape(-1, 3)
        weights = np.asarray(particles[1], dtype=float).reshape(-1)
        if len(poses) != len(weights):
            raise ValueError(f"particles: {len(poses)} poses but {len(weights)} weights")
        if len(poses) > MAX_PARTICLES_DRAWN:
            keep = np.argsort(-weights, kind="stable")[:MAX_PARTICLES_DRAWN]
            poses = poses[keep]
        if len(poses):
            xy = poses[:, :2] if target_side >= 0 else -poses[:, :2]
            pts = r.to_px(xy)
            img[np.clip(pts[:, 1] >> _SHIFT, 0, img.shape[0] - 1), np.clip(pts[:, 0] >> _SHIFT, 0, img.shape[1] - 1)] = PARTICLE_COLOR
    if belief is None or not belief.hypotheses:
        return img
    others = belief.hypotheses[1:]
    if others:
        overlay = img.copy()
        for h in others:
            _draw_hypothesis(r, overlay, h, target_side, BELIEF_LOST_COLOR, 1, wedge=False)
        cv2.addWeighted(overlay, 0.45, img, 0.55, 0, dst=img)
    color = BELIEF_COLOR if belief.known else BELIEF_LOST_COLOR
    _draw_hypothesis(r, img, belief.hypotheses[0], target_side, color, 2, wedge=True)
    return img


def draw_points(r: "TopDownRenderer", img: np.ndarray, xy_field, color, radius_px: float = 1.5) -> np.ndarray:
    """Field-frame points (N, 2) as small dots on the top-down image (in place; returned)."""
    xy = np.asarray(xy_field, dtype=float).reshape(-1, 2)
    rad = round(radius_px * _S)
    for p in r.to_px(xy[np.all(np.isfinite(xy), axis=1)]):
        cv2.circle(img, (int(p[0]), int(p[1])), rad, color, -1, cv2.LINE_AA, _SHIFT)
    return img


def draw_text(img: np.ndarray, lines, origin: tuple[int, int] = (4, 4), scale: float = 0.42) -> np.ndarray:
    """Lines of white text on a dark band from ``origin`` (top left) down; in place, returned."""
    lines = [str(t) for t in lines]
    if not lines:
        return img
    font = cv2.FONT_HERSHEY_SIMPLEX
    sizes = [cv2.getTextSize(t, font, scale, 1) for t in lines]
    step = max(h + base for (_, h), base in sizes) + 4
    width = max(w for (w, _), _ in sizes) + 8
    x, y = origin
    x1, y1 = min(img.shape[1], x + width), min(img.shape[0], y + step * len(lines) + 2)
    band = img[y:y1, x:x1]
    band[:] = (band.astype(np.uint16) * 2 // 7).astype(np.uint8)
    for i, t in enumerate(lines):
        cv2.putText(img, t, (x + 4, y + step * (i + 1) - 4), font, scale, TEXT_COLOR, 1, cv2.LINE_AA)
    return img


__all__ = ["TopDownRenderer", "attack_to_field", "robot_points_to_field", "ellipse_axes", "draw_belief",
           "draw_points", "draw_text"]
