"""``ssl-blackout train detector`` and ``ssl-blackout eval detector``. Rendered frames (``--synthetic``) come
from the ``SyntheticFrames`` source given to ``register`` (the root command line passes the simulator's)."""

from __future__ import annotations

import argparse
import json
from pathlib import Path


def register(groups: dict, synthetic_frames=None) -> None:
    """Add the subcommands; ``synthetic_frames``: a ``perception.detector_train.SyntheticFrames`` (None: the
    ``--synthetic`` options are refused)."""
    from perception.detector_train import DEFAULT_DATA, TrainConfig

    d = TrainConfig()
    p = groups["train"].add_parser(
        "detector", help="train the object detector and export it to ONNX",
        description="Train the EfficientNet-Lite0 detector on the real SSL images (minus the validation frame "
                    "blocks) plus optional rendered frames; writes OUT_DIR/last.pt, best.pt, best.onnx "
                    "(a non-empty OUT_DIR only with --resume or --overwrite).")
    p.add_argument("--data", default=str(DEFAULT_DATA), help="YOLO-format dataset folder (default %(default)s)")
    p.add_argument("--out", default=d.out_dir, help="output folder (default %(default)s)")
    p.add_argument("--epochs", type=int, default=d.epochs)
    p.add_argument("--batch-size", type=int, default=d.batch_size)
    p.add_argument("--train-size", type=int, default=d.train_size, help="square training crop, px")
    p.add_argument("--input-width", type=int, default=d.input_width, help="network input width, px (multiple of 32)")
    p.add_argument("--input-height", type=int, default=d.input_height,
                   help="network input height, px (multiple of 32)")
    p.add_argument("--lr", type=float, default=d.lr)
    p.add_argument("--synthetic", type=int, default=d.synthetic, help="rendered training frames")
    p.add_argument("--synthetic-val", type=int, default=d.synthetic_val, help="rendered validation frames")
    p.add_argument("--seed", type=int, default=d.seed)
    p.add_argument("--threads", type=int, default=d.threads, help="torch CPU threads")
    p.add_argument("--no-pretrained", action="store_true", help="random backbone init instead of ImageNet")
    p.add_argument("--eval-every", type=int, default=d.eval_every)
    p.add_argument("--max-minutes", type=float, default=d.max_minutes, help="stop (resumably) after this")
    p.add_argument("--max-train-images", type=int, default=0, help="use only the first N real images (smoke runs)")
    p.add_argument("--resume", default=None, help="checkpoint (OUT_DIR/last.pt) to continue from")
    p.add_argument("--overwrite", action="store_true",
                   help="replace an earlier run's last.pt, best.pt, best.onnx and history.json in --out (without "
                        "--resume or --overwrite a non-empty --out is refused)")
    p.add_argument("--init", default=None,
                   help="start from this checkpoint's (EMA) weights with a fresh optimizer and schedule (fine-tuning)")
    p.add_argument("--export", default=None, help="copy the best ONNX model here at the end (e.g. models/detector.onnx)")
    p.add_argument("--no-progress", action="store_true")
    p.set_defaults(func=_train, synthetic_frames=synthetic_frames)

    e = groups["eval"].add_parser(
        "detector", help="COCO metrics of the detector on a YOLO-format folder or rendered frames",
        description="COCO box metrics (AP, AP50, AP75, APs, APm, APl, AR1, AR10, per-class AP/AP50, percent) "
                    "beside the paper's table.")
    e.add_argument("data_dir", nargs="?", default=None,
                   help="folder with images/*.jpg and labels/*.txt (YOLO); omit with --synthetic")
    e.add_argument("--model", default=None, help="ONNX model (default models/detector.onnx)")
    e.add_argument("--split", choices=("all", "val", "train"), default="all",
                   help="evaluate only the validation (or training) frame blocks of DATA_DIR")
    e.add_argument("--synthetic", type=int, default=0, help="evaluate on N rendered frames instead")
    e.add_argument("--seed", type=int, default=1000, help="seed of the rendered frames")
    e.add_argument("--threads", type=int, default=None)
    e.add_argument("--json", action="store_true", help="print one JSON object")
    e.set_defaults(func=_eval, synthetic_frames=synthetic_frames)


def _train(args: argparse.Namespace) -> int:
    import shutil

    from perception.detector_train import TrainConfig, train

    config = TrainConfig(
        data_dir=args.data, out_dir=args.out, epochs=args.epochs, batch_size=args.batch_size,
        train_size=args.train_size, input_width=args.input_width, input_height=args.input_height, lr=args.lr,
        synthetic=args.synthetic, synthetic_val=args.synthetic_val,
        seed=args.seed, threads=args.threads, pretrained=not args.no_pretrained, eval_every=args.eval_every,
        max_minutes=args.max_minutes, max_train_images=args.max_train_images,
    )
    if args.resume and not Path(args.resume).is_file():
        raise FileNotFoundError(f"checkpoint not found: {args.resume}")
    if args.init and not Path(args.init).is_file():
        raise FileNotFoundError(f"checkpoint not found: {args.init}")
    summary = train(config, resume=args.resume, progress=not args.no_progress, init=args.init,
                    synthetic_frames=args.synthetic_frames, overwrite=args.overwrite)
    best = Path(config.out_dir) / "best.onnx"
    if args.export:
        if not best.is_file():
            raise FileNotFoundError(f"no exported model at {best}")
        Path(args.export).parent.mkdir(parents=True, exist_ok=True)
        shutil.copyfile(best, args.export)
        summary["exported"] = args.export
    print(json.dumps(summary))
    return 0


def _eval(args: argparse.Namespace) -> int:
    from perception.coco_eval import (
        CLASS_NAMES,
        dataset_classes,
        evaluate_detector,
        format_table,
        load_yolo_dataset,
        split_train_val,
    )
    from perception.detector import DEFAULT_MODEL, Detector

    model = Path(args.model) if args.model else DEFAULT_MODEL
    det = Detector(model, threads=args.threads, score_threshold=0.01, iou_threshold=0.5, max_detections=100)
    if args.synthetic and args.data_dir:
        raise ValueError("give either DATA_DIR or --synthetic N, not both")
    data_classes = CLASS_NAMES if args.synthetic or not args.data_dir else dataset_classes(args.data_dir)
    if tuple(det.classes) != tuple(data_classes):
        where = "the rendered frames" if args.synthetic else f"dataset {args.data_dir}"
        raise ValueError(
            f"model {model} detects classes {list(det.classes)} but {where} is labelled with {list(data_classes)}; "
            f"AP would silently drop or mislabel classes"
        )
    if args.synthetic:
        if args.data_dir:
            raise ValueError("give either DATA_DIR or --synthetic N, not both")
        if args.synthetic_frames is None:
            raise ValueError("--synthetic needs a source of rendered frames (the simulator's)")
        from perception.detector_train import evaluate_items

        metrics = evaluate_items(det.raw, args.synthetic_frames(args.synthetic, args.seed))
        source = f"{args.synthetic} rendered frames (seed {args.seed})"
    else:
        if not args.data_dir:
            raise ValueError("DATA_DIR is required (or --synthetic N)")
        samples = load_yolo_dataset(args.data_dir)
        if args.split != "all":
            train, val = split_train_val(samples)
            samples = val if args.split == "val" else train
            if not samples:
                raise ValueError(f"{args.data_dir} has no frames in the {args.split} split")
        metrics = evaluate_detector(det.raw, samples, det.classes)
        source = f"{args.data_dir} ({args.split})"
    metrics["model"] = str(model)
    metrics["data"] = source
    if args.json:
        print(json.dumps(metrics))
    else:
        print(f"{model} on {source}")
        print(format_table(metrics))
    return 0
