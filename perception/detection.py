"""A detector's output for one object in one frame. Produced by the ONNX detector on camera frames and by
the renderer's ground truth; consumed by ground localisation."""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np

from perception.percept import ObjectClass


@dataclass(frozen=True)
class Detection:
    """Class, confidence in [0, 1] and box (xmin, ymin, xmax, ymax) in pixels of the original frame."""

    cls: ObjectClass
    score: float
    box: tuple[float, float, float, float]

    def __post_init__(self) -> None:
        object.__setattr__(self, "cls", ObjectClass(int(self.cls)))
        box = tuple(float(v) for v in self.box)
        if len(box) != 4 or not all(math.isfinite(v) for v in box):
            raise ValueError(f"Detection.box must be 4 finite numbers, got {self.box!r}")
        if box[2] < box[0] or box[3] < box[1]:
            raise ValueError(f"Detection.box must have xmax >= xmin and ymax >= ymin, got {box}")
        object.__setattr__(self, "box", box)
        if not (0.0 <= float(self.score) <= 1.0):
            raise ValueError(f"Detection.score must be in [0, 1], got {self.score}")
        object.__setattr__(self, "score", float(self.score))

    @property
    def width(self) -> float:
        return self.box[2] - self.box[0]

    @property
    def height(self) -> float:
        return self.box[3] - self.box[1]

    @property
    def centre(self) -> np.ndarray:
        return np.array([(self.box[0] + self.box[2]) / 2, (self.box[1] + self.box[3]) / 2])

    @property
    def bottom_centre(self) -> np.ndarray:
        return np.array([(self.box[0] + self.box[2]) / 2, self.box[3]])
