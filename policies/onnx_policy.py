"""Run an exported policy with onnxruntime: numpy + onnxruntime only, so the robot needs no torch.

Two kinds of file, told apart by the ``kind`` metadata entry (written by ``policies.export``):

* ``policy`` (the default when the entry is missing): ``obs`` float32 (batch, n), the raw observation
  vector of ``perception.observation`` (any scaling is inside the graph) -> ``action`` float32 (batch, 5)
  in [-1, 1], the deterministic action in the layout of ``perception.action``. ``OnnxPolicy`` runs it.
  A recurrent policy (``policies.recurrent_export``, metadata ``recurrent``) has the inputs
  ``RECURRENT_INPUTS`` (the observation, an episode-start flag and its LSTM state) and the outputs
  ``RECURRENT_OUTPUTS`` (the action and the next state); ``OnnxPolicy`` carries the state from step to
  step and zeroes it in ``reset()`` (a new trial).
* ``residual``: a correction of the scripted policy's motion command; ``policies.residual.ResidualPolicy``
  runs it (``policies.loader.load_onnx_policy`` picks the class by the file's kind).

Observation layouts: a file says which layout version of ``perception.observation`` it was trained on in
its ``obs_layout`` metadata entry (written by ``policies.export`` since layout 2); a file without it (the
policies shipped before layout 2) is of the version whose vector length matches its input. The policy
classes take current-layout observations and feed a model of an older version the prefix it knows
(``perception.observation.layout_prefix``: each version appends to the one before). A model of an unknown
version, or whose metadata and input size disagree, is refused with a ``PolicyFileError`` naming both
layouts.
"""

from __future__ import annotations

import json
from pathlib import Path
from typing import Any

import numpy as np

from perception.action import ACTION_SIZE
from perception.observation import (LAYOUT_SIZES, LAYOUT_VERSION, OBS_SIZE, LayoutError, check_layout,
                                    layout_version_of)

POLICY_KINDS = ("policy", "residual")
RECURRENT_INPUTS = ("obs", "episode_start", "state_h", "state_c")
RECURRENT_OUTPUTS = ("action", "state_h_out", "state_c_out")


class PolicyFileError(ValueError):
    """A policy file that cannot be used; the message names the file and the problem."""


def as_observation(observation) -> np.ndarray:
    """``observation`` as a float32 (OBS_SIZE,) array; ``ValueError`` for a wrong shape or non-finite values."""
    obs = np.asarray(observation, dtype=np.float32)
    if obs.shape != (OBS_SIZE,):
        raise ValueError(f"observation must have shape ({OBS_SIZE},), got {obs.shape}")
    if not np.all(np.isfinite(obs)):
        raise ValueError("observation contains non-finite values")
    return obs


def model_layout(path, metadata: dict[str, Any], obs_width: int | None) -> int:
    """The observation layout version a model file was trained on: its ``obs_layout`` metadata, else the
    version of its observation width ``obs_width`` (None: unknown, then the current one); checked against
    the width and a legacy ``obs_size`` entry. ``PolicyFileError`` (one line, both layouts) otherwise."""
    what = f"ONNX policy {path}"
    size = metadata.get("obs_size")
    if obs_width is None and isinstance(size, int) and not isinstance(size, bool):
        obs_width = size
    elif size is not None and obs_width is not None and size != obs_width:
        raise PolicyFileError(f"{what} records obs_size {size} but takes {obs_width}-float observations")
    try:
        if "obs_layout" in metadata:
            return check_layout(metadata["obs_layout"], obs_width, what)
        if obs_width is None:
            return LAYOUT_VERSION
        version = layout_version_of(obs_width)
        if version is None:
            raise LayoutError(f"{what} takes {obs_width}-float observations, which is no observation layout "
                              f"this version knows ({', '.join(f'{v}: {n}' for v, n in LAYOUT_SIZES.items())}); "
                              f"this version's layout is {LAYOUT_VERSION} ({OBS_SIZE} floats)")
        return version
    except LayoutError as exc:
        raise PolicyFileError(str(exc)) from None


class OnnxNetwork:
    """An ONNX model with one float32 input (batch, ``input_size``) and an output (batch, ``output_size``).

    ``metadata`` holds the model's custom metadata, JSON-decoded where possible. Sizes of None are taken
    from the model (``check_sizes`` validates them later)."""

    def __init__(self, path: str | Path, intra_op_threads: int = 1) -> None:
        import onnxruntime as ort

        self.path = Path(path)
        if not self.path.is_file():
            raise FileNotFoundError(f"ONNX policy file not found: {self.path}")
        options = ort.SessionOptions()
        options.intra_op_num_threads = max(1, int(intra_op_threads))
        options.inter_op_num_threads = 1
        try:
            self._session = ort.InferenceSession(str(self.path), options, providers=["CPUExecutionProvider"])
        except Exception as exc:  # onnxruntime raises its own exception types for malformed files
            raise PolicyFileError(f"cannot load ONNX policy {self.path}: {exc}") from exc
        inputs = self._session.get_inputs()
        outputs = self._session.get_outputs()
        self.recurrent = (tuple(i.name for i in inputs) == RECURRENT_INPUTS
                          and tuple(o.name for o in outputs) == RECURRENT_OUTPUTS)
        """Inputs and outputs of a recurrent policy (``run_recurrent``)."""
        self.state_shape: tuple[int, int] | None = None
        """(layers, hidden) of a recurrent policy's state."""
        if self.recurrent:
            shape = inputs[2].shape
            if len(shape) != 3 or not all(isinstance(v, int) for v in (shape[0], shape[2])) or inputs[3].shape != shape:
                raise PolicyFileError(f"ONNX policy {self.path}: state inputs of shape {shape} and {inputs[3].shape}, "
                                      "not (layers, batch, hidden) both")
            self.state_shape = (shape[0], shape[2])
        elif len(inputs) != 1 or len(outputs) < 1:
            raise PolicyFileError(
                f"ONNX policy {self.path} must have one input and an action output, "
                f"has inputs {[i.name for i in inputs]} and outputs {[o.name for o in outputs]}"
            )
        self._input = inputs[0].name
        self._output = outputs[0].name
        self.input_shape = inputs[0].shape
        self.output_shape = outputs[0].shape
        meta = self._session.get_modelmeta().custom_metadata_map
        self.metadata: dict[str, Any] = {}
        for key, value in meta.items():
            try:
                self.metadata[key] = json.loads(value)
            except (TypeError, ValueError):
                self.metadata[key] = value
        kind = self.metadata.get("kind", "policy")
        if kind not in POLICY_KINDS:
            raise PolicyFileError(f"ONNX policy {self.path} has kind {kind!r}; this version knows {list(POLICY_KINDS)}")
        self.kind: str = kind

    @property
    def input_width(self) -> int | None:
        """The input's second dimension, None when the model leaves it dynamic."""
        shape = self.input_shape
        return shape[1] if len(shape) == 2 and isinstance(shape[1], int) else None

    def check_sizes(self, input_size: int, output_size: int, input_what: str, output_what: str) -> None:
        """Refuse a model whose input or output width differs from the ones given."""
        in_shape, out_shape = self.input_shape, self.output_shape
        if len(in_shape) != 2 or (isinstance(in_shape[1], int) and in_shape[1] != input_size):
            raise PolicyFileError(
                f"ONNX policy {self.path} expects input shape {in_shape}, this project's {input_what} is "
                f"(batch, {input_size})"
            )
        if len(out_shape) != 2 or (isinstance(out_shape[1], int) and out_shape[1] != output_size):
            raise PolicyFileError(
                f"ONNX policy {self.path} outputs shape {out_shape}, the {output_what} is (batch, {output_size})"
            )

    def run(self, inputs: np.ndarray) -> np.ndarray:
        """The model's output for float32 inputs (n, input_size), which must be finite."""
        if not np.all(np.isfinite(inputs)):
            raise ValueError("observation contains non-finite values")
        (out,) = self._session.run([self._output], {self._input: inputs})[:1]
        return np.asarray(out, dtype=np.float32)

    def run_recurrent(self, inputs: np.ndarray, episode_start: np.ndarray, state: tuple[np.ndarray, np.ndarray]):
        """A recurrent model's (output, next state) for float32 inputs (n, input_size), episode-start flags
        (n,) and the state (h, c), each (layers, n, hidden)."""
        if not np.all(np.isfinite(inputs)):
            raise ValueError("observation contains non-finite values")
        feed = dict(zip(RECURRENT_INPUTS, (inputs, np.asarray(episode_start, dtype=np.float32), *state)))
        out, h, c = self._session.run(list(RECURRENT_OUTPUTS), feed)
        return np.asarray(out, dtype=np.float32), (h, c)


class OnnxPolicy:
    """``action = policy(observation)`` with an ONNX model of kind ``policy``. A feed-forward model is
    stateless; a recurrent one's state is carried between calls and zeroed by ``reset()`` (call it at the
    start of every trial, as the benchmark and the robot program do).

    ``metadata`` holds the model's custom metadata (task, algo, obs_layout, obs_size, action_size, ...);
    ``obs_layout`` the layout version it was trained on (see the module docstring). Observations are always
    of the current layout (``OBS_SIZE``).
    """

    def __init__(self, path: str | Path, intra_op_threads: int = 1, network: OnnxNetwork | None = None) -> None:
        self._net = network or OnnxNetwork(path, intra_op_threads)
        self.path = self._net.path
        self.metadata = self._net.metadata
        if self._net.kind != "policy":
            raise PolicyFileError(f"ONNX policy {self.path} is a {self._net.kind} model: load it with "
                                  "policies.loader.load_onnx_policy")
        self.obs_layout = model_layout(self.path, self.metadata, self._net.input_width)
        self._width = LAYOUT_SIZES[self.obs_layout]
        self._net.check_sizes(self._width, ACTION_SIZE, f"observation (layout {self.obs_layout})", "action")
        self.recurrent = self._net.recurrent
        self._state: tuple[np.ndarray, np.ndarray] | None = None

    def reset(self) -> None:
        """A new trial: a recurrent model's state starts from zero (a feed-forward model has none)."""
        self._state = None

    @property
    def info(self) -> dict[str, Any]:
        return {"policy": "onnx", "path": str(self.path), **self.metadata}

    def __call__(self, observation: np.ndarray) -> np.ndarray:
        return self.act(observation)

    def act(self, observation: np.ndarray) -> np.ndarray:
        """One action, float32 (5,), for one observation (OBS_SIZE,)."""
        return self.act_batch(as_observation(observation)[None])[0]

    def act_batch(self, observations: np.ndarray) -> np.ndarray:
        """Actions (n, 5) for observations (n, OBS_SIZE) (a recurrent model: one step of n trials)."""
        obs = np.asarray(observations, dtype=np.float32)
        if obs.ndim != 2 or obs.shape[1] != OBS_SIZE:
            raise ValueError(f"observations must have shape (n, {OBS_SIZE}), got {obs.shape}")
        inputs = np.ascontiguousarray(obs[:, : self._width])
        if not self.recurrent:
            return np.clip(self._net.run(inputs), -1.0, 1.0)
        n = len(inputs)
        layers, hidden = self._net.state_shape
        if self._state is None:
            state = (np.zeros((layers, n, hidden), np.float32), np.zeros((layers, n, hidden), np.float32))
            start = np.ones(n, np.float32)
        elif self._state[0].shape[1] != n:
            raise ValueError(f"a recurrent policy stepped with {self._state[0].shape[1]} observations at a time "
                             f"got {n}; reset() it first")
        else:
            state, start = self._state, np.zeros(n, np.float32)
        action, self._state = self._net.run_recurrent(inputs, start, state)
        return np.clip(action, -1.0, 1.0)


def check_task(network: OnnxNetwork, task: str) -> None:
    """Refuse (``PolicyFileError``) a file whose metadata names another task than ``task``; files without a
    ``task`` entry pass."""
    trained = network.metadata.get("task")
    if trained is None:
        return
    from policies.scripted import canonical_task

    if canonical_task(str(trained)) != canonical_task(task):
        raise PolicyFileError(f"{network.path} is a policy for task {trained!r}, not {task!r}")
