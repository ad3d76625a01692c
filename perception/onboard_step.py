"""The onboard step: one camera frame (+ odometry, dt, proprioception) -> the observation vector.

``OnboardStep`` is the one per-frame step downstream of the camera, shared by the simulator's perception
mode (``ssl_blackout_env.perception_obs``) and the robot program (``hardware.runner``): the perception
pipeline (detector, filters, ground localisation, tracker), the self-localiser on the frame's landmarks
(``PipelineOutput.landmarks``; optional: without one the pose group of the observation reads unknown) and
then ``perception.observation.encode``. Both callers only say where the frame, the odometry and the
proprioception come from.

The first frame after ``reset`` (and after construction) is processed with no odometry and ``dt = 0``,
whatever the caller passes: the tracker and the localiser start from that frame's robot pose, so there is no
motion or time since a previous frame to carry their estimates by. numpy, OpenCV and onnxruntime only (no
simulator imports).
"""

from __future__ import annotations

from typing import Any, Protocol

import numpy as np

from perception import observation
from perception.memory import OdometryDelta
from perception.observation import Proprioception
from perception.pose_belief import UNKNOWN_POSE, PoseBelief


class _Pipeline(Protocol):
    """What ``OnboardStep`` needs of a ``perception.pipeline.PerceptionPipeline``."""

    def process(self, frame_bgr: np.ndarray, odometry: OdometryDelta, dt: float) -> Any: ...

    def reset(self, goal_hint: np.ndarray | None = None) -> None: ...


class _Localiser(Protocol):
    """What ``OnboardStep`` needs of a ``perception.self_localiser.SelfLocaliser``."""

    def reset(self, prior: Any, seed: int | None = None) -> PoseBelief: ...

    def step(self, landmarks: Any, odometry: OdometryDelta, dt: float) -> PoseBelief: ...


class OnboardStep:
    """``pipeline`` (a ``PerceptionPipeline``, or anything with its ``process`` and ``reset``), the optional
    self-``localiser`` and the observation encoder. ``odometry`` and ``dt`` keep what the pipeline was given
    in the latest step, ``belief`` the latest pose belief (``UNKNOWN_POSE`` without a localiser) and
    ``landmarks`` the latest frame's landmarks (None before the first frame)."""

    def __init__(self, pipeline: _Pipeline, localiser: _Localiser | None = None) -> None:
        self.pipeline = pipeline
        self.localiser = localiser
        self.odometry = OdometryDelta()
        self.dt = 0.0
        self.belief: PoseBelief = UNKNOWN_POSE
        self.landmarks = None
        self._fresh = True

    def reset(self, goal_hint: np.ndarray | None = None, prior: Any = None, seed: int | None = None) -> None:
        """Start an episode: forget all tracks (``goal_hint``: see ``perception.tracker.Tracker.reset``) and
        restart the localiser from ``prior`` (a ``perception.self_localiser.PosePrior``; None: unknown, any
        pose) with random ``seed``; the next frame is the first."""
        self.pipeline.reset(goal_hint=goal_hint)
        self.belief = UNKNOWN_POSE
        self.landmarks = None
        if self.localiser is not None:
            if prior is None:
                from perception.self_localiser import PosePrior

                prior = PosePrior.unknown()
            self.belief = self.localiser.reset(prior, seed=seed)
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
        if self.localiser is not None:
            self.landmarks = out.landmarks
            self.belief = self.localiser.step(out.landmarks, odometry, dt)
        return observation.encode(out.percepts_by_slot, proprio, self.belief), out


__all__ = ["OnboardStep"]
