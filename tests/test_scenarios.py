"""Scenario files: the shipped file, env.reset from a scenario, validation, and the benchmark over scenarios."""

from __future__ import annotations

import copy
import json
import math
from pathlib import Path

import gymnasium as gym
import numpy as np
import pytest

import ssl_blackout_env  # noqa: F401
from perception.field import CHALLENGE_2021
from policies.benchmark import run_scenarios, scenarios_table
from ssl_blackout_env.scenarios import load_scenarios, parse_scenario

ROOT = Path(__file__).resolve().parents[1]
SHIPPED = ROOT / "scenarios" / "challenge_2021.json"

E1 = {"name": "e1", "task": "empty_goal", "robot": {"x": 1.2, "y": 1.1, "heading_deg": -120.0}, "ball": {"x": 0.3, "y": -0.8}}
D1 = {"name": "d1", "task": "defended_goal", "robot": {"x": 0.6, "y": -1.2, "heading_deg": 45.0},
      "ball": {"x": 1.9, "y": 0.5}, "defender": {"x": 2.97, "y": -0.25, "heading_deg": 170.0}}
G1 = {"name": "g1", "task": "grab_ball", "robot": {"x": 1.0, "y": 0.0, "heading_deg": 0.0}, "ball": {"x": 1.6, "y": 0.0}}


def write(tmp_path, scenarios, field="challenge_2021", rules="2021", name="s.json"):
    path = tmp_path / name
    path.write_text(json.dumps({"field": field, "rules": rules, "scenarios": scenarios}))
    return path


def test_the_shipped_file_has_three_scenarios_per_stage():
    sf = load_scenarios(SHIPPED)
    assert sf.field is CHALLENGE_2021 and sf.rules == "2021"
    for task in ("grab_ball", "empty_goal", "defended_goal"):
        assert sum(s.task == task for s in sf.scenarios) >= 3


def test_the_shipped_division_b_file_has_three_scenarios_per_2022_stage():
    sf = load_scenarios(ROOT / "scenarios" / "division_b_2022.json")
    assert sf.field.name == "division_b" and sf.rules == "2022"
    for task in ("grab_ball", "empty_goal", "move_to_point"):
        assert sum(s.task == task for s in sf.scenarios) == 3


def test_reset_from_a_scenario_places_exactly_that_start():
    env = gym.make("SSLBlackout/ScoreDefendedGoal-v0", field="challenge_2021")
    env.reset(seed=0, options={"scenario": D1})
    s = env.unwrapped.scene()
    assert np.allclose(s.ego, [0.6, -1.2, math.radians(45.0)]) and np.allclose(s.ball[:2], [1.9, 0.5])
    assert np.allclose(s.robots[0], [2.97, -0.25, math.radians(170.0)]) and s.target_side == 1
    for _ in range(5):
        obs_a = env.step(np.zeros(5, np.float32))[0]
    env.reset(seed=1, options={"scenario": D1})
    assert np.allclose(env.unwrapped.scene().ego, s.ego)  # the seed varies the noise, not the start
    for _ in range(5):
        obs_b = env.step(np.zeros(5, np.float32))[0]
    env.reset(seed=0, options={"scenario": D1})
    for _ in range(5):
        again = env.step(np.zeros(5, np.float32))[0]
    assert np.array_equal(obs_a, again) and not np.array_equal(obs_a, obs_b)
    with pytest.raises(ValueError, match="scenario 'd1' is a defended_goal scenario; this env runs grab_ball"):
        gym.make("SSLBlackout/GrabBall-v0", field="challenge_2021").reset(options={"scenario": D1})


def _broken(entry, path, value):
    e = copy.deepcopy(entry)
    *keys, last = path
    target = e
    for k in keys:
        target = target[k]
    if value is KeyError:
        del target[last]
    else:
        target[last] = value
    return e


@pytest.mark.parametrize("entry, match", [
    (_broken(E1, ["robot", "heading_deg"], KeyError), "scenario 'e1': robot.heading_deg: is missing"),
    (_broken(E1, ["task"], "juggle"), "scenario 'e1': task: must be one of"),
    (_broken(E1, ["ball", "x"], "0.3"), "scenario 'e1': ball.x: must be a finite number, got '0.3'"),
    (_broken(E1, ["ball", "y"], float("nan")), "scenario 'e1': ball.y: must be a finite number, got nan"),
    (_broken(E1, ["ball"], KeyError), "scenario 'e1': ball: is missing"),
    (_broken(E1, ["defender"], {"x": 2.9, "y": 0.0, "heading_deg": 180.0}), "scenario 'e1': defender: not allowed"),
    (_broken(D1, ["defender"], KeyError), "scenario 'd1': defender: is missing"),
    (_broken(E1, ["name"], 3), "scenario #1: name: must be a non-empty string"),
    (_broken(E1, ["ball"], {"x": 1.22, "y": 1.05}), "scenario 'e1': robot: overlaps the ball"),
    (_broken(D1, ["defender"], {"x": 2.98, "y": 0.4, "heading_deg": 180.0}), "scenario 'd1': defender: .* overlaps a goal wall"),
    (_broken(D1, ["defender"], {"x": 0.65, "y": -1.1, "heading_deg": 180.0}), "scenario 'd1': robot: overlaps the defender"),
    (_broken(E1, ["robot", "x"], -0.25), "scenario 'e1': robot: .* lies outside the walls"),
    (_broken(E1, ["ball"], {"x": 3.1, "y": 0.36}), "scenario 'e1': ball: .* overlaps a goal wall"),
])
def test_malformed_scenarios_get_one_line_naming_scenario_and_key(tmp_path, entry, match):
    path = write(tmp_path, [G1, entry])
    with pytest.raises(ValueError, match=match) as exc:
        load_scenarios(path)
    assert "\n" not in str(exc.value) and str(path) in str(exc.value)


def test_a_robot_may_overlap_the_goal_line_and_stand_in_the_goal_mouth():
    entry = _broken(D1, ["robot"], {"x": 3.05, "y": 0.1, "heading_deg": 180.0})
    entry["defender"] = {"x": 2.97, "y": -0.2, "heading_deg": 180.0}
    s = parse_scenario(entry, CHALLENGE_2021)
    assert s.start.robot[0] == 3.05


def test_malformed_files(tmp_path):
    bad = tmp_path / "bad.json"
    bad.write_text("{")
    with pytest.raises(ValueError, match="bad.json: not valid JSON"):
        load_scenarios(bad)
    for data, match in (({"field": "moon", "scenarios": [G1]}, "field: unknown field"),
                        ({"field": "challenge_2021", "rules": "1999", "scenarios": [G1]}, "rules: unknown rules edition"),
                        ({"field": "challenge_2021", "scenarios": []}, "scenarios: must be a non-empty list"),
                        ({"field": "challenge_2021", "scenarios": [G1], "extra": 1}, "extra: unknown key"),
                        ({"field": "challenge_2021", "scenarios": [G1, G1]}, "scenario 'g1': name: used twice"),
                        ({"field": "division_b", "rules": "2022", "scenarios": [D1]},
                         "scenario 'd1': task: the 2022 rules have no score_defended_goal stage")):
        bad.write_text(json.dumps(data))
        with pytest.raises(ValueError, match=match):
            load_scenarios(bad)


def test_a_lab_field_file_next_to_the_scenarios(tmp_path):
    (tmp_path / "lab.toml").write_text('name = "challenge_2021"\nwidth = 3.6\n')
    sf = load_scenarios(write(tmp_path, [G1], field="lab.toml", rules=None))
    assert sf.field.name == "lab" and sf.field.width == 3.6 and sf.edition("grab_ball") == "2021"


def test_benchmark_over_scenarios(tmp_path):
    path = write(tmp_path, [G1, E1])
    report = run_scenarios("scripted", path, repeats=2, workers=1, progress=False)
    assert [r["name"] for r in report["scenarios"]] == ["g1", "e1"]
    for row in report["scenarios"]:
        assert set(row) == {"name", "task", "trials", "mean_points", "max_points", "success_rate", "median_time_s"}
        assert row["trials"] == 2
    assert report["scenarios"][0]["max_points"] == 3 and report["scenarios"][1]["max_points"] == 4
    stage = report["stages"]["empty_goal"]
    assert set(stage) == {"trials", "total_points", "mean_points", "max_points"}
    assert stage["trials"] == 2 and stage["total_points"] == pytest.approx(2 * report["scenarios"][1]["mean_points"])
    assert "| g1 | grab_ball | 2 |" in scenarios_table(report)


def test_cli_refuses_a_bad_file_before_running(tmp_path, capsys):
    from ssl_blackout.cli import main

    path = write(tmp_path, [G1, _broken(E1, ["ball", "x"], "x")])
    assert main(["benchmark", "--scenarios", str(path), "--json"]) == 2
    err = capsys.readouterr().err.strip()
    assert err.count("\n") == 0 and "scenario 'e1': ball.x" in err
    assert main(["benchmark", "--scenarios", str(path), "--rules", "2021"]) == 2
    assert "--rules does not go with --scenarios" in capsys.readouterr().err
