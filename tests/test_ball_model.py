"""The two-phase ball model: closed form against numeric integration, the model file, the track fit and
``ssl-blackout calibrate ball``."""

from __future__ import annotations

import json
import math

import numpy as np
import pytest

from perception.ball_fit import fit_track
from perception.ball_model import BallModel, load_ball_model, save_ball_model
from ssl_blackout.cli import main

MODELS = [BallModel(), BallModel(-3.6, -0.4, 0.62), BallModel(-3.9, -0.35, 0.69), BallModel(-1.0, -0.9, 1.0)]


def _integrate(model: BallModel, v0: float, switch: float, times, h: float = 1e-4) -> list[tuple[float, float]]:
    """Numeric integration of dv/dt = a(phase by speed), dx/dt = v (trapezoidal steps of ``h``, the speed
    clipped at zero): (distance, speed) at each of ``times``."""
    x, v, t, out = 0.0, v0, 0.0, []
    for end in times:
        while t < end - 1e-12:
            a = model.a_slide if v > switch else model.a_roll
            v1 = max(v + a * h, 0.0)
            x += 0.5 * (v + v1) * h
            v, t = v1, t + h
        out.append((x, v))
    return out


@pytest.mark.parametrize("model", MODELS, ids=str)
@pytest.mark.parametrize("v0, rolling", [(6.5, False), (2.0, False), (0.5, False), (1.0, True)])
def test_closed_form_matches_numeric_integration(model, v0, rolling):
    switch = math.inf if rolling else model.k_switch * v0
    times = (0.05, 0.3, 1.0, 4.0)
    for duration, (x, v) in zip(times, _integrate(model, v0, switch, times)):
        d, end = model.advance(v0, switch, duration)
        # The numeric switch comes up to one step h late: a speed error up to (a_roll - a_slide) h.
        dv = 1.5 * (model.a_roll - model.a_slide) * 1e-4 + 1e-9
        assert d == pytest.approx(x, abs=dv * duration + 1e-6) and end == pytest.approx(v, abs=dv)
        if not rolling:  # the vectorised form agrees with the scalar one
            assert model.kicked(v0, [duration])[0][0] == pytest.approx(d, abs=1e-12)


@pytest.mark.parametrize("model", MODELS, ids=str)
def test_closed_form_composes_over_any_split(model):
    """Advancing in pieces of any length gives the one-piece result (no drift with the substep length)."""
    rng = np.random.default_rng(0)
    v0 = 5.0
    switch = model.k_switch * v0
    whole, end = model.advance(v0, switch, 3.0)
    for _ in range(20):
        cuts = np.sort(rng.uniform(0, 3.0, rng.integers(1, 40)))
        speed, dist = v0, 0.0
        for h in np.diff(np.concatenate([[0.0], cuts, [3.0]])):
            d, speed = model.advance(speed, switch, float(h))
            dist += d
        assert dist == pytest.approx(whole, abs=1e-9) and speed == pytest.approx(end, abs=1e-9)


def test_ball_stops_and_never_reverses():
    m = BallModel()
    d, v = m.kicked(3.0, np.linspace(0, 30, 3001))
    assert np.all(np.diff(d) >= 0) and np.all(v >= 0) and v[-1] == 0.0
    assert d[-1] == pytest.approx(m.stop_distance(3.0))
    # The figures: a 1 m/s rolling ball goes 1.9 m; a 4 m/s kick is at 2.65 m/s after 1.5 m.
    assert m.stop_distance(1.0, rolling=True) == pytest.approx(1.92, abs=0.01)
    t = np.linspace(0, 2, 200001)
    d, v = m.kicked(4.0, t)
    assert v[np.searchsorted(d, 1.5)] == pytest.approx(2.65, abs=0.02)


@pytest.mark.parametrize("suffix", [".json", ".toml"])
def test_model_file_round_trip(tmp_path, suffix):
    m = BallModel(-2.5, -0.3, 0.7)
    path = save_ball_model(m, tmp_path / f"ball{suffix}", source="test", fit={"v0": 4.0, "rmse_m": 0.002})
    assert load_ball_model(path) == m


@pytest.mark.parametrize(
    "text, message",
    [
        ('{"a_slide": -3.0, "a_roll": -0.26}', "missing key"),
        ('{"a_slide": -3.0, "a_roll": -0.26, "k_switch": 0.64, "speed": 1}', "unknown key"),
        ('{"a_slide": 3.0, "a_roll": -0.26, "k_switch": 0.64}', "a_slide must be a finite negative"),
        ('{"a_slide": -3.0, "a_roll": -0.26, "k_switch": 1.5}', "k_switch must be in"),
        ('{"a_slide": -3.0, "a_roll": "slow", "k_switch": 0.6}', "a_roll"),
        ('{"a_slide": -3.0, ', "not valid JSON"),
        ("[1, 2]", "must be a table"),
    ],
)
def test_bad_model_files_get_one_line_errors(tmp_path, text, message):
    path = tmp_path / "ball.json"
    path.write_text(text)
    with pytest.raises(ValueError, match=message) as info:
        load_ball_model(path)
    assert str(path) in str(info.value) and "\n" not in str(info.value)


def test_model_file_needs_a_known_suffix(tmp_path):
    (tmp_path / "ball.yaml").write_text("a_slide: -3")
    with pytest.raises(ValueError, match=".json or .toml"):
        load_ball_model(tmp_path / "ball.yaml")
    with pytest.raises(FileNotFoundError):
        load_ball_model(tmp_path / "missing.json")


# --- the fit ---------------------------------------------------------------------------------------------
def _track(model: BallModel, v0: float, noise: float, seed: int, rate: float = 30.0, duration: float = 3.5,
           heading: float = 0.4, kick_at: float = 0.3):
    rng = np.random.default_rng(seed)
    t = np.arange(0.0, duration, 1 / rate) + rng.uniform(0, 1 / rate)
    tk = kick_at + rng.uniform(0, 1 / rate)
    d, _ = model.kicked(v0, t - tk)
    xy = np.array([-3.5, -1.5]) + np.outer(d, [math.cos(heading), math.sin(heading)])
    return t, xy + rng.normal(0.0, noise, xy.shape)


@pytest.mark.parametrize("seed", range(5))
def test_fit_recovers_the_model_from_a_noisy_track(seed):
    """2 mm noise at 30 Hz (SSL-Vision-like), a 4 m/s kick: each parameter within 10 %."""
    truth = BallModel()
    t, xy = _track(truth, 4.0, 0.002, seed)
    fit = fit_track(t, xy)
    for name in ("a_slide", "a_roll", "k_switch"):
        assert getattr(fit.model, name) == pytest.approx(getattr(truth, name), rel=0.10), name
    assert fit.v0 == pytest.approx(4.0, rel=0.10)
    assert fit.rmse_m < 0.004


@pytest.mark.parametrize("truth", [BallModel(), BallModel(-3.9, -0.35, 0.69), BallModel(-2.0, -0.5, 0.8)], ids=str)
def test_fit_is_exact_on_an_exact_track(truth):
    t, xy = _track(truth, 3.5, 0.0, 0, duration=3.0)
    fit = fit_track(t, xy)
    for name in ("a_slide", "a_roll", "k_switch"):
        assert getattr(fit.model, name) == pytest.approx(getattr(truth, name), rel=0.01), name
    assert fit.rmse_m < 1e-4


def test_fit_handles_a_track_that_ends_at_rest():
    truth = BallModel(-3.0, -0.6, 0.7)
    t, xy = _track(truth, 2.5, 0.001, 3, rate=60, duration=4.0)  # stops after 2.7 s
    fit = fit_track(t, xy)
    assert fit.model.a_roll == pytest.approx(-0.6, rel=0.05)


def _bad(kind: str):
    t, xy = _track(BallModel(), 4.0, 0.002, 0)
    if kind == "few":
        return t[:9], xy[:9]
    if kind == "time":
        t = t.copy()
        t[20] = t[19]
        return t, xy
    if kind == "nan":
        xy = xy.copy()
        xy[30, 1] = np.nan
        return t, xy
    if kind == "still":
        return t, np.full_like(xy, 0.5) + np.random.default_rng(0).normal(0, 0.002, xy.shape)
    if kind == "curved":
        d = np.linalg.norm(xy - xy[0], axis=1)
        return t, xy + np.outer(0.02 * d**2, [-math.sin(0.4), math.cos(0.4)])
    if kind == "bounce":
        xy = xy.copy()
        xy[60:] = 2 * xy[60] - xy[60:]
        return t, xy
    raise AssertionError(kind)


@pytest.mark.parametrize(
    "kind, message",
    [("few", "at least 10"), ("time", "not increasing"), ("nan", "not finite"), ("still", "never moves"),
     ("curved", "curved"), ("bounce", "moves back")],
)
def test_bad_tracks_get_one_line_errors(kind, message):
    t, xy = _bad(kind)
    with pytest.raises(ValueError, match=message) as info:
        fit_track(t, xy, "track.csv")
    assert "track.csv" in str(info.value) and "\n" not in str(info.value)


def _write_csv(path, t, xy):
    lines = ["t,x,y"] + [f"{float(a)!r},{float(b)!r},{float(c)!r}" for a, (b, c) in zip(t, xy)]
    path.write_text("\n".join(lines) + "\n")
    return path


def test_calibrate_ball_cli_writes_a_model_the_env_and_robot_config_accept(tmp_path, capsys):
    import gymnasium as gym

    import ssl_blackout_env  # noqa: F401  (registers the ids)

    truth = BallModel(-2.8, -0.3, 0.66)
    csv_path = _write_csv(tmp_path / "kick.csv", *_track(truth, 4.5, 0.002, 7))
    model_path, plot = tmp_path / "kick.toml", tmp_path / "kick.png"
    assert main(["calibrate", "ball", str(csv_path), "--json", "--out", str(model_path), "--plot", str(plot)]) == 0
    out = json.loads(capsys.readouterr().out)
    for key in ("a_slide", "a_roll", "k_switch", "v0", "rmse_m"):
        assert key in out
    assert out["v0"] == pytest.approx(4.5, rel=0.05) and out["a_roll"] == pytest.approx(-0.3, rel=0.1)
    assert plot.stat().st_size > 1000
    fitted = load_ball_model(model_path)
    assert fitted.a_slide == pytest.approx(out["a_slide"])
    env = gym.make("SSLBlackout/GrabBall-v0", ball_model=str(model_path))
    assert env.unwrapped.physics.ball == fitted
    # Default output: next to the track.
    assert main(["calibrate", "ball", str(csv_path)]) == 0
    assert load_ball_model(tmp_path / "kick.ball.json") == fitted


@pytest.mark.parametrize(
    "rows, extra, message",
    [
        ("t,x,y\n0,0,0\n0.1,0.1,0\n", [], "at least 10"),
        ("t,x\n0,0\n", [], "missing y"),
        ("t,x,y\n" + "".join(f"{i / 30},{i / 10},nan\n" for i in range(20)), [], "must be finite"),
        (None, ["--plot", "fit.jpg"], "must end in .png"),
        (None, ["--out", "model.yaml"], ".json or .toml"),
    ],
)
def test_calibrate_ball_cli_errors_are_one_line(tmp_path, capsys, rows, extra, message):
    csv_path = tmp_path / "track.csv"
    if rows is None:
        _write_csv(csv_path, *_track(BallModel(), 4.0, 0.002, 0))
    else:
        csv_path.write_text(rows)
    extra = [str(tmp_path / e) if e.endswith((".jpg", ".yaml")) else e for e in extra]
    assert main(["calibrate", "ball", str(csv_path), *extra]) == 2
    err = capsys.readouterr().err.strip()
    assert message in err and "\n" not in err and "Traceback" not in err


def test_env_takes_a_ball_model_or_its_file(tmp_path):
    from ssl_blackout_env.env import SSLBlackoutEnv

    m = BallModel(-2.0, -0.4, 0.7)
    assert SSLBlackoutEnv(ball_model=m).physics.ball == m
    assert SSLBlackoutEnv(ball_model=save_ball_model(m, tmp_path / "m.json")).physics.ball == m
    assert SSLBlackoutEnv().physics.ball == BallModel()
    with pytest.raises(ValueError, match="ball_model must be"):
        SSLBlackoutEnv(ball_model=0.5)
    with pytest.raises(FileNotFoundError):
        SSLBlackoutEnv(ball_model=tmp_path / "missing.json")
