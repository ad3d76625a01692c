"""The one onboard step (perception.onboard_step.OnboardStep): its first-frame rule, and the simulator's
perception mode and the robot program's loop giving bit-identical observations on the same frames."""

from __future__ import annotations

from pathlib import Path

import gymnasium as gym
import numpy as np
import pytest

import ssl_blackout_env  # noqa: F401  (registers the ids)
from hardware.camera_source import EndOfStream, Frame, FrameSource
from hardware.links import DryRunLink, RobotState
from hardware.runner import QueueSignal, Runner
from hardware.watchdog import Watchdog
from perception.action import CommandLimits
from perception.localization import GroundLocalizer
from perception.memory import OdometryDelta
from perception.observation import OBS_SIZE, Proprioception, index
from perception.onboard_step import OnboardStep
from perception.percept import Percept
from perception.pipeline import PerceptionPipeline, PipelineOutput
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


@pytest.mark.skipif(not MODEL.is_file(), reason="needs the trained detector models/detector.onnx")
def test_simulator_and_robot_loop_give_bit_identical_observations():
    """Frames, poses and proprioception recorded from the env's perception mode, replayed through the robot
    program's ``Runner`` as camera frames and robot replies: the observations agree bit for bit. Odometry
    noise is off so that the runner's odometry (differences of the recorded poses) is the env's exactly, and
    32 Hz makes the frame timestamps' differences exactly the env's dt."""
    env = gym.make("SSLBlackout/ScoreEmptyGoal-v0", obs_mode="perception", obs_options={"model": str(MODEL)},
                   field="challenge_2021", noise=False, control_hz=32.0)
    u = env.unwrapped
    mode = u.observation_type
    # The robot loop below runs without a self-localiser (the Runner of this version has none), so the
    # simulator's perception mode does too: the pose group then reads unknown on both sides.
    mode.localiser = mode.onboard.localiser = None
    hints = []
    reset = mode.onboard.reset
    mode.onboard.reset = lambda goal_hint=None, prior=None, seed=None: (
        hints.append(goal_hint), reset(goal_hint=goal_hint, prior=prior, seed=seed))[1]

    def robot_reply(k: int) -> RobotState:
        vx, vy, om, ball, _ = u.proprio_floats
        return RobotState(k, (u.world.robot_x, u.world.robot_y, u.world.robot_theta), (vx, vy, om), bool(ball),
                          16.0, True, 0.0)

    obs, _ = env.reset(seed=3)
    sim_obs = [obs]
    frames = [Frame(mode.last_frame.copy(), u.elapsed, 0)]
    replies = [robot_reply(0)]
    seen = [len(mode.last_output.raw_percepts)]
    actions = [np.array([0.35, 0.1 * np.sin(k / 5), 0.5, -1.0, -1.0], np.float32) for k in range(40)]
    for k, a in enumerate(actions, 1):
        obs, _, terminated, _, _ = env.step(a)
        sim_obs.append(obs)
        frames.append(Frame(mode.last_frame.copy(), u.elapsed, k))
        replies.append(robot_reply(k))
        seen.append(len(mode.last_output.raw_percepts))
        if terminated:
            break
    env.close()
    assert len(sim_obs) == 41 and np.ptp([r.pose[2] for r in replies]) > 0.5  # the robot turned
    assert sum(seen) >= 5 and hints and hints[-1] is not None  # the pipeline saw things, the tracker had a hint

    src = mode.pipeline
    pipeline = PerceptionPipeline(src.camera, shared_detector(MODEL, 1), GroundLocalizer(src.camera),
                                  Tracker(src.tracker.config), config=src.config)
    link = DryRunLink(CommandLimits())
    robot_obs = []

    def policy(o):
        robot_obs.append(o)
        return np.zeros(5)

    wd = Watchdog(link, timeout=5.0, reply_timeout=None)
    runner = Runner(RecordedFrames(frames), pipeline, policy, link, wd, QueueSignal("START"), task="empty_goal",
                    time_limit=u.trial_time, on_frame=lambda f: link.feed_reply(replies[f.index]),
                    log=lambda m: None, goal_hint=hints[-1])
    try:
        result = runner.run()
    finally:
        wd.close()
    assert result.outcome == "end_of_stream" and result.running_frames == len(frames)
    assert len(robot_obs) == len(sim_obs)
    for k, (a, b) in enumerate(zip(sim_obs, robot_obs)):
        assert a.dtype == b.dtype == np.float32
        assert a.tobytes() == b.tobytes(), f"frame {k}: {np.flatnonzero(a != b)}"
