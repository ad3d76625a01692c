"""Detector runtime: metadata, pre/post-processing, refused inputs, and the shipped model on real and rendered
frames."""

from __future__ import annotations

import json
from pathlib import Path

import numpy as np
import pytest

from perception.detection import Detection
from perception.detector import (DEFAULT_MODEL, REQUIRED_METADATA, Detector, ModelFormatError, ModelSpec,
                                 check_frame, default_providers, letterbox_transform, place_frame, preprocess)
from perception.percept import ObjectClass

onnx = pytest.importorskip("onnx")
DATA = Path(__file__).resolve().parents[2] / "shared" / "ssl-dataset" / "train"
SPEC = ModelSpec(("robot", "ball", "goal"), 64, 32, (127.0, 127.0, 127.0), (128.0, 128.0, 128.0), "RGB",
                 "letterbox", 127.0, "xyxy_scores")


def constant_model(path: Path, output: np.ndarray, metadata: dict[str, str] | None, width: int = 64,
                   height: int = 32) -> Path:
    """An ONNX graph (1, 3, height, width) -> ``output`` + 0 * mean(input), with the given metadata."""
    from onnx import TensorProto, helper, numpy_helper

    graph = helper.make_graph(
        [helper.make_node("ReduceMean", ["images"], ["m"], keepdims=0),
         helper.make_node("Mul", ["m", "zero"], ["z"]),
         helper.make_node("Add", ["const", "z"], ["detections"])],
        "constant",
        [helper.make_tensor_value_info("images", TensorProto.FLOAT, [1, 3, height, width])],
        [helper.make_tensor_value_info("detections", TensorProto.FLOAT, list(output.shape))],
        [numpy_helper.from_array(output.astype(np.float32), "const"),
         numpy_helper.from_array(np.zeros((), np.float32), "zero")],
    )
    model = helper.make_model(graph, opset_imports=[helper.make_opsetid("", 17)])
    model.ir_version = 8
    for k, v in (metadata or {}).items():
        entry = model.metadata_props.add()
        entry.key, entry.value = k, v
    onnx.save(model, str(path))
    return path


# One ball box in network pixels (letterbox 128x64 frame -> 64x32 canvas, scale 0.5, no padding) and a robot
# duplicate pair that NMS must merge.
OUTPUT = np.array([[
    [10, 4, 20, 14, 0.05, 0.9, 0.0],
    [30, 10, 50, 30, 0.8, 0.0, 0.1],
    [31, 10, 51, 30, 0.7, 0.0, 0.0],
    [0, 0, 5, 5, 0.1, 0.1, 0.1],
]], np.float32)


@pytest.fixture()
def const_detector(tmp_path):
    path = constant_model(tmp_path / "c.onnx", OUTPUT, SPEC.to_metadata())
    return Detector(path, providers=["CPUExecutionProvider"], threads=1, score_threshold=0.3, iou_threshold=0.5)


def test_decode_nms_and_frame_mapping(const_detector):
    dets = const_detector.detect(np.zeros((64, 128, 3), np.uint8))
    assert [d.cls for d in dets] == [ObjectClass.BALL, ObjectClass.ROBOT]
    assert all(isinstance(d, Detection) for d in dets)
    np.testing.assert_allclose(dets[0].box, (20, 8, 40, 28))  # network px / 0.5
    np.testing.assert_allclose(dets[1].box, (60, 20, 100, 60))
    assert dets[0].score == pytest.approx(0.9)


def test_letterbox_padding_maps_back(const_detector):
    # A 64x64 frame onto 64x32: scale 0.5, 16 px padding left and right.
    t = letterbox_transform(64, 64, SPEC)
    assert (t.scale_x, t.scale_y, t.pad_x, t.pad_y) == (0.5, 0.5, 16.0, 0.0)
    dets = const_detector.detect(np.zeros((64, 64, 3), np.uint8))
    # ball x1 = (10 - 16) / 0.5 = -12 is clipped to the frame edge
    np.testing.assert_allclose(dets[0].box, (0.0, 8, 8, 28))


def test_preprocess_colour_and_normalisation():
    frame = np.zeros((32, 64, 3), np.uint8)
    frame[..., 2] = 255  # red in BGR
    x, t = preprocess(frame, SPEC)
    assert x.shape == (1, 3, 32, 64) and x.dtype == np.float32
    np.testing.assert_allclose(x[0, 0], 1.0)  # R channel first: (255 - 127) / 128
    np.testing.assert_allclose(x[0, 1], -127 / 128)
    canvas, _ = place_frame(np.zeros((10, 10, 3), np.uint8), SPEC)
    assert canvas.shape == (32, 64, 3) and canvas[0, 0, 0] == 127 and canvas[16, 32, 0] == 0


@pytest.mark.parametrize("frame, match", [
    (np.zeros((32, 64), np.uint8), "shape"),
    (np.zeros((32, 64, 1), np.uint8), "shape"),
    (np.zeros((32, 64, 4), np.uint8), "shape"),
    (np.zeros((32, 64, 3), np.float32), "dtype"),
    (np.zeros((32, 64, 3), np.uint16), "dtype"),
    (np.zeros((1, 64, 3), np.uint8), "too small"),
])
def test_refused_frames(const_detector, frame, match):
    with pytest.raises(ValueError, match=match):
        const_detector.detect(frame)


def test_refused_non_array():
    with pytest.raises(TypeError, match="numpy array"):
        check_frame([[1, 2, 3]])


def test_missing_and_corrupt_model(tmp_path):
    with pytest.raises(FileNotFoundError, match="not found"):
        Detector(tmp_path / "nope.onnx")
    bad = tmp_path / "bad.onnx"
    bad.write_bytes(b"this is not an onnx file" * 10)
    with pytest.raises(ModelFormatError, match="cannot load"):
        Detector(bad, providers=["CPUExecutionProvider"])


def test_model_without_metadata_is_refused(tmp_path):
    path = constant_model(tmp_path / "m.onnx", OUTPUT, None)
    with pytest.raises(ModelFormatError, match="lacks detector metadata"):
        Detector(path, providers=["CPUExecutionProvider"])
    meta = SPEC.to_metadata()
    del meta["mean"]
    with pytest.raises(ModelFormatError, match="mean"):
        Detector(constant_model(tmp_path / "m2.onnx", OUTPUT, meta), providers=["CPUExecutionProvider"])


def test_malformed_metadata_and_shape_mismatch(tmp_path):
    meta = SPEC.to_metadata() | {"resize": "crop"}
    with pytest.raises(ModelFormatError, match="resize"):
        Detector(constant_model(tmp_path / "a.onnx", OUTPUT, meta), providers=["CPUExecutionProvider"])
    meta = SPEC.to_metadata() | {"classes": "[robot"}
    with pytest.raises(ModelFormatError, match="malformed"):
        Detector(constant_model(tmp_path / "b.onnx", OUTPUT, meta), providers=["CPUExecutionProvider"])
    meta = SPEC.to_metadata() | {"input_width": "96"}
    with pytest.raises(ModelFormatError, match="input shape"):
        Detector(constant_model(tmp_path / "c.onnx", OUTPUT, meta), providers=["CPUExecutionProvider"])


def test_bad_arguments(tmp_path):
    path = constant_model(tmp_path / "c.onnx", OUTPUT, SPEC.to_metadata())
    with pytest.raises(ValueError, match="score_threshold"):
        Detector(path, score_threshold=1.5)
    with pytest.raises(ValueError, match="not available"):
        Detector(path, providers=["NoSuchExecutionProvider"])
    with pytest.raises(ValueError, match="threads"):
        Detector(path, threads=0)


def test_default_providers_order():
    assert default_providers(["CPUExecutionProvider"]) == ["CPUExecutionProvider"]
    full = default_providers(["CUDAExecutionProvider", "TensorrtExecutionProvider", "CPUExecutionProvider"])
    assert [p[0] if isinstance(p, tuple) else p for p in full] == [
        "TensorrtExecutionProvider", "CUDAExecutionProvider", "CPUExecutionProvider"]
    assert full[0][1]["trt_fp16_enable"] is True and full[0][1]["trt_engine_cache_enable"] is True


# ----------------------------------------------------------------------------------------- the shipped model
@pytest.fixture(scope="module")
def shipped():
    if not DEFAULT_MODEL.is_file():
        pytest.fail(f"the shipped model {DEFAULT_MODEL} is missing")
    return Detector(threads=2)


def test_shipped_model_metadata(shipped):
    import onnxruntime as ort

    meta = ort.InferenceSession(str(DEFAULT_MODEL), providers=["CPUExecutionProvider"]).get_modelmeta()
    assert set(REQUIRED_METADATA) <= set(meta.custom_metadata_map)
    assert shipped.classes == ("robot", "ball", "goal")
    assert json.loads(meta.custom_metadata_map["trained"])["epochs"] >= 1


@pytest.mark.skipif(not DATA.is_dir(), reason="../shared/ssl-dataset not present")
def test_shipped_model_on_real_validation_frame(shipped):
    from perception.coco_eval import load_yolo_dataset, split_train_val
    import cv2

    _, val = split_train_val(load_yolo_dataset(DATA))
    hits = 0
    frames = [s for s in val if (s.classes == 1).sum() == 1][:10]
    for s in frames:
        ball = s.boxes[s.classes == 1][0]
        dets = [d for d in shipped.detect(cv2.imread(str(s.image_path))) if d.cls == ObjectClass.BALL]
        hits += any(np.linalg.norm(d.centre - (ball[:2] + ball[2:]) / 2) < 6 for d in dets)
    assert hits >= 0.8 * len(frames)


@pytest.mark.parametrize("ball_robot", [(0.5, 0.0), (1.0, 0.2), (1.5, -0.3), (2.0, 0.1)])
@pytest.mark.parametrize("ego", [(0.0, 0.0, 0.0), (-2.0, 1.0, 0.3)])
def test_shipped_model_finds_rendered_ball(shipped, ball_robot, ego):
    """A ball placed 0.5-2 m in front of the robot, rendered with domain randomisation: the detector's ball box
    overlaps the renderer's ground-truth box with IoU >= 0.5."""
    pytest.importorskip("ssl_blackout_env.onboard")
    from perception.camera import DEFAULT_CAMERA
    from perception.detector import box_iou
    from perception.field import BALL
    from ssl_blackout_env.onboard import DomainRandomization, OnboardRenderer, RenderConfig
    from ssl_blackout_env.scene import Scene

    renderer = OnboardRenderer(DEFAULT_CAMERA, RenderConfig(randomization=DomainRandomization()))
    c, s = np.cos(ego[2]), np.sin(ego[2])
    x, y = ball_robot
    ball = np.array([ego[0] + c * x - s * y, ego[1] + s * x + c * y, BALL.radius])
    frame, gt = renderer.render(Scene(ego=np.array(ego), ball=ball), np.random.default_rng(7))
    truth = [g.box for g in gt if g.cls == ObjectClass.BALL]
    assert len(truth) == 1
    found = [d.box for d in shipped.detect(frame) if d.cls == ObjectClass.BALL]
    assert found, "no ball detected"
    assert box_iou(np.array(truth[0]), np.array(found)).max() >= 0.5


# ------------------------------------------------------------------------------------- training-side helpers
def test_augment_moves_boxes_with_pixels():
    from perception.detector_train import Item, augment

    img = np.zeros((100, 200, 3), np.uint8)
    img[20:40, 30:70] = 255  # object at x 30..70, y 20..40
    item = Item(img, np.array([[30.0, 20.0, 70.0, 40.0]]), np.array([1]), "test")
    for seed in range(6):  # covers flipped and unflipped draws
        out, boxes, classes = augment(item, 128, 0.6, np.random.default_rng(seed), (0.8, 1.25))
        assert out.shape == (128, 128, 3)
        if len(boxes) == 0:
            continue
        x1, y1, x2, y2 = boxes[0]
        inner = out[int(y1) + 2:int(y2) - 1, int(x1) + 2:int(x2) - 1].astype(int)
        assert inner.size and inner.min() > 100, f"seed {seed}: box {boxes[0]} not over the bright object"
        assert classes.tolist() == [1]


def test_loss_prefers_correct_boxes():
    torch = pytest.importorskip("torch")
    from perception.detector_model import make_points
    from perception.detector_train import detection_loss

    points, strides = make_points(64, 64)
    gt = torch.tensor([[16.0, 16.0, 32.0, 32.0]])
    target = [(gt, torch.tensor([1]))]
    inside = ((points[:, 0] - 24).abs() < 8) & ((points[:, 1] - 24).abs() < 8)
    good_dist = torch.stack([points[:, 0] - 16, points[:, 1] - 16, 32 - points[:, 0], 32 - points[:, 1]], 1)
    good_dist = good_dist.clamp(min=0.5)[None]
    logits = torch.full((1, points.shape[0], 3), -6.0)
    logits[0, inside, 1] = 3.0
    good, _, good_box = detection_loss(logits, good_dist, points, strides, target)
    bad, _, bad_box = detection_loss(logits, torch.full_like(good_dist, 2.0), points, strides, target)
    assert torch.isfinite(good) and good < bad and good_box < bad_box
    # No objects: only the classification term, pushing all scores down.
    empty, _, box0 = detection_loss(logits, good_dist, points, strides, [(torch.zeros(0, 4), torch.zeros(0, dtype=torch.long))])
    assert box0 == 0 and empty > 0


def test_export_round_trip(tmp_path):
    pytest.importorskip("torch")
    from perception.detector_model import Detector as Net, DetectorConfig
    from perception.detector_train import TrainConfig, export_onnx

    config = TrainConfig(input_width=128, input_height=96, neck_channels=16, c5_blocks=1)
    net = Net(DetectorConfig(3, 16, c5_blocks=1)).eval()
    path = export_onnx(net, config, tmp_path / "m.onnx", {"trained": json.dumps({"epochs": 0})})
    det = Detector(path, providers=["CPUExecutionProvider"], threads=1, score_threshold=0.0)
    assert det.spec.input_width == 128 and det.spec.input_height == 96 and det.classes == ("robot", "ball", "goal")
    dets = det.detect(np.full((120, 160, 3), 90, np.uint8))
    assert 0 < len(dets) <= 100
    assert all(0 <= d.box[0] <= d.box[2] <= 160 and 0 <= d.box[1] <= d.box[3] <= 120 for d in dets)
