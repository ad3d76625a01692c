"""Looking for the ball (or, holding it, for the goal): turn in place, then explore.

Localised, exploration visits a grid over the field, nearest unvisited point first, never near a defense
area or a field line. Not localised, it follows a star of out-and-back legs of growing length around the
start point (the field's position is unknown, so every leg is a risk; going back to the start point is not).
A waypoint the robot makes no headway to for ``blocked_time`` (a wall in the way) is given up, so that it
never pushes along a wall."""

from __future__ import annotations

import math
from typing import Callable

import numpy as np

from perception.action import RobotCommand
from perception.observation import SlotView
from policies.scripted.estimator import Estimator
from policies.scripted.geometry import defense_rects, point_rect_distance
from policies.scripted.motion import Motion
from policies.scripted.params import ScriptedParams
from policies.scripted.states import State


class Search:
    """The ``search`` and ``explore`` states. ``go(state, reason)`` is the state machine's transition.

    Its state: the blind star plan, the attack-frame points where a search turn was made, the current
    waypoint and the direction of the next search turn."""

    def __init__(self, params: ScriptedParams, scoring: bool, estimator: Estimator, motion: Motion,
                 go: Callable[[State, str], None]) -> None:
        self.params = params
        self.scoring = bool(scoring)
        self._est = estimator
        self._motion = motion
        self._go = go
        self.reset()

    def reset(self) -> None:
        self._star: list[tuple[float, float, bool]] = self._star_plan()
        self._scanned: list[np.ndarray] = []  # attack-frame points where a search turn was made
        self._waypoint: tuple[str, np.ndarray, bool] | None = None  # (frame, point, turn there)
        self._search_dir = 1.0
        self._blocked = 0.0  # s without headway towards the current waypoint
        self._commanded = 0.0  # the speed asked for in the last explore step (m/s)

    def search(self, slots: dict[str, SlotView], with_ball: bool, turned: float) -> RobotCommand:
        """Turn in place (``turned``: rad turned in this state so far); after a full turn, explore."""
        p = self.params
        s = p.search
        if turned > s.search_turn:
            if self._est.pose is not None:
                self._scanned.append(np.array([self._est.pose.x, self._est.pose.y]))
            self._search_dir = -self._search_dir
            self._go(State.EXPLORE, "full turn without finding the " + ("goal" if with_ball else "ball"))
            self._waypoint = None
            return self.explore(slots, with_ball)
        if with_ball:
            # In place, not about the ball: the footprint stays where it is (a defense area may be near).
            return RobotCommand(omega=self._search_dir * p.motion.hold_omega, dribbler=True)
        omega = s.search_omega
        goal_in_view = any(slots[n].visible for n in ("goal_centre", "goal_post_left", "goal_post_right"))
        if self.scoring and goal_in_view and self._est.pose_measurements < s.pose_settle_measurements:
            omega = s.pose_settle_omega  # more looks at the goal: the pose estimate averages them
        return RobotCommand(omega=self._search_dir * omega)

    def _star_plan(self) -> list[tuple[float, float, bool]]:
        """Blind exploration waypoints in the start frame: (x, y, search turn there)."""
        s = self.params.search
        plan = []
        for length in s.star_legs:
            for k in range(s.star_directions):
                a = 2 * math.pi * (k + 0.5 * (len(plan) // (2 * s.star_directions) % 2)) / s.star_directions
                plan.append((length * math.cos(a), length * math.sin(a), True))
                plan.append((0.0, 0.0, False))
        return plan

    def _grid_waypoint(self) -> np.ndarray | None:
        """The nearest unscanned point of the exploration grid (attack frame), or None."""
        p, f, s = self.params, self.params.field, self.params.search
        pose = self._est.pose
        assert pose is not None
        mx = f.half_length - s.line_margin
        my = f.half_width - s.line_margin
        x0 = f.x_min + s.line_margin  # -mx, or on a half field the halfway line's margin
        nx = max(2, math.ceil((mx - x0) / s.grid_spacing))
        ny = max(2, math.ceil(2 * my / s.grid_spacing))
        xs = np.linspace(x0, mx, nx + 1)
        ys = np.linspace(-my, my, ny + 1)
        rects = defense_rects(f, p.robot.radius + p.shield.defense_margin + 0.3)
        best, best_d = None, float("inf")
        here = np.array([pose.x, pose.y])
        for x in xs:
            for y in ys:
                q = np.array([x, y])
                if any(point_rect_distance(q, r) == 0.0 for r in rects):
                    continue
                if any(np.hypot(*(q - sc)) < 0.6 * s.grid_spacing for sc in self._scanned):
                    continue
                d = float(np.hypot(*(q - here)))
                if d < best_d:
                    best, best_d = q, d
        return best

    def explore(self, slots: dict[str, SlotView], with_ball: bool) -> RobotCommand:
        """Drive to the next exploration waypoint; there, search again."""
        p = self.params
        pose = self._est.pose
        if pose is not None:
            if self._waypoint is None or self._waypoint[0] != "attack":
                q = self._grid_waypoint()
                if q is None:
                    self._scanned.clear()
                    q = self._grid_waypoint()
                if q is None:  # a field too small for the grid's margins: its centre
                    q = np.zeros(2)
                self._waypoint = ("attack", q, True)
            target = pose.to_local(self._waypoint[1])
        else:
            if self._waypoint is None or self._waypoint[0] != "start":
                if not self._star:
                    self._star = self._star_plan()
                x, y, turn = self._star.pop(0)
                self._waypoint = ("start", np.array([x, y]), turn)
            target = self._est.odom.to_local(self._waypoint[1])
        dist = float(np.hypot(*target))
        m = self._est.motion
        if dist >= 0.15 and math.hypot(m.vx, m.vy) < 0.05 and self._commanded > 0.3:
            self._blocked += self._est.dt
        else:
            self._blocked = 0.0
        if dist < 0.15 or self._blocked > p.search.blocked_time:  # there, or a wall in the way
            self._blocked = 0.0
            turn = self._waypoint[2]
            self._waypoint = None
            if turn:
                self._go(State.SEARCH, "reached an exploration point")
                return RobotCommand(dribbler=with_ball)
            return self.explore(slots, with_ball)
        speed = p.motion.hold_speed if with_ball else p.search.explore_speed
        cmd = self._motion.drive(target, speed, face=math.atan2(target[1], target[0]), with_ball=with_ball)
        self._commanded = math.hypot(cmd.vx, cmd.vy)
        return cmd
