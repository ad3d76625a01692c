"""``--target-frame`` (policies.obs_norm.TargetFrameNormalization): the MoveToPoint target turned into the
robot's own frame inside the network; its statistics, its export and its warm starts."""

from __future__ import annotations

import math

import numpy as np
import pytest

torch = pytest.importorskip("torch")
pytest.importorskip("stable_baselines3")

from gymnasium import spaces  # noqa: E402

from perception.observation import OBS_SIZE, index  # noqa: E402
from policies.features import TARGET_FRAME_FIELDS, target_in_robot_frame  # noqa: E402
from policies.obs_norm import RunningNormalization, TargetFrameNormalization, extra_features  # noqa: E402
from policies.onnx_warm_start import WarmStartError, load_actor  # noqa: E402
from policies.train import TrainConfig, build_model, config_env_factory, train  # noqa: E402

TINY = dict(task="move_to_point", timesteps=32, n_envs=1, n_steps=16, eval_freq=10**6, eval_episodes=1,
            checkpoint_freq=10**6, progress_bar=False, normalize_obs=True)


def _obs(x, y, heading, target, known=1.0):
    obs = np.zeros(OBS_SIZE, np.float32)
    obs[index("pose", "x")], obs[index("pose", "y")] = x, y
    obs[index("pose", "cos_heading")], obs[index("pose", "sin_heading")] = math.cos(heading), math.sin(heading)
    obs[index("pose", "known")] = known
    if target is not None:
        obs[index("task", "target_given")] = 1.0
        obs[index("task", "target_x")], obs[index("task", "target_y")] = target
    return obs


def _features(*obs):
    return target_in_robot_frame(torch.as_tensor(np.stack(obs))).numpy()


def test_the_target_is_turned_into_the_robot_frame():
    got = _features(
        _obs(1.0, 0.0, math.pi / 2, (1.0, 2.0)),  # facing +y, target 2 m ahead
        _obs(0.0, 0.0, 0.0, (0.0, -1.5)),  # facing +x, target 1.5 m to the right
        _obs(-2.0, 1.0, math.pi, (-3.0, 0.0)),  # facing -x: 1 m ahead, 1 m to the right
    )
    np.testing.assert_allclose(got, [[2.0, 0.0, 2.0], [0.0, -1.5, 1.5], [1.0, 1.0, math.sqrt(2)]], atol=1e-6)
    got_left = _features(_obs(-2.0, 1.0, math.pi, (-3.0, 2.0)))[0]
    np.testing.assert_allclose(got_left[:2], [1.0, -1.0], atol=1e-6)


def test_no_target_or_no_belief_gives_zeros():
    got = _features(_obs(1.0, 1.0, 0.3, None), _obs(1.0, 1.0, 0.3, (2.0, 2.0), known=0.0))
    np.testing.assert_array_equal(got, np.zeros((2, 3)))


def test_the_normaliser_normalises_the_extended_features():
    space = spaces.Box(-np.inf, np.inf, (OBS_SIZE,), np.float32)
    norm = TargetFrameNormalization(space)
    assert norm.features_dim == OBS_SIZE + len(TARGET_FRAME_FIELDS) and norm.extra_features == TARGET_FRAME_FIELDS
    rng = np.random.default_rng(0)
    batch = np.stack([_obs(*rng.uniform(-3, 3, 2), rng.uniform(-3, 3), tuple(rng.uniform(-3, 3, 2)))
                      for _ in range(2000)])
    norm.update(batch)
    expanded = np.concatenate([batch, _features(*batch)], axis=1)
    n0 = 100.0  # the prior's weight, mean 0
    np.testing.assert_allclose(norm.mean.numpy(), expanded.mean(axis=0) * 2000 / (2000 + n0), rtol=1e-4, atol=1e-5)
    out = norm(torch.as_tensor(batch[:5])).numpy()
    divisor = np.sqrt(norm.var.numpy() + norm.floor.numpy())
    np.testing.assert_allclose(out, np.clip((expanded[:5] - norm.mean.numpy()) / divisor, -5, 5), rtol=1e-5, atol=1e-5)
    plain = RunningNormalization(space)
    assert plain.features_dim == OBS_SIZE and plain.extra_features == ()


@pytest.mark.parametrize("kw, match", [
    (dict(target_frame=True, normalize_obs=False), "needs normalize_obs"),
    (dict(target_frame=True, task="grab_ball"), "move_to_point only"),
    (dict(target_frame=1), "True or False"),
])
def test_config_refuses(kw, match):
    with pytest.raises(ValueError, match=match):
        TrainConfig(**{**TINY, **kw})


@pytest.fixture(scope="module")
def target_frame_run(tmp_path_factory):
    config = TrainConfig(**{**TINY, "out": str(tmp_path_factory.mktemp("tf") / "mtp"), "target_frame": True, "seed": 4})
    return config, train(config)


def _fresh(config, **kw):
    from dataclasses import replace

    from stable_baselines3.common.env_util import make_vec_env

    config = replace(config, **kw)
    env = make_vec_env(config_env_factory(config, training=True), n_envs=1, seed=config.seed)
    return build_model(config, env)


def _random_obs(n):
    obs = (np.random.default_rng(1).standard_normal((n, OBS_SIZE)) * 2.0).astype(np.float32)
    obs[: n // 2, index("task", "target_given")] = 1.0
    obs[: n // 2, index("pose", "known")] = 1.0
    return obs


def test_the_export_computes_the_features_and_says_so(target_frame_run):
    import json

    import onnx
    import onnxruntime as ort

    from policies.sb3_policy import load_model

    config, summary = target_frame_run
    model = load_model(summary["final_model"])
    assert extra_features(model) == list(TARGET_FRAME_FIELDS)
    proto = onnx.load(summary["onnx"])
    meta = {p.key: json.loads(p.value) for p in proto.metadata_props}
    assert meta["extra_features"] == list(TARGET_FRAME_FIELDS) and meta["obs_size"] == OBS_SIZE
    obs = _random_obs(64)
    sess = ort.InferenceSession(summary["onnx"], providers=["CPUExecutionProvider"])
    onnx_actions = sess.run(["action"], {"obs": obs})[0]
    np.testing.assert_allclose(onnx_actions, model.predict(obs, deterministic=True)[0], atol=1e-5)
    # the graph takes the raw observation and normalises it with the three features appended
    from onnx import numpy_helper

    mean = next(numpy_helper.to_array(t) for t in proto.graph.initializer if t.name == "features.mean")
    assert sess.get_inputs()[0].shape[1] == OBS_SIZE and mean.shape == (OBS_SIZE + len(TARGET_FRAME_FIELDS),)


def test_a_warm_start_needs_the_same_features(target_frame_run):
    import onnxruntime as ort

    config, summary = target_frame_run
    obs = _random_obs(32)
    expected = ort.InferenceSession(summary["onnx"], providers=["CPUExecutionProvider"]).run(["action"], {"obs": obs})[0]
    model = _fresh(config, seed=77)
    load_actor(model, summary["onnx"], "ppo")
    np.testing.assert_allclose(model.predict(obs, deterministic=True)[0], expected, atol=1e-5)
    with pytest.raises(WarmStartError, match="--target-frame must match"):
        load_actor(_fresh(config, seed=77, target_frame=False), summary["onnx"], "ppo")


def test_a_zip_warm_start_needs_the_same_features(target_frame_run, tmp_path):
    config, summary = target_frame_run
    with pytest.raises(ValueError, match="--target-frame must match"):
        train(TrainConfig(**{**TINY, "out": str(tmp_path / "plain"), "init_from": summary["final_model"]}))
