import math

import numpy as np
import pytest

from perception import observation as ob
from perception.memory import MemoryConfig, OdometryDelta, OdometryMemory
from perception.percept import Percept
from perception.pose_belief import UNKNOWN_POSE, PoseBelief, PoseHypothesis


def test_layout_indices_are_unique_and_complete():
    rows = ob.describe()
    assert [r[0] for r in rows] == list(range(ob.OBS_SIZE))
    assert len({r[1] for r in rows}) == ob.OBS_SIZE
    low, high = ob.bounds()
    assert low.shape == high.shape == (ob.OBS_SIZE,) and np.all(low < high)
    assert ob.index("ball", "visible") == 0
    assert ob.index("proprio", "time_left") == ob.LAYOUT_SIZES[1] - 1
    assert ob.index("task", "target_y") == ob.LAYOUT_SIZES[2] - 1
    assert ob.index("pose", "x") == ob.LAYOUT_SIZES[2] and ob.index("pose", "known") == ob.OBS_SIZE - 1
    with pytest.raises(KeyError, match="pose field"):
        ob.index("pose", "z")
    with pytest.raises(KeyError):
        ob.index("ball", "colour")
    with pytest.raises(KeyError):
        ob.index("referee", "x")


def test_encode_decode_round_trip_and_bounds():
    percepts = {
        "ball": Percept(1.2, -0.3, np.eye(2) * 0.01),
        "goal_centre": Percept(3.0, 0.5, np.eye(2) * 0.04, visible=False, age=2.5),
    }
    proprio = ob.Proprioception(0.5, -0.1, 1.0, True, 42.0)
    obs = ob.encode(percepts, proprio)
    assert obs.dtype == np.float32 and obs.shape == (ob.OBS_SIZE,)
    slots, p, _ = ob.decode(obs)
    assert slots["ball"].visible and slots["ball"].known
    assert math.isclose(slots["ball"].x, 1.2, rel_tol=1e-6) and math.isclose(slots["ball"].sigma, 0.1, rel_tol=1e-5)
    assert not slots["goal_centre"].visible and slots["goal_centre"].known and slots["goal_centre"].age == 2.5
    assert not slots["robot"].known and slots["robot"].age == ob.MAX_AGE
    assert p.ball_sensor and math.isclose(p.time_left, 42.0)
    low, high = ob.bounds()
    far = ob.encode({"ball": Percept(100.0, -100.0)}, ob.Proprioception(time_left=1e9))
    assert np.all(far >= low) and np.all(far <= high)


def test_layout_versions_are_prefixes_and_the_target_round_trips():
    # Version 1 (35 floats, what the shipped learned policies know) is the start of version 2, and 2 of 3.
    assert ob.LAYOUT_SIZES == {1: 35, 2: 38, 3: 45} and ob.LAYOUT_VERSION == 3 and ob.OBS_SIZE == 45
    percepts = {"ball": Percept(1.2, -0.3, np.eye(2) * 0.01)}
    plain = ob.encode(percepts, ob.Proprioception(0.5, -0.1, 1.0, True, 42.0))
    told = ob.encode(percepts, ob.Proprioception(0.5, -0.1, 1.0, True, 42.0, target=(2.0, -1.25)))
    assert np.array_equal(plain[:35], told[:35])
    assert list(plain[35:38]) == [0.0, 0.0, 0.0] and list(told[35:38]) == [1.0, 2.0, -1.25]
    assert np.array_equal(plain[38:], told[38:])
    assert ob.decode(plain)[1].target is None and ob.decode(told)[1].target == (2.0, -1.25)
    assert np.array_equal(ob.layout_prefix(told, 1), told[:35]) and ob.layout_prefix(told, 2) is not None
    assert ob.layout_prefix(np.stack([told, plain]), 1).shape == (2, 35)
    assert np.array_equal(ob.layout_prefix(told, 2), told[:38]) and ob.layout_prefix(told, 3).shape == (45,)
    assert ob.layout_version_of(35) == 1 and ob.layout_version_of(38) == 2 and ob.layout_version_of(45) == 3
    assert ob.layout_version_of(36) is None
    with pytest.raises(ValueError, match="finite"):
        ob.encode({}, ob.Proprioception(target=(float("nan"), 0.0)))


def test_check_layout_names_both_layouts():
    assert ob.check_layout(1, 35) == 1 and ob.check_layout(2, 38) == 2 and ob.check_layout(3) == 3
    with pytest.raises(ob.LayoutError, match=r"layout 4.*this version's layout is 3 \(45 floats\)"):
        ob.check_layout(4)
    with pytest.raises(ob.LayoutError, match=r"layout 2 \(38 floats\) but takes 45 floats.*layout is 3"):
        ob.check_layout(2, 45)
    with pytest.raises(ValueError, match="45 elements"):
        ob.layout_prefix(np.zeros(38), 1)


def _belief(x, y, theta, sx=0.1, sy=0.2, sth=0.05, known=True, second=None):
    hyps = [PoseHypothesis(x, y, theta, np.diag([sx * sx, sy * sy, sth * sth]), 1.0 if second is None else 0.7)]
    if second is not None:
        hyps.append(PoseHypothesis(*second, np.eye(3) * 0.01, 0.3))
    return PoseBelief(tuple(hyps), known=known)


def test_layout_3_pose_round_trip():
    proprio = ob.Proprioception(0.5, -0.1, 1.0, True, 42.0, target=(2.0, -1.25))
    percepts = {"ball": Percept(1.2, -0.3, np.eye(2) * 0.01)}
    without = ob.encode(percepts, proprio)
    obs = ob.encode(percepts, proprio, _belief(-2.5, 1.5, 2.0, second=(2.5, -1.5, 2.0 - math.pi)))
    # The pose group changes nothing before it, and the best hypothesis is what it carries.
    assert np.array_equal(obs[:38], without[:38])
    assert ob.decode(obs)[1] == ob.decode(without)[1]
    view = ob.decode_pose(obs)
    assert view.known and math.isclose(view.x, -2.5, rel_tol=1e-6) and math.isclose(view.y, 1.5, rel_tol=1e-6)
    assert math.isclose(view.theta, 2.0, abs_tol=1e-6)
    assert math.isclose(view.position_sigma, math.sqrt(0.01 + 0.04), rel_tol=1e-6)
    assert math.isclose(view.heading_sigma, 0.05, rel_tol=1e-5)
    assert obs[ob.index("pose", "cos_heading")] == pytest.approx(math.cos(2.0))
    assert obs[ob.index("pose", "sin_heading")] == pytest.approx(math.sin(2.0))
    # Hypotheses but not known: the values, known 0.
    unsure = ob.decode_pose(ob.encode({}, proprio, _belief(1.0, 0.5, -3.0, known=False)))
    assert not unsure.known and math.isclose(unsure.x, 1.0) and math.isclose(unsure.theta, -3.0, abs_tol=1e-6)


def test_layout_3_unknown_and_clipped_pose():
    expected = [0.0, 0.0, 1.0, 0.0, ob.MAX_SIGMA, np.float32(math.pi), 0.0]
    for belief in (None, UNKNOWN_POSE):
        assert list(ob.encode({}, ob.Proprioception(), belief)[38:]) == expected
    view = ob.decode_pose(ob.encode({}, ob.Proprioception()))
    assert not view.known and view.position_sigma == ob.MAX_SIGMA and view.theta == 0.0
    far = ob.encode({}, ob.Proprioception(), _belief(40.0, -40.0, 0.3, sx=30.0, sy=30.0, sth=10.0))
    low, high = ob.bounds()
    assert np.all(far >= low) and np.all(far <= high)
    v = ob.decode_pose(far)
    assert (v.x, v.y, v.position_sigma) == (ob.MAX_RANGE, -ob.MAX_RANGE, ob.MAX_SIGMA)
    assert v.heading_sigma == pytest.approx(math.pi)
    with pytest.raises(ValueError, match="PoseBelief"):
        ob.encode({}, ob.Proprioception(), (1.0, 2.0, 0.0))
    with pytest.raises(ValueError, match="shape"):
        ob.decode_pose(np.zeros(38))


def test_encode_and_decode_refuse_bad_input():
    with pytest.raises(KeyError, match="slot"):
        ob.encode({"referee": Percept(0, 0)}, ob.Proprioception())
    with pytest.raises(ValueError, match="shape"):
        ob.decode(np.zeros(3))
    bad = np.zeros(ob.OBS_SIZE)
    bad[2] = np.nan
    with pytest.raises(ValueError, match="non-finite"):
        ob.decode(bad)
    with pytest.raises(ValueError, match="finite"):
        Percept(float("nan"), 0.0)


def test_odometry_delta_matches_poses():
    d = OdometryDelta.between((1.0, 2.0, math.pi / 2), (1.0, 3.0, math.pi))
    assert math.isclose(d.dx, 1.0, abs_tol=1e-12) and math.isclose(d.dy, 0.0, abs_tol=1e-12)
    assert math.isclose(d.dtheta, math.pi / 2)
    # A fixed field point seen from both poses transforms consistently.
    field_pt = np.array([3.0, 3.0])
    def rel(pose):
        c, s = math.cos(pose[2]), math.sin(pose[2])
        dx, dy = field_pt - pose[:2]
        return np.array([c * dx + s * dy, -s * dx + c * dy])
    p0, p1 = np.array([1.0, 2.0, math.pi / 2]), np.array([1.5, 2.4, 2.0])
    assert np.allclose(OdometryDelta.between(p0, p1).transform(rel(p0)), rel(p1))


def test_memory_carries_unseen_objects_and_grows_uncertainty():
    mem = OdometryMemory(MemoryConfig(drift_per_metre=0.1))
    out = mem.update({"ball": Percept(2.0, 0.0, np.eye(2) * 1e-4)}, OdometryDelta(), 1 / 30)
    assert out["ball"].visible and out["ball"].age == 0.0
    out = mem.update({}, OdometryDelta(dx=0.5), 0.5)
    assert not out["ball"].visible and math.isclose(out["ball"].x, 1.5) and out["ball"].age == 0.5
    assert out["ball"].sigma > 0.01
    assert "goal_centre" not in out
    mem.reset()
    assert mem.update({}, OdometryDelta(), 0.1) == {}


def test_decode_gives_the_elements_as_plain_python_values():
    """``decode`` reads every element exactly (the float32 value as a Python float, flags as bools), from an
    array or a list, and the pose group's heading from cos/sin."""
    rng = np.random.default_rng(3)
    percepts = {name: Percept(float(rng.uniform(-5, 5)), float(rng.uniform(-5, 5)), cov=np.eye(2) * 0.01,
                              visible=bool(k % 2), age=float(k)) for k, name in enumerate(("ball", "goal_centre", "robot"))}
    for target, belief in (((1.0, -2.0), _belief(1.5, -0.5, 2.0)), (None, None)):
        obs = ob.encode(percepts, ob.Proprioception(0.3, -0.2, 1.1, True, 42.0, target), belief)
        slots, proprio, pose = ob.decode(obs)
        assert ob.decode(obs.tolist()) == ob.decode(obs.astype(np.float64)) == (slots, proprio, pose)
        assert ob.decode_pose(obs) == pose
        for slot, view in slots.items():
            i = ob.index(slot, "visible")
            assert tuple(view) == (bool(obs[i] > 0.5), bool(obs[i + 1] > 0.5), *(float(obs[i + k]) for k in range(2, 6)))
            assert all(type(f) is bool for f in view[:2]) and all(type(f) is float for f in view[2:])
            assert view.distance == math.hypot(view.x, view.y) and view.bearing == math.atan2(view.y, view.x)
        p = ob.index("proprio", "odom_vx")
        assert proprio == ob.Proprioception(*(float(obs[p + k]) for k in range(3)), True, 42.0,
                                            None if target is None else (1.0, -2.0))
        q = ob.index("pose", "x")
        assert pose == (float(obs[q]), float(obs[q + 1]), math.atan2(float(obs[q + 3]), float(obs[q + 2])),
                        float(obs[q + 4]), float(obs[q + 5]), belief is not None)
        assert type(pose.known) is bool
    for k in (3, ob.OBS_SIZE - 1):
        for value in (np.nan, np.inf):
            bad = obs.copy()
            bad[k] = value
            with pytest.raises(ValueError, match="non-finite"):
                ob.decode(bad)
    with pytest.raises(ValueError, match="shape"):
        ob.decode(obs[:-1])
