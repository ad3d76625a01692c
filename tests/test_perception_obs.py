"""obs_mode="perception": check_env, determinism, pickling, and agreement with the state mode on the same
episodes within the modelled noise."""

from __future__ import annotations

import pickle
from pathlib import Path

import gymnasium as gym
import numpy as np
import pytest
from gymnasium.utils.env_checker import check_env

import ssl_blackout_env  # noqa: F401  (registers the ids)
from perception.observation import OBS_SIZE, decode

MODEL = Path(__file__).resolve().parents[1] / "models" / "detector.onnx"
GT = {"model": "ground_truth"}
needs_model = pytest.mark.skipif(not MODEL.is_file(), reason="models/detector.onnx not shipped in this checkout")


def make(obs_options=None, env_id="SSLBlackout/ScoreDefendedGoal-v0", **kw):
    return gym.make(env_id, obs_mode="perception", obs_options=obs_options or dict(GT), **kw)


def test_check_env_ground_truth_boxes():
    env = make(dict(GT, domain_randomize=True))
    check_env(env.unwrapped, skip_render_check=True)


@needs_model
def test_check_env_with_shipped_detector():
    env = make({"model": str(MODEL)})
    check_env(env.unwrapped, skip_render_check=True)
    obs, _ = env.reset(seed=0)
    assert obs.shape == (OBS_SIZE,) and env.observation_space.contains(obs)


def test_determinism_and_fresh_arrays():
    actions = np.random.default_rng(0).uniform(-1, 1, (15, 5)).astype(np.float32)
    runs = []
    for _ in range(2):
        env = make(dict(GT, domain_randomize=True))
        obs, _ = env.reset(seed=7)
        seq = [obs]
        for a in actions:
            seq.append(env.step(a)[0])
        runs.append(seq)
    for a, b in zip(*runs):
        assert np.array_equal(a, b)
    assert runs[0][0] is not runs[0][1] and not np.shares_memory(runs[0][1], runs[0][2])


def test_pickle_round_trip():
    env = make()
    env.reset(seed=1)
    clone = pickle.loads(pickle.dumps(env.unwrapped))
    a = np.zeros(5, np.float32)
    assert np.array_equal(env.unwrapped.step(a)[0], clone.step(a)[0])


def test_bad_options_raise():
    with pytest.raises(ValueError, match="domain_randomize"):
        make(dict(GT, domain_randomize="yes"))
    with pytest.raises(ValueError, match="hint_sigma"):
        make(dict(GT, hint_sigma=-1.0))
    with pytest.raises(ValueError, match="renderer_config"):
        make(dict(GT, renderer_config={"supersample": 2}))


def _agreement(obs_options: dict, seeds, steps: int) -> tuple[int, list[str]]:
    """Run state and perception mode on the same episodes with the same actions; count slot comparisons
    where both see the object and list those that disagree beyond 4 combined sigmas (+ 2 cm)."""
    compared, bad = 0, []
    for seed in seeds:
        state = gym.make("SSLBlackout/ScoreDefendedGoal-v0", obs_mode="state")
        perc = make(obs_options)
        o_s, _ = state.reset(seed=seed)
        o_p, _ = perc.reset(seed=seed)
        assert np.allclose(perc.unwrapped.scene().ego, state.unwrapped.scene().ego)
        rng = np.random.default_rng(seed)
        for k in range(steps):
            a = np.array([rng.uniform(-0.3, 0.6), rng.uniform(-0.3, 0.3), rng.uniform(-0.4, 0.4), 0, 0], np.float32)
            o_s, _, ended, _, _ = state.step(a)
            o_p = perc.step(a)[0]
            s_slots, s_prop, _ = decode(o_s)
            p_slots, p_prop, _ = decode(o_p)
            assert s_prop.time_left == pytest.approx(p_prop.time_left)
            for name in ("ball", "goal_centre", "robot"):
                s, p = s_slots[name], p_slots[name]
                if not (s.visible and p.visible):
                    continue
                compared += 1
                tol = 4 * np.hypot(s.sigma, p.sigma) + 0.02
                err = float(np.hypot(s.x - p.x, s.y - p.y))
                if err > tol:
                    bad.append(f"seed {seed} step {k} {name}: {err:.3f} m > {tol:.3f} m")
            if ended:  # the same world in both modes: the trial is over (a step after it raises)
                break
    return compared, bad


def test_state_and_perception_agree_within_modelled_noise():
    # seeds whose starts put the ball, a goal or the defender in view within the 40 steps
    compared, bad = _agreement(dict(GT), (4, 17, 20), 40)
    assert compared >= 40
    assert len(bad) <= 0.05 * compared, bad


@needs_model
def test_state_and_perception_agree_with_detector():
    compared, bad = _agreement({"model": str(MODEL)}, (4, 20), 30)
    assert compared >= 20
    assert len(bad) <= 0.1 * compared, bad


def test_small_field_sets_goal_assignment_radius():
    env = make(env_id="SSLBlackout/ScoreEmptyGoal-v0", field="challenge_2021")
    # the half field has one goal: any goal seen within its walls (3.6 x 4.6 m) is the target
    assert env.unwrapped.observation_type.pipeline.tracker.config.goal_assign_radius == pytest.approx(np.hypot(3.6, 4.6))
    div_b = make(env_id="SSLBlackout/ScoreEmptyGoal-v0", field="division_b")
    assert div_b.unwrapped.observation_type.pipeline.tracker.config.goal_assign_radius == pytest.approx(4.5)
    obs, _ = env.reset(seed=0)
    assert env.observation_space.contains(obs)


@needs_model
def test_pickle_round_trip_with_shipped_detector():
    """The onnxruntime session is not pickled; the copy loads the detector again and continues identically."""
    env = make({"model": str(MODEL)}, field="challenge_2021")
    env.reset(seed=2)
    a = np.array([0.2, 0.0, 0.5, -1.0, -1.0], np.float32)
    env.unwrapped.step(a)
    clone = pickle.loads(pickle.dumps(env.unwrapped))
    assert clone.observation_type.pipeline.detector is env.unwrapped.observation_type.pipeline.detector  # shared
    for _ in range(3):
        assert np.array_equal(env.unwrapped.step(a)[0], clone.step(a)[0])
