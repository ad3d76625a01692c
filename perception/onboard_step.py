"""The onboard step: one camera frame (+ odometry, dt, proprioception) -> the observation vector.

``OnboardStep`` is the one per-frame step downstream of the camera, shared by the simulator's perception
mode (``ssl_blackout_env.perception_obs``) and the robot program (``hardware.runner``): the perception
pipeline (detector, filters, ground localisation, tracker) and then ``perception.observation.encode``.
Both callers only say where the frame, the odometry and the proprioception come from.

The first frame after ``reset`` (and after construction) is processed with no odometry and ``dt = 0``,
whatever the caller passes: the tracker starts from that frame's robot pose, so there is no motion or time
since a previous frame to carry its estimates by. numpy, OpenCV and onnxruntime only (no simulator imports).
"""

from __future__ import annotations

from typing import Any, Protocol

import numpy as np

from perception import observation
from perception.memory import OdometryDelta
from perception.observation import Proprioception


class _Pipeline(Protocol):
    """What ``OnboardStep`` needs of a ``perception.pipeline.PerceptionPipeline``."""

    def process(self, frame_bgr: np.ndarray, odometry: OdometryDelta, dt: float) -> Any: ...

    def reset(self, goal_hint: np.ndarray | None = None) -> None: ...


class OnboardStep:
    """``pipeline`` (a ``PerceptionPipeline``, or anything with its ``process`` and ``reset``) followed by the
    observation encoder. ``odometry`` and ``dt`` keep what the pipeline was given in the latest step."""

    def __init__(self, pipeline: _Pipeline) -> None:
        self.pipeline = pipeline
        self.odometry = OdometryDelta()
        self.dt = 0.0
        self._fresh = True

    def reset(self, goal_hint: np.ndarray | None = None) -> None:
        """Start an episode: forget all tracks (``goal_hint``: see ``perception.tracker.Tracker.reset``); the
        next frame is the first."""
        self.pipeline.reset(goal_hint=goal_hint)
        self._fresh = True

    def step(self, frame: np.ndarray, odometry: OdometryDelta, dt: float,
             proprio: Proprioception) -> tuple[np.ndarray, Any]:
        """Perceive one BGR frame: ``odometry`` is the robot's motion since the previous frame (in the previous
        robot frame), ``dt`` the time since it (s). Returns (the float32 observation, the pipeline's output)."""
        if self._fresh:
            odometry, dt = OdometryDelta(), 0.0
            self._fresh = False
        self.odometry, self.dt = odometry, dt
        out = self.pipeline.process(frame, odometry, dt)
        return observation.encode(out.percepts_by_slot, proprio), out


__all__ = ["OnboardStep"]
