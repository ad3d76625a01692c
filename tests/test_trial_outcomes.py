"""scripts/trial_outcomes.py (docs/learning.md) runs as documented on a tiny budget."""

from __future__ import annotations

import importlib.util
from pathlib import Path

import pytest

ROOT = Path(__file__).resolve().parents[1]


def _script():
    spec = importlib.util.spec_from_file_location("trial_outcomes", ROOT / "scripts" / "trial_outcomes.py")
    module = importlib.util.module_from_spec(spec)
    spec.loader.exec_module(module)
    return module


def test_counts_every_trial_by_outcome_kicks_and_where_the_ball_ended(capsys):
    script = _script()
    assert script.main(["--policy", "scripted", "--task", "empty_goal", "--episodes", "2", "--no-progress"]) == 0
    rows = capsys.readouterr().out.splitlines()[2:]
    assert sum(int(r.split()[-1]) for r in rows) == 2
    # the scripted policy scores by kicking, so its successes are kicked goals past the goal line
    assert all(r.split()[:2] != ["success", "0"] for r in rows)
    assert script.kicks_band(0) == "0" and script.kicks_band(3) == "1-3" and script.kicks_band(4) == "4+"


def test_a_missing_policy_file_is_a_one_line_error(tmp_path, capsys):
    assert _script().main(["--policy", str(tmp_path / "none.onnx"), "--task", "grab_ball", "--no-progress"]) == 2
    assert "not found" in capsys.readouterr().err


def test_move_to_point_counts_ends_and_final_distances_and_measures_the_motion_near_the_target(capsys):
    script = _script()
    assert script.main(["--policy", "scripted", "--task", "move_to_point", "--field", "division_b", "--rules", "2022",
                        "--episodes", "1", "--no-progress"]) == 0
    lines = capsys.readouterr().out.splitlines()
    # the scripted policy drives there and stands still: the rules' still end, within the tolerance
    assert lines[2].split()[:3] == ["success", "still", "<="] and lines[2].split()[-1] == "1"
    near = lines[-1]
    assert near.startswith("within 0.2 m of the target:") and int(near.split()[6]) > 300
    share = int(near.split()[-2])
    assert share >= 300 * 100 // int(near.split()[6])  # its 10 still seconds (300 steps) lie near the target
    assert script.distance_band(0.1) == "<= 0.1 m" and script.distance_band(0.3) == "0.2-0.5 m"


def test_the_stop_gate_zeroes_small_move_and_turn_commands_only():
    script = _script()
    out = script.gated([0.05, -0.2, -0.09, 0.5, 0.04], 0.1)
    assert out.tolist() == pytest.approx([0.0, -0.2, 0.0, 0.5, 0.04])  # dribbler and kick untouched
    assert script.gated([0.05, 0.0, 0.0, 0.0, 0.0], 0.01).tolist() == pytest.approx([0.05, 0.0, 0.0, 0.0, 0.0])


def test_a_stop_gate_outside_zero_to_one_is_refused(capsys):
    with pytest.raises(SystemExit):
        _script().main(["--policy", "scripted", "--task", "move_to_point", "--stop-gate", "1.5", "--no-progress"])
    assert "--stop-gate must be in [0, 1)" in capsys.readouterr().err
