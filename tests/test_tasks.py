"""The three tasks: start states, scripted trajectories that must succeed and must fail, the rules' points."""

from __future__ import annotations

import math

import gymnasium as gym
import numpy as np
import pytest

import ssl_blackout_env  # noqa: F401
from perception.action import RobotCommand, command_to_action
from perception.field import DIVISION_B, ROBOT
from ssl_blackout_env.demo_cli import TrueStateController
from ssl_blackout_env.env import SSLBlackoutEnv
from ssl_blackout_env.tasks import (
    FAIL_BALL_LEFT_FIELD,
    FAIL_GOAL_NOT_KICKED,
    FAIL_ROBOT_IN_DEFENSE_AREA,
    FAIL_ROBOT_LEFT_FIELD,
    GrabBall,
    RewardConfig,
    ScoreDefendedGoal,
    StartState,
    make_task,
)

F = DIVISION_B


def run(env, start, policy, max_steps=900):
    env.reset(seed=0, options={"start": start})
    infos, total = [], 0.0
    for _ in range(max_steps):
        obs, reward, terminated, truncated, info = env.step(policy(env))
        infos.append(info)
        total += reward
        if terminated or truncated:
            break
    return infos, total


def constant(vx=0.0, vy=0.0, omega=0.0, dribbler=False, kick=0.0):
    action = command_to_action(RobotCommand(vx, vy, omega, dribbler, kick), SSLBlackoutEnv().limits)
    return lambda env: action


def scripted(env):
    return TrueStateController().action(env)


def make(task):
    return gym.make(f"SSLBlackout/{task}-v0", noise=False)


# --- start states ---------------------------------------------------------------------------------------------
@pytest.mark.parametrize("name", ["grab_ball", "score_empty_goal", "score_defended_goal"])
def test_sampled_start_states_follow_the_rules(name):
    env = SSLBlackoutEnv(task=name)
    task = env.task
    sides = set()
    for seed in range(200):
        env.reset(seed=seed)
        s = env.start
        rx, ry, _ = s.robot
        bx, by = s.ball
        sides.add(s.target_side)
        assert bool(F.in_field(np.array([rx, ry]), -0.29)) and bool(F.in_field(np.array([bx, by]), -0.29))
        assert math.hypot(bx - rx, by - ry) >= 0.5
        if name != "grab_ball":
            assert not task.robot_in_defense_area(rx, ry)
            assert not F.in_defense_area(np.array([bx, by]), 1) and not F.in_defense_area(np.array([bx, by]), -1)
        if name == "score_defended_goal":
            (dx, dy, dth), = s.defenders
            assert F.in_defense_area(np.array([dx, dy]), s.target_side, margin=-ROBOT.radius + 1e-9)
            assert rx * s.target_side > 0  # the target goal is on the robot's starting half
            assert math.cos(dth) == pytest.approx(-s.target_side)  # facing the field
        else:
            assert s.defenders == ()
    assert sides == {1, -1}


def test_make_task_and_validation():
    assert isinstance(make_task("grab_ball"), GrabBall)
    task = ScoreDefendedGoal(reward=RewardConfig(success=3.0))
    assert make_task(task) is task
    with pytest.raises(ValueError, match="unknown task"):
        make_task("juggle")
    with pytest.raises(ValueError):
        RewardConfig(time=float("nan"))
    with pytest.raises(ValueError):
        StartState(robot=(0.0, 0.0), ball=(1.0, 0.0))
    with pytest.raises(ValueError):
        StartState(robot=(0.0, 0.0, 0.0), ball=(1.0, 0.0), target_side=0)
    with pytest.raises(ValueError):
        GrabBall(stop_speed=-1.0)


# --- GrabBall -------------------------------------------------------------------------------------------------
def test_grab_ball_succeeds_with_three_points():
    infos, total = run(make("GrabBall"), StartState(robot=(-1.0, 0.5, 0.3), ball=(0.5, -0.4)), scripted)
    last = infos[-1]
    assert last["success"] and last["failure"] is None and last["ball_on_dribbler"]
    assert last["points"] == 3 and last["touched"] and last["touched_with_dribbler"]
    assert last["reward_success"] == 10.0
    assert total > 10.0


def test_grab_ball_without_stopping_is_no_success():
    # Catch the ball and keep driving: never stopped, so no success (and no third point).
    def policy(env):
        if env.unwrapped.world.ball_held:
            return command_to_action(RobotCommand(0.6, 0.0, 0.0, True), env.unwrapped.limits)
        return scripted(env)

    infos, _ = run(make("GrabBall"), StartState(robot=(-1.0, 0.0, 0.0), ball=(0.0, 0.0)), policy, max_steps=60)
    assert any(i["ball_on_dribbler"] for i in infos)
    assert not any(i["success"] for i in infos)
    assert infos[-1]["points"] == 2


def test_grab_ball_pushing_without_dribbler_touches_only():
    infos, _ = run(make("GrabBall"), StartState(robot=(-1.0, 0.0, 0.0), ball=(-0.5, 0.0)), constant(0.5), max_steps=60)
    assert infos[-1]["touched"] and not infos[-1]["touched_with_dribbler"]
    assert infos[-1]["points"] == 1 and not infos[-1]["success"]


def test_robot_leaving_the_field_fails():
    infos, total = run(make("GrabBall"), StartState(robot=(0.0, 2.0, math.pi / 2), ball=(-2.0, -2.0)), constant(1.0))
    assert infos[-1]["failure"] == FAIL_ROBOT_LEFT_FIELD and not infos[-1]["success"]
    assert infos[-1]["reward_failure"] == -5.0


def test_ball_leaving_the_field_fails():
    # Grab the ball, face the side line and kick.
    def policy(env):
        w = env.unwrapped.world
        if not w.ball_held:
            return scripted(env)
        err = math.atan2(math.sin(math.pi / 2 - w.robot_theta), math.cos(math.pi / 2 - w.robot_theta))
        kick = 6.5 if abs(err) < 0.05 else 0.0
        return command_to_action(RobotCommand(0.0, 0.0, 3 * err, True, kick), env.unwrapped.limits)

    infos, _ = run(make("ScoreEmptyGoal"), StartState(robot=(0.0, 1.0, 0.0), ball=(0.6, 1.2)), policy)
    assert infos[-1]["failure"] == FAIL_BALL_LEFT_FIELD
    assert any(i["kicked"] for i in infos)


# --- ScoreEmptyGoal -------------------------------------------------------------------------------------------
@pytest.mark.parametrize("side", [1, -1])
def test_score_empty_goal_succeeds_with_four_points(side):
    start = StartState(robot=(0.0, 0.5, 0.0), ball=(side * 1.5, 0.3), target_side=side)
    infos, total = run(make("ScoreEmptyGoal"), start, scripted)
    last = infos[-1]
    assert last["success"] and last["failure"] is None
    # touch + dribbler + ball in the defense area + goal
    assert last["points"] == 4
    assert sum(i["reward_ball_progress"] for i in infos) == pytest.approx(2.0 * (math.hypot(4.5 - 1.5, 0.3) - (F.half_length - F.half_length)), abs=0.6)
    assert total > 10.0


def test_dribbling_into_the_empty_goal_also_counts():
    start = StartState(robot=(2.8, 0.0, 0.0), ball=(3.1, 0.0), target_side=1)

    def policy(env):
        w = env.unwrapped.world
        return command_to_action(RobotCommand(0.6 if w.ball_held else 0.4, 0.0, 0.0, True), env.unwrapped.limits)

    infos, _ = run(make("ScoreEmptyGoal"), start, policy)
    # The robot enters the defense area while dribbling: that ends the trial first.
    assert infos[-1]["failure"] == FAIL_ROBOT_IN_DEFENSE_AREA
    assert infos[-1]["points"] == 1 + 1 - 1  # touch + dribbler, -1 for the defense area (ball not yet inside it)


def test_wrong_goal_is_a_failure():
    start = StartState(robot=(-3.0, 0.0, math.pi), ball=(-3.2, 0.0), target_side=1)

    def policy(env):
        w = env.unwrapped.world
        return command_to_action(RobotCommand(0.3, 0.0, 0.0, True, 6.5 if w.ball_held else 0.0), env.unwrapped.limits)

    infos, _ = run(make("ScoreEmptyGoal"), start, policy)
    assert infos[-1]["failure"] == FAIL_BALL_LEFT_FIELD and not infos[-1]["success"]


def test_robot_in_defense_area_costs_a_point_and_fails():
    start = StartState(robot=(2.5, 0.0, 0.0), ball=(-2.0, 2.0), target_side=1)
    infos, _ = run(make("ScoreEmptyGoal"), start, constant(1.0))
    assert infos[-1]["failure"] == FAIL_ROBOT_IN_DEFENSE_AREA
    assert infos[-1]["points"] == -1
    assert infos[-1]["reward_points"] == -1.0
    # It failed as soon as the footprint overlapped the area (front edge 1 m before the goal line).
    w_x = 3.5 - ROBOT.radius
    assert infos[-2]["elapsed"] < (w_x - 2.5 + 0.6) / 1.0 + 1.0


def test_grab_ball_ignores_defense_areas():
    start = StartState(robot=(2.5, 0.0, 0.0), ball=(-2.0, 2.0), target_side=1)
    infos, _ = run(make("GrabBall"), start, constant(1.0), max_steps=40)
    assert all(i["failure"] is None for i in infos)


# --- ScoreDefendedGoal ----------------------------------------------------------------------------------------
def test_score_defended_goal_by_kick_succeeds():
    start = StartState(robot=(1.5, -0.5, 0.0), ball=(2.0, -0.3), target_side=1, defenders=((4.2, 0.15, math.pi),))
    infos, _ = run(make("ScoreDefendedGoal"), start, scripted)
    last = infos[-1]
    assert last["success"] and last["points"] == 4
    assert any(i["kicked"] for i in infos)


def test_defended_goal_not_by_kick_fails():
    # Push the ball without the dribbler and brake before the defense area: it rolls into the goal unkicked.
    start = StartState(robot=(2.0, 0.3, 0.0), ball=(2.4, 0.3), target_side=1, defenders=((4.0, -0.3, math.pi),))

    def policy(env):
        w = env.unwrapped.world
        return command_to_action(RobotCommand(1.5 if w.robot_x < 2.6 else 0.0, 0.0, 0.0, False), env.unwrapped.limits)

    infos, _ = run(make("ScoreDefendedGoal"), start, policy)
    last = infos[-1]
    assert last["failure"] == FAIL_GOAL_NOT_KICKED and not last["success"]
    assert not any(i["kicked"] for i in infos)
    assert last["points"] == 2  # touch + ball in the defense area; no goal point


def test_defender_blocks_a_straight_kick():
    # Kick straight at the defender standing in the middle of the goal mouth: it bounces off, no goal.
    start = StartState(robot=(2.5, 0.0, 0.0), ball=(2.75, 0.0), target_side=1, defenders=((4.3, 0.0, math.pi),))

    def policy(env):
        w = env.unwrapped.world
        return command_to_action(RobotCommand(0.3, 0.0, 0.0, True, 6.5 if w.ball_held else 0.0), env.unwrapped.limits)

    infos, _ = run(make("ScoreDefendedGoal"), start, policy, max_steps=60)
    assert any(i["kicked"] for i in infos)
    assert not any(i["success"] for i in infos)


@pytest.mark.parametrize("env_id", list(ssl_blackout_env.ENV_IDS))
def test_scripted_controller_mostly_succeeds_on_random_starts(env_id):
    env = gym.make(env_id)
    wins = 0
    for seed in range(8):
        env.reset(seed=seed)
        for _ in range(1800):
            obs, reward, terminated, truncated, info = env.step(scripted(env))
            if terminated or truncated:
                break
        wins += info["success"]
    assert wins >= 6
