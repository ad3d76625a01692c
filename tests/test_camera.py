"""Camera model: projection against OpenCV, back-projection, the paper's default, YAML files."""

from __future__ import annotations

import math
import os

import cv2
import numpy as np
import pytest

from perception.camera import (
    DEFAULT_CAMERA,
    PAPER_K,
    CameraFileError,
    CameraModel,
    CameraMount,
    angles_from_rotation,
    field_to_robot,
    load_camera,
    robot_to_field,
    save_camera,
)

DIST5 = np.array([-0.32, 0.11, 0.0012, -0.0008, -0.018])
DIST8 = np.array([-0.28, 0.09, 0.001, -0.0015, 0.01, 0.02, -0.01, 0.005])


def _cameras():
    mount = CameraMount(offset_x=0.07, offset_y=0.01, height=0.2, pitch=math.radians(22), roll=math.radians(1.5), yaw=math.radians(-3))
    K = np.array([[600.0, 0.0, 330.0], [0.0, 602.0, 236.0], [0.0, 0.0, 1.0]])
    return [DEFAULT_CAMERA, CameraModel(dist=DIST5), CameraModel(K=K, dist=DIST8, mount=mount)]


SKEWED = CameraModel(K=np.array([[600.0, 0.4, 330.0], [0.0, 602.0, 236.0], [0.0, 0.0, 1.0]]), dist=DIST5)


def _points_in_front(cam: CameraModel, rng: np.random.Generator, n: int = 400) -> np.ndarray:
    """Robot-frame points that land inside the image (sampled as pixels at random depths)."""
    px = np.c_[rng.uniform(0, cam.width - 1, n), rng.uniform(0, cam.height - 1, n)]
    rays = cam.pixel_rays(px)
    depth = rng.uniform(0.3, 5.0, n)
    return cam.centre_robot + rays * depth[:, None]


@pytest.mark.parametrize("cam", _cameras(), ids=["paper", "dist5", "dist8"])
def test_project_matches_cv2_projectpoints(cam):
    rng = np.random.default_rng(1)
    pts = _points_in_front(cam, rng)
    rvec, tvec = cam.rvec_tvec()
    ref, _ = cv2.projectPoints(pts, rvec, tvec, cam.K, cam.dist)
    np.testing.assert_allclose(cam.project(pts), ref[:, 0], atol=1e-6, rtol=0)


def test_skew_is_applied_after_distortion():
    """cv2.projectPoints ignores K[0, 1]; the model applies it as u = fx x + skew y + cx."""
    cam = SKEWED
    pts = _points_in_front(cam, np.random.default_rng(4), 50)
    plain = CameraModel(K=cam.K * np.array([[1, 0, 1], [1, 1, 1], [1, 1, 1]]), dist=cam.dist)
    rvec, tvec = plain.rvec_tvec()
    ref, _ = cv2.projectPoints(pts, rvec, tvec, plain.K, plain.dist)
    yd = (ref[:, 0, 1] - cam.K[1, 2]) / cam.K[1, 1]
    np.testing.assert_allclose(cam.project(pts)[:, 0], ref[:, 0, 0] + cam.K[0, 1] * yd, atol=1e-6)


def test_project_field_matches_cv2_with_robot_pose():
    cam = CameraModel(dist=DIST5)
    pose = np.array([1.2, -0.7, 2.3])
    rng = np.random.default_rng(2)
    pts_robot = _points_in_front(cam, rng)
    pts_field = robot_to_field(pts_robot, pose)
    rvec, tvec = cam.rvec_tvec()
    ref, _ = cv2.projectPoints(pts_robot, rvec, tvec, cam.K, cam.dist)
    np.testing.assert_allclose(cam.project_field(pts_field, pose), ref[:, 0], atol=1e-6, rtol=0)
    np.testing.assert_allclose(field_to_robot(pts_field, pose), pts_robot, atol=1e-12)


def test_points_behind_the_camera_project_to_nan():
    cam = DEFAULT_CAMERA
    behind = cam.centre_robot + np.array([-1.0, 0.0, 0.0])
    assert np.all(np.isnan(cam.project(behind)))
    assert not cam.in_view(behind)


@pytest.mark.parametrize("cam", [*_cameras(), SKEWED], ids=["paper", "dist5", "dist8", "skew"])
def test_pixel_floor_pixel_round_trip(cam):
    uu, vv = np.meshgrid(np.linspace(0, cam.width - 1, 41), np.linspace(0, cam.height - 1, 31))
    px = np.stack([uu.ravel(), vv.ravel()], axis=1)
    floor = cam.pixel_to_plane(px, 0.0)
    below = np.isfinite(floor[:, 0])
    horizon = np.array([cam.horizon_row(u) for u in px[:, 0]])
    assert below.sum() > 0.7 * len(px)
    assert below[px[:, 1] > horizon + 60].all()  # well below the (pinhole) horizon every ray meets the floor
    np.testing.assert_allclose(floor[below, 2], 0.0, atol=1e-12)
    np.testing.assert_allclose(cam.project(floor[below]), px[below], atol=1e-6, rtol=0)
    # pixel_to_floor is the (x, y) of the same points
    np.testing.assert_allclose(cam.pixel_to_floor(px)[below], floor[below, :2], atol=1e-12)


def test_pixel_to_plane_at_ball_height_round_trip():
    cam = CameraModel(dist=DIST5)
    px = np.array([[320.0, 300.0], [10.0, 470.0], [630.0, 200.0]])
    pts = cam.pixel_to_plane(px, 0.0215)
    np.testing.assert_allclose(pts[:, 2], 0.0215, atol=1e-12)
    np.testing.assert_allclose(cam.project(pts), px, atol=1e-6)


def test_pixels_above_the_horizon_do_not_meet_the_floor():
    cam = DEFAULT_CAMERA
    row = cam.horizon_row()
    assert 0 < row < cam.height / 2
    above = cam.pixel_to_floor(np.array([[cam.K[0, 2], row - 2.0]]))
    below = cam.pixel_to_floor(np.array([[cam.K[0, 2], row + 2.0]]))
    assert np.all(np.isnan(above))
    assert np.all(np.isfinite(below)) and below[0, 0] > 3.0  # just below the horizon: far away


def test_horizon_row_is_where_far_floor_points_land():
    cam = CameraModel(mount=CameraMount(pitch=math.radians(12), roll=math.radians(2.0), yaw=0.1))
    for u in (50.0, 320.0, 600.0):
        ray = cam.pixel_rays(np.array([[u, cam.horizon_row(u)]]))[0]
        assert abs(ray[2]) < 1e-9 * np.linalg.norm(ray)


def test_default_is_the_papers_camera():
    cam = DEFAULT_CAMERA
    np.testing.assert_array_equal(cam.K, [[642.41, 0, 322.80], [0, 642.54, 239.76], [0, 0, 1]])
    np.testing.assert_array_equal(cam.K, PAPER_K)
    assert (cam.width, cam.height) == (640, 480)
    m = cam.mount
    assert m.height == pytest.approx(0.1714)
    assert math.degrees(m.pitch) == pytest.approx(106.94 - 90.0)
    assert math.degrees(m.roll) == pytest.approx(-0.43)
    assert math.degrees(m.yaw) == pytest.approx(-0.38)
    assert m.offset_x == pytest.approx(0.09, abs=0.01)
    # the optical axis points forward and 16.94 degrees down
    axis = cam.rotation_robot_from_camera @ np.array([0.0, 0.0, 1.0])
    assert math.degrees(math.asin(-axis[2])) == pytest.approx(16.94, abs=0.02)
    assert axis[0] > 0.95
    assert math.degrees(cam.hfov) == pytest.approx(2 * math.degrees(math.atan(320 / 642.4)), abs=0.1)


def test_mount_angles_round_trip():
    m = CameraMount(pitch=0.3, roll=-0.05, yaw=0.2)
    assert angles_from_rotation(m.rotation()) == pytest.approx((0.3, -0.05, 0.2), abs=1e-12)


def test_in_view_image_edges_and_margin():
    cam = DEFAULT_CAMERA
    pts = cam.pixel_to_plane(np.array([[1.0, 470.0], [320.0, 300.0], [638.0, 470.0]]), 0.0)
    assert cam.in_view(pts).all()
    assert not cam.in_view(pts, margin_px=5.0)[[0, 2]].any()
    assert not cam.in_view(np.array([0.0, 3.0, 0.0]))  # to the side


def test_in_view_refuses_points_beyond_the_distortion_fold():
    cam = CameraModel(dist=np.array([-0.3, 0.12, 0.0, 0.0, -0.02]))
    # a point 65 degrees off axis: the polynomial folds it back into the image
    pc = np.array([math.tan(math.radians(65.0)), 0.0, 1.0])
    p = cam.camera_to_robot(pc)
    u, v = cam.project(p)
    assert 0 <= u <= cam.width - 1 and 0 <= v <= cam.height - 1
    assert not cam.in_view(p)


def test_scaled_camera_projects_proportionally():
    cam = CameraModel(dist=DIST5)
    small = cam.scaled(160, 120)
    pts = _points_in_front(cam, np.random.default_rng(3), 50)
    np.testing.assert_allclose(small.project(pts), cam.project(pts) / 4.0, atol=1e-9)


def test_invalid_models_are_refused():
    with pytest.raises(ValueError, match="camera_matrix"):
        CameraModel(K=np.eye(2))
    with pytest.raises(ValueError, match="distortion"):
        CameraModel(dist=np.array([0.1, np.nan, 0, 0, 0]))
    with pytest.raises(ValueError, match="height"):
        CameraMount(height=-0.1)
    with pytest.raises(ValueError, match="pitch"):
        CameraMount(pitch=float("nan"))


# --- files ----------------------------------------------------------------------------------------------


def test_save_load_round_trip(tmp_path):
    mount = CameraMount(offset_x=0.08, offset_y=-0.01, height=0.18, pitch=math.radians(15), roll=0.01, yaw=-0.02)
    cam = CameraModel(dist=DIST5, mount=mount)
    path = tmp_path / "cam.yaml"
    save_camera(cam, path)
    text = path.read_text()
    for key in ("camera_matrix", "distortion_coefficients", "image_width", "image_height", "mount_height"):
        assert key in text
    back = load_camera(path)
    np.testing.assert_allclose(back.K, cam.K)
    np.testing.assert_allclose(back.dist, cam.dist)
    assert (back.width, back.height) == (640, 480)
    for name in ("offset_x", "offset_y", "height", "pitch", "roll", "yaw"):
        assert getattr(back.mount, name) == pytest.approx(getattr(mount, name), abs=1e-12)


def test_load_reads_opencv_calibration_sample_output(tmp_path):
    """A file as OpenCV's calibration sample writes it (no mount): the default mount is used."""
    path = tmp_path / "out_camera_data.yml"
    fs = cv2.FileStorage(str(path), cv2.FILE_STORAGE_WRITE)
    fs.write("calibration_time", "today")
    fs.write("image_width", 640)
    fs.write("image_height", 480)
    fs.write("camera_matrix", PAPER_K)
    fs.write("distortion_coefficients", DIST5.reshape(5, 1))
    fs.write("avg_reprojection_error", 0.3)
    fs.release()
    cam = load_camera(path)
    np.testing.assert_allclose(cam.dist, DIST5)
    assert cam.mount == CameraMount()
    with pytest.raises(CameraFileError, match="mount_height"):
        load_camera(path, require_mount=True)


def _write(path, **entries):
    fs = cv2.FileStorage(str(path), cv2.FILE_STORAGE_WRITE)
    for key, value in entries.items():
        if value is not None:
            fs.write(key, value)
    fs.release()
    return path


_GOOD = {
    "image_width": 640,
    "image_height": 480,
    "camera_matrix": PAPER_K,
    "distortion_coefficients": DIST5.reshape(5, 1),
    "mount_offset_x": 0.09,
    "mount_offset_y": 0.0,
    "mount_height": 0.1714,
    "mount_pitch_deg": 16.94,
    "mount_roll_deg": -0.43,
    "mount_yaw_deg": -0.38,
}


@pytest.mark.parametrize(
    "changes, key",
    [
        ({"camera_matrix": None}, "camera_matrix"),
        ({"distortion_coefficients": None}, "distortion_coefficients"),
        ({"image_width": None}, "image_width"),
        ({"image_height": None}, "image_height"),
        ({"mount_pitch_deg": None}, "mount_pitch_deg"),
        ({"camera_matrix": np.eye(2)}, "camera_matrix"),
        ({"camera_matrix": np.ones((3, 4))}, "camera_matrix"),
        ({"distortion_coefficients": np.zeros((3, 1))}, "distortion_coefficients"),
        ({"distortion_coefficients": np.zeros((3, 3))}, "distortion_coefficients"),
        ({"camera_matrix": np.where(np.eye(3) > 0, np.nan, 0.0)}, "camera_matrix"),
        ({"distortion_coefficients": np.array([[0.1], [np.inf], [0.0], [0.0], [0.0]])}, "distortion_coefficients"),
        ({"camera_matrix": PAPER_K * np.array([[-1.0], [1.0], [1.0]])}, "camera_matrix"),
        ({"mount_yaw_deg": float("inf")}, "mount_yaw_deg"),
        ({"mount_height": float("nan")}, "mount_height"),
        ({"mount_height": -0.05}, "mount_height"),
        ({"mount_height": 0.0}, "mount_height"),
        ({"image_width": "wide"}, "image_width"),
        ({"image_height": -480}, "image_"),
    ],
)
def test_bad_files_name_the_key(tmp_path, changes, key):
    path = _write(tmp_path / "bad.yaml", **{**_GOOD, **changes})
    with pytest.raises(CameraFileError, match=key):
        load_camera(path)


def test_good_reference_file_loads(tmp_path):
    cam = load_camera(_write(tmp_path / "good.yaml", **_GOOD))
    np.testing.assert_allclose(cam.K, PAPER_K)


def test_missing_and_unreadable_files(tmp_path):
    with pytest.raises(CameraFileError, match="does not exist"):
        load_camera(tmp_path / "nope.yaml")
    garbage = tmp_path / "garbage.yaml"
    garbage.write_text("%YAML:1.0\n---\ncamera_matrix: [unclosed\n  {{{\n")
    with pytest.raises(CameraFileError, match="garbage.yaml"):
        load_camera(garbage)
    empty = tmp_path / "empty.yaml"
    empty.write_text("%YAML:1.0\n---\n")
    with pytest.raises(CameraFileError, match="camera_matrix"):
        load_camera(empty)
    if os.name == "posix" and os.geteuid() != 0:
        locked = _write(tmp_path / "locked.yaml", **_GOOD)
        locked.chmod(0)
        try:
            with pytest.raises(CameraFileError, match="locked.yaml"):
                load_camera(locked)
        finally:
            locked.chmod(0o644)
