"""The observation vector read for the scripted policies, with plain floats: ``read(observation)`` gives what
``perception.observation.decode`` and ``decode_pose`` give (a test checks that they agree), at a fraction of
their cost, since the policies run it every step (numpy calls on single numbers cost microseconds each)."""

from __future__ import annotations

import math
from typing import NamedTuple

import numpy as np

from perception.observation import (OBS_SIZE, POSE_FIELDS, SLOT_FIELDS, SLOTS, PoseView, Proprioception,
                                    index)


class Slot(NamedTuple):
    """One observation slot (``perception.observation.SlotView``'s fields; robot frame, m, s)."""

    visible: bool
    known: bool
    x: float
    y: float
    age: float
    sigma: float

    @property
    def distance(self) -> float:
        return math.hypot(self.x, self.y)

    @property
    def bearing(self) -> float:
        return math.atan2(self.y, self.x)


_N = len(SLOT_FIELDS)
_SLOT_BASES = tuple((name, SLOTS.index(name) * _N) for name in SLOTS)
_PROPRIO = index("proprio", "odom_vx")
_TASK = index("task", "target_given")
_POSE = index("pose", POSE_FIELDS[0])


def read(observation) -> tuple[dict[str, Slot], Proprioception, PoseView]:
    """(slots, proprioception, pose group) of a current-layout observation; ``ValueError`` for a wrong shape
    or a non-finite value, as ``decode``."""
    shape = getattr(observation, "shape", None)
    if shape != (OBS_SIZE,):
        shape = np.shape(observation)
        if shape != (OBS_SIZE,):
            raise ValueError(f"observation must have shape ({OBS_SIZE},), got {shape}")
    v = observation.tolist() if hasattr(observation, "tolist") else [float(x) for x in observation]
    if not math.isfinite(sum(v)):  # NaN or inf in any element (an observation's elements are bounded)
        raise ValueError("observation contains non-finite values")
    slots = {name: Slot(v[b] > 0.5, v[b + 1] > 0.5, v[b + 2], v[b + 3], v[b + 4], v[b + 5]) for name, b in _SLOT_BASES}
    p, t, q = _PROPRIO, _TASK, _POSE
    proprio = Proprioception(v[p], v[p + 1], v[p + 2], v[p + 3] > 0.5, v[p + 4],
                             (v[t + 1], v[t + 2]) if v[t] > 0.5 else None)
    pose = PoseView(v[q], v[q + 1], math.atan2(v[q + 3], v[q + 2]), v[q + 4], v[q + 5], v[q + 6] > 0.5)
    return slots, proprio, pose


__all__ = ["Slot", "read"]
