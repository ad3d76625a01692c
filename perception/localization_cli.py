"""``ssl-blackout eval localization SAMPLES.csv --camera CAMERA.yaml``."""

from __future__ import annotations


def register(groups) -> None:
    p = groups["eval"].add_parser(
        "localization",
        help="held-out ball/robot localisation errors on placed objects",
        description="Evaluate ground localisation on a CSV with columns label, xmin, ymin, xmax, ymax, "
        "ground_u, ground_v, x, y (box px, marked landmark pixel (may be empty), true floor position in "
        "metres in the camera-ground frame: origin below the camera, x forward, y left). The camera pose "
        "(PnP, when the YAML has no mount or with --fit-pose) and the ground regression are fitted on "
        "training folds only; every error is measured on held-out rows.",
    )
    p.add_argument("samples", help="samples CSV")
    p.add_argument("--camera", required=True, help="camera YAML (intrinsics, optionally the mounting pose)")
    p.add_argument("--fit-pose", action="store_true", help="fit the pose by PnP per fold even if the YAML has one")
    p.add_argument("--folds", type=int, default=None, help="k-fold (default: leave-one-out)")
    p.add_argument("--method", choices=("auto", "regression", "geometric"), default="auto")
    p.add_argument("--near", type=float, default=1.0, help="the 'near' subset: true distance below this (m, default 1)")
    p.add_argument("--json", action="store_true", help="print the figures as one JSON object")
    p.add_argument(
        "--plot",
        help="write a scatter plot of true vs estimated positions: a PNG file path, or an existing folder "
        "(the plot is then FOLDER/localization.png)",
    )
    p.set_defaults(func=_run)


def _run(args) -> int:
    import json

    from perception.camera import has_mount, load_camera
    from perception.ground_regression import read_samples
    from perception.localization_eval import EvalConfig, evaluate_localization

    camera = load_camera(args.camera)
    fit = args.fit_pose or not has_mount(args.camera)
    samples = read_samples(args.samples, require_xy=True)
    plot = plot_path(args.plot) if args.plot else None
    config = EvalConfig(folds=args.folds, fit_pose=fit, method=args.method, near_m=args.near)
    report = evaluate_localization(samples, camera, config)
    if plot is not None:
        report.plot(plot)
    if args.json:
        d = report.to_dict()
        if plot is not None:
            d["plot"] = str(plot)
        print(json.dumps(d))
    else:
        print(report.format_text())
        if plot is not None:
            print(f"wrote {plot}")
    return 0


def plot_path(arg: str):
    """Where ``--plot ARG`` writes: ARG itself, or ARG/localization.png for a folder (or a path ending
    in a separator); checked writable before the evaluation runs. A file path without a suffix gets
    ``.png`` (matplotlib would add it silently)."""
    from pathlib import Path

    from perception.camera import ensure_writable

    p = Path(arg)
    if p.is_dir() or arg.endswith(("/", "\\")):
        p = p / "localization.png"
    elif not p.suffix:
        p = p.with_suffix(".png")
    return ensure_writable(p)
