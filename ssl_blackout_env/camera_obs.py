"""Observation mode ``"camera"``: the onboard camera frame itself (pixels in, for end-to-end RL).

Each observation is the ego robot's view rendered by :class:`~ssl_blackout_env.onboard.OnboardRenderer`
from the true scene, with the env's camera (``env.camera``) scaled to ``resolution``. With
``include_proprio`` the observation is a ``Dict`` holding the frame and the part of the state observation
after its slots: the proprioception, the task fields and the pose group (same order, units and bounds as
the last fifteen entries of ``perception.observation``; the pose comes from the state mode's source,
``ssl_blackout_env.pose_source.PoseSource``: the self-localiser on the ideal sensor's landmarks, or the oracle).

=========  ====================================  ==========================================================
key        space                                 meaning
=========  ====================================  ==========================================================
image      ``Box(0, 255, (H, W, 3), uint8)``     onboard frame, RGB by default (``channel_order="bgr"``
                                                 gives OpenCV's order, as a real camera's frames come)
proprio    ``Box((15,), float32)``               odom_vx, odom_vy (m/s, robot frame), odom_omega (rad/s),
                                                 ball_sensor (0/1), time_left (s), target_given (0/1),
                                                 target_x, target_y (m, attack frame), pose x, y (m),
                                                 cos/sin heading, position_sigma (m), heading_sigma (rad),
                                                 known (0/1) (attack frame)
=========  ====================================  ==========================================================

Without ``include_proprio`` the observation is the ``image`` Box alone.

Options (``obs_options`` of the env), validated by :class:`CameraObsConfig`: ``resolution`` (width, height)
in pixels, default (160, 120); ``randomize`` (domain randomisation drawn from ``env.np_random``, default
False); ``include_proprio`` (default False); ``supersample`` (render at k times the resolution and
area-average; default 2, so thin far lines stay visible at 160x120 instead of flickering);
``channel_order`` (``"rgb"`` or ``"bgr"``); ``pose`` (``"localiser"``, the default, or ``"truth"``, the
oracle for ablations; see ``ssl_blackout_env.pose_source.POSE_SOURCES``); ``render_config`` (a ``RenderConfig`` for the look; its
``randomization`` is replaced according to ``randomize``, its ``supersample`` by ``supersample``).
"""

from __future__ import annotations

from dataclasses import dataclass, fields, replace

import numpy as np
from gymnasium import spaces

from perception import observation as layout
from ssl_blackout_env.pose_source import POSE_SOURCES, PoseSource
from ssl_blackout_env.onboard import DomainRandomization, OnboardRenderer, RenderConfig

_N_PROPRIO = len(layout.PROPRIO_FIELDS) + len(layout.TASK_FIELDS) + len(layout.POSE_FIELDS)


@dataclass(frozen=True)
class CameraObsConfig:
    """Options of the camera observation mode (see the module docstring)."""

    resolution: tuple[int, int] = (160, 120)
    randomize: bool = False
    include_proprio: bool = False
    supersample: int = 2
    channel_order: str = "rgb"
    pose: str = "localiser"
    render_config: RenderConfig | None = None

    def __post_init__(self) -> None:
        res = tuple(self.resolution) if isinstance(self.resolution, (tuple, list)) else None
        if (
            res is None
            or len(res) != 2
            or not all(isinstance(v, (int, np.integer)) and not isinstance(v, bool) and 8 <= v <= 4096 for v in res)
        ):
            raise ValueError(f"camera obs resolution must be (width, height), integers in [8, 4096], got {self.resolution!r}")
        object.__setattr__(self, "resolution", (int(res[0]), int(res[1])))
        for name in ("randomize", "include_proprio"):
            if not isinstance(getattr(self, name), bool):
                raise ValueError(f"camera obs {name} must be a bool, got {getattr(self, name)!r}")
        if not (isinstance(self.supersample, int) and not isinstance(self.supersample, bool) and 1 <= self.supersample <= 8):
            raise ValueError(f"camera obs supersample must be an integer in [1, 8], got {self.supersample!r}")
        if self.channel_order not in ("rgb", "bgr"):
            raise ValueError(f"camera obs channel_order must be 'rgb' or 'bgr', got {self.channel_order!r}")
        if self.pose not in POSE_SOURCES:
            raise ValueError(f"camera obs pose must be one of {POSE_SOURCES}, got {self.pose!r}")
        if self.render_config is not None and not isinstance(self.render_config, RenderConfig):
            raise ValueError(f"camera obs render_config must be a RenderConfig, got {type(self.render_config).__name__}")


class CameraObservation:
    """The onboard frame (optionally with proprioception) as the observation; see the module docstring."""

    def __init__(self, env, **options) -> None:
        names = {f.name for f in fields(CameraObsConfig)}
        unknown = sorted(set(options) - names)
        if unknown:
            raise ValueError(f"unknown camera obs option(s) {unknown}; choose from {sorted(names)}")
        self.config = CameraObsConfig(**options)
        self.env = env
        cfg = self.config
        rcfg = cfg.render_config or RenderConfig()
        randomization = (rcfg.randomization or DomainRandomization()) if cfg.randomize else None
        rcfg = replace(rcfg, randomization=randomization, supersample=cfg.supersample)
        width, height = cfg.resolution
        self.camera = env.unwrapped.camera.scaled(width, height)
        self.renderer = OnboardRenderer(self.camera, rcfg)
        image = spaces.Box(low=0, high=255, shape=(height, width, 3), dtype=np.uint8)
        if cfg.include_proprio:
            low, high = layout.bounds()
            proprio = spaces.Box(low=low[-_N_PROPRIO:], high=high[-_N_PROPRIO:], shape=(_N_PROPRIO,), dtype=np.float32)
            self._space: spaces.Space = spaces.Dict({"image": image, "proprio": proprio})
        else:
            self._space = image
        self.last_boxes: list = []
        self.pose = PoseSource(env, cfg.pose)
        self.localiser = self.pose.localiser
        self.belief = self.landmarks = None
        self._pose_step = -1

    def space(self) -> spaces.Space:
        return self._space

    def reset(self) -> None:
        self.last_boxes = []
        self.pose.reset()
        self.belief, self.landmarks = self.pose.belief, self.pose.landmarks
        self._pose_step = self.env.unwrapped.step_count

    def observe(self):
        env = self.env.unwrapped
        if env.step_count != self._pose_step:
            self._pose_step = env.step_count
            self.pose.update()
            self.belief, self.landmarks = self.pose.belief, self.pose.landmarks
        rng = env.np_random if self.config.randomize else None
        frame, self.last_boxes = self.renderer.render(env.scene(), rng)
        if self.config.channel_order == "rgb":
            frame = np.ascontiguousarray(frame[..., ::-1])
        if not self.config.include_proprio:
            return frame
        proprio = layout.encode({}, env.proprioception(), self.pose.belief)[-_N_PROPRIO:].copy()
        return {"image": frame, "proprio": proprio}


__all__ = ["CameraObservation", "CameraObsConfig"]
