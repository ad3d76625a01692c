"""The robot program's configuration: one TOML file -> frozen, validated dataclasses.

Each section is a dataclass whose fields are the section's keys: the field's type, default and metadata
(range, choices, path kind; ``_key``) are the one statement of what the key accepts, and ``parse_config``
reads every section from them (the few keys with rules across fields are checked by hand there). See
``hardware/robot.example.toml`` for every key with its meaning. Relative paths are resolved
against the directory of the config file. ``load_config`` refuses, with a message naming the key:
unknown sections or keys, wrong types, out-of-range values, and missing files (camera YAML, detector,
regression, ONNX policy). Units: metres, seconds, radians (speed limits in m/s and rad/s).
"""

from __future__ import annotations

import math
import sys
from dataclasses import MISSING, dataclass, field, fields, replace
from pathlib import Path
from typing import Any, Mapping, get_type_hints

from perception.action import RULE_MAX_KICK_SPEED, CommandLimits
from perception.ball_model import BallModel, load_ball_model
from perception.field import FieldGeometry, field_from_table

if sys.version_info >= (3, 11):
    import tomllib
else:  # Python 3.10 (JetPack 6)
    import tomli as tomllib

TASKS: tuple[str, ...] = ("grab_ball", "empty_goal", "defended_goal", "move_to_point")
CAMERA_KINDS: tuple[str, ...] = ("v4l2", "gstreamer", "video", "images", "sim")
LINK_KINDS: tuple[str, ...] = ("udp", "serial", "dry-run")
START_KINDS: tuple[str, ...] = ("keyboard", "udp", "immediate")


class ConfigError(ValueError):
    """A configuration that cannot be used; the message names the file, section and key."""


def _key(default: Any = MISSING, *, lo: float | None = None, hi: float | None = None, lo_open: bool = False,
         choices: tuple[str, ...] | None = None, path: str | None = None, required: bool = False,
         exists: bool = True) -> Any:
    """A dataclass field that is a config key: ``lo``..``hi`` for numbers (``lo_open``: ``lo`` excluded),
    ``choices`` for strings, for paths the ``path`` kind (``file``, ``dir``, ``any``), whether the key is
    ``required`` when files are checked and whether the path must ``exist`` then."""
    meta = {"lo": lo, "hi": hi, "lo_open": lo_open, "choices": choices, "path": path, "required": required,
            "exists": exists}
    return field(metadata=meta) if default is MISSING else field(default=default, metadata=meta)


@dataclass(frozen=True)
class CameraConfig:
    """Where frames come from and how the camera is calibrated.

    ``kind``: ``v4l2`` (``device``: index like ``0`` or a path like ``/dev/video0``; ``width`` x ``height``
    at ``fps`` with ``fourcc``), ``gstreamer`` (``pipeline``: a GStreamer string ending in ``appsink``),
    ``video`` (``path`` to a video file), ``images`` (``path`` to a folder of images, replayed in name
    order at ``fps``), ``sim`` (frames served by ``hardware.sim_peer``)."""

    calibration: Path | None = _key(path="file", required=True)
    kind: str = _key("v4l2", choices=CAMERA_KINDS)
    device: str = "0"
    pipeline: str = ""
    path: Path | None = None
    """Required for ``video`` (a file) and ``images`` (a directory); read by ``parse_config``."""
    width: int = _key(640, lo=16, hi=8192)
    height: int = _key(480, lo=16, hi=8192)
    fps: float = _key(30.0, lo=0.0, hi=1000.0, lo_open=True)
    fourcc: str = "MJPG"


@dataclass(frozen=True)
class PerceptionConfig:
    """The detector model (ONNX, or a TensorRT engine where the pipeline supports it), the optional
    ground-regression file from ``ssl-blackout calibrate`` and the optional ball model file from
    ``ssl-blackout calibrate ball`` (read into ``RobotConfig.ball``)."""

    detector: Path | None = _key(path="file", required=True)
    regression: Path | None = _key(None, path="file")
    ball_model: Path | None = _key(None, path="file")


@dataclass(frozen=True)
class PolicyConfig:
    """``spec`` (key ``model``) is ``scripted:<task>`` or the path of an ONNX policy exported by ``ssl-blackout
    train``; read by ``parse_config``."""

    spec: str
    onnx_path: Path | None = None

    @property
    def scripted_task(self) -> str | None:
        return self.spec.split(":", 1)[1] if self.spec.startswith("scripted:") else None


@dataclass(frozen=True)
class LinkConfig:
    """``udp``: ``host``/``port`` of the robot, replies on ``local_port`` (0 = any); ``serial``: ``device``
    at ``baud``; ``dry-run``: record only. ``reply_timeout``: seconds without a reply before the watchdog
    stops the robot. ``dribbler_speed``: fraction of full speed when the dribbler is on."""

    kind: str = _key("dry-run", choices=LINK_KINDS)
    host: str = "127.0.0.1"
    port: int = _key(20011, lo=1, hi=65535)
    local_port: int = _key(0, lo=0, hi=65535)
    device: str = "/dev/ttyTHS1"
    baud: int = _key(115200, lo=300, hi=12_000_000)
    reply_timeout: float = _key(0.25, lo=0.0, hi=5.0, lo_open=True)
    dribbler_speed: float = _key(1.0, lo=0.0, hi=1.0)


@dataclass(frozen=True)
class SafetyConfig:
    """``watchdog_timeout``: seconds without a new frame or percept before the stop command;
    ``stop_interval``: period of the stop commands repeated while stopped."""

    watchdog_timeout: float = _key(0.1, lo=0.01, hi=2.0)
    stop_interval: float = _key(0.1, lo=0.01, hi=1.0)


@dataclass(frozen=True)
class StartConfig:
    """``keyboard`` (Enter starts, ``s`` stops, ``h`` halts), ``udp`` (referee-style text commands on
    ``host``:``port``, see ``hardware.runner.REFEREE_COMMANDS``) or ``immediate`` (no gating: replay)."""

    kind: str = _key("keyboard", choices=START_KINDS)
    host: str = "0.0.0.0"
    port: int = _key(10010, lo=0, hi=65535)


@dataclass(frozen=True)
class TrialConfig:
    task: str = _key("grab_ball", choices=TASKS)
    time_limit: float = _key(30.0, lo=0.0, hi=600.0, lo_open=True)
    """Seconds from the start signal to the end of the trial."""
    success_hold: float = _key(0.2, lo=0.0, hi=10.0)
    """grab_ball: seconds the ball sensor must stay on with the robot stopped to count as success."""
    stopped_speed: float = _key(0.05, lo=0.0, hi=1.0, lo_open=True)
    """grab_ball: translational speed (m/s) below which the robot counts as stopped."""
    stopped_omega: float = _key(0.2, lo=0.0, hi=5.0, lo_open=True)
    """grab_ball: turn rate (rad/s) below which the robot counts as stopped."""
    goal_hint: tuple[float, float] | None = None
    """Rough (x, y) of the target goal's centre in the robot frame at the start (m), only used to tell the
    target goal from the other one; None: the first goal seen is taken as the target. Read by ``parse_config``."""
    target: tuple[float, float] | None = None
    """move_to_point: the position to reach (m), field frame with x towards the target goal (the goal the
    robot localises from) and the origin at the centre mark; given to the policy in the observation. Read by
    ``parse_config``."""


@dataclass(frozen=True)
class LocaliserSetup:
    """``[localiser]``: how the self-localiser (``perception.self_localiser``) starts each trial.

    The prior: ``start`` = [x, y] or [x, y, theta] (attack frame: x towards the target goal, origin at the
    centre mark; m, rad), the robot uniformly within ``start_radius`` m of it (``PosePrior.within``, as the 2022
    MoveToPoint rules place it round the start seed they give, and as the simulator's prior there) and, with a
    theta, within ``heading_sigma`` rad (std; without one: any heading); else the ``[trial] goal_hint`` (the
    rough target-goal centre in the robot frame) within ``hint_sigma`` m; else no prior (the localiser starts lost). ``seed``: its random numbers (recorded, so a
    replay draws the same). ``enabled = false`` runs no localiser (the observation's pose slots say unknown)."""

    enabled: bool = True
    start: tuple[float, ...] | None = None
    """Read by ``parse_config``."""
    start_radius: float = _key(0.5, lo=0.0, hi=20.0, lo_open=True)
    heading_sigma: float = _key(0.3, lo=0.0, hi=math.pi, lo_open=True)
    hint_sigma: float = _key(0.5, lo=0.0, hi=20.0, lo_open=True)
    seed: int = _key(0, lo=0, hi=2**31 - 1)


@dataclass(frozen=True)
class RecordingConfig:
    """``dir``: where each run writes ``frames.avi`` and ``log.jsonl`` (None: no recording)."""

    dir: Path | None = _key(None, path="dir", exists=False)
    video: bool = True


@dataclass(frozen=True)
class RobotConfig:
    camera: CameraConfig
    perception: PerceptionConfig
    policy: PolicyConfig
    field: FieldGeometry
    """The field the robot plays on (the policy's map of lines and defense areas, the pipeline's range)."""
    link: LinkConfig = field(default_factory=LinkConfig)
    limits: CommandLimits = field(default_factory=CommandLimits)
    safety: SafetyConfig = field(default_factory=SafetyConfig)
    start: StartConfig = field(default_factory=StartConfig)
    trial: TrialConfig = field(default_factory=TrialConfig)
    recording: RecordingConfig = field(default_factory=RecordingConfig)
    localiser: LocaliserSetup = field(default_factory=LocaliserSetup)
    ball: BallModel = field(default_factory=BallModel)
    """The ball on this carpet: the model of ``[perception] ball_model``, else TIGERs' measured defaults
    (the simulated world of ``--sim`` uses it)."""
    source: Path | None = None
    """The file this configuration was read from."""


LIMIT_RANGES: dict[str, tuple[float, float]] = {
    "max_speed": (0.0, 6.0), "max_angular_speed": (0.0, 30.0), "max_kick_speed": (0.0, RULE_MAX_KICK_SPEED)}
"""[limits]: the accepted range of each ``perception.action.CommandLimits`` field (lower bound excluded);
the defaults are the dataclass's."""


# --- parsing ------------------------------------------------------------------------------------------
_SECTIONS = ("camera", "perception", "policy", "link", "limits", "safety", "start", "trial", "recording", "localiser",
             "field")


class _Section:
    """Typed access to one TOML table, remembering which keys were used."""

    def __init__(self, name: str, table: Any, where: str) -> None:
        if not isinstance(table, Mapping):
            raise ConfigError(f"{where}: [{name}] must be a table, got {type(table).__name__}")
        self.name, self.table, self.where = name, dict(table), where

    def _err(self, key: str, msg: str) -> ConfigError:
        return ConfigError(f"{self.where}: [{self.name}] {key}: {msg}")

    def check_keys(self, allowed: tuple[str, ...]) -> None:
        unknown = sorted(set(self.table) - set(allowed))
        if unknown:
            raise ConfigError(
                f"{self.where}: unknown key(s) {', '.join(map(repr, unknown))} in [{self.name}]; "
                f"expected any of {', '.join(allowed)}"
            )

    def has(self, key: str) -> bool:
        return key in self.table

    def str(self, key: str, default: str | None = None, choices: tuple[str, ...] | None = None) -> str:
        v = self.table.get(key, default)
        if v is None:
            raise self._err(key, "is required")
        if isinstance(v, int) and not isinstance(v, bool) and key == "device":
            v = str(v)  # a V4L2 device index written as a number
        if not isinstance(v, str):
            raise self._err(key, f"must be a string, got {v!r}")
        if choices is not None and v not in choices:
            raise self._err(key, f"must be one of {', '.join(choices)}, got {v!r}")
        return v

    def number(self, key: str, default: float, lo: float, hi: float, lo_open: bool = False) -> float:
        v = self.table.get(key, default)
        if isinstance(v, bool) or not isinstance(v, (int, float)):
            raise self._err(key, f"must be a number, got {v!r}")
        v = float(v)
        if not math.isfinite(v):
            raise self._err(key, f"must be finite, got {v}")
        if v < lo or v > hi or (lo_open and v == lo):
            left = "(" if lo_open else "["
            raise self._err(key, f"must be in {left}{lo}, {hi}], got {v}")
        return v

    def integer(self, key: str, default: int, lo: int, hi: int) -> int:
        v = self.table.get(key, default)
        if isinstance(v, bool) or not isinstance(v, int):
            raise self._err(key, f"must be an integer, got {v!r}")
        if not lo <= v <= hi:
            raise self._err(key, f"must be in [{lo}, {hi}], got {v}")
        return v

    def boolean(self, key: str, default: bool) -> bool:
        v = self.table.get(key, default)
        if not isinstance(v, bool):
            raise self._err(key, f"must be true or false, got {v!r}")
        return v

    def path(self, key: str, base: Path, required: bool, must_exist: bool = True, kind: str = "file") -> Path | None:
        v = self.table.get(key)
        if v is None or v == "":
            if required:
                raise self._err(key, "is required")
            return None
        if not isinstance(v, str):
            raise self._err(key, f"must be a path string, got {v!r}")
        p = Path(v).expanduser()
        if not p.is_absolute():
            p = (base / p).resolve()
        if must_exist:
            if kind == "file" and not p.is_file():
                raise FileNotFoundError(f"{self.where}: [{self.name}] {key}: no such file: {p}")
            if kind == "dir" and not p.is_dir():
                raise FileNotFoundError(f"{self.where}: [{self.name}] {key}: no such directory: {p}")
            if kind == "any" and not p.exists():
                raise FileNotFoundError(f"{self.where}: [{self.name}] {key}: no such file or directory: {p}")
        return p

    def read(self, cls: type, base: Path, check_files: bool, given: Mapping[str, Any] | None = None,
             ranges: Mapping[str, tuple[float, float]] | None = None) -> Any:
        """An instance of the dataclass ``cls`` from this table: every field is a key, read by its type,
        default and ``_key`` metadata (``ranges``: (lo, hi], for a dataclass without that metadata); the
        fields in ``given`` were read by the caller."""
        given = dict(given or {})
        hints = get_type_hints(cls)
        self.check_keys(tuple(f.name for f in fields(cls) if f.init))
        values = {}
        for f in fields(cls):
            if not f.init:
                continue
            if f.name in given:
                values[f.name] = given[f.name]
                continue
            m = dict(f.metadata)
            if ranges is not None and f.name in ranges:
                m.update(lo=ranges[f.name][0], hi=ranges[f.name][1], lo_open=True)
            default = None if f.default is MISSING else f.default
            kind = hints[f.name]
            if kind is bool:
                values[f.name] = self.boolean(f.name, default)
            elif kind is int:
                values[f.name] = self.integer(f.name, default, m["lo"], m["hi"])
            elif kind is float:
                values[f.name] = self.number(f.name, default, m["lo"], m["hi"], lo_open=m["lo_open"])
            elif kind is str:
                values[f.name] = self.str(f.name, default, m.get("choices"))
            elif kind == Path | None:
                values[f.name] = self.path(f.name, base, required=m.get("required", False) and check_files,
                                           must_exist=check_files and m.get("exists", True),
                                           kind=m.get("path") or "file")
            else:
                raise TypeError(f"{cls.__name__}.{f.name}: no reader for {kind}; read it by hand")
        return cls(**values)


def parse_config(data: Mapping[str, Any], base_dir: Path, where: str = "config", check_files: bool = True) -> RobotConfig:
    """Validate a parsed TOML document. ``check_files=False`` skips the existence checks (the simulator
    mode fills in the camera and detector itself)."""
    unknown = sorted(set(data) - set(_SECTIONS))
    if unknown:
        raise ConfigError(f"{where}: unknown section(s) {', '.join(map(repr, unknown))}; expected any of {', '.join(_SECTIONS)}")
    sec = {name: _Section(name, data.get(name, {}), where) for name in _SECTIONS}
    for name in ("camera", "perception", "policy"):
        if name not in data and check_files:
            raise ConfigError(f"{where}: section [{name}] is required")

    c = sec["camera"]
    kind = c.str("kind", CameraConfig.kind, CAMERA_KINDS)
    video_or_images = check_files and kind in ("video", "images")
    camera = c.read(CameraConfig, base_dir, check_files, given={
        "path": c.path("path", base_dir, required=video_or_images, must_exist=check_files,
                       kind="dir" if kind == "images" else "file")})
    if len(camera.fourcc) != 4:
        raise c._err("fourcc", f"must be 4 characters (e.g. MJPG, YUYV), got {camera.fourcc!r}")
    if kind == "gstreamer" and "appsink" not in camera.pipeline:
        raise c._err("pipeline", "a GStreamer pipeline ending in 'appsink' is required for kind = \"gstreamer\"")

    perception = sec["perception"].read(PerceptionConfig, base_dir, check_files)
    ball = BallModel()
    if perception.ball_model is not None and check_files:
        try:
            ball = load_ball_model(perception.ball_model)
        except ValueError as exc:
            raise sec["perception"]._err("ball_model", str(exc)) from None

    t = sec["trial"]
    xy = {}
    for key, frame in (("goal_hint", "robot frame"), ("target", "field frame")):
        value = t.table.get(key)
        if value is not None:
            ok = isinstance(value, list) and len(value) == 2 and all(
                isinstance(v, (int, float)) and not isinstance(v, bool) and math.isfinite(v) for v in value)
            if not ok:
                raise t._err(key, f"must be [x, y] in metres ({frame}), got {value!r}")
            value = (float(value[0]), float(value[1]))
        xy[key] = value
    trial = t.read(TrialConfig, base_dir, check_files, given=xy)
    if trial.target is not None and trial.task != "move_to_point":
        raise t._err("target", f"only move_to_point has a target; [trial] task is {trial.task!r}")

    pol = sec["policy"]
    pol.check_keys(("model",))
    spec = pol.str("model", f"scripted:{trial.task}" if not check_files else None)
    if spec.startswith("scripted:"):
        task = spec.split(":", 1)[1]
        if task not in TASKS:
            raise pol._err("model", f"unknown scripted task {task!r}; choose from {', '.join(TASKS)}")
        if task != trial.task:
            raise pol._err("model", f"scripted policy for {task!r} but [trial] task is {trial.task!r}")
        policy = PolicyConfig(spec)
    else:
        if not spec.endswith(".onnx"):
            raise pol._err("model", f"must be 'scripted:<task>' or the path of an .onnx policy, got {spec!r}")
        onnx_path = pol.path("model", base_dir, required=True, must_exist=check_files)
        policy = PolicyConfig(spec, onnx_path)

    lk = sec["link"]
    link = lk.read(LinkConfig, base_dir, check_files)
    if link.kind == "udp" and not link.host:
        raise lk._err("host", "must name the robot for kind = \"udp\"")
    limits = sec["limits"].read(CommandLimits, base_dir, check_files, ranges=LIMIT_RANGES)
    safety = sec["safety"].read(SafetyConfig, base_dir, check_files)
    start = sec["start"].read(StartConfig, base_dir, check_files)
    r = sec["recording"]
    recording = r.read(RecordingConfig, base_dir, check_files)
    if recording.dir is not None and recording.dir.exists() and not recording.dir.is_dir():
        raise r._err("dir", f"exists and is not a directory: {recording.dir}")

    loc = sec["localiser"]
    start_pose = loc.table.get("start")
    if start_pose is not None:
        ok = isinstance(start_pose, list) and len(start_pose) in (2, 3) and all(
            isinstance(v, (int, float)) and not isinstance(v, bool) and math.isfinite(v) for v in start_pose)
        if not ok:
            raise loc._err("start", f"must be [x, y] or [x, y, theta] (m, rad; attack frame), got {start_pose!r}")
        start_pose = tuple(float(v) for v in start_pose)
    localiser = loc.read(LocaliserSetup, base_dir, check_files, given={"start": start_pose})

    try:
        field_geometry = field_from_table(sec["field"].table, f"{where}: [field]")
    except ValueError as exc:
        raise ConfigError(str(exc)) from None

    return RobotConfig(camera=camera, perception=perception, policy=policy, field=field_geometry, link=link,
                       limits=limits, safety=safety, start=start, trial=trial, recording=recording, localiser=localiser,
                       ball=ball)


def load_config(path: str | Path, check_files: bool = True) -> RobotConfig:
    """Read and validate a TOML config file (see the module docstring for what is refused)."""
    path = Path(path)
    if not path.is_file():
        raise FileNotFoundError(f"config file not found: {path}")
    try:
        data = tomllib.loads(path.read_text(encoding="utf-8"))
    except tomllib.TOMLDecodeError as exc:
        raise ConfigError(f"{path}: not valid TOML: {exc}") from exc
    cfg = parse_config(data, path.resolve().parent, where=str(path), check_files=check_files)
    return replace(cfg, source=path.resolve())


def config_summary(cfg: RobotConfig) -> dict[str, Any]:
    """A JSON-ready view of the configuration (paths as strings), written at the top of the run log."""

    def conv(v: Any) -> Any:
        if isinstance(v, Path):
            return str(v)
        if hasattr(v, "__dataclass_fields__"):
            return {f.name: conv(getattr(v, f.name)) for f in fields(v)}
        return v

    return conv(cfg)
