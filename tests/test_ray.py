"""The benchmark on Ray: a local Ray and a simulated two-node cluster (``ray.cluster_utils.Cluster``) with a
worker node killed mid-benchmark. Skipped without Ray (``pip install -e ".[ray]"``)."""

from __future__ import annotations

import json
import subprocess
import sys
from pathlib import Path

import pytest

ray = pytest.importorskip("ray", reason='Ray is not installed (pip install -e ".[ray]")')

from policies import ray_benchmark  # noqa: E402
from policies.benchmark import BenchmarkConfig, make_env, markdown_table, run_benchmark  # noqa: E402
from policies.ray_benchmark import connect, run_benchmark_ray  # noqa: E402
from ssl_blackout.cli import main  # noqa: E402


def test_nothing_imports_ray_unless_asked():
    code = ("import sys; import policies.cli, policies.benchmark, hardware.runner, hardware.cli; "
            "from ssl_blackout.cli import build_parser; build_parser(); "
            "print('ray' in sys.modules)")
    out = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True, check=True,
                         cwd=Path(__file__).resolve().parents[1])
    assert out.stdout.strip() == "False"


def test_sweep_grid_and_bad_values():
    from policies.ray_train import SweepConfig, trial_name
    from policies.train import TrainConfig

    base = TrainConfig(task="grab_ball", timesteps=4096, eval_freq=1024, seed=3, learning_rate=1e-4)
    grid = SweepConfig(base, seeds=(0, 1), ent_coefs=(0.0, 0.01, 0.1)).grid()
    assert len(grid) == 6 and grid[1] == {"seed": 0, "learning_rate": 1e-4, "ent_coef": 0.01, "bc_episodes": 0}
    assert len({trial_name(g) for g in grid}) == 6
    assert SweepConfig(base).grid() == [{"seed": 3, "learning_rate": 1e-4, "ent_coef": 0.0, "bc_episodes": 0}]
    with pytest.raises(ValueError, match="entropy"):
        SweepConfig(base, ent_coefs=(-1.0,))
    with pytest.raises(ValueError, match="learning rates"):
        SweepConfig(base, learning_rates=(0.0,))
    with pytest.raises(ValueError, match="--eval-freq"):
        SweepConfig(TrainConfig(task="grab_ball", timesteps=100, eval_freq=1024))
    with pytest.raises(ValueError, match="--asha-grace"):
        SweepConfig(base, grace=10_000)


def test_cli_sweep_options_need_ray(capsys, tmp_path):
    code = main(["train", "policy", "--task", "grab_ball", "--out", str(tmp_path), "--sweep-seed", "0", "1"])
    assert code == 2 and "--sweep-seed need --ray" in capsys.readouterr().err


class TestLocalRay:
    @pytest.fixture(scope="class", autouse=True)
    @classmethod
    def local_ray(cls):
        assert connect(None, num_cpus=2)
        yield
        ray.shutdown()

    def test_trials_and_report_match_the_serial_run(self):
        config = BenchmarkConfig(tasks=("grab_ball", "defended_goal"), episodes=3, seed=7, workers=1)
        serial = run_benchmark(config, progress=False)
        seen = []
        on_ray = run_benchmark_ray(config, progress=False, on_result=seen.append)
        assert on_ray["trials"] == serial["trials"]
        assert on_ray == serial
        assert markdown_table(on_ray) == markdown_table(serial)
        assert sorted((r.task, r.seed) for r in seen) == sorted(
            (t, s) for t in ("grab_ball", "defended_goal") for s in (7, 8, 9))

    def test_cli_ray_gives_the_serial_json(self, capsys):
        args = ["benchmark", "--task", "grab_ball", "--episodes", "4", "--json"]
        assert main(args + ["--workers", "1"]) == 0
        serial = json.loads(capsys.readouterr().out)
        assert main(args + ["--ray"]) == 0
        assert json.loads(capsys.readouterr().out) == serial

    def test_a_failing_trial_stops_the_benchmark_with_its_name(self, tmp_path):
        bad = tmp_path / "broken.onnx"
        bad.write_bytes(b"not a model")
        config = BenchmarkConfig(policies=(str(bad),), tasks=("grab_ball",), episodes=2)
        with pytest.raises(RuntimeError, match=r"broken.onnx / grab_ball / seed [01] failed: .*cannot load ONNX policy"):
            run_benchmark_ray(config, progress=False, max_retries=0)

    def test_sweep_stops_the_lagging_trial_and_exports_the_best(self, tmp_path):
        """Two trials in turn: a warm start from 20 scripted demonstrations (1 of 4 evaluation starts
        succeeds before RL) and one from scratch (none does); ASHA stops the second at its first rung (2048
        steps, still the initial networks), the first runs to the end and is the sweep's ONNX. The seed picks
        initial networks for which this holds: seed 1 with the self-localiser's pose in the observation (seed 0
        gives the warm start no success at the first rung then; seeds 1 and 2 do)."""
        from policies.onnx_policy import OnnxPolicy
        from policies.ray_train import SweepConfig, run_sweep
        from policies.train import TrainConfig

        base = TrainConfig(task="grab_ball", timesteps=4096, n_envs=2, eval_freq=2048, eval_episodes=4,
                           checkpoint_freq=100_000, bc_epochs=30, seed=1, out=str(tmp_path / "sweep"))
        sweep = SweepConfig(base, bc_episodes=(20, 0), grace=2048, max_concurrent=1)
        summary = run_sweep(sweep, verbose=0)
        warm, cold = summary["trials"]
        assert (warm["bc_episodes"], cold["bc_episodes"]) == (20, 0)
        assert warm["finished"] and warm["timesteps"] == 4096 and warm["best_eval"]["successes"] >= 1
        assert cold["stopped_early"] and not cold["finished"] and cold["timesteps"] == 2048
        assert cold["best_eval"]["successes"] == 0
        assert summary["best"] == warm["name"]
        onnx = Path(summary["onnx"])
        assert onnx.read_bytes() == (Path(warm["dir"]) / "grab_ball.onnx").read_bytes()
        policy = OnnxPolicy(onnx)
        assert policy.metadata["task"] == "grab_ball" and policy.metadata["bc_episodes"] == 20
        obs, _ = make_env("grab_ball", "state", "challenge_2021").reset(seed=0)
        assert policy(obs).shape == (5,)
        saved = json.loads((onnx.parent / "sweep.json").read_text())
        assert [t["name"] for t in saved["trials"]] == [warm["name"], cold["name"]]
        with pytest.raises(ValueError, match="not empty"):
            run_sweep(sweep, verbose=0)


def test_a_worker_node_killed_mid_benchmark(monkeypatch):
    """Two nodes of one CPU; the worker node dies once it has delivered a result and three trials are in
    (it holds trials in flight then: a few per CPU are): Ray runs them again on the head node, and every
    trial is counted once, with the serial run's result."""
    from ray.cluster_utils import Cluster

    # Enough trials that the worker node, slow to start its worker process on a loaded machine, still
    # delivers one while trials are left (with 24, the head node ran 23 before the worker's first result).
    n = 72
    config = BenchmarkConfig(tasks=("grab_ball",), episodes=n, workers=1)
    serial = run_benchmark(config, progress=False)

    cluster = Cluster(initialize_head=True, head_node_args={"num_cpus": 1, "include_dashboard": False})
    worker = cluster.add_node(num_cpus=1)
    cluster.wait_for_nodes()
    nodes: list[str] = []
    stream = ray_benchmark.stream_trials

    def recording(jobs, max_retries):
        for job, result, node in stream(jobs, max_retries):
            nodes.append(node)
            yield job, result, node

    monkeypatch.setattr(ray_benchmark, "stream_trials", recording)
    killed_at: list[int] = []

    def on_result(_):
        if not killed_at and len(nodes) >= 3 and worker.node_id in nodes:
            killed_at.append(len(nodes))
            cluster.remove_node(worker, allow_graceful=False)

    try:
        ray.init(address=cluster.address, logging_level="WARNING")
        report = run_benchmark_ray(config, progress=False, on_result=on_result)
    finally:
        ray.shutdown()
        cluster.shutdown()
    assert killed_at and killed_at[0] < n and not worker.any_processes_alive()
    print("trials per node before the kill / in all:", killed_at, [nodes.count(n) for n in set(nodes)])
    assert len(nodes) == n
    assert report["results"]["scripted"]["grab_ball"]["seeds"] == list(range(n))
    assert report["results"]["scripted"]["grab_ball"]["episodes"] == n
    assert report["trials"] == serial["trials"]
