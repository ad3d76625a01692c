"""Observation modes (HighwayEnv style): small classes that own their space and build observations.

``OBS_MODES`` maps a mode name to ``"module:Class"``; the class is imported only when the mode is used.
Each class has ``__init__(env, **options)``, ``space() -> gym.Space``, ``reset()`` (called at the end of
``env.reset``, after the task placed everything) and ``observe()`` (a fresh array each call).
"""

from __future__ import annotations

import importlib
import math

import numpy as np
from gymnasium import spaces

from perception import observation as layout
from perception.memory import MemoryConfig, OdometryMemory
from perception.pose_belief import PoseBelief
from ssl_blackout_env.pose_source import PoseSource

OBS_MODES: dict[str, str] = {
    "state": "ssl_blackout_env.obs_modes:StateObservation",
    "camera": "ssl_blackout_env.camera_obs:CameraObservation",
    "perception": "ssl_blackout_env.perception_obs:PerceptionObservation",
}


def load_obs_mode(name: str) -> type:
    """The observation class registered as ``name``; a clear ``ValueError`` when unknown or not installed."""
    if not isinstance(name, str) or name not in OBS_MODES:
        raise ValueError(f"unknown obs_mode {name!r}; choose one of {sorted(OBS_MODES)}")
    module_name, _, class_name = OBS_MODES[name].partition(":")
    try:
        module = importlib.import_module(module_name)
    except ModuleNotFoundError as exc:
        if exc.name == module_name:
            raise ValueError(f"obs_mode {name!r} needs the module {module_name}, which is not available") from None
        raise
    try:
        return getattr(module, class_name)
    except AttributeError:
        raise ValueError(f"obs_mode {name!r}: module {module_name} has no class {class_name}") from None


def observation_box() -> spaces.Box:
    """The Box of the shared observation layout (``perception.observation``)."""
    low, high = layout.bounds()
    return spaces.Box(low=low, high=high, shape=(layout.OBS_SIZE,), dtype=np.float32)


_N_FIELDS = len(layout.SLOT_FIELDS)
_UNKNOWN = [0.0, 0.0, 0.0, 0.0, layout.MAX_AGE, layout.MAX_SIGMA]

class StateObservation:
    """Ideal sensor -> odometry memory -> observation vector (``perception.observation.encode``).

    The ideal sensor's visible slots replace the memory; the others are carried by the env's noisy
    odometry (``env.last_odometry``) with growing uncertainty, exactly as ``perception.memory.OdometryMemory``
    does. The default implementation is a float-only copy of ``OdometryMemory.update`` + ``encode`` for
    speed; ``reference=True`` runs those functions themselves (a test checks both agree).

    The pose group comes from a ``PoseSource``; ``belief``, ``localiser`` and ``landmarks`` (the frame's
    ``FrameLandmarks`` the localiser got) keep the latest, for drawing (None where there is none).

    Options: ``memory`` (a ``MemoryConfig``), ``reference`` (bool), ``pose`` (``POSE_SOURCES``: default
    ``"localiser"``; ``"truth"`` is an oracle for ablations).
    """

    def __init__(self, env, memory: MemoryConfig | None = None, reference: bool = False,
                 pose: str = "localiser") -> None:
        if memory is not None and not isinstance(memory, MemoryConfig):
            raise ValueError(f"StateObservation memory must be a MemoryConfig, got {type(memory).__name__}")
        self.env = env
        self._env = env.unwrapped
        self.config = memory or MemoryConfig()
        self.reference = bool(reference)
        self._space = observation_box()
        self._low, self._high = layout.bounds()
        self._ref = OdometryMemory(self.config)
        self._mem: dict[str, tuple[float, float, float, float, float, float, bool]] = {}
        self._updated_at = -1
        self.pose = PoseSource(env, pose)
        self.localiser = self.pose.localiser
        self.belief: PoseBelief | None = None
        self.landmarks = None

    def space(self) -> spaces.Box:
        return self._space

    def reset(self) -> None:
        self._ref.reset()
        self._mem = {}
        self._updated_at = -1
        self._update(first=True)

    def _update(self, first: bool = False) -> None:
        env = self._env
        if env.step_count == self._updated_at:
            return
        self._updated_at = env.step_count
        if first:
            self.pose.reset()
        else:
            self.pose.update()
        self.belief, self.landmarks = self.pose.belief, self.pose.landmarks
        if self.reference:
            from perception.memory import OdometryDelta

            odom = OdometryDelta() if first else env.last_odometry
            self._items = self._ref.update(env.ideal_percepts(), odom, 0.0 if first else env.dt)
            return
        dx, dy, dth = (0.0, 0.0, 0.0) if first else env.odometry_floats
        dt = 0.0 if first else env.dt
        measured = env.sensor.slots
        travel = math.hypot(dx, dy)
        c, s = math.cos(dth), math.sin(dth)
        drift = self.config.drift_per_metre
        walk2 = self.config.random_walk ** 2 * dt
        old_mem = self._mem
        mem = {}
        for slot in layout.SLOTS:
            m = measured.get(slot)
            if m is not None:
                mem[slot] = (m[0], m[1], m[2], m[3], m[4], 0.0, True)
                continue
            old = old_mem.get(slot)
            if old is None:
                continue
            x, y, a, b, d, age, _ = old
            grow = (drift * (travel + abs(dth) * math.hypot(x, y))) ** 2 + walk2
            px, py = x - dx, y - dy
            cc, ss, cs = c * c, s * s, c * s
            mem[slot] = (
                c * px + s * py,
                -s * px + c * py,
                cc * a + 2 * cs * b + ss * d + grow,
                cs * (d - a) + (cc - ss) * b,
                ss * a - 2 * cs * b + cc * d + grow,
                age + dt,
                False,
            )
        self._mem = mem

    def observe(self) -> np.ndarray:
        self._update()
        env = self._env
        if self.reference:
            return layout.encode(self._items, env.proprioception(), self.pose.belief)
        values: list[float] = []
        for slot in layout.SLOTS:
            item = self._mem.get(slot)
            if item is None:
                values += _UNKNOWN
                continue
            x, y, a, b, d, age, visible = item
            half = 0.5 * (a - d)
            lam = 0.5 * (a + d) + math.sqrt(half * half + b * b)
            values += (1.0 if visible else 0.0, 1.0, x, y, age, math.sqrt(lam) if lam > 0.0 else 0.0)
        vx, vy, om, sensor, left = env.proprio_floats
        values += (vx, vy, om, 1.0 if sensor else 0.0, left)
        target = env.target_obs
        values += (0.0, 0.0, 0.0) if target is None else (1.0, target[0], target[1])
        values += self.pose.values
        obs = np.array(values, dtype=np.float32)
        # encode's clipping limits are the space's bounds (exact in float32, so clipping after the cast is the same).
        np.maximum(obs, self._low, out=obs)
        np.minimum(obs, self._high, out=obs)
        return obs


__all__ = ["OBS_MODES", "load_obs_mode", "observation_box", "StateObservation"]
