"""The safety gate between the robot program and the robot link.

Every command of the runner goes through ``Watchdog.send``. A monitor thread checks, every
``period`` seconds, that a new frame arrived from the camera and a new percept from the pipeline within
``timeout`` (100 ms by default) and that the robot answered within ``reply_timeout``. When a check fails, when the runner reports an
exception (``trip``), or when SIGINT/SIGTERM arrives (``install_signal_handlers``), the stop command
goes out at once from whichever thread noticed, and the gate latches: no motion command is sent again,
and the stop command is repeated every ``stop_interval`` seconds until ``close()``.

Signals reach the monitor thread through ``signal.set_wakeup_fd``, so the stop does not wait for the
main thread to come back from a long native call (e.g. the detector's inference).
"""

from __future__ import annotations

import math
import select
import signal
import socket
import threading
import time
from dataclasses import dataclass
from typing import Callable

from hardware.links import LinkError, RobotLink, SentCommand
from perception.action import RobotCommand


@dataclass(frozen=True)
class Trip:
    """Why and when (``time.monotonic()``) the gate latched; ``fault`` is False for a normal trial end."""

    reason: str
    at: float
    fault: bool = True


class Watchdog:
    def __init__(
        self,
        link: RobotLink,
        timeout: float = 0.1,
        stop_interval: float = 0.1,
        reply_timeout: float | None = 0.25,
        period: float = 0.005,
        clock: Callable[[], float] = time.monotonic,
    ) -> None:
        for name, v in (("timeout", timeout), ("stop_interval", stop_interval), ("period", period)):
            if not (math.isfinite(v) and v > 0):
                raise ValueError(f"Watchdog {name} must be a positive number of seconds, got {v!r}")
        if reply_timeout is not None and not (math.isfinite(reply_timeout) and reply_timeout > 0):
            raise ValueError(f"Watchdog reply_timeout must be positive or None, got {reply_timeout!r}")
        self.link = link
        self.timeout = float(timeout)
        self.stop_interval = float(stop_interval)
        self.reply_timeout = reply_timeout
        self.period = float(period)
        self.clock = clock
        self._lock = threading.RLock()
        self._trip: Trip | None = None
        self._last_frame = self._last_percept = self._armed_at = math.nan
        self._armed = False
        self._source = None
        self._last_stop = -math.inf
        self.stops_sent = 0
        self.errors: list[str] = []
        self._done = threading.Event()
        self._wake_r: socket.socket | None = None
        self._wake_w: socket.socket | None = None
        self._old_handlers: dict[int, object] = {}
        self._old_wakeup_fd: int | None = None
        self._thread = threading.Thread(target=self._monitor, name="watchdog", daemon=True)
        self._thread.start()

    # --- feeding -----------------------------------------------------------------------------------
    def arm(self) -> None:
        """Start the frame / percept / reply deadlines from now."""
        with self._lock:
            now = self.clock()
            self._last_frame = self._last_percept = self._armed_at = now
            self._armed = True

    def feed_frame(self) -> None:
        self._last_frame = self.clock()

    def watch_source(self, source) -> None:
        """Also take the source's own ``last_frame_at`` (set by a live camera's grabber thread) as a frame
        arrival, so the frame deadline measures the camera, not the main loop's pace."""
        self._source = source

    def feed_percept(self) -> None:
        self._last_percept = self.clock()

    # --- commands ----------------------------------------------------------------------------------
    def send(self, cmd: RobotCommand) -> SentCommand | None:
        """Send ``cmd`` unless the gate has latched (then nothing is sent: the robot stays stopped)."""
        with self._lock:
            if self._trip is not None:
                return None
            try:
                return self.link.send(cmd)
            except (ValueError, OSError, LinkError) as exc:
                self._trip_locked(f"link send failed: {exc}", fault=True)
                return None

    def send_stop(self) -> SentCommand | None:
        """The stop command now (also while not latched: the waiting robot is held in HALT/STOP)."""
        with self._lock:
            return self._stop_locked()

    def trip(self, reason: str, fault: bool = True) -> Trip:
        """Stop the robot now and latch; the first reason is kept."""
        with self._lock:
            return self._trip_locked(reason, fault)

    def _trip_locked(self, reason: str, fault: bool) -> Trip:
        if self._trip is None:
            self._trip = Trip(reason, self.clock(), fault)
            self._stop_locked()
        return self._trip

    def _stop_locked(self) -> SentCommand | None:
        self._last_stop = self.clock()
        try:
            sent = self.link.stop()
        except (OSError, LinkError) as exc:
            self.errors.append(f"stop failed: {exc}")
            return None
        self.stops_sent += 1
        return sent

    @property
    def tripped(self) -> Trip | None:
        """The latched trip, or None; once it is seen, its first stop command has gone out."""
        with self._lock:
            return self._trip

    # --- monitor -----------------------------------------------------------------------------------
    def check(self) -> Trip | None:
        """Run the deadline checks once (the monitor thread calls this every ``period``)."""
        with self._lock:
            if self._trip is not None:
                if self.clock() - self._last_stop >= self.stop_interval:
                    self._stop_locked()
                return self._trip
            if not self._armed:
                return None
            now = self.clock()
            last_frame = self._last_frame
            grabbed = getattr(self._source, "last_frame_at", None)
            if grabbed is not None and grabbed > last_frame:
                last_frame = grabbed
            if now - last_frame > self.timeout:
                return self._trip_locked(f"no new frame for {1000 * (now - last_frame):.0f} ms", True)
            if now - self._last_percept > self.timeout:
                return self._trip_locked(f"no new percept for {1000 * (now - self._last_percept):.0f} ms", True)
            if self.reply_timeout is not None:
                try:
                    silent = self.link.seconds_since_reply()
                except (OSError, LinkError) as exc:
                    return self._trip_locked(f"link failed: {exc}", True)
                silent = min(silent, now - self._armed_at)
                if silent > self.reply_timeout:
                    return self._trip_locked(f"robot silent for {1000 * silent:.0f} ms", True)
            return None

    def _monitor(self) -> None:
        while not self._done.is_set():
            wake = self._wake_r
            if wake is not None:
                try:
                    ready, _, _ = select.select([wake], [], [], self.period)
                except (OSError, ValueError):
                    ready = []
                if ready:
                    try:
                        data = wake.recv(64)
                    except OSError:
                        data = b""
                    for signum in data:
                        name = signal.Signals(signum).name if signum in signal.Signals._value2member_map_ else str(signum)
                        self.trip(f"signal {name}", fault=True)
            else:
                self._done.wait(self.period)
            if not self._done.is_set():
                self.check()

    # --- signals -----------------------------------------------------------------------------------
    def install_signal_handlers(self, signals: tuple[int, ...] = (signal.SIGINT, signal.SIGTERM)) -> None:
        """Stop the robot on these signals (from the monitor thread, without waiting for the main thread);
        the main thread then sees ``tripped`` and ends the trial. Call from the main thread."""
        r, w = socket.socketpair()
        r.setblocking(False)
        w.setblocking(False)
        self._wake_r, self._wake_w = r, w
        self._old_wakeup_fd = signal.set_wakeup_fd(w.fileno(), warn_on_full_buffer=False)

        def handler(signum, frame):  # runs in the main thread when it next executes Python code
            self.trip(f"signal {signal.Signals(signum).name}", fault=True)

        for s in signals:
            self._old_handlers[s] = signal.signal(s, handler)

    def _restore_signals(self) -> None:
        if threading.current_thread() is not threading.main_thread():
            return
        for s, h in self._old_handlers.items():
            signal.signal(s, h)
        self._old_handlers.clear()
        if self._old_wakeup_fd is not None:
            signal.set_wakeup_fd(self._old_wakeup_fd)
            self._old_wakeup_fd = None

    def close(self, reason: str = "closed") -> None:
        """Latch (if not yet), send a last stop, stop the monitor and restore the signal handlers."""
        self.trip(reason, fault=False)
        self._done.set()
        if self._thread.is_alive() and threading.current_thread() is not self._thread:
            self._thread.join(timeout=1.0)
        self.send_stop()
        self._restore_signals()
        for s in (self._wake_r, self._wake_w):
            if s is not None:
                s.close()
        self._wake_r = self._wake_w = None

    def __enter__(self) -> "Watchdog":
        return self

    def __exit__(self, *exc) -> None:
        self.close()

