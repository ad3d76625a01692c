"""Tracker: ball Kalman filter, goal and robot landmarks, odometry compensation, gating, goal assignment."""

from __future__ import annotations

import math

import numpy as np
import pytest

from perception.camera import field_to_robot
from perception.memory import OdometryDelta
from perception.observation import OBS_SIZE, Proprioception, decode, encode
from perception.percept import Percept
from perception.tracker import FrameMeasurements, GoalMeasurement, Tracker, TrackerConfig

DT = 1 / 30


def meas(xy, sigma=0.02) -> Percept:
    return Percept(float(xy[0]), float(xy[1]), cov=np.eye(2) * sigma**2)


def exact_config(**kw) -> TrackerConfig:
    base = dict(odom_drift_per_metre=0.0, odom_drift_per_radian=0.0, odom_rotation_per_metre=0.0)
    base.update(kw)
    return TrackerConfig(**base)


def test_rolling_ball_tracked_and_velocity_estimated():
    rng = np.random.default_rng(0)
    tr = Tracker(exact_config(ball_deceleration=0.0, ball_accel_noise=0.5))
    v = np.array([0.8, -0.4])
    p0 = np.array([1.0, 0.5])
    errors = []
    for k in range(60):
        truth = p0 + v * k * DT
        z = truth + rng.normal(0, 0.01, 2)
        out = tr.step(FrameMeasurements(balls=(meas(z, 0.01),)), OdometryDelta(), DT)
        errors.append(np.hypot(*(out["ball"].xy - truth)))
    assert out["ball"].visible and out["ball"].age == 0.0
    assert np.mean(errors[-20:]) < 0.0105  # raw measurements: 0.01 * sqrt(pi / 2) = 0.0125 m
    v_sigma = np.sqrt(np.diag(tr._ball.P)[2:])
    assert np.all(v_sigma < 0.2) and np.all(np.abs(tr.ball_velocity - v) < 3 * v_sigma)
    # Dropout: the prediction keeps rolling the ball along.
    for _ in range(60, 75):
        out = tr.step(FrameMeasurements(), OdometryDelta(), DT)
    truth = p0 + v * 74 * DT
    assert not out["ball"].visible
    assert out["ball"].age == pytest.approx(15 * DT)
    err = np.hypot(*(out["ball"].xy - truth))
    assert err < 0.15 and err < 3 * out["ball"].sigma


def test_ball_deceleration_stops_prediction():
    tr = Tracker(exact_config(ball_deceleration=0.5))
    tr.step(FrameMeasurements(balls=(meas([1.0, 0.0]),)), OdometryDelta(), DT)
    tr._ball.x[2:] = [1.0, 0.0]  # rolling at 1 m/s
    for _ in range(120):  # 4 s: stops after 2 s, 1 m away (v^2 / 2a)
        out = tr.step(FrameMeasurements(), OdometryDelta(), DT)
    assert out["ball"].x == pytest.approx(2.0, abs=0.02)
    assert np.allclose(tr.ball_velocity, 0.0)


def test_uncertainty_grows_out_of_view_with_odometry():
    tr = Tracker(TrackerConfig())
    first = tr.step(FrameMeasurements(balls=(meas([1.5, 0.3]),), robots=(meas([2.0, -0.5]),)), OdometryDelta(), DT)
    sig_ball, sig_robot = [first["ball"].sigma], [first["robot"].sigma]
    for _ in range(30):
        out = tr.step(FrameMeasurements(), OdometryDelta(0.03, 0.0, 0.05), DT)
        sig_ball.append(out["ball"].sigma)
        sig_robot.append(out["robot"].sigma)
    assert np.all(np.diff(sig_ball) > 0) and np.all(np.diff(sig_robot) > 0)
    assert not out["robot"].visible and out["robot"].age == pytest.approx(30 * DT)
    # Standing still, a static landmark grows only by its random walk; with zero random walk not at all.
    tr2 = Tracker(exact_config(robot_random_walk=0.0))
    a = tr2.step(FrameMeasurements(robots=(meas([2.0, -0.5]),)), OdometryDelta(), DT)["robot"].sigma
    b = tr2.step(FrameMeasurements(), OdometryDelta(), DT)["robot"].sigma
    assert b == pytest.approx(a)


def test_odometry_compensation_exact_for_known_motion():
    """Static objects seen once, then the robot drives a known path: their predicted robot-frame positions
    equal the true ones (computed from field-frame poses) to numerical precision."""
    ball_f = np.array([1.2, 0.7])
    robot_f = np.array([3.0, -1.0])
    posts_f = np.array([[4.5, 0.5], [4.5, -0.5]])
    pose = np.array([0.0, 0.0, 0.3])
    tr = Tracker(exact_config())
    m = FrameMeasurements(
        balls=(meas(field_to_robot(ball_f, pose)),),
        robots=(meas(field_to_robot(robot_f, pose)),),
        goals=(GoalMeasurement(meas(field_to_robot(posts_f[0], pose)), meas(field_to_robot(posts_f[1], pose))),),
    )
    tr.step(m, OdometryDelta(), DT)
    rng = np.random.default_rng(1)
    for _ in range(50):
        new_pose = pose + np.array([*rng.uniform(-0.05, 0.05, 2), rng.uniform(-0.2, 0.2)])
        out = tr.step(FrameMeasurements(), OdometryDelta.between(pose, new_pose), DT)
        pose = new_pose
    assert np.allclose(out["ball"].xy, field_to_robot(ball_f, pose), atol=1e-9)
    assert np.allclose(out["robot"].xy, field_to_robot(robot_f, pose), atol=1e-9)
    assert np.allclose(out["goal_post_left"].xy, field_to_robot(posts_f[0], pose), atol=1e-9)
    assert np.allclose(out["goal_post_right"].xy, field_to_robot(posts_f[1], pose), atol=1e-9)
    assert np.allclose(out["goal_centre"].xy, field_to_robot(posts_f.mean(axis=0), pose), atol=1e-9)


def test_rotation_drift_grows_sigma_with_distance():
    tr = Tracker(TrackerConfig(robot_random_walk=0.0))
    tr.step(FrameMeasurements(robots=(meas([0.5, 0.0], 0.01), meas([3.0, 0.0], 0.01))), OdometryDelta(), DT)
    tr.predict(OdometryDelta(0.0, 0.0, 1.0), DT)
    near, far = sorted(tr.robot_tracks, key=lambda p: p.distance)
    assert far.sigma > near.sigma * 3


def test_outlier_rejected_then_reacquired():
    tr = Tracker(exact_config(ball_reacquire_frames=3))
    for _ in range(10):
        tr.step(FrameMeasurements(balls=(meas([1.0, 0.0]),)), OdometryDelta(), DT)
    out = tr.step(FrameMeasurements(balls=(meas([2.5, 1.0]),)), OdometryDelta(), DT)  # one false positive
    assert out["ball"].x == pytest.approx(1.0, abs=1e-3) and not out["ball"].visible
    # With the true ball and a false positive in one frame, the true one is used.
    out = tr.step(FrameMeasurements(balls=(meas([2.5, 1.0]), meas([1.005, 0.0]))), OdometryDelta(), DT)
    assert out["ball"].visible and out["ball"].x == pytest.approx(1.0, abs=0.01)
    # The ball really moved (kicked): after 3 rejected frames the track restarts there.
    for _ in range(3):
        out = tr.step(FrameMeasurements(balls=(meas([2.5, 1.0]),)), OdometryDelta(), DT)
    assert out["ball"].visible and np.allclose(out["ball"].xy, [2.5, 1.0])


def test_goal_assignment_first_seen_then_nearest_and_hint():
    posts = [meas([3.0, 0.5]), meas([3.0, -0.5])]
    other = [meas([-6.0, 0.5]), meas([-6.0, -0.5])]
    tr = Tracker(exact_config())
    tr.step(FrameMeasurements(goals=(GoalMeasurement(*posts),)), OdometryDelta(), DT)
    out = tr.step(FrameMeasurements(goals=(GoalMeasurement(*other),)), OdometryDelta(), DT)
    assert out["goal_centre"].x == pytest.approx(3.0) and not out["goal_centre"].visible
    # With a hint pointing behind the robot, the goal ahead is ignored and the one behind accepted.
    tr.reset(goal_hint=np.array([-5.0, 0.0]))
    out = tr.step(FrameMeasurements(goals=(GoalMeasurement(*posts),)), OdometryDelta(), DT)
    assert "goal_centre" not in out
    out = tr.step(FrameMeasurements(goals=(GoalMeasurement(*other),)), OdometryDelta(), DT)
    assert out["goal_centre"].x == pytest.approx(-6.0) and out["goal_centre"].visible


def test_goal_single_post_update_keeps_geometry():
    tr = Tracker(exact_config())
    tr.step(FrameMeasurements(goals=(GoalMeasurement(meas([3.0, 0.5]), meas([3.0, -0.5])),)), OdometryDelta(), DT)
    # Later only the left post is in view, measured 5 cm further.
    # Without odometry drift the posts are uncorrelated, so only the left post moves.
    out = tr.step(FrameMeasurements(goals=(GoalMeasurement(post_left=meas([3.05, 0.5])),)), OdometryDelta(), DT)
    assert out["goal_post_left"].x == pytest.approx(3.025, abs=1e-6)
    assert out["goal_post_right"].x == pytest.approx(3.0, abs=1e-9)
    # After a drive with odometry drift the posts are correlated: measuring one moves both.
    tr2 = Tracker(TrackerConfig())
    tr2.step(FrameMeasurements(goals=(GoalMeasurement(meas([3.0, 0.5], 0.01), meas([3.0, -0.5], 0.01)),)),
             OdometryDelta(), DT)
    for _ in range(30):
        tr2.predict(OdometryDelta(0.05, 0.0, 0.0), DT)
    before = tr2.percepts()["goal_post_right"].x
    out = tr2.step(FrameMeasurements(goals=(GoalMeasurement(post_left=meas([1.6, 0.5], 0.01)),)), OdometryDelta(), DT)
    moved_left, moved_right = out["goal_post_left"].x - 1.5, out["goal_post_right"].x - before
    assert moved_left > 0.05 and 0.3 * moved_left < moved_right < moved_left


def test_robot_tracks_nearest_slot_and_association():
    tr = Tracker(exact_config())
    tr.step(FrameMeasurements(robots=(meas([2.0, 0.0]), meas([1.0, 1.0]))), OdometryDelta(), DT)
    out = tr.percepts()
    assert np.allclose(out["robot"].xy, [1.0, 1.0])
    assert len(tr.robot_tracks) == 2
    # Repeated measurements of the same robots fuse instead of creating tracks.
    for _ in range(5):
        tr.step(FrameMeasurements(robots=(meas([2.01, 0.0]), meas([1.0, 1.01]))), OdometryDelta(), DT)
    assert len(tr.robot_tracks) == 2
    many = tuple(meas([1.0 + i, -2.0]) for i in range(6))
    tr.step(FrameMeasurements(robots=many), OdometryDelta(), DT)
    assert len(tr.robot_tracks) == tr.config.max_robot_tracks


def test_output_encodes_into_observation_layout():
    tr = Tracker()
    out = tr.step(FrameMeasurements(balls=(meas([1.0, 0.2]),)), OdometryDelta(), DT)
    obs = encode(out, Proprioception(time_left=10.0))
    assert obs.shape == (OBS_SIZE,)
    slots = decode(obs)[0]
    assert slots["ball"].known and slots["ball"].visible and slots["ball"].x == pytest.approx(1.0)
    assert not slots["goal_centre"].known and not slots["robot"].known


@pytest.mark.parametrize(
    "kwargs",
    [dict(ball_accel_noise=-1.0), dict(gate_chi2=0.0), dict(max_robot_tracks=0), dict(odom_drift_per_metre=math.nan)],
)
def test_config_rejects_bad_values(kwargs):
    with pytest.raises(ValueError, match="TrackerConfig"):
        TrackerConfig(**kwargs)


def test_bad_inputs_raise():
    tr = Tracker()
    with pytest.raises(ValueError, match="dt"):
        tr.step(FrameMeasurements(), OdometryDelta(), -1.0)
    with pytest.raises(ValueError, match="odometry"):
        tr.step(FrameMeasurements(), OdometryDelta(math.nan, 0, 0), DT)
    with pytest.raises(ValueError, match="goal_hint"):
        tr.reset(goal_hint=np.array([1.0, np.inf]))
    with pytest.raises(ValueError, match="at least one post"):
        GoalMeasurement()


def _oblique_readings(pose):
    """The true and the mirrored reading (near/far posts swapped in range, bearings kept) of a goal with
    posts at field (4, 0.5) and (4, -0.5), seen from robot ``pose`` (x, y, theta)."""
    true = [field_to_robot(np.array([4.0, 0.5, 0.0]), pose)[:2], field_to_robot(np.array([4.0, -0.5, 0.0]), pose)[:2]]
    ranges = [float(np.hypot(*p)) for p in true]
    mirrored = [p / r * r_other for p, r, r_other in zip(true, ranges, ranges[::-1])]
    return true, mirrored


def test_mirrored_first_reading_is_corrected_by_motion():
    """An oblique first view whose wrong reading starts the track (the hint favoured it): as the robot drives
    sideways the mirrored reading's posts move with the viewpoint, the true ones do not, and the track
    switches to the true geometry."""
    tr = Tracker(exact_config())
    pose = np.array([1.0, 1.6, 0.0])
    true, mirrored = _oblique_readings(pose)
    wrong_centre = (mirrored[0] + mirrored[1]) / 2
    tr.reset(goal_hint=wrong_centre)
    g = GoalMeasurement(meas(mirrored[0], 0.05), meas(mirrored[1], 0.05),
                        alternative=GoalMeasurement(meas(true[0], 0.05), meas(true[1], 0.05)))
    out = tr.step(FrameMeasurements(goals=(g,)), OdometryDelta(), DT)
    assert out["goal_post_left"].x == pytest.approx(mirrored[0][0])
    step = np.array([0.0, -0.04, 0.0])  # 4 cm to the right per frame
    for _ in range(40):
        new_pose = pose + step
        odom = OdometryDelta.between(pose, new_pose)
        pose = new_pose
        true, mirrored = _oblique_readings(pose)
        g = GoalMeasurement(meas(true[0], 0.05), meas(true[1], 0.05),
                            alternative=GoalMeasurement(meas(mirrored[0], 0.05), meas(mirrored[1], 0.05)))
        out = tr.step(FrameMeasurements(goals=(g,)), odom, DT)
    est = np.array([[out["goal_post_left"].x, out["goal_post_left"].y], [out["goal_post_right"].x, out["goal_post_right"].y]])
    assert np.abs(est - np.array(true)).max() < 0.05
