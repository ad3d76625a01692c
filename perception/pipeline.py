"""The onboard perception pipeline: camera frame (+ odometry) -> percepts per observation slot.

One object, ``PerceptionPipeline``, runs the same code in the simulator's perception mode and on the robot:

1. **detect**: the ONNX detector (``perception.detector.Detector``) finds balls, robots and goals;
2. **filter** impossible detections (``PipelineConfig``): low score; box bottom at or above the floor's
   horizon; a floor point beyond ``max_range`` or beyond the farthest point inside the field's boundary wall
   (the field diagonal; no robot pose is needed); a box whose pixel size does not fit the object's physical
   size at the distance it was localised at (``size_ratio_min`` .. ``size_ratio_max``; truncated boxes
   touching the image border are only checked against the upper bound);
3. **localise**: balls and robots through ``perception.localization.GroundLocalizer`` (regression or
   geometric cast); a goal's posts come from its box's bottom corners back-projected onto the floor -- the
   left corner is the left post as seen facing the goal from the field. Both corners lie on the row of the
   *nearer* post, so the farther post is pushed out along its viewing ray until the posts are a goal width
   apart; which post is nearer the box cannot tell, so both hypotheses go to the tracker, which keeps the
   one that agrees with its estimate (``GoalMeasurement.alternative``). A corner on the image border is
   not a post (the goal is cut off there) and stays unmeasured;
4. **track** (``perception.tracker.Tracker``) with the robot's odometry since the previous frame;
5. **landmarks** for the self-localiser: the frame's white field-line points (``perception.field_lines``; the
   detections' boxes are masked out) and every goal measurement of the frame, the target goal or not.

Robot frame: x forward, y left, z up, metres, origin on the floor below the robot centre. numpy, OpenCV and
onnxruntime only (no simulator imports): the robot runner imports this module.
"""

from __future__ import annotations

import math
import time
from dataclasses import dataclass, field, replace
from pathlib import Path
from typing import Protocol, Sequence

import numpy as np

from perception.camera import CameraModel, load_camera
from perception.detection import Detection
from perception.field import BALL, ROBOT, BallSpec, FieldGeometry, RobotSpec
from perception.field_lines import FieldLineConfig, FieldLineDetector
from perception.landmarks import FrameLandmarks, LinePoints
from perception.memory import OdometryDelta
from perception.percept import ObjectClass, Percept
from perception.tracker import FrameMeasurements, GoalMeasurement, Tracker, TrackerConfig


def tracker_config_for_field(field: FieldGeometry, base: TrackerConfig | None = None) -> TrackerConfig:
    """``base`` (default ``TrackerConfig()``) with the target-goal assignment radius set to half the field's
    length: a goal measurement nearer the target-goal estimate than that cannot be the other goal. A half
    field has no other goal: the radius spans the whole walled area, so every goal seen is the target."""
    if field.goals == 1:
        (x1, y1), (x0, _) = field.boundary()[:2].tolist()
        return replace(base or TrackerConfig(), goal_assign_radius=float(np.hypot(x1 - x0, 2 * y1)))
    return replace(base or TrackerConfig(), goal_assign_radius=field.length / 2)


class _Detects(Protocol):
    def detect(self, frame_bgr: np.ndarray) -> list[Detection]: ...


class _Locates(Protocol):
    def locate(self, det: Detection) -> Percept | None: ...


@dataclass(frozen=True)
class PipelineConfig:
    """Filtering and goal-post settings (metres, pixels). ``field``: the field played on (no default: the
    range filter and the goal width depend on it)."""

    field: FieldGeometry
    ball: BallSpec = BALL
    robot: RobotSpec = ROBOT
    min_score: float = 0.3
    """Detections scoring below this are dropped."""
    max_range: float = 4.0
    """Floor points farther than this from the robot (m) are dropped; the detector works to about 3.5 m
    (the state mode's detection range) and the error grows with the square of the distance."""
    horizon_margin_px: float = 2.0
    """A box whose bottom edge is less than this many pixels below the horizon is dropped."""
    size_ratio_min: float = 0.4
    """Smallest measured / expected pixel size accepted (occlusion makes boxes smaller)."""
    size_ratio_max: float = 2.5
    """Largest measured / expected pixel size accepted."""
    border_margin_px: float = 2.0
    """A box edge this close to the image border is treated as cut off by the border."""
    goal_pixel_sigma: float = 2.0
    """Std (px) of a goal box's bottom corners, propagated into the posts' covariance."""
    goal_sigma_per_metre: float = 0.04
    """Model error std of a goal post (m per metre of distance): the box corner is not exactly the post."""
    goal_min_sigma: float = 0.02
    """Floor on a goal post's position std (m)."""
    goal_single_post_sigma: float = 0.5
    """Extra std (m) along the line of sight of a goal post measured with the other post cut off by the image
    border (its distance is unreliable then, its bearing is not)."""
    pitch_sigma: float = math.radians(0.3)
    """Std (rad) of the camera's pitch about its calibrated value (the robot rocks when it accelerates):
    adds ``(d^2 + h^2) / h * pitch_sigma`` along the line of sight to every floor position's std."""

    def __post_init__(self) -> None:
        for name in ("field", "ball", "robot"):
            expected = {"field": FieldGeometry, "ball": BallSpec, "robot": RobotSpec}[name]
            if not isinstance(getattr(self, name), expected):
                raise ValueError(f"PipelineConfig.{name} must be a {expected.__name__}, got {getattr(self, name)!r}")
        for name in ("min_score", "horizon_margin_px", "border_margin_px", "goal_pixel_sigma",
                     "goal_sigma_per_metre", "goal_min_sigma", "pitch_sigma", "goal_single_post_sigma"):
            v = getattr(self, name)
            if not (isinstance(v, (int, float)) and math.isfinite(v) and v >= 0):
                raise ValueError(f"PipelineConfig.{name} must be a finite number >= 0, got {v!r}")
        for name in ("max_range", "size_ratio_min", "size_ratio_max"):
            v = getattr(self, name)
            if not (isinstance(v, (int, float)) and math.isfinite(v) and v > 0):
                raise ValueError(f"PipelineConfig.{name} must be a finite number > 0, got {v!r}")
        if self.min_score > 1:
            raise ValueError(f"PipelineConfig.min_score must be in [0, 1], got {self.min_score}")
        if self.size_ratio_min >= self.size_ratio_max:
            raise ValueError("PipelineConfig.size_ratio_min must be smaller than size_ratio_max")

    @property
    def field_range(self) -> float:
        """Farthest distance (m) between two points inside the boundary wall: beyond it nothing is on the field."""
        f = self.field
        return math.hypot(f.length + 2 * f.boundary_width, f.width + 2 * f.boundary_width)


@dataclass(frozen=True)
class LocatedObject:
    """An accepted detection and where it is: ``percept`` (ball, robot: its centre; goal: the posts'
    midpoint, or the one visible post) and for goals the ``goal`` posts."""

    detection: Detection
    percept: Percept
    goal: GoalMeasurement | None = None

    @property
    def cls(self) -> ObjectClass:
        return self.detection.cls


@dataclass(frozen=True)
class PipelineOutput:
    """One processed frame.

    ``percepts_by_slot``: the tracker's estimate per observation slot (for ``perception.observation.encode``);
    ``detections``: everything the detector returned; ``raw_percepts``: the accepted, localised detections of
    this frame (before tracking); ``rejected``: (detection, reason) for the filtered ones; ``timings``:
    milliseconds per stage (``detect``, ``localize``, ``track``, ``lines``, ``total``); ``landmarks``: the
    frame's field-line points (none without a frame or a line detector) and all its goal measurements (each
    with its ``alternative`` reading), for the self-localiser.
    """

    percepts_by_slot: dict[str, Percept]
    detections: tuple[Detection, ...]
    raw_percepts: tuple[LocatedObject, ...]
    rejected: tuple[tuple[Detection, str], ...] = ()
    timings: dict[str, float] = field(default_factory=dict)
    landmarks: FrameLandmarks = field(default_factory=FrameLandmarks.empty)


class PerceptionPipeline:
    """Detector -> filters -> ground localisation -> tracker. See the module docstring.

    ``camera``: the calibrated, mounted camera whose frames are processed (its resolution is the frames');
    ``detector``: anything with ``detect(frame_bgr) -> list[Detection]`` (None: only ``process_detections``);
    ``localizer``: anything with ``locate(Detection) -> Percept | None`` (a ``GroundLocalizer``);
    ``tracker``: a ``Tracker`` (default: a new one for the config's field); ``config``: a ``PipelineConfig``;
    ``lines``: the field-line percept run on every frame ``process`` gets: True (default) a
    ``FieldLineDetector`` for the camera with its default config, a ``FieldLineDetector``, or False for none
    (``line_detector`` is then None and the landmarks hold no line points).
    """

    def __init__(
        self,
        camera: CameraModel,
        detector: _Detects | None,
        localizer: _Locates,
        tracker: Tracker | None = None,
        *,
        config: PipelineConfig,
        lines: FieldLineDetector | bool = True,
    ) -> None:
        if not isinstance(camera, CameraModel):
            raise ValueError(f"camera must be a CameraModel, got {type(camera).__name__}")
        if isinstance(lines, FieldLineDetector):
            if (lines.camera.width, lines.camera.height) != (camera.width, camera.height):
                raise ValueError("lines: the FieldLineDetector's camera resolution differs from the pipeline's camera")
            self.line_detector: FieldLineDetector | None = lines
        elif lines is True:
            self.line_detector = FieldLineDetector(camera)
        elif lines is False:
            self.line_detector = None
        else:
            raise ValueError(f"lines must be True, False or a FieldLineDetector, got {lines!r}")
        self.camera = camera
        self.detector = detector
        self.localizer = localizer
        if not isinstance(config, PipelineConfig):
            raise ValueError(f"config must be a PipelineConfig, got {type(config).__name__}")
        self.config = config
        self.tracker = tracker if tracker is not None else Tracker(tracker_config_for_field(self.config.field))
        # The floor's horizon is a straight line v = a + b u (pinhole).
        v0, v1 = camera.horizon_row(0.0), camera.horizon_row(1.0)
        self._horizon = (v0, v1 - v0)

    @classmethod
    def from_files(
        cls,
        camera_yaml: str | Path,
        model_path: str | Path,
        regression: str | Path | None = None,
        *,
        config: PipelineConfig,
        tracker_config: TrackerConfig | None = None,
        threads: int | None = None,
        providers: Sequence | None = None,
        line_config: FieldLineConfig | None = None,
    ) -> "PerceptionPipeline":
        """Build the robot's pipeline from a camera YAML (with mounting pose), an ONNX detector and optionally
        a ground-regression file (``calibrate ground-regression``), with a field-line percept for the camera
        (``line_config``: its settings, default ``FieldLineConfig()``)."""
        from perception.detector import Detector
        from perception.ground_regression import load_regression
        from perception.localization import GroundLocalizer

        camera = load_camera(camera_yaml, require_mount=True)
        reg = load_regression(regression) if regression is not None else None
        if reg is not None and (reg.image_width, reg.image_height) != (camera.width, camera.height):
            raise ValueError(
                f"ground regression {regression} is for {reg.image_width}x{reg.image_height} frames, "
                f"camera {camera_yaml} delivers {camera.width}x{camera.height}"
            )
        detector = Detector(model_path=model_path, providers=providers, threads=threads)
        localizer = GroundLocalizer(camera, regression=reg)
        return cls(camera, detector, localizer, Tracker(tracker_config or tracker_config_for_field(config.field)),
                   config=config, lines=FieldLineDetector(camera, line_config))

    def reset(self, goal_hint: np.ndarray | None = None) -> None:
        """Start a new episode: forget all tracks (see ``Tracker.reset`` for ``goal_hint``)."""
        self.tracker.reset(goal_hint=goal_hint)

    # --- the per-frame entry points ----------------------------------------------------------------------
    def process(self, frame_bgr: np.ndarray, odometry: OdometryDelta, dt: float) -> PipelineOutput:
        """Run the whole pipeline on one BGR frame of the camera's resolution."""
        if self.detector is None:
            raise ValueError("this pipeline has no detector; use process_detections or pass a detector")
        frame = np.asarray(frame_bgr)
        if frame.ndim != 3 or frame.shape[2] != 3:
            raise ValueError(f"frame must be a BGR image of shape (H, W, 3), got shape {frame.shape}")
        if frame.shape[:2] != (self.camera.height, self.camera.width):
            raise ValueError(
                f"frame is {frame.shape[1]}x{frame.shape[0]} but the camera is calibrated for "
                f"{self.camera.width}x{self.camera.height}; use camera.scaled() or resize the frame"
            )
        t0 = time.perf_counter()
        detections = list(self.detector.detect(frame))
        t1 = time.perf_counter()
        lines = None
        if self.line_detector is not None:
            lines = self.line_detector.detect(
                frame, exclude=[d for d in detections if isinstance(d, Detection) and d.score >= self.config.min_score])
        t2 = time.perf_counter()
        out = self.process_detections(detections, odometry, dt, lines=lines)
        timings = dict(out.timings)
        timings["detect"] = (t1 - t0) * 1e3
        timings["lines"] = (t2 - t1) * 1e3
        timings["total"] = timings["total"] + timings["detect"] + timings["lines"]
        return replace(out, timings=timings)

    def process_detections(self, detections: Sequence[Detection], odometry: OdometryDelta, dt: float,
                           lines: LinePoints | None = None) -> PipelineOutput:
        """Everything after the detector: filter, localise and track the given detections. ``lines``: the
        frame's field-line points for the output's landmarks (none if not given)."""
        t0 = time.perf_counter()
        located, rejected = self.measure(detections)
        t1 = time.perf_counter()
        m = FrameMeasurements(
            balls=tuple(o.percept for o in located if o.cls == ObjectClass.BALL),
            robots=tuple(o.percept for o in located if o.cls == ObjectClass.ROBOT),
            goals=tuple(o.goal for o in located if o.goal is not None),
        )
        slots = self.tracker.step(m, odometry, dt)
        t2 = time.perf_counter()
        timings = {"detect": 0.0, "localize": (t1 - t0) * 1e3, "track": (t2 - t1) * 1e3, "lines": 0.0,
                   "total": (t2 - t0) * 1e3}
        landmarks = FrameLandmarks(lines if lines is not None else LinePoints.empty(), m.goals)
        return PipelineOutput(slots, tuple(detections), tuple(located), tuple(rejected), timings, landmarks)

    # --- measurement: filter + localise (no state) ---------------------------------------------------------
    def measure(self, detections: Sequence[Detection]) -> tuple[list[LocatedObject], list[tuple[Detection, str]]]:
        """Filter and localise one frame's detections. Returns (accepted, [(rejected, reason)])."""
        located: list[LocatedObject] = []
        rejected: list[tuple[Detection, str]] = []
        for det in detections:
            if not isinstance(det, Detection):
                raise ValueError(f"detections must be perception.detection.Detection, got {type(det).__name__}")
            obj, reason = self._measure_one(det)
            if obj is None:
                rejected.append((det, reason))
            else:
                located.append(obj)
        return located, rejected

    def horizon_at(self, u: float) -> float:
        """Image row of the floor's horizon at column ``u`` (px)."""
        a, b = self._horizon
        return float(a + b * u)

    def _touches(self, det: Detection) -> tuple[bool, bool, bool, bool]:
        m = self.config.border_margin_px
        x0, y0, x1, y1 = det.box
        return x0 <= m, y0 <= m, x1 >= self.camera.width - 1 - m, y1 >= self.camera.height - 1 - m

    def _range_reason(self, xy: np.ndarray) -> str | None:
        d = float(np.hypot(*xy))
        if d > self.config.max_range:
            return f"beyond max range ({d:.2f} m > {self.config.max_range:.2f} m)"
        if d > self.config.field_range:
            return f"beyond the field boundary ({d:.2f} m > {self.config.field_range:.2f} m)"
        if xy[0] < 0:
            return "behind the camera"
        return None

    def _depth(self, xy: np.ndarray, z: float) -> float:
        """Depth (m) along the optical axis of the robot-frame point (x, y, z)."""
        return float(self.camera.robot_to_camera(np.array([xy[0], xy[1], z]))[2])

    def _size_reason(self, det: Detection, measured: float, expected: float, what: str, truncated: bool) -> str | None:
        if not (expected > 0 and math.isfinite(expected)):
            return f"{what}: no expected size"
        ratio = measured / expected
        if ratio > self.config.size_ratio_max:
            return f"{what} {measured:.1f} px too large for the distance (expected {expected:.1f} px)"
        if ratio < self.config.size_ratio_min and not truncated:
            return f"{what} {measured:.1f} px too small for the distance (expected {expected:.1f} px)"
        return None

    def complete_truncated(self, det: Detection, left: bool, top: bool, right: bool, bottom: bool) -> Detection:
        """A ball or robot box cut off by the image border on one side, extended to the object's full size
        (a box centre that slides inwards as an object leaves the image would look like motion).

        Ball: its box is square, so the uncut side gives the cut one. Robot: the expected width at the
        distance of its bottom edge. Boxes cut on both axes, or on opposite sides, are returned unchanged."""
        x0, y0, x1, y1 = det.box
        if det.cls == ObjectClass.BALL:
            if (left or right) and not (left and right) and not (top or bottom):
                size = y1 - y0
                x0, x1 = (x1 - size, x1) if left else (x0, x0 + size)
            elif (top or bottom) and not (top and bottom) and not (left or right):
                size = x1 - x0
                y0, y1 = (y1 - size, y1) if top else (y0, y0 + size)
            else:
                return det
        elif det.cls == ObjectClass.ROBOT:
            if not (left or right) or (left and right) or bottom:
                return det
            u = x1 if left else x0
            floor = self.camera.pixel_to_floor(np.array([u, y1]))
            if not np.all(np.isfinite(floor)):
                return det
            r = self.config.robot.radius
            ray = floor - self.camera.centre_robot[:2]
            centre = floor + r * ray / max(float(np.hypot(*ray)), 1e-9)
            width = float(self.camera.K[0, 0]) * self.config.robot.diameter / max(
                self._depth(centre, self.config.robot.height / 2), 1e-6)
            if width <= x1 - x0:
                return det
            x0, x1 = (x1 - width, x1) if left else (x0, x0 + width)
        else:
            return det
        return Detection(det.cls, det.score, (x0, y0, x1, y1))

    def _measure_one(self, det: Detection) -> tuple[LocatedObject | None, str]:
        c = self.config
        if det.score < c.min_score:
            return None, f"score {det.score:.2f} below {c.min_score:.2f}"
        u_mid = (det.box[0] + det.box[2]) / 2
        if det.box[3] < self.horizon_at(u_mid) + c.horizon_margin_px:
            return None, "box bottom at or above the horizon"
        left, top, right, bottom = self._touches(det)
        fx = float(self.camera.K[0, 0])
        if det.cls == ObjectClass.GOAL:
            return self._measure_goal(det, left, right, top or bottom)
        p = self.localizer.locate(self.complete_truncated(det, left, top, right, bottom))
        if p is None:
            return None, "cannot be placed on the floor"
        reason = self._range_reason(p.xy)
        if reason:
            return None, reason
        if det.cls == ObjectClass.BALL:
            depth = self._depth(p.xy, c.ball.radius)
            expected = fx * c.ball.diameter / depth
            measured = max(det.width, det.height)
            reason = self._size_reason(det, measured, expected, "ball size", left or right or top or bottom)
        else:
            depth = self._depth(p.xy, c.robot.height / 2)
            expected = fx * c.robot.diameter / depth
            reason = self._size_reason(det, det.width, expected, "robot width", left or right)
        if reason:
            return None, reason
        plane = c.ball.radius if det.cls == ObjectClass.BALL else 0.0
        return LocatedObject(det, p.moved(cov=self._with_pitch(p.xy, p.cov, plane))), ""

    def _along_ray(self, xy: np.ndarray, cov: np.ndarray, sigma: float) -> np.ndarray:
        """``cov`` plus variance ``sigma^2`` along the camera's line of sight to the floor point ``xy``."""
        ray = np.asarray(xy, dtype=float) - self.camera.centre_robot[:2]
        n = float(np.hypot(*ray))
        if n < 1e-9 or sigma == 0.0:
            return cov
        u = ray / n
        return cov + np.outer(u, u) * sigma * sigma

    def _with_pitch(self, xy: np.ndarray, cov: np.ndarray, plane_z: float = 0.0) -> np.ndarray:
        """``cov`` plus the along-ray variance that a pitch error of ``pitch_sigma`` causes at ``xy``."""
        s = self.config.pitch_sigma
        if s == 0.0:
            return cov
        ray = np.asarray(xy, dtype=float) - self.camera.centre_robot[:2]
        d = float(np.hypot(*ray))
        h = max(float(self.camera.centre_robot[2]) - plane_z, 1e-3)
        if d < 1e-9:
            return cov
        u = ray / d
        sr = (d * d + h * h) / h * s
        return cov + np.outer(u, u) * sr * sr

    def _post(self, pixel: np.ndarray) -> Percept | None:
        c = self.config
        xy = self.camera.pixel_to_floor(pixel)
        if not np.all(np.isfinite(xy)):
            return None
        h = 0.5
        jac = np.empty((2, 2))
        for k in range(2):
            step = np.zeros(2)
            step[k] = h
            jac[:, k] = (self.camera.pixel_to_floor(pixel + step) - self.camera.pixel_to_floor(pixel - step)) / (2 * h)
        if not np.all(np.isfinite(jac)):
            return None
        model = max(c.goal_min_sigma, c.goal_sigma_per_metre * float(np.hypot(*xy)))
        cov = self._with_pitch(xy, c.goal_pixel_sigma**2 * (jac @ jac.T) + np.eye(2) * model**2)
        return Percept(float(xy[0]), float(xy[1]), cov=0.5 * (cov + cov.T))

    def _width_constrained(self, outer_l: Percept, outer_r: Percept, near_left: bool) -> tuple[Percept, Percept] | None:
        """The goal's inner posts if the ``near_left`` (else right) outer corner is the nearer one.

        Both box corners lie on the row of the *nearer* post's foot, so the farther post really lies farther
        out on its corner's viewing ray: at the distance where the outer corners are the goal's outer width
        apart. Returns None when no such point exists (the box is wider than the goal can look)."""
        c = self.config
        cam = self.camera.centre_robot[:2]
        near, far = (outer_l, outer_r) if near_left else (outer_r, outer_l)
        width = c.field.goal_width + 2 * c.field.wall_thickness
        q = near.xy - cam
        ray = far.xy - cam
        naive = float(np.hypot(*ray))
        if naive < 1e-9:
            return None
        u = ray / naive
        b = float(u @ q)
        disc = b * b - (float(q @ q) - width * width)
        if disc < 0:
            return None
        s = b + math.sqrt(disc)
        if s < naive - 1e-6:
            return None
        far_xy = cam + s * u
        # Along-ray uncertainty of the far post: the constraint amplifies the near post's error.
        grow = max(0.0, s - naive)
        far_cov = far.cov * (s / naive) ** 2 + np.outer(u, u) * (c.goal_sigma_per_metre * max(grow, 1.0)) ** 2
        d = far_xy - near.xy
        d = d / np.hypot(*d)
        inset = c.field.wall_thickness
        near_in = near.xy + inset * d
        far_in = far_xy - inset * d
        near_p = Percept(float(near_in[0]), float(near_in[1]), cov=near.cov)
        far_p = Percept(float(far_in[0]), float(far_in[1]), cov=0.5 * (far_cov + far_cov.T))
        return (near_p, far_p) if near_left else (far_p, near_p)

    def _measure_goal(self, det: Detection, cut_left: bool, cut_right: bool, cut_v: bool) -> tuple[LocatedObject | None, str]:
        c = self.config
        x0, y0, x1, y1 = det.box
        if cut_v:
            return None, "goal box cut off at the top or bottom of the image"
        pl = None if cut_left else self._post(np.array([x0, y1]))
        pr = None if cut_right else self._post(np.array([x1, y1]))
        if pl is None and pr is None:
            return None, "goal posts not visible (box cut off at both sides or above the horizon)"
        for post in (pl, pr):
            if post is not None:
                reason = self._range_reason(post.xy)
                if reason:
                    return None, f"goal post {reason}"
        near = min((p for p in (pl, pr) if p is not None), key=lambda p: p.distance)
        # The box's height spans from the nearest post's foot to the top of the walls.
        expected_h = float(self.camera.K[1, 1]) * c.field.wall_height / self._depth(near.xy, c.field.wall_height / 2)
        reason = self._size_reason(det, det.height, expected_h, "goal height", False)
        if reason:
            return None, reason
        score = det.score
        if pl is not None and pr is not None:
            gap = float(np.hypot(*(pl.xy - pr.xy)))
            widest = c.size_ratio_max * (c.field.goal_width + 2 * c.field.wall_thickness)
            if gap > widest:
                return None, f"goal posts {gap:.2f} m apart, wider than a goal"
            hyps = [h for h in (self._width_constrained(pl, pr, near_left=True),
                                self._width_constrained(pl, pr, near_left=False)) if h is not None]
            if not hyps:
                hyps = [(pl, pr)]
            goals = [GoalMeasurement(a.moved(confidence=score), b.moved(confidence=score), confidence=score)
                     for a, b in hyps]
            g = goals[0] if len(goals) == 1 else replace(goals[0], alternative=goals[1])
            a, b = hyps[0]
            centre = Percept(*((a.xy + b.xy) / 2), cov=(a.cov + b.cov) / 4, confidence=score)
        else:
            # With the goal cut off, the box's lowest row may belong to the cut-off part, so the visible
            # post's distance is unreliable; its bearing is not. Make it nearly a bearing-only measurement.
            if pl is not None:
                pl = pl.moved(cov=self._along_ray(pl.xy, pl.cov, c.goal_single_post_sigma))
            else:
                pr = pr.moved(cov=self._along_ray(pr.xy, pr.cov, c.goal_single_post_sigma))
            centre = (pl or pr).moved(confidence=score)
            g = GoalMeasurement(
                post_left=None if pl is None else pl.moved(confidence=score),
                post_right=None if pr is None else pr.moved(confidence=score),
                confidence=score,
            )
        return LocatedObject(det, centre, g), ""


__all__ = ["PerceptionPipeline", "PipelineConfig", "PipelineOutput", "LocatedObject", "tracker_config_for_field"]
