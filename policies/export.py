"""Export the deterministic actor of a stable-baselines3 PPO or SAC model to ONNX.

The graph: ``obs`` float32 (batch, OBS_SIZE) raw observation -> the model's feature extractor (the fixed
scaling of ``policies.features``) -> actor MLP -> mean action (PPO) or tanh of the mean (SAC) -> clipped to
[-1, 1] -> ``action`` float32 (batch, 5): exactly what ``model.predict(obs, deterministic=True)`` returns.
Metadata (``custom_metadata_map``, JSON values): kind, obs_layout (the ``perception.observation`` layout
version, ``LAYOUT_VERSION``), obs_size, action_size, action_names, algo, task, source; ``extra_features`` when the
network computes features of its own from the observation (``--target-frame``).

A residual model (``kind="residual"``, ``policies.residual``) is exported the same way: ``features``
(batch, residual_feature_size(gated)) -> ``delta`` (batch, 3, or 4 gated); ``metadata["gate"]`` says which.
"""

from __future__ import annotations

import json
import warnings
from pathlib import Path
from typing import Any

import numpy as np

from perception.action import ACTION_NAMES, ACTION_SIZE
from perception.observation import LAYOUT_VERSION, OBS_SIZE


def _actor_module(model):
    import torch
    from stable_baselines3.common.policies import ActorCriticPolicy

    policy = model.policy
    if getattr(policy, "lstm_actor", None) is not None:
        raise ValueError("a recurrent policy keeps a state between steps: export it with "
                         "policies.recurrent_export.export_recurrent_onnx")
    if isinstance(policy, ActorCriticPolicy):

        class PPOActor(torch.nn.Module):
            def __init__(self) -> None:
                super().__init__()
                self.features = policy.pi_features_extractor
                self.mlp = policy.mlp_extractor
                self.action_net = policy.action_net

            def forward(self, obs: torch.Tensor) -> torch.Tensor:
                latent = self.mlp.forward_actor(self.features(obs))
                return torch.clamp(self.action_net(latent), -1.0, 1.0)

        return PPOActor()

    actor = getattr(policy, "actor", None)
    if actor is None or not hasattr(actor, "mu"):
        raise ValueError(f"cannot export policy class {type(policy).__name__}: only PPO and SAC are supported")

    class SACActor(torch.nn.Module):
        def __init__(self) -> None:
            super().__init__()
            self.features = actor.features_extractor
            self.latent = actor.latent_pi
            self.mu = actor.mu

        def forward(self, obs: torch.Tensor) -> torch.Tensor:
            return torch.clamp(torch.tanh(self.mu(self.latent(self.features(obs)))), -1.0, 1.0)

    return SACActor()


def export_onnx(model, path: str | Path, metadata: dict[str, Any] | None = None, kind: str = "policy") -> Path:
    """Write ``model``'s deterministic actor to ``path`` (.onnx); returns the path. ``kind`` is ``policy``
    (observation -> action) or ``residual`` (residual features -> correction)."""
    import torch

    from policies.residual import residual_feature_size, residual_output_size

    if kind == "policy":
        in_size, out_size, in_name, out_name = OBS_SIZE, ACTION_SIZE, "obs", "action"
        names = list(ACTION_NAMES)
    elif kind == "residual":
        gated = bool((metadata or {}).get("gate", False))
        in_size, out_size = residual_feature_size(gated), residual_output_size(gated)
        in_name, out_name = "features", "delta"
        names = [*ACTION_NAMES[:3], *(["trust_pose"] if gated else [])]
    else:
        raise ValueError(f"unknown kind {kind!r}; choose 'policy' or 'residual'")
    if model.observation_space.shape != (in_size,):
        raise ValueError(f"model observations have shape {model.observation_space.shape}, not ({in_size},)")
    if model.action_space.shape != (out_size,):
        raise ValueError(f"model actions have shape {model.action_space.shape}, not ({out_size},)")
    if not (np.allclose(model.action_space.low, -1) and np.allclose(model.action_space.high, 1)):
        raise ValueError("model action space must be Box(-1, 1): SB3 would rescale actions otherwise")
    path = Path(path)
    path.parent.mkdir(parents=True, exist_ok=True)
    module = _actor_module(model).to("cpu").eval()
    dummy = torch.zeros(1, in_size, dtype=torch.float32)
    # The TorchScript exporter: seconds instead of the dynamo exporter's minute for this small MLP, and
    # the same graph (a test compares the actions with SB3's).
    with torch.no_grad(), warnings.catch_warnings():
        warnings.simplefilter("ignore", DeprecationWarning)
        torch.onnx.export(
            module,
            (dummy,),
            str(path),
            input_names=[in_name],
            output_names=[out_name],
            dynamic_axes={in_name: {0: "batch"}, out_name: {0: "batch"}},
            opset_version=17,
            dynamo=False,
        )
    return write_metadata(path, model, kind, names, metadata)


def write_metadata(path: Path, model, kind: str, names: list[str], metadata: dict[str, Any] | None) -> Path:
    """Write the metadata entries of the module docstring (plus ``metadata``) into the exported ``path``,
    check the model and save it; returns the path."""
    import onnx

    from policies.obs_norm import extra_features
    from policies.sb3_policy import ALGOS

    proto = onnx.load(str(path))
    extra = extra_features(model)
    algo = "ppo" if type(model).__name__.lower() == "ppo" else type(model).__name__.lower()
    meta = {
        "kind": kind,
        "obs_layout": LAYOUT_VERSION,
        "obs_size": OBS_SIZE,
        "action_size": ACTION_SIZE,
        "action_names": names,
        "algo": algo if algo in ALGOS else type(model).__name__,
        **({"extra_features": extra} if extra else {}),
        **(metadata or {}),
    }
    del proto.metadata_props[:]
    for key, value in meta.items():
        entry = proto.metadata_props.add()
        entry.key = str(key)
        entry.value = json.dumps(value)
    onnx.checker.check_model(proto)
    onnx.save(proto, str(path))
    return path
