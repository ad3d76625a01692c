"""The Gymnasium environment: API checks, determinism, pickling, vectorisation, info and reward terms."""

from __future__ import annotations

import math
import pickle

import gymnasium as gym
import numpy as np
import pytest

import ssl_blackout_env
from perception import observation as layout
from perception.action import CommandLimits, action_to_command
from perception.memory import OdometryDelta
from ssl_blackout_env.env import SSLBlackoutEnv
from ssl_blackout_env.sensor import NoiseModel
from ssl_blackout_env.tasks import StartState

ENV_IDS = list(ssl_blackout_env.ENV_IDS)


def rollout(env, seed: int, n: int, action_seed: int = 0):
    rng = np.random.default_rng(action_seed)
    obs, info = env.reset(seed=seed)
    out = [(obs, 0.0, False, False, info)]
    for _ in range(n):
        step = env.step(rng.uniform(-1.2, 1.2, 5).astype(np.float32))
        out.append(step)
        if step[2] or step[3]:
            obs, info = env.reset()
            out.append((obs, 0.0, False, False, info))
    return out


def assert_same(a, b):
    assert len(a) == len(b)
    for x, y in zip(a, b):
        np.testing.assert_array_equal(x[0], y[0])
        assert x[1:4] == y[1:4]
        assert x[4] == y[4]


@pytest.mark.parametrize("env_id", ENV_IDS)
def test_gymnasium_check_env(env_id):
    from gymnasium.utils.env_checker import check_env

    env = gym.make(env_id, render_mode="rgb_array")
    check_env(env.unwrapped)


@pytest.mark.parametrize("env_id", ENV_IDS)
def test_sb3_check_env(env_id):
    pytest.importorskip("stable_baselines3", reason="needs stable-baselines3 (the train extra)")
    from stable_baselines3.common.env_checker import check_env

    check_env(gym.make(env_id).unwrapped, warn=True)


def test_registration_and_time_limit():
    for env_id, task in ssl_blackout_env.ENV_IDS.items():
        spec = gym.spec(env_id)
        assert spec.max_episode_steps == 1800 == round(60.0 * 30.0)
        assert gym.make(env_id).unwrapped.task.name == task


def test_truncates_after_the_trial():
    env = gym.make("SSLBlackout/GrabBall-v0", noise=False)
    env.reset(seed=0, options={"start": StartState(robot=(0.0, 0.0, 0.0), ball=(2.0, 2.0))})
    action = np.array([0.0, 0.0, 0.0, -1.0, -1.0], dtype=np.float32)
    for i in range(1800):
        obs, reward, terminated, truncated, info = env.step(action)
        assert not terminated
        if i < 1799:
            assert not truncated
    assert truncated
    assert info["elapsed"] == pytest.approx(60.0)
    assert obs[layout.index("proprio", "time_left")] == pytest.approx(0.0, abs=1e-4)


@pytest.mark.parametrize("env_id", ENV_IDS)
def test_determinism(env_id):
    a = rollout(gym.make(env_id), seed=7, n=300)
    b = rollout(gym.make(env_id), seed=7, n=300)
    assert_same(a, b)
    c = rollout(gym.make(env_id), seed=8, n=5)
    assert not np.array_equal(a[0][0], c[0][0])


def test_reset_does_not_depend_on_history():
    env = gym.make("SSLBlackout/ScoreDefendedGoal-v0")
    rollout(env, seed=3, n=400)
    assert_same(rollout(env, seed=11, n=200), rollout(gym.make("SSLBlackout/ScoreDefendedGoal-v0"), seed=11, n=200))


@pytest.mark.parametrize("env_id", ENV_IDS)
def test_pickle(env_id):
    env = gym.make(env_id)
    clone = pickle.loads(pickle.dumps(env))
    assert_same(rollout(env, seed=5, n=100), rollout(clone, seed=5, n=100))
    # Mid-episode: the copy goes on exactly like the original (robot and ball not in contact here).
    env.reset(seed=1, options={"start": StartState(robot=(0.0, 0.0, 0.0), ball=(2.0, 1.0), target=(-1.0, 1.0))})
    action = np.array([0.5, 0.1, 0.3, 1.0, -1.0], dtype=np.float32)
    for _ in range(10):
        env.step(action)
    clone = pickle.loads(pickle.dumps(env))
    for _ in range(20):
        x, y = env.step(action), clone.step(action)
        np.testing.assert_array_equal(x[0], y[0])
        assert x[1:] == y[1:]


@pytest.mark.parametrize("env_id", ENV_IDS)
def test_vector_envs(env_id):
    envs = gym.make_vec(env_id, num_envs=2, vectorization_mode="sync")
    obs, info = envs.reset(seed=[1, 2])
    assert obs.shape == (2, layout.OBS_SIZE)
    for _ in range(20):
        obs, reward, terminated, truncated, info = envs.step(envs.action_space.sample())
    assert reward.shape == (2,) and np.all(np.isfinite(reward))
    envs.close()
    sync = gym.vector.SyncVectorEnv([lambda: gym.make(env_id) for _ in range(2)])
    obs, _ = sync.reset(seed=0)
    assert obs.dtype == np.float32 and obs.shape == (2, layout.OBS_SIZE)
    sync.close()


@pytest.mark.parametrize("env_id", ENV_IDS)
def test_reward_terms_sum_to_reward_and_info_keys(env_id):
    env = gym.make(env_id)
    task = env.unwrapped.task
    seen_nonzero = set()
    for obs, reward, _terminated, _truncated, info in rollout(env, seed=2, n=600)[1:]:
        for key in ("points", "success", "failure", "elapsed", "ball_on_dribbler", "touched", "touched_with_dribbler", "kicked"):
            assert key in info
        terms = {k: v for k, v in info.items() if k.startswith("reward_")}
        assert set(terms) == {f"reward_{t}" for t in task.reward_terms}
        assert sum(terms.values()) == pytest.approx(reward, abs=1e-12)
        seen_nonzero |= {k for k, v in terms.items() if v != 0}
        assert env.observation_space.contains(obs)
    assert {"reward_time", "reward_approach", "reward_face"} & {f"reward_{t}" for t in task.reward_terms} <= seen_nonzero


def test_observations_are_fresh_arrays():
    env = gym.make("SSLBlackout/GrabBall-v0")
    o1, _ = env.reset(seed=0)
    o2 = env.step(env.action_space.sample())[0]
    o3 = env.unwrapped.observation_type.observe()
    assert o1 is not o2 and o2 is not o3
    np.testing.assert_array_equal(o2, o3)  # observing twice does not advance the memory


@pytest.mark.parametrize("bad", [np.nan, np.inf, -np.inf])
def test_non_finite_action_raises(bad):
    env = gym.make("SSLBlackout/GrabBall-v0").unwrapped
    env.reset(seed=0)
    action = np.zeros(5, dtype=np.float32)
    action[2] = bad
    with pytest.raises(ValueError, match="non-finite"):
        env.step(action)
    with pytest.raises(ValueError, match="shape"):
        env.step(np.zeros(4, dtype=np.float32))


def test_fast_command_matches_action_to_command():
    env = SSLBlackoutEnv(limits=CommandLimits(max_speed=2.0, max_angular_speed=5.0, max_kick_speed=6.0))
    rng = np.random.default_rng(0)
    for _ in range(500):
        a = rng.uniform(-1.5, 1.5, 5)
        for action in (a.astype(np.float32), a, list(a)):
            fast, ref = env._command(action), action_to_command(action, env.limits)
            assert fast.dribbler == ref.dribbler
            np.testing.assert_allclose([fast.vx, fast.vy, fast.omega, fast.kick_speed], [ref.vx, ref.vy, ref.omega, ref.kick_speed], atol=1e-12)


@pytest.mark.parametrize("env_id", ENV_IDS)
def test_fast_state_observation_matches_reference(env_id):
    """The float-only memory equals ideal_percepts -> OdometryMemory -> encode."""
    fast = gym.make(env_id)
    ref = gym.make(env_id, obs_options={"reference": True})
    a, b = rollout(fast, seed=4, n=400), rollout(ref, seed=4, n=400)
    assert len(a) == len(b)
    for x, y in zip(a, b):
        np.testing.assert_allclose(x[0], y[0], rtol=1e-6, atol=1e-6)


def test_state_observation_semantics():
    env = gym.make("SSLBlackout/GrabBall-v0", noise=False)
    start = StartState(robot=(0.0, 0.0, 0.0), ball=(1.0, 0.2), target_side=1)
    obs, _ = env.reset(seed=0, options={"start": start})
    i = lambda slot, name: layout.index(slot, name)  # noqa: E731
    assert obs[i("ball", "visible")] == 1 and obs[i("ball", "known")] == 1
    assert obs[i("ball", "x")] == pytest.approx(1.0) and obs[i("ball", "y")] == pytest.approx(0.2)
    assert obs[i("ball", "sigma")] == 0.0
    # The goal is 4.5 m away: out of range, never seen.
    assert obs[i("goal_centre", "known")] == 0 and obs[i("goal_centre", "age")] == layout.MAX_AGE
    assert obs[i("robot", "known")] == 0
    # Turn away: the ball leaves the view and is carried by (exact) odometry.
    action = np.array([0.0, 0.0, 0.5, -1.0, -1.0], dtype=np.float32)
    for _ in range(30):
        obs = env.step(action)[0]
    th = env.unwrapped.world.robot_theta
    assert obs[i("ball", "visible")] == 0 and obs[i("ball", "known")] == 1
    c, s = math.cos(th), math.sin(th)
    bx, by = 1.0 - env.unwrapped.world.robot_x, 0.2 - env.unwrapped.world.robot_y
    assert obs[i("ball", "x")] == pytest.approx(c * bx + s * by, abs=1e-4)
    assert obs[i("ball", "y")] == pytest.approx(-s * bx + c * by, abs=1e-4)
    assert obs[i("ball", "age")] > 0.5
    assert obs[i("proprio", "odom_omega")] == pytest.approx(env.unwrapped.world.robot_omega, abs=1e-5)


def test_odometry_and_proprioception():
    env = gym.make("SSLBlackout/GrabBall-v0", noise=False).unwrapped
    env.reset(seed=0, options={"start": StartState(robot=(0.0, 0.0, 0.5), ball=(3.0, 2.0))})
    assert env.last_odometry == OdometryDelta()
    pose0 = np.array(env.world.robot_pose)
    env.step(np.array([0.6, 0.2, 0.3, -1, -1], dtype=np.float32))
    expected = OdometryDelta.between(pose0, np.array(env.world.robot_pose))
    got = env.last_odometry
    assert (got.dx, got.dy, got.dtheta) == pytest.approx((expected.dx, expected.dy, expected.dtheta), abs=1e-12)
    p = env.proprioception()
    assert p.time_left == pytest.approx(60.0 - env.dt)
    assert not p.ball_sensor
    noisy = gym.make("SSLBlackout/GrabBall-v0").unwrapped
    noisy.reset(seed=0, options={"start": StartState(robot=(0.0, 0.0, 0.5), ball=(3.0, 2.0))})
    noisy.step(np.array([0.6, 0.2, 0.3, -1, -1], dtype=np.float32))
    assert noisy.last_odometry != got
    assert noisy.last_odometry.dx == pytest.approx(got.dx, abs=0.01)


def test_scene_and_ideal_percepts():
    env = gym.make("SSLBlackout/ScoreDefendedGoal-v0", noise=False).unwrapped
    env.reset(seed=3)
    scene = env.scene()
    assert scene.target_side == env.task.target_side
    assert len(scene.robots) == 1 and scene.ego.shape == (3,) and scene.ball.shape == (3,)
    assert scene.ball[2] == pytest.approx(env.ball_spec.radius)
    for slot, p in env.ideal_percepts().items():
        assert slot in layout.SLOTS and p.visible and p.age == 0


def test_render_modes():
    env = gym.make("SSLBlackout/ScoreDefendedGoal-v0", render_mode="rgb_array")
    env.reset(seed=0)
    img = env.render()
    assert img.dtype == np.uint8 and img.ndim == 3 and img.shape[2] == 3
    assert env.unwrapped.metadata["render_fps"] == 30
    assert gym.make("SSLBlackout/GrabBall-v0", control_hz=20.0).unwrapped.metadata["render_fps"] == 20
    onboard = gym.make("SSLBlackout/GrabBall-v0", render_mode="rgb_array_onboard")
    onboard.reset(seed=0)
    try:
        import ssl_blackout_env.onboard  # noqa: F401
    except ModuleNotFoundError:
        with pytest.raises(RuntimeError, match="onboard"):
            onboard.render()
    else:
        frame = onboard.render()
        assert frame.dtype == np.uint8 and frame.shape[0] == img.shape[0] and frame.shape[1] > img.shape[1]


@pytest.mark.parametrize(
    "kwargs, match",
    [
        ({"task": "fly"}, "unknown task"),
        ({"field": "moon"}, "unknown field"),
        ({"obs_mode": "telepathy"}, "unknown obs_mode"),
        ({"render_mode": "human"}, "render_mode"),
        ({"control_hz": 0.0}, "control_hz"),
        ({"control_hz": float("nan")}, "control_hz"),
        ({"physics_hz": 10.0}, "physics_hz"),
        ({"noise": "yes"}, "noise"),
        ({"trial_time": -1.0}, "trial_time"),
        ({"camera": "cam.yaml"}, "camera"),
        ({"obs_options": {"memory": 3}}, "MemoryConfig"),
    ],
)
def test_constructor_validation(kwargs, match):
    with pytest.raises(ValueError, match=match):
        SSLBlackoutEnv(**kwargs)


def test_noise_switch_and_custom_field():
    env = SSLBlackoutEnv(task="score_empty_goal", field="challenge_2021", noise=NoiseModel.zero(), physics_hz=240.0)
    obs, _ = env.reset(seed=0)
    assert env.field.name == "challenge_2021" and env.world.substeps(env.dt) == 8
    assert not env.noise.enabled
    assert env.observation_space.contains(obs)


def test_docstring_documents_every_observation_element():
    doc = SSLBlackoutEnv.__doc__
    for section in ("Description", "Action Space", "Observation Space", "Rewards", "Starting State", "Episode End",
                    "Arguments", "Version History"):
        assert f"## {section}" in doc
    for idx, _name, unit, _lo, hi in layout.describe():
        row = next((line for line in doc.splitlines() if line.strip().startswith(f"| {idx:>5} |")), None)
        assert row is not None, f"index {idx} missing"
        assert unit in row and f"{hi:g}" in row


@pytest.mark.parametrize("field", ["division_b", "challenge_2021"])
def test_top_down_view_draws_the_simulated_geometry(field):
    from ssl_blackout_env.render_topdown import BALL_COLOR, GOAL_COLOR, TopDownRenderer

    env = gym.make("SSLBlackout/GrabBall-v0", field=field).unwrapped
    env.reset(seed=0, options={"start": StartState(robot=(1.0, -1.5, -math.pi / 2), ball=(0.5, 0.4))})
    r = TopDownRenderer(env.field, env.camera)
    img = r.render(env.scene())
    assert img.shape == (r.height, r.width, 3)

    def pixel(x, y):
        u, v = r.to_px(np.array([x, y])) / 16.0
        return img[int(round(v)), int(round(u))]

    np.testing.assert_array_equal(pixel(0.5, 0.4), BALL_COLOR)
    f = env.field
    back_x = f.half_length + f.goal_depth + f.wall_thickness / 2
    np.testing.assert_array_equal(pixel(back_x, 0.2), GOAL_COLOR)
    assert pixel(0.0, -0.5).min() > 200  # the centre circle (the half arc) on the halfway line
    if f.goals == 2:
        np.testing.assert_array_equal(pixel(-back_x, 0.2), GOAL_COLOR)  # the goal that is not the target
        assert pixel(-f.centre_circle_radius, 0.3).min() < 200 and pixel(-f.centre_circle_radius, 0.0).min() > 200
    else:  # a half field: no second goal, no arc behind the halfway line
        assert pixel(-f.centre_circle_radius, 0.0).min() < 200 and pixel(f.centre_circle_radius, 0.0).min() > 200
    assert r.width == pytest.approx((f.x_max - f.x_min + 2 * f.boundary_width) * r.px_per_m, abs=1)


def test_video_and_png_strip(tmp_path):
    from ssl_blackout_env.video import png_strip, write_video

    frames = [np.full((20, 30, 3), i * 10, dtype=np.uint8) for i in range(8)]
    gif = write_video(frames, tmp_path / "a.gif", fps=10)
    png = png_strip(frames, tmp_path / "a.png", count=4, scale=1.0)
    import imageio.v2 as imageio

    assert imageio.imread(png).shape == (20, 4 * 30 + 3 * 4, 3)
    assert len(imageio.mimread(gif)) == 8
    with pytest.raises(ValueError, match="RGB uint8"):
        write_video([np.zeros((4, 4), dtype=np.uint8)], tmp_path / "b.gif")
    with pytest.raises(ValueError, match="no frames"):
        png_strip([], tmp_path / "c.png")


def test_demo_command(tmp_path, capsys):
    from ssl_blackout.cli import main

    assert main(["demo", "--task", "grab_ball", "--format", "png", "--out", str(tmp_path), "--seed", "1"]) == 0
    out = capsys.readouterr().out
    assert "SSLBlackout/GrabBall-v0" in out and "success" in out
    assert (tmp_path / "grab_ball.png").is_file()
    assert main(["demo", "--task", "juggle", "--out", str(tmp_path)]) == 2
