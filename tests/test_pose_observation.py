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


def _drive_and_check_the_belief(env) -> None:
    """A slow forward turn for 1.5 s: the belief in the observation is known and near the true pose."""
    action = np.array([0.2, 0.0, 0.15, -1.0, -1.0], np.float32)
    for _ in range(45):
        obs, *_ = env.step(action)
    view, (x, y, theta) = layout.decode_pose(obs), env.unwrapped.true_pose_attack()
    assert view.known and math.hypot(view.x - x, view.y - y) < 0.15
    assert math.cos(view.theta - theta) > math.cos(math.radians(5))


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


def test_state_mode_localises_from_the_ideal_sensor_and_odometry():
    """The half field, facing the goal from 1.5 m: the localiser gets the sensor's landmarks (lines and the
    goal) and the odometry each step and ends up known near the true pose while the robot turns and drives."""
    env = gym.make("SSLBlackout/GrabBall-v0", field="challenge_2021")
    obs, _ = _reset(env, (1.5, 0.3, 0.1), side=1, ball=(-2.0, 1.5))
    mode = env.unwrapped.observation_type
    assert mode.localiser is not None and mode.landmarks is not None and len(mode.landmarks.lines) > 0
    _drive_and_check_the_belief(env)
    assert mode.belief is mode.pose.belief and mode.belief.known


def test_the_localiser_seed_and_prior_come_from_the_env_seed():
    def run(seed):
        env = gym.make("SSLBlackout/GrabBall-v0")
        obs, _ = env.reset(seed=seed)
        seq = [obs]
        for a in np.random.default_rng(1).uniform(-1, 1, (10, 5)).astype(np.float32):
            seq.append(env.step(a)[0])
        return np.stack(seq)

    a, b, c = run(4), run(4), run(5)
    np.testing.assert_array_equal(a, b)
    assert not np.array_equal(a[:, POSE], c[:, POSE])


@pytest.mark.parametrize("rules", ["2020", "2022"])
def test_start_prior_by_the_rules(rules):
    from ssl_blackout_env.pose_source import HINT_SIGMA, start_prior

    env = gym.make("SSLBlackout/MoveToPoint-v0", rules=rules)
    env.reset(seed=3)
    u = env.unwrapped
    x, y, _ = u.true_pose_attack()
    priors = [start_prior(u, np.random.default_rng(k)) for k in range(200)]
    if rules == "2022":  # uniform within 0.5 m of a start seed within 0.5 m of the robot, any heading
        assert all(p.kind == "within" and p.theta is None and p.sigma_xy == 0.5 for p in priors)
        d = np.array([math.hypot(p.x - x, p.y - y) for p in priors])
        assert d.max() <= 0.5 and d.mean() > 0.25
    else:  # the goal hint: the target goal's centre in the robot frame, +- HINT_SIGMA per axis
        scene = u.scene()
        from perception.camera import field_to_robot

        true = field_to_robot(scene.field.goal_centre(scene.target_side), scene.ego)[:2]
        hints = np.array([(p.x, p.y) for p in priors])
        assert all(p.kind == "goal_hint" and p.sigma_xy == HINT_SIGMA for p in priors)
        np.testing.assert_allclose(hints.mean(axis=0), true, atol=0.15)
        np.testing.assert_allclose(hints.std(axis=0), HINT_SIGMA, rtol=0.2)
        assert start_prior(u, np.random.default_rng(0), draw_hint=False).kind == "unknown"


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


def test_perception_mode_localises_from_the_frames():
    """The perception mode's OnboardStep runs the localiser on the pipeline's landmarks (field-line points of
    the rendered frame, the goals), from the tracker's goal hint as its prior."""
    pytest.importorskip("onnxruntime")
    env = gym.make("SSLBlackout/GrabBall-v0", field="challenge_2021", obs_mode="perception",
                   obs_options={"model": "ground_truth"})
    mode = env.unwrapped.observation_type
    priors = []
    reset = mode.onboard.localiser.reset
    mode.onboard.localiser.reset = lambda prior, seed=None: (priors.append((prior, seed)), reset(prior, seed))[1]
    obs, _ = _reset(env, (1.5, 0.3, 0.1), side=1, ball=(-2.0, 1.5))
    assert priors[-1][0].kind == "goal_hint" and isinstance(priors[-1][1], int)
    _drive_and_check_the_belief(env)
    assert mode.belief is mode.onboard.belief and len(mode.landmarks.lines) > 0
