"""Exploration with a known pose (the coverage grid of places looked at), the detour round a defense area and
the kick without a pose."""

from __future__ import annotations

import math

import gymnasium as gym
import numpy as np
import pytest

import ssl_blackout_env  # noqa: F401  (registers the env ids)
from perception.field import DIVISION_B
from perception.observation import Proprioception, encode
from perception.percept import Percept
from perception.pose_belief import PoseBelief, PoseHypothesis
from policies.benchmark import ENV_IDS
from policies.scripted import ScriptedParams, State, make_scripted_policy
from policies.scripted.geometry import Pose2D, defense_rects, detour, segment_hits_rect
from policies.scripted.search import Coverage
from ssl_blackout_env.tasks import StartState

F = DIVISION_B


def _known(pose: Pose2D) -> PoseBelief:
    return PoseBelief((PoseHypothesis(pose.x, pose.y, pose.theta, np.diag([5e-5, 5e-5, 1e-4])),), known=True)


def test_coverage_marks_the_view_cone_and_finds_the_nearest_unseen_cell():
    cov = Coverage(F, 0.5, 2.8, math.radians(53.0), excluded=defense_rects(F, 0.0))
    total = cov.unseen
    pose = Pose2D(0.0, 0.0, 0.0)
    cov.mark(pose)
    assert cov.is_seen(1.5, 0.0) and cov.is_seen(2.5, 0.0) and not cov.is_seen(-1.5, 0.0)
    assert cov.unseen < total
    q = cov.nearest_unseen(0.0, 0.0)
    assert q is not None and math.hypot(*q) < 0.8  # the robot's own cell and its neighbours behind
    assert cov.is_seen(4.0, 0.0) and cov.is_seen(-4.0, 0.5)  # the defense areas count as looked at
    assert not cov.is_seen(4.0, 1.5)
    cov.mark_point(-1.5, 0.0)
    assert cov.is_seen(-1.5, 0.0)
    cov.clear()
    assert cov.unseen == total


def test_segment_hits_rect_is_exact():
    rect = (0.0, 1.0, 0.0, 1.0)
    assert segment_hits_rect((-1.0, 0.5), (2.0, 0.5), rect)
    assert segment_hits_rect((-1.0, -0.9), (0.9, 1.0), rect)  # clips the corner region
    assert not segment_hits_rect((-1.0, 0.0), (0.0, -1.0), rect)  # passes the corner outside
    assert not segment_hits_rect((-1.0, 2.0), (2.0, 2.0), rect)
    assert segment_hits_rect((0.5, 0.5), (0.6, 0.6), rect)  # inside


def test_the_detour_round_an_area_goes_on_from_a_reached_corner():
    rect = (-4.65, -3.35, -1.15, 1.15)  # the own defense area, grown
    corners = [(-4.66, -1.3), (-4.66, 1.3), (-3.2, -1.3), (-3.2, 1.3)]
    goal = (-4.0, -1.6)  # beside the area on the far side
    assert detour((-2.0, 1.3), goal, rect, corners) == (-3.2, -1.3)  # one corner is the shortest way
    assert detour((-3.8, 1.6), goal, rect, corners) == (-3.2, 1.3)  # two corners, the field side first
    assert detour((-3.2, 1.3), goal, rect, corners) == (-3.2, -1.3)  # from that corner: on to the next
    assert detour((-3.2, -1.3), goal, rect, corners) is None  # in sight: straight on


def test_localised_exploration_sweeps_towards_places_not_yet_looked_at():
    """A known pose in the middle of the field, nothing in view: after the first turn the robot drives off
    towards an unseen cell and marks what it passes."""
    p = ScriptedParams(field=F)
    policy = make_scripted_policy("grab_ball", p)
    pose = Pose2D(0.0, 0.0, 0.0)
    dt = 1 / 30
    for i in range(120):  # the odometry reports the commanded turn; the pose follows it
        policy(encode({}, Proprioception(omega=p.search.search_omega, time_left=60 - i * dt), _known(pose)))
        pose = Pose2D(0.0, 0.0, pose.theta + p.search.search_omega * dt)
        if policy.state is State.EXPLORE:
            break
    assert policy.state is State.EXPLORE
    cov = policy._search.coverage
    seen_before = cov.unseen
    action = policy(encode({}, Proprioception(time_left=50.0), _known(pose)))
    assert math.hypot(action[0], action[1]) > 0.1  # drives
    assert cov.unseen <= seen_before


def test_exploration_on_division_b_finds_a_far_ball():
    """The ball 6 m away behind the robot on Division B (the oracle's pose): found and grabbed within 20 s."""
    env = gym.make(ENV_IDS["grab_ball"], field="division_b", rules="2020", obs_options={"pose": "truth"})
    policy = make_scripted_policy("grab_ball", ScriptedParams(field=F))
    obs, _ = env.reset(seed=0, options={"start": StartState(robot=(2.5, 1.5, 0.0), ball=(-3.5, -2.0))})
    policy.reset()
    states = set()
    for _ in range(1800):
        obs, _, terminated, truncated, info = env.step(policy(obs))
        states.add(policy.state)
        if terminated or truncated:
            break
    assert info["success"] and info["elapsed"] < 20.0 and State.EXPLORE in states


def test_without_a_pose_the_seen_goal_is_kicked_at_once_aimed_and_near():
    p = ScriptedParams(field=F)
    policy = make_scripted_policy("empty_goal", p)
    g = F.goal_width / 2
    d = p.carry.raw_stop_distance + p.ball_offset
    goal = {"goal_centre": (d, 0.0), "goal_post_left": (d, g), "goal_post_right": (d, -g)}
    percepts = {k: Percept(x, y, cov=np.eye(2) * 1e-4) for k, (x, y) in goal.items()}
    percepts["ball"] = Percept(p.ball_offset, 0.0, cov=np.eye(2) * 1e-4, visible=False, age=0.1)
    kicked = False
    for i in range(30):
        action = policy(encode(percepts, Proprioception(ball_sensor=True, time_left=60 - i / 30)))
        if action[4] > 0:
            kicked = True
            break
    assert kicked and policy.state is State.KICK and policy.snapshot.pose is None


@pytest.mark.parametrize("seed", [0, 1])
def test_a_known_pose_keeps_the_exploring_robot_inside_the_walls(seed):
    env = gym.make(ENV_IDS["grab_ball"], field="division_b", rules="2020", obs_options={"pose": "truth"})
    policy = make_scripted_policy("grab_ball", ScriptedParams(field=F))
    obs, _ = env.reset(seed=seed, options={"start": StartState(robot=(0.0, 0.0, 0.0), ball=(4.3, 2.8))})
    policy.reset()
    w = env.unwrapped.world
    worst = math.inf
    for _ in range(1800):
        obs, _, terminated, truncated, info = env.step(policy(obs))
        if policy.state is State.EXPLORE:
            worst = min(worst, F.half_length + F.boundary_width - abs(w.robot_x),
                        F.half_width + F.boundary_width - abs(w.robot_y))
        if terminated or truncated:
            break
    assert info["success"] and worst > 0.2
