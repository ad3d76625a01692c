"""The observation vector shared by the simulator (all observation modes) and the robot. numpy only.

Layout (float32, ``OBS_SIZE`` elements): for each slot in ``SLOTS`` the fields ``SLOT_FIELDS``, then
``PROPRIO_FIELDS``. ``index(slot, field)`` gives a position; ``describe()`` the full table that the
environment's docstring reproduces.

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
"""

from __future__ import annotations

from dataclasses import dataclass
from typing import Mapping

import numpy as np

from perception.percept import Percept

SLOTS: tuple[str, ...] = ("ball", "goal_centre", "goal_post_left", "goal_post_right", "robot")
SLOT_FIELDS: tuple[str, ...] = ("visible", "known", "x", "y", "age", "sigma")
PROPRIO_FIELDS: tuple[str, ...] = ("odom_vx", "odom_vy", "odom_omega", "ball_sensor", "time_left")

MAX_RANGE = 15.0
MAX_AGE = 60.0
MAX_SIGMA = 5.0
MAX_SPEED = 10.0
MAX_OMEGA = 30.0
MAX_TIME = 600.0

OBS_SIZE = len(SLOTS) * len(SLOT_FIELDS) + len(PROPRIO_FIELDS)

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


def index(slot: str, name: str) -> int:
    """Position of ``slot``'s field ``name`` (or of a proprioceptive field when ``slot == "proprio"``)."""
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
    return rows


@dataclass(frozen=True)
class Proprioception:
    """What the robot knows of itself: odometry velocity (robot frame), break-beam, time left."""

    vx: float = 0.0
    vy: float = 0.0
    omega: float = 0.0
    ball_sensor: bool = False
    time_left: float = 0.0


def encode(percepts: Mapping[str, Percept | None], proprio: Proprioception) -> np.ndarray:
    """Build the observation vector from one percept (or None) per slot and the proprioception.

    Unknown slot names raise ``KeyError``; missing slots count as never seen; a NaN age or covariance or
    a NaN in the proprioception raises ``ValueError`` naming the field (infinities are clipped like any
    other out-of-range value). Returns a fresh array.
    """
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
    return obs


@dataclass(frozen=True)
class SlotView:
    visible: bool
    known: bool
    x: float
    y: float
    age: float
    sigma: float

    @property
    def distance(self) -> float:
        return float(np.hypot(self.x, self.y))

    @property
    def bearing(self) -> float:
        return float(np.arctan2(self.y, self.x))


def decode(obs: np.ndarray) -> tuple[dict[str, SlotView], Proprioception]:
    """Inverse of ``encode`` for policies: per-slot views and the proprioception."""
    obs = np.asarray(obs, dtype=np.float64)
    if obs.shape != (OBS_SIZE,):
        raise ValueError(f"observation must have shape ({OBS_SIZE},), got {obs.shape}")
    if not np.all(np.isfinite(obs)):
        raise ValueError("observation contains non-finite values")
    n = len(SLOT_FIELDS)
    slots = {}
    for i, slot in enumerate(SLOTS):
        v = obs[i * n : (i + 1) * n]
        slots[slot] = SlotView(bool(v[0] > 0.5), bool(v[1] > 0.5), float(v[2]), float(v[3]), float(v[4]), float(v[5]))
    b = len(SLOTS) * n
    p = obs[b:]
    return slots, Proprioception(float(p[0]), float(p[1]), float(p[2]), bool(p[3] > 0.5), float(p[4]))
