"""Stage 3 of the Vision Blackout challenge: score past a static defender with a flat kick."""

from __future__ import annotations

import math

import numpy as np

from ssl_blackout_env.tasks.base import FAIL_GOAL_NOT_KICKED, StartState
from ssl_blackout_env.tasks.score_empty_goal import ScoreEmptyGoal


class ScoreDefendedGoal(ScoreEmptyGoal):
    """As ``ScoreEmptyGoal``, with a static defender robot inside the defense area in front of the target
    goal (facing the field) and the target goal on the robot's starting half. Success only when the ball
    enters the goal by a flat kick: the robot's last contact with the ball was the kick (bounces off the
    defender or the walls count). A ball dribbled or pushed into the goal ends the trial with the failure
    ``goal_not_kicked`` and no goal point.

    Points and reward terms as ``ScoreEmptyGoal``.
    """

    name = "score_defended_goal"
    stage = 3

    def sample_start(self, rng: np.random.Generator) -> StartState:
        f = self.field
        r = self.robot_spec.radius
        side = 1 if rng.random() < 0.5 else -1
        x_lo, x_hi = f.half_length - f.defense_depth + r, f.half_length - r
        y_hi = max(min(f.goal_width / 2, f.defense_width / 2 - r), 0.0)
        dx = side * float(rng.uniform(x_lo, x_hi))
        dy = float(rng.uniform(-y_hi, y_hi))
        defender = (dx, dy, 0.0 if side < 0 else math.pi)
        return self._sample(rng, side, robot_half=side, defenders=(defender,))

    def _goal_scored(self, world):
        if not self.kicked_since_touch:
            return False, FAIL_GOAL_NOT_KICKED
        return super()._goal_scored(world)
