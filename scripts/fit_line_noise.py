#!/usr/bin/env python
"""Fit the state mode's field-line noise model (``NoiseModel.line_*``) to the real line percept.

Renders ``--frames`` 640x480 frames at random poses (``ssl_blackout_env.synthetic_frames.random_scene``) with
domain randomisation and the perception mode's camera pose jitter (``--pose-jitter``, default 0.5: pitch
+-0.5 degrees), runs ``perception.field_lines.FieldLineDetector`` on each and compares its points with the
true lines (known pose):

- **pitch**: each frame's common camera-pitch error is estimated from its points (least squares on their
  errors across the lines, with outliers dropped); its std over frames is ``line_pitch_sigma``;
- **per-point noise**: after that correction, the error across the line of each point is split into radial
  (along the line of sight) and lateral parts by the angle between the line and the line of sight, per
  distance bin (least squares on the squared errors), and the stds fitted as ``base + per_m d (+ per_m2 d^2)``;
- **density**: percept points per metre of visible true line (``IdealSensor.visible_line_samples``) per
  distance bin, fitted as ``line_density * d ** -line_density_power / (1 + exp((d - line_density_d50) /
  line_density_d_scale))``;
- **false points**: points farther than ``--outlier`` m from every line after the correction, per frame.

Writes the ``line_*`` values into ``ssl_blackout_env/noise_model.json`` (the other values stay as they are;
``--dry-run`` only prints) and, with ``--plot``, a figure of the fit.

    OMP_NUM_THREADS=1 python scripts/fit_line_noise.py --frames 300 --plot docs/images/line_noise.png
"""

from __future__ import annotations

import argparse
import json
import math
import sys
import time
from pathlib import Path

import numpy as np

BINS = np.arange(0.25, 4.01, 0.25)


def frame_errors(points_xy: np.ndarray, pose: np.ndarray, field, cam_xyz: np.ndarray, outlier: float, iters: int = 4):
    """Per-point (robot-frame distance, radial share a = n.u, error across the line after the frame's pitch
    correction, inlier flag) and the frame's pitch estimate (rad, None if it cannot be estimated)."""
    from perception.camera import robot_to_field
    from perception.field_lines import nearest_on_lines

    h = float(cam_xyz[2])
    ray = points_xy - cam_xyz[:2]
    rd = np.maximum(np.hypot(ray[:, 0], ray[:, 1]), 1e-9)
    u = ray / rd[:, None]
    k = (rd * rd + h * h) / h
    c, s = math.cos(pose[2]), math.sin(pose[2])
    delta = 0.0
    inlier = np.ones(len(points_xy), bool)
    for _ in range(iters):
        corrected = points_xy - u * (k * delta)[:, None]
        q = robot_to_field(corrected, pose)[:, :2]
        near, dist = nearest_on_lines(field, q)
        diff = q - near
        # the normal of the line at the nearest point, in the robot frame (the error vector's direction)
        nf = diff / np.maximum(dist, 1e-12)[:, None]
        n = np.stack([c * nf[:, 0] + s * nf[:, 1], -s * nf[:, 0] + c * nf[:, 1]], axis=1)
        a = np.einsum("ij,ij->i", n, u)
        err = dist
        inlier = dist < outlier
        w = (a * k)[inlier]
        if inlier.sum() < 8 or float(w @ w) < 1e-6:
            return rd, a, err, inlier, None
        # the error along n grows by a k d(delta) for a pitch change d(delta): Gauss-Newton step
        delta = delta + float(w @ err[inlier]) / float(w @ w)
    return rd, a, err, inlier, delta


def main(argv: list[str] | None = None) -> dict:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[1])
    ap.add_argument("--frames", type=int, default=300)
    ap.add_argument("--seed", type=int, default=0)
    ap.add_argument("--field", default="division_b")
    ap.add_argument("--pose-jitter", type=float, default=0.5)
    ap.add_argument("--outlier", type=float, default=0.15, help="points farther from every line (m) are false")
    ap.add_argument("--out", default=None, help="noise-model JSON to update (default: the shipped one)")
    ap.add_argument("--dry-run", action="store_true")
    ap.add_argument("--plot", default=None, help="write a figure of the fit (PNG)")
    args = ap.parse_args(argv)
    if args.frames < 10:
        ap.error("--frames must be >= 10")

    import cv2

    from perception.camera import DEFAULT_CAMERA
    from perception.field import get_field
    from perception.field_lines import FieldLineDetector
    from ssl_blackout_env.onboard import DomainRandomization, OnboardRenderer, RenderConfig
    from ssl_blackout_env.perception_obs import scaled_pose_jitter
    from ssl_blackout_env.sensor import FITTED_PATH, LINE_SAMPLE_SPACING, IdealSensor, NoiseModel, NormalStream
    from ssl_blackout_env.synthetic_frames import random_scene

    cv2.setNumThreads(1)
    t0 = time.perf_counter()
    field = get_field(args.field)
    cam = DEFAULT_CAMERA
    rng = np.random.default_rng(args.seed)
    renderer = OnboardRenderer(cam, RenderConfig(randomization=scaled_pose_jitter(DomainRandomization(), args.pose_jitter)))
    detector = FieldLineDetector(cam)
    ideal = IdealSensor(cam, NoiseModel.zero(), field=field)
    normals = NormalStream(np.random.default_rng(0))
    goal = field.goal_centre(1), *field.goal_posts(1)
    cam_xyz = cam.centre_robot

    dist_all, a_all, err_all, n_false, deltas = [], [], [], [], []
    seen_len = np.zeros(len(BINS) - 1)
    seen_pts = np.zeros(len(BINS) - 1)
    n_points = 0
    for _ in range(args.frames):
        scene = random_scene(rng, field)
        frame, _ = renderer.render(scene, rng)
        pts = detector.detect(frame)
        pose = scene.ego
        ideal.measure(tuple(pose), tuple(scene.ball[:2]), tuple(tuple(g) for g in goal),
                      tuple(tuple(r) for r in scene.robots), normals)
        visible = ideal.visible_line_samples()
        seen_len += np.histogram(np.hypot(visible[:, 0], visible[:, 1]), BINS)[0] * LINE_SAMPLE_SPACING
        n_points += len(pts)
        if not len(pts):
            n_false.append(0)
            continue
        rd, a, err, inlier, delta = frame_errors(pts.xy, pose, field, cam_xyz, args.outlier)
        n_false.append(int((~inlier).sum()))
        seen_pts += np.histogram(np.hypot(pts.xy[inlier, 0], pts.xy[inlier, 1]), BINS)[0]
        if delta is None:
            continue
        deltas.append(delta)
        dist_all.append(np.hypot(pts.xy[inlier, 0], pts.xy[inlier, 1]))
        a_all.append(a[inlier])
        err_all.append(err[inlier])
    d = np.concatenate(dist_all)
    a = np.concatenate(a_all)
    e = np.concatenate(err_all)

    # per-point noise: per distance bin, E[e^2] = a^2 sr^2 + (1 - a^2) sl^2
    centres, sr_bin, sl_bin, counts = [], [], [], []
    for lo, hi in zip(BINS[:-1], BINS[1:]):
        sel = (d >= lo) & (d < hi)
        if sel.sum() < 20:
            continue
        A = np.column_stack([a[sel] ** 2, 1.0 - a[sel] ** 2])
        x, *_ = np.linalg.lstsq(A, e[sel] ** 2, rcond=None)
        centres.append(0.5 * (lo + hi))
        sr_bin.append(math.sqrt(max(x[0], 0.0)))
        sl_bin.append(math.sqrt(max(x[1], 0.0)))
        counts.append(int(sel.sum()))
    centres, sr_bin, sl_bin, w = map(np.array, (centres, sr_bin, sl_bin, counts))
    sw = np.sqrt(w)
    radial, *_ = np.linalg.lstsq(np.column_stack([np.ones_like(centres), centres, centres ** 2]) * sw[:, None],
                                 sr_bin * sw, rcond=None)
    lateral, *_ = np.linalg.lstsq(np.column_stack([np.ones_like(centres), centres]) * sw[:, None], sl_bin * sw, rcond=None)
    radial, lateral = np.maximum(radial, 0.0), np.maximum(lateral, 0.0)

    # density: points per metre of visible line
    mid = 0.5 * (BINS[:-1] + BINS[1:])
    ok = (seen_len > 1.0) & (seen_pts > 5)
    lam = seen_pts[ok] / seen_len[ok]
    X = np.column_stack([np.ones(ok.sum()), np.log(mid[ok])])
    wd = np.sqrt(seen_pts[ok])
    best = None
    for d50 in np.arange(2.0, 4.51, 0.05):  # the far fall-off by grid search, the power law by least squares
        for scale in np.arange(0.05, 0.81, 0.05):
            cut = np.log1p(np.exp((mid[ok] - d50) / scale))
            coef, *_ = np.linalg.lstsq(X * wd[:, None], (np.log(lam) + cut) * wd, rcond=None)
            sse = float(np.sum((wd * (X @ coef - cut - np.log(lam))) ** 2))
            if best is None or sse < best[0]:
                best = (sse, coef, d50, scale)
    _, (log_a, slope), d50, d_scale = best

    values = {
        "line_radial_base": float(radial[0]), "line_radial_per_m": float(radial[1]), "line_radial_per_m2": float(radial[2]),
        "line_lateral_base": float(lateral[0]), "line_lateral_per_m": float(lateral[1]),
        "line_pitch_sigma": float(np.std(deltas)),
        "line_density": float(math.exp(log_a)), "line_density_power": float(max(-slope, 0.0)),
        "line_density_d50": float(d50), "line_density_d_scale": float(d_scale),
        "line_false_rate": float(np.mean(n_false)),
    }
    seconds = time.perf_counter() - t0
    truth_pitch = math.radians(DomainRandomization().pitch_jitter_deg * args.pose_jitter) / math.sqrt(3.0)
    note = {"command": "python scripts/fit_line_noise.py " + " ".join(sys.argv[1:] if argv is None else argv),
            "frames": args.frames, "points": int(n_points), "inliers_fitted": int(len(d)),
            "frames_with_pitch": len(deltas), "seconds": round(seconds, 1),
            "rendered_pitch_jitter_std": truth_pitch}
    print(f"{args.frames} frames, {n_points} points ({len(d)} inliers in {len(deltas)} frames with a pitch estimate), "
          f"{seconds:.0f} s")
    for k, v in values.items():
        print(f"  {k} = {v:.5g}")
    print(f"  (the renderer's pitch jitter std is {truth_pitch:.5g} rad)")
    print("  bins (m): " + ", ".join(f"{c:.2f}: radial {r:.3f} lateral {s:.3f} (n={n})"
                                      for c, r, s, n in zip(centres, sr_bin, sl_bin, w)))
    print("  density (points/m): " + ", ".join(f"{m:.2f}: {v:.1f}" for m, v in zip(mid[ok], lam)))

    if args.plot:
        _plot(args.plot, centres, sr_bin, sl_bin, values, mid[ok], lam)
    if not args.dry_run:
        path = Path(args.out) if args.out else FITTED_PATH
        data = json.loads(path.read_text()) if path.is_file() else {}
        data.update(values)
        data["_line_fit"] = note
        NoiseModel.from_dict(data)  # validates
        path.write_text(json.dumps(data, indent=2) + "\n")
        print(f"wrote {path}")
    return {"values": values, "note": note}


def _plot(path, centres, sr_bin, sl_bin, v, dens_d, dens) -> None:
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    dd = np.linspace(0.2, 4.0, 100)
    fig, (ax1, ax2) = plt.subplots(1, 2, figsize=(10, 3.8))
    ax1.plot(centres, sr_bin * 100, "o", color="C0", label="radial (per bin)")
    ax1.plot(dd, (v["line_radial_base"] + v["line_radial_per_m"] * dd + v["line_radial_per_m2"] * dd ** 2) * 100,
             color="C0", label="radial fit")
    ax1.plot(centres, sl_bin * 100, "s", color="C1", label="lateral (per bin)")
    ax1.plot(dd, (v["line_lateral_base"] + v["line_lateral_per_m"] * dd) * 100, color="C1", label="lateral fit")
    h = 0.1714
    ax1.plot(dd, (dd ** 2 + h * h) / h * v["line_pitch_sigma"] * 100, "--", color="C2", label="frame pitch (radial)")
    ax1.set_xlabel("distance (m)")
    ax1.set_ylabel("std (cm)")
    ax1.set_ylim(0, None)
    ax1.legend(fontsize=8)
    ax1.set_title("line-point error, after the frame's pitch")
    ax2.plot(dens_d, dens, "o", label="percept")
    ax2.plot(dd, v["line_density"] * dd ** -v["line_density_power"]
             / (1 + np.exp((dd - v["line_density_d50"]) / v["line_density_d_scale"])), label="fit")
    ax2.set_xlabel("distance (m)")
    ax2.set_ylabel("points per metre of visible line")
    ax2.set_yscale("log")
    ax2.legend(fontsize=8)
    ax2.set_title("density")
    fig.tight_layout()
    Path(path).parent.mkdir(parents=True, exist_ok=True)
    fig.savefig(path, dpi=110)


if __name__ == "__main__":
    main()
