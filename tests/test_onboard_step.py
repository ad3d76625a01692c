"""The one onboard step (perception.onboard_step.OnboardStep): its first-frame rule, and the simulator's
perception mode and the robot program's loop, each with its self-localiser, giving bit-identical observations
(pose group included) and beliefs on the same frames."""

from __future__ import annotations

from pathlib import Path

import gymnasium as gym
import numpy as np
import pytest
import ssl_blackout_env  # noqa: F401  (registers the ids)
from hardware.camera_source import EndOfStream, Frame, FrameSource
from hardware.links import DryRunLink, RobotState
from hardware.runner import QueueSignal, Runner, belief_record
from hardware.watchdog import Watchdog
from perception.action import CommandLimits
from perception.field import get_field
from perception.field_lines import FieldLineDetector
from perception.localization import GroundLocalizer
from perception.memory import OdometryDelta
from perception.observation import (
    OBS_SIZE,
    POSE_FIELDS,
    UNKNOWN_POSE_VALUES,
    Proprioception,
    index,
)
from perception.onboard_step import OnboardStep
from perception.percept import Percept
from perception.pipeline import PerceptionPipeline, PipelineOutput
from perception.self_localiser import PosePrior, SelfLocaliser
from perception.tracker import Tracker
from ssl_blackout_env.perception_obs import shared_detector

MODEL = Path(__file__).resolve().parents[1] / "models" / "detector.onnx"


class SpyPipeline:
    def __init__(self) -> None:
        self.calls: list[tuple[OdometryDelta, float]] = []
        self.hints: list = []

    def process(self, frame, odometry, dt):
        self.calls.append((odometry, dt))
        return PipelineOutput({"ball": Percept(0.8, 0.1)}, (), (), (), {})

    def reset(self, goal_hint=None):
        self.hints.append(goal_hint)


def test_first_frame_after_reset_has_no_odometry_and_zero_dt():
    pipe = SpyPipeline()
    step = OnboardStep(pipe)
    frame = np.zeros((4, 4, 3), np.uint8)
    moved = OdometryDelta(0.1, -0.02, 0.3)
    proprio = Proprioception(0.5, 0.0, 0.1, False, 42.0)
    obs, out = step.step(frame, moved, 1 / 30, proprio)  # the first frame after construction
    step.step(frame, moved, 1 / 30, proprio)
    step.reset(goal_hint=np.array([2.0, 0.5]))
    step.step(frame, moved, 0.05, proprio)
    step.step(frame, moved, 0.05, proprio)
    assert pipe.calls == [(OdometryDelta(), 0.0), (moved, 1 / 30), (OdometryDelta(), 0.0), (moved, 0.05)]
    assert (step.odometry, step.dt) == (moved, 0.05)
    assert np.allclose(pipe.hints[-1], [2.0, 0.5])
    assert obs.dtype == np.float32 and obs.shape == (OBS_SIZE,) \
        and obs[index("proprio", "time_left")] == pytest.approx(42.0)
    assert out.percepts_by_slot["ball"].x == 0.8


class RecordedFrames(FrameSource):
    def __init__(self, frames: list[Frame]) -> None:
        self.frames, self.i = frames, 0

    def read(self, timeout):
        if self.i >= len(self.frames):
            raise EndOfStream()
        self.i += 1
        return self.frames[self.i - 1]


class ReplayedDetector:
    """The detector's outputs of a first pass over the frames, given again in the same order (so that a
    second pass of the robot loop costs no network)."""

    def __init__(self, detector) -> None:
        self.detector, self.outputs, self.k = detector, [], None

    def detect(self, frame_bgr):
        if self.k is None:
            self.outputs.append(self.detector.detect(frame_bgr))
            return self.outputs[-1]
        self.k += 1
        return self.outputs[self.k - 1]

    def rewind(self) -> None:
        self.k = 0


class ZeroOdometryLocaliser:
    """A localiser fed no odometry (the bug the comparison must catch)."""

    def __init__(self, inner: SelfLocaliser) -> None:
        self.inner = inner

    def reset(self, prior, seed=None):
        return self.inner.reset(prior, seed=seed)

    def step(self, landmarks, odometry, dt):
        return self.inner.step(landmarks, OdometryDelta(), dt)


def record_trial(env_id: str, field: str, seed: int, act, max_steps: int, rules: str | None = None) -> dict:
    """One trial of the env's perception mode (shipped detector, its self-localiser, odometry noise off so that
    the robot loop's odometry, differences of the recorded poses, is the env's exactly, 32 Hz so that the
    frame timestamps' differences are exactly the env's dt): its observations, beliefs, frames, robot
    replies, and the tracker hint, localiser prior and seed of its reset. ``act(obs, k)``: the action."""
    env = gym.make(env_id, obs_mode="perception", obs_options={"model": str(MODEL)}, field=field, rules=rules,
                   noise=False, control_hz=32.0)
    u = env.unwrapped
    mode = u.observation_type
    assert mode.onboard.localiser is not None
    resets = []
    reset = mode.onboard.reset
    mode.onboard.reset = lambda goal_hint=None, prior=None, seed=None: (
        resets.append((goal_hint, prior, seed)), reset(goal_hint=goal_hint, prior=prior, seed=seed))[1]

    def robot_reply(k: int) -> RobotState:
        vx, vy, om, ball, _ = u.proprio_floats
        return RobotState(k, (u.world.robot_x, u.world.robot_y, u.world.robot_theta), (vx, vy, om), bool(ball),
                          16.0, True, 0.0)

    rec = {"obs": [], "beliefs": [], "frames": [], "replies": [], "seen": 0, "ended": False}

    def keep(obs, k):
        rec["obs"].append(obs)
        rec["beliefs"].append(belief_record(mode.onboard.belief))
        rec["frames"].append(Frame(mode.last_frame.copy(), u.elapsed, k))
        rec["replies"].append(robot_reply(k))
        rec["seen"] += len(mode.last_output.raw_percepts)

    obs, _ = env.reset(seed=seed)
    keep(obs, 0)
    for k in range(1, max_steps + 1):
        obs, _, terminated, truncated, _ = env.step(act(obs, k))
        keep(obs, k)
        if terminated or truncated:
            rec["ended"] = True
            break
    rec["camera"], rec["pipeline"], rec["trial_time"] = mode.pipeline.camera, mode.pipeline, u.trial_time
    rec["field"] = u.field
    env.close()
    (rec["hint"], rec["prior"], rec["seed"]), = resets
    return rec


def robot_loop(rec: dict, task: str, localiser, detector=None) -> tuple[list[np.ndarray], list, object]:
    """The recorded frames and replies through the robot program's ``Runner`` (immediate START, the trial's goal
    hint, and a prior built as ``hardware.cli.build_localiser`` builds it from that hint): (observations,
    beliefs, result)."""
    src = rec["pipeline"]
    pipeline = PerceptionPipeline(src.camera, detector or shared_detector(MODEL, 1), GroundLocalizer(src.camera),
                                  Tracker(src.tracker.config), config=src.config,
                                  lines=FieldLineDetector(src.camera, src.line_detector.config))
    prior = PosePrior.from_goal_hint(tuple(float(v) for v in rec["hint"]), 0.5)  # [localiser] hint_sigma 0.5
    link = DryRunLink(CommandLimits())
    robot_obs = []

    def policy(o):
        robot_obs.append(o)
        return np.zeros(5)

    wd = Watchdog(link, timeout=5.0, reply_timeout=None)
    runner = Runner(RecordedFrames(rec["frames"]), pipeline, policy, link, wd, QueueSignal("START"), task=task,
                    time_limit=rec["trial_time"], on_frame=lambda f: link.feed_reply(rec["replies"][f.index]),
                    log=lambda m: None, goal_hint=rec["hint"], localiser=localiser, prior=prior,
                    localiser_seed=rec["seed"])
    try:
        result = runner.run()
    finally:
        wd.close()
    return robot_obs, [b for _, b in runner.beliefs], result


def assert_identical(sim_obs: list[np.ndarray], robot_obs: list[np.ndarray]) -> None:
    assert len(robot_obs) == len(sim_obs)
    for k, (a, b) in enumerate(zip(sim_obs, robot_obs)):
        assert a.dtype == b.dtype == np.float32
        assert a.tobytes() == b.tobytes(), f"frame {k}: {np.flatnonzero(a != b)}"


POSE = slice(index("pose", POSE_FIELDS[0]), index("pose", POSE_FIELDS[-1]) + 1)


@pytest.mark.skipif(not MODEL.is_file(), reason="needs the trained detector models/detector.onnx")
def test_simulator_and_robot_loop_agree_on_the_half_field():
    """41 frames of ScoreEmptyGoal on the half field, the robot driving and turning by fixed actions: the
    observations agree bit for bit, the localiser's pose group included."""
    actions = [np.array([0.35, 0.1 * np.sin(k / 5), 0.5, -1.0, -1.0], np.float32) for k in range(41)]
    rec = record_trial("SSLBlackout/ScoreEmptyGoal-v0", "challenge_2021", 3, lambda obs, k: actions[k], 40)
    assert len(rec["obs"]) == 41 and np.ptp([r.pose[2] for r in rec["replies"]]) > 0.5  # the robot turned
    assert rec["seen"] >= 5 and rec["hint"] is not None  # the pipeline saw things, the tracker had a hint
    assert rec["prior"] == PosePrior.from_goal_hint(tuple(rec["hint"]), 0.5)
    robot_obs, beliefs, result = robot_loop(rec, "empty_goal", SelfLocaliser(rec["field"]))
    assert result.outcome == "end_of_stream" and result.running_frames == len(rec["frames"])
    assert_identical(rec["obs"], robot_obs)
    assert beliefs == rec["beliefs"]
    assert sum(o[index("pose", "known")] for o in rec["obs"]) >= 10


@pytest.mark.skipif(not MODEL.is_file(), reason="needs the trained detector models/detector.onnx")
def test_simulator_and_robot_loop_agree_over_a_whole_division_b_trial():
    """A whole GrabBall trial on Division B (2020 rules), the scripted policy driving the env until the ball is
    held, replayed through the robot loop with the same kind of self-localiser from the prior the robot
    program builds from the same hint: observations (pose group included) and beliefs agree bit for bit on
    every frame. The same loop with the localiser fed no odometry, or with no localiser, would not agree:
    the pose group is known on most frames, and zero odometry changes it while the slots stay the same."""
    from policies.scripted import ScriptedParams, make_scripted_policy

    policy = make_scripted_policy("grab_ball", ScriptedParams(field=get_field("division_b")))
    policy.reset()
    rec = record_trial("SSLBlackout/GrabBall-v0", "division_b", 2, lambda obs, k: policy(obs), 600, rules="2020")
    n = len(rec["obs"])
    assert rec["ended"] and n > 40 and rec["seen"] >= 20  # the trial ended (the ball held) and was seen
    assert rec["prior"] == PosePrior.from_goal_hint(tuple(rec["hint"]), 0.5)
    pose_groups = np.array([o[POSE] for o in rec["obs"]])
    known = pose_groups[:, -1] > 0.5
    assert known.sum() >= n // 3 and not np.any(np.all(pose_groups[known] == np.float32(UNKNOWN_POSE_VALUES), axis=1))

    detector = ReplayedDetector(shared_detector(MODEL, 1))
    robot_obs, beliefs, result = robot_loop(rec, "grab_ball", SelfLocaliser(rec["field"]), detector)
    assert result.frames == n and result.outcome in ("end_of_stream", "success")
    assert_identical(rec["obs"], robot_obs)
    assert beliefs == rec["beliefs"] and sum(b["known"] for b in beliefs) == known.sum()

    # The comparison catches a localiser fed other odometry: the slots agree, the pose group does not.
    detector.rewind()
    wrong_obs, _, _ = robot_loop(rec, "grab_ball", ZeroOdometryLocaliser(SelfLocaliser(rec["field"])), detector)
    assert len(wrong_obs) == n
    assert all(np.array_equal(a[: POSE.start], b[: POSE.start]) for a, b in zip(rec["obs"], wrong_obs))
    assert any(not np.array_equal(a[POSE], b[POSE]) for a, b in zip(rec["obs"], wrong_obs))
