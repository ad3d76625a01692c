"""Onboard renderer: geometry of the ball and its box, occlusion, determinism, clipping."""

from __future__ import annotations

import math
from dataclasses import replace

import cv2
import numpy as np
import pytest

from perception.camera import DEFAULT_CAMERA, CameraModel
from perception.detection import Detection
from perception.field import BALL
from perception.percept import ObjectClass
from ssl_blackout_env.onboard import DomainRandomization, GroundTruthBox, OnboardRenderer, RenderConfig
from ssl_blackout_env.scene import Scene

R = BALL.radius
DIST = np.array([-0.30, 0.10, 0.001, -0.001, -0.015])


@pytest.fixture(scope="module")
def renderer() -> OnboardRenderer:
    return OnboardRenderer(DEFAULT_CAMERA)


def _scene(ball_xy, robots=(), ego=(0.0, 0.0, 0.0), z=R) -> Scene:
    return Scene(ego=np.array(ego, dtype=float), ball=np.array([ball_xy[0], ball_xy[1], z]), robots=tuple(np.array(r, dtype=float) for r in robots))


def _orange(frame: np.ndarray, scene: Scene | None = None, renderer: OnboardRenderer | None = None) -> np.ndarray:
    """Orange pixels; with ``scene``, only those that change when the ball is taken out of the scene
    (the background has reddish clutter)."""
    b, g, r = (frame[..., i].astype(int) for i in range(3))
    mask = (r > g + 35) & (r > b + 60) & (r > 80)
    if scene is not None:
        ego = np.asarray(scene.ego, dtype=float)
        away = ego[:2] - 1.0 * np.array([math.cos(ego[2]), math.sin(ego[2])])  # behind the camera
        empty, _ = renderer.render(replace(scene, ball=np.array([away[0], away[1], R])))
        mask &= (frame != empty).any(axis=2)
    return mask


def _ball_box(boxes: list[GroundTruthBox]) -> GroundTruthBox | None:
    found = [b for b in boxes if b.cls == ObjectClass.BALL]
    assert len(found) <= 1
    return found[0] if found else None


def _silhouette_box(cam: CameraModel, centre_robot: np.ndarray, n: int = 400) -> np.ndarray:
    """Independent reference: project a dense sampling of the sphere's surface with cv2.projectPoints."""
    th, ph = np.meshgrid(np.linspace(0, math.pi, n), np.linspace(0, 2 * math.pi, 2 * n))
    pts = centre_robot + R * np.stack([np.sin(th) * np.cos(ph), np.sin(th) * np.sin(ph), np.cos(th)], axis=-1).reshape(-1, 3)
    rvec, tvec = cam.rvec_tvec()
    uv, _ = cv2.projectPoints(pts, rvec, tvec, cam.K, cam.dist)
    uv = uv[:, 0]
    inside = (uv[:, 0] >= -0.5) & (uv[:, 0] <= cam.width - 0.5) & (uv[:, 1] >= -0.5) & (uv[:, 1] <= cam.height - 0.5)
    uv = uv[inside]  # the box of the silhouette's part inside the image
    return np.array([*uv.min(axis=0), *uv.max(axis=0)])


BALL_AT_1M = [(1.0, 0.0), (0.94, 0.34), (0.96, -0.28), (0.90, 0.20)]


@pytest.mark.parametrize("xy", BALL_AT_1M)
def test_ball_appears_at_its_projection(renderer, xy):
    scene = _scene(xy)
    frame, boxes = renderer.render(scene)
    assert frame.shape == (480, 640, 3) and frame.dtype == np.uint8
    mask = _orange(frame, scene, renderer)
    assert mask.sum() > 300  # about pi * 14^2 px at 1 m
    vv, uu = np.nonzero(mask)
    centroid = np.array([uu.mean(), vv.mean()])
    expected = DEFAULT_CAMERA.project(np.array([xy[0], xy[1], R]))
    assert np.linalg.norm(centroid - expected) < 1.0
    box = _ball_box(boxes)
    assert box is not None and box.visible_fraction > 0.97
    assert box.position_robot == pytest.approx(xy, abs=1e-12)
    assert box.distance == pytest.approx(math.hypot(*xy), abs=1e-12)


@pytest.mark.parametrize("xy", [(1.0, 0.0), (0.5, 0.15), (2.0, -0.6), (0.35, -0.05)])
def test_ball_box_is_the_projected_sphere_silhouette(renderer, xy):
    scene = _scene(xy)
    frame, boxes = renderer.render(scene)
    box = np.array(_ball_box(boxes).box)
    ref = _silhouette_box(DEFAULT_CAMERA, np.array([xy[0], xy[1], R]))
    np.testing.assert_allclose(box, ref, atol=0.05)
    # and the drawn pixels fill that box
    vv, uu = np.nonzero(_orange(frame, scene, renderer))
    drawn = np.array([uu.min(), vv.min(), uu.max(), vv.max()])
    np.testing.assert_allclose(drawn, box, atol=1.5)  # edge pixels are blended with the carpet


def test_ball_box_with_lens_distortion():
    cam = CameraModel(dist=DIST)
    r = OnboardRenderer(cam)
    for xy in [(0.8, 0.35), (1.0, 0.0), (0.8, -0.3), (0.5, 0.2)]:
        scene = _scene(xy)
        frame, boxes = r.render(scene)
        box = np.array(_ball_box(boxes).box)
        np.testing.assert_allclose(box, _silhouette_box(cam, np.array([xy[0], xy[1], R])), atol=0.1)
        if box[0] < 0 or box[2] > cam.width - 1:
            continue
        vv, uu = np.nonzero(_orange(frame, scene, r))
        centroid = np.array([uu.mean(), vv.mean()])
        assert np.linalg.norm(centroid - cam.project(np.array([xy[0], xy[1], R]))) < 1.0
    assert OnboardRenderer(cam, RenderConfig(distortion=False)).render(_scene((1.0, 0.3)))[0].shape == (480, 640, 3)


def test_robot_between_camera_and_ball_hides_it(renderer):
    ball = (1.6, 0.0)
    _, free = renderer.render(_scene(ball))
    assert _ball_box(free).visible_fraction > 0.97
    hidden_scene = _scene(ball, robots=[(0.8, 0.0, 0.3)])
    hidden_frame, hidden = renderer.render(hidden_scene)
    assert _ball_box(hidden) is None
    assert not _orange(hidden_frame, hidden_scene, renderer).any()
    robot = [b for b in hidden if b.cls == ObjectClass.ROBOT]
    assert len(robot) == 1 and robot[0].visible_fraction > 0.97
    # half behind the robot's edge: part of the ball shows and the fraction drops
    part_scene = _scene(ball, robots=[(0.8, 0.09, 0.0)])
    part_frame, part = renderer.render(part_scene)
    b = _ball_box(part)
    assert b is not None and 0.05 < b.visible_fraction < 0.9
    full_pixels = _orange(renderer.render(_scene(ball))[0], _scene(ball), renderer).sum()
    part_pixels = _orange(part_frame, part_scene, renderer).sum()
    assert 0 < part_pixels < full_pixels
    assert b.visible_fraction == pytest.approx(part_pixels / full_pixels, abs=0.15)


def test_ball_in_front_of_robot_is_drawn_over_it(renderer):
    frame, boxes = renderer.render(_scene((1.1, 0.0), robots=[(1.3, 0.0, 2.0)]))
    assert _ball_box(boxes).visible_fraction > 0.97
    robot = [b for b in boxes if b.cls == ObjectClass.ROBOT][0]
    assert robot.visible_fraction < 0.99
    assert robot.box[0] < _ball_box(boxes).box[0] and robot.box[2] > _ball_box(boxes).box[2]


def test_ball_inside_the_goal_is_seen_and_behind_the_back_wall_is_not(renderer):
    # seen obliquely from the field: the goal's back wall is behind the ball
    ego = (3.7, -0.7, math.atan2(0.7, 0.9))
    _, boxes = renderer.render(_scene((4.6, 0.0), ego=ego))
    assert _ball_box(boxes).visible_fraction > 0.95
    assert any(b.cls == ObjectClass.GOAL for b in boxes)
    # behind the back wall (x = 4.5 + 0.18 + 0.02) the 0.16 m wall hides the ball
    _, boxes = renderer.render(_scene((4.73, 0.0), ego=(3.5, 0.0, 0.0)))
    assert _ball_box(boxes) is None


def test_boxes_are_clipped_to_the_image(renderer):
    cam = DEFAULT_CAMERA
    # a ball straddling the left image border at 0.6 m
    left_edge = cam.pixel_to_plane(np.array([[0.0, 330.0]]), R)[0]
    frame, boxes = renderer.render(_scene((left_edge[0], left_edge[1])))
    b = _ball_box(boxes)
    assert b.box[0] == pytest.approx(-0.5)
    assert 0.3 < b.visible_fraction < 0.7
    for scene in (_scene(tuple(left_edge[:2])), _scene((1.0, 0.0), ego=(2.0, 0.5, 0.4), robots=[(3.0, 0.2, 0), (2.6, 1.1, 1)])):
        for box in renderer.render(scene)[1]:
            x0, y0, x1, y1 = box.box
            assert -0.5 <= x0 <= x1 <= cam.width - 0.5 and -0.5 <= y0 <= y1 <= cam.height - 0.5
            assert 0.0 < box.visible_fraction <= 1.0


def test_goal_and_robot_boxes(renderer):
    _, boxes = renderer.render(_scene((1.0, 0.5), ego=(2.0, 0.0, 0.0), robots=[(3.2, -0.4, 1.0)]))
    goals = [b for b in boxes if b.cls == ObjectClass.GOAL]
    assert len(goals) == 1
    g = goals[0]
    assert g.position_robot == pytest.approx((2.5, 0.0), abs=1e-9)
    # the goal, 1 m wide at 2.5 m, spans about f * 1 / 2.5 px (walls and depth add a little)
    assert 250 < g.box[2] - g.box[0] < 330
    robot = [b for b in boxes if b.cls == ObjectClass.ROBOT][0]
    assert robot.position_robot == pytest.approx((1.2, -0.4), abs=1e-9)
    d = robot.to_detection()
    assert isinstance(d, Detection) and d.score == 1.0 and d.cls == ObjectClass.ROBOT and d.box == robot.box


def test_field_lines_are_where_the_camera_projects_them(renderer):
    """The halfway line (x = 0 in the field) seen from 1 m behind it, square on: white on its projected row."""
    cam = DEFAULT_CAMERA
    frame, _ = renderer.render(_scene((-3.0, 2.0), ego=(-1.0, 0.0, 0.0)))
    u, row = cam.project(np.array([1.0, 0.3, 0.0]))
    lo = int(row) - 12
    column = frame[lo : lo + 25, int(round(u))].astype(int)
    white = np.flatnonzero((column.min(axis=1) > 180)) + lo
    assert 1 <= white.size <= 3  # 0.01 m at 1 m, seen at a grazing angle: about 1 px
    assert abs(white.mean() - row) < 1.0


def test_same_seed_same_frame_different_seed_differs():
    r = OnboardRenderer(DEFAULT_CAMERA, RenderConfig(randomization=DomainRandomization()))
    scene = _scene((1.0, 0.2), robots=[(2.0, 0.3, 0.0)])
    f1, b1 = r.render(scene, np.random.default_rng(7))
    f2, b2 = r.render(scene, np.random.default_rng(7))
    f3, _ = r.render(scene, np.random.default_rng(8))
    np.testing.assert_array_equal(f1, f2)
    assert b1 == b2
    assert np.abs(f1.astype(int) - f3.astype(int)).mean() > 2.0
    with pytest.raises(ValueError, match="rng"):
        r.render(scene)


def test_without_randomization_frames_are_deterministic(renderer):
    scene = _scene((1.0, 0.2), robots=[(2.0, 0.3, 0.0)])
    f1, _ = renderer.render(scene, np.random.default_rng(1))
    f2, _ = renderer.render(scene)
    np.testing.assert_array_equal(f1, f2)


def test_small_resolution_and_supersampling():
    small = DEFAULT_CAMERA.scaled(160, 120)
    for cfg in (RenderConfig(), RenderConfig(supersample=4)):
        frame, boxes = OnboardRenderer(small, cfg).render(_scene((0.8, 0.1)))
        assert frame.shape == (120, 160, 3)
        box = np.array(_ball_box(boxes).box)
        np.testing.assert_allclose(box, _silhouette_box(small, np.array([0.8, 0.1, R])), atol=0.05)


def test_goal_styles_differ():
    scene = _scene((1.0, 0.0), ego=(3.2, 1.2, -0.6))
    white, _ = OnboardRenderer(DEFAULT_CAMERA).render(scene)
    black, _ = OnboardRenderer(DEFAULT_CAMERA, RenderConfig(goal_style="white_inside_black_outside")).render(scene)
    assert (white.astype(int) - black.astype(int)).any()


def test_bad_configuration_is_refused():
    with pytest.raises(ValueError, match="goal_style"):
        RenderConfig(goal_style="pink")
    with pytest.raises(ValueError, match="supersample"):
        RenderConfig(supersample=0)
    with pytest.raises(ValueError, match="carpet_color"):
        RenderConfig(carpet_color=(0, 300, 0))
    with pytest.raises(ValueError, match="noise_sigma"):
        DomainRandomization(noise_sigma=(5.0, 1.0))
    with pytest.raises(ValueError, match="blur_probability"):
        DomainRandomization(blur_probability=1.5)
    with pytest.raises(ValueError, match="scene.ball"):
        OnboardRenderer(DEFAULT_CAMERA).render(Scene(ego=np.zeros(3), ball=np.array([np.nan, 0, 0])))
    with pytest.raises(TypeError):
        OnboardRenderer("camera.yaml")


def test_random_scenes_give_valid_frames_and_boxes():
    """Robots anywhere, also hugging the camera (faces cut by the near plane), with distortion and
    randomisation: frames have the right shape and every box is inside the image."""
    rng = np.random.default_rng(0)
    renderers = [
        OnboardRenderer(DEFAULT_CAMERA),
        OnboardRenderer(CameraModel(dist=DIST), RenderConfig(randomization=DomainRandomization())),
    ]
    scenes = []
    for _ in range(25):
        ego = np.array([rng.uniform(-4.5, 4.5), rng.uniform(-3, 3), rng.uniform(-math.pi, math.pi)])
        robots = [ego + np.array([*rng.uniform(-3, 3, 2), rng.uniform(-3, 3)]) for _ in range(6)]
        scenes.append(Scene(ego=ego, ball=np.array([*(ego[:2] + rng.uniform(-2, 2, 2)), R]), robots=tuple(robots)))
    for dy in (-0.15, -0.05, 0.0, 0.08, 0.2):
        scenes.append(_scene((0.6, 0.0), robots=[(0.19, dy, 0.4)]))
    for scene in scenes:
        for r in renderers:
            frame, boxes = r.render(scene, rng)
            assert frame.shape == (480, 640, 3) and frame.dtype == np.uint8
            for b in boxes:
                x0, y0, x1, y1 = b.box
                assert -0.5 <= x0 <= x1 <= 639.5 and -0.5 <= y0 <= y1 <= 479.5
                assert 0.0 < b.visible_fraction <= 1.0


def test_ball_out_of_play_is_not_drawn(renderer):
    scene = _scene((1.0, 0.0))
    frame, boxes = renderer.render(replace(scene, ball_in_play=False))
    assert _ball_box(boxes) is None
    assert not _orange(frame, scene, renderer).any()


@pytest.mark.parametrize("dist", [None, DIST], ids=["pinhole", "distorted"])
def test_robot_box_matches_its_pixels(dist):
    """The robot's box is the extent of the pixels it changes (with and without lens distortion)."""
    cam = DEFAULT_CAMERA if dist is None else CameraModel(dist=dist)
    r = OnboardRenderer(cam)
    for pose in [(1.2, 0.2, 0.5), (0.8, -0.2, 2.0), (2.0, 0.6, -1.0)]:
        scene = _scene((-1.0, 0.0), robots=[pose])
        frame, boxes = r.render(scene)
        empty, _ = r.render(replace(scene, robots=()))
        vv, uu = np.nonzero((frame != empty).any(axis=2))
        robot = [b for b in boxes if b.cls == ObjectClass.ROBOT][0]
        assert robot.visible_fraction > 0.97
        np.testing.assert_allclose([uu.min(), vv.min(), uu.max(), vv.max()], robot.box, atol=1.0)


def test_half_field_has_one_goal_a_half_arc_and_the_wall_behind_the_halfway_line(renderer):
    from perception.field import CHALLENGE_2021

    f = CHALLENGE_2021
    # looking from the goal's defense area back across the halfway line: no goal there, the wall behind it
    scene = replace(_scene((1.5, 0.0), ego=(2.0, 0.0, math.pi)), field=f)
    frame, boxes = renderer.render(scene)
    assert not [b for b in boxes if b.cls == ObjectClass.GOAL]
    cam = DEFAULT_CAMERA
    a = math.radians(40.0)
    for point, white in (((0.5 * math.cos(a), 0.5 * math.sin(a)), True), ((-0.5 * math.cos(a), 0.5 * math.sin(a)), False)):
        # the arc on the field side only
        local = np.array([2.0 - point[0], -point[1], 0.0])  # robot frame of the ego facing -x
        u, v = cam.project(local)
        patch = frame[int(v) - 1 : int(v) + 2, int(round(u)) - 1 : int(round(u)) + 2].reshape(-1, 3)
        assert (patch.min(axis=1) > 180).any() == white
    # the boundary wall stands 0.3 m behind the halfway line: its foot projects where x = -0.3 does
    u, v = cam.project(np.array([2.3, 0.0, 0.0]))
    below = frame[int(v) + 3, int(round(u))].astype(int)
    above = frame[int(v) - 3, int(round(u))].astype(int)
    assert below[1] > below[0] + 30 and not above[1] > above[0] + 30  # carpet green below, the wall above
    # facing the goal: the one goal, at x = 3
    _, boxes = renderer.render(replace(_scene((1.5, 0.0), ego=(1.0, 0.0, 0.0)), field=f))
    goals = [b for b in boxes if b.cls == ObjectClass.GOAL]
    assert len(goals) == 1 and goals[0].position_robot == pytest.approx((2.0, 0.0), abs=1e-9)
