"""The simulator as a robot: a peer on 127.0.0.1 that the unchanged robot program talks to.

- **Robot link** (UDP, ``link_port``): receives ``robot_link.proto`` ``Command`` datagrams from a
  ``hardware.links.UdpLink``, steps the env's physics by one control step per command (lock-step: the
  simulated world waits for the robot program, however slow the computer), and answers every command with
  a ``Reply`` (odometry pose integrated from the env's noisy odometry, odometry velocity, break-beam,
  battery).
- **Camera** (TCP, ``camera_port``): after each command, the onboard view of the new state, rendered by
  ``ssl_blackout_env.onboard.OnboardRenderer``, streamed as raw BGR frames (``hardware.camera_source``
  ``SIM_FRAME_HEADER``) to a ``SimCameraSource``; the frame's timestamp is simulated time. A reader that
  falls behind gets the newest frame, like a real camera.
- **Referee** (UDP to ``referee_port``): ``START`` once the robot program has been holding the robot for
  ``start_after`` commands; then ``SUCCESS`` / ``FAILURE`` when the env's task says so, ``STOP`` when the
  trial time runs out. The world stays frozen until ``START`` and after the end.

Sockets bind to 127.0.0.1 only. Needs the simulator (gymnasium, pymunk); the robot program does not.
"""

from __future__ import annotations

import argparse
import math
import select
import socket
import sys
import threading
import time
from dataclasses import dataclass
from typing import Any

import numpy as np

from hardware import robot_link_pb2 as pb
from hardware.camera_source import encode_sim_frame
from hardware.links import MAX_DATAGRAM, command_from_message
from perception.action import command_to_action

LOCALHOST = "127.0.0.1"
TASK_ENV_IDS = {
    "grab_ball": "SSLBlackout/GrabBall-v0",
    "empty_goal": "SSLBlackout/ScoreEmptyGoal-v0",
    "defended_goal": "SSLBlackout/ScoreDefendedGoal-v0",
    "move_to_point": "SSLBlackout/MoveToPoint-v0",
}


@dataclass
class PeerOutcome:
    """What the simulator saw: the env's verdict (ground truth) and the trial's simulated duration."""

    started: bool = False
    success: bool = False
    failure: str | None = None
    timed_out: bool = False
    elapsed: float = 0.0
    points: int = 0
    steps: int = 0
    commands: int = 0

    @property
    def ended(self) -> bool:
        return self.success or self.failure is not None or self.timed_out


class _FrameSender:
    """Sends the newest frame to the connected camera client; never blocks the physics."""

    def __init__(self) -> None:
        self._cond = threading.Condition()
        self._pending: bytes | None = None
        self._conn: socket.socket | None = None
        self._closed = False
        self.sent = 0
        self.dropped = 0
        self._thread = threading.Thread(target=self._run, name="sim-camera", daemon=True)
        self._thread.start()

    def attach(self, conn: socket.socket) -> None:
        with self._cond:
            self._conn = conn
            self._cond.notify_all()

    @property
    def connected(self) -> bool:
        return self._conn is not None

    def post(self, data: bytes) -> None:
        with self._cond:
            if self._pending is not None:
                self.dropped += 1
            self._pending = data
            self._cond.notify_all()

    def _run(self) -> None:
        while True:
            with self._cond:
                while not self._closed and (self._pending is None or self._conn is None):
                    self._cond.wait()
                if self._closed:
                    return
                data, self._pending, conn = self._pending, None, self._conn
            try:
                conn.sendall(data)
                self.sent += 1
            except OSError:
                with self._cond:
                    self._conn = None

    def close(self) -> None:
        with self._cond:
            self._closed = True
            conn, self._conn = self._conn, None
            self._cond.notify_all()
        if conn is not None:
            try:
                conn.shutdown(socket.SHUT_RDWR)
            except OSError:
                pass
            conn.close()
        self._thread.join(timeout=1.0)


class SimPeer:
    """See the module docstring. ``task``: grab_ball / empty_goal / defended_goal / move_to_point;
    ``seed``: the env's reset seed (start state); ``target`` (move_to_point): the position to reach in the
    attack frame (as the robot config gives it) instead of the sampled one; ``env_kwargs`` go to
    ``gymnasium.make``."""

    def __init__(
        self,
        task: str,
        seed: int = 0,
        referee_port: int | None = None,
        start_after: int = 5,
        trial_time: float | None = None,
        battery_voltage: float = 16.0,
        render_config: Any = None,
        env_kwargs: dict | None = None,
        link_port: int = 0,
        camera_port: int = 0,
        target: tuple[float, float] | None = None,
    ) -> None:
        import gymnasium as gym

        import ssl_blackout_env  # noqa: F401  (registers the env ids)
        from ssl_blackout_env.onboard import OnboardRenderer

        if task not in TASK_ENV_IDS:
            raise ValueError(f"unknown task {task!r}; choose from {', '.join(TASK_ENV_IDS)}")
        if start_after < 1:
            raise ValueError(f"start_after must be >= 1, got {start_after}")
        kwargs = dict(env_kwargs or {})
        if trial_time is not None:
            kwargs["trial_time"] = trial_time
        self.task = task
        self.env = gym.make(TASK_ENV_IDS[task], **kwargs).unwrapped
        self.env.reset(seed=seed)
        if target is not None:
            from dataclasses import replace

            if task != "move_to_point":
                raise ValueError(f"only move_to_point has a target, not {task!r}")
            side = self.env.start.target_side
            start = replace(self.env.start, target=(side * float(target[0]), side * float(target[1])))
            self.env.reset(seed=seed, options={"start": start})
        self.renderer = OnboardRenderer(self.env.camera, render_config)
        self.referee_port = referee_port
        self.start_after = int(start_after)
        self.battery_voltage = float(battery_voltage)
        self.outcome = PeerOutcome()
        self.clock = 0.0
        """Simulated time since the peer started, s (frame timestamps)."""
        self.pose = np.zeros(3)
        """Odometry pose integrated from the env's noisy per-step odometry (odometry frame = start pose)."""
        self.frame_index = 0
        self.truth: dict[int, tuple[float, float, float]] = {}
        """The true pose of each frame sent, by frame index: attack frame (x towards the target goal), as the
        robot's self-localiser estimates it."""
        self.error: BaseException | None = None
        self._halts = 0

        self._udp = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
        self._udp.bind((LOCALHOST, int(link_port)))
        self._tcp = socket.socket(socket.AF_INET, socket.SOCK_STREAM)
        self._tcp.setsockopt(socket.SOL_SOCKET, socket.SO_REUSEADDR, 1)
        self._tcp.bind((LOCALHOST, int(camera_port)))
        self._tcp.listen(1)
        self._referee = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
        self._sender = _FrameSender()
        self._stop = threading.Event()
        self._thread: threading.Thread | None = None

    def pose_quality(self, beliefs: list[tuple[int, dict | None]]) -> dict:
        """The belief's error against ``truth`` over the frames where it is known: ``beliefs`` are (frame
        index, ``hardware.runner.belief_record``) pairs; returns ``frames`` (known ones compared) and
        ``pose_error_m`` / ``heading_error_deg`` as {"median", "p90"} (None without a known frame)."""
        dist, head = [], []
        for index, rec in beliefs:
            truth = self.truth.get(index)
            if truth is None or rec is None or not rec["known"] or rec["x"] is None:
                continue
            dist.append(math.hypot(rec["x"] - truth[0], rec["y"] - truth[1]))
            d = rec["theta"] - truth[2]
            head.append(abs(math.degrees(math.atan2(math.sin(d), math.cos(d)))))

        def stats(v):
            return None if not v else {"median": float(np.median(v)), "p90": float(np.percentile(v, 90))}

        return {"frames": len(dist), "pose_error_m": stats(dist), "heading_error_deg": stats(head)}

    @property
    def link_port(self) -> int:
        return self._udp.getsockname()[1]

    @property
    def camera_port(self) -> int:
        return self._tcp.getsockname()[1]

    def goal_hint(self) -> np.ndarray:
        """The target goal's centre in the robot frame at the start (what the env's perception mode
        gives its tracker at reset)."""
        from perception.camera import field_to_robot

        scene = self.env.scene()
        return field_to_robot(scene.field.goal_centre(scene.target_side), scene.ego)[:2]

    def target(self) -> tuple[float, float] | None:
        """The trial's target in the attack frame (what the robot config's ``target`` says), or None."""
        return self.env.target_obs

    # --- serving -----------------------------------------------------------------------------------
    def start(self) -> "SimPeer":
        self._thread = threading.Thread(target=self._serve, name="sim-peer", daemon=True)
        self._thread.start()
        return self

    def _serve(self) -> None:
        try:
            while not self._stop.is_set():
                ready, _, _ = select.select([self._udp, self._tcp], [], [], 0.05)
                if self._tcp in ready:
                    conn, _ = self._tcp.accept()
                    conn.setsockopt(socket.IPPROTO_TCP, socket.TCP_NODELAY, 1)
                    self._sender.attach(conn)
                    self._send_frame()
                if self._udp in ready:
                    try:
                        data, addr = self._udp.recvfrom(MAX_DATAGRAM)
                    except (BlockingIOError, ConnectionRefusedError):
                        continue
                    msg = pb.Command()
                    try:
                        msg.ParseFromString(data)
                    except Exception:
                        continue
                    self.handle(msg, addr)
        except BaseException as exc:  # surfaced by run_on_robot; the runner's watchdog sees a silent robot
            self.error = exc

    def handle(self, msg: pb.Command, addr: tuple[str, int]) -> None:
        """One command: maybe start the trial, step the physics, reply, render and post the frame."""
        env, out = self.env, self.outcome
        out.commands += 1
        self.clock += env.dt
        if not out.started:
            self._halts += 1 if msg.halt else 0
            if self._halts >= self.start_after:
                out.started = True
                self._referee_say("START")
        elif not out.ended:
            action = command_to_action(command_from_message(msg), env.limits)
            _, _, terminated, _, info = env.step(action)
            odom = env.last_odometry
            c, s = math.cos(self.pose[2]), math.sin(self.pose[2])
            self.pose = self.pose + np.array([c * odom.dx - s * odom.dy, s * odom.dx + c * odom.dy, odom.dtheta])
            self.pose[2] = math.atan2(math.sin(self.pose[2]), math.cos(self.pose[2]))
            out.steps += 1
            out.elapsed = env.elapsed
            out.points = int(info.get("points", 0))
            if info.get("success"):
                out.success = True
                self._referee_say("SUCCESS")
            elif info.get("failure") is not None:
                out.failure = str(info["failure"])
                self._referee_say("FAILURE")
            elif env.elapsed >= env.trial_time - 1e-9:
                out.timed_out = True
                self._referee_say("STOP")
        p = env.proprioception()
        reply = pb.Reply(
            sequence=msg.sequence,
            odom_x=float(self.pose[0]),
            odom_y=float(self.pose[1]),
            odom_theta=float(self.pose[2]),
            vx=p.vx,
            vy=p.vy,
            omega=p.omega,
            ball_on_dribbler=bool(p.ball_sensor),
            battery_voltage=self.battery_voltage,
            kicker_ready=True,
        )
        self._udp.sendto(reply.SerializeToString(), addr)
        self._send_frame()

    def _send_frame(self) -> None:
        if not self._sender.connected:
            return
        scene = self.env.scene()
        frame, _ = self.renderer.render(scene)
        self._sender.post(encode_sim_frame(frame, self.clock, self.frame_index))
        x, y, th = (float(v) for v in scene.ego)
        if scene.target_side < 0:
            x, y, th = -x, -y, math.atan2(-math.sin(th), -math.cos(th))
        self.truth[self.frame_index] = (x, y, th)
        self.frame_index += 1

    def _referee_say(self, word: str) -> None:
        if self.referee_port is not None:
            self._referee.sendto(word.encode("ascii"), (LOCALHOST, self.referee_port))

    def close(self) -> None:
        self._stop.set()
        if self._thread is not None:
            self._thread.join(timeout=2.0)
        self._sender.close()
        for s in (self._udp, self._tcp, self._referee):
            s.close()
        self.env.close()

    def __enter__(self) -> "SimPeer":
        return self.start()

    def __exit__(self, *exc) -> None:
        self.close()


def main(argv: list[str] | None = None) -> int:
    """Run the peer on its own (e.g. against a runner in another process) until Ctrl-C."""
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument("--task", default="grab_ball", choices=sorted(TASK_ENV_IDS))
    ap.add_argument("--seed", type=int, default=0)
    ap.add_argument("--referee-port", type=int, default=None, help="the runner's [start] udp port")
    ap.add_argument("--link-port", type=int, default=20011, help="the runner's [link] port")
    ap.add_argument("--camera-port", type=int, default=20013, help="the runner's [camera] device (kind = \"sim\")")
    args = ap.parse_args(argv)
    peer = SimPeer(args.task, args.seed, referee_port=args.referee_port, link_port=args.link_port,
                   camera_port=args.camera_port).start()
    print(f"sim peer: link udp {LOCALHOST}:{peer.link_port}, camera tcp {LOCALHOST}:{peer.camera_port}", flush=True)
    try:
        while peer.error is None:
            time.sleep(0.2)
    except KeyboardInterrupt:
        pass
    finally:
        peer.close()
        print(f"sim peer: {peer.outcome}", flush=True)
    return 0


if __name__ == "__main__":
    sys.exit(main())
