"""The robot's pose belief in the simulator's observation modes without a camera pipeline (state, camera).

``PoseSource(env, pose)`` keeps the belief of the observation's pose group (``perception.observation``),
updated once per env step: ``pose="localiser"`` runs the self-localiser that ``make_localiser`` builds for
the env; ``pose="truth"`` is an oracle for ablations (``truth_belief``). The perception mode runs its
localiser inside ``perception.onboard_step.OnboardStep`` but gets it from ``make_localiser`` too.
"""

from __future__ import annotations

import math

import numpy as np

from perception import observation as layout
from perception.pose_belief import PoseBelief, PoseHypothesis

POSE_SOURCES: tuple[str, ...] = ("localiser", "truth")
"""Where the state (and camera) mode's pose group comes from: ``"localiser"`` (the default, what the rules
allow: the self-localiser on the ideal sensor's landmarks and the noisy odometry) or ``"truth"`` (an oracle
for ablations: the simulator's true pose, known, with ``TRUTH_SIGMA``; never a benchmark default)."""
TRUTH_SIGMA: tuple[float, float] = (0.01, math.radians(0.5))
"""Position (m) and heading (rad) std that the ``"truth"`` oracle reports."""


def make_localiser(env):
    """The self-localiser of the state, camera and perception modes for ``env`` (None: none, the pose group
    reads unknown -- until ``perception.self_localiser`` is there)."""
    return None


def truth_belief(env) -> PoseBelief:
    """The oracle belief: ``env.true_pose_attack()``, known, with the stds ``TRUTH_SIGMA``."""
    x, y, theta = env.true_pose_attack()
    sp, sh = TRUTH_SIGMA
    cov = np.diag([sp * sp / 2.0, sp * sp / 2.0, sh * sh])
    return PoseBelief((PoseHypothesis(x, y, theta, cov),), known=True)


class PoseSource:
    """The pose belief of the state and camera modes, updated once per env step (see ``POSE_SOURCES``).

    ``belief`` is the latest ``PoseBelief`` (None while there is no localiser: the pose group reads unknown);
    ``localiser`` the self-localiser (None for the oracle), for drawing."""

    def __init__(self, env, pose: str = "localiser") -> None:
        if pose not in POSE_SOURCES:
            raise ValueError(f"pose must be one of {POSE_SOURCES}, got {pose!r}")
        self.mode = pose
        self._env = env.unwrapped
        self.localiser = make_localiser(self._env) if pose == "localiser" else None
        self.belief: PoseBelief | None = None
        self._values: tuple[float, ...] = layout.UNKNOWN_POSE_VALUES

    def reset(self) -> None:
        self.update(first=True)

    def update(self, first: bool = False) -> None:
        """Advance by the env's latest step (``first``: the frame after reset, no odometry)."""
        if self.mode == "truth":
            self.belief = truth_belief(self._env)
        self._values = layout.pose_values(self.belief)

    @property
    def values(self) -> tuple[float, ...]:
        """The observation's pose group of ``belief`` (``perception.observation.pose_values``)."""
        return self._values


__all__ = ["POSE_SOURCES", "PoseSource", "TRUTH_SIGMA", "make_localiser", "truth_belief"]
