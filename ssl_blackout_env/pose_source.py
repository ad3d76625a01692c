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
from perception.memory import OdometryDelta
from perception.pose_belief import PoseBelief, PoseHypothesis

POSE_SOURCES: tuple[str, ...] = ("localiser", "truth")
"""Where the state (and camera) mode's pose group comes from: ``"localiser"`` (the default, what the rules
allow: the self-localiser on the ideal sensor's landmarks and the noisy odometry) or ``"truth"`` (an oracle
for ablations: the simulator's true pose, known, with ``TRUTH_SIGMA``; never a benchmark default)."""
TRUTH_SIGMA: tuple[float, float] = (0.01, math.radians(0.5))
"""Position (m) and heading (rad) std that the ``"truth"`` oracle reports."""


HINT_SIGMA = 0.5
"""Per-axis std (m) of the goal hint behind the state mode's prior (as the perception mode's ``hint_sigma``)."""


def make_localiser(env):
    """The self-localiser of the state, camera and perception modes for ``env``: a
    ``perception.self_localiser.SelfLocaliser`` on the env's field with the task's config
    (``perception.self_localiser.config_for_task``, as the robot program builds it). The attack frame puts the
    target goal on side +1: a two-goal field is point-symmetric, so it is the field itself turned by 180 degrees
    when the target is on side -1, and a half field's one goal is on side +1."""
    from perception.self_localiser import SelfLocaliser, config_for_task

    return SelfLocaliser(env.field, config_for_task(env.task.name))


def start_prior(env, rng: np.random.Generator, hint=None, hint_sigma: float = HINT_SIGMA, draw_hint: bool = True):
    """The localiser's ``PosePrior`` at a reset of ``env`` (after the task placed everything).

    MoveToPoint under the 2022 rules: the rules place the robot within the task's ``seed_radius`` (0.5 m) of a
    start seed the team is told, heading free: ``PosePrior.within(seed, seed_radius)`` (uniform in that disk), the seed drawn
    uniformly within ``seed_radius`` of the true start from ``rng`` (the same distribution as the task's, which
    does not keep its seed). Otherwise, with a goal ``hint`` (the target goal centre in the robot frame, as the
    perception mode gives the tracker): ``PosePrior.from_goal_hint(hint, hint_sigma)``; ``hint`` None and
    ``draw_hint``: the hint drawn here as the perception mode draws it (true centre + N(0, hint_sigma) per
    axis, from ``rng``); neither: ``PosePrior.unknown()``."""
    from perception.camera import field_to_robot
    from perception.self_localiser import PosePrior

    task = env.task
    if task.name == "move_to_point" and task.rules.edition == "2022":
        x, y, _ = env.true_pose_attack()
        radius = float(task.seed_radius)
        if radius > 0:
            r, a = radius * math.sqrt(float(rng.random())), float(rng.uniform(-math.pi, math.pi))
            x, y = x + r * math.cos(a), y + r * math.sin(a)
        return PosePrior.within(x, y, radius)
    if hint is None and draw_hint:
        scene = env.scene()
        hint = field_to_robot(scene.field.goal_centre(scene.target_side), scene.ego)[:2]
        if hint_sigma > 0:
            hint = hint + rng.normal(0.0, hint_sigma, 2)
    if hint is None:
        return PosePrior.unknown()
    return PosePrior.from_goal_hint(hint, hint_sigma)


def localiser_seed(rng: np.random.Generator) -> int:
    """A seed for the localiser's own generator, from the env's ``pose_rng``."""
    return int(rng.integers(0, 2**31 - 1))


def truth_belief(env) -> PoseBelief:
    """The oracle belief: ``env.true_pose_attack()``, known, with the stds ``TRUTH_SIGMA``."""
    x, y, theta = env.true_pose_attack()
    sp, sh = TRUTH_SIGMA
    cov = np.diag([sp * sp / 2.0, sp * sp / 2.0, sh * sh])
    return PoseBelief((PoseHypothesis(x, y, theta, cov),), known=True)


class PoseSource:
    """The pose belief of the state and camera modes, updated once per env step (see ``POSE_SOURCES``).

    ``belief`` is the latest ``PoseBelief``, ``localiser`` the self-localiser (None for the oracle) and
    ``landmarks`` the ``FrameLandmarks`` it got last (``env.sensor.landmarks()``), for drawing."""

    def __init__(self, env, pose: str = "localiser") -> None:
        if pose not in POSE_SOURCES:
            raise ValueError(f"pose must be one of {POSE_SOURCES}, got {pose!r}")
        self.mode = pose
        self._env = env.unwrapped
        self.localiser = make_localiser(self._env) if pose == "localiser" else None
        self.belief: PoseBelief | None = None
        self.landmarks = None
        self._values: tuple[float, ...] = layout.UNKNOWN_POSE_VALUES

    def reset(self) -> None:
        """Restart from the env's new start: the localiser from ``start_prior`` (its goal hint and seed drawn
        from ``env.pose_rng``, which leaves the env's other random streams as they were)."""
        if self.localiser is not None:
            rng = self._env.pose_rng
            prior = start_prior(self._env, rng)
            self.localiser.reset(prior, seed=localiser_seed(rng))
        self.update(first=True)

    def update(self, first: bool = False) -> None:
        """Advance by the env's latest step (``first``: the frame after reset, no odometry)."""
        env = self._env
        if self.mode == "truth":
            self.belief = truth_belief(env)
        elif self.localiser is not None:
            self.landmarks = env.sensor.landmarks()
            odom = OdometryDelta() if first else env.last_odometry
            self.belief = self.localiser.step(self.landmarks, odom, 0.0 if first else env.dt)
        self._values = layout.pose_values(self.belief)

    @property
    def values(self) -> tuple[float, ...]:
        """The observation's pose group of ``belief`` (``perception.observation.pose_values``)."""
        return self._values


__all__ = ["HINT_SIGMA", "POSE_SOURCES", "PoseSource", "TRUTH_SIGMA", "localiser_seed", "make_localiser", "start_prior",
           "truth_belief"]
