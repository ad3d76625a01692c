"""scripts/bench_policy_step.py (documented in docs/policies.md) runs as documented on a tiny budget."""

from __future__ import annotations

import os
import subprocess
import sys
from pathlib import Path

ROOT = Path(__file__).resolve().parents[1]


def test_bench_policy_step_prints_a_row_per_task(tmp_path):
    env = {**os.environ, "PYTHONPATH": str(ROOT)}
    proc = subprocess.run([sys.executable, str(ROOT / "scripts" / "bench_policy_step.py"), "--field", "division_b",
                           "--rules", "2020", "--episodes", "1", "--repeats", "1", "--task", "grab_ball",
                           "move_to_point"], cwd=tmp_path, env=env, capture_output=True, text=True, timeout=300)
    assert proc.returncode == 0, proc.stderr[-2000:]
    lines = proc.stdout.splitlines()
    reference = lines[1].split()
    assert lines[1].startswith("CPU reference: sum(range(10000)) takes") and float(reference[4]) > 0
    rows = {line.split()[0]: line.split() for line in lines[4:]}
    assert set(rows) == {"grab_ball", "move_to_point"}
    for row in rows.values():
        steps, median, mean = int(row[1]), float(row[2]), float(row[4])
        whole_median, whole_mean = float(row[5]), float(row[7])  # the localiser's step and the policy's
        assert steps > 0 and 0 < median < whole_median and 0 < mean < whole_mean


def test_a_task_the_rules_do_not_play_is_skipped_and_a_bad_edition_refused(tmp_path):
    env = {**os.environ, "PYTHONPATH": str(ROOT)}
    script = str(ROOT / "scripts" / "bench_policy_step.py")
    proc = subprocess.run([sys.executable, script, "--field", "challenge_2021", "--rules", "2021", "--task",
                           "move_to_point", "empty_goal", "--episodes", "1", "--repeats", "1"], cwd=tmp_path, env=env,
                          capture_output=True, text=True, timeout=300)
    assert proc.returncode == 0, proc.stderr[-2000:]
    rows = {line.split()[0]: line for line in proc.stdout.splitlines()[4:]}
    assert rows["move_to_point"] == "move_to_point   skipped: the 2021 rules have no move_to_point stage"
    assert "skipped" not in rows["empty_goal"] and int(rows["empty_goal"].split()[1]) > 0
    proc = subprocess.run([sys.executable, script, "--rules", "2019"], cwd=tmp_path, env=env, capture_output=True,
                          text=True, timeout=300)
    assert proc.returncode == 2 and "invalid choice: '2019'" in proc.stderr
