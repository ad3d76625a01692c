"""The observation vector shared by the simulator (all observation modes) and the robot. numpy only.

Layout version ``LAYOUT_VERSION`` (float32, ``OBS_SIZE`` elements): for each slot in ``SLOTS`` the fields
``SLOT_FIELDS``, then ``PROPRIO_FIELDS``, then ``TASK_FIELDS``, then ``POSE_FIELDS``. ``index(slot, field)``
gives a position (``slot`` ``"proprio"``, ``"task"`` or ``"pose"`` for the last three groups); ``describe()``
the full table that the environment's docstring reproduces.

Versions (``LAYOUT_SIZES``): each one appends to the one before, so an older layout is a prefix of the
current vector. 1: the slots and the proprioception (35 floats; the shipped learned policies were trained
on it). 2: adds ``TASK_FIELDS``, the MoveToPoint target (38 floats). 3: adds ``POSE_FIELDS``, the robot's
own pose from the self-localiser (45 floats). ``layout_prefix(obs, version)`` gives a model trained on an
older version the part it knows.

Slots: ``ball``; the target goal's ``goal_centre``, ``goal_post_left`` and ``goal_post_right`` (left and
right as seen facing the goal from the field); ``robot`` (the nearest other robot, e.g. the defender).

Per slot:
  visible  1 if measured in the current frame, else 0
  known    1 if ever measured since reset, else 0 (then x = y = 0, age = MAX_AGE, sigma = MAX_SIGMA)
  x, y     position relative to the robot, m (x forward, y left), clipped to +-MAX_RANGE
  age      seconds since last measured, clipped to MAX_AGE
  sigma    largest position standard deviation, m, clipped to MAX_SIGMA
Proprioception:
  odom_vx, odom_vy   robot velocity from odometry in the robot frame, m/s
  odom_omega         angular velocity, rad/s
  ball_sensor        1 if the dribbler's break-beam sees the ball
  time_left          seconds left in the trial
Task (what the robot was told before the trial):
  target_given       1 if the trial has a target position (MoveToPoint), else 0 (then x = y = 0)
  target_x, target_y the target in the attack frame (m): the field frame turned so that x points at the
                     target goal (the goal of the ``goal_*`` slots), origin at the centre mark. The robot
                     is told field coordinates, not where the target lies relative to itself: getting
                     there needs a pose estimate (the ``pose`` group).
Pose (the self-localiser's belief, ``perception.pose_belief.PoseBelief``: its most probable hypothesis):
  x, y               the robot's position in the attack frame (m), clipped to +-MAX_RANGE
  cos_heading, sin_heading  of its heading in the attack frame (from the x axis, counter-clockwise)
  position_sigma     position std (m, sqrt of the trace of the 2x2 covariance), clipped to MAX_SIGMA
  heading_sigma      heading std (rad), clipped to pi
  known              1 if the localiser says the pose can be acted on, else 0
  No hypothesis reads 0, 0, 1, 0, MAX_SIGMA, pi, 0; hypotheses but not known: the best one's values,
  known 0.

``decode(obs)`` reads a vector back for policies, as plain Python values: per-slot ``SlotView``, the
``Proprioception`` and the pose group's ``PoseView`` (``decode_pose(obs)``: that alone).
"""

from __future__ import annotations

import math
from dataclasses import dataclass
from typing import Mapping, NamedTuple

import numpy as np

from perception.percept import Percept, Polar
from perception.pose_belief import PoseBelief

SLOTS: tuple[str, ...] = ("ball", "goal_centre", "goal_post_left", "goal_post_right", "robot")
SLOT_FIELDS: tuple[str, ...] = ("visible", "known", "x", "y", "age", "sigma")
PROPRIO_FIELDS: tuple[str, ...] = ("odom_vx", "odom_vy", "odom_omega", "ball_sensor", "time_left")
TASK_FIELDS: tuple[str, ...] = ("target_given", "target_x", "target_y")
POSE_FIELDS: tuple[str, ...] = ("x", "y", "cos_heading", "sin_heading", "position_sigma", "heading_sigma", "known")

MAX_RANGE = 15.0
MAX_AGE = 60.0
MAX_SIGMA = 5.0
MAX_SPEED = 10.0
MAX_OMEGA = 30.0
MAX_TIME = 600.0

_TASK_BASE = len(SLOTS) * len(SLOT_FIELDS) + len(PROPRIO_FIELDS)
_POSE_BASE = _TASK_BASE + len(TASK_FIELDS)
OBS_SIZE = _POSE_BASE + len(POSE_FIELDS)
LAYOUT_VERSION = 3
LAYOUT_SIZES: dict[int, int] = {1: _TASK_BASE, 2: _POSE_BASE, 3: OBS_SIZE}
"""Length of each layout version's vector (each version a prefix of the next)."""

_SLOT_RANGES = {
    "visible": (0.0, 1.0, "flag"),
    "known": (0.0, 1.0, "flag"),
    "x": (-MAX_RANGE, MAX_RANGE, "m"),
    "y": (-MAX_RANGE, MAX_RANGE, "m"),
    "age": (0.0, MAX_AGE, "s"),
    "sigma": (0.0, MAX_SIGMA, "m"),
}
_PROPRIO_RANGES = {
    "odom_vx": (-MAX_SPEED, MAX_SPEED, "m/s"),
    "odom_vy": (-MAX_SPEED, MAX_SPEED, "m/s"),
    "odom_omega": (-MAX_OMEGA, MAX_OMEGA, "rad/s"),
    "ball_sensor": (0.0, 1.0, "flag"),
    "time_left": (0.0, MAX_TIME, "s"),
}
_TASK_RANGES = {
    "target_given": (0.0, 1.0, "flag"),
    "target_x": (-MAX_RANGE, MAX_RANGE, "m"),
    "target_y": (-MAX_RANGE, MAX_RANGE, "m"),
}
_POSE_RANGES = {
    "x": (-MAX_RANGE, MAX_RANGE, "m"),
    "y": (-MAX_RANGE, MAX_RANGE, "m"),
    "cos_heading": (-1.0, 1.0, ""),
    "sin_heading": (-1.0, 1.0, ""),
    "position_sigma": (0.0, MAX_SIGMA, "m"),
    "heading_sigma": (0.0, math.pi, "rad"),
    "known": (0.0, 1.0, "flag"),
}
UNKNOWN_POSE_VALUES: tuple[float, ...] = (0.0, 0.0, 1.0, 0.0, MAX_SIGMA, math.pi, 0.0)
"""The pose group of a belief without a hypothesis (``POSE_FIELDS`` order)."""


class LayoutError(ValueError):
    """An observation or a model of a layout version this code cannot serve."""


def layout_version_of(size: int) -> int | None:
    """The layout version whose vector has ``size`` elements, or None."""
    for version, n in LAYOUT_SIZES.items():
        if n == size:
            return version
    return None


def check_layout(version, size: int | None = None, what: str = "the model") -> int:
    """``version`` as a known layout version (an int of ``LAYOUT_SIZES``), consistent with ``size`` (the
    input width, when known). ``LayoutError`` with one line naming both layouts otherwise."""
    here = f"this version's layout is {LAYOUT_VERSION} ({OBS_SIZE} floats)"
    if isinstance(version, bool) or not isinstance(version, int) or version not in LAYOUT_SIZES:
        raise LayoutError(f"{what} uses observation layout {version!r}, which this version does not know; {here}")
    if size is not None and LAYOUT_SIZES[version] != size:
        raise LayoutError(f"{what} says observation layout {version} ({LAYOUT_SIZES[version]} floats) but takes "
                          f"{size} floats; {here}")
    return version


def layout_prefix(obs: np.ndarray, version: int) -> np.ndarray:
    """The part of current-layout observation(s) ``obs`` (last axis ``OBS_SIZE``) that layout ``version``
    has: a view of the first ``LAYOUT_SIZES[version]`` elements."""
    check_layout(version)
    obs = np.asarray(obs)
    if obs.shape[-1:] != (OBS_SIZE,):
        raise ValueError(f"observation must have {OBS_SIZE} elements (layout {LAYOUT_VERSION}), got shape {obs.shape}")
    return obs[..., : LAYOUT_SIZES[version]]


def index(slot: str, name: str) -> int:
    """Position of ``slot``'s field ``name`` (of a proprioceptive field when ``slot == "proprio"``, of a task
    field when ``slot == "task"``, of a pose field when ``slot == "pose"``)."""
    if slot == "pose":
        if name not in POSE_FIELDS:
            raise KeyError(f"unknown pose field {name!r}; choose from {POSE_FIELDS}")
        return _POSE_BASE + POSE_FIELDS.index(name)
    if slot == "task":
        if name not in TASK_FIELDS:
            raise KeyError(f"unknown task field {name!r}; choose from {TASK_FIELDS}")
        return _TASK_BASE + TASK_FIELDS.index(name)
    if slot == "proprio":
        if name not in PROPRIO_FIELDS:
            raise KeyError(f"unknown proprioceptive field {name!r}; choose from {PROPRIO_FIELDS}")
        return len(SLOTS) * len(SLOT_FIELDS) + PROPRIO_FIELDS.index(name)
    if slot not in SLOTS:
        raise KeyError(f"unknown slot {slot!r}; choose from {SLOTS}")
    if name not in SLOT_FIELDS:
        raise KeyError(f"unknown slot field {name!r}; choose from {SLOT_FIELDS}")
    return SLOTS.index(slot) * len(SLOT_FIELDS) + SLOT_FIELDS.index(name)


def bounds() -> tuple[np.ndarray, np.ndarray]:
    """(low, high) float32 arrays for a ``gymnasium.spaces.Box``."""
    rows = describe()
    return (np.array([r[3] for r in rows], dtype=np.float32), np.array([r[4] for r in rows], dtype=np.float32))


def describe() -> list[tuple[int, str, str, float, float]]:
    """Rows (index, name, unit, low, high) of the whole layout."""
    rows = []
    for slot in SLOTS:
        for name in SLOT_FIELDS:
            lo, hi, unit = _SLOT_RANGES[name]
            rows.append((index(slot, name), f"{slot}.{name}", unit, lo, hi))
    for name in PROPRIO_FIELDS:
        lo, hi, unit = _PROPRIO_RANGES[name]
        rows.append((index("proprio", name), name, unit, lo, hi))
    for name in TASK_FIELDS:
        lo, hi, unit = _TASK_RANGES[name]
        rows.append((index("task", name), name, unit, lo, hi))
    for name in POSE_FIELDS:
        lo, hi, unit = _POSE_RANGES[name]
        rows.append((index("pose", name), f"pose.{name}", unit, lo, hi))
    return rows


@dataclass(frozen=True)
class Proprioception:
    """What the robot knows of itself and of its trial: odometry velocity (robot frame), break-beam, time
    left, and the target position it was told (attack frame, m; None when the task has none)."""

    vx: float = 0.0
    vy: float = 0.0
    omega: float = 0.0
    ball_sensor: bool = False
    time_left: float = 0.0
    target: tuple[float, float] | None = None


def pose_values(belief: PoseBelief | None) -> tuple[float, ...]:
    """The pose group (``POSE_FIELDS`` order, clipped) of ``belief``; None or no hypothesis:
    ``UNKNOWN_POSE_VALUES``."""
    best = None if belief is None else belief.best
    if best is None:
        return UNKNOWN_POSE_VALUES
    return (
        min(max(best.x, -MAX_RANGE), MAX_RANGE),
        min(max(best.y, -MAX_RANGE), MAX_RANGE),
        math.cos(best.theta),
        math.sin(best.theta),
        min(best.position_sigma, MAX_SIGMA),
        min(best.heading_sigma, math.pi),
        1.0 if belief.known else 0.0,
    )


def encode(percepts: Mapping[str, Percept | None], proprio: Proprioception,
           belief: PoseBelief | None = None) -> np.ndarray:
    """Build the observation vector from one percept (or None) per slot, the proprioception and the
    self-localiser's pose ``belief`` (None: no localiser, the pose group reads unknown).

    Unknown slot names raise ``KeyError``; missing slots count as never seen; a NaN age or covariance or
    a NaN in the proprioception raises ``ValueError`` naming the field (infinities are clipped like any
    other out-of-range value). Returns a fresh array.
    """
    if belief is not None and not isinstance(belief, PoseBelief):
        raise ValueError(f"the pose belief must be a PoseBelief or None, got {type(belief).__name__}")
    for name in percepts:
        if name not in SLOTS:
            raise KeyError(f"unknown observation slot {name!r}; choose from {SLOTS}")
    obs = np.zeros(OBS_SIZE, dtype=np.float32)
    n = len(SLOT_FIELDS)
    for i, slot in enumerate(SLOTS):
        p = percepts.get(slot)
        base = i * n
        if p is None:
            obs[base + 4] = MAX_AGE
            obs[base + 5] = MAX_SIGMA
            continue
        age, sigma = p.age, p.sigma
        if age != age or sigma != sigma:  # NaN (would pass the clamps below)
            raise ValueError(f"observation slot {slot!r}: percept age {age} / sigma {sigma} is NaN")
        obs[base + 0] = 1.0 if p.visible else 0.0
        obs[base + 1] = 1.0
        obs[base + 2] = min(max(p.x, -MAX_RANGE), MAX_RANGE)
        obs[base + 3] = min(max(p.y, -MAX_RANGE), MAX_RANGE)
        obs[base + 4] = min(max(age, 0.0), MAX_AGE)
        obs[base + 5] = min(sigma, MAX_SIGMA)
    base = len(SLOTS) * n
    values = (proprio.vx, proprio.vy, proprio.omega, proprio.time_left)
    if any(v != v for v in values):
        raise ValueError(f"observation proprioception has a NaN: {proprio}")
    obs[base + 0] = np.clip(proprio.vx, -MAX_SPEED, MAX_SPEED)
    obs[base + 1] = np.clip(proprio.vy, -MAX_SPEED, MAX_SPEED)
    obs[base + 2] = np.clip(proprio.omega, -MAX_OMEGA, MAX_OMEGA)
    obs[base + 3] = 1.0 if proprio.ball_sensor else 0.0
    obs[base + 4] = np.clip(proprio.time_left, 0.0, MAX_TIME)
    if proprio.target is not None:
        tx, ty = (float(v) for v in proprio.target)
        if not (math.isfinite(tx) and math.isfinite(ty)):
            raise ValueError(f"the target must be finite (x, y) metres, got {proprio.target!r}")
        obs[_TASK_BASE] = 1.0
        obs[_TASK_BASE + 1] = min(max(float(tx), -MAX_RANGE), MAX_RANGE)
        obs[_TASK_BASE + 2] = min(max(float(ty), -MAX_RANGE), MAX_RANGE)
    obs[_POSE_BASE:] = pose_values(belief)
    return obs


class _SlotFields(NamedTuple):
    visible: bool
    known: bool
    x: float
    y: float
    age: float
    sigma: float


class SlotView(_SlotFields, Polar):
    """One slot read back (``SLOT_FIELDS``; robot frame, m, s), as plain Python values."""

    __slots__ = ()


class PoseView(NamedTuple):
    """The pose group read back: position (m) and heading (rad, from cos/sin) in the attack frame, their
    stds and ``known``."""

    x: float
    y: float
    theta: float
    position_sigma: float
    heading_sigma: float
    known: bool


_N = len(SLOT_FIELDS)
_SLOT_BASES = tuple((slot, i * _N) for i, slot in enumerate(SLOTS))
_PROPRIO_BASE = len(SLOTS) * _N


def decode(obs) -> tuple[dict[str, SlotView], Proprioception, PoseView]:
    """Inverse of ``encode`` for policies: (per-slot views, the proprioception, the pose group) of a
    current-layout observation (a float array or a sequence of numbers). ``ValueError`` for a wrong shape
    or a non-finite element.

    Plain Python floats throughout: policies call this every step, and numpy calls on single numbers cost
    microseconds each (the scripted policies' whole step is tens of microseconds)."""
    if not (isinstance(obs, np.ndarray) and obs.dtype.kind == "f"):
        obs = np.asarray(obs, dtype=np.float64)
    if obs.shape != (OBS_SIZE,):
        raise ValueError(f"observation must have shape ({OBS_SIZE},), got {obs.shape}")
    v = obs.tolist()
    if not math.isfinite(sum(v)) and not all(map(math.isfinite, v)):  # the sum is the cheap test
        raise ValueError("observation contains non-finite values")
    slots = {slot: SlotView(v[b] > 0.5, v[b + 1] > 0.5, v[b + 2], v[b + 3], v[b + 4], v[b + 5])
             for slot, b in _SLOT_BASES}
    p, t, q = _PROPRIO_BASE, _TASK_BASE, _POSE_BASE
    proprio = Proprioception(v[p], v[p + 1], v[p + 2], v[p + 3] > 0.5, v[p + 4],
                             (v[t + 1], v[t + 2]) if v[t] > 0.5 else None)
    pose = PoseView(v[q], v[q + 1], math.atan2(v[q + 3], v[q + 2]), v[q + 4], v[q + 5], v[q + 6] > 0.5)
    return slots, proprio, pose


def decode_pose(obs) -> PoseView:
    """The pose group of a current-layout observation (``decode``'s third part)."""
    return decode(obs)[2]
