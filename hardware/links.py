"""Robot links: how a ``RobotCommand`` leaves the Jetson and how the robot's odometry comes back.

Every link speaks the messages of ``hardware/robot_link.proto`` (``Command`` out, ``Reply`` in):

- ``UdpLink``: one serialized message per UDP datagram (RobôCIn-style Jetson -> microcontroller link).
- ``SerialLink``: the same messages over a UART (pyserial), framed as described in ``encode_frame``.
- ``DryRunLink``: records the commands it would send and answers with a robot standing still (replay).

Commands are clamped to the link's ``CommandLimits`` before they leave; a non-finite command is never
sent: the link sends the stop command instead and raises ``ValueError``. Links are thread-safe (the
watchdog thread may call ``stop()`` while the main loop calls ``send()``). No dependency beyond numpy,
protobuf and (for ``SerialLink``) pyserial.
"""

from __future__ import annotations

import math
import socket
import struct
import threading
import time
from abc import ABC, abstractmethod
from dataclasses import dataclass, field
from typing import Callable

import numpy as np

from hardware import robot_link_pb2 as pb
from perception.action import STOP, CommandLimits, RobotCommand

KICK_TYPES = {"flat": pb.KICK_FLAT, "chip": pb.KICK_CHIP}
MAX_DATAGRAM = 1024


class LinkError(RuntimeError):
    """The link cannot be used (closed, device gone)."""


@dataclass(frozen=True)
class RobotState:
    """The robot's latest reply. Pose in the robot's odometry frame (m, m, rad); velocities in the robot
    frame (m/s, rad/s); ``received_at`` in ``time.monotonic()`` seconds on this computer."""

    sequence: int
    pose: tuple[float, float, float]
    velocity: tuple[float, float, float]
    ball_on_dribbler: bool
    battery_voltage: float
    kicker_ready: bool
    received_at: float

    @property
    def pose_array(self) -> np.ndarray:
        return np.array(self.pose, dtype=float)

    @property
    def speed(self) -> float:
        """Translational speed, m/s."""
        return math.hypot(self.velocity[0], self.velocity[1])

    def to_message(self) -> pb.Reply:
        return pb.Reply(
            sequence=self.sequence,
            odom_x=self.pose[0],
            odom_y=self.pose[1],
            odom_theta=self.pose[2],
            vx=self.velocity[0],
            vy=self.velocity[1],
            omega=self.velocity[2],
            ball_on_dribbler=self.ball_on_dribbler,
            battery_voltage=self.battery_voltage,
            kicker_ready=self.kicker_ready,
        )

    @staticmethod
    def from_message(msg: pb.Reply, received_at: float) -> "RobotState":
        values = (msg.odom_x, msg.odom_y, msg.odom_theta, msg.vx, msg.vy, msg.omega, msg.battery_voltage)
        if not all(math.isfinite(v) for v in values):
            raise ValueError(f"robot reply has non-finite values: {msg}")
        return RobotState(
            sequence=int(msg.sequence),
            pose=(float(msg.odom_x), float(msg.odom_y), float(msg.odom_theta)),
            velocity=(float(msg.vx), float(msg.vy), float(msg.omega)),
            ball_on_dribbler=bool(msg.ball_on_dribbler),
            battery_voltage=float(msg.battery_voltage),
            kicker_ready=bool(msg.kicker_ready),
            received_at=received_at,
        )


def command_message(
    cmd: RobotCommand, sequence: int, dribbler_speed: float = 1.0, kick_type: str = "flat", halt: bool = False
) -> pb.Command:
    """The protobuf ``Command`` for an (already clamped) ``RobotCommand``."""
    if kick_type not in KICK_TYPES:
        raise ValueError(f"kick_type must be one of {sorted(KICK_TYPES)}, got {kick_type!r}")
    kicking = cmd.kick_speed > 0 and not halt
    return pb.Command(
        sequence=sequence & 0xFFFFFFFF,
        vx=0.0 if halt else cmd.vx,
        vy=0.0 if halt else cmd.vy,
        omega=0.0 if halt else cmd.omega,
        dribbler_on=bool(cmd.dribbler) and not halt,
        dribbler_speed=dribbler_speed if (cmd.dribbler and not halt) else 0.0,
        kick_speed=cmd.kick_speed if kicking else 0.0,
        kick_type=KICK_TYPES[kick_type] if kicking else pb.KICK_NONE,
        halt=halt,
    )


def command_from_message(msg: pb.Command) -> RobotCommand:
    """The ``RobotCommand`` a robot (or the simulator peer) executes for a received ``Command``."""
    if msg.halt:
        return STOP
    return RobotCommand(float(msg.vx), float(msg.vy), float(msg.omega), bool(msg.dribbler_on), float(msg.kick_speed))


@dataclass(frozen=True)
class SentCommand:
    """What a link sent: the clamped command, the wire message and when (``time.monotonic()``)."""

    command: RobotCommand
    message: pb.Command = field(repr=False)
    sent_at: float

    @property
    def halt(self) -> bool:
        return bool(self.message.halt)


class RobotLink(ABC):
    """Interface of every link: ``send``, ``stop``, ``latest``, ``seconds_since_reply``, ``close``."""

    def __init__(
        self,
        limits: CommandLimits,
        dribbler_speed: float = 1.0,
        kick_type: str = "flat",
        clock: Callable[[], float] = time.monotonic,
    ) -> None:
        if not (math.isfinite(dribbler_speed) and 0.0 <= dribbler_speed <= 1.0):
            raise ValueError(f"dribbler_speed must be in [0, 1], got {dribbler_speed!r}")
        if kick_type not in KICK_TYPES:
            raise ValueError(f"kick_type must be one of {sorted(KICK_TYPES)}, got {kick_type!r}")
        self.limits = limits
        self.dribbler_speed = float(dribbler_speed)
        self.kick_type = kick_type
        self.clock = clock
        self._lock = threading.RLock()
        self._sequence = 0
        self._latest: RobotState | None = None
        self._last_sent: SentCommand | None = None
        self._closed = False
        self.bad_messages = 0
        """Replies that could not be parsed, were non-finite or came from an unexpected address."""
        self.on_send: Callable[[SentCommand], None] | None = None
        """Optional hook called after every command left (the watchdog test uses it to time the stop)."""

    # --- sending -----------------------------------------------------------------------------------
    def send(self, cmd: RobotCommand) -> SentCommand:
        """Clamp ``cmd`` to the limits and send it. Non-finite values: send the stop command, then raise."""
        try:
            clamped = cmd.clamped(self.limits)
        except ValueError:
            self.stop()
            raise
        return self._send(clamped, halt=False)

    def stop(self) -> SentCommand:
        """Send the stop command (``halt``: motors braked, dribbler and kicker off)."""
        return self._send(STOP, halt=True)

    def _send(self, cmd: RobotCommand, halt: bool) -> SentCommand:
        with self._lock:
            if self._closed:
                raise LinkError(f"{type(self).__name__} is closed")
            self._sequence += 1
            msg = command_message(cmd, self._sequence, self.dribbler_speed, self.kick_type, halt=halt)
            self._transmit(msg)
            sent = SentCommand(cmd, msg, self.clock())
            self._last_sent = sent
        if self.on_send is not None:
            self.on_send(sent)
        return sent

    @abstractmethod
    def _transmit(self, msg: pb.Command) -> None:
        """Put one command on the wire (called with the lock held)."""

    # --- receiving ---------------------------------------------------------------------------------
    def _poll(self) -> None:
        """Read whatever replies have arrived (non-blocking) and update the latest state."""

    def _accept(self, msg: pb.Reply) -> None:
        try:
            self._latest = RobotState.from_message(msg, self.clock())
        except ValueError:
            self.bad_messages += 1

    def latest(self) -> RobotState | None:
        """The newest reply received so far, or None when the robot never answered."""
        with self._lock:
            if not self._closed:
                self._poll()
            return self._latest

    def seconds_since_reply(self) -> float:
        """Seconds since the last reply arrived (``inf`` when none ever did)."""
        state = self.latest()
        return math.inf if state is None else max(0.0, self.clock() - state.received_at)

    @property
    def last_sent(self) -> SentCommand | None:
        return self._last_sent

    @property
    def sequence(self) -> int:
        return self._sequence

    # --- lifetime ----------------------------------------------------------------------------------
    def close(self) -> None:
        """Send a last stop command (best effort) and release the transport."""
        with self._lock:
            if self._closed:
                return
            try:
                self.stop()
            except (OSError, LinkError):
                pass
            self._closed = True
            self._release()

    def _release(self) -> None:
        """Free the transport (socket, serial port)."""

    @property
    def closed(self) -> bool:
        return self._closed

    def __enter__(self) -> "RobotLink":
        return self

    def __exit__(self, *exc) -> None:
        self.close()


class UdpLink(RobotLink):
    """Protobuf over UDP: one ``Command`` per datagram to ``(host, port)``; ``Reply`` datagrams arrive on
    the local socket (bound to ``local_port``, 0 = any free port) from that same address."""

    def __init__(
        self,
        host: str,
        port: int,
        limits: CommandLimits,
        local_host: str = "",
        local_port: int = 0,
        **kwargs,
    ) -> None:
        super().__init__(limits, **kwargs)
        if not (0 < int(port) < 65536):
            raise ValueError(f"UDP port must be in 1..65535, got {port!r}")
        self.remote = (host, int(port))
        self._sock = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
        try:
            self._sock.bind((local_host, int(local_port)))
            self._sock.setblocking(False)
        except OSError:
            self._sock.close()
            raise
        self._remote_ip = None
        try:
            self._remote_ip = socket.gethostbyname(host)
        except OSError as exc:
            self._sock.close()
            raise ValueError(f"cannot resolve robot host {host!r}: {exc}") from exc

    @property
    def local_address(self) -> tuple[str, int]:
        return self._sock.getsockname()

    def _transmit(self, msg: pb.Command) -> None:
        self._sock.sendto(msg.SerializeToString(), self.remote)

    def _poll(self) -> None:
        while True:
            try:
                data, addr = self._sock.recvfrom(MAX_DATAGRAM)
            except (BlockingIOError, InterruptedError):
                return
            except ConnectionRefusedError:
                continue  # ICMP port unreachable from an earlier send: the robot is not (yet) listening
            if addr[0] != self._remote_ip or addr[1] != self.remote[1]:
                self.bad_messages += 1
                continue
            msg = pb.Reply()
            try:
                msg.ParseFromString(data)
            except Exception:  # protobuf raises DecodeError (a Message.Error) for malformed bytes
                self.bad_messages += 1
                continue
            self._accept(msg)

    def _release(self) -> None:
        self._sock.close()


# --- serial framing ----------------------------------------------------------------------------------
FRAME_START = 0xA5
FRAME_COMMAND = 0x01
FRAME_REPLY = 0x02
MAX_PAYLOAD = 512
_HEADER = struct.Struct("<BBH")  # start, type, payload length


def crc16_ccitt(data: bytes, crc: int = 0xFFFF) -> int:
    """CRC-16/CCITT-FALSE (polynomial 0x1021, initial value 0xFFFF, no reflection, no final xor)."""
    for byte in data:
        crc ^= byte << 8
        for _ in range(8):
            crc = ((crc << 1) ^ 0x1021) if crc & 0x8000 else (crc << 1)
            crc &= 0xFFFF
    return crc


def encode_frame(frame_type: int, payload: bytes) -> bytes:
    """Serial frame: ``0xA5``, type (1 byte: 0x01 command, 0x02 reply), payload length (uint16 little
    endian, at most 512), the protobuf payload, CRC-16/CCITT-FALSE of type + length + payload (uint16 LE)."""
    if len(payload) > MAX_PAYLOAD:
        raise ValueError(f"payload of {len(payload)} bytes exceeds the frame limit of {MAX_PAYLOAD}")
    header = _HEADER.pack(FRAME_START, frame_type, len(payload))
    return header + payload + struct.pack("<H", crc16_ccitt(header[1:] + payload))


class FrameDecoder:
    """Incremental decoder for ``encode_frame`` frames from a byte stream. Bytes before a start byte,
    frames with an unknown type, an oversized length or a wrong CRC are dropped (and counted); decoding
    resynchronises on the next start byte."""

    def __init__(self) -> None:
        self._buf = bytearray()
        self.crc_errors = 0
        self.dropped_bytes = 0

    def feed(self, data: bytes) -> list[tuple[int, bytes]]:
        """Add received bytes; return the complete valid frames as (type, payload)."""
        self._buf.extend(data)
        frames: list[tuple[int, bytes]] = []
        while True:
            start = self._buf.find(FRAME_START)
            if start < 0:
                self.dropped_bytes += len(self._buf)
                self._buf.clear()
                return frames
            if start:
                self.dropped_bytes += start
                del self._buf[:start]
            if len(self._buf) < _HEADER.size:
                return frames
            _, ftype, length = _HEADER.unpack_from(self._buf)
            if ftype not in (FRAME_COMMAND, FRAME_REPLY) or length > MAX_PAYLOAD:
                self.dropped_bytes += 1
                del self._buf[:1]
                continue
            total = _HEADER.size + length + 2
            if len(self._buf) < total:
                return frames
            body = bytes(self._buf[1 : _HEADER.size + length])
            (crc,) = struct.unpack_from("<H", self._buf, _HEADER.size + length)
            if crc != crc16_ccitt(body):
                self.crc_errors += 1
                self.dropped_bytes += 1
                del self._buf[:1]
                continue
            frames.append((ftype, bytes(self._buf[_HEADER.size : _HEADER.size + length])))
            del self._buf[:total]


class SerialLink(RobotLink):
    """The same messages over a UART: commands go out as ``encode_frame(0x01, Command)``, replies come in
    as ``encode_frame(0x02, Reply)``. ``device`` is a port (``/dev/ttyTHS1``, ``/dev/ttyUSB0``) or any
    pyserial URL (``loop://`` in the tests)."""

    def __init__(self, device: str, baudrate: int, limits: CommandLimits, **kwargs) -> None:
        super().__init__(limits, **kwargs)
        import serial  # pyserial

        if int(baudrate) <= 0:
            raise ValueError(f"baud rate must be positive, got {baudrate!r}")
        try:
            self._port = serial.serial_for_url(device, baudrate=int(baudrate), timeout=0, write_timeout=0.05)
        except (serial.SerialException, ValueError) as exc:
            raise LinkError(f"cannot open serial device {device!r}: {exc}") from exc
        self.device = device
        self.decoder = FrameDecoder()

    def _transmit(self, msg: pb.Command) -> None:
        self._port.write(encode_frame(FRAME_COMMAND, msg.SerializeToString()))

    def _poll(self) -> None:
        waiting = self._port.in_waiting
        if not waiting:
            return
        for ftype, payload in self.decoder.feed(self._port.read(waiting)):
            if ftype != FRAME_REPLY:
                continue  # an echo of our own command (loopback wiring) carries no robot state
            msg = pb.Reply()
            try:
                msg.ParseFromString(payload)
            except Exception:
                self.bad_messages += 1
                continue
            self._accept(msg)

    @property
    def crc_errors(self) -> int:
        return self.decoder.crc_errors

    def _release(self) -> None:
        self._port.close()


class DryRunLink(RobotLink):
    """Sends nothing: records every command (``self.sent``) and answers like a robot standing still at
    the origin of its odometry frame, or with the states queued by ``feed_reply`` (replay of a log)."""

    def __init__(self, limits: CommandLimits, **kwargs) -> None:
        super().__init__(limits, **kwargs)
        self.sent: list[SentCommand] = []
        self._still = RobotState(0, (0.0, 0.0, 0.0), (0.0, 0.0, 0.0), False, 0.0, False, 0.0)

    def feed_reply(self, state: RobotState) -> None:
        """Make ``state`` the robot's answer from now on (its ``received_at`` is set to now)."""
        with self._lock:
            self._still = state

    def _transmit(self, msg: pb.Command) -> None:
        copy = pb.Command()
        copy.CopyFrom(msg)
        self.sent.append(SentCommand(command_from_message(copy), copy, self.clock()))
        self._latest = None

    def _poll(self) -> None:
        s = self._still
        self._latest = RobotState(
            self._sequence, s.pose, s.velocity, s.ball_on_dribbler, s.battery_voltage, s.kicker_ready, self.clock()
        )

    @property
    def commands(self) -> list[RobotCommand]:
        return [s.command for s in self.sent]
