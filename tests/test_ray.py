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
from policies.benchmark import BenchmarkConfig, markdown_table, run_benchmark  # noqa: E402
from policies.ray_benchmark import connect, run_benchmark_ray  # noqa: E402
from ssl_blackout_env.cli import main  # noqa: E402


def test_nothing_imports_ray_unless_asked():
    code = ("import sys; import policies.cli, policies.benchmark, hardware.runner, hardware.cli; "
            "from ssl_blackout_env.cli import build_parser; build_parser(); "
            "print('ray' in sys.modules)")
    out = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True, check=True,
                         cwd=Path(__file__).resolve().parents[1])
    assert out.stdout.strip() == "False"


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
        with pytest.raises(RuntimeError, match="broken.onnx / grab_ball / seed 0 failed"):
            run_benchmark_ray(config, progress=False, max_retries=0)


def test_a_worker_node_killed_mid_benchmark(monkeypatch):
    """Two nodes of one CPU; the worker node dies once it has delivered a result and three trials are in
    (it holds trials in flight then: a few per CPU are): Ray runs them again on the head node, and every
    trial is counted once, with the serial run's result."""
    from ray.cluster_utils import Cluster

    config = BenchmarkConfig(tasks=("grab_ball",), episodes=24, workers=1)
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
    assert killed_at and killed_at[0] < 24 and not worker.any_processes_alive()
    print("trials per node before the kill / in all:", killed_at, [nodes.count(n) for n in set(nodes)])
    assert len(nodes) == 24
    assert report["results"]["scripted"]["grab_ball"]["seeds"] == list(range(24))
    assert report["results"]["scripted"]["grab_ball"]["episodes"] == 24
    assert report["trials"] == serial["trials"]
