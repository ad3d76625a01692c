#!/usr/bin/env python
"""Draw the field-line percept's points on a dozen real onboard frames of the SSL dataset.

The frames are ``../shared/ssl-dataset/train/images`` (224x224 JPEGs, read in place, never copied). Their
camera is unknown: the percept runs with a plausible camera scaled to 224x224 (``--fx`` px focal length,
``--height`` m above the floor, ``--pitch`` deg down; the default puts the horizon near the top of the
image so every row that could be carpet is scanned), with the line width range widened for real tape
lines (``--line-width``), denser scanlines for the small frames and ``--green-margin`` 0 (the real carpet
is greyish green). As in the pipeline, which masks its detections' boxes, the labelled boxes of each frame
(``../labels``, YOLO format) are masked (grey rectangles; ``--no-mask`` to see the points without).
Points are drawn in pixels; their floor positions mean little without the real camera. Writes one image
(``--out``, default docs/images/field_lines_real.png): the frames in a grid, each point a magenta dot,
the frame's name and point count in the corner.

    python scripts/field_lines_figure.py --dataset ../shared/ssl-dataset/train/images
"""

from __future__ import annotations

import argparse
import math
from pathlib import Path

import numpy as np

ROOT = Path(__file__).resolve().parents[1]


def plausible_camera(size: int, fx: float, height: float, pitch_deg: float):
    from perception.camera import CameraModel, CameraMount

    K = np.array([[fx, 0.0, size / 2 - 0.5], [0.0, fx, size / 2 - 0.5], [0.0, 0.0, 1.0]])
    return CameraModel(K=K, width=size, height=size,
                       mount=CameraMount(offset_x=0.0, height=height, pitch=math.radians(pitch_deg), roll=0.0, yaw=0.0))


def label_boxes(image: Path, size: int) -> list[tuple[float, float, float, float]]:
    """The labelled boxes (pixels) of a dataset image, from its YOLO label file (``../labels/NAME.txt``)."""
    path = image.parent.parent / "labels" / (image.stem + ".txt")
    if not path.is_file():
        return []
    out = []
    for line in path.read_text().splitlines():
        parts = line.split()
        if len(parts) == 5:
            _, cx, cy, w, h = (float(v) for v in parts)
            out.append(((cx - w / 2) * size, (cy - h / 2) * size, (cx + w / 2) * size, (cy + h / 2) * size))
    return out


def main(argv: list[str] | None = None) -> Path:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[1])
    ap.add_argument("--dataset", default=str(ROOT.parent / "shared" / "ssl-dataset" / "train" / "images"))
    ap.add_argument("--out", default=str(ROOT / "docs" / "images" / "field_lines_real.png"))
    ap.add_argument("--count", type=int, default=12)
    ap.add_argument("--every", type=int, default=54, help="take every N-th image of the sorted folder")
    ap.add_argument("--fx", type=float, default=200.0)
    ap.add_argument("--height", type=float, default=0.15)
    ap.add_argument("--pitch", type=float, default=25.0)
    ap.add_argument("--line-width", type=float, nargs=2, default=(0.01, 0.08))
    ap.add_argument("--green-margin", type=float, default=0.0,
                    help="G - max(B, R) of the carpet (the real carpet is greyish: 2-6 levels)")
    ap.add_argument("--no-mask", action="store_true",
                    help="do not mask the labelled boxes (the pipeline masks its detections' boxes)")
    ap.add_argument("--scale", type=int, default=2, help="drawing magnification")
    args = ap.parse_args(argv)

    import cv2

    from perception.field_lines import FieldLineConfig, FieldLineDetector

    folder = Path(args.dataset)
    files = sorted(folder.glob("*.jpg"))[:: args.every][: args.count]
    if not files:
        raise SystemExit(f"no .jpg images in {folder}")
    size = 224
    camera = plausible_camera(size, args.fx, args.height, args.pitch)
    cfg = FieldLineConfig(row_step=4, col_step=6, max_range=8.0, line_width=tuple(args.line_width), background_px=31,
                          green_margin=args.green_margin)
    detector = FieldLineDetector(camera, cfg)
    tiles = []
    for f in files:
        img = cv2.imread(str(f), cv2.IMREAD_COLOR)
        if img is None or img.shape[:2] != (size, size):
            raise SystemExit(f"{f}: not a {size}x{size} image")
        boxes = [] if args.no_mask else label_boxes(f, size)
        pts = detector.detect(img, exclude=boxes)
        big = cv2.resize(img, None, fx=args.scale, fy=args.scale, interpolation=cv2.INTER_NEAREST)
        for x0, y0, x1, y1 in boxes:
            k = args.scale
            cv2.rectangle(big, (int(x0 * k), int(y0 * k)), (int(x1 * k), int(y1 * k)), (200, 200, 200), 1)
        for u, v in detector.last_pixels:
            cv2.circle(big, (int(round((u + 0.5) * args.scale - 0.5)), int(round((v + 0.5) * args.scale - 0.5))),
                       2, (255, 0, 255), -1, cv2.LINE_AA)
        cv2.putText(big, f"{f.stem}: {len(pts)}", (4, 16), cv2.FONT_HERSHEY_SIMPLEX, 0.5, (0, 0, 0), 3, cv2.LINE_AA)
        cv2.putText(big, f"{f.stem}: {len(pts)}", (4, 16), cv2.FONT_HERSHEY_SIMPLEX, 0.5, (255, 255, 255), 1, cv2.LINE_AA)
        tiles.append(big)
        print(f"{f.name}: {len(pts)} points")
    while len(tiles) % 4:
        tiles.append(np.zeros_like(tiles[0]))
    grid = np.vstack([np.hstack(tiles[k:k + 4]) for k in range(0, len(tiles), 4)])
    out = Path(args.out)
    out.parent.mkdir(parents=True, exist_ok=True)
    cv2.imwrite(str(out), grid)
    print(f"wrote {out}")
    return out


if __name__ == "__main__":
    main()
