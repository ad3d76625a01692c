"""Dead-reckoning memory: keeps the last estimate of each observation slot in the robot frame, moving it
with the robot's odometry while the object is out of view. numpy only.

The state mode uses it directly behind the ideal sensor; the vision pipeline's tracker builds on the
same odometry convention (``OdometryDelta``)."""

from __future__ import annotations

import math
from dataclasses import dataclass
from typing import Mapping

import numpy as np

from perception.observation import SLOTS
from perception.percept import Percept


@dataclass(frozen=True)
class OdometryDelta:
    """Robot motion since the previous frame, expressed in the previous robot frame (m, m, rad)."""

    dx: float = 0.0
    dy: float = 0.0
    dtheta: float = 0.0

    @staticmethod
    def between(pose_prev: np.ndarray, pose_now: np.ndarray) -> "OdometryDelta":
        """Delta between two odometry poses (x, y, theta) given in one fixed (odometry) frame."""
        x0, y0, t0 = (float(v) for v in pose_prev)
        x1, y1, t1 = (float(v) for v in pose_now)
        c, s = math.cos(t0), math.sin(t0)
        dx, dy = x1 - x0, y1 - y0
        dth = math.atan2(math.sin(t1 - t0), math.cos(t1 - t0))
        return OdometryDelta(c * dx + s * dy, -s * dx + c * dy, dth)

    def transform(self, xy: np.ndarray) -> np.ndarray:
        """Points (..., 2) in the previous robot frame -> the current robot frame."""
        c, s = math.cos(self.dtheta), math.sin(self.dtheta)
        px = xy[..., 0] - self.dx
        py = xy[..., 1] - self.dy
        return np.stack([c * px + s * py, -s * px + c * py], axis=-1)

    def rotation(self) -> np.ndarray:
        """Rotation taking previous-frame vectors into the current frame (2, 2)."""
        c, s = math.cos(self.dtheta), math.sin(self.dtheta)
        return np.array([[c, s], [-s, c]])


@dataclass(frozen=True)
class MemoryConfig:
    """Growth of the position uncertainty of remembered objects."""

    drift_per_metre: float = 0.05
    """Odometry drift: std (m) added per metre travelled, also per radian turned times the distance."""
    random_walk: float = 0.0
    """Process noise std (m / sqrt(s)) for objects that may move."""

    def __post_init__(self) -> None:
        if not (self.drift_per_metre >= 0 and self.random_walk >= 0):
            raise ValueError("MemoryConfig values must be non-negative")


class OdometryMemory:
    """Last estimate per slot; measured slots are replaced, others carried by odometry and aged."""

    def __init__(self, config: MemoryConfig | None = None) -> None:
        self.config = config or MemoryConfig()
        self._items: dict[str, Percept] = {}

    def reset(self) -> None:
        self._items.clear()

    def update(self, measurements: Mapping[str, Percept], odom: OdometryDelta, dt: float) -> dict[str, Percept]:
        """Advance by one frame: ``measurements`` holds the slots measured now (visible)."""
        travel = math.hypot(odom.dx, odom.dy)
        rot = odom.rotation()
        out: dict[str, Percept] = {}
        for slot in SLOTS:
            m = measurements.get(slot)
            if m is not None:
                out[slot] = m.moved(visible=True, age=0.0)
                continue
            old = self._items.get(slot)
            if old is None:
                continue
            xy = odom.transform(old.xy)
            grow = (self.config.drift_per_metre * (travel + abs(odom.dtheta) * old.distance)) ** 2
            grow += self.config.random_walk**2 * dt
            cov = rot @ old.cov @ rot.T + np.eye(2) * grow
            out[slot] = old.moved(x=float(xy[0]), y=float(xy[1]), cov=cov, visible=False, age=old.age + dt)
        self._items = out
        return dict(out)
