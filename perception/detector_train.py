"""Training of the onboard object detector (plain PyTorch) and its ONNX export with the runtime metadata.

Data: the real images of ``../shared/ssl-dataset/train`` minus the validation blocks of
``perception.coco_eval.VAL_BLOCKS`` (contiguous frame-number ranges), plus optionally rendered frames with their ground-truth boxes from a ``SyntheticFrames`` source that the caller
passes in (the simulator's onboard renderer with domain randomisation, ``ssl_blackout_env.synthetic_frames``).

With ``max_minutes`` the cosine learning-rate schedule follows elapsed time when that runs out before the
epochs (the run then stops, resumably, at the end of the epoch that crosses the budget).

Each training sample is placed on a square ``train_size`` canvas at the scale the runtime uses for its source
resolution (letterbox onto ``input_width`` x ``input_height``) times a random zoom, randomly translated, flipped
and colour jittered (HSV); every random draw comes from a ``np.random.Generator`` seeded by (seed, epoch), so a
resumed run sees the same samples as an uninterrupted one.

Loss: task-aligned assignment (score^0.5 * IoU^6, top-10 candidate points per object among points inside the
box or within 2.5 strides of its centre), BCE on IoU-aware class targets and GIoU on boxes. An EMA of the
weights is evaluated (COCO AP on the validation frames) every ``eval_every`` epochs; the best EMA weights are
exported to ONNX.
"""

from __future__ import annotations

import json
import math
import platform
import sys
import time
from dataclasses import asdict, dataclass
from pathlib import Path
from typing import Callable, Sequence

import cv2
import numpy as np

from perception.coco_eval import CLASS_NAMES, Sample, coco_metrics, load_yolo_dataset, read_image, split_train_val, Prediction
from perception.detector import ModelSpec, place_frame, normalize, postprocess

REPO_ROOT = Path(__file__).resolve().parents[1]
DEFAULT_DATA = REPO_ROOT.parent / "shared" / "ssl-dataset" / "train"
PAD_VALUE = 127.0


@dataclass(frozen=True)
class TrainConfig:
    """Training settings. Sizes in pixels, learning rate per step, times in minutes."""

    data_dir: str = str(DEFAULT_DATA)
    out_dir: str = str(REPO_ROOT / "runs" / "detector")
    epochs: int = 40
    batch_size: int = 16
    train_size: int = 256
    input_width: int = 320
    input_height: int = 256
    lr: float = 2e-3
    weight_decay: float = 0.05
    warmup_epochs: float = 1.0
    zoom_min: float = 0.7
    zoom_max: float = 1.5
    synthetic: int = 0
    synthetic_val: int = 0
    seed: int = 0
    pretrained: bool = True
    neck_channels: int = 64
    c5_blocks: int = 2
    eval_every: int = 2
    threads: int = 2
    max_minutes: float = 0.0
    max_train_images: int = 0
    box_weight: float = 5.0

    def __post_init__(self) -> None:
        for name in ("epochs", "batch_size", "train_size", "input_width", "input_height", "eval_every", "threads"):
            if getattr(self, name) < 1:
                raise ValueError(f"TrainConfig.{name} must be >= 1, got {getattr(self, name)}")
        for name in ("train_size", "input_width", "input_height"):
            if getattr(self, name) % 32:
                raise ValueError(f"TrainConfig.{name} must be a multiple of 32, got {getattr(self, name)}")
        if not (self.lr > 0 and math.isfinite(self.lr)):
            raise ValueError(f"TrainConfig.lr must be positive, got {self.lr}")
        if not (0 < self.zoom_min <= self.zoom_max):
            raise ValueError(f"TrainConfig zoom range must satisfy 0 < zoom_min <= zoom_max, got "
                             f"{self.zoom_min}, {self.zoom_max}")
        for name in ("synthetic", "synthetic_val", "max_train_images"):
            if getattr(self, name) < 0:
                raise ValueError(f"TrainConfig.{name} must be >= 0, got {getattr(self, name)}")
        if self.max_minutes < 0 or self.weight_decay < 0 or self.warmup_epochs < 0:
            raise ValueError("TrainConfig.max_minutes, weight_decay and warmup_epochs must be >= 0")

    def spec(self) -> ModelSpec:
        from perception.detector_model import NORM_MEAN, NORM_STD

        return ModelSpec(CLASS_NAMES, self.input_width, self.input_height, NORM_MEAN, NORM_STD, "RGB",
                         "letterbox", PAD_VALUE, "xyxy_scores")


@dataclass
class Item:
    """A training or validation frame in memory: BGR uint8 image, boxes (N, 4) xyxy px, classes (N,)."""

    image: np.ndarray
    boxes: np.ndarray
    classes: np.ndarray
    source: str


def load_items(samples: Sequence[Sample]) -> list[Item]:
    items = []
    for s in samples:
        img = read_image(s.image_path, cv2.IMREAD_COLOR)
        items.append(Item(img, s.boxes.copy(), s.classes.copy(), str(s.image_path)))
    return items


# ----------------------------------------------------------------------------------------------- augmentation
def hsv_jitter(img: np.ndarray, rng: np.random.Generator, h: float = 0.015, s: float = 0.6, v: float = 0.4) -> np.ndarray:
    """Random hue shift (fraction of a turn) and saturation / value gains, through lookup tables."""
    gains = rng.uniform(-1, 1, 3) * (h, s, v) + (0.0, 1.0, 1.0)
    hue, sat, val = cv2.split(cv2.cvtColor(img, cv2.COLOR_BGR2HSV))
    x = np.arange(256, dtype=np.float32)
    lut_h = ((x + gains[0] * 180) % 180).astype(np.uint8)
    lut_s = np.clip(x * gains[1], 0, 255).astype(np.uint8)
    lut_v = np.clip(x * gains[2], 0, 255).astype(np.uint8)
    hsv = cv2.merge((cv2.LUT(hue, lut_h), cv2.LUT(sat, lut_s), cv2.LUT(val, lut_v)))
    return cv2.cvtColor(hsv, cv2.COLOR_HSV2BGR)


def augment(item: Item, size: int, base_scale: float, rng: np.random.Generator, zoom: tuple[float, float],
            min_visible: float = 0.4) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """Random zoom/translate/flip/HSV onto a ``size`` x ``size`` canvas. Returns (BGR uint8 canvas, boxes, classes);
    boxes cut by the canvas edge keep only their visible part and are dropped below ``min_visible`` of their area
    or 2 px of width/height."""
    h, w = item.image.shape[:2]
    s = base_scale * math.exp(rng.uniform(math.log(zoom[0]), math.log(zoom[1])))
    nw, nh = w * s, h * s
    tx = rng.uniform(min(0.0, size - nw), max(0.0, size - nw))
    ty = rng.uniform(min(0.0, size - nh), max(0.0, size - nh))
    flip = rng.random() < 0.5
    sx = -s if flip else s
    ox = tx + nw if flip else tx
    m = np.array([[sx, 0.0, ox], [0.0, s, ty]])
    interp = cv2.INTER_AREA if s < 1 else cv2.INTER_LINEAR
    img = cv2.warpAffine(item.image, m, (size, size), flags=interp, borderMode=cv2.BORDER_CONSTANT,
                         borderValue=(PAD_VALUE,) * 3)
    img = hsv_jitter(img, rng)
    b = item.boxes.astype(np.float64).copy()
    if b.size:
        x1, x2 = b[:, 0] * sx + ox, b[:, 2] * sx + ox
        b[:, 0], b[:, 2] = np.minimum(x1, x2), np.maximum(x1, x2)
        b[:, [1, 3]] = b[:, [1, 3]] * s + ty
        area = (b[:, 2] - b[:, 0]) * (b[:, 3] - b[:, 1])
        c = b.clip(0, size)
        carea = (c[:, 2] - c[:, 0]) * (c[:, 3] - c[:, 1])
        keep = (carea >= min_visible * np.maximum(area, 1e-9)) & (c[:, 2] - c[:, 0] >= 2) & (c[:, 3] - c[:, 1] >= 2)
        return img, c[keep], item.classes[keep]
    return img, b.reshape(0, 4), item.classes[:0]


SyntheticFrames = Callable[[int, "int | Sequence[int]"], "list[Item]"]
"""``frames(n, seed) -> n labelled rendered frames`` (``Item``), deterministic in ``seed``: the simulator provides
one (``ssl_blackout_env.synthetic_frames.render_items``); the caller passes it in, as ``ssl-blackout train
detector`` does."""


# -------------------------------------------------------------------------------------------------------- loss
def _torch():
    import torch

    return torch


def box_iou_matrix(a, b):
    """IoU (M, P) of xyxy boxes a (M, 4) and b (P, 4)."""
    torch = _torch()
    lt = torch.maximum(a[:, None, :2], b[None, :, :2])
    rb = torch.minimum(a[:, None, 2:], b[None, :, 2:])
    inter = (rb - lt).clamp(min=0).prod(-1)
    area_a = (a[:, 2:] - a[:, :2]).clamp(min=0).prod(-1)
    area_b = (b[:, 2:] - b[:, :2]).clamp(min=0).prod(-1)
    return inter / (area_a[:, None] + area_b[None, :] - inter + 1e-9)


def giou_pairs(a, b):
    """Generalised IoU of matching rows of xyxy boxes a, b (K, 4)."""
    torch = _torch()
    lt = torch.maximum(a[:, :2], b[:, :2])
    rb = torch.minimum(a[:, 2:], b[:, 2:])
    inter = (rb - lt).clamp(min=0).prod(-1)
    union = (a[:, 2:] - a[:, :2]).prod(-1) + (b[:, 2:] - b[:, :2]).prod(-1) - inter + 1e-9
    hull = (torch.maximum(a[:, 2:], b[:, 2:]) - torch.minimum(a[:, :2], b[:, :2])).prod(-1) + 1e-9
    return inter / union - (hull - union) / hull


def detection_loss(cls_logits, dist, points, strides, targets, topk: int = 10, alpha: float = 0.5,
                   beta: float = 6.0, radius: float = 2.5, box_weight: float = 5.0):
    """Task-aligned detection loss. ``targets`` = list of (boxes (M, 4) xyxy px, classes (M,)) tensors per image.
    Returns (total, cls_loss, box_loss)."""
    torch = _torch()
    from perception.detector_model import decode_boxes

    batch, num_points, num_classes = cls_logits.shape
    pred_boxes = decode_boxes(points, dist)
    scores = cls_logits.detach().sigmoid()
    cls_target = torch.zeros_like(cls_logits)
    box_terms = []
    px, py = points[:, 0], points[:, 1]
    for b, (gb, gc) in enumerate(targets):
        if gb.shape[0] == 0:
            continue
        iou = box_iou_matrix(gb, pred_boxes[b].detach())  # M, P
        in_box = (px > gb[:, 0:1]) & (px < gb[:, 2:3]) & (py > gb[:, 1:2]) & (py < gb[:, 3:4])
        cx, cy = (gb[:, 0] + gb[:, 2]) / 2, (gb[:, 1] + gb[:, 3]) / 2
        r = radius * strides
        in_ctr = ((px - cx[:, None]).abs() < r) & ((py - cy[:, None]).abs() < r)
        cand = in_box | in_ctr
        align = scores[b][:, gc].T.pow(alpha) * iou.pow(beta) * cand
        rank = align + cand * 1e-12
        idx = rank.topk(min(topk, num_points), dim=1).indices
        mask = torch.zeros_like(cand).scatter_(1, idx, True) & cand
        multi = mask.sum(0) > 1
        if multi.any():
            best = iou.argmax(0)
            one_hot = torch.nn.functional.one_hot(best, gb.shape[0]).T.bool()
            mask[:, multi] = one_hot[:, multi]
        fg = mask.any(0)
        if not fg.any():
            continue
        gt_idx = mask.float().argmax(0)
        align_m = align * mask
        norm = align_m / (align_m.amax(1, keepdim=True) + 1e-9) * (iou * mask).amax(1, keepdim=True)
        t = norm.amax(0)[fg]
        cls_target[b, fg, gc[gt_idx[fg]]] = t
        giou = giou_pairs(pred_boxes[b, fg], gb[gt_idx[fg]])
        box_terms.append(((1 - giou) * t).sum())
    denom = cls_target.sum().clamp(min=1.0)
    cls_loss = torch.nn.functional.binary_cross_entropy_with_logits(cls_logits, cls_target, reduction="sum") / denom
    box_loss = torch.stack(box_terms).sum() / denom if box_terms else cls_logits.sum() * 0
    return cls_loss + box_weight * box_loss, cls_loss.detach(), box_loss.detach()


# ------------------------------------------------------------------------------------------------ model helpers
class ModelEMA:
    """Exponential moving average of weights and buffers; decay ramps up as ``d_max * (1 - exp(-n / tau))``."""

    def __init__(self, model, decay: float = 0.998, tau: float = 200.0) -> None:
        import copy

        self.module = copy.deepcopy(model).eval()
        for p in self.module.parameters():
            p.requires_grad_(False)
        self.decay, self.tau, self.updates = decay, tau, 0

    def update(self, model) -> None:
        torch = _torch()
        self.updates += 1
        d = self.decay * (1 - math.exp(-self.updates / self.tau))
        with torch.no_grad():
            msd = model.state_dict()
            for k, v in self.module.state_dict().items():
                if v.dtype.is_floating_point:
                    v.mul_(d).add_(msd[k].detach(), alpha=1 - d)
                else:
                    v.copy_(msd[k])


def torch_detect_fn(model, spec: ModelSpec, score_threshold: float = 0.01, iou_threshold: float = 0.5
                    ) -> Callable[[np.ndarray], tuple[np.ndarray, np.ndarray, np.ndarray]]:
    """frame_bgr -> (boxes, scores, classes) with the torch model and the runtime's pre/post-processing."""
    torch = _torch()
    from perception.detector_model import DetectorExport

    wrapped = DetectorExport(model, spec.input_height, spec.input_width).eval()

    def run(frame: np.ndarray):
        canvas, t = place_frame(frame, spec)
        with torch.no_grad():
            out = wrapped(torch.from_numpy(normalize(canvas, spec))).numpy()
        return postprocess(out, t, score_threshold, iou_threshold, 100)

    return run


def evaluate_items(detect_fn, items: Sequence[Item]) -> dict:
    gts, preds, sizes = [], [], []
    for it in items:
        boxes, scores, classes = detect_fn(it.image)
        gts.append((it.boxes, it.classes))
        preds.append(Prediction(boxes, scores, classes))
        sizes.append((it.image.shape[1], it.image.shape[0]))
    return coco_metrics(gts, preds, CLASS_NAMES, sizes)


def export_onnx(model, config: TrainConfig, path: Path, extra_metadata: dict[str, str] | None = None) -> Path:
    """Export ``model`` (eval mode) with the decode in the graph and the runtime metadata; returns ``path``."""
    torch = _torch()
    import onnx

    from perception.detector_model import DetectorExport

    spec = config.spec()
    wrapped = DetectorExport(model, spec.input_height, spec.input_width).eval()
    path = Path(path)
    path.parent.mkdir(parents=True, exist_ok=True)
    tmp = path.with_suffix(".tmp.onnx")
    x = torch.zeros(1, 3, spec.input_height, spec.input_width)
    torch.onnx.export(wrapped, x, str(tmp), input_names=["images"], output_names=["detections"],
                      opset_version=17, dynamo=False)
    proto = onnx.load(str(tmp))
    meta = spec.to_metadata()
    meta.update({"model": "ssl-blackout lite0-pan-tal", "strides": json.dumps([8, 16, 32]),
                 "network": json.dumps({"neck_channels": config.neck_channels, "c5_blocks": config.c5_blocks})})
    meta.update(extra_metadata or {})
    del proto.metadata_props[:]
    for k, v in meta.items():
        entry = proto.metadata_props.add()
        entry.key, entry.value = k, str(v)
    onnx.checker.check_model(proto)
    onnx.save(proto, str(path))
    tmp.unlink(missing_ok=True)
    return path


# ---------------------------------------------------------------------------------------------------- training
def _collate(batch, spec: ModelSpec):
    torch = _torch()
    mean = np.asarray(spec.mean, np.float32)
    inv = 1.0 / np.asarray(spec.std, np.float32)
    imgs = np.stack([((img[..., ::-1].astype(np.float32) - mean) * inv).transpose(2, 0, 1) for img, _, _ in batch])
    targets = [(torch.from_numpy(b.astype(np.float32)), torch.from_numpy(c.astype(np.int64))) for _, b, c in batch]
    return torch.from_numpy(np.ascontiguousarray(imgs)), targets


RUN_OUTPUTS: tuple[str, ...] = ("last.pt", "best.pt", "best.onnx", "history.json")
"""What a run writes into ``out_dir`` (``overwrite`` removes these and nothing else)."""


def train(config: TrainConfig, resume: str | Path | None = None, log: Callable[[str], None] = print,
          progress: bool = True, init: str | Path | None = None,
          synthetic_frames: SyntheticFrames | None = None, overwrite: bool = False) -> dict:
    """Train (or resume) and export the best EMA model to ``out_dir/best.onnx``. Returns a summary dict.

    ``init``: start from the weights of a checkpoint (``best.pt`` or ``last.pt``; its EMA weights) with a fresh
    optimizer, learning-rate schedule and history (fine-tuning, e.g. at another input size). Not with ``resume``.
    ``synthetic_frames``: where ``config.synthetic`` / ``config.synthetic_val`` frames come from (required when
    either is set). A non-empty ``out_dir`` is refused (``FileExistsError``) unless ``resume`` or ``overwrite``
    is given."""
    if (config.synthetic or config.synthetic_val) and synthetic_frames is None:
        raise ValueError("TrainConfig.synthetic / synthetic_val need a source of rendered frames: pass "
                         "synthetic_frames (ssl_blackout_env.synthetic_frames.render_items)")
    from perception.run_outputs import prepare_output_dir

    out = prepare_output_dir(config.out_dir, RUN_OUTPUTS, resume=resume is not None, overwrite=overwrite)
    torch = _torch()
    from tqdm import tqdm

    from perception.detector_model import Detector, DetectorConfig, count_parameters, make_points

    torch.set_num_threads(config.threads)
    spec = config.spec()
    samples = load_yolo_dataset(config.data_dir)
    train_samples, val_samples = split_train_val(samples)
    if config.max_train_images:
        train_samples = train_samples[: config.max_train_images]
        val_samples = val_samples[: max(4, config.max_train_images // 4)]
    train_items, val_items = load_items(train_samples), load_items(val_samples)
    # seed + 2000: disjoint from the rendered evaluation set (`eval detector --synthetic N --seed 1000`), so the
    # best-checkpoint choice does not look at the frames the model is reported on.
    synth_val = synthetic_frames(config.synthetic_val, config.seed + 2000) if config.synthetic_val else []
    log(f"data: {len(train_items)} real train, {config.synthetic} synthetic train frames rendered per epoch, "
        f"{len(val_items)} real val, {len(synth_val)} synthetic val (from {config.data_dir})")

    torch.manual_seed(config.seed)
    if init and resume:
        raise ValueError("give either init (fresh schedule from a checkpoint's weights) or resume, not both")
    model = Detector(DetectorConfig(len(CLASS_NAMES), config.neck_channels, c5_blocks=config.c5_blocks))
    if init:
        model.load_state_dict(torch.load(str(init), map_location="cpu", weights_only=False)["ema"])
        log(f"initialised from the EMA weights of {init}")
    elif config.pretrained:
        model.backbone.load_pretrained()
    for m in model.modules():
        if isinstance(m, torch.nn.BatchNorm2d):
            m.momentum = 0.03
    log(f"model: {count_parameters(model)} parameters")
    decay, no_decay = [], []
    for p in model.parameters():
        (no_decay if p.ndim <= 1 else decay).append(p)
    opt = torch.optim.AdamW([{"params": decay, "weight_decay": config.weight_decay},
                             {"params": no_decay, "weight_decay": 0.0}], lr=config.lr)
    ema = ModelEMA(model)
    steps_per_epoch = max(1, (len(train_items) + config.synthetic) // config.batch_size)
    total_steps = config.epochs * steps_per_epoch
    warmup = max(1, int(config.warmup_epochs * steps_per_epoch))
    start_epoch, best, history, elapsed_before = 0, -1.0, [], 0.0
    ckpt_path = out / "last.pt"
    if resume:
        ck = torch.load(str(resume), map_location="cpu", weights_only=False)
        model.load_state_dict(ck["model"])
        ema.module.load_state_dict(ck["ema"])
        ema.updates = ck["ema_updates"]
        opt.load_state_dict(ck["optimizer"])
        start_epoch, best, history = ck["epoch"], ck["best"], ck["history"]
        elapsed_before = ck.get("elapsed_s", 0.0)
        log(f"resumed from {resume} at epoch {start_epoch} (best AP {best:.2f})")

    def lr_at(step: int, elapsed_s: float) -> float:
        """Linear warm-up, then cosine to 2 % of ``lr`` over the epochs or, with ``max_minutes``, over whichever
        of the epochs and the time budget runs out first."""
        if step < warmup:
            return config.lr * (0.05 + 0.95 * step / warmup)
        frac = (step - warmup) / max(1, total_steps - warmup)
        if config.max_minutes:
            frac = max(frac, elapsed_s / (config.max_minutes * 60))
        frac = min(1.0, frac)
        return config.lr * (0.02 + 0.98 * 0.5 * (1 + math.cos(math.pi * frac)))

    size = config.train_size
    points, strides = make_points(size, size)
    t0 = time.time()
    summary: dict = {}
    for epoch in range(start_epoch, config.epochs):
        rng = np.random.default_rng([config.seed, epoch])
        # Fresh rendered frames every epoch (about 10 ms each), seeded by (seed, epoch) for resumability.
        items = train_items + (synthetic_frames(config.synthetic, [config.seed, epoch, 1]) if config.synthetic else [])
        order = rng.permutation(len(items))
        model.train()
        sums = np.zeros(3)
        bar = tqdm(range(steps_per_epoch), desc=f"epoch {epoch + 1}/{config.epochs}", unit="batch",
                   disable=not progress, file=sys.stdout, mininterval=10)
        for i in bar:
            step = epoch * steps_per_epoch + i
            lr = lr_at(step, elapsed_before + time.time() - t0)
            for g in opt.param_groups:
                g["lr"] = lr
            batch = []
            for j in order[i * config.batch_size:(i + 1) * config.batch_size]:
                it = items[j]
                h, w = it.image.shape[:2]
                base = min(config.input_width / w, config.input_height / h)
                batch.append(augment(it, size, base, rng, (config.zoom_min, config.zoom_max)))
            x, targets = _collate(batch, spec)
            cls, dist = model(x)
            loss, lc, lb = detection_loss(cls, dist, points, strides, targets, box_weight=config.box_weight)
            if not torch.isfinite(loss):
                raise FloatingPointError(f"non-finite loss at epoch {epoch + 1} step {i}")
            opt.zero_grad(set_to_none=True)
            loss.backward()
            torch.nn.utils.clip_grad_norm_(model.parameters(), 10.0)
            opt.step()
            ema.update(model)
            sums += (float(loss.detach()), float(lc), float(lb))
            bar.set_postfix(loss=f"{sums[0] / (i + 1):.3f}", cls=f"{sums[1] / (i + 1):.3f}",
                            box=f"{sums[2] / (i + 1):.3f}")
        bar.close()
        elapsed = elapsed_before + time.time() - t0
        record = {"epoch": epoch + 1, "loss": sums[0] / steps_per_epoch, "cls": sums[1] / steps_per_epoch,
                  "box": sums[2] / steps_per_epoch, "lr": lr, "elapsed_min": round(elapsed / 60, 2)}
        last_epoch = epoch + 1 == config.epochs
        out_of_time = config.max_minutes and elapsed > config.max_minutes * 60
        if (epoch + 1) % config.eval_every == 0 or last_epoch or out_of_time:
            fn = torch_detect_fn(ema.module, spec)
            m = evaluate_items(fn, val_items)
            record.update({"val_AP": m["AP"], "val_AP50": m["AP50"], "val_ball_AP": m["per_class"]["ball"]["AP"]})
            if synth_val:
                ms = evaluate_items(fn, synth_val)
                record.update({"synth_AP": ms["AP"], "synth_AP50": ms["AP50"],
                               "synth_ball_AP": ms["per_class"]["ball"]["AP"]})
            score = m["AP"] if not synth_val else 0.5 * (m["AP"] + ms["AP"])
            if score > best:
                best = score
                torch.save({"ema": ema.module.state_dict(), "config": asdict(config), "epoch": epoch + 1,
                            "metrics": record}, out / "best.pt")
                export_onnx(ema.module, config, out / "best.onnx", {
                    "trained": json.dumps({"epochs": epoch + 1, "elapsed_min": record["elapsed_min"],
                                           "real_train_images": len(train_items),
                                           "synthetic_train_frames": config.synthetic * (epoch + 1), "seed": config.seed,
                                           **({"init": str(init)} if init else {}),
                                           "val": {k: v for k, v in record.items() if "AP" in k}}),
                })
                record["saved_best"] = True
        history.append(record)
        log(json.dumps(record))
        torch.save({"model": model.state_dict(), "ema": ema.module.state_dict(), "ema_updates": ema.updates,
                    "optimizer": opt.state_dict(), "epoch": epoch + 1, "best": best, "history": history,
                    "config": asdict(config), "elapsed_s": elapsed}, ckpt_path)
        summary = {"best": best, "epochs_done": epoch + 1, "elapsed_min": round(elapsed / 60, 2)}
        if out_of_time and not last_epoch:
            log(f"stopping after {elapsed / 60:.1f} min (max_minutes={config.max_minutes}); resume with "
                f"--resume {ckpt_path}")
            break
    (out / "history.json").write_text(json.dumps(history, indent=1))
    summary["platform"] = platform.platform()
    return summary
