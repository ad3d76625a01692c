"""Stage 3 of the Vision Blackout challenge: score past a static defender with a flat kick."""

from __future__ import annotations

import math

import numpy as np

from ssl_blackout_env.tasks.base import FAIL_GOAL_NOT_KICKED, StartState
from ssl_blackout_env.tasks.score_empty_goal import ScoreEmptyGoal


class ScoreDefendedGoal(ScoreEmptyGoal):
    """As ``ScoreEmptyGoal``, with a static defender robot in front of the target goal and the target goal on
    the robot's starting half. The defender stands as in the 2021 start diagrams: its centre 0.02-0.35 m
    from the goal line (``defender_depth``) and up to 0.95 m to the side of the goal centre
    (``defender_side``), facing the field within +-20 degrees, clear of the goal walls. Under the 2021 rules
    the goal counts only from a flat kick: the robot's last contact with the ball was the kick (bounces off
    the defender or the walls count); a ball dribbled or pushed into the goal ends the trial with the
    failure ``goal_not_kicked`` and no goal point. 2020: any goal counts, as in stage 2.

    Points and reward terms as ``ScoreEmptyGoal``.
    """

    name = "score_defended_goal"
    stage = 3
    defender_depth: tuple[float, float] = (0.02, 0.35)
    """Distance (m) of the defender's centre from the goal line, least and most."""
    defender_side: float = 0.95
    """The most (m) the defender's centre stands to the side of the goal centre."""
    defender_turn: float = math.radians(20.0)
    """The most (rad) the defender's heading deviates from facing the field."""

    def sample_defender(self, rng: np.random.Generator, side: int) -> tuple[float, float, float]:
        f = self.field
        lo, hi = self.defender_depth
        y_hi = min(self.defender_side, f.defense_width / 2)
        for _ in range(1000):
            x = side * (f.half_length - float(rng.uniform(lo, hi)))
            y = float(rng.uniform(-y_hi, y_hi))
            if not f.disc_hits_goal_wall((x, y), self.robot_spec.radius):
                facing = math.pi if side > 0 else 0.0
                return x, y, facing + float(rng.uniform(-self.defender_turn, self.defender_turn))
        raise RuntimeError("could not place the defender clear of the goal walls")

    def sample_start(self, rng: np.random.Generator) -> StartState:
        side = self._sample_side(rng)
        defender = self.sample_defender(rng, side)
        return self._sample(rng, side, robot_half=side, defenders=(defender,))

    def _goal_scored(self, world):
        if self.rules.kick_required and not self.kicked_since_touch:
            return False, FAIL_GOAL_NOT_KICKED
        return super()._goal_scored(world)
