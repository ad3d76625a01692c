"""Intrinsic and extrinsic calibration on synthetic images and correspondences made with a known camera."""

from __future__ import annotations

import csv
import math

import cv2
import numpy as np
import pytest

from perception.calibration import (
    CalibrationError,
    Correspondence,
    PatternSpec,
    calibrate_from_points,
    calibrate_intrinsics,
    load_field,
    read_correspondences,
    solve_extrinsics,
)
from perception.camera import CameraModel, CameraMount, field_to_robot, has_mount, load_camera, save_camera
from perception.field import CHALLENGE_2021

K_TRUE = np.array([[600.0, 0.0, 318.0], [0.0, 604.0, 243.0], [0.0, 0.0, 1.0]])
DIST_TRUE = np.array([-0.18, 0.09, 0.0008, -0.0012, 0.0])
SIZE = (640, 480)
PX_PER_M = 4000.0  # resolution of the flat target drawing


def _views(pattern: PatternSpec = PatternSpec("chessboard", 9, 6, 0.025)) -> list[tuple[np.ndarray, np.ndarray]]:
    """(rvec, tvec) poses of the target in the camera frame: tilted, 0.42 m away, spread over the image."""
    obj = pattern.object_points()
    centre = (obj.min(axis=0) + obj.max(axis=0)) / 2
    poses = []
    tilts = [(0, 0), (25, 0), (-25, 0), (0, 25), (0, -25), (20, 20), (-20, 20), (20, -20), (-20, -20), (35, 5), (5, -35), (-30, -10)]
    shifts = [(0, 0), (-0.06, -0.04), (0.06, 0.04), (-0.07, 0.05), (0.07, -0.05), (0.0, 0.06), (0.0, -0.06), (-0.08, 0.0), (0.08, 0.0), (0.03, -0.03), (-0.03, 0.03), (0.05, 0.05)]
    for (ax, ay), (sx, sy) in zip(tilts, shifts):
        R = cv2.Rodrigues(np.array([math.radians(ax), 0.0, 0.0]))[0] @ cv2.Rodrigues(np.array([0.0, math.radians(ay), 0.0]))[0]
        poses.append((cv2.Rodrigues(R)[0].reshape(3), np.array([sx, sy, 0.42]) - R @ centre))
    return poses


def _draw_target(pattern: PatternSpec) -> tuple[np.ndarray, np.ndarray]:
    """A flat drawing of the target and the 3x3 map from target metres (centred on the pattern) to its pixels."""
    obj = pattern.object_points()[:, :2]
    centre = (obj.min(axis=0) + obj.max(axis=0)) / 2
    margin = 2.5 * pattern.spacing
    w_m, h_m = obj.max(axis=0) - obj.min(axis=0) + 2 * margin
    img = np.full((int(h_m * PX_PER_M), int(w_m * PX_PER_M)), 255, np.uint8)
    to_px = np.array([[PX_PER_M, 0, (w_m / 2) * PX_PER_M], [0, PX_PER_M, (h_m / 2) * PX_PER_M], [0, 0, 1]])
    s = pattern.spacing
    if pattern.kind == "chessboard":
        for r in range(-1, pattern.rows):
            for c in range(-1, pattern.columns):
                if (r + c) % 2 == 0:
                    p0 = to_px @ [c * s - centre[0], r * s - centre[1], 1]
                    p1 = to_px @ [(c + 1) * s - centre[0], (r + 1) * s - centre[1], 1]
                    img[int(round(p0[1])) : int(round(p1[1])), int(round(p0[0])) : int(round(p1[0]))] = 0
    else:
        radius = int(0.3 * s * PX_PER_M)
        for x, y in obj:
            p = to_px @ [x - centre[0], y - centre[1], 1]
            cv2.circle(img, (int(round(p[0])), int(round(p[1]))), radius, 0, -1, lineType=cv2.LINE_AA)
    img = cv2.GaussianBlur(img, (0, 0), 2.0)
    # target metres relative to the pattern origin -> drawing pixels
    shift = np.array([[1, 0, -centre[0]], [0, 1, -centre[1]], [0, 0, 1]])
    return img, to_px @ shift


@pytest.fixture(scope="module")
def undistort_grid() -> np.ndarray:
    """Normalised undistorted coordinates of every pixel of the distorted image, (h, w, 2)."""
    cam = CameraModel(K=K_TRUE, dist=DIST_TRUE, width=SIZE[0], height=SIZE[1])
    u, v = np.meshgrid(np.arange(SIZE[0], dtype=float), np.arange(SIZE[1], dtype=float))
    return cam.undistort_pixels(np.stack([u, v], axis=-1))


def _render(pattern: PatternSpec, grid: np.ndarray, folder, views=None) -> None:
    """Write one image per view: the target seen through the known camera (perspective + distortion)."""
    drawing, target_to_px = _draw_target(pattern)
    ones = np.ones(grid.shape[:2] + (1,))
    rays = np.concatenate([grid, ones], axis=-1)
    for i, (rvec, tvec) in enumerate(views or _views(pattern)):
        R = cv2.Rodrigues(rvec)[0]
        H = np.column_stack([R[:, 0], R[:, 1], tvec])  # target (x, y, 1) -> camera ray
        q = rays @ np.linalg.inv(H).T
        q = q @ target_to_px.T
        mx = (q[..., 0] / q[..., 2]).astype(np.float32)
        my = (q[..., 1] / q[..., 2]).astype(np.float32)
        img = cv2.remap(drawing, mx, my, cv2.INTER_LINEAR, borderMode=cv2.BORDER_CONSTANT, borderValue=255)
        cv2.imwrite(str(folder / f"view_{i:02d}.png"), img)


def test_chessboard_calibration_recovers_k_and_distortion(tmp_path, undistort_grid):
    pattern = PatternSpec("chessboard", 9, 6, 0.025)
    _render(pattern, undistort_grid, tmp_path)
    cv2.imwrite(str(tmp_path / "blank.png"), np.full((SIZE[1], SIZE[0]), 255, np.uint8))
    result = calibrate_intrinsics(tmp_path, pattern)
    K = result.camera.K
    for (i, j) in ((0, 0), (1, 1), (0, 2), (1, 2)):
        assert abs(K[i, j] - K_TRUE[i, j]) / K_TRUE[i, j] < 0.005, (i, j, K[i, j])
    d = result.camera.dist
    assert abs(d[0] - DIST_TRUE[0]) < 0.01
    assert abs(d[1] - DIST_TRUE[1]) < 0.05
    assert np.all(np.abs(d[2:4] - DIST_TRUE[2:4]) < 0.001)
    assert result.rms < 0.3
    assert "blank.png" in result.views_rejected and "not found" in result.views_rejected["blank.png"]
    assert len(result.views_used) == 12 and set(result.per_view_errors) == set(result.views_used)


@pytest.mark.parametrize("kind,cols,rows,spacing", [("circles", 7, 5, 0.03), ("acircles", 4, 11, 0.015)])
def test_circle_grids_are_detected_and_calibrate(tmp_path, undistort_grid, kind, cols, rows, spacing):
    pattern = PatternSpec(kind, cols, rows, spacing)
    _render(pattern, undistort_grid, tmp_path)
    result = calibrate_intrinsics(tmp_path, pattern, min_views=8)
    assert abs(result.camera.K[0, 0] - K_TRUE[0, 0]) / K_TRUE[0, 0] < 0.01
    assert abs(result.camera.K[1, 2] - K_TRUE[1, 2]) < 3.0
    assert abs(result.camera.dist[0] - DIST_TRUE[0]) < 0.03


def _synthetic_points(n_views: int = 10):
    pattern = PatternSpec("chessboard", 9, 6, 0.025)
    obj = pattern.object_points()
    views = []
    for rvec, tvec in _views()[:n_views]:
        px, _ = cv2.projectPoints(obj, rvec, tvec, K_TRUE, DIST_TRUE)
        views.append(px.reshape(-1, 2))
    return obj, views


def test_outlier_view_is_dropped():
    obj, views = _synthetic_points()
    rng = np.random.default_rng(3)
    views = [v + rng.normal(0, 0.05, v.shape) for v in views]
    views[4] = views[4] + rng.normal(0, 4.0, views[4].shape)  # a view whose corners are badly wrong
    names = [f"v{i}" for i in range(len(views))]
    result = calibrate_from_points(names, views, obj, SIZE)
    assert "v4" in result.views_rejected and result.views_rejected["v4"].startswith("outlier")
    assert "v4" not in result.views_used and len(result.views_used) == 9
    assert abs(result.camera.K[0, 0] - K_TRUE[0, 0]) / K_TRUE[0, 0] < 0.005


def test_too_few_views_is_refused():
    obj, views = _synthetic_points(3)
    with pytest.raises(CalibrationError, match="too few usable views"):
        calibrate_from_points(["a", "b", "c"], views, obj, SIZE, min_views=5)


def test_inconsistent_image_sizes_are_refused(tmp_path):
    cv2.imwrite(str(tmp_path / "a.png"), np.zeros((480, 640), np.uint8))
    cv2.imwrite(str(tmp_path / "b.png"), np.zeros((240, 320), np.uint8))
    with pytest.raises(CalibrationError, match="inconsistent image sizes"):
        calibrate_intrinsics(tmp_path, PatternSpec())


def test_unreadable_or_missing_folder_is_refused(tmp_path):
    with pytest.raises(FileNotFoundError, match="does not exist"):
        calibrate_intrinsics(tmp_path / "nope", PatternSpec())
    with pytest.raises(CalibrationError, match="no images"):
        calibrate_intrinsics(tmp_path, PatternSpec())
    (tmp_path / "broken.png").write_bytes(b"not a png")
    with pytest.raises(CalibrationError, match="could be read"):
        calibrate_intrinsics(tmp_path, PatternSpec())


def test_pattern_spec_validation():
    with pytest.raises(ValueError, match="kind"):
        PatternSpec("hexagons")
    with pytest.raises(ValueError, match="spacing"):
        PatternSpec(spacing=0.0)
    with pytest.raises(ValueError, match="columns"):
        PatternSpec(columns=1)


# --- extrinsics --------------------------------------------------------------------------------------------

MOUNT_TRUE = CameraMount(offset_x=0.085, offset_y=-0.01, height=0.18, pitch=math.radians(18.0), roll=math.radians(-0.8), yaw=math.radians(1.5))
CAM_TRUE = CameraModel(K=K_TRUE, dist=DIST_TRUE, width=640, height=480, mount=MOUNT_TRUE)


def _corr(points_robot: np.ndarray, camera: CameraModel = CAM_TRUE, noise: float = 0.0, rng=None) -> list[Correspondence]:
    px = camera.project(points_robot)
    if noise:
        px = px + rng.normal(0, noise, px.shape)
    return [Correspondence(float(u), float(v), tuple(map(float, p))) for (u, v), p in zip(px, points_robot)]


def _assert_mount_close(m: CameraMount, tol_m: float = 1e-6, tol_rad: float = 1e-6) -> None:
    for k in ("offset_x", "offset_y", "height"):
        assert abs(getattr(m, k) - getattr(MOUNT_TRUE, k)) < tol_m, k
    for k in ("pitch", "roll", "yaw"):
        assert abs(getattr(m, k) - getattr(MOUNT_TRUE, k)) < tol_rad, k


def test_pnp_recovers_known_pose_from_floor_grid():
    xs, ys = np.meshgrid(np.arange(0.5, 2.01, 0.25), np.arange(-0.5, 0.51, 0.25))
    pts = np.stack([xs.ravel(), ys.ravel(), np.zeros(xs.size)], axis=1)
    result = solve_extrinsics(CAM_TRUE.with_mount(CameraMount()), _corr(pts))
    _assert_mount_close(result.mount)
    assert result.rms_px < 1e-4 and result.rms_plane_m < 1e-5


def test_pnp_with_noise_and_non_planar_points():
    rng = np.random.default_rng(7)
    pts = np.array([[0.6, 0.0, 0.0], [1.0, 0.4, 0.0], [1.5, -0.5, 0.0], [2.0, 0.3, 0.16], [1.2, -0.2, 0.16], [0.8, 0.3, 0.05], [1.7, 0.0, 0.1]])
    result = solve_extrinsics(CAM_TRUE, _corr(pts, noise=0.2, rng=rng))
    _assert_mount_close(result.mount, tol_m=0.01, tol_rad=math.radians(0.5))
    assert 0.05 < result.rms_px < 0.5


def test_paper_five_landmarks_with_robot_pose():
    """The paper's five points: goal posts, goal centre, the defense area's front corners, on the 2021 field."""
    names = ["goal_pos_post_left", "goal_pos_post_right", "goal_pos_centre", "defense_pos_front_left", "defense_pos_front_right"]
    field = CHALLENGE_2021
    pose = (-1.4, 0.05, math.radians(1.0))
    lm = field.landmarks()

    pts_field = np.array([lm[n] for n in names])
    px = CAM_TRUE.project(field_to_robot(pts_field, np.array(pose)))
    assert np.all(CAM_TRUE.in_view(field_to_robot(pts_field, np.array(pose))))
    cs = [Correspondence(float(u), float(v), tuple(p), n) for (u, v), p, n in zip(px, pts_field, names)]
    result = solve_extrinsics(CAM_TRUE.with_mount(CameraMount()), cs, pose)
    _assert_mount_close(result.mount, tol_m=1e-5, tol_rad=1e-5)


def test_pnp_refuses_too_few_points():
    pts = np.array([[0.6, 0.0, 0.0], [1.0, 0.4, 0.0], [1.5, -0.5, 0.0]])
    with pytest.raises(CalibrationError, match="at least 4"):
        solve_extrinsics(CAM_TRUE, _corr(pts))


def test_pnp_refuses_collinear_points():
    pts = np.array([[0.6, 0.0, 0.0], [1.0, 0.0, 0.0], [1.5, 0.0, 0.0], [2.0, 0.0, 0.0], [2.5, 0.0, 0.0]])
    with pytest.raises(CalibrationError, match="collinear"):
        solve_extrinsics(CAM_TRUE, _corr(pts))


def test_pnp_refuses_solution_below_floor():
    """Pixels of floor points seen from a camera under a glass floor, looking up."""
    pts = np.array([[0.6, 0.0, 0.0], [1.0, 0.4, 0.0], [1.5, -0.5, 0.0], [2.0, 0.3, 0.0], [1.2, -0.2, 0.0], [0.9, 0.2, 0.0]])
    centre = np.array([0.09, 0.0, -0.17])
    R_rc = CAM_TRUE.mount.rotation().copy()
    R_rc = np.diag([1.0, 1.0, -1.0]) @ R_rc @ np.diag([1.0, -1.0, 1.0])  # mirror in the floor, keep a rotation
    assert np.linalg.det(R_rc) > 0
    pc = (pts - centre) @ R_rc
    assert np.all(pc[:, 2] > 0)
    px = CAM_TRUE.project_camera(pc)
    cs = [Correspondence(float(u), float(v), tuple(p)) for (u, v), p in zip(px, pts)]
    with pytest.raises(CalibrationError, match="below the floor"):
        solve_extrinsics(CAM_TRUE, cs)


def _write_csv(path, header, rows):
    with open(path, "w", newline="") as fh:
        w = csv.writer(fh)
        w.writerow(header)
        w.writerows(rows)


def test_correspondence_csv_errors(tmp_path):
    p = tmp_path / "pts.csv"
    _write_csv(p, ["u", "v", "landmark"], [[10, 20, "no_such_point"]])
    with pytest.raises(CalibrationError, match="unknown landmark"):
        read_correspondences(p, CHALLENGE_2021)
    _write_csv(p, ["u", "v", "x"], [[10, 20, 1.0]])
    with pytest.raises(CalibrationError, match="'landmark' column or 'x' and 'y'"):
        read_correspondences(p, CHALLENGE_2021)
    _write_csv(p, ["u", "v", "x", "y"], [[10, "abc", 1.0, 0.0]])
    with pytest.raises(CalibrationError, match="column 'v' must be a number"):
        read_correspondences(p, CHALLENGE_2021)
    with pytest.raises(FileNotFoundError):
        read_correspondences(tmp_path / "missing.csv", CHALLENGE_2021)


def test_custom_field_file(tmp_path):
    p = tmp_path / "lab.json"
    p.write_text('{"length": 3.0, "width": 2.0, "goal_width": 0.6, "defense_width": 1.0, "defense_depth": 0.5}')
    f = load_field(path=p)
    assert f.name == "lab" and f.landmarks()["goal_pos_centre"][0] == pytest.approx(1.5)
    p.write_text('{"lenght": 3.0}')
    with pytest.raises(CalibrationError, match="unknown key"):
        load_field(path=p)
    t = tmp_path / "half.toml"  # the same keys in TOML, as everywhere a field is named
    t.write_text('name = "challenge_2021"\nwidth = 3.0\n')
    half = load_field(path=t)
    assert half.goals == 1 and half.width == 3.0 and "goal_neg_centre" not in half.landmarks()
    assert load_field(str(t)) == half


# --- CLI -------------------------------------------------------------------------------------------------


def test_cli_intrinsics_then_extrinsics(tmp_path, undistort_grid, capsys):
    from ssl_blackout.cli import main

    images = tmp_path / "imgs"
    images.mkdir()
    pattern = PatternSpec("chessboard", 9, 6, 0.025)
    _render(pattern, undistort_grid, images, _views()[:8])
    cam_path = tmp_path / "camera.yaml"
    assert main(["calibrate", "intrinsics", str(images), "--board", "9x6", "--square", "0.025", "--out", str(cam_path)]) == 0
    out = capsys.readouterr().out
    assert "RMS reprojection error" in out and "views used: 8" in out
    assert not has_mount(cam_path)
    cam = load_camera(cam_path)
    assert abs(cam.K[0, 0] - K_TRUE[0, 0]) / K_TRUE[0, 0] < 0.01

    # extrinsics from named landmarks on the 2021 field, robot pose given on the command line
    names = ["goal_pos_post_left", "goal_pos_post_right", "goal_pos_centre", "defense_pos_front_left", "defense_pos_front_right", "defense_pos_back_left", "defense_pos_back_right"]
    lm = CHALLENGE_2021.landmarks()
    pose = np.array([-0.8, 0.0, 0.0])

    true_cam = cam.with_mount(MOUNT_TRUE)
    pr = field_to_robot(np.array([lm[n] for n in names]), pose)
    px = true_cam.project(pr)
    pts = tmp_path / "pts.csv"
    _write_csv(pts, ["u", "v", "landmark"], [[f"{u:.3f}", f"{v:.3f}", n] for (u, v), n in zip(px, names)])
    out_cam = tmp_path / "mounted.yaml"
    rc = main(["calibrate", "extrinsics", str(pts), "--camera", str(cam_path), "--field", "challenge_2021", "--robot-pose", "-0.8", "0", "0", "--out", str(out_cam)])
    assert rc == 0
    out = capsys.readouterr().out
    assert "height:" in out and "pitch:" in out and "on the floor" in out
    m = load_camera(out_cam, require_mount=True).mount
    assert abs(m.height - MOUNT_TRUE.height) < 2e-3 and abs(m.pitch - MOUNT_TRUE.pitch) < math.radians(0.3)


def test_cli_extrinsics_bad_input_exits_2(tmp_path, capsys):
    from ssl_blackout.cli import main

    cam_path = tmp_path / "camera.yaml"
    save_camera(CAM_TRUE, cam_path)
    pts = tmp_path / "pts.csv"
    _write_csv(pts, ["u", "v", "x", "y"], [[300, 400, 0.5, 0.0], [320, 300, 1.0, 0.0], [330, 260, 1.5, 0.0]])
    assert main(["calibrate", "extrinsics", str(pts), "--camera", str(cam_path)]) == 2
    assert "at least 4" in capsys.readouterr().err
