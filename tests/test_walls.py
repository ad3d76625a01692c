"""The scripted ball policies at the walls (the rules let robot and ball go anywhere within them): a ball
against a wall is approached from a side the robot can reach, taken out of a corner along the diagonal,
dragged out backwards before the carry turns about it, and an exploration waypoint behind a wall is given up.
"""

from __future__ import annotations

import math

import gymnasium as gym
import numpy as np
import pytest

import ssl_blackout_env  # noqa: F401  (registers the env ids)
from perception.field import CHALLENGE_2021, DIVISION_B, ROBOT
from perception.observation import Proprioception, SlotView, encode
from perception.percept import Percept
from perception.pose_belief import PoseBelief, PoseHypothesis
from policies.scripted import ScriptedParams, State, make_scripted_policy
from policies.scripted.geometry import Pose2D, wall_clearance
from ssl_blackout_env.tasks import StartState

F = DIVISION_B
RB = 0.0215
WALL_X = F.half_length + F.boundary_width  # inner faces of the boundary wall
WALL_Y = F.half_width + F.boundary_width


def _obs(pose: Pose2D, ball_attack=None, sensor=False, time_left=60.0, vx=0.0):
    """The target goal's points (and the ball) seen from ``pose``, exact, and ``pose`` as the localiser's
    belief (known, 1 cm)."""
    g = F.goal_width / 2
    pts = {"goal_centre": (F.half_length, 0.0), "goal_post_left": (F.half_length, g),
           "goal_post_right": (F.half_length, -g)}
    if ball_attack is not None:
        pts["ball"] = ball_attack
    percepts = {k: Percept(*pose.to_local(v), cov=np.eye(2) * 1e-6) for k, v in pts.items()}
    belief = PoseBelief((PoseHypothesis(pose.x, pose.y, pose.theta, np.diag([5e-5, 5e-5, 1e-4])),), known=True)
    return encode(percepts, Proprioception(vx=vx, ball_sensor=sensor, time_left=time_left), belief)


def _localised(task: str, pose: Pose2D, ball_attack=None):
    policy = make_scripted_policy(task, ScriptedParams(field=F))
    for i in range(10):
        policy(_obs(pose, ball_attack, time_left=60.0 - i / 30))
    assert policy.snapshot.pose is not None
    return policy


def _capture_direction(policy, pose: Pose2D, ball_attack) -> np.ndarray:
    """The attack-frame direction the approach plan takes the ball from (the direct one if no plan)."""
    local = pose.to_local(ball_attack)
    slot = SlotView(True, True, float(local[0]), float(local[1]), 0.0, 0.01)
    choice = policy._approach._approach_direction({"ball": slot})
    if choice is None:
        d = np.asarray(ball_attack) - (pose.x, pose.y)
        return d / np.hypot(*d)
    u_local = choice[0]
    c, s = math.cos(pose.theta), math.sin(pose.theta)
    return np.array([c * u_local[0] - s * u_local[1], s * u_local[0] + c * u_local[1]])


@pytest.mark.parametrize("task", ["grab_ball", "empty_goal"])
def test_a_ball_against_a_side_wall_is_taken_from_the_field_side(task):
    pose = Pose2D(3.0, WALL_Y - 0.5, 0.0)  # beside the wall, looking along it
    ball = (3.8, WALL_Y - RB)
    policy = _localised(task, pose, ball)
    offset = policy.params.ball_offset
    direct = np.asarray(ball) - (pose.x, pose.y)
    direct /= np.hypot(*direct)
    assert wall_clearance(F, np.asarray(ball) - direct * offset, ROBOT.radius) < 0  # the direct way is blocked
    u = _capture_direction(policy, pose, ball)
    assert wall_clearance(F, np.asarray(ball) - u * offset, ROBOT.radius) >= 0.005
    assert u[1] > 0.6  # more nearly facing the wall


def test_a_ball_in_a_corner_is_taken_along_the_diagonal():
    pose = Pose2D(3.0, 1.5, 0.5)
    ball = (WALL_X - RB, WALL_Y - RB)
    policy = _localised("grab_ball", pose, ball)
    u = _capture_direction(policy, pose, ball)
    assert abs(math.atan2(u[1], u[0]) - math.radians(45.0)) <= math.radians(15.0)
    spot = np.asarray(ball) - u * policy.params.ball_offset
    assert wall_clearance(F, spot, ROBOT.radius) > -0.01  # the flat front lets it nearly fit


def test_a_ball_taken_at_a_wall_is_dragged_out_backwards_before_the_carry_turns():
    # Localised facing the side wall with the ball on the dribbler against it.
    offset = ScriptedParams(field=F).ball_offset
    pose = Pose2D(3.5, WALL_Y - RB - offset, math.pi / 2)
    policy = _localised("empty_goal", pose)
    policy._go(State.CARRY, "test")
    action = policy(_obs(pose, sensor=True, time_left=59.0))
    assert action[0] < -0.1 and action[3] > 0 and abs(action[2]) < 1e-6  # straight back, dribbler on
    # Well inside the field the carry goes for the goal at once.
    inside = Pose2D(2.0, 0.5, math.pi / 2)
    policy = _localised("empty_goal", inside)
    policy._go(State.CARRY, "test")
    action = policy(_obs(inside, sensor=True, time_left=59.0))
    assert not (action[0] < -0.1 and abs(action[2]) < 1e-6)


def test_an_exploration_waypoint_behind_a_wall_is_given_up():
    policy = make_scripted_policy("grab_ball", ScriptedParams(field=F))
    policy(encode({}, Proprioception(time_left=60.0)))
    policy._go(State.EXPLORE, "test")
    states = []
    for i in range(1, 40):  # the odometry says the robot does not move, whatever it is told
        policy(encode({}, Proprioception(time_left=60.0 - i / 30)))
        states.append(policy.state)
    blocked = policy.params.search.blocked_time
    assert all(s is State.EXPLORE for s in states[: int(blocked * 30) - 1])
    assert State.SEARCH in states


def _hand_placed(task: str, name: str):
    """Hand-placed starts on the 2021 half field (its rules: the trial goes on past the lines): the ball
    touching the side wall, in the goal-side corner, or in a corner behind the halfway line. The pose is
    the oracle's (the wall behaviour, not the localiser, is under test)."""
    corners = CHALLENGE_2021.boundary()
    (x0, y0), (x1, y1) = corners.min(axis=0), corners.max(axis=0)
    ball = {"side_wall": (1.5, y1 - RB - 0.001), "corner": (x1 - RB - 0.001, y1 - RB - 0.001),
            "corner_back": (x0 + RB + 0.001, y0 + RB + 0.001)}[name]
    ids = {"grab_ball": "SSLBlackout/GrabBall-v0", "empty_goal": "SSLBlackout/ScoreEmptyGoal-v0"}
    env = gym.make(ids[task], field="challenge_2021", obs_options={"pose": "truth"})
    policy = make_scripted_policy(task, ScriptedParams(field=CHALLENGE_2021))
    obs, _ = env.reset(seed=0, options={"start": StartState(robot=(1.0, 0.0, 0.0), ball=ball)})
    policy.reset()
    for _ in range(1800):
        obs, _, terminated, truncated, info = env.step(policy(obs))
        if terminated or truncated:
            break
    return info


@pytest.mark.parametrize("task, name", [("grab_ball", "side_wall"), ("grab_ball", "corner"),
                                        ("empty_goal", "corner"), ("empty_goal", "corner_back")])
def test_hand_placed_balls_at_the_walls_are_recovered(task, name):
    info = _hand_placed(task, name)
    assert info["success"] and info["points"] == info["max_points"] and info["elapsed"] < 20.0
