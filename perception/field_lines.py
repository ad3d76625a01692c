"""The field-line percept: points on the white field lines of one camera frame, on the floor in the robot frame.

Method (B-Human style scanlines, vectorised numpy + OpenCV):

1. **Scanlines**: rows every ``row_step`` px and columns every ``col_step`` px, only where the pixel sees the
   floor within ``max_range`` (back-projected with ``CameraModel.pixel_to_floor``; the per-pixel geometry is
   precomputed once per camera).
2. **Brightness above the carpet**: along each scanline the darkest channel ``min(B, G, R)`` (high only for
   white: carpet, ball, robots and their markers all have a dark channel), minus its morphological opening
   along the scan (a white top-hat): the local carpet level is subtracted, so the threshold ``contrast``
   is relative, whatever the carpet colour, line colour and exposure.
3. **Runs**: maximal runs above the threshold whose width (px) fits a line of ``line_width`` metres at that
   pixel: at least the width the narrowest line has along the scan there (``line_width[0]`` over the floor
   length one pixel spans along the scan) times ``min_width_ratio``, at most the widest line crossed at a
   slant (``line_width[1]`` x ``max_obliquity``) plus the blur of ``blur_px``.
4. **Green on both sides**: a run counts only if the pixels just beyond both ends are carpet
   (``G - max(B, R) >= green_margin``): walls, the room, robots and the ball's highlight are not bounded by
   green.
5. **Not standing up**: a goal's white post or wall face is a white bar of constant image width rising from the
   floor, a floor line narrows with the distance. For each run the pixel where a point ``raise_height`` above
   its floor point projects is checked: if the white there is as wide as the run (``raise_width_ratio``),
   the run is on something standing on the floor and is dropped.
6. **Boxes**: ``detect(frame, exclude=...)`` drops points inside given image boxes (the pipeline passes its
   detections: goals, robots, the ball).

Each run's centre (brightness-weighted, sub-pixel) is back-projected onto the floor; its covariance is the
pixel noise ``pixel_sigma`` through the Jacobian of pixel -> floor, plus the floor-distance error a camera
pitch error of ``pitch_sigma`` causes (as ``perception.pipeline.PipelineConfig.pitch_sigma``), plus
``min_sigma``. numpy and OpenCV only (the robot runs it).
"""

from __future__ import annotations

import math
from dataclasses import dataclass, fields
from typing import Iterable

import cv2
import numpy as np

from perception.camera import CameraModel
from perception.field import FieldGeometry
from perception.landmarks import LinePoints


@dataclass(frozen=True)
class FieldLineConfig:
    """Settings of the ``FieldLineDetector`` (pixels, metres, radians, 8-bit levels)."""

    row_step: int = 8
    """Spacing of the horizontal scanlines (px)."""
    col_step: int = 16
    """Spacing of the vertical scanlines (px)."""
    max_range: float = 4.0
    """Floor points farther than this from the robot (m) are not scanned."""
    min_range: float = 0.0
    """Floor points nearer than this (m) are not scanned."""
    line_width: tuple[float, float] = (0.008, 0.05)
    """Range of the field lines' width (m): the SSL rules say 0.01 m, real fields differ."""
    min_width_ratio: float = 0.4
    """A run may be this much narrower than the narrowest line (threshold, anti-aliasing)."""
    max_obliquity: float = 2.5
    """A run may be this many times the widest line (a line crossed at a slant)."""
    blur_px: float = 2.0
    """Extra run width (px) allowed for blur."""
    contrast: float = 25.0
    """Least brightness of a line pixel above the local carpet (levels of min(B, G, R))."""
    green_margin: float = 6.0
    """A carpet pixel has G - max(B, R) at least this (levels)."""
    flank_gap: int = 2
    """The carpet is looked for this many px beyond a run's ends (blur)."""
    flank_tolerance: float = 30.0
    """The carpet on both sides of a run differs by at most this (levels, each channel): a line lies on one
    carpet, an object's edge does not."""
    background_px: int = 61
    """Length (px) of the running mean that estimates the carpet level along a scan (wider than any line)."""
    neighbour_px: float = 24.0
    min_neighbours: int = 1
    """A point needs this many other points within ``neighbour_px`` (image noise gives isolated runs; lines
    give chains)."""
    raise_height: float = 0.08
    """Height (m) above a run's floor point where standing objects are checked for."""
    raise_width_ratio: float = 0.8
    """A run whose white is at least this fraction as wide at ``raise_height`` stands on the floor."""
    exclude_margin_px: float = 3.0
    """Boxes passed to ``detect(exclude=...)`` are grown by this (px)."""
    pixel_sigma: float = 1.0
    """Std (px) of a run centre."""
    pitch_sigma: float = math.radians(0.3)
    """Std (rad) of the camera's pitch about its calibration."""
    min_sigma: float = 0.005
    """Floor on each point's position std (m)."""
    max_points: int = 300
    """At most this many points per frame (evenly thinned beyond)."""

    def __post_init__(self) -> None:
        o = "FieldLineConfig"
        for name in ("row_step", "col_step", "flank_gap", "background_px", "max_points", "min_neighbours"):
            v = getattr(self, name)
            least = 0 if name == "min_neighbours" else 1
            if not (isinstance(v, int) and not isinstance(v, bool) and v >= least):
                raise ValueError(f"{o}.{name} must be an integer >= {least}, got {v!r}")
        if self.background_px % 2 == 0:
            raise ValueError(f"{o}.background_px must be odd, got {self.background_px}")
        for f in fields(self):
            v = getattr(self, f.name)
            if f.name == "line_width" or isinstance(v, int):
                continue
            if not (isinstance(v, float) and math.isfinite(v) and v >= 0):
                raise ValueError(f"{o}.{f.name} must be a finite number >= 0, got {v!r}")
        for name in ("max_range", "max_obliquity", "contrast", "raise_height", "raise_width_ratio"):
            if getattr(self, name) <= 0:
                raise ValueError(f"{o}.{name} must be > 0, got {getattr(self, name)!r}")
        w = self.line_width
        if not (isinstance(w, tuple) and len(w) == 2 and all(isinstance(x, (int, float)) and math.isfinite(x) for x in w)
                and 0 < w[0] <= w[1]):
            raise ValueError(f"{o}.line_width must be a (narrowest, widest) pair of metres with 0 < narrowest <= widest, got {w!r}")
        if self.min_range >= self.max_range:
            raise ValueError(f"{o}.min_range must be smaller than max_range, got {self.min_range} >= {self.max_range}")


class _Scans:
    """Precomputed geometry of one scan direction: the sampled pixels and their run-width limits."""

    def __init__(self, camera: CameraModel, cfg: FieldLineConfig, horizontal: bool) -> None:
        W, H = camera.width, camera.height
        self.horizontal = horizontal
        if horizontal:
            v_top = max(0, int(math.ceil(_top_row(camera, cfg.max_range))))
            idx = np.arange(H - 1 - (H - 1 - v_top) % cfg.row_step, v_top - 1, -cfg.row_step)[::-1]
            idx = idx[idx >= v_top]
            pos = np.arange(W)
            uu, vv = np.meshgrid(pos, idx)
            step = np.array([0.5, 0.0])
        else:
            v_top = max(0, int(math.floor(_top_row(camera, cfg.max_range))))
            idx = np.arange(cfg.col_step // 2, W, cfg.col_step)
            pos = np.arange(v_top, H)
            vv, uu = np.meshgrid(pos, idx)
            step = np.array([0.0, 0.5])
        self.index = idx  # the fixed coordinate of each scan (row or column)
        self.pos = pos  # the coordinates along a scan
        px = np.stack([uu, vv], axis=-1).astype(float)
        floor = camera.pixel_to_floor(px)
        d = np.hypot(floor[..., 0], floor[..., 1])
        mpp = np.hypot(*np.moveaxis(camera.pixel_to_floor(px + step) - camera.pixel_to_floor(px - step), -1, 0))
        with np.errstate(invalid="ignore"):
            ok = np.isfinite(d) & np.isfinite(mpp) & (d <= cfg.max_range) & (d >= cfg.min_range) & (mpp > 0)
        mpp = np.where(ok, mpp, np.inf)
        self.ok = ok
        self.w_min = np.maximum(1.0, cfg.min_width_ratio * cfg.line_width[0] / mpp)
        self.w_max = cfg.max_obliquity * cfg.line_width[1] / mpp + cfg.blur_px
        self.w_max[~ok] = 0.0
        n, length = ok.shape
        self.shape = (n, length)


def _top_row(camera: CameraModel, max_range: float) -> float:
    """The highest image row that sees the floor within ``max_range`` anywhere across the image."""
    u = np.linspace(0, camera.width - 1, 33)
    rows = np.arange(camera.height, dtype=float)
    uu, vv = np.meshgrid(u, rows)
    floor = camera.pixel_to_floor(np.stack([uu, vv], axis=-1))
    d = np.hypot(floor[..., 0], floor[..., 1])
    with np.errstate(invalid="ignore"):
        seen = np.isfinite(d) & (d <= max_range)
    hit = np.flatnonzero(seen.any(axis=1))
    return float(hit[0]) if hit.size else float(camera.height)


class FieldLineDetector:
    """White field-line points of a BGR frame of ``camera``'s resolution; see the module docstring.

    ``detect(frame_bgr, exclude=None) -> LinePoints`` (robot frame); ``last_pixels`` keeps the image
    positions (N, 2) of the points of the latest frame, for drawing."""

    def __init__(self, camera: CameraModel, config: FieldLineConfig | None = None) -> None:
        if not isinstance(camera, CameraModel):
            raise ValueError(f"camera must be a CameraModel, got {type(camera).__name__}")
        if config is not None and not isinstance(config, FieldLineConfig):
            raise ValueError(f"config must be a FieldLineConfig, got {type(config).__name__}")
        self.camera = camera
        self.config = config or FieldLineConfig()
        self._h = _Scans(camera, self.config, horizontal=True)
        self._v = _Scans(camera, self.config, horizontal=False)
        self.last_pixels = np.zeros((0, 2))

    # --- the entry point ------------------------------------------------------------------------------
    def detect(self, frame_bgr: np.ndarray, exclude: Iterable | None = None) -> LinePoints:
        """Line points of one BGR uint8 frame. ``exclude``: image boxes (x0, y0, x1, y1) or objects with a
        ``box`` (``Detection``) whose points are dropped (goals, robots, the ball)."""
        frame = self._check(frame_bgr)
        pix = []
        for scans in (self._h, self._v):
            p = self._runs(frame, scans)
            if len(p):
                pix.append(p)
        uv = np.concatenate(pix) if pix else np.zeros((0, 3))
        if len(uv) and exclude is not None:
            uv = uv[~self._in_boxes(uv[:, :2], exclude)]
        uv = self._not_standing(frame, uv) if len(uv) else uv[:, :2]
        uv = self._supported(uv)
        if len(uv) > self.config.max_points:
            keep = np.linspace(0, len(uv) - 1, self.config.max_points).round().astype(int)
            uv = uv[keep]
        xy, cov = self._floor(uv)
        good = np.all(np.isfinite(xy), axis=1) & np.all(np.isfinite(cov.reshape(-1, 4)), axis=1)
        self.last_pixels = uv[good]
        return LinePoints(xy[good], cov[good])

    # --- steps --------------------------------------------------------------------------------------------
    def _check(self, frame_bgr) -> np.ndarray:
        if not isinstance(frame_bgr, np.ndarray):
            raise ValueError(f"frame must be a numpy BGR image, got {type(frame_bgr).__name__}")
        if frame_bgr.dtype != np.uint8:
            raise ValueError(f"frame must be uint8 (BGR), got dtype {frame_bgr.dtype}")
        if frame_bgr.ndim != 3 or frame_bgr.shape[2] != 3:
            raise ValueError(f"frame must be a BGR image of shape (H, W, 3), got shape {frame_bgr.shape}")
        if frame_bgr.shape[:2] != (self.camera.height, self.camera.width):
            raise ValueError(
                f"frame is {frame_bgr.shape[1]}x{frame_bgr.shape[0]} but the camera is calibrated for "
                f"{self.camera.width}x{self.camera.height}; use camera.scaled() or resize the frame")
        return frame_bgr

    def _runs(self, frame: np.ndarray, s: _Scans) -> np.ndarray:
        """(N, 3): pixel (u, v) and width (px) of the accepted runs along one scan direction."""
        c = self.config
        if s.horizontal:
            strip = frame[s.index]  # (rows, W, 3)
        else:
            strip = np.ascontiguousarray(frame[s.pos[0]: s.pos[-1] + 1][:, s.index].transpose(1, 0, 2))  # (cols, rows, 3)
        m = np.minimum(np.minimum(strip[..., 0], strip[..., 1]), strip[..., 2])
        top = cv2.subtract(m, cv2.blur(m, (c.background_px, 1)))
        bright = (top >= c.contrast) & s.ok
        n, length = s.shape
        flat = bright.ravel()
        change = np.flatnonzero(flat[1:] != flat[:-1]) + 1
        # runs never cross scans: the scans' ends are outside ``ok`` (no floor) or cut off below
        if flat[0]:
            change = np.concatenate([[0], change])
        if len(change) % 2:
            change = np.concatenate([change, [flat.size]])
        start, end = change[0::2], change[1::2]
        if start.size == 0:
            return np.zeros((0, 3))
        si, sp = np.divmod(start, length)
        ep = end - si * length
        width = ep - sp
        mid = (sp + ep - 1) // 2
        gap = c.flank_gap
        lo, hi = sp - gap, ep - 1 + gap
        ok = (ep <= length) & (lo >= 1) & (hi <= length - 2)
        ok[ok] &= (width[ok] >= s.w_min[si[ok], mid[ok]]) & (width[ok] <= s.w_max[si[ok], mid[ok]])
        si, sp, ep, lo, hi, start, end = si[ok], sp[ok], ep[ok], lo[ok], hi[ok], start[ok], end[ok]
        if si.size == 0:
            return np.zeros((0, 3))
        px = strip[si[:, None], np.stack([lo - 1, lo, hi, hi + 1], axis=1)].astype(np.int16)  # (K, 4, 3)
        green = px[..., 1] - np.maximum(px[..., 0], px[..., 2])
        gl, gr = green[:, 0] + green[:, 1], green[:, 2] + green[:, 3]
        flank_m = px.min(axis=2).max(axis=1)
        idx = np.empty(2 * len(start), np.int64)
        idx[0::2], idx[1::2] = start, end
        valid = idx < m.size
        peak = np.maximum.reduceat(m.ravel(), idx[valid])[0::2].astype(np.int16)
        same = np.abs((px[:, 0] + px[:, 1]) - (px[:, 2] + px[:, 3])).max(axis=1) <= 2 * c.flank_tolerance
        ok = ((gl >= 2 * c.green_margin) & (gr >= 2 * c.green_margin) & (peak - flank_m >= c.contrast) & same
              & s.ok[si, lo - 1] & s.ok[si, hi + 1])
        si, sp, ep, start, end = si[ok], sp[ok], ep[ok], start[ok], end[ok]
        if si.size == 0:
            return np.zeros((0, 3))
        # brightness-weighted centre of each run (sub-pixel)
        t = top.ravel().astype(np.float64)
        idx = np.empty(2 * len(start), np.int64)
        idx[0::2], idx[1::2] = start, end
        valid = idx < t.size
        sums = np.add.reduceat(t, idx[valid])[0::2]
        moments = np.add.reduceat(t * np.arange(t.size), idx[valid])[0::2]
        centre = moments / np.maximum(sums, 1e-9) - si * length
        along = s.pos[0] + centre
        fixed = s.index[si].astype(float)
        out = np.stack([along, fixed], axis=1) if s.horizontal else np.stack([fixed, along], axis=1)
        return np.concatenate([out, (ep - sp)[:, None].astype(float)], axis=1)

    def _in_boxes(self, uv: np.ndarray, exclude: Iterable) -> np.ndarray:
        boxes = []
        for item in exclude:
            box = getattr(item, "box", item)
            try:
                x0, y0, x1, y1 = (float(v) for v in box)
            except (TypeError, ValueError):
                raise ValueError(f"exclude must hold (x0, y0, x1, y1) boxes or detections, got {item!r}") from None
            boxes.append((x0, y0, x1, y1))
        if not boxes:
            return np.zeros(len(uv), bool)
        b = np.array(boxes)
        e = self.config.exclude_margin_px
        u, v = uv[:, 0:1], uv[:, 1:2]
        inside = (u >= b[:, 0] - e) & (u <= b[:, 2] + e) & (v >= b[:, 1] - e) & (v <= b[:, 3] + e)
        return inside.any(axis=1)

    def _not_standing(self, frame: np.ndarray, pts: np.ndarray) -> np.ndarray:
        """The points (u, v, run width) whose white does not continue, as wide, ``raise_height`` above their
        floor point (a goal's post or wall); returns their pixels (N, 2)."""
        c = self.config
        uv, width = pts[:, :2], pts[:, 2]
        floor = self.camera.pixel_to_floor(uv)
        up = self.camera.project(np.column_stack([floor, np.full(len(uv), c.raise_height)]))
        keep = np.ones(len(uv), bool)
        W, H = self.camera.width, self.camera.height
        valid = np.all(np.isfinite(up), axis=1)
        iu = np.where(valid, np.round(up[:, 0]), -1).astype(int)
        iv = np.where(valid, np.round(up[:, 1]), -1).astype(int)
        inside = valid & (iu >= 0) & (iu < W) & (iv >= 0) & (iv < H)
        if not inside.any():
            return uv
        half = int(max(3, np.ceil(width[inside].max())))
        k = np.flatnonzero(inside)
        cols = np.clip(iu[k, None] + np.arange(-half, half + 1), 0, W - 1)
        rows = iv[k, None]
        px = frame[rows, cols].astype(np.int16)  # (K, 2 half + 1, 3)
        m = px.min(axis=2)
        # the carpet level: the darker end of the window; white: well above it
        level = np.minimum(m[:, :2].min(axis=1), m[:, -2:].min(axis=1))
        white = m >= level[:, None] + c.contrast
        # the white run through the window's centre (or next to it)
        run = _run_through_centre(white)
        keep[k] = run < c.raise_width_ratio * width[k]
        return uv[keep]

    def _supported(self, uv: np.ndarray) -> np.ndarray:
        """The points with at least ``min_neighbours`` others within ``neighbour_px``."""
        c = self.config
        if c.min_neighbours == 0 or len(uv) == 0:
            return uv
        d2 = ((uv[:, None, :] - uv[None, :, :]) ** 2).sum(axis=2)
        near = (d2 <= c.neighbour_px ** 2).sum(axis=1) - 1
        return uv[near >= c.min_neighbours]

    def _floor(self, uv: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        c = self.config
        n = len(uv)
        if n == 0:
            return np.zeros((0, 2)), np.zeros((0, 2, 2))
        h = 0.5
        offs = np.array([[0.0, 0.0], [h, 0.0], [-h, 0.0], [0.0, h], [0.0, -h]])
        f = self.camera.pixel_to_floor(uv[None, :, :] + offs[:, None, :])  # (5, N, 2)
        xy = f[0]
        J = np.stack([(f[1] - f[2]) / (2 * h), (f[3] - f[4]) / (2 * h)], axis=-1)  # (N, 2, 2): d floor / d (u, v)
        cov = c.pixel_sigma ** 2 * J @ np.swapaxes(J, 1, 2)
        cam = self.camera.centre_robot
        ray = xy - cam[:2]
        d = np.hypot(ray[:, 0], ray[:, 1])
        hgt = float(cam[2])
        u = ray / np.maximum(d, 1e-9)[:, None]
        sr = (d * d + hgt * hgt) / hgt * c.pitch_sigma
        cov = cov + (sr * sr)[:, None, None] * u[:, :, None] * u[:, None, :] + c.min_sigma ** 2 * np.eye(2)
        return xy, 0.5 * (cov + np.swapaxes(cov, 1, 2))


def nearest_on_lines(field: FieldGeometry, xy: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """For field-frame points ``xy`` (N, 2): the nearest point on the field's true line centres (the straight
    ``field_lines`` and the centre circle's arc) (N, 2) and the distance to it (N,) (m)."""
    p = np.asarray(xy, dtype=float).reshape(-1, 2)
    best = np.full(len(p), np.inf)
    near = np.zeros_like(p)
    for a, b in field.field_lines():
        d = b - a
        t = np.clip(((p - a) @ d) / float(d @ d), 0.0, 1.0)
        q = a + t[:, None] * d
        dist = np.hypot(*(p - q).T)
        better = dist < best
        best = np.where(better, dist, best)
        near[better] = q[better]
    a0, a1 = field.centre_arc()
    ang = np.arctan2(p[:, 1], p[:, 0])
    if a1 - a0 < 2 * math.pi:
        mid, half = 0.5 * (a0 + a1), 0.5 * (a1 - a0)
        off = np.clip(np.angle(np.exp(1j * (ang - mid))), -half, half)
        ang = mid + off
    q = field.centre_circle_radius * np.stack([np.cos(ang), np.sin(ang)], axis=1)
    dist = np.hypot(*(p - q).T)
    better = dist < best
    best = np.where(better, dist, best)
    near[better] = q[better]
    return near, best


def _run_through_centre(white: np.ndarray) -> np.ndarray:
    """(K,) length of the run of True through the middle column of each row of ``white`` (K, L) (or through
    its neighbour when the middle is False); 0 when none."""
    k, length = white.shape
    mid = length // 2
    start = np.where(white[:, mid], mid, np.where(white[:, mid - 1], mid - 1, np.where(white[:, mid + 1], mid + 1, -1)))
    idx = np.arange(length)
    # False positions left and right of start
    blocked = ~white
    left = np.where(blocked & (idx[None, :] < start[:, None]), idx[None, :], -1).max(axis=1)
    right = np.where(blocked & (idx[None, :] > start[:, None]), idx[None, :], length).min(axis=1)
    return np.where(start >= 0, right - left - 1, 0)


__all__ = ["FieldLineConfig", "FieldLineDetector", "nearest_on_lines"]
