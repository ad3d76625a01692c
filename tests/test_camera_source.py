"""Frame sources: replays in order, stalls reported as None, clear errors for unopenable sources."""

from __future__ import annotations

import socket
import threading
import time

import cv2
import numpy as np
import pytest

from hardware.camera_source import (
    CaptureSource,
    EndOfStream,
    ImageFolderSource,
    SimCameraSource,
    SourceError,
    VideoFileSource,
    encode_sim_frame,
    gstreamer_available,
    open_gstreamer,
    open_replay,
    open_v4l2,
)


def image(i: int, h: int = 48, w: int = 64) -> np.ndarray:
    img = np.zeros((h, w, 3), np.uint8)
    img[:, :, 0] = 10 * i
    img[:, :, 2] = 255 - 10 * i
    return img


class FakeCapture:
    """A cv2.VideoCapture stand-in delivering ``n`` frames at ``fps``, then blocking (a stalled camera)."""

    def __init__(self, n: int, fps: float = 100.0) -> None:
        self.n, self.period, self.i = n, 1.0 / fps, 0
        self.released = threading.Event()
        self.stalled_at: float | None = None

    def isOpened(self) -> bool:
        return True

    def read(self):
        if self.i >= self.n:
            if self.stalled_at is None:
                self.stalled_at = time.monotonic()
            self.released.wait()
            return False, None
        time.sleep(self.period)
        self.i += 1
        return True, image(self.i)

    def release(self) -> None:
        self.released.set()


def test_image_folder_in_name_order_then_end(tmp_path):
    for i in (2, 0, 1):
        cv2.imwrite(str(tmp_path / f"frame_{i:03d}.png"), image(i))
    (tmp_path / "notes.txt").write_text("not an image")
    src = ImageFolderSource(tmp_path, fps=10.0)
    frames = [src.read(0.1) for _ in range(3)]
    assert [f.index for f in frames] == [0, 1, 2]
    assert [f.timestamp for f in frames] == pytest.approx([0.0, 0.1, 0.2])
    assert [int(f.image[0, 0, 0]) for f in frames] == [0, 10, 20]
    with pytest.raises(EndOfStream):
        src.read(0.1)


def test_video_file_replay(tmp_path):
    path = tmp_path / "v.avi"
    w = cv2.VideoWriter(str(path), cv2.VideoWriter_fourcc(*"FFV1"), 20.0, (64, 48))
    for i in range(4):
        w.write(image(i))
    w.release()
    src = open_replay(path)
    assert isinstance(src, VideoFileSource) and src.fps == pytest.approx(20.0)
    frames = []
    with pytest.raises(EndOfStream):
        while True:
            frames.append(src.read(0.1))
    assert len(frames) == 4 and frames[3].timestamp == pytest.approx(0.15)
    assert np.array_equal(frames[2].image, image(2))  # FFV1 is lossless
    src.close()


def test_capture_source_reports_stall_as_none():
    cap = FakeCapture(3)
    src = CaptureSource(cap, "fake")
    got = []
    while True:
        f = src.read(0.1)
        if f is None:
            break
        got.append(f)
    assert 1 <= len(got) <= 3  # the mailbox keeps only the newest frame
    assert got[-1].index == 2 and cap.stalled_at is not None
    src.close()
    assert cap.released.is_set()


def test_capture_source_without_first_frame_refused():
    with pytest.raises(SourceError, match="no frame within"):
        CaptureSource(FakeCapture(0), "fake", open_timeout=0.1)


def test_unopenable_sources_name_themselves(tmp_path):
    with pytest.raises(SourceError, match="/dev/video99"):
        open_v4l2("/dev/video99")
    with pytest.raises(SourceError, match="appsink"):
        open_gstreamer("videotestsrc ! videoconvert")
    if not gstreamer_available():
        with pytest.raises(SourceError, match="without GStreamer"):
            open_gstreamer("videotestsrc ! appsink")
    with pytest.raises(SourceError, match="no such file"):
        VideoFileSource(tmp_path / "missing.avi")
    (tmp_path / "junk.avi").write_bytes(b"not a video")
    with pytest.raises(SourceError, match="junk.avi"):
        VideoFileSource(tmp_path / "junk.avi")
    with pytest.raises(SourceError, match="has no"):
        ImageFolderSource(tmp_path)
    with pytest.raises(SourceError, match="cannot replay"):
        open_replay(tmp_path / "nothing")
    with pytest.raises(SourceError, match="simulator camera"):
        SimCameraSource(_free_port(), connect_timeout=0.5)


def _free_port() -> int:
    s = socket.socket()
    s.bind(("127.0.0.1", 0))
    port = s.getsockname()[1]
    s.close()
    return port


def test_sim_camera_stream_round_trip():
    server = socket.socket()
    server.bind(("127.0.0.1", 0))
    server.listen(1)

    def serve():
        conn, _ = server.accept()
        conn.sendall(encode_sim_frame(image(5), 1.25, 7))
        time.sleep(0.3)
        conn.close()

    t = threading.Thread(target=serve)
    t.start()
    src = SimCameraSource(server.getsockname()[1])
    f = src.read(2.0)
    assert f is not None and f.timestamp == 1.25 and np.array_equal(f.image, image(5))
    with pytest.raises(EndOfStream):
        src.read(2.0)  # the peer closed the stream
    src.close()
    t.join()
    server.close()
