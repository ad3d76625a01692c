"""Fixed input scaling of the learned policies, inside the network (so the SB3 zip and its ONNX export
both take the raw observation vector of ``perception.observation``).

Each element is divided by a typical magnitude (positions, the target and the own pose by 3 m, ages by 5 s,
stds by 0.5 m, time left by 60 s, velocities by the command limits) and clipped to [-5, 5]. The residual policies' input
(``policies.residual``) starts with the observation, scaled the same way; its other elements are already
of order one. Needs torch.
"""

from __future__ import annotations

import numpy as np
import torch
from gymnasium import spaces
from stable_baselines3.common.torch_layers import BaseFeaturesExtractor

from perception.observation import OBS_SIZE, POSE_FIELDS, PROPRIO_FIELDS, SLOT_FIELDS, SLOTS, TASK_FIELDS, index

TARGET_FRAME_FIELDS: tuple[str, ...] = ("target_forward", "target_left", "target_distance")
"""The features ``target_in_robot_frame`` appends (m): the MoveToPoint target in the robot's own frame (x
forward, y to the left, as the ``ball`` and ``goal_*`` slots) and its distance."""
TARGET_FRAME_SCALE = 3.0
"""Their typical magnitude (m), as the positions'."""

_SLOT_SCALE = {"visible": 1.0, "known": 1.0, "x": 3.0, "y": 3.0, "age": 5.0, "sigma": 0.5}
_PROPRIO_SCALE = {"odom_vx": 2.5, "odom_vy": 2.5, "odom_omega": 6.0, "ball_sensor": 1.0, "time_left": 60.0}
_TASK_SCALE = {"target_given": 1.0, "target_x": 3.0, "target_y": 3.0}
_POSE_SCALE = {"x": 3.0, "y": 3.0, "cos_heading": 1.0, "sin_heading": 1.0, "position_sigma": 0.5,
               "heading_sigma": 1.0, "known": 1.0}


def input_scale(size: int) -> np.ndarray:
    """Divisors of a network input of ``size`` elements: the observation, or a residual feature vector."""
    from policies.residual import residual_feature_size

    if size == OBS_SIZE:
        return observation_scale()
    residual_sizes = (residual_feature_size(False), residual_feature_size(True))
    if size in residual_sizes:
        return np.concatenate([observation_scale(), np.ones(size - OBS_SIZE, dtype=np.float32)])
    raise ValueError(f"ScaledObservation needs observations of shape ({OBS_SIZE},) or residual features of "
                     f"size {' or '.join(map(str, residual_sizes))}, got ({size},)")


def observation_scale() -> np.ndarray:
    """Divisors (OBS_SIZE,) float32 of the observation elements."""
    scale = np.ones(OBS_SIZE, dtype=np.float32)
    for slot in SLOTS:
        for name in SLOT_FIELDS:
            scale[index(slot, name)] = _SLOT_SCALE[name]
    for name in PROPRIO_FIELDS:
        scale[index("proprio", name)] = _PROPRIO_SCALE[name]
    for name in TASK_FIELDS:
        scale[index("task", name)] = _TASK_SCALE[name]
    for name in POSE_FIELDS:
        scale[index("pose", name)] = _POSE_SCALE[name]
    return scale


def target_in_robot_frame(obs: torch.Tensor) -> torch.Tensor:
    """(batch, 3) ``TARGET_FRAME_FIELDS`` of raw observations (batch, OBS_SIZE): the task's target minus the
    believed pose, turned by minus the believed heading; zeros where the trial has no target or the belief is
    not known. The observation gives both in the attack frame, so a network would otherwise have to learn
    the rotation, a product of inputs, to the precision of the rules' tolerance."""
    col = lambda slot, name: obs[..., index(slot, name)]  # noqa: E731
    given = (col("task", "target_given") > 0.5) & (col("pose", "known") > 0.5)
    dx, dy = col("task", "target_x") - col("pose", "x"), col("task", "target_y") - col("pose", "y")
    c, s = col("pose", "cos_heading"), col("pose", "sin_heading")
    rel = torch.stack([c * dx + s * dy, c * dy - s * dx, torch.sqrt(dx * dx + dy * dy)], dim=-1)
    return torch.where(given.unsqueeze(-1), rel, torch.zeros_like(rel))


class ScaledObservation(BaseFeaturesExtractor):
    """obs -> clip(obs / scale, -5, 5); features_dim = the input size (``input_scale``)."""

    def __init__(self, observation_space: spaces.Box) -> None:
        shape = observation_space.shape
        if len(shape) != 1:
            raise ValueError(f"ScaledObservation needs a flat observation space, got shape {shape}")
        scale = input_scale(shape[0])
        super().__init__(observation_space, features_dim=shape[0])
        self.register_buffer("inv_scale", torch.as_tensor(1.0 / scale))

    def forward(self, observations: torch.Tensor) -> torch.Tensor:
        return torch.clamp(observations * self.inv_scale, -5.0, 5.0)
