"""The scripted policies' goal map: exact fits, calibrated and unbiased under the fitted sensor noise, gating."""

import math

import numpy as np
import pytest

from perception.camera import DEFAULT_CAMERA
from perception.field import CHALLENGE_2021
from policies.scripted.goal_map import GoalMap, fit_pose
from ssl_blackout_env.sensor import DetectionModel, IdealSensor, NoiseModel, NormalStream

F = CHALLENGE_2021
G = F.goal_width / 2
REFS = {"goal_centre": (F.half_length, 0.0), "goal_post_left": (F.half_length, G), "goal_post_right": (F.half_length, -G)}
GOAL = (REFS["goal_centre"], REFS["goal_post_left"], REFS["goal_post_right"])


def robot_frame(pose, point):
    x, y, th = pose
    c, s = math.cos(th), math.sin(th)
    dx, dy = point[0] - x, point[1] - y
    return c * dx + s * dy, -s * dx + c * dy


def test_fit_pose_recovers_an_exact_pose():
    pose = (0.3, -0.7, 0.4)
    pts = [(np.array(robot_frame(pose, q)), np.eye(2) * 100.0, q) for q in GOAL]
    fit = fit_pose(pts)
    assert fit is not None
    assert (fit.x, fit.y, fit.theta) == pytest.approx(pose, abs=1e-6)
    assert fit.cov.shape == (3, 3) and np.all(np.linalg.eigvalsh(fit.cov) > 0)


def test_fit_pose_needs_two_distinct_points():
    q = GOAL[0]
    assert fit_pose([(np.array([1.0, 0.0]), np.eye(2), q)]) is None
    assert fit_pose([(np.array([1.0, 0.0]), np.eye(2), q), (np.array([1.0, 0.0]), np.eye(2), q)]) is None


def test_map_in_a_moving_odometry_frame():
    """Measurements taken from two odometry poses map to the same points; the fit gives the true pose."""
    start = (-0.5, 0.4, 0.2)  # the odometry frame's origin in the attack frame
    gm = GoalMap()
    c, s = math.cos(start[2]), math.sin(start[2])
    for odom in ((0.0, 0.0, 0.0), (0.5, -0.2, -0.3)):
        true = (start[0] + c * odom[0] - s * odom[1], start[1] + s * odom[0] + c * odom[1], start[2] + odom[2])
        for name, q in REFS.items():
            x, y = robot_frame(true, q)
            gm.add(name, odom, x, y, 0.05)
    fit = gm.fit((0.5, -0.2, -0.3), REFS)
    expect = (start[0] + c * 0.5 + s * 0.2, start[1] + s * 0.5 - c * 0.2, start[2] - 0.3)
    assert (fit.x, fit.y, fit.theta) == pytest.approx(expect, abs=1e-6)


# The goal noise of a fit to the pipeline (noise_model.json of commit 2765876), pinned here so that a refit
# does not move the test: range std >= 0.35 m growing with d^2, bearing std 0.137 m; perfect detection.
FITTED_LIKE = NoiseModel(radial_base=0.0, radial_per_m=0.0, radial_per_m2=0.0189, lateral_base=0.0, lateral_per_m=0.00227,
                         goal=DetectionModel(radial_scale=2.07, lateral_scale=0.0, radial_floor=0.352, lateral_floor=0.137),
                         ball=DetectionModel(), robot=DetectionModel())


@pytest.mark.parametrize("pose", [(0.78, -1.28, 0.8), (0.4, 1.0, -0.3), (0.0, 0.0, 0.0)])
def test_unbiased_and_calibrated_under_the_fitted_noise(pose):
    """With a fitted goal noise (range std >= 0.35 m), 60 looks from one spot, 200 trials: mean error under
    5 cm (a frame-by-frame fit is biased by 10-40 cm towards the goal, weights turning with each measurement
    by 6-10 cm) and the claimed std within 30 % of the actual error."""
    sensor = IdealSensor(DEFAULT_CAMERA, FITTED_LIKE)
    normals = NormalStream(np.random.default_rng(1))
    errors, sigmas = [], []
    for _ in range(200):
        gm = GoalMap()
        for _ in range(60):
            out = sensor.measure(pose, (9.0, 9.0), GOAL, (), normals)
            for name in REFS:
                if name in out:
                    v = out[name]
                    gm.add(name, (0.0, 0.0, 0.0), v[0], v[1], v[5])
        fit = gm.fit((0.0, 0.0, 0.0), REFS)
        if fit is not None:
            errors.append((fit.x - pose[0], fit.y - pose[1]))
            sigmas.append(fit.position_sigma)
    e = np.array(errors)
    assert len(e) > 190
    assert np.hypot(*e.mean(axis=0)) < 0.05
    rms = math.sqrt(float((e**2).sum(axis=1).mean()))
    assert 0.7 < float(np.mean(sigmas)) / rms < 1.3


def test_false_detections_are_gated_and_a_wrong_map_is_cleared():
    gm = GoalMap(reset_after=3)
    for _ in range(10):
        gm.add("goal_centre", (0.0, 0.0, 0.0), 2.0, 0.0, 0.1)
    assert not gm.add("goal_centre", (0.0, 0.0, 0.0), 1.0, 1.5, 0.1)  # 2 m off: a false detection
    mean, _ = gm.estimate("goal_centre")
    assert mean == pytest.approx([2.0, 0.0])
    gm.add("goal_centre", (0.0, 0.0, 0.0), 1.0, 1.5, 0.1)
    gm.add("goal_centre", (0.0, 0.0, 0.0), 1.0, 1.5, 0.1)  # three in a row: the map was wrong
    assert gm.estimate("goal_centre") is None


def test_forgetting_keeps_the_mean_and_grows_the_covariance():
    gm = GoalMap()
    gm.add("goal_centre", (0.0, 0.0, 0.0), 2.0, 0.5, 0.1)
    m0, i0 = gm.estimate("goal_centre")
    gm.forget(3.0, 0.0)
    m1, i1 = gm.estimate("goal_centre")
    assert m1 == pytest.approx(m0)
    assert np.trace(i1) == pytest.approx(np.trace(i0) * math.exp(-3.0 / gm.forget_distance))


def test_bad_parameters_are_refused():
    with pytest.raises(ValueError, match="lateral_ratio"):
        GoalMap(lateral_ratio=0.0)
    with pytest.raises(ValueError, match="forget_distance"):
        GoalMap(forget_distance=float("nan"))
