"""The scripted MoveToPoint policy: it localises from the goal, drives to the target it is told (in the
attack frame, so a target goal at -x flips it), stops there and stays still until the rules end the trial."""

from __future__ import annotations

import math

import gymnasium as gym
import numpy as np
import pytest

import ssl_blackout_env  # noqa: F401
from perception import observation as layout
from perception.field import FieldGeometry
from policies.scripted import MoveState, MoveToPointPolicy, ScriptedParams, ScriptedPolicy, make_scripted_policy
from ssl_blackout_env.tasks import StartState
from ssl_blackout_env.tasks.move_to_point import PARKED_BALL

# A 6 x 4 m field with a 0.7 m goal: the half field's goal and distances on its positive half.
FIELD = FieldGeometry(name="lab", length=6.0, width=4.0, goal_width=0.7, defense_width=2.0, defense_depth=0.8)


def run(start, seed=0, **env_kw):
    env = gym.make("SSLBlackout/MoveToPoint-v0", field=FIELD, **env_kw)
    policy = make_scripted_policy("move_to_point", ScriptedParams(field=FIELD))
    obs, _ = env.reset(seed=seed, options={"start": start})
    policy.reset()
    states = []
    while True:
        obs, _, terminated, truncated, info = env.step(policy(obs))
        states.append(policy.state)
        if terminated or truncated:
            return info, states, policy


@pytest.mark.parametrize("robot, target, side, noise, tolerance", [
    ((0.5, 1.5, 1.6), (2.0, -1.0), 1, True, 0.1),       # the example scenario p1
    ((2.4, -1.2, -2.5), (0.6, 0.8), 1, False, 0.03),    # exact sensing: only the control's own error
    ((-1.0, 0.3, 0.0), (-2.2, 1.0), -1, False, 0.03),   # target goal at -x: the observation gives (2.2, -1.0)
])
def test_reaches_the_target_and_stands_still(robot, target, side, noise, tolerance):
    info, states, policy = run(StartState(robot=robot, ball=PARKED_BALL, target_side=side, target=target), noise=noise)
    assert info["end"] == "still" and info["success"] and info["distance"] < tolerance
    assert states[-1] is MoveState.DONE and MoveState.DRIVE in states
    # Once done it stays done (the rules' 10 s of standing still began while it settled at the target).
    first_done = states.index(MoveState.DONE)
    assert all(s is MoveState.DONE for s in states[first_done:]) and states[first_done - 1] is MoveState.SETTLE


def test_without_a_target_it_stays_still_and_the_ball_machine_refuses_the_task():
    policy = MoveToPointPolicy(ScriptedParams(field=FIELD))
    obs = layout.encode({}, layout.Proprioception(time_left=60.0))
    assert np.array_equal(policy(obs)[:3], np.zeros(3, np.float32)) and policy.info["target"] is None
    with pytest.raises(ValueError, match="move_to_point"):
        ScriptedPolicy("move_to_point", ScriptedParams(field=FIELD))
    with pytest.raises(ValueError, match="ScriptedParams"):
        MoveToPointPolicy(object())


def test_a_goal_out_of_sight_is_found_by_exploring():
    # 4.7 m from the goal, facing away: nothing to see before driving closer.
    far = FieldGeometry(name="far", length=9.0, width=6.0, goal_width=1.0)
    env = gym.make("SSLBlackout/MoveToPoint-v0", field=far)
    policy = make_scripted_policy("move_to_point", ScriptedParams(field=far))
    obs, _ = env.reset(seed=1, options={"start": StartState(robot=(-0.2, 0.0, math.pi), ball=PARKED_BALL,
                                                            target=(1.0, 1.0))})
    policy.reset()
    seen = set()
    for _ in range(1800):
        obs, _, terminated, truncated, info = env.step(policy(obs))
        seen.add(policy.state)
        if terminated or truncated:
            break
    assert MoveState.EXPLORE in seen and MoveState.DRIVE in seen and info["distance"] < 0.3
