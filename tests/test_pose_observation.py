"""The pose group of the observation (layout 3) in the simulator: the true attack-frame pose, the "truth"
oracle of the state mode, and the onboard step's localiser hook."""

from __future__ import annotations

import math
from types import SimpleNamespace

import gymnasium as gym
import numpy as np
import pytest

import ssl_blackout_env  # noqa: F401  (registers the ids)
from perception import observation as layout
from perception.memory import OdometryDelta
from perception.observation import Proprioception
from perception.onboard_step import OnboardStep
from perception.percept import Percept
from perception.pose_belief import PoseBelief, PoseHypothesis
from ssl_blackout_env.pose_source import TRUTH_SIGMA
from ssl_blackout_env.tasks import StartState

POSE = slice(layout.index("pose", "x"), layout.OBS_SIZE)


def _reset(env, robot, side, ball=(0.5, 0.5)):
    return env.reset(seed=0, options={"start": StartState(robot=robot, ball=ball, target_side=side)})


def test_true_pose_attack_turns_the_field_for_the_far_goal():
    env = gym.make("SSLBlackout/GrabBall-v0", noise=False)
    _reset(env, (1.0, -2.0, 0.5), side=1)
    assert env.unwrapped.true_pose_attack() == pytest.approx((1.0, -2.0, 0.5))
    _reset(env, (1.0, -2.0, 0.5), side=-1)
    x, y, theta = env.unwrapped.true_pose_attack()
    assert (x, y) == pytest.approx((-1.0, 2.0)) and theta == pytest.approx(0.5 - math.pi)
    # The target goal, seen from the robot, lies where the attack frame puts it: straight ahead at +x.
    _reset(env, (-1.0, 0.0, math.pi), side=-1)
    x, y, theta = env.unwrapped.true_pose_attack()
    assert (x, y, abs(theta)) == pytest.approx((1.0, 0.0, 0.0), abs=1e-12)


@pytest.mark.parametrize("reference", [False, True])
def test_truth_oracle_fills_the_pose_group(reference):
    env = gym.make("SSLBlackout/GrabBall-v0", obs_options={"pose": "truth", "reference": reference})
    obs, _ = _reset(env, (1.0, -2.0, 0.5), side=-1)
    action = np.array([0.4, 0.1, 0.6, -1.0, -1.0], np.float32)
    for _ in range(20):
        x, y, theta = env.unwrapped.true_pose_attack()
        view = layout.decode_pose(obs)
        assert view.known and (view.x, view.y) == pytest.approx((x, y), abs=1e-5)
        assert math.cos(view.theta - theta) == pytest.approx(1.0, abs=1e-9)
        assert view.position_sigma == pytest.approx(TRUTH_SIGMA[0], rel=1e-5)
        assert view.heading_sigma == pytest.approx(TRUTH_SIGMA[1], rel=1e-5)
        obs, *_ = env.step(action)
    assert env.unwrapped.observation_type.belief.known


def test_truth_oracle_changes_only_the_pose_group():
    runs = []
    for pose in ("localiser", "truth"):
        env = gym.make("SSLBlackout/GrabBall-v0", obs_options={"pose": pose})
        obs, _ = env.reset(seed=5)
        seq = [obs]
        for a in np.random.default_rng(1).uniform(-1, 1, (30, 5)).astype(np.float32):
            seq.append(env.step(a)[0])
        runs.append(np.stack(seq))
    np.testing.assert_array_equal(runs[0][:, : POSE.start], runs[1][:, : POSE.start])
    assert np.all(runs[1][:, layout.index("pose", "known")] == 1.0)
    with pytest.raises(ValueError, match="pose must be one of"):
        gym.make("SSLBlackout/GrabBall-v0", obs_options={"pose": "gps"})


class _Pipeline:
    def __init__(self) -> None:
        self.landmarks = object()

    def process(self, frame, odometry, dt):
        return SimpleNamespace(percepts_by_slot={"ball": Percept(0.8, 0.1)}, landmarks=self.landmarks)

    def reset(self, goal_hint=None):
        pass


class _Localiser:
    def __init__(self) -> None:
        self.resets: list = []
        self.steps: list = []

    def reset(self, prior, seed=None):
        self.resets.append((prior, seed))
        return PoseBelief()

    def step(self, landmarks, odometry, dt):
        self.steps.append((landmarks, odometry, dt))
        k = len(self.steps)
        return PoseBelief((PoseHypothesis(0.1 * k, -0.2, 0.3, np.eye(3) * 0.04),), known=k > 1)


def test_onboard_step_runs_the_localiser_and_encodes_its_belief():
    pipe, loc = _Pipeline(), _Localiser()
    step = OnboardStep(pipe, localiser=loc)
    prior = object()
    step.reset(goal_hint=np.array([3.0, 0.0]), prior=prior, seed=7)
    assert loc.resets == [(prior, 7)] and not step.belief.hypotheses and step.landmarks is None
    moved = OdometryDelta(0.1, 0.0, 0.2)
    frame = np.zeros((4, 4, 3), np.uint8)
    first, _ = step.step(frame, moved, 1 / 30, Proprioception())
    second, _ = step.step(frame, moved, 1 / 30, Proprioception())
    assert loc.steps == [(pipe.landmarks, OdometryDelta(), 0.0), (pipe.landmarks, moved, 1 / 30)]
    assert step.landmarks is pipe.landmarks and step.belief.known
    a, b = layout.decode_pose(first), layout.decode_pose(second)
    assert not a.known and a.x == pytest.approx(0.1) and b.known and b.x == pytest.approx(0.2)
    assert b.position_sigma == pytest.approx(math.sqrt(0.08), rel=1e-6) and b.theta == pytest.approx(0.3)
    # Without a localiser the pose group reads unknown.
    plain = OnboardStep(_Pipeline())
    plain.reset()
    obs, _ = plain.step(frame, moved, 1 / 30, Proprioception())
    assert list(obs[POSE]) == pytest.approx(layout.UNKNOWN_POSE_VALUES)
