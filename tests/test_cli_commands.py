"""Every documented command (README.md, docs/*.md) run end to end as a user runs it -- the installed
``ssl-blackout`` entry point or ``python <script>`` in a fresh process -- on a tiny budget, so that a missing
install step (an extra that lacks a package a command imports) fails the test suite and with it CI."""

from __future__ import annotations

import json
import math
import os
import subprocess
import sys
from pathlib import Path

import cv2
import numpy as np
import pytest

ROOT = Path(__file__).resolve().parents[1]
DETECTOR = ROOT / "models" / "detector.onnx"


def _entry() -> list[str]:
    """``ssl-blackout`` as pyproject.toml declares it (the script an install makes; an installed script of an
    older checkout may point elsewhere)."""
    try:
        import tomllib
    except ModuleNotFoundError:  # Python 3.10
        import tomli as tomllib
    target = tomllib.loads((ROOT / "pyproject.toml").read_text())["project"]["scripts"]["ssl-blackout"]
    module, func = target.split(":")
    return [sys.executable, "-c", f"import sys; from {module} import {func}; sys.exit({func}())"]


def _run(args: list[str], cwd: Path, timeout: float = 300) -> subprocess.CompletedProcess:
    env = {**os.environ, "PYTHONPATH": os.pathsep.join(p for p in (str(ROOT), os.environ.get("PYTHONPATH")) if p)}
    proc = subprocess.run(args, cwd=cwd, env=env, capture_output=True, text=True, timeout=timeout)
    assert proc.returncode == 0, f"{' '.join(args)} exited {proc.returncode}:\n{proc.stdout[-3000:]}\n{proc.stderr[-3000:]}"
    return proc


def ssl_blackout(*args: str, cwd: Path) -> subprocess.CompletedProcess:
    return _run([*_entry(), *args], cwd)


def python(script: str, *args: str, cwd: Path) -> subprocess.CompletedProcess:
    return _run([sys.executable, str(ROOT / script), *args], cwd)


# --- simulator and policies ---------------------------------------------------------------------------
def test_demo(tmp_path):
    out = ssl_blackout("demo", "--task", "grab_ball", "--max-steps", "15", "--out", "demo", cwd=tmp_path).stdout
    assert (tmp_path / "demo" / "grab_ball.gif").stat().st_size > 0 and "SSLBlackout/GrabBall-v0" in out
    ssl_blackout("demo", "--task", "score_defended_goal", "--format", "png", "--max-steps", "15", "--out", "demo",
                 cwd=tmp_path)
    assert (tmp_path / "demo" / "score_defended_goal.png").stat().st_size > 0


def test_benchmark_with_report(tmp_path):
    proc = ssl_blackout("benchmark", "--policy", "scripted", "--policy", str(ROOT / "models" / "policies" / "residual"),
                        "--task", "grab_ball", "--episodes", "1", "--workers", "1", "--json", "--out", "bench",
                        cwd=tmp_path)
    report = json.loads(proc.stdout)
    assert set(report["results"]) == {"scripted", "residual"}
    assert {p.name for p in (tmp_path / "bench").iterdir()} == {"benchmark.json", "benchmark.md", "success_vs_time.png"}


def test_train_policy_with_progress_bar_then_benchmark_it(tmp_path):
    # The progress bar is on (the default): SB3 needs tqdm and rich for it.
    pytest.importorskip("stable_baselines3")
    proc = ssl_blackout("train", "policy", "--task", "grab_ball", "--timesteps", "64", "--n-envs", "1",
                        "--eval-freq", "2048", "--eval-episodes", "1", "--out", "runs/A", cwd=tmp_path)
    assert "for 2048 steps (asked 64; PPO trains whole rollouts of 2048 steps x 1 envs)" in proc.stdout
    summary = json.loads((tmp_path / "runs" / "A" / "train.json").read_text())
    assert summary["timesteps_trained"] == 2048
    ssl_blackout("benchmark", "--policy", "runs/A/grab_ball.onnx", "--task", "grab_ball", "--episodes", "1",
                 "--workers", "1", cwd=tmp_path)


def test_train_recurrent_from_scratch_resume_it_benchmark_it_and_profile(tmp_path):
    # docs/learning.md's recipe shape on a tiny budget: recurrent PPO, running statistics, curriculum, resume.
    pytest.importorskip("sb3_contrib")
    args = ["train", "policy", "--task", "grab_ball", "--algo", "recurrent-ppo", "--lstm-hidden", "8",
            "--normalize-obs", "--curriculum", "64", "--shaping", "0.5", "--timesteps", "16", "--n-envs", "1",
            "--n-steps", "16", "--eval-freq", "10000", "--eval-episodes", "1", "--out", "runs/R", "--no-progress"]
    ssl_blackout(*args, cwd=tmp_path)
    proc = ssl_blackout(*args, "--resume", cwd=tmp_path)
    assert "for 16 steps, 32 in all" in proc.stdout
    run = tmp_path / "runs" / "R"
    assert (run / "learning_curve.png").is_file() and (run / "logs" / "progress.csv").is_file()
    ssl_blackout("benchmark", "--policy", "runs/R/grab_ball.onnx", "--task", "grab_ball", "--episodes", "1",
                 "--workers", "1", cwd=tmp_path)
    out = python("scripts/train_profile.py", "--algo", "ppo", "recurrent-ppo", "--n-envs", "1", "--steps", "32",
                 "--n-steps", "16", cwd=tmp_path).stdout
    assert out.count("| 1 | 16 | 32 |") == 2


def test_train_on_from_a_shipped_onnx_model_with_a_critic_warmup(tmp_path):
    # docs/learning.md's "train on from a shipped model" command on a tiny budget
    pytest.importorskip("stable_baselines3")
    shipped = str(ROOT / "models" / "policies" / "scratch" / "defended_goal.onnx")
    proc = ssl_blackout("train", "policy", "--task", "defended_goal", "--algo", "ppo", "--normalize-obs",
                        "--init-from", shipped, "--critic-warmup", "200000", "--init-log-std", "-1.5",
                        "--timesteps", "16", "--n-envs", "1", "--n-steps", "16", "--ent-coef", "0.005",
                        "--eval-freq", "10000", "--eval-episodes", "1", "--eval-seed", "0", "--out", "runs/D",
                        "--no-progress", cwd=tmp_path)
    assert "for 16 steps" in proc.stdout
    summary = json.loads((tmp_path / "runs" / "D" / "train.json").read_text())
    assert summary["config"]["init_from"] == shipped and summary["config"]["critic_warmup"] == 200000


def test_train_on_from_the_shipped_move_to_point_zip(tmp_path):
    # docs/learning.md's "train on from the shipped move_to_point model with its critic" on a tiny budget
    pytest.importorskip("stable_baselines3")
    shipped = str(ROOT / "models" / "policies" / "scratch" / "move_to_point.zip")
    proc = ssl_blackout("train", "policy", "--task", "move_to_point", "--field", "division_b", "--rules", "2022",
                        "--algo", "ppo", "--normalize-obs", "--target-frame", "--init-from", shipped,
                        "--timesteps", "16", "--n-envs", "1", "--n-steps", "16", "--ent-coef", "0.005",
                        "--eval-freq", "10000", "--eval-episodes", "1", "--eval-seed", "0", "--out", "runs/M",
                        "--no-progress", cwd=tmp_path)
    assert "for 16 steps" in proc.stdout
    meta = json.loads((tmp_path / "runs" / "M" / "train.json").read_text())["config"]
    assert meta["init_from"] == shipped and meta["target_frame"] is True


# --- perception: detector, calibration, localisation ---------------------------------------------------
def _yolo_folder(root: Path, frames: dict[int, int]) -> None:
    """A YOLO folder of rendered frames: ``frames`` maps frame numbers (the train/val split goes by them) to seeds."""
    from ssl_blackout_env.synthetic_frames import render_items

    (root / "images").mkdir(parents=True)
    (root / "labels").mkdir()
    for number, seed in frames.items():
        item = render_items(1, seed)[0]
        h, w = item.image.shape[:2]
        cv2.imwrite(str(root / "images" / f"frame_{number:04d}.jpg"), item.image)
        lines = [f"{c} {(x1 + x2) / 2 / w:.6f} {(y1 + y2) / 2 / h:.6f} {(x2 - x1) / w:.6f} {(y2 - y1) / h:.6f}"
                 for (x1, y1, x2, y2), c in zip(item.boxes, item.classes) if x2 > x1 and y2 > y1]
        (root / "labels" / f"frame_{number:04d}.txt").write_text("\n".join(lines) + "\n")


def test_train_detector_then_eval_it(tmp_path):
    pytest.importorskip("torch")
    _yolo_folder(tmp_path / "data", {0: 1, 1: 2, 2: 3, 3: 4, 120: 5, 121: 6})  # 120-169: a validation block
    ssl_blackout("train", "detector", "--data", "data", "--out", "det", "--epochs", "1", "--batch-size", "2",
                 "--train-size", "96", "--input-width", "96", "--input-height", "64", "--no-pretrained",
                 "--eval-every", "1", "--threads", "1", "--no-progress", cwd=tmp_path)
    assert (tmp_path / "det" / "best.onnx").is_file() and (tmp_path / "det" / "last.pt").is_file()
    proc = ssl_blackout("eval", "detector", "data", "--split", "val", "--model", "det/best.onnx", "--json", cwd=tmp_path)
    assert "AP" in json.loads(proc.stdout)
    proc = ssl_blackout("eval", "detector", "--synthetic", "2", "--json", cwd=tmp_path)  # the shipped model
    assert "AP50" in json.loads(proc.stdout)


def _chessboard_views(folder: Path, K: np.ndarray, cols: int = 9, rows: int = 6, square: float = 0.025) -> None:
    """Images of a flat chessboard (``cols`` x ``rows`` inner corners) seen by the pinhole camera ``K``."""
    px = 40  # drawing pixels per square
    margin = 2
    drawing = np.full(((rows + 1 + 2 * margin) * px, (cols + 1 + 2 * margin) * px), 255, np.uint8)
    for r in range(rows + 1):
        for c in range(cols + 1):
            if (r + c) % 2 == 0:
                y0, x0 = (r + margin) * px, (c + margin) * px
                drawing[y0 : y0 + px, x0 : x0 + px] = 0
    # drawing pixels -> board metres, centred on the board
    h, w = drawing.shape
    to_m = np.array([[square / px, 0, -w / 2 * square / px], [0, square / px, -h / 2 * square / px], [0, 0, 1]])
    folder.mkdir()
    for i, (ax, ay) in enumerate([(0, 0), (25, 0), (-25, 0), (0, 25), (0, -25), (18, 18), (-18, -18)]):
        R = cv2.Rodrigues(np.radians([ax, 0.0, 0.0]))[0] @ cv2.Rodrigues(np.radians([0.0, ay, 0.0]))[0]
        H = K @ np.column_stack([R[:, 0], R[:, 1], [0.0, 0.0, 0.45]]) @ to_m
        img = cv2.warpPerspective(drawing, H, (640, 480), flags=cv2.INTER_AREA, borderValue=255)
        cv2.imwrite(str(folder / f"view_{i}.png"), cv2.GaussianBlur(img, (0, 0), 0.8))


def test_calibrate_and_eval_localization(tmp_path):
    from perception.camera import DEFAULT_CAMERA, field_to_robot, load_camera
    from perception.field import CHALLENGE_2021

    K = np.array([[600.0, 0, 320], [0, 600, 240], [0, 0, 1]])
    _chessboard_views(tmp_path / "calib_images", K)
    proc = ssl_blackout("calibrate", "intrinsics", "calib_images", "--pattern", "chessboard", "--board", "9x6",
                        "--square", "0.025", "--out", "camera.yaml", cwd=tmp_path)
    assert "RMS reprojection error" in proc.stdout
    assert abs(load_camera(tmp_path / "camera.yaml").K[0, 0] - 600) < 6

    # extrinsics: the field's named landmarks as the mounted camera sees them, robot at (-0.8, 0, 0 deg)
    camera = load_camera(tmp_path / "camera.yaml").with_mount(DEFAULT_CAMERA.mount)
    names = ["goal_pos_post_left", "goal_pos_post_right", "goal_pos_centre", "defense_pos_front_left",
             "defense_pos_front_right", "defense_pos_back_left", "defense_pos_back_right"]
    landmarks = CHALLENGE_2021.landmarks()
    pixels = camera.project(field_to_robot(np.array([landmarks[n] for n in names]), np.array([-0.8, 0.0, 0.0])))
    (tmp_path / "marks.csv").write_text("u,v,landmark\n" + "".join(f"{u:.3f},{v:.3f},{n}\n" for (u, v), n in zip(pixels, names)))
    proc = ssl_blackout("calibrate", "extrinsics", "marks.csv", "--camera", "camera.yaml", "--field", "challenge_2021",
                        "--robot-pose", "-0.8", "0", "0", "--out", "mounted.yaml", cwd=tmp_path)
    mount = load_camera(tmp_path / "mounted.yaml", require_mount=True).mount
    assert abs(mount.height - DEFAULT_CAMERA.mount.height) < 0.005
    assert abs(mount.pitch - DEFAULT_CAMERA.mount.pitch) < math.radians(0.5)

    # samples of the ball on the paper's 30 landmarks (the script also runs `eval localization` on them)
    proc = python("scripts/paper_experiment.py", "--seeds", "1", "--out", "paper", cwd=tmp_path)
    assert "wrote paper/scatter.png" in proc.stdout
    ssl_blackout("calibrate", "ground-regression", "paper/samples.csv", "--camera", "paper/camera_intrinsics.yaml",
                 "--out", "reg.json", cwd=tmp_path)
    assert (tmp_path / "reg.json").is_file()
    proc = ssl_blackout("eval", "localization", "paper/samples.csv", "--camera", "paper/camera_intrinsics.yaml",
                        "--json", cwd=tmp_path)
    assert json.loads(proc.stdout)


# --- the robot program ----------------------------------------------------------------------------------
def test_robot_program_sim_then_replay(tmp_path):
    python("hardware/run_on_robot.py", "--sim", "--task", "grab_ball", "--record", "rec", cwd=tmp_path)
    (run,) = (tmp_path / "rec").iterdir()
    assert (run / "log.jsonl").is_file() and (run / "frames.avi").is_file()
    # a relative path, from the folder holding rec/, as docs/jetson.md shows; the replay is exact
    for replay in (lambda: ssl_blackout("run", "--replay", f"rec/{run.name}", cwd=tmp_path),
                   lambda: python("hardware/run_on_robot.py", "--replay", f"rec/{run.name}", cwd=tmp_path)):
        assert "observations and actions identical" in replay().stderr
    ssl_blackout("run", "--sim", "--task", "grab_ball", "--seed", "1", cwd=tmp_path)
