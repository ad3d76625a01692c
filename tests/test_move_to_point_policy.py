"""The scripted MoveToPoint policy: it drives by the observation's pose belief to the target it is told (in
the attack frame, so a target goal at -x flips it), stops there and stays still until the rules end the
trial; without a pose it looks for the goal and explores."""

from __future__ import annotations

import math

import gymnasium as gym
import numpy as np
import pytest

import ssl_blackout_env  # noqa: F401
from perception import observation as layout
from perception.field import FieldGeometry
from perception.pose_belief import PoseBelief, PoseHypothesis
from policies.scripted import MoveState, MoveToPointPolicy, ScriptedParams, ScriptedPolicy, make_scripted_policy
from ssl_blackout_env.tasks import StartState
from ssl_blackout_env.tasks.move_to_point import PARKED_BALL

# A 6 x 4 m field with a 0.7 m goal: the half field's goal and distances on its positive half.
FIELD = FieldGeometry(name="lab", length=6.0, width=4.0, goal_width=0.7, defense_width=2.0, defense_depth=0.8)


def run(start, seed=0, **env_kw):
    """A trial with the oracle's pose (the driving and stopping are under test, not the localiser)."""
    env = gym.make("SSLBlackout/MoveToPoint-v0", field=FIELD, obs_options={"pose": "truth"}, **env_kw)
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


def test_without_a_pose_it_looks_then_explores_and_drives_once_the_pose_is_known():
    """No hypothesis and no goal in a full turn: a star leg out; a known belief: drive to the target."""
    p = ScriptedParams(field=FIELD)
    policy = MoveToPointPolicy(p)
    dt = 1 / 30
    omega = p.move.look_omega
    states = []
    for i in range(int(math.ceil(p.search.search_turn / (omega * dt))) + 3):
        policy(layout.encode({}, layout.Proprioception(omega=omega, time_left=60.0 - i * dt, target=(1.0, 1.0))))
        states.append(policy.state)
    assert states[0] is MoveState.LOOK and states[-1] is MoveState.EXPLORE
    belief = PoseBelief((PoseHypothesis(0.0, 0.0, 0.0, np.diag([1e-4, 1e-4, 1e-4])),), known=True)
    action = policy(layout.encode({}, layout.Proprioception(time_left=50.0, target=(1.0, 1.0)), belief))
    assert policy.state is MoveState.DRIVE and action[0] > 0 and action[1] > 0  # towards (1, 1)


def test_the_settle_judges_the_pose_averaged_over_its_watch():
    """Standing at the target while the belief jumps 8 cm either side of it: the mean over the watch is the
    target, so the policy is done without a correction (the pose of the moment is 8 cm off, beyond
    ``correct_distance``); with the belief 8 cm off throughout it drives the 8 cm by the odometry."""
    p = ScriptedParams(field=FIELD)
    target = (1.0, 0.5)

    def settle(offsets):
        policy = MoveToPointPolicy(p)
        t = 60.0
        steps = int((p.move.look_known_time + 0.2) * 30) + int(p.move.settle_time * 30) + 10
        for i in range(steps):
            t -= 1 / 30
            dx = 0.0 if policy.state is not MoveState.SETTLE else offsets[i % len(offsets)]
            belief = PoseBelief((PoseHypothesis(target[0] + dx, target[1], 0.0, np.diag([1e-4, 1e-4, 1e-4])),), known=True)
            policy(layout.encode({}, layout.Proprioception(time_left=t, target=target), belief))
        return policy

    jumping = settle([0.08, -0.08])
    assert jumping.state is MoveState.DONE and jumping.info["corrections"] == 0
    off = settle([0.08])
    assert off.info["corrections"] == 1
