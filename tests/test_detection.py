import numpy as np
import pytest

from perception.detection import Detection
from perception.percept import ObjectClass


def test_detection_geometry():
    d = Detection(1, 0.9, (10, 20, 30, 60))
    assert d.cls is ObjectClass.BALL and d.width == 20 and d.height == 40
    assert np.allclose(d.bottom_centre, [20, 60]) and np.allclose(d.centre, [20, 40])


@pytest.mark.parametrize("box", [(0, 0, 1), (5, 0, 1, 1), (0, float("nan"), 1, 1)])
def test_bad_boxes_are_refused(box):
    with pytest.raises(ValueError, match="box"):
        Detection(0, 0.5, box)


def test_bad_score_and_class_are_refused():
    with pytest.raises(ValueError, match="score"):
        Detection(0, 1.5, (0, 0, 1, 1))
    with pytest.raises(ValueError):
        Detection(7, 0.5, (0, 0, 1, 1))
