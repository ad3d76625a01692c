"""``--init-from MODEL.onnx`` (policies.onnx_warm_start): an exported actor put back into a new PPO or
RecurrentPPO model acts as the ONNX does; mismatches are refused in one line; ``--critic-warmup`` keeps the
actor frozen while the critic learns."""

from __future__ import annotations

import numpy as np
import pytest

pytest.importorskip("stable_baselines3")
pytest.importorskip("sb3_contrib")

from perception.observation import OBS_SIZE  # noqa: E402
from policies.onnx_warm_start import WarmStartError, actor_parameters, load_actor, read_actor  # noqa: E402
from policies.train import TrainConfig, build_model, config_env_factory, train  # noqa: E402

TINY = dict(timesteps=32, n_envs=1, n_steps=16, eval_freq=10**6, eval_episodes=1, checkpoint_freq=10**6,
            progress_bar=False, normalize_obs=True)


def _run(tmp_path, name, **kw):
    config = TrainConfig(**{**TINY, "out": str(tmp_path / name), **kw})
    return config, train(config)


@pytest.fixture(scope="module")
def ppo_run(tmp_path_factory):
    return _run(tmp_path_factory.mktemp("ppo"), "mtp", task="move_to_point", seed=5)


@pytest.fixture(scope="module")
def recurrent_run(tmp_path_factory):
    return _run(tmp_path_factory.mktemp("rppo"), "grab", task="grab_ball", algo="recurrent-ppo", lstm_hidden=16,
                seed=3)


def _fresh(config, **kw):
    from stable_baselines3.common.env_util import make_vec_env

    from dataclasses import replace

    config = replace(config, **kw)
    env = make_vec_env(config_env_factory(config, training=True), n_envs=1, seed=config.seed)
    return build_model(config, env)


def _observations(n, seed=0):
    rng = np.random.default_rng(seed)
    return (rng.standard_normal((n, OBS_SIZE)) * 2.0).astype(np.float32)


def _onnx_actions(path, obs, recurrent=None):
    import onnxruntime as ort

    sess = ort.InferenceSession(str(path), providers=["CPUExecutionProvider"])
    if recurrent is None:
        return sess.run(["action"], {"obs": obs})[0]
    layers, hidden = recurrent
    h = c = np.zeros((layers, 1, hidden), np.float32)
    out = []
    for i, o in enumerate(obs):
        a, h, c = sess.run(["action", "state_h_out", "state_c_out"],
                           {"obs": o[None], "episode_start": np.array([float(i == 0)], np.float32),
                            "state_h": h, "state_c": c})
        out.append(a[0])
    return np.array(out)


def test_a_ppo_actor_from_onnx_acts_as_the_onnx(ppo_run):
    config, summary = ppo_run
    obs = _observations(64)
    expected = _onnx_actions(summary["onnx"], obs)
    model = _fresh(config, seed=99)
    before = model.predict(obs, deterministic=True)[0]
    assert not np.allclose(before, expected, atol=1e-3)  # a fresh model acts otherwise
    meta = load_actor(model, summary["onnx"], "ppo")
    assert meta["algo"] == "ppo" and meta["task"] == "move_to_point"
    np.testing.assert_allclose(model.predict(obs, deterministic=True)[0], expected, atol=1e-5)


def test_a_recurrent_actor_from_onnx_acts_as_the_onnx_step_by_step(recurrent_run):
    config, summary = recurrent_run
    obs = _observations(40, seed=1)
    expected = _onnx_actions(summary["onnx"], obs, recurrent=(1, 16))
    model = _fresh(config, seed=77)
    load_actor(model, summary["onnx"], "recurrent-ppo")
    state, start, got = None, np.ones(1, dtype=bool), []
    for o in obs:
        a, state = model.predict(o[None], state=state, episode_start=start, deterministic=True)
        start = np.zeros(1, dtype=bool)
        got.append(a[0])
    np.testing.assert_allclose(np.array(got), expected, atol=1e-5)
    # the LSTM's weights come out in torch's layout: four gate blocks of 16 rows over the observation
    _, tensors = read_actor(summary["onnx"])
    assert tensors["lstm_actor.weight_ih_l0"].shape == (64, OBS_SIZE)


def test_mismatched_actors_are_refused_in_one_line(ppo_run, recurrent_run, tmp_path):
    config, summary = ppo_run
    rconfig, rsummary = recurrent_run
    with pytest.raises(WarmStartError, match="is a ppo actor, this run is recurrent-ppo"):
        load_actor(_fresh(rconfig), summary["onnx"], "recurrent-ppo")
    with pytest.raises(WarmStartError, match="has shape .*another --lstm-hidden or net size"):
        load_actor(_fresh(rconfig, lstm_hidden=8), rsummary["onnx"], "recurrent-ppo")
    with pytest.raises(WarmStartError, match="trained with --normalize-obs: add it"):
        load_actor(_fresh(config, normalize_obs=False), summary["onnx"], "ppo")
    import onnx

    proto = onnx.load(summary["onnx"])
    next(n for n in proto.graph.node if n.op_type == "Sub").input[1] = "obs"  # the mean no longer subtracted
    odd = tmp_path / "odd.onnx"
    onnx.save(proto, str(odd))
    with pytest.raises(WarmStartError, match="the normaliser's divisor is not a constant of the graph"):
        read_actor(odd)
    bad = tmp_path / "bad.onnx"
    bad.write_bytes(b"not a model")
    with pytest.raises(WarmStartError, match="not a readable ONNX model"):
        read_actor(bad)
    with pytest.raises(WarmStartError, match="no such file"):
        read_actor(tmp_path / "missing.onnx")
    with pytest.raises(ValueError, match="an ONNX actor seeds ppo or recurrent-ppo, not sac"):
        TrainConfig(task="grab_ball", algo="sac", out=str(tmp_path / "s"), init_from=summary["onnx"])
    with pytest.raises(ValueError, match="critic_warmup needs init_from"):
        TrainConfig(task="grab_ball", out=str(tmp_path / "w"), critic_warmup=100)
    with pytest.raises(ValueError, match="critic_warmup must be an integer >= 0"):
        TrainConfig(task="grab_ball", out=str(tmp_path / "w"), init_from=summary["onnx"], critic_warmup=-1)


def test_critic_warmup_trains_the_critic_and_leaves_the_actor(ppo_run, tmp_path):
    from stable_baselines3 import PPO

    config, summary = ppo_run
    _, tensors = read_actor(summary["onnx"])
    _, frozen = _run(tmp_path, "frozen", task="move_to_point", seed=5, init_from=summary["onnx"],
                     critic_warmup=10**6)
    _, free = _run(tmp_path, "free", task="move_to_point", seed=5, init_from=summary["onnx"])
    start = _fresh(config)  # the critic both runs started from (same seed)
    for run, moves in ((frozen, False), (free, True)):
        model = PPO.load(run["final_model"], device="cpu")
        state = model.policy.state_dict()
        actor_same = all(np.allclose(state[k].numpy(), v) for k, v in tensors.items() if not k.startswith("norm_"))
        assert actor_same is not moves
        assert not np.allclose(state["value_net.weight"].numpy(), start.policy.state_dict()["value_net.weight"])
        assert all(p.requires_grad for p in actor_parameters(model))  # unfrozen at the end of the run
    assert run["config"]["init_from"] == summary["onnx"]


def test_the_command_line_takes_an_onnx_init_and_a_warmup():
    import argparse

    from policies.train import add_arguments, config_from_args

    parser = argparse.ArgumentParser()
    add_arguments(parser)
    args = parser.parse_args(["--task", "empty_goal", "--init-from", "m.onnx", "--critic-warmup", "5000",
                                      "--normalize-obs", "--out", "x"])
    config = config_from_args(args)
    assert config.init_from == "m.onnx" and config.critic_warmup == 5000


@pytest.mark.parametrize("task", ["grab_ball", "empty_goal", "defended_goal", "move_to_point"])
def test_each_shipped_from_scratch_model_seeds_a_run_that_acts_as_it(task):
    from pathlib import Path

    path = Path(__file__).resolve().parents[1] / "models" / "policies" / "scratch" / f"{task}.onnx"
    meta, _ = read_actor(path)
    recurrent = meta.get("recurrent")
    config = TrainConfig(task=task, algo=meta["algo"], out="unused", normalize_obs=True, n_envs=1,
                         target_frame=bool(meta.get("extra_features")),
                         **({"lstm_hidden": recurrent["hidden"]} if recurrent else {}))
    model = _fresh(config)
    load_actor(model, path, meta["algo"])
    obs = _observations(12, seed=2)
    expected = _onnx_actions(path, obs, recurrent=(recurrent["layers"], recurrent["hidden"]) if recurrent else None)
    if recurrent:
        state, start, got = None, np.ones(1, dtype=bool), []
        for o in obs:
            a, state = model.predict(o[None], state=state, episode_start=start, deterministic=True)
            start = np.zeros(1, dtype=bool)
            got.append(a[0])
        got = np.array(got)
    else:
        got = model.predict(obs, deterministic=True)[0]
    np.testing.assert_allclose(got, expected, atol=1e-5)


def test_the_shipped_sb3_zips_act_as_their_onnx():
    """A shipped SB3 zip (critic included, for ``--init-from``) must be the model its ONNX was exported from."""
    from pathlib import Path

    from policies.sb3_policy import load_model

    folder = Path(__file__).resolve().parents[1] / "models" / "policies" / "scratch"
    zips = sorted(folder.glob("*.zip"))
    assert zips, "models/policies/scratch ships move_to_point.zip"
    for path in zips:
        model = load_model(path)
        obs = _observations(32, seed=4)
        np.testing.assert_allclose(model.predict(obs, deterministic=True)[0],
                                   _onnx_actions(path.with_suffix(".onnx"), obs), atol=1e-5, err_msg=path.name)
