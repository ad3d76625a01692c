"""Ground localisation: exact inputs, the analytic 1-pixel sensitivity, covariance, methods, refusals."""

from __future__ import annotations

import math

import numpy as np
import pytest

from perception.camera import DEFAULT_CAMERA, CameraModel, CameraMount
from perception.detection import Detection
from perception.field import BALL, ROBOT
from perception.ground_regression import ClassFit, GroundRegression
from perception.localization import (
    GroundLocalizer,
    PixelNoise,
    cylinder_box,
    floor_sensitivity,
    sphere_box,
)
from perception.percept import ObjectClass, Percept

DISTORTED = CameraModel(dist=np.array([-0.2, 0.1, 0.001, -0.0005, 0.0]))
BALL_POINTS = [(0.5, 0.0), (0.84, 0.25), (1.1, -0.5), (1.75, 0.5), (2.41, 1.0), (3.2, -0.8)]


@pytest.mark.parametrize("camera", [DEFAULT_CAMERA, DISTORTED], ids=["pinhole", "distorted"])
def test_exact_ball_boxes_give_sub_millimetre_error(camera):
    loc = GroundLocalizer(camera, method="geometric")
    for x, y in BALL_POINTS:
        box = sphere_box(camera, np.array([x, y, BALL.radius]), BALL.radius)
        p = loc.locate(Detection(ObjectClass.BALL, 0.9, box))
        assert isinstance(p, Percept) and p.visible and p.confidence == 0.9
        assert math.hypot(p.x - x, p.y - y) < 1e-3, (x, y, p.x, p.y)
        assert p.distance == pytest.approx(math.hypot(x, y), abs=1e-3)
        assert p.bearing == pytest.approx(math.atan2(y, x), abs=1e-3)


def test_exact_robot_boxes_give_sub_millimetre_error():
    loc = GroundLocalizer(DEFAULT_CAMERA, method="geometric")
    for x, y in [(0.6, 0.0), (0.9, 0.3), (1.5, -0.6), (2.5, 0.4)]:
        box = cylinder_box(DEFAULT_CAMERA, np.array([x, y]), ROBOT.radius, ROBOT.height)
        p = loc.locate(Detection(ObjectClass.ROBOT, 1.0, box))
        assert math.hypot(p.x - x, p.y - y) < 1e-3


def test_exact_regression_gives_sub_millimetre_error():
    """A regression that maps the box to its bottom-centre, fed boxes whose bottom-centre is the exact
    contact pixel, must land on the true floor point."""
    w = np.array([[0.5, 0.0], [0.0, 0.0], [0.5, 0.0], [0.0, 1.0], [0.0, 0.0]])
    reg = GroundRegression({ObjectClass.BALL: ClassFit(w, 10, 0.0)}, 640, 480)
    loc = GroundLocalizer(DISTORTED, reg, method="regression")
    for x, y in BALL_POINTS:
        u, v = DISTORTED.project(np.array([x, y, 0.0]))
        p = loc.locate(Detection(ObjectClass.BALL, 1.0, (u - 6, v - 12, u + 6, v)))
        assert math.hypot(p.x - x, p.y - y) < 1e-3


def _level_camera() -> CameraModel:
    return CameraModel(mount=CameraMount(offset_x=0.09, offset_y=0.0, height=0.1714, pitch=math.radians(16.94), roll=0.0, yaw=0.0))


def test_one_pixel_shift_matches_analytic_sensitivity():
    """At the principal point a 1-px vertical shift moves the floor point by (d^2 + h^2) / (f h)."""
    cam = _level_camera()
    h = cam.mount.height
    d = h / math.tan(cam.mount.pitch)  # the floor point seen at the principal point
    loc = GroundLocalizer(cam, method="geometric")
    cx, cy = cam.K[0, 2], cam.K[1, 2]

    def goal_at(v):
        return loc.locate(Detection(ObjectClass.GOAL, 1.0, (cx - 20, v - 30, cx + 20, v)))

    p0, p1 = goal_at(cy), goal_at(cy + 1.0)
    assert p0.x - cam.mount.offset_x == pytest.approx(d, abs=1e-9)
    shift = p0.x - p1.x
    expected = floor_sensitivity(cam, d)
    assert shift == pytest.approx(expected, rel=0.01)
    assert abs(p1.y - p0.y) < 1e-9


def test_covariance_matches_sensitivity_and_monte_carlo():
    cam = _level_camera()
    d = cam.mount.height / math.tan(cam.mount.pitch)
    loc = GroundLocalizer(cam, method="geometric", noise=PixelNoise(box_sigma_px=1.0, box_sigma_frac=0.0))
    cx, cy = cam.K[0, 2], cam.K[1, 2]
    p = loc.locate(Detection(ObjectClass.GOAL, 1.0, (cx - 20, cy - 30, cx + 20, cy)))
    # the goal's bottom edge ymax carries the whole 1-px noise in v
    assert math.sqrt(p.cov[0, 0]) == pytest.approx(floor_sensitivity(cam, d), rel=1e-3)

    # ball: empirical covariance of estimates from noisy boxes vs the propagated one
    rng = np.random.default_rng(11)
    true = np.array([1.5, 0.3, BALL.radius])
    box = np.array(sphere_box(cam, true, BALL.radius))
    ref = loc.locate(Detection(ObjectClass.BALL, 1.0, tuple(box)))
    est = np.array([
        loc.locate(Detection(ObjectClass.BALL, 1.0, tuple(box + rng.normal(0, 1.0, 4)))).xy for _ in range(400)
    ])
    emp = np.cov(est.T)
    assert emp[0, 0] == pytest.approx(ref.cov[0, 0], rel=0.2)
    assert emp[1, 1] == pytest.approx(ref.cov[1, 1], rel=0.2)
    assert ref.sigma > 0


def test_regression_covariance_includes_residual():
    w = np.array([[0.5, 0.0], [0.0, 0.0], [0.5, 0.0], [0.0, 1.0], [0.0, 0.0]])
    reg0 = GroundRegression({ObjectClass.BALL: ClassFit(w, 10, 0.0)}, 640, 480)
    reg1 = GroundRegression({ObjectClass.BALL: ClassFit(w, 10, 2.0, np.diag([4.0, 4.0]))}, 640, 480)
    det = Detection(ObjectClass.BALL, 1.0, (300, 300, 312, 312))
    c0 = GroundLocalizer(DEFAULT_CAMERA, reg0, "regression").locate(det).cov
    c1 = GroundLocalizer(DEFAULT_CAMERA, reg1, "regression").locate(det).cov
    assert np.all(np.diag(c1) > np.diag(c0))


def test_auto_picks_the_method_with_smaller_held_out_residual():
    w = np.zeros((5, 2))
    better_geo = GroundRegression({ObjectClass.BALL: ClassFit(w, 30, cv_rmse_px=2.0, geometric_rmse_px=1.0)}, 640, 480)
    better_reg = GroundRegression({ObjectClass.BALL: ClassFit(w, 30, cv_rmse_px=0.5, geometric_rmse_px=1.0)}, 640, 480)
    unknown_geo = GroundRegression({ObjectClass.BALL: ClassFit(w, 30, cv_rmse_px=0.5)}, 640, 480)
    assert GroundLocalizer(DEFAULT_CAMERA, better_geo).method_for(ObjectClass.BALL) == "geometric"
    assert GroundLocalizer(DEFAULT_CAMERA, better_reg).method_for(ObjectClass.BALL) == "regression"
    assert GroundLocalizer(DEFAULT_CAMERA, unknown_geo).method_for(ObjectClass.BALL) == "regression"
    assert GroundLocalizer(DEFAULT_CAMERA, better_reg).method_for(ObjectClass.ROBOT) == "geometric"
    assert GroundLocalizer(DEFAULT_CAMERA).method_for(ObjectClass.BALL) == "geometric"


def test_above_horizon_is_none_and_dropped():
    loc = GroundLocalizer(DEFAULT_CAMERA)
    v_h = DEFAULT_CAMERA.horizon_row()
    sky = Detection(ObjectClass.GOAL, 1.0, (300, v_h - 40, 340, v_h - 5))
    ball = Detection(ObjectClass.BALL, 1.0, sphere_box(DEFAULT_CAMERA, np.array([1.0, 0.0, BALL.radius]), BALL.radius))
    assert loc.locate(sky) is None
    out = loc.locate_many([sky, ball])
    assert len(out) == 1 and out[0].x == pytest.approx(1.0, abs=1e-3)


def test_refused_configurations():
    with pytest.raises(ValueError, match="method must be one of"):
        GroundLocalizer(DEFAULT_CAMERA, method="magic")
    with pytest.raises(ValueError, match="needs a ground regression"):
        GroundLocalizer(DEFAULT_CAMERA, method="regression")
    reg = GroundRegression({ObjectClass.BALL: ClassFit(np.zeros((5, 2)), 10)}, 320, 240)
    with pytest.raises(ValueError, match="320x240"):
        GroundLocalizer(DEFAULT_CAMERA, reg)
    reg = GroundRegression({ObjectClass.BALL: ClassFit(np.zeros((5, 2)), 10)}, 640, 480)
    with pytest.raises(ValueError, match="no fit for 'robot'"):
        GroundLocalizer(DEFAULT_CAMERA, reg, "regression").locate(Detection(ObjectClass.ROBOT, 1.0, (1, 300, 50, 400)))
    with pytest.raises(ValueError, match="box_sigma_px"):
        PixelNoise(box_sigma_px=-1.0)
