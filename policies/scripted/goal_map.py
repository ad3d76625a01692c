"""Localisation from the target goal: its three points mapped in the odometry frame, then one rigid fit.

A single frame's goal points localise the robot badly: the three points lie on one line 0.7-1 m long, a
camera measures their ranges several times worse than their bearings, and a per-frame fit turns that range
noise into heading errors of tens of degrees, which put the robot on an arc round the goal (on average too
close to it). So the points are not fitted frame by frame. Each measurement is moved into the odometry
frame (the robot's dead-reckoned frame since reset, which drifts only a few centimetres per metre) and
accumulated there in information form, with its own anisotropic covariance (``sigma`` along the line of
sight, ``lateral_ratio * sigma`` across it). Measurements from different viewpoints sharpen each other's
weak directions. The pose in the attack frame is then one weighted least-squares fit of the mapped points to
the goal's known geometry, with its covariance. Old information fades with the distance travelled and the
angle turned (``forget_distance``, ``forget_turn``) so that odometry drift cannot pile up.

Numpy only (it runs on the robot).
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np

GOAL_POINTS: tuple[str, ...] = ("goal_centre", "goal_post_left", "goal_post_right")


@dataclass(frozen=True)
class PoseFit:
    """A robot pose (x, y, theta) in the attack frame with its 3x3 covariance (m^2, m rad, rad^2)."""

    x: float
    y: float
    theta: float
    cov: np.ndarray

    @property
    def position_sigma(self) -> float:
        """Std of the position (m): sqrt of the trace of its 2x2 covariance."""
        return math.sqrt(max(float(self.cov[0, 0] + self.cov[1, 1]), 0.0))

    @property
    def heading_sigma(self) -> float:
        return math.sqrt(max(float(self.cov[2, 2]), 0.0))


def point_information(x: float, y: float, sigma: float, lateral_ratio: float) -> np.ndarray:
    """Information matrix (2x2, 1/m^2) of a point measured at (x, y) in the robot frame: std ``sigma`` along
    the line of sight, ``lateral_ratio * sigma`` across it."""
    d = math.hypot(x, y)
    u = np.array([x / d, y / d]) if d > 1e-9 else np.array([1.0, 0.0])
    n = np.array([-u[1], u[0]])
    s = max(float(sigma), 1e-3)
    return np.outer(u, u) / s**2 + np.outer(n, n) / (lateral_ratio * s) ** 2


def fit_pose(
    points: list[tuple[np.ndarray, np.ndarray, tuple[float, float]]],
    iterations: int = 8,
) -> PoseFit | None:
    """The robot pose in the reference frame from points measured in the robot frame.

    ``points``: (measured position (2,) in the robot frame, its information matrix (2, 2), the point's
    reference position in the attack frame). At least two distinct reference points are needed; None when
    fewer are given or the geometry is degenerate. Weighted 2-D Kabsch start, then Gauss-Newton steps; the
    covariance is the inverse of the Gauss-Newton information at the solution.
    """
    if len({p[2] for p in points}) < 2:
        return None
    m = np.array([p[0] for p in points], dtype=float)
    q = np.array([p[2] for p in points], dtype=float)
    infos = [np.asarray(p[1], dtype=float) for p in points]
    w = np.array([float(np.trace(i)) for i in infos])
    if not np.all(np.isfinite(m)) or not np.all(w > 0):
        return None
    w = w / w.sum()
    cm, cq = w @ m, w @ q
    m0, q0 = m - cm, q - cq
    spread_q = float(np.sqrt(w @ (q0**2).sum(axis=1)))
    if float(np.sqrt(w @ (m0**2).sum(axis=1))) < 0.15 * spread_q:
        return None  # the points were measured on top of each other
    h = (m0 * w[:, None]).T @ q0
    theta = math.atan2(h[0, 1] - h[1, 0], h[0, 0] + h[1, 1])
    c, s = math.cos(theta), math.sin(theta)
    t = cq - np.array([c * cm[0] - s * cm[1], s * cm[0] + c * cm[1]])
    x = np.array([t[0], t[1], theta])
    jtj = np.eye(3)
    for _ in range(iterations):
        c, s = math.cos(x[2]), math.sin(x[2])
        jtj = np.zeros((3, 3))
        jtr = np.zeros(3)
        for (mx, my), (qx, qy), info in zip(m, q, infos):
            dx, dy = qx - x[0], qy - x[1]
            pred = np.array([c * dx + s * dy, -s * dx + c * dy])  # the reference point in the robot frame
            r = np.array([mx, my]) - pred
            jac = np.array([[-c, -s, -s * dx + c * dy], [s, -c, -c * dx - s * dy]])
            jtj += jac.T @ info @ jac
            jtr += jac.T @ info @ r
        try:
            step = np.linalg.solve(jtj + 1e-9 * np.eye(3), jtr)
        except np.linalg.LinAlgError:
            return None
        x = x + step
        if float(np.abs(step).max()) < 1e-7:
            break
    try:
        cov = np.linalg.inv(jtj + 1e-9 * np.eye(3))
    except np.linalg.LinAlgError:
        return None
    if not np.all(np.isfinite(cov)) or not np.all(np.isfinite(x)):
        return None
    return PoseFit(float(x[0]), float(x[1]), math.atan2(math.sin(x[2]), math.cos(x[2])), cov)


class GoalMap:
    """The target goal's points accumulated in the odometry frame (see the module docstring).

    ``add(name, odom_pose, x, y, sigma)`` adds one measurement (robot frame) taken at ``odom_pose`` (the
    robot's pose in the odometry frame, (x, y, theta)); ``forget(distance, turn)`` fades the information
    after a motion; ``fit(odom_pose, refs)`` is the robot's attack-frame pose. A measurement farther than
    ``gate`` Mahalanobis units from a point already known with at least ``gate_after`` measurements' worth
    of information is rejected (a false detection); ``reset_after`` rejections of one point in a row mean
    the map is wrong (the robot was pushed, or the first measurements were false), and it starts again.
    """

    def __init__(
        self,
        lateral_ratio: float = 0.4,
        forget_distance: float = 6.0,
        forget_turn: float = 12.0,
        gate: float = 4.0,
        gate_after: float = 4.0,
        reset_after: int = 8,
    ) -> None:
        if not (0 < lateral_ratio <= 1.0):
            raise ValueError(f"lateral_ratio must be in (0, 1], got {lateral_ratio}")
        for name, v in (("forget_distance", forget_distance), ("forget_turn", forget_turn), ("gate", gate)):
            if not (math.isfinite(v) and v > 0):
                raise ValueError(f"{name} must be a positive finite number, got {v}")
        self.lateral_ratio = float(lateral_ratio)
        self.forget_distance = float(forget_distance)
        self.forget_turn = float(forget_turn)
        self.gate = float(gate)
        self.gate_after = float(gate_after)
        self.reset_after = int(reset_after)
        self.clear()

    def clear(self) -> None:
        self._info = {n: np.zeros((2, 2)) for n in GOAL_POINTS}
        self._vec = {n: np.zeros(2) for n in GOAL_POINTS}
        self._count = {n: 0.0 for n in GOAL_POINTS}
        self._rejected = {n: 0 for n in GOAL_POINTS}

    def forget(self, distance: float, turn: float) -> None:
        k = math.exp(-(abs(distance) / self.forget_distance + abs(turn) / self.forget_turn))
        for n in GOAL_POINTS:
            self._info[n] = self._info[n] * k
            self._vec[n] = self._vec[n] * k
            self._count[n] *= k

    def estimate(self, name: str) -> tuple[np.ndarray, np.ndarray] | None:
        """(mean (2,), information (2, 2)) of a point in the odometry frame, or None if not measured."""
        info = self._info[name]
        if self._count[name] < 1e-3 or np.linalg.det(info) <= 0:
            return None
        return np.linalg.solve(info, self._vec[name]), info.copy()

    def add(self, name: str, odom_pose: tuple[float, float, float], x: float, y: float, sigma: float) -> bool:
        """Add a measurement; False when it was rejected by the gate."""
        ox, oy, oth = odom_pose
        c, s = math.cos(oth), math.sin(oth)
        rot = np.array([[c, -s], [s, c]])
        z = np.array([ox + c * x - s * y, oy + s * x + c * y])
        known = self.estimate(name)
        # The line of sight from the point's estimate where there is one: weights that turn with the
        # measurement's own noise would bias the mean.
        los = known[0] - np.array([ox, oy]) if known is not None else z - np.array([ox, oy])
        lx, ly = c * los[0] + s * los[1], -s * los[0] + c * los[1]
        info = rot @ point_information(lx, ly, sigma, self.lateral_ratio) @ rot.T
        if known is not None and self._count[name] >= self.gate_after:
            mean, have = known
            cov = np.linalg.inv(have) + np.linalg.inv(info)
            r = z - mean
            if float(r @ np.linalg.solve(cov, r)) > self.gate**2:
                self._rejected[name] += 1
                if self._rejected[name] >= self.reset_after:
                    self.clear()
                return False
        self._rejected[name] = 0
        self._info[name] = self._info[name] + info
        self._vec[name] = self._vec[name] + info @ z
        self._count[name] += 1.0
        return True

    def fit(self, odom_pose: tuple[float, float, float], refs: dict[str, tuple[float, float]]) -> PoseFit | None:
        """The robot's pose (attack frame) now, when the robot is at ``odom_pose`` in the odometry frame;
        ``refs`` maps each goal point's name to its attack-frame position."""
        ox, oy, oth = odom_pose
        c, s = math.cos(oth), math.sin(oth)
        rot_t = np.array([[c, s], [-s, c]])  # odometry frame -> robot frame
        points = []
        for name in GOAL_POINTS:
            est = self.estimate(name)
            if est is None:
                continue
            mean, info = est
            local = rot_t @ (mean - np.array([ox, oy]))
            points.append((local, rot_t @ info @ rot_t.T, refs[name]))
        return fit_pose(points)


__all__ = ["GOAL_POINTS", "GoalMap", "PoseFit", "fit_pose", "point_information"]
