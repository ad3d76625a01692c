"""``ssl-blackout calibrate intrinsics | extrinsics | ground-regression``."""

from __future__ import annotations

import argparse
import math


def _board(text: str) -> tuple[int, int]:
    try:
        cols, rows = (int(v) for v in text.lower().split("x"))
    except ValueError:
        raise argparse.ArgumentTypeError(f"board size must look like 9x6 (columns x rows), got {text!r}") from None
    return cols, rows


def register(groups) -> None:
    sub = groups["calibrate"]

    p = sub.add_parser(
        "intrinsics",
        help="camera matrix and distortion from calibration-pattern images",
        description="Detect a chessboard or circle grid in every image of FOLDER, calibrate with "
        "cv2.calibrateCamera, drop views that fail or are outliers, and write the camera YAML.",
    )
    p.add_argument("folder", help="folder of images of the pattern")
    p.add_argument("--pattern", choices=("chessboard", "circles", "acircles"), default="chessboard")
    p.add_argument("--board", type=_board, default=(9, 6), help="inner corners / circles, COLSxROWS (default 9x6)")
    p.add_argument("--square", type=float, default=0.025, help="square size / circle spacing in metres (default 0.025)")
    p.add_argument("--out", required=True, help="camera YAML to write")
    p.add_argument("--min-views", type=int, default=5, help="fewest usable views accepted (default 5)")
    p.add_argument("--outlier-factor", type=float, default=3.0, help="drop views above this many times the median error")
    p.add_argument("--rational", action="store_true", help="8-coefficient rational distortion model")
    p.set_defaults(func=_intrinsics)

    p = sub.add_parser(
        "extrinsics",
        help="camera mounting pose from marked field points (PnP)",
        description="Solve PnP from a CSV of marked pixels (u, v) and either a named field landmark "
        "('landmark' column) or explicit field coordinates (x, y[, z], metres), and write the mounting "
        "pose into the camera YAML. The points are in the field frame; --robot-pose (or CSV columns "
        "robot_x, robot_y, robot_theta_deg) says where the robot stood (x, y in metres, heading in degrees). "
        "By default the points' coordinates are read as robot-frame coordinates; points measured from the "
        "floor below the camera (the camera-ground frame of eval localization) then give offsets near 0. "
        "To keep a known camera offset (ox, oy) with such points, pass --robot-pose -ox -oy 0.",
    )
    p.add_argument("points", help="CSV of u, v, landmark | x, y[, z]")
    p.add_argument("--camera", required=True, help="camera YAML with the intrinsics")
    p.add_argument("--field", default="division_b",
                   help="division_b | division_a | challenge_2021 | a lab field's .toml (landmark names)")
    p.add_argument("--field-file", help="a lab field's .toml, or JSON of the same keys (overrides --field)")
    p.add_argument("--robot-pose", nargs=3, type=float, metavar=("X", "Y", "THETA_DEG"), help="robot pose on the field")
    p.add_argument("--out", help="camera YAML to write (default: update --camera)")
    p.set_defaults(func=_extrinsics)

    p = sub.add_parser(
        "ground-regression",
        help="per-class map from detection boxes to floor contact pixels",
        description="Fit, per class, the linear map from a box (xmin, ymin, xmax, ymax) to the pixel where "
        "the object touches the floor, from a CSV with columns label, xmin, ymin, xmax, ymax, ground_u, "
        "ground_v; print held-out residuals and store the weights next to the camera YAML.",
    )
    p.add_argument("samples", help="CSV of boxes and marked contact pixels")
    p.add_argument("--camera", required=True, help="camera YAML (resolution; with a mount also compares the geometric method)")
    p.add_argument("--folds", type=int, default=None, help="k-fold cross-validation (default: leave-one-out)")
    p.add_argument("--out", help="regression file (.json or .yaml; default: CAMERA_ground.json)")
    p.set_defaults(func=_ground_regression)


def _intrinsics(args) -> int:
    from perception.calibration import PatternSpec, calibrate_intrinsics
    from perception.camera import ensure_writable, save_camera

    ensure_writable(args.out)
    pattern = PatternSpec(kind=args.pattern, columns=args.board[0], rows=args.board[1], spacing=args.square)
    result = calibrate_intrinsics(
        args.folder, pattern, min_views=args.min_views, outlier_factor=args.outlier_factor, rational_model=args.rational
    )
    save_camera(result.camera, args.out, include_mount=False)
    print(result.summary())
    print(f"wrote {args.out} (no mounting pose yet: run calibrate extrinsics)")
    return 0


def _extrinsics(args) -> int:
    from perception.calibration import load_field, read_correspondences, read_robot_pose_columns, solve_extrinsics
    from perception.camera import ensure_writable, load_camera, save_camera

    field = load_field(args.field, args.field_file)
    camera = load_camera(args.camera)
    out = ensure_writable(args.out or args.camera)
    points = read_correspondences(args.points, field)
    pose = read_robot_pose_columns(args.points)
    if args.robot_pose is not None:
        pose = (args.robot_pose[0], args.robot_pose[1], math.radians(args.robot_pose[2]))
    result = solve_extrinsics(camera, points, pose or (0.0, 0.0, 0.0))
    save_camera(camera.with_mount(result.mount), out)
    print(f"{len(points)} points on {field.name}; robot pose {pose or (0.0, 0.0, 0.0)}")
    print(result.summary())
    print(f"wrote {out}")
    return 0


def _ground_regression(args) -> int:
    from perception.camera import ensure_writable, has_mount, load_camera
    from perception.ground_regression import default_regression_path, fit_ground_regression, read_samples
    from perception.localization import GroundLocalizer

    camera = load_camera(args.camera)
    out = ensure_writable(args.out or default_regression_path(args.camera))
    samples = read_samples(args.samples)
    unmarked = sum(s.ground is None for s in samples)
    geo = GroundLocalizer(camera, method="geometric") if has_mount(args.camera) else None
    regression = fit_ground_regression(
        samples,
        (camera.width, camera.height),
        args.folds,
        geometric_contact=None if geo is None else geo.contact_pixels,
        floor=None if geo is None else geo.floor_from_camera,
    )
    regression.save(out)
    folds = "leave-one-out" if args.folds is None else f"{args.folds}-fold"
    if unmarked:
        print(f"{unmarked} row(s) without ground_u, ground_v skipped")
    print(f"held-out ({folds}) residuals of the predicted contact pixel:")
    print(regression.summary())
    print(f"wrote {out}")
    return 0
