"""Stage 1 of the Vision Blackout challenge: grab a stationary ball."""

from __future__ import annotations

import math

import numpy as np

from ssl_blackout_env.tasks.base import StartState, Task


class GrabBall(Task):
    """Random robot pose and stationary ball on the field; success when the ball is on the dribbler and
    the robot has stopped (speed below ``stop_speed`` m/s and turn rate below ``stop_omega`` rad/s).

    Points (rules, stage 1): first touch +1, first touch with the dribbler +1, stopped with the ball on the
    dribbler at the end +1 (awarded on success, which ends the trial: the team stops a run when its robot
    has stopped with the ball). The 2022 rules also end the trial after 10 s without moving once the robot
    has moved (failure ``idle``).

    Reward terms: ``approach`` (per metre the dribbler centre gets closer to the ball), ``face`` (per unit
    increase of the cosine of the ball's bearing), ``points``, ``time``, ``success``, ``failure``
    (weights in ``RewardConfig``).
    """

    name = "grab_ball"
    stage = 1
    reward_terms = ("approach", "face", "points", "time", "success", "failure")

    def __init__(self, *args, stop_speed: float = 0.05, stop_omega: float = 0.2, **kwargs) -> None:
        super().__init__(*args, **kwargs)
        if not (math.isfinite(stop_speed) and stop_speed > 0 and math.isfinite(stop_omega) and stop_omega > 0):
            raise ValueError(f"stop_speed and stop_omega must be positive, got {stop_speed!r}, {stop_omega!r}")
        self.stop_speed = float(stop_speed)
        self.stop_omega = float(stop_omega)

    def sample_start(self, rng: np.random.Generator) -> StartState:
        side = self._sample_side(rng)
        for _ in range(1000):
            rx, ry = self._uniform_point(rng, self.start_margin)
            bx, by = self._uniform_point(rng, self.start_margin)
            if math.hypot(bx - rx, by - ry) >= self.min_ball_distance:
                th = float(rng.uniform(-math.pi, math.pi))
                return StartState(robot=(rx, ry, th), ball=(bx, by), target_side=side)
        raise RuntimeError("could not sample a start state; the field is too small for the margins")

    def _outcome(self, world, goal):
        stopped = world.robot_speed < self.stop_speed and abs(world.robot_omega) < self.stop_omega
        if world.ball_held and stopped:
            self.stopped_with_ball = True
            self.points += 1
            return True, None
        return False, None

    def criteria(self) -> dict[str, bool]:
        return {"touched": self.touched, "touched_with_dribbler": self.touched_with_dribbler,
                "stopped_with_ball": self.stopped_with_ball}

    def _terms(self, pot, world, dt):
        w = self.reward
        d0, c0, _ = self._prev
        d1, c1, _ = pot
        return {"approach": w.approach * (d0 - d1), "face": w.face * (c1 - c0)}
