"""The robot program's configuration: one TOML file -> frozen, validated dataclasses.

See ``hardware/robot.example.toml`` for every key with its meaning. Relative paths are resolved
against the directory of the config file. ``load_config`` refuses, with a message naming the key:
unknown sections or keys, wrong types, out-of-range values, and missing files (camera YAML, detector,
regression, ONNX policy). Units: metres, seconds, radians (speed limits in m/s and rad/s).
"""

from __future__ import annotations

import math
import sys
from dataclasses import dataclass, field, fields, replace
from pathlib import Path
from typing import Any, Mapping

from perception.action import RULE_MAX_KICK_SPEED, CommandLimits
from perception.field import DIVISION_B, FIELDS, FieldGeometry

if sys.version_info >= (3, 11):
    import tomllib
else:  # Python 3.10 (JetPack 6)
    import tomli as tomllib

TASKS: tuple[str, ...] = ("grab_ball", "empty_goal", "defended_goal")
CAMERA_KINDS: tuple[str, ...] = ("v4l2", "gstreamer", "video", "images", "sim")
LINK_KINDS: tuple[str, ...] = ("udp", "serial", "dry-run")
START_KINDS: tuple[str, ...] = ("keyboard", "udp", "immediate")


class ConfigError(ValueError):
    """A configuration that cannot be used; the message names the file, section and key."""


@dataclass(frozen=True)
class CameraConfig:
    """Where frames come from and how the camera is calibrated.

    ``kind``: ``v4l2`` (``device``: index like ``0`` or a path like ``/dev/video0``; ``width`` x ``height``
    at ``fps`` with ``fourcc``), ``gstreamer`` (``pipeline``: a GStreamer string ending in ``appsink``),
    ``video`` (``path`` to a video file), ``images`` (``path`` to a folder of images, replayed in name
    order at ``fps``), ``sim`` (frames served by ``hardware.sim_peer``)."""

    calibration: Path | None
    kind: str = "v4l2"
    device: str = "0"
    pipeline: str = ""
    path: Path | None = None
    width: int = 640
    height: int = 480
    fps: float = 30.0
    fourcc: str = "MJPG"


@dataclass(frozen=True)
class PerceptionConfig:
    """The detector model (ONNX, or a TensorRT engine where the pipeline supports it) and the optional
    ground-regression file from ``ssl-blackout calibrate``."""

    detector: Path | None
    regression: Path | None = None


@dataclass(frozen=True)
class PolicyConfig:
    """``spec`` is ``scripted:<task>`` or the path of an ONNX policy exported by ``ssl-blackout train``."""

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

    kind: str = "dry-run"
    host: str = "127.0.0.1"
    port: int = 20011
    local_port: int = 0
    device: str = "/dev/ttyTHS1"
    baud: int = 115200
    reply_timeout: float = 0.25
    dribbler_speed: float = 1.0


@dataclass(frozen=True)
class SafetyConfig:
    """``watchdog_timeout``: seconds without a new frame or percept before the stop command;
    ``stop_interval``: period of the stop commands repeated while stopped."""

    watchdog_timeout: float = 0.1
    stop_interval: float = 0.1


@dataclass(frozen=True)
class StartConfig:
    """``keyboard`` (Enter starts, ``s`` stops, ``h`` halts), ``udp`` (referee-style text commands on
    ``host``:``port``, see ``hardware.runner.REFEREE_COMMANDS``) or ``immediate`` (no gating: replay)."""

    kind: str = "keyboard"
    host: str = "0.0.0.0"
    port: int = 10010


@dataclass(frozen=True)
class TrialConfig:
    task: str = "grab_ball"
    time_limit: float = 30.0
    """Seconds from the start signal to the end of the trial."""
    success_hold: float = 0.2
    """grab_ball: seconds the ball sensor must stay on with the robot stopped to count as success."""
    stopped_speed: float = 0.05
    """grab_ball: translational speed (m/s) below which the robot counts as stopped."""
    stopped_omega: float = 0.2
    """grab_ball: turn rate (rad/s) below which the robot counts as stopped."""
    goal_hint: tuple[float, float] | None = None
    """Rough (x, y) of the target goal's centre in the robot frame at the start (m), only used to tell the
    target goal from the other one; None: the first goal seen is taken as the target."""


@dataclass(frozen=True)
class RecordingConfig:
    """``dir``: where each run writes ``frames.avi`` and ``log.jsonl`` (None: no recording)."""

    dir: Path | None = None
    video: bool = True


@dataclass(frozen=True)
class RobotConfig:
    camera: CameraConfig
    perception: PerceptionConfig
    policy: PolicyConfig
    link: LinkConfig = field(default_factory=LinkConfig)
    limits: CommandLimits = field(default_factory=CommandLimits)
    safety: SafetyConfig = field(default_factory=SafetyConfig)
    start: StartConfig = field(default_factory=StartConfig)
    trial: TrialConfig = field(default_factory=TrialConfig)
    recording: RecordingConfig = field(default_factory=RecordingConfig)
    field: FieldGeometry = DIVISION_B
    """The field the robot plays on (the policy's map of lines and defense areas, the pipeline's range)."""
    source: Path | None = None
    """The file this configuration was read from."""

    def with_changes(self, **sections: Any) -> "RobotConfig":
        return replace(self, **sections)


# --- parsing ------------------------------------------------------------------------------------------
_SECTIONS = ("camera", "perception", "policy", "link", "limits", "safety", "start", "trial", "recording", "field")
FIELD_SIZES: tuple[str, ...] = ("length", "width", "goal_width", "goal_depth", "defense_width", "defense_depth",
                                "boundary_width")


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
    c.check_keys(("calibration", "kind", "device", "pipeline", "path", "width", "height", "fps", "fourcc"))
    kind = c.str("kind", "v4l2", CAMERA_KINDS)
    fourcc = c.str("fourcc", "MJPG")
    if len(fourcc) != 4:
        raise c._err("fourcc", f"must be 4 characters (e.g. MJPG, YUYV), got {fourcc!r}")
    camera = CameraConfig(
        calibration=c.path("calibration", base_dir, required=check_files, must_exist=check_files),
        kind=kind,
        device=c.str("device", "0"),
        pipeline=c.str("pipeline", ""),
        path=c.path("path", base_dir, required=check_files and kind in ("video", "images"), must_exist=check_files,
                    kind="dir" if kind == "images" else "file"),
        width=c.integer("width", 640, 16, 8192),
        height=c.integer("height", 480, 16, 8192),
        fps=c.number("fps", 30.0, 0.0, 1000.0, lo_open=True),
        fourcc=fourcc,
    )
    if kind == "gstreamer" and "appsink" not in camera.pipeline:
        raise c._err("pipeline", "a GStreamer pipeline ending in 'appsink' is required for kind = \"gstreamer\"")

    p = sec["perception"]
    p.check_keys(("detector", "regression"))
    perception = PerceptionConfig(
        detector=p.path("detector", base_dir, required=check_files, must_exist=check_files),
        regression=p.path("regression", base_dir, required=False, must_exist=check_files),
    )

    t = sec["trial"]
    t.check_keys(("task", "time_limit", "success_hold", "stopped_speed", "stopped_omega", "goal_hint"))
    hint = t.table.get("goal_hint")
    if hint is not None:
        ok = isinstance(hint, list) and len(hint) == 2 and all(
            isinstance(v, (int, float)) and not isinstance(v, bool) and math.isfinite(v) for v in hint)
        if not ok:
            raise t._err("goal_hint", f"must be [x, y] in metres (robot frame), got {hint!r}")
        hint = (float(hint[0]), float(hint[1]))
    trial = TrialConfig(
        task=t.str("task", "grab_ball", TASKS),
        time_limit=t.number("time_limit", 30.0, 0.0, 600.0, lo_open=True),
        success_hold=t.number("success_hold", 0.2, 0.0, 10.0),
        stopped_speed=t.number("stopped_speed", 0.05, 0.0, 1.0, lo_open=True),
        stopped_omega=t.number("stopped_omega", 0.2, 0.0, 5.0, lo_open=True),
        goal_hint=hint,
    )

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
    lk.check_keys(("kind", "host", "port", "local_port", "device", "baud", "reply_timeout", "dribbler_speed"))
    link = LinkConfig(
        kind=lk.str("kind", "dry-run", LINK_KINDS),
        host=lk.str("host", "127.0.0.1"),
        port=lk.integer("port", 20011, 1, 65535),
        local_port=lk.integer("local_port", 0, 0, 65535),
        device=lk.str("device", "/dev/ttyTHS1"),
        baud=lk.integer("baud", 115200, 300, 12_000_000),
        reply_timeout=lk.number("reply_timeout", 0.25, 0.0, 5.0, lo_open=True),
        dribbler_speed=lk.number("dribbler_speed", 1.0, 0.0, 1.0),
    )
    if link.kind == "udp" and not link.host:
        raise lk._err("host", "must name the robot for kind = \"udp\"")

    lim = sec["limits"]
    lim.check_keys(("max_speed", "max_angular_speed", "max_kick_speed"))
    limits = CommandLimits(
        max_speed=lim.number("max_speed", 2.5, 0.0, 6.0, lo_open=True),
        max_angular_speed=lim.number("max_angular_speed", 6.0, 0.0, 30.0, lo_open=True),
        max_kick_speed=lim.number("max_kick_speed", RULE_MAX_KICK_SPEED, 0.0, RULE_MAX_KICK_SPEED, lo_open=True),
    )

    s = sec["safety"]
    s.check_keys(("watchdog_timeout", "stop_interval"))
    safety = SafetyConfig(
        watchdog_timeout=s.number("watchdog_timeout", 0.1, 0.01, 2.0),
        stop_interval=s.number("stop_interval", 0.1, 0.01, 1.0),
    )

    st = sec["start"]
    st.check_keys(("kind", "host", "port"))
    start = StartConfig(
        kind=st.str("kind", "keyboard", START_KINDS),
        host=st.str("host", "0.0.0.0"),
        port=st.integer("port", 10010, 0, 65535),
    )

    r = sec["recording"]
    r.check_keys(("dir", "video"))
    recording = RecordingConfig(dir=r.path("dir", base_dir, required=False, must_exist=False), video=r.boolean("video", True))
    if recording.dir is not None and recording.dir.exists() and not recording.dir.is_dir():
        raise r._err("dir", f"exists and is not a directory: {recording.dir}")

    fd = sec["field"]
    fd.check_keys(("name",) + FIELD_SIZES)
    base = FIELDS[fd.str("name", DIVISION_B.name, tuple(FIELDS))]
    sizes = {k: fd.number(k, getattr(base, k), 0.0, 30.0, lo_open=True) for k in FIELD_SIZES if fd.has(k)}
    try:
        field_geometry = replace(base, name=base.name if not sizes else f"{base.name}_custom", **sizes)
    except ValueError as exc:
        raise ConfigError(f"{where}: [field] {exc}") from None

    return RobotConfig(camera, perception, policy, link, limits, safety, start, trial, recording, field_geometry)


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
