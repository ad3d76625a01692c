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

from perception.observation import OBS_SIZE
from policies.features import TARGET_FRAME_FIELDS, TARGET_FRAME_SCALE, input_scale, target_in_robot_frame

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

    extra_features: tuple[str, ...] = ()
    """Names of the features ``expand`` appends to the observation (recorded in the ONNX metadata)."""

    def __init__(self, observation_space: spaces.Box) -> None:
        shape = observation_space.shape
        if len(shape) != 1:
            raise ValueError(f"{type(self).__name__} needs a flat observation space, got shape {shape}")
        prior = torch.as_tensor(self.prior_scale(shape[0]), dtype=torch.float32)
        super().__init__(observation_space, features_dim=prior.shape[0])
        self.register_buffer("mean", torch.zeros(prior.shape[0]))
        self.register_buffer("var", prior**2)
        self.register_buffer("floor", (PRIOR_FLOOR * prior) ** 2)
        self.register_buffer("count", torch.tensor(PRIOR_COUNT))

    @staticmethod
    def prior_scale(size: int) -> np.ndarray:
        """The fixed scale of the features of an input of ``size`` elements."""
        return input_scale(size)

    def expand(self, observations: torch.Tensor) -> torch.Tensor:
        """The features that are normalised: here the observation itself."""
        return observations

    def forward(self, observations: torch.Tensor) -> torch.Tensor:
        features = self.expand(observations)
        return torch.clamp((features - self.mean) / torch.sqrt(self.var + self.floor), -CLIP, CLIP)

    @torch.no_grad()
    def update(self, batch: np.ndarray) -> None:
        """Fold a batch of raw observations (n, input size) into the statistics."""
        batch = torch.as_tensor(np.asarray(batch, dtype=np.float32).reshape(-1, self._observation_space.shape[0]))
        batch = self.expand(batch).double().numpy()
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


class TargetFrameNormalization(RunningNormalization):
    """``RunningNormalization`` of the observation followed by the MoveToPoint target in the robot's own frame
    (``policies.features.target_in_robot_frame``; ``--target-frame``). It is computed from the observation
    inside the network, so the exported model still takes the raw observation vector."""

    extra_features = TARGET_FRAME_FIELDS

    @staticmethod
    def prior_scale(size: int) -> np.ndarray:
        if size != OBS_SIZE:
            raise ValueError(f"TargetFrameNormalization needs observations of shape ({OBS_SIZE},), got ({size},)")
        return np.concatenate([input_scale(size), np.full(len(TARGET_FRAME_FIELDS), TARGET_FRAME_SCALE, np.float32)])

    def expand(self, observations: torch.Tensor) -> torch.Tensor:
        return torch.cat([observations, target_in_robot_frame(observations)], dim=-1)


def extra_features(model) -> list[str]:
    """The names of the features ``model``'s normaliser appends to the observation ([] for none)."""
    norms = normalizers(model)
    return list(norms[0].extra_features) if norms else []


def extra_features_mismatch(source: str, theirs, model) -> str | None:
    """Why a model from ``source`` whose normaliser appends the features ``theirs`` cannot seed ``model`` (None if
    the features match)."""
    theirs, ours = list(theirs or []), extra_features(model)
    if theirs == ours:
        return None
    return f"{source} adds the features {theirs} to the observation, this run {ours} (--target-frame must match)"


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
