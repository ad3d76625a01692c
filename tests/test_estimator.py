"""The scripted policy's estimator, driven directly: clock, dead reckoning, ball memory, the pose from the
observation's belief."""

from __future__ import annotations

import math

import numpy as np
import pytest

from perception.field import CHALLENGE_2021, ROBOT
from perception.observation import PoseView, Proprioception, decode, encode
from perception.percept import Percept
from policies.scripted.estimator import NO_BALL, Estimator
from policies.scripted.geometry import Pose2D
from policies.scripted.params import EstimatorParams

F = CHALLENGE_2021
DT = 1 / 30


def _estimator(**params) -> Estimator:
    return Estimator(EstimatorParams(**params), F, ROBOT)


def _slots(time_left: float, vx: float = 0.0, vy: float = 0.0, omega: float = 0.0, **seen):
    """Decoded slots and proprioception; ``seen``: name=(x, y) visible now, or (x, y, visible, age)."""
    percepts = {}
    for name, v in seen.items():
        percepts[name] = Percept(v[0], v[1], cov=np.eye(2) * 1e-4, visible=v[2] if len(v) > 2 else True,
                                 age=v[3] if len(v) > 3 else 0.0)
    return decode(encode(percepts, Proprioception(vx=vx, vy=vy, omega=omega, time_left=time_left)))[:2]


def _feed(est: Estimator, steps: int, t0: float = 60.0, take_remembered_ball: bool = False, **kw):
    """``steps`` updates with the same readings; returns the last slots and the next time_left."""
    slots = None
    for i in range(steps):
        slots, proprio = _slots(t0 - i * DT, **kw)
        est.update(slots, proprio, None, take_remembered_ball)
    return slots, t0 - steps * DT


def test_the_clock_follows_time_left_and_ignores_jumps():
    est = _estimator()
    _feed(est, 31)
    assert est.time == pytest.approx(1.0, abs=1e-4) and est.dt == pytest.approx(DT, abs=1e-5)  # float32 clock
    slots, proprio = _slots(80.0)  # a new trial without reset
    est.update(slots, proprio, None, False)
    assert est.dt == 0.0 and est.time == pytest.approx(1.0, abs=1e-4)


def test_dead_reckoning_follows_an_arc_with_the_trapezoid_mean_of_the_readings():
    est = _estimator()
    v, w = 1.0, 1.0
    _feed(est, 1, vx=v, omega=w)  # the first reading: no motion yet (dt = 0)
    assert est.odom == Pose2D(0.0, 0.0, 0.0)
    _feed(est, 30, t0=60.0 - DT, vx=v, omega=w)  # 30 steps of 1/30 s: 1 s on a circle of radius 1 m
    o = est.odom
    assert o.theta == pytest.approx(1.0, abs=1e-4)
    assert (o.x, o.y) == pytest.approx((math.sin(1.0), 1.0 - math.cos(1.0)), abs=1e-4)
    est.reset()
    _feed(est, 1)
    slots, proprio = _slots(60.0 - DT, vx=2.0)  # from standing to 2 m/s in one step: 1 m/s on average
    est.update(slots, proprio, None, False)
    assert est.motion.vx == pytest.approx(1.0) and est.odom.x == pytest.approx(DT, abs=1e-6)


def test_a_new_ball_counts_after_two_agreeing_detections():
    est = _estimator()
    slots, t = _feed(est, 1, ball=(1.5, 0.3))
    assert slots["ball"] == NO_BALL  # one frame: maybe a false positive
    slots, _ = _feed(est, 1, t0=t, ball=(1.52, 0.3))
    assert slots["ball"].visible and slots["ball"].known and slots["ball"].x == pytest.approx(1.52, abs=1e-5)


def test_the_ball_is_carried_by_odometry_while_unseen():
    est = _estimator()
    _, t = _feed(est, 2, ball=(-1.0, 0.5))  # behind the robot, then out of sight
    slots, _ = _feed(est, 30, t0=t, vx=0.5)  # 30 steps at 0.5 m/s, the first from standing (0.25 m/s)
    b = slots["ball"]
    assert b.known and not b.visible
    assert (b.x, b.y) == pytest.approx((-1.0 - 0.5 * 29.5 * DT, 0.5), abs=1e-4)
    assert b.age == pytest.approx(30 * DT, abs=1e-4)


def test_a_ball_that_should_be_in_view_but_is_not_seen_is_forgotten():
    p = EstimatorParams()
    est = _estimator()
    _, t = _feed(est, 2, ball=(1.5, 0.0))  # straight ahead, well inside the field of view
    slots, t = _feed(est, int(p.stale_time / DT) - 1, t0=t)
    assert slots["ball"].known
    slots, _ = _feed(est, 3, t0=t)
    assert slots["ball"] == NO_BALL


def test_a_remembered_ball_of_the_observation_is_taken_only_when_asked():
    est = _estimator()
    slots, _ = _feed(est, 1, ball=(-2.0, 1.0, False, 0.2))
    assert slots["ball"] == NO_BALL
    est.reset()
    slots, _ = _feed(est, 1, take_remembered_ball=True, ball=(-2.0, 1.0, False, 0.2))
    assert slots["ball"].known and slots["ball"].age == pytest.approx(0.2)
    est.reset()
    slots, _ = _feed(est, 1, take_remembered_ball=True, ball=(-2.0, 1.0, False, 0.9))  # too old
    assert slots["ball"] == NO_BALL


def test_the_seen_goal_without_a_pose_is_the_mean_of_the_known_posts_until_it_is_too_old():
    est = _estimator()
    slots, _ = _slots(60.0, goal_post_left=(2.0, 1.0, False, 1.0), goal_post_right=(2.0, -0.5, False, 1.0))
    np.testing.assert_allclose(est.raw_goal(slots), (2.0, 0.25), atol=1e-6)
    slots, _ = _slots(60.0, goal_post_left=(2.0, 1.0, False, 20.0), goal_post_right=(2.0, -0.5, False, 20.0))
    assert est.raw_goal(slots) is None


def test_the_goal_by_the_pose_estimate_comes_before_the_goal_slots():
    est = _estimator()
    slots, proprio = _slots(60.0, goal_centre=(2.0, 1.0))
    est.update(slots, proprio, PoseView(1.0, 0.0, math.pi / 2, 0.8, 0.3, False), False)
    assert est.pose is None and est.pose_estimate == Pose2D(1.0, 0.0, math.pi / 2)
    np.testing.assert_allclose(est.raw_goal(slots), (0.0, -(F.half_length - 1.0)), atol=1e-9)


def test_a_ball_outside_the_walls_by_the_pose_is_rejected():
    est = _estimator()
    pose = PoseView(F.half_length - 0.5, 0.0, 0.0, 0.05, 0.01, True)  # 0.5 m before the goal line, facing it
    for i in range(3):
        slots, proprio = _slots(60.0 - i * DT, ball=(1.2, 0.0))  # beyond the wall behind the goal
        est.update(slots, proprio, pose, False)
    assert slots["ball"] == NO_BALL
    slots, proprio = _slots(60.0 - 3 * DT, ball=(0.4, 0.0))
    est.update(slots, proprio, pose, False)
    slots, proprio = _slots(60.0 - 4 * DT, ball=(0.4, 0.0))
    est.update(slots, proprio, pose, False)
    assert slots["ball"].visible
