"""Export the deterministic actor of an sb3-contrib ``RecurrentPPO`` model to ONNX, its LSTM state as
explicit inputs and outputs.

Inputs (``policies.onnx_policy.RECURRENT_INPUTS``): ``obs`` float32 (batch, OBS_SIZE) the raw observation;
``episode_start`` float32 (batch,), 1 on a trial's first step (the state is zeroed there, as SB3 does);
``state_h``, ``state_c`` float32 (layers, batch, hidden), the actor LSTM's state after the previous step.
Outputs (``RECURRENT_OUTPUTS``): ``action`` float32 (batch, 5) in [-1, 1], ``state_h_out``, ``state_c_out``.
The graph is ``RecurrentActorCriticPolicy.predict(obs, state, episode_start, deterministic=True)`` for one
step: the feature extractor, the actor LSTM, the actor MLP, the mean action, clipped. The critic's LSTM is
not exported. Metadata: as ``policies.export`` (kind ``policy``) plus ``recurrent`` =
``{"layers": L, "hidden": H}``; ``policies.onnx_policy.OnnxPolicy`` carries the state between steps and
zeroes it in ``reset()``.
"""

from __future__ import annotations

import warnings
from pathlib import Path
from typing import Any

import numpy as np

from perception.action import ACTION_NAMES, ACTION_SIZE
from perception.observation import OBS_SIZE
from policies.onnx_policy import RECURRENT_INPUTS, RECURRENT_OUTPUTS


def recurrent_actor_module(model):
    """A torch module (obs, episode_start, h, c) -> (action, h', c') of ``model``'s deterministic actor."""
    import torch

    policy = model.policy
    lstm = getattr(policy, "lstm_actor", None)
    if lstm is None:
        raise ValueError(f"{type(model).__name__} has no actor LSTM: export it with policies.export.export_onnx")

    class RecurrentActor(torch.nn.Module):
        def __init__(self) -> None:
            super().__init__()
            self.features = policy.pi_features_extractor
            self.lstm = lstm
            self.mlp = policy.mlp_extractor
            self.action_net = policy.action_net

        def forward(self, obs, episode_start, h, c):
            keep = (1.0 - episode_start).view(1, -1, 1)
            out, (h1, c1) = self.lstm(self.features(obs).unsqueeze(0), (h * keep, c * keep))
            latent = self.mlp.forward_actor(out.squeeze(0))
            return torch.clamp(self.action_net(latent), -1.0, 1.0), h1, c1

    return RecurrentActor()


def export_recurrent_onnx(model, path: str | Path, metadata: dict[str, Any] | None = None) -> Path:
    """Write ``model``'s (a ``RecurrentPPO``) deterministic actor to ``path`` (.onnx); returns the path."""
    import torch

    from policies.export import write_metadata

    if model.observation_space.shape != (OBS_SIZE,):
        raise ValueError(f"model observations have shape {model.observation_space.shape}, not ({OBS_SIZE},)")
    if model.action_space.shape != (ACTION_SIZE,):
        raise ValueError(f"model actions have shape {model.action_space.shape}, not ({ACTION_SIZE},)")
    if not (np.allclose(model.action_space.low, -1) and np.allclose(model.action_space.high, 1)):
        raise ValueError("model action space must be Box(-1, 1): SB3 would rescale actions otherwise")
    module = recurrent_actor_module(model).to("cpu").eval()
    layers, hidden = module.lstm.num_layers, module.lstm.hidden_size
    path = Path(path)
    path.parent.mkdir(parents=True, exist_ok=True)
    dummy = (torch.zeros(1, OBS_SIZE), torch.ones(1), torch.zeros(layers, 1, hidden), torch.zeros(layers, 1, hidden))
    obs, start, h, c = RECURRENT_INPUTS
    action, h_out, c_out = RECURRENT_OUTPUTS
    with torch.no_grad(), warnings.catch_warnings():
        warnings.simplefilter("ignore")
        torch.onnx.export(
            module, dummy, str(path),
            input_names=list(RECURRENT_INPUTS), output_names=list(RECURRENT_OUTPUTS),
            dynamic_axes={obs: {0: "batch"}, start: {0: "batch"}, h: {1: "batch"}, c: {1: "batch"},
                          action: {0: "batch"}, h_out: {1: "batch"}, c_out: {1: "batch"}},
            opset_version=17, dynamo=False,
        )
    meta = {"algo": "recurrent-ppo", **(metadata or {}), "recurrent": {"layers": layers, "hidden": hidden}}
    return write_metadata(path, model, "policy", list(ACTION_NAMES), meta)
