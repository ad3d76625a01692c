"""Self-localisation: odometry + field-line points + goal posts -> the robot's pose belief. numpy, and numba for the
hot loops (``perception.localiser_kernels``).

Frame: the *attack frame* (``perception.pose_belief``): the field frame turned so that x points at the target
goal, which is then the goal on side +1 of ``FieldGeometry``; on a half field that is the field's own frame.

Method (argued with measurements in docs/self_localisation.md):

1. **Monte-Carlo localisation** (a particle filter). Each step the particles move by the odometry with
   sampled noise (a share of the travel and turn, heading drift per metre, and a random walk per second
   for pushes and slip), then are weighted by
   - the **line points** against a *likelihood field*: a grid (``grid_cell``, cached per field) of the
     distance from each floor point to the nearest field line (``FieldGeometry.field_lines`` and the centre
     circle's arc). Per point ``p = (1 - eps) exp(-d^2 / 2 s^2) + eps`` (``eps`` = ``line_outlier``: a
     false point costs a bounded amount), ``s`` from the point's covariance and ``line_sigma_floor``; the
     sum of log ``p`` is scaled down to ``line_effective_points`` independent points (the points of one
     line are not independent: they share the frame's calibration and motion errors);
   - the **goal posts** as landmarks: each measured goal against every goal of the field and each of its
     readings (``GoalMeasurement.alternative``), the best association per particle, with the same kind of
     outlier floor (``goal_outlier``);
   - the **walls**: a particle outside the boundary wall's inner face keeps ``outside_weight`` of its
     weight.
   Low-variance (systematic) resampling when the effective sample size drops below ``resample_ess`` of
   the particle count. **Augmented MCL** (Thrun et al., Probabilistic Robotics 8.3.5): a short and a long
   average of the per-observation likelihood; when the short one falls below ``inject_ratio`` of the long
   one (a kidnapped robot, a wrong lock) a share of the resampled particles is drawn afresh -- half uniformly
   inside the walls, half from the poses that the frame's two-post goals give (every goal of the field,
   every reading, each refined by Gauss-Newton on the whole frame). Goal poses are also drawn
   (``goal_inject``) while the pose is not known and whenever the pose tracker finds a two-post goal
   inconsistent, and ``track_inject`` of the particles are drawn around the tracker's estimate while the
   pose is known. While the particles are spread the filter runs ``n_particles_global`` particles on at
   most ``max_line_points_global`` points with a smoother likelihood (``line_sigma_global``,
   ``line_effective_points_global``); once the heaviest cluster has been tight for ``settle_frames`` frames,
   ``n_particles`` on ``max_line_points``, every ``particle_every``-th frame (odometry summed in between).
2. **Hypotheses** by clustering: the heaviest cell of a coarse (x, y, heading) grid seeds a cluster, the
   particles within ``cluster_radius`` and ``cluster_heading`` of its mean join it; repeated up to
   ``max_hypotheses``. Each has the weighted mean, covariance and its share of the weight.
3. **Refinement** (``refine``): an iterated extended Kalman filter on one pose, attached to the cluster it
   agrees with: predicted by the odometry every frame, updated by Gauss-Newton steps of the line points
   (point-to-line residuals from the grid's nearest line, each point's covariance, Huber weights) and the
   goal posts, jointly with the frame's camera pitch error (``pitch_sigma``: it moves all floor points of a
   frame along their lines of sight together). It replaces that cluster's mean and covariance, giving
   centimetre precision that the particles' spread cannot. It restarts from the best cluster when no
   cluster holding ``refine_min_share`` agrees with it.

``known``: the best hypothesis holds at least ``known_weight`` of the particles' weight and its position and
heading standard deviations are below ``known_position_sigma`` and ``known_heading_sigma``. On a field that
looks the same from both halves (Division B) lines and goals cannot tell the halves apart: the two mirrored
hypotheses keep about half each until the prior (``PosePrior.from_goal_hint``, the start's half) decides:
each particle carries the log-odds of its pose against its mirror image, set by the prior (for particles
drawn afresh: by the last known pose, broadened to ``anchor_sigma``) and never changed by a measurement.

Deterministic given ``reset``'s seed (its own ``np.random.Generator``).
"""

from __future__ import annotations

import math
from dataclasses import dataclass, fields
from functools import lru_cache
from typing import NamedTuple

import numpy as np

from perception import localiser_kernels as kernels
from perception.field import FieldGeometry, get_field
from perception.landmarks import FrameLandmarks
from perception.memory import OdometryDelta
from perception.pose_belief import PoseBelief, PoseHypothesis, UNKNOWN_POSE
from perception.tracker import GoalMeasurement

_TWO_PI = 2.0 * math.pi


class InfeasiblePrior(ValueError):
    """A pose prior that no pose inside the field's walls fits."""


def _wrap(a: np.ndarray) -> np.ndarray:
    return (a + math.pi) % _TWO_PI - math.pi


def _mirror(p: np.ndarray) -> np.ndarray:
    """Poses (N, 3) turned by 180 degrees about the centre mark: a two-goal field looks the same from there."""
    return np.stack([-p[:, 0], -p[:, 1], _wrap(p[:, 2] + math.pi)], axis=1)


_FLIP = np.array([[1.0, 1.0, -1.0], [1.0, 1.0, -1.0], [-1.0, -1.0, 1.0]])
"""Sign pattern of a pose covariance under ``_mirror`` (x, y change sign, heading does not)."""


def _mirror_one(m: np.ndarray) -> np.ndarray:
    return np.array([-m[0], -m[1], math.atan2(-math.sin(m[2]), -math.cos(m[2]))])


@dataclass(frozen=True)
class LocaliserConfig:
    """Settings of ``SelfLocaliser`` (SI units: m, rad, s). Every field is validated."""

    n_particles: int = 300
    """Particles while tracking (the belief is ``known``)."""
    n_particles_global: int = 1000
    """Particles while the pose is not known (global localisation, after a kidnapping)."""
    max_line_points: int = 40
    """At most this many of a frame's line points are used by the particles while tracking (evenly picked)."""
    max_line_points_global: int = 16
    """... and while the pose is not known."""
    odom_trans_noise: float = 0.05
    """Odometry translation error std per metre travelled, each axis."""
    odom_rot_noise: float = 0.05
    """Odometry heading error std per radian turned."""
    odom_rot_per_metre: float = 0.03
    """Odometry heading error std (rad) per metre travelled (wheel slip turns the robot)."""
    random_walk_xy: float = 0.03
    """Position random walk (m / sqrt(s)): pushes, collisions, slip the odometry does not see."""
    random_walk_theta: float = 0.03
    """Heading random walk (rad / sqrt(s))."""
    line_sigma_floor: float = 0.04
    """Floor on a line point's std (m) in the particle weights (grid cell, map and model errors)."""
    line_sigma_global: float = 0.12
    """... while the pose is not known: a smoother likelihood, so that the few particles near the true pose
    (seldom within a degree of its heading) are not outweighed by a lucky one elsewhere."""
    line_outlier: float = 0.1
    """Mixture weight of a false line point (``eps``)."""
    line_effective_points: float = 12.0
    line_effective_points_global: float = 4.0
    """... while the pose is not known (fewer: the filter waits longer before it settles on one of several
    look-alike poses)."""
    """The line log-likelihood is scaled to count at most this many independent points."""
    goal_sigma_floor: float = 0.05
    """Floor on a goal post's std (m)."""
    goal_outlier: float = 0.05
    """Mixture weight of a false goal measurement."""
    outside_weight: float = 1e-3
    """Weight factor of a particle outside the boundary wall's inner face."""
    grid_cell: float = 0.02
    """Cell size (m) of the likelihood-field grid."""
    resample_ess: float = 0.5
    """Resample when the effective sample size falls below this share of the particle count."""
    alpha_slow: float = 0.002
    """Augmented MCL: rate of the long average of the observation likelihood."""
    alpha_fast: float = 0.2
    """Augmented MCL: rate of the short average."""
    inject_max: float = 0.2
    """At most this share of the particles is drawn afresh in one resampling."""
    goal_inject: float = 0.05
    """Share of the particles drawn afresh from the poses a two-post goal gives, whenever one is seen (a wrong
    lock a goal-width off, say, has no particle near the true pose otherwise)."""
    quality_floor: float = 0.0
    """The long average of the per-observation likelihood counts as at least this much (of at most 1; 0: off).
    A filter that locked onto a wrong pose at the start has a low long average too and never draws fresh
    particles; a floor of 0.45 cured that in the half field's defended_goal but let mirror-image poses win on
    Division B (docs/self_localisation.md), so it is off."""
    prior_inject: float = 0.5
    """Share of the particles drawn afresh by augmented MCL that come from the start prior (``reset``'s
    ``PosePrior``) carried to now by the odometry since the reset (its noise grown by the travel and turn), the
    rest uniformly inside the walls; with ``PosePrior.unknown()`` all uniformly. A wrong lock near a start the
    rules fix to within 0.5 m has its true pose in that small set, not in the whole field."""
    rebase_on_lock: bool = True
    """When the pose becomes known, the long average of the observation likelihood starts again from the short
    one (if that is higher): a filter that locked onto a look-alike pose from a spread start has a long average
    of the spread particles' poor likelihood, so without this a later drop of the locked pose's likelihood
    draws no fresh particles. On a two-goal field after a goal hint, at ``rebase_hint_share`` of the short one;
    with no prior there, not at all."""
    rebase_hint_share: float = 0.0
    """After a goal hint on a two-goal field the long average restarts at the lock at this share of the short one
    (0: not at all). 1 (what ``config_for_task`` gives MoveToPoint) leaves a lock
    whose frames stop fitting within about a second: MoveToPoint 2020 in perception mode kept a lock onto a
    look-alike turned by 90 degrees about the target goal for the whole trial without it. It is not the default
    since it also lets the likelihood's normal swings draw fresh particles while the pose is right, and on a
    two-goal field the mirror image then wins more often (synthetic runs with pitch jitter: known 0.94 -> 0.86
    of the steps, known but wrong 3.9 -> 7.0 %; Division B's ball tasks: 1-5 points fewer known steps); 0.9 kept
    those but did not cure MoveToPoint (docs/self_localisation.md)."""
    inject_ratio: float = 0.85
    """Particles are drawn afresh only while the short average is below this share of the long one (the
    share ``1 - short / (inject_ratio * long)``, at most ``inject_max``): what the camera sees changes the
    likelihood by some 25 % from frame to frame even on the right pose."""
    cluster_radius: float = 0.5
    """Particles within this distance (m) of a hypothesis's mean belong to it ..."""
    cluster_heading: float = 0.6
    """... if also within this heading difference (rad)."""
    max_hypotheses: int = 4
    min_hypothesis_weight: float = 0.02
    """Clusters holding less of the weight are not reported."""
    settle_frames: int = 15
    """The pose becomes ``known`` (and the filter drops to ``n_particles``) only after the heaviest cluster
    has been tight for this many consecutive frames: a quick lock is too often onto a look-alike pose."""
    anchor_sigma: float = 2.0
    """On a two-goal field, particles drawn afresh get the odds of their pose against its mirror image from
    the belief at the time, broadened by this std (m); 0: even odds."""
    known_weight: float = 0.7
    known_position_sigma: float = 0.25
    known_heading_sigma: float = 0.25
    pull_clusters: int = 0
    """While the pose is not known, the heaviest this many clusters are moved onto their best fit to the
    frame each step (0: never)."""
    particle_every: int = 5
    """While the pose is known, the particle filter runs every this many frames (on the odometry summed
    since its last step); the frames between only update the pose tracker (``refine``), which is much cheaper.
    The particle filter runs every frame while the pose is not known."""
    refine: bool = True
    """Refine the hypothesis the pose tracker agrees with (see the module docstring)."""
    refine_iterations: int = 2
    refine_sigma_floor: float = 0.01
    """Floor on a line point's std (m) in the refinement."""
    track_inject: float = 0.1
    """While the pose is known, this share of the particles is drawn from the pose tracker's estimate at every
    particle-filter step, so that the particles follow the tracker where the lines leave a direction open
    (one line in view) instead of drifting off it."""
    refine_min_share: float = 0.3
    """The tracker stays attached only to a cluster holding at least this share of the weight."""
    refine_gate: float = 0.4
    """The pose tracker agrees with a hypothesis whose mean is this close (m; heading: ``cluster_heading``)."""
    camera_height: float = 0.17
    """Height (m) of the camera above the floor, for ``pitch_sigma``."""
    pitch_sigma: float = math.radians(0.2)
    """Std (rad) of the camera's per-frame pitch error that the refinement estimates with the pose (0: off)."""
    refine_huber: float = 2.0
    """Residuals beyond this many standard deviations are down-weighted (Huber)."""

    def __post_init__(self) -> None:
        for f in fields(self):
            v = getattr(self, f.name)
            if f.type == "bool" or f.name in ("refine", "rebase_on_lock"):
                if not isinstance(v, bool):
                    raise ValueError(f"LocaliserConfig.{f.name} must be a bool, got {v!r}")
                continue
            if f.name in ("n_particles", "n_particles_global", "max_line_points", "max_line_points_global",
                          "max_hypotheses", "refine_iterations", "pull_clusters", "particle_every", "settle_frames"):
                if isinstance(v, bool) or not isinstance(v, int) or v < (0 if f.name in ("pull_clusters", "settle_frames") else 1):
                    raise ValueError(f"LocaliserConfig.{f.name} must be an integer >= {0 if f.name in ('pull_clusters', 'settle_frames') else 1}, got {v!r}")
                continue
            if isinstance(v, bool) or not isinstance(v, (int, float)) or not math.isfinite(v) or v < 0:
                raise ValueError(f"LocaliserConfig.{f.name} must be a finite number >= 0, got {v!r}")
        for name in ("line_outlier", "goal_outlier", "outside_weight", "resample_ess", "alpha_slow",
                     "alpha_fast", "inject_max", "inject_ratio", "quality_floor", "rebase_hint_share", "goal_inject", "prior_inject", "track_inject", "refine_min_share", "min_hypothesis_weight", "known_weight"):
            if not 0.0 <= getattr(self, name) <= 1.0:
                raise ValueError(f"LocaliserConfig.{name} must be in [0, 1], got {getattr(self, name)!r}")
        for name in ("camera_height", "line_sigma_floor", "line_sigma_global", "goal_sigma_floor", "grid_cell", "cluster_radius", "cluster_heading",
                     "line_effective_points", "line_effective_points_global", "refine_sigma_floor", "refine_huber"):
            if getattr(self, name) <= 0:
                raise ValueError(f"LocaliserConfig.{name} must be > 0, got {getattr(self, name)!r}")
        if not 0 < self.line_outlier < 1 or not 0 < self.goal_outlier < 1:
            raise ValueError("LocaliserConfig.line_outlier and goal_outlier must be strictly between 0 and 1")
        if self.alpha_slow >= self.alpha_fast:
            raise ValueError("LocaliserConfig.alpha_slow must be smaller than alpha_fast")


_PRIOR_KINDS = ("unknown", "goal_hint", "around", "within")
_WITHIN_EDGE = 0.05
"""Std (m) of the soft edge of a ``PosePrior.within`` disk in the prior's density (placement and odometry errors)."""


@dataclass(frozen=True)
class PosePrior:
    """What is known about the pose at ``reset``. Build one with ``unknown``, ``from_goal_hint`` or ``around``."""

    kind: str = "unknown"
    x: float = 0.0
    y: float = 0.0
    sigma_xy: float = 0.0
    theta: float | None = None
    sigma_theta: float = math.pi

    def __post_init__(self) -> None:
        if self.kind not in _PRIOR_KINDS:
            raise ValueError(f"PosePrior.kind must be one of {', '.join(_PRIOR_KINDS)}, got {self.kind!r}")
        for name in ("x", "y", "sigma_xy", "sigma_theta"):
            v = getattr(self, name)
            if isinstance(v, bool) or not isinstance(v, (int, float)) or not math.isfinite(v):
                raise ValueError(f"PosePrior.{name} must be a finite number, got {v!r}")
        if self.theta is not None and (isinstance(self.theta, bool) or not isinstance(self.theta, (int, float))
                                       or not math.isfinite(self.theta)):
            raise ValueError(f"PosePrior.theta must be a finite number or None, got {self.theta!r}")
        if self.sigma_xy < 0 or self.sigma_theta < 0:
            raise ValueError(f"PosePrior sigmas must be >= 0, got sigma_xy={self.sigma_xy}, "
                             f"sigma_theta={self.sigma_theta}")
        if self.kind == "goal_hint" and math.hypot(self.x, self.y) == 0.0:
            raise ValueError("PosePrior.from_goal_hint: the goal cannot be at the robot's centre")

    @staticmethod
    def unknown() -> "PosePrior":
        """Anywhere inside the walls, any heading."""
        return PosePrior("unknown")

    @staticmethod
    def from_goal_hint(goal_xy_robot: "tuple[float, float] | np.ndarray", sigma: float) -> "PosePrior":
        """The target goal's centre is about at ``goal_xy_robot`` (robot frame, m), each axis +- ``sigma``:
        the poses inside the walls from which the target goal would be seen there."""
        g = np.asarray(goal_xy_robot, dtype=float).reshape(-1)
        if g.shape != (2,):
            raise ValueError(f"PosePrior.from_goal_hint: goal_xy_robot must be 2 numbers, got shape {g.shape}")
        return PosePrior("goal_hint", float(g[0]), float(g[1]), float(sigma))

    @staticmethod
    def around(x: float, y: float, sigma_xy: float, theta: float | None = None,
               sigma_theta: float = math.pi) -> "PosePrior":
        """Position (attack frame, m) +- ``sigma_xy`` each axis; heading ``theta`` +- ``sigma_theta``, or any
        heading when ``theta`` is None."""
        return PosePrior("around", float(x), float(y), float(sigma_xy),
                         None if theta is None else float(theta), float(sigma_theta))

    @staticmethod
    def within(x: float, y: float, radius: float, theta: float | None = None,
               sigma_theta: float = math.pi) -> "PosePrior":
        """Uniformly within ``radius`` (m) of the position (attack frame), as the 2022 MoveToPoint rules place the
        robot round the start seed they tell the team; heading ``theta`` +- ``sigma_theta``, or any heading when
        ``theta`` is None. (``sigma_xy`` holds the radius.)"""
        return PosePrior("within", float(x), float(y), float(radius),
                         None if theta is None else float(theta), float(sigma_theta))


# ---------------------------------------------------------------------------------------------------------
# The field model: line primitives, nearest points, the likelihood-field grid.


@dataclass(frozen=True)
class _FieldModel:
    seg_a: np.ndarray  # (S, 2)
    seg_d: np.ndarray  # (S, 2) end - start
    seg_n: np.ndarray  # (S, 2) unit normals
    radius: float
    arc: tuple[float, float]
    posts: np.ndarray  # (G, 2, 2) per goal side: left post, right post
    lo: np.ndarray  # (2,) grid origin
    shape: tuple[int, int]  # (nx, ny)
    cell: float
    dist: np.ndarray  # (nx * ny,) float32 distance to the nearest line
    line: np.ndarray  # (nx * ny, 3) float32: the nearest line's unit normal n and offset c (n . q - c = residual)
    wall_lo: np.ndarray
    wall_hi: np.ndarray


def _nearest_on_lines(model: "_FieldModel | tuple", q: np.ndarray) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """For points q (M, 2): distance (M,), nearest model point (M, 2) and residual direction (M, 2) (the line's
    normal where the nearest point is inside a segment or on the arc, else the unit vector to the point)."""
    seg_a, seg_d, seg_n, radius, arc = model
    rel = q[:, None, :] - seg_a[None]  # (M, S, 2)
    dd = np.einsum("sk,sk->s", seg_d, seg_d)
    t = np.einsum("msk,sk->ms", rel, seg_d) / dd
    inside = (t > 0.0) & (t < 1.0)
    t = np.clip(t, 0.0, 1.0)
    near = seg_a[None] + t[..., None] * seg_d[None]
    e = q[:, None, :] - near
    d = np.hypot(e[..., 0], e[..., 1])
    # The centre circle (its arc on a half field).
    ang = np.arctan2(q[:, 1], q[:, 0])
    a0, a1 = arc
    if a1 - a0 < _TWO_PI - 1e-9:
        on_arc = (ang >= a0) & (ang <= a1)
        ends = np.array([[math.cos(a0), math.sin(a0)], [math.cos(a1), math.sin(a1)]]) * radius
        de = np.hypot(q[:, None, 0] - ends[None, :, 0], q[:, None, 1] - ends[None, :, 1])
        end_pt = ends[np.argmin(de, axis=1)]
    else:
        on_arc = np.ones(len(q), dtype=bool)
        end_pt = np.zeros((len(q), 2))
    rq = np.hypot(q[:, 0], q[:, 1])
    unit = np.stack([np.cos(ang), np.sin(ang)], axis=1)
    circ_pt = np.where(on_arc[:, None], unit * radius, end_pt)
    ce = q - circ_pt
    cd = np.hypot(ce[:, 0], ce[:, 1])
    best = np.argmin(d, axis=1)
    idx = np.arange(len(q))
    dist = d[idx, best]
    pt = near[idx, best]
    normal = np.where(inside[idx, best][:, None], seg_n[best], e[idx, best] / np.maximum(dist, 1e-12)[:, None])
    use_c = cd < dist
    dist = np.where(use_c, cd, dist)
    pt = np.where(use_c[:, None], circ_pt, pt)
    c_normal = np.where(on_arc[:, None], unit, ce / np.maximum(cd, 1e-12)[:, None])
    c_normal = np.where((rq > 1e-9)[:, None], c_normal, np.array([1.0, 0.0]))
    normal = np.where(use_c[:, None], c_normal, normal)
    return dist, pt, normal


@lru_cache(maxsize=8)
def _field_model(field: FieldGeometry, cell: float) -> _FieldModel:
    segs = field.field_lines()
    seg_a = np.array([a for a, _ in segs])
    seg_d = np.array([b - a for a, b in segs])
    seg_n = np.stack([-seg_d[:, 1], seg_d[:, 0]], axis=1) / np.hypot(seg_d[:, 0], seg_d[:, 1])[:, None]
    prim = (seg_a, seg_d, seg_n, float(field.centre_circle_radius), field.centre_arc())
    bound = field.boundary()
    wall_lo, wall_hi = bound.min(axis=0), bound.max(axis=0)
    margin = 1.5
    lo = wall_lo - margin
    nx = int(math.ceil((wall_hi[0] - wall_lo[0] + 2 * margin) / cell))
    ny = int(math.ceil((wall_hi[1] - wall_lo[1] + 2 * margin) / cell))
    gx = lo[0] + (np.arange(nx) + 0.5) * cell
    gy = lo[1] + (np.arange(ny) + 0.5) * cell
    pts = np.stack(np.meshgrid(gx, gy, indexing="ij"), axis=-1).reshape(-1, 2)
    dist = np.empty(len(pts), dtype=np.float32)
    line = np.empty((len(pts), 3), dtype=np.float32)
    for i in range(0, len(pts), 20000):
        d, near, nrm = _nearest_on_lines(prim, pts[i:i + 20000])
        dist[i:i + 20000] = d
        line[i:i + 20000, :2] = nrm
        line[i:i + 20000, 2] = np.einsum("mk,mk->m", nrm, near)
    posts = np.stack([field.goal_posts(s) for s in field.goal_sides])
    return _FieldModel(seg_a, seg_d, seg_n, prim[3], prim[4], posts, lo, (nx, ny), float(cell), dist, line,
                       wall_lo, wall_hi)


# ---------------------------------------------------------------------------------------------------------


def _check_landmarks(landmarks: FrameLandmarks) -> None:
    if not isinstance(landmarks, FrameLandmarks):
        raise ValueError(f"SelfLocaliser.step: landmarks must be a FrameLandmarks, got {type(landmarks).__name__}")
    for g in landmarks.goals:
        if not isinstance(g, GoalMeasurement):
            raise ValueError(f"SelfLocaliser.step: landmarks.goals must hold GoalMeasurement, got {type(g).__name__}")


def _odometry_values(odometry: OdometryDelta) -> tuple[float, float, float]:
    try:
        values = (float(odometry.dx), float(odometry.dy), float(odometry.dtheta))
    except (AttributeError, TypeError, ValueError):
        raise ValueError(f"SelfLocaliser.step: odometry must be an OdometryDelta, got {odometry!r}") from None
    if not all(math.isfinite(v) for v in values):
        raise ValueError(f"SelfLocaliser.step: odometry must be finite, got {values}")
    return values


def _goal_readings(g: GoalMeasurement) -> list[tuple[list[int], np.ndarray, np.ndarray]]:
    """Each reading of a goal measurement: which posts (0 left, 1 right), their xy (k, 2) and covs (k, 2, 2)."""
    out = []
    for r in (g, g.alternative):
        if r is None:
            continue
        which, xy, cov = [], [], []
        for k, p in enumerate((r.post_left, r.post_right)):
            if p is not None:
                which.append(k)
                xy.append(p.xy)
                cov.append(p.cov)
        out.append((which, np.array(xy), np.array(cov)))
    return out


@lru_cache(maxsize=1024)
def _evenly(n: int, k: int) -> np.ndarray:
    """``k`` indices evenly spread over ``range(n)``, both ends included."""
    return np.linspace(0, n - 1, k).round().astype(int)


_NO_GOALS = (np.zeros((0, 2, 2)), np.zeros((0, 2, 2, 2)), np.zeros((0, 2), dtype=np.int64),
             np.zeros(0, dtype=np.int64), np.zeros(1, dtype=np.int64))


def _pack_goals(readings: list) -> tuple:
    """The readings of ``_goal_readings`` per goal measurement as the arrays of ``localiser_kernels.gauss_newton``:
    post xy (A, 2, 2), covariances (A, 2, 2, 2), post indices (A, 2), post counts (A,), and per measurement
    the start of its readings (R + 1,)."""
    if not readings:
        return _NO_GOALS
    flat = [r for reading_list in readings for r in reading_list]
    n = len(flat)
    xy = np.zeros((n, 2, 2))
    cov = np.zeros((n, 2, 2, 2))
    which = np.zeros((n, 2), dtype=np.int64)
    k = np.zeros(n, dtype=np.int64)
    for i, (w, p_xy, p_cov) in enumerate(flat):
        xy[i, :len(w)] = p_xy
        cov[i, :len(w)] = p_cov
        which[i, :len(w)] = w
        k[i] = len(w)
    start = np.cumsum([0] + [len(reading_list) for reading_list in readings]).astype(np.int64)
    return xy, cov, which, k, start


class _Frame(NamedTuple):
    """One frame's measurements as the localiser uses them."""

    pts: np.ndarray  # (M, 2) line points, robot frame (m)
    cov: np.ndarray  # (M, 2, 2) their covariances
    readings: list  # per goal measurement, ``_goal_readings``
    goals: tuple  # the same, ``_pack_goals``


class SelfLocaliser:
    """The robot's pose in the attack frame from odometry, line points and goals (see the module docstring).

    ``reset(prior, seed)`` starts it, ``step(landmarks, odometry, dt)`` advances it by one frame; both return
    the ``PoseBelief`` (also ``.belief``). ``.particles`` gives (poses (N, 3), weights (N,)) for drawing.
    """

    def __init__(self, field: "FieldGeometry | str", config: LocaliserConfig | None = None) -> None:
        self.field = get_field(field)
        if config is not None and not isinstance(config, LocaliserConfig):
            raise ValueError(f"SelfLocaliser: config must be a LocaliserConfig, got {type(config).__name__}")
        self.config = config or LocaliserConfig()
        self._model = _field_model(self.field, self.config.grid_cell)
        kernels.warm_up()
        # log((1 - eps) exp(-z) + eps) of the line-point mixture, tabulated in z = d^2 / (2 s^2)
        z = np.arange(4096) / 4096 * 24.0
        self._lut = np.log((1.0 - self.config.line_outlier) * np.exp(-z) + self.config.line_outlier).astype(np.float32)
        self._lut_scale = 4096 / 24.0
        self._prim = (self._model.seg_a, self._model.seg_d, self._model.seg_n, self._model.radius, self._model.arc)
        self._rng: np.random.Generator | None = None
        self._p: np.ndarray | None = None
        self._w: np.ndarray | None = None
        self._belief = UNKNOWN_POSE
        self._w_slow = 0.0
        self._w_fast = 0.0
        self._track: tuple[np.ndarray, np.ndarray] | None = None  # refined pose, its covariance
        # A two-goal field is point-symmetric: lines, goals and walls look the same from a pose and from its
        # mirror image, so only the prior tells them apart. Each particle carries the log-odds of its pose
        # against its mirror image (from the prior; NaN for a particle drawn afresh, until clustered).
        self._symmetric = self.field.goals == 2
        self._lam: np.ndarray | None = None
        self._concentrated = False  # the heaviest cluster (with its mirror image) is tight and holds most weight
        self._acc = (0.0, 0.0, 0.0)  # odometry since the last particle-filter step, and its time
        self._acc_dt = 0.0
        self._since_pf = 0
        self._tight_frames = 0  # consecutive particle-filter steps with a tight heaviest cluster
        self._goal_rejected = False  # the pose tracker found a two-post goal inconsistent since the last step
        self._anchor: tuple[float, float, float] | None = None  # the last known pose, moved on by the odometry since
        self._prior = PosePrior.unknown()
        self._carry = (0.0, 0.0, 0.0, 0.0, 0.0, 0.0)
        self._clusters_last: list = []
        self._track_idx = 0

    # ---- public API ------------------------------------------------------------------------------------

    @property
    def belief(self) -> PoseBelief:
        return self._belief

    @property
    def particles(self) -> tuple[np.ndarray, np.ndarray] | None:
        if self._p is None:
            return None
        p = self._p.copy()
        dx, dy, dth = self._acc  # the odometry the particles have not been moved by yet (noise-free)
        cs, sn = np.cos(p[:, 2]), np.sin(p[:, 2])
        p[:, 0] += cs * dx - sn * dy
        p[:, 1] += sn * dx + cs * dy
        p[:, 2] = _wrap(p[:, 2] + dth)
        return p, self._w.copy()

    def reset(self, prior: PosePrior | None = None, seed: int | None = None) -> PoseBelief:
        prior = PosePrior.unknown() if prior is None else prior
        if not isinstance(prior, PosePrior):
            raise ValueError(f"SelfLocaliser.reset: prior must be a PosePrior, got {type(prior).__name__}")
        self._rng = np.random.default_rng(seed)
        n = (self.config.n_particles if prior.kind in ("around", "within") and prior.theta is not None
             else self.config.n_particles_global)
        try:
            self._p = self._sample_prior(prior, n)
        except InfeasiblePrior:
            if prior.kind != "goal_hint":
                raise
            # A hint no pose inside the walls fits (a noisy hint drawn a metre or more too far, which a long
            # training run meets): it says nothing, and the search starts from no prior.
            prior = PosePrior.unknown()
            self._p = self._sample_prior(prior, n)
        self._w = np.full(n, 1.0 / n)
        self._lam = np.clip(self._prior_log_density(prior, self._p)
                            - self._prior_log_density(prior, _mirror(self._p)), -30.0, 30.0)
        self._w_slow = self._w_fast = 0.0
        self._track = None
        self._concentrated = False
        self._acc, self._acc_dt, self._since_pf = (0.0, 0.0, 0.0), 0.0, 0
        self._tight_frames = 0
        self._anchor = None
        self._prior = prior
        self._carry = (0.0, 0.0, 0.0, 0.0, 0.0, 0.0)  # odometry since the reset: x, y, theta, travel, turn, time
        self._belief = self._make_belief(None)
        return self._belief

    def step(self, landmarks: FrameLandmarks, odometry: OdometryDelta, dt: float) -> PoseBelief:
        _check_landmarks(landmarks)
        odo = _odometry_values(odometry)
        if isinstance(dt, bool) or not isinstance(dt, (int, float)) or not math.isfinite(dt) or dt < 0:
            raise ValueError(f"SelfLocaliser.step: dt must be a finite number >= 0 (s), got {dt!r}")
        if self._p is None:
            raise RuntimeError("SelfLocaliser.step called before reset")
        c = self.config
        dt = float(dt)
        ax, ay, ath = self._acc
        ca, sa = math.cos(ath), math.sin(ath)
        self._acc = (ax + ca * odo[0] - sa * odo[1], ay + sa * odo[0] + ca * odo[1], ath + odo[2])
        self._acc_dt += dt
        self._since_pf += 1
        self._predict_track(odo, dt)
        cx, cy, cth, ctr, ctu, ct = self._carry
        cs, sn = math.cos(cth), math.sin(cth)
        self._carry = (cx + cs * odo[0] - sn * odo[1], cy + sn * odo[0] + cs * odo[1], cth + odo[2],
                       ctr + math.hypot(odo[0], odo[1]), ctu + abs(odo[2]), ct + dt)
        if self._anchor is not None:
            x, y, th = self._anchor
            cs, sn = math.cos(th), math.sin(th)
            self._anchor = (x + cs * odo[0] - sn * odo[1], y + sn * odo[0] + cs * odo[1], th + odo[2])
        tracking = self._concentrated
        max_pts = c.max_line_points if tracking else c.max_line_points_global
        lines = landmarks.lines
        if len(lines) > max_pts:
            pick = _evenly(len(lines), max_pts)
            pts, cov = lines.xy[pick], lines.cov[pick]
        else:
            pts, cov = lines.xy, lines.cov
        readings = [_goal_readings(g) for g in landmarks.goals]
        frame = _Frame(np.ascontiguousarray(pts, dtype=float), np.ascontiguousarray(cov, dtype=float), readings,
                       _pack_goals(readings))
        if tracking and self._track is not None and self._since_pf < c.particle_every and self._clusters_last:
            self._belief = self._between(frame, odo)
            return self._belief
        self._move(self._acc, self._acc_dt)
        self._acc, self._acc_dt, self._since_pf = (0.0, 0.0, 0.0), 0.0, 0
        floor = c.line_sigma_floor if tracking else c.line_sigma_global
        effective = c.line_effective_points if tracking else c.line_effective_points_global
        loglik, log_sum, n_obs = self._log_likelihood(self._p, frame, floor, effective)
        w, quality, ess = kernels.reweight(self._w, loglik, log_sum, n_obs)
        inject = 0.0
        if n_obs >= 5 or (readings and n_obs >= 1):
            if self._w_slow == 0.0:
                self._w_slow = self._w_fast = quality
            else:
                self._w_slow += c.alpha_slow * (quality - self._w_slow)
                self._w_fast += c.alpha_fast * (quality - self._w_fast)
            ratio = self._w_fast / max(self._w_slow, c.quality_floor, 1e-12)
            inject = min(c.inject_max, max(0.0, 1.0 - ratio / c.inject_ratio))
        self._w = w
        target = c.n_particles if tracking and inject == 0.0 else c.n_particles_global
        two_posts = any(len(which) == 2 for r in readings for which, _, _ in r)
        goal_share = c.goal_inject if two_posts and (self._goal_rejected or not tracking) else 0.0
        self._goal_rejected = False
        track_share = c.track_inject if tracking and self._track is not None else 0.0
        if ess < c.resample_ess * len(w) or inject > 0.01 or goal_share > 0 or track_share > 0 or target != len(w):
            self._resample(target, inject, goal_share, frame, track_share)
        self._belief = self._make_belief(frame)
        return self._belief

    def _between(self, frame, odo: tuple[float, float, float]) -> PoseBelief:
        """A frame between two particle-filter steps: the clusters move by the odometry, the pose tracker is
        updated with the frame and replaces its cluster."""
        dx, dy, dth = odo
        for cl in self._clusters_last:
            x, y, th = cl[1].tolist()
            cs, sn = math.cos(th), math.sin(th)
            th += dth
            cl[1] = np.array([x + cs * dx - sn * dy, y + sn * dx + cs * dy, math.atan2(math.sin(th), math.cos(th))])
        mu, P = self._update(self._track[0], self._track[1], frame)
        self._goal_rejected |= self._last_rejected
        self._track = (mu, P)
        cl = self._clusters_last[self._track_idx]
        cl[1], cl[2] = mu, P
        return self._belief_from(self._clusters_last)

    # ---- motion ----------------------------------------------------------------------------------------

    def _motion_sigmas(self, odo: tuple[float, float, float], dt: float) -> tuple[float, float]:
        c = self.config
        travel = math.hypot(odo[0], odo[1])
        s_xy = math.sqrt((c.odom_trans_noise * travel) ** 2 + c.random_walk_xy ** 2 * dt)
        s_th = math.sqrt((c.odom_rot_noise * abs(odo[2])) ** 2 + (c.odom_rot_per_metre * travel) ** 2
                         + c.random_walk_theta ** 2 * dt)
        return s_xy, s_th

    def _move(self, odo: tuple[float, float, float], dt: float) -> None:
        s_xy, s_th = self._motion_sigmas(odo, dt)
        kernels.move_particles(self._p, self._rng, odo[0], odo[1], odo[2], s_xy, s_th)

    def _predict_track(self, odo: tuple[float, float, float], dt: float) -> None:
        if self._track is None:
            return
        s_xy, s_th = self._motion_sigmas(odo, dt)
        self._track = kernels.predict_pose(self._track[0], self._track[1], odo[0], odo[1], odo[2], s_xy, s_th)

    # ---- measurement model -----------------------------------------------------------------------------

    def _log_likelihood(self, p: np.ndarray, frame: _Frame, floor: float,
                        effective: float) -> tuple[np.ndarray, np.ndarray, int]:
        """Log-likelihood (N,) of the frame for particles p (N, 3), the sum of the per-observation
        log-likelihoods (N,) (for augmented MCL) and the number of observations. The loop is
        ``perception.localiser_kernels.log_likelihood``."""
        c = self.config
        m = self._model
        pts = frame.pts
        total, log_sum = kernels.log_likelihood(
            p, pts, frame.cov, floor ** 2, min(1.0, effective / len(pts)) if len(pts) else 0.0, m.lo, m.cell,
            m.shape[0], m.shape[1], m.dist, self._lut, self._lut_scale, *frame.goals, m.posts,
            c.goal_sigma_floor ** 2, c.goal_outlier, m.wall_lo, m.wall_hi, math.log(max(c.outside_weight, 1e-300)))
        return total, log_sum, len(pts) + len(frame.readings)

    # ---- sampling --------------------------------------------------------------------------------------

    def _uniform(self, n: int) -> np.ndarray:
        m = self._model
        u = self._rng.random((n, 3))
        out = np.empty((n, 3))
        out[:, 0] = m.wall_lo[0] + u[:, 0] * (m.wall_hi[0] - m.wall_lo[0])
        out[:, 1] = m.wall_lo[1] + u[:, 1] * (m.wall_hi[1] - m.wall_lo[1])
        out[:, 2] = (u[:, 2] * 2.0 - 1.0) * math.pi
        return out

    def _from_prior(self, n: int) -> tuple[np.ndarray, np.ndarray]:
        """``n`` poses drawn from the start prior carried to now by the odometry since the reset (with the
        motion noise of the whole way), and their log-odds against their mirror images (from the prior)."""
        p0 = self._sample_prior(self._prior, n)
        lam = np.clip(self._prior_log_density(self._prior, p0) - self._prior_log_density(self._prior, _mirror(p0)),
                      -30.0, 30.0)
        cx, cy, cth, travel, turn, t = self._carry
        s_xy, s_th = self._motion_sigmas((travel, 0.0, turn), t)
        noise = self._rng.standard_normal((n, 3))
        dx, dy = cx + s_xy * noise[:, 0], cy + s_xy * noise[:, 1]
        cs, sn = np.cos(p0[:, 2]), np.sin(p0[:, 2])
        out = np.stack([p0[:, 0] + cs * dx - sn * dy, p0[:, 1] + sn * dx + cs * dy,
                        _wrap(p0[:, 2] + cth + s_th * noise[:, 2])], axis=1)
        return out, lam

    def _inside(self, xy: np.ndarray) -> np.ndarray:
        m = self._model
        return np.all((xy >= m.wall_lo) & (xy <= m.wall_hi), axis=-1)

    def _sample_prior(self, prior: PosePrior, n: int) -> np.ndarray:
        rng = self._rng
        if prior.kind == "unknown":
            return self._uniform(n)
        out = np.empty((0, 3))
        for _ in range(50):
            k = 2 * n
            if prior.kind in ("around", "within"):
                cand = np.empty((k, 3))
                if prior.kind == "around":
                    cand[:, 0] = prior.x + prior.sigma_xy * rng.standard_normal(k)
                    cand[:, 1] = prior.y + prior.sigma_xy * rng.standard_normal(k)
                else:
                    r = prior.sigma_xy * np.sqrt(rng.random(k))
                    a = rng.uniform(-math.pi, math.pi, k)
                    cand[:, 0] = prior.x + r * np.cos(a)
                    cand[:, 1] = prior.y + r * np.sin(a)
                if prior.theta is None:
                    cand[:, 2] = rng.uniform(-math.pi, math.pi, k)
                else:
                    cand[:, 2] = _wrap(prior.theta + prior.sigma_theta * rng.standard_normal(k))
            else:
                g = np.array([prior.x, prior.y]) + prior.sigma_xy * rng.standard_normal((k, 2))
                r = np.hypot(g[:, 0], g[:, 1])
                bearing = np.arctan2(g[:, 1], g[:, 0])
                phi = rng.uniform(-math.pi, math.pi, k)  # direction from the goal to the robot
                goal = self.field.goal_centre(1)
                cand = np.empty((k, 3))
                cand[:, 0] = goal[0] + r * np.cos(phi)
                cand[:, 1] = goal[1] + r * np.sin(phi)
                cand[:, 2] = _wrap(phi + math.pi - bearing)
            out = np.concatenate([out, cand[self._inside(cand[:, :2])]])
            if len(out) >= n:
                return out[:n]
        if not len(out):
            raise InfeasiblePrior(f"SelfLocaliser.reset: the prior {prior} leaves no pose inside the walls of "
                                  f"field {self.field.name!r}")
        return out[rng.integers(0, len(out), n)]

    def _prior_log_density(self, prior: PosePrior, p: np.ndarray) -> np.ndarray:
        """Log of the prior's density (up to a constant) at poses p (N, 3)."""
        if prior.kind == "unknown":
            return np.zeros(len(p))
        s2 = max(prior.sigma_xy, 1e-3) ** 2
        if prior.kind in ("around", "within"):
            if prior.kind == "around":
                out = -0.5 * ((p[:, 0] - prior.x) ** 2 + (p[:, 1] - prior.y) ** 2) / s2
            else:
                out = np.hypot(p[:, 0] - prior.x, p[:, 1] - prior.y) - prior.sigma_xy
                out = -0.5 * (np.maximum(out, 0.0) / _WITHIN_EDGE) ** 2
            if prior.theta is not None:
                out -= 0.5 * _wrap(p[:, 2] - prior.theta) ** 2 / max(prior.sigma_theta, 1e-3) ** 2
            return out
        goal = self.field.goal_centre(1)
        cs, sn = np.cos(p[:, 2]), np.sin(p[:, 2])
        ex, ey = goal[0] - p[:, 0], goal[1] - p[:, 1]
        gx, gy = cs * ex + sn * ey, -sn * ex + cs * ey
        return -0.5 * ((gx - prior.x) ** 2 + (gy - prior.y) ** 2) / s2

    def _goal_poses(self, frame, n: int) -> np.ndarray:
        """``n`` poses drawn around those that the frame's two-post goal readings give (every field goal),
        each first refined by Gauss-Newton with the whole frame (lines and goals), so that they can compete
        with a cluster that has settled on a look-alike pose."""
        readings = frame.readings
        cands = []
        for reading_list in readings:
            for which, xy, _ in reading_list:
                if len(which) != 2:
                    continue
                ml, mr = xy[0], xy[1]
                dm = mr - ml
                mid = 0.5 * (ml + mr)
                rng_m = float(np.hypot(*mid))
                for posts in self._model.posts:
                    df = posts[1] - posts[0]
                    th = math.atan2(df[1], df[0]) - math.atan2(dm[1], dm[0])
                    cs, sn = math.cos(th), math.sin(th)
                    pos = 0.5 * (posts[0] + posts[1]) - np.array([cs * mid[0] - sn * mid[1], sn * mid[0] + cs * mid[1]])
                    s_xy, s_th = 0.05 + 0.05 * rng_m, 0.05 + 0.05 / max(rng_m, 0.5)
                    mu, P = self._update(np.array([pos[0], pos[1], th]), np.diag([s_xy ** 2, s_xy ** 2, s_th ** 2]),
                                         frame)
                    cands.append((mu, kernels.cholesky3(P, 1e-8)))
        if not cands or n == 0:
            return np.zeros((0, 3))
        pick = self._rng.integers(0, len(cands), n)
        noise = self._rng.standard_normal((n, 3))
        out = np.array([cands[k][0] + cands[k][1] @ noise[i] for i, k in enumerate(pick)])
        out[:, 2] = _wrap(out[:, 2])
        return out

    def _anchor_odds(self, p: np.ndarray) -> np.ndarray:
        """Log-odds of fresh poses against their mirror images from the current belief, broadened to
        ``anchor_sigma``: a robot that got lost is more likely near where it was believed to be than on the
        other half. NaN (decided when clustered) where the belief has no preference."""
        c = self.config
        if not self._symmetric or not self._belief.hypotheses or c.anchor_sigma == 0:
            return np.full(len(p), np.nan)
        if self._anchor is not None:
            anchors, weights = np.array([self._anchor[:2]]), np.ones(1)
        else:
            anchors = np.array([(h.x, h.y) for h in self._belief.hypotheses])
            weights = np.array([h.weight for h in self._belief.hypotheses])
        return kernels.anchor_odds(np.ascontiguousarray(p), np.ascontiguousarray(anchors), weights,
                                   2.0 * c.anchor_sigma ** 2)

    def _resample(self, target: int, inject: float, goal_share: float, frame, track_share: float = 0.0) -> None:
        """Low-variance resampling to ``target`` particles, of which ``inject`` are drawn afresh (half uniformly,
        half from the goals' poses), ``goal_share`` from the goals' poses and ``track_share`` around the pose
        tracker's estimate."""
        n_uniform = int(round(inject * target)) - int(round(inject * target)) // 2
        n_goal = max(int(round(goal_share * target)), int(round(inject * target)) // 2)
        n_track = int(round(track_share * target)) if self._track is not None else 0
        n_keep = max(1, target - n_uniform - n_goal - n_track)
        pick = kernels.systematic_pick(self._w, self._rng.random(), n_keep)
        parts, odds = [self._p[pick]], [self._lam[pick]]
        fresh = [self._goal_poses(frame, n_goal) if n_goal else np.zeros((0, 3))]
        if n_track:
            mu, P = self._track
            near = mu + self._rng.standard_normal((n_track, 3)) @ kernels.cholesky3(P, 1e-8).T
            near[:, 2] = _wrap(near[:, 2])
            fresh.append(near)
        n_rest = target - n_keep - sum(len(f) for f in fresh)
        n_prior = int(round(self.config.prior_inject * n_rest)) if n_rest > 0 and self._prior.kind != "unknown" else 0
        if n_rest - n_prior > 0:
            fresh.append(self._uniform(n_rest - n_prior))
        fresh = np.concatenate(fresh)
        if len(fresh):
            parts.append(fresh)
            odds.append(self._anchor_odds(fresh))
        if n_prior:
            near, lam = self._from_prior(n_prior)
            parts.append(near)
            odds.append(lam)
        self._p = np.concatenate(parts)[:target]
        self._lam = np.concatenate(odds)[:target]
        self._w = np.full(target, 1.0 / target)

    # ---- hypotheses ------------------------------------------------------------------------------------

    def _clusters(self) -> list[list]:
        """[weight share, mean (3,), covariance (3, 3), share of the weight on ``mean`` rather than on its
        mirror image] per cluster, heaviest first. On a point-symmetric field a particle near a cluster's
        mirror image belongs to it (mirrored), with its log-odds negated."""
        c = self.config
        k, shares, means, covs, on_means, members, flips = kernels.clusters(
            self._p, self._w, self._lam, c.cluster_radius, c.cluster_heading, c.max_hypotheses,
            c.min_hypothesis_weight, self._symmetric)
        self._members_of = [(members[i], flips[i]) for i in range(k)]
        return [[float(shares[i]), means[i], covs[i], float(on_means[i])] for i in range(k)]

    @staticmethod
    def _mean(p: np.ndarray, w: np.ndarray) -> np.ndarray:
        s = w.sum()
        return np.array([np.dot(w, p[:, 0]) / s, np.dot(w, p[:, 1]) / s,
                         math.atan2(np.dot(w, np.sin(p[:, 2])), np.dot(w, np.cos(p[:, 2])))])

    def _make_belief(self, frame) -> PoseBelief:
        c = self.config
        clusters = self._clusters()
        self._clusters_last = clusters
        if not clusters:
            self._track = None
            return UNKNOWN_POSE
        if frame is not None and not self._concentrated and c.pull_clusters:
            self._pull(clusters, frame)
        if c.refine and frame is not None:
            self._refine(clusters, frame)
        elif frame is None:
            self._track = None
        share, _, cov0, _ = clusters[0]
        tight = bool(share >= c.known_weight and cov0[0, 0] + cov0[1, 1] <= c.known_position_sigma ** 2
                     and cov0[2, 2] <= c.known_heading_sigma ** 2)
        self._tight_frames = self._tight_frames + 1 if tight else 0
        was = self._concentrated
        self._concentrated = tight and self._tight_frames >= c.settle_frames
        if self._concentrated and not was and c.rebase_on_lock:
            if not self._symmetric or self._prior.kind in ("around", "within"):
                self._w_slow = max(self._w_slow, self._w_fast)
            elif self._prior.kind == "goal_hint":
                self._w_slow = max(self._w_slow, c.rebase_hint_share * self._w_fast)
        return self._belief_from(clusters)

    def _belief_from(self, clusters: list) -> PoseBelief:
        c = self.config
        hyps = []
        floor = c.min_hypothesis_weight
        for share, mean, cov, on_mean in clusters:
            if share * on_mean >= floor:
                hyps.append((share * on_mean, mean, cov))
            if self._symmetric and share * (1.0 - on_mean) >= floor:
                hyps.append((share * (1.0 - on_mean), _mirror_one(mean), _FLIP * cov))
        if not hyps:
            return UNKNOWN_POSE
        hyps.sort(key=lambda t: -t[0])
        hyps = hyps[: c.max_hypotheses]
        total = sum(h[0] for h in hyps)
        out = tuple(PoseHypothesis.unchecked(float(m[0]), float(m[1]), float(m[2]), cov, s / total)
                    for s, m, cov in hyps)
        b = out[0]
        known = (self._concentrated and hyps[0][0] >= c.known_weight and b.position_sigma <= c.known_position_sigma
                 and b.heading_sigma <= c.known_heading_sigma)
        if known:
            self._anchor = (b.x, b.y, b.theta)
        return PoseBelief.unchecked(out, bool(known))

    def _pull(self, clusters: list, frame) -> None:
        """Move each of the heaviest ``pull_clusters`` clusters rigidly onto the pose that fits the frame best
        near its mean (Gauss-Newton), so that clusters compete at their best fits rather than by the luck of
        where their few particles fell."""
        c = self.config
        if not len(frame.pts) and not frame.readings:
            return
        grow = np.diag([0.1 ** 2, 0.1 ** 2, 0.05 ** 2])
        for k in range(min(c.pull_clusters, len(clusters))):
            share, mean, ccov, on_mean = clusters[k]
            member, flip = self._members_of[k]
            # Without the pitch nuisance: with a loose prior it would trade off against the distance to the
            # lines ahead and let the cluster wander.
            best, _ = self._update(mean, ccov + grow, frame, pitch=False)
            d = _wrap(best[2] - mean[2])
            if abs(d) > 0.3 or math.hypot(best[0] - mean[0], best[1] - mean[1]) > 0.5:
                continue
            cs, sn = math.cos(d), math.sin(d)
            idx = np.flatnonzero(member)
            q = self._p[idx].copy()
            f = flip[idx]
            q[f] = _mirror(q[f])
            rx, ry = q[:, 0] - mean[0], q[:, 1] - mean[1]
            q[:, 0] = best[0] + cs * rx - sn * ry
            q[:, 1] = best[1] + sn * rx + cs * ry
            q[:, 2] = _wrap(q[:, 2] + d)
            clusters[k][1] = self._mean(q, self._w[idx])
            q[f] = _mirror(q[f])
            self._p[idx] = q

    # ---- refinement (an iterated EKF on the pose) ------------------------------------------------------

    def _refine(self, clusters: list, frame) -> None:
        """Attach the pose tracker to the cluster it agrees with (or to the best one), update it, and put its
        pose and covariance in that cluster (mirroring the cluster to the tracker's side if need be)."""
        c = self.config

        def agrees(mean: np.ndarray, mu: np.ndarray) -> bool:
            return (math.hypot(mean[0] - mu[0], mean[1] - mu[1]) <= c.refine_gate
                    and abs(_wrap(mean[2] - mu[2])) <= c.cluster_heading)

        match = None
        if self._track is not None:
            mu = self._track[0]
            for i, cl in enumerate(clusters):
                if cl[0] < c.refine_min_share:
                    continue
                if agrees(cl[1], mu):
                    match = i
                    break
                if self._symmetric and agrees(_mirror(cl[1][None])[0], mu):
                    flip = np.diag([-1.0, -1.0, 1.0])
                    cl[1], cl[2], cl[3] = _mirror(cl[1][None])[0], flip @ cl[2] @ flip, 1.0 - cl[3]
                    match = i
                    break
        if match is None:
            share, mean, ccov, on_mean = clusters[0]
            if share < 0.3 or math.sqrt(ccov[0, 0] + ccov[1, 1]) > 2 * c.known_position_sigma:
                self._track = None
                return
            if self._symmetric and on_mean < 0.5:
                flip = np.diag([-1.0, -1.0, 1.0])
                clusters[0] = [share, _mirror(mean[None])[0], flip @ ccov @ flip, 1.0 - on_mean]
            self._track = (clusters[0][1].copy(), clusters[0][2].copy())
            match = 0
        mu, P = self._update(self._track[0], self._track[1], frame)
        self._goal_rejected |= self._last_rejected
        self._track = (mu, P)
        self._track_idx = match
        clusters[match][1], clusters[match][2] = mu, P

    def _update(self, mu0: np.ndarray, P0: np.ndarray, frame: "_Frame",
                pitch: bool = True) -> tuple[np.ndarray, np.ndarray]:
        """Gauss-Newton iterations of the pose prior (mu0, P0) with the frame's line points (point-to-line
        residuals from the grid's nearest line, Huber weights) and goal posts (the best association within a
        chi-square gate), jointly with the frame's camera pitch error (``pitch_sigma``: it moves every floor
        point along its line of sight by ``(d^2 + h^2) / h`` per radian, all together, so it is estimated and
        marginalised rather than left to bias the pose): the updated pose and its covariance. The loop is
        ``perception.localiser_kernels.gauss_newton``."""
        c = self.config
        m = self._model
        use_pitch = pitch and c.pitch_sigma > 0
        pts = frame.pts
        scale = min(1.0, c.line_effective_points / len(pts)) if len(pts) else 1.0
        mu, P, rejected, finite = kernels.gauss_newton(
            mu0, P0, 1.0 / c.pitch_sigma ** 2 if use_pitch else 1.0, use_pitch, pts, frame.cov,
            c.refine_sigma_floor ** 2, scale, c.camera_height, m.lo, m.cell, m.shape[0], m.shape[1], m.line,
            c.refine_huber, c.refine_iterations, *frame.goals, m.posts, c.goal_sigma_floor ** 2)
        if not finite:
            raise RuntimeError(f"SelfLocaliser: the pose update diverged from {mu0.tolist()} (pose {mu.tolist()})")
        self._last_rejected = rejected
        return mu, P


def config_for_task(task: str | None) -> LocaliserConfig:
    """The ``LocaliserConfig`` the onboard step uses for the task named ``task`` (the simulator's observation
    modes and the robot program alike; None or a ball task: the default). MoveToPoint restarts the long
    likelihood average in full at the lock after a goal hint too (``rebase_hint_share`` 1): its policy drives the
    whole way by the pose, so a lock onto a look-alike that stops fitting must be left at once
    (docs/self_localisation.md, "Wrong locks after a goal hint")."""
    return LocaliserConfig(rebase_hint_share=1.0) if task == "move_to_point" else LocaliserConfig()


__all__ = ["LocaliserConfig", "PosePrior", "SelfLocaliser", "config_for_task"]
