"""scripts/bench_localiser.py (documented in the README and docs/self_localisation.md) runs as documented on a
tiny budget; ``--set`` adds a configuration and refuses what is not a LocaliserConfig field."""

from __future__ import annotations

import os
import subprocess
import sys
from pathlib import Path

ROOT = Path(__file__).resolve().parents[1]


def _run(*args: str, tmp_path) -> subprocess.CompletedProcess:
    env = {**os.environ, "PYTHONPATH": str(ROOT)}
    return subprocess.run([sys.executable, str(ROOT / "scripts" / "bench_localiser.py"), *args], cwd=tmp_path,
                          env=env, capture_output=True, text=True, timeout=300)


def test_a_row_per_configuration_with_the_mean_step_time(tmp_path):
    proc = _run("--field", "challenge_2021", "--runs", "1", "--steps", "60", "--set", "particle_every=2",
                tmp_path=tmp_path)
    assert proc.returncode == 0, proc.stderr[-2000:]
    header, *rows = proc.stdout.splitlines()[1:]
    assert header.split()[:6] == ["field", "config", "ms", "med", "ms", "p90"] and "mean" in header
    assert [r.split()[1] for r in rows] == ["default", "particle_every=2"]
    for r in rows:
        med, p90, mean = (float(v) for v in r.split()[2:5])
        assert 0 < med <= p90 and mean > 0


def test_set_refuses_an_unknown_field_and_a_bad_value(tmp_path):
    for bad, said in (("particle_evry=2", "LocaliserConfig field"), ("particle_every=two", "not of type int"),
                      ("particle_every=0", "must be an integer >= 1")):
        proc = _run("--runs", "1", "--steps", "5", "--set", bad, tmp_path=tmp_path)
        assert proc.returncode != 0 and said in proc.stderr and "Traceback" not in proc.stderr


def test_localiser_in_env_runs_as_documented(tmp_path):
    """scripts/localiser_in_env.py (docs/self_localisation.md): a row per task, the localiser built as the env
    builds it."""
    env = {**os.environ, "PYTHONPATH": str(ROOT)}
    proc = subprocess.run([sys.executable, str(ROOT / "scripts" / "localiser_in_env.py"), "--field", "challenge_2021",
                           "--task", "grab_ball", "--episodes", "1"], cwd=tmp_path, env=env, capture_output=True,
                          text=True, timeout=300)
    assert proc.returncode == 0, proc.stderr[-2000:]
    row = proc.stdout.splitlines()[1].split()
    assert row[0] == "grab_ball" and int(row[1]) > 0 and 0.0 <= float(row[5]) <= 1.0
