"""Run a stable-baselines3 ``.zip`` (PPO or SAC) as a ``policy(observation) -> action`` object.

Needs torch and stable-baselines3 (the ``train`` extra); the robot uses the ONNX export instead.
"""

from __future__ import annotations

import json
import zipfile
from pathlib import Path
from typing import Any

import numpy as np

from perception.observation import OBS_SIZE
from policies.onnx_policy import PolicyFileError

ALGOS = ("ppo", "sac")


def detect_algo(path: str | Path) -> str:
    """``ppo`` or ``sac`` from the policy class stored in an SB3 zip."""
    path = Path(path)
    try:
        with zipfile.ZipFile(path) as zf:
            data = json.loads(zf.read("data"))
    except (zipfile.BadZipFile, KeyError, json.JSONDecodeError, UnicodeDecodeError) as exc:
        raise PolicyFileError(f"{path} is not a stable-baselines3 model zip: {exc}") from exc
    policy_class = json.dumps(data.get("policy_class", ""))
    if "sac" in policy_class.lower():
        return "sac"
    if "ActorCriticPolicy" in policy_class or "ppo" in policy_class.lower():
        return "ppo"
    raise PolicyFileError(f"{path}: cannot tell the algorithm from policy_class {policy_class[:200]}")


def load_model(path: str | Path, device: str = "cpu"):
    """The SB3 model (PPO or SAC) in ``path``."""
    path = Path(path)
    if not path.is_file():
        raise FileNotFoundError(f"stable-baselines3 policy file not found: {path}")
    algo = detect_algo(path)
    import policies.features  # noqa: F401  (the feature extractor class the zip refers to)
    from stable_baselines3 import PPO, SAC

    cls = PPO if algo == "ppo" else SAC
    model = cls.load(str(path), device=device)
    from policies.residual import residual_feature_size

    shape = model.observation_space.shape
    residual_shapes = ((residual_feature_size(False),), (residual_feature_size(True),))
    if shape != (OBS_SIZE,) and shape not in residual_shapes:
        raise PolicyFileError(f"{path} was trained on observations of shape {shape}, not ({OBS_SIZE},) "
                              f"(or a residual policy's {residual_shapes[0]} or, gated, {residual_shapes[1]})")
    return model


class SB3Policy:
    """Deterministic actions of an SB3 model; stateless, so ``reset()`` does nothing."""

    def __init__(self, path: str | Path) -> None:
        self.path = Path(path)
        self.model = load_model(self.path)
        if self.model.observation_space.shape != (OBS_SIZE,):
            raise PolicyFileError(f"{self.path} is a residual policy: run its ONNX export "
                                  "(ssl-blackout train writes <task>.onnx beside it)")
        self.algo = detect_algo(self.path)

    def reset(self) -> None:
        """Nothing to reset (feed-forward policy)."""

    @property
    def info(self) -> dict[str, Any]:
        return {"policy": "sb3", "algo": self.algo, "path": str(self.path)}

    def __call__(self, observation: np.ndarray) -> np.ndarray:
        obs = np.asarray(observation, dtype=np.float32)
        if obs.shape != (OBS_SIZE,):
            raise ValueError(f"observation must have shape ({OBS_SIZE},), got {obs.shape}")
        action, _ = self.model.predict(obs, deterministic=True)
        return np.clip(np.asarray(action, dtype=np.float32), -1.0, 1.0)
