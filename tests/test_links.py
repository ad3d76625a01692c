"""Robot links: protobuf round trips, serial framing and CRC, clamping before sending, UDP replies."""

from __future__ import annotations

import math
import socket
import time

import numpy as np
import pytest

from hardware import robot_link_pb2 as pb
from hardware.links import (
    FRAME_COMMAND,
    FRAME_REPLY,
    DryRunLink,
    FrameDecoder,
    LinkError,
    RobotState,
    SerialLink,
    UdpLink,
    command_from_message,
    command_message,
    crc16_ccitt,
    encode_frame,
)
from perception.action import CommandLimits, RobotCommand

LIMITS = CommandLimits(max_speed=1.0, max_angular_speed=2.0, max_kick_speed=4.0)


def reply(seq=7, pose=(1.0, -2.0, 0.5), ball=True) -> pb.Reply:
    return pb.Reply(sequence=seq, odom_x=pose[0], odom_y=pose[1], odom_theta=pose[2], vx=0.1, vy=-0.2, omega=0.3,
                    ball_on_dribbler=ball, battery_voltage=15.8, kicker_ready=True)


def test_crc16_ccitt_false_check_value():
    assert crc16_ccitt(b"123456789") == 0x29B1  # the catalogued check value of CRC-16/CCITT-FALSE


def test_command_message_round_trip():
    cmd = RobotCommand(0.5, -0.25, 1.5, True, 3.0)
    msg = command_message(cmd, 42, dribbler_speed=0.6, kick_type="chip")
    back = pb.Command.FromString(msg.SerializeToString())
    assert back.sequence == 42 and back.kick_type == pb.KICK_CHIP and not back.halt
    assert back.dribbler_on and back.dribbler_speed == pytest.approx(0.6)
    got = command_from_message(back)
    assert (got.vx, got.vy, got.omega, got.dribbler, got.kick_speed) == pytest.approx((0.5, -0.25, 1.5, True, 3.0))


def test_halt_message_zeroes_everything():
    msg = command_message(RobotCommand(1, 1, 1, True, 2), 1, halt=True)
    assert msg.halt and msg.vx == msg.vy == msg.omega == msg.kick_speed == 0 and not msg.dribbler_on
    assert msg.kick_type == pb.KICK_NONE
    assert command_from_message(msg) == RobotCommand()


def test_reply_round_trip_through_state():
    state = RobotState.from_message(pb.Reply.FromString(reply().SerializeToString()), received_at=3.0)
    assert state.pose == pytest.approx((1.0, -2.0, 0.5)) and state.ball_on_dribbler and state.sequence == 7
    again = RobotState.from_message(state.to_message(), 3.0)
    assert again.pose == pytest.approx(state.pose) and again.velocity == pytest.approx(state.velocity)


def test_nonfinite_reply_is_refused():
    with pytest.raises(ValueError, match="non-finite"):
        RobotState.from_message(pb.Reply(odom_x=math.nan), 0.0)


def test_frame_round_trip_split_across_reads():
    payload = reply().SerializeToString()
    data = b"\x00\x13" + encode_frame(FRAME_REPLY, payload) + encode_frame(FRAME_COMMAND, b"")
    dec = FrameDecoder()
    frames = []
    for i in range(0, len(data), 3):  # a UART delivers bytes in arbitrary chunks
        frames += dec.feed(data[i : i + 3])
    assert frames == [(FRAME_REPLY, payload), (FRAME_COMMAND, b"")]
    assert dec.dropped_bytes == 2 and dec.crc_errors == 0


def test_frame_with_bad_crc_is_dropped_and_decoder_resyncs():
    good = encode_frame(FRAME_REPLY, reply(seq=2).SerializeToString())
    bad = bytearray(encode_frame(FRAME_REPLY, reply(seq=1).SerializeToString()))
    bad[6] ^= 0xFF  # corrupt one payload byte
    dec = FrameDecoder()
    frames = dec.feed(bytes(bad) + good)
    assert dec.crc_errors >= 1
    assert [pb.Reply.FromString(p).sequence for _, p in frames] == [2]


def test_oversized_payload_refused():
    with pytest.raises(ValueError, match="exceeds"):
        encode_frame(FRAME_REPLY, b"x" * 600)


def test_send_clamps_to_limits_before_leaving():
    link = DryRunLink(LIMITS)
    link.send(RobotCommand(3.0, 4.0, -10.0, True, 6.0))
    m = link.sent[-1].message
    assert math.hypot(m.vx, m.vy) == pytest.approx(1.0, abs=1e-6)
    assert m.vx / m.vy == pytest.approx(0.75, abs=1e-6)  # direction kept
    assert m.omega == pytest.approx(-2.0) and m.kick_speed == pytest.approx(4.0) and m.kick_type == pb.KICK_FLAT


def test_nonfinite_command_sends_stop_then_raises():
    link = DryRunLink(LIMITS)
    with pytest.raises(ValueError, match="non-finite"):
        link.send(RobotCommand(math.nan, 0.0, 0.0))
    assert len(link.sent) == 1 and link.sent[0].halt


def test_sequence_increases_and_closed_link_refuses():
    link = DryRunLink(LIMITS)
    seqs = [link.send(RobotCommand(0.1)).message.sequence for _ in range(3)]
    assert seqs == [1, 2, 3]
    link.close()
    assert link.sent[-1].halt  # close sends a last stop
    with pytest.raises(LinkError):
        link.send(RobotCommand())


def test_bad_link_settings_refused():
    with pytest.raises(ValueError, match="dribbler_speed"):
        DryRunLink(LIMITS, dribbler_speed=1.5)
    with pytest.raises(ValueError, match="kick_type"):
        DryRunLink(LIMITS, kick_type="banana")
    with pytest.raises(ValueError, match="port"):
        UdpLink("127.0.0.1", 0, LIMITS)


def test_serial_link_over_loopback():
    link = SerialLink("loop://", 115200, LIMITS)
    try:
        link.send(RobotCommand(0.2, 0.0, 0.0))  # echoed back by loop://, ignored as a command frame
        link._port.write(encode_frame(FRAME_REPLY, reply(seq=1).SerializeToString()))
        state = link.latest()
        assert state is not None and state.sequence == 1 and state.pose == pytest.approx((1.0, -2.0, 0.5))
        corrupt = bytearray(encode_frame(FRAME_REPLY, reply(seq=9).SerializeToString()))
        corrupt[-1] ^= 0x55
        link._port.write(bytes(corrupt))
        assert link.latest().sequence == 1 and link.crc_errors == 1
    finally:
        link.close()


def test_serial_link_unopenable_device():
    with pytest.raises(LinkError, match="/dev/does-not-exist"):
        SerialLink("/dev/does-not-exist", 115200, LIMITS)


def test_udp_link_round_trip_over_loopback():
    robot = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
    robot.bind(("127.0.0.1", 0))
    robot.settimeout(2.0)
    link = UdpLink("127.0.0.1", robot.getsockname()[1], LIMITS, local_host="127.0.0.1")
    try:
        assert link.latest() is None and link.seconds_since_reply() == math.inf
        link.send(RobotCommand(2.0, 0.0, 0.5, True))
        data, addr = robot.recvfrom(1024)
        got = pb.Command.FromString(data)
        assert got.sequence == 1 and got.vx == pytest.approx(1.0) and got.dribbler_on  # clamped to 1 m/s
        robot.sendto(reply(seq=got.sequence).SerializeToString(), addr)
        robot.sendto(b"\xff\xff garbage", addr)
        deadline = time.monotonic() + 2.0
        while link.latest() is None and time.monotonic() < deadline:
            time.sleep(0.005)
        state = link.latest()
        assert state is not None and state.sequence == 1 and state.ball_on_dribbler
        assert link.seconds_since_reply() < 1.0
        time.sleep(0.05)
        assert link.bad_messages == 1
    finally:
        link.close()
        robot.close()


def test_udp_link_ignores_replies_from_strangers():
    robot = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
    robot.bind(("127.0.0.1", 0))
    stranger = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
    link = UdpLink("127.0.0.1", robot.getsockname()[1], LIMITS, local_host="127.0.0.1")
    try:
        stranger.sendto(reply().SerializeToString(), link.local_address)
        time.sleep(0.05)
        assert link.latest() is None and link.bad_messages == 1
    finally:
        link.close()
        robot.close()
        stranger.close()


def test_dry_run_link_answers_standing_still_and_feeds_replies():
    link = DryRunLink(LIMITS)
    assert link.latest().pose == (0.0, 0.0, 0.0)
    link.feed_reply(RobotState(0, (1.0, 2.0, 0.1), (0.0, 0.0, 0.0), True, 16.0, True, 0.0))
    s = link.latest()
    assert s.pose == (1.0, 2.0, 0.1) and s.ball_on_dribbler
    assert np.allclose(s.pose_array, [1.0, 2.0, 0.1])
