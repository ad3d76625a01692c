"""COCO box metrics (through faster-coco-eval) for YOLO-format datasets, and the dataset helpers the detector
training and evaluation share.

Dataset layout (as ../shared/ssl-dataset/train): ``images/NNNNN.jpg`` and ``labels/NNNNN.txt`` with one object
per line, ``class cx cy w h`` normalised to [0, 1]; an image without a label file has no objects.

Metrics are in percent: AP (IoU 0.50:0.95), AP50, AP75, APs/APm/APl (area < 32^2, < 96^2, larger, in pixels of
the evaluated image), AR1, AR10 (max 1 / 10 detections per image), and AP/AP50 per class. A metric with no
ground truth in its range (e.g. APl without large objects) is ``None``.
"""

from __future__ import annotations

import contextlib
import io
import re
from dataclasses import dataclass
from pathlib import Path
from typing import Callable, Iterable, Sequence

import numpy as np

CLASS_NAMES: tuple[str, ...] = ("robot", "ball", "goal")
METRIC_KEYS: tuple[str, ...] = ("AP", "AP50", "AP75", "APs", "APm", "APl", "AR1", "AR10")
# The paper's table (Melo & Barros, SSD MobileNet v2 on the SSL dataset), percent.
PAPER_METRICS: dict[str, float] = {"AP": 62.2, "AP50": 93.4, "APs": 35.0}

# Validation split of ../shared/ssl-dataset/train: contiguous frame-number blocks [start, stop). Frames within
# VAL_GUARD numbers of a block are dropped from training too, since neighbouring frames are near duplicates.
VAL_BLOCKS: tuple[tuple[int, int], ...] = ((120, 170), (440, 490), (780, 830))
VAL_GUARD = 3


@dataclass(frozen=True)
class Sample:
    """One labelled image: ``boxes`` (N, 4) xyxy in pixels, ``classes`` (N,) int."""

    image_path: Path
    width: int
    height: int
    boxes: np.ndarray
    classes: np.ndarray

    @property
    def frame(self) -> int:
        m = re.search(r"(\d+)$", self.image_path.stem)
        if m is None:
            raise ValueError(f"image name {self.image_path.name} carries no frame number")
        return int(m.group(1))


def read_yolo_labels(path: Path, width: int, height: int, num_classes: int) -> tuple[np.ndarray, np.ndarray]:
    """Boxes (N, 4) xyxy pixels and classes (N,) from a YOLO label file; malformed lines raise ValueError."""
    boxes, classes = [], []
    if path.is_file():
        for lineno, line in enumerate(path.read_text().splitlines(), 1):
            parts = line.split()
            if not parts:
                continue
            try:
                if len(parts) != 5:
                    raise ValueError(f"expected 5 fields, got {len(parts)}")
                cls = int(parts[0])
                cx, cy, w, h = (float(v) for v in parts[1:])
                if not (0 <= cls < num_classes):
                    raise ValueError(f"class {cls} outside 0..{num_classes - 1}")
                if not all(np.isfinite([cx, cy, w, h])) or w <= 0 or h <= 0:
                    raise ValueError("box must be finite with positive size")
            except ValueError as exc:
                raise ValueError(f"{path}:{lineno}: malformed YOLO label {line!r}: {exc}") from None
            x1, y1 = (cx - w / 2) * width, (cy - h / 2) * height
            x2, y2 = (cx + w / 2) * width, (cy + h / 2) * height
            if x2 <= 0 or y2 <= 0 or x1 >= width or y1 >= height:
                raise ValueError(
                    f"{path}:{lineno}: label box {line.strip()!r} lies entirely outside the {width}x{height} image"
                )
            boxes.append([max(0.0, x1), max(0.0, y1), min(width, x2), min(height, y2)])
            classes.append(cls)
    return np.asarray(boxes, np.float64).reshape(-1, 4), np.asarray(classes, np.int64)


def load_yolo_dataset(data_dir: str | Path, num_classes: int = len(CLASS_NAMES)) -> list[Sample]:
    """All images of ``data_dir/images`` (jpg/png) with their ``labels/*.txt``, sorted by name."""
    import cv2

    root = Path(data_dir)
    img_dir = root / "images"
    if not img_dir.is_dir():
        raise FileNotFoundError(f"{root} has no images/ folder (expected images/*.jpg and labels/*.txt)")
    paths = sorted(p for p in img_dir.iterdir() if p.suffix.lower() in (".jpg", ".jpeg", ".png"))
    if not paths:
        raise FileNotFoundError(f"{img_dir} contains no .jpg/.png images")
    samples = []
    for p in paths:
        img = read_image(p, cv2.IMREAD_UNCHANGED)
        h, w = img.shape[:2]
        boxes, classes = read_yolo_labels(root / "labels" / f"{p.stem}.txt", w, h, num_classes)
        samples.append(Sample(p, w, h, boxes, classes))
    return samples


def read_image(path: str | Path, flags: int | None = None) -> np.ndarray:
    """``cv2.imread`` that refuses what it would decode only in part: a JPEG without its end marker
    (truncated; OpenCV returns the top of the frame with grey below it) or a file it cannot decode.
    ValueError naming the file."""
    import cv2

    path = Path(path)
    if path.suffix.lower() in (".jpg", ".jpeg"):
        try:
            data = path.read_bytes()
        except OSError as exc:
            raise ValueError(f"cannot read image {path}: {exc.strerror or exc}") from None
        if not data.startswith(b"\xff\xd8"):
            raise ValueError(f"image {path} is not a JPEG file (no start marker)")
        if b"\xff\xd9" not in data[-1024:].rstrip(b"\0\r\n "):
            raise ValueError(f"image {path} is truncated (the JPEG has no end marker); re-copy or remove it")
    img = cv2.imread(str(path), cv2.IMREAD_COLOR if flags is None else flags)
    if img is None:
        raise ValueError(f"cannot read image {path}")
    return img


def dataset_classes(data_dir: str | Path) -> tuple[str, ...]:
    """The dataset's class names: ``classes.txt`` (one name a line) in DATA_DIR or its parent folder,
    else the project's ``CLASS_NAMES``."""
    root = Path(data_dir)
    for f in (root / "classes.txt", root.parent / "classes.txt"):
        if f.is_file():
            names = tuple(line.strip() for line in f.read_text().splitlines() if line.strip())
            if not names:
                raise ValueError(f"{f} lists no class names")
            return names
    return CLASS_NAMES


def in_val_blocks(frame: int, guard: int = 0) -> bool:
    return any(start - guard <= frame < stop + guard for start, stop in VAL_BLOCKS)


def split_train_val(samples: Sequence[Sample]) -> tuple[list[Sample], list[Sample]]:
    """Deterministic split by frame number: val = frames in VAL_BLOCKS; train = the rest minus the guard band."""
    val = [s for s in samples if in_val_blocks(s.frame)]
    train = [s for s in samples if not in_val_blocks(s.frame, VAL_GUARD)]
    return train, val


@dataclass(frozen=True)
class Prediction:
    """Detections of one image: boxes (N, 4) xyxy pixels, scores (N,), classes (N,)."""

    boxes: np.ndarray
    scores: np.ndarray
    classes: np.ndarray


def _pct(v: float) -> float | None:
    return None if v < 0 else round(float(v) * 100.0, 2)


def coco_metrics(
    ground_truth: Sequence[tuple[np.ndarray, np.ndarray]],
    predictions: Sequence[Prediction],
    class_names: Sequence[str] = CLASS_NAMES,
    image_sizes: Sequence[tuple[int, int]] | None = None,
) -> dict:
    """COCO bbox metrics. ``ground_truth[i]`` = (boxes (N, 4) xyxy px, classes (N,)) of image i, ``predictions[i]``
    its detections. Returns {AP, AP50, ..., AR10, per_class: {name: {AP, AP50}}, images, objects} in percent."""
    from faster_coco_eval import COCO, COCOeval_faster

    if len(ground_truth) != len(predictions):
        raise ValueError(f"{len(ground_truth)} ground-truth images but {len(predictions)} predictions")
    images, annotations, results = [], [], []
    for i, ((gt_boxes, gt_cls), pred) in enumerate(zip(ground_truth, predictions)):
        w, h = image_sizes[i] if image_sizes is not None else (1, 1)
        images.append({"id": i + 1, "width": int(w), "height": int(h)})
        for b, c in zip(np.asarray(gt_boxes, float).reshape(-1, 4), np.asarray(gt_cls).reshape(-1)):
            bw, bh = float(b[2] - b[0]), float(b[3] - b[1])
            annotations.append({"id": len(annotations) + 1, "image_id": i + 1, "category_id": int(c) + 1,
                                "bbox": [float(b[0]), float(b[1]), bw, bh], "area": bw * bh, "iscrowd": 0})
        pb = np.asarray(pred.boxes, float).reshape(-1, 4)
        ps = np.asarray(pred.scores, float).reshape(-1)
        if not np.all(np.isfinite(pb)) or not np.all(np.isfinite(ps)):
            raise ValueError(f"predictions of image {i} contain non-finite values")
        for b, s, c in zip(pb, ps, np.asarray(pred.classes).reshape(-1)):
            results.append({"image_id": i + 1, "category_id": int(c) + 1, "score": float(s),
                            "bbox": [float(b[0]), float(b[1]), float(b[2] - b[0]), float(b[3] - b[1])]})
    categories = [{"id": k + 1, "name": n} for k, n in enumerate(class_names)]
    out: dict = {k: 0.0 for k in METRIC_KEYS}
    out["per_class"] = {n: {"AP": 0.0, "AP50": 0.0} for n in class_names}
    out["images"], out["objects"] = len(images), len(annotations)
    if not annotations:
        raise ValueError("no ground-truth objects to evaluate against")
    if not results:
        return out
    with contextlib.redirect_stdout(io.StringIO()):
        gt = COCO({"images": images, "annotations": annotations, "categories": categories})
        dt = gt.loadRes(results)
        ev = COCOeval_faster(gt, dt, "bbox")
        ev.evaluate()
        ev.accumulate()
        ev.summarize()
    stats = ev.stats
    for k, idx in zip(METRIC_KEYS, (0, 1, 2, 3, 4, 5, 6, 7)):
        out[k] = _pct(stats[idx])
    precision = ev.eval["precision"]  # T x R x K x A x M; area index 0 = all, max-dets index -1 = 100
    for k, name in enumerate(class_names):
        p_all = precision[:, :, k, 0, -1]
        p50 = precision[0, :, k, 0, -1]
        out["per_class"][name] = {
            "AP": _pct(float(np.mean(p_all[p_all > -1]))) if np.any(p_all > -1) else None,
            "AP50": _pct(float(np.mean(p50[p50 > -1]))) if np.any(p50 > -1) else None,
        }
    return out


def evaluate_detector(
    detect_raw: Callable[[np.ndarray], tuple[np.ndarray, np.ndarray, np.ndarray]],
    samples: Iterable[Sample],
    class_names: Sequence[str] = CLASS_NAMES,
    progress: bool = False,
) -> dict:
    """Run ``detect_raw(frame_bgr) -> (boxes, scores, classes)`` on every sample image and score it."""
    import cv2

    samples = list(samples)
    gts, preds, sizes = [], [], []
    iterator: Iterable[Sample] = samples
    if progress:
        from tqdm import tqdm

        iterator = tqdm(samples, desc="eval", unit="img")
    for s in iterator:
        frame = read_image(s.image_path, cv2.IMREAD_COLOR)
        boxes, scores, classes = detect_raw(frame)
        gts.append((s.boxes, s.classes))
        preds.append(Prediction(boxes, scores, classes))
        sizes.append((s.width, s.height))
    return coco_metrics(gts, preds, class_names, sizes)


def format_table(metrics: dict, title: str = "ours") -> str:
    """The metrics beside the paper's numbers, as a fixed-width text table."""

    def fmt(v: float | None) -> str:
        return "   -" if v is None else f"{v:5.1f}"

    lines = [f"{'metric':<8}{title:>8}{'paper':>8}"]
    for k in METRIC_KEYS:
        paper = PAPER_METRICS.get(k)
        lines.append(f"{k:<8}{fmt(metrics.get(k)):>8}{fmt(paper) if paper is not None else '     ':>8}")
    for name, m in metrics.get("per_class", {}).items():
        lines.append(f"{name + ' AP':<12}{fmt(m['AP']):>4}   AP50 {fmt(m['AP50'])}")
    lines.append(f"({metrics.get('images', 0)} images, {metrics.get('objects', 0)} objects)")
    return "\n".join(lines)
