"""The env a residual policy learns in: a task env whose action is a correction of the scripted policy's.

``ResidualEnv(env, task, field, scale, gated)`` runs the scripted policy on every observation, exactly as
``policies.residual.ResidualPolicy`` does on the robot: the observation it returns is
``residual_features(obs, scripted action, scripted snapshot, field, gated)``, the action it takes is the
correction (``Box(-1, 1, (3,))``, gated ``(4,)``: the fourth output is the trust-the-pose decision,
``policies.residual.apply_gate``) and the action the task env executes is ``residual_action(scripted,
scripted action, correction, scale)`` (the shielded sum). ``info["scripted_state"]`` names the script's
state after each step and ``info["pose_trusted"]`` whether the gate fired this step.
"""

from __future__ import annotations

from typing import Any

import gymnasium as gym
import numpy as np
from gymnasium import spaces

from perception.action import ACTION_SIZE
from perception.field import FieldGeometry
from perception.observation import OBS_SIZE
from policies.residual import (DEFAULT_SCALE, apply_gate, residual_action, residual_feature_size,
                               residual_features, residual_output_size)
from policies.scripted import ScriptedParams, make_scripted_policy


def feature_space(observation_space: spaces.Box, gated: bool = False) -> spaces.Box:
    """Bounds of the residual features: the observation's, then [-1, 1] for the rest."""
    if observation_space.shape != (OBS_SIZE,):
        raise ValueError(f"ResidualEnv needs an env with observations of shape ({OBS_SIZE},), "
                         f"got {observation_space.shape}")
    rest = residual_feature_size(gated) - OBS_SIZE
    low = np.concatenate([observation_space.low, -np.ones(rest)]).astype(np.float32)
    high = np.concatenate([observation_space.high, np.ones(rest)]).astype(np.float32)
    return spaces.Box(low=low, high=high, dtype=np.float32)


class ResidualEnv(gym.Wrapper):
    """See the module docstring. ``scale`` in (0, 2] multiplies the correction."""

    def __init__(self, env: gym.Env, task: str, field: FieldGeometry, scale: float = DEFAULT_SCALE,
                 gated: bool = False) -> None:
        super().__init__(env)
        if not (0 < scale <= 2):
            raise ValueError(f"ResidualEnv scale must be in (0, 2], got {scale}")
        self.scale = float(scale)
        self.field = field
        self.gated = bool(gated)
        self.scripted = make_scripted_policy(task, ScriptedParams(field=field))
        self.observation_space = feature_space(env.observation_space, self.gated)
        self.action_space = spaces.Box(-1.0, 1.0, (residual_output_size(self.gated),), dtype=np.float32)
        self._base = np.zeros(ACTION_SIZE, dtype=np.float32)

    def _features(self, obs: np.ndarray) -> np.ndarray:
        self._base = self.scripted(obs)
        return residual_features(obs, self._base, self.scripted.snapshot, self.field, self.gated)

    def reset(self, **kwargs) -> tuple[np.ndarray, dict[str, Any]]:
        obs, info = self.env.reset(**kwargs)
        self.scripted.reset()
        return self._features(obs), info

    def step(self, action):
        delta = np.asarray(action, dtype=np.float32)
        if delta.shape != self.action_space.shape:
            raise ValueError(f"ResidualEnv action must have shape {self.action_space.shape}, got {delta.shape}")
        if not np.all(np.isfinite(delta)):
            raise ValueError(f"ResidualEnv action must be finite, got {delta}")
        executed = residual_action(self.scripted, self._base, delta, self.scale)
        trusted = apply_gate(self.scripted, delta)
        obs, reward, terminated, truncated, info = self.env.step(executed)
        features = self._features(obs)
        info["scripted_state"] = self.scripted.state.value
        info["pose_trusted"] = trusted
        return features, reward, terminated, truncated, info
