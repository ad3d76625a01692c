"""The two-phase model of a free ball on the carpet, its closed form, and its file format.

A kicked ball first *slides* (the carpet's friction decelerates it at ``-a_slide`` while it spins up)
until its speed has fallen to ``k_switch`` times the kick speed, then *rolls* at the much smaller
``-a_roll`` until it stops; it never reverses. A ball that starts rolling (pushed along or released
from the dribbler) has no sliding phase. Decelerations are written as negative accelerations (m/s^2),
as in TIGERs Mannheim's Sumatra (``BallParameters.java``), whose 2021-2025 values are the defaults:
-3.0, -0.26 and 0.64.

The model file is JSON (``.json``) or TOML (``.toml``) with the keys ``a_slide``, ``a_roll``,
``k_switch``, and optionally ``source`` (a string) and ``fit`` (a table the fit writes: ``v0``,
``rmse_m``, ``points``, ``track``). It is read by the simulator (``gym.make(..., ball_model=PATH)``)
and the robot config; ``ssl-blackout calibrate ball`` writes it. numpy only: the robot imports it.
"""

from __future__ import annotations

import json
import math
import sys
from dataclasses import asdict, dataclass
from pathlib import Path
from typing import Any, Mapping

import numpy as np

if sys.version_info >= (3, 11):
    import tomllib
else:  # Python 3.10 (JetPack 6)
    import tomli as tomllib

MODEL_KEYS: tuple[str, ...] = ("a_slide", "a_roll", "k_switch")
_OPTIONAL_KEYS: tuple[str, ...] = ("source", "fit")


@dataclass(frozen=True)
class BallModel:
    """Two-phase deceleration of a free ball (TIGERs Mannheim's measured defaults)."""

    a_slide: float = -3.0
    """Acceleration while sliding (m/s^2, negative: opposite the velocity)."""
    a_roll: float = -0.26
    """Acceleration while rolling (m/s^2, negative)."""
    k_switch: float = 0.64
    """The ball rolls once its speed has fallen to this fraction of the kick speed (0 < k <= 1)."""

    def __post_init__(self) -> None:
        for name in ("a_slide", "a_roll"):
            v = getattr(self, name)
            if isinstance(v, bool) or not isinstance(v, (int, float)) or not math.isfinite(v) or v >= 0:
                raise ValueError(f"BallModel.{name} must be a finite negative acceleration (m/s^2), got {v!r}")
        k = self.k_switch
        if isinstance(k, bool) or not isinstance(k, (int, float)) or not math.isfinite(k) or not 0 < k <= 1:
            raise ValueError(f"BallModel.k_switch must be in (0, 1], got {k!r}")

    # --- closed form --------------------------------------------------------------------------------
    def advance(self, speed: float, switch_speed: float, duration: float) -> tuple[float, float]:
        """Distance travelled (m) and speed at the end (m/s) of a free ball moving at ``speed`` that slides
        while faster than ``switch_speed`` (``inf``: rolling), after ``duration`` s. Exact."""
        return advance(speed, switch_speed, duration, -self.a_slide, -self.a_roll)

    def kicked(self, v0: float, t) -> tuple[np.ndarray, np.ndarray]:
        """Distance (m) and speed (m/s) at times ``t`` (s, array, 0 = the kick) of a ball kicked at ``v0``."""
        return trajectory(np.asarray(t, dtype=float), v0, self.k_switch * v0, -self.a_slide, -self.a_roll)

    def stop_distance(self, v0: float, rolling: bool = False) -> float:
        """Distance (m) a ball kicked at ``v0`` (or released rolling at ``v0``) travels before it stops."""
        sw = v0 if rolling else self.k_switch * v0
        return (v0 * v0 - sw * sw) / (2 * -self.a_slide) + sw * sw / (2 * -self.a_roll)

    # --- file -----------------------------------------------------------------------------------------
    def to_dict(self) -> dict[str, float]:
        return {k: float(v) for k, v in asdict(self).items()}

    @classmethod
    def from_mapping(cls, data: Any, where: str = "ball model") -> "BallModel":
        """A model from a parsed table; errors name ``where`` and the key."""
        if not isinstance(data, Mapping):
            raise ValueError(f"{where}: must be a table with keys {', '.join(MODEL_KEYS)}, got {type(data).__name__}")
        unknown = sorted(set(data) - set(MODEL_KEYS) - set(_OPTIONAL_KEYS))
        if unknown:
            raise ValueError(f"{where}: unknown key(s) {', '.join(map(repr, unknown))}; expected {', '.join(MODEL_KEYS)}"
                             f" (and optionally {', '.join(_OPTIONAL_KEYS)})")
        missing = [k for k in MODEL_KEYS if k not in data]
        if missing:
            raise ValueError(f"{where}: missing key(s) {', '.join(missing)}")
        if "source" in data and not isinstance(data["source"], str):
            raise ValueError(f"{where}: 'source' must be a string, got {data['source']!r}")
        if "fit" in data and not isinstance(data["fit"], Mapping):
            raise ValueError(f"{where}: 'fit' must be a table, got {data['fit']!r}")
        try:
            return cls(**{k: data[k] for k in MODEL_KEYS})
        except ValueError as exc:
            raise ValueError(f"{where}: {str(exc).replace('BallModel.', '')}") from None


def advance(speed: float, switch_speed: float, duration: float, d_slide: float, d_roll: float) -> tuple[float, float]:
    """``BallModel.advance`` with the decelerations as positive magnitudes (m/s^2)."""
    d = 0.0
    if speed > switch_speed:
        t1 = (speed - switch_speed) / d_slide
        if duration <= t1:
            end = speed - d_slide * duration
            return 0.5 * duration * (speed + end), end
        d = 0.5 * t1 * (speed + switch_speed)
        duration -= t1
        speed = switch_speed
    if speed <= d_roll * duration:
        return d + 0.5 * speed * speed / d_roll, 0.0
    end = speed - d_roll * duration
    return d + 0.5 * duration * (speed + end), end


def trajectory(t: np.ndarray, v0: float, switch_speed: float, d_slide: float, d_roll: float) -> tuple[np.ndarray, np.ndarray]:
    """Vectorised ``advance`` from ``v0`` at t = 0: distance and speed at the times ``t`` (clipped at 0)."""
    t = np.maximum(t, 0.0)
    sw = min(switch_speed, v0)
    t1 = (v0 - sw) / d_slide
    ts = np.minimum(t, t1)
    dist = v0 * ts - 0.5 * d_slide * ts * ts
    speed = v0 - d_slide * ts
    tr = np.clip(t - t1, 0.0, sw / d_roll)
    dist = dist + sw * tr - 0.5 * d_roll * tr * tr
    speed = np.where(t > t1, sw - d_roll * tr, speed)
    return dist, speed


def load_ball_model(path: "str | Path") -> BallModel:
    """Read a model file (``.json`` or ``.toml``); a one-line ``ValueError`` names the file and key."""
    path = Path(path)
    if not path.is_file():
        raise FileNotFoundError(f"ball model file {path} not found")
    suffix = path.suffix.lower()
    try:
        if suffix == ".json":
            data = json.loads(path.read_text())
        elif suffix == ".toml":
            data = tomllib.loads(path.read_text())
        else:
            raise ValueError(f"{path}: a ball model file must end in .json or .toml")
    except (json.JSONDecodeError, tomllib.TOMLDecodeError) as exc:
        raise ValueError(f"{path}: not valid {suffix[1:].upper()}: {exc}") from None
    except UnicodeDecodeError:
        raise ValueError(f"{path}: not a text file") from None
    return BallModel.from_mapping(data, str(path))


def save_ball_model(model: BallModel, path: "str | Path", source: str | None = None, fit: Mapping | None = None) -> Path:
    """Write ``model`` (and where it came from) as JSON or TOML by the suffix of ``path``."""
    path = Path(path)
    data: dict[str, Any] = model.to_dict()
    if source is not None:
        data["source"] = source
    if fit is not None:
        data["fit"] = dict(fit)
    suffix = path.suffix.lower()
    if suffix == ".json":
        text = json.dumps(data, indent=2) + "\n"
    elif suffix == ".toml":
        text = _toml(data)
    else:
        raise ValueError(f"{path}: a ball model file must end in .json or .toml")
    path.write_text(text)
    return path


def _toml(data: Mapping[str, Any]) -> str:
    def value(v: Any) -> str:
        if isinstance(v, bool):
            return "true" if v else "false"
        if isinstance(v, (int, float)):
            return repr(float(v)) if isinstance(v, float) else str(v)
        return json.dumps(str(v))  # a TOML basic string is a JSON string

    lines = [f"{k} = {value(v)}" for k, v in data.items() if not isinstance(v, Mapping)]
    for k, v in data.items():
        if isinstance(v, Mapping):
            lines += ["", f"[{k}]"] + [f"{kk} = {value(vv)}" for kk, vv in v.items()]
    return "\n".join(lines) + "\n"


__all__ = ["BallModel", "MODEL_KEYS", "advance", "load_ball_model", "save_ball_model", "trajectory"]
