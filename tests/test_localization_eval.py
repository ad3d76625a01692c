"""The held-out localisation evaluation and its CLI."""

from __future__ import annotations

import csv
import json
import math
from dataclasses import replace

import numpy as np
import pytest

from perception.camera import DEFAULT_CAMERA, save_camera
from perception.field import BALL
from perception.ground_regression import Sample
from perception.localization import sphere_box
from perception.localization_eval import EvalConfig, EvalReport, EvalRow, evaluate_localization
from perception.percept import ObjectClass

PAPER_POINTS = (
    [(0.5, 0.0)]
    + [(f, l) for f in (0.75, 1.0) for l in (-0.25, 0.0, 0.25)]
    + [(f, l) for f in (1.25, 1.5, 1.75, 2.0) for l in (-0.5, -0.25, 0.0, 0.25, 0.5)]
    + [(2.32, l) for l in (-1.0, 0.0, 1.0)]
)


def _samples(camera=DEFAULT_CAMERA, box_noise=0.0, mark_noise=0.0, seed=0) -> list[Sample]:
    """Balls on the paper's landmarks; x, y in the camera-ground frame."""
    rng = np.random.default_rng(seed)
    off = camera.centre_robot[:2]
    out = []
    for f, l in PAPER_POINTS:
        p = np.array([off[0] + f, off[1] + l])
        box = np.array(sphere_box(camera, np.array([p[0], p[1], BALL.radius]), BALL.radius)) + rng.normal(0, box_noise, 4) * (box_noise > 0)
        g = camera.project(np.array([p[0], p[1], 0.0])) + rng.normal(0, mark_noise, 2) * (mark_noise > 0)
        out.append(Sample(ObjectClass.BALL, tuple(box), tuple(g), (f, l)))
    return out


def test_exact_inputs_give_sub_millimetre_errors():
    report = evaluate_localization(_samples(), DEFAULT_CAMERA, EvalConfig(method="geometric"))
    d = report.to_dict()
    assert d["n"] == 30 and d["n_near"] == 4 and d["rmse_all_mm"] < 1.0
    fitted = evaluate_localization(_samples(), DEFAULT_CAMERA, EvalConfig(method="geometric", fit_pose=True))
    assert fitted.to_dict()["rmse_all_mm"] < 1.0
    m = fitted.mounts[0]
    assert m.height == pytest.approx(DEFAULT_CAMERA.mount.height, abs=1e-6) and abs(m.offset_x) < 1e-6


def test_held_out_row_does_not_influence_its_own_estimate():
    """Leave-one-out: corrupting row 0's marked pixel must leave row 0's estimate unchanged (it is
    used only by the other folds), while the other rows' estimates do change."""
    base = _samples(box_noise=0.5, mark_noise=0.3, seed=1)
    bad = list(base)
    bad[0] = replace(bad[0], ground=(bad[0].ground[0] + 40.0, bad[0].ground[1] - 30.0))
    cfg = EvalConfig(method="regression", fit_pose=True)
    a = evaluate_localization(base, DEFAULT_CAMERA, cfg)
    b = evaluate_localization(bad, DEFAULT_CAMERA, cfg)
    assert a.rows[0].estimate == pytest.approx(b.rows[0].estimate, abs=1e-12)
    assert not np.allclose(a.rows[5].estimate, b.rows[5].estimate, atol=1e-6)


def test_wrong_file_pose_is_fixed_by_fit_pose():
    wrong = DEFAULT_CAMERA.with_mount(replace(DEFAULT_CAMERA.mount, pitch=DEFAULT_CAMERA.mount.pitch + math.radians(2.0)))
    samples = _samples(mark_noise=0.2, seed=2)
    off = evaluate_localization(samples, wrong, EvalConfig(method="geometric")).to_dict()
    fit = evaluate_localization(samples, wrong, EvalConfig(method="geometric", fit_pose=True)).to_dict()
    assert off["rmse_all_mm"] > 50 and fit["rmse_all_mm"] < 5
    assert fit["pose"] == "pnp per fold" and off["pose"] == "camera file"


def test_k_fold_and_methods_reported():
    samples = _samples(box_noise=1.0, mark_noise=0.5, seed=3)
    r = evaluate_localization(samples, DEFAULT_CAMERA, EvalConfig(folds=5, method="auto"))
    d = r.to_dict()
    assert d["folds"] == 5 and {row["fold"] for row in d["rows"]} == set(range(5))
    assert set(d["methods_used"]) <= {"geometric", "regression"}
    assert sum(b["n"] for b in d["bands"]) == 30


def test_report_figures_by_hand():
    def row(x, y, ex, ey):
        return EvalRow(Sample(ObjectClass.BALL, (0, 0, 1, 1), None, (x, y)), (ex, ey), "geometric", 0)

    rows = (row(0.5, 0.0, 0.503, 0.004), row(0.75, 0.25, 0.75, 0.25), row(1.6, 0.0, 1.62, 0.0), row(2.2, 0.0, 2.2, 0.0), )
    rep = EvalReport(rows, EvalConfig(), "camera file")
    d = rep.to_dict()
    assert d["rmse_near_mm"] == pytest.approx(math.sqrt((25 + 0) / 2))
    assert d["rmse_all_mm"] == pytest.approx(math.sqrt((25 + 400) / 4))
    bands = {b["lo_m"]: b for b in d["bands"]}
    assert bands[1.5]["n"] == 1 and bands[1.5]["rmse_mm"] == pytest.approx(20.0)
    assert bands[1.0]["n"] == 0 and bands[1.0]["rmse_mm"] is None
    t = d["table_near"]
    assert t["n"] == 2 and t["x_mean_mm"] == pytest.approx(1.5) and t["x_std_mm"] == pytest.approx(1.5)
    assert t["bearing_mean_deg"] == pytest.approx(math.degrees(math.atan2(0.004, 0.503)) / 2)
    text = rep.format_text()
    assert "RMSE all" in text and "mean error +- std" in text


def test_refused_inputs():
    s = _samples()
    with pytest.raises(ValueError, match="no true position"):
        evaluate_localization([replace(s[0], xy=None)] + s[1:], DEFAULT_CAMERA)
    few = [replace(x, ground=None) if i > 4 else x for i, x in enumerate(s)]
    with pytest.raises(ValueError, match="method 'regression' needs"):
        evaluate_localization(few, DEFAULT_CAMERA, EvalConfig(method="regression"))
    with pytest.raises(ValueError, match="folds"):
        EvalConfig(folds=1)
    with pytest.raises(ValueError, match="bands"):
        EvalConfig(bands=(0.0, 2.0, 1.0))
    from perception.calibration import CalibrationError

    unmarked = [replace(x, ground=None) for x in s]
    with pytest.raises(CalibrationError, match="needs >= 4"):
        evaluate_localization(unmarked, DEFAULT_CAMERA, EvalConfig(method="geometric", fit_pose=True))


def _write_samples(path, samples):
    with open(path, "w", newline="") as fh:
        w = csv.writer(fh)
        w.writerow(["label", "xmin", "ymin", "xmax", "ymax", "ground_u", "ground_v", "x", "y"])
        for i, s in enumerate(samples):
            g = ("", "") if (s.ground is None or i == 3) else s.ground  # one row without a marked pixel
            w.writerow([ObjectClass(s.cls).name.lower(), *s.box, *g, *s.xy])


def test_cli_json_and_plot(tmp_path, capsys):
    from ssl_blackout.cli import main

    cam = tmp_path / "camera.yaml"
    save_camera(DEFAULT_CAMERA, cam, include_mount=False)  # no pose: the eval fits it by PnP per fold
    csv_path = tmp_path / "samples.csv"
    _write_samples(csv_path, _samples(box_noise=0.5, mark_noise=0.3, seed=4))
    plot = tmp_path / "scatter.png"
    assert main(["eval", "localization", str(csv_path), "--camera", str(cam), "--json", "--plot", str(plot)]) == 0
    d = json.loads(capsys.readouterr().out)
    assert d["n"] == 30 and d["pose"] == "pnp per fold" and d["folds"] == "leave-one-out"
    assert 0 < d["rmse_near_mm"] < d["rmse_all_mm"] < 40
    assert plot.stat().st_size > 10_000

    assert main(["eval", "localization", str(csv_path), "--camera", str(cam), "--folds", "5", "--method", "geometric"]) == 0
    out = capsys.readouterr().out
    assert "folds: 5" in out and "by distance band" in out


def test_cli_ground_regression_and_bad_csv(tmp_path, capsys):
    from perception.ground_regression import default_regression_path, load_regression
    from ssl_blackout.cli import main

    cam = tmp_path / "camera.yaml"
    save_camera(DEFAULT_CAMERA, cam)
    csv_path = tmp_path / "samples.csv"
    _write_samples(csv_path, _samples(box_noise=0.5, mark_noise=0.3, seed=5))
    assert main(["calibrate", "ground-regression", str(csv_path), "--camera", str(cam)]) == 0
    out = capsys.readouterr().out
    assert "held-out (leave-one-out)" in out and "geometric method" in out
    reg = load_regression(default_regression_path(cam))
    assert reg.fits[ObjectClass.BALL].n == 29

    csv_path.write_text("label,xmin,ymin,xmax,ymax,ground_u,ground_v,x,y\nball,1,2,3,4,,,oops,0\n")
    assert main(["eval", "localization", str(csv_path), "--camera", str(cam)]) == 2
    assert "column 'x' must be a number" in capsys.readouterr().err


def test_paper_experiment_script_runs(tmp_path, capsys):
    pytest.importorskip("ssl_blackout_env.onboard")
    import importlib.util
    from pathlib import Path

    path = Path(__file__).resolve().parents[1] / "scripts" / "paper_experiment.py"
    spec = importlib.util.spec_from_file_location("paper_experiment", path)
    module = importlib.util.module_from_spec(spec)
    spec.loader.exec_module(module)
    assert len(module.PAPER_POINTS) == 30
    assert module.main(["--seeds", "1", "--box-noise", "0", "--mark-noise", "0", "--out", str(tmp_path)]) == 0
    out = capsys.readouterr().out
    assert "paper (real robot, in-sample)" in out and "14.37" in out and "67.32" in out
    assert (tmp_path / "samples.csv").is_file() and (tmp_path / "scatter.png").is_file()
    # with exact boxes and marks the geometric method is exact
    line = next(l for l in out.splitlines() if l.startswith("ours, held out (LOO), geometric"))
    near, all30 = float(line.split()[5]), float(line.split()[8])
    assert near < 1.0 and all30 < 1.0


def _banded_samples(biased_band: str, bias_px: float) -> list[Sample]:
    """Balls at 0.45..2.3 m with exact boxes + N(0, 0.3 px), whose bottom edge is pushed down by
    ``bias_px`` in one band only (``"near"``: < 1 m, ``"far"``: >= 1 m), like a detector that includes
    the ball's shadow there. The geometric method cannot learn the bias; the regression (one linear
    map for all rows) learns it in the band that dominates its fit but then misfits the other."""
    camera = DEFAULT_CAMERA
    rng = np.random.default_rng(0)
    off = camera.centre_robot[:2]
    points = [(f, l) for f in (0.45, 0.6, 0.75, 0.9) for l in (-0.2, 0.0, 0.2)]
    points += [(f, l) for f in (1.1, 1.3, 1.5, 1.7, 1.9, 2.1, 2.3) for l in (-0.4, 0.0, 0.4)]
    out = []
    for f, l in points:
        p = off + (f, l)
        box = np.array(sphere_box(camera, np.array([p[0], p[1], BALL.radius]), BALL.radius))
        if (math.hypot(f, l) < 1.0) == (biased_band == "near"):
            box[3] += bias_px
        box += rng.normal(0.0, 0.3, 4)
        g = camera.project(np.array([p[0], p[1], 0.0])) + rng.normal(0.0, 0.3, 2)
        out.append(Sample(ObjectClass.BALL, tuple(box), tuple(g), (f, l)))
    return out


@pytest.mark.parametrize(
    "biased_band, bias_px, near_winner, far_winner",
    [("far", 3.0, "geometric", "regression"), ("near", 6.0, "regression", "geometric")],
)
def test_auto_is_as_good_as_the_better_method_in_each_band(biased_band, bias_px, near_winner, far_winner):
    samples = _banded_samples(biased_band, bias_px)
    by_method = {}
    for method in ("regression", "geometric", "auto"):
        rep = evaluate_localization(samples, DEFAULT_CAMERA, EvalConfig(method=method))
        near = [r for r in rep.rows if r.distance < 1.0]
        far = [r for r in rep.rows if r.distance >= 1.0]
        by_method[method] = {
            "near": rep._rmse_mm(near),
            "far": rep._rmse_mm(far),
            "all": rep._rmse_mm(rep.rows),
            "methods": {(r.distance < 1.0, r.method) for r in rep.rows},
        }
    reg, geo, auto = by_method["regression"], by_method["geometric"], by_method["auto"]
    # the data really do favour a different method in each band
    assert by_method[near_winner]["near"] < 0.7 * by_method[far_winner]["near"]
    assert by_method[far_winner]["far"] < 0.7 * by_method[near_winner]["far"]
    # auto chose, inside every training fold, the better method for each band...
    assert auto["methods"] == {(True, near_winner), (False, far_winner)}
    assert auto["near"] == pytest.approx(min(reg["near"], geo["near"]), rel=1e-9)
    assert auto["far"] == pytest.approx(min(reg["far"], geo["far"]), rel=1e-9)
    # ...so over all rows it beats both
    assert auto["all"] < min(reg["all"], geo["all"])


def test_band_choice_for_a_held_out_row_comes_from_the_other_rows():
    """The regression fitted for fold k (leave-one-out) carries the band choice; it must equal a fit
    on exactly the other rows."""
    from perception.ground_regression import fit_ground_regression
    from perception.localization import GroundLocalizer
    from perception.localization_eval import camera_ground_camera

    samples = _banded_samples("far", 3.0)
    cam = camera_ground_camera(DEFAULT_CAMERA)
    geo = GroundLocalizer(cam, method="geometric")
    others = samples[1:]
    fit = fit_ground_regression(others, (cam.width, cam.height), None, geo.contact_pixels, geo.floor_from_camera)
    f = fit.fits[ObjectClass.BALL]
    assert f.band_edges_m == (1.0,) and f.band_methods == ("geometric", "regression")
    assert f.band_n == (11, 21)
    rep = evaluate_localization(samples, DEFAULT_CAMERA, EvalConfig(method="auto"))
    assert rep.rows[0].method == GroundLocalizer(cam, fit, "auto").method_for(ObjectClass.BALL, samples[0].box)
