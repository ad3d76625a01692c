"""Synthetic self-localiser inputs from a known trajectory: what a forward camera would see of the field's lines
and goals, with noise, false points and ambiguous goal readings, and noisy odometry. numpy only.

For the self-localiser's tests and ``scripts/bench_localiser.py``; not a model of the real percept (the state
mode's ideal sensor, ``ssl_blackout_env.sensor``, has the fitted one). Poses are in the attack frame
(``perception.pose_belief``); the camera sees a wedge of ``hfov`` from ``min_range`` to ``max_range``.
"""

from __future__ import annotations

import math
from dataclasses import dataclass
from typing import Iterator

import numpy as np

from perception.field import FieldGeometry
from perception.landmarks import FrameLandmarks, LinePoints
from perception.memory import OdometryDelta
from perception.percept import Percept
from perception.tracker import GoalMeasurement


@dataclass(frozen=True)
class SynthConfig:
    """The synthetic camera and noise. Position noise per point: radial std ``radial_a + radial_b * d``,
    lateral ``lateral_a + lateral_b * d`` (d = distance, m)."""

    hfov: float = math.radians(53.0)
    min_range: float = 0.35
    max_range: float = 3.5
    spacing: float = 0.05
    max_points: int = 60
    radial_a: float = 0.01
    radial_b: float = 0.02
    lateral_a: float = 0.005
    lateral_b: float = 0.005
    false_points: float = 2.0
    """Mean number of false line points per frame (uniform in the view)."""
    goal_range: float = 4.5
    goal_radial_a: float = 0.02
    goal_radial_b: float = 0.03
    goal_lateral_a: float = 0.01
    goal_lateral_b: float = 0.01
    p_alternative: float = 0.3
    """Probability that a two-post goal comes with an alternative reading (the far post moved along its ray)."""
    pitch_jitter: float = 0.0
    """Std (rad) of a per-frame camera pitch error shared by all points of the frame: a floor point at distance
    d is seen at ``camera_height / tan(atan(camera_height / d) + e)`` (far points move most, all together)."""
    camera_height: float = 0.17
    odom_trans: float = 0.03
    """Odometry error std per metre travelled, each axis."""
    odom_rot_per_metre: float = 0.02
    odom_rot: float = 0.02
    """Heading error std per radian turned."""


def field_line_samples(field: FieldGeometry, spacing: float) -> np.ndarray:
    """Points every ``spacing`` m along all field lines and the centre circle's arc (attack frame), (K, 2)."""
    out = []
    for a, b in field.field_lines():
        n = max(2, int(math.ceil(np.hypot(*(b - a)) / spacing)) + 1)
        t = np.linspace(0.0, 1.0, n)[:, None]
        out.append(a + t * (b - a))
    a0, a1 = field.centre_arc()
    r = field.centre_circle_radius
    n = max(8, int(math.ceil(r * (a1 - a0) / spacing)))
    ang = np.linspace(a0, a1, n, endpoint=False)
    out.append(np.stack([r * np.cos(ang), r * np.sin(ang)], axis=1))
    return np.concatenate(out)


def _to_robot(xy: np.ndarray, pose: np.ndarray) -> np.ndarray:
    c, s = math.cos(pose[2]), math.sin(pose[2])
    d = xy - pose[:2]
    return np.stack([c * d[..., 0] + s * d[..., 1], -s * d[..., 0] + c * d[..., 1]], axis=-1)


def _radial_cov(xy: np.ndarray, ra: float, rb: float, la: float, lb: float) -> np.ndarray:
    d = np.hypot(xy[:, 0], xy[:, 1])
    u = xy / np.maximum(d, 1e-9)[:, None]
    v = np.stack([-u[:, 1], u[:, 0]], axis=1)
    sr, sl = ra + rb * d, la + lb * d
    return (sr ** 2)[:, None, None] * u[:, :, None] * u[:, None, :] + (sl ** 2)[:, None, None] * v[:, :, None] * v[:, None, :]


def _sample(cov: np.ndarray, rng: np.random.Generator) -> np.ndarray:
    return np.einsum("nij,nj->ni", np.linalg.cholesky(cov + np.eye(2) * 1e-12), rng.standard_normal((len(cov), 2)))


class LandmarkSynth:
    """``frame(pose, rng)``: the ``FrameLandmarks`` seen from ``pose``; ``odometry(p0, p1, rng)``: noisy delta."""

    def __init__(self, field: FieldGeometry, config: SynthConfig | None = None) -> None:
        self.field = field
        self.config = config or SynthConfig()
        self._samples = field_line_samples(field, self.config.spacing)

    def _in_view(self, xy: np.ndarray, max_range: float) -> np.ndarray:
        d = np.hypot(xy[:, 0], xy[:, 1])
        return (d >= self.config.min_range) & (d <= max_range) & (np.abs(np.arctan2(xy[:, 1], xy[:, 0]))
                                                                 <= self.config.hfov / 2)

    def frame(self, pose: np.ndarray, rng: np.random.Generator, lines: bool = True,
              goals: bool = True) -> FrameLandmarks:
        c = self.config
        pose = np.asarray(pose, dtype=float)
        pitch = rng.normal(0.0, c.pitch_jitter) if c.pitch_jitter > 0 else 0.0
        pts = np.zeros((0, 2))
        if lines:
            rel = _to_robot(self._samples, pose)
            rel = rel[self._in_view(rel, c.max_range)]
            if len(rel) > c.max_points:
                rel = rel[np.sort(rng.choice(len(rel), c.max_points, replace=False))]
            n_false = rng.poisson(c.false_points)
            if n_false:
                d = rng.uniform(c.min_range, c.max_range, n_false)
                b = rng.uniform(-c.hfov / 2, c.hfov / 2, n_false)
                rel = np.concatenate([rel, np.stack([d * np.cos(b), d * np.sin(b)], axis=1)])
            pts = rel
        cov = _radial_cov(pts, c.radial_a, c.radial_b, c.lateral_a, c.lateral_b) if len(pts) else np.zeros((0, 2, 2))
        if len(pts):
            pts = self._pitched(pts + _sample(cov, rng), pitch)
            cov = cov + self._pitch_cov(pts)
        measured = []
        if goals:
            for side in self.field.goal_sides:
                posts = _to_robot(self.field.goal_posts(side), pose)
                seen = self._in_view(posts, c.goal_range)
                if not seen.any():
                    continue
                pcov = _radial_cov(posts, c.goal_radial_a, c.goal_radial_b, c.goal_lateral_a, c.goal_lateral_b)
                noisy = self._pitched(posts + _sample(pcov, rng), pitch)
                pcov = pcov + self._pitch_cov(noisy)
                pp = [Percept(float(noisy[k, 0]), float(noisy[k, 1]), cov=pcov[k]) if seen[k] else None
                      for k in range(2)]
                g = GoalMeasurement(pp[0], pp[1])
                if seen.all() and rng.random() < c.p_alternative:
                    far = int(np.argmax(np.hypot(noisy[:, 0], noisy[:, 1])))
                    moved = noisy[far] * (1.0 + rng.choice([-1.0, 1.0]) * rng.uniform(0.1, 0.25))
                    alt = list(pp)
                    alt[far] = Percept(float(moved[0]), float(moved[1]), cov=pcov[far])
                    g = GoalMeasurement(pp[0], pp[1], alternative=GoalMeasurement(alt[0], alt[1]))
                measured.append(g)
        return FrameLandmarks(LinePoints(pts, cov), tuple(measured))

    def _pitch_cov(self, xy: np.ndarray) -> np.ndarray:
        """The radial covariance a pitch error of ``pitch_jitter`` gives each point (as the real percept
        reports it, ``perception.field_lines``)."""
        h = self.config.camera_height
        d = np.hypot(xy[:, 0], xy[:, 1])
        u = xy / np.maximum(d, 1e-9)[:, None]
        sr = (d * d + h * h) / h * self.config.pitch_jitter
        return (sr * sr)[:, None, None] * u[:, :, None] * u[:, None, :]

    def _pitched(self, xy: np.ndarray, pitch: float) -> np.ndarray:
        if pitch == 0.0:
            return xy
        h = self.config.camera_height
        d = np.hypot(xy[:, 0], xy[:, 1])
        ang = np.minimum(np.arctan2(h, d) + pitch, 1.5)
        scale = h / np.tan(np.maximum(ang, 0.02)) / np.maximum(d, 1e-9)
        return xy * scale[:, None]

    def odometry(self, pose_prev: np.ndarray, pose_now: np.ndarray, rng: np.random.Generator) -> OdometryDelta:
        c = self.config
        true = OdometryDelta.between(pose_prev, pose_now)
        travel = math.hypot(true.dx, true.dy)
        n = rng.standard_normal(3)
        return OdometryDelta(true.dx + c.odom_trans * travel * n[0], true.dy + c.odom_trans * travel * n[1],
                             true.dtheta + math.hypot(c.odom_rot * true.dtheta, c.odom_rot_per_metre * travel) * n[2])


def random_trajectory(field: FieldGeometry, n_steps: int, dt: float, rng: np.random.Generator,
                      start: np.ndarray | None = None, speed: float = 1.0, turn_rate: float = 1.0) -> np.ndarray:
    """A smooth wandering path inside the field lines (attack frame), (n_steps + 1, 3): forward speed about
    ``speed`` m/s, heading changing randomly up to ``turn_rate`` rad/s, turning away from the field's edge."""
    lo = np.array([field.x_min, -field.half_width]) + 0.3
    hi = np.array([field.x_max, field.half_width]) - 0.3
    pose = np.array(start, dtype=float) if start is not None else np.array(
        [rng.uniform(lo[0], hi[0]), rng.uniform(lo[1], hi[1]), rng.uniform(-math.pi, math.pi)])
    out = [pose.copy()]
    omega = 0.0
    for _ in range(n_steps):
        omega = 0.9 * omega + 0.1 * rng.uniform(-turn_rate, turn_rate) * 3.0
        ahead = pose[:2] + 0.8 * np.array([math.cos(pose[2]), math.sin(pose[2])])
        if np.any(ahead < lo) or np.any(ahead > hi):
            to_centre = math.atan2((lo[1] + hi[1]) / 2 - pose[1], (lo[0] + hi[0]) / 2 - pose[0])
            err = math.atan2(math.sin(to_centre - pose[2]), math.cos(to_centre - pose[2]))
            omega = float(np.clip(3.0 * err, -2.5 * turn_rate, 2.5 * turn_rate))
        v = speed * (0.5 if abs(omega) > turn_rate else 1.0)
        pose = pose + np.array([v * dt * math.cos(pose[2]), v * dt * math.sin(pose[2]), omega * dt])
        pose[2] = math.atan2(math.sin(pose[2]), math.cos(pose[2]))
        pose[:2] = np.clip(pose[:2], lo, hi)
        out.append(pose.copy())
    return np.array(out)


def synthetic_run(field: FieldGeometry, n_steps: int, seed: int, dt: float = 1 / 30,
                  config: SynthConfig | None = None, start: np.ndarray | None = None, lines: bool = True,
                  goals: bool = True) -> Iterator[tuple[np.ndarray, FrameLandmarks, OdometryDelta]]:
    """(true pose, landmarks, odometry since the previous frame) for each of ``n_steps`` frames of a
    ``random_trajectory``, all from ``seed``."""
    rng = np.random.default_rng(seed)
    synth = LandmarkSynth(field, config)
    traj = random_trajectory(field, n_steps, dt, rng, start)
    for k in range(1, len(traj)):
        yield traj[k], synth.frame(traj[k], rng, lines, goals), synth.odometry(traj[k - 1], traj[k], rng)


__all__ = ["LandmarkSynth", "SynthConfig", "field_line_samples", "random_trajectory", "synthetic_run"]
