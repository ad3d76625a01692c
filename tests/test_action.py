import math

import numpy as np
import pytest

from perception.action import CommandLimits, RobotCommand, action_to_command, command_to_action, validate_action


def test_action_scaling_and_clipping():
    lim = CommandLimits(max_speed=2.0, max_angular_speed=4.0, max_kick_speed=6.5)
    cmd = action_to_command(np.array([0.5, 0.0, -0.25, 1.0, 0.5]), lim)
    assert (cmd.vx, cmd.vy, cmd.omega, cmd.dribbler) == (1.0, 0.0, -1.0, True)
    assert math.isclose(cmd.kick_speed, 3.25)
    cmd = action_to_command(np.array([3.0, 3.0, 9.0, -1.0, -1.0]), lim)
    assert math.isclose(math.hypot(cmd.vx, cmd.vy), 2.0) and cmd.omega == 4.0
    assert not cmd.dribbler and cmd.kick_speed == 0.0
    back = action_to_command(command_to_action(RobotCommand(0.3, -0.2, 1.0, True, 2.0), lim), lim)
    assert np.allclose([back.vx, back.vy, back.omega, back.kick_speed], [0.3, -0.2, 1.0, 2.0], atol=1e-6)


def test_bad_actions_and_limits_are_refused():
    with pytest.raises(ValueError, match="non-finite.*vy"):
        validate_action(np.array([0.0, np.nan, 0.0, 0.0, 0.0]))
    with pytest.raises(ValueError, match="shape"):
        validate_action(np.zeros(4))
    with pytest.raises(ValueError, match="rule limit"):
        CommandLimits(max_kick_speed=8.0)
    with pytest.raises(ValueError, match="non-finite"):
        RobotCommand(vx=float("inf")).clamped(CommandLimits())
