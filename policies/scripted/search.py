"""Looking for the ball (or, holding it, for the goal): turn in place, then explore.

Localised (the pose known), exploration searches the field systematically: a coverage grid over the field
within the walls (attack frame; ``Coverage``) is marked where the camera has looked (along a few rays of the
view cone, up to ``coverage_range``), and the robot drives, facing its way, towards the nearest cell not yet
looked at (the cell as it is, or a point ``wall_margin`` inside the walls; never through a defense area in
the scoring tasks, since ``Motion.drive`` goes round them). A cell counts as looked at once seen, so the
robot never needs to reach its waypoint: it sweeps on to the next. When every cell is marked the marks
are cleared (the ball may have moved).

Not localised, it follows a star of out-and-back legs of growing length around the start point (the
field's position is unknown, so every leg is a risk; going back to the start point is not). A waypoint the
robot makes no headway to for ``blocked_time`` (a wall in the way) is given up, so that it never pushes
along a wall."""

from __future__ import annotations

import math
from typing import Callable

import numpy as np

from perception.action import RobotCommand
from perception.field import FieldGeometry
from perception.observation import SlotView
from policies.scripted.estimator import Estimator
from policies.scripted.geometry import Pose2D, defense_rects, point_rect_distance
from policies.scripted.motion import Motion
from policies.scripted.params import ScriptedParams
from policies.scripted.states import State


class Coverage:
    """Which cells of a grid over the field (within the walls, attack frame) the camera has looked at.

    ``mark(pose)`` marks the cells under a few points of the view cone of the robot at ``pose``;
    ``nearest_unseen(x, y)`` is the centre of the nearest cell not yet marked (None when all are);
    ``clear()`` forgets the marks. Cells in ``excluded`` rectangles (the defense areas of the scoring tasks,
    where the ball is not put) count as looked at."""

    def __init__(self, field: FieldGeometry, cell: float, view_range: float, hfov: float,
                 excluded: list[tuple[float, float, float, float]] = ()) -> None:
        b = field.boundary_width
        self.x0, self.y0 = field.x_min - b, -field.half_width - b
        self.cell = float(cell)
        self.nx = max(1, math.ceil((field.x_max + b - self.x0) / cell))
        self.ny = max(1, math.ceil((field.half_width + b - self.y0) / cell))
        self._rays: list[tuple[float, float]] = []  # points of the view cone (robot frame)
        for k in (-0.35, 0.0, 0.35):
            a = k * hfov
            d = 0.6
            while d <= view_range + 1e-9:
                self._rays.append((d * math.cos(a), d * math.sin(a)))
                d += 0.45
        self._excluded = bytearray(self.nx * self.ny)
        for i in range(self.nx):
            for j in range(self.ny):
                q = self.centre(i, j)
                if any(point_rect_distance(q, r) == 0.0 for r in excluded):
                    self._excluded[i * self.ny + j] = 1
        self.clear()

    def clear(self) -> None:
        self.seen = bytearray(self._excluded)
        self.unseen = self.seen.count(0)

    def centre(self, i: int, j: int) -> tuple[float, float]:
        return self.x0 + (i + 0.5) * self.cell, self.y0 + (j + 0.5) * self.cell

    def mark(self, pose: Pose2D) -> None:
        c, s = math.cos(pose.theta), math.sin(pose.theta)
        x0, y0, inv, nx, ny, seen = self.x0, self.y0, 1.0 / self.cell, self.nx, self.ny, self.seen
        for px, py in self._rays:
            i = int((pose.x + c * px - s * py - x0) * inv)
            j = int((pose.y + s * px + c * py - y0) * inv)
            if 0 <= i < nx and 0 <= j < ny:
                k = i * ny + j
                if not seen[k]:
                    seen[k] = 1
                    self.unseen -= 1

    def mark_point(self, x: float, y: float) -> None:
        """Mark the cell of the point (x, y) (a cell given up as unreachable)."""
        i, j = int((x - self.x0) / self.cell), int((y - self.y0) / self.cell)
        if 0 <= i < self.nx and 0 <= j < self.ny and not self.seen[i * self.ny + j]:
            self.seen[i * self.ny + j] = 1
            self.unseen -= 1

    def mirror(self) -> None:
        """The marks turned 180 degrees about the centre mark (the pose turned out to be the mirror image of
        the one they were made with)."""
        old = self.seen
        self.seen = bytearray(self._excluded)
        for i in range(self.nx):
            for j in range(self.ny):
                if old[i * self.ny + j] and not self._excluded[i * self.ny + j]:
                    cx, cy = self.centre(i, j)
                    self.mark_point(-cx, -cy)
        self.unseen = self.seen.count(0)

    def is_seen(self, x: float, y: float) -> bool:
        i, j = int((x - self.x0) / self.cell), int((y - self.y0) / self.cell)
        return not (0 <= i < self.nx and 0 <= j < self.ny) or bool(self.seen[i * self.ny + j])

    def nearest_unseen(self, x: float, y: float) -> tuple[float, float] | None:
        best, best_d = None, math.inf
        ny, seen = self.ny, self.seen
        for i in range(self.nx):
            cx = self.x0 + (i + 0.5) * self.cell
            for j in range(ny):
                if seen[i * ny + j]:
                    continue
                cy = self.y0 + (j + 0.5) * self.cell
                d = (cx - x) ** 2 + (cy - y) ** 2
                if d < best_d:
                    best, best_d = (cx, cy), d
        return best


class Search:
    """The ``search`` and ``explore`` states. ``go(state, reason)`` is the state machine's transition.

    Its state: the blind star plan, the coverage of the field (``Coverage``), the current waypoint and the
    direction of the next search turn."""

    def __init__(self, params: ScriptedParams, scoring: bool, estimator: Estimator, motion: Motion,
                 go: Callable[[State, str], None]) -> None:
        self.params = params
        self.scoring = bool(scoring)
        self._est = estimator
        self._motion = motion
        self._go = go
        s = params.search
        excluded = defense_rects(params.field, 0.0) if scoring else []
        self.coverage = Coverage(params.field, s.coverage_cell, s.coverage_range, params.estimator.camera_hfov,
                                 excluded)
        self.reset()

    def reset(self) -> None:
        self._star: list[tuple[float, float, bool]] = self._star_plan()
        self.coverage.clear()
        # (frame, point, turn there[, the cell it looks for]): start frame (blind) or attack frame (coverage)
        self._waypoint: tuple | None = None
        self._search_dir = 1.0
        self._blocked = 0.0  # s without headway towards the current waypoint
        self._commanded = 0.0  # the speed asked for in the last explore step (m/s)
        self._steps = 0

    def observe(self) -> None:
        """Mark what the camera looks at now (every other step, whatever the state: a search turn sweeps
        less than the rays' spacing in two steps)."""
        self._steps += 1
        if self._est.mirrored:
            self.coverage.mirror()
            if self._waypoint is not None and self._waypoint[0] == "attack":
                self._waypoint = None
        pose = self._est.pose
        if pose is not None and self._steps % 2:
            self.coverage.mark(pose)

    def search(self, slots: dict[str, SlotView], with_ball: bool, turned: float) -> RobotCommand:
        """Turn in place (``turned``: rad turned in this state so far); after a full turn, explore. Localised
        and with no ball in hand, the turn ends as soon as nothing within reach is left unlooked at."""
        p = self.params
        s = p.search
        done = turned > s.search_turn
        if not with_ball and self._est.pose is not None and turned > 0.5:
            pose = self._est.pose
            done = done or self._around_seen(pose)
        if done:
            self._search_dir = -self._search_dir
            self._go(State.EXPLORE, "full turn without finding the " + ("goal" if with_ball else "ball"))
            self._waypoint = None
            return self.explore(slots, with_ball)
        if with_ball:
            # In place, not about the ball: the footprint stays where it is (a defense area may be near).
            return RobotCommand(omega=self._search_dir * p.motion.hold_omega, dribbler=True)
        omega = s.search_omega
        if self.scoring and self._est.pose is None and self._est.goal_in_view(slots):
            omega = s.pose_settle_omega  # more looks at the goal: the localiser's pose settles
        return RobotCommand(omega=self._search_dir * omega)

    def _around_seen(self, pose: Pose2D) -> bool:
        """Whether the cells at 1.2 m round the robot in eight directions are all looked at (or outside)."""
        cov = self.coverage
        for k in range(8):
            a = k * math.pi / 4
            if not cov.is_seen(pose.x + 1.2 * math.cos(a), pose.y + 1.2 * math.sin(a)):
                return False
        return True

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

    def _coverage_waypoint(self, pose: Pose2D) -> tuple[tuple[float, float], tuple[float, float]]:
        """(the nearest cell not yet looked at, the waypoint to look at it from; attack frame)."""
        f = self.params.field
        q = self.coverage.nearest_unseen(pose.x, pose.y)
        if q is None:
            self.coverage.clear()
            self.coverage.mark(pose)
            q = self.coverage.nearest_unseen(pose.x, pose.y) or (0.5 * (f.x_min + f.x_max), 0.0)
        return q, self._waypoint_for(q)

    def _waypoint_for(self, q: tuple[float, float]) -> tuple[float, float]:
        """Where to drive to look at the cell centre ``q``: ``q`` moved ``wall_margin`` inside the walls and
        (scoring tasks) out of the defense areas grown by ``defense_clearance``."""
        p, f = self.params, self.params.field
        m = p.search.wall_margin
        b = f.boundary_width
        x = min(max(q[0], f.x_min - b + m), f.x_max + b - m)
        y = min(max(q[1], -f.half_width - b + m), f.half_width + b - m)
        if self.scoring:
            for x_lo, x_hi, y_lo, y_hi in defense_rects(f, p.robot.radius + p.search.defense_clearance):
                if x_lo < x < x_hi and y_lo < y < y_hi:
                    front = x_lo if x_hi > 0 and x_lo > 0 else x_hi  # the side facing the field
                    exits = [(front, y), (x, y_lo), (x, y_hi)]
                    x, y = min(exits, key=lambda e: math.hypot(e[0] - x, e[1] - y))
        return x, y

    def explore(self, slots: dict[str, SlotView], with_ball: bool) -> RobotCommand:
        """Drive to the next exploration waypoint; there (not localised), search again."""
        p = self.params
        pose = self._est.pose
        if pose is None and self._waypoint is not None and self._waypoint[0] == "attack":
            pose = self._est.pose_estimate  # the belief lost ``known`` for a moment: keep the sweep going
        look = None  # the point to face (robot frame); None: the way driven
        if pose is not None and not with_ball:
            wp = self._waypoint
            if wp is None or wp[0] != "attack" or self.coverage.is_seen(*wp[3]):
                cell, q = self._coverage_waypoint(pose)
                self._waypoint = wp = ("attack", q, False, cell)
            target = np.array(pose.point_to_local(*wp[1]))
            look = pose.point_to_local(*wp[3])
        elif pose is not None:  # holding the ball with a pose: the goal is known, the carry takes over
            target = np.array(pose.point_to_local(0.0, 0.0))
            self._waypoint = None
        else:
            if self._waypoint is None or self._waypoint[0] != "start":
                if not self._star:
                    self._star = self._star_plan()
                x, y, turn = self._star.pop(0)
                self._waypoint = ("start", (x, y), turn)
            target = np.array(self._est.odom.point_to_local(*self._waypoint[1]))
        dist = float(math.hypot(target[0], target[1]))
        m = self._est.motion
        if dist >= 0.15 and math.hypot(m.vx, m.vy) < 0.05 and self._commanded > 0.3:
            self._blocked += self._est.dt
        else:
            self._blocked = 0.0
        if dist < 0.15 or self._blocked > p.search.blocked_time:  # there, or a wall in the way
            self._blocked = 0.0
            turn = self._waypoint is not None and self._waypoint[2]
            if self._waypoint is not None and self._waypoint[0] == "attack":
                self.coverage.mark_point(*self._waypoint[3])
            self._waypoint = None
            if turn:
                self._go(State.SEARCH, "reached an exploration point")
                return RobotCommand(dribbler=with_ball)
            return self.explore(slots, with_ball)
        speed = p.motion.hold_speed if with_ball else p.search.explore_speed
        face = math.atan2(look[1], look[0]) if look is not None else math.atan2(target[1], target[0])
        cmd = self._motion.drive(target, speed, face=face, with_ball=with_ball)
        self._commanded = math.hypot(cmd.vx, cmd.vy)
        return cmd
