"""Plane geometry of the scripted policies: angles, 2-D poses, the defense areas and the open gaps of a goal.

Frames: the *attack frame* has its origin at the field centre and x towards the target goal (the field
frame when the target is the positive goal); robot frames have x forward, y left. Metres and radians."""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np

from perception.field import FieldGeometry


def wrap(angle: float) -> float:
    """``angle`` wrapped to [-pi, pi] (rad)."""
    return math.atan2(math.sin(angle), math.cos(angle))


def clip(v: float, lim: float) -> float:
    """``v`` clipped to [-lim, lim]."""
    return max(-lim, min(lim, v))


@dataclass(frozen=True)
class Pose2D:
    """A pose (x, y, theta): m, m, rad."""

    x: float
    y: float
    theta: float

    def to_local(self, point) -> np.ndarray:
        """A point of the pose's parent frame (2,) in the pose's own frame."""
        c, s = math.cos(self.theta), math.sin(self.theta)
        dx, dy = float(point[0]) - self.x, float(point[1]) - self.y
        return np.array([c * dx + s * dy, -s * dx + c * dy])

    def to_parent(self, point) -> np.ndarray:
        """A point of the pose's own frame (2,) in the parent frame."""
        c, s = math.cos(self.theta), math.sin(self.theta)
        px, py = float(point[0]), float(point[1])
        return np.array([self.x + c * px - s * py, self.y + s * px + c * py])

    def vector_to_local(self, v) -> np.ndarray:
        c, s = math.cos(self.theta), math.sin(self.theta)
        return np.array([c * v[0] + s * v[1], -s * v[0] + c * v[1]])

    def point_to_local(self, x: float, y: float) -> tuple[float, float]:
        """``to_local`` of the point (x, y) with plain floats."""
        c, s = math.cos(self.theta), math.sin(self.theta)
        dx, dy = x - self.x, y - self.y
        return c * dx + s * dy, -s * dx + c * dy

    def point_to_parent(self, x: float, y: float) -> tuple[float, float]:
        """``to_parent`` of the point (x, y) with plain floats."""
        c, s = math.cos(self.theta), math.sin(self.theta)
        return self.x + c * x - s * y, self.y + s * x + c * y


def wall_clearance(f: FieldGeometry, q, radius: float) -> float:
    """How far (m) a disc of ``radius`` at attack-frame ``q`` stays from the boundary walls' inner faces
    (negative: it would overlap them). On a two-goal field the attack frame's walls are the field frame's."""
    corners = f.boundary()
    x0, y0 = corners.min(axis=0)
    x1, y1 = corners.max(axis=0)
    return float(min(q[0] - x0, x1 - q[0], q[1] - y0, y1 - q[1])) - radius


def defense_rects(f: FieldGeometry, grow: float) -> list[tuple[float, float, float, float]]:
    """Both defense areas, the target's then the own, as (x_lo, x_hi, y_lo, y_hi) in the attack frame, grown
    by ``grow`` (m)."""
    hl, d, w = f.half_length, f.defense_depth, f.defense_width / 2
    return [
        (hl - d - grow, hl + grow, -w - grow, w + grow),
        (-hl - grow, -hl + d + grow, -w - grow, w + grow),
    ]


def point_rect_distance(p, rect) -> float:
    """Distance (m) from the point ``p`` to the rectangle (x_lo, x_hi, y_lo, y_hi); 0 inside."""
    x_lo, x_hi, y_lo, y_hi = rect
    dx = max(x_lo - p[0], 0.0, p[0] - x_hi)
    dy = max(y_lo - p[1], 0.0, p[1] - y_hi)
    return math.hypot(dx, dy)


def segment_hits_rect(a, b, rect) -> bool:
    """Whether the segment a-b meets the (closed) rectangle (x_lo, x_hi, y_lo, y_hi) (Liang-Barsky clipping)."""
    x_lo, x_hi, y_lo, y_hi = rect
    ax, ay = float(a[0]), float(a[1])
    dx, dy = float(b[0]) - ax, float(b[1]) - ay
    t0, t1 = 0.0, 1.0
    for p, q in ((-dx, ax - x_lo), (dx, x_hi - ax), (-dy, ay - y_lo), (dy, y_hi - ay)):
        if p == 0.0:
            if q < 0.0:
                return False
        elif p < 0.0:
            t0 = max(t0, q / p)
        else:
            t1 = min(t1, q / p)
        if t0 > t1:
            return False
    return True


def detour(here, goal, rect, corners) -> tuple[float, float] | None:
    """The first corner of the shortest path from ``here`` to ``goal`` round the rectangle ``rect`` through
    the points ``corners`` (outside it); None when the straight segment is clear or no path through the
    corners exists. Shortest paths by Dijkstra over here, the corners and the goal."""
    if not segment_hits_rect(here, goal, rect):
        return None
    nodes = [tuple(here)] + [tuple(c) for c in corners] + [tuple(goal)]
    n = len(nodes)
    dist = [math.inf] * n
    first: list[int | None] = [None] * n
    dist[0] = 0.0
    done = [False] * n
    for _ in range(n):
        u = min((k for k in range(n) if not done[k]), key=lambda k: dist[k])
        if dist[u] == math.inf or u == n - 1:
            break
        done[u] = True
        for v in range(1, n):
            if done[v] or segment_hits_rect(nodes[u], nodes[v], rect):
                continue
            d = dist[u] + math.hypot(nodes[v][0] - nodes[u][0], nodes[v][1] - nodes[u][1])
            if d < dist[v]:
                dist[v] = d
                first[v] = v if u == 0 else first[u]
    k = first[n - 1]
    return None if k is None or k == n - 1 else nodes[k]


def _bearing_halfwidth(px: float, py: float, ox: float, oy: float, radius: float) -> tuple[float, float]:
    """Bearing (rad) of (px, py) from (ox, oy) and the half-width (rad) of a disc of ``radius`` there."""
    d = max(math.hypot(px - ox, py - oy), 1e-6)
    return math.atan2(py - oy, px - ox), math.asin(min(1.0, radius / d))


def open_gaps(
    posts: tuple[tuple[float, float], tuple[float, float]],
    defender: tuple[float, float] | None,
    origin: tuple[float, float],
    post_clearance: float,
    defender_clearance: float,
) -> list[tuple[float, float]]:
    """Open angular intervals (low, high), rad, of directions from ``origin`` into the goal between the
    left post ``posts[0]``, the right post ``posts[1]`` and the defender's disc (any one frame; angles in
    that frame). A ball's path must pass ``post_clearance`` from a post and ``defender_clearance`` from the
    defender's centre (m: the ball radius plus a margin, and the defender's radius on top). Empty when the
    goal is not open."""
    ox, oy = origin
    (lx, ly), (rx, ry) = posts
    bl, hl = _bearing_halfwidth(lx, ly, ox, oy, post_clearance)
    br, hr = _bearing_halfwidth(rx, ry, ox, oy, post_clearance)
    lo = br + hr
    hi = lo + wrap(bl - hl - lo)  # the left post is counter-clockwise of the right one
    if hi <= lo:
        return []
    if defender is not None:
        bd, hd = _bearing_halfwidth(defender[0], defender[1], ox, oy, defender_clearance)
        bd = lo + wrap(bd - lo)
        if bd + hd > lo and bd - hd < hi:
            return [(a, b) for a, b in ((lo, bd - hd), (bd + hd, hi)) if b > a]
    return [(lo, hi)]


def widest_gap(gaps: list[tuple[float, float]]) -> tuple[float, float] | None:
    """The widest of ``open_gaps``'s intervals (the first of equally wide ones); None when there is none."""
    best = None
    for g in gaps:
        if best is None or g[1] - g[0] > best[1] - best[0]:
            best = g
    return best
