"""Class-wise numpy NMS on hand-made boxes."""

import numpy as np
import pytest

from perception.detector import batched_nms, box_iou, nms


def test_box_iou_hand_values():
    a = np.array([0.0, 0.0, 10.0, 10.0])
    b = np.array([[0, 0, 10, 10], [5, 0, 15, 10], [20, 20, 30, 30], [0, 0, 0, 0]], float)
    np.testing.assert_allclose(box_iou(a, b), [1.0, 50 / 150, 0.0, 0.0])


def test_nms_keeps_highest_and_drops_overlaps():
    boxes = np.array([[0, 0, 10, 10], [1, 0, 11, 10], [20, 20, 30, 30], [21, 21, 31, 31]], float)
    scores = np.array([0.9, 0.95, 0.5, 0.6])
    keep = nms(boxes, scores, 0.5)
    # box 1 (0.95) suppresses box 0 (IoU 9/11 = 0.82); box 3 (0.6) suppresses box 2 (IoU 81/119 = 0.68)
    assert keep.tolist() == [1, 3]


def test_nms_threshold_is_strict():
    boxes = np.array([[0, 0, 10, 10], [5, 0, 15, 10]], float)  # IoU exactly 1/3
    assert nms(boxes, np.array([0.9, 0.8]), 1 / 3).tolist() == [0, 1]
    assert nms(boxes, np.array([0.9, 0.8]), 0.3).tolist() == [0]


def test_nms_chain_does_not_over_suppress():
    # A suppresses B, B would suppress C, but C does not overlap A enough: greedy NMS keeps A and C.
    boxes = np.array([[0, 0, 10, 10], [4, 0, 14, 10], [8, 0, 18, 10]], float)
    assert nms(boxes, np.array([0.9, 0.8, 0.7]), 0.4).tolist() == [0, 2]


def test_nms_empty_and_mismatch():
    assert nms(np.zeros((0, 4)), np.zeros(0), 0.5).tolist() == []
    with pytest.raises(ValueError, match="boxes but"):
        nms(np.zeros((2, 4)), np.zeros(3), 0.5)


def test_batched_nms_is_class_wise():
    boxes = np.array([[0, 0, 10, 10], [0, 0, 10, 10], [1, 1, 10, 10]], float)
    scores = np.array([0.9, 0.8, 0.7])
    classes = np.array([0, 1, 0])
    keep = batched_nms(boxes, scores, classes, 0.5)
    assert keep.tolist() == [0, 1]  # same box, different classes: both kept; box 2 suppressed by box 0
