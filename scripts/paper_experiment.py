"""Reproduce the ball-localisation experiment of Melo & Barros in simulation.

The ball is placed on the paper's 30 landmarks (forward, lateral, metres, in the camera-ground frame:
origin on the floor below the camera), each frame is rendered with the paper's camera
(``perception.camera.DEFAULT_CAMERA``: K of the paper, mount 171.4 mm high, pitch 16.94 deg, roll
-0.43 deg, yaw -0.38 deg, no distortion), and the ball's box goes through the ground regression and
the back-projection.

Boxes: with ``--detector MODEL.onnx`` the detector's ball box (matched to the ground truth by IoU);
otherwise the renderer's ground-truth box plus Gaussian pixel noise on each coordinate
(``--box-noise``, px). The hand-marked landmark pixels are the landmarks' true projections plus
``--mark-noise`` px. All noise comes from ``np.random.default_rng(seed)``.

Printed: the paper's figures (in-sample: pose and regression fitted on the same 30 points they are
scored on), ours in-sample the same way, and ours held out (leave-one-out: PnP pose and regression
fitted without the scored row), mean +- std over ``--seeds`` noise draws. Then it writes the samples of
the first draw as an eval CSV (plus a camera YAML without a mount) and runs
``ssl-blackout eval localization`` on them, and checks the geometric robot localisation on rendered
robots.

    python scripts/paper_experiment.py [--box-noise 1.0] [--mark-noise 0.5] [--seeds 20] [--out out/paper_experiment]
"""

from __future__ import annotations

import argparse
import math
import sys
from pathlib import Path

import numpy as np

from perception.camera import DEFAULT_CAMERA, CameraModel, save_camera
from perception.detection import Detection
from perception.field import BALL, ROBOT
from perception.ground_regression import Sample, fit_ground_regression
from perception.localization import GroundLocalizer
from perception.localization_eval import EvalConfig, camera_ground_camera, evaluate_localization, fit_pose
from perception.percept import ObjectClass

PAPER_POINTS: tuple[tuple[float, float], ...] = tuple(
    [(0.5, 0.0)]
    + [(f, l) for f in (0.75, 1.0) for l in (-0.25, 0.0, 0.25)]
    + [(f, l) for f in (1.25, 1.5, 1.75, 2.0) for l in (-0.5, -0.25, 0.0, 0.25, 0.5)]
    + [(2.32, l) for l in (-1.0, 0.0, 1.0)]
)
PAPER_RMSE_NEAR4_MM = 14.37
PAPER_RMSE_ALL_MM = 67.32
EGO = np.array([-1.0, 0.0, 0.0])  # field pose of the robot (Division B), facing the positive goal


def _ground_origin(camera: CameraModel) -> np.ndarray:
    """Field (x, y) of the camera-ground origin for the robot at EGO (facing +x)."""
    return EGO[:2] + camera.centre_robot[:2]


def render_ground_truth(camera: CameraModel, save_frames: Path | None = None) -> list[tuple[float, ...]]:
    """The renderer's ball box on each landmark (exact silhouette extent, px)."""
    import cv2

    from ssl_blackout_env.onboard import OnboardRenderer
    from ssl_blackout_env.scene import Scene

    renderer = OnboardRenderer(camera)
    origin = _ground_origin(camera)
    boxes = []
    for i, (f, l) in enumerate(PAPER_POINTS):
        scene = Scene(ego=EGO.copy(), ball=np.array([origin[0] + f, origin[1] + l, BALL.radius]), robots=(), target_side=1)
        frame, gt = renderer.render(scene, np.random.default_rng(i))
        balls = [b for b in gt if b.cls == ObjectClass.BALL]
        if len(balls) != 1 or balls[0].visible_fraction < 0.95:
            raise RuntimeError(f"landmark {f, l}: the ball is not fully visible in the rendered frame")
        boxes.append(balls[0].box)
        if save_frames is not None:
            save_frames.mkdir(parents=True, exist_ok=True)
            cv2.imwrite(str(save_frames / f"landmark_{i:02d}.png"), frame)
    return boxes


def detector_boxes(camera: CameraModel, model: str, gt_boxes: list) -> list[tuple[float, ...] | None]:
    """The detector's ball box per landmark frame (best IoU with the ground truth), None when missed."""
    from perception.detector import Detector, box_iou
    from ssl_blackout_env.onboard import OnboardRenderer
    from ssl_blackout_env.scene import Scene

    det = Detector(model)
    renderer = OnboardRenderer(camera)
    origin = _ground_origin(camera)
    out = []
    for i, ((f, l), gt) in enumerate(zip(PAPER_POINTS, gt_boxes)):
        scene = Scene(ego=EGO.copy(), ball=np.array([origin[0] + f, origin[1] + l, BALL.radius]))
        frame, _ = renderer.render(scene, np.random.default_rng(i))
        balls = [d for d in det.detect(frame) if d.cls == ObjectClass.BALL]
        if not balls:
            out.append(None)
            continue
        iou = box_iou(np.asarray(gt), np.array([d.box for d in balls]))
        out.append(balls[int(np.argmax(iou))].box if float(np.max(iou)) > 0.3 else None)
    return out


def make_samples(camera: CameraModel, boxes: list, box_noise: float, mark_noise: float, rng: np.random.Generator) -> list[Sample]:
    off = camera.centre_robot[:2]
    samples = []
    for (f, l), box in zip(PAPER_POINTS, boxes):
        mark = camera.project(np.array([off[0] + f, off[1] + l, 0.0])) + rng.normal(0.0, mark_noise, 2)
        if box is None:
            continue
        b = np.asarray(box, dtype=float) + rng.normal(0.0, box_noise, 4)
        b = np.array([min(b[0], b[2]), min(b[1], b[3]), max(b[0], b[2]), max(b[1], b[3])])
        samples.append(Sample(ObjectClass.BALL, tuple(float(v) for v in b), (float(mark[0]), float(mark[1])), (f, l)))
    return samples


def rmse_mm(err: np.ndarray) -> float:
    return float(np.sqrt(np.mean(np.sum(err**2, axis=1))) * 1000)


def in_sample(camera: CameraModel, samples: list[Sample], method: str) -> tuple[float, float]:
    """The paper's procedure: pose (PnP on all 30 marks) and regression fitted on the scored points."""
    cam = fit_pose(camera, samples)
    reg = None
    if method != "geometric":
        reg = fit_ground_regression(samples, (cam.width, cam.height))
    loc = GroundLocalizer(cam, reg, method)
    est = np.array([loc.locate(Detection(s.cls, 1.0, s.box)).xy for s in samples])
    truth = np.array([s.xy for s in samples])
    err = est - truth
    d = np.hypot(truth[:, 0], truth[:, 1])
    near = np.argsort(d)[:4]
    return rmse_mm(err[near]), rmse_mm(err)


def held_out(camera: CameraModel, samples: list[Sample], method: str) -> tuple[float, float]:
    d = evaluate_localization(samples, camera, EvalConfig(fit_pose=True, method=method)).to_dict()
    return d["rmse_near_mm"], d["rmse_all_mm"]


def write_samples_csv(path: Path, samples: list[Sample]) -> None:
    import csv

    path.parent.mkdir(parents=True, exist_ok=True)
    with path.open("w", newline="") as fh:
        w = csv.writer(fh)
        w.writerow(["label", "xmin", "ymin", "xmax", "ymax", "ground_u", "ground_v", "x", "y"])
        for s in samples:
            w.writerow(["ball", *(f"{v:.3f}" for v in s.box), *(f"{v:.3f}" for v in s.ground), s.xy[0], s.xy[1]])


def robot_check(camera: CameraModel, rng: np.random.Generator) -> dict[str, float]:
    """Rendered robots (random headings) on the landmarks: RMSE (mm) of the geometric robot method
    (bottom-centre + radius, refined) against casting the box centre onto z = robot height / 2."""
    from ssl_blackout_env.onboard import OnboardRenderer
    from ssl_blackout_env.scene import Scene

    renderer = OnboardRenderer(camera)
    loc = GroundLocalizer(camera_ground_camera(camera), method="geometric")
    cg = camera_ground_camera(camera)
    origin = _ground_origin(camera)
    err_bottom, err_centre = [], []
    for f, l in PAPER_POINTS[1:]:  # the robot at 0.5 m would fill the frame's bottom edge
        theta = float(rng.uniform(-math.pi, math.pi))
        scene = Scene(
            ego=EGO.copy(), ball=np.array([origin[0] - 3.0, origin[1], BALL.radius]),
            robots=(np.array([origin[0] + f, origin[1] + l, theta]),),
        )
        _, gt = renderer.render(scene, rng)
        robots = [b for b in gt if b.cls == ObjectClass.ROBOT and b.visible_fraction > 0.95]
        if not robots:
            continue
        box = robots[0].box
        p = loc.locate(Detection(ObjectClass.ROBOT, 1.0, box))
        if p is not None:
            err_bottom.append(p.xy - (f, l))
        c = cg.pixel_to_plane(np.array([(box[0] + box[2]) / 2, (box[1] + box[3]) / 2]), ROBOT.height / 2)
        if np.all(np.isfinite(c)):
            err_centre.append(c[:2] - (f, l))
    return {
        "n": len(err_bottom),
        "bottom_centre_refined_mm": rmse_mm(np.array(err_bottom)),
        "centre_half_height_mm": rmse_mm(np.array(err_centre)),
    }


def main(argv: list[str] | None = None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument("--box-noise", type=float, default=1.0, help="std of each box coordinate (px), ground-truth boxes")
    ap.add_argument("--mark-noise", type=float, default=0.5, help="std of the hand-marked landmark pixels (px)")
    ap.add_argument("--seed", type=int, default=0)
    ap.add_argument("--seeds", type=int, default=20, help="noise draws to average over")
    ap.add_argument("--detector", help="ONNX detector model: use its boxes instead of ground truth + noise")
    ap.add_argument("--out", default="out/paper_experiment", help="folder for the CSV, camera YAML, plot, frames")
    ap.add_argument("--save-frames", action="store_true")
    args = ap.parse_args(argv)
    if args.box_noise < 0 or args.mark_noise < 0 or args.seeds < 1:
        ap.error("noise levels must be >= 0 and --seeds >= 1")

    camera = DEFAULT_CAMERA
    out = Path(args.out)
    gt = render_ground_truth(camera, out / "frames" if args.save_frames else None)
    if args.detector:
        boxes = detector_boxes(camera, args.detector, gt)
        box_noise = 0.0
        source = f"detector {args.detector} ({sum(b is not None for b in boxes)}/30 balls found)"
    else:
        boxes, box_noise = gt, args.box_noise
        source = f"renderer ground-truth boxes + N(0, {box_noise:g} px) per coordinate"
    print(f"30 landmarks, paper camera, boxes: {source}; marked pixels + N(0, {args.mark_noise:g} px)")
    print(f"{args.seeds} noise draws, seeds {args.seed}..{args.seed + args.seeds - 1}")

    results: dict[str, list[tuple[float, float]]] = {}
    first: list[Sample] | None = None
    for k in range(args.seeds):
        rng = np.random.default_rng(args.seed + k)
        samples = make_samples(camera, boxes, box_noise, args.mark_noise, rng)
        first = first or samples
        for method in ("regression", "geometric"):
            results.setdefault(f"ours, in-sample, {method}", []).append(in_sample(camera, samples, method))
        for method in ("regression", "geometric", "auto"):
            results.setdefault(f"ours, held out (LOO), {method}", []).append(held_out(camera, samples, method))

    print()
    print(f"{'':42s} {'RMSE nearest 4 (mm)':>22s} {'RMSE all 30 (mm)':>20s}")
    print(f"{'paper (real robot, in-sample)':42s} {PAPER_RMSE_NEAR4_MM:22.2f} {PAPER_RMSE_ALL_MM:20.2f}")
    for name, vals in results.items():
        v = np.array(vals)
        print(f"{name:42s} {v[:, 0].mean():13.2f} +- {v[:, 0].std():5.2f} {v[:, 1].mean():11.2f} +- {v[:, 1].std():5.2f}")

    csv_path, cam_path, plot_path = out / "samples.csv", out / "camera_intrinsics.yaml", out / "scatter.png"
    write_samples_csv(csv_path, first)
    save_camera(camera, cam_path, include_mount=False)
    print()
    print(f"$ ssl-blackout eval localization {csv_path} --camera {cam_path} --plot {plot_path}   (seed {args.seed})")
    from ssl_blackout.cli import main as cli_main

    rc = cli_main(["eval", "localization", str(csv_path), "--camera", str(cam_path), "--plot", str(plot_path)])
    if rc != 0:
        return rc
    print()
    r = robot_check(camera, np.random.default_rng(args.seed))
    print(
        f"robots (rendered, random headings, n={r['n']}, exact boxes): bottom-centre + radius (refined) "
        f"{r['bottom_centre_refined_mm']:.1f} mm RMSE; box centre on z = h/2 {r['centre_half_height_mm']:.1f} mm RMSE"
    )
    return 0


if __name__ == "__main__":
    sys.exit(main())
