"""Out-of-sample evaluation of ground localisation on placed objects (the paper's experiment, done honestly).

Input: samples (``perception.ground_regression.read_samples``): per placed object the detector box,
the marked floor pixel of the landmark it stood on (optional), and the landmark's true floor position
in the camera-ground frame (origin on the floor below the camera, x forward, y left, metres).

For every fold (leave-one-out by default) the camera pose (when fitted: PnP on the training rows'
marked pixels) and the ground regression are fitted on the training rows only, and the held-out rows
are localised with them. Every reported error is a held-out error.
"""

from __future__ import annotations

import math
from dataclasses import dataclass, field, replace
from typing import Sequence

import numpy as np

from perception.calibration import CalibrationError, Correspondence, solve_extrinsics
from perception.camera import CameraModel
from perception.detection import Detection
from perception.ground_regression import (
    MIN_ROWS,
    Sample,
    class_name,
    fit_ground_regression,
    fold_indices,
)
from perception.localization import METHODS, GroundLocalizer, PixelNoise
from perception.percept import ObjectClass

DEFAULT_BANDS = (0.0, 1.0, 1.5, 2.0, math.inf)


@dataclass(frozen=True)
class EvalConfig:
    """``folds``: None = leave-one-out; ``fit_pose``: fit the mount by PnP per fold instead of using the
    camera's; ``method``: localisation method; ``near_m``: the "near" subset (true distance below it);
    ``bands``: increasing distance band edges (m)."""

    folds: int | None = None
    fit_pose: bool = False
    method: str = "auto"
    near_m: float = 1.0
    bands: tuple[float, ...] = DEFAULT_BANDS
    noise: PixelNoise = PixelNoise()

    def __post_init__(self) -> None:
        if self.folds is not None and (not isinstance(self.folds, int) or self.folds < 2):
            raise ValueError(f"folds must be an integer >= 2 or None (leave-one-out), got {self.folds!r}")
        if self.method not in METHODS:
            raise ValueError(f"method must be one of {METHODS}, got {self.method!r}")
        if not (math.isfinite(self.near_m) and self.near_m > 0):
            raise ValueError(f"near_m must be a positive distance, got {self.near_m}")
        b = tuple(float(x) for x in self.bands)
        if len(b) < 2 or any(b1 <= b0 for b0, b1 in zip(b, b[1:])) or b[0] < 0:
            raise ValueError(f"bands must be >= 2 increasing non-negative edges, got {self.bands}")
        object.__setattr__(self, "bands", b)


@dataclass(frozen=True)
class EvalRow:
    """One held-out row: the sample, its estimate (None when it could not be placed), the method used
    and the fold it was held out in."""

    sample: Sample
    estimate: tuple[float, float] | None
    method: str
    fold: int

    @property
    def truth(self) -> np.ndarray:
        return np.asarray(self.sample.xy, dtype=float)

    @property
    def distance(self) -> float:
        return float(np.hypot(*self.truth))

    @property
    def error(self) -> np.ndarray | None:
        return None if self.estimate is None else np.asarray(self.estimate) - self.truth


@dataclass(frozen=True)
class EvalReport:
    rows: tuple[EvalRow, ...]
    config: EvalConfig
    pose_source: str
    mounts: tuple = field(default=())

    # --- figures ------------------------------------------------------------------------------------------
    def _rmse_mm(self, rows: Sequence[EvalRow]) -> float:
        errs = [r.error for r in rows if r.error is not None]
        if not errs:
            return float("nan")
        e = np.asarray(errs)
        return float(np.sqrt(np.mean(np.sum(e**2, axis=1))) * 1000)

    @property
    def placed(self) -> list[EvalRow]:
        return [r for r in self.rows if r.estimate is not None]

    @property
    def near(self) -> list[EvalRow]:
        return [r for r in self.rows if r.distance < self.config.near_m]

    def bands(self) -> list[dict]:
        out = []
        edges = self.config.bands
        for lo, hi in zip(edges, edges[1:]):
            rows = [r for r in self.rows if lo <= r.distance < hi]
            out.append({"lo_m": lo, "hi_m": None if math.isinf(hi) else hi, "n": len(rows), "rmse_mm": self._rmse_mm(rows)})
        return out

    def table(self) -> dict:
        """Table-3-style: mean and std of the x, y (mm) and bearing (deg) errors over the near rows."""
        rows = [r for r in self.near if r.estimate is not None]
        if not rows:
            return {"n": 0}
        e = np.array([r.error for r in rows]) * 1000
        b = np.array([_wrap(math.atan2(r.estimate[1], r.estimate[0]) - math.atan2(r.truth[1], r.truth[0])) for r in rows])
        b = np.degrees(b)
        return {
            "n": len(rows),
            "x_mean_mm": float(e[:, 0].mean()),
            "x_std_mm": float(e[:, 0].std()),
            "y_mean_mm": float(e[:, 1].mean()),
            "y_std_mm": float(e[:, 1].std()),
            "bearing_mean_deg": float(b.mean()),
            "bearing_std_deg": float(b.std()),
        }

    def to_dict(self) -> dict:
        near = self.near
        by_class = {}
        for cls in sorted({r.sample.cls for r in self.rows}):
            rows = [r for r in self.rows if r.sample.cls == cls]
            by_class[class_name(cls)] = {"n": len(rows), "rmse_mm": _nan_none(self._rmse_mm(rows))}
        methods = sorted({r.method for r in self.rows})
        return {
            "n": len(self.rows),
            "n_placed": len(self.placed),
            "n_near": len(near),
            "near_m": self.config.near_m,
            "rmse_all_mm": _nan_none(self._rmse_mm(self.rows)),
            "rmse_near_mm": _nan_none(self._rmse_mm(near)),
            "bands": [{**b, "rmse_mm": _nan_none(b["rmse_mm"])} for b in self.bands()],
            "by_class": by_class,
            "table_near": {k: _nan_none(v) for k, v in self.table().items()},
            "folds": "leave-one-out" if self.config.folds is None else self.config.folds,
            "pose": self.pose_source,
            "method": self.config.method,
            "methods_used": methods,
            "rows": [
                {
                    "label": class_name(r.sample.cls),
                    "x": r.sample.xy[0],
                    "y": r.sample.xy[1],
                    "x_est": None if r.estimate is None else r.estimate[0],
                    "y_est": None if r.estimate is None else r.estimate[1],
                    "method": r.method,
                    "fold": r.fold,
                }
                for r in self.rows
            ],
        }

    def format_text(self) -> str:
        d = self.to_dict()
        lines = [
            f"{d['n']} rows ({d['n_placed']} placed), folds: {d['folds']}, pose: {d['pose']}, "
            f"method: {d['method']} (used: {', '.join(d['methods_used'])})",
            f"RMSE all: {_fmt(d['rmse_all_mm'])} mm   near (< {self.config.near_m:g} m, n={d['n_near']}): "
            f"{_fmt(d['rmse_near_mm'])} mm",
            "by distance band:",
        ]
        for b in d["bands"]:
            hi = "inf" if b["hi_m"] is None else f"{b['hi_m']:g}"
            lines.append(f"  [{b['lo_m']:g}, {hi}) m: n={b['n']:3d}  RMSE {_fmt(b['rmse_mm'])} mm")
        lines.append(f"nearest rows (< {self.config.near_m:g} m), held-out estimates, x forward / y left:")
        lines.append("   truth x, y (mm), bearing (deg)    |   estimate x, y (mm), bearing (deg)")
        for r in sorted(self.near, key=lambda r: r.distance):
            t = r.truth * 1000
            tb = math.degrees(math.atan2(t[1], t[0]))
            if r.estimate is None:
                lines.append(f"  {t[0]:8.1f} {t[1]:8.1f} {tb:7.2f}        |   not placed")
                continue
            e = np.asarray(r.estimate) * 1000
            lines.append(f"  {t[0]:8.1f} {t[1]:8.1f} {tb:7.2f}        |   {e[0]:8.2f} {e[1]:8.2f} {math.degrees(math.atan2(e[1], e[0])):7.2f}")
        t = d["table_near"]
        if t.get("n"):
            lines.append(
                f"  mean error +- std: x {t['x_mean_mm']:.2f} +- {t['x_std_mm']:.2f} mm, "
                f"y {t['y_mean_mm']:.2f} +- {t['y_std_mm']:.2f} mm, "
                f"bearing {t['bearing_mean_deg']:.2f} +- {t['bearing_std_deg']:.2f} deg"
            )
        return "\n".join(lines)

    def plot(self, path) -> None:
        """Scatter of true vs held-out estimated positions (lateral to the right, forward up, like the
        paper's figure), with dashed circles at the distance band edges."""
        import matplotlib

        matplotlib.use("Agg")
        import matplotlib.pyplot as plt

        fig, ax = plt.subplots(figsize=(6, 6))
        t = np.array([r.truth for r in self.rows])
        ax.scatter(-t[:, 1], t[:, 0], marker="o", facecolors="none", edgecolors="tab:blue", label="ground truth")
        placed = self.placed
        if placed:
            e = np.array([r.estimate for r in placed])
            ax.scatter(-e[:, 1], e[:, 0], marker="x", color="tab:green", label="onboard estimate (held out)")
            for r in placed:
                ax.plot([-r.truth[1], -r.estimate[1]], [r.truth[0], r.estimate[0]], color="tab:green", lw=0.6)
        theta = np.linspace(-math.pi / 2, math.pi / 2, 200)
        for edge in self.config.bands[1:-1]:
            ax.plot(edge * np.sin(theta), edge * np.cos(theta), "k--", lw=0.7)
        ax.scatter([0], [0], marker="^", color="k", label="camera")
        d = self.to_dict()
        ax.set_title(f"RMSE all {_fmt(d['rmse_all_mm'])} mm, near {_fmt(d['rmse_near_mm'])} mm (n={d['n']})")
        ax.set_xlabel("lateral, right (m)")
        ax.set_ylabel("forward (m)")
        ax.set_aspect("equal")
        ax.grid(alpha=0.3)
        ax.legend(loc="lower right", fontsize=8)
        fig.tight_layout()
        fig.savefig(str(path), dpi=120)
        plt.close(fig)


def _wrap(a: float) -> float:
    return (a + math.pi) % (2 * math.pi) - math.pi


def _nan_none(v):
    return None if isinstance(v, float) and math.isnan(v) else v


def _fmt(v) -> str:
    return "n/a" if v is None or (isinstance(v, float) and math.isnan(v)) else f"{v:.2f}"


def fit_pose(camera: CameraModel, samples: Sequence[Sample]) -> CameraModel:
    """The camera with its mount fitted by PnP on the samples' marked pixels <-> true floor points
    (camera-ground frame, so the fitted offsets come out near zero)."""
    cs = [Correspondence(s.ground[0], s.ground[1], (s.xy[0], s.xy[1], 0.0)) for s in samples if s.ground is not None]
    if len(cs) < 4:
        raise CalibrationError(f"fitting the camera pose needs >= 4 training rows with ground_u, ground_v; got {len(cs)}")
    return camera.with_mount(solve_extrinsics(camera, cs).mount)


def camera_ground_camera(camera: CameraModel) -> CameraModel:
    """The camera with its mount offsets zeroed: its robot frame becomes the camera-ground frame."""
    return camera.with_mount(replace(camera.mount, offset_x=0.0, offset_y=0.0))


def evaluate_localization(samples: Sequence[Sample], camera: CameraModel, config: EvalConfig = EvalConfig()) -> EvalReport:
    """Held-out localisation errors; see the module docstring. ``camera`` supplies the intrinsics and,
    unless ``config.fit_pose``, the mounting pose (its offsets are ignored: truth is camera-ground)."""
    samples = list(samples)
    if not samples:
        raise ValueError("no samples to evaluate")
    for i, s in enumerate(samples):
        if s.xy is None:
            raise ValueError(f"sample {i} has no true position (x, y)")
    if config.method == "regression":
        counts: dict[ObjectClass, int] = {}
        for s in samples:
            if s.ground is not None:
                counts[s.cls] = counts.get(s.cls, 0) + 1
        for cls in {s.cls for s in samples}:
            if counts.get(cls, 0) < MIN_ROWS + 1:
                raise ValueError(
                    f"method 'regression' needs >= {MIN_ROWS + 1} rows with ground pixels for class "
                    f"'{class_name(cls)}' (training folds need {MIN_ROWS}); got {counts.get(cls, 0)}"
                )
    base = camera_ground_camera(camera)
    rows: list[EvalRow | None] = [None] * len(samples)
    mounts = []
    n = len(samples)
    for k, test in enumerate(fold_indices(n, config.folds)):
        train = [samples[i] for i in np.setdiff1d(np.arange(n), test)]
        cam = fit_pose(camera, train) if config.fit_pose else base
        mounts.append(cam.mount)
        regression = None
        if config.method != "geometric":
            fittable = _fittable(train)
            if fittable:
                geo = GroundLocalizer(cam, None, "geometric", config.noise)
                regression = fit_ground_regression(
                    fittable,
                    (cam.width, cam.height),
                    folds=config.folds,
                    geometric_contact=geo.contact_pixels,
                    floor=geo.floor_from_camera,
                )
        localizer = GroundLocalizer(cam, regression, config.method if regression is not None else "geometric", config.noise)
        for i in test:
            s = samples[i]
            det = Detection(s.cls, 1.0, s.box)
            loc = localizer.locate_detailed(det)
            est = None if loc is None else (loc.percept.x, loc.percept.y)
            rows[i] = EvalRow(s, est, localizer.method_for(s.cls, s.box) if loc is None else loc.method, k)
    return EvalReport(tuple(rows), config, "pnp per fold" if config.fit_pose else "camera file", tuple(mounts))


def _fittable(train: Sequence[Sample]) -> list[Sample]:
    """Training rows of the classes that have enough marked ground pixels for a regression."""
    counts: dict[ObjectClass, int] = {}
    for s in train:
        if s.ground is not None:
            counts[s.cls] = counts.get(s.cls, 0) + 1
    return [s for s in train if s.ground is not None and counts[s.cls] >= MIN_ROWS]


__all__ = ["EvalConfig", "EvalReport", "EvalRow", "evaluate_localization", "fit_pose", "camera_ground_camera"]
