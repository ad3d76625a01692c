"""The paper's ground-point linear regression: per object class, a detection box
(xmin, ymin, xmax, ymax, pixels) -> the pixel (u, v) where the object touches the floor.

``(u, v) = [xmin, ymin, xmax, ymax, 1] @ W`` with ``W`` of shape (5, 2), fitted by least squares.
Held-out (k-fold, leave-one-out by default) residuals say how well the map predicts unseen boxes.
The weights are stored next to the camera calibration as JSON (or OpenCV YAML) and validated on load.
"""

from __future__ import annotations

import csv
import json
import math
from dataclasses import dataclass, field
from pathlib import Path
from typing import Callable, Mapping, Sequence

import numpy as np

from perception.csv_rows import csv_number
from perception.percept import ObjectClass

FORMAT = "ssl-blackout ground regression"
VERSION = 1
N_FEATURES = 5
MIN_ROWS = 6
AUTO_BAND_EDGES_M = (1.0,)  # method="auto" chooses per band: [0, 1) m and [1, inf) m from the camera
BAND_METHODS = ("regression", "geometric")


class RegressionFileError(ValueError):
    """A ground-regression file that cannot be used; the message names the problem."""


def parse_label(text: str | int) -> ObjectClass:
    """``ball`` / ``robot`` / ``goal`` (any case) or the dataset class index -> ObjectClass."""
    t = str(text).strip()
    if t.lstrip("-").isdigit():
        try:
            return ObjectClass(int(t))
        except ValueError:
            pass
    try:
        return ObjectClass[t.upper()]
    except KeyError:
        raise ValueError(f"unknown object label {text!r}; use one of {[c.name.lower() for c in ObjectClass]}") from None


def class_name(cls: ObjectClass) -> str:
    return ObjectClass(cls).name.lower()


def _design(boxes: np.ndarray) -> np.ndarray:
    b = np.asarray(boxes, dtype=float).reshape(-1, 4)
    return np.concatenate([b, np.ones((b.shape[0], 1))], axis=1)


def fit_linear(boxes: np.ndarray, contacts: np.ndarray) -> np.ndarray:
    """Least-squares weights (5, 2) mapping boxes (n, 4) to contact pixels (n, 2), with an intercept.

    Features are centred and scaled before solving so that the intercept is well conditioned."""
    b = np.asarray(boxes, dtype=float).reshape(-1, 4)
    c = np.asarray(contacts, dtype=float).reshape(-1, 2)
    if b.shape[0] != c.shape[0]:
        raise ValueError(f"boxes ({b.shape[0]}) and contact pixels ({c.shape[0]}) differ in number")
    if b.shape[0] < N_FEATURES:
        raise ValueError(f"a ground regression needs at least {N_FEATURES} rows, got {b.shape[0]}")
    if not (np.all(np.isfinite(b)) and np.all(np.isfinite(c))):
        raise ValueError("boxes and contact pixels must be finite")
    mean = b.mean(axis=0)
    scale = np.where(b.std(axis=0) > 1e-9, b.std(axis=0), 1.0)
    z = (b - mean) / scale
    a = np.concatenate([z, np.ones((z.shape[0], 1))], axis=1)
    wz, *_ = np.linalg.lstsq(a, c, rcond=None)
    w = np.empty((N_FEATURES, 2))
    w[:4] = wz[:4] / scale[:, None]
    w[4] = wz[4] - (mean / scale) @ wz[:4]
    return w


def fold_indices(n: int, folds: int | None) -> list[np.ndarray]:
    """Held-out index sets: leave-one-out for ``folds`` None (or >= n), else ``folds`` interleaved folds
    (row i in fold i % folds), deterministic so the same CSV always gives the same numbers."""
    if n < 2:
        raise ValueError(f"cross-validation needs at least 2 rows, got {n}")
    if folds is None or folds >= n:
        return [np.array([i]) for i in range(n)]
    if folds < 2:
        raise ValueError(f"folds must be >= 2 (or None for leave-one-out), got {folds}")
    return [np.arange(k, n, folds) for k in range(folds)]


def cross_validated_residuals(boxes: np.ndarray, contacts: np.ndarray, folds: int | None = None) -> np.ndarray:
    """Out-of-fold residuals (n, 2) = predicted - true contact pixel, each row predicted by a fit that
    did not see it."""
    b = np.asarray(boxes, dtype=float).reshape(-1, 4)
    c = np.asarray(contacts, dtype=float).reshape(-1, 2)
    n = b.shape[0]
    res = np.empty((n, 2))
    for test in fold_indices(n, folds):
        train = np.setdiff1d(np.arange(n), test)
        if train.size < MIN_ROWS - 1:
            raise ValueError(f"a training fold holds {train.size} rows; the regression needs {MIN_ROWS - 1}")
        w = fit_linear(b[train], c[train])
        res[test] = _design(b[test]) @ w - c[test]
    return res


@dataclass(frozen=True)
class ClassFit:
    """Weights (5, 2) for one class plus held-out quality: ``cv_rmse_px`` (RMS of the residual vector
    length), ``cv_cov_px2`` (2x2 residual covariance) and, when a camera was given at fit time,
    ``geometric_rmse_px``: the same figure for the geometric method.

    ``band_edges_m`` / ``band_methods``: the choice ``method="auto"`` makes per distance band (edges
    between bands, metres from the point below the camera; one method per band), from the held-out
    floor errors of both methods on the fitted rows (``band_n``, ``band_regression_mm``,
    ``band_geometric_mm``). Empty when no camera mount was known at fit time."""

    weights: np.ndarray
    n: int
    cv_rmse_px: float = float("nan")
    cv_cov_px2: np.ndarray = field(default_factory=lambda: np.zeros((2, 2)))
    geometric_rmse_px: float = float("nan")
    band_edges_m: tuple[float, ...] = ()
    band_methods: tuple[str, ...] = ()
    band_n: tuple[int, ...] = ()
    band_regression_mm: tuple[float, ...] = ()
    band_geometric_mm: tuple[float, ...] = ()

    def __post_init__(self) -> None:
        w = np.asarray(self.weights, dtype=float)
        if w.shape != (N_FEATURES, 2) or not np.all(np.isfinite(w)):
            raise ValueError(f"ClassFit.weights must be a finite {N_FEATURES}x2 matrix, got shape {w.shape}")
        cov = np.asarray(self.cv_cov_px2, dtype=float)
        if cov.shape != (2, 2) or not np.all(np.isfinite(cov)):
            raise ValueError("ClassFit.cv_cov_px2 must be a finite 2x2 matrix")
        if not (isinstance(self.n, (int, np.integer)) and self.n >= 0):
            raise ValueError(f"ClassFit.n must be a non-negative integer, got {self.n!r}")
        w.setflags(write=False)
        cov.setflags(write=False)
        object.__setattr__(self, "weights", w)
        object.__setattr__(self, "cv_cov_px2", cov)
        object.__setattr__(self, "n", int(self.n))
        object.__setattr__(self, "cv_rmse_px", float(self.cv_rmse_px))
        object.__setattr__(self, "geometric_rmse_px", float(self.geometric_rmse_px))
        edges = tuple(float(e) for e in self.band_edges_m)
        methods = tuple(str(m) for m in self.band_methods)
        if methods or edges:
            if len(methods) != len(edges) + 1:
                raise ValueError(f"ClassFit needs one band method per band ({len(edges) + 1}), got {len(methods)}")
            if any(m not in BAND_METHODS for m in methods):
                raise ValueError(f"ClassFit.band_methods must each be one of {BAND_METHODS}, got {methods}")
            if any(not (math.isfinite(e) and e > 0) for e in edges) or any(b <= a for a, b in zip(edges, edges[1:])):
                raise ValueError(f"ClassFit.band_edges_m must be increasing positive distances, got {edges}")
        for name in ("band_n", "band_regression_mm", "band_geometric_mm"):
            v = tuple(getattr(self, name))
            if v and len(v) != len(methods):
                raise ValueError(f"ClassFit.{name} needs one value per band ({len(methods)}), got {len(v)}")
            object.__setattr__(self, name, tuple(int(x) for x in v) if name == "band_n" else tuple(float(x) for x in v))
        object.__setattr__(self, "band_edges_m", edges)
        object.__setattr__(self, "band_methods", methods)

    def method_at(self, distance_m: float) -> str | None:
        """The method ``auto`` uses at ``distance_m`` from the camera; None without a per-band choice."""
        if not self.band_methods:
            return None
        return self.band_methods[int(np.searchsorted(self.band_edges_m, distance_m, side="right"))]

    def predict(self, boxes: np.ndarray) -> np.ndarray:
        """Boxes (..., 4) -> contact pixels (..., 2)."""
        b = np.asarray(boxes, dtype=float)
        return (_design(b) @ self.weights).reshape(b.shape[:-1] + (2,))

    @property
    def box_jacobian(self) -> np.ndarray:
        """d(u, v) / d(xmin, ymin, xmax, ymax), shape (2, 4)."""
        return self.weights[:4].T.copy()


@dataclass(frozen=True)
class GroundRegression:
    """Per-class ground-point regressions for images of ``image_width`` x ``image_height`` pixels."""

    fits: Mapping[ObjectClass, ClassFit]
    image_width: int
    image_height: int

    def __post_init__(self) -> None:
        if not (isinstance(self.image_width, (int, np.integer)) and isinstance(self.image_height, (int, np.integer))):
            raise ValueError("GroundRegression image size must be integers")
        if self.image_width <= 0 or self.image_height <= 0:
            raise ValueError("GroundRegression image size must be positive")
        object.__setattr__(self, "fits", {ObjectClass(k): v for k, v in dict(self.fits).items()})

    def has(self, cls: ObjectClass) -> bool:
        return ObjectClass(cls) in self.fits

    def predict(self, cls: ObjectClass, box: Sequence[float] | np.ndarray) -> np.ndarray:
        """Contact pixel(s) for box(es) of class ``cls``; KeyError naming the class when it has no fit."""
        cls = ObjectClass(cls)
        if cls not in self.fits:
            raise KeyError(f"no ground regression for class '{class_name(cls)}'")
        return self.fits[cls].predict(np.asarray(box, dtype=float))

    def summary(self) -> str:
        lines = []
        for cls, f in sorted(self.fits.items()):
            geo = "" if math.isnan(f.geometric_rmse_px) else f", geometric method {f.geometric_rmse_px:.2f} px"
            lines.append(f"{class_name(cls)}: n={f.n}, held-out residual {f.cv_rmse_px:.2f} px RMS{geo}")
            edges = (0.0, *f.band_edges_m, math.inf)
            for k, method in enumerate(f.band_methods):
                lines.append(
                    f"  auto in [{edges[k]:g}, {edges[k + 1]:g}) m: {method} (n={f.band_n[k]}, floor RMSE "
                    f"regression {_mm(f.band_regression_mm[k])}, geometric {_mm(f.band_geometric_mm[k])})"
                )
        return "\n".join(lines)

    # --- files -------------------------------------------------------------------------------------------
    def save(self, path: str | Path) -> None:
        """Write JSON (``.json``) or OpenCV FileStorage YAML (``.yaml``/``.yml``), complete or not at all
        (written beside ``path``, then renamed); OSError naming the path when it cannot be written."""
        import os

        from perception.camera import ensure_writable

        path = ensure_writable(path)
        tmp = path.with_name(f".{path.name}.tmp{os.getpid()}{path.suffix}")
        try:
            self._write(tmp)
            os.replace(tmp, path)
        finally:
            if tmp.exists():
                tmp.unlink()

    def _write(self, path: Path) -> None:
        if path.suffix.lower() in (".yaml", ".yml"):
            import cv2

            fs = cv2.FileStorage(str(path), cv2.FILE_STORAGE_WRITE)
            if not fs.isOpened():
                raise OSError(f"cannot write {path}")
            try:
                fs.write("format", FORMAT)
                fs.write("version", VERSION)
                fs.write("image_width", int(self.image_width))
                fs.write("image_height", int(self.image_height))
                fs.write("classes", ",".join(class_name(c) for c in sorted(self.fits)))
                for cls, f in sorted(self.fits.items()):
                    name = class_name(cls)
                    fs.write(f"{name}_weights", np.asarray(f.weights, dtype=np.float64))
                    fs.write(f"{name}_n", int(f.n))
                    fs.write(f"{name}_cv_rmse_px", float(f.cv_rmse_px))
                    fs.write(f"{name}_cv_cov_px2", np.asarray(f.cv_cov_px2, dtype=np.float64))
                    fs.write(f"{name}_geometric_rmse_px", float(f.geometric_rmse_px))
                    if f.band_methods:
                        fs.write(f"{name}_band_methods", ",".join(f.band_methods))
                        fs.write(f"{name}_band_edges_m", np.asarray(f.band_edges_m, dtype=np.float64).reshape(1, -1))
                        fs.write(f"{name}_band_n", np.asarray(f.band_n, dtype=np.float64).reshape(1, -1))
                        fs.write(f"{name}_band_regression_mm", np.asarray(f.band_regression_mm, dtype=np.float64).reshape(1, -1))
                        fs.write(f"{name}_band_geometric_mm", np.asarray(f.band_geometric_mm, dtype=np.float64).reshape(1, -1))
            finally:
                fs.release()
            return
        doc = {
            "format": FORMAT,
            "version": VERSION,
            "image_width": int(self.image_width),
            "image_height": int(self.image_height),
            "features": ["xmin", "ymin", "xmax", "ymax", "1"],
            "classes": {
                class_name(cls): {
                    "weights": np.asarray(f.weights).tolist(),
                    "n": f.n,
                    "cv_rmse_px": None if math.isnan(f.cv_rmse_px) else f.cv_rmse_px,
                    "cv_cov_px2": np.asarray(f.cv_cov_px2).tolist(),
                    "geometric_rmse_px": None if math.isnan(f.geometric_rmse_px) else f.geometric_rmse_px,
                    **(
                        {
                            "auto_bands": {
                                "edges_m": list(f.band_edges_m),
                                "methods": list(f.band_methods),
                                "n": list(f.band_n),
                                "regression_rmse_mm": [v if math.isfinite(v) else None for v in f.band_regression_mm],
                                "geometric_rmse_mm": [v if math.isfinite(v) else None for v in f.band_geometric_mm],
                            }
                        }
                        if f.band_methods
                        else {}
                    ),
                }
                for cls, f in sorted(self.fits.items())
            },
        }
        path.write_text(json.dumps(doc, indent=2) + "\n")

    @classmethod
    def load(cls, path: str | Path) -> "GroundRegression":
        return load_regression(path)


def _opt_float(value, where: str) -> float:
    if value is None:
        return float("nan")
    if isinstance(value, bool) or not isinstance(value, (int, float)):
        raise RegressionFileError(f"{where} must be a number or null, got {value!r}")
    return float(value)


def load_regression(path: str | Path) -> GroundRegression:
    """Read and validate a file written by ``GroundRegression.save``."""
    path = Path(path)
    if not path.is_file():
        raise RegressionFileError(f"ground regression file {path} does not exist")
    if path.suffix.lower() in (".yaml", ".yml"):
        return _load_yaml(path)
    try:
        doc = json.loads(path.read_text())
    except (json.JSONDecodeError, UnicodeDecodeError) as exc:
        raise RegressionFileError(f"ground regression file {path} is not valid JSON: {exc}") from None
    if not isinstance(doc, dict) or doc.get("format") != FORMAT:
        raise RegressionFileError(f"{path}: not a ground regression file (key 'format' must be {FORMAT!r})")
    if doc.get("version") != VERSION:
        raise RegressionFileError(f"{path}: unsupported version {doc.get('version')!r} (expected {VERSION})")
    for key in ("image_width", "image_height"):
        v = doc.get(key)
        if not isinstance(v, int) or isinstance(v, bool) or v <= 0:
            raise RegressionFileError(f"{path}: key '{key}' must be a positive integer, got {v!r}")
    classes = doc.get("classes")
    if not isinstance(classes, dict) or not classes:
        raise RegressionFileError(f"{path}: key 'classes' must map class names to fits")
    fits = {}
    for name, entry in classes.items():
        where = f"{path}: class '{name}'"
        try:
            c = parse_label(name)
        except ValueError as exc:
            raise RegressionFileError(f"{path}: {exc}") from None
        if not isinstance(entry, dict) or "weights" not in entry:
            raise RegressionFileError(f"{where}: missing key 'weights'")
        try:
            w = np.asarray(entry["weights"], dtype=float)
            cov = np.asarray(entry.get("cv_cov_px2", np.zeros((2, 2))), dtype=float)
        except (TypeError, ValueError):
            raise RegressionFileError(f"{where}: 'weights' and 'cv_cov_px2' must be numeric matrices") from None
        if w.shape != (N_FEATURES, 2):
            raise RegressionFileError(f"{where}: 'weights' has shape {w.shape}, expected ({N_FEATURES}, 2)")
        if not np.all(np.isfinite(w)):
            raise RegressionFileError(f"{where}: 'weights' has non-finite values")
        if cov.shape != (2, 2) or not np.all(np.isfinite(cov)):
            raise RegressionFileError(f"{where}: 'cv_cov_px2' must be a finite 2x2 matrix")
        n = entry.get("n", 0)
        if not isinstance(n, int) or isinstance(n, bool) or n < 0:
            raise RegressionFileError(f"{where}: 'n' must be a non-negative integer")
        bands = entry.get("auto_bands", {})
        if not isinstance(bands, dict):
            raise RegressionFileError(f"{where}: 'auto_bands' must be an object")
        try:
            fits[c] = ClassFit(
                weights=w,
                n=n,
                cv_rmse_px=_opt_float(entry.get("cv_rmse_px"), f"{where}: 'cv_rmse_px'"),
                cv_cov_px2=cov,
                geometric_rmse_px=_opt_float(entry.get("geometric_rmse_px"), f"{where}: 'geometric_rmse_px'"),
                band_edges_m=tuple(bands.get("edges_m", ())),
                band_methods=tuple(bands.get("methods", ())),
                band_n=tuple(bands.get("n", ())),
                band_regression_mm=tuple(_opt_float(v, f"{where}: 'auto_bands'") for v in bands.get("regression_rmse_mm", ())),
                band_geometric_mm=tuple(_opt_float(v, f"{where}: 'auto_bands'") for v in bands.get("geometric_rmse_mm", ())),
            )
        except RegressionFileError:
            raise
        except (TypeError, ValueError) as exc:
            raise RegressionFileError(f"{where}: {exc}") from None
    return GroundRegression(fits=fits, image_width=doc["image_width"], image_height=doc["image_height"])


def _load_yaml(path: Path) -> GroundRegression:
    import cv2

    try:
        fs = cv2.FileStorage(str(path), cv2.FILE_STORAGE_READ)
    except cv2.error as exc:
        raise RegressionFileError(f"ground regression file {path} is not valid OpenCV YAML: {exc}") from None
    if not fs.isOpened():
        raise RegressionFileError(f"ground regression file {path} cannot be opened as OpenCV FileStorage")
    try:
        if fs.getNode("format").string() != FORMAT:
            raise RegressionFileError(f"{path}: not a ground regression file (key 'format' must be {FORMAT!r})")

        def integer(key: str) -> int:
            node = fs.getNode(key)
            if node.empty() or not node.isInt() or node.real() <= 0:
                raise RegressionFileError(f"{path}: key '{key}' must be a positive integer")
            return int(node.real())

        w_img, h_img = integer("image_width"), integer("image_height")
        names = [n for n in fs.getNode("classes").string().split(",") if n]
        if not names:
            raise RegressionFileError(f"{path}: key 'classes' lists no classes")
        fits = {}
        for name in names:
            try:
                c = parse_label(name)
            except ValueError as exc:
                raise RegressionFileError(f"{path}: {exc}") from None
            node = fs.getNode(f"{name}_weights")
            w = None if node.empty() else node.mat()
            if w is None or np.asarray(w).shape != (N_FEATURES, 2) or not np.all(np.isfinite(w)):
                raise RegressionFileError(f"{path}: key '{name}_weights' must be a finite {N_FEATURES}x2 matrix")
            cov_node = fs.getNode(f"{name}_cv_cov_px2")
            cov = np.zeros((2, 2)) if cov_node.empty() else cov_node.mat()
            if cov is None or np.asarray(cov).shape != (2, 2):
                raise RegressionFileError(f"{path}: key '{name}_cv_cov_px2' must be a 2x2 matrix")
            n_node = fs.getNode(f"{name}_n")

            def row(key: str) -> tuple[float, ...]:
                node = fs.getNode(f"{name}_{key}")
                m = None if node.empty() else node.mat()
                return () if m is None else tuple(np.asarray(m, dtype=float).reshape(-1))

            methods_node = fs.getNode(f"{name}_band_methods")
            try:
                fits[c] = ClassFit(
                    weights=np.asarray(w, dtype=float),
                    n=0 if n_node.empty() else int(n_node.real()),
                    cv_rmse_px=fs.getNode(f"{name}_cv_rmse_px").real(),
                    cv_cov_px2=np.asarray(cov, dtype=float),
                    geometric_rmse_px=fs.getNode(f"{name}_geometric_rmse_px").real(),
                    band_edges_m=row("band_edges_m"),
                    band_methods=() if methods_node.empty() else tuple(m for m in methods_node.string().split(",") if m),
                    band_n=row("band_n"),
                    band_regression_mm=row("band_regression_mm"),
                    band_geometric_mm=row("band_geometric_mm"),
                )
            except ValueError as exc:
                raise RegressionFileError(f"{path}: class '{name}': {exc}") from None
        return GroundRegression(fits=fits, image_width=w_img, image_height=h_img)
    finally:
        fs.release()


def default_regression_path(camera_path: str | Path) -> Path:
    """Where the regression lives next to a camera YAML: ``camera.yaml`` -> ``camera_ground.json``."""
    p = Path(camera_path)
    return p.with_name(p.stem + "_ground.json")


# ---------------------------------------------------------------------------------------------------------
# Samples
# ---------------------------------------------------------------------------------------------------------


@dataclass(frozen=True)
class Sample:
    """One placed object: class, detector box (px), marked floor pixel (px; None if not marked) and the
    true floor position (x forward, y left, metres, camera-ground frame; None if not given)."""

    cls: ObjectClass
    box: tuple[float, float, float, float]
    ground: tuple[float, float] | None = None
    xy: tuple[float, float] | None = None


def read_samples(path: str | Path, require_xy: bool = False, require_ground: bool = False) -> list[Sample]:
    """Read a samples CSV: ``label, xmin, ymin, xmax, ymax, ground_u, ground_v, x, y`` (the last four may
    be empty on a row; ``x, y`` may be absent as columns). Raises ValueError naming file, line and column."""
    path = Path(path)
    if not path.is_file():
        raise FileNotFoundError(f"samples file {path} does not exist")
    needed = ["label", "xmin", "ymin", "xmax", "ymax"]
    if require_ground:
        needed += ["ground_u", "ground_v"]
    if require_xy:
        needed += ["x", "y"]
    out: list[Sample] = []
    with path.open(newline="") as fh:
        reader = csv.DictReader(fh)
        cols = [(c or "").strip().lower() for c in (reader.fieldnames or [])]
        missing = [c for c in needed if c not in cols]
        if missing:
            raise ValueError(f"{path}: missing column(s) {', '.join(missing)}; found {cols}")
        for line, raw in enumerate(reader, start=2):
            row = {(k or "").strip().lower(): (v or "").strip() for k, v in raw.items() if k is not None}
            if not any(row.values()):
                continue

            def num(key: str) -> float:
                return csv_number(row, key, path, line)

            def pair(a: str, b: str, required: bool) -> tuple[float, float] | None:
                ta, tb = row.get(a, ""), row.get(b, "")
                if not ta and not tb:
                    if required:
                        raise ValueError(f"{path}:{line}: columns '{a}' and '{b}' are empty")
                    return None
                if not ta or not tb:
                    raise ValueError(f"{path}:{line}: give both '{a}' and '{b}' or neither")
                return (num(a), num(b))

            try:
                cls = parse_label(row.get("label", ""))
            except ValueError as exc:
                raise ValueError(f"{path}:{line}: {exc}") from None
            box = tuple(num(k) for k in ("xmin", "ymin", "xmax", "ymax"))
            if box[2] < box[0] or box[3] < box[1]:
                raise ValueError(f"{path}:{line}: box needs xmax >= xmin and ymax >= ymin, got {box}")
            out.append(
                Sample(cls, box, pair("ground_u", "ground_v", require_ground), pair("x", "y", require_xy))
            )
    if not out:
        raise ValueError(f"{path}: no sample rows")
    return out


def fit_ground_regression(
    samples: Sequence[Sample],
    image_size: tuple[int, int],
    folds: int | None = None,
    geometric_contact: Callable[[ObjectClass, np.ndarray], np.ndarray] | None = None,
    floor: Callable[[np.ndarray], np.ndarray] | None = None,
    band_edges_m: Sequence[float] = AUTO_BAND_EDGES_M,
) -> GroundRegression:
    """Fit one regression per class present among ``samples`` that have a marked ground pixel.

    ``geometric_contact(cls, boxes (n, 4)) -> pixels (n, 2)``, when given, is the geometric method's
    contact pixel; its RMS residual is stored beside the regression's held-out residual.
    ``floor(pixels (n, 2)) -> (n, 2)``, when given too, back-projects floor pixels to floor positions
    relative to the point below the camera (m). Then, per distance band (``band_edges_m``; a row's
    distance is that of its geometric estimate, as at run time), the floor errors of the regression's
    held-out contact pixels and of the geometric ones against the marked pixels decide which method
    ``auto`` uses there: the regression if its squared errors are smaller by more than one standard
    error of the paired difference, else the geometric method (the class-wide rule for a band
    without rows).
    Classes with fewer than ``MIN_ROWS`` marked rows raise ValueError.
    """
    by_class: dict[ObjectClass, list[Sample]] = {}
    for s in samples:
        if s.ground is not None:
            by_class.setdefault(s.cls, []).append(s)
    if not by_class:
        raise ValueError("no samples with a marked ground pixel (ground_u, ground_v) to fit a regression on")
    fits = {}
    for cls, rows in sorted(by_class.items()):
        if len(rows) < MIN_ROWS:
            raise ValueError(
                f"class '{class_name(cls)}' has {len(rows)} rows with a marked ground pixel; the regression needs {MIN_ROWS}"
            )
        boxes = np.array([s.box for s in rows], dtype=float)
        contacts = np.array([s.ground for s in rows], dtype=float)
        res = cross_validated_residuals(boxes, contacts, folds)
        geo = float("nan")
        bands: dict = {}
        if geometric_contact is not None:
            geo_px = np.asarray(geometric_contact(cls, boxes), dtype=float)
            g = geo_px - contacts
            ok = np.all(np.isfinite(g), axis=1)
            if np.any(ok):
                geo = float(np.sqrt(np.mean(np.sum(g[ok] ** 2, axis=1))))
            if floor is not None:
                bands = _band_choice(floor, geo_px, contacts + res, contacts, tuple(band_edges_m))
        fits[cls] = ClassFit(
            weights=fit_linear(boxes, contacts),
            n=len(rows),
            cv_rmse_px=float(np.sqrt(np.mean(np.sum(res**2, axis=1)))),
            cv_cov_px2=np.cov(res.T, bias=True) if len(rows) > 1 else np.zeros((2, 2)),
            geometric_rmse_px=geo,
            **bands,
        )
    return GroundRegression(fits=fits, image_width=int(image_size[0]), image_height=int(image_size[1]))


def _band_choice(floor, geo_px: np.ndarray, reg_px: np.ndarray, marked_px: np.ndarray, edges: tuple[float, ...]) -> dict:
    """ClassFit's per-band fields from the geometric and the held-out regression contact pixels."""
    ref = np.asarray(floor(marked_px), dtype=float)
    geo_xy = np.asarray(floor(geo_px), dtype=float)
    reg_xy = np.asarray(floor(reg_px), dtype=float)
    dist = np.hypot(geo_xy[:, 0], geo_xy[:, 1])
    dist = np.where(np.isfinite(dist), dist, np.hypot(reg_xy[:, 0], reg_xy[:, 1]))
    band = np.searchsorted(np.asarray(edges), np.nan_to_num(dist, nan=np.inf), side="right")

    def rmse_mm(xy: np.ndarray, rows: np.ndarray) -> float:
        if not np.any(rows):
            return float("nan")
        e = np.sum((xy[rows] - ref[rows]) ** 2, axis=1)
        e = np.where(np.isfinite(e), e, np.inf)  # a row a method cannot place counts against it
        return float(np.sqrt(np.mean(e)) * 1000)

    everything = np.ones(len(ref), dtype=bool)
    overall = _better(reg_xy, geo_xy, ref, everything)
    methods, n, reg_mm, geo_mm = [], [], [], []
    for k in range(len(edges) + 1):
        rows = band == k
        methods.append(_better(reg_xy, geo_xy, ref, rows) if np.any(rows) else overall)
        n.append(int(np.sum(rows)))
        reg_mm.append(rmse_mm(reg_xy, rows))
        geo_mm.append(rmse_mm(geo_xy, rows))
    return {
        "band_edges_m": edges,
        "band_methods": tuple(methods),
        "band_n": tuple(n),
        "band_regression_mm": tuple(reg_mm),
        "band_geometric_mm": tuple(geo_mm),
    }


def _better(reg_xy: np.ndarray, geo_xy: np.ndarray, ref: np.ndarray, rows: np.ndarray) -> str:
    """The regression where its squared floor errors are smaller than the geometric method's by more
    than one standard error of the paired difference; otherwise the geometric method, which fits
    nothing (the one-standard-error rule: a choice between near-equal methods is noise)."""
    e_reg = np.sum((reg_xy[rows] - ref[rows]) ** 2, axis=1)
    e_geo = np.sum((geo_xy[rows] - ref[rows]) ** 2, axis=1)
    if not np.all(np.isfinite(e_reg)):
        return "geometric" if np.all(np.isfinite(e_geo)) else "regression"
    if not np.all(np.isfinite(e_geo)):
        return "regression"
    d = e_reg - e_geo
    se = float(np.std(d, ddof=1) / math.sqrt(d.size)) if d.size > 1 else 0.0
    return "regression" if float(np.mean(d)) + se < 0 else "geometric"


def _mm(v: float) -> str:
    return "n/a" if math.isnan(v) else ("inf" if math.isinf(v) else f"{v:.2f} mm")


__all__ = [
    "ClassFit",
    "GroundRegression",
    "RegressionFileError",
    "Sample",
    "cross_validated_residuals",
    "default_regression_path",
    "fit_ground_regression",
    "fit_linear",
    "fold_indices",
    "load_regression",
    "parse_label",
    "read_samples",
]
