"""What one frame tells the self-localiser about the field: white field-line points and goals (robot frame).

Produced alike by the field-line percept and the detector pipeline on a camera frame (perception mode, the
robot) and by the simulator's ideal sensor (state mode), and consumed by ``perception.self_localiser``.
Robot frame: x forward, y left, metres, origin on the floor below the robot centre. numpy only.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from perception.tracker import GoalMeasurement


@dataclass(frozen=True)
class LinePoints:
    """Points on the white field lines seen in one frame, on the floor in the robot frame.

    ``xy``: (N, 2) positions (m); ``cov``: (N, 2, 2) their position covariances (m^2), from the ground-plane
    sensitivity of the pixel each came from (far points are uncertain mostly along the line of sight).
    """

    xy: np.ndarray
    cov: np.ndarray

    def __post_init__(self) -> None:
        xy = np.asarray(self.xy, dtype=float).reshape(-1, 2) if np.size(self.xy) else np.zeros((0, 2))
        cov = np.asarray(self.cov, dtype=float).reshape(-1, 2, 2) if np.size(self.cov) else np.zeros((0, 2, 2))
        if len(xy) != len(cov):
            raise ValueError(f"LinePoints: {len(xy)} points but {len(cov)} covariances")
        if not (np.all(np.isfinite(xy)) and np.all(np.isfinite(cov))):
            raise ValueError("LinePoints: positions and covariances must be finite")
        object.__setattr__(self, "xy", xy)
        object.__setattr__(self, "cov", cov)

    @staticmethod
    def empty() -> "LinePoints":
        return LinePoints(np.zeros((0, 2)), np.zeros((0, 2, 2)))

    def __len__(self) -> int:
        return len(self.xy)

    @property
    def sigma(self) -> np.ndarray:
        """(N,) largest position standard deviation of each point (m)."""
        if not len(self):
            return np.zeros(0)
        return np.sqrt(np.maximum(np.linalg.eigvalsh(self.cov)[:, -1], 0.0))


@dataclass(frozen=True)
class FrameLandmarks:
    """One frame's field landmarks: ``lines`` (white line points) and ``goals`` (every goal seen, whichever
    it is: the localiser decides which goal of the field each one is)."""

    lines: LinePoints
    goals: tuple[GoalMeasurement, ...] = ()

    def __post_init__(self) -> None:
        object.__setattr__(self, "goals", tuple(self.goals))

    @staticmethod
    def empty() -> "FrameLandmarks":
        return FrameLandmarks(LinePoints.empty(), ())


__all__ = ["FrameLandmarks", "LinePoints"]
