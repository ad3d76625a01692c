"""The robot config: the example file parses, every refused configuration names its problem."""

from __future__ import annotations

from pathlib import Path

import pytest

from hardware.config import ConfigError, load_config

EXAMPLE = Path(__file__).resolve().parents[1] / "hardware" / "robot.example.toml"


def write(tmp_path: Path, body: str, files: bool = True) -> Path:
    if files:
        (tmp_path / "camera.yaml").write_text("%YAML:1.0\n")
        (tmp_path / "det.onnx").write_bytes(b"onnx")
        (tmp_path / "reg.json").write_text("{}")
        (tmp_path / "policy.onnx").write_bytes(b"onnx")
    p = tmp_path / "robot.toml"
    p.write_text(body)
    return p


BASE = """
[camera]
calibration = "camera.yaml"
[perception]
detector = "det.onnx"
[policy]
model = "scripted:grab_ball"
"""


def test_example_config_parses_without_files():
    cfg = load_config(EXAMPLE, check_files=False)
    assert cfg.camera.kind == "v4l2" and (cfg.camera.width, cfg.camera.height, cfg.camera.fps) == (640, 480, 30.0)
    assert cfg.link.kind == "udp" and cfg.link.port == 20011
    assert cfg.limits.max_speed == 1.5 and cfg.safety.watchdog_timeout == pytest.approx(0.1)
    assert cfg.policy.scripted_task == "grab_ball"
    assert cfg.camera.calibration == (EXAMPLE.parent / "../calibration/camera.yaml").resolve()


def test_minimal_config_defaults(tmp_path):
    cfg = load_config(write(tmp_path, BASE))
    assert cfg.camera.calibration == tmp_path / "camera.yaml"
    assert cfg.link.kind == "dry-run" and cfg.start.kind == "keyboard"
    assert cfg.safety.watchdog_timeout == 0.1 and cfg.trial.time_limit == 30.0
    assert cfg.recording.dir is None and cfg.source == (tmp_path / "robot.toml")


def test_onnx_policy_and_regression_paths(tmp_path):
    body = BASE.replace('model = "scripted:grab_ball"', 'model = "policy.onnx"').replace(
        'detector = "det.onnx"', 'detector = "det.onnx"\nregression = "reg.json"')
    cfg = load_config(write(tmp_path, body))
    assert cfg.policy.onnx_path == tmp_path / "policy.onnx" and cfg.policy.scripted_task is None
    assert cfg.perception.regression == tmp_path / "reg.json"


REFUSED = [
    # (replace this, with that, error type, message fragment)
    ("[camera]", "[camera]\ncolour = 1", ConfigError, "unknown key(s) 'colour' in [camera]"),
    ("[camera]", "[cameras]\n[camera]", ConfigError, "unknown section(s) 'cameras'"),
    ('calibration = "camera.yaml"', 'calibration = "nope.yaml"', FileNotFoundError, "[camera] calibration: no such file"),
    ('calibration = "camera.yaml"', "", ConfigError, "[camera] calibration: is required"),
    ('detector = "det.onnx"', 'detector = "missing.onnx"', FileNotFoundError, "[perception] detector: no such file"),
    ('detector = "det.onnx"', 'detector = "det.onnx"\nregression = "r.json"', FileNotFoundError, "regression"),
    ('model = "scripted:grab_ball"', 'model = "scripted:dance"', ConfigError, "unknown scripted task 'dance'"),
    ('model = "scripted:grab_ball"', 'model = "scripted:empty_goal"', ConfigError, "[trial] task is 'grab_ball'"),
    ('model = "scripted:grab_ball"', 'model = "policy.pt"', ConfigError, "scripted:<task>"),
    ('model = "scripted:grab_ball"', 'model = "gone.onnx"', FileNotFoundError, "[policy] model"),
    ("[camera]", "[camera]\nkind = \"webcam\"", ConfigError, "[camera] kind: must be one of"),
    ("[camera]", "[camera]\nfps = 0", ConfigError, "[camera] fps: must be in (0.0"),
    ("[camera]", "[camera]\nwidth = 640.5", ConfigError, "[camera] width: must be an integer"),
    ("[camera]", "[camera]\nfourcc = \"MJPEG\"", ConfigError, "fourcc"),
    ("[camera]", "[camera]\nkind = \"gstreamer\"\npipeline = \"v4l2src ! videoconvert\"", ConfigError, "appsink"),
    ("[camera]", "[camera]\nkind = \"images\"", ConfigError, "[camera] path: is required"),
    ("[camera]", "[camera]\nkind = \"images\"\npath = \"nodir\"", FileNotFoundError, "no such directory"),
    ("[camera]", "[camera]\nfps = nan", ConfigError, "must be finite"),
]
EXTRA_REFUSED = [
    ("[link]\nkind = \"radio\"", ConfigError, "[link] kind: must be one of udp, serial, dry-run"),
    ("[link]\nport = 70000", ConfigError, "[link] port: must be in [1, 65535]"),
    ("[link]\nport = \"9000\"", ConfigError, "[link] port: must be an integer"),
    ("[link]\nreply_timeout = 0", ConfigError, "reply_timeout"),
    ("[link]\ndribbler_speed = 2", ConfigError, "dribbler_speed"),
    ("[limits]\nmax_speed = -1", ConfigError, "[limits] max_speed"),
    ("[limits]\nmax_kick_speed = 8.0", ConfigError, "max_kick_speed"),
    ("[limits]\nmax_speed = true", ConfigError, "must be a number"),
    ("[safety]\nwatchdog_timeout = 5", ConfigError, "watchdog_timeout"),
    ("[start]\nkind = \"whistle\"", ConfigError, "[start] kind"),
    ("[trial]\ntime_limit = -3", ConfigError, "time_limit"),
    ("[trial]\ntask = \"penalty\"", ConfigError, "[trial] task"),
    ("[trial]\ntarget = [1.0, 0.5]", ConfigError, "[trial] target: only move_to_point has a target"),
    ("[recording]\nvideo = \"yes\"", ConfigError, "true or false"),
    ("[recording]\nsize = 3", ConfigError, "unknown key(s) 'size' in [recording]"),
    ("limits = 3", ConfigError, "[limits] must be a table"),
    ("[field]\nname = \"moon\"", ConfigError, "[field]: name: must be one of"),
    ("[field]\nlength = 0", ConfigError, "[field]: length: must be a number in (0, 30]"),
    ("[field]\ngoal_width = 7.0", ConfigError, "[field]: FieldGeometry.goal_width"),
    ("[field]\ngoals = 3", ConfigError, "[field]: goals: must be 1 (a half field) or 2"),
    ("[field]\nlines = 2", ConfigError, "[field]: unknown key(s) 'lines'"),
    ("[localiser]\nstart = [1.0]", ConfigError, "[localiser] start: must be [x, y] or [x, y, theta]"),
    ("[localiser]\nstart = [1.0, \"a\"]", ConfigError, "[localiser] start: must be [x, y] or [x, y, theta]"),
    ("[localiser]\nstart_radius = 0", ConfigError, "[localiser] start_radius: must be in (0.0"),
    ("[localiser]\nheading_sigma = 4", ConfigError, "[localiser] heading_sigma"),
    ("[localiser]\nseed = -1", ConfigError, "[localiser] seed"),
    ("[localiser]\nenabled = 1", ConfigError, "[localiser] enabled: must be true or false"),
    ("[localiser]\nparticles = 100", ConfigError, "unknown key(s) 'particles' in [localiser]"),
]


@pytest.mark.parametrize("old,new,exc,fragment", REFUSED)
def test_refused_configs(tmp_path, old, new, exc, fragment):
    body = BASE.replace(old, new, 1)
    with pytest.raises(exc) as info:
        load_config(write(tmp_path, body))
    assert fragment in str(info.value)


@pytest.mark.parametrize("extra,exc,fragment", EXTRA_REFUSED)
def test_refused_sections(tmp_path, extra, exc, fragment):
    body = extra + "\n" + BASE if extra.startswith("limits =") else BASE + extra + "\n"
    with pytest.raises(exc) as info:
        load_config(write(tmp_path, body))
    assert fragment in str(info.value)


def test_localiser_section(tmp_path):
    cfg = load_config(write(tmp_path, BASE))
    assert cfg.localiser.enabled and cfg.localiser.start is None and cfg.localiser.seed == 0
    cfg = load_config(write(tmp_path, BASE + "[localiser]\nstart = [-1, 0.5, 0.2]\nstart_radius = 0.2\nseed = 7\n"))
    assert cfg.localiser.start == (-1.0, 0.5, 0.2) and cfg.localiser.start_radius == 0.2 and cfg.localiser.seed == 7
    example = load_config(EXAMPLE, check_files=False).localiser
    assert example.enabled and example.hint_sigma == 0.5


def test_missing_required_section(tmp_path):
    with pytest.raises(ConfigError, match=r"section \[perception\] is required"):
        load_config(write(tmp_path, BASE.replace('[perception]\ndetector = "det.onnx"', "")))


def test_missing_and_malformed_files(tmp_path):
    with pytest.raises(FileNotFoundError, match="config file not found"):
        load_config(tmp_path / "nope.toml")
    with pytest.raises(ConfigError, match="not valid TOML"):
        load_config(write(tmp_path, "[camera\n"))


def test_recording_dir_that_is_a_file(tmp_path):
    (tmp_path / "runs").write_text("")
    with pytest.raises(ConfigError, match="not a directory"):
        load_config(write(tmp_path, BASE + '[recording]\ndir = "runs"\n'))


def test_field_section(tmp_path):
    assert load_config(write(tmp_path, BASE)).field.name == "division_b"
    cfg = load_config(write(tmp_path, BASE + '[field]\nname = "challenge_2021"\n'))
    assert (cfg.field.name, cfg.field.length, cfg.field.goal_width, cfg.field.goals) == ("challenge_2021", 6.0, 0.7, 1)
    cfg = load_config(write(tmp_path, BASE + '[field]\nname = "challenge_2021"\nwidth = 3.5\n'))
    assert (cfg.field.name, cfg.field.width, cfg.field.goals) == ("challenge_2021_custom", 3.5, 1)
    cfg = load_config(write(tmp_path, BASE + '[field]\nlength = 6.0\nwidth = 4.0\n'))
    assert (cfg.field.length, cfg.field.width, cfg.field.goal_width) == (6.0, 4.0, 1.0)
    assert cfg.field.name == "division_b_custom"


def test_defaults_are_the_dataclasses():
    """Every default comes from the section dataclasses (the parser has none of its own)."""
    from hardware.config import CameraConfig, PerceptionConfig, PolicyConfig, RobotConfig, parse_config
    from perception.field import DIVISION_B

    cfg = parse_config({}, Path("."), check_files=False)
    assert cfg == RobotConfig(camera=CameraConfig(None), perception=PerceptionConfig(None),
                              policy=PolicyConfig("scripted:grab_ball"), field=DIVISION_B)


def _ranged_keys():
    from dataclasses import fields

    from hardware.config import (LIMIT_RANGES, CameraConfig, LinkConfig, SafetyConfig, StartConfig,
                                 TrialConfig)
    from perception.action import CommandLimits

    sections = {"camera": CameraConfig, "link": LinkConfig, "safety": SafetyConfig, "start": StartConfig,
                "trial": TrialConfig}
    out = [(name, f.name, f.metadata["hi"]) for name, cls in sections.items() for f in fields(cls)
           if f.metadata.get("hi") is not None]
    out += [("limits", f.name, LIMIT_RANGES[f.name][1]) for f in fields(CommandLimits)]
    return out


@pytest.mark.parametrize("section,key,hi", _ranged_keys())
def test_every_ranged_key_refuses_values_above_its_range(tmp_path, section, key, hi):
    value = int(hi) + 1 if isinstance(hi, int) else hi * 2 + 1
    body = BASE.replace(f"[{section}]", f"[{section}]\n{key} = {value}") if f"[{section}]" in BASE else \
        BASE + f"[{section}]\n{key} = {value}\n"
    with pytest.raises(ConfigError, match=rf"\[{section}\] {key}: must be in"):
        load_config(write(tmp_path, body))


def test_ball_model_file(tmp_path):
    from perception.ball_model import BallModel, save_ball_model

    assert load_config(write(tmp_path, BASE)).ball == BallModel()
    save_ball_model(BallModel(-2.5, -0.3, 0.7), tmp_path / "ball.toml")
    body = BASE.replace('detector = "det.onnx"', 'detector = "det.onnx"\nball_model = "ball.toml"')
    cfg = load_config(write(tmp_path, body))
    assert cfg.perception.ball_model == tmp_path / "ball.toml" and cfg.ball == BallModel(-2.5, -0.3, 0.7)
    (tmp_path / "bad.json").write_text('{"a_slide": 1.0, "a_roll": -0.3, "k_switch": 0.7}')
    with pytest.raises(ConfigError, match=r"\[perception\] ball_model: .*bad.json: a_slide must be") as info:
        load_config(write(tmp_path, body.replace("ball.toml", "bad.json")))
    assert "\n" not in str(info.value)
    with pytest.raises(FileNotFoundError, match="ball_model"):
        load_config(write(tmp_path, body.replace("ball.toml", "none.json")))


def test_move_to_point_target(tmp_path):
    body = BASE.replace("scripted:grab_ball", "scripted:move_to_point") + '[trial]\ntask = "move_to_point"\n'
    cfg = load_config(write(tmp_path, body + "target = [2.0, -1.25]\n"))
    assert cfg.trial.task == "move_to_point" and cfg.trial.target == (2.0, -1.25)
    for bad in ("[2.0]", '["a", 1.0]', "[nan, 0.0]", "3.0"):
        with pytest.raises(ConfigError, match=r"\[trial\] target: must be \[x, y\] in metres \(field frame\)"):
            load_config(write(tmp_path, body + f"target = {bad}\n"))
