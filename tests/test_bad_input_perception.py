"""Bad input to the perception commands, driven through the CLI as a user would (issue 20, items 5-7).

Each case: nonzero exit, exactly one line on stderr naming the file, no traceback, and no output file
left behind (or half-written). Plus the inputs that must now work: ROS camera_info files, ``--plot`` a
folder.
"""

from __future__ import annotations

import json
import math
import os
import subprocess
import sys
from pathlib import Path

import numpy as np
import pytest

from perception.camera import DEFAULT_CAMERA, PAPER_K, load_camera, save_camera
from perception.field import BALL
from perception.localization import sphere_box

ROOT = Path(__file__).resolve().parents[1]
MODEL = ROOT / "models" / "detector.onnx"


def cli(*args: str, cwd: Path | None = None) -> subprocess.CompletedProcess:
    env = {**os.environ, "PYTHONPATH": str(ROOT) + os.pathsep + os.environ.get("PYTHONPATH", "")}
    return subprocess.run(
        [sys.executable, "-m", "ssl_blackout.cli", *map(str, args)],
        capture_output=True, text=True, env=env, cwd=cwd, timeout=300,
    )


def assert_one_line_error(r: subprocess.CompletedProcess, *names: str) -> str:
    assert r.returncode != 0, r.stdout
    assert "Traceback" not in r.stderr, r.stderr
    lines = [ln for ln in r.stderr.splitlines() if ln.strip()]
    assert len(lines) == 1, r.stderr
    for name in names:
        assert name in lines[0], lines[0]
    return lines[0]


# --- camera files ---------------------------------------------------------------------------------------

def ros_yaml(k=(600.0, 0.0, 320.0, 0.0, 600.0, 240.0, 0.0, 0.0, 1.0), d=(0.01, -0.02, 0.0, 0.0, 0.0), rows=3) -> str:
    fmt = lambda v: ", ".join(str(x) for x in v)  # noqa: E731
    return (
        "image_width: 640\nimage_height: 480\ncamera_name: narrow_stereo\n"
        f"camera_matrix:\n  rows: {rows}\n  cols: 3\n  data: [{fmt(k)}]\n"
        "distortion_model: plumb_bob\n"
        f"distortion_coefficients:\n  rows: 1\n  cols: {len(d)}\n  data: [{fmt(d)}]\n"
        "rectification_matrix:\n  rows: 3\n  cols: 3\n  data: [1, 0, 0, 0, 1, 0, 0, 0, 1]\n"
        "projection_matrix:\n  rows: 3\n  cols: 4\n  data: [600, 0, 320, 0, 0, 600, 240, 0, 0, 0, 1, 0]\n"
    )


BAD_CAMERA_FILES = {
    "plain_yaml": (
        "image_width: 640\nimage_height: 480\ncamera_matrix: [[600, 0, 320], [0, 600, 240], [0, 0, 1]]\n"
        "distortion_coefficients: [0, 0, 0, 0, 0]\n",
        "camera_matrix",
    ),
    "bare_nan": ("nan\n", "mapping"),
    "ros_rows_data_mismatch": (ros_yaml(rows=4), "camera_matrix"),
    "opencv_rows_data_mismatch": (
        "%YAML:1.0\n---\nimage_width: 640\nimage_height: 480\ncamera_matrix: !!opencv-matrix\n   rows: 3\n"
        "   cols: 3\n   dt: d\n   data: [ 600., 0., 320., 0., 600., 240., 0., 0. ]\n"
        "distortion_coefficients: !!opencv-matrix\n   rows: 5\n   cols: 1\n   dt: d\n   data: [ 0., 0., 0., 0., 0. ]\n",
        "camera_matrix",
    ),
    "ros_nan_value": (ros_yaml(d=(".nan", 0, 0, 0, 0)), "distortion_coefficients"),
    "distortion_1e30": (ros_yaml(d=("1e30", 0, 0, 0, 0)), "distortion_coefficients"),
    "principal_point_outside": (ros_yaml(k=(600, 0, 3200, 0, 600, 240, 0, 0, 1)), "camera_matrix"),
    "fisheye_model": (ros_yaml().replace("plumb_bob", "equidistant"), "distortion_model"),
}


@pytest.mark.parametrize("case", sorted(BAD_CAMERA_FILES))
def test_bad_camera_file_is_one_line_naming_file_and_key(tmp_path, case):
    text, key = BAD_CAMERA_FILES[case]
    cam = tmp_path / f"{case}.yaml"
    cam.write_text(text)
    samples = tmp_path / "samples.csv"
    samples.write_text("label,xmin,ymin,xmax,ymax,ground_u,ground_v,x,y\n")
    marks = tmp_path / "marks.csv"
    marks.write_text("u,v,x,y\n1,2,0.5,0\n")
    out = tmp_path / "out.json"
    for args in (
        ("eval", "localization", samples, "--camera", cam),
        ("calibrate", "ground-regression", samples, "--camera", cam, "--out", out),
        ("calibrate", "extrinsics", marks, "--camera", cam, "--out", tmp_path / "out.yaml"),
    ):
        assert_one_line_error(cli(*args), cam.name, key)
    assert not out.exists() and not (tmp_path / "out.yaml").exists()


def _ball_samples(camera, path: Path) -> None:
    off = camera.centre_robot[:2]
    rows = ["label,xmin,ymin,xmax,ymax,ground_u,ground_v,x,y"]
    for f in (0.5, 0.75, 1.0, 1.25, 1.5, 1.75, 2.0):
        for lat in (-0.25, 0.0, 0.25):
            p = off + (f, lat)
            b = sphere_box(camera, np.array([p[0], p[1], BALL.radius]), BALL.radius)
            g = camera.project(np.array([p[0], p[1], 0.0]))
            rows.append(",".join(["ball", *(f"{v:.4f}" for v in (*b, *g)), str(f), str(lat)]))
    path.write_text("\n".join(rows) + "\n")


def test_ros_camera_info_is_accepted_by_the_commands(tmp_path):
    cam = tmp_path / "ros.yaml"
    k = PAPER_K.reshape(-1)
    cam.write_text(ros_yaml(k=tuple(k), d=(0.0, 0.0, 0.0, 0.0, 0.0)))
    loaded = load_camera(cam)
    np.testing.assert_allclose(loaded.K, PAPER_K)
    samples = tmp_path / "samples.csv"
    _ball_samples(DEFAULT_CAMERA, samples)
    r = cli("eval", "localization", samples, "--camera", cam, "--json")
    assert r.returncode == 0, r.stderr
    d = json.loads(r.stdout)
    assert d["n"] == 21 and d["rmse_all_mm"] < 5.0
    # a ROS file with this project's mount keys added: the ground regression also compares the geometric method
    m = DEFAULT_CAMERA.mount
    cam.write_text(
        cam.read_text()
        + f"mount_offset_x: {m.offset_x}\nmount_offset_y: {m.offset_y}\nmount_height: {m.height}\n"
        + f"mount_pitch_deg: {math.degrees(m.pitch)}\nmount_roll_deg: {math.degrees(m.roll)}\nmount_yaw_deg: {math.degrees(m.yaw)}\n"
    )
    assert load_camera(cam).mount == m
    r = cli("calibrate", "ground-regression", samples, "--camera", cam, "--out", tmp_path / "reg.json")
    assert r.returncode == 0, r.stderr
    reg = json.loads((tmp_path / "reg.json").read_text())["classes"]["ball"]
    assert reg["auto_bands"]["methods"] == ["geometric", "geometric"]  # exact boxes: nothing to learn


# --- unwritable outputs and --plot ----------------------------------------------------------------------

def test_unwritable_out_is_refused_before_the_calibration_runs(tmp_path):
    blocker = tmp_path / "a_file"
    blocker.write_text("not a folder")
    cam = tmp_path / "camera.yaml"
    save_camera(DEFAULT_CAMERA, cam)
    samples = tmp_path / "samples.csv"
    _ball_samples(DEFAULT_CAMERA, samples)
    out = blocker / "reg.json"
    assert_one_line_error(cli("calibrate", "ground-regression", samples, "--camera", cam, "--out", out), str(out))
    # intrinsics: the folder holds no images, yet the error is about --out: it was checked first
    empty = tmp_path / "images"
    empty.mkdir()
    out = blocker / "camera.yaml"
    assert_one_line_error(cli("calibrate", "intrinsics", empty, "--out", out), str(out))
    marks = tmp_path / "marks.csv"
    marks.write_text("u,v,x,y\n1,2,0.5,0\n")
    assert_one_line_error(cli("calibrate", "extrinsics", marks, "--camera", cam, "--out", out), str(out))
    assert_one_line_error(cli("calibrate", "ground-regression", samples, "--camera", cam, "--out", tmp_path), str(tmp_path))
    assert sorted(p.name for p in tmp_path.iterdir()) == ["a_file", "camera.yaml", "images", "marks.csv", "samples.csv"]


@pytest.mark.parametrize("kind", ["folder", "no_suffix"])
def test_plot_writes_the_path_it_names(tmp_path, kind):
    cam = tmp_path / "camera.yaml"
    save_camera(DEFAULT_CAMERA, cam)
    samples = tmp_path / "samples.csv"
    _ball_samples(DEFAULT_CAMERA, samples)
    if kind == "folder":
        arg = tmp_path / "plots"
        arg.mkdir()
        expected = arg / "localization.png"
    else:
        arg, expected = tmp_path / "scatter", tmp_path / "scatter.png"
    r = cli("eval", "localization", samples, "--camera", cam, "--method", "geometric", "--plot", arg)
    assert r.returncode == 0, r.stderr
    assert f"wrote {expected}" in r.stdout
    assert expected.is_file() and expected.read_bytes()[:4] == b"\x89PNG"
    if kind == "folder":
        assert not Path(str(arg) + ".png").exists()


# --- detector evaluation ----------------------------------------------------------------------------------

def _varint(b: bytes, i: int) -> tuple[int, int]:
    shift = value = 0
    while True:
        c = b[i]
        i += 1
        value |= (c & 0x7F) << shift
        if c < 0x80:
            return value, i
        shift += 7


def _enc_varint(n: int) -> bytes:
    out = bytearray()
    while True:
        c = n & 0x7F
        n >>= 7
        out.append(c | (0x80 if n else 0))
        if not n:
            return bytes(out)


def model_with_metadata(src: Path, dst: Path, changes: dict[str, str]) -> Path:
    """A copy of an ONNX model with some metadata_props values replaced (ModelProto field 14 holds
    StringStringEntryProto {1: key, 2: value}); done on the protobuf wire format, needing no onnx."""
    b = src.read_bytes()
    out = bytearray()
    i = 0
    while i < len(b):
        start = i
        tag, i = _varint(b, i)
        field, wire = tag >> 3, tag & 7
        if wire == 0:
            _, i = _varint(b, i)
        elif wire == 1:
            i += 8
        elif wire == 5:
            i += 4
        elif wire == 2:
            n, j = _varint(b, i)
            payload, i = b[j : j + n], j + n
            if field == 14:
                kv, k = {}, 0
                while k < len(payload):
                    t, k = _varint(payload, k)
                    m, k = _varint(payload, k)
                    kv[t >> 3] = payload[k : k + m].decode()
                    k += m
                if kv.get(1) in changes:
                    key, value = kv[1].encode(), changes[kv[1]].encode()
                    entry = b"\x0a" + _enc_varint(len(key)) + key + b"\x12" + _enc_varint(len(value)) + value
                    out += _enc_varint(tag) + _enc_varint(len(entry)) + entry
                    continue
        else:
            raise ValueError(f"unexpected wire type {wire}")
        out += b[start:i]
    dst.write_bytes(bytes(out))
    return dst


def _dataset(root: Path, label: str = "1 0.5 0.5 0.1 0.1\n") -> Path:
    import cv2

    (root / "images").mkdir(parents=True)
    (root / "labels").mkdir()
    img = np.full((120, 160, 3), 90, np.uint8)
    cv2.circle(img, (80, 60), 8, (0, 128, 255), -1)
    for k in range(3):
        cv2.imwrite(str(root / "images" / f"{k:05d}.jpg"), img)
        (root / "labels" / f"{k:05d}.txt").write_text(label)
    return root


@pytest.mark.skipif(not MODEL.is_file(), reason="no shipped detector model")
def test_detector_with_other_class_list_is_refused(tmp_path):
    data = _dataset(tmp_path / "data")
    two = model_with_metadata(MODEL, tmp_path / "two.onnx", {"classes": json.dumps(["robot", "ball"])})
    from perception.detector import Detector

    assert Detector(two).classes == ("robot", "ball")  # the rewritten model still loads
    line = assert_one_line_error(cli("eval", "detector", data, "--model", two), "two.onnx", str(data))
    assert "['robot', 'ball']" in line and "['robot', 'ball', 'goal']" in line
    pytest.importorskip("faster_coco_eval", reason="the metrics of the matching model need faster-coco-eval (eval extra)")
    r = cli("eval", "detector", data, "--model", MODEL, "--json")
    assert r.returncode == 0, r.stderr


@pytest.mark.skipif(not MODEL.is_file(), reason="no shipped detector model")
def test_truncated_jpeg_is_refused(tmp_path):
    data = _dataset(tmp_path / "data")
    jpg = data / "images" / "00001.jpg"
    b = jpg.read_bytes()
    jpg.write_bytes(b[: len(b) * 2 // 3])
    assert_one_line_error(cli("eval", "detector", data, "--model", MODEL), "00001.jpg", "truncated")


@pytest.mark.skipif(not MODEL.is_file(), reason="no shipped detector model")
def test_label_box_outside_the_image_is_refused(tmp_path):
    data = _dataset(tmp_path / "data", label="1 0.5 0.5 0.1 0.1\n1 1.5 0.5 0.1 0.1\n")
    assert_one_line_error(cli("eval", "detector", data, "--model", MODEL), "00000.txt:2", "outside")
