"""Marks drawn over an onboard camera frame for the demo's videos (RGB uint8 in, RGB uint8 out; OpenCV only).

``draw_detections``: the detector's boxes (class and score; the filtered ones grey with their reason);
``draw_pixels``: image points such as the field-line percept's points (``FieldLineDetector.last_pixels``);
``floor_pixels``: robot-frame floor points projected into the image with the camera model (for points that
have no pixels of their own: the state mode's ideal sensor); ``draw_marks``: labelled crosses at robot-frame
points (the ideal sensor's object measurements).
"""

from __future__ import annotations

import cv2
import numpy as np

from perception.camera import CameraModel

CLASS_NAMES = {0: "robot", 1: "ball", 2: "goal"}
CLASS_COLORS = {0: (255, 230, 0), 1: (255, 130, 0), 2: (80, 160, 255)}  # RGB
REJECTED_COLOR = (150, 150, 150)
LINE_POINT_COLOR = (0, 235, 255)
MARK_COLOR = (255, 60, 255)


def _label(img: np.ndarray, text: str, at: tuple[int, int], color) -> None:
    """``text`` with its baseline at ``at`` (kept inside the image), on a dark band."""
    font, scale = cv2.FONT_HERSHEY_SIMPLEX, 0.4
    (w, h), base = cv2.getTextSize(text, font, scale, 1)
    x = int(min(max(at[0], 0), max(img.shape[1] - w - 2, 0)))
    y = int(min(max(at[1], h + 2), img.shape[0] - base - 1))
    band = img[max(y - h - 2, 0):y + base, x:x + w + 2]
    band[:] = (band.astype(np.uint16) * 2 // 7).astype(np.uint8)
    cv2.putText(img, text, (x + 1, y), font, scale, color, 1, cv2.LINE_AA)


def draw_detections(img: np.ndarray, detections=(), rejected=()) -> np.ndarray:
    """Boxes of ``detections`` (``perception.detection.Detection``) and of ``rejected`` ((detection, reason)
    pairs, grey) on ``img`` in place; returns it."""
    for det, why in rejected:
        x0, y0, x1, y1 = (int(round(v)) for v in det.box)
        cv2.rectangle(img, (x0, y0), (x1, y1), REJECTED_COLOR, 1, cv2.LINE_AA)
        _label(img, f"{CLASS_NAMES.get(int(det.cls), int(det.cls))}: {why}", (x0, y1 + 12), REJECTED_COLOR)
    for det in detections:
        cls = int(det.cls)
        color = CLASS_COLORS.get(cls, (255, 255, 255))
        x0, y0, x1, y1 = (int(round(v)) for v in det.box)
        cv2.rectangle(img, (x0, y0), (x1, y1), color, 2, cv2.LINE_AA)
        _label(img, f"{CLASS_NAMES.get(cls, cls)} {det.score:.2f}", (x0, y0 - 4), color)
    return img


def floor_pixels(camera: CameraModel, xy_robot, z: float = 0.0) -> np.ndarray:
    """Robot-frame points (N, 2) at height ``z`` -> the pixels (M, 2) of those in view."""
    xy = np.asarray(xy_robot, dtype=float).reshape(-1, 2)
    if not len(xy):
        return np.zeros((0, 2))
    pts = np.concatenate([xy, np.full((len(xy), 1), float(z))], axis=1)
    return camera.project(pts)[camera.in_view(pts)]


def draw_pixels(img: np.ndarray, uv, color=LINE_POINT_COLOR, radius: int = 2) -> np.ndarray:
    """Filled dots at the pixels ``uv`` (N, 2) on ``img`` in place; returns it."""
    uv = np.asarray(uv, dtype=float).reshape(-1, 2)
    for u, v in uv[np.all(np.isfinite(uv), axis=1)]:
        cv2.circle(img, (int(round(u)), int(round(v))), radius, color, -1, cv2.LINE_AA)
    return img


def draw_marks(img: np.ndarray, camera: CameraModel, marks) -> np.ndarray:
    """Labelled crosses at ``marks``: (label, x, y, z) robot-frame points, those in view; in place, returned."""
    for label, x, y, z in marks:
        p = np.array([[x, y, z]], dtype=float)
        if not camera.in_view(p)[0]:
            continue
        u, v = (int(round(c)) for c in camera.project(p)[0])
        cv2.drawMarker(img, (u, v), MARK_COLOR, cv2.MARKER_CROSS, 14, 2, cv2.LINE_AA)
        _label(img, label, (u + 6, v - 6), MARK_COLOR)
    return img


__all__ = ["draw_detections", "draw_pixels", "draw_marks", "floor_pixels", "CLASS_COLORS", "LINE_POINT_COLOR"]
