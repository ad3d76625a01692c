"""Observation mode "camera" and the onboard render mode of the env."""

from __future__ import annotations

import gymnasium as gym
import numpy as np
import pytest
from gymnasium.utils.env_checker import check_env

import ssl_blackout_env  # noqa: F401  (registers the env ids)
from ssl_blackout_env.camera_obs import CameraObsConfig, CameraObservation
from ssl_blackout_env.onboard import RenderConfig

ENV_ID = "SSLBlackout/GrabBall-v0"


def _make(**obs_options):
    return gym.make(ENV_ID, obs_mode="camera", obs_options=obs_options)


def test_check_env_image_and_dict():
    for options in ({}, {"include_proprio": True, "resolution": (96, 72)}, {"randomize": True, "supersample": 2}):
        env = _make(**options)
        check_env(env.unwrapped, skip_render_check=True)
        env.close()


def test_shapes_and_spaces():
    env = _make(resolution=(128, 96), include_proprio=True)
    obs, _ = env.reset(seed=3)
    assert isinstance(env.observation_space, gym.spaces.Dict)
    assert obs["image"].shape == (96, 128, 3) and obs["image"].dtype == np.uint8
    assert obs["proprio"].shape == (15,) and obs["proprio"].dtype == np.float32
    assert env.observation_space.contains(obs)
    obs2, *_ = env.step(env.action_space.sample())
    assert env.observation_space.contains(obs2)
    assert obs2["image"] is not obs["image"]
    assert obs["proprio"][4] == pytest.approx(env.unwrapped.trial_time)  # time_left at the start
    # The pose group ends it; the truth oracle fills it with the attack-frame pose.
    truth = _make(resolution=(32, 24), include_proprio=True, pose="truth")
    obs, _ = truth.reset(seed=3)
    x, y, theta = truth.unwrapped.true_pose_attack()
    np.testing.assert_allclose(obs["proprio"][-7:-3], [x, y, np.cos(theta), np.sin(theta)], atol=1e-6)
    assert obs["proprio"][-1] == 1.0
    with pytest.raises(ValueError, match="pose must be one of"):
        _make(pose="oracle")
    plain = _make()
    img, _ = plain.reset(seed=3)
    assert plain.observation_space.shape == (120, 160, 3) and img.shape == (120, 160, 3)


def test_frame_shows_what_the_renderer_renders():
    env = _make(resolution=(160, 120), channel_order="bgr")
    obs, _ = env.reset(seed=5)
    u = env.unwrapped
    expected, _ = u.observation_type.renderer.render(u.scene())
    np.testing.assert_array_equal(obs, expected)
    rgb = _make(resolution=(160, 120))
    np.testing.assert_array_equal(rgb.reset(seed=5)[0], expected[..., ::-1])


@pytest.mark.parametrize("randomize", [False, True])
def test_same_seed_same_observations(randomize):
    a, b = _make(randomize=randomize), _make(randomize=randomize)
    oa, _ = a.reset(seed=11)
    ob, _ = b.reset(seed=11)
    np.testing.assert_array_equal(oa, ob)
    actions = np.random.default_rng(0).uniform(-1, 1, (5, 5)).astype(np.float32)
    for act in actions:
        oa, *_ = a.step(act)
        ob, *_ = b.step(act)
        np.testing.assert_array_equal(oa, ob)


def test_randomization_changes_frames_between_seeds():
    env = _make(randomize=True)
    first, _ = env.reset(seed=1)
    u = env.unwrapped
    # same start state, different randomisation draws
    start = u.start
    again, _ = env.reset(seed=2, options={"start": start})
    assert np.abs(first.astype(int) - again.astype(int)).mean() > 1.0


def test_bad_options_are_refused():
    with pytest.raises(ValueError, match="resolution"):
        _make(resolution=(160,))
    with pytest.raises(ValueError, match="unknown camera obs option"):
        _make(resolutoin=(160, 120))
    with pytest.raises(ValueError, match="channel_order"):
        CameraObsConfig(channel_order="hsv")
    with pytest.raises(ValueError, match="render_config"):
        CameraObsConfig(render_config={"goal_style": "white"})
    cfg = CameraObsConfig(resolution=[64, 48], render_config=RenderConfig(goal_style="white_inside_black_outside"))
    assert cfg.resolution == (64, 48)


def test_onboard_render_mode_shows_both_views():
    env = gym.make(ENV_ID, render_mode="rgb_array_onboard")
    env.reset(seed=0)
    frame = env.render()
    top = gym.make(ENV_ID, render_mode="rgb_array")
    top.reset(seed=0)
    top_frame = top.render()
    assert frame.dtype == np.uint8 and frame.ndim == 3
    assert frame.shape[0] == top_frame.shape[0] and frame.shape[1] > top_frame.shape[1]
    np.testing.assert_array_equal(frame[:, : top_frame.shape[1]], top_frame)


def test_class_is_what_the_registry_loads():
    from ssl_blackout_env.obs_modes import load_obs_mode

    assert load_obs_mode("camera") is CameraObservation


def test_pickles_and_vectorises():
    import pickle

    env = _make(randomize=True)
    env.reset(seed=4)
    copy = pickle.loads(pickle.dumps(env.unwrapped))
    act = np.zeros(5, np.float32)
    np.testing.assert_array_equal(env.unwrapped.step(act)[0], copy.step(act)[0])
    vec = gym.vector.SyncVectorEnv([lambda: _make(resolution=(64, 48)) for _ in range(2)])
    obs, _ = vec.reset(seed=[1, 2])
    assert obs.shape == (2, 48, 64, 3) and obs.dtype == np.uint8
    vec.close()
