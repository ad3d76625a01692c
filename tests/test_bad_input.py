"""Malformed input and repeated runs, as a new user makes them: every command refuses with a nonzero exit and
one line on stderr naming the file or the problem (no traceback), and leaves no half-written output; the
simulator's API refuses misuse with one clear error. The perception-side files (camera YAML, detector classes,
images, labels) are covered in test_bad_input_perception.py."""

from __future__ import annotations

import json
import os
import subprocess
import sys
from pathlib import Path

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from perception import observation as ob
from perception.percept import Percept
from ssl_blackout.cli import main

ROOT = Path(__file__).resolve().parents[1]
POLICIES = ROOT / "models" / "policies"


def _one_line_error(capsys, *words: str) -> str:
    """The captured stderr: exactly one line, naming every one of ``words``, and no traceback."""
    err = capsys.readouterr().err.strip()
    assert "Traceback" not in err and len(err.splitlines()) == 1, err
    for w in words:
        assert w in err, f"{w!r} not in {err!r}"
    return err


def _script(args: list[str], cwd: Path) -> subprocess.CompletedProcess:
    env = {**os.environ, "PYTHONPATH": os.pathsep.join(p for p in (str(ROOT), os.environ.get("PYTHONPATH")) if p)}
    return subprocess.run([sys.executable, *args], cwd=cwd, env=env, capture_output=True, text=True, timeout=300)


# --- 1. training outputs ------------------------------------------------------------------------------
TRAIN_POLICY = ["train", "policy", "--task", "grab_ball", "--timesteps", "64", "--n-envs", "1", "--eval-episodes", "1",
                "--no-progress"]


@pytest.mark.parametrize("what", ["policy", "detector"])
def test_training_refuses_an_out_folder_that_holds_a_run(tmp_path, capsys, what):
    out = tmp_path / "runs" / "A"
    out.mkdir(parents=True)
    earlier = out / ("grab_ball.zip" if what == "policy" else "best.pt")
    earlier.write_bytes(b"the earlier run")
    argv = (TRAIN_POLICY if what == "policy" else ["train", "detector", "--data", str(tmp_path), "--epochs", "1"])
    assert main([*argv, "--out", str(out)]) == 2
    _one_line_error(capsys, str(out), "--resume", "--overwrite")
    assert earlier.read_bytes() == b"the earlier run" and sorted(p.name for p in out.iterdir()) == [earlier.name]


def test_overwrite_removes_only_the_runs_outputs(tmp_path):
    from perception.run_outputs import prepare_output_dir
    from policies.train import RUN_OUTPUTS

    for name in ("grab_ball.zip", "grab_ball.onnx", "train.json", "notes.txt"):
        (tmp_path / name).write_text("x")
    (tmp_path / "best").mkdir()
    (tmp_path / "best" / "best_model.zip").write_text("x")
    prepare_output_dir(tmp_path, RUN_OUTPUTS, overwrite=True)
    assert [p.name for p in tmp_path.iterdir()] == ["notes.txt"]
    with pytest.raises(ValueError, match="exclude"):
        prepare_output_dir(tmp_path, RUN_OUTPUTS, overwrite=True, resume=True)


def _actions(policy, n: int = 64) -> np.ndarray:
    rng = np.random.default_rng(0)
    low, high = ob.bounds()
    obs = rng.uniform(np.maximum(low, -5), np.minimum(high, 5), size=(n, ob.OBS_SIZE)).astype(np.float32)
    return np.stack([policy(o) for o in obs])


def test_a_second_run_exports_its_own_model_and_resume_counts_on(tmp_path, capsys):
    pytest.importorskip("stable_baselines3")
    from policies.onnx_policy import OnnxPolicy
    from policies.sb3_policy import SB3Policy

    out = tmp_path / "A"
    # run 1 evaluates at its last step and keeps a best model; run 2 (seed 1) never evaluates
    assert main([*TRAIN_POLICY, "--eval-freq", "2048", "--out", str(out)]) == 0
    first = _actions(OnnxPolicy(out / "grab_ball.onnx"))
    assert main([*TRAIN_POLICY, "--eval-freq", "1000000", "--seed", "1", "--overwrite", "--out", str(out)]) == 0
    onnx = OnnxPolicy(out / "grab_ball.onnx")
    assert onnx.metadata["seed"] == 1 and onnx.metadata["exported"] == "final"
    second = _actions(onnx)
    assert not np.allclose(second, first, atol=1e-3)
    np.testing.assert_allclose(second, _actions(SB3Policy(out / "grab_ball.zip")), atol=1e-4)
    assert not (out / "best").exists()
    capsys.readouterr()

    assert main([*TRAIN_POLICY, "--eval-freq", "2048", "--seed", "1", "--resume", "--out", str(out)]) == 0
    printed = capsys.readouterr().out
    assert "for 2048 steps" in printed and "4096 in all" in printed
    summary = json.loads((out / "train.json").read_text())
    assert summary["timesteps_trained"] == 4096 and summary["config"]["init_from"] == str(out / "grab_ball.zip")
    rows = [json.loads(line) for line in (out / "eval" / "evaluations.jsonl").read_text().splitlines()]
    assert [r["timesteps"] for r in rows] == [2048, 4096]  # the resumed model first, then after 2,048 more steps
    assert main([*TRAIN_POLICY, "--seed", "2", "--resume", "--out", str(out)]) == 2
    _one_line_error(capsys, "seed")


# --- 3., 4. recordings and replay ----------------------------------------------------------------------
def test_a_replay_that_diverges_exits_1_naming_the_first_frame(tmp_path, capsys):
    from hardware.cli import main as robot_main

    robot_main(["--sim", "--task", "grab_ball", "--record", str(tmp_path / "rec"), "--max-frames", "30"])
    (run,) = (tmp_path / "rec").iterdir()
    header = json.loads((run / "log.jsonl").read_text().splitlines()[0])
    assert header["config"]["trial"]["goal_hint"] is not None  # what the loop consumed, recorded
    capsys.readouterr()
    assert robot_main(["--replay", str(run)]) == 0
    assert "30 frames, observations and actions identical" in capsys.readouterr().err

    lines = (run / "log.jsonl").read_text().splitlines()
    for i, line in enumerate(lines):
        rec = json.loads(line)
        if rec.get("type") == "frame" and rec["index"] == 12:
            rec["observation"][2] += 0.25  # ball.x
            lines[i] = json.dumps(rec)
    (run / "log.jsonl").write_text("\n".join(lines) + "\n")
    assert robot_main(["--replay", str(run)]) == 1
    err = capsys.readouterr().err
    assert "diverges from the recording" in err and "frame 12: observation[2] (ball.x)" in err


def test_recordings_started_in_the_same_second_get_their_own_folders(tmp_path):
    from concurrent.futures import ThreadPoolExecutor

    from hardware.runner import Recorder, new_run_dir

    with ThreadPoolExecutor(3) as pool:
        dirs = list(pool.map(lambda _: new_run_dir(tmp_path, "2026-12-16_141354"), range(3)))
    assert sorted(d.name for d in dirs) == ["2026-12-16_141354", "2026-12-16_141354_2", "2026-12-16_141354_3"]
    Recorder(dirs[0], video=False).close()
    with pytest.raises(FileExistsError):
        Recorder(dirs[0], video=False)  # never over another run's log


# --- 5. tracebacks where one line belongs -------------------------------------------------------------
def _robot_config(tmp_path: Path, **sections: dict) -> Path:
    from perception.camera import DEFAULT_CAMERA, save_camera

    save_camera(DEFAULT_CAMERA, tmp_path / "camera.yaml")
    (tmp_path / "frames").mkdir(exist_ok=True)
    base = {
        "camera": {"calibration": "camera.yaml", "kind": "images", "path": "frames"},
        "perception": {"detector": str(ROOT / "models" / "detector.onnx")},
        "policy": {"model": "scripted:grab_ball"},
        "trial": {"task": "grab_ball"},
        "link": {"kind": "dry-run"},
        "start": {"kind": "immediate"},
    }
    for name, values in sections.items():
        base[name] = {**base[name], **values}
    text = "".join(f"[{name}]\n" + "".join(f"{k} = {json.dumps(v)}\n" for k, v in values.items())
                   for name, values in base.items())
    path = tmp_path / "robot.toml"
    path.write_text(text)
    return path


def test_a_missing_serial_device_is_one_line_and_exit_2(tmp_path, capsys):
    config = _robot_config(tmp_path, link={"kind": "serial", "device": str(tmp_path / "ttyNOPE"), "baud": 115200})
    assert main(["run", "--config", str(config)]) == 2
    _one_line_error(capsys, "ttyNOPE", "serial")


def test_demo_mp4_without_imageio_ffmpeg(tmp_path, capsys, monkeypatch):
    monkeypatch.setitem(sys.modules, "imageio_ffmpeg", None)  # import imageio_ffmpeg raises ImportError
    out = tmp_path / "demo"
    assert main(["demo", "--task", "grab_ball", "--format", "mp4", "--max-steps", "3", "--out", str(out)]) == 2
    _one_line_error(capsys, "imageio-ffmpeg")
    assert not out.exists()


def test_fit_noise_model_plot_into_a_folder(tmp_path):
    (tmp_path / "plots").mkdir()
    proc = _script([str(ROOT / "scripts" / "fit_noise_model.py"), "--scenes", "10", "--frames", "3", "--warmup", "0",
                    "--model", "ground_truth", "--out", "fit.json", "--plot", "plots"], tmp_path)
    assert proc.returncode == 0, proc.stderr
    assert (tmp_path / "plots" / "noise_model.png").is_file() and not (tmp_path / "plots.png").exists()
    assert f"wrote fit.json and {Path('plots') / 'noise_model.png'}" in proc.stdout
    proc = _script([str(ROOT / "scripts" / "fit_noise_model.py"), "--model", "ground_truth", "--plot", "fit.txt"],
                   tmp_path)
    assert proc.returncode != 0 and "Traceback" not in proc.stderr and "--plot fit.txt" in proc.stderr


# --- 6. silent wrong answers --------------------------------------------------------------------------
def test_benchmark_refuses_a_policy_of_another_task(capsys):
    model = POLICIES / "grab_ball.onnx"
    assert main(["benchmark", "--policy", str(model), "--task", "empty_goal", "--episodes", "1", "--workers", "1"]) == 2
    _one_line_error(capsys, str(model), "'grab_ball'", "'empty_goal'")


def test_robot_refuses_a_model_of_another_task(tmp_path, capsys):
    model = POLICIES / "empty_goal.onnx"
    config = _robot_config(tmp_path, policy={"model": str(model)}, trial={"task": "grab_ball"})
    assert main(["run", "--config", str(config)]) == 2
    _one_line_error(capsys, str(model), "'empty_goal'", "'grab_ball'")


def test_step_after_the_episode_ended_raises():
    import gymnasium as gym
    from gymnasium.error import ResetNeeded

    import ssl_blackout_env  # noqa: F401
    from ssl_blackout_env.demo_cli import TrueStateController

    env = gym.make("SSLBlackout/GrabBall-v0", field="challenge_2021")
    env.reset(seed=0)
    controller = TrueStateController()
    for _ in range(600):
        _, _, terminated, truncated, info = env.step(controller.action(env))
        if terminated:
            break
    assert terminated and info["success"]
    with pytest.raises(ResetNeeded, match="reset"):
        env.step(controller.action(env))
    env.reset(seed=1)
    env.step(controller.action(env))  # a reset clears it


@pytest.mark.parametrize("options, match", [(5, "dict"), ({"bogus": 1}, "bogus")])
def test_reset_refuses_bad_options(options, match):
    from ssl_blackout_env.env import SSLBlackoutEnv

    with pytest.raises(ValueError, match=match):
        SSLBlackoutEnv().reset(seed=0, options=options)


# --- 7. the observation encoder, property-based -------------------------------------------------------
_floats = st.floats(allow_nan=True, allow_infinity=True, width=64)
_finite = st.floats(min_value=-1e6, max_value=1e6)


@st.composite
def _percepts(draw):
    out = {}
    for slot in draw(st.lists(st.sampled_from(ob.SLOTS), unique=True)):
        a, b, c = draw(_floats), draw(_floats), draw(_floats)
        cov = np.array([[a, c], [c, b]])
        out[slot] = Percept(draw(_finite), draw(_finite), cov, visible=draw(st.booleans()), age=draw(_floats))
    return out


@settings(max_examples=300, deadline=None)
@given(_percepts(), st.tuples(_floats, _floats, _floats, st.booleans(), _floats))
def test_encoder_gives_a_bounded_vector_that_decodes_or_refuses(percepts, proprio_values):
    proprio = ob.Proprioception(*proprio_values)
    try:
        obs = ob.encode(percepts, proprio)
    except ValueError as exc:  # numpy's LinAlgError (a covariance it cannot take) is one too
        assert str(exc)
        return
    low, high = ob.bounds()
    assert obs.dtype == np.float32 and obs.shape == (ob.OBS_SIZE,)
    assert np.all(obs >= low) and np.all(obs <= high), obs
    slots, p, _ = ob.decode(obs)
    for slot in ob.SLOTS:
        view, percept = slots[slot], percepts.get(slot)
        assert view.known == (percept is not None)
        if percept is None:
            assert (view.x, view.y, view.age, view.sigma) == (0.0, 0.0, ob.MAX_AGE, ob.MAX_SIGMA)
            continue
        assert view.visible == bool(percept.visible)
        assert view.x == pytest.approx(np.clip(percept.x, -ob.MAX_RANGE, ob.MAX_RANGE), rel=1e-6, abs=1e-6)
        assert view.y == pytest.approx(np.clip(percept.y, -ob.MAX_RANGE, ob.MAX_RANGE), rel=1e-6, abs=1e-6)
        assert view.age == pytest.approx(np.clip(percept.age, 0.0, ob.MAX_AGE), rel=1e-6, abs=1e-6)
    assert p.ball_sensor == proprio.ball_sensor
    assert p.time_left == pytest.approx(np.clip(proprio.time_left, 0.0, ob.MAX_TIME), rel=1e-6)
