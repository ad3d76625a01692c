"""The pictures of ``ssl-blackout demo --view``: the top-down view with the self-localiser's belief, the onboard
camera frame with what perception found in it, or both side by side.

Top-down (``topdown_view``): the true scene (``TopDownRenderer``), the line points seen this frame placed on
the field by the true pose (yellow) and by the belief's best hypothesis (cyan: where they land off the lines,
the belief is off), the particles where the localiser has them (``SelfLocaliser.particles``), the other
hypotheses faint, the best one with its 2-sigma ellipse and heading (magenta when ``known``, orange when not),
and a line of text: the belief's state and its error against the truth.

Onboard (``onboard_view``):

- perception mode: the frame the pipeline processed (``PerceptionObservation.last_frame``), the detector's
  boxes (filtered ones grey, with the reason) and the field-line percept's points;
- state and camera modes: no camera frame is processed there, so the frame is rendered for the picture
  with the env's ``OnboardRenderer`` from the true scene (no domain randomisation), and what the ideal
  sensor measured is drawn on it: crosses at its object measurements, dots at its line points projected
  with the camera model. The caption says so.

Where the observation mode has no localiser (``.belief`` / ``.localiser`` / ``.landmarks`` of the
observation class, or of its ``OnboardStep``), the views say "no localiser" instead of drawing one.
"""

from __future__ import annotations

import math

import numpy as np

from ssl_blackout_env.render_topdown import (
    BELIEF_POINTS_COLOR,
    TRUE_POINTS_COLOR,
    TopDownRenderer,
    attack_to_field,
    draw_belief,
    draw_points,
    draw_text,
    robot_points_to_field,
)

VIEWS = ("topdown", "onboard", "both")


def _attr(obs_type, name: str):
    """``obs_type.<name>``, else the same attribute of its ``OnboardStep`` (perception mode), else None."""
    value = getattr(obs_type, name, None)
    if value is None:
        value = getattr(getattr(obs_type, "onboard", None), name, None)
    return value


def localisation_of(obs_type) -> tuple:
    """(belief, localiser, landmarks) of an observation mode; None for each it does not have (the belief
    also where it is the empty one of a mode without a localiser; the ``truth`` oracle's is kept)."""
    belief, localiser = _attr(obs_type, "belief"), _attr(obs_type, "localiser")
    if localiser is None and belief is not None and not belief.hypotheses:
        belief = None
    landmarks = _attr(obs_type, "landmarks")
    if landmarks is None:  # the perception pipeline's output has them too
        landmarks = getattr(getattr(obs_type, "last_output", None), "landmarks", None)
    return belief, localiser, landmarks


def _particles(localiser):
    try:
        return None if localiser is None else localiser.particles
    except AttributeError:
        return None


def pose_error(belief, true_field_pose, target_side: int) -> tuple[float, float] | None:
    """(position error m, heading error deg) of the belief's best hypothesis against the true field pose."""
    best = None if belief is None else belief.best
    if best is None:
        return None
    est = attack_to_field(best.pose, target_side)
    truth = np.asarray(true_field_pose, dtype=float)
    dth = math.atan2(math.sin(est[2] - truth[2]), math.cos(est[2] - truth[2]))
    return float(math.hypot(est[0] - truth[0], est[1] - truth[1])), abs(math.degrees(dth))


def belief_caption(belief, true_field_pose, target_side: int) -> str:
    if belief is None:
        return "belief: no localiser in this observation mode"
    if not belief.hypotheses:
        return "belief: no hypothesis"
    n = len(belief.hypotheses)
    dist, deg = pose_error(belief, true_field_pose, target_side)
    state = "known" if belief.known else "not known"
    return f"belief: {state}, {n} hyp., best off by {dist:.2f} m, {deg:.1f} deg"


class DemoViews:
    """Draws the ``view`` (one of ``VIEWS``) of an env's current step; ``frame()`` -> RGB uint8."""

    def __init__(self, env, view: str = "both") -> None:
        if view not in VIEWS:
            raise ValueError(f"view must be one of {VIEWS}, got {view!r}")
        self.env = env.unwrapped
        self.view = view
        self.top = TopDownRenderer(self.env.field, self.env.camera, self.env.sensor.fov.max_range)
        self._renderer = None

    def frame(self) -> np.ndarray:
        if self.view == "topdown":
            return self.topdown_view()
        if self.view == "onboard":
            return self.onboard_view()
        from ssl_blackout_env.video import side_by_side

        return side_by_side(self.topdown_view(), self.onboard_view())

    def topdown_view(self) -> np.ndarray:
        env = self.env
        scene = env.scene()
        img = self.top.render(scene, ball_held=env.world.ball_held)
        belief, localiser, landmarks = localisation_of(env.observation_type)
        side = scene.target_side
        if landmarks is not None and len(landmarks.lines):
            draw_points(self.top, img, robot_points_to_field(landmarks.lines.xy, scene.ego), TRUE_POINTS_COLOR)
            if belief is not None and belief.best is not None:
                best = attack_to_field(belief.best.pose, side)
                draw_points(self.top, img, robot_points_to_field(landmarks.lines.xy, best), BELIEF_POINTS_COLOR)
        draw_belief(self.top, img, belief, side, _particles(localiser))
        n_lines = 0 if landmarks is None else len(landmarks.lines)
        n_goals = 0 if landmarks is None else len(landmarks.goals)
        draw_text(img, [belief_caption(belief, scene.ego, side),
                        f"seen: {n_lines} line points, {n_goals} goal(s); yellow: by the true pose, cyan: by the belief"])
        return img

    def onboard_view(self) -> np.ndarray:
        from ssl_blackout_env.render_overlay import draw_detections, draw_marks, draw_pixels, floor_pixels

        env = self.env
        obs_type = env.observation_type
        camera = env.camera
        frame = getattr(obs_type, "last_frame", None)
        out = getattr(obs_type, "last_output", None)
        _, _, landmarks = localisation_of(obs_type)
        if frame is not None and out is not None:
            img = np.ascontiguousarray(frame[..., ::-1])
            draw_detections(img, out.detections, getattr(out, "rejected", ()))
            pixels = _line_pixels(obs_type)
            if pixels is None and landmarks is not None:
                pixels = floor_pixels(camera, landmarks.lines.xy)
            if pixels is not None:
                draw_pixels(img, pixels)
            caption = f"{env.obs_mode} mode: the processed frame, {len(out.detections)} detection(s)"
        else:
            if self._renderer is None:
                from ssl_blackout_env.onboard import OnboardRenderer

                self._renderer = OnboardRenderer(camera)
            bgr, _ = self._renderer.render(env.scene())
            img = np.ascontiguousarray(bgr[..., ::-1])
            marks = []
            for slot, p in env.ideal_percepts().items():
                z = env.ball_spec.radius if slot == "ball" else 0.0
                marks.append((slot, float(p.x), float(p.y), z))
            draw_marks(img, camera, marks)
            if landmarks is not None:
                draw_pixels(img, floor_pixels(camera, landmarks.lines.xy))
            caption = f"{env.obs_mode} mode: no frame is processed; rendered for the picture, marks = ideal sensor"
        draw_text(img, [caption])
        return img


def _line_pixels(obs_type) -> np.ndarray | None:
    """The field-line percept's pixels of the latest frame (``FieldLineDetector.last_pixels``), if the
    perception pipeline has one."""
    pipeline = getattr(obs_type, "pipeline", None)
    for name in ("field_lines", "line_detector", "lines"):
        pixels = getattr(getattr(pipeline, name, None), "last_pixels", None)
        if pixels is not None:
            return np.asarray(pixels, dtype=float).reshape(-1, 2)
    return None


__all__ = ["DemoViews", "VIEWS", "localisation_of", "pose_error", "belief_caption"]
