"""The ideal sensor: field of view agrees with the camera model, range, occlusion, noise model."""

from __future__ import annotations

import math
from dataclasses import replace

import numpy as np
import pytest

from perception.camera import DEFAULT_CAMERA, CameraModel, CameraMount
from ssl_blackout_env.sensor import DETECTION_RANGE, FieldOfView, IdealSensor, NoiseModel, NormalStream

GOAL = ((4.5, 0.0), (4.5, 0.5), (4.5, -0.5))


def stream(seed=0):
    return NormalStream(np.random.default_rng(seed))


@pytest.mark.parametrize(
    "camera",
    [
        DEFAULT_CAMERA,
        DEFAULT_CAMERA.scaled(320, 240),
        DEFAULT_CAMERA.with_mount(CameraMount(offset_x=0.05, offset_y=0.02, height=0.3, pitch=math.radians(30),
                                              roll=math.radians(3), yaw=math.radians(-8))),
    ],
    ids=["default", "scaled", "tilted"],
)
@pytest.mark.parametrize("z", [0.0, 0.0215, 0.075])
def test_fov_agrees_with_camera_in_view(camera, z):
    fov = FieldOfView(camera)
    rng = np.random.default_rng(1)
    pts = np.column_stack([rng.uniform(-1, 5, 4000), rng.uniform(-3, 3, 4000), np.full(4000, z)])
    expected = camera.in_view(pts)
    got = np.array([fov.in_image(float(x), float(y), z) for x, y, _ in pts])
    # Points exactly on an image edge may round either way.
    mismatch = np.flatnonzero(expected != got)
    if mismatch.size:
        uv = camera.project(pts[mismatch])
        edge = np.minimum.reduce([np.abs(uv[:, 0]), np.abs(uv[:, 0] - (camera.width - 1)),
                                  np.abs(uv[:, 1]), np.abs(uv[:, 1] - (camera.height - 1))])
        assert np.all(edge < 1e-6)
    assert expected.sum() > 100  # the test covers the view


def test_fov_matches_the_expected_horizontal_angle():
    fov = FieldOfView(DEFAULT_CAMERA)
    # Far points on the floor in the middle of the image: the visible bearings span about the camera's hfov.
    bearings = np.radians(np.linspace(-40, 40, 801))
    visible = [b for b in bearings if fov.in_image(3.0 * math.cos(b), 3.0 * math.sin(b), 0.0)]
    span = max(visible) - min(visible)
    assert math.degrees(span) == pytest.approx(math.degrees(DEFAULT_CAMERA.hfov), abs=3.0)
    assert 50 < math.degrees(DEFAULT_CAMERA.hfov) < 56


def test_range_limit():
    fov = FieldOfView(DEFAULT_CAMERA)
    assert fov.in_fov(3.4, 0.0, 0.0)
    assert not fov.in_fov(3.6, 0.0, 0.0)
    assert not fov.in_fov(-1.0, 0.0, 0.0)  # behind
    assert not fov.in_fov(0.05, 0.0, 0.0)  # below the image
    with pytest.raises(ValueError):
        FieldOfView(DEFAULT_CAMERA, max_range=0.0)


def test_visibility_and_exact_measurement_without_noise():
    s = IdealSensor(DEFAULT_CAMERA, NoiseModel.zero())
    out = s.measure((3.0, 0.0, 0.0), (4.0, 0.3), GOAL, (), stream())
    assert set(out) == {"ball", "goal_centre", "goal_post_left", "goal_post_right"}
    x, y, cxx, cxy, cyy, sigma = out["ball"]
    assert (x, y) == pytest.approx((1.0, 0.3)) and sigma == 0.0 and cxx == cyy == cxy == 0.0
    assert out["goal_post_left"][:2] == pytest.approx((1.5, 0.5))
    # Facing away: nothing visible.
    assert s.measure((3.0, 0.0, math.pi), (4.0, 0.3), GOAL, (), stream()) == {}
    # Too far: the goal is out of range, the ball in view.
    out = s.measure((0.0, 0.0, 0.0), (1.0, 0.0), GOAL, (), stream())
    assert set(out) == {"ball"}
    p = s.percepts()["ball"]
    assert p.visible and p.x == pytest.approx(1.0) and p.sigma == 0.0


def test_occlusion_by_robots():
    s = IdealSensor(DEFAULT_CAMERA, NoiseModel.zero())
    defender = (3.9, 0.0, math.pi)
    out = s.measure((2.0, 0.0, 0.0), (3.0, 1.0), GOAL, (defender,), stream())
    assert "goal_centre" not in out  # behind the defender
    assert {"goal_post_left", "goal_post_right", "robot"} <= set(out)
    assert out["robot"][:2] == pytest.approx((1.9, 0.0))
    # The defender moves aside: the goal centre shows.
    out = s.measure((2.0, 0.0, 0.0), (3.0, 1.0), GOAL, ((3.9, 0.4, math.pi),), stream())
    assert "goal_centre" in out
    # A ball right behind a robot is hidden; beside it, seen.
    out = s.measure((0.0, 0.0, 0.0), (2.0, 0.0), GOAL, ((1.5, 0.0, 0.0),), stream())
    assert "ball" not in out and "robot" in out
    out = s.measure((0.0, 0.0, 0.0), (2.0, 0.5), GOAL, ((1.5, 0.0, 0.0),), stream())
    assert "ball" in out
    # The camera (0.171 m high) looks over a 0.15 m robot just in front to a ball 3 m away (the line of
    # sight leaves the robot's cylinder at 0.156 m), but not over one 1 m away.
    out = s.measure((0.0, 0.0, 0.0), (3.0, 0.0), GOAL, ((0.3, 0.0, 0.0),), stream())
    assert "ball" in out
    out = s.measure((0.0, 0.0, 0.0), (3.0, 0.0), GOAL, ((1.0, 0.0, 0.0),), stream())
    assert "ball" not in out


def test_noise_grows_with_distance_and_matches_its_covariance():
    noise = NoiseModel.unfitted()  # perfect detection: every draw is a measurement
    s = IdealSensor(DEFAULT_CAMERA, noise)
    rng_stream = stream(3)
    for dist in (1.0, 3.0):
        samples = []
        for _ in range(3000):
            out = s.measure((0.0, 0.0, 0.0), (dist, 0.0), GOAL, (), rng_stream)
            samples.append(out["ball"][:2])
        samples = np.array(samples)
        sr, sl = noise.sigmas(dist)
        assert samples[:, 0].std() == pytest.approx(sr, rel=0.1)  # radial = x here
        assert samples[:, 1].std() == pytest.approx(sl, rel=0.1)
        assert samples.mean(axis=0) == pytest.approx((dist, 0.0), abs=4 * sr / math.sqrt(3000) + 1e-3)
        assert out["ball"][5] == pytest.approx(max(sr, sl))
        assert out["ball"][2] == pytest.approx(sr**2) and out["ball"][4] == pytest.approx(sl**2)
    assert noise.sigmas(3.0)[0] > noise.sigmas(1.0)[0] > noise.sigmas(0.0)[0]
    assert NoiseModel.zero().sigmas(3.0) == (0.0, 0.0)


def test_noise_covariance_is_rotated_with_the_bearing():
    noise = replace(NoiseModel.unfitted(), radial_base=0.1, radial_per_m=0.0, radial_per_m2=0.0, lateral_base=0.01,
                    lateral_per_m=0.0)
    s = IdealSensor(DEFAULT_CAMERA, noise)
    out = s.measure((0.0, 0.0, 0.0), (2.0, 0.8), GOAL, (), stream())
    _, _, cxx, cxy, cyy, _ = out["ball"]
    cov = np.array([[cxx, cxy], [cxy, cyy]])
    u = np.array([2.0, 0.8]) / np.linalg.norm([2.0, 0.8])
    assert u @ cov @ u == pytest.approx(0.01)
    assert np.array([-u[1], u[0]]) @ cov @ np.array([-u[1], u[0]]) == pytest.approx(1e-4)


@pytest.mark.parametrize("kwargs", [{"radial_base": -0.1}, {"lateral_per_m": float("nan")}, {"enabled": 1}])
def test_noise_model_validation(kwargs):
    with pytest.raises(ValueError):
        NoiseModel(**kwargs)


def test_normal_stream_is_reproducible():
    a, b = stream(5), stream(5)
    assert [a.next() for _ in range(5000)] == [b.next() for _ in range(5000)]


def test_sensor_with_distortion_falls_back_on_the_camera_model():
    cam = CameraModel(dist=np.array([-0.2, 0.05, 0.0, 0.0, 0.0]))
    fov = FieldOfView(cam)
    assert not fov.exact
    pts = np.array([[1.0, 0.1, 0.0], [1.0, 0.9, 0.0], [2.5, -1.0, 0.0]])
    assert [fov.in_image(*p) for p in pts] == list(cam.in_view(pts))
    assert DETECTION_RANGE == 3.5
