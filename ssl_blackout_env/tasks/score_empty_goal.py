"""Stage 2 of the Vision Blackout challenge: score into an empty goal."""

from __future__ import annotations

import math

import numpy as np

from ssl_blackout_env.tasks.base import StartState, Task


class ScoreEmptyGoal(Task):
    """Random robot pose and ball, a designated target goal; success when the ball has fully entered a goal
    that counts (the target goal in 2021, either goal in 2020 and 2022), which ends the trial.

    Points (rules, stages 2 and 3, each once per trial): first touch +1, first touch with the dribbler +1,
    the ball enters a counting defense zone +1 (the target's in 2021, any in 2020/2022), the ball enters a
    counting goal +1, the robot's footprint enters a counting defense zone -1. Entering the defense zone
    does not end the trial, nor does leaving the field lines (walls stop robot and ball).

    Reward terms: ``approach`` (per metre the dribbler centre gets closer to the ball), ``face``,
    ``ball_progress`` (per metre the ball gets closer to the target goal centre), ``points``, ``time``,
    ``success``, ``failure``.
    """

    name = "score_empty_goal"
    stage = 2
    reward_terms = ("approach", "face", "ball_progress", "points", "time", "success", "failure")
    scores_defense_zones = True

    def sample_start(self, rng: np.random.Generator) -> StartState:
        side = self._sample_side(rng)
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

    def _ball_in_counting_zone(self, x: float, y: float) -> bool:
        f = self.field
        for side in self._zone_sides:
            xs = x * side
            if f.half_length - f.defense_depth <= xs <= f.half_length and abs(y) <= f.defense_width / 2:
                return True
        return False

    def _outcome(self, world, goal):
        if not self.ball_entered_defense_area and self._ball_in_counting_zone(world.ball_x, world.ball_y):
            self.ball_entered_defense_area = True
            self.points += 1
        if goal is not None and goal in self._goal_sides:
            return self._goal_scored(world)
        return False, None

    def _goal_scored(self, world):
        if not self.ball_entered_goal:
            self.ball_entered_goal = True
            self.points += 1
        return True, None

    def criteria(self) -> dict[str, bool]:
        return {"touched": self.touched, "touched_with_dribbler": self.touched_with_dribbler,
                "ball_entered_defense_area": self.ball_entered_defense_area, "ball_entered_goal": self.ball_entered_goal,
                "robot_entered_defense_area": self.robot_entered_defense_area}

    def _terms(self, pot, world, dt):
        w = self.reward
        d0, c0, g0 = self._prev
        d1, c1, g1 = pot
        return {
            "approach": w.approach * (d0 - d1),
            "face": w.face * (c1 - c0),
            "ball_progress": w.ball_progress * (g0 - g1),
        }
