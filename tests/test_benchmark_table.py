"""scripts/benchmark_table.py (the README's policy table) runs as documented on a tiny budget, with a row per
policy kind whose folder holds a model for the task."""

from __future__ import annotations

import json
import os
import shutil
import subprocess
import sys
from pathlib import Path

ROOT = Path(__file__).resolve().parents[1]


def test_benchmark_table_rows_for_scripted_and_from_scratch(tmp_path):
    scratch = tmp_path / "scratch"
    scratch.mkdir()
    shutil.copy(ROOT / "models" / "policies" / "grab_ball.onnx", scratch / "grab_ball.onnx")
    env = {**os.environ, "PYTHONPATH": str(ROOT)}
    proc = subprocess.run([sys.executable, str(ROOT / "scripts" / "benchmark_table.py"), "--setups",
                           "challenge_2021:2021", "--episodes", "1", "--perception-episodes", "0", "--policies",
                           "scripted", "scratch", "--scratch-models", str(scratch), "--out", str(tmp_path / "out")],
                          cwd=tmp_path, env=env, capture_output=True, text=True, timeout=600)
    assert proc.returncode == 0, proc.stderr[-2000:]
    rows = json.loads((tmp_path / "out" / "table.json").read_text())
    got = sorted((r["policy"], r["task"]) for r in rows)
    assert got == [("learned (from scratch)", "grab_ball"), ("scripted", "defended_goal"), ("scripted", "empty_goal"),
                   ("scripted", "grab_ball")]
    assert all(r["episodes"] == 1 for r in rows)
    assert "| learned (from scratch) |" in (tmp_path / "out" / "table.md").read_text()


def test_tasks_limits_the_rows_and_skips_a_setup_without_them(tmp_path):
    env = {**os.environ, "PYTHONPATH": str(ROOT)}
    proc = subprocess.run([sys.executable, str(ROOT / "scripts" / "benchmark_table.py"), "--setups",
                           "challenge_2021:2021", "division_b:2020", "--episodes", "1", "--perception-episodes", "0",
                           "--policies", "scripted", "--tasks", "move_to_point", "--out", str(tmp_path / "out")],
                          cwd=tmp_path, env=env, capture_output=True, text=True, timeout=600)
    assert proc.returncode == 0, proc.stderr[-2000:]
    rows = json.loads((tmp_path / "out" / "table.json").read_text())
    assert [(r["field"], r["rules"], r["task"]) for r in rows] == [("division_b", "2020", "move_to_point")]
