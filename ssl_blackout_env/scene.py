"""A snapshot of the simulated world for renderers and sensors: what is where, nothing about physics."""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from perception.field import BALL, DIVISION_B, ROBOT, BallSpec, FieldGeometry, RobotSpec


@dataclass(frozen=True)
class Scene:
    """Field-frame poses: ``ego`` = (x, y, theta) of the robot carrying the camera, ``ball`` = (x, y, z)
    of the ball centre, ``robots`` = (x, y, theta) of every other robot, ``target_side`` = +1 or -1;
    ``ball_in_play`` False: no ball on the field (MoveToPoint); ``target``: the (x, y) a MoveToPoint robot
    must reach, or None."""

    ego: np.ndarray
    ball: np.ndarray
    robots: tuple[np.ndarray, ...] = ()
    target_side: int = 1
    field: FieldGeometry = DIVISION_B
    ball_spec: BallSpec = BALL
    robot_spec: RobotSpec = ROBOT
    ball_in_play: bool = True
    target: np.ndarray | None = None
