"""The watchdog: deadlines, latching, repeated stops, signals, and the time from a stalled camera to the
stop command (a safety property: within the 100 ms budget plus a generous scheduling margin)."""

from __future__ import annotations

import os
import signal
import socket
import threading
import time

import numpy as np
import pytest

from hardware.camera_source import CaptureSource
from hardware.links import DryRunLink, UdpLink
from hardware.runner import QueueSignal, Runner
from hardware.watchdog import Watchdog
from perception.action import CommandLimits, RobotCommand
from perception.pipeline import PipelineOutput

LIMITS = CommandLimits()
BUDGET = 0.100
MARGIN = 0.250  # two shared CPU cores: thread scheduling, not the watchdog, dominates this


class FakeClock:
    def __init__(self) -> None:
        self.t = 100.0

    def __call__(self) -> float:
        return self.t


def gated(clock: FakeClock, **kw):
    link = DryRunLink(LIMITS, clock=clock)
    wd = Watchdog(link, timeout=0.1, stop_interval=0.1, reply_timeout=None, period=1.0, clock=clock, **kw)
    return link, wd


def test_frame_deadline_trips_and_latches():
    clock = FakeClock()
    link, wd = gated(clock)
    try:
        wd.arm()
        assert wd.send(RobotCommand(0.5)) is not None
        clock.t += 0.05
        wd.feed_frame()
        wd.feed_percept()
        assert wd.check() is None
        clock.t += 0.11
        trip = wd.check()
        assert trip is not None and "no new frame" in trip.reason and trip.fault
        assert link.sent[-1].halt
        n = len(link.sent)
        assert wd.send(RobotCommand(1.0)) is None  # latched: no motion command leaves any more
        wd.feed_frame()
        wd.feed_percept()
        assert wd.check() is trip and len(link.sent) == n
        clock.t += 0.101
        wd.check()  # the stop is repeated every stop_interval
        assert len(link.sent) == n + 1 and link.sent[-1].halt
        assert not any(not s.halt for s in link.sent[n - 1 :])
    finally:
        wd.close()


def test_percept_deadline_is_separate_from_frames():
    clock = FakeClock()
    link, wd = gated(clock)
    try:
        wd.arm()
        for _ in range(3):
            clock.t += 0.06
            wd.feed_frame()  # frames keep coming, but the pipeline hangs
        trip = wd.check()
        assert trip is not None and "no new percept" in trip.reason and link.sent[-1].halt
    finally:
        wd.close()


def test_frame_deadline_follows_the_cameras_own_clock():
    """A live source's grabber thread stamps each frame's arrival: the frame deadline measures the camera,
    while the percept deadline measures the loop."""
    clock = FakeClock()
    link, wd = gated(clock)

    class Live:
        last_frame_at = None

    cam = Live()
    try:
        wd.watch_source(cam)
        wd.arm()
        for _ in range(5):
            clock.t += 0.06
            cam.last_frame_at = clock.t  # the camera delivers, the loop does not read (busy)
            wd.feed_percept()
            assert wd.check() is None
        clock.t += 0.11  # the camera stops delivering
        wd.feed_percept()
        trip = wd.check()
        assert trip is not None and "no new frame for 110 ms" in trip.reason
    finally:
        wd.close()


def test_not_armed_means_no_deadline_and_first_reason_kept():
    clock = FakeClock()
    link, wd = gated(clock)
    try:
        clock.t += 5.0
        assert wd.check() is None
        wd.trip("policy raised")
        wd.trip("second reason")
        assert wd.tripped.reason == "policy raised"
    finally:
        wd.close()
    assert link.sent[-1].halt


def test_a_seen_trip_means_its_stop_went_out():
    """Another thread reading ``tripped`` while the stop is still on its way waits for it: a caller never
    sees the latch before the stop command left."""
    in_stop, release = threading.Event(), threading.Event()

    class SlowLink(DryRunLink):
        def stop(self):
            in_stop.set()
            release.wait(2.0)
            return super().stop()

    link = SlowLink(LIMITS)
    wd = Watchdog(link, timeout=10.0, reply_timeout=None, period=1.0)
    seen: list[tuple[bool, int]] = []
    try:
        tripper = threading.Thread(target=wd.trip, args=("policy raised",))
        tripper.start()
        assert in_stop.wait(2.0)
        reader = threading.Thread(target=lambda: seen.append((wd.tripped is not None, len(link.sent))))
        reader.start()
        reader.join(0.1)
        release.set()
        tripper.join(2.0)
        reader.join(2.0)
        assert seen == [(True, 1)] and link.sent[0].halt
    finally:
        release.set()
        wd.close()


def test_silent_robot_trips():
    robot = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
    robot.bind(("127.0.0.1", 0))  # a robot that never answers
    link = UdpLink("127.0.0.1", robot.getsockname()[1], LIMITS, local_host="127.0.0.1")
    wd = Watchdog(link, timeout=10.0, reply_timeout=0.05, period=0.005)
    try:
        wd.arm()
        deadline = time.monotonic() + 2.0
        while wd.tripped is None and time.monotonic() < deadline:
            wd.send(RobotCommand(0.3))
            time.sleep(0.01)
        assert wd.tripped is not None and "robot silent" in wd.tripped.reason
        assert link.last_sent.halt
    finally:
        wd.close()
        link.close()
        robot.close()


def test_send_error_trips():
    link = DryRunLink(LIMITS)
    wd = Watchdog(link, reply_timeout=None)
    try:
        assert wd.send(RobotCommand(float("nan"))) is None
        assert wd.tripped is not None and "non-finite" in wd.tripped.reason and link.sent[-1].halt
    finally:
        wd.close()


def test_sigterm_stops_at_once_and_handlers_restored():
    before = signal.getsignal(signal.SIGTERM)
    link = DryRunLink(LIMITS)
    stop_sent = threading.Event()
    link.on_send = lambda s: stop_sent.set() if s.halt else None
    wd = Watchdog(link, reply_timeout=None, period=0.005)
    wd.install_signal_handlers()
    try:
        wd.send(RobotCommand(0.4))
        os.kill(os.getpid(), signal.SIGTERM)
        assert stop_sent.wait(1.0)
        deadline = time.monotonic() + 1.0
        while wd.tripped is None and time.monotonic() < deadline:
            time.sleep(0.005)
        assert wd.tripped is not None and wd.tripped.reason == "signal SIGTERM"
        assert wd.send(RobotCommand(0.4)) is None
    finally:
        wd.close()
    assert signal.getsignal(signal.SIGTERM) is before


class FakeCapture:
    """30 fps for ``n`` frames, then the camera stalls (read blocks until released)."""

    def __init__(self, n: int) -> None:
        self.n, self.i = n, 0
        self.released = threading.Event()
        self.last_frame_at: float | None = None

    def isOpened(self) -> bool:
        return True

    def read(self):
        if self.i >= self.n:
            self.released.wait()
            return False, None
        time.sleep(1 / 30)
        self.i += 1
        self.last_frame_at = time.monotonic()
        return True, np.zeros((48, 64, 3), np.uint8)

    def release(self) -> None:
        self.released.set()


class EmptyPipeline:
    def process(self, frame, odometry, dt):
        return PipelineOutput({}, (), (), (), {"total": 0.0})

    def reset(self, goal_hint=None):
        pass


def test_stalled_camera_to_stop_command_within_budget():
    """The runner's whole loop on a camera that stalls after 20 frames: the stop command must leave within
    100 ms (+ margin) of the last frame, and no motion command after it."""
    cap = FakeCapture(20)
    source = CaptureSource(cap, "stalling")
    link = DryRunLink(LIMITS)
    first_stop_after_stall: list[float] = []

    def on_send(sent):
        if sent.halt and cap.i >= cap.n and not first_stop_after_stall:
            first_stop_after_stall.append(sent.sent_at)

    link.on_send = on_send
    wd = Watchdog(link, timeout=BUDGET, reply_timeout=0.25, period=0.005)
    runner = Runner(source, EmptyPipeline(), lambda obs: np.array([0.5, 0, 0, -1, -1]), link, wd,
                    QueueSignal("START"), task="empty_goal", time_limit=60.0, log=lambda m: None)
    try:
        result = runner.run()
    finally:
        wd.close()
        source.close()
    assert result.outcome == "watchdog" and "no new frame" in result.reason
    latency = first_stop_after_stall[0] - cap.last_frame_at
    print(f"stalled camera -> stop command: {1000 * latency:.1f} ms")
    assert BUDGET - 0.01 <= latency <= BUDGET + MARGIN
    moving = [s for s in link.sent if not s.halt]
    assert moving and moving[-1].sent_at <= first_stop_after_stall[0]
    assert all(s.halt for s in link.sent if s.sent_at >= first_stop_after_stall[0])


def test_bad_watchdog_settings():
    with pytest.raises(ValueError, match="timeout"):
        Watchdog(DryRunLink(LIMITS), timeout=0.0)
    with pytest.raises(ValueError, match="reply_timeout"):
        Watchdog(DryRunLink(LIMITS), reply_timeout=float("nan"))
