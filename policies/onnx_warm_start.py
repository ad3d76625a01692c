"""Warm-start a PPO or RecurrentPPO model from an exported ONNX actor (``--init-from MODEL.onnx``).

The shipped models (``models/policies/scratch/*.onnx``) hold only the deterministic actor: the observation
normaliser's statistics, the actor LSTM (RecurrentPPO), the actor MLP and the action layer. The SB3 zip of the
run that made them (critic and optimiser included) stays in the run's directory, which is not in the repository;
this module puts what the ONNX holds back into a new model of the same shape, so that a later sitting can train
on from a shipped model. What the ONNX lacks starts fresh: the critic (its MLP and, recurrent, its LSTM), the
action std (``--init-log-std`` or the recipe's default) and the optimiser. ``--critic-warmup`` freezes the actor
while the new critic learns the returns, so that its first, random advantages do not move the actor.

The graphs are those of ``policies.export`` and ``policies.recurrent_export`` with ``--normalize-obs``
(``policies.obs_norm.RunningNormalization``): ``features.mean``, the divisor ``sqrt(var + floor)`` folded into a
constant, ``mlp.policy_net.*``, ``action_net.*`` and, recurrent, an ONNX LSTM whose gates are in ONNX's order
(input, output, forget, cell) where torch's is (input, forget, cell, output).
"""

from __future__ import annotations

import json
from pathlib import Path

import numpy as np

ONNX_GATES_TO_TORCH = (0, 2, 3, 1)
"""torch's LSTM gate blocks (i, f, g, o) as indices of ONNX's (i, o, f, c)."""


class WarmStartError(ValueError):
    """An ONNX actor that cannot seed this run's model (a one-line reason)."""


def _initializers(proto) -> dict[str, np.ndarray]:
    from onnx import numpy_helper

    return {t.name: np.array(numpy_helper.to_array(t)) for t in proto.graph.initializer}


def _node_input(proto, op: str, first_input: str | None, index: int) -> str | None:
    for node in proto.graph.node:
        if node.op_type == op and (first_input is None or node.input[0] == first_input):
            return node.input[index] if len(node.input) > index else None
    return None


def read_actor(path: str | Path) -> tuple[dict, dict[str, np.ndarray]]:
    """(metadata, tensors) of the ONNX actor at ``path``: tensors named as the SB3 policy's state dict
    (``mlp_extractor.policy_net.0.weight``, ..., ``lstm_actor.weight_ih_l0`` with torch's gate order) plus
    ``norm_mean`` and ``norm_divisor`` (the normaliser's mean and ``sqrt(var + floor)``)."""
    import onnx

    path = Path(path)
    if not path.is_file():
        raise WarmStartError(f"--init-from {path}: no such file")
    try:
        proto = onnx.load(str(path))
    except Exception as exc:  # noqa: BLE001 - any parse failure is a bad file
        raise WarmStartError(f"--init-from {path}: not a readable ONNX model ({type(exc).__name__})") from None
    meta = {}
    for p in proto.metadata_props:
        try:
            meta[p.key] = json.loads(p.value)
        except ValueError:
            meta[p.key] = p.value
    if meta.get("kind") != "policy":
        raise WarmStartError(f"--init-from {path}: not a policy exported by this project (kind {meta.get('kind')!r})")
    init = _initializers(proto)
    names = {"mlp.policy_net.0.weight", "mlp.policy_net.0.bias", "mlp.policy_net.2.weight", "mlp.policy_net.2.bias",
             "action_net.weight", "action_net.bias"}
    if not names <= set(init):
        raise WarmStartError(f"--init-from {path}: not a PPO actor with a two-layer MLP (missing "
                             f"{sorted(names - set(init))[0]})")
    tensors = {f"mlp_extractor.{k[4:]}" if k.startswith("mlp.") else k: init[k] for k in names}
    if "features.mean" not in init:
        raise WarmStartError(f"--init-from {path}: its features are not the running normalisation (it was not "
                             "trained with --normalize-obs)")
    sub_out = next((n.output[0] for n in proto.graph.node if n.op_type == "Sub" and list(n.input[1:2]) == ["features.mean"]),
                   None)
    divisor = _node_input(proto, "Div", sub_out, 1) if sub_out is not None else None
    if divisor not in init:
        raise WarmStartError(f"--init-from {path}: the normaliser's divisor is not a constant of the graph")
    tensors["norm_mean"], tensors["norm_divisor"] = init["features.mean"], init[divisor]
    if meta.get("recurrent"):
        w, r, b = (_node_input(proto, "LSTM", None, i) for i in (1, 2, 3))
        if not (w in init and r in init and b in init):
            raise WarmStartError(f"--init-from {path}: its LSTM's weights are not constants of the graph")
        hidden = init[r].shape[-1]

        def torch_order(a: np.ndarray) -> np.ndarray:
            blocks = a.reshape(4, hidden, *a.shape[1:])
            return np.concatenate([blocks[i] for i in ONNX_GATES_TO_TORCH])

        tensors["lstm_actor.weight_ih_l0"] = torch_order(init[w][0])
        tensors["lstm_actor.weight_hh_l0"] = torch_order(init[r][0])
        tensors["lstm_actor.bias_ih_l0"] = torch_order(init[b][0, :4 * hidden])
        tensors["lstm_actor.bias_hh_l0"] = torch_order(init[b][0, 4 * hidden:])
    return meta, tensors


def load_actor(model, path: str | Path, algo: str) -> dict:
    """Copy the ONNX actor at ``path`` into ``model`` (an SB3 PPO or sb3-contrib RecurrentPPO of the run's
    ``algo``, with ``RunningNormalization`` features); returns the ONNX metadata. ``WarmStartError`` names what
    does not match (algorithm, observation layout, layer shapes, normalisation)."""
    import torch

    from perception.observation import LAYOUT_VERSION
    from policies.obs_norm import extra_features_mismatch, normalizers

    path = Path(path)
    meta, tensors = read_actor(path)
    if algo not in ("ppo", "recurrent-ppo"):
        raise WarmStartError(f"--init-from {path}: an ONNX actor seeds ppo or recurrent-ppo, not {algo}")
    if meta.get("algo") != algo:
        raise WarmStartError(f"--init-from {path} is a {meta.get('algo')} actor, this run is {algo}")
    if meta.get("obs_layout") != LAYOUT_VERSION:
        raise WarmStartError(f"--init-from {path} reads observation layout {meta.get('obs_layout')}, this run "
                             f"layout {LAYOUT_VERSION} (retrain)")
    norms = normalizers(model)
    if not norms:
        raise WarmStartError(f"--init-from {path} was trained with --normalize-obs: add it")
    why = extra_features_mismatch(f"--init-from {path}", meta.get("extra_features"), model)
    if why:
        raise WarmStartError(why)
    state = model.policy.state_dict()
    for name, value in tensors.items():
        if name.startswith("norm_"):
            continue
        if name not in state:
            raise WarmStartError(f"--init-from {path} has a {name} this run's model lacks")
        if tuple(state[name].shape) != value.shape:
            raise WarmStartError(f"--init-from {path}: {name} has shape {value.shape}, this run's "
                                 f"{tuple(state[name].shape)} (another --lstm-hidden or net size)")
    for norm in norms:  # every check before the first copy: a refused model is left as it was
        if norm.mean.shape != tensors["norm_mean"].shape:
            raise WarmStartError(f"--init-from {path}: {tensors['norm_mean'].shape[0]} inputs, this run's "
                                 f"{norm.mean.shape[0]}")
    with torch.no_grad():
        params = dict(model.policy.named_parameters())
        for name, value in tensors.items():
            if not name.startswith("norm_"):
                params[name].copy_(torch.as_tensor(value))
        for norm in norms:
            norm.mean.copy_(torch.as_tensor(tensors["norm_mean"]))
            var = tensors["norm_divisor"].astype(np.float64) ** 2 - norm.floor.double().numpy()
            norm.var.copy_(torch.as_tensor(np.maximum(var, 0.0), dtype=torch.float32))
            # the statistics weigh as many observations as the model saw, so they move no faster than they did
            norm.count.fill_(float(meta.get("model_timesteps") or meta.get("timesteps_trained") or 1e6))
    return meta


def actor_parameters(model) -> list:
    """The parameters of ``model``'s actor (MLP, action layer, std, actor LSTM), which the critic warm-up
    freezes; the critic's and the shared normaliser's (buffers, no parameters) are not among them."""
    import torch

    policy = model.policy
    modules = [policy.mlp_extractor.policy_net, policy.action_net]
    if getattr(policy, "lstm_actor", None) is not None:
        modules.append(policy.lstm_actor)
    out = [p for m in modules for p in m.parameters()]
    if isinstance(getattr(policy, "log_std", None), torch.nn.Parameter):
        out.append(policy.log_std)
    return out


__all__ = ["WarmStartError", "actor_parameters", "load_actor", "read_actor"]
