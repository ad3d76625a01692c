"""The per-class box -> floor-contact-pixel regression: fit, held-out residuals, files, samples CSV."""

from __future__ import annotations

import json

import numpy as np
import pytest

from perception.ground_regression import (
    ClassFit,
    GroundRegression,
    RegressionFileError,
    Sample,
    cross_validated_residuals,
    default_regression_path,
    fit_ground_regression,
    fit_linear,
    fold_indices,
    load_regression,
    parse_label,
    read_samples,
)
from perception.percept import ObjectClass

W_TRUE = np.array([[0.4, 0.02], [0.05, 0.1], [0.6, -0.01], [-0.03, 0.95], [-2.0, 4.5]])


def _boxes(rng, n):
    x0 = rng.uniform(20, 600, n)
    y0 = rng.uniform(150, 440, n)
    s = rng.uniform(8, 40, n)
    return np.stack([x0, y0, x0 + s * rng.uniform(0.9, 1.1, n), y0 + s], axis=1)


def test_recovers_known_linear_map():
    rng = np.random.default_rng(0)
    b = _boxes(rng, 40)
    c = np.concatenate([b, np.ones((40, 1))], axis=1) @ W_TRUE
    w = fit_linear(b, c)
    np.testing.assert_allclose(w, W_TRUE, atol=1e-8)
    res = cross_validated_residuals(b, c)
    assert np.max(np.abs(res)) < 1e-8


def test_held_out_residuals_match_the_noise():
    rng = np.random.default_rng(1)
    b = _boxes(rng, 200)
    c = np.concatenate([b, np.ones((200, 1))], axis=1) @ W_TRUE + rng.normal(0, 0.7, (200, 2))
    res = cross_validated_residuals(b, c, folds=5)
    rms_per_axis = np.sqrt(np.mean(res**2, axis=0))
    # held-out residuals are a little larger than the noise (estimation error), never smaller by much
    assert np.all(rms_per_axis > 0.65) and np.all(rms_per_axis < 0.8)


def test_folds():
    assert [f.tolist() for f in fold_indices(5, None)] == [[0], [1], [2], [3], [4]]
    assert [f.tolist() for f in fold_indices(7, 3)] == [[0, 3, 6], [1, 4], [2, 5]]
    with pytest.raises(ValueError, match="folds"):
        fold_indices(7, 1)


def test_fit_per_class_and_auto_comparison_numbers():
    rng = np.random.default_rng(2)
    samples = []
    for cls, shift in ((ObjectClass.BALL, 0.0), (ObjectClass.ROBOT, 30.0)):
        b = _boxes(rng, 12)
        c = np.concatenate([b, np.ones((12, 1))], axis=1) @ W_TRUE + shift
        samples += [Sample(cls, tuple(bb), tuple(cc)) for bb, cc in zip(b, c)]
    samples.append(Sample(ObjectClass.GOAL, (1, 2, 3, 4), None))  # no marked pixel: not fitted
    reg = fit_ground_regression(samples, (640, 480), geometric_contact=lambda cls, boxes: boxes[:, [0, 3]] * 0 + 1.0)
    assert set(reg.fits) == {ObjectClass.BALL, ObjectClass.ROBOT}
    np.testing.assert_allclose(reg.fits[ObjectClass.ROBOT].weights[4], W_TRUE[4] + 30.0, atol=1e-6)
    assert reg.fits[ObjectClass.BALL].cv_rmse_px < 1e-6
    assert reg.fits[ObjectClass.BALL].geometric_rmse_px > 100  # the dummy geometric method is far off
    assert reg.predict(ObjectClass.BALL, samples[0].box) == pytest.approx(samples[0].ground, abs=1e-6)
    with pytest.raises(KeyError, match="goal"):
        reg.predict(ObjectClass.GOAL, (1, 2, 3, 4))


def test_too_few_rows_is_refused():
    samples = [Sample(ObjectClass.BALL, (i, 10, i + 5, 15), (i + 2.5, 15)) for i in range(5)]
    with pytest.raises(ValueError, match="needs 6"):
        fit_ground_regression(samples, (640, 480))
    with pytest.raises(ValueError, match="marked ground pixel"):
        fit_ground_regression([Sample(ObjectClass.BALL, (1, 2, 3, 4))], (640, 480))


@pytest.mark.parametrize("suffix", [".json", ".yaml"])
def test_save_load_roundtrip(tmp_path, suffix):
    reg = GroundRegression(
        {ObjectClass.BALL: ClassFit(W_TRUE, 30, 0.8, np.array([[0.5, 0.1], [0.1, 0.4]]), 0.6)}, 640, 480
    )
    path = tmp_path / f"reg{suffix}"
    reg.save(path)
    back = load_regression(path)
    assert (back.image_width, back.image_height) == (640, 480)
    f = back.fits[ObjectClass.BALL]
    np.testing.assert_allclose(f.weights, W_TRUE)
    np.testing.assert_allclose(f.cv_cov_px2, [[0.5, 0.1], [0.1, 0.4]])
    assert f.n == 30 and f.cv_rmse_px == pytest.approx(0.8) and f.geometric_rmse_px == pytest.approx(0.6)


def test_load_validation(tmp_path):
    p = tmp_path / "reg.json"
    with pytest.raises(RegressionFileError, match="does not exist"):
        load_regression(p)
    p.write_text("{not json")
    with pytest.raises(RegressionFileError, match="not valid JSON"):
        load_regression(p)
    GroundRegression({ObjectClass.BALL: ClassFit(W_TRUE, 30)}, 640, 480).save(p)
    good = json.loads(p.read_text())

    def broken(**changes):
        doc = json.loads(json.dumps(good))
        for path, value in changes.items():
            node = doc
            keys = path.split("__")
            for k in keys[:-1]:
                node = node[k]
            node[keys[-1]] = value
        p.write_text(json.dumps(doc))
        return p

    with pytest.raises(RegressionFileError, match="format"):
        load_regression(broken(format="something else"))
    with pytest.raises(RegressionFileError, match="image_width"):
        load_regression(broken(image_width=-3))
    with pytest.raises(RegressionFileError, match="shape"):
        load_regression(broken(classes__ball__weights=[[1, 2], [3, 4]]))
    with pytest.raises(RegressionFileError, match="non-finite"):
        load_regression(broken(classes__ball__weights=[[float("nan"), 0]] * 5))
    with pytest.raises(RegressionFileError, match="unknown object label"):
        load_regression(broken(classes={"unicorn": good["classes"]["ball"]}))


def test_labels():
    assert parse_label("Ball") == ObjectClass.BALL and parse_label("0") == ObjectClass.ROBOT
    with pytest.raises(ValueError, match="unknown object label"):
        parse_label("cat")


def test_read_samples(tmp_path):
    p = tmp_path / "s.csv"
    p.write_text("label,xmin,ymin,xmax,ymax,ground_u,ground_v,x,y\nball,1,2,3,4,2,4.5,0.5,0.0\nball,1,2,3,4,,,0.75,0.25\n")
    s = read_samples(p, require_xy=True)
    assert s[0].ground == (2.0, 4.5) and s[1].ground is None and s[1].xy == (0.75, 0.25)
    p.write_text("label,xmin,ymin,xmax,ymax,ground_u,ground_v\nball,1,2,3,4,2,\n")
    with pytest.raises(ValueError, match="both 'ground_u' and 'ground_v'"):
        read_samples(p)
    p.write_text("label,xmin,ymin,xmax\nball,1,2,3\n")
    with pytest.raises(ValueError, match="missing column"):
        read_samples(p)
    p.write_text("label,xmin,ymin,xmax,ymax\nball,5,2,3,4\n")
    with pytest.raises(ValueError, match="xmax >= xmin"):
        read_samples(p)
    p.write_text("label,xmin,ymin,xmax,ymax\nball,1,2,inf,4\n")
    with pytest.raises(ValueError, match="finite"):
        read_samples(p)
    assert default_regression_path(tmp_path / "cam.yaml").name == "cam_ground.json"


@pytest.mark.parametrize("suffix", [".json", ".yaml"])
def test_band_choice_survives_save_and_load(tmp_path, suffix):
    w = np.zeros((5, 2))
    w[0, 0] = w[4, 1] = 1.0
    fit = ClassFit(
        weights=w, n=12, cv_rmse_px=1.5, geometric_rmse_px=1.0,
        band_edges_m=(1.0,), band_methods=("geometric", "regression"), band_n=(4, 8),
        band_regression_mm=(3.0, 9.0), band_geometric_mm=(2.0, float("inf")),
    )
    reg = GroundRegression({ObjectClass.BALL: fit}, 640, 480)
    reg.save(tmp_path / f"r{suffix}")
    back = load_regression(tmp_path / f"r{suffix}").fits[ObjectClass.BALL]
    assert back.band_edges_m == (1.0,) and back.band_methods == ("geometric", "regression")
    assert back.band_n == (4, 8) and back.band_regression_mm == (3.0, 9.0)
    assert back.method_at(0.5) == "geometric" and back.method_at(1.0) == "regression" and back.method_at(7.0) == "regression"
    assert "auto in [0, 1) m: geometric" in reg.summary()


def test_band_choice_is_validated():
    w = np.zeros((5, 2))
    with pytest.raises(ValueError, match="one band method per band"):
        ClassFit(weights=w, n=1, band_edges_m=(1.0,), band_methods=("geometric",))
    with pytest.raises(ValueError, match="must each be one of"):
        ClassFit(weights=w, n=1, band_edges_m=(1.0,), band_methods=("geometric", "magic"))
