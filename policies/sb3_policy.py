"""Run a stable-baselines3 ``.zip`` (PPO, SAC, or sb3-contrib's RecurrentPPO) as a
``policy(observation) -> action`` object.

Needs torch, stable-baselines3 and sb3-contrib (the ``train`` extra); the robot uses the ONNX export instead.
"""

from __future__ import annotations

import json
import zipfile
from pathlib import Path
from typing import Any

import numpy as np

from perception.observation import LAYOUT_SIZES, OBS_SIZE, layout_version_of
from policies.onnx_policy import PolicyFileError

ALGOS = ("ppo", "recurrent-ppo", "sac")


def detect_algo(path: str | Path) -> str:
    """``ppo``, ``recurrent-ppo`` or ``sac`` from the policy class stored in an SB3 zip."""
    path = Path(path)
    try:
        with zipfile.ZipFile(path) as zf:
            data = json.loads(zf.read("data"))
    except (zipfile.BadZipFile, KeyError, json.JSONDecodeError, UnicodeDecodeError) as exc:
        raise PolicyFileError(f"{path} is not a stable-baselines3 model zip: {exc}") from exc
    policy_class = json.dumps(data.get("policy_class", ""))
    if "sac" in policy_class.lower():
        return "sac"
    if "RecurrentActorCriticPolicy" in policy_class:
        return "recurrent-ppo"
    if "ActorCriticPolicy" in policy_class or "ppo" in policy_class.lower():
        return "ppo"
    raise PolicyFileError(f"{path}: cannot tell the algorithm from policy_class {policy_class[:200]}")


def load_model(path: str | Path, device: str = "cpu"):
    """The SB3 model (PPO, RecurrentPPO or SAC) in ``path``."""
    path = Path(path)
    if not path.is_file():
        raise FileNotFoundError(f"stable-baselines3 policy file not found: {path}")
    algo = detect_algo(path)
    import policies.features  # noqa: F401  (the feature extractor class the zip refers to)
    from stable_baselines3 import PPO, SAC

    if algo == "recurrent-ppo":
        from sb3_contrib import RecurrentPPO

        cls = RecurrentPPO
    else:
        cls = PPO if algo == "ppo" else SAC
    model = cls.load(str(path), device=device)
    from policies.residual import residual_feature_size

    shape = model.observation_space.shape
    residual_shapes = [(residual_feature_size(g, v),) for v in LAYOUT_SIZES for g in (False, True)]
    if not (len(shape) == 1 and layout_version_of(shape[0]) is not None) and shape not in residual_shapes:
        raise PolicyFileError(f"{path} was trained on observations of shape {shape}, not those of an observation "
                              f"layout ({', '.join(f'{v}: ({n},)' for v, n in LAYOUT_SIZES.items())}) or a "
                              f"residual policy's features {residual_shapes[-2]} or, gated, {residual_shapes[-1]}")
    return model


class SB3Policy:
    """Deterministic actions of an SB3 model; a recurrent model's state is carried between calls and
    zeroed by ``reset()`` (a new trial). Takes current-layout observations; a model trained on an older
    layout gets the prefix it knows (``obs_layout``)."""

    def __init__(self, path: str | Path) -> None:
        self.path = Path(path)
        self.model = load_model(self.path)
        version = layout_version_of(self.model.observation_space.shape[0])
        if version is None:
            raise PolicyFileError(f"{self.path} is a residual policy: run its ONNX export "
                                  "(ssl-blackout train writes <task>.onnx beside it)")
        self.obs_layout = version
        self._width = LAYOUT_SIZES[version]
        self.algo = detect_algo(self.path)
        self._state = None
        self._start = np.ones(1, dtype=bool)

    def reset(self) -> None:
        """A new trial: a recurrent model's state starts from zero (feed-forward models have none)."""
        self._state = None
        self._start = np.ones(1, dtype=bool)

    @property
    def info(self) -> dict[str, Any]:
        return {"policy": "sb3", "algo": self.algo, "path": str(self.path)}

    def __call__(self, observation: np.ndarray) -> np.ndarray:
        obs = np.asarray(observation, dtype=np.float32)
        if obs.shape != (OBS_SIZE,):
            raise ValueError(f"observation must have shape ({OBS_SIZE},), got {obs.shape}")
        action, self._state = self.model.predict(obs[: self._width], state=self._state, episode_start=self._start,
                                                 deterministic=True)
        self._start = np.zeros(1, dtype=bool)
        return np.clip(np.asarray(action, dtype=np.float32), -1.0, 1.0)
