"""The field-line percept (perception.field_lines) on rendered frames with known poses: points on the true
lines, none on goals, robots or the ball, robust to domain randomisation; its covariances and bad input."""

from __future__ import annotations

import math
from dataclasses import replace

import numpy as np
import pytest

from perception.camera import DEFAULT_CAMERA, CameraModel, robot_to_field
from perception.field import CHALLENGE_2021, DIVISION_B
from perception.field_lines import FieldLineConfig, FieldLineDetector, nearest_on_lines
from perception.percept import ObjectClass

onboard = pytest.importorskip("ssl_blackout_env.onboard")
from ssl_blackout_env.onboard import GOAL_STYLES, DomainRandomization, OnboardRenderer, RenderConfig  # noqa: E402
from ssl_blackout_env.scene import Scene  # noqa: E402
from ssl_blackout_env.synthetic_frames import random_scene  # noqa: E402

NO_JITTER = replace(DomainRandomization(), pitch_jitter_deg=0.0, roll_jitter_deg=0.0, yaw_jitter_deg=0.0, height_jitter=0.0)
"""Colours, light, blur, noise and JPEG randomised; the camera where its calibration says (the percept cannot
know a per-frame pose jitter, which would move its floor points)."""


@pytest.fixture(scope="module")
def detector() -> FieldLineDetector:
    return FieldLineDetector(DEFAULT_CAMERA)


def errors(points, pose, field=DIVISION_B) -> np.ndarray:
    """Distance (m) of robot-frame points seen from ``pose`` to the nearest true line."""
    if not len(points):
        return np.zeros(0)
    return nearest_on_lines(field, robot_to_field(points.xy, pose)[:, :2])[1]


def within_sigma(points, pose, field=DIVISION_B) -> np.ndarray:
    """Whether each point is within 3 of its sigmas + 1 cm of a true line."""
    return errors(points, pose, field) <= 3 * points.sigma + 0.01


def scene(ego, ball=None, robots=(), field=DIVISION_B, side=1) -> Scene:
    ego = np.array(ego, dtype=float)
    if ball is None:  # behind the camera
        ball = ego[:2] - 0.5 * np.array([math.cos(ego[2]), math.sin(ego[2])])
    return Scene(ego=ego, ball=np.array([ball[0], ball[1], 0.0215]), robots=tuple(np.array(r, float) for r in robots),
                 field=field, target_side=side)


def random_frames(n: int, seed: int, randomization=None, field=DIVISION_B):
    renderer = OnboardRenderer(DEFAULT_CAMERA, RenderConfig(randomization=randomization))
    rng = np.random.default_rng(seed)
    out = []
    for _ in range(n):
        s = random_scene(rng, field)
        frame, _ = renderer.render(s, rng if randomization is not None else None)
        out.append((s, frame))
    return out


# --- points on the true lines --------------------------------------------------------------------------------


@pytest.mark.parametrize("randomization", [None, NO_JITTER], ids=["plain", "randomised"])
def test_points_lie_on_the_true_lines(detector, randomization):
    n_total, good, errs = 0, 0, []
    for s, frame in random_frames(16, seed=7, randomization=randomization):
        pts = detector.detect(frame)
        assert pts.xy.shape == (len(pts), 2) and pts.cov.shape == (len(pts), 2, 2)
        assert detector.last_pixels.shape == (len(pts), 2)
        n_total += len(pts)
        good += int(within_sigma(pts, s.ego).sum())
        errs.append(errors(pts, s.ego))
    e = np.concatenate(errs)
    assert n_total >= 300  # about 20-60 points a frame where lines are in view
    assert good >= 0.98 * n_total
    assert np.median(e) < 0.01


def test_points_of_a_known_view(detector):
    """Standing on the centre mark facing the positive goal: the centre circle (0.5 m), the centre line along x
    and, 3.5 m ahead, the defense area's front line; every point is on one of them."""
    s = scene((0.0, 0.0, 0.0))
    frame, _ = OnboardRenderer(DEFAULT_CAMERA).render(s)
    pts = detector.detect(frame)
    f = robot_to_field(pts.xy, s.ego)[:, :2]
    tol = 3 * pts.sigma + 0.01
    on_circle = np.abs(np.hypot(f[:, 0], f[:, 1]) - DIVISION_B.centre_circle_radius) < tol
    on_centre_line = np.abs(f[:, 1]) < tol
    on_defense = np.abs(f[:, 0] - (DIVISION_B.half_length - DIVISION_B.defense_depth)) < tol
    assert on_circle.sum() >= 20 and on_centre_line.sum() >= 20 and on_defense.sum() >= 3
    assert np.all(on_circle | on_centre_line | on_defense)


def test_half_field_and_distorted_camera():
    cam = CameraModel(dist=np.array([-0.30, 0.10, 0.001, -0.001, -0.015]))
    det = FieldLineDetector(cam)
    renderer = OnboardRenderer(cam, RenderConfig(randomization=NO_JITTER))
    rng = np.random.default_rng(3)
    n, good = 0, 0
    for _ in range(8):
        s = random_scene(rng, CHALLENGE_2021)
        frame, _ = renderer.render(s, rng)
        pts = det.detect(frame)
        n += len(pts)
        good += int(within_sigma(pts, s.ego, CHALLENGE_2021).sum())
    assert n >= 100 and good >= 0.97 * n


def test_domain_randomised_frames_still_give_points(detector):
    """The same scenes plain and randomised (carpet, line and wall colours, light, exposure, blur, noise,
    JPEG): every randomised frame whose plain twin shows lines gives points too."""
    rng_scene = np.random.default_rng(11)
    plain = OnboardRenderer(DEFAULT_CAMERA)
    rand = OnboardRenderer(DEFAULT_CAMERA, RenderConfig(randomization=NO_JITTER))
    rng = np.random.default_rng(12)
    counted = 0
    for _ in range(16):
        s = random_scene(rng_scene)
        a = detector.detect(plain.render(s)[0])
        if len(a) < 20:
            continue
        counted += 1
        b = detector.detect(rand.render(s, rng)[0])
        assert len(b) >= 0.3 * len(a), (len(a), len(b))
        assert within_sigma(b, s.ego).mean() >= 0.95
    assert counted >= 8


# --- not on goals, robots, the ball ---------------------------------------------------------------------------

CLOSE_UPS = [
    ((3.6, 0.2, 0.0), (4.0, 0.25), [(4.1, -0.05, 1.0)]),  # facing the goal 0.9 m away, ball and robot before it
    ((3.9, 0.9, -0.6), (4.3, 0.7), []),  # the goal's left post close, obliquely
    ((4.0, -0.3, 0.3), (4.3, -0.2), [(4.5, -0.8, 0.0)]),  # in front of the goal, a robot beside it
    ((3.0, 0.0, 0.05), (3.4, 0.05), [(3.5, -0.25, 1.0)]),
    ((1.0, 1.0, 0.4), (1.35, 1.1), [(1.5, 1.3, 0.0), (1.9, 1.0, 2.0)]),  # robots and ball mid-field
]


@pytest.mark.parametrize("style", GOAL_STYLES)
@pytest.mark.parametrize("randomization", [None, NO_JITTER], ids=["plain", "randomised"])
def test_no_points_on_goals_robots_or_the_ball(detector, style, randomization):
    renderer = OnboardRenderer(DEFAULT_CAMERA, RenderConfig(goal_style=style, randomization=randomization))
    rng = np.random.default_rng(1)
    total = 0
    for ego, ball, robots in CLOSE_UPS:
        s = scene(ego, ball, robots)
        frame, boxes = renderer.render(s, rng if randomization is not None else None)
        assert {b.cls for b in boxes} >= {ObjectClass.BALL}
        pts = detector.detect(frame)
        total += len(pts)
        ok = within_sigma(pts, s.ego)
        assert ok.all(), (ego, robot_to_field(pts.xy[~ok], s.ego), detector.last_pixels[~ok])
        # with the objects' boxes masked out (as the pipeline does) no point is inside one
        masked = detector.detect(frame, exclude=[b.box for b in boxes])
        uv = detector.last_pixels
        for b in boxes:
            x0, y0, x1, y1 = b.box
            assert not np.any((uv[:, 0] >= x0) & (uv[:, 0] <= x1) & (uv[:, 1] >= y0) & (uv[:, 1] <= y1))
        assert len(masked) <= len(pts)
    assert total >= 60


def test_the_checks_are_what_keeps_points_off_the_objects(detector):
    """With the standing-object, same-carpet and neighbour checks off, the close-ups give points off the lines
    (a goal post, a wall's foot), so the test above tests those checks, not luck."""
    loose = FieldLineDetector(DEFAULT_CAMERA, FieldLineConfig(raise_width_ratio=1e9, flank_tolerance=255.0,
                                                              min_neighbours=0))
    bad_loose = bad_strict = 0
    for style in GOAL_STYLES:
        for randomization in (None, NO_JITTER):
            renderer = OnboardRenderer(DEFAULT_CAMERA, RenderConfig(goal_style=style, randomization=randomization))
            rng = np.random.default_rng(1)
            for ego, ball, robots in CLOSE_UPS:
                s = scene(ego, ball, robots)
                frame, _ = renderer.render(s, rng if randomization is not None else None)
                bad_loose += int((~within_sigma(loose.detect(frame), s.ego)).sum())
                bad_strict += int((~within_sigma(detector.detect(frame), s.ego)).sum())
    assert bad_loose >= 3 and bad_strict == 0


def test_no_points_on_an_empty_carpet_or_walls(detector):
    """Close to the boundary wall, facing it: carpet, the dark wall and the room; only the side line."""
    renderer = OnboardRenderer(DEFAULT_CAMERA, RenderConfig(randomization=NO_JITTER))
    rng = np.random.default_rng(4)
    s = scene((1.0, 3.1, math.pi / 2))  # between the side line (y = 3) and the wall (y = 3.3)
    for _ in range(4):
        frame, _ = renderer.render(s, rng)
        pts = detector.detect(frame)
        assert len(pts) == 0 or within_sigma(pts, s.ego).all()


# --- covariances ---------------------------------------------------------------------------------------------


def test_covariance_grows_with_distance_and_along_the_line_of_sight(detector):
    s, frame = random_frames(1, seed=21)[0]
    pts = FieldLineDetector(DEFAULT_CAMERA, FieldLineConfig(min_neighbours=0)).detect(
        OnboardRenderer(DEFAULT_CAMERA).render(scene((-1.0, 0.3, 0.2)))[0])
    assert len(pts) >= 20
    d = np.hypot(pts.xy[:, 0], pts.xy[:, 1])
    near, far = pts.sigma[d < np.percentile(d, 25)], pts.sigma[d > np.percentile(d, 75)]
    assert far.min() > near.max()
    ray = pts.xy - DEFAULT_CAMERA.centre_robot[:2]
    u = ray / np.hypot(ray[:, 0], ray[:, 1])[:, None]
    radial = np.einsum("ni,nij,nj->n", u, pts.cov, u)
    lateral = np.einsum("ni,nij,nj->n", u[:, ::-1] * [1, -1], pts.cov, u[:, ::-1] * [1, -1])
    assert np.all(radial > lateral)


def test_pitch_sigma_adds_the_along_ray_variance():
    frame = OnboardRenderer(DEFAULT_CAMERA).render(scene((-1.0, 0.3, 0.2)))[0]
    a = FieldLineDetector(DEFAULT_CAMERA, FieldLineConfig(pitch_sigma=0.0)).detect(frame)
    s = 0.01
    b = FieldLineDetector(DEFAULT_CAMERA, FieldLineConfig(pitch_sigma=s)).detect(frame)
    assert np.allclose(a.xy, b.xy)
    cam = DEFAULT_CAMERA.centre_robot
    ray = a.xy - cam[:2]
    d = np.hypot(ray[:, 0], ray[:, 1])
    sr = (d * d + cam[2] ** 2) / cam[2] * s
    assert np.allclose(np.trace(b.cov, axis1=1, axis2=2) - np.trace(a.cov, axis1=1, axis2=2), sr * sr)


# --- bad input -----------------------------------------------------------------------------------------------


@pytest.mark.parametrize("frame, words", [
    (np.zeros((480, 640), np.uint8), "shape"),
    (np.zeros((480, 640, 3), np.float32), "uint8"),
    (np.zeros((240, 320, 3), np.uint8), "calibrated for 640x480"),
    ([[0, 0, 0]], "numpy"),
])
def test_bad_frames_give_one_line_errors(detector, frame, words):
    with pytest.raises(ValueError) as e:
        detector.detect(frame)
    assert words in str(e.value) and "\n" not in str(e.value)


@pytest.mark.parametrize("kw, words", [
    ({"row_step": 0}, "row_step"),
    ({"line_width": (0.05, 0.01)}, "line_width"),
    ({"contrast": -1.0}, "contrast"),
    ({"background_px": 60}, "odd"),
    ({"min_range": 5.0}, "min_range"),
])
def test_bad_config_gives_one_line_errors(kw, words):
    with pytest.raises(ValueError, match=words):
        FieldLineConfig(**kw)


def test_bad_exclude_and_camera(detector):
    frame = np.zeros((480, 640, 3), np.uint8)
    frame[..., 1] = 120
    frame[300:304] = 240  # a bright band, so there are candidate points to mask
    with pytest.raises(ValueError, match="exclude"):
        detector.detect(frame, exclude=["nonsense"])
    with pytest.raises(ValueError, match="CameraModel"):
        FieldLineDetector("camera.yaml")


# --- the scripts -----------------------------------------------------------------------------------------------

ROOT = __import__("pathlib").Path(__file__).resolve().parents[1]


def _script(name: str):
    import importlib.util

    spec = importlib.util.spec_from_file_location(name, ROOT / "scripts" / f"{name}.py")
    mod = importlib.util.module_from_spec(spec)
    spec.loader.exec_module(mod)
    return mod


def test_bench_script_runs_as_documented():
    out = _script("bench_field_lines").main(["--frames", "3", "--repeats", "1", "--sensor-steps", "20"])
    assert out["median_ms"] > 0 and out["points_per_frame"] > 0 and out["sensor_landmarks_us"] > 0
    assert out["within_3_sigma"] > 0.9


def test_fit_script_writes_a_loadable_noise_model(tmp_path):
    import json

    from ssl_blackout_env.sensor import FITTED_PATH, NoiseModel

    out = tmp_path / "nm.json"
    out.write_text(FITTED_PATH.read_text())
    res = _script("fit_line_noise").main(["--frames", "40", "--out", str(out), "--plot", str(tmp_path / "p.png")])
    data = json.loads(out.read_text())
    nm = NoiseModel.from_dict(data)
    assert nm.line_density == pytest.approx(res["values"]["line_density"]) and nm.line_density > 1
    # the frame's pitch error is recovered near the renderer's jitter (0.29 deg std at pose jitter 0.5)
    assert 0.5 < nm.line_pitch_sigma / data["_line_fit"]["rendered_pitch_jitter_std"] < 1.5
    assert data["goal"] == json.loads(FITTED_PATH.read_text())["goal"]  # the rest is left alone
    assert (tmp_path / "p.png").stat().st_size > 10_000


DATASET = ROOT.parent / "shared" / "ssl-dataset" / "train" / "images"
if not DATASET.is_dir():
    DATASET = ROOT.parents[1] / "shared" / "ssl-dataset" / "train" / "images"  # a worktree beside main


@pytest.mark.skipif(not DATASET.is_dir(), reason="the SSL dataset (../shared/ssl-dataset) is not here")
def test_real_frames_figure_script(tmp_path):
    out = _script("field_lines_figure").main(["--dataset", str(DATASET), "--count", "2", "--out", str(tmp_path / "f.png")])
    assert out.is_file() and out.stat().st_size > 10_000
