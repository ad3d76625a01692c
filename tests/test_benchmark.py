"""Benchmark statistics, report files, the CLI and bad inputs."""

from __future__ import annotations

import json
import math

import numpy as np
import pytest

from policies.benchmark import (
    BenchmarkConfig,
    TrialResult,
    expand_tasks,
    markdown_table,
    pose_error,
    rank,
    run_benchmark,
    run_trial,
    summarise,
    wilson_interval,
    write_report,
)
from perception.pose_belief import UNKNOWN_POSE, PoseBelief, PoseHypothesis
from ssl_blackout.cli import main


def test_wilson_interval_known_cases():
    # Wilson score interval, z = 1.96: 8 of 10 -> [0.4902, 0.9433]; 0 of 10 -> [0, 0.2775].
    lo, hi = wilson_interval(8, 10)
    assert lo == pytest.approx(0.4902, abs=1e-4) and hi == pytest.approx(0.9433, abs=1e-4)
    lo, hi = wilson_interval(0, 10)
    assert lo == 0.0 and hi == pytest.approx(0.2775, abs=1e-4)
    lo, hi = wilson_interval(10, 10)
    assert hi == pytest.approx(1.0) and lo == pytest.approx(0.7225, abs=1e-4)
    assert wilson_interval(0, 0) == (0.0, 1.0)
    with pytest.raises(ValueError):
        wilson_interval(3, 2)


def _trial(seed, success, time_s, points, outcome=None):
    return TrialResult("grab_ball", seed, success, time_s, points, outcome or ("success" if success else "timeout"), 10)


def test_summary_statistics():
    trials = [_trial(0, True, 2.0, 3), _trial(1, True, 4.0, 3), _trial(2, False, 60.0, 1),
              _trial(3, False, 3.0, 0, "robot_left_field"), _trial(4, True, 10.0, 3)]
    s = summarise(trials)
    assert s["success_rate"] == pytest.approx(0.6)
    assert s["ci95"] == pytest.approx(list(wilson_interval(3, 5)))
    assert s["median_time_s"] == pytest.approx(4.0)  # over successful trials only
    assert s["p90_time_s"] == pytest.approx(8.8)
    assert s["mean_points"] == pytest.approx(2.0)
    assert s["failure_reasons"] == {"robot_left_field": 1, "timeout": 1}


def test_move_to_point_distance_statistics_and_rank():
    trials = [TrialResult("move_to_point", i, d <= 0.1, 20.0, 0, "success" if d <= 0.1 else "off_target", 600,
                          distance_m=d)
              for i, d in enumerate([0.02, 0.05, 0.08, 0.3, 1.0])]
    s = summarise(trials)
    assert s["median_distance_m"] == pytest.approx(0.08) and s["p90_distance_m"] == pytest.approx(0.72)
    assert s["mean_distance_m"] == pytest.approx(0.29) and s["failure_reasons"] == {"off_target": 2}
    assert "median_distance_m" not in summarise([_trial(0, True, 2.0, 3)])
    entries = [{"policy": "far", "mean_points": 0.0, "median_time_s": 5.0, "median_distance_m": 0.4},
               {"policy": "near", "mean_points": 0.0, "median_time_s": 9.0, "median_distance_m": 0.05}]
    assert [e["policy"] for e in rank(entries)] == ["near", "far"]


def test_rank_by_points_then_time():
    entries = [
        {"policy": "a", "mean_points": 2.0, "median_time_s": 3.0},
        {"policy": "b", "mean_points": 3.0, "median_time_s": 9.0},
        {"policy": "c", "mean_points": 3.0, "median_time_s": 5.0},
        {"policy": "d", "mean_points": 3.0, "median_time_s": None},
    ]
    assert [e["policy"] for e in rank(entries)] == ["c", "b", "d", "a"]


def test_run_benchmark_report_and_files(tmp_path):
    config = BenchmarkConfig(tasks=("grab_ball",), episodes=2, field_name="challenge_2021", workers=1)
    report = run_benchmark(config, progress=False)
    s = report["results"]["scripted"]["grab_ball"]
    for key in ("success_rate", "ci95", "median_time_s", "p90_time_s", "mean_points", "failure_reasons", "episodes"):
        assert key in s
    assert s["episodes"] == 2 and s["seeds"] == [0, 1]
    assert 0.0 <= s["ci95"][0] <= s["success_rate"] <= s["ci95"][1] <= 1.0
    assert report["ranking"]["grab_ball"] == ["scripted"]
    paths = write_report(report, tmp_path)
    loaded = json.loads(paths["json"].read_text())
    assert loaded["results"]["scripted"]["grab_ball"]["success_rate"] == s["success_rate"]
    assert "| scripted | grab_ball | 2021 | state | 3.00 / 3 (100 %) |" in paths["markdown"].read_text()
    assert s["max_points"] == 3 and s["points_fraction"] == pytest.approx(s["mean_points"] / 3)
    assert report["config"]["rules"] == {"grab_ball": "2021"}  # the half field's edition
    assert paths["plot"].stat().st_size > 1000
    assert markdown_table(report).count("\n") == 3
    assert set(s["pose_error_m"]) == {"median", "p90"} and set(s["heading_error_deg"]) == {"median", "p90"}
    trial = loaded["trials"]["scripted"]["grab_ball"][0]
    assert "pose_errors_m" not in trial and trial["pose_steps"] == trial["steps"] + 1


def test_parallel_trials_match_serial_ones():
    serial = run_benchmark(BenchmarkConfig(tasks=("grab_ball",), episodes=2, field_name="challenge_2021", workers=1),
                           progress=False)
    parallel = run_benchmark(BenchmarkConfig(tasks=("grab_ball",), episodes=2, field_name="challenge_2021", workers=2),
                             progress=False)
    assert serial["trials"] == parallel["trials"]


def test_config_rejects_bad_input(tmp_path):
    with pytest.raises(ValueError, match="unknown task"):
        BenchmarkConfig(tasks=("juggle",))
    with pytest.raises(ValueError, match="obs mode"):
        BenchmarkConfig(obs_mode="telepathy")
    with pytest.raises(ValueError, match="episodes"):
        BenchmarkConfig(episodes=0)
    with pytest.raises(ValueError, match="unknown field"):
        BenchmarkConfig(field_name="moon")
    with pytest.raises(FileNotFoundError, match="not found"):
        BenchmarkConfig(policies=(str(tmp_path / "missing.onnx"),))
    with pytest.raises(ValueError, match="the 2022 rules have no score_defended_goal stage"):
        BenchmarkConfig(tasks=("defended_goal",), field_name="division_b", rules="2022")
    with pytest.raises(ValueError, match="policy must be"):
        BenchmarkConfig(policies=("model.pkl",))
    with pytest.raises(FileNotFoundError, match="no grab_ball.onnx"):
        BenchmarkConfig(policies=(str(tmp_path),), tasks=("grab_ball",))


def test_cli_benchmark_json(capsys, tmp_path):
    code = main(["benchmark", "--policy", "scripted", "--task", "grab_ball", "--episodes", "2", "--workers", "1",
                 "--field", "challenge_2021", "--json", "--out", str(tmp_path)])
    assert code == 0
    out = json.loads(capsys.readouterr().out)
    assert set(out["results"]["scripted"]["grab_ball"]) >= {"success_rate", "ci95", "median_time_s", "mean_points"}
    assert (tmp_path / "benchmark.json").is_file() and (tmp_path / "success_vs_time.png").is_file()


def test_cli_benchmark_bad_inputs(capsys, tmp_path):
    assert main(["benchmark", "--policy", str(tmp_path / "nope.onnx"), "--task", "grab_ball", "--episodes", "1"]) == 2
    assert "not found" in capsys.readouterr().err
    with pytest.raises(SystemExit):
        main(["benchmark", "--task", "juggle"])
    assert main(["benchmark", "--episodes", "0", "--task", "grab_ball"]) == 2


def test_cli_train_policy_is_registered(capsys):
    with pytest.raises(SystemExit) as exc:
        main(["train", "policy", "--help"])
    assert exc.value.code == 0
    out = capsys.readouterr().out
    assert "--algo" in out and "--timesteps" in out and "--bc-episodes" in out


def test_noise_model_file(tmp_path):
    from policies.benchmark import load_noise_model

    with pytest.raises(FileNotFoundError, match="noise model"):
        BenchmarkConfig(noise_model=str(tmp_path / "none.json"))
    bad = tmp_path / "bad.json"
    bad.write_text("[1, 2]")
    with pytest.raises(ValueError, match="JSON object"):
        load_noise_model(bad)
    good = tmp_path / "quiet.json"
    good.write_text(json.dumps({"enabled": True, "radial_per_m2": 0.0}))
    assert load_noise_model(good).radial_per_m2 == 0.0
    report = run_benchmark(BenchmarkConfig(tasks=("grab_ball",), episodes=1, field_name="challenge_2021", workers=1,
                                           noise_model=str(good)), progress=False)
    assert report["config"]["noise_model"] == str(good)


def test_rules_choose_the_tasks_and_score_the_trials():
    assert "defended_goal" not in expand_tasks("all", "2022") and expand_tasks("all", "2022")[:2] == ("grab_ball", "empty_goal")
    assert set(expand_tasks("all", "2021")) >= {"grab_ball", "empty_goal", "defended_goal"}
    report = run_benchmark(BenchmarkConfig(tasks=("empty_goal",), episodes=1, field_name="division_b", rules="2020",
                                           workers=1), progress=False)
    assert report["config"]["rules"] == {"empty_goal": "2020"}


def _belief(x, y, theta, known=True):
    return PoseBelief((PoseHypothesis(x, y, theta, np.eye(3) * 0.01),), known=known)


def test_pose_error_of_a_constructed_case():
    # 0.3 m and 0.4 m apart: 0.5 m; headings 170 and -170 degrees: 20 degrees across the wrap.
    truth = (1.3, 2.4, math.radians(-170))
    dist, head = pose_error(_belief(1.0, 2.0, math.radians(170)), truth)
    assert dist == pytest.approx(0.5) and head == pytest.approx(20.0)
    assert pose_error(_belief(1.0, 2.0, 0.0, known=False), truth) is None
    assert pose_error(UNKNOWN_POSE, truth) is None and pose_error(None, truth) is None


def test_pose_summary_pools_the_known_steps_of_all_trials():
    def trial(seed, pos, head, steps):
        return TrialResult("grab_ball", seed, True, 1.0, 3.0, "success", steps - 1, 3,
                           pose_steps=steps, pose_errors_m=pos, heading_errors_deg=head)

    results = [trial(0, (0.1, 0.2, 0.3), (1.0, 2.0, 3.0), 4), trial(1, tuple(0.01 * k for k in range(7)),
                                                                     (0.5,) * 7, 16)]
    s = summarise(results)
    pooled = np.array([0.1, 0.2, 0.3, *(0.01 * k for k in range(7))])
    assert s["pose_error_m"] == {"median": pytest.approx(np.median(pooled)), "p90": pytest.approx(np.percentile(pooled, 90))}
    assert s["heading_error_deg"]["median"] == pytest.approx(0.5) and s["pose_known_share"] == pytest.approx(10 / 20)
    none = summarise([trial(0, (), (), 5)])
    assert none["pose_error_m"] == {"median": None, "p90": None} and none["pose_known_share"] == 0.0
    report = {"config": {"obs_mode": "state", "tasks": ["grab_ball"]}, "ranking": {"grab_ball": ["p"]},
              "results": {"p": {"grab_ball": s}}}
    row = markdown_table(report).splitlines()[-1]
    assert f"| {np.median(pooled):.3f} / {np.percentile(pooled, 90):.3f} | 0.5 / 2.1 | 50 % |" in row


def test_the_truth_oracle_has_no_pose_error_and_the_report_keeps_counts():
    import gymnasium as gym

    from policies.benchmark import load_policy

    env = gym.make("SSLBlackout/GrabBall-v0", field="challenge_2021", obs_options={"pose": "truth"})
    r = run_trial(env, load_policy("scripted", "grab_ball", "challenge_2021"), "grab_ball", seed=0)
    assert r.pose_steps == r.steps + 1 and len(r.pose_errors_m) == r.pose_steps
    assert max(r.pose_errors_m) < 1e-4 and max(r.heading_errors_deg) < 1e-3
    # The self-localiser (the default): errors where it is known, and steps where it is not yet.
    plain = run_trial(gym.make("SSLBlackout/GrabBall-v0", field="challenge_2021"),
                      load_policy("scripted", "grab_ball", "challenge_2021"), "grab_ball", seed=0)
    assert plain.pose_steps == plain.steps + 1 and 0 < len(plain.pose_errors_m) < plain.pose_steps
    assert len(plain.heading_errors_deg) == len(plain.pose_errors_m) and min(plain.pose_errors_m) >= 0
