"""``ssl-blackout run``: the robot program (also ``python hardware/run_on_robot.py``).

    ssl-blackout run --config robot.toml                  # the real robot (camera, detector, link from the file)
    ssl-blackout run --sim --task grab_ball [--config F]  # one trial against the simulator peer, over UDP/TCP loopback
    ssl-blackout run --replay runs/2026-12-13_150000      # a recorded run, odometry and start from its log
    ssl-blackout run --config robot.toml --replay frames/  # a video file or image folder, dry-run link

Exit code: 0 when the trial succeeded (``--sim``: the simulator agrees), for ``--replay`` when the stream
was processed to its end without a fault (and a recorded run was reproduced exactly); 1 otherwise; 2 for a
bad configuration.
The real-robot and replay paths import no simulator code (no gymnasium, pymunk or torch).
"""

from __future__ import annotations

import argparse
import json
import shutil
import sys
import tempfile
import time
from contextlib import ExitStack
from dataclasses import replace
from pathlib import Path
from typing import Any

from perception.field import CHALLENGE_FIELD, FIELD_KEYS, FIELDS, get_field

TASKS = ("grab_ball", "empty_goal", "defended_goal", "move_to_point")
RULES_CHOICES = ("2020", "2021", "2022")
DESCRIPTION = "Run the robot program (camera -> perception -> policy -> robot link) for one trial.\n\n" + "\n\n".join(
    __doc__.split("\n\n")[1:3])
SIM_WATCHDOG_TIMEOUT = 1.0
"""--sim: frame / percept deadline (s) unless --watchdog-timeout is given (the world waits for the program)."""
SIM_DEFAULT_FIELD = CHALLENGE_FIELD
"""--sim without --config or --field plays on the Vision Blackout challenge's field."""
SIM_REPLY_TIMEOUT = 1.5
"""--sim: seconds without a reply from the simulator peer before the watchdog stops the robot."""


def register(groups: dict) -> None:
    p = groups[None].add_parser(
        "run",
        help="run the robot program: camera -> perception -> policy -> robot link (or --sim / --replay)",
        description=DESCRIPTION,
        formatter_class=argparse.RawDescriptionHelpFormatter,
    )
    add_arguments(p)
    p.set_defaults(func=run_command)


def add_arguments(p: argparse.ArgumentParser) -> None:
    p.add_argument("--config", type=Path, default=None, help="robot config (TOML, see hardware/robot.example.toml)")
    p.add_argument("--sim", action="store_true", help="drive the simulated robot (hardware.sim_peer) instead")
    p.add_argument("--task", choices=TASKS, default=None, help="task of the trial (default: the config's)")
    p.add_argument("--seed", type=int, default=0, help="--sim: the start state's seed")
    p.add_argument("--start-after", type=int, default=5,
                   help="--sim: the simulator's referee says START after this many stop commands of the "
                        "waiting robot (one before the first frame, then one per frame; default 5)")
    p.add_argument("--field", default=None,
                   help=f"the field: one of {', '.join(sorted(FIELDS))} or a lab field's .toml file (overrides the "
                        "config's [field]; --sim without --config: challenge_2021, the 2021 challenge's half field)")
    p.add_argument("--rules", default=None, choices=RULES_CHOICES,
                   help="--sim: the rules edition that scores the trial (default: the field's, see docs/env.md)")
    p.add_argument("--replay", type=Path, default=None,
                   help="a recorded run directory, a video file or an image folder (dry-run link)")
    p.add_argument("--detector", type=Path, default=None, help="override the detector model")
    p.add_argument("--time-limit", type=float, default=None, help="override the trial time limit (s)")
    p.add_argument("--record", type=Path, default=None, help="record into this directory (overrides the config)")
    p.add_argument("--max-frames", type=int, default=None, help="stop after this many frames")
    p.add_argument("--watchdog-timeout", type=float, default=None, help="override the watchdog timeout (s)")


def run_command(args: argparse.Namespace) -> int:
    result, verdict = run(args)
    if args.sim:  # move_to_point: the robot may end the trial itself by standing still, the simulator judges
        return 0 if ((result.success or result.outcome == "still") and verdict) else 1
    if args.replay is not None:  # verdict False: a recorded run that was not reproduced
        return 0 if result.outcome not in ("error", "watchdog", "interrupted") and verdict is not False else 1
    return 0 if result.success else 1


# --- building the pieces -------------------------------------------------------------------------------
def _load(args: argparse.Namespace):
    from hardware.config import RobotConfig, load_config, parse_config

    recording_dir = _recording_dir(args.replay) if args.replay is not None else None
    if args.config is not None:
        cfg = load_config(args.config, check_files=not (args.sim or recording_dir is not None))
    elif args.sim:
        cfg = parse_config({}, Path.cwd(), where="--sim defaults", check_files=False)
    elif recording_dir is not None:
        cfg = _config_from_recording(recording_dir)
    else:
        raise ValueError("--config FILE is required (except with --sim or --replay of a recorded run)")
    assert isinstance(cfg, RobotConfig)
    trial = cfg.trial
    if args.task is not None:
        trial = replace(trial, task=args.task)
    if args.time_limit is not None:
        if not args.time_limit > 0:
            raise ValueError(f"--time-limit must be positive, got {args.time_limit}")
        trial = replace(trial, time_limit=args.time_limit)
    policy = cfg.policy
    if policy.scripted_task is not None and policy.scripted_task != trial.task:
        if args.config is not None and args.task is not None and not args.sim:
            raise ValueError(f"the config's policy is {policy.spec!r} but --task is {trial.task!r}")
        policy = replace(policy, spec=f"scripted:{trial.task}")
    safety = cfg.safety
    link = cfg.link
    if args.sim and args.watchdog_timeout is None:
        # The simulated world is lock-stepped: it does not move while the program thinks, so the real robot's
        # 100 ms deadline would only measure this computer's speed (a CPU detector takes ~70 ms here).
        safety = replace(safety, watchdog_timeout=max(safety.watchdog_timeout, SIM_WATCHDOG_TIMEOUT))
        link = replace(link, reply_timeout=max(link.reply_timeout, SIM_REPLY_TIMEOUT))
    if args.watchdog_timeout is not None:
        if not 0.01 <= args.watchdog_timeout <= 2.0:
            raise ValueError(f"--watchdog-timeout must be in [0.01, 2] s, got {args.watchdog_timeout}")
        safety = replace(safety, watchdog_timeout=args.watchdog_timeout)
    perception = cfg.perception
    if args.detector is not None:
        if not args.detector.is_file():
            raise FileNotFoundError(f"--detector: no such file: {args.detector}")
        perception = replace(perception, detector=args.detector.resolve())
    recording = cfg.recording
    if args.record is not None:
        recording = replace(recording, dir=args.record.resolve())
    field_geometry = cfg.field
    field_name = getattr(args, "field", None)
    if field_name is not None:
        field_geometry = get_field(field_name)
    elif args.sim and args.config is None:
        field_geometry = FIELDS[SIM_DEFAULT_FIELD]
    return replace(cfg, trial=trial, policy=policy, safety=safety, link=link, perception=perception,
                   recording=recording, field=field_geometry), recording_dir


def _recording_dir(path: Path) -> Path | None:
    """The absolute path of a recorded run's folder, or None when ``path`` is not one."""
    return path.resolve() if path.is_dir() and (path / "log.jsonl").is_file() else None


def _config_from_recording(directory: Path):
    """The configuration a recorded run was made with (from its log header), its camera YAML copied there."""
    from hardware.config import parse_config
    from hardware.runner import read_log

    records = read_log(directory / "log.jsonl")
    if not records or records[0].get("type") != "header":
        raise ValueError(f"{directory / 'log.jsonl'}: no header record; not a recording of this program")
    summary = records[0]["config"]
    data = {
        "camera": {"calibration": str(directory / "camera.yaml"), "kind": "video", "path": str(directory / "frames.avi")},
        "perception": {k: v for k, v in summary["perception"].items() if v is not None},
        "policy": {"model": summary["policy"]["spec"]},
        "trial": {k: v for k, v in summary["trial"].items() if v is not None},
        "limits": summary["limits"],
    }
    if "localiser" in summary:  # recorded by versions that run the self-localiser
        data["localiser"] = {k: v for k, v in summary["localiser"].items() if v is not None}
    else:  # recorded without one: replayed without one
        data["localiser"] = {"enabled": False}
    if "field" in summary:  # recorded by versions that know the field
        rec = summary["field"]
        name = str(rec.get("name", "division_b")).removesuffix("_custom")
        data["field"] = {**{k: rec[k] for k in FIELD_KEYS if k in rec}, "name": name if name in FIELDS else "division_b"}
    return parse_config(data, directory, where=f"recording {directory}")


def build_policy(cfg):
    if cfg.policy.scripted_task is not None:
        from policies.scripted import ScriptedParams, make_scripted_policy

        return make_scripted_policy(cfg.policy.scripted_task, ScriptedParams(field=cfg.field))
    from policies.loader import load_onnx_policy

    return load_onnx_policy(cfg.policy.onnx_path, field=cfg.field, task=cfg.trial.task)


def build_localiser(cfg, goal_hint=None):
    """(the ``SelfLocaliser`` on the config's field with the trial's task's config, its ``PosePrior``) as
    ``[localiser]`` says (see
    ``hardware.config.LocaliserSetup``; ``goal_hint``: the trial's, robot frame); (None, None) when disabled."""
    import math

    setup = cfg.localiser
    if not setup.enabled:
        return None, None
    from perception.self_localiser import PosePrior, SelfLocaliser, config_for_task

    if setup.start is not None:
        x, y, *theta = setup.start
        prior = PosePrior.within(x, y, setup.start_radius, theta=theta[0] if theta else None,
                                 sigma_theta=setup.heading_sigma if theta else math.pi)
    elif goal_hint is not None:
        prior = PosePrior.from_goal_hint(tuple(float(v) for v in goal_hint), setup.hint_sigma)
    else:
        prior = PosePrior.unknown()
    return SelfLocaliser(cfg.field, config_for_task(cfg.trial.task)), prior


def build_link(cfg, host: str | None = None, port: int | None = None):
    from hardware.links import DryRunLink, LinkError, SerialLink, UdpLink

    lk = cfg.link
    common = {"dribbler_speed": lk.dribbler_speed}
    if host is not None:  # --sim: the peer on loopback
        return UdpLink(host, port, cfg.limits, local_host=host, local_port=0, **common)
    if lk.kind == "udp":
        return UdpLink(lk.host, lk.port, cfg.limits, local_port=lk.local_port, **common)
    if lk.kind == "serial":
        try:
            return SerialLink(lk.device, lk.baud, cfg.limits, **common)
        except LinkError as exc:  # a missing or busy device: a configuration problem (one line, exit 2)
            raise OSError(f"[link] {exc}") from None
    return DryRunLink(cfg.limits, **common)


def build_start(cfg):
    from hardware.runner import KeyboardSignal, QueueSignal, UdpRefereeSignal

    if cfg.start.kind == "udp":
        return UdpRefereeSignal(cfg.start.host, cfg.start.port)
    if cfg.start.kind == "keyboard":
        return KeyboardSignal()
    return QueueSignal("START")


def _log(msg: str) -> None:
    print(msg, file=sys.stderr, flush=True)


def run(args: argparse.Namespace, log=_log):
    """Run one trial as the arguments say; returns (TrialResult, verdict): ``--sim``: whether the simulator
    agrees the trial succeeded; ``--replay`` of a recorded run as it was made (no --task, --detector,
    --time-limit or --config): whether the replay reproduced its observations and actions exactly (else the
    first differing frame is logged); otherwise None."""
    from hardware.camera_source import open_replay, open_source
    from hardware.config import config_summary
    from hardware.links import DryRunLink, RobotState
    from hardware.runner import QueueSignal, Recorder, Runner, UdpRefereeSignal, first_divergence, new_run_dir, read_log
    from hardware.watchdog import Watchdog
    from perception.pipeline import PerceptionPipeline, PipelineConfig

    if args.sim and args.replay is not None:
        raise ValueError("--sim and --replay exclude each other")
    cfg, recording_dir = _load(args)
    policy = build_policy(cfg)  # before anything starts: a model of another task is refused here
    with ExitStack() as stack:
        tmp = Path(stack.enter_context(tempfile.TemporaryDirectory(prefix="ssl-blackout-run-")))
        peer = None
        goal_hint = cfg.trial.goal_hint
        target = cfg.trial.target if cfg.trial.task == "move_to_point" else None
        on_frame = None
        nominal_fps = cfg.camera.fps
        if args.sim:
            from hardware.sim_peer import SimPeer
            from perception.camera import save_camera
            from perception.detector import DEFAULT_MODEL

            start = UdpRefereeSignal("127.0.0.1", 0)
            stack.callback(start.close)
            try:
                peer = SimPeer(cfg.trial.task, seed=args.seed, referee_port=start.address[1],
                               start_after=getattr(args, "start_after", 5),
                               trial_time=cfg.trial.time_limit + 1.0,
                               env_kwargs={"field": cfg.field, "rules": getattr(args, "rules", None),
                                           "ball_model": cfg.ball},
                               target=target)
            except ModuleNotFoundError as exc:
                raise ValueError(f"--sim needs the simulator installed (gymnasium, pymunk): {exc}") from exc
            stack.callback(peer.close)
            camera_yaml = tmp / "sim_camera.yaml"
            save_camera(peer.env.camera, camera_yaml)
            detector = cfg.perception.detector or DEFAULT_MODEL
            if not Path(detector).is_file():
                raise FileNotFoundError(f"detector model not found: {detector} (train one or pass --detector)")
            cfg = replace(cfg, camera=replace(cfg.camera, calibration=camera_yaml, kind="sim"),
                          perception=replace(cfg.perception, detector=Path(detector)))
            log(f"sim: lock-stepped world; watchdog deadline {cfg.safety.watchdog_timeout:.2f} s, "
                f"robot-silent deadline {cfg.link.reply_timeout:.2f} s")
            if goal_hint is None:  # as the env's perception mode does (its goal_hint option, default on)
                goal_hint = tuple(float(v) for v in peer.goal_hint())
                cfg = replace(cfg, trial=replace(cfg.trial, goal_hint=goal_hint))  # recorded in the header
            if cfg.trial.task == "move_to_point" and target is None:  # the simulator's sampled target
                target = peer.target()
                cfg = replace(cfg, trial=replace(cfg.trial, target=target))  # recorded in the header
            peer.start()
            link = build_link(cfg, "127.0.0.1", peer.link_port)
            stack.callback(link.close)
            source = open_source(cfg.camera, sim_port=peer.camera_port)
        elif args.replay is not None:
            link = DryRunLink(cfg.limits, dribbler_speed=cfg.link.dribbler_speed)
            stack.callback(link.close)
            start = QueueSignal()
            if recording_dir is not None:
                source, on_frame = _recorded_run(recording_dir, link, start, read_log, RobotState)
            else:
                source = open_replay(args.replay, fps=cfg.camera.fps)
                start.push("START")
        else:
            start = build_start(cfg)
            stack.callback(start.close)
            link = build_link(cfg)
            stack.callback(link.close)
            source = None
        pipeline = PerceptionPipeline.from_files(cfg.camera.calibration, cfg.perception.detector, cfg.perception.regression,
                                                 config=PipelineConfig(field=cfg.field))
        providers = list(getattr(pipeline.detector, "providers", []))
        log(f"detector {cfg.perception.detector} on {', '.join(providers) or 'unknown providers'}")
        if source is None:
            source = open_source(cfg.camera)
        stack.callback(source.close)

        replaying = args.replay is not None
        wd = Watchdog(
            link,
            # A replay reads frames from disk with no robot to protect: the deadlines only guard against a hang.
            timeout=10.0 if replaying else cfg.safety.watchdog_timeout,
            stop_interval=cfg.safety.stop_interval,
            reply_timeout=None if replaying else cfg.link.reply_timeout,
        )
        stack.callback(wd.close)
        wd.install_signal_handlers()

        # A recorded run replayed as it was made must reproduce it: the replay is recorded (into a temporary
        # folder unless --record) and compared frame by frame.
        check = recording_dir is not None and args.config is None and not (args.task or args.detector or args.time_limit
                                                                            or args.field)
        recorder = None
        if cfg.recording.dir is None and check:
            recorder = Recorder(tmp / "replay", video=False, fps=nominal_fps)
            stack.callback(recorder.close)
        if cfg.recording.dir is not None:
            run_dir = new_run_dir(cfg.recording.dir)
            recorder = Recorder(run_dir, video=cfg.recording.video, fps=nominal_fps)
            stack.callback(recorder.close)
            shutil.copyfile(cfg.camera.calibration, run_dir / "camera.yaml")
            recorder.write({"type": "header", "config": config_summary(cfg), "argv": sys.argv,
                            "mode": "sim" if args.sim else "replay" if replaying else "robot", "wall": time.time(),
                            "providers": providers})
            log(f"recording into {run_dir}")

        # Warm the detector up before the deadlines start (the first inference allocates and optimises).
        import numpy as np

        from perception.memory import OdometryDelta

        pipeline.process(np.zeros((pipeline.camera.height, pipeline.camera.width, 3), np.uint8), OdometryDelta(), 1.0 / 30)
        pipeline.reset()

        localiser, prior = build_localiser(cfg, goal_hint)
        if localiser is not None:
            log(f"self-localiser on {cfg.field.name}: prior {_describe_prior(cfg, goal_hint)}, seed {cfg.localiser.seed}")
        runner = Runner(
            source, pipeline, policy, link, wd, start,
            task=cfg.trial.task, time_limit=cfg.trial.time_limit, success_hold=cfg.trial.success_hold,
            stopped_speed=cfg.trial.stopped_speed, stopped_omega=cfg.trial.stopped_omega,
            recorder=recorder, on_frame=on_frame, nominal_fps=nominal_fps, log=log,
            max_frames=args.max_frames, goal_hint=goal_hint, target=target,
            localiser=localiser, prior=prior, localiser_seed=cfg.localiser.seed,
        )
        result = runner.run()
        sim_success = quality = None
        if peer is not None:
            # Let the peer see the last commands before reading its verdict.
            deadline = time.monotonic() + 0.5
            while not peer.outcome.ended and time.monotonic() < deadline and result.outcome == "success":
                time.sleep(0.02)
            sim_success = peer.outcome.success
            log(f"simulator: {json.dumps(peer.outcome.__dict__)}")
            quality = peer.pose_quality(runner.beliefs) if localiser is not None else None
            if quality is not None:
                log(f"self-localiser vs the simulator's truth: {json.dumps(quality)}")
            if peer.error is not None:
                log(f"simulator peer failed: {peer.error!r}")
        if recorder is not None:
            recorder.write({"type": "summary", "sim": None if peer is None else peer.outcome.__dict__,
                            "pose_quality": quality, "stops_sent": wd.stops_sent})
        if check:
            recorder.flush()
            problem = first_divergence(read_log(recording_dir / "log.jsonl"), read_log(recorder.log_path),
                                       complete=args.max_frames is None)
            if problem is None:
                beliefs = ", the localiser's beliefs too" if localiser is not None else ""
                log(f"replay reproduces {recording_dir}: {result.frames} frames, observations and actions identical{beliefs}")
            else:
                log(f"replay diverges from the recording {recording_dir} at {problem}")
            return result, problem is None
        return result, sim_success


def _describe_prior(cfg, goal_hint) -> str:
    setup = cfg.localiser
    if setup.start is not None:
        return f"start {list(setup.start)} within {setup.start_radius} m"
    if goal_hint is not None:
        return f"goal hint {[round(float(v), 2) for v in goal_hint]} +-{setup.hint_sigma} m"
    return "none (starts lost)"


def _recorded_run(directory: Path, link, start, read_log, RobotState) -> tuple[Any, Any]:
    """A recorded run's frames with their recorded timestamps, odometry and start moment."""
    from hardware.camera_source import Frame, VideoFileSource

    records = [r for r in read_log(directory / "log.jsonl") if r.get("type") == "frame"]
    if not records:
        raise ValueError(f"{directory / 'log.jsonl'} has no frame records")
    video = directory / "frames.avi"
    if not video.is_file():
        raise FileNotFoundError(f"{video}: the recording has no video (recorded with video = false?)")

    class RecordedSource(VideoFileSource):
        def read(self, timeout: float):
            f = super().read(timeout)
            if f.index < len(records):
                return Frame(f.image, float(records[f.index]["stamp"]), f.index)
            return f

    started = {"done": False}

    def on_frame(frame) -> None:
        i = frame.index
        rec = records[i] if i < len(records) else None
        robot = rec.get("robot") if rec else None
        if robot is not None:
            link.feed_reply(RobotState(int(robot["sequence"]), tuple(robot["pose"]), tuple(robot["velocity"]),
                                       bool(robot["ball_on_dribbler"]), float(robot["battery_voltage"]),
                                       bool(robot["kicker_ready"]), 0.0))
        nxt = records[i + 1] if i + 1 < len(records) else None
        if not started["done"] and nxt is not None and nxt.get("running"):
            start.push("START")  # the recorded run started with the next frame
            started["done"] = True

    if records[0].get("running"):
        start.push("START")
        started["done"] = True
    return RecordedSource(video), on_frame


def main(argv: list[str] | None = None) -> int:
    """``python hardware/run_on_robot.py ...``: the same arguments and exit codes as ``ssl-blackout run``."""
    parser = argparse.ArgumentParser(prog="run_on_robot.py", description=DESCRIPTION,
                                     formatter_class=argparse.RawDescriptionHelpFormatter)
    add_arguments(parser)
    args = parser.parse_args(argv)
    try:
        return run_command(args)
    except KeyboardInterrupt:
        print("interrupted", file=sys.stderr)
        return 130
    except (ValueError, FileNotFoundError, OSError) as exc:
        print(f"run_on_robot: error: {exc}", file=sys.stderr)
        return 2
