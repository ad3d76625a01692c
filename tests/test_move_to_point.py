"""MoveToPoint (2022 stage 3 / 2020 stage 4): starts, the end rules, the score, the target in every observation."""

from __future__ import annotations

import math

import gymnasium as gym
import numpy as np
import pytest

import ssl_blackout_env  # noqa: F401
from perception import observation as layout
from perception.field import DIVISION_B
from perception.action import RobotCommand, command_to_action
from ssl_blackout_env.demo_cli import TrueStateController
from ssl_blackout_env.env import SSLBlackoutEnv
from ssl_blackout_env.tasks import FAIL_OFF_TARGET, MoveToPoint, StartState
from ssl_blackout_env.tasks.move_to_point import PARKED_BALL

TARGET = slice(layout.index("task", "target_given"), layout.index("task", "target_y") + 1)


def start(robot=(-1.0, 0.5, 0.3), target=(1.0, -0.5), side=1):
    return StartState(robot=robot, ball=PARKED_BALL, target_side=side, target=target)


def run(env, policy, st, max_steps=2000):
    obs, info = env.reset(seed=0, options={"start": st})
    steps = []
    for _ in range(max_steps):
        obs, reward, terminated, truncated, info = env.step(policy(env))
        steps.append((obs, reward, terminated, truncated, info))
        if terminated or truncated:
            break
    return steps


def still(env):
    return np.zeros(5, dtype=np.float32)


def test_sampled_starts():
    env = SSLBlackoutEnv(task="move_to_point")
    sides = set()
    for seed in range(200):
        env.reset(seed=seed)
        s = env.start
        rx, ry, _ = s.robot
        tx, ty = s.target
        sides.add(s.target_side)
        assert bool(DIVISION_B.in_field(np.array([rx, ry]), -0.29)) and bool(DIVISION_B.in_field(np.array([tx, ty]), -0.29))
        assert math.hypot(tx - rx, ty - ry) >= 0.5 and s.defenders == () and s.ball == PARKED_BALL
    assert sides == {1, -1}
    with pytest.raises(ValueError, match="target"):
        env.reset(options={"start": StartState(robot=(0.0, 0.0, 0.0), ball=PARKED_BALL)})
    with pytest.raises(ValueError, match="tolerance"):
        MoveToPoint(tolerance=0.0)


@pytest.mark.parametrize("side", [1, -1])
def test_driving_there_and_standing_still_for_10_s_succeeds(side):
    env = gym.make("SSLBlackout/MoveToPoint-v0", noise=False)
    ctrl = TrueStateController()
    steps = run(env, ctrl.action, start(side=side))
    obs, _, terminated, truncated, info = steps[-1]
    assert terminated and not truncated and info["success"] and info["failure"] is None
    assert info["end"] == "still" and info["distance"] < 0.02 and info["score"] == -info["distance"]
    # The trial ended 10 s after the robot stopped; the 2020 time has those 10 s subtracted.
    stopped_at = next(i for i, (*_, inf) in enumerate(steps) if inf["still_time"] > 0 and
                      all(s[4]["still_time"] > 0 for s in steps[i:]))
    assert (len(steps) - stopped_at) / 30.0 == pytest.approx(10.0, abs=0.05)
    assert info["trial_time"] == pytest.approx(info["elapsed"] - 10.0)
    # The observation carries the target in the attack frame (x towards the target goal).
    assert list(obs[TARGET]) == pytest.approx([1.0, side * 1.0, side * -0.5])
    assert sum(s[1] for s in steps) > 0  # the approach term paid the distance covered


def test_stopping_off_target_is_a_failure_and_not_moving_runs_the_whole_minute():
    env = gym.make("SSLBlackout/MoveToPoint-v0", noise=False)
    nudge = command_to_action(RobotCommand(0.5, 0.0, 0.0, False), env.unwrapped.limits)
    steps = run(env, lambda e: nudge if e.unwrapped.elapsed < 0.5 else still(e), start())
    info = steps[-1][4]
    assert info["end"] == "still" and info["failure"] == FAIL_OFF_TARGET and not info["success"]
    assert info["elapsed"] == pytest.approx(10.5, abs=0.2) and info["distance"] > 1.0
    # Never moving: only the time limit ends it.
    steps = run(env, still, start())
    obs, _, terminated, truncated, info = steps[-1]
    assert len(steps) == 1800 and info["end"] == "time" and not info["moved"] and info["failure"] == FAIL_OFF_TARGET
    assert info["trial_time"] == pytest.approx(60.0)


def test_stopping_at_the_target_when_time_runs_out_succeeds():
    env = gym.make("SSLBlackout/MoveToPoint-v0", noise=False, trial_time=3.0, max_episode_steps=90)
    steps = run(env, still, start(robot=(1.05, -0.5, 0.0)))
    info = steps[-1][4]
    assert len(steps) == 90 and info["end"] == "time" and info["success"] and info["distance"] == pytest.approx(0.05)


def test_hold_reward_costs_motion_near_the_target_only():
    """The training option ``RewardConfig.hold``: minus its weight per second times the speed over the still
    speed plus the turn rate over the still turn rate (capped), within twice the tolerance of the target;
    nothing farther away, while still, or at the default weight 0."""
    from ssl_blackout_env.rules import STILL_OMEGA, STILL_SPEED
    from ssl_blackout_env.tasks import RewardConfig
    from ssl_blackout_env.tasks.base import HOLD_CAP

    env = gym.make("SSLBlackout/MoveToPoint-v0", noise=False, task=MoveToPoint(reward=RewardConfig(hold=2.0)))
    creep = command_to_action(RobotCommand(0.03, 0.0, 0.1, False), env.unwrapped.limits)
    near = run(env, lambda e: creep, start(robot=(1.08, -0.5, 0.0)), max_steps=20)
    w = env.unwrapped.world
    motion = min(w.robot_speed / STILL_SPEED + abs(w.robot_omega) / STILL_OMEGA, HOLD_CAP)
    assert 0 < motion < HOLD_CAP and near[-1][4]["distance"] <= 0.2
    assert near[-1][4]["reward_hold"] == pytest.approx(-2.0 * motion / 30.0)
    assert run(env, still, start(robot=(1.08, -0.5, 0.0)), max_steps=5)[-1][4]["reward_hold"] == 0.0
    far = run(env, lambda e: creep, start(), max_steps=20)
    assert far[-1][4]["distance"] > 0.2 and all(s[4]["reward_hold"] == 0.0 for s in far)
    default = gym.make("SSLBlackout/MoveToPoint-v0", noise=False)
    assert run(default, lambda e: creep, start(robot=(1.08, -0.5, 0.0)), max_steps=20)[-1][4]["reward_hold"] == 0.0
    with pytest.raises(ValueError, match="hold"):
        RewardConfig(hold=-1.0)


def test_still_bonus_pays_within_the_tolerance_the_more_the_slower():
    """The training option ``RewardConfig.still``: its weight per second over one plus the motion measure,
    within the tolerance only; the full weight standing still; nothing at the default weight 0."""
    from ssl_blackout_env.rules import STILL_OMEGA, STILL_SPEED
    from ssl_blackout_env.tasks import RewardConfig

    env = gym.make("SSLBlackout/MoveToPoint-v0", noise=False, task=MoveToPoint(reward=RewardConfig(still=3.0)))
    creep = command_to_action(RobotCommand(0.03, 0.0, 0.1, False), env.unwrapped.limits)
    near = run(env, lambda e: creep, start(robot=(1.03, -0.5, 0.0)), max_steps=20)
    w = env.unwrapped.world
    motion = w.robot_speed / STILL_SPEED + abs(w.robot_omega) / STILL_OMEGA
    assert motion > 0.5 and near[-1][4]["distance"] <= 0.1
    assert near[-1][4]["reward_still"] == pytest.approx(3.0 / 30.0 / (1.0 + motion))
    resting = run(env, still, start(robot=(1.03, -0.5, 0.0)), max_steps=5)[-1][4]
    assert resting["reward_still"] == pytest.approx(3.0 / 30.0)
    assert resting["reward_still"] > near[-1][4]["reward_still"]
    # 0.15 m off: inside the hold zone, outside the tolerance: no bonus
    outside = run(env, still, start(robot=(1.15, -0.5, 0.0)), max_steps=5)[-1][4]
    assert 0.1 < outside["distance"] <= 0.2 and outside["reward_still"] == 0.0
    default = gym.make("SSLBlackout/MoveToPoint-v0", noise=False)
    assert run(default, still, start(robot=(1.03, -0.5, 0.0)), max_steps=5)[-1][4]["reward_still"] == 0.0
    with pytest.raises(ValueError, match="still"):
        RewardConfig(still=-1.0)


def test_close_reward_pays_every_second_the_more_the_nearer():
    """The training option ``RewardConfig.close``: its weight per second over one plus the distance in
    tolerances, every step, standing still or not; nothing at the default weight 0."""
    from ssl_blackout_env.tasks import RewardConfig

    env = gym.make("SSLBlackout/MoveToPoint-v0", noise=False, task=MoveToPoint(reward=RewardConfig(close=2.0)))
    on = run(env, still, start(robot=(1.0, -0.5, 0.0)), max_steps=5)
    assert all(s[4]["reward_close"] == pytest.approx(2.0 / 30.0 / (1.0 + s[4]["distance"] / 0.1)) for s in on)
    assert on[-1][4]["distance"] < 0.01 and on[-1][4]["reward_close"] > 0.99 * 2.0 / 30.0
    tolerance = run(env, still, start(robot=(1.1, -0.5, 0.0)), max_steps=5)[-1][4]
    assert tolerance["reward_close"] == pytest.approx(1.0 / 30.0, rel=0.02)
    far = run(env, still, start(), max_steps=5)[-1][4]
    assert far["reward_close"] == pytest.approx(2.0 / 30.0 / (1.0 + far["distance"] / 0.1))
    assert far["reward_close"] < tolerance["reward_close"] / 5
    default = gym.make("SSLBlackout/MoveToPoint-v0", noise=False)
    assert all(s[4]["reward_close"] == 0.0 for s in run(default, still, start(robot=(1.0, -0.5, 0.0)), max_steps=5))
    with pytest.raises(ValueError, match="close"):
        RewardConfig(close=-1.0)


def test_no_ball_is_seen_or_drawn():
    env = gym.make("SSLBlackout/MoveToPoint-v0", render_mode="rgb_array")
    obs, _ = env.reset(seed=3)
    assert obs[layout.index("ball", "known")] == 0.0
    assert not env.unwrapped.scene().ball_in_play
    assert env.render().shape[2] == 3


def test_other_tasks_have_no_target_and_camera_mode_carries_it():
    env = gym.make("SSLBlackout/GrabBall-v0")
    obs, _ = env.reset(seed=0)
    assert list(obs[TARGET]) == [0.0, 0.0, 0.0] and obs.shape == (layout.OBS_SIZE,)
    cam = gym.make("SSLBlackout/MoveToPoint-v0", obs_mode="camera",
                   obs_options={"include_proprio": True, "resolution": (32, 24)})
    obs, _ = cam.reset(seed=0, options={"start": start(side=-1)})
    assert list(obs["proprio"][5:8]) == pytest.approx([1.0, -1.0, 0.5])


def test_perception_mode_carries_the_target():
    pytest.importorskip("onnxruntime")
    env = gym.make("SSLBlackout/MoveToPoint-v0", obs_mode="perception", obs_options={"model": "ground_truth"})
    obs, _ = env.reset(seed=0, options={"start": start()})
    assert list(obs[TARGET]) == pytest.approx([1.0, 1.0, -0.5])
    obs, *_ = env.step(np.zeros(5, dtype=np.float32))
    assert list(obs[TARGET]) == pytest.approx([1.0, 1.0, -0.5])
