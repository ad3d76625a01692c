"""Observation normalisation by running statistics, inside the network (the from-scratch recipes'
``--normalize-obs``).

SB3's ``VecNormalize`` keeps its statistics in the vectorised env: a separate file to save, to load at
every evaluation and to bake into the export by hand. Here they are buffers of the feature extractor
(``RunningNormalization``), so the SB3 zip, ``--resume``, the seeded evaluation, ``SB3Policy`` and the
ONNX export (the extractor is part of the exported graph) all use them with no extra step; the robot
feeds the raw observation vector as before.

``features = clip((obs - mean) / sqrt(var + (0.01 * prior)^2), -CLIP, CLIP)`` where ``prior`` is the
fixed scale of ``policies.features``. The statistics start at mean 0, std = that scale, with the weight
of ``PRIOR_COUNT`` observations: a new model starts as a ``ScaledObservation`` one and moves to the
measured statistics within a rollout or two; the floor keeps an element that never changed from blowing up
when it finally does. ``ObsNormalizationCallback`` folds the
observations of the steps since the last rollout into the statistics when a rollout starts (Chan's
parallel update, as ``VecNormalize``), so they stay fixed while PPO collects a rollout and trains on it
(its stored log-probabilities stay valid). Needs torch.
"""

from __future__ import annotations

import numpy as np
import torch
from gymnasium import spaces
from stable_baselines3.common.callbacks import BaseCallback
from stable_baselines3.common.torch_layers import BaseFeaturesExtractor

CLIP = 5.0
"""Normalised features are clipped to [-CLIP, CLIP] (as ``policies.features.ScaledObservation``)."""
PRIOR_FLOOR = 0.01
"""The std floor as a fraction of the element's fixed scale."""
PRIOR_COUNT = 100.0
"""The weight (in observations) of the starting statistics."""


class RunningNormalization(BaseFeaturesExtractor):
    """obs -> clip((obs - mean) / std, -CLIP, CLIP); ``mean``, ``var``, ``count`` are buffers (saved with
    the model, exported with it). Before any update: mean 0, std = the fixed scale of ``policies.features``
    (weight ``PRIOR_COUNT``)."""

    def __init__(self, observation_space: spaces.Box) -> None:
        from policies.features import input_scale

        shape = observation_space.shape
        if len(shape) != 1:
            raise ValueError(f"RunningNormalization needs a flat observation space, got shape {shape}")
        super().__init__(observation_space, features_dim=shape[0])
        prior = torch.as_tensor(input_scale(shape[0]), dtype=torch.float32)
        self.register_buffer("mean", torch.zeros(shape[0]))
        self.register_buffer("var", prior**2)
        self.register_buffer("floor", (PRIOR_FLOOR * prior) ** 2)
        self.register_buffer("count", torch.tensor(PRIOR_COUNT))

    def forward(self, observations: torch.Tensor) -> torch.Tensor:
        return torch.clamp((observations - self.mean) / torch.sqrt(self.var + self.floor), -CLIP, CLIP)

    @torch.no_grad()
    def update(self, batch: np.ndarray) -> None:
        """Fold a batch of raw observations (n, size) into the statistics."""
        batch = np.asarray(batch, dtype=np.float64).reshape(-1, self.mean.shape[0])
        n = batch.shape[0]
        if n == 0:
            return
        b_mean, b_var = batch.mean(axis=0), batch.var(axis=0)
        count = float(self.count)
        mean0, var0 = self.mean.double().numpy(), self.var.double().numpy()
        total = count + n
        delta = b_mean - mean0
        mean = mean0 + delta * n / total
        var = (var0 * count + b_var * n + delta**2 * count * n / total) / total
        self.mean.copy_(torch.as_tensor(mean, dtype=torch.float32))
        self.var.copy_(torch.as_tensor(var, dtype=torch.float32))
        self.count.fill_(count + n)


def normalizers(model) -> list[RunningNormalization]:
    """The ``RunningNormalization`` extractors of an SB3 model's policy (shared ones once)."""
    seen: dict[int, RunningNormalization] = {}
    for module in model.policy.modules():
        if isinstance(module, RunningNormalization):
            seen.setdefault(id(module), module)
    return list(seen.values())


class ObsNormalizationCallback(BaseCallback):
    """Collects each step's new observations; folds them into the model's ``RunningNormalization``
    statistics at the start of the next rollout (see the module docstring)."""

    def __init__(self) -> None:
        super().__init__()
        self._pending: list[np.ndarray] = []

    def _on_rollout_start(self) -> None:
        self._fold()

    def _on_step(self) -> bool:
        obs = self.locals.get("new_obs")
        if isinstance(obs, np.ndarray):
            self._pending.append(np.array(obs, dtype=np.float32))
        return True

    def _fold(self) -> None:
        if not self._pending:
            return
        batch = np.concatenate(self._pending)
        self._pending.clear()
        for norm in normalizers(self.model):
            norm.update(batch)
