"""A learned residual on the scripted policy: the scripted state machine decides, a small network corrects
its motion command. numpy + onnxruntime only (the robot runs it without torch).

Each step::

    scripted_action = scripted(observation)                  # the state machine, with its memory
    features = residual_features(observation, scripted_action, scripted.snapshot, field)
    delta = network(features)                                 # (3,) in [-1, 1]
    action[:3] = clip(scripted_action[:3] + scale * delta)    # vx, vy, omega
    action[3:] = scripted_action[3:]                          # dribbler and kick stay the script's
    action = scripted.shield(action, scripted_action)         # no faster at a line or defense area

The network sees what the memoryless learned policies lack: the state machine's stage and its localised
pose (``ScriptedPolicy.snapshot``). A zero network is the scripted policy itself, which is where training
starts (``policies.residual_env``).

A *gated* residual (metadata ``gate: true``) also takes one decision of the state machine's: a fourth output
above ``TRUST_THRESHOLD`` in approach or localise calls ``ScriptedPolicy.trust_pose`` (go for the ball with
the pose as it is instead of stopping to watch the goal, the longest phase of a scoring trial). It acts from
the next step on and, as every output, is 0 for a zero network: the scripted policy.

Feature layout (``residual_feature_size(gated, layout)`` float32): the observation (raw, the network scales
it; of the observation layout version the model was trained on: ``LAYOUT_SIZES[layout]`` floats, the
prefix of the current vector, see ``policies.onnx_policy``), the scripted action (5), a one-hot of the scripted state (``STATE_NAMES``), then ``localised`` (1
if the scripted policy has a pose), the pose's x / half length, y / half width, cos and sin of its heading
(attack frame: the target goal at +x; zeros when not localised); gated, then ``GATE_FEATURES``: the pose fit's
position std (m, clipped to 1; 1 without a fit) and the time spent in localise / ``LOOK_TIME_SCALE``
(clipped to 1).
"""

from __future__ import annotations

import math
from pathlib import Path
from typing import Any

import numpy as np

from perception.action import ACTION_SIZE
from perception.field import FieldGeometry
from perception.observation import LAYOUT_SIZES, LAYOUT_VERSION, OBS_SIZE
from policies.onnx_policy import OnnxNetwork, PolicyFileError, as_observation, model_layout
from policies.scripted import ScriptedParams, ScriptedPolicy, Snapshot, State, canonical_task

STATE_NAMES: tuple[str, ...] = tuple(s.value for s in State)
POSE_FEATURES: tuple[str, ...] = ("localised", "pose_x", "pose_y", "pose_cos", "pose_sin")
RESIDUAL_FEATURE_SIZE = OBS_SIZE + ACTION_SIZE + len(STATE_NAMES) + len(POSE_FEATURES)
GATE_FEATURES: tuple[str, ...] = ("pose_std", "look_time")
RESIDUAL_SIZE = 3
"""The corrected action elements: vx, vy, omega."""
TRUST_THRESHOLD = 0.5
"""A gated residual's fourth output above this trusts the pose (``ScriptedPolicy.trust_pose``)."""
LOOK_TIME_SCALE = 10.0
DEFAULT_SCALE = 0.5


def residual_feature_size(gated: bool = False, layout: int = LAYOUT_VERSION) -> int:
    """Length of the features of a (gated) residual trained on observation layout ``layout``."""
    return RESIDUAL_FEATURE_SIZE - OBS_SIZE + LAYOUT_SIZES[layout] + (len(GATE_FEATURES) if gated else 0)


def residual_output_size(gated: bool = False) -> int:
    return RESIDUAL_SIZE + (1 if gated else 0)


def residual_features(observation: np.ndarray, scripted_action: np.ndarray, snapshot: Snapshot,
                      field: FieldGeometry, gated: bool = False, layout: int = LAYOUT_VERSION) -> np.ndarray:
    """The network input (``residual_feature_size(gated, layout)``,) float32 from a current-layout
    observation, the scripted action and the scripted policy's ``snapshot`` after that action; see the
    module docstring."""
    f = np.zeros(residual_feature_size(gated, layout), dtype=np.float32)
    n = LAYOUT_SIZES[layout]
    f[:n] = observation[:n]
    f[n : n + ACTION_SIZE] = scripted_action
    base = n + ACTION_SIZE
    f[base + STATE_NAMES.index(snapshot.state.value)] = 1.0
    base += len(STATE_NAMES)
    pose = snapshot.pose
    if pose is not None:
        f[base : base + 5] = (1.0, pose.x / field.half_length, pose.y / field.half_width, math.cos(pose.theta),
                              math.sin(pose.theta))
    if gated:
        g = base + len(POSE_FEATURES)
        sigma = snapshot.pose_sigma
        f[g] = 1.0 if sigma is None else min(float(sigma), 1.0)
        f[g + 1] = min(float(snapshot.look_time) / LOOK_TIME_SCALE, 1.0)
    return f


def combine(scripted_action: np.ndarray, delta: np.ndarray, scale: float) -> np.ndarray:
    """The executed action: the scripted one with ``scale * delta[:3]`` added to vx, vy and omega (clipped);
    ``delta`` is a residual's output, (3,) or gated (4,)."""
    d = np.asarray(delta, dtype=np.float32)
    if d.shape not in ((RESIDUAL_SIZE,), (RESIDUAL_SIZE + 1,)):
        raise ValueError(f"a residual has {RESIDUAL_SIZE} or {RESIDUAL_SIZE + 1} outputs, got shape {d.shape}")
    action = np.array(scripted_action, dtype=np.float32, copy=True)
    d = np.clip(d[:RESIDUAL_SIZE], -1.0, 1.0)
    action[:RESIDUAL_SIZE] = np.clip(action[:RESIDUAL_SIZE] + scale * d, -1.0, 1.0)
    return action


def residual_action(scripted: ScriptedPolicy, scripted_action: np.ndarray, delta: np.ndarray,
                    scale: float) -> np.ndarray:
    """The executed action: ``combine``, then ``scripted.shield``: the correction may not drive the robot
    towards a defense area beyond the script's own limits (by the script's pose, else its
    pose estimate)."""
    return scripted.shield(combine(scripted_action, delta, scale), scripted_action)


def apply_gate(scripted: ScriptedPolicy, delta: np.ndarray) -> bool:
    """A gated residual's decision: trust the pose when the fourth output is above ``TRUST_THRESHOLD`` in
    approach or localise. Returns whether it did (False for an ungated, three-output ``delta``)."""
    if len(delta) <= RESIDUAL_SIZE or delta[RESIDUAL_SIZE] <= TRUST_THRESHOLD:
        return False
    return scripted.trust_pose()


class ResidualPolicy:
    """``action = policy(observation)``: the scripted policy of the file's task plus the file's correction.

    ``field`` must be the field the robot plays on (the scripted part plans with its lines; the field the
    file was trained on is in its metadata, but the robot may play elsewhere). ``reset()`` resets the
    scripted part (call it between trials)."""

    def __init__(self, path: str | Path, field: FieldGeometry, network: OnnxNetwork | None = None,
                 intra_op_threads: int = 1) -> None:
        self._net = network or OnnxNetwork(path, intra_op_threads)
        self.path = self._net.path
        self.metadata = self._net.metadata
        if self._net.kind != "residual":
            raise PolicyFileError(f"ONNX policy {self.path} is not a residual policy (kind {self._net.kind!r})")
        meta = self.metadata
        gate = meta.get("gate", False)
        if not isinstance(gate, bool):
            raise PolicyFileError(f"residual policy {self.path}: metadata gate must be true or false, got {gate!r}")
        self.gated = gate
        width = self._net.input_width
        rest = residual_feature_size(gate) - OBS_SIZE
        self.obs_layout = model_layout(self.path, meta, None if width is None else width - rest)
        self._net.check_sizes(residual_feature_size(gate, self.obs_layout), residual_output_size(gate),
                              f"residual feature vector (observation layout {self.obs_layout})",
                              "gated residual" if gate else "residual")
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
        self.field = field
        self.task = task
        self.scripted = ScriptedPolicy(task, ScriptedParams(field=field))
        self._last_delta = np.zeros(residual_output_size(self.gated), dtype=np.float32)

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
        features = residual_features(obs, base, self.scripted.snapshot, self.field, self.gated, self.obs_layout)
        delta = np.clip(self._net.run(features[None])[0], -1.0, 1.0)
        self._last_delta = delta
        action = residual_action(self.scripted, base, delta, self.scale)
        apply_gate(self.scripted, delta)
        return action
