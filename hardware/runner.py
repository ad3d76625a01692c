"""The robot program's loop, at the camera's rate:

    capture -> perception pipeline -> observation -> policy -> action -> command -> watchdog gate -> link

Trial flow (like a challenge trial): WAITING (the robot is held with the stop command; perception runs so
the tracker is warm) -> START (start signal) -> RUNNING (the policy drives) -> ENDED. A trial ends on
success, on the time limit, on a STOP / HALT / FAILURE command, at the end of a replayed stream, or when
the watchdog latched (stall, exception, silent robot, SIGINT/SIGTERM). After the end the robot stays
stopped: the watchdog repeats the stop command until the program exits.

Success: for ``grab_ball`` the robot decides itself (ball sensor on with the robot stopped for
``success_hold`` s, the task's rule); for the goal tasks the referee says so (``SUCCESS`` / ``GOAL``;
in ``--sim`` the simulator peer sends it). ``move_to_point``: the observation carries ``target`` (the
robot config's, attack frame); the trial ends (outcome ``still``) once the robot, having moved, has stood
still for ``still_time`` s (10, the rules; still: speed below ``stopped_speed`` and turn rate below
``stopped_omega``); only the referee can measure the distance and say SUCCESS.

Referee-style start signal (UDP, one ASCII word per datagram, case-insensitive, surrounding whitespace
ignored; e.g. ``echo -n START | nc -u -w0 ROBOT_IP 10010``):

    START (aliases FORCE_START, NORMAL_START)   start the trial
    STOP                                        end the trial (not a success), robot stopped
    HALT                                        end the trial, robot stopped
    SUCCESS (alias GOAL)                        the referee saw the task done: end as a success
    FAILURE                                     end as a failure

Clocks: the trial clock (time limit, ``time_left``, ``dt``) runs on the frame timestamps, so a replay or
the lock-stepped simulator behave like the live robot; the watchdog runs on ``time.monotonic()``.

Self-localisation: with a ``localiser`` (``perception.self_localiser.SelfLocaliser``) the onboard step runs it
on each frame's landmarks and the odometry, from ``prior`` (reset with the random ``localiser_seed`` at the
program's start and again at START, so a replay draws the same numbers; what it settled on while the robot
waited is not kept: from one standing view it can settle on a look-alike pose that the prior does not rule
out, see docs/jetson.md); each frame record carries its
belief (``belief_record``: the best hypothesis's x, y, theta, sigmas and weight, ``known``, the number of
hypotheses), and a replay must reproduce it (``REPLAYED_KEYS``). An exception in the localiser stops the
robot like one in the pipeline.
"""

from __future__ import annotations

import json
import math
import queue
import socket
import sys
import threading
import time
from abc import ABC, abstractmethod
from dataclasses import asdict, dataclass, field
from pathlib import Path
from typing import Any, Callable, Protocol

import numpy as np

from hardware.camera_source import EndOfStream, Frame, FrameSource, SourceError
from hardware.links import RobotLink, RobotState
from hardware.watchdog import Watchdog
from perception.action import CommandLimits, action_to_command
from perception.memory import OdometryDelta
from perception.observation import Proprioception
from perception.onboard_step import OnboardStep

REFEREE_COMMANDS: dict[str, str] = {
    "START": "START",
    "FORCE_START": "START",
    "NORMAL_START": "START",
    "STOP": "STOP",
    "HALT": "HALT",
    "SUCCESS": "SUCCESS",
    "GOAL": "SUCCESS",
    "FAILURE": "FAILURE",
}

OUTCOMES = ("success", "failure", "time_limit", "stopped", "halted", "end_of_stream", "watchdog", "error", "interrupted")


def parse_referee(data: bytes) -> str | None:
    """The canonical command of one referee datagram (``START``, ``STOP``, ``HALT``, ``SUCCESS``,
    ``FAILURE``), or None when it is not one."""
    try:
        word = data.decode("ascii").strip().upper()
    except UnicodeDecodeError:
        return None
    return REFEREE_COMMANDS.get(word)


# --- start signals ------------------------------------------------------------------------------------
class StartSignal(ABC):
    @abstractmethod
    def poll(self) -> list[str]:
        """Referee commands received since the last call (canonical names), oldest first."""

    def close(self) -> None:
        pass

    def describe(self) -> str:
        return type(self).__name__


class QueueSignal(StartSignal):
    """Commands pushed by code (tests, replay of a recorded run, ``immediate`` start)."""

    def __init__(self, *initial: str) -> None:
        self._q: queue.SimpleQueue[str] = queue.SimpleQueue()
        for c in initial:
            self.push(c)

    def push(self, command: str) -> None:
        canon = REFEREE_COMMANDS.get(command.upper())
        if canon is None:
            raise ValueError(f"unknown referee command {command!r}; expected one of {sorted(REFEREE_COMMANDS)}")
        self._q.put(canon)

    def poll(self) -> list[str]:
        out = []
        while True:
            try:
                out.append(self._q.get_nowait())
            except queue.Empty:
                return out

    def describe(self) -> str:
        return "immediate start"


class UdpRefereeSignal(StartSignal):
    """Referee-style text commands (see the module docstring) on a UDP port."""

    def __init__(self, host: str = "0.0.0.0", port: int = 10010) -> None:
        self._sock = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
        try:
            self._sock.bind((host, int(port)))
        except OSError as exc:
            self._sock.close()
            raise OSError(f"cannot listen for referee commands on udp {host}:{port}: {exc}") from exc
        self._sock.setblocking(False)
        self.ignored = 0

    @property
    def address(self) -> tuple[str, int]:
        return self._sock.getsockname()

    def poll(self) -> list[str]:
        out = []
        while True:
            try:
                data, _ = self._sock.recvfrom(256)
            except (BlockingIOError, InterruptedError):
                return out
            cmd = parse_referee(data)
            if cmd is None:
                self.ignored += 1
            else:
                out.append(cmd)

    def close(self) -> None:
        self._sock.close()

    def describe(self) -> str:
        host, port = self.address
        return f"referee commands on udp {host}:{port} (START, STOP, HALT, SUCCESS, FAILURE)"


class KeyboardSignal(StartSignal):
    """Lines typed on stdin: Enter or ``start`` starts, ``s``/``stop`` stops, ``h``/``halt`` halts,
    ``g``/``success`` declares success, ``f``/``failure`` failure."""

    KEYS = {"": "START", "start": "START", "s": "STOP", "stop": "STOP", "h": "HALT", "halt": "HALT",
            "g": "SUCCESS", "success": "SUCCESS", "goal": "SUCCESS", "f": "FAILURE", "failure": "FAILURE"}

    def __init__(self, stream=None) -> None:
        self._inner = QueueSignal()
        self._stream = stream if stream is not None else sys.stdin
        threading.Thread(target=self._read, name="keyboard", daemon=True).start()

    def _read(self) -> None:
        for line in self._stream:
            cmd = self.KEYS.get(line.strip().lower())
            if cmd is not None:
                self._inner.push(cmd)

    def poll(self) -> list[str]:
        return self._inner.poll()

    def describe(self) -> str:
        return "keyboard: Enter = START, s = STOP, h = HALT, g = SUCCESS, f = FAILURE"


# --- timing statistics --------------------------------------------------------------------------------
class StageTimer:
    """Per-stage durations (ms) with mean / median / 95th percentile / max."""

    def __init__(self) -> None:
        self._samples: dict[str, list[float]] = {}

    def add(self, stage: str, ms: float) -> None:
        self._samples.setdefault(stage, []).append(float(ms))

    def summary(self) -> dict[str, dict[str, float]]:
        out = {}
        for stage, vals in self._samples.items():
            a = np.asarray(vals)
            out[stage] = {"n": int(a.size), "mean": float(a.mean()), "p50": float(np.median(a)),
                          "p95": float(np.percentile(a, 95)), "max": float(a.max())}
        return out

    def table(self) -> str:
        rows = ["stage           n    mean ms   p50 ms   p95 ms   max ms"]
        for stage, s in self.summary().items():
            rows.append(f"{stage:<12} {s['n']:>5} {s['mean']:>9.2f} {s['p50']:>8.2f} {s['p95']:>8.2f} {s['max']:>8.2f}")
        return "\n".join(rows)


# --- recording ----------------------------------------------------------------------------------------
def _jsonable(v: Any) -> Any:
    if isinstance(v, dict):
        return {str(k): _jsonable(x) for k, x in v.items()}
    if isinstance(v, (list, tuple)):
        return [_jsonable(x) for x in v]
    if isinstance(v, np.ndarray):
        return _jsonable(v.tolist())
    if isinstance(v, (np.floating, float)):
        f = float(v)
        return f if math.isfinite(f) else None
    if isinstance(v, (np.integer,)):
        return int(v)
    if isinstance(v, (np.bool_,)):
        return bool(v)
    if isinstance(v, Path):
        return str(v)
    if hasattr(v, "value") and hasattr(v, "name"):  # enums
        return v.name
    return v


class Recorder:
    """Writes ``frames.avi`` (lossless FFV1 where OpenCV has it, else MJPG) and ``log.jsonl`` (one JSON
    object per line: a ``header``, one ``frame`` record per processed frame, ``event`` records, and the
    ``result``) into ``directory``. ``hardware.cli`` replays such a directory with ``--replay``."""

    def __init__(self, directory: str | Path, video: bool = True, fps: float = 30.0) -> None:
        self.dir = Path(directory)
        self.dir.mkdir(parents=True, exist_ok=True)
        self.log_path = self.dir / "log.jsonl"
        self._log = self.log_path.open("x", encoding="utf-8")  # never over another run's log
        self._video_enabled = video
        self._writer = None
        self.fps = fps
        self.video_path = self.dir / "frames.avi"
        self.codec: str | None = None
        self.frames_written = 0

    def write(self, record: dict[str, Any]) -> None:
        self._log.write(json.dumps(_jsonable(record), separators=(",", ":")) + "\n")

    def frame(self, image: np.ndarray) -> None:
        if not self._video_enabled:
            return
        import cv2

        if self._writer is None:
            h, w = image.shape[:2]
            for codec in ("FFV1", "MJPG"):
                writer = cv2.VideoWriter(str(self.video_path), cv2.VideoWriter_fourcc(*codec), self.fps, (w, h))
                if writer.isOpened():
                    self._writer, self.codec = writer, codec
                    break
            if self._writer is None:
                raise OSError(f"cannot write video {self.video_path}: no FFV1 or MJPG encoder in this OpenCV")
        self._writer.write(image)
        self.frames_written += 1

    def flush(self) -> None:
        self._log.flush()

    def close(self) -> None:
        if self._writer is not None:
            self._writer.release()
            self._writer = None
        if not self._log.closed:
            self._log.close()


def new_run_dir(root: str | Path, stamp: str | None = None) -> Path:
    """A new folder ``root/<stamp>`` for one run's recording (``stamp``: default the local date and time,
    ``%Y-%m-%d_%H%M%S``), created here. A name already taken (runs started in the same second) gets ``_2``,
    ``_3``, ...: a recording never goes into another run's folder."""
    root = Path(root)
    root.mkdir(parents=True, exist_ok=True)
    stamp = stamp or time.strftime("%Y-%m-%d_%H%M%S")
    n = 1
    while True:
        path = root / (stamp if n == 1 else f"{stamp}_{n}")
        try:
            path.mkdir()
            return path
        except FileExistsError:
            n += 1


REPLAYED_KEYS: tuple[str, ...] = ("running", "observation", "belief", "action")
"""What a replay of a recorded run must reproduce exactly, frame by frame."""


def belief_record(belief) -> dict[str, Any] | None:
    """A frame record's ``belief``: ``known``, ``hypotheses`` (count) and the best hypothesis's ``x``, ``y``,
    ``theta`` (attack frame, m and rad), ``sigma_xy`` (position std, m), ``sigma_theta`` (rad) and ``weight``
    (those None without a hypothesis); None without a localiser."""
    if belief is None:
        return None
    best = belief.best
    rec: dict[str, Any] = {"known": bool(belief.known), "hypotheses": len(belief.hypotheses)}
    for key, value in (("x", "x"), ("y", "y"), ("theta", "theta"), ("sigma_xy", "position_sigma"),
                       ("sigma_theta", "heading_sigma"), ("weight", "weight")):
        rec[key] = None if best is None else float(getattr(best, value))
    return rec


def first_divergence(recorded: list[dict[str, Any]], replayed: list[dict[str, Any]],
                     complete: bool = True) -> str | None:
    """Where the frame records of a replay first differ from the recording's in ``REPLAYED_KEYS`` (exact
    equality), as ``"frame N: ..."``; None when they agree. ``complete``: the replay must also have as many
    frames as the recording."""
    from perception.observation import describe

    names = [row[1] for row in describe()]
    rec = [r for r in recorded if r.get("type") == "frame"]
    rep = [r for r in replayed if r.get("type") == "frame"]
    for a, b in zip(rec, rep):
        for key in REPLAYED_KEYS:
            x, y = a.get(key), b.get(key)
            if x == y:
                continue
            if isinstance(x, dict) and isinstance(y, dict):
                k = next(k for k in sorted(set(x) | set(y)) if x.get(k) != y.get(k))
                return f"frame {a.get('index')}: {key}.{k} recorded {x.get(k)!r}, replayed {y.get(k)!r}"
            if isinstance(x, list) and isinstance(y, list) and len(x) == len(y):
                k = next(i for i, (u, v) in enumerate(zip(x, y)) if u != v)
                name = f" ({names[k]})" if key == "observation" and k < len(names) else ""
                return f"frame {a.get('index')}: {key}[{k}]{name} recorded {x[k]!r}, replayed {y[k]!r}"
            return f"frame {a.get('index')}: {key} recorded {x!r}, replayed {y!r}"
    if complete and len(rec) != len(rep):
        return f"frame {min(len(rec), len(rep))}: the recording has {len(rec)} frames, the replay {len(rep)}"
    return None


def read_log(path: str | Path) -> list[dict[str, Any]]:
    """The records of a ``log.jsonl`` (malformed lines raise ``ValueError`` with the line number)."""
    out = []
    with Path(path).open(encoding="utf-8") as f:
        for i, line in enumerate(f, 1):
            if not line.strip():
                continue
            try:
                out.append(json.loads(line))
            except json.JSONDecodeError as exc:
                raise ValueError(f"{path}:{i}: not a JSON line: {exc}") from exc
    return out


# --- the loop -----------------------------------------------------------------------------------------
class Pipeline(Protocol):
    def process(self, frame_bgr: np.ndarray, odometry: OdometryDelta, dt: float) -> Any: ...

    def reset(self, goal_hint: np.ndarray | None = None) -> None: ...


@dataclass(frozen=True)
class TrialResult:
    outcome: str
    """One of ``OUTCOMES``."""
    reason: str
    frames: int
    """Frames processed, waiting included."""
    running_frames: int
    duration: float
    """Trial time from START to the end, on the frame clock (s); 0 if it never started."""
    started: bool
    timings: dict[str, dict[str, float]] = field(default_factory=dict)

    @property
    def success(self) -> bool:
        return self.outcome == "success"


class _TimedLocaliser:
    """A localiser that keeps the duration of its latest ``step`` (ms) in ``last_ms``."""

    def __init__(self, inner: Any) -> None:
        self.inner = inner
        self.last_ms = 0.0

    def reset(self, prior: Any, seed: int | None = None) -> Any:
        return self.inner.reset(prior, seed=seed)

    def step(self, landmarks: Any, odometry: OdometryDelta, dt: float) -> Any:
        t = time.perf_counter()
        belief = self.inner.step(landmarks, odometry, dt)
        self.last_ms = (time.perf_counter() - t) * 1e3
        return belief

    @property
    def belief(self) -> Any:
        return self.inner.belief

    @property
    def particles(self) -> Any:
        return self.inner.particles


def _belief_text(rec: dict[str, Any] | None) -> str:
    if rec is None:
        return ""
    if rec["x"] is None:
        return "; pose: no hypothesis"
    return (f"; pose x={rec['x']:.2f} y={rec['y']:.2f} theta={math.degrees(rec['theta']):.0f} deg "
            f"+-{rec['sigma_xy']:.2f} m, {'known' if rec['known'] else 'not known'}, {rec['hypotheses']} hyp.")


def _percept_record(p) -> dict[str, Any]:
    return {"x": p.x, "y": p.y, "sigma": p.sigma, "visible": p.visible, "age": p.age, "confidence": p.confidence}


def _detection_record(d) -> dict[str, Any]:
    rec = {"cls": int(d.cls), "score": float(d.score)}
    box = getattr(d, "box", None)
    if box is not None:
        rec["box"] = [float(v) for v in np.asarray(box).reshape(-1)]
    return rec


class Runner:
    """One trial of the robot program. Everything is passed in (tests pass their own pieces):

    ``source``: a ``FrameSource``; ``pipeline``: ``process(frame, OdometryDelta, dt) -> PipelineOutput`` and
    ``reset(goal_hint)``, run with the observation encoder as ``perception.onboard_step.OnboardStep`` (the
    simulator's perception mode runs the same step; it sets the rule of the first frame after a reset);
    ``policy``: ``policy(obs) -> action`` with ``reset()``; ``link``: a ``RobotLink`` (clamps to the safety
    limits); ``watchdog``: the gate in front of ``link``; ``start``: a ``StartSignal``.
    ``action_limits``: the scaling of actions into commands (the simulator's, so a policy behaves as it was
    trained; the link then clamps to the configured limits). ``on_frame``: called with each new frame
    before processing (replay of a recorded run feeds the recorded odometry there). ``localiser``: a
    ``SelfLocaliser`` run in the onboard step from ``prior`` (a ``PosePrior``) with ``localiser_seed`` (see the
    module docstring); None: no pose belief.
    """

    def __init__(
        self,
        source: FrameSource,
        pipeline: Pipeline,
        policy: Callable[[np.ndarray], np.ndarray],
        link: RobotLink,
        watchdog: Watchdog,
        start: StartSignal,
        task: str,
        time_limit: float,
        success_hold: float = 0.2,
        stopped_speed: float = 0.05,
        stopped_omega: float = 0.2,
        action_limits: CommandLimits | None = None,
        recorder: Recorder | None = None,
        on_frame: Callable[[Frame], None] | None = None,
        nominal_fps: float = 30.0,
        report_every: float = 5.0,
        log: Callable[[str], None] | None = None,
        max_frames: int | None = None,
        goal_hint: np.ndarray | None = None,
        target: tuple[float, float] | None = None,
        still_time: float = 10.0,
        localiser: Any = None,
        prior: Any = None,
        localiser_seed: int = 0,
    ) -> None:
        if not (math.isfinite(time_limit) and time_limit > 0):
            raise ValueError(f"time_limit must be a positive number of seconds, got {time_limit!r}")
        if task == "move_to_point" and target is None:
            raise ValueError("task move_to_point needs a target: [trial] target = [x, y] in the robot config")
        self.source, self.pipeline, self.policy, self.link = source, pipeline, policy, link
        if localiser is not None and prior is None:
            raise ValueError("a localiser needs a prior (perception.self_localiser.PosePrior)")
        self.localiser = None if localiser is None else _TimedLocaliser(localiser)
        self.prior, self.localiser_seed = prior, int(localiser_seed)
        self.onboard = OnboardStep(pipeline, localiser=self.localiser)
        self.watchdog, self.start = watchdog, start
        self.task = task
        self.time_limit = float(time_limit)
        self.success_hold = float(success_hold)
        self.stopped_speed = float(stopped_speed)
        self.stopped_omega = float(stopped_omega)
        self.action_limits = action_limits or CommandLimits()
        self.recorder = recorder
        self.on_frame = on_frame
        self.nominal_dt = 1.0 / nominal_fps
        self.report_every = report_every
        self.log = log or (lambda msg: print(msg, file=sys.stderr, flush=True))
        self.max_frames = max_frames
        self.goal_hint = None if goal_hint is None else np.asarray(goal_hint, dtype=float)
        self.target = None if target is None else (float(target[0]), float(target[1]))
        self.still_time = float(still_time)
        self._start_requested = False
        self.timer = StageTimer()
        self.commands: list[dict[str, Any]] = []
        self.beliefs: list[tuple[int, dict[str, Any] | None]] = []
        """(frame index, ``belief_record``) of each frame processed (with a localiser)."""

    # ------------------------------------------------------------------------------------------------
    def _reset_onboard(self) -> str | None:
        """Reset the onboard step (tracker, localiser); on an exception the watchdog stops the robot and the
        reason is returned."""
        try:
            self.onboard.reset(goal_hint=self.goal_hint, prior=self.prior, seed=self.localiser_seed)
        except Exception as exc:  # as in the loop: never leave the robot moving
            reason = f"{type(exc).__name__} resetting the onboard step: {exc}"
            self.watchdog.trip(reason)
            self._event("error", message=reason)
            return reason
        return None

    def _event(self, what: str, **data: Any) -> None:
        if self.recorder is not None:
            self.recorder.write({"type": "event", "what": what, "wall": time.time(), **data})

    def run(self) -> TrialResult:
        wd = self.watchdog
        waiting_msg = f"waiting for the start signal ({self.start.describe()}); robot held stopped"
        self.log(waiting_msg)
        self._event("waiting")
        started = False
        t_start: float | None = None
        last_stamp: float | None = None
        prev_pose: np.ndarray | None = None
        hold_since: float | None = None
        moved, still_since = False, None
        frames = running_frames = 0
        last_report = time.monotonic()
        outcome, reason = "error", "loop ended unexpectedly"
        wd.send_stop()
        wd.watch_source(self.source)
        wd.arm()
        # The tracker's goal hint and the localiser's prior hold while waiting, too.
        failed = self._reset_onboard()
        if failed is not None:
            outcome, reason = "error", failed
        while failed is None:
            trip = wd.tripped
            if trip is not None:
                outcome = "interrupted" if trip.reason.startswith("signal") else "watchdog"
                reason = trip.reason
                break
            ended = self._referee(started)
            if ended is not None:
                outcome, reason = ended
                break
            if not started and self._start_requested:
                started = True
                self._start_requested = False
                t_start = None  # set on the next frame's timestamp
                if hasattr(self.policy, "reset"):
                    self.policy.reset()
                failed = self._reset_onboard()  # a fresh tracker and localiser from the start pose (docstring)
                if failed is not None:
                    outcome, reason = "error", failed
                    break
                self._event("start")
                self.log("START: trial running")
            if self.max_frames is not None and frames >= self.max_frames:
                outcome, reason = "end_of_stream", f"frame limit {self.max_frames} reached"
                break

            t0 = time.perf_counter()
            try:
                frame = self.source.read(wd.timeout)
            except EndOfStream:
                outcome, reason = "end_of_stream", "the replayed stream ended"
                break
            except (SourceError, OSError) as exc:
                wd.trip(f"camera failed: {exc}")
                outcome, reason = "error", f"camera failed: {exc}"
                break
            if frame is None:
                continue  # the watchdog trips on its own once the stall exceeds its timeout
            wd.feed_frame()
            t_capture = (time.perf_counter() - t0) * 1e3
            if self.on_frame is not None:
                self.on_frame(frame)

            state = self.link.latest()
            pose = state.pose_array if state is not None else np.zeros(3)
            odom = OdometryDelta.between(prev_pose, pose) if prev_pose is not None else OdometryDelta()
            prev_pose = pose
            dt = frame.timestamp - last_stamp if last_stamp is not None else self.nominal_dt
            if not (math.isfinite(dt) and dt > 0):
                dt = self.nominal_dt
            last_stamp = frame.timestamp
            if started and t_start is None:
                t_start = frame.timestamp
            elapsed = frame.timestamp - t_start if started else 0.0
            time_left = max(0.0, self.time_limit - elapsed)

            try:
                t1 = time.perf_counter()
                vel = state.velocity if state is not None else (0.0, 0.0, 0.0)
                ball = bool(state.ball_on_dribbler) if state is not None else False
                obs, out = self.onboard.step(frame.image, odom, dt,
                                             Proprioception(vel[0], vel[1], vel[2], ball, time_left, self.target))
                belief = belief_record(self.onboard.belief) if self.localiser is not None else None
                t2 = time.perf_counter()
                wd.feed_percept()
                action = None
                if started:
                    action = np.asarray(self.policy(obs), dtype=np.float64)
                    cmd = action_to_command(action, self.action_limits)
                t3 = time.perf_counter()
            except Exception as exc:  # a broken pipeline or policy must never leave the robot moving
                wd.trip(f"{type(exc).__name__} in the loop: {exc}")
                outcome, reason = "error", f"{type(exc).__name__}: {exc}"
                self._event("error", frame=frame.index, message=reason)
                break
            sent = wd.send(cmd) if started else wd.send_stop()
            t4 = time.perf_counter()

            frames += 1
            running_frames += int(started)
            stages = {"capture": t_capture, "pipeline": (t2 - t1) * 1e3, "policy": (t3 - t2) * 1e3,
                      "send": (t4 - t3) * 1e3, "loop": (t4 - t0) * 1e3}
            if self.localiser is not None:
                stages["localiser"] = self.localiser.last_ms  # a part of "pipeline"
            for k, v in stages.items():
                self.timer.add(k, v)
            for k, v in getattr(out, "timings", {}).items():
                self.timer.add(f"pipe.{k}", v)
            if self.localiser is not None:
                self.beliefs.append((frame.index, belief))
            self._record(frame, started, elapsed, state, self.onboard.odometry, self.onboard.dt, out, obs, belief, action,
                         sent, stages)

            now = time.monotonic()
            if now - last_report >= self.report_every:
                last_report = now
                loop = self.timer.summary().get("loop", {})
                self.log(f"frame {frame.index}: {'running' if started else 'waiting'}, t={elapsed:.1f} s, "
                         f"loop mean {loop.get('mean', 0):.1f} ms, p95 {loop.get('p95', 0):.1f} ms{_belief_text(belief)}")

            if started:
                if self.task == "grab_ball" and state is not None:
                    stopped = state.speed < self.stopped_speed and abs(state.velocity[2]) < self.stopped_omega
                    if state.ball_on_dribbler and stopped:
                        hold_since = frame.timestamp if hold_since is None else hold_since
                        if frame.timestamp - hold_since >= self.success_hold - 1e-9:
                            outcome, reason = "success", "ball on the dribbler with the robot stopped"
                            break
                    else:
                        hold_since = None
                if self.task == "move_to_point" and state is not None:
                    if state.speed >= self.stopped_speed or abs(state.velocity[2]) >= self.stopped_omega:
                        moved, still_since = True, None
                    elif moved:
                        still_since = frame.timestamp if still_since is None else still_since
                        if frame.timestamp - still_since >= self.still_time - 1e-9:
                            outcome, reason = "still", f"{self.still_time:.0f} s without moving after moving"
                            break
                if elapsed >= self.time_limit:
                    outcome, reason = "time_limit", f"time limit of {self.time_limit:.1f} s reached"
                    break

        trip = wd.trip(f"trial ended: {outcome} ({reason})", fault=outcome not in ("success", "time_limit", "stopped", "halted", "end_of_stream", "still"))
        duration = 0.0
        if started and t_start is not None and last_stamp is not None:
            duration = last_stamp - t_start
        result = TrialResult(outcome, reason, frames, running_frames, duration, started, self.timer.summary())
        self._event("end", outcome=outcome, reason=reason, stop_at=trip.at)
        if self.recorder is not None:
            self.recorder.write({"type": "result", **asdict(result)})
        self.log(f"trial ended: {outcome} ({reason}) after {duration:.2f} s, {frames} frames; robot stopped")
        self.log(self.timer.table())
        return result

    def _referee(self, started: bool) -> tuple[str, str] | None:
        for cmd in self.start.poll():
            self._event("referee", command=cmd)
            if cmd == "START":
                if not started:
                    self._start_requested = True
            elif cmd == "STOP":
                return "stopped", "STOP command"
            elif cmd == "HALT":
                return "halted", "HALT command"
            elif cmd == "SUCCESS" and started:
                return "success", "the referee reported success"
            elif cmd == "FAILURE" and started:
                return "failure", "the referee reported failure"
        return None

    def _record(self, frame, started, elapsed, state: RobotState | None, odom, dt, out, obs, belief, action, sent,
                stages) -> None:
        cmd_rec = None
        if sent is not None:
            m = sent.message
            cmd_rec = {"sequence": m.sequence, "halt": m.halt, "vx": m.vx, "vy": m.vy, "omega": m.omega,
                       "dribbler": m.dribbler_on, "kick_speed": m.kick_speed}
            self.commands.append(cmd_rec)
        if self.recorder is None:
            return
        self.recorder.frame(frame.image)
        self.recorder.write({
            "type": "frame",
            "index": frame.index,
            "stamp": frame.timestamp,
            "running": started,
            "elapsed": elapsed,
            "dt": dt,
            "robot": None if state is None else {
                "sequence": state.sequence, "pose": state.pose, "velocity": state.velocity,
                "ball_on_dribbler": state.ball_on_dribbler, "battery_voltage": state.battery_voltage,
                "kicker_ready": state.kicker_ready,
            },
            "odometry": {"dx": odom.dx, "dy": odom.dy, "dtheta": odom.dtheta},
            "detections": [_detection_record(d) for d in getattr(out, "detections", ())],
            "rejected": [{**_detection_record(d), "reason": why} for d, why in getattr(out, "rejected", ())],
            "percepts": {k: _percept_record(p) for k, p in out.percepts_by_slot.items()},
            "observation": obs,
            "belief": belief,
            "action": action,
            "command": cmd_rec,
            "timings": stages,
            "pipeline_timings": getattr(out, "timings", {}),
        })
