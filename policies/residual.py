"""A learned residual on the scripted policy: the scripted state machine decides, a small network corrects
its motion command. numpy + onnxruntime only (the robot runs it without torch).

Each step::

    scripted_action = scripted(observation)                  # the state machine, with its memory
    features = residual_features(observation, scripted_action, scripted.info, field)
    delta = network(features)                                 # (3,) in [-1, 1]
    action[:3] = clip(scripted_action[:3] + scale * delta)    # vx, vy, omega
    action[3:] = scripted_action[3:]                          # dribbler and kick stay the script's

The network sees what the memoryless learned policies lack: the state machine's stage and its localised
pose (``ScriptedPolicy.info``). A zero network is the scripted policy itself, which is where training
starts (``policies.residual_train``).

Feature layout (``RESIDUAL_FEATURE_SIZE`` float32): the observation (``OBS_SIZE``, raw; the network scales
it), the scripted action (5), a one-hot of the scripted state (``STATE_NAMES``), then ``localised`` (1 if
the scripted policy has a pose), the pose's x / half length, y / half width, cos and sin of its heading
(attack frame: the target goal at +x; zeros when not localised).
"""

from __future__ import annotations

import math
from pathlib import Path
from typing import Any, Mapping

import numpy as np

from perception.field import FieldGeometry, get_field
from perception.observation import OBS_SIZE
from policies.onnx_policy import OnnxNetwork, PolicyFileError, as_observation
from policies.scripted import ScriptedParams, ScriptedPolicy, State, canonical_task
from ssl_blackout_env.action import ACTION_SIZE

STATE_NAMES: tuple[str, ...] = tuple(s.value for s in State)
POSE_FEATURES: tuple[str, ...] = ("localised", "pose_x", "pose_y", "pose_cos", "pose_sin")
RESIDUAL_FEATURE_SIZE = OBS_SIZE + ACTION_SIZE + len(STATE_NAMES) + len(POSE_FEATURES)
RESIDUAL_SIZE = 3
"""The corrected action elements: vx, vy, omega."""
DEFAULT_SCALE = 0.5


def residual_features(observation: np.ndarray, scripted_action: np.ndarray, scripted_info: Mapping[str, Any],
                      field: FieldGeometry) -> np.ndarray:
    """The network input (``RESIDUAL_FEATURE_SIZE``,) float32; see the module docstring."""
    f = np.zeros(RESIDUAL_FEATURE_SIZE, dtype=np.float32)
    f[:OBS_SIZE] = observation
    f[OBS_SIZE : OBS_SIZE + ACTION_SIZE] = scripted_action
    base = OBS_SIZE + ACTION_SIZE
    f[base + STATE_NAMES.index(scripted_info["state"])] = 1.0
    pose = scripted_info.get("pose")
    if pose is not None:
        base += len(STATE_NAMES)
        x, y, theta = pose
        f[base : base + 5] = (1.0, x / field.half_length, y / field.half_width, math.cos(theta), math.sin(theta))
    return f


def combine(scripted_action: np.ndarray, delta: np.ndarray, scale: float) -> np.ndarray:
    """The executed action: the scripted one with ``scale * delta`` added to vx, vy and omega (clipped)."""
    action = np.array(scripted_action, dtype=np.float32, copy=True)
    d = np.clip(np.asarray(delta, dtype=np.float32).reshape(RESIDUAL_SIZE), -1.0, 1.0)
    action[:RESIDUAL_SIZE] = np.clip(action[:RESIDUAL_SIZE] + scale * d, -1.0, 1.0)
    return action


class ResidualPolicy:
    """``action = policy(observation)``: the scripted policy of the file's task plus the file's correction.

    ``field`` must be the field the robot plays on (the scripted part plans with its lines); default the
    field recorded in the file. ``reset()`` resets the scripted part (call it between trials)."""

    def __init__(self, path: str | Path, field: FieldGeometry | None = None, network: OnnxNetwork | None = None,
                 intra_op_threads: int = 1) -> None:
        self._net = network or OnnxNetwork(path, intra_op_threads)
        self.path = self._net.path
        self.metadata = self._net.metadata
        if self._net.kind != "residual":
            raise PolicyFileError(f"ONNX policy {self.path} is not a residual policy (kind {self._net.kind!r})")
        self._net.check_sizes(RESIDUAL_FEATURE_SIZE, RESIDUAL_SIZE, "residual feature vector", "residual")
        meta = self.metadata
        try:
            task = canonical_task(meta["task"])
            self.scale = float(meta["residual_scale"])
            states = tuple(meta["states"])
        except (KeyError, TypeError, ValueError) as exc:
            raise PolicyFileError(f"residual policy {self.path}: metadata lacks a valid task, residual_scale "
                                  f"or states ({exc})") from exc
        if states != STATE_NAMES:
            raise PolicyFileError(f"residual policy {self.path} was trained with scripted states {list(states)}, "
                                  f"this version has {list(STATE_NAMES)}: retrain it")
        if not (math.isfinite(self.scale) and 0 < self.scale <= 2):
            raise PolicyFileError(f"residual policy {self.path}: residual_scale {self.scale} is not in (0, 2]")
        if field is None:
            field = get_field(str(meta.get("field", "division_b")))
        self.field = field
        self.task = task
        self.scripted = ScriptedPolicy(task, ScriptedParams(field=field))
        self._last_delta = np.zeros(RESIDUAL_SIZE, dtype=np.float32)

    def reset(self) -> None:
        self.scripted.reset()
        self._last_delta[:] = 0.0

    @property
    def info(self) -> dict[str, Any]:
        return {"policy": "residual", "path": str(self.path), "scripted": self.scripted.info,
                "delta": self._last_delta.tolist(), **self.metadata}

    def __call__(self, observation: np.ndarray) -> np.ndarray:
        return self.act(observation)

    def act(self, observation: np.ndarray) -> np.ndarray:
        obs = as_observation(observation)
        base = self.scripted(obs)
        features = residual_features(obs, base, self.scripted.info, self.field)
        delta = np.clip(self._net.run(features[None])[0], -1.0, 1.0)
        self._last_delta = delta
        return combine(base, delta, self.scale)
