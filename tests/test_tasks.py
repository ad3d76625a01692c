"""The three tasks: start states, scripted trajectories that must succeed and must fail, the rules' points."""

from __future__ import annotations

import math

import gymnasium as gym
import numpy as np
import pytest

import ssl_blackout_env  # noqa: F401
from perception.action import RobotCommand, command_to_action
from perception.field import CHALLENGE_2021, DIVISION_B, ROBOT
from ssl_blackout_env.demo_cli import TrueStateController
from ssl_blackout_env.env import SSLBlackoutEnv
from ssl_blackout_env.tasks import (
    FAIL_BALL_LEFT_FIELD,
    FAIL_GOAL_NOT_KICKED,
    FAIL_IDLE,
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
@pytest.mark.parametrize("field", [DIVISION_B, CHALLENGE_2021], ids=lambda f: f.name)
def test_sampled_start_states_follow_the_rules(name, field):
    env = SSLBlackoutEnv(task=name, field=field)
    task = env.task
    F = field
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
            assert not any(F.in_defense_area(np.array([bx, by]), side) for side in F.goal_sides)
        if name == "score_defended_goal":
            (dx, dy, dth), = s.defenders
            # as the 2021 start diagrams: 0.02-0.35 m from the goal line, up to 0.95 m aside, facing the field
            assert 0.02 <= F.half_length - dx * s.target_side <= 0.35 and abs(dy) <= 0.95
            assert not F.disc_hits_goal_wall((dx, dy), ROBOT.radius)
            assert math.cos(dth) * -s.target_side >= math.cos(math.radians(20.0)) - 1e-9  # facing the field
            assert rx * s.target_side > 0  # the target goal is on the robot's starting half
            assert math.hypot(dx - rx, dy - ry) > 2 * ROBOT.radius
        else:
            assert s.defenders == ()
    assert sides == set(F.goal_sides)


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
    assert last["criteria"] == {"touched": True, "touched_with_dribbler": True, "stopped_with_ball": True}
    assert last["max_points"] == 3 and last["trial_time"] == pytest.approx(len(infos) / 30.0)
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
    assert infos[-1]["points"] == 2 and not infos[-1]["criteria"]["stopped_with_ball"]


def test_grab_ball_pushing_without_dribbler_touches_only():
    infos, _ = run(make("GrabBall"), StartState(robot=(-1.0, 0.0, 0.0), ball=(-0.5, 0.0)), constant(0.5), max_steps=60)
    assert infos[-1]["touched"] and not infos[-1]["touched_with_dribbler"]
    assert infos[-1]["points"] == 1 and not infos[-1]["success"]


@pytest.mark.parametrize("rules", ["2020", "2021", "2022"])
def test_leaving_the_field_lines_does_not_end_a_trial(rules):
    # Drive over the side line into the wall for 3 s: the trial goes on, the wall holds the robot.
    env = gym.make("SSLBlackout/GrabBall-v0", noise=False, rules=rules)
    infos, _ = run(env, StartState(robot=(0.0, 2.0, math.pi / 2), ball=(-2.0, -2.0)), constant(1.0), max_steps=90)
    assert len(infos) == 90 and all(i["failure"] is None and not i["success"] for i in infos)
    w = env.unwrapped.world
    assert w.robot_y > F.half_width and w.robot_y < F.half_width + F.boundary_width - ROBOT.radius + 0.01


def test_early_end_is_a_training_option():
    # early_end=True brings back the old ends at the field lines (not the rules).
    env = gym.make("SSLBlackout/GrabBall-v0", noise=False, early_end=True)
    infos, _ = run(env, StartState(robot=(0.0, 2.0, math.pi / 2), ball=(-2.0, -2.0)), constant(1.0))
    assert infos[-1]["failure"] == FAIL_ROBOT_LEFT_FIELD and not infos[-1]["success"]
    assert infos[-1]["reward_failure"] == -5.0
    assert gym.make("SSLBlackout/GrabBall-v0").unwrapped.task.early_end is False


@pytest.mark.parametrize("early_end", [False, True])
def test_ball_kicked_over_the_side_line(early_end):
    # Grab the ball, face the side line and kick: the rules play on, the training option ends the trial.
    def policy(env):
        w = env.unwrapped.world
        if not w.ball_held:
            return scripted(env)
        err = math.atan2(math.sin(math.pi / 2 - w.robot_theta), math.cos(math.pi / 2 - w.robot_theta))
        kick = 6.5 if abs(err) < 0.05 else 0.0
        return command_to_action(RobotCommand(0.0, 0.0, 3 * err, True, kick), env.unwrapped.limits)

    env = gym.make("SSLBlackout/ScoreEmptyGoal-v0", noise=False, early_end=early_end)
    infos, _ = run(env, StartState(robot=(0.0, 1.0, 0.0), ball=(0.6, 1.2)), policy, max_steps=150)
    assert any(i["kicked"] for i in infos)
    if early_end:
        assert infos[-1]["failure"] == FAIL_BALL_LEFT_FIELD
    else:
        assert all(i["failure"] is None for i in infos) and len(infos) == 150


def test_grab_ball_2022_ends_after_10_s_without_moving():
    # Move for 1 s, then stand: 2022 ends the trial 10 s later (failure idle); 2021 plays on.
    def policy(env):
        moving = env.unwrapped.elapsed < 1.0
        return command_to_action(RobotCommand(0.5 if moving else 0.0, 0.0, 0.0, False), env.unwrapped.limits)

    start = StartState(robot=(-1.0, 1.0, 0.0), ball=(1.0, -1.0))
    infos, _ = run(gym.make("SSLBlackout/GrabBall-v0", noise=False, rules="2022"), start, policy, max_steps=600)
    assert infos[-1]["failure"] == FAIL_IDLE and 11.0 < infos[-1]["trial_time"] < 12.5
    infos, _ = run(gym.make("SSLBlackout/GrabBall-v0", noise=False, rules="2021"), start, policy, max_steps=600)
    assert len(infos) == 600 and infos[-1]["failure"] is None
    # Never moved: no end before the time limit.
    infos, _ = run(gym.make("SSLBlackout/GrabBall-v0", noise=False, rules="2022"), start, constant(), max_steps=400)
    assert len(infos) == 400 and infos[-1]["failure"] is None


# --- ScoreEmptyGoal -------------------------------------------------------------------------------------------
@pytest.mark.parametrize("side", [1, -1])
def test_score_empty_goal_succeeds_with_four_points(side):
    start = StartState(robot=(0.0, 0.5, 0.0), ball=(side * 1.5, 0.3), target_side=side)
    infos, total = run(make("ScoreEmptyGoal"), start, scripted)
    last = infos[-1]
    assert last["success"] and last["failure"] is None
    # touch + dribbler + ball in the defense area + goal
    assert last["points"] == 4 and last["max_points"] == 4 and last["rules"] == "2022"
    assert last["criteria"] == {"touched": True, "touched_with_dribbler": True, "ball_entered_defense_area": True,
                                "ball_entered_goal": True, "robot_entered_defense_area": False}
    assert sum(i["reward_ball_progress"] for i in infos) == pytest.approx(2.0 * math.hypot(4.5 - 1.5, 0.3), abs=0.6)
    assert total > 10.0


def test_score_empty_goal_on_the_half_field():
    env = gym.make("SSLBlackout/ScoreEmptyGoal-v0", noise=False, field="challenge_2021")
    infos, _ = run(env, StartState(robot=(0.8, 0.5, 0.0), ball=(1.5, 0.3)), scripted)
    assert infos[-1]["success"] and infos[-1]["points"] == 4 and infos[-1]["rules"] == "2021"
    with pytest.raises(ValueError, match="target_side -1 has no goal"):
        env.reset(options={"start": StartState(robot=(0.8, 0.5, 0.0), ball=(1.5, 0.3), target_side=-1)})


def test_goal_counts_once_the_ball_has_fully_entered():
    env = gym.make("SSLBlackout/ScoreEmptyGoal-v0", noise=False)
    env.reset(options={"start": StartState(robot=(0.0, 0.0, 0.0), ball=(2.0, 1.0))})
    w = env.unwrapped.world
    w.set_ball((F.half_length + 0.015, 0.0))  # centre behind the goal line, the ball not yet wholly
    info = env.step(np.zeros(5, np.float32))[-1]
    assert not info["success"] and not info["criteria"]["ball_entered_goal"]
    w.set_ball((F.half_length + 0.03, 0.0))
    info = env.step(np.zeros(5, np.float32))[-1]
    assert info["success"] and info["criteria"]["ball_entered_goal"]


def _dribble_in(env):
    w = env.unwrapped.world
    return command_to_action(RobotCommand(0.6 if w.ball_held else 0.4, 0.0, 0.0, True), env.unwrapped.limits)


def test_goal_counts_with_the_robot_in_the_defense_zone():
    # Dribble the ball into the goal: the robot enters the defense zone (-1, the trial goes on) and the goal counts.
    start = StartState(robot=(2.8, 0.0, 0.0), ball=(3.1, 0.0), target_side=1)
    for rules in ("2021", "2022"):
        infos, _ = run(gym.make("SSLBlackout/ScoreEmptyGoal-v0", noise=False, rules=rules), start, _dribble_in)
        last = infos[-1]
        assert last["success"] and last["failure"] is None
        assert last["criteria"]["robot_entered_defense_area"] and last["criteria"]["ball_entered_goal"]
        assert last["points"] == 1 + 1 + 1 + 1 - 1  # touch, dribbler, ball in the zone, goal; robot in the zone


def test_early_end_at_the_defense_area():
    start = StartState(robot=(2.8, 0.0, 0.0), ball=(3.1, 0.0), target_side=1)
    infos, _ = run(gym.make("SSLBlackout/ScoreEmptyGoal-v0", noise=False, early_end=True), start, _dribble_in)
    assert infos[-1]["failure"] == FAIL_ROBOT_IN_DEFENSE_AREA
    assert infos[-1]["points"] == 1 + 1 + 1 - 1  # touch, dribbler, the ball ahead in the zone; -1 for the robot


def _kick_backwards(env):
    w = env.unwrapped.world
    return command_to_action(RobotCommand(0.3, 0.0, 0.0, True, 6.5 if w.ball_held else 0.0), env.unwrapped.limits)


def test_the_other_goal_counts_in_2020_and_2022_not_in_2021():
    start = StartState(robot=(-3.0, 0.0, math.pi), ball=(-3.2, 0.0), target_side=1)
    for rules in ("2020", "2022"):
        infos, _ = run(gym.make("SSLBlackout/ScoreEmptyGoal-v0", noise=False, rules=rules), start, _kick_backwards)
        assert infos[-1]["success"] and infos[-1]["points"] == 4
    infos, _ = run(gym.make("SSLBlackout/ScoreEmptyGoal-v0", noise=False, rules="2021"), start, _kick_backwards,
                   max_steps=150)
    last = infos[-1]
    assert not any(i["success"] for i in infos) and last["failure"] is None and len(infos) == 150
    assert last["points"] == 2 and not last["criteria"]["ball_entered_defense_area"]  # only the target's zone counts


def test_defense_zone_penalty_counts_once_per_trial():
    # In, out, in again: -1 once; the trial goes on.
    def policy(env):
        t = env.unwrapped.elapsed
        vx = 1.0 if t < 1.0 else -1.0 if t < 2.0 else 1.0
        return command_to_action(RobotCommand(vx, 0.0, 0.0, False), env.unwrapped.limits)

    start = StartState(robot=(2.5, 0.0, 0.0), ball=(-2.0, 2.0), target_side=1)
    infos, _ = run(make("ScoreEmptyGoal"), start, policy, max_steps=100)
    inside = [infos[k]["criteria"]["robot_entered_defense_area"] for k in range(len(infos))]
    assert inside[-1] and not inside[0]
    assert all(i["failure"] is None for i in infos) and len(infos) == 100
    assert infos[-1]["points"] == -1 and sum(i["reward_points"] for i in infos) == -1.0


def test_grab_ball_ignores_defense_areas():
    start = StartState(robot=(2.5, 0.0, 0.0), ball=(-2.0, 2.0), target_side=1)
    infos, _ = run(make("GrabBall"), start, constant(1.0), max_steps=40)
    assert all(i["failure"] is None and i["points"] == 0 for i in infos)


# --- ScoreDefendedGoal ----------------------------------------------------------------------------------------
def test_score_defended_goal_by_kick_succeeds():
    start = StartState(robot=(1.5, -0.5, 0.0), ball=(2.0, -0.3), target_side=1, defenders=((4.2, 0.15, math.pi),))
    infos, _ = run(gym.make("SSLBlackout/ScoreDefendedGoal-v0", noise=False, rules="2021"), start, scripted)
    last = infos[-1]
    assert last["success"] and last["points"] == 4
    assert any(i["kicked"] for i in infos)


def test_defended_goal_not_by_kick():
    # Push the ball without the dribbler and brake before the defense area: it rolls into the goal unkicked.
    start = StartState(robot=(2.0, 0.3, 0.0), ball=(2.4, 0.3), target_side=1, defenders=((4.3, -0.3, math.pi),))

    def policy(env):
        w = env.unwrapped.world
        return command_to_action(RobotCommand(1.5 if w.robot_x < 2.6 else 0.0, 0.0, 0.0, False), env.unwrapped.limits)

    infos, _ = run(gym.make("SSLBlackout/ScoreDefendedGoal-v0", noise=False, rules="2021"), start, policy)
    last = infos[-1]
    assert last["failure"] == FAIL_GOAL_NOT_KICKED and not last["success"]  # 2021: the goal needs a flat kick
    assert not any(i["kicked"] for i in infos)
    assert last["points"] == 2  # touch + ball in the defense area; no goal point
    infos, _ = run(gym.make("SSLBlackout/ScoreDefendedGoal-v0", noise=False, rules="2020"), start, policy)
    assert infos[-1]["success"] and infos[-1]["points"] == 3  # 2020: any goal counts
    assert gym.make("SSLBlackout/ScoreDefendedGoal-v0").unwrapped.rules.edition == "2020"  # Division B's default
    with pytest.raises(ValueError, match="the 2022 rules have no score_defended_goal stage"):
        gym.make("SSLBlackout/ScoreDefendedGoal-v0", rules="2022")
    with pytest.raises(ValueError, match="unknown rules edition"):
        gym.make("SSLBlackout/GrabBall-v0", rules="2019")


def test_defender_blocks_a_straight_kick():
    # Kick straight at the defender standing in the middle of the goal mouth: it bounces off, no goal.
    start = StartState(robot=(2.5, 0.0, 0.0), ball=(2.75, 0.0), target_side=1, defenders=((4.3, 0.0, math.pi),))

    def policy(env):
        w = env.unwrapped.world
        return command_to_action(RobotCommand(0.3, 0.0, 0.0, True, 6.5 if w.ball_held else 0.0), env.unwrapped.limits)

    infos, _ = run(make("ScoreDefendedGoal"), start, policy, max_steps=60)
    assert any(i["kicked"] for i in infos)
    assert not any(i["success"] for i in infos)


@pytest.mark.parametrize("field", ["division_b", "challenge_2021"])
@pytest.mark.parametrize("env_id", list(ssl_blackout_env.ENV_IDS))
def test_scripted_controller_mostly_succeeds_on_random_starts(env_id, field):
    env = gym.make(env_id, field=field)
    wins = 0
    for seed in range(8):
        env.reset(seed=seed)
        for _ in range(1800):
            obs, reward, terminated, truncated, info = env.step(scripted(env))
            if terminated or truncated:
                break
        wins += info["success"]
    # the demo's simple controller aims past the defender less well in the half field's narrower goal
    assert wins >= (5 if field == "challenge_2021" and "Defended" in env_id else 6)
