"""The start-state curriculum of from-scratch training (``ssl-blackout train policy --curriculum``,
docs/learning.md): ``StartCurriculum`` draws the task's own start state and moves the robot towards the ball
(MoveToPoint: the target towards the robot) and turns it towards it, by a fraction that grows with ``level``
(0: easiest, 1: the task's own starts); with ``aim="goal"`` (scoring tasks) the easy robot stands behind the
ball on the line from the target goal's centre through it, facing the goal, so that a kick made at random at
first goes goalwards. Evaluation and the benchmark always use the task's own starts. No stable-baselines3
here: the command line reads ``CURRICULUM_AIMS`` without loading it (``policies.scratch.CurriculumCallback``
raises the level during a run).
"""

from __future__ import annotations

import math

import gymnasium as gym
import numpy as np

from ssl_blackout_env.tasks.base import StartState

CURRICULUM_MIN_FRACTION = 0.15
"""At level 0 the robot starts this fraction of its sampled distance from the ball (or target)."""

CURRICULUM_AIMS = ("ball", "goal")
"""Where an easy start faces (``easier_start``): the ball from where the robot was, or the target goal from
behind the ball."""


def curriculum_fraction(level: float) -> float:
    """The fraction of the sampled robot-ball (or robot-target) distance kept at ``level`` in [0, 1]."""
    level = min(1.0, max(0.0, float(level)))
    return CURRICULUM_MIN_FRACTION + (1.0 - CURRICULUM_MIN_FRACTION) * level


def _wrap_angle(a: float) -> float:
    return (a + math.pi) % (2 * math.pi) - math.pi


def easier_start(task, start: StartState, level: float, aim: str = "ball") -> StartState:
    """``start`` made easier for ``level`` < 1 (see the module docstring), never closer than the task's
    ``min_ball_distance`` (+ 5 cm); ``start`` itself when the moved robot would overlap a defender or enter a
    defense area. ``aim`` (``CURRICULUM_AIMS``): ``"goal"`` puts the robot behind the ball as seen from the
    target goal's centre and turns it towards the goal (MoveToPoint has no goal: as ``"ball"``; a spot there
    outside the field lines less the task's ``start_margin``: the one facing the ball)."""
    if aim not in CURRICULUM_AIMS:
        raise ValueError(f"curriculum aim must be one of {CURRICULUM_AIMS}, got {aim!r}")
    if level >= 1.0:
        return start
    rx, ry, th = start.robot

    def kept(distance: float) -> float:  # the fraction of ``distance`` kept, never under the task's minimum
        if distance <= 0:
            return 1.0
        return min(1.0, max(curriculum_fraction(level), (task.min_ball_distance + 0.05) / distance))

    if start.target is not None:  # MoveToPoint: the target comes to the robot
        tx, ty = start.target
        k = kept(math.hypot(tx - rx, ty - ry))
        nx, ny = rx + (tx - rx) * k, ry + (ty - ry) * k
        return StartState(robot=start.robot, ball=start.ball, target_side=start.target_side,
                          defenders=start.defenders, target=(nx, ny))
    bx, by = start.ball
    d = math.hypot(rx - bx, ry - by)
    k = kept(d)
    nx, ny = bx + (rx - bx) * k, by + (ry - by) * k
    if aim == "goal":
        gx = start.target_side * task.field.half_length
        back = math.hypot(bx - gx, by)
        if back > 1e-9:
            ux, uy = (bx - gx) / back, by / back  # from the goal's centre through the ball
            ax, ay = bx + ux * d * k, by + uy * d * k
            if task.field.in_field((ax, ay), -task.start_margin):  # else the spot facing the ball
                nx, ny = ax, ay
    r = task.robot_spec.radius
    if any(math.hypot(nx - dx, ny - dy) < 2 * r + 0.1 for dx, dy, _ in start.defenders):
        return start
    if not task._outside_defense_areas((nx, ny), r + 0.1):
        return start
    facing = math.atan2(by - ny, bx - nx)  # towards the ball (behind it: also towards the goal)
    nth = _wrap_angle(facing + _wrap_angle(th - facing) * min(1.0, max(0.0, level)))
    return StartState(robot=(nx, ny, nth), ball=start.ball, target_side=start.target_side, defenders=start.defenders)


class StartCurriculum(gym.Wrapper):
    """Starts trials from ``easier_start`` of the task's own sampled start at the current ``level``, facing as
    ``aim`` says."""

    def __init__(self, env: gym.Env, level: float = 0.0, aim: str = "ball") -> None:
        super().__init__(env)
        if aim not in CURRICULUM_AIMS:
            raise ValueError(f"curriculum aim must be one of {CURRICULUM_AIMS}, got {aim!r}")
        self.aim = aim
        self.level = float(level)
        self._rng = np.random.default_rng()

    def set_curriculum_level(self, level: float) -> None:
        self.level = min(1.0, max(0.0, float(level)))

    def reset(self, *, seed=None, options=None):
        if seed is not None:
            self._rng = np.random.default_rng(seed)
        if options or self.level >= 1.0:
            return self.env.reset(seed=seed, options=options)
        task = self.env.unwrapped.task
        start = easier_start(task, task.sample_start(self._rng), self.level, self.aim)
        return self.env.reset(seed=seed, options={"start": start})
