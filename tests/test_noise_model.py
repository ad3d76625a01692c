"""The state mode's fitted detection model (ssl_blackout_env.sensor.DetectionModel) and the fitting code of
scripts/fit_noise_model.py: the sensor reproduces the modelled statistics, the fit recovers known values."""

from __future__ import annotations

import json
import math
import sys
from dataclasses import replace
from pathlib import Path

import numpy as np
import pytest

from perception.camera import DEFAULT_CAMERA
from ssl_blackout_env.sensor import FITTED_PATH, DetectionModel, IdealSensor, NoiseModel, NormalStream

sys.path.insert(0, str(Path(__file__).resolve().parents[1] / "scripts"))
import fit_noise_model as fnm  # noqa: E402

GOAL = ((4.5, 0.0), (4.5, 0.5), (4.5, -0.5))


def sensor(**ball) -> IdealSensor:
    return IdealSensor(DEFAULT_CAMERA, replace(NoiseModel.unfitted(), ball=DetectionModel(**ball)))


def hits(s: IdealSensor, n: int, xy=(2.0, 0.0), seed=0) -> np.ndarray:
    stream = NormalStream(np.random.default_rng(seed))
    return np.array([("ball" in s.measure((0.0, 0.0, 0.0), xy, GOAL, (), stream)) for _ in range(n)])


def test_detection_probability_and_persistence_reproduced():
    dm = DetectionModel(p_max=0.9, d50=2.5, d_scale=0.3, persistence=0.6)
    p = dm.probability(2.0, 0.0)
    h = hits(sensor(p_max=0.9, d50=2.5, d_scale=0.3, persistence=0.6), 6000)
    assert h.mean() == pytest.approx(p, abs=0.03)
    lag1 = np.corrcoef(h[:-1].astype(float), h[1:].astype(float))[0, 1]
    assert lag1 == pytest.approx(0.6, abs=0.05)
    # Probability falls with distance and towards the image edge.
    assert dm.probability(3.0, 0.0) < dm.probability(1.0, 0.0)
    edge = DetectionModel(edge50=0.8, edge_scale=0.05)
    assert edge.probability(1.0, 0.95) < 0.1 < 0.9 < edge.probability(1.0, 0.2)
    near = DetectionModel(near50=1.0, near_scale=0.05)
    assert near.probability(0.7, 0.0) < 0.01 and near.probability(1.5, 0.0) > 0.99


def test_false_positives_appear_out_of_view_at_their_rate():
    s = sensor(false_positive_rate=0.2)
    h = hits(s, 4000, xy=(-2.0, 0.0))  # the ball is behind the robot
    assert h.mean() == pytest.approx(0.2, abs=0.03)
    stream = NormalStream(np.random.default_rng(5))
    spots = [s.measure((0.0, 0.0, 0.0), (-2.0, 0.0), GOAL, (), stream).get("ball") for _ in range(300)]
    spots = np.array([p[:2] for p in spots if p is not None])
    assert len(spots) > 30
    d = np.hypot(spots[:, 0], spots[:, 1])
    # Spurious balls lie in front of the camera, within the detection range and the field of view.
    assert np.all(spots[:, 0] > 0) and np.all(d < s.fov.max_range + 0.5)
    assert np.all(np.abs(np.arctan2(spots[:, 1], spots[:, 0])) < DEFAULT_CAMERA.hfov / 2 + 0.2)


def test_perfect_model_draws_nothing_and_zero_switch_still_works():
    # Perfect detection takes no random numbers: the noise stream is the same as before the detection model.
    a = IdealSensor(DEFAULT_CAMERA, NoiseModel.unfitted())
    assert not a._detection_on
    z = IdealSensor(DEFAULT_CAMERA, NoiseModel.zero())
    out = z.measure((0.0, 0.0, 0.0), (2.0, 0.1), GOAL, (), NormalStream(np.random.default_rng(0)))
    assert out["ball"][:2] == (2.0, 0.1) or np.allclose(out["ball"][:2], (2.0, 0.1))


def test_error_floor_and_scale_apply_per_kind():
    base = NoiseModel.unfitted()
    nm = replace(base, goal=DetectionModel(radial_scale=0.0, radial_floor=0.2, lateral_floor=0.05))
    s = IdealSensor(DEFAULT_CAMERA, nm)
    out = s.measure((0.0, 0.0, 0.0), (1.0, 0.0), ((2.0, 0.0), (2.0, 0.5), (2.0, -0.5)), (), NormalStream(np.random.default_rng(1)))
    cxx, cyy = out["goal_centre"][2], out["goal_centre"][4]
    lat = base.sigmas(2.0)[1]
    assert cxx == pytest.approx(0.2**2) and cyy == pytest.approx(lat**2 + 0.05**2)
    assert out["ball"][2] == pytest.approx(base.sigmas(1.0)[0] ** 2)  # the ball keeps the base curves


def test_shipped_json_is_the_default_and_round_trips():
    assert FITTED_PATH.is_file()
    data = json.loads(FITTED_PATH.read_text())
    assert "_fit" in data and data["_fit"]["frames"] > 0
    nm = NoiseModel()
    assert nm.radial_per_m2 == pytest.approx(data["radial_per_m2"])
    assert nm.goal.persistence == pytest.approx(data["goal"]["persistence"])
    assert NoiseModel.from_dict(nm.to_dict()) == nm
    with pytest.raises(ValueError, match="unknown NoiseModel fields"):
        NoiseModel.from_dict({"radial_bse": 0.1})
    with pytest.raises(ValueError, match="persistence"):
        DetectionModel(persistence=1.0)
    with pytest.raises(ValueError, match="p_max"):
        DetectionModel(p_max=1.5)


def test_fit_detection_recovers_known_parameters():
    rng = np.random.default_rng(0)
    d = rng.uniform(0.2, 4.5, 6000)
    e = rng.uniform(0.0, 1.1, 6000)
    truth = (0.95, 3.0, 0.25, 0.85, 0.05, -50.0, 1.0)
    y = (rng.random(6000) < fnm.detection_prob(truth, d, e)).astype(float)
    got = fnm.fit_detection(d, e, y, near=False)
    assert got["p_max"] == pytest.approx(0.95, abs=0.03)
    assert got["d50"] == pytest.approx(3.0, abs=0.1)
    assert got["edge50"] == pytest.approx(0.85, abs=0.05)


def test_error_curve_fits_recover_known_coefficients():
    x = np.linspace(0.3, 4.0, 12)
    c = fnm.nonneg_poly_fit(x, 0.01 + 0.02 * x**2, np.ones_like(x), 2)
    assert np.allclose(c, [0.01, 0.0, 0.02], atol=1e-9)
    # Coefficients stay >= 0 even when the unconstrained fit would go negative.
    c = fnm.nonneg_poly_fit(x, 0.05 - 0.001 * x, np.ones_like(x), 1)
    assert np.all(c >= 0)
    A = np.stack([x**2, np.ones_like(x)], axis=1)
    k2, f2 = fnm.nonneg_poly_fit_matrix(A, 4.0 * x**2 + 0.09, np.ones_like(x))
    assert math.sqrt(k2) == pytest.approx(2.0) and math.sqrt(f2) == pytest.approx(0.3)


def test_fit_end_to_end_on_a_few_scenes(tmp_path):
    """The whole script on renderer boxes, tiny: it writes a JSON that loads as a NoiseModel, and a plot."""
    out, png = tmp_path / "nm.json", tmp_path / "nm.png"
    rc = fnm.main(["--scenes", "12", "--frames", "4", "--warmup", "1", "--model", "ground_truth",
                   "--out", str(out), "--plot", str(png)])
    assert rc == 0 and png.is_file() and png.stat().st_size > 10_000
    data = json.loads(out.read_text())
    nm = NoiseModel.from_dict(data)
    assert nm.enabled and 0.0 <= nm.ball.p_max <= 1.0
    assert data["_fit"]["frames"] == 48
