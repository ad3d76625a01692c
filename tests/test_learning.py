"""From-scratch training infrastructure (docs/learning.md): RecurrentPPO trained and exported with its
LSTM state as ONNX inputs/outputs, checked against SB3 step by step over a whole trial; running observation
statistics inside the network; the curriculum's starts; the CSV log, learning curve and --resume. All
trainings are a few dozen steps."""

from __future__ import annotations

import csv
import json
import math

import numpy as np
import pytest

pytest.importorskip("stable_baselines3")
pytest.importorskip("sb3_contrib")

from perception.field import get_field  # noqa: E402
from policies.train import TrainConfig, train  # noqa: E402

TINY = dict(timesteps=32, n_envs=1, n_steps=16, eval_freq=10**6, eval_episodes=1, checkpoint_freq=10**6,
            progress_bar=False)


def _tiny_run(tmp_path, name: str, **kw):
    config = TrainConfig(**{**TINY, "out": str(tmp_path / name), **kw})
    return config, train(config)


@pytest.fixture(scope="module")
def recurrent_run(tmp_path_factory):
    tmp = tmp_path_factory.mktemp("recurrent")
    return _tiny_run(tmp, "grab", task="grab_ball", algo="recurrent-ppo", normalize_obs=True, lstm_hidden=16, seed=3)


def test_recurrent_onnx_matches_sb3_step_by_step_over_a_whole_trial(recurrent_run):
    from sb3_contrib import RecurrentPPO

    from policies.benchmark import make_env
    from policies.loader import load_onnx_policy
    from policies.sb3_policy import SB3Policy

    config, summary = recurrent_run
    assert summary["timesteps_trained"] == 32
    policy = load_onnx_policy(summary["onnx"], field=get_field(config.field_name), task="grab_ball")
    assert policy.recurrent and policy.metadata["recurrent"] == {"layers": 1, "hidden": 16}
    assert policy.metadata["algo"] == "recurrent-ppo"
    model = RecurrentPPO.load(summary["final_model"], device="cpu")
    zip_policy = SB3Policy(summary["final_model"])
    env = make_env("grab_ball", "state", config.field_name)
    stateless_differs = False
    for trial, seed in enumerate((11, 12)):  # the second trial checks that reset() zeroes the state
        obs, _ = env.reset(seed=seed)
        policy.reset()
        zip_policy.reset()
        state, start, steps = None, np.ones(1, dtype=bool), 0
        while True:
            expected, state = model.predict(obs, state=state, episode_start=start, deterministic=True)
            start = np.zeros(1, dtype=bool)
            got = policy(obs)
            np.testing.assert_allclose(got, expected, atol=2e-5, err_msg=f"trial {trial} step {steps}")
            np.testing.assert_allclose(zip_policy(obs), expected, atol=1e-6)
            if steps in (50, 500):
                fresh = load_onnx_policy(summary["onnx"], field=get_field(config.field_name))
                stateless_differs |= not np.allclose(fresh(obs), got, atol=1e-4)
            obs, _, terminated, truncated, _ = env.step(got)
            steps += 1
            if terminated or truncated:
                break
        assert steps > 100
    env.close()
    assert stateless_differs, "the carried LSTM state never changed an action: the test would not see a lost state"


def test_recurrent_policy_runs_batches_and_refuses_a_changed_batch(recurrent_run):
    from policies.loader import load_onnx_policy
    from perception.observation import OBS_SIZE

    config, summary = recurrent_run
    policy = load_onnx_policy(summary["onnx"], field=get_field(config.field_name))
    obs = np.random.default_rng(0).normal(size=(3, OBS_SIZE)).astype(np.float32)
    first = policy.act_batch(obs)
    assert first.shape == (3, 5)
    with pytest.raises(ValueError, match="reset"):
        policy.act_batch(obs[:2])
    policy.reset()
    np.testing.assert_allclose(policy.act_batch(obs), first, atol=1e-6)
    single = load_onnx_policy(summary["onnx"], field=get_field(config.field_name))
    np.testing.assert_allclose(single.act_batch(obs[1:2]), first[1:2], atol=1e-5)  # rows are independent


def test_feed_forward_export_refuses_a_recurrent_model(recurrent_run, tmp_path):
    from sb3_contrib import RecurrentPPO

    from policies.export import export_onnx

    model = RecurrentPPO.load(recurrent_run[1]["final_model"], device="cpu")
    with pytest.raises(ValueError, match="recurrent_export"):
        export_onnx(model, tmp_path / "x.onnx")


def test_running_normalization_matches_numpy_and_is_exported(tmp_path):
    import gymnasium as gym
    import torch
    from stable_baselines3 import PPO

    from perception.observation import OBS_SIZE
    from policies.features import observation_scale
    from policies.obs_norm import PRIOR_COUNT, RunningNormalization, normalizers
    from policies.loader import load_onnx_policy

    norm = RunningNormalization(gym.spaces.Box(-np.inf, np.inf, (OBS_SIZE,), np.float32))
    rng = np.random.default_rng(1)
    a, b = rng.normal(2.0, 3.0, (50, OBS_SIZE)), rng.normal(-1.0, 0.5, (70, OBS_SIZE))
    norm.update(a)
    norm.update(b)
    # The prior (mean 0, var scale^2, weight PRIOR_COUNT) merged with all 120 samples.
    scale2 = observation_scale().astype(np.float64) ** 2
    data = np.concatenate([a, b])
    n = len(data)
    mean = data.sum(0) / (PRIOR_COUNT + n)
    second = (PRIOR_COUNT * scale2 + (data**2).sum(0)) / (PRIOR_COUNT + n)
    np.testing.assert_allclose(norm.mean.numpy(), mean, rtol=1e-4, atol=1e-5)
    np.testing.assert_allclose(norm.var.numpy(), second - mean**2, rtol=1e-4, atol=1e-4)
    assert float(norm.count) == PRIOR_COUNT + n
    x = torch.as_tensor(data[:4], dtype=torch.float32)
    assert torch.all(norm(x).abs() <= 5.0)

    config, summary = _tiny_run(tmp_path, "norm", task="move_to_point", normalize_obs=True, seed=1)
    model = PPO.load(summary["final_model"], device="cpu")
    (stats,) = normalizers(model)
    assert float(stats.count) > PRIOR_COUNT  # the callback folded the training observations in
    policy = load_onnx_policy(summary["onnx"], field=get_field(config.field_name))
    obs = rng.normal(0, 2, (8, OBS_SIZE)).astype(np.float32)
    expected = np.stack([model.predict(o, deterministic=True)[0] for o in obs])
    np.testing.assert_allclose(policy.act_batch(obs), expected, atol=1e-5)


def test_curriculum_starts_near_the_ball_and_widens_to_the_tasks_own():
    from policies.benchmark import make_env
    from policies.curriculum import CURRICULUM_MIN_FRACTION, StartCurriculum, easier_start

    env = make_env("empty_goal", "state", "challenge_2021")
    task = env.unwrapped.task
    start = task.sample_start(np.random.default_rng(5))
    assert easier_start(task, start, 1.0) is start
    easy = easier_start(task, start, 0.0)
    d0 = math.dist(start.robot[:2], start.ball)
    d1 = math.dist(easy.robot[:2], easy.ball)
    assert easy.ball == start.ball and d1 == pytest.approx(max(CURRICULUM_MIN_FRACTION * d0, task.min_ball_distance + 0.05))
    if easy is not start:  # facing the ball at level 0
        assert math.atan2(easy.ball[1] - easy.robot[1], easy.ball[0] - easy.robot[0]) == pytest.approx(easy.robot[2])
    wrapped = StartCurriculum(env)
    distances = {}
    for level in (0.0, 1.0):
        wrapped.set_curriculum_level(level)
        ds = []
        for seed in range(8):
            wrapped.reset(seed=seed)
            w = env.unwrapped.world
            ds.append(math.hypot(w.robot_x - w.ball_x, w.robot_y - w.ball_y))
        distances[level] = np.mean(ds)
    assert distances[0.0] < 0.5 * distances[1.0]
    env.close()

    mtp = make_env("move_to_point", "state", "challenge_2021").unwrapped.task
    start = mtp.sample_start(np.random.default_rng(2))
    easy = easier_start(mtp, start, 0.0)
    assert easy.robot == start.robot and math.dist(easy.target, start.robot[:2]) < math.dist(start.target, start.robot[:2])


def test_curriculum_aim_from_the_command_line_to_the_run_record(tmp_path):
    import argparse
    import json

    from policies.train import add_arguments, config_from_args

    parser = argparse.ArgumentParser()
    add_arguments(parser)
    args = parser.parse_args(["--task", "empty_goal", "--curriculum", "64", "--curriculum-aim", "goal", "--out", "x"])
    assert config_from_args(args).curriculum_aim == "goal"
    with pytest.raises(SystemExit):
        parser.parse_args(["--task", "empty_goal", "--curriculum-aim", "net"])
    hold = parser.parse_args(["--task", "move_to_point", "--hold-reward", "0.5", "--out", "x"])
    assert config_from_args(hold).hold_reward == 0.5
    bonus = parser.parse_args(["--task", "move_to_point", "--still-bonus", "0.3", "--out", "x"])
    assert config_from_args(bonus).still_bonus == 0.3
    close = parser.parse_args(["--task", "move_to_point", "--close-reward", "2", "--out", "x"])
    assert config_from_args(close).close_reward == 2.0
    frame = parser.parse_args(["--task", "move_to_point", "--normalize-obs", "--target-frame", "--out", "x"])
    assert config_from_args(frame).target_frame and not config_from_args(close).target_frame
    config, summary = _tiny_run(tmp_path, "aim", task="empty_goal", curriculum_steps=64, curriculum_aim="goal")
    assert summary["timesteps_trained"] == 32
    assert json.loads((tmp_path / "aim" / "train.json").read_text())["config"]["curriculum_aim"] == "goal"


def test_curriculum_aimed_at_the_goal_starts_behind_the_ball_facing_the_goal():
    from policies.benchmark import make_env
    from policies.curriculum import CURRICULUM_MIN_FRACTION, StartCurriculum, easier_start

    env = make_env("defended_goal", "state", "challenge_2021")
    task = env.unwrapped.task
    checked = 0
    for seed in range(200):
        start = task.sample_start(np.random.default_rng(seed))
        easy = easier_start(task, start, 0.0, aim="goal")
        # every start stays inside the field lines (a robot behind a ball near a touch line would not)
        assert task.field.in_field(easy.robot[:2], -task.start_margin + 1e-9)
        behind = easier_start(task, start, 0.0)
        if easy is start or easy.robot[:2] == behind.robot[:2]:
            continue  # taken by the defender or a defense area, or outside the field: no aimed spot
        checked += 1
        goal = (start.target_side * task.field.half_length, 0.0)
        rx, ry, th = easy.robot
        # on the line from the goal's centre through the ball, beyond the ball, facing the goal's centre
        assert math.dist(goal, (rx, ry)) == pytest.approx(math.dist(goal, easy.ball) + math.dist(easy.ball, (rx, ry)))
        assert math.atan2(goal[1] - ry, goal[0] - rx) == pytest.approx(th, abs=1e-9)
        d0 = math.dist(start.robot[:2], start.ball)  # as far from the ball as the curriculum keeps
        assert math.dist((rx, ry), easy.ball) == pytest.approx(
            min(d0, max(CURRICULUM_MIN_FRACTION * d0, task.min_ball_distance + 0.05)))
    assert checked >= 80
    with pytest.raises(ValueError, match="curriculum aim"):
        StartCurriculum(env, aim="net")
    from policies.train import TrainConfig

    with pytest.raises(ValueError, match="curriculum_aim"):
        TrainConfig(task="defended_goal", curriculum_aim="net")
    env.close()


def test_shaping_weight_scales_only_the_potential_terms():
    from policies.scratch import shaped_reward
    from ssl_blackout_env.tasks import RewardConfig

    none, half = shaped_reward(0.0, failure=-3.0), shaped_reward(0.5)
    assert (none.approach, none.face, none.ball_progress, none.failure) == (0.0, 0.0, 0.0, -3.0)
    assert half.ball_progress == RewardConfig().ball_progress / 2 and half.success == RewardConfig().success
    assert shaped_reward(1.0) == RewardConfig()
    with pytest.raises(ValueError, match="shaping"):
        TrainConfig(task="grab_ball", shaping=-1.0)
    assert shaped_reward(1.0, hold=0.5).hold == 0.5 and shaped_reward(1.0).hold == 0.0
    with pytest.raises(ValueError, match="hold_reward is for move_to_point only"):
        TrainConfig(task="grab_ball", hold_reward=0.5)
    with pytest.raises(ValueError, match="hold_reward must be"):
        TrainConfig(task="move_to_point", hold_reward=float("nan"))
    assert shaped_reward(1.0, still=0.3).still == 0.3 and shaped_reward(1.0).still == 0.0
    with pytest.raises(ValueError, match="still_bonus is for move_to_point only"):
        TrainConfig(task="empty_goal", still_bonus=0.3)
    with pytest.raises(ValueError, match="still_bonus must be"):
        TrainConfig(task="move_to_point", still_bonus=-0.1)
    assert shaped_reward(1.0, close=2.0).close == 2.0 and shaped_reward(1.0).close == 0.0
    with pytest.raises(ValueError, match="close_reward is for move_to_point only"):
        TrainConfig(task="defended_goal", close_reward=2.0)
    with pytest.raises(ValueError, match="close_reward must be"):
        TrainConfig(task="move_to_point", close_reward=float("inf"))
    with pytest.raises(ValueError, match="recurrent-ppo"):
        TrainConfig(task="grab_ball", algo="recurrent-ppo", bc_episodes=3)


def test_csv_log_learning_curve_and_resume_continue_the_run(tmp_path):
    kw = dict(task="grab_ball", algo="recurrent-ppo", lstm_hidden=8, curriculum_steps=64, shaping=0.5,
              eval_freq=16, timesteps=16)
    config, first = _tiny_run(tmp_path, "run", **kw)
    out = tmp_path / "run"
    assert (out / "learning_curve.png").stat().st_size > 0 and first["learning_curve"] == str(out / "learning_curve.png")
    rows = list(csv.DictReader(open(out / "logs" / "progress.csv")))
    assert rows and rows[-1]["time/total_timesteps"] == "16" and rows[-1]["train/curriculum_level"] == "0.0"
    again = train(TrainConfig(**{**TINY, **kw, "out": str(out)}), resume=True)
    assert again["timesteps_trained"] == 32 and again["timesteps_this_run"] == 16
    rows = list(csv.DictReader(open(out / "logs" / "progress.csv")))
    assert [r["time/total_timesteps"] for r in rows] == ["16", "32"]
    assert rows[-1]["train/curriculum_level"] == str(16 / 64)  # the level counts on from the resumed steps
    evals = [json.loads(line) for line in (out / "eval" / "evaluations.jsonl").read_text().splitlines()]
    assert [e["timesteps"] for e in evals] == [16, 16, 32]  # the resumed model is evaluated first
    with pytest.raises(ValueError, match="lstm_hidden"):
        train(TrainConfig(**{**TINY, **kw, "out": str(out), "lstm_hidden": 4}), resume=True)


def test_robot_program_runs_a_recurrent_policy_in_the_simulator(recurrent_run, tmp_path, monkeypatch):
    import argparse

    from hardware import cli as robot
    from policies.onnx_policy import OnnxPolicy

    resets = []
    original = OnnxPolicy.reset
    monkeypatch.setattr(OnnxPolicy, "reset", lambda self: (resets.append(self.recurrent), original(self))[1])
    config = tmp_path / "robot.toml"
    config.write_text(f'[policy]\nmodel = "{recurrent_run[1]["onnx"]}"\n\n[trial]\ntask = "grab_ball"\n')
    parser = argparse.ArgumentParser()
    robot.add_arguments(parser)
    args = parser.parse_args(["--sim", "--config", str(config), "--max-frames", "20", "--seed", "4"])
    result, _ = robot.run(args, log=lambda *a, **k: None)
    assert result.outcome == "end_of_stream" and result.started and result.running_frames > 5
    assert resets == [True]  # the runner reset the recurrent policy's state at START


def test_train_horizon_truncates_training_trials_only():
    from policies.train import config_env_factory

    config = TrainConfig(task="grab_ball", out="unused", train_horizon=0.5)
    for training, steps in ((True, 15), (False, None)):
        env = config_env_factory(config, training=training)()
        env.reset(seed=0)
        zero = np.zeros(env.action_space.shape, dtype=np.float32)
        i = 0
        while i < 40:
            i += 1
            _, _, terminated, truncated, _ = env.step(zero)
            if terminated or truncated:
                break
        if steps is None:  # the evaluation env runs the rules' whole trial
            assert not (terminated or truncated)
        else:
            assert (i, terminated, truncated) == (steps, False, True)
        env.close()
    for bad in (0.0, -1.0, float("nan"), 61.0):
        with pytest.raises(ValueError, match="train_horizon"):
            TrainConfig(task="grab_ball", out="unused", train_horizon=bad)


def test_max_hours_stops_the_run_and_still_exports_it(tmp_path):
    config, summary = _tiny_run(tmp_path, "stop", task="grab_ball", timesteps=4096, max_hours=1e-9)
    assert summary["stopped"] == "max_hours"
    assert 0 < summary["timesteps_this_run"] < 4096
    out = tmp_path / "stop"
    for name in ("grab_ball.zip", "grab_ball.onnx", "train.json", "learning_curve.png"):
        assert (out / name).is_file(), name
    assert json.loads((out / "train.json").read_text())["stopped"] == "max_hours"
    with pytest.raises(ValueError, match="max_hours"):
        TrainConfig(task="grab_ball", out="unused", max_hours=0.0)


def test_sigterm_ends_learning_at_the_next_step_and_restores_the_handler():
    import os
    import signal

    from policies.scratch import StopTraining

    before = signal.getsignal(signal.SIGTERM)
    stop = StopTraining()
    stop._on_training_start()
    assert stop._on_step() is True
    os.kill(os.getpid(), signal.SIGTERM)
    assert stop._on_step() is False and stop.reason == "SIGTERM"
    stop._on_training_end()
    assert signal.getsignal(signal.SIGTERM) is before


def test_export_checkpoint_script_exports_a_saved_model_of_a_run(tmp_path):
    import importlib.util
    from pathlib import Path

    from policies.onnx_policy import OnnxPolicy

    config, summary = _tiny_run(tmp_path, "run", task="grab_ball", normalize_obs=True)
    path = Path(__file__).resolve().parents[1] / "scripts" / "export_checkpoint.py"
    spec = importlib.util.spec_from_file_location("export_checkpoint", path)
    script = importlib.util.module_from_spec(spec)
    spec.loader.exec_module(script)
    onnx = tmp_path / "shipped" / "grab_ball.onnx"
    run_args = ["--task", "grab_ball", "--normalize-obs", "--timesteps", "32", "--out", str(tmp_path / "run")]
    assert script.main([summary["final_model"], "--onnx", str(onnx), "--", *run_args]) == 0
    policy = OnnxPolicy(onnx)
    assert policy.metadata["task"] == "grab_ball" and policy.metadata["exported"] == "checkpoint"
    assert policy.metadata["model_timesteps"] == summary["timesteps_trained"]
    assert script.main([str(tmp_path / "missing.zip"), "--onnx", str(onnx), "--", *run_args]) == 2
    # a model copied away from its run: exported, the learning curve left out
    elsewhere = run_args[:-1] + [str(tmp_path / "no_such_run")]
    assert script.main([summary["final_model"], "--onnx", str(tmp_path / "copy.onnx"), "--", *elsewhere]) == 0
    assert (tmp_path / "copy.onnx").is_file() and not (tmp_path / "no_such_run").exists()
    assert script.main([summary["final_model"], "--onnx", str(onnx)]) == 2


def test_init_from_keeps_the_loaded_std_unless_init_log_std_is_given(tmp_path):
    from stable_baselines3 import PPO

    _, first = _tiny_run(tmp_path, "first", task="move_to_point", init_log_std=-0.5)
    loaded = PPO.load(first["final_model"], device="cpu").policy.log_std.detach().numpy()
    _, kept = _tiny_run(tmp_path, "kept", task="move_to_point", init_from=first["final_model"], learning_rate=1e-12)
    _, reset = _tiny_run(tmp_path, "reset", task="move_to_point", init_from=first["final_model"], init_log_std=-2.0,
                         learning_rate=1e-12)
    kept_std = PPO.load(kept["final_model"], device="cpu").policy.log_std.detach().numpy()
    reset_std = PPO.load(reset["final_model"], device="cpu").policy.log_std.detach().numpy()
    np.testing.assert_allclose(kept_std, loaded, atol=1e-6)
    np.testing.assert_allclose(reset_std, -2.0, atol=1e-6)
    with pytest.raises(ValueError, match="SAC's std"):
        TrainConfig(task="grab_ball", algo="sac", out=str(tmp_path / "s"), init_from=first["final_model"],
                    init_log_std=-2.0)
