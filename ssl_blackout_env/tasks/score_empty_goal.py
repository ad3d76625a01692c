"""Stage 2 of the Vision Blackout challenge: score into an empty goal."""

from __future__ import annotations

import math

import numpy as np

from ssl_blackout_env.tasks.base import StartState, Task


class ScoreEmptyGoal(Task):
    """Random robot pose and ball, a designated target goal; success when the ball enters the target goal.

    Points (rules, stages 2 and 3): first touch +1, first touch with the dribbler +1, ball enters the target
    goal's defense area +1 (once), ball enters the goal +1, robot enters a defense area -1. Failure: the
    robot's footprint overlaps a defense area, the ball (unless in the target goal) or the robot leaves the
    field.

    Reward terms: ``approach`` (per metre the dribbler centre gets closer to the ball), ``face``,
    ``ball_progress`` (per metre the ball gets closer to the target goal centre), ``points``, ``time``,
    ``success``, ``failure``.
    """

    name = "score_empty_goal"
    stage = 2
    reward_terms = ("approach", "face", "ball_progress", "points", "time", "success", "failure")
    defense_area_fails = True

    def sample_start(self, rng: np.random.Generator) -> StartState:
        side = 1 if rng.random() < 0.5 else -1
        return self._sample(rng, side, robot_half=0)

    def _sample(self, rng: np.random.Generator, side: int, robot_half: int, defenders=()) -> StartState:
        r = self.robot_spec.radius
        for _ in range(1000):
            rx, ry = self._uniform_point(rng, self.start_margin, robot_half)
            if abs(rx) < r and robot_half:
                continue
            if not self._outside_defense_areas((rx, ry), r + 0.1):
                continue
            bx, by = self._uniform_point(rng, self.start_margin)
            if not self._outside_defense_areas((bx, by), self.ball_spec.radius + 0.05):
                continue
            if math.hypot(bx - rx, by - ry) < self.min_ball_distance:
                continue
            if any(math.hypot(bx - dx, by - dy) < r + 0.2 for dx, dy, _ in defenders):
                continue
            th = float(rng.uniform(-math.pi, math.pi))
            return StartState(robot=(rx, ry, th), ball=(bx, by), target_side=side, defenders=tuple(defenders))
        raise RuntimeError("could not sample a start state; the field is too small for the margins")

    def _check_goal(self, world):
        f = self.field
        x = world.ball_x * self.target_side
        if f.half_length < x <= f.half_length + f.goal_depth and abs(world.ball_y) < f.goal_width / 2:
            return True
        if f.half_length < -x <= f.half_length + f.goal_depth and abs(world.ball_y) < f.goal_width / 2:
            return False
        return None

    def _in_target_defense_area(self, x: float, y: float) -> bool:
        f = self.field
        xs = x * self.target_side
        return f.half_length - f.defense_depth <= xs <= f.half_length and abs(y) <= f.defense_width / 2

    def _outcome(self, world, goal):
        if not self.ball_entered_defense_area and self._in_target_defense_area(world.ball_x, world.ball_y):
            self.ball_entered_defense_area = True
            self.points += 1
        if goal:
            return self._goal_scored(world)
        return False, None

    def _goal_scored(self, world):
        if not self.ball_entered_goal:
            self.ball_entered_goal = True
            self.points += 1
        return True, None

    def _terms(self, pot, world, dt):
        w = self.reward
        d0, c0, g0 = self._prev
        d1, c1, g1 = pot
        return {
            "approach": w.approach * (d0 - d1),
            "face": w.face * (c1 - c0),
            "ball_progress": w.ball_progress * (g0 - g1),
        }
