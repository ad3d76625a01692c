"""Episode videos and PNG strips of rendered frames (imageio)."""

from __future__ import annotations

from pathlib import Path
from typing import Sequence

import numpy as np

VIDEO_SUFFIXES = (".mp4", ".gif")


def _check_frames(frames: Sequence[np.ndarray]) -> list[np.ndarray]:
    if len(frames) == 0:
        raise ValueError("no frames to write")
    out = []
    shape = None
    for i, f in enumerate(frames):
        a = np.asarray(f)
        if a.dtype != np.uint8 or a.ndim != 3 or a.shape[2] != 3:
            raise ValueError(f"frame {i} must be an RGB uint8 array (H, W, 3), got {a.dtype} {a.shape}")
        if shape is not None and a.shape != shape:
            raise ValueError(f"frame {i} has shape {a.shape}, the first frame {shape}")
        shape = a.shape
        out.append(a)
    return out


def check_mp4_writer() -> None:
    """Raise ``ValueError`` naming the fix when ``.mp4`` cannot be written (no imageio-ffmpeg)."""
    try:
        import imageio_ffmpeg  # noqa: F401
    except ImportError:
        raise ValueError("writing .mp4 needs the imageio-ffmpeg package (pip install imageio-ffmpeg); "
                         "use --format gif or png") from None


def write_video(frames: Sequence[np.ndarray], path: str | Path, fps: float = 30.0) -> Path:
    """Write RGB frames as ``.mp4`` (needs imageio-ffmpeg) or ``.gif``; returns the path written.

    An ``.mp4`` request without the ffmpeg plugin raises ``ValueError`` naming the fix (``check_mp4_writer``)."""
    import imageio.v2 as imageio

    frames = _check_frames(frames)
    path = Path(path)
    if path.suffix not in VIDEO_SUFFIXES:
        raise ValueError(f"video path must end in one of {VIDEO_SUFFIXES}, got {path}")
    if not (np.isfinite(fps) and fps > 0):
        raise ValueError(f"fps must be positive, got {fps!r}")
    if path.suffix == ".mp4":
        check_mp4_writer()
    path.parent.mkdir(parents=True, exist_ok=True)
    if path.suffix == ".mp4":
        imageio.mimwrite(path, frames, fps=fps, macro_block_size=1)
    else:
        imageio.mimwrite(path, frames, duration=1000.0 / fps, loop=0)
    return path


def png_strip(frames: Sequence[np.ndarray], path: str | Path, count: int = 6, scale: float = 0.5) -> Path:
    """Write ``count`` frames evenly spaced over the episode side by side, resized by ``scale``, as a PNG."""
    import cv2
    import imageio.v2 as imageio

    frames = _check_frames(frames)
    if count < 1 or not (0 < scale <= 4):
        raise ValueError(f"count must be >= 1 and scale in (0, 4], got {count}, {scale}")
    idx = np.unique(np.linspace(0, len(frames) - 1, min(count, len(frames))).round().astype(int))
    h, w = frames[0].shape[:2]
    size = (max(1, round(w * scale)), max(1, round(h * scale)))
    tiles = [cv2.resize(frames[i], size, interpolation=cv2.INTER_AREA) for i in idx]
    gap = np.full((size[1], 4, 3), 255, dtype=np.uint8)
    parts = []
    for i, t in enumerate(tiles):
        if i:
            parts.append(gap)
        parts.append(t)
    path = Path(path)
    path.parent.mkdir(parents=True, exist_ok=True)
    imageio.imwrite(path, np.concatenate(parts, axis=1))
    return path


def side_by_side(left: np.ndarray, right: np.ndarray, gap: int = 4) -> np.ndarray:
    """``left`` and ``right`` (RGB uint8) next to each other at ``left``'s height (``right`` resized, its
    aspect kept), a white ``gap`` pixels wide between them."""
    import cv2

    left, right = _check_frames([left])[0], _check_frames([right])[0]
    h = left.shape[0]
    if right.shape[0] != h:
        w = max(1, round(right.shape[1] * h / right.shape[0]))
        right = cv2.resize(right, (w, h), interpolation=cv2.INTER_AREA)
    parts = [left, np.full((h, gap, 3), 255, dtype=np.uint8), right] if gap > 0 else [left, right]
    return np.concatenate(parts, axis=1)


__all__ = ["write_video", "png_strip", "side_by_side"]
