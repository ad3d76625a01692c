"""Residual policies: features, the combined action, the training env, export and loading."""

from __future__ import annotations

import importlib.util
import json
import math
from pathlib import Path

import gymnasium as gym
import numpy as np
import pytest

import ssl_blackout_env  # noqa: F401
from perception.field import FieldGeometry, get_field
from perception.observation import OBS_SIZE, Proprioception, encode
from perception.percept import Percept
from policies.benchmark import ENV_IDS
from policies.residual import (RESIDUAL_FEATURE_SIZE, RESIDUAL_SIZE, STATE_NAMES, combine,
                               residual_features)
from policies.scripted import ScriptedParams, Snapshot, State, make_scripted_policy
from policies.scripted.geometry import Pose2D
from policies.scripted.params import LocaliseParams

FIELD = get_field("challenge_2021")
ROOT = Path(__file__).resolve().parents[1]


def _snapshot(state: str, pose=None, pose_sigma=None, look_time=0.0) -> Snapshot:
    return Snapshot(state=State(state), state_since=0.0, last_transition=None, time=0.0,
                    pose=None if pose is None else Pose2D(*pose), pose_sigma=pose_sigma, look_time=look_time,
                    pose_trusted=False, aim=None, kicks=0)


def test_features_layout():
    obs = np.arange(OBS_SIZE, dtype=np.float32)
    action = np.array([0.1, -0.2, 0.3, 1.0, -1.0], np.float32)
    f = residual_features(obs, action, _snapshot("carry"), FIELD)
    assert f.shape == (RESIDUAL_FEATURE_SIZE,) and f.dtype == np.float32
    np.testing.assert_array_equal(f[:OBS_SIZE], obs)
    np.testing.assert_array_equal(f[OBS_SIZE : OBS_SIZE + 5], action)
    onehot = f[OBS_SIZE + 5 : OBS_SIZE + 5 + len(STATE_NAMES)]
    assert onehot.sum() == 1 and onehot[STATE_NAMES.index("carry")] == 1
    assert np.all(f[-5:] == 0)  # not localised
    f = residual_features(obs, action, _snapshot("search", (1.0, -0.75, math.pi / 2)), FIELD)
    np.testing.assert_allclose(f[-5:], [1.0, 1.0 / FIELD.half_length, -0.75 / FIELD.half_width, 0.0, 1.0],
                               atol=1e-6)


def test_combine_corrects_only_the_motion():
    base = np.array([0.9, 0.0, -0.5, 1.0, 0.7], np.float32)
    out = combine(base, np.array([1.0, -0.4, 3.0]), 0.5)
    np.testing.assert_allclose(out, [1.0, -0.2, 0.0, 1.0, 0.7], atol=1e-6)  # clipped sum; delta clipped to 1
    assert base[0] == np.float32(0.9)  # not modified in place
    with pytest.raises(ValueError):
        combine(base, np.zeros(5), 0.5)


def _residual_env(task: str = "empty_goal", scale: float = 0.5, gated: bool = False, field=FIELD):
    from policies.residual_env import ResidualEnv

    return ResidualEnv(gym.make(ENV_IDS[task], field=field), task, field, scale, gated)


def test_residual_env_executes_the_scripted_action_plus_the_shielded_correction():
    env = _residual_env()
    shadow = make_scripted_policy("empty_goal", ScriptedParams(field=FIELD))
    base_env = gym.make(ENV_IDS["empty_goal"], field="challenge_2021")
    feats, _ = env.reset(seed=4)
    obs, _ = base_env.reset(seed=4)
    assert env.observation_space.shape == (RESIDUAL_FEATURE_SIZE,) and env.observation_space.contains(feats)
    assert env.action_space.shape == (RESIDUAL_SIZE,)
    rng = np.random.default_rng(0)
    for _ in range(60):
        base = shadow(obs)
        np.testing.assert_array_equal(feats[OBS_SIZE : OBS_SIZE + 5], base)
        delta = rng.uniform(-1, 1, RESIDUAL_SIZE).astype(np.float32)
        feats, r1, term, trunc, info = env.step(delta)
        obs, r2, *_ = base_env.step(shadow.shield(combine(base, delta, 0.5), base))
        np.testing.assert_array_equal(feats[:OBS_SIZE], obs)
        assert r1 == r2 and info["scripted_state"] in STATE_NAMES
        if term or trunc:
            break
    with pytest.raises(ValueError, match="shape"):
        env.step(np.zeros(5, np.float32))
    with pytest.raises(ValueError, match="finite"):
        env.step(np.array([np.nan, 0, 0], np.float32))


def _ppo(env, zero: bool):
    pytest.importorskip("stable_baselines3")
    from stable_baselines3 import PPO

    from policies.features import ScaledObservation

    model = PPO("MlpPolicy", env, n_steps=64, batch_size=64, n_epochs=1, seed=0, device="cpu",
                policy_kwargs={"features_extractor_class": ScaledObservation, "net_arch": [32, 32]})
    import torch

    with torch.no_grad():
        if zero:
            model.policy.action_net.weight.zero_()
            model.policy.action_net.bias.zero_()
        else:
            model.policy.action_net.weight.normal_(0.0, 0.5)
    return model


def _export(model, path, **meta):
    from policies.export import export_onnx

    return export_onnx(model, path, {"task": "empty_goal", "field": "challenge_2021", "residual_scale": 0.5,
                                     "states": list(STATE_NAMES), **meta}, kind="residual")


def test_gated_features_add_the_pose_std_and_the_look_time():
    from policies.residual import residual_feature_size

    obs = np.zeros(OBS_SIZE, np.float32)
    info = _snapshot("localise", (1.0, 0.0, 0.0), pose_sigma=0.25, look_time=2.5)
    f = residual_features(obs, np.zeros(5, np.float32), info, FIELD, gated=True)
    assert f.shape == (residual_feature_size(True),) == (RESIDUAL_FEATURE_SIZE + 2,)
    np.testing.assert_array_equal(f[:RESIDUAL_FEATURE_SIZE], residual_features(obs, np.zeros(5), info, FIELD))
    np.testing.assert_allclose(f[-2:], [0.25, 0.25])
    f = residual_features(obs, np.zeros(5, np.float32), _snapshot("localise", (1.0, 0.0, 0.0), None, 40.0), FIELD,
                          gated=True)
    np.testing.assert_array_equal(f[-2:], [1.0, 1.0])  # no fit: std 1; both clipped to 1


LAB = FieldGeometry(name="lab_4x3", length=4.0, width=3.0, goal_width=0.7, defense_width=2.0, defense_depth=0.8)
"""A small two-goal field: it has an own defense area (the half field has none)."""


def _rough_pose_near_the_own_area(scripted, steps: int = 5, gate=None):
    """Feed ``scripted`` (empty_goal on ``LAB``) a known but rough pose (std 0.32 m) beside a ball 0.2 m in
    front of the own defense area, for ``steps`` steps; ``gate``: a gated residual's output applied after
    each step. Returns the states."""
    from perception.pose_belief import PoseBelief, PoseHypothesis
    from policies.residual import apply_gate

    pose = Pose2D(-1.0, 0.5, -math.pi / 2)  # facing the ball at (-1.0, 0.0), 0.5 m ahead
    ball = pose.to_local((-1.0, 0.0))
    belief = PoseBelief((PoseHypothesis(pose.x, pose.y, pose.theta, np.diag([0.0512, 0.0512, 0.01])),), known=True)
    states = []
    for i in range(steps):
        obs = encode({"ball": Percept(float(ball[0]), float(ball[1]), cov=np.eye(2) * 1e-4)},
                     Proprioception(time_left=60.0 - i / 30), belief)
        scripted(obs)
        states.append(scripted.state)
        if gate is not None:
            apply_gate(scripted, np.array([0, 0, 0, gate]))
    return states


def test_the_gate_trusts_the_pose_instead_of_localising():
    from policies.residual import apply_gate

    # A ball beside the own defense area with a rough pose: the script stops to sharpen its pose ...
    scripted = make_scripted_policy("empty_goal", ScriptedParams(field=LAB))
    assert _rough_pose_near_the_own_area(scripted)[-1] is State.LOCALISE
    # ... where the distance to the own area that voids the trust is 0, an open gate sends it on at once.
    params = ScriptedParams(field=LAB, localise=LocaliseParams(untrusted_own_area_distance=0.0))
    opened = make_scripted_policy("empty_goal", params)
    states = _rough_pose_near_the_own_area(opened, gate=1.0)
    assert states[-1] is State.APPROACH and states.count(State.LOCALISE) <= 1
    closed = make_scripted_policy("empty_goal", params)
    assert _rough_pose_near_the_own_area(closed, gate=0.4)[-1] is State.LOCALISE  # below the threshold
    scripted = make_scripted_policy("empty_goal", ScriptedParams(field=FIELD))
    assert not apply_gate(scripted, np.array([0, 0, 0, 1.0]))  # search: not a gated state
    assert not scripted.info["pose_trusted"]
    scripted._go(State.LOCALISE, "test")
    assert not apply_gate(scripted, np.array([0, 0, 0, 1.0]))  # no pose to trust
    scripted = make_scripted_policy("empty_goal", params)
    _rough_pose_near_the_own_area(scripted)
    assert scripted.snapshot.pose is not None and scripted.state is State.LOCALISE
    assert not apply_gate(scripted, np.array([0, 0, 1.0]))  # an ungated residual has no gate
    assert apply_gate(scripted, np.array([0, 0, 0, 0.6])) and scripted.info["pose_trusted"]
    scripted._go(State.CARRY, "test")
    assert not scripted.info["pose_trusted"]  # holds until the state leaves approach / localise / capture


def test_a_trusted_pose_counts_for_nothing_with_the_ball_near_the_own_defense_area():
    scripted = make_scripted_policy("empty_goal", ScriptedParams(field=LAB))
    states = _rough_pose_near_the_own_area(scripted, steps=10, gate=1.0)
    assert all(s is State.LOCALISE for s in states[1:])


def test_gated_residual_exports_and_loads(tmp_path):
    from policies.loader import load_onnx_policy
    from policies.onnx_policy import OnnxNetwork, PolicyFileError
    from policies.residual import ResidualPolicy

    env = _residual_env(gated=True)
    assert env.action_space.shape == (4,)
    model = _ppo(env, zero=False)
    path = _export(model, tmp_path / "g.onnx", gate=True)
    net = OnnxNetwork(path)
    assert net.metadata["action_names"] == ["vx", "vy", "omega", "trust_pose"]
    f, _ = env.reset(seed=2)
    sb3, _ = model.predict(f[None], deterministic=True)
    np.testing.assert_allclose(np.clip(net.run(f[None]), -1, 1), sb3, atol=1e-5)
    policy = load_onnx_policy(path, field=FIELD)
    assert isinstance(policy, ResidualPolicy) and policy.gated
    assert policy(np.zeros(OBS_SIZE, np.float32)).shape == (5,) and len(policy.info["delta"]) == 4
    zero = _export(_ppo(_residual_env(gated=True), zero=True), tmp_path / "z.onnx", gate=True)
    with pytest.raises(PolicyFileError, match="gate must be"):
        ResidualPolicy(_export(_ppo(_residual_env(gated=True), zero=True), tmp_path / "b.onnx", gate="yes"), FIELD)
    with pytest.raises(PolicyFileError):  # a gated network in a file that says it is not gated
        ResidualPolicy(_rewrite_gate(zero, tmp_path / "lie.onnx"), FIELD)


def _rewrite_gate(path, out):
    import onnx

    proto = onnx.load(str(path))
    for entry in proto.metadata_props:
        if entry.key == "gate":
            entry.value = "false"
    onnx.save(proto, str(out))
    return out


def test_zero_residual_is_the_scripted_policy(tmp_path):
    from policies.loader import load_onnx_policy
    from policies.residual import ResidualPolicy

    path = _export(_ppo(_residual_env(), zero=True), tmp_path / "zero.onnx")
    policy = load_onnx_policy(path, field=FIELD)
    assert isinstance(policy, ResidualPolicy) and policy.task == "empty_goal"
    scripted = make_scripted_policy("empty_goal", ScriptedParams(field=FIELD))
    env = gym.make(ENV_IDS["empty_goal"], field="challenge_2021")
    for seed in (0, 1):
        obs, _ = env.reset(seed=seed)
        policy.reset()
        scripted.reset()
        for _ in range(150):
            a = policy(obs)
            np.testing.assert_array_equal(a, scripted(obs))
            obs, _, term, trunc, _ = env.step(a)
            if term or trunc:
                break
    assert policy.info["scripted"]["state"] in STATE_NAMES


def test_residual_onnx_matches_sb3(tmp_path):
    from policies.onnx_policy import OnnxNetwork

    env = _residual_env()
    model = _ppo(env, zero=False)
    net = OnnxNetwork(_export(model, tmp_path / "r.onnx"))
    assert net.kind == "residual" and net.metadata["action_names"] == ["vx", "vy", "omega"]
    feats = []
    f, _ = env.reset(seed=2)
    rng = np.random.default_rng(1)
    for _ in range(40):
        feats.append(f)
        f, *_ = env.step(rng.uniform(-1, 1, 3).astype(np.float32))
    feats = np.array(feats, np.float32)
    sb3, _ = model.predict(feats, deterministic=True)
    np.testing.assert_allclose(np.clip(net.run(feats), -1, 1), sb3, atol=1e-5)
    assert np.abs(sb3).max() > 0.05  # a non-trivial correction was compared


def test_residual_files_are_checked(tmp_path):
    from policies.loader import load_onnx_policy
    from policies.onnx_policy import OnnxPolicy, PolicyFileError
    from policies.residual import ResidualPolicy
    from policies.sb3_policy import SB3Policy

    model = _ppo(_residual_env(), zero=True)
    good = _export(model, tmp_path / "good.onnx")
    with pytest.raises(PolicyFileError, match="residual"):
        OnnxPolicy(good)
    with pytest.raises(PolicyFileError, match="retrain"):
        ResidualPolicy(_export(model, tmp_path / "old.onnx", states=["search", "approach"]), FIELD)
    with pytest.raises(PolicyFileError, match="residual_scale"):
        load_onnx_policy(_export(model, tmp_path / "s.onnx", residual_scale=7.0), FIELD)
    with pytest.raises(PolicyFileError, match="task"):
        load_onnx_policy(_export(model, tmp_path / "t.onnx", task="juggle"), FIELD)
    division_b = get_field("division_b")
    policy = load_onnx_policy(good, division_b)  # trained on challenge_2021, played on Division B
    assert policy.field is division_b and policy.scripted.params.field is division_b
    with pytest.raises(ValueError, match="shape"):
        policy(np.zeros(7, np.float32))
    with pytest.raises(ValueError, match="non-finite"):
        policy(np.full(OBS_SIZE, np.nan, np.float32))
    model.save(tmp_path / "r.zip")
    with pytest.raises(PolicyFileError, match="residual"):
        SB3Policy(tmp_path / "r.zip")


def test_train_config_refuses_a_warm_started_residual():
    from policies.train import TrainConfig

    with pytest.raises(ValueError, match="residual"):
        TrainConfig(task="empty_goal", residual=True, bc_episodes=5)
    with pytest.raises(ValueError, match="residual_scale"):
        TrainConfig(task="empty_goal", residual=True, residual_scale=0.0)
    with pytest.raises(ValueError, match="PPO"):
        TrainConfig(task="empty_goal", residual=True, algo="sac")
    with pytest.raises(ValueError, match="gamma"):
        TrainConfig(task="empty_goal", gamma=1.0)
    with pytest.raises(ValueError, match="residual_gate"):
        TrainConfig(task="empty_goal", residual_gate=True)
    with pytest.raises(ValueError, match="failure_reward"):
        TrainConfig(task="empty_goal", failure_reward=1.0)


def test_training_env_takes_the_failure_reward():
    from policies.train import TrainConfig, config_env_factory

    config = TrainConfig(task="defended_goal", residual=True, residual_gate=True, failure_reward=-20.0)
    env = config_env_factory(config)()
    assert env.unwrapped.task.reward.failure == -20.0 and env.unwrapped.task.name == "score_defended_goal"
    assert env.observation_space.shape == (RESIDUAL_FEATURE_SIZE + 2,) and env.action_space.shape == (4,)
    default = config_env_factory(TrainConfig(task="empty_goal"))()
    assert default.unwrapped.task.reward.failure == -5.0 and default.observation_space.shape == (OBS_SIZE,)


def test_train_residual_end_to_end_and_select(tmp_path, capsys):
    pytest.importorskip("stable_baselines3")
    from policies.benchmark import load_policy
    from policies.residual import ResidualPolicy
    from policies.train import TrainConfig, train

    config = TrainConfig(task="grab_ball", timesteps=256, n_envs=2, out=str(tmp_path), eval_freq=256,
                         eval_episodes=1, checkpoint_freq=256, residual=True, progress_bar=False)
    summary = train(config)
    policy = load_policy(summary["onnx"], "grab_ball")
    assert isinstance(policy, ResidualPolicy) and policy.scale == 0.5 and policy.metadata["kind"] == "residual"
    assert policy(np.zeros(OBS_SIZE, np.float32)).shape == (5,)

    spec = importlib.util.spec_from_file_location("select_residual", ROOT / "scripts" / "select_residual.py")
    select = importlib.util.module_from_spec(spec)
    spec.loader.exec_module(select)
    out = tmp_path / "selected" / "grab_ball.onnx"
    assert select.main([str(tmp_path), "--episodes", "2", "--out", str(out)]) == 0
    printed = capsys.readouterr().out
    candidates = 1 + len(list((tmp_path / "checkpoints").glob("*.zip")))  # best_model.zip and the checkpoints
    assert printed.count("median time") == candidates + 1  # and the zero residual
    assert "zero residual: 2/2" in printed  # the scripted policy grabs the ball
    if out.is_file():  # a candidate beat the zero residual
        rows = json.loads(out.with_suffix(".selection.json").read_text())["rows"]
        assert len(rows) == candidates + 1 and all("median_time_s" in r for r in rows)
        assert isinstance(load_policy(out, "grab_ball"), ResidualPolicy)
    else:
        assert "nothing written" in printed
    with pytest.raises(SystemExit):  # not a residual run
        (tmp_path / "mlp").mkdir()
        config = json.loads((tmp_path / "train.json").read_text())
        config["config"]["residual"] = False
        (tmp_path / "mlp" / "train.json").write_text(json.dumps(config))
        select.main([str(tmp_path / "mlp")])


def test_seeded_evaluation_is_repeatable_and_keeps_the_best(tmp_path):
    pytest.importorskip("stable_baselines3", reason="SeededEvaluation is an SB3 callback (the train extra)")
    from policies.seeded_eval import EvalScore, SeededEvaluation, evaluate_on_seeds

    env = _residual_env("grab_ball")
    model = _ppo(env, zero=True)  # the scripted policy: grab_ball succeeds
    make = lambda: _residual_env("grab_ball")  # noqa: E731
    a = evaluate_on_seeds(model, make, [5, 6])
    assert a == evaluate_on_seeds(model, make, [5, 6])
    assert a.trials == 2 and a.successes == 2 and 0 < a.mean_time_s < 10
    assert 0 < a.median_time_s < 10
    assert EvalScore(2, 2, 3.0, 3.0, 0).beats(EvalScore(1, 2, 1.0, 1.0, 0))
    assert EvalScore(2, 2, 3.0, 5.0, 0).beats(EvalScore(2, 2, 4.0, 4.0, 0))  # the median decides
    assert not EvalScore(2, 2, 4.0, 3.0, 0).beats(EvalScore(2, 2, 3.0, 4.0, 0))
    assert EvalScore(2, 2, 3.0, 3.0, 0).beats(EvalScore(2, 2, 3.0, 3.5, 0))  # then the mean
    # With a floor of 2 successes: faster wins if it keeps the floor, more successes do not buy time.
    assert EvalScore(2, 3, 2.0, 2.0, 0).beats(EvalScore(3, 3, 2.5, 2.5, 0), floor=2)
    assert not EvalScore(1, 3, 1.0, 1.0, 0).beats(EvalScore(2, 3, 2.5, 2.5, 0), floor=2)
    assert not EvalScore(3, 3, 2.6, 2.0, 0).beats(EvalScore(2, 3, 2.5, 2.5, 0), floor=2)
    assert EvalScore(3, 3, 2.5, 2.6, 0).beats(EvalScore(2, 3, 2.5, 2.5, 0), floor=2)  # as fast, more successes
    cb = SeededEvaluation(make, [5], eval_freq=1, best_dir=tmp_path / "best", log_dir=tmp_path / "eval")
    first = cb.evaluate_and_keep(model, 0)
    assert (tmp_path / "best" / "best_model.zip").is_file() and cb.best == first
    cb.evaluate_and_keep(model, 10)  # same score: not better, the best stays
    rows = (tmp_path / "eval" / "evaluations.jsonl").read_text().splitlines()
    assert len(rows) == 2 and '"best": true' in rows[0] and '"best": false' in rows[1]
    floored = SeededEvaluation(make, [5], eval_freq=1, best_dir=tmp_path / "b2", log_dir=tmp_path / "e2",
                               success_floor=True)
    floored.evaluate_and_keep(model, 0)
    assert floored.floor == 1
    with pytest.raises(ValueError, match="seed"):
        SeededEvaluation(make, [], eval_freq=1, best_dir=tmp_path, log_dir=tmp_path)


def test_the_robot_program_builds_a_residual_policy_for_its_field(tmp_path):
    from types import SimpleNamespace

    from hardware.cli import build_policy
    from hardware.config import PolicyConfig
    from policies.residual import ResidualPolicy

    path = _export(_ppo(_residual_env(), zero=True), tmp_path / "empty_goal.onnx")
    division_b = get_field("division_b")
    cfg = SimpleNamespace(policy=PolicyConfig(str(path), path), field=division_b, trial=SimpleNamespace(task="empty_goal"))
    policy = build_policy(cfg)
    assert isinstance(policy, ResidualPolicy) and policy.field is division_b
    assert policy.scripted.params.field is division_b


@pytest.mark.parametrize("task", ["grab_ball", "empty_goal", "defended_goal"])
def test_shipped_residual_policies_load_and_complete_a_trial(task):
    from pathlib import Path

    from policies.benchmark import load_policy, make_env, run_trial
    from policies.residual import ResidualPolicy

    path = Path(__file__).resolve().parents[1] / "models" / "policies" / "residual" / f"{task}.onnx"
    policy = load_policy(str(path), task)
    assert isinstance(policy, ResidualPolicy) and policy.task == task and policy.field.name == "challenge_2021"
    result = run_trial(make_env(task, "state", "challenge_2021"), policy, task, seed=0)
    assert result.success, result
