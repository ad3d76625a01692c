"""Percept: one detected or remembered object, in the robot frame. Produced alike by the simulator's ideal
sensor (state mode), by the vision pipeline (perception mode) and on the robot."""

from __future__ import annotations

import math
from dataclasses import dataclass, field, replace
from enum import IntEnum

import numpy as np


class ObjectClass(IntEnum):
    """Detector classes, in the order of the SSL dataset's ``classes.txt``."""

    ROBOT = 0
    BALL = 1
    GOAL = 2


class Polar:
    """``distance`` and ``bearing`` of anything with ``x`` and ``y`` in the robot frame (m)."""

    __slots__ = ()
    x: float
    y: float

    @property
    def distance(self) -> float:
        return math.hypot(self.x, self.y)

    @property
    def bearing(self) -> float:
        """Angle from the robot's forward axis, radians, positive to the left."""
        return math.atan2(self.y, self.x)


@dataclass(frozen=True)
class Percept(Polar):
    """An object relative to the robot: x forward, y left (metres), with a 2x2 position covariance.

    ``visible`` is True when the object was measured in the current frame; otherwise the position is an
    estimate carried along by odometry and ``age`` says how long ago (s) it was last measured.
    """

    x: float
    y: float
    cov: np.ndarray = field(default_factory=lambda: np.eye(2) * 1e-4)
    visible: bool = True
    age: float = 0.0
    confidence: float = 1.0

    def __post_init__(self) -> None:
        cov = np.asarray(self.cov, dtype=float)
        if cov.shape != (2, 2):
            raise ValueError(f"Percept.cov must be 2x2, got shape {cov.shape}")
        if not (math.isfinite(self.x) and math.isfinite(self.y)):
            raise ValueError(f"Percept position must be finite, got ({self.x}, {self.y})")
        object.__setattr__(self, "cov", cov)

    @property
    def xy(self) -> np.ndarray:
        return np.array([self.x, self.y])

    @property
    def sigma(self) -> float:
        """Largest position standard deviation (m)."""
        return float(math.sqrt(max(np.linalg.eigvalsh(self.cov)[-1], 0.0)))

    def moved(self, **changes) -> "Percept":
        return replace(self, **changes)
