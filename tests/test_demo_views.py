"""The demo's pictures: the belief (attack frame) drawn where it is on the field, line points placed by a pose,
the onboard frame's marks, and ``demo --view both`` end to end."""

from __future__ import annotations

import math

import gymnasium as gym
import numpy as np
import pytest

import ssl_blackout_env  # noqa: F401  (registers the ids)
from perception.camera import DEFAULT_CAMERA, field_to_robot
from perception.field import get_field
from perception.landmarks import FrameLandmarks, LinePoints
from perception.pose_belief import PoseBelief, PoseHypothesis
from ssl_blackout_env.demo_views import DemoViews, belief_caption, localisation_of, pose_error
from ssl_blackout_env.render_overlay import LINE_POINT_COLOR, draw_pixels, floor_pixels
from ssl_blackout_env.render_topdown import (
    BELIEF_COLOR,
    BELIEF_LOST_COLOR,
    PARTICLE_COLOR,
    TopDownRenderer,
    attack_to_field,
    draw_belief,
    draw_points,
    ellipse_axes,
    robot_points_to_field,
)

COV = np.diag([0.01, 0.0025, 0.01])


@pytest.fixture(scope="module")
def renderer():
    return TopDownRenderer(get_field("division_b"), DEFAULT_CAMERA)


def blank(r: TopDownRenderer) -> np.ndarray:
    return np.zeros((r.height, r.width, 3), np.uint8)


def pixel(r: TopDownRenderer, xy) -> tuple[int, int]:
    u, v = (r.to_px(np.asarray(xy, float)) >> 4).tolist()
    return v, u


def color_near(img, rc, color, radius=14) -> bool:
    v, u = rc
    patch = img[max(v - radius, 0):v + radius + 1, max(u - radius, 0):u + radius + 1].reshape(-1, 3)
    return bool(np.any(np.all(patch == np.array(color, np.uint8), axis=1)))


def test_attack_frame_to_field_frame():
    assert np.allclose(attack_to_field((1.0, 2.0, 0.5), 1), (1.0, 2.0, 0.5))
    x, y, th = attack_to_field((1.0, 2.0, 0.5), -1)
    assert (x, y) == (-1.0, -2.0) and math.isclose(th, 0.5 - math.pi)
    # A half turn twice is the identity (the conversion is its own inverse).
    assert np.allclose(attack_to_field(attack_to_field((1.0, -2.0, 3.0), -1), -1), (1.0, -2.0, 3.0))


def test_robot_points_to_field():
    pts = robot_points_to_field([[1.0, 0.0], [0.0, 1.0]], (2.0, 1.0, math.pi / 2))
    assert np.allclose(pts, [[2.0, 2.0], [1.0, 1.0]])


def test_ellipse_axes_two_sigma():
    a, b, angle = ellipse_axes(np.diag([0.04, 0.01]))
    assert (a, b) == pytest.approx((0.4, 0.2)) and math.isclose(math.sin(angle), 0.0, abs_tol=1e-9)
    c, s = math.cos(0.6), math.sin(0.6)
    rot = np.array([[c, -s], [s, c]])
    a, b, angle = ellipse_axes(rot @ np.diag([0.04, 0.01]) @ rot.T)
    assert (a, b) == pytest.approx((0.4, 0.2)) and math.isclose(math.tan(angle), math.tan(0.6))


@pytest.mark.parametrize("side", [1, -1])
def test_belief_drawn_at_its_field_position(renderer, side):
    best = PoseHypothesis(2.0, 1.0, 0.3, COV, 0.8)
    other = PoseHypothesis(-2.0, -1.0, 0.3 + math.pi, COV, 0.2)
    img = draw_belief(renderer, blank(renderer), PoseBelief((best, other), known=True), side)
    # The best hypothesis's ellipse (2 sigma: 0.2 m x 0.1 m) around its field position.
    at = pixel(renderer, (side * 2.0, side * 1.0))
    assert color_near(img, at, BELIEF_COLOR)
    assert not color_near(img, pixel(renderer, (-side * 2.0, -side * 1.0)), BELIEF_COLOR)
    # The other hypothesis faint (blended) at the mirrored spot: drawn, but not in the best one's colour.
    mirror = pixel(renderer, (-side * 2.0, -side * 1.0))
    v, u = mirror
    assert img[v - 14:v + 15, u - 14:u + 15].any()


def test_unknown_belief_other_colour_and_no_belief_draws_nothing(renderer):
    img = draw_belief(renderer, blank(renderer), PoseBelief((PoseHypothesis(0.5, 0.5, 0.0, COV),), known=False), 1)
    at = pixel(renderer, (0.5, 0.5))
    assert color_near(img, at, BELIEF_LOST_COLOR) and not color_near(img, at, BELIEF_COLOR)
    assert not draw_belief(renderer, blank(renderer), None, 1).any()
    assert not draw_belief(renderer, blank(renderer), PoseBelief(), 1).any()


def test_particles_drawn_in_the_field_frame(renderer):
    poses = np.array([[3.0, -2.0, 0.0], [-1.0, 1.5, 1.0]])
    img = draw_belief(renderer, blank(renderer), None, -1, (poses, np.array([0.5, 0.5])))
    for x, y, _ in poses:
        v, u = pixel(renderer, (-x, -y))
        assert tuple(img[v, u]) == PARTICLE_COLOR
    with pytest.raises(ValueError, match="2 poses but 3 weights"):
        draw_belief(renderer, blank(renderer), None, 1, (poses, np.ones(3) / 3))


def test_line_points_placed_by_a_pose(renderer):
    img = draw_points(renderer, blank(renderer), robot_points_to_field([[1.0, 0.0]], (0.0, 2.0, -math.pi / 2)),
                      (1, 2, 3))
    assert color_near(img, pixel(renderer, (0.0, 1.0)), (1, 2, 3), radius=1)


def test_pose_error_and_caption():
    belief = PoseBelief((PoseHypothesis(1.0, 0.0, 0.1, COV),), known=True)
    dist, deg = pose_error(belief, (-1.0, 0.3, 0.1 + math.pi), -1)
    assert dist == pytest.approx(0.3) and deg == pytest.approx(0.0, abs=1e-9)
    assert "known, 1 hyp." in belief_caption(belief, (-1.0, 0.3, 0.1 + math.pi), -1)
    assert "no localiser" in belief_caption(None, (0, 0, 0), 1)
    assert pose_error(PoseBelief(), (0, 0, 0), 1) is None


def test_floor_points_projected_into_the_frame():
    xy = np.array([[1.0, 0.0], [2.0, 0.3], [-1.0, 0.0]])  # the last one is behind the camera
    uv = floor_pixels(DEFAULT_CAMERA, xy)
    assert uv.shape == (2, 2)
    assert np.allclose(DEFAULT_CAMERA.pixel_to_floor(uv), xy[:2], atol=1e-6)
    img = draw_pixels(np.zeros((DEFAULT_CAMERA.height, DEFAULT_CAMERA.width, 3), np.uint8), uv)
    u, v = np.round(uv[0]).astype(int)
    assert tuple(img[v, u]) == LINE_POINT_COLOR


class FakeLocaliser:
    def __init__(self, pose) -> None:
        self.particles = (np.tile(pose, (5, 1)), np.full(5, 0.2))


def test_demo_views_draw_what_the_observation_mode_exposes():
    env = gym.make("SSLBlackout/ScoreEmptyGoal-v0", render_mode="rgb_array")
    try:
        env.reset(seed=2)
        u = env.unwrapped
        obs_type = u.observation_type
        views = DemoViews(env, "both")
        top = views.topdown_view()
        both = views.frame()
        assert both.shape[0] == top.shape[0] and both.shape[1] > top.shape[1]
        truth = np.array([u.world.robot_x, u.world.robot_y, u.world.robot_theta])
        side = u.task.target_side
        attack = attack_to_field(truth, side)  # its own inverse
        pts = field_to_robot(np.array([[0.0, 0.0], [0.0, 1.0]]), truth)[:, :2]
        if localisation_of(obs_type)[0] is None:  # a mode without a localiser: give it one to draw
            obs_type.belief = PoseBelief((PoseHypothesis(*attack, COV),), known=True)
            obs_type.localiser = FakeLocaliser(attack)
            obs_type.landmarks = FrameLandmarks(LinePoints(pts, np.tile(np.eye(2) * 1e-4, (2, 1, 1))))
        top = views.topdown_view()
        belief, _, _ = localisation_of(obs_type)
        at = pixel(views.top, attack_to_field(belief.best.pose, side)[:2])
        assert color_near(top, at, BELIEF_COLOR if belief.known else BELIEF_LOST_COLOR, radius=30)
        onboard = views.onboard_view()
        assert onboard.shape == (u.camera.height, u.camera.width, 3)
    finally:
        env.close()


def test_demo_view_both_writes_the_strip(tmp_path):
    from ssl_blackout_env.demo_cli import demo

    (s,) = demo("grab_ball", str(tmp_path), fmt="png", max_steps=3, view="both")
    assert s["file"].endswith("grab_ball.png") and (tmp_path / "grab_ball.png").stat().st_size > 0
    with pytest.raises(ValueError, match="view must be one of"):
        demo("grab_ball", str(tmp_path), view="sideways")
    with pytest.raises(ValueError, match="--detector is for --obs-mode perception"):
        demo("grab_ball", str(tmp_path), detector="ground_truth")


def test_demo_view_both_in_perception_mode(tmp_path):
    from ssl_blackout_env.demo_cli import demo

    (s,) = demo("grab_ball", str(tmp_path), fmt="png", max_steps=2, view="both", obs_mode="perception",
                detector="ground_truth")
    assert (tmp_path / "grab_ball.png").stat().st_size > 0 and s["steps"] == 2


def test_perception_mode_line_points_reach_both_views():
    env = gym.make("SSLBlackout/ScoreEmptyGoal-v0", obs_mode="perception", obs_options={"model": "ground_truth"})
    try:
        env.reset(seed=0)
        env.step(np.zeros(5, np.float32))
        u = env.unwrapped
        landmarks = localisation_of(u.observation_type)[2]
        assert landmarks is not None and len(landmarks.lines) > 10  # seed 0 looks at field lines
        onboard = DemoViews(env, "onboard").onboard_view()
        assert np.all(onboard == np.array(LINE_POINT_COLOR, np.uint8), axis=2).sum() > 10
    finally:
        env.close()
