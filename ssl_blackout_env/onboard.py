"""Onboard camera renderer: the ego robot's view of a :class:`~ssl_blackout_env.scene.Scene`.

Everything is projected with the :class:`~perception.camera.CameraModel`, so frames agree with the
perception code to the pixel:

* the floor (room floor, green carpet, 0.01 m white field lines and the centre circle) is a set of
  planar quads, clipped against the camera's near plane in the camera frame and filled with
  ``cv2.fillPoly`` at 1/16 px precision (straight lines stay straight under a pinhole);
* solids are convex: goal walls (boxes 0.16 m high, ``wall_thickness`` thick), robots (prisms on the
  ``RobotSpec`` footprint: a cylinder with a flat front, with a coloured top marker) and the ball (a
  sphere, ray-cast per pixel inside its silhouette so its outline is the exact conic, shaded with a
  Lambert + Phong model). They are drawn back to front (painter's algorithm); pairs whose image boxes
  overlap are ordered by a separating plane, which is exact for disjoint convex objects;
* the boundary wall and the walls of the room beyond it enclose the camera, so they are drawn first;
* lens distortion, when the camera has coefficients, is applied by rendering an undistorted image at the
  same focal length on a slightly larger canvas and ``cv2.remap``-ing it with a precomputed map.

Pixel coordinates follow :meth:`CameraModel.project`: pixel centres at integers, so the image spans
``[-0.5, width - 0.5] x [-0.5, height - 0.5]``. Ground-truth boxes use the same coordinates.

Frames are BGR ``uint8`` (OpenCV's convention, which the detector consumes).
"""

from __future__ import annotations

import math
from dataclasses import dataclass, field, replace
from functools import lru_cache
from statistics import NormalDist

import cv2
import numpy as np

from perception.camera import CameraModel, CameraMount, field_to_robot
from perception.detection import Detection
from perception.field import FieldGeometry
from perception.percept import ObjectClass
from ssl_blackout_env.scene import Scene

_SHIFT = 4  # cv2 fixed-point bits: vertices at 1/16 px
_NORMAL_QUANTILES = np.array([NormalDist().inv_cdf((k + 0.5) / 256) for k in range(256)])
_SCALE = float(1 << _SHIFT)
_NEAR = 0.02  # m, near clipping plane in the camera frame

Color = tuple[float, float, float]


def _check_color(owner: str, name: str, value: Color) -> None:
    if len(value) != 3 or not all(isinstance(c, (int, float)) and 0 <= c <= 255 for c in value):
        raise ValueError(f"{owner}.{name} must be a BGR triple with values in [0, 255], got {value!r}")


def _check_range(owner: str, name: str, value: tuple[float, float], lo: float = -math.inf, hi: float = math.inf) -> None:
    if (
        len(value) != 2
        or not all(isinstance(v, (int, float)) and math.isfinite(v) for v in value)
        or value[0] > value[1]
        or value[0] < lo
        or value[1] > hi
    ):
        raise ValueError(f"{owner}.{name} must be a (low, high) pair with {lo} <= low <= high <= {hi}, got {value!r}")


def _check_prob(owner: str, name: str, value: float) -> None:
    if not (isinstance(value, (int, float)) and 0.0 <= value <= 1.0):
        raise ValueError(f"{owner}.{name} must be a probability in [0, 1], got {value!r}")


@dataclass(frozen=True)
class DomainRandomization:
    """Per-frame appearance randomisation; every value is drawn from the generator passed to ``render``.

    Ranges are (low, high) pairs sampled uniformly. Colours jitter per BGR channel by up to the given
    number of levels; ``exposure_gain`` multiplies the frame, ``exposure_bias`` adds levels, and
    ``white_balance`` scales each channel by ``1 +- value``. Blur is a Gaussian of ``blur_sigma`` pixels
    (at the output resolution) applied with ``blur_probability``; sensor noise is Gaussian with a standard
    deviation drawn from ``noise_sigma`` (levels); JPEG re-encoding at a quality drawn from ``jpeg_quality``
    happens with ``jpeg_probability``. Camera pose jitter is uniform within +- the given degrees / metres
    around the camera's mount (the ground truth follows the jittered camera).
    """

    exposure_gain: tuple[float, float] = (0.65, 1.35)
    exposure_bias: tuple[float, float] = (-20.0, 20.0)
    white_balance: float = 0.08
    light_azimuth_deg: tuple[float, float] = (-180.0, 180.0)
    light_elevation_deg: tuple[float, float] = (45.0, 85.0)
    carpet_color_jitter: float = 25.0
    line_color_jitter: float = 25.0
    wall_color_jitter: float = 40.0
    background_color_jitter: float = 60.0
    ball_hue_jitter_deg: float = 8.0
    ball_saturation_jitter: float = 0.15
    blur_sigma: tuple[float, float] = (0.3, 1.2)
    blur_probability: float = 0.5
    noise_sigma: tuple[float, float] = (0.0, 6.0)
    jpeg_quality: tuple[float, float] = (35.0, 95.0)
    jpeg_probability: float = 0.5
    pitch_jitter_deg: float = 1.0
    roll_jitter_deg: float = 0.5
    yaw_jitter_deg: float = 0.5
    height_jitter: float = 0.003

    def __post_init__(self) -> None:
        o = "DomainRandomization"
        _check_range(o, "exposure_gain", self.exposure_gain, 0.0, 10.0)
        _check_range(o, "exposure_bias", self.exposure_bias, -255.0, 255.0)
        _check_range(o, "light_azimuth_deg", self.light_azimuth_deg, -360.0, 360.0)
        _check_range(o, "light_elevation_deg", self.light_elevation_deg, 0.0, 90.0)
        _check_range(o, "blur_sigma", self.blur_sigma, 0.0, 20.0)
        _check_range(o, "noise_sigma", self.noise_sigma, 0.0, 100.0)
        _check_range(o, "jpeg_quality", self.jpeg_quality, 1.0, 100.0)
        for name in ("blur_probability", "jpeg_probability"):
            _check_prob(o, name, getattr(self, name))
        for name, hi in (
            ("white_balance", 0.9),
            ("carpet_color_jitter", 255.0),
            ("line_color_jitter", 255.0),
            ("wall_color_jitter", 255.0),
            ("background_color_jitter", 255.0),
            ("ball_hue_jitter_deg", 180.0),
            ("ball_saturation_jitter", 1.0),
            ("pitch_jitter_deg", 30.0),
            ("roll_jitter_deg", 30.0),
            ("yaw_jitter_deg", 30.0),
            ("height_jitter", 0.1),
        ):
            v = getattr(self, name)
            if not (isinstance(v, (int, float)) and math.isfinite(v) and 0.0 <= v <= hi):
                raise ValueError(f"{o}.{name} must be a number in [0, {hi}], got {v!r}")


GOAL_STYLES = ("white", "white_inside_black_outside")


@dataclass(frozen=True)
class RenderConfig:
    """How the onboard view looks. Colours are BGR levels.

    ``goal_style`` is ``"white"`` (all goal walls white) or ``"white_inside_black_outside"`` (the 2023+
    rules: inner faces white, outer faces and tops black). ``distortion`` applies the camera's
    distortion coefficients (no effect when they are all zero). ``supersample`` renders at that many
    times the resolution and area-averages down (anti-aliasing for small RL frames); ``antialias``
    smooths the edges of the field lines.
    ``min_visible_fraction`` drops ground-truth boxes of objects less visible than that.
    """

    goal_style: str = "white"
    distortion: bool = True
    randomization: DomainRandomization | None = None
    supersample: int = 1
    antialias: bool = True
    min_visible_fraction: float = 0.0
    carpet_color: Color = (40.0, 118.0, 32.0)
    line_color: Color = (235.0, 238.0, 235.0)
    ball_color: Color = (18.0, 100.0, 250.0)
    robot_color: Color = (38.0, 38.0, 42.0)
    robot_front_color: Color = (70.0, 70.0, 75.0)
    marker_colors: tuple[Color, ...] = ((230.0, 120.0, 20.0), (20.0, 220.0, 240.0))
    goal_white: Color = (238.0, 238.0, 238.0)
    goal_black: Color = (22.0, 22.0, 22.0)
    boundary_color: Color = (30.0, 30.0, 30.0)
    room_floor_color: Color = (105.0, 110.0, 115.0)
    room_wall_color: Color = (170.0, 188.0, 200.0)
    room_lower_color: Color = (80.0, 85.0, 95.0)
    ceiling_color: Color = (215.0, 215.0, 210.0)
    clutter_colors: tuple[Color, ...] = ((70.0, 60.0, 150.0), (140.0, 100.0, 60.0), (45.0, 45.0, 50.0), (160.0, 165.0, 165.0))
    room_margin: float = 1.5
    room_height: float = 3.0
    circle_segments: int = 72

    def __post_init__(self) -> None:
        o = "RenderConfig"
        if self.goal_style not in GOAL_STYLES:
            raise ValueError(f"{o}.goal_style must be one of {GOAL_STYLES}, got {self.goal_style!r}")
        if self.randomization is not None and not isinstance(self.randomization, DomainRandomization):
            raise ValueError(f"{o}.randomization must be a DomainRandomization or None, got {type(self.randomization)}")
        if not (isinstance(self.supersample, int) and 1 <= self.supersample <= 8):
            raise ValueError(f"{o}.supersample must be an integer in [1, 8], got {self.supersample!r}")
        if not (isinstance(self.min_visible_fraction, (int, float)) and 0.0 <= self.min_visible_fraction <= 1.0):
            raise ValueError(f"{o}.min_visible_fraction must be in [0, 1], got {self.min_visible_fraction!r}")
        for name in (
            "carpet_color", "line_color", "ball_color", "robot_color", "robot_front_color", "goal_white",
            "goal_black", "boundary_color", "room_floor_color", "room_wall_color", "room_lower_color",
            "ceiling_color",
        ):
            _check_color(o, name, getattr(self, name))
        if len(self.marker_colors) == 0:
            raise ValueError(f"{o}.marker_colors must hold at least one colour")
        for c in self.marker_colors:
            _check_color(o, "marker_colors", c)
        if len(self.clutter_colors) == 0:
            raise ValueError(f"{o}.clutter_colors must hold at least one colour")
        for c in self.clutter_colors:
            _check_color(o, "clutter_colors", c)
        for name in ("room_margin", "room_height"):
            v = getattr(self, name)
            if not (isinstance(v, (int, float)) and math.isfinite(v) and v > 0):
                raise ValueError(f"{o}.{name} must be a positive number (m), got {v!r}")
        if not (isinstance(self.circle_segments, int) and self.circle_segments >= 8):
            raise ValueError(f"{o}.circle_segments must be an integer >= 8, got {self.circle_segments!r}")


@dataclass(frozen=True)
class GroundTruthBox:
    """One visible object in a rendered frame.

    ``box`` = (xmin, ymin, xmax, ymax) in pixels (pixel centres at integers, see the module docstring),
    the extent of the object's full projected silhouette clipped to the image. ``visible_fraction`` is
    the fraction of the silhouette's area (measured in the undistorted image) that is inside the frame
    and not hidden by a nearer object. ``position_robot`` is the object's ground point in the robot frame
    (ball and robots: the centre projected to the floor; goal: the centre of its goal line), metres, and
    ``distance`` its norm.
    """

    cls: ObjectClass
    box: tuple[float, float, float, float]
    visible_fraction: float
    distance: float
    position_robot: tuple[float, float]

    def to_detection(self) -> Detection:
        return Detection(cls=self.cls, score=1.0, box=self.box)


# ---------------------------------------------------------------------------------------------------------
# geometry helpers


def _clip_near(poly: np.ndarray, near: float = _NEAR) -> np.ndarray | None:
    """Sutherland-Hodgman clip of a camera-frame polygon (n, 3) to z >= near."""
    out = []
    n = len(poly)
    z = poly[:, 2] - near
    for i in range(n):
        j = (i + 1) % n
        if z[i] >= 0:
            out.append(poly[i])
        if (z[i] >= 0) != (z[j] >= 0):
            t = z[i] / (z[i] - z[j])
            out.append(poly[i] + (poly[j] - poly[i]) * t)
    if len(out) < 3:
        return None
    return np.array(out)


_NEXT = {n: np.roll(np.arange(n), -1) for n in range(3, 65)}


def _clip_near_batch(pc: np.ndarray, near: float = _NEAR) -> np.ndarray:
    """Sutherland-Hodgman clip of camera-frame polygons (Q, n, 3) to z >= near, vectorised.

    Returns (Q, 2n, 3): each polygon's clipped loop, padded by repeating vertices (harmless to fillPoly).
    Every polygon must have at least one vertex with z >= near.
    """
    q, n, _ = pc.shape
    nxt = pc[:, _NEXT[n]]
    d0 = pc[..., 2] - near
    d1 = nxt[..., 2] - near
    in0, in1 = d0 >= 0, d1 >= 0
    with np.errstate(divide="ignore", invalid="ignore"):
        t = np.where(in0 != in1, d0 / (d0 - d1), 0.0)
    cross = pc + (nxt - pc) * t[..., None]
    slots = np.stack([pc, cross], axis=2).reshape(q, 2 * n, 3)
    valid = np.stack([in0, in0 != in1], axis=2).reshape(q, 2 * n)
    idx = np.where(valid, np.arange(2 * n), -1)
    idx = np.maximum.accumulate(idx, axis=1)
    first = np.argmax(valid, axis=1)
    idx = np.where(idx < 0, first[:, None], idx)
    return np.take_along_axis(slots, idx[..., None], axis=1)


def _clip_rect(poly: np.ndarray, x0: float, y0: float, x1: float, y1: float) -> np.ndarray | None:
    """Sutherland-Hodgman clip of a 2-D polygon (n, 2) to an axis-aligned rectangle."""
    pts = poly
    for axis, bound, keep_greater in ((0, x0, True), (0, x1, False), (1, y0, True), (1, y1, False)):
        if len(pts) == 0:
            return None
        d = pts[:, axis] - bound
        if not keep_greater:
            d = -d
        inside = d >= 0
        if inside.all():
            continue
        if not inside.any():
            return None
        out = []
        n = len(pts)
        for i in range(n):
            j = (i + 1) % n
            if inside[i]:
                out.append(pts[i])
            if inside[i] != inside[j]:
                t = d[i] / (d[i] - d[j])
                out.append(pts[i] + (pts[j] - pts[i]) * t)
        pts = np.array(out)
    return pts if len(pts) >= 3 else None


def _polygon_area(p: np.ndarray) -> float:
    x, y = p[:, 0], p[:, 1]
    return 0.5 * abs(float(np.dot(x, np.roll(y, -1)) - np.dot(y, np.roll(x, -1))))


def _quad_strip(a: np.ndarray, b: np.ndarray, width: float) -> np.ndarray:
    """Floor quad (4, 3) of a line of ``width`` along segment a->b, extended by width/2 at both ends."""
    d = b - a
    d = d / np.linalg.norm(d)
    n = np.array([-d[1], d[0]]) * (width / 2)
    e = d * (width / 2)
    pts = [a - e + n, b + e + n, b + e - n, a - e - n]
    return np.array([[p[0], p[1], 0.0] for p in pts])


def _box(x0: float, x1: float, y0: float, y1: float, z0: float, z1: float) -> np.ndarray:
    """Vertices (8, 3) of an axis-aligned box; index bits: x (1), y (2), z (4)."""
    return np.array([[(x0, x1)[i & 1], (y0, y1)[(i >> 1) & 1], (z0, z1)[(i >> 2) & 1]] for i in range(8)], dtype=float)


# faces of _box as vertex loops with outward normals
_BOX_FACES = (
    ((0, 2, 6, 4), (-1.0, 0.0, 0.0)),
    ((1, 5, 7, 3), (1.0, 0.0, 0.0)),
    ((0, 4, 5, 1), (0.0, -1.0, 0.0)),
    ((2, 3, 7, 6), (0.0, 1.0, 0.0)),
    ((4, 6, 7, 5), (0.0, 0.0, 1.0)),
)  # the bottom face is never seen from above the floor
_BOX_FACE_IDX = [np.array(f) for f, _ in _BOX_FACES]
_BOX_NORMALS = np.array([n for _, n in _BOX_FACES])


@lru_cache(maxsize=8)
def _robot_template(spec) -> tuple[np.ndarray, list[np.ndarray], np.ndarray, int]:
    """Robot prism in its own frame: outline (n, 2) CCW, faces (n side quads then the top), outward
    normals (n + 1, 3) and the index of the flat front face."""
    outline = spec.outline(24)
    n = len(outline)
    faces, normals = [], []
    front = 0
    for i in range(n):
        j = (i + 1) % n
        d = outline[j] - outline[i]
        normals.append([d[1] / math.hypot(*d), -d[0] / math.hypot(*d), 0.0])  # CCW: outward is to the right
        faces.append(np.array([i, j, n + j, n + i]))
        if j == 0:
            front = i
    faces.append(np.arange(n, 2 * n))
    normals.append([0.0, 0.0, 1.0])
    return outline, faces, np.array(normals), front


@dataclass
class _Static:
    """Field-frame geometry that never moves, built once per (field, config)."""

    floor_layers: list[tuple[str, np.ndarray]]  # (colour key, quads (Q, 4, 3)), drawn in order
    wall_layers: list[tuple[str, np.ndarray, np.ndarray]]  # (colour key, quads, outward normals (Q, 3))
    goal_boxes: list[tuple[int, np.ndarray, list[str]]]  # (goal side, vertices (8, 3), colour key per face)
    # the layers above as one batch, in drawing order, for a single transform per frame
    quads: np.ndarray = field(init=False)  # (Q, 4, 3)
    normals: np.ndarray = field(init=False)  # (Q, 3); zero for floor quads (never culled)
    layer: np.ndarray = field(init=False)  # (Q,) index into keys
    keys: list[str] = field(init=False)
    shadow_after: int = field(init=False)  # the ball's shadow is drawn after this layer (the lines)
    floor: np.ndarray = field(init=False)  # (Q,) floor quads, never culled

    def __post_init__(self) -> None:
        n_room = len(self.wall_layers) - 2  # room walls and clutter, then the boundary wall and its top
        ordered = [(k, q, n) for k, q, n in self.wall_layers[:n_room]]
        ordered += [(k, q, np.zeros((len(q), 3))) for k, q in self.floor_layers]
        self.shadow_after = len(ordered) - 1
        ordered += [(k, q, n) for k, q, n in self.wall_layers[n_room:]]
        self.keys = [k for k, _, _ in ordered]
        self.quads = np.concatenate([q for _, q, _ in ordered])
        self.normals = np.concatenate([n for _, _, n in ordered])
        self.layer = np.concatenate([np.full(len(q), i) for i, (_, q, _) in enumerate(ordered)])
        self.floor = ~np.any(self.normals != 0, axis=1)


@lru_cache(maxsize=16)
def _static_geometry(fg: FieldGeometry, cfg_key: tuple) -> _Static:
    room_margin, room_height, circle_segments, goal_style = cfg_key
    hl = fg.half_length
    t, h = fg.wall_thickness, fg.wall_height
    inner = fg.boundary()  # CCW, the boundary wall's inner face (a half field: behind the halfway line too)
    (bx, by), (bx0, _) = inner[:2].tolist()
    rx, ry, rx0 = bx + t + room_margin, by + t + room_margin, bx0 - t - room_margin

    def floor_rect(x0, x1, y):
        return np.array([[[x1, y, 0.0], [x0, y, 0.0], [x0, -y, 0.0], [x1, -y, 0.0]]])

    lines = [_quad_strip(a, b, fg.line_width) for a, b in fg.field_lines()]
    arc0, arc1 = fg.centre_arc()
    ang = np.linspace(arc0, arc1, circle_segments + 1)
    r_in, r_out = fg.centre_circle_radius - fg.line_width / 2, fg.centre_circle_radius + fg.line_width / 2
    ring = []
    for a0, a1 in zip(ang[:-1], ang[1:]):
        c0, s0, c1, s1 = math.cos(a0), math.sin(a0), math.cos(a1), math.sin(a1)
        ring.append([[r_out * c0, r_out * s0, 0], [r_out * c1, r_out * s1, 0], [r_in * c1, r_in * s1, 0], [r_in * c0, r_in * s0, 0]])
    floor_layers = [
        ("room_floor", floor_rect(rx0, rx, ry)),
        ("carpet", floor_rect(bx0, bx, by)),
        ("line", np.concatenate([np.array(lines), np.array(ring, dtype=float)])),
    ]

    def vertical_quads(corners: np.ndarray, z0: float, z1: float, inward: bool):
        quads, normals = [], []
        n = len(corners)
        for i in range(n):
            a, b = corners[i], corners[(i + 1) % n]
            quads.append([[a[0], a[1], z0], [b[0], b[1], z0], [b[0], b[1], z1], [a[0], a[1], z1]])
            d = b - a
            nrm = np.array([-d[1], d[0], 0.0]) / np.linalg.norm(d)  # left of a->b: inward for CCW loops
            normals.append(nrm if inward else -nrm)
        return np.array(quads, dtype=float), np.array(normals)

    room = np.array([[rx, ry], [rx0, ry], [rx0, -ry], [rx, -ry]])
    lower = min(0.8, room_height / 2)
    room_lo, room_n = vertical_quads(room, 0.0, lower, True)
    room_hi, _ = vertical_quads(room, lower, room_height, True)
    bnd, bnd_n = vertical_quads(inner, 0.0, h, True)
    outer = inner + t * np.array([[1.0, 1.0], [-1.0, 1.0], [-1.0, -1.0], [1.0, -1.0]])
    tops = np.array(
        [[[*inner[i], h], [*inner[(i + 1) % 4], h], [*outer[(i + 1) % 4], h], [*outer[i], h]] for i in range(4)], dtype=float
    )
    wall_layers = [
        ("room_wall", room_hi, room_n),
        ("room_lower", room_lo, room_n),
        *_clutter(room, room_height),
        ("boundary", bnd, bnd_n),
        ("boundary_top", tops, np.tile([0.0, 0.0, 1.0], (4, 1))),
    ]

    goal_boxes = []
    g, d = fg.goal_width / 2, fg.goal_depth
    black_out = goal_style == "white_inside_black_outside"
    outside = "goal_black" if black_out else "goal_white"
    for side in fg.goal_sides:
        # side walls end at the back wall's inner face, so the three boxes touch but do not overlap
        xa, xb = sorted((side * hl, side * (hl + d)))
        xc, xd = sorted((side * (hl + d), side * (hl + d + t)))
        for y0, y1, inner_face in ((g, g + t, 2), (-g - t, -g, 3)):  # face index 2: -y, 3: +y
            v = _box(xa, xb, y0, y1, 0.0, h)
            keys = []
            for k, (_, nrm) in enumerate(_BOX_FACES):
                if k == inner_face or (k in (0, 1) and nrm[0] * side < 0):  # inner face, or the post end facing the field
                    keys.append("goal_white")
                else:
                    keys.append(outside)
            goal_boxes.append((side, v, keys))
        v = _box(xc, xd, -g - t, g + t, 0.0, h)
        keys = []
        for k, (_, nrm) in enumerate(_BOX_FACES):
            keys.append("goal_white" if (k in (0, 1) and nrm[0] * side < 0) else outside)
        goal_boxes.append((side, v, keys))
    return _Static(floor_layers, wall_layers, goal_boxes)


N_CLUTTER_COLORS = 4


def _clutter(room: np.ndarray, room_height: float) -> list[tuple[str, np.ndarray, np.ndarray]]:
    """Panels of varied width, height and colour along the room's walls (furniture, people, banners), a
    fixed pattern (golden-ratio sequence, no randomness) so the background is not a uniform band.
    Returns one (colour key, quads, inward normals) layer per clutter colour."""
    per_color: list[tuple[list, list]] = [([], []) for _ in range(N_CLUTTER_COLORS)]
    k = 0
    n = len(room)
    for i in range(n):
        a, b = room[i], room[(i + 1) % n]
        length = float(np.linalg.norm(b - a))
        d = (b - a) / length
        inward = np.array([-d[1], d[0]])
        s = 0.1
        while True:
            k += 1
            width = 0.3 + 0.9 * ((k * 0.6180339887) % 1.0)
            gap = 0.05 + 0.5 * ((k * 0.7548776662) % 1.0)
            height = min(room_height, 0.25 + 1.2 * ((k * 0.5698402910) % 1.0))
            if s + width > length - 0.1:
                break
            p0 = a + d * s + inward * 0.01
            p1 = a + d * (s + width) + inward * 0.01
            quads, normals = per_color[k % N_CLUTTER_COLORS]
            quads.append([[p0[0], p0[1], 0.0], [p1[0], p1[1], 0.0], [p1[0], p1[1], height], [p0[0], p0[1], height]])
            normals.append([inward[0], inward[1], 0.0])
            s += width + gap
    return [(f"clutter{c}", np.array(q, dtype=float), np.array(nn)) for c, (q, nn) in enumerate(per_color) if q]


# ---------------------------------------------------------------------------------------------------------
# solids for the painter's algorithm


@dataclass
class _Solid:
    """A convex object for the painter's algorithm: a polyhedron (faces with outward normals) or a sphere."""

    gt: int  # index into the frame's ground-truth list
    vertices: np.ndarray  # field frame (m, 3); for a sphere its centre only
    faces: list = field(default_factory=list)  # vertex index arrays
    normals: np.ndarray | None = None  # outward face normals (F, 3), field frame
    colors: list = field(default_factory=list)  # base colour per face
    axes: tuple = ()  # candidate separating-plane normals besides the generic ones
    radius: float = 0.0  # > 0: a sphere of that radius centred on vertices[0]
    extra: list = field(default_factory=list)  # decals on the top face: (polygon (n, 3), colour)
    depth: float = 0.0
    bbox: tuple[float, float, float, float] | None = None
    silhouette: np.ndarray | None = None  # canvas pixels (n, 2)
    draw: list = field(default_factory=list)  # [(pixel polygon int32, colour)]

    def extent(self, n: np.ndarray) -> tuple[float, float]:
        if self.radius > 0:
            c = float(self.vertices[0] @ n)
            return c - self.radius, c + self.radius
        d = self.vertices @ n
        return float(d.min()), float(d.max())

    def centre(self) -> np.ndarray:
        return self.vertices[0] if self.radius > 0 else self.vertices.mean(axis=0)

    def nearest_vertex(self, p: np.ndarray) -> np.ndarray:
        if self.radius > 0:
            return self.vertices[0]
        d = self.vertices[:, :2] - p[:2]
        return self.vertices[int(np.argmin(np.einsum("ij,ij->i", d, d)))]


_X, _Y, _Z = np.eye(3)


def _horizontal(v: np.ndarray) -> np.ndarray | None:
    n = math.hypot(v[0], v[1])
    return None if n < 1e-9 else np.array([v[0] / n, v[1] / n, 0.0])


def _order(a: _Solid, b: _Solid, cam: np.ndarray) -> int:
    """-1 when ``a`` must be painted before ``b`` (``b`` may hide ``a``), +1 for the reverse, 0 if unknown.

    Tries planes that separate two disjoint convex objects of this scene: horizontal (one above the
    other), box faces, and vertical planes across the centre line or towards the nearest corner.
    """
    ca, cb = a.centre(), b.centre()
    candidates = [_Z, *a.axes, *b.axes]
    for v in (cb - ca, a.nearest_vertex(cb) - ca, cb - b.nearest_vertex(ca)):
        hv = _horizontal(v)
        if hv is not None:
            candidates.append(hv)
    for n in candidates:
        amin, amax = a.extent(n)
        bmin, bmax = b.extent(n)
        c = float(cam @ n)
        if amax <= bmin + 1e-9:
            return -1 if c > 0.5 * (amax + bmin) else 1
        if bmax <= amin + 1e-9:
            return 1 if c > 0.5 * (bmax + amin) else -1
    return 0


def _paint_order(solids: list[_Solid], cam: np.ndarray) -> list[_Solid]:
    """Far to near, corrected by separating planes for every pair whose image boxes overlap."""
    solids = sorted(solids, key=lambda s: -s.depth)
    n = len(solids)
    before: list[set[int]] = [set() for _ in range(n)]  # before[j]: solids to paint before j
    for i in range(n):
        bi = solids[i].bbox
        for j in range(i + 1, n):
            bj = solids[j].bbox
            if bi[0] > bj[2] or bj[0] > bi[2] or bi[1] > bj[3] or bj[1] > bi[3]:
                continue
            o = _order(solids[i], solids[j], cam)
            if o == -1:
                before[j].add(i)
            elif o == 1:
                before[i].add(j)
    done = [False] * n
    out: list[_Solid] = []
    for _ in range(n):
        pick = next((k for k in range(n) if not done[k] and all(done[p] for p in before[k])), None)
        if pick is None:  # a cycle (touching objects): fall back to depth order
            pick = next(k for k in range(n) if not done[k])
        done[pick] = True
        out.append(solids[pick])
    return out


# ---------------------------------------------------------------------------------------------------------


@dataclass(frozen=True)
class _Look:
    """Colours and light for one frame (randomised or the config's)."""

    colors: dict
    ball_color: np.ndarray
    light: np.ndarray  # unit vector towards the light, field frame


def _supersampled(camera: CameraModel, k: int) -> CameraModel:
    """The camera at ``k`` times the resolution such that area-averaging by ``k`` gives ``camera`` exactly
    (pixel centres: u_lo = (u_hi + 0.5) / k - 0.5)."""
    if k == 1:
        return camera
    K = camera.K.copy()
    K[0, 0] *= k
    K[0, 1] *= k
    K[1, 1] *= k
    K[0, 2] = k * K[0, 2] + (k - 1) / 2
    K[1, 2] = k * K[1, 2] + (k - 1) / 2
    return replace(camera, K=K, width=camera.width * k, height=camera.height * k)


class OnboardRenderer:
    """Renders the onboard camera view of a scene; see the module docstring for the method.

    ``render(scene, rng)`` returns ``(frame, boxes)``: ``frame`` is BGR uint8 of shape
    (camera.height, camera.width, 3) and ``boxes`` the :class:`GroundTruthBox` of every object with a
    visible part. With ``config.randomization`` set, ``rng`` is required and is the only source of
    randomness; without it the frame is a deterministic function of the scene. A scene with
    ``ball_in_play`` False is drawn without the ball.
    """

    def __init__(self, camera: CameraModel, config: RenderConfig | None = None) -> None:
        if not isinstance(camera, CameraModel):
            raise TypeError(f"camera must be a CameraModel, got {type(camera).__name__}")
        self.camera = camera
        self.config = config or RenderConfig()
        if not isinstance(self.config, RenderConfig):
            raise TypeError(f"config must be a RenderConfig, got {type(self.config).__name__}")
        k = self.config.supersample
        self._hi = _supersampled(camera, k)  # the camera at the working resolution, with its distortion
        self._distort = self.config.distortion and camera.has_distortion
        if self._distort:
            self._build_distortion_maps()
        else:
            self._pad = (0, 0)
            self._canvas_size = (self._hi.width, self._hi.height)
            self._valid = None
        px, py = self._pad
        K = self._hi.K.copy()
        K[0, 2] += px
        K[1, 2] += py
        w, h = self._canvas_size
        self._Kc = K
        self._Kc_inv = np.linalg.inv(K)
        # inward normals of the canvas frustum's side planes (through the camera centre), camera frame
        corners = self._Kc_inv @ np.array([[-1.0, -1.0, 1.0], [w, -1.0, 1.0], [w, h, 1.0], [-1.0, h, 1.0]]).T
        planes = []
        for i in range(4):
            a, b = corners[:, i], corners[:, (i + 1) % 4]
            n = np.cross(b, a)
            planes.append(n / np.linalg.norm(n))
        planes.append(np.array([0.0, 0.0, 1.0]))
        self._frustum = np.array(planes)
        if np.any(self._frustum[:4] @ np.array([0.0, 0.0, 1.0]) <= 0):  # normals must face the optical axis
            self._frustum[:4] *= np.sign(self._frustum[:4] @ np.array([0.0, 0.0, 1.0]))[:, None]

    # --- setup -------------------------------------------------------------------------------------
    def _build_distortion_maps(self) -> None:
        cam = self._hi
        w, h = cam.width, cam.height
        uu, vv = np.meshgrid(np.arange(w, dtype=float), np.arange(h, dtype=float))
        n = cam.undistort_pixels(np.stack([uu, vv], axis=-1))
        fx, fy, s, cx, cy = cam.K[0, 0], cam.K[1, 1], cam.K[0, 1], cam.K[0, 2], cam.K[1, 2]
        mu = fx * n[..., 0] + s * n[..., 1] + cx
        mv = fy * n[..., 1] + cy
        ok = np.isfinite(mu) & np.isfinite(mv)
        lim = 1.0 * max(w, h)  # never let a wild calibration blow up the canvas
        mu_ok = np.clip(mu[ok], -lim, w - 1 + lim)
        mv_ok = np.clip(mv[ok], -lim, h - 1 + lim)
        px = int(math.ceil(max(0.0, -mu_ok.min()) + 2))
        py = int(math.ceil(max(0.0, -mv_ok.min()) + 2))
        cw = int(math.ceil(mu_ok.max() + px + 3))
        ch = int(math.ceil(mv_ok.max() + py + 3))
        self._pad = (px, py)
        self._canvas_size = (cw, ch)
        mapx = np.where(ok, mu + px, -1.0).astype(np.float32)
        mapy = np.where(ok, mv + py, -1.0).astype(np.float32)
        self._map1, self._map2 = cv2.convertMaps(mapx, mapy, cv2.CV_16SC2)
        # canvas pixels that land inside the output frame
        cu, cv = np.meshgrid(np.arange(cw, dtype=float) - px, np.arange(ch, dtype=float) - py)
        xn = (cu - cx - s * (cv - cy) / fy) / fx
        yn = (cv - cy) / fy
        xd, yd = cam.distort_normalized(xn, yn)
        du, dv = fx * xd + s * yd + cx, fy * yd + cy
        r_max2 = float(np.nanmax(n[..., 0] ** 2 + n[..., 1] ** 2)) * 1.05
        self._valid = (
            (du >= -0.5) & (du <= w - 0.5) & (dv >= -0.5) & (dv <= h - 0.5) & (xn * xn + yn * yn <= r_max2)
        )
        self._norm_rect = (float(np.nanmin(n[..., 0])), float(np.nanmin(n[..., 1])), float(np.nanmax(n[..., 0])), float(np.nanmax(n[..., 1])))

    # --- per-frame appearance ----------------------------------------------------------------------
    def _look(self, rng: np.random.Generator | None) -> tuple[_Look, dict]:
        c = self.config
        colors = {
            "carpet": np.array(c.carpet_color), "line": np.array(c.line_color), "room_floor": np.array(c.room_floor_color),
            "room_wall": np.array(c.room_wall_color), "room_lower": np.array(c.room_lower_color),
            "ceiling": np.array(c.ceiling_color), "boundary": np.array(c.boundary_color),
            "boundary_top": np.array(c.boundary_color) * 1.2 + 10, "goal_white": np.array(c.goal_white),
            "goal_black": np.array(c.goal_black), "robot": np.array(c.robot_color),
            "robot_front": np.array(c.robot_front_color),
        }
        for i in range(N_CLUTTER_COLORS):
            colors[f"clutter{i}"] = np.array(c.clutter_colors[i % len(c.clutter_colors)])
        light_az, light_el = math.radians(30.0), math.radians(70.0)
        ball = np.array(c.ball_color, dtype=float)
        post: dict = {}
        r = c.randomization
        if r is not None:
            if rng is None:
                raise ValueError("OnboardRenderer.render: randomization is on, pass rng (the env's np_random)")
            jit = {"carpet": r.carpet_color_jitter, "line": r.line_color_jitter, "boundary": r.wall_color_jitter,
                   "boundary_top": r.wall_color_jitter, "room_floor": r.background_color_jitter,
                   "room_wall": r.background_color_jitter, "room_lower": r.background_color_jitter,
                   "ceiling": r.background_color_jitter, "goal_white": r.wall_color_jitter / 2,
                   "goal_black": r.wall_color_jitter / 2, "robot": r.wall_color_jitter / 2,
                   "robot_front": r.wall_color_jitter / 2,
                   **{f"clutter{i}": r.background_color_jitter for i in range(N_CLUTTER_COLORS)}}
            for key in sorted(jit):
                colors[key] = colors[key] + rng.uniform(-jit[key], jit[key], 3)
            light_az = math.radians(rng.uniform(*r.light_azimuth_deg))
            light_el = math.radians(rng.uniform(*r.light_elevation_deg))
            hsv = cv2.cvtColor(np.uint8([[np.clip(ball, 0, 255)]]), cv2.COLOR_BGR2HSV_FULL)[0, 0].astype(float)
            hsv[0] = (hsv[0] + rng.uniform(-1, 1) * r.ball_hue_jitter_deg * 256 / 360) % 256
            hsv[1] = np.clip(hsv[1] * (1 + rng.uniform(-1, 1) * r.ball_saturation_jitter), 0, 255)
            ball = cv2.cvtColor(np.uint8([[hsv]]), cv2.COLOR_HSV2BGR_FULL)[0, 0].astype(float)
            post["gain"] = rng.uniform(*r.exposure_gain) * (1 + rng.uniform(-r.white_balance, r.white_balance, 3))
            post["bias"] = rng.uniform(*r.exposure_bias)
            blur = rng.uniform(*r.blur_sigma)
            post["blur"] = blur if rng.random() < r.blur_probability else 0.0
            post["noise"] = rng.uniform(*r.noise_sigma)
            post["rng"] = rng  # the noise bytes are drawn last, in _finish
            q = rng.uniform(*r.jpeg_quality)
            post["jpeg"] = int(round(q)) if rng.random() < r.jpeg_probability else 0
            post["jitter"] = (
                math.radians(rng.uniform(-1, 1) * r.pitch_jitter_deg),
                math.radians(rng.uniform(-1, 1) * r.roll_jitter_deg),
                math.radians(rng.uniform(-1, 1) * r.yaw_jitter_deg),
                rng.uniform(-1, 1) * r.height_jitter,
            )
        colors = {k: tuple(float(x) for x in np.clip(v, 0, 255)) for k, v in colors.items()}
        light = np.array([math.cos(light_el) * math.cos(light_az), math.cos(light_el) * math.sin(light_az), math.sin(light_el)])
        return _Look(colors, np.clip(ball, 0, 255), light), post

    # --- main entry --------------------------------------------------------------------------------
    def render(self, scene: Scene, rng: np.random.Generator | None = None) -> tuple[np.ndarray, list[GroundTruthBox]]:
        """Render ``scene`` from the camera on ``scene.ego``; see the class docstring."""
        ego = np.asarray(scene.ego, dtype=float).reshape(-1)
        ball_xyz = np.asarray(scene.ball, dtype=float).reshape(-1)
        if ego.shape != (3,) or not np.all(np.isfinite(ego)):
            raise ValueError(f"scene.ego must be a finite (x, y, theta), got {scene.ego!r}")
        if ball_xyz.shape != (3,) or not np.all(np.isfinite(ball_xyz)):
            raise ValueError(f"scene.ball must be a finite (x, y, z), got {scene.ball!r}")
        robots = []
        for i, p in enumerate(scene.robots):
            p = np.asarray(p, dtype=float).reshape(-1)
            if p.shape != (3,) or not np.all(np.isfinite(p)):
                raise ValueError(f"scene.robots[{i}] must be a finite (x, y, theta), got {p!r}")
            robots.append(p)

        look, post = self._look(rng)
        mount = self.camera.mount
        if "jitter" in post:
            dp, dr, dy, dh = post["jitter"]
            mount = CameraMount(
                offset_x=mount.offset_x, offset_y=mount.offset_y, height=max(1e-3, mount.height + dh),
                pitch=mount.pitch + dp, roll=mount.roll + dr, yaw=mount.yaw + dy,
            )
        r_rc = mount.rotation()
        t_rc = mount.translation()
        th = float(ego[2])
        c, s = math.cos(th), math.sin(th)
        rz = np.array([[c, -s, 0.0], [s, c, 0.0], [0.0, 0.0, 1.0]])  # robot -> field
        e = np.array([ego[0], ego[1], 0.0])
        R = r_rc.T @ rz.T  # field -> camera
        t = -R @ e - r_rc.T @ t_rc
        cam_f = e + rz @ t_rc  # camera centre, field frame
        self._R, self._t, self._cam_f = R, t, cam_f

        w, h = self._canvas_size
        frame = np.empty((h, w, 3), np.uint8)
        cv2.rectangle(frame, (0, 0), (w, h), look.colors["ceiling"], -1)
        ids = np.zeros((h, w), np.uint8)

        fg = scene.field
        cfg = self.config
        static = _static_geometry(fg, (cfg.room_margin, cfg.room_height, cfg.circle_segments, cfg.goal_style))

        # enclosing walls, then the floor, then the boundary wall: none of them can hide the others wrongly
        self._draw_static(frame, static, look, scene, ball_xyz)

        # solids and their ground truth
        gts: list[dict] = []
        solids: list[_Solid] = []
        for side in fg.goal_sides:
            gc = fg.goal_centre(side)
            gts.append({"cls": ObjectClass.GOAL, "ground": gc, "parts": []})
            gi = len(gts) - 1
            for gside, verts, keys in static.goal_boxes:
                if gside != side or not self._maybe_visible(verts):
                    continue
                solids.append(
                    _Solid(gi, verts, _BOX_FACE_IDX, _BOX_NORMALS, [look.colors[k] for k in keys], axes=(_X, _Y))
                )
        rs = scene.robot_spec
        for i, p in enumerate(robots):
            gts.append({"cls": ObjectClass.ROBOT, "ground": p[:2], "parts": []})
            if not self._sphere_maybe_visible(np.array([p[0], p[1], rs.height / 2]), math.hypot(rs.radius, rs.height / 2)):
                continue
            solids.append(self._robot_solid(len(gts) - 1, p, rs, look, cfg.marker_colors[i % len(cfg.marker_colors)]))
        if scene.ball_in_play:  # a ball out of play has been taken off the field
            gts.append({"cls": ObjectClass.BALL, "ground": ball_xyz[:2], "parts": []})
            solids.append(_Solid(len(gts) - 1, ball_xyz[None].copy(), radius=scene.ball_spec.radius))

        visible = []
        for sd in solids:
            if self._prepare(sd, look.light):
                visible.append(sd)
                gts[sd.gt]["parts"].append(sd.silhouette)
        for sd in _paint_order(visible, cam_f):
            if sd.radius > 0:
                self._paint_ball(frame, ids, sd, look)
            else:
                for poly, color in sd.draw:
                    cv2.fillConvexPoly(frame, poly, color, cv2.LINE_8, _SHIFT)
                cv2.fillConvexPoly(ids, np.round(sd.silhouette * _SCALE).astype(np.int32), sd.gt + 1, cv2.LINE_8, _SHIFT)

        boxes = self._ground_truth(gts, ids, ego)
        frame = self._finish(frame, post)
        return frame, boxes

    # --- drawing helpers ---------------------------------------------------------------------------
    def _sphere_maybe_visible(self, centre_f: np.ndarray, radius: float) -> bool:
        """Conservative test: False only when the sphere lies wholly outside the canvas frustum."""
        pc = self._R @ centre_f + self._t
        return bool(np.all(self._frustum @ pc >= -radius))

    def _maybe_visible(self, verts_f: np.ndarray) -> bool:
        lo, hi = verts_f.min(axis=0), verts_f.max(axis=0)
        return self._sphere_maybe_visible(0.5 * (lo + hi), 0.5 * float(np.linalg.norm(hi - lo)))

    def _to_cam(self, pts: np.ndarray) -> np.ndarray:
        return pts @ self._R.T + self._t

    def _project(self, pc: np.ndarray) -> np.ndarray:
        """Camera-frame points (..., 3) with z > 0 -> canvas pixels (..., 2) (pinhole)."""
        K = self._Kc
        z = pc[..., 2]
        x, y = pc[..., 0] / z, pc[..., 1] / z
        return np.stack([K[0, 0] * x + K[0, 1] * y + K[0, 2], K[1, 1] * y + K[1, 2]], axis=-1)

    def _pixel_polys(self, pc: np.ndarray, tags: np.ndarray | None = None) -> tuple[np.ndarray | None, np.ndarray | None]:
        """Camera-frame polygons (Q, n, 3) -> canvas pixel polygons (Q', 2n, 2) in 1/16 px (int32),
        near-clipped, with polygons wholly outside the canvas dropped, and the ``tags`` of those kept.
        (None, None) if nothing is left."""
        w, h = self._canvas_size
        inside = pc[..., 2] >= _NEAR
        front = inside.all(axis=1)
        straddle = ~front & inside.any(axis=1)
        keep = front | straddle
        if not keep.any():
            return None, None
        out = np.repeat(pc, 2, axis=1)
        if straddle.any():
            out[straddle] = _clip_near_batch(pc[straddle])
        out = out[keep]
        uv = self._project(out)
        tags = tags[keep] if tags is not None else None
        seen = ~(
            (uv[..., 0] < -1).all(axis=1) | (uv[..., 0] > w).all(axis=1) | (uv[..., 1] < -1).all(axis=1) | (uv[..., 1] > h).all(axis=1)
        )
        if not seen.any():
            return None, None
        pts = np.round(np.clip(uv[seen], -1e7, 1e7) * _SCALE).astype(np.int32)
        return pts, (tags[seen] if tags is not None else None)

    def _draw_static(self, frame, static: _Static, look: _Look, scene: Scene, ball_xyz: np.ndarray) -> None:
        """Room, floor, lines and boundary wall: one transform and clip for all quads, one fill per layer."""
        quads = static.quads
        facing = (np.einsum("qj,qj->q", static.normals, self._cam_f - quads[:, 0]) > 0) | static.floor
        pts, layer = self._pixel_polys(self._to_cam(quads[facing]), static.layer[facing])
        antialias = self.config.antialias
        for i, key in enumerate(static.keys):
            if pts is not None:
                sel = layer == i
                if sel.any():
                    aa = antialias and key == "line"  # thin far lines; solids stay aliased (no seams)
                    cv2.fillPoly(frame, pts[sel], look.colors[key], cv2.LINE_AA if aa else cv2.LINE_8, _SHIFT)
            if i == static.shadow_after and scene.ball_in_play and ball_xyz[2] < 1.0:  # contact shadow under the ball
                a = np.linspace(0, 2 * math.pi, 17)[:-1]
                rr = scene.ball_spec.radius * 0.85
                shadow = np.stack([ball_xyz[0] + rr * np.cos(a), ball_xyz[1] + rr * np.sin(a), np.full_like(a, 1e-4)], axis=1)
                self._fill_quads(frame, shadow[None], tuple(0.55 * v for v in look.colors["carpet"]))

    def _fill_quads(self, img, polys: np.ndarray, color) -> None:
        """Fill field-frame polygons (Q, n, 3) (no culling) in one colour."""
        pts, _ = self._pixel_polys(self._to_cam(polys))
        if pts is not None:
            cv2.fillPoly(img, pts, color, cv2.LINE_8, _SHIFT)

    def _robot_solid(self, gt, pose, spec, look, marker) -> _Solid:
        outline, faces, normals_local, front_face = _robot_template(spec)
        c, s = math.cos(pose[2]), math.sin(pose[2])
        rot = np.array([[c, s], [-s, c]])
        xy = outline @ rot + pose[:2]
        n = len(xy)
        verts = np.zeros((2 * n, 3))
        verts[:n, :2] = xy
        verts[n:, :2] = xy
        verts[n:, 2] = spec.height
        normals = normals_local.copy()
        normals[:, :2] = normals_local[:, :2] @ rot
        colors = [look.colors["robot"]] * len(faces)
        colors[front_face] = look.colors["robot_front"]
        a = np.linspace(0, 2 * math.pi, 17)[:-1]
        rm = 0.025
        disk = np.stack([pose[0] + rm * np.cos(a), pose[1] + rm * np.sin(a), np.full_like(a, spec.height + 1e-4)], axis=1)
        return _Solid(gt, verts, faces, normals, colors, extra=[(disk, marker)])

    def _prepare(self, sd: _Solid, light) -> bool:
        """Project a solid: its visible faces (pixel polygons), silhouette, image box and depth.
        False when it is outside the canvas or behind the camera."""
        w, h = self._canvas_size
        cam = self._cam_f
        if sd.radius > 0:
            sil = self._sphere_silhouette(sd.vertices[0], sd.radius)
            if sil is None:
                return False
            sd.silhouette = sil
            sd.depth = float(np.linalg.norm(sd.vertices[0] - cam)) - sd.radius
            uv_all = sil
        else:
            vc = self._to_cam(sd.vertices)
            z = vc[:, 2]
            if (z < _NEAR).all():
                return False
            if (z >= _NEAR).all():
                uv_all = self._project(vc)
            else:
                uv_all = None
        if uv_all is not None:
            x0, y0 = uv_all.min(axis=0)
            x1, y1 = uv_all.max(axis=0)
            if x1 < -0.5 or y1 < -0.5 or x0 > w - 0.5 or y0 > h - 0.5:
                return False
        if sd.radius == 0:
            first = np.array([f[0] for f in sd.faces])
            facing = np.einsum("fj,fj->f", sd.normals, cam - sd.vertices[first]) > 0
            shade = 0.88 + 0.25 * (sd.normals @ light)  # vertical faces near 0.9, tops brighter, away-facing darker
            if uv_all is not None:
                ipts = np.round(uv_all * _SCALE).astype(np.int32)
                polys = [(ipts[sd.faces[k]], k) for k in np.flatnonzero(facing)]
                pts_all = uv_all
            else:
                polys, parts = [], []
                for k in np.flatnonzero(facing):
                    poly = _clip_near(vc[sd.faces[k]])
                    if poly is None:
                        continue
                    uv = self._project(poly)
                    parts.append(uv)
                    polys.append((np.round(np.clip(uv, -1e7, 1e7) * _SCALE).astype(np.int32), k))
                if not parts:
                    return False
                pts_all = np.concatenate(parts)
            for poly, k in polys:
                f = float(shade[k])
                sd.draw.append((poly, tuple(min(255.0, v * f) for v in sd.colors[k])))
                if sd.normals[k, 2] > 0.5:
                    for poly3, color2 in sd.extra:
                        dc = self._to_cam(poly3)
                        if (dc[:, 2] >= _NEAR).all():
                            sd.draw.append((np.round(self._project(dc) * _SCALE).astype(np.int32), color2))
            sd.silhouette = cv2.convexHull(pts_all.astype(np.float32))[:, 0, :].astype(float)
            sd.depth = float(np.linalg.norm(sd.vertices.mean(axis=0) - cam))
        sil = sd.silhouette
        x0, y0 = sil.min(axis=0)
        x1, y1 = sil.max(axis=0)
        if x1 < -0.5 or y1 < -0.5 or x0 > w - 0.5 or y0 > h - 0.5:
            return False
        sd.bbox = (float(x0), float(y0), float(x1), float(y1))
        return True

    def _sphere_silhouette(self, centre_f: np.ndarray, r: float) -> np.ndarray | None:
        """Canvas-pixel polygon of a sphere's outline: the projected circle of tangency of the viewing cone."""
        C = self._to_cam(centre_f[None])[0]
        d2 = float(C @ C)
        if d2 <= r * r * 1.0001:
            return None
        d = math.sqrt(d2)
        q = C * (1 - r * r / d2)
        rho = r * math.sqrt(d2 - r * r) / d
        u = np.cross(C, [0.0, 1.0, 0.0] if abs(C[1]) < 0.9 * d else [1.0, 0.0, 0.0])
        u /= np.linalg.norm(u)
        v = np.cross(C / d, u)
        n = 96
        a = np.linspace(0, 2 * math.pi, n, endpoint=False)
        pts = q + rho * (np.cos(a)[:, None] * u + np.sin(a)[:, None] * v)
        if (pts[:, 2] < _NEAR).any():
            return None  # the outline reaches behind the camera: the ball is beside or behind it, unseen
        return self._project(pts)

    def _paint_ball(self, frame, ids, sd: _Solid, look: _Look) -> None:
        w, h = self._canvas_size
        x0, y0, x1, y1 = sd.bbox
        i0, i1 = max(0, int(math.floor(x0)) - 1), min(w - 1, int(math.ceil(x1)) + 1)
        j0, j1 = max(0, int(math.floor(y0)) - 1), min(h - 1, int(math.ceil(y1)) + 1)
        if i1 < i0 or j1 < j0:
            return
        C = self._to_cam(sd.vertices[0][None])[0]
        r = sd.radius
        uu, vv = np.meshgrid(np.arange(i0, i1 + 1, dtype=float), np.arange(j0, j1 + 1, dtype=float))
        Ki = self._Kc_inv
        dx = Ki[0, 0] * uu + Ki[0, 1] * vv + Ki[0, 2]
        dy = Ki[1, 1] * vv + Ki[1, 2]
        inv = 1.0 / np.sqrt(dx * dx + dy * dy + 1.0)
        dx, dy, dz = dx * inv, dy * inv, inv  # unit rays
        tc = dx * C[0] + dy * C[1] + dz * C[2]
        d2 = float(C @ C)
        m2 = np.maximum(d2 - tc * tc, 0.0)  # squared distance from the centre to each ray
        d = math.sqrt(d2)
        # coverage from the angular distance to the outline, one pixel ~ 1 / f radians
        beta = math.asin(min(1.0, r / d))
        alpha = np.arctan2(np.sqrt(m2), tc)
        cov = np.clip((beta - alpha) * self._Kc[0, 0] + 0.5, 0.0, 1.0)
        if not (cov > 0).any():
            return
        th = np.sqrt(np.maximum(r * r - m2, 0.0))
        tt = tc - th
        nx, ny, nz = (dx * tt - C[0]) / r, (dy * tt - C[1]) / r, (dz * tt - C[2]) / r
        L = self._R @ look.light
        lam = np.maximum(nx * L[0] + ny * L[1] + nz * L[2], 0.0)
        hv = L - np.array([0.0, 0.0, 1.0])  # half vector for a viewer along -z (approximately the rays)
        hv /= np.linalg.norm(hv)
        spec = np.maximum(nx * hv[0] + ny * hv[1] + nz * hv[2], 0.0) ** 24
        inten = 0.45 + 0.7 * lam
        col = look.ball_color[None, None, :] * inten[..., None] + (70.0 * spec)[..., None]
        roi = frame[j0 : j1 + 1, i0 : i1 + 1].astype(np.float32)
        a = cov[..., None]
        frame[j0 : j1 + 1, i0 : i1 + 1] = np.clip(a * col + (1 - a) * roi, 0, 255).astype(np.uint8)
        idr = ids[j0 : j1 + 1, i0 : i1 + 1]
        idr[cov >= 0.5] = sd.gt + 1

    # --- ground truth ------------------------------------------------------------------------------
    def _to_output(self, poly: np.ndarray) -> np.ndarray | None:
        """Canvas-pixel polygon -> output-pixel polygon (distorted, supersampling undone), unclipped."""
        if self._distort:
            px, py = self._pad
            K = self._hi.K
            n = np.c_[poly[:, 0] - px, poly[:, 1] - py]
            yn = (n[:, 1] - K[1, 2]) / K[1, 1]
            xn = (n[:, 0] - K[0, 2] - K[0, 1] * yn) / K[0, 0]
            xr0, yr0, xr1, yr1 = self._norm_rect
            mx, my = 0.02 * (xr1 - xr0), 0.02 * (yr1 - yr0)
            clipped = _clip_rect(np.c_[xn, yn], xr0 - mx, yr0 - my, xr1 + mx, yr1 + my)
            if clipped is None:
                return None
            # densify: straight edges bend under distortion
            seg = []
            step = 2.0 / K[0, 0]
            m = len(clipped)
            for i in range(m):
                a, b = clipped[i], clipped[(i + 1) % m]
                k = max(1, int(math.ceil(np.linalg.norm(b - a) / step)))
                f = np.arange(k)[:, None] / k
                seg.append(a + (b - a) * f)
            dense = np.concatenate(seg)
            xd, yd = self._hi.distort_normalized(dense[:, 0], dense[:, 1])
            poly = np.c_[K[0, 0] * xd + K[0, 1] * yd + K[0, 2], K[1, 1] * yd + K[1, 2]]
        k = self.config.supersample
        if k > 1:
            poly = (poly + 0.5) / k - 0.5
        return poly

    def _ground_truth(self, gts: list[dict], ids: np.ndarray, ego: np.ndarray) -> list[GroundTruthBox]:
        W, H = self.camera.width, self.camera.height
        out = []
        for gi, g in enumerate(gts):
            parts = g["parts"]
            if not parts:
                continue
            boxes = []
            for p in parts:
                q = self._to_output(p)
                if q is None:
                    continue
                q = _clip_rect(q, -0.5, -0.5, W - 0.5, H - 0.5)
                if q is None:
                    continue
                boxes.append((*q.min(axis=0), *q.max(axis=0)))
            if not boxes:
                continue
            b = np.array(boxes)
            x0, x1 = (min(max(v, -0.5), W - 0.5) for v in (b[:, 0].min(), b[:, 2].max()))
            y0, y1 = (min(max(v, -0.5), H - 0.5) for v in (b[:, 1].min(), b[:, 3].max()))
            box = (float(x0), float(y0), float(x1), float(y1))  # clamped: clipping leaves 1e-15 overshoots
            allp = np.concatenate(parts)
            cx0, cy0 = np.floor(allp.min(axis=0)).astype(int)
            cx1, cy1 = np.ceil(allp.max(axis=0)).astype(int)
            ch, cw = ids.shape
            sl = (slice(max(0, cy0), min(ch, cy1 + 1)), slice(max(0, cx0), min(cw, cx1 + 1)))
            mask = ids[sl] == gi + 1
            if self._valid is not None:
                mask &= self._valid[sl]
            count = int(np.count_nonzero(mask))
            if count == 0:
                continue
            area = _polygon_area(parts[0]) if len(parts) == 1 else _union_area(parts)
            frac = float(min(1.0, count / area)) if area > 0 else 0.0
            if frac < self.config.min_visible_fraction:
                continue
            ground = field_to_robot(np.asarray(g["ground"], dtype=float), ego)
            out.append(
                GroundTruthBox(
                    cls=g["cls"], box=box, visible_fraction=frac, distance=float(np.hypot(*ground)),
                    position_robot=(float(ground[0]), float(ground[1])),
                )
            )
        return out

    # --- post-processing ---------------------------------------------------------------------------
    def _finish(self, frame: np.ndarray, post: dict) -> np.ndarray:
        if self._distort:
            frame = cv2.remap(frame, self._map1, self._map2, cv2.INTER_LINEAR, borderMode=cv2.BORDER_REPLICATE)
        k = self.config.supersample
        if k > 1:
            frame = cv2.resize(frame, (self.camera.width, self.camera.height), interpolation=cv2.INTER_AREA)
        if not post:
            return frame
        if post["blur"] > 0:
            frame = cv2.GaussianBlur(frame, (0, 0), post["blur"])
        gain, bias = post["gain"], post["bias"]
        lut = np.clip(np.arange(256)[:, None] * gain[None, :] + bias, 0, 255).astype(np.uint8).reshape(256, 1, 3)
        frame = cv2.LUT(frame, lut)
        if post["noise"] > 0:
            # Gaussian noise by inverse-CDF lookup of uniform random bytes from the generator (256 levels,
            # tails cut at 2.66 sigma): two LUTs give the positive and negative parts, added with saturation
            u = np.frombuffer(post["rng"].bytes(frame.size), np.uint8).reshape(frame.shape)
            levels = np.round(_NORMAL_QUANTILES * post["noise"])
            pos = np.clip(levels, 0, 255).astype(np.uint8)
            neg = np.clip(-levels, 0, 255).astype(np.uint8)
            frame = cv2.subtract(cv2.add(frame, cv2.LUT(u, pos)), cv2.LUT(u, neg))
        if post["jpeg"] > 0:
            ok, buf = cv2.imencode(".jpg", frame, [cv2.IMWRITE_JPEG_QUALITY, post["jpeg"]])
            if ok:
                frame = cv2.imdecode(buf, cv2.IMREAD_COLOR)
        return np.ascontiguousarray(frame)


def _union_area(parts: list[np.ndarray]) -> float:
    """Area (px^2) of the union of polygons, rasterised on a grid of at most ~256 cells a side."""
    allp = np.concatenate(parts)
    lo = allp.min(axis=0)
    span = allp.max(axis=0) - lo
    s = min(1.0, 256.0 / max(1e-9, float(span.max())))
    shape = (int(math.ceil(span[1] * s)) + 3, int(math.ceil(span[0] * s)) + 3)
    mask = np.zeros(shape, np.uint8)
    pts = [np.round(((p - lo) * s + 1) * _SCALE).astype(np.int32) for p in parts]
    cv2.fillPoly(mask, pts, 1, cv2.LINE_8, _SHIFT)
    return float(np.count_nonzero(mask)) / (s * s)


__all__ = ["OnboardRenderer", "RenderConfig", "DomainRandomization", "GroundTruthBox", "GOAL_STYLES"]
