"""Object detector runtime: an ONNX model run with onnxruntime on BGR camera frames.

The model file describes itself in its ONNX ``metadata_props`` (written by ``perception.detector_train``):

=================  =====================================================================================
key                value
=================  =====================================================================================
``classes``        JSON list of class names, index = class id (robot, ball, goal = ``ObjectClass``)
``input_width``    network input width in pixels
``input_height``   network input height in pixels
``mean``, ``std``  JSON lists of 3 floats, normalisation ``(pixel - mean) / std`` on 0..255 values, in
                   the channel order of ``color``
``color``          ``RGB`` or ``BGR``: channel order the network expects
``resize``         ``letterbox`` (keep aspect, pad with ``pad_value``, centred) or ``resize`` (stretch)
``pad_value``      letterbox padding grey level 0..255
``output_format``  ``xyxy_scores``: one output (1, P, 4 + C): box corners in input pixels, then per-class
                   probabilities in [0, 1]
=================  =====================================================================================

A model that lacks any of these is refused with an error naming the missing keys. ``Detector.detect`` returns
``perception.detection.Detection`` objects whose boxes are in pixels of the frame passed in.

Execution providers default to TensorRT (FP16, engine cache) -> CUDA -> CPU, keeping only those that the
installed onnxruntime offers; see docs/detector.md for the Jetson path.
"""

from __future__ import annotations

import json
import os
from dataclasses import dataclass
from pathlib import Path
from typing import Any, Sequence

import cv2
import numpy as np

from perception.detection import Detection

DEFAULT_MODEL = Path(__file__).resolve().parents[1] / "models" / "detector.onnx"
REQUIRED_METADATA = ("classes", "input_width", "input_height", "mean", "std", "color", "resize", "pad_value",
                     "output_format")
OUTPUT_FORMATS = ("xyxy_scores",)
DEFAULT_ENGINE_CACHE = Path(os.environ.get("SSL_BLACKOUT_TRT_CACHE", Path.home() / ".cache" / "ssl-blackout" / "trt"))

ProviderSpec = str | tuple[str, dict[str, Any]]


class ModelFormatError(ValueError):
    """A model file that cannot be used as a detector; the message says why."""


@dataclass(frozen=True)
class ModelSpec:
    """What the runtime needs to know about a detector model, read from its metadata."""

    classes: tuple[str, ...]
    input_width: int
    input_height: int
    mean: tuple[float, float, float]
    std: tuple[float, float, float]
    color: str
    resize: str
    pad_value: float
    output_format: str

    def __post_init__(self) -> None:
        if not self.classes:
            raise ModelFormatError("model metadata 'classes' is empty")
        if self.input_width < 1 or self.input_height < 1:
            raise ModelFormatError(f"model input size {self.input_width}x{self.input_height} is not positive")
        if len(self.mean) != 3 or len(self.std) != 3 or any(s <= 0 for s in self.std):
            raise ModelFormatError(f"model mean/std must be 3 numbers each, std > 0; got {self.mean}, {self.std}")
        if self.color not in ("RGB", "BGR"):
            raise ModelFormatError(f"model metadata 'color' must be RGB or BGR, got {self.color!r}")
        if self.resize not in ("letterbox", "resize"):
            raise ModelFormatError(f"model metadata 'resize' must be letterbox or resize, got {self.resize!r}")
        if self.output_format not in OUTPUT_FORMATS:
            raise ModelFormatError(f"model output_format {self.output_format!r} is not one of {OUTPUT_FORMATS}")

    @classmethod
    def from_metadata(cls, meta: dict[str, str], source: str = "model") -> "ModelSpec":
        missing = [k for k in REQUIRED_METADATA if k not in meta]
        if missing:
            raise ModelFormatError(
                f"{source} lacks detector metadata {missing}; export it with perception.detector_train "
                f"(it writes {list(REQUIRED_METADATA)})"
            )
        try:
            return cls(
                classes=tuple(str(c) for c in json.loads(meta["classes"])),
                input_width=int(meta["input_width"]),
                input_height=int(meta["input_height"]),
                mean=tuple(float(v) for v in json.loads(meta["mean"])),
                std=tuple(float(v) for v in json.loads(meta["std"])),
                color=meta["color"],
                resize=meta["resize"],
                pad_value=float(meta["pad_value"]),
                output_format=meta["output_format"],
            )
        except (json.JSONDecodeError, TypeError, ValueError) as exc:
            if isinstance(exc, ModelFormatError):
                raise
            raise ModelFormatError(f"{source} has malformed detector metadata: {exc}") from exc

    def to_metadata(self) -> dict[str, str]:
        return {
            "classes": json.dumps(list(self.classes)),
            "input_width": str(self.input_width),
            "input_height": str(self.input_height),
            "mean": json.dumps(list(self.mean)),
            "std": json.dumps(list(self.std)),
            "color": self.color,
            "resize": self.resize,
            "pad_value": str(self.pad_value),
            "output_format": self.output_format,
        }


@dataclass(frozen=True)
class Transform:
    """Frame -> network input mapping: ``input = frame * scale + pad`` per axis (pixels)."""

    scale_x: float
    scale_y: float
    pad_x: float
    pad_y: float
    frame_width: int
    frame_height: int

    def to_frame(self, boxes: np.ndarray) -> np.ndarray:
        """Boxes (N, 4) xyxy in network-input pixels -> frame pixels, clipped to the frame."""
        out = np.empty_like(boxes, dtype=np.float64)
        out[:, [0, 2]] = (boxes[:, [0, 2]] - self.pad_x) / self.scale_x
        out[:, [1, 3]] = (boxes[:, [1, 3]] - self.pad_y) / self.scale_y
        out[:, [0, 2]] = out[:, [0, 2]].clip(0, self.frame_width)
        out[:, [1, 3]] = out[:, [1, 3]].clip(0, self.frame_height)
        return out


def check_frame(frame: Any) -> np.ndarray:
    """Return ``frame`` if it is a BGR uint8 image (H, W, 3); raise a ValueError/TypeError naming the problem."""
    if not isinstance(frame, np.ndarray):
        raise TypeError(f"frame must be a numpy array (H, W, 3) uint8 BGR, got {type(frame).__name__}")
    if frame.dtype != np.uint8:
        raise ValueError(f"frame must be uint8 BGR (0..255), got dtype {frame.dtype}")
    if frame.ndim != 3 or frame.shape[2] != 3:
        raise ValueError(f"frame must have shape (H, W, 3) (BGR), got {frame.shape}")
    if frame.shape[0] < 2 or frame.shape[1] < 2:
        raise ValueError(f"frame is too small: {frame.shape}")
    return frame


def letterbox_transform(width: int, height: int, spec: ModelSpec) -> Transform:
    if spec.resize == "resize":
        return Transform(spec.input_width / width, spec.input_height / height, 0.0, 0.0, width, height)
    scale = min(spec.input_width / width, spec.input_height / height)
    new_w, new_h = max(1, round(width * scale)), max(1, round(height * scale))
    pad_x, pad_y = (spec.input_width - new_w) // 2, (spec.input_height - new_h) // 2
    return Transform(new_w / width, new_h / height, float(pad_x), float(pad_y), width, height)


def place_frame(frame_bgr: np.ndarray, spec: ModelSpec) -> tuple[np.ndarray, Transform]:
    """Resize or letterbox a BGR uint8 frame onto the network canvas (uint8, input_height x input_width x 3,
    still BGR) and return it with the mapping used."""
    h, w = frame_bgr.shape[:2]
    t = letterbox_transform(w, h, spec)
    new_w, new_h = round(w * t.scale_x), round(h * t.scale_y)
    interp = cv2.INTER_AREA if new_w < w else cv2.INTER_LINEAR
    resized = frame_bgr if (new_w, new_h) == (w, h) else cv2.resize(frame_bgr, (new_w, new_h), interpolation=interp)
    if (new_w, new_h) == (spec.input_width, spec.input_height):
        return np.ascontiguousarray(resized), t
    canvas = np.full((spec.input_height, spec.input_width, 3), int(round(spec.pad_value)), np.uint8)
    px, py = int(t.pad_x), int(t.pad_y)
    canvas[py:py + new_h, px:px + new_w] = resized
    return canvas, t


def normalize(canvas_bgr: np.ndarray, spec: ModelSpec) -> np.ndarray:
    """uint8 BGR canvas (H, W, 3) -> float32 (1, 3, H, W) in the model's colour order and normalisation."""
    img = canvas_bgr[..., ::-1] if spec.color == "RGB" else canvas_bgr
    mean = np.asarray(spec.mean, np.float32)
    inv_std = 1.0 / np.asarray(spec.std, np.float32)
    x = (img.astype(np.float32) - mean) * inv_std
    return np.ascontiguousarray(x.transpose(2, 0, 1)[None])


def preprocess(frame_bgr: np.ndarray, spec: ModelSpec) -> tuple[np.ndarray, Transform]:
    canvas, t = place_frame(check_frame(frame_bgr), spec)
    return normalize(canvas, spec), t


def box_iou(box: np.ndarray, boxes: np.ndarray) -> np.ndarray:
    """IoU of one xyxy box (4,) with boxes (N, 4); zero-area unions give 0."""
    x1 = np.maximum(box[0], boxes[:, 0])
    y1 = np.maximum(box[1], boxes[:, 1])
    x2 = np.minimum(box[2], boxes[:, 2])
    y2 = np.minimum(box[3], boxes[:, 3])
    inter = np.clip(x2 - x1, 0, None) * np.clip(y2 - y1, 0, None)
    area = (box[2] - box[0]) * (box[3] - box[1])
    areas = (boxes[:, 2] - boxes[:, 0]) * (boxes[:, 3] - boxes[:, 1])
    union = area + areas - inter
    return np.where(union > 0, inter / np.where(union > 0, union, 1.0), 0.0)


def nms(boxes: np.ndarray, scores: np.ndarray, iou_threshold: float) -> np.ndarray:
    """Greedy non-maximum suppression: indices of kept boxes, highest score first. A box is dropped when its
    IoU with an already kept box is strictly greater than ``iou_threshold``. Ties keep the lower index."""
    boxes = np.asarray(boxes, np.float64).reshape(-1, 4)
    scores = np.asarray(scores, np.float64).reshape(-1)
    if boxes.shape[0] != scores.shape[0]:
        raise ValueError(f"nms: {boxes.shape[0]} boxes but {scores.shape[0]} scores")
    order = np.argsort(-scores, kind="stable")
    keep: list[int] = []
    while order.size:
        i = order[0]
        keep.append(int(i))
        if order.size == 1:
            break
        rest = order[1:]
        order = rest[box_iou(boxes[i], boxes[rest]) <= iou_threshold]
    return np.asarray(keep, dtype=np.int64)


def batched_nms(boxes: np.ndarray, scores: np.ndarray, classes: np.ndarray, iou_threshold: float) -> np.ndarray:
    """Class-wise NMS: boxes of different classes never suppress each other. Indices sorted by score."""
    classes = np.asarray(classes).reshape(-1)
    keep = [np.flatnonzero(classes == c)[nms(boxes[classes == c], scores[classes == c], iou_threshold)]
            for c in np.unique(classes)]
    if not keep:
        return np.zeros(0, np.int64)
    keep_all = np.concatenate(keep)
    return keep_all[np.argsort(-np.asarray(scores)[keep_all], kind="stable")]


def postprocess(output: np.ndarray, transform: Transform, score_threshold: float, iou_threshold: float,
                max_detections: int = 100) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """Decode an ``xyxy_scores`` output (1, P, 4 + C): per point and class above the threshold one candidate,
    class-wise NMS, then boxes (N, 4) in frame pixels, scores (N,), classes (N,)."""
    out = np.asarray(output)
    if out.ndim != 3 or out.shape[0] != 1 or out.shape[2] < 5:
        raise ModelFormatError(f"detector output must be (1, P, 4 + C), got {out.shape}")
    boxes, probs = out[0, :, :4], out[0, :, 4:]
    pi, ci = np.nonzero(probs > score_threshold)
    scores = probs[pi, ci]
    if scores.size > 10 * max_detections:  # keep NMS cheap when the threshold is low
        top = np.argpartition(-scores, 10 * max_detections)[: 10 * max_detections]
        pi, ci, scores = pi[top], ci[top], scores[top]
    cand = boxes[pi].astype(np.float64)
    keep = batched_nms(cand, scores, ci, iou_threshold)[:max_detections]
    frame_boxes = transform.to_frame(cand[keep]) if keep.size else np.zeros((0, 4))
    return frame_boxes, scores[keep].astype(np.float64), ci[keep].astype(np.int64)


def default_providers(available: Sequence[str], engine_cache: Path = DEFAULT_ENGINE_CACHE) -> list[ProviderSpec]:
    """TensorRT (FP16, engine cache) -> CUDA -> CPU, restricted to ``available``; CPU always last."""
    wanted: list[ProviderSpec] = []
    if "TensorrtExecutionProvider" in available:
        wanted.append(("TensorrtExecutionProvider", {
            "trt_fp16_enable": True,
            "trt_engine_cache_enable": True,
            "trt_engine_cache_path": str(engine_cache),
        }))
    if "CUDAExecutionProvider" in available:
        wanted.append("CUDAExecutionProvider")
    wanted.append("CPUExecutionProvider")
    return wanted


class Detector:
    """ONNX detector. ``detect(frame_bgr)`` -> list of ``Detection`` (class, score, box in frame pixels).

    Arguments: ``model_path`` (ONNX file with the metadata in the module docstring), ``providers`` (onnxruntime
    provider names or (name, options) pairs; default TensorRT -> CUDA -> CPU as available), ``threads``
    (intra-op threads; None = onnxruntime's default), ``score_threshold`` in [0, 1], ``iou_threshold`` in
    [0, 1] for class-wise NMS, ``max_detections`` per frame, ``warmup`` runs on load."""

    def __init__(
        self,
        model_path: str | Path = DEFAULT_MODEL,
        providers: Sequence[ProviderSpec] | None = None,
        threads: int | None = None,
        score_threshold: float = 0.3,
        iou_threshold: float = 0.5,
        max_detections: int = 100,
        warmup: int = 2,
    ) -> None:
        import onnxruntime as ort

        if not (0.0 <= score_threshold <= 1.0):
            raise ValueError(f"score_threshold must be in [0, 1], got {score_threshold}")
        if not (0.0 <= iou_threshold <= 1.0):
            raise ValueError(f"iou_threshold must be in [0, 1], got {iou_threshold}")
        if max_detections < 1:
            raise ValueError(f"max_detections must be >= 1, got {max_detections}")
        if threads is not None and threads < 1:
            raise ValueError(f"threads must be >= 1 or None, got {threads}")
        path = Path(model_path)
        if not path.is_file():
            raise FileNotFoundError(f"detector model not found: {path}")
        self.model_path = path
        self.score_threshold = float(score_threshold)
        self.iou_threshold = float(iou_threshold)
        self.max_detections = int(max_detections)

        options = ort.SessionOptions()
        options.graph_optimization_level = ort.GraphOptimizationLevel.ORT_ENABLE_ALL
        options.execution_mode = ort.ExecutionMode.ORT_SEQUENTIAL
        options.inter_op_num_threads = 1
        if threads is not None:
            options.intra_op_num_threads = int(threads)
        available = ort.get_available_providers()
        if providers is None:
            providers = default_providers(available)
            if any(isinstance(p, tuple) and p[0] == "TensorrtExecutionProvider" for p in providers):
                DEFAULT_ENGINE_CACHE.mkdir(parents=True, exist_ok=True)
        else:
            names = [p[0] if isinstance(p, tuple) else p for p in providers]
            unknown = [n for n in names if n not in available]
            if unknown:
                raise ValueError(f"execution providers {unknown} are not available; this onnxruntime has {available}")
        try:
            self.session = ort.InferenceSession(str(path), options, providers=list(providers))
        except Exception as exc:  # onnxruntime raises its own pybind exception types
            raise ModelFormatError(f"cannot load detector model {path}: {exc}") from exc
        meta = self.session.get_modelmeta().custom_metadata_map
        self.spec = ModelSpec.from_metadata(meta, source=str(path))
        inputs, outputs = self.session.get_inputs(), self.session.get_outputs()
        if len(inputs) != 1 or len(outputs) != 1:
            raise ModelFormatError(f"{path}: expected one input and one output, got {len(inputs)} and {len(outputs)}")
        shape = list(inputs[0].shape)
        expected = [1, 3, self.spec.input_height, self.spec.input_width]
        if len(shape) != 4 or any(isinstance(s, int) and s != e for s, e in zip(shape, expected)):
            raise ModelFormatError(f"{path}: input shape {shape} does not match the metadata {expected}")
        self.input_name = inputs[0].name
        self.providers = self.session.get_providers()
        dummy = np.zeros((self.spec.input_height, self.spec.input_width, 3), np.uint8)
        for _ in range(max(0, warmup)):
            self.detect(dummy)

    @property
    def classes(self) -> tuple[str, ...]:
        return self.spec.classes

    def raw(self, frame_bgr: np.ndarray) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
        """Boxes (N, 4) xyxy in frame pixels, scores (N,), class ids (N,), sorted by score."""
        x, transform = preprocess(frame_bgr, self.spec)
        (out,) = self.session.run(None, {self.input_name: x})
        return postprocess(out, transform, self.score_threshold, self.iou_threshold, self.max_detections)

    def detect(self, frame_bgr: np.ndarray) -> list[Detection]:
        boxes, scores, classes = self.raw(frame_bgr)
        return [Detection(int(c), min(1.0, max(0.0, float(s))), tuple(b)) for b, s, c in zip(boxes, scores, classes)]

    __call__ = detect
