"""The action vector and the robot command it stands for; shared by the simulator and the robot runner.
numpy only.

Action: ``Box(-1, 1, (5,), float32)``

| index | meaning                         | scaling                                         |
|-------|---------------------------------|-------------------------------------------------|
| 0     | vx, forward velocity            | x ``max_speed`` (m/s), robot frame              |
| 1     | vy, leftward velocity           | x ``max_speed`` (m/s); (vx, vy) is then clipped to a norm of ``max_speed`` |
| 2     | angular velocity (CCW)          | x ``max_angular_speed`` (rad/s)                 |
| 3     | dribbler                        | > 0: on                                         |
| 4     | kick                            | > 0: flat kick at that fraction of ``max_kick_speed`` |

Values outside [-1, 1] are clipped; non-finite values raise ``ValueError``.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np

ACTION_SIZE = 5
ACTION_NAMES = ("vx", "vy", "omega", "dribbler", "kick")
RULE_MAX_KICK_SPEED = 6.5


@dataclass(frozen=True)
class CommandLimits:
    """Limits that scale actions into commands (also enforced by the robot link before sending)."""

    max_speed: float = 2.5
    max_angular_speed: float = 6.0
    max_kick_speed: float = RULE_MAX_KICK_SPEED

    def __post_init__(self) -> None:
        for name in ("max_speed", "max_angular_speed", "max_kick_speed"):
            v = getattr(self, name)
            if not (isinstance(v, (int, float)) and math.isfinite(v) and v > 0):
                raise ValueError(f"CommandLimits.{name} must be a positive finite number, got {v!r}")
        if self.max_kick_speed > RULE_MAX_KICK_SPEED:
            raise ValueError(f"CommandLimits.max_kick_speed {self.max_kick_speed} exceeds the rule limit of 6.5 m/s")


@dataclass(frozen=True)
class RobotCommand:
    """Velocities in the robot frame (m/s, rad/s), dribbler on/off, kick speed (m/s, 0 = no kick)."""

    vx: float = 0.0
    vy: float = 0.0
    omega: float = 0.0
    dribbler: bool = False
    kick_speed: float = 0.0

    def clamped(self, limits: CommandLimits) -> "RobotCommand":
        """The same command within ``limits`` (speed norm, angular speed, kick speed); non-finite raises."""
        values = (self.vx, self.vy, self.omega, self.kick_speed)
        if not all(math.isfinite(v) for v in values):
            raise ValueError(f"robot command has non-finite values: {self}")
        speed = math.hypot(self.vx, self.vy)
        scale = min(1.0, limits.max_speed / speed) if speed > 0 else 1.0
        omega = min(max(self.omega, -limits.max_angular_speed), limits.max_angular_speed)
        kick = min(max(self.kick_speed, 0.0), limits.max_kick_speed)
        return RobotCommand(self.vx * scale, self.vy * scale, omega, bool(self.dribbler), kick)


STOP = RobotCommand()


def validate_action(action: np.ndarray) -> np.ndarray:
    """Shape- and finiteness-checked float64 copy of an action, clipped to [-1, 1]."""
    a = np.asarray(action, dtype=np.float64)
    if a.shape != (ACTION_SIZE,):
        raise ValueError(f"action must have shape ({ACTION_SIZE},) = {ACTION_NAMES}, got {a.shape}")
    if not np.all(np.isfinite(a)):
        bad = [ACTION_NAMES[i] for i in np.flatnonzero(~np.isfinite(a))]
        raise ValueError(f"action has non-finite values in {bad}: {a.tolist()}")
    return np.clip(a, -1.0, 1.0)


def action_to_command(action: np.ndarray, limits: CommandLimits) -> RobotCommand:
    a = validate_action(action)
    cmd = RobotCommand(
        vx=float(a[0] * limits.max_speed),
        vy=float(a[1] * limits.max_speed),
        omega=float(a[2] * limits.max_angular_speed),
        dribbler=bool(a[3] > 0),
        kick_speed=float(max(a[4], 0.0) * limits.max_kick_speed),
    )
    return cmd.clamped(limits)


def command_to_action(cmd: RobotCommand, limits: CommandLimits) -> np.ndarray:
    """Inverse of ``action_to_command`` (for scripted policies that think in commands)."""
    c = cmd.clamped(limits)
    return np.array(
        [
            c.vx / limits.max_speed,
            c.vy / limits.max_speed,
            c.omega / limits.max_angular_speed,
            1.0 if c.dribbler else -1.0,
            c.kick_speed / limits.max_kick_speed if c.kick_speed > 0 else -1.0,
        ],
        dtype=np.float32,
    )
