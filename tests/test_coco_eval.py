"""COCO metrics: perfect predictions, no predictions, hand-computed cases; YOLO label parsing."""

import importlib.util

import numpy as np
import pytest

from perception.coco_eval import (VAL_BLOCKS, Prediction, Sample, coco_metrics, format_table, load_yolo_dataset,
                                  read_yolo_labels, split_train_val)

GT = [
    (np.array([[10, 10, 60, 60], [100, 100, 110, 110]], float), np.array([0, 1])),
    (np.array([[0, 0, 200, 100]], float), np.array([2])),
]
SIZES = [(224, 224), (224, 224)]
needs_coco = pytest.mark.skipif(importlib.util.find_spec("faster_coco_eval") is None,
                                reason="COCO metrics need faster-coco-eval (the eval extra)")


@needs_coco
def test_perfect_predictions_score_100():
    preds = [Prediction(b, np.full(len(c), 0.9), c) for b, c in GT]
    m = coco_metrics(GT, preds, image_sizes=SIZES)
    for k in ("AP", "AP50", "AP75", "AR10"):
        assert m[k] == pytest.approx(100.0)
    assert all(v["AP"] == pytest.approx(100.0) for v in m["per_class"].values())
    assert m["APs"] == pytest.approx(100.0) and m["APl"] == pytest.approx(100.0)


@needs_coco
def test_no_predictions_score_zero():
    preds = [Prediction(np.zeros((0, 4)), np.zeros(0), np.zeros(0, int)) for _ in GT]
    m = coco_metrics(GT, preds, image_sizes=SIZES)
    assert m["AP"] == 0.0 and m["AP50"] == 0.0 and m["per_class"]["ball"]["AP"] == 0.0


@needs_coco
def test_wrong_class_scores_zero():
    preds = [Prediction(b, np.full(len(c), 0.9), (c + 1) % 3) for b, c in GT]
    assert coco_metrics(GT, preds, image_sizes=SIZES)["AP"] == 0.0


@needs_coco
def test_half_recall_known_value():
    # Two robots, one found exactly (score 0.9) plus a false positive (0.8): precision 1 up to recall 0.5,
    # so the 101-point interpolated AP is 51/101.
    gt = [(np.array([[0, 0, 50, 50], [100, 0, 150, 50]], float), np.array([0, 0]))]
    pred = [Prediction(np.array([[0, 0, 50, 50], [0, 150, 50, 200]], float), np.array([0.9, 0.8]), np.array([0, 0]))]
    m = coco_metrics(gt, pred, class_names=("robot",), image_sizes=[(224, 224)])
    assert m["AP"] == pytest.approx(100 * 51 / 101, abs=0.01)
    assert m["AR1"] == pytest.approx(50.0)


@needs_coco
def test_iou_between_thresholds_known_value():
    # Prediction shifted so IoU = 40*50 / (2*2500 - 2000)... = 2000/3000 = 0.667: a match at IoU thresholds
    # 0.50, 0.55, 0.60, 0.65 only -> AP = 4/10 of 100, AP50 = 100, AP75 = 0.
    gt = [(np.array([[0, 0, 50, 50]], float), np.array([1]))]
    pred = [Prediction(np.array([[10, 0, 60, 50]], float), np.array([0.7]), np.array([1]))]
    m = coco_metrics(gt, pred, image_sizes=[(224, 224)])
    assert m["AP50"] == pytest.approx(100.0)
    assert m["AP75"] == pytest.approx(0.0)
    assert m["AP"] == pytest.approx(40.0)
    assert m["per_class"]["ball"]["AP"] == pytest.approx(40.0)
    assert m["per_class"]["robot"]["AP"] is None  # no robots in the ground truth
    assert "paper" in format_table(m)


@needs_coco
def test_metric_input_errors():
    with pytest.raises(ValueError, match="ground-truth images"):
        coco_metrics(GT, [], image_sizes=SIZES)
    with pytest.raises(ValueError, match="non-finite"):
        coco_metrics(GT[:1], [Prediction(np.array([[0, 0, np.nan, 1]]), np.array([0.5]), np.array([0]))])


def test_read_yolo_labels(tmp_path):
    p = tmp_path / "a.txt"
    p.write_text("1 0.5 0.5 0.1 0.2\n\n0 0.25 0.25 0.5 0.5\n")
    boxes, classes = read_yolo_labels(p, 200, 100, 3)
    np.testing.assert_allclose(boxes, [[90, 40, 110, 60], [0, 0, 100, 50]])
    assert classes.tolist() == [1, 0]
    for bad in ("7 0.5 0.5 0.1 0.1", "1 0.5 0.5 0.1", "1 0.5 0.5 -0.1 0.1", "x 0.5 0.5 0.1 0.1"):
        p.write_text(bad + "\n")
        with pytest.raises(ValueError, match="a.txt:1"):
            read_yolo_labels(p, 200, 100, 3)


def test_load_dataset_and_split(tmp_path):
    import cv2

    (tmp_path / "images").mkdir()
    (tmp_path / "labels").mkdir()
    start = VAL_BLOCKS[0][0]
    for frame in (0, start - 2, start, start + 1):
        cv2.imwrite(str(tmp_path / "images" / f"{frame:05d}.jpg"), np.zeros((20, 30, 3), np.uint8))
    (tmp_path / "labels" / "00000.txt").write_text("2 0.5 0.5 1 1\n")
    samples = load_yolo_dataset(tmp_path)
    assert [s.frame for s in samples] == [0, start - 2, start, start + 1]
    assert samples[0].width == 30 and samples[0].classes.tolist() == [2] and samples[1].boxes.shape == (0, 4)
    train, val = split_train_val(samples)
    assert [s.frame for s in val] == [start, start + 1]
    assert [s.frame for s in train] == [0]  # start - 2 lies in the guard band
    with pytest.raises(FileNotFoundError, match="images"):
        load_yolo_dataset(tmp_path / "nope")


def test_sample_without_frame_number():
    s = Sample(__import__("pathlib").Path("abc.jpg"), 1, 1, np.zeros((0, 4)), np.zeros(0, int))
    with pytest.raises(ValueError, match="frame number"):
        _ = s.frame
