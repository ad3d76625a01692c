"""Perception pipeline: filters of impossible detections, goal posts, tracking through process_detections,
and (when the renderer and the shipped detector exist) a rendered frame end to end."""

from __future__ import annotations

import math
from pathlib import Path

import numpy as np
import pytest

from perception.camera import CameraModel, field_to_robot
from perception.detection import Detection
from perception.field import BALL, DIVISION_B, ROBOT
from perception.localization import GroundLocalizer
from perception.memory import OdometryDelta
from perception.percept import ObjectClass
from perception.pipeline import PerceptionPipeline, PipelineConfig

CAM = CameraModel()
DT = 1 / 30
MODEL = Path(__file__).resolve().parents[1] / "models" / "detector.onnx"


def box_of(points_robot: np.ndarray, cam: CameraModel = CAM) -> tuple[float, float, float, float]:
    uv = cam.project(points_robot)
    uv = uv[np.all(np.isfinite(uv), axis=1)]
    u = np.clip(uv[:, 0], 0, cam.width - 1)
    v = np.clip(uv[:, 1], 0, cam.height - 1)
    return float(u.min()), float(v.min()), float(u.max()), float(v.max())


def sphere(xy, r=BALL.radius, n=40) -> np.ndarray:
    a, b = np.meshgrid(np.linspace(0, np.pi, n), np.linspace(0, 2 * np.pi, n))
    pts = np.stack([np.sin(a) * np.cos(b), np.sin(a) * np.sin(b), np.cos(a)], axis=-1).reshape(-1, 3) * r
    return pts + np.array([xy[0], xy[1], r])


def cylinder(xy, r=ROBOT.radius, h=ROBOT.height, n=48) -> np.ndarray:
    t = np.linspace(0, 2 * np.pi, n)
    ring = np.stack([r * np.cos(t) + xy[0], r * np.sin(t) + xy[1]], axis=1)
    return np.vstack([np.column_stack([ring, np.zeros(n)]), np.column_stack([ring, np.full(n, h)])])


def goal_points_robot(pose, side=1, field=DIVISION_B) -> np.ndarray:
    pts = []
    for a, b in field.goal_walls(side):
        for s in np.linspace(0, 1, 20):
            p = a + (b - a) * s
            pts += [[p[0], p[1], 0.0], [p[0], p[1], field.wall_height]]
    return field_to_robot(np.array(pts), pose)


def det(cls, box, score=0.9) -> Detection:
    return Detection(cls, score, box)


@pytest.fixture(scope="module")
def pipeline() -> PerceptionPipeline:
    return PerceptionPipeline(CAM, None, GroundLocalizer(CAM), config=PipelineConfig(field=DIVISION_B))


def test_ball_box_localised_within_tolerance(pipeline):
    for xy in ([0.6, 0.05], [1.5, -0.3], [2.5, 0.4]):
        located, rejected = pipeline.measure([det(ObjectClass.BALL, box_of(sphere(xy)))])
        assert not rejected, rejected
        err = np.hypot(*(located[0].percept.xy - xy))
        assert err < 0.01 * np.hypot(*xy), (xy, located[0].percept.xy)


def test_robot_box_localised(pipeline):
    xy = np.array([2.0, 0.3])
    located, rejected = pipeline.measure([det(ObjectClass.ROBOT, box_of(cylinder(xy)))])
    assert not rejected
    assert np.hypot(*(located[0].percept.xy - xy)) < 0.06


def test_goal_posts_from_box_bottom_corners(pipeline):
    pose = np.array([2.5, 0.0, 0.0])  # 2 m in front of the positive goal, facing it
    located, rejected = pipeline.measure([det(ObjectClass.GOAL, box_of(goal_points_robot(pose)))])
    assert not rejected, rejected
    g = located[0].goal
    truth = field_to_robot(DIVISION_B.goal_posts(1), pose)
    assert g.post_left.y > 0 > g.post_right.y  # left post as seen facing the goal has +y
    assert np.allclose(g.post_left.xy, truth[0], atol=0.08)
    assert np.allclose(g.post_right.xy, truth[1], atol=0.08)
    assert np.allclose(located[0].percept.xy, truth.mean(axis=0), atol=0.08)


def test_goal_cut_off_by_border_measures_one_post(pipeline):
    pose = np.array([3.3, 0.0, -0.5])  # close and turned right: the goal runs off the left image border
    box = box_of(goal_points_robot(pose))
    assert box[0] <= 0.0
    located, rejected = pipeline.measure([det(ObjectClass.GOAL, box)])
    assert not rejected, rejected
    g = located[0].goal
    assert g.post_left is None and g.post_right is not None


def test_filters_reject_impossible_detections():
    cfg = PipelineConfig(field=DIVISION_B, max_range=4.0)
    p = PerceptionPipeline(CAM, None, GroundLocalizer(CAM), config=cfg)
    horizon = p.horizon_at(320)
    far_ball = box_of(sphere([4.5, 0.0]))
    ball = box_of(sphere([1.0, 0.0]))
    cases = {
        "above the horizon": det(ObjectClass.BALL, (300, horizon - 20, 310, horizon - 10)),
        "max range": det(ObjectClass.BALL, far_ball),
        "too large": det(ObjectClass.BALL, (ball[0] - 40, ball[3] - 90, ball[2] + 40, ball[3])),
        "too small": det(ObjectClass.ROBOT, (300, 300, 302, 302)),
        "score": det(ObjectClass.BALL, ball, score=0.1),
    }
    located, rejected = p.measure(list(cases.values()))
    assert not located
    reasons = [r for _, r in rejected]
    assert "horizon" in reasons[0]
    assert "max range" in reasons[1]
    assert "too large" in reasons[2]
    assert "too small" in reasons[3]
    assert "score" in reasons[4]
    # The genuine ball passes the same filters.
    assert p.measure([det(ObjectClass.BALL, ball)])[0]


def test_field_boundary_range_rejects_beyond_field():
    cfg = PipelineConfig(field=DIVISION_B.with_values(length=2.0, width=1.5, goal_width=0.5, defense_width=1.0,
                                                       defense_depth=0.4), max_range=10.0)
    p = PerceptionPipeline(CAM, None, GroundLocalizer(CAM), config=cfg)
    assert cfg.field_range == pytest.approx(math.hypot(2.6, 2.1))
    located, rejected = p.measure([det(ObjectClass.BALL, box_of(sphere([3.4, 0.0])))])
    assert not located and "field boundary" in rejected[0][1]


def test_process_detections_tracks_ball_with_odometry():
    p = PerceptionPipeline(CAM, None, GroundLocalizer(CAM), config=PipelineConfig(field=DIVISION_B))
    pose = np.array([0.0, 0.0, 0.0])
    ball_f = np.array([1.5, 0.2])
    out = p.process_detections([det(ObjectClass.BALL, box_of(sphere(field_to_robot(ball_f, pose))))], OdometryDelta(), DT)
    assert out.percepts_by_slot["ball"].visible
    assert set(out.timings) == {"detect", "localize", "track", "lines", "total"}
    # Turn away (ball leaves the view); the tracker keeps it where odometry says.
    for _ in range(20):
        new = pose + np.array([0.0, 0.0, 0.1])
        out = p.process_detections([], OdometryDelta.between(pose, new), DT)
        pose = new
    b = out.percepts_by_slot["ball"]
    assert not b.visible
    assert np.hypot(*(b.xy - field_to_robot(ball_f, pose))) < 0.05


def test_bad_input_raises():
    p = PerceptionPipeline(CAM, None, GroundLocalizer(CAM), config=PipelineConfig(field=DIVISION_B))
    with pytest.raises(ValueError, match="no detector"):
        p.process(np.zeros((480, 640, 3), np.uint8), OdometryDelta(), DT)
    with pytest.raises(ValueError, match="Detection"):
        p.measure([("ball", 0.9, (1, 2, 3, 4))])
    with pytest.raises(ValueError, match="PipelineConfig.max_range"):
        PipelineConfig(field=DIVISION_B, max_range=-1.0)
    with pytest.raises(ValueError, match="size_ratio_min"):
        PipelineConfig(field=DIVISION_B, size_ratio_min=3.0, size_ratio_max=2.0)

    class Fake:
        def detect(self, frame):
            return []

    q = PerceptionPipeline(CAM, Fake(), GroundLocalizer(CAM), config=PipelineConfig(field=DIVISION_B))
    with pytest.raises(ValueError, match="calibrated for 640x480"):
        q.process(np.zeros((240, 320, 3), np.uint8), OdometryDelta(), DT)
    with pytest.raises(ValueError, match="BGR"):
        q.process(np.zeros((480, 640), np.uint8), OdometryDelta(), DT)


def test_oblique_goal_width_constraint_and_tracker_choice():
    """Seen from the side, the box's bottom corners both sit on the near post's row; one of the two
    width-constrained readings recovers the posts, and the tracker picks it given a rough hint."""
    pose = np.array([3.5, -1.5, 0.9])
    truth = field_to_robot(DIVISION_B.goal_posts(1), pose)
    p = PerceptionPipeline(CAM, None, GroundLocalizer(CAM), config=PipelineConfig(field=DIVISION_B))
    located, rejected = p.measure([det(ObjectClass.GOAL, box_of(goal_points_robot(pose)))])
    assert not rejected
    g = located[0].goal
    readings = [g, g.alternative]
    errors = [max(np.hypot(*(r.post_left.xy - truth[0])), np.hypot(*(r.post_right.xy - truth[1]))) for r in readings]
    assert min(errors) < 0.15 and max(errors) > 0.5
    naive_left = CAM.pixel_to_floor(np.array(located[0].detection.box)[[0, 3]])
    assert np.hypot(*(naive_left - truth[0])) > 0.5  # the plain corner would be badly off
    # No estimate and no hint: ambiguous, so the goal track does not start yet.
    out = p.process_detections([located[0].detection], OdometryDelta(), DT)
    assert "goal_centre" not in out.percepts_by_slot
    # A hint 0.7 m off still picks the right reading.
    p.reset(goal_hint=truth.mean(axis=0) + np.array([0.5, 0.5]))
    out = p.process_detections([located[0].detection], OdometryDelta(), DT)
    best = readings[int(np.argmin(errors))]
    assert np.allclose(out.percepts_by_slot["goal_post_left"].xy, best.post_left.xy)


def test_truncated_ball_box_completed():
    p = PerceptionPipeline(CAM, None, GroundLocalizer(CAM), config=PipelineConfig(field=DIVISION_B))
    # A ball half out of the image on the right: the clipped box's centre would be ~half a diameter inside.
    for xy in ([1.0, -0.458], [1.2, 0.56]):
        full = box_of(sphere(xy))
        assert (full[0] <= 0 < full[2]) or (full[0] < CAM.width - 1 <= full[2])
        located, rejected = p.measure([det(ObjectClass.BALL, full)])
        assert not rejected, rejected
        assert np.hypot(*(located[0].percept.xy - xy)) < 0.005
        # The clipped box as it is would be off by more than 1 cm.
        assert np.hypot(*(GroundLocalizer(CAM).locate(det(ObjectClass.BALL, full)).xy - xy)) > 0.01


def _rendered(seed=3):
    from ssl_blackout_env.onboard import OnboardRenderer
    from ssl_blackout_env.scene import Scene

    scene = Scene(ego=np.array([1.0, -0.5, 0.3]), ball=np.array([2.3, 0.1, BALL.radius]),
                  robots=(np.array([3.4, 0.8, 2.0]),))
    frame, boxes = OnboardRenderer(CAM).render(scene)
    return scene, frame, boxes


def test_rendered_frame_ground_truth_boxes_give_the_ball():
    scene, frame, boxes = _rendered()
    truth = field_to_robot(scene.ball[:2], scene.ego)
    p = PerceptionPipeline(CAM, None, GroundLocalizer(CAM), config=PipelineConfig(field=DIVISION_B))
    out = p.process_detections([b.to_detection() for b in boxes], OdometryDelta(), DT)
    ball = out.percepts_by_slot["ball"]
    assert ball.visible and np.hypot(*(ball.xy - truth)) < 0.02
    robot = out.percepts_by_slot["robot"]
    assert np.hypot(*(robot.xy - field_to_robot(scene.robots[0][:2], scene.ego))) < 0.06


@pytest.mark.skipif(not MODEL.is_file(), reason="models/detector.onnx not shipped in this checkout")
def test_rendered_frame_with_shipped_detector_finds_the_ball(tmp_path):
    from perception.camera import save_camera

    scene, frame, _ = _rendered()
    truth = field_to_robot(scene.ball[:2], scene.ego)
    save_camera(CAM, tmp_path / "cam.yaml")
    p = PerceptionPipeline.from_files(tmp_path / "cam.yaml", MODEL, config=PipelineConfig(field=DIVISION_B), threads=1)
    out = p.process(frame, OdometryDelta(), DT)
    ball = out.percepts_by_slot["ball"]
    assert ball.visible
    assert np.hypot(*(ball.xy - truth)) < 0.05 * np.hypot(*truth) + 0.02
    assert out.timings["detect"] > 0 and out.timings["total"] >= out.timings["detect"]


def test_from_files_refuses_bad_inputs(tmp_path):
    from perception.camera import CameraFileError, save_camera

    with pytest.raises(CameraFileError):
        PerceptionPipeline.from_files(tmp_path / "missing.yaml", MODEL, config=PipelineConfig(field=DIVISION_B))
    save_camera(CAM, tmp_path / "nomount.yaml", include_mount=False)
    with pytest.raises(CameraFileError, match="mount"):
        PerceptionPipeline.from_files(tmp_path / "nomount.yaml", MODEL, config=PipelineConfig(field=DIVISION_B))
    save_camera(CAM, tmp_path / "cam.yaml")
    with pytest.raises(FileNotFoundError, match="detector model"):
        PerceptionPipeline.from_files(tmp_path / "cam.yaml", tmp_path / "none.onnx", config=PipelineConfig(field=DIVISION_B))


class _BoxDetector:
    """Stands in for the network: returns the given detections."""

    def __init__(self, detections):
        self.detections = list(detections)

    def detect(self, frame_bgr):
        return list(self.detections)


def test_landmarks_hold_every_goal_measurement_with_its_alternative():
    """The tracker takes only the target goal's reading; the landmarks keep every goal seen, with the
    alternative reading of an oblique one, whether the tracker used it or not."""
    pose = np.array([3.5, -1.5, 0.9])
    p = PerceptionPipeline(CAM, None, GroundLocalizer(CAM), config=PipelineConfig(field=DIVISION_B))
    goal = det(ObjectClass.GOAL, box_of(goal_points_robot(pose)))
    located, _ = p.measure([goal])
    out = p.process_detections([goal], OdometryDelta(), DT)
    assert "goal_centre" not in out.percepts_by_slot  # ambiguous without a hint: the tracker waits
    (g,) = out.landmarks.goals
    assert g.alternative is not None
    assert np.allclose(g.post_left.xy, located[0].goal.post_left.xy)
    assert np.allclose(g.alternative.post_left.xy, located[0].goal.alternative.post_left.xy)
    assert len(out.landmarks.lines) == 0  # no frame, no line points
    # A hint at the other end of the field: the goal seen is not the target, the landmarks still have it.
    p.reset(goal_hint=np.array([-8.0, 0.0]))
    out = p.process_detections([goal], OdometryDelta(), DT)
    assert "goal_centre" not in out.percepts_by_slot and len(out.landmarks.goals) == 1


def test_process_adds_line_points_and_leaves_the_percepts_unchanged():
    scene, frame, boxes = _rendered()
    dets = [b.to_detection() for b in boxes]
    with_lines = PerceptionPipeline(CAM, _BoxDetector(dets), GroundLocalizer(CAM), config=PipelineConfig(field=DIVISION_B))
    without = PerceptionPipeline(CAM, _BoxDetector(dets), GroundLocalizer(CAM), config=PipelineConfig(field=DIVISION_B),
                                 lines=False)
    a = with_lines.process(frame, OdometryDelta(), DT)
    b = without.process(frame, OdometryDelta(), DT)
    assert set(a.percepts_by_slot) == set(b.percepts_by_slot)
    for slot, pa in a.percepts_by_slot.items():
        assert np.array_equal(pa.xy, b.percepts_by_slot[slot].xy) and np.array_equal(pa.cov, b.percepts_by_slot[slot].cov)
    assert len(b.landmarks.lines) == 0 and without.line_detector is None
    lines = a.landmarks.lines
    assert len(lines) >= 10 and a.timings["lines"] > 0
    # the points lie on the field's lines, none inside a detection's box
    from perception.camera import robot_to_field
    from perception.field_lines import nearest_on_lines

    err = nearest_on_lines(DIVISION_B, robot_to_field(lines.xy, scene.ego)[:, :2])[1]
    assert np.all(err <= 3 * lines.sigma + 0.01)
    uv = with_lines.line_detector.last_pixels
    for d in dets:
        x0, y0, x1, y1 = d.box
        assert not np.any((uv[:, 0] >= x0) & (uv[:, 0] <= x1) & (uv[:, 1] >= y0) & (uv[:, 1] <= y1))


def test_lines_option_is_checked():
    with pytest.raises(ValueError, match="lines must be"):
        PerceptionPipeline(CAM, None, GroundLocalizer(CAM), config=PipelineConfig(field=DIVISION_B), lines="yes")
    from perception.field_lines import FieldLineDetector

    small = FieldLineDetector(CAM.scaled(320, 240))
    with pytest.raises(ValueError, match="resolution"):
        PerceptionPipeline(CAM, None, GroundLocalizer(CAM), config=PipelineConfig(field=DIVISION_B), lines=small)
