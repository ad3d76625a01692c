"""Observation mode ``"perception"``: the robot's own perception code in the loop.

Each control step the onboard camera's frame is rendered from the true scene (``OnboardRenderer``, with
optional domain randomisation drawn from the env's ``np_random``), and the same ``PerceptionPipeline`` that
runs on the robot turns it into percepts: the ONNX detector, the impossible-detection filters, ground
localisation and the tracker, fed with the env's *noisy* odometry of the step (``env.last_odometry``). The
observation is ``perception.observation.encode(tracker output, env.proprioception(), pose belief)`` -- the
same layout as the state mode. Pipeline, self-localiser and encoder are ``perception.onboard_step.OnboardStep``,
the step the robot program runs (``hardware.runner``); it also sets the rule of the first frame after a reset
(no odometry, ``dt = 0``). ``belief``, ``localiser`` and ``landmarks`` keep the latest pose belief, the
self-localiser and the frame's landmarks, for drawing (None without a localiser).

Options (``gymnasium.make(..., obs_mode="perception", obs_options={...})`` or however the env passes them):

- ``model``: path of the ONNX detector (default ``models/detector.onnx``), or ``"ground_truth"`` to skip the
  network and use the renderer's ground-truth boxes (fast; isolates localisation and tracking);
- ``regression``: optional ground-regression file (``calibrate ground-regression``) for the localiser;
- ``domain_randomize``: randomise lighting, colours and noise of the rendered frames (default False);
- ``renderer_config``: a ``RenderConfig`` (default: the renderer's own; with ``domain_randomize`` and no
  ``randomization`` in it, the default ``DomainRandomization`` is added with its camera pose jitter scaled
  by ``pose_jitter``);
- ``pose_jitter``: scale of that per-frame camera pose jitter (default 0.5: pitch +-0.5 degrees, what
  ``scripts/fit_noise_model.py`` fits the state mode's noise to; 1 is the detector's training range);
- ``pipeline_config`` / ``tracker_config``: ``PipelineConfig`` (default: for the env's field) /
  ``TrackerConfig`` (default: its odometry drift set from the env's ``NoiseModel``, which is what the
  odometry really does, and the goal assignment radius half the field's length);
- ``threads``: onnxruntime intra-op threads (default 1: one core per env);
- ``goal_hint``: tell the tracker at reset roughly where the target goal is (default True): the true centre
  plus Gaussian noise of ``hint_sigma`` (default 0.5 m) per axis, drawn from ``env.np_random`` -- like an
  operator saying "the goal is about there". It is only used to tell the target goal from the other one
  and to pick the reading of an obliquely seen goal, never shown in the observation. False gives the
  behaviour without a hint (the first goal seen from in front becomes the target goal). The self-localiser
  starts from the same hint (``perception.self_localiser.PosePrior.from_goal_hint(hint, hint_sigma)``;
  without one from no prior), or, in MoveToPoint under the 2022 rules, from the start seed
  (``ssl_blackout_env.pose_source.start_prior``); its seed comes from ``env.pose_rng``.

``last_output`` keeps the latest ``PipelineOutput`` (detections, rejected detections, timings) and
``last_frame`` the latest rendered frame, for debugging and videos.
"""

from __future__ import annotations

import copy
from pathlib import Path
from typing import Any

import numpy as np

from perception import observation
from perception.onboard_step import OnboardStep
from perception.pipeline import PerceptionPipeline, PipelineConfig, PipelineOutput, tracker_config_for_field
from perception.tracker import Tracker, TrackerConfig
from ssl_blackout_env.pose_source import localiser_seed, make_localiser, start_prior

GROUND_TRUTH = "ground_truth"
_DETECTORS: dict[tuple[str, int | None], Any] = {}


def shared_detector(model: str | Path, threads: int | None):
    """One loaded detector per (model file, threads) in this process; envs share it (it holds no state)."""
    from perception.detector import Detector

    key = (str(Path(model).resolve()), threads)
    det = _DETECTORS.get(key)
    if det is None:
        det = Detector(model_path=model, threads=threads)
        _DETECTORS[key] = det
    return det


class _GroundTruthDetector:
    """Stands in for the network: returns the renderer's ground-truth boxes of the frame just rendered."""

    def __init__(self) -> None:
        self.boxes: list = []

    def detect(self, frame_bgr: np.ndarray) -> list:
        return [b.to_detection() for b in self.boxes]


def scaled_pose_jitter(dr, k: float):
    """``dr`` with its per-frame camera pose jitter (pitch, roll, yaw, height) multiplied by ``k``."""
    from dataclasses import replace

    return replace(dr, pitch_jitter_deg=dr.pitch_jitter_deg * k, roll_jitter_deg=dr.roll_jitter_deg * k,
                   yaw_jitter_deg=dr.yaw_jitter_deg * k, height_jitter=dr.height_jitter * k)


def tracker_config_for(noise) -> TrackerConfig:
    """A ``TrackerConfig`` whose odometry drift matches the env's ``NoiseModel`` (a floor of 1 % keeps the
    filter from trusting odometry blindly when noise is off)."""
    floor = 0.01
    if not getattr(noise, "enabled", False):
        return TrackerConfig(odom_drift_per_metre=floor, odom_drift_per_radian=floor, odom_rotation_per_metre=floor)
    return TrackerConfig(
        odom_drift_per_metre=max(noise.odom_translation, floor),
        odom_drift_per_radian=max(noise.odom_rotation, floor),
        odom_rotation_per_metre=max(noise.odom_rotation_per_m, floor),
    )


class PerceptionObservation:
    """Renders the onboard frame and runs the robot's ``PerceptionPipeline`` on it (see the module docstring)."""

    def __init__(
        self,
        env,
        model: str | Path | None = None,
        regression: str | Path | None = None,
        domain_randomize: bool = False,
        renderer_config: Any = None,
        pipeline_config: PipelineConfig | None = None,
        tracker_config: TrackerConfig | None = None,
        threads: int | None = 1,
        goal_hint: bool = True,
        hint_sigma: float = 0.5,
        pose_jitter: float = 0.5,
    ) -> None:
        from dataclasses import replace

        from perception.detector import DEFAULT_MODEL
        from perception.localization import GroundLocalizer
        from ssl_blackout_env.onboard import DomainRandomization, OnboardRenderer, RenderConfig

        if not isinstance(domain_randomize, bool):
            raise ValueError(f"domain_randomize must be a bool, got {domain_randomize!r}")
        if not isinstance(goal_hint, bool):
            raise ValueError(f"goal_hint must be a bool, got {goal_hint!r}")
        if not (isinstance(hint_sigma, (int, float)) and np.isfinite(hint_sigma) and hint_sigma >= 0):
            raise ValueError(f"hint_sigma must be a finite number of metres >= 0, got {hint_sigma!r}")
        self.hint_sigma = float(hint_sigma)
        self.env = env
        camera = env.camera
        self.domain_randomize = domain_randomize
        self.goal_hint = goal_hint
        if renderer_config is not None and not isinstance(renderer_config, RenderConfig):
            raise ValueError(f"renderer_config must be a RenderConfig, got {type(renderer_config).__name__}")
        rcfg = renderer_config or RenderConfig()
        if not (isinstance(pose_jitter, (int, float)) and np.isfinite(pose_jitter) and pose_jitter >= 0):
            raise ValueError(f"pose_jitter must be a finite number >= 0, got {pose_jitter!r}")
        if domain_randomize and rcfg.randomization is None:
            rcfg = replace(rcfg, randomization=scaled_pose_jitter(DomainRandomization(), pose_jitter))
        if not domain_randomize and rcfg.randomization is not None:
            rcfg = replace(rcfg, randomization=None)
        self.renderer = OnboardRenderer(camera, rcfg)
        self._model = DEFAULT_MODEL if model is None else model
        self._threads = threads
        reg = None
        if regression is not None:
            from perception.ground_regression import load_regression

            reg = load_regression(regression)
        if model == GROUND_TRUTH:
            self._gt = _GroundTruthDetector()
            detector = self._gt
        else:
            self._gt = None
            detector = shared_detector(self._model, threads)
        if pipeline_config is not None and not isinstance(pipeline_config, PipelineConfig):
            raise ValueError(f"pipeline_config must be a PipelineConfig, got {type(pipeline_config).__name__}")
        if tracker_config is not None and not isinstance(tracker_config, TrackerConfig):
            raise ValueError(f"tracker_config must be a TrackerConfig, got {type(tracker_config).__name__}")
        cfg = pipeline_config or PipelineConfig(field=env.field, ball=env.ball_spec, robot=env.robot_spec)
        tcfg = tracker_config or tracker_config_for_field(env.field, tracker_config_for(env.noise))
        self.onboard = OnboardStep(
            PerceptionPipeline(camera, detector, GroundLocalizer(camera, regression=reg), Tracker(tcfg), config=cfg),
            localiser=make_localiser(env))
        self.localiser = self.onboard.localiser
        self.belief = None
        self.landmarks = None
        self.last_output: PipelineOutput | None = None
        self.last_frame: np.ndarray | None = None

    @property
    def pipeline(self) -> PerceptionPipeline:
        return self.onboard.pipeline

    def __getstate__(self) -> dict:
        # An onnxruntime session cannot be pickled; the unpickled copy loads the model again.
        state = self.__dict__.copy()
        if self._gt is None:
            p = self.onboard.pipeline
            state["onboard"] = onboard = copy.copy(self.onboard)
            onboard.pipeline = None
            state["_pipeline_parts"] = (p.camera, p.localizer, p.tracker, p.config)
        state["last_frame"] = None
        return state

    def __setstate__(self, state: dict) -> None:
        parts = state.pop("_pipeline_parts", None)
        self.__dict__.update(state)
        if parts is not None:
            camera, localizer, tracker, cfg = parts
            self.onboard.pipeline = PerceptionPipeline(camera, shared_detector(self._model, self._threads),
                                                       localizer, tracker, config=cfg)

    def space(self):
        from gymnasium import spaces

        low, high = observation.bounds()
        return spaces.Box(low, high, dtype=np.float32)

    def reset(self) -> None:
        """Forget the tracks (called by the env's reset, after the new start state exists)."""
        hint = None
        if self.goal_hint:
            scene = self.env.scene()
            from perception.camera import field_to_robot

            hint = field_to_robot(scene.field.goal_centre(scene.target_side), scene.ego)[:2]
            if self.hint_sigma > 0:
                hint = hint + self.env.np_random.normal(0.0, self.hint_sigma, 2)
        prior = seed = None
        if self.localiser is not None:
            rng = self.env.unwrapped.pose_rng
            prior = start_prior(self.env.unwrapped, rng, hint, self.hint_sigma, draw_hint=False)
            seed = localiser_seed(rng)
        self.onboard.reset(goal_hint=hint, prior=prior, seed=seed)
        self.last_output = None
        self.belief = self.landmarks = None

    def observe(self) -> np.ndarray:
        """Render, perceive, encode: one fresh float32 array of ``perception.observation.OBS_SIZE``."""
        env = self.env
        scene = env.scene()
        rng = env.np_random if self.domain_randomize else None
        frame, boxes = self.renderer.render(scene, rng=rng)
        if self._gt is not None:
            self._gt.boxes = list(boxes)
        self.last_frame = frame
        obs, self.last_output = self.onboard.step(frame, env.last_odometry, env.dt, env.proprioception())
        if self.localiser is not None:
            self.belief, self.landmarks = self.onboard.belief, self.onboard.landmarks
        return obs


__all__ = ["PerceptionObservation", "GROUND_TRUTH", "shared_detector", "tracker_config_for", "scaled_pose_jitter"]
