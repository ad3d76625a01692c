"""The state mode's landmarks (ssl_blackout_env.sensor.IdealSensor.landmarks): visible field-line points with the
fitted line noise model, both goals' posts; their random numbers apart from the slots'."""

from __future__ import annotations

import math
from dataclasses import replace

import numpy as np
import pytest

from perception.camera import DEFAULT_CAMERA, field_to_robot, robot_to_field
from perception.field import CHALLENGE_2021, DIVISION_B
from perception.field_lines import nearest_on_lines
from ssl_blackout_env.sensor import LINE_RANGE, LINE_SAMPLE_SPACING, IdealSensor, NoiseModel, NormalStream

GOAL = tuple(map(tuple, (DIVISION_B.goal_centre(1), *DIVISION_B.goal_posts(1))))
FAR_BALL = (9.0, 9.0)


def sensor(noise=None, field=DIVISION_B) -> IdealSensor:
    return IdealSensor(DEFAULT_CAMERA, noise if noise is not None else NoiseModel(), field=field)


def measure(s: IdealSensor, pose, robots=(), seed=0, stream=None):
    stream = stream or NormalStream(np.random.default_rng(seed))
    s.measure(pose, FAR_BALL, GOAL, robots, stream)
    return s.landmarks()


def test_visible_samples_are_in_view_in_range_and_on_the_lines():
    s = sensor(NoiseModel.zero())
    pose = (-1.0, 0.3, 0.2)
    measure(s, pose)
    v = s.visible_line_samples()
    assert len(v) > 30
    assert np.all(DEFAULT_CAMERA.in_view(np.column_stack([v, np.zeros(len(v))])))
    assert np.all(np.hypot(v[:, 0], v[:, 1]) <= LINE_RANGE)
    assert np.all(nearest_on_lines(DIVISION_B, robot_to_field(v, pose)[:, :2])[1] < 1e-9)
    # every sample of the true lines in view and range is there (none hidden: no robots)
    dense = np.concatenate([a + np.linspace(0, 1, 400)[:, None] * (b - a) for a, b in DIVISION_B.field_lines()])
    r = field_to_robot(dense, pose)[:, :2]
    seen = DEFAULT_CAMERA.in_view(np.column_stack([r, np.zeros(len(r))])) & (np.hypot(r[:, 0], r[:, 1]) < LINE_RANGE - 0.05)
    near = np.min(np.hypot(*(r[seen, None, :] - v[None, :, :]).transpose(2, 0, 1)), axis=1)
    assert np.all(near < LINE_SAMPLE_SPACING)


def test_a_robot_hides_the_lines_behind_it():
    s = sensor(NoiseModel.zero())
    pose = (0.0, 0.0, 0.0)  # facing along the centre line (y = 0)
    measure(s, pose)
    free = s.visible_line_samples()
    robot = (0.8, 0.0, 0.0)
    measure(s, pose, robots=(robot,))
    hidden = s.visible_line_samples()
    behind = lambda v: (np.abs(v[:, 1]) < 0.03) & (v[:, 0] > 1.0)  # noqa: E731  the centre line beyond the robot
    assert behind(free).sum() > 20 and behind(hidden).sum() == 0
    assert len(hidden) < len(free)


def test_noise_free_points_and_goals_are_exact():
    s = sensor(NoiseModel.zero())
    pose = (2.5, 0.1, -0.05)  # facing the positive (target) goal
    lm = measure(s, pose)
    assert len(lm.lines) > 10
    assert np.all(nearest_on_lines(DIVISION_B, robot_to_field(lm.lines.xy, pose)[:, :2])[1] < 1e-9)
    (g,) = lm.goals
    truth = field_to_robot(DIVISION_B.goal_posts(1), np.array(pose))[:, :2]
    assert np.allclose(g.post_left.xy, truth[0]) and np.allclose(g.post_right.xy, truth[1])
    # facing the other goal: it is measured too, left/right as seen facing it
    pose = (-2.5, -0.1, math.pi + 0.05)
    lm = measure(s, pose)
    (g,) = lm.goals
    truth = field_to_robot(DIVISION_B.goal_posts(-1), np.array(pose))[:, :2]
    assert np.allclose(g.post_left.xy, truth[0]) and np.allclose(g.post_right.xy, truth[1])
    assert g.post_left.y > g.post_right.y


def test_the_target_goal_is_the_slots_measurement():
    s = sensor()
    stream = NormalStream(np.random.default_rng(5))
    for k in range(30):
        s.measure((3.0, 0.1 * math.sin(k), 0.05), FAR_BALL, GOAL, (), stream)
        goals = s.landmarks().goals
        if "goal_post_left" in s.slots:
            assert len(goals) == 1 and np.allclose(goals[0].post_left.xy, s.slots["goal_post_left"][:2])
        elif "goal_post_right" not in s.slots:
            assert goals == ()


def test_noisy_points_match_their_covariance_and_the_fitted_density():
    nm = replace(NoiseModel(), line_false_rate=0.0)
    s = sensor(nm)
    stream = NormalStream(np.random.default_rng(2))
    rng = np.random.default_rng(3)
    z, counts, expected = [], [], []
    for _ in range(300):
        pose = (rng.uniform(-4, 4), rng.uniform(-2.8, 2.8), rng.uniform(-math.pi, math.pi))
        s.measure(pose, FAR_BALL, GOAL, (), stream)
        lm = s.landmarks()
        v = s.visible_line_samples()
        expected.append(float(np.sum(nm.line_points_per_metre(np.hypot(v[:, 0], v[:, 1])) * LINE_SAMPLE_SPACING)))
        counts.append(len(lm.lines))
        if not len(lm.lines):
            continue
        f = robot_to_field(lm.lines.xy, pose)[:, :2]
        near, dist = nearest_on_lines(DIVISION_B, f)
        # the error across the line, against the covariance's std across it (robot frame)
        c, s_ = math.cos(pose[2]), math.sin(pose[2])
        nf = (f - near) / np.maximum(dist, 1e-12)[:, None]
        n = np.stack([c * nf[:, 0] + s_ * nf[:, 1], -s_ * nf[:, 0] + c * nf[:, 1]], axis=1)
        sigma = np.sqrt(np.einsum("ni,nij,nj->n", n, lm.lines.cov, n))
        ok = dist < 0.3  # a point pushed past another line is assigned to that one
        z.append(dist[ok] / sigma[ok])
    z = np.concatenate(z)
    assert len(z) > 3000
    # |N(0,1)| has mean sqrt(2/pi) = 0.80 (the half-normal: the distance to the nearest line has no sign)
    assert 0.65 < np.mean(z) < 0.95
    assert np.sum(counts) == pytest.approx(np.sum(expected), rel=0.1)


def test_false_points_at_the_fitted_rate():
    nm = replace(NoiseModel(), line_false_rate=2.0, line_density=1e-6)
    s = sensor(nm)
    stream = NormalStream(np.random.default_rng(0))
    n = [len(measure(s, (0.0, 0.0, 0.0), stream=stream).lines) for _ in range(400)]
    assert np.mean(n) == pytest.approx(2.0, rel=0.15)


def test_landmark_draws_leave_the_slots_unchanged_and_repeat_with_the_seed():
    def run(call_landmarks: bool, seed: int):
        s = sensor()
        stream = NormalStream(np.random.default_rng(seed))
        slots, lines = [], []
        for k in range(40):
            s.measure((3.0, 0.2, 0.3 * math.sin(0.2 * k)), (3.6, 0.1), GOAL, ((3.9, -0.3, 0.0),), stream)
            slots.append(dict(s.slots))
            if call_landmarks:
                lines.append(s.landmarks().lines.xy.copy())
        return slots, lines

    a, la = run(True, 7)
    b, _ = run(False, 7)
    assert a == b
    _, la2 = run(True, 7)
    assert all(np.array_equal(x, y) for x, y in zip(la, la2))
    _, lc = run(True, 8)
    assert not all(len(x) == len(y) and np.array_equal(x, y) for x, y in zip(la, lc))


def test_landmarks_are_cached_per_step_and_half_field_has_one_goal():
    s = sensor(field=CHALLENGE_2021)
    goal = tuple(map(tuple, (CHALLENGE_2021.goal_centre(1), *CHALLENGE_2021.goal_posts(1))))
    stream = NormalStream(np.random.default_rng(0))
    s.measure((2.0, 0.0, 0.0), FAR_BALL, goal, (), stream)
    assert s.landmarks() is s.landmarks()
    assert len(s.landmarks().goals) <= 1
    s.measure((2.0, 0.0, 0.0), FAR_BALL, goal, (), stream)
    assert len(s.landmarks().lines) > 0


def test_bad_use_is_one_line_errors():
    with pytest.raises(ValueError, match="field="):
        s = IdealSensor(DEFAULT_CAMERA)
        s.measure((0.0, 0.0, 0.0), FAR_BALL, GOAL, (), NormalStream(np.random.default_rng(0)))
        s.landmarks()
    with pytest.raises(ValueError, match="measure"):
        sensor().landmarks()
    with pytest.raises(ValueError, match="FieldGeometry"):
        IdealSensor(DEFAULT_CAMERA, field="division_b")
    with pytest.raises(ValueError, match="line_density"):
        NoiseModel(line_density=-1.0)


def test_env_landmarks_repeat_with_the_env_seed_and_leave_observations_unchanged():
    gym = pytest.importorskip("gymnasium")
    import ssl_blackout_env  # noqa: F401  registers the envs

    def rollout(call: bool):
        env = gym.make("SSLBlackout/GrabBall-v0")
        u = env.unwrapped
        u.sensor.field = u.field
        obs, _ = env.reset(seed=11)
        out, lines = [obs], []
        for _ in range(25):
            obs, *_ = env.step(np.array([0.5, 0.0, 0.3, 0.0, 0.0], np.float32))
            out.append(obs)
            if call:
                lines.append(u.sensor.landmarks().lines.xy.copy())
        env.close()
        return out, lines

    a, la = rollout(True)
    b, _ = rollout(False)
    assert all(np.array_equal(x, y) for x, y in zip(a, b))
    _, la2 = rollout(True)
    assert all(np.array_equal(x, y) for x, y in zip(la, la2))
