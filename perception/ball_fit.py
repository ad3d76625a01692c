"""Fit the two-phase ``BallModel`` to a recorded straight ball track (``ssl-blackout calibrate ball``).

The track is a CSV with the columns ``t, x, y`` (seconds, metres; any frame, e.g. SSL-Vision's field
frame in metres or the robot's own camera on the floor) of one kicked ball rolling free along a straight
line. It should start with the ball at rest (a few samples before the kick) or exactly at the kick: the
switch fraction is relative to the kick speed, so the kick time must be in the track. Samples after the
ball has stopped are fine; samples after a bounce are not (the track reverses: refused).

The fit: project the points onto their principal line, then fit the distance along it, s(t), with the
kick time, the start, the kick speed and the three model parameters. For a fixed kick time and switch
time the model is linear in the rest, so a grid over those two gives the start for a Levenberg-Marquardt
refinement of all six (the ball's stop included). Bad tracks get a one-line ``ValueError``.
"""

from __future__ import annotations

import csv
import math
from dataclasses import dataclass
from pathlib import Path

import numpy as np

from perception.ball_model import BallModel, trajectory
from perception.csv_rows import csv_number

MIN_POINTS = 10
MIN_PHASE_POINTS = 4
MIN_TRAVEL = 0.1
"""The ball must travel at least this far (m) along the track."""
MAX_OFFSET = 0.03
"""Largest distance (m) of a point from the track's straight line; beyond it the track counts as curved."""
MAX_REVERSAL = 0.05
"""The ball may seem to move back by at most this much (m, noise) along the track."""


@dataclass(frozen=True)
class BallFit:
    """The fitted model and the fit's figures (SI units)."""

    model: BallModel
    v0: float
    """Kick speed (m/s)."""
    t_kick: float
    """Time of the kick (s, the track's clock)."""
    origin: tuple[float, float]
    """Where the ball was kicked from (x, y, m)."""
    direction: tuple[float, float]
    """Unit vector of the motion."""
    rmse_m: float
    """Root-mean-square distance (m) of the track's points from the fitted model's positions."""
    max_error_m: float
    points: int
    slide_points: int
    roll_points: int
    t: np.ndarray
    along: np.ndarray
    """Distance (m) of each sample along the track from ``origin``."""
    residuals: np.ndarray
    """Distance (m) of each sample from the model's position at its time."""

    def distance(self, t) -> np.ndarray:
        """The fitted model's distance along the track from ``origin`` at times ``t``."""
        return self.model.kicked(self.v0, np.asarray(t, dtype=float) - self.t_kick)[0]

    def to_dict(self) -> dict:
        return {
            **self.model.to_dict(),
            "v0": self.v0,
            "rmse_m": self.rmse_m,
            "max_error_m": self.max_error_m,
            "t_kick": self.t_kick,
            "points": self.points,
            "slide_points": self.slide_points,
            "roll_points": self.roll_points,
        }

    def summary(self) -> str:
        m = self.model
        return (f"a_slide {m.a_slide:.3f} m/s^2, a_roll {m.a_roll:.3f} m/s^2, k_switch {m.k_switch:.3f}, "
                f"kick {self.v0:.3f} m/s at t = {self.t_kick:.3f} s\n"
                f"{self.points} points ({self.slide_points} sliding, {self.roll_points} rolling), "
                f"rmse {self.rmse_m * 1000:.1f} mm, max {self.max_error_m * 1000:.1f} mm")


def read_track(path: "str | Path") -> tuple[np.ndarray, np.ndarray]:
    """Times (n,) and positions (n, 2) from a CSV with the columns t, x, y."""
    path = Path(path)
    if not path.is_file():
        raise FileNotFoundError(f"track file {path} not found")
    with path.open(newline="") as fh:
        reader = csv.DictReader(fh)
        cols = [c.strip() for c in (reader.fieldnames or [])]
        missing = [c for c in ("t", "x", "y") if c not in cols]
        if missing:
            raise ValueError(f"{path}: needs the columns t, x, y (seconds, metres); missing {', '.join(missing)}")
        rows = []
        for line, row in enumerate(reader, start=2):
            row = {(k or "").strip(): v for k, v in row.items()}
            rows.append([csv_number(row, k, path, line) for k in ("t", "x", "y")])
    data = np.array(rows, dtype=float).reshape(-1, 3)
    return data[:, 0], data[:, 1:]


def fit_track(t, xy, where: str = "track", max_offset: float = MAX_OFFSET) -> BallFit:
    """Fit the model to the straight track ``xy`` (n, 2) at times ``t`` (n,)."""
    t = np.asarray(t, dtype=float)
    xy = np.asarray(xy, dtype=float)
    if t.ndim != 1 or xy.shape != (len(t), 2):
        raise ValueError(f"{where}: needs times (n,) and positions (n, 2), got {t.shape} and {xy.shape}")
    n = len(t)
    if n < MIN_POINTS:
        raise ValueError(f"{where}: {n} points; at least {MIN_POINTS} are needed")
    if not (np.all(np.isfinite(t)) and np.all(np.isfinite(xy))):
        bad = int(np.flatnonzero(~(np.isfinite(t) & np.all(np.isfinite(xy), axis=1)))[0])
        raise ValueError(f"{where}: point {bad} is not finite (NaN or infinite)")
    steps = np.diff(t)
    if np.any(steps <= 0):
        bad = int(np.flatnonzero(steps <= 0)[0]) + 1
        raise ValueError(f"{where}: time is not increasing at point {bad} (t = {t[bad]} after {t[bad - 1]})")
    centre = xy.mean(axis=0)
    _, _, vt = np.linalg.svd(xy - centre, full_matrices=False)
    u = vt[0]
    along = (xy - centre) @ u
    if along[-1] < along[0]:
        u, along = -u, -along
    travel = float(along.max() - along.min())
    if travel < MIN_TRAVEL:
        raise ValueError(f"{where}: the ball never moves (it spans {travel * 1000:.0f} mm; at least "
                         f"{MIN_TRAVEL * 1000:.0f} mm needed)")
    offset = np.abs((xy - centre) @ np.array([-u[1], u[0]]))
    if offset.max() > max_offset:
        i = int(offset.argmax())
        raise ValueError(f"{where}: the track is curved, not straight: point {i} lies {offset[i] * 1000:.0f} mm "
                         f"from the line through the points (at most {max_offset * 1000:.0f} mm)")
    back = float(np.max(np.maximum.accumulate(along) - along))
    if back > MAX_REVERSAL:
        raise ValueError(f"{where}: the ball moves back by {back * 1000:.0f} mm along the track (a bounce?); "
                         f"cut the track before it")
    s = along - along[0]
    theta = _refine(t, s, _initial(t, s, where))
    tk, sk, v0, ds, dr, k = theta
    model_s = _distance(theta, t)
    pos = centre + np.outer(along[0] + model_s, u)
    res = np.linalg.norm(xy - pos, axis=1)
    tau = t - tk
    t_switch = (1 - k) * v0 / ds
    slide = int(np.sum((tau > 0) & (tau <= t_switch)))
    stop = t_switch + k * v0 / dr
    roll = int(np.sum((tau > t_switch) & (tau <= stop)))
    if slide < MIN_PHASE_POINTS or roll < MIN_PHASE_POINTS:
        raise ValueError(f"{where}: the fit has {slide} points while sliding and {roll} while rolling; at least "
                         f"{MIN_PHASE_POINTS} of each are needed (a harder kick, a higher frame rate or a longer track)")
    try:
        model = BallModel(a_slide=-float(ds), a_roll=-float(dr), k_switch=float(k))
    except ValueError as exc:
        raise ValueError(f"{where}: the fit gave no valid model ({exc})") from None
    origin = centre + (along[0] + sk) * u
    return BallFit(
        model=model, v0=float(v0), t_kick=float(tk), origin=(float(origin[0]), float(origin[1])),
        direction=(float(u[0]), float(u[1])), rmse_m=float(np.sqrt(np.mean(res**2))), max_error_m=float(res.max()),
        points=n, slide_points=slide, roll_points=roll, t=t, along=s - sk, residuals=res,
    )


def fit_file(path: "str | Path", max_offset: float = MAX_OFFSET) -> BallFit:
    t, xy = read_track(path)
    return fit_track(t, xy, str(path), max_offset)


# --- the fit -------------------------------------------------------------------------------------------
def _distance(theta: np.ndarray, t: np.ndarray) -> np.ndarray:
    tk, sk, v0, ds, dr, k = theta
    return sk + trajectory(t - tk, v0, k * v0, ds, dr)[0]


def _initial(t: np.ndarray, s: np.ndarray, where: str) -> np.ndarray:
    """Grid over the kick time and the switch time; for each pair the distance before the stop is linear in
    (start, v0, ds, dr). Returns the best (tk, sk, v0, ds, dr, k)."""
    n = len(t)
    moved = np.flatnonzero(np.abs(s - s[0]) > max(0.01, 0.02 * (s.max() - s.min())))
    first = int(moved[0]) if len(moved) else 1
    lo = t[max(first - 3, 0)]
    hi = t[min(first, n - 1)]
    best = (math.inf, None)
    for tk in np.linspace(lo, hi, 13):
        tau = t - tk
        span = t[-1] - tk
        pos = tau > 0
        for ts in np.linspace(0.0, span, 80)[1:-1]:
            slide_t = np.clip(tau, 0.0, ts)
            roll_t = np.clip(tau - ts, 0.0, None)
            a = np.column_stack([np.ones(n), np.where(pos, tau, 0.0), -(0.5 * slide_t**2 + ts * roll_t), -0.5 * roll_t**2])
            coef, *_ = np.linalg.lstsq(a, s, rcond=None)
            sk, v0, ds, dr = coef
            if v0 <= 0 or ds <= 0 or dr <= 0 or v0 - ds * ts <= 0:
                continue
            # Past the stop the linear model runs backwards: refit only the part before it.
            stop = ts + (v0 - ds * ts) / dr
            if stop < span:
                keep = tau <= stop
                coef, *_ = np.linalg.lstsq(a[keep], s[keep], rcond=None)
                sk, v0, ds, dr = coef
                if v0 <= 0 or ds <= 0 or dr <= 0 or v0 - ds * ts <= 0:
                    continue
            theta = np.array([tk, sk, v0, ds, dr, (v0 - ds * ts) / v0])
            err = float(np.sum((_distance(theta, t) - s) ** 2))
            if err < best[0]:
                best = (err, theta)
    if best[1] is None:
        raise ValueError(f"{where}: no sliding-then-rolling motion found (is the ball decelerating?)")
    return best[1]


def _refine(t: np.ndarray, s: np.ndarray, theta: np.ndarray, iterations: int = 100) -> np.ndarray:
    """Levenberg-Marquardt on all six parameters (numeric Jacobian), keeping them physical."""
    lo = np.array([-np.inf, -np.inf, 1e-6, 1e-6, 1e-6, 1e-6])
    hi = np.array([np.inf, np.inf, np.inf, np.inf, np.inf, 1.0])
    theta = np.clip(theta, lo, hi)
    r = _distance(theta, t) - s
    cost = float(r @ r)
    lam = 1e-3
    scale = np.array([1e-4, 1e-5, 1e-5, 1e-5, 1e-6, 1e-6])
    for _ in range(iterations):
        jac = np.empty((len(t), 6))
        for i in range(6):
            step = np.zeros(6)
            step[i] = scale[i] * max(1.0, abs(theta[i]))
            jac[:, i] = (_distance(theta + step, t) - _distance(theta - step, t)) / (2 * step[i])
        g = jac.T @ r
        hess = jac.T @ jac
        improved = False
        for _ in range(20):
            delta = np.linalg.solve(hess + lam * np.diag(np.diag(hess) + 1e-12), -g)
            cand = np.clip(theta + delta, lo, hi)
            rc = _distance(cand, t) - s
            cc = float(rc @ rc)
            if cc < cost:
                improved = cost - cc > 1e-12 * max(cost, 1e-12)
                theta, r, cost = cand, rc, cc
                lam = max(lam / 3, 1e-9)
                break
            lam *= 4
        if not improved:
            break
    return theta


__all__ = ["BallFit", "fit_file", "fit_track", "read_track"]
