"""The robot loop: start gating, trial ends, safety on exceptions, replay of rendered frames through the
real pipeline and policy (a recorded run replays identically), and the simulator in the loop over the real
UDP link and TCP camera stream; the self-localiser's belief logged in the recording and reproduced by a replay."""

from __future__ import annotations

import io
import socket
import subprocess
import sys
import time
from argparse import Namespace
from pathlib import Path

import cv2
import numpy as np
import pytest

from hardware.camera_source import Frame, FrameSource, EndOfStream
from hardware.cli import build_localiser
from hardware.cli import run as cli_run
from hardware.config import ConfigError, parse_config
from hardware.links import DryRunLink, RobotState
from hardware.runner import (
    KeyboardSignal,
    QueueSignal,
    Recorder,
    Runner,
    StageTimer,
    UdpRefereeSignal,
    parse_referee,
    read_log,
)
from hardware.watchdog import Watchdog
from perception import observation as layout
from perception.action import CommandLimits
from perception.camera import DEFAULT_CAMERA, save_camera
from perception.field import BALL
from perception.percept import Percept
from perception.pipeline import PipelineOutput
from perception.pose_belief import PoseBelief, PoseHypothesis

ROOT = Path(__file__).resolve().parents[1]
SHIPPED_MODEL = ROOT / "models" / "detector.onnx"
LIMITS = CommandLimits()
BALL_XY = (1.0, 0.25)  # robot frame, m


# --- helpers ------------------------------------------------------------------------------------------
class ListSource(FrameSource):
    def __init__(self, n: int, fps: float = 30.0) -> None:
        self.n, self.fps, self.i = n, fps, 0

    def read(self, timeout):
        if self.i >= self.n:
            raise EndOfStream()
        f = Frame(np.zeros((48, 64, 3), np.uint8), self.i / self.fps, self.i)
        self.i += 1
        return f


class BallPipeline:
    """Reports a ball straight ahead every frame (the loop's logic, not perception, is under test here)."""

    def __init__(self) -> None:
        self.resets = []

    def process(self, frame, odometry, dt):
        return PipelineOutput({"ball": Percept(0.8, 0.0)}, (), (), (), {"total": 0.1})

    def reset(self, goal_hint=None):
        self.resets.append(goal_hint)


def forward_policy(obs):
    return np.array([0.4, 0.0, 0.0, 1.0, -1.0])


def make_runner(source, link, start, task="empty_goal", policy=forward_policy, pipeline=None, **kw):
    wd = Watchdog(link, timeout=5.0, reply_timeout=None)
    r = Runner(source, pipeline or BallPipeline(), policy, link, wd, start, task=task,
               time_limit=kw.pop("time_limit", 60.0), log=lambda m: None, **kw)
    return r, wd


def ball_box(xy, cam=DEFAULT_CAMERA):
    a, b = np.meshgrid(np.linspace(0, np.pi, 40), np.linspace(0, 2 * np.pi, 40))
    pts = np.stack([np.sin(a) * np.cos(b), np.sin(a) * np.sin(b), np.cos(a)], -1).reshape(-1, 3) * BALL.radius
    uv = cam.project(pts + np.array([xy[0], xy[1], BALL.radius]))
    return uv[:, 0].min(), uv[:, 1].min(), uv[:, 0].max(), uv[:, 1].max()


def constant_detector(path: Path, box) -> Path:
    """A real ONNX detector file (the runtime's metadata and output format) whose output is one fixed ball
    box; the network input is 64x48, i.e. a 640x480 frame scaled by 0.1. Skips the test without onnx."""
    onnx = pytest.importorskip("onnx", reason="building a test detector needs onnx (the train extra)")
    from onnx import TensorProto, helper, numpy_helper

    from perception.detector import ModelSpec

    spec = ModelSpec(("robot", "ball", "goal"), 64, 48, (127.0,) * 3, (128.0,) * 3, "RGB", "letterbox", 127.0,
                     "xyxy_scores")
    out = np.array([[[*(0.1 * np.asarray(box)), 0.0, 0.95, 0.0]]], np.float32)
    graph = helper.make_graph(
        [helper.make_node("ReduceMean", ["images"], ["m"], keepdims=0),
         helper.make_node("Mul", ["m", "zero"], ["z"]),
         helper.make_node("Add", ["const", "z"], ["detections"])],
        "constant",
        [helper.make_tensor_value_info("images", TensorProto.FLOAT, [1, 3, 48, 64])],
        [helper.make_tensor_value_info("detections", TensorProto.FLOAT, list(out.shape))],
        [numpy_helper.from_array(out, "const"), numpy_helper.from_array(np.zeros((), np.float32), "zero")],
    )
    model = helper.make_model(graph, opset_imports=[helper.make_opsetid("", 17)])
    model.ir_version = 8
    for k, v in spec.to_metadata().items():
        e = model.metadata_props.add()
        e.key, e.value = k, v
    onnx.save(model, str(path))
    return path


def args(**kw) -> Namespace:
    base = dict(config=None, sim=False, task=None, seed=0, replay=None, detector=None, time_limit=None,
                record=None, max_frames=None, watchdog_timeout=None, field=None)
    base.update(kw)
    return Namespace(**base)


# --- referee and start signals ----------------------------------------------------------------------
def test_parse_referee_words():
    assert parse_referee(b"start\n") == "START" and parse_referee(b" FORCE_START ") == "START"
    assert parse_referee(b"GOAL") == "SUCCESS" and parse_referee(b"halt") == "HALT"
    assert parse_referee(b"dance") is None and parse_referee(b"\xff\xfe") is None


def test_udp_referee_signal():
    sig = UdpRefereeSignal("127.0.0.1", 0)
    tx = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
    try:
        for word in (b"START", b"bogus", b"STOP"):
            tx.sendto(word, sig.address)
        time.sleep(0.05)
        assert sig.poll() == ["START", "STOP"] and sig.ignored == 1
    finally:
        sig.close()
        tx.close()


def test_keyboard_signal():
    sig = KeyboardSignal(io.StringIO("\nx\ns\ng\n"))
    words: list[str] = []
    deadline = time.monotonic() + 2.0  # the reader thread's pace is the scheduler's
    while len(words) < 3 and time.monotonic() < deadline:
        words += sig.poll()
        time.sleep(0.005)
    time.sleep(0.02)
    assert words + sig.poll() == ["START", "STOP", "SUCCESS"]


# --- the loop -------------------------------------------------------------------------------------------
def test_waiting_holds_robot_until_start_then_policy_drives():
    link = DryRunLink(LIMITS)
    start = QueueSignal()
    calls = []

    def on_frame(f):
        if f.index == 4:
            start.push("START")

    def policy(obs):
        calls.append(obs)
        return forward_policy(obs)

    pipe = BallPipeline()
    r, wd = make_runner(ListSource(12), link, start, policy=policy, pipeline=pipe, on_frame=on_frame,
                        goal_hint=np.array([3.0, 0.5]))
    try:
        res = r.run()
    finally:
        wd.close()
    assert res.outcome == "end_of_stream" and res.started and res.frames == 12 and res.running_frames == 7
    sent = [s for s in link.sent]
    motion = [s for s in sent if not s.halt]
    assert len(motion) == 7 and len(calls) == 7
    first_motion = sent.index(motion[0])
    assert all(s.halt for s in sent[:first_motion])  # nothing but stop commands before START
    assert motion[0].message.vx == pytest.approx(0.4 * LIMITS.max_speed) and motion[0].message.dribbler_on
    assert sent[-1].halt  # the trial's end stops the robot
    t = layout.index("proprio", "time_left")
    assert calls[0][t] == pytest.approx(60.0) and calls[-1][t] == pytest.approx(60.0 - 6 / 30, abs=1e-4)
    assert pipe.resets and np.allclose(pipe.resets[-1], [3.0, 0.5])


@pytest.mark.parametrize("word,outcome", [("STOP", "stopped"), ("HALT", "halted"), ("SUCCESS", "success"),
                                          ("FAILURE", "failure")])
def test_referee_ends_the_trial(word, outcome):
    link = DryRunLink(LIMITS)
    start = QueueSignal("START")
    r, wd = make_runner(ListSource(100), link, start, on_frame=lambda f: start.push(word) if f.index == 5 else None)
    try:
        res = r.run()
    finally:
        wd.close()
    assert res.outcome == outcome and res.frames == 6 and link.sent[-1].halt
    assert res.success == (outcome == "success")


def test_time_limit_on_the_frame_clock():
    link = DryRunLink(LIMITS)
    r, wd = make_runner(ListSource(1000, fps=10.0), link, QueueSignal("START"), time_limit=2.0)
    try:
        res = r.run()
    finally:
        wd.close()
    assert res.outcome == "time_limit" and res.duration == pytest.approx(2.0) and res.frames == 21


def test_grab_ball_success_needs_ball_and_stop_held():
    link = DryRunLink(LIMITS)

    def on_frame(f):
        ball = f.index >= 10
        v = 0.3 if f.index < 15 else 0.01  # still moving with the ball until frame 15
        link.feed_reply(RobotState(0, (0.0, 0.0, 0.0), (v, 0.0, 0.0), ball, 16.0, True, 0.0))

    r, wd = make_runner(ListSource(100), link, QueueSignal("START"), task="grab_ball", on_frame=on_frame,
                        success_hold=0.2)
    try:
        res = r.run()
    finally:
        wd.close()
    assert res.outcome == "success" and res.frames == 22  # stopped from frame 15, held for 0.2 s = 6 frames
    assert link.sent[-1].halt


def test_move_to_point_feeds_the_target_and_ends_10_s_after_stopping():
    link = DryRunLink(LIMITS)
    seen = []

    def on_frame(f):
        v = 0.3 if 5 <= f.index < 20 else 0.01  # still, then moving, then still again from frame 20
        link.feed_reply(RobotState(0, (0.0, 0.0, 0.0), (v, 0.0, 0.0), False, 16.0, True, 0.0))

    def policy(obs):
        seen.append(np.array(obs))
        return forward_policy(obs)

    r, wd = make_runner(ListSource(1000, fps=10.0), link, QueueSignal("START"), task="move_to_point",
                        policy=policy, on_frame=on_frame, target=(2.0, -1.25))
    try:
        res = r.run()
    finally:
        wd.close()
    # Standing still before the first motion does not count; from frame 20 on, 10 s = 100 frames.
    assert res.outcome == "still" and res.frames == 121
    task = slice(layout.index("task", "target_given"), layout.index("task", "target_y") + 1)
    assert all(list(o[task]) == [1.0, 2.0, -1.25] for o in seen)
    with pytest.raises(ValueError, match="needs a target"):
        make_runner(ListSource(1), link, QueueSignal("START"), task="move_to_point")


def test_sim_peer_takes_the_configs_target():
    from hardware.sim_peer import SimPeer

    with SimPeer("move_to_point", seed=3, target=(1.5, -0.5)) as peer:
        side = peer.env.start.target_side
        assert peer.target() == (1.5, -0.5) and peer.env.start.target == (side * 1.5, side * -0.5)
    with pytest.raises(ValueError, match="only move_to_point"):
        SimPeer("grab_ball", target=(1.0, 0.0))


@pytest.mark.parametrize("where", ["pipeline", "policy", "nan"])
def test_exceptions_stop_the_robot(where):
    link = DryRunLink(LIMITS)

    class Broken(BallPipeline):
        def process(self, frame, odometry, dt):
            if where == "pipeline" and self.n == 2:
                raise RuntimeError("detector crashed")
            self.n += 1
            return super().process(frame, odometry, dt)

    pipe = Broken()
    pipe.n = 0
    count = {"n": 0}

    def policy(obs):
        count["n"] += 1
        if where == "policy" and count["n"] == 3:
            raise ValueError("policy blew up")
        if where == "nan" and count["n"] == 3:
            return np.array([np.nan, 0, 0, 0, 0])
        return forward_policy(obs)

    r, wd = make_runner(ListSource(50), link, QueueSignal("START"), pipeline=pipe, policy=policy)
    try:
        res = r.run()
        n_sent = len(link.sent)
        assert res.outcome == "error" and wd.tripped is not None
        assert link.sent[-1].halt
        assert wd.send(link.sent[0].command) is None and len(link.sent) == n_sent  # latched
    finally:
        wd.close()
    assert res.frames == 2


def test_stage_timer():
    t = StageTimer()
    for v in (1.0, 2.0, 3.0, 10.0):
        t.add("detect", v)
    s = t.summary()["detect"]
    assert s["n"] == 4 and s["mean"] == pytest.approx(4.0) and s["max"] == 10.0 and s["p50"] == 2.5
    assert "detect" in t.table()


# --- replay through the real pipeline -----------------------------------------------------------------
@pytest.fixture(scope="module")
def rendered_folder(tmp_path_factory):
    """Onboard frames of a ball ahead-left of the robot, rendered by the simulator, plus the camera YAML."""
    from ssl_blackout_env.onboard import OnboardRenderer
    from ssl_blackout_env.scene import Scene

    d = tmp_path_factory.mktemp("replay")
    frames = d / "frames"
    frames.mkdir()
    renderer = OnboardRenderer(DEFAULT_CAMERA)
    scene = Scene(ego=np.zeros(3), ball=np.array([BALL_XY[0], BALL_XY[1], BALL.radius]))
    frame, _ = renderer.render(scene)
    for i in range(15):
        cv2.imwrite(str(frames / f"{i:04d}.png"), frame)
    save_camera(DEFAULT_CAMERA, d / "camera.yaml")
    constant_detector(d / "ball.onnx", ball_box(BALL_XY))
    (d / "robot.toml").write_text(
        '[camera]\ncalibration = "camera.yaml"\nkind = "images"\npath = "frames"\n'
        '[perception]\ndetector = "ball.onnx"\n[policy]\nmodel = "scripted:grab_ball"\n'
        '[link]\nkind = "dry-run"\n[start]\nkind = "immediate"\n'
    )
    return d


def test_replay_rendered_folder_real_pipeline_and_policy(rendered_folder, tmp_path):
    result, sim = cli_run(args(config=rendered_folder / "robot.toml", replay=rendered_folder / "frames",
                               record=tmp_path / "rec"), log=lambda m: None)
    assert sim is None and result.outcome == "end_of_stream" and result.frames == 15
    (run_dir,) = (tmp_path / "rec").iterdir()
    records = read_log(run_dir / "log.jsonl")
    assert records[0]["type"] == "header" and records[-1]["type"] == "summary"
    frames = [r for r in records if r["type"] == "frame"]
    assert len(frames) == 15
    ball = frames[-1]["percepts"]["ball"]
    assert ball["visible"] and ball["x"] == pytest.approx(BALL_XY[0], abs=0.1) and ball["y"] == pytest.approx(BALL_XY[1], abs=0.1)
    cmds = [f["command"] for f in frames if f["running"]]
    assert cmds and not cmds[-1]["halt"]
    assert any(c["vx"] > 0.05 or c["omega"] > 0.05 for c in cmds)  # the grab_ball policy goes for the ball
    assert (run_dir / "frames.avi").is_file() and (run_dir / "camera.yaml").is_file()

    # A recorded run replays identically (lossless video, recorded odometry and start).
    again, _ = cli_run(args(replay=run_dir, record=tmp_path / "rec2"), log=lambda m: None)
    (run2,) = (tmp_path / "rec2").iterdir()
    frames2 = [r for r in read_log(run2 / "log.jsonl") if r["type"] == "frame"]
    assert [f["action"] for f in frames2] == [f["action"] for f in frames]
    assert [f["observation"] for f in frames2] == [f["observation"] for f in frames]


SHIPPED_POLICY = ROOT / "models" / "policies" / "grab_ball.onnx"


@pytest.mark.skipif(not SHIPPED_POLICY.is_file(), reason="needs the exported policy models/policies/grab_ball.onnx")
def test_replay_with_exported_onnx_policy(rendered_folder, tmp_path):
    cfg = rendered_folder / "onnx.toml"
    cfg.write_text((rendered_folder / "robot.toml").read_text().replace('"scripted:grab_ball"', f'"{SHIPPED_POLICY}"'))
    result, _ = cli_run(args(config=cfg, replay=rendered_folder / "frames", record=tmp_path), log=lambda m: None)
    assert result.outcome == "end_of_stream" and result.running_frames == 15
    (run_dir,) = tmp_path.iterdir()
    frames = [r for r in read_log(run_dir / "log.jsonl") if r["type"] == "frame"]
    actions = np.array([f["action"] for f in frames if f["running"]])
    assert actions.shape == (15, 5) and np.all(np.abs(actions) <= 1.0)
    assert all(not f["command"]["halt"] for f in frames if f["running"])


# --- the simulator in the loop ---------------------------------------------------------------------------
def test_sim_in_the_loop_over_udp_link(tmp_path):
    """The whole program against the simulator peer through UdpLink, the TCP camera and the UDP referee;
    a detector that always sees a ball keeps this fast (the trained model's run is the slow test below)."""
    model = constant_detector(tmp_path / "ball.onnx", ball_box(BALL_XY))
    result, sim_success = cli_run(args(sim=True, task="grab_ball", detector=model, time_limit=1.0,
                                       record=tmp_path / "rec"), log=lambda m: None)
    assert result.started and result.outcome == "time_limit" and sim_success is False
    (run_dir,) = (tmp_path / "rec").iterdir()
    records = read_log(run_dir / "log.jsonl")
    frames = [r for r in records if r["type"] == "frame"]
    events = [r["command"] for r in records if r["type"] == "event" and r["what"] == "referee"]
    assert events[0] == "START"
    running = [f for f in frames if f["running"]]
    assert running and all(f["command"]["halt"] for f in frames if not f["running"])
    assert running[-1]["elapsed"] >= 1.0 - 1e-6
    # Odometry comes back from the simulated robot: it moved (turned or drove) under the policy's commands.
    poses = np.array([f["robot"]["pose"] for f in running])
    assert np.abs(poses[-1] - poses[0]).max() > 0.01
    assert all(f["robot"]["battery_voltage"] == 16.0 for f in running)
    summary = records[-1]
    assert summary["type"] == "summary" and summary["sim"]["started"] and summary["sim"]["steps"] >= len(running) - 2


@pytest.mark.skipif(not SHIPPED_MODEL.is_file(), reason="needs the trained detector models/detector.onnx")
def test_run_on_robot_sim_grab_ball_succeeds():
    """The issue's acceptance command as it stands, end to end with the shipped detector and the scripted
    policy on the default --sim field (challenge_2021); a failed trial would exit 1 (see the next test)."""
    proc = subprocess.run([sys.executable, str(ROOT / "hardware" / "run_on_robot.py"), "--sim", "--task", "grab_ball"],
                          capture_output=True, text=True, timeout=300)
    assert proc.returncode == 0, proc.stderr[-3000:]
    assert "trial ended: success" in proc.stderr and '"success": true' in proc.stderr


def test_sim_field_defaults_to_the_challenge_field_and_follows_the_config(tmp_path):
    from hardware.cli import _load

    assert _load(args(sim=True, task="grab_ball"))[0].field.name == "challenge_2021"
    assert _load(args(sim=True, task="grab_ball", field="division_b"))[0].field.name == "division_b"
    cfg_file = tmp_path / "robot.toml"
    cfg_file.write_text('[policy]\nmodel = "scripted:grab_ball"\n[field]\nname = "division_a"\n')
    assert _load(args(sim=True, config=cfg_file))[0].field.name == "division_a"


def test_sim_exit_code_is_1_unless_the_task_succeeded(tmp_path):
    from hardware.cli import run_command

    model = constant_detector(tmp_path / "ball.onnx", ball_box(BALL_XY))
    assert run_command(args(sim=True, task="grab_ball", detector=model, time_limit=0.3)) == 1


def test_cli_refuses_without_config_and_bad_config(tmp_path):
    from ssl_blackout.cli import main

    assert main(["run"]) == 2
    bad = tmp_path / "r.toml"
    bad.write_text("[camera]\ncalibration = 'missing.yaml'\n[perception]\ndetector = 'x.onnx'\n[policy]\nmodel = 'scripted:grab_ball'\n")
    assert main(["run", "--config", str(bad)]) == 2
    proc = subprocess.run([sys.executable, str(ROOT / "hardware" / "run_on_robot.py"), "--config", str(bad)],
                          capture_output=True, text=True, timeout=60)
    assert proc.returncode == 2 and "missing.yaml" in proc.stderr


BLOCK_SIMULATOR = """
import sys
class _Block:
    def find_spec(self, name, path=None, target=None):
        if name.split(".")[0] in ("pymunk", "torch", "gymnasium", "stable_baselines3"):
            raise ModuleNotFoundError(f"No module named {name!r} (blocked: the robot has no simulator)", name=name)
        return None
sys.meta_path.insert(0, _Block())
sys.argv = ["run_on_robot.py"] + sys.argv[1:]
from hardware.cli import main
sys.exit(main())
"""


def test_robot_path_runs_without_simulator_packages(rendered_folder, tmp_path):
    """The robot program (here: a replay with the real pipeline and policy) with pymunk, torch and gymnasium
    made unimportable, as on a Jetson without the simulator."""
    proc = subprocess.run([sys.executable, "-c", BLOCK_SIMULATOR, "--config", str(rendered_folder / "robot.toml"),
                           "--replay", str(rendered_folder / "frames"), "--record", str(tmp_path)],
                          capture_output=True, text=True, cwd=ROOT, timeout=120)
    assert proc.returncode == 0, proc.stderr[-3000:]
    assert "trial ended: end_of_stream" in proc.stderr
    proc = subprocess.run([sys.executable, "-c", BLOCK_SIMULATOR, "--sim", "--task", "grab_ball"],
                          capture_output=True, text=True, cwd=ROOT, timeout=120)
    assert proc.returncode == 2 and "gymnasium" in proc.stderr  # only --sim needs the simulator


def test_first_divergence_names_the_belief_field():
    from hardware.runner import belief_record, first_divergence
    from perception.pose_belief import PoseBelief, PoseHypothesis

    rec = belief_record(PoseBelief((PoseHypothesis(1.0, -0.5, 0.25, np.diag([0.01, 0.04, 0.09])),), known=True))
    assert rec == {"known": True, "hypotheses": 1, "x": 1.0, "y": -0.5, "theta": 0.25,
                   "sigma_xy": pytest.approx(0.05 ** 0.5),
                   "sigma_theta": pytest.approx(0.3), "weight": 1.0}
    assert belief_record(None) is None
    assert belief_record(PoseBelief())["x"] is None
    frame = {"type": "frame", "index": 3, "running": True, "observation": [0.0], "action": None}
    other = {**rec, "theta": 0.5}
    problem = first_divergence([{**frame, "belief": rec}], [{**frame, "belief": other}])
    assert problem == "frame 3: belief.theta recorded 0.25, replayed 0.5"
    assert first_divergence([{**frame, "belief": rec}], [{**frame, "belief": dict(rec)}]) is None


# --- the self-localiser ---------------------------------------------------------------------------------
class FakeLocaliser:
    """A localiser whose best x grows by 0.1 m per step; raises on step ``fail_at`` or in ``reset``."""

    particles = None

    def __init__(self, fail_at: int | None = None, fail_reset: bool = False) -> None:
        self.fail_at, self.fail_reset = fail_at, fail_reset
        self.steps, self.resets = 0, []
        self._belief = PoseBelief()

    def reset(self, prior, seed=None):
        if self.fail_reset:
            raise RuntimeError("no prior")
        self.resets.append((prior, seed))
        self.steps = 0
        self._belief = PoseBelief()
        return self._belief

    def step(self, landmarks, odometry, dt):
        self.steps += 1
        if self.steps == self.fail_at:
            raise RuntimeError("localiser diverged")
        self._belief = PoseBelief((PoseHypothesis(0.1 * self.steps, 0.0, 0.0, np.eye(3) * 0.01),), known=True)
        return self._belief

    @property
    def belief(self):
        return self._belief


def run_with(localiser, tmp_path=None, start_at=3, n=10):
    link = DryRunLink(LIMITS)
    start = QueueSignal()
    wd = Watchdog(link, timeout=5.0, reply_timeout=None)
    recorder = None if tmp_path is None else Recorder(tmp_path / "rec", video=False)
    r = Runner(ListSource(n), BallPipeline(), forward_policy, link, wd, start, task="empty_goal", time_limit=60.0,
               log=lambda m: None, recorder=recorder, localiser=localiser, prior="the prior", localiser_seed=5,
               on_frame=lambda f: start.push("START") if f.index == start_at else None)
    try:
        res = r.run()
    finally:
        wd.close()
        if recorder is not None:
            recorder.close()
    return res, link, wd, recorder


def test_belief_logged_each_frame_and_reset_with_the_prior_and_seed(tmp_path):
    loc = FakeLocaliser()
    res, _, _, recorder = run_with(loc, tmp_path)
    assert res.outcome == "end_of_stream" and res.frames == 10
    assert loc.resets == [("the prior", 5), ("the prior", 5)]  # at the program's start and at START
    frames = [r for r in read_log(recorder.log_path) if r["type"] == "frame"]
    beliefs = [f["belief"] for f in frames]
    assert all(b["known"] and b["hypotheses"] == 1 for b in beliefs)
    # Waiting frames 0-3 (the reset comes with the START seen before frame 4), then a fresh count from START.
    assert [round(b["x"], 6) for b in beliefs] == [0.1, 0.2, 0.3, 0.4, 0.1, 0.2, 0.3, 0.4, 0.5, 0.6]
    assert beliefs[0]["sigma_xy"] == pytest.approx(0.02 ** 0.5) and beliefs[0]["weight"] == 1.0


@pytest.mark.parametrize("where", ["step", "reset"])
def test_localiser_failure_stops_the_robot(where):
    loc = FakeLocaliser(fail_at=6 if where == "step" else None, fail_reset=where == "reset")
    res, link, wd, _ = run_with(loc)
    assert res.outcome == "error" and wd.tripped is not None and link.sent and link.sent[-1].halt
    assert all(s.halt for s in link.sent) if where == "reset" else any(not s.halt for s in link.sent)
    assert ("localiser diverged" if where == "step" else "no prior") in res.reason


def test_localiser_prior_from_the_config(tmp_path):
    from perception.self_localiser import PosePrior, SelfLocaliser

    cfg = parse_config({"localiser": {"start": [-1.0, 0.5, 0.2], "start_radius": 0.3}}, tmp_path, check_files=False)
    loc, prior = build_localiser(cfg, goal_hint=(3.0, 0.0))
    assert isinstance(loc, SelfLocaliser) and prior == PosePrior.within(-1.0, 0.5, 0.3, theta=0.2, sigma_theta=0.3)
    cfg = parse_config({"localiser": {"start": [2.0, -1.0]}}, tmp_path, check_files=False)
    assert build_localiser(cfg, goal_hint=(3.0, 0.0))[1] == PosePrior.within(2.0, -1.0, 0.5)  # any heading
    with pytest.raises(ConfigError, match="unknown key.*'start_sigma'"):
        parse_config({"localiser": {"start": [2.0, -1.0], "start_sigma": 0.3}}, tmp_path, check_files=False)
    cfg = parse_config({"localiser": {"hint_sigma": 0.4}}, tmp_path, check_files=False)
    assert build_localiser(cfg, goal_hint=(3.0, 0.0))[1] == PosePrior.from_goal_hint((3.0, 0.0), 0.4)
    assert build_localiser(cfg)[1] == PosePrior.unknown()
    cfg = parse_config({"localiser": {"enabled": False}}, tmp_path, check_files=False)
    assert build_localiser(cfg, goal_hint=(3.0, 0.0)) == (None, None)


def test_the_robot_builds_the_localiser_the_env_builds_for_its_task(tmp_path):
    from perception.self_localiser import config_for_task
    from policies.benchmark import make_env
    from ssl_blackout_env.pose_source import make_localiser

    for task in ("move_to_point", "grab_ball"):
        cfg = parse_config({"trial": {"task": task}, "field": {"name": "division_b"}}, tmp_path, check_files=False)
        loc, _ = build_localiser(cfg, goal_hint=(3.0, 0.0))
        env = make_env(task, "state", "division_b", rules="2020")
        assert loc.config == make_localiser(env.unwrapped).config == config_for_task(task)
        env.close()
    assert config_for_task("move_to_point").rebase_hint_share == 1.0 and config_for_task("grab_ball").rebase_hint_share == 0


def test_sim_run_replays_with_the_same_beliefs(tmp_path):
    """Record a short --sim run (the real pipeline with field lines, the real localiser; a detector that always
    sees a ball keeps it fast; the simulator says START after 12 stop commands of the waiting robot), replay the recording: the
    replay reproduces every frame's belief."""
    model = constant_detector(tmp_path / "ball.onnx", ball_box(BALL_XY))
    result, _ = cli_run(args(sim=True, task="grab_ball", detector=model, time_limit=1.0, record=tmp_path / "rec",
                             start_after=12), log=lambda m: None)
    assert result.started
    (run_dir,) = (tmp_path / "rec").iterdir()
    records = read_log(run_dir / "log.jsonl")
    assert records[0]["config"]["localiser"]["enabled"]
    frames = [r for r in records if r["type"] == "frame"]
    # START after the 12th stop command; the first one goes out before the first frame.
    assert 11 <= sum(not f["running"] for f in frames) <= 13
    beliefs = [f["belief"] for f in frames]
    assert all(b is not None for b in beliefs) and any(b["hypotheses"] > 0 for b in beliefs)
    logs = []
    again, reproduced = cli_run(args(replay=run_dir, record=tmp_path / "rec2"), log=logs.append)
    assert reproduced, [m for m in logs if "diverges" in m]
    (run2,) = (tmp_path / "rec2").iterdir()
    assert [f["belief"] for f in read_log(run2 / "log.jsonl") if f["type"] == "frame"] == beliefs
    quality = records[-1]["pose_quality"]
    assert records[-1]["type"] == "summary" and 0 <= quality["frames"] <= len(frames)


def test_sim_peer_pose_quality_against_its_truth():
    from hardware.sim_peer import SimPeer

    with SimPeer("grab_ball", seed=3) as peer:
        peer.truth = {0: (1.0, 0.0, 0.0), 1: (1.0, 0.0, 0.0), 2: (0.0, 0.0, 3.0)}
        rec = {"known": True, "hypotheses": 1, "x": 1.3, "y": 0.4, "theta": 0.1, "sigma_xy": 0.1,
               "sigma_theta": 0.1, "weight": 1.0}
        q = peer.pose_quality([(0, rec), (1, {**rec, "known": False}), (2, None), (7, rec)])
    assert q["frames"] == 1 and q["pose_error_m"]["median"] == pytest.approx(0.5)
    assert q["heading_error_deg"]["p90"] == pytest.approx(5.729578, rel=1e-5)
    assert peer.pose_quality([]) == {"frames": 0, "pose_error_m": None, "heading_error_deg": None}
