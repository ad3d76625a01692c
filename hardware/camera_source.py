"""Frame sources for the robot program: live cameras (V4L2, GStreamer), replays (video file, image
folder) and the simulator's onboard camera (``hardware.sim_peer``).

Every source has ``read(timeout) -> Frame | None``: the next new frame, or ``None`` when none arrived
within ``timeout`` seconds (a stall: the watchdog stops the robot). Finite sources raise
``EndOfStream`` once exhausted. Sources that cannot be opened raise ``SourceError`` naming the source.
Frames are BGR ``uint8`` arrays (H, W, 3); ``timestamp`` is in seconds on the source's clock
(``time.monotonic()`` for live cameras, the position in the file for replays, simulated time for the
simulator), so per-frame ``dt`` comes from timestamps, not from how fast the loop ran.
"""

from __future__ import annotations

import socket
import struct
import threading
import time
from abc import ABC, abstractmethod
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import numpy as np

IMAGE_SUFFIXES = (".png", ".jpg", ".jpeg", ".bmp", ".tif", ".tiff")


class SourceError(RuntimeError):
    """A frame source that cannot be opened or broke while running."""


class EndOfStream(Exception):
    """A finite source (video file, image folder) has no more frames."""


@dataclass(frozen=True)
class Frame:
    image: np.ndarray
    """BGR uint8, shape (H, W, 3)."""
    timestamp: float
    """Seconds on the source's clock."""
    index: int
    """Position in the stream, from 0."""


class FrameSource(ABC):
    name: str = "source"
    last_frame_at: float | None = None
    """``time.monotonic()`` when the newest frame arrived from the device (live sources set it from their
    grabber thread, so the watchdog sees a stalled camera even while the main loop is busy); None: the
    source has no such clock and the watchdog uses the time frames were read."""

    @abstractmethod
    def read(self, timeout: float) -> Frame | None:
        """The next frame; None when none came within ``timeout`` s; ``EndOfStream`` when finished."""

    def close(self) -> None:
        pass

    def __enter__(self) -> "FrameSource":
        return self

    def __exit__(self, *exc) -> None:
        self.close()


def _as_bgr(image: np.ndarray, what: str) -> np.ndarray:
    if image is None or not isinstance(image, np.ndarray) or image.size == 0:
        raise SourceError(f"{what}: empty frame")
    if image.ndim == 2:
        import cv2

        image = cv2.cvtColor(image, cv2.COLOR_GRAY2BGR)
    if image.ndim != 3 or image.shape[2] not in (3, 4):
        raise SourceError(f"{what}: frame of shape {image.shape} is not a BGR image")
    if image.shape[2] == 4:
        image = np.ascontiguousarray(image[:, :, :3])
    if image.dtype != np.uint8:
        raise SourceError(f"{what}: frame dtype {image.dtype} is not uint8")
    return image


class _Mailbox:
    """Holds only the newest frame (a live robot acts on the latest image, never on a backlog)."""

    def __init__(self) -> None:
        self._cond = threading.Condition()
        self._frame: Frame | None = None
        self._error: BaseException | None = None
        self._ended = False

    def put(self, frame: Frame) -> None:
        with self._cond:
            self._frame = frame
            self._cond.notify_all()

    def fail(self, error: BaseException | None, ended: bool = False) -> None:
        with self._cond:
            self._error, self._ended = error, ended
            self._cond.notify_all()

    def take(self, timeout: float) -> Frame | None:
        deadline = time.monotonic() + timeout
        with self._cond:
            while self._frame is None:
                if self._error is not None:
                    raise SourceError(str(self._error)) from self._error
                if self._ended:
                    raise EndOfStream()
                left = deadline - time.monotonic()
                if left <= 0:
                    return None
                self._cond.wait(left)
            frame, self._frame = self._frame, None
            return frame


class _ThreadedSource(FrameSource):
    """A grabber thread calling ``_grab()`` (blocking) and posting into a latest-frame mailbox."""

    def __init__(self, name: str) -> None:
        self.name = name
        self._box = _Mailbox()
        self._running = threading.Event()
        self._running.set()
        self._thread = threading.Thread(target=self._loop, name=f"grab:{name}", daemon=True)
        self.frames_grabbed = 0

    def _start(self) -> None:
        self._thread.start()

    @abstractmethod
    def _grab(self) -> tuple[np.ndarray, float] | None:
        """Block until the next image; None when the stream ended."""

    def _loop(self) -> None:
        try:
            while self._running.is_set():
                got = self._grab()
                if got is None:
                    self._box.fail(None, ended=True)
                    return
                image, stamp = got
                self._box.put(Frame(_as_bgr(image, self.name), stamp, self.frames_grabbed))
                self.last_frame_at = time.monotonic()
                self.frames_grabbed += 1
        except BaseException as exc:  # reported to the reader, which stops the robot
            if self._running.is_set():
                self._box.fail(exc)

    def read(self, timeout: float) -> Frame | None:
        return self._box.take(timeout)

    def close(self) -> None:
        self._running.clear()
        self._release()
        if self._thread.is_alive() and threading.current_thread() is not self._thread:
            self._thread.join(timeout=1.0)

    def _release(self) -> None:
        pass


class CaptureSource(_ThreadedSource):
    """A live ``cv2.VideoCapture`` (V4L2 camera or GStreamer pipeline) read by a grabber thread.

    ``capture`` may be any object with ``isOpened()``, ``read() -> (ok, image)`` and ``release()`` (the
    tests pass one that stalls). Timestamps are ``time.monotonic()`` when ``read()`` returned."""

    def __init__(self, capture: Any, name: str, open_timeout: float = 3.0) -> None:
        super().__init__(name)
        if capture is None or not capture.isOpened():
            raise SourceError(f"cannot open camera {name}")
        self._cap = capture
        self._start()
        first = self._box.take(open_timeout)
        if first is None:
            self.close()
            raise SourceError(f"camera {name} opened but delivered no frame within {open_timeout:.1f} s")
        self._box.put(first)

    def _grab(self) -> tuple[np.ndarray, float] | None:
        ok, image = self._cap.read()
        if not ok:
            if not self._running.is_set():
                return None
            raise SourceError(f"camera {self.name}: read failed (unplugged?)")
        return image, time.monotonic()

    def _release(self) -> None:
        try:
            self._cap.release()
        except Exception:
            pass


def open_v4l2(device: str | int, width: int = 640, height: int = 480, fps: float = 30.0, fourcc: str = "MJPG") -> CaptureSource:
    """A USB (UVC) camera through V4L2, e.g. the Logitech C922 at 640x480, 30 fps, MJPG.

    ``device`` is an index (``0`` or ``"0"``) or a path (``/dev/video0``)."""
    import cv2

    dev: str | int = int(device) if isinstance(device, int) or str(device).isdigit() else str(device)
    if isinstance(dev, str) and not Path(dev).exists():
        raise SourceError(f"cannot open V4L2 camera {dev}: no such device (see `v4l2-ctl --list-devices`)")
    cap = cv2.VideoCapture(dev, cv2.CAP_V4L2)
    if not cap.isOpened():
        raise SourceError(f"cannot open V4L2 camera {dev!r}: busy, missing, or no permission (video group?)")
    cap.set(cv2.CAP_PROP_FOURCC, cv2.VideoWriter_fourcc(*fourcc))
    cap.set(cv2.CAP_PROP_FRAME_WIDTH, width)
    cap.set(cv2.CAP_PROP_FRAME_HEIGHT, height)
    cap.set(cv2.CAP_PROP_FPS, fps)
    cap.set(cv2.CAP_PROP_BUFFERSIZE, 1)
    got = (int(cap.get(cv2.CAP_PROP_FRAME_WIDTH)), int(cap.get(cv2.CAP_PROP_FRAME_HEIGHT)))
    if got != (width, height):
        cap.release()
        raise SourceError(f"V4L2 camera {dev!r} does not deliver {width}x{height} (got {got[0]}x{got[1]})")
    return CaptureSource(cap, f"v4l2:{dev}")


def gstreamer_available() -> bool:
    import cv2

    for line in cv2.getBuildInformation().splitlines():
        if line.strip().startswith("GStreamer:"):
            return "YES" in line
    return False


JETSON_CSI_PIPELINE = (
    "nvarguscamerasrc sensor-id=0 ! video/x-raw(memory:NVMM), width=640, height=480, framerate=30/1 ! "
    "nvvidconv ! video/x-raw, format=BGRx ! videoconvert ! video/x-raw, format=BGR ! "
    "appsink drop=true max-buffers=1"
)
"""A CSI camera on a Jetson (Argus): 640x480 at 30 fps, delivered to OpenCV as BGR."""


def open_gstreamer(pipeline: str) -> CaptureSource:
    """A GStreamer pipeline ending in ``appsink`` (see ``JETSON_CSI_PIPELINE``)."""
    import cv2

    if "appsink" not in pipeline:
        raise SourceError("a GStreamer pipeline for OpenCV must end in 'appsink'")
    if not gstreamer_available():
        raise SourceError(
            "this OpenCV was built without GStreamer (the PyPI wheels are); on a Jetson use JetPack's "
            "system OpenCV (python3-opencv) for CSI cameras"
        )
    cap = cv2.VideoCapture(pipeline, cv2.CAP_GSTREAMER)
    if not cap.isOpened():
        raise SourceError(f"cannot open GStreamer pipeline: {pipeline}")
    return CaptureSource(cap, "gstreamer")


class _RecordedSource(FrameSource):
    """Frames numbered from 0 with timestamps index / fps; ``realtime`` paces them at that rate."""

    fps: float
    realtime: bool
    _index: int
    _t0: float | None

    def _emit(self, image: np.ndarray, what: str) -> Frame:
        stamp = self._index / self.fps
        if self.realtime:
            if self._t0 is None:
                self._t0 = time.monotonic()
            delay = self._t0 + stamp - time.monotonic()
            if delay > 0:
                time.sleep(delay)
        frame = Frame(_as_bgr(image, what), stamp, self._index)
        self._index += 1
        return frame


class VideoFileSource(_RecordedSource):
    """Frames of a video file, in order, as fast as they are read (``realtime=True``: paced at the
    file's rate). Timestamps: the frame's position in the file (s)."""

    def __init__(self, path: str | Path, realtime: bool = False) -> None:
        import cv2

        self.path = Path(path)
        self.name = f"video:{self.path}"
        if not self.path.is_file():
            raise SourceError(f"cannot open video {self.path}: no such file")
        self._cap = cv2.VideoCapture(str(self.path))
        if not self._cap.isOpened():
            raise SourceError(f"cannot open video {self.path}: unreadable or unsupported codec")
        fps = self._cap.get(cv2.CAP_PROP_FPS)
        self.fps = float(fps) if fps and fps > 0 else 30.0
        self.realtime = realtime
        self._index = 0
        self._t0: float | None = None

    def read(self, timeout: float) -> Frame | None:
        ok, image = self._cap.read()
        if not ok:
            raise EndOfStream()
        return self._emit(image, self.name)

    def close(self) -> None:
        self._cap.release()


def list_images(folder: Path) -> list[Path]:
    return sorted(p for p in folder.iterdir() if p.suffix.lower() in IMAGE_SUFFIXES and p.is_file())


class ImageFolderSource(_RecordedSource):
    """The images of a folder in name order (e.g. frames rendered by the simulator), at ``fps``."""

    def __init__(self, folder: str | Path, fps: float = 30.0, realtime: bool = False) -> None:
        self.folder = Path(folder)
        self.name = f"images:{self.folder}"
        if not self.folder.is_dir():
            raise SourceError(f"cannot open image folder {self.folder}: no such directory")
        if not fps > 0:
            raise ValueError(f"fps must be positive, got {fps}")
        self.paths = list_images(self.folder)
        if not self.paths:
            raise SourceError(f"image folder {self.folder} has no {'/'.join(IMAGE_SUFFIXES)} files")
        self.fps = float(fps)
        self.realtime = realtime
        self._index = 0
        self._t0: float | None = None

    def read(self, timeout: float) -> Frame | None:
        import cv2

        if self._index >= len(self.paths):
            raise EndOfStream()
        path = self.paths[self._index]
        image = cv2.imread(str(path), cv2.IMREAD_COLOR)
        if image is None:
            raise SourceError(f"cannot read image {path}")
        return self._emit(image, str(path))


# --- the simulator's camera stream ------------------------------------------------------------------
SIM_FRAME_HEADER = struct.Struct("<4sHHdq")
"""Per frame over TCP: magic ``b"SSLF"``, width, height (uint16), simulated time (float64, s), frame
number (int64); then width * height * 3 bytes of BGR pixels, row-major."""
SIM_FRAME_MAGIC = b"SSLF"


def encode_sim_frame(image: np.ndarray, timestamp: float, index: int) -> bytes:
    image = np.ascontiguousarray(image, dtype=np.uint8)
    if image.ndim != 3 or image.shape[2] != 3:
        raise ValueError(f"sim frame must be (H, W, 3) BGR, got {image.shape}")
    h, w = image.shape[:2]
    return SIM_FRAME_HEADER.pack(SIM_FRAME_MAGIC, w, h, float(timestamp), int(index)) + image.tobytes()


def _recv_exact(sock: socket.socket, n: int) -> bytes | None:
    buf = bytearray()
    while len(buf) < n:
        chunk = sock.recv(min(n - len(buf), 1 << 20))
        if not chunk:
            return None
        buf.extend(chunk)
    return bytes(buf)


class SimCameraSource(_ThreadedSource):
    """Frames rendered by ``hardware.sim_peer`` and streamed over TCP from 127.0.0.1:``port``."""

    def __init__(self, port: int, host: str = "127.0.0.1", connect_timeout: float = 5.0) -> None:
        super().__init__(f"sim:{host}:{port}")
        try:
            self._sock = socket.create_connection((host, int(port)), timeout=connect_timeout)
        except OSError as exc:
            raise SourceError(f"cannot connect to the simulator camera at {host}:{port}: {exc}") from exc
        self._sock.settimeout(None)
        self._start()

    def _grab(self) -> tuple[np.ndarray, float] | None:
        head = _recv_exact(self._sock, SIM_FRAME_HEADER.size)
        if head is None:
            return None
        magic, w, h, stamp, _ = SIM_FRAME_HEADER.unpack(head)
        if magic != SIM_FRAME_MAGIC:
            raise SourceError(f"{self.name}: bad frame header {magic!r}")
        data = _recv_exact(self._sock, w * h * 3)
        if data is None:
            return None
        return np.frombuffer(data, dtype=np.uint8).reshape(h, w, 3).copy(), stamp

    def _release(self) -> None:
        try:
            self._sock.shutdown(socket.SHUT_RDWR)
        except OSError:
            pass
        self._sock.close()


def open_source(cfg, realtime: bool = False, sim_port: int | None = None) -> FrameSource:
    """The source a ``hardware.config.CameraConfig`` names (``sim`` needs the peer's ``sim_port``)."""
    if cfg.kind == "v4l2":
        return open_v4l2(cfg.device, cfg.width, cfg.height, cfg.fps, cfg.fourcc)
    if cfg.kind == "gstreamer":
        return open_gstreamer(cfg.pipeline)
    if cfg.kind == "video":
        return VideoFileSource(cfg.path, realtime=realtime)
    if cfg.kind == "images":
        return ImageFolderSource(cfg.path, cfg.fps, realtime=realtime)
    if cfg.kind == "sim":
        if sim_port is None and str(cfg.device).isdigit():
            sim_port = int(cfg.device)  # a peer started on its own: `python -m hardware.sim_peer`
        if sim_port is None:
            raise SourceError("camera kind 'sim' needs the simulator peer: run with --sim, or set device to its camera port")
        return SimCameraSource(sim_port)
    raise SourceError(f"unknown camera kind {cfg.kind!r}")


def open_replay(path: str | Path, fps: float = 30.0, realtime: bool = False) -> FrameSource:
    """A video file or an image folder, chosen by what ``path`` is."""
    p = Path(path)
    if p.is_dir():
        return ImageFolderSource(p, fps, realtime=realtime)
    if p.is_file():
        return VideoFileSource(p, realtime=realtime)
    raise SourceError(f"cannot replay {p}: no such file or directory")
