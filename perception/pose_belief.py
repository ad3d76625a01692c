"""The robot's belief about its own pose on the field, as the self-localiser gives it. numpy only.

Frame: the *attack frame* -- the field frame turned so that x points at the target goal (the goal of the
observation's ``goal_*`` slots), origin at the centre mark (on the half field: the middle of the halfway
line), heading from the x axis, counter-clockwise, radians.

A belief is one or more ``PoseHypothesis`` (weights summing to 1, most probable first): more than one where
the field's symmetry leaves the pose ambiguous (a Division B field looks the same from both halves).
``known`` is the localiser's verdict that the first hypothesis can be acted on (see
``perception.self_localiser.LocaliserConfig``).
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np


@dataclass(frozen=True)
class PoseHypothesis:
    """A pose (x, y in m, theta in rad; attack frame), its 3x3 covariance (m^2, m rad, rad^2) and weight."""

    x: float
    y: float
    theta: float
    cov: np.ndarray
    weight: float = 1.0

    def __post_init__(self) -> None:
        cov = np.asarray(self.cov, dtype=float)
        if cov.shape != (3, 3):
            raise ValueError(f"PoseHypothesis.cov must be 3x3, got shape {cov.shape}")
        values = (self.x, self.y, self.theta, self.weight)
        if not all(math.isfinite(v) for v in values) or not np.all(np.isfinite(cov)):
            raise ValueError(f"PoseHypothesis must be finite, got pose ({self.x}, {self.y}, {self.theta}), "
                             f"weight {self.weight}")
        if not 0.0 <= self.weight <= 1.0 + 1e-9:
            raise ValueError(f"PoseHypothesis.weight must be in [0, 1], got {self.weight}")
        object.__setattr__(self, "theta", math.atan2(math.sin(self.theta), math.cos(self.theta)))
        object.__setattr__(self, "cov", cov)

    @classmethod
    def unchecked(cls, x: float, y: float, theta: float, cov: np.ndarray, weight: float) -> "PoseHypothesis":
        """As the constructor, without its checks: for a producer that guarantees finite floats, theta in
        [-pi, pi], a float (3, 3) ``cov`` and a weight in [0, 1] (the self-localiser, every frame)."""
        h = object.__new__(cls)
        h.__dict__.update(x=x, y=y, theta=theta, cov=cov, weight=weight)
        return h

    @property
    def position_sigma(self) -> float:
        """Std of the position (m): sqrt of the trace of the 2x2 position covariance."""
        return math.sqrt(max(float(self.cov[0, 0] + self.cov[1, 1]), 0.0))

    @property
    def heading_sigma(self) -> float:
        """Std of the heading (rad)."""
        return math.sqrt(max(float(self.cov[2, 2]), 0.0))

    @property
    def pose(self) -> np.ndarray:
        return np.array([self.x, self.y, self.theta])


@dataclass(frozen=True)
class PoseBelief:
    """Hypotheses (most probable first, weights summing to 1; empty = no idea) and whether the first is
    ``known`` (good enough to act on)."""

    hypotheses: tuple[PoseHypothesis, ...] = ()
    known: bool = False

    def __post_init__(self) -> None:
        hyps = tuple(self.hypotheses)
        object.__setattr__(self, "hypotheses", hyps)
        if self.known and not hyps:
            raise ValueError("PoseBelief: known without a hypothesis")
        if hyps:
            total = sum(h.weight for h in hyps)
            if abs(total - 1.0) > 1e-6:
                raise ValueError(f"PoseBelief: hypothesis weights sum to {total}, not 1")
            if any(hyps[i].weight < hyps[i + 1].weight for i in range(len(hyps) - 1)):
                raise ValueError("PoseBelief: hypotheses must be ordered by weight, most probable first")

    @classmethod
    def unchecked(cls, hypotheses: tuple[PoseHypothesis, ...], known: bool) -> "PoseBelief":
        """As the constructor, without its checks: for a producer that guarantees a tuple of hypotheses, most
        probable first, weights summing to 1, and ``known`` only with one (the self-localiser, every frame)."""
        b = object.__new__(cls)
        object.__setattr__(b, "hypotheses", hypotheses)
        object.__setattr__(b, "known", known)
        return b

    @property
    def best(self) -> PoseHypothesis | None:
        return self.hypotheses[0] if self.hypotheses else None


UNKNOWN_POSE = PoseBelief()
"""The belief of a localiser that has no idea (and of a robot without one)."""

__all__ = ["PoseBelief", "PoseHypothesis", "UNKNOWN_POSE"]
