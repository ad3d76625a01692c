import pytest

from ssl_blackout.cli import GROUPS, build_parser, main


def test_help_lists_groups(capsys):
    with pytest.raises(SystemExit) as exc:
        main(["--help"])
    assert exc.value.code == 0
    out = capsys.readouterr().out
    for name in GROUPS:
        assert name in out


def test_no_command_prints_help_and_fails(capsys):
    assert main([]) == 2
    assert "usage" in capsys.readouterr().out


def test_group_without_subcommand_fails(capsys):
    for group in GROUPS:
        assert main([group]) == 2


def test_parser_builds():
    assert build_parser().prog == "ssl-blackout"


def test_every_layer_registers_its_subcommands():
    parser = build_parser()
    top = next(a for a in parser._actions if a.dest == "command")
    assert {"demo", "benchmark", "run", "calibrate", "train", "eval"} <= set(top.choices)
    train = next(a for a in top.choices["train"]._actions if a.dest == "train_command")
    assert {"detector", "policy"} <= set(train.choices)


def test_eval_detector_synthetic_frames_come_from_the_simulator():
    """The root wires the simulator's rendered frames into perception's detector commands; perception alone
    refuses --synthetic with a one-line reason."""
    import argparse

    from perception import detector_cli
    from ssl_blackout.cli import rendered_frames
    from ssl_blackout_env.synthetic_frames import render_items

    args = build_parser().parse_args(["eval", "detector", "--synthetic", "2"])
    assert args.synthetic_frames is rendered_frames
    a, b = rendered_frames(2, 5), render_items(2, 5)
    assert all((x.image == y.image).all() and (x.boxes == y.boxes).all() for x, y in zip(a, b))

    top = argparse.ArgumentParser().add_subparsers()
    groups = {"train": top.add_parser("train").add_subparsers(), "eval": top.add_parser("eval").add_subparsers()}
    detector_cli.register(groups)
    alone = top.choices["eval"]._subparsers._group_actions[0].choices["detector"].parse_args(["--synthetic", "2"])
    with pytest.raises(ValueError, match="--synthetic needs a source of rendered frames"):
        alone.func(alone)


BLOCK_SIMULATOR = """
import sys
class _Block:
    def find_spec(self, name, path=None, target=None):
        if name.split(".")[0] in ("pymunk", "torch", "gymnasium", "stable_baselines3"):
            raise ModuleNotFoundError(f"No module named {name!r} (blocked)", name=name)
        return None
sys.meta_path.insert(0, _Block())
from ssl_blackout.cli import main
sys.exit(main(sys.argv[1:]))
"""


def test_root_command_line_works_without_the_simulator():
    """On a robot without gymnasium / pymunk: ``ssl-blackout run`` is there, ``demo`` and ``benchmark`` are left out."""
    import subprocess
    import sys
    from pathlib import Path

    root = Path(__file__).resolve().parents[1]
    proc = subprocess.run([sys.executable, "-c", BLOCK_SIMULATOR, "--help"], capture_output=True, text=True,
                          cwd=root, timeout=120)
    assert proc.returncode == 0, proc.stderr[-2000:]
    assert "run" in proc.stdout and "demo" not in proc.stdout and "benchmark" not in proc.stdout
    proc = subprocess.run([sys.executable, "-c", BLOCK_SIMULATOR, "run", "--help"], capture_output=True, text=True,
                          cwd=root, timeout=120)
    assert proc.returncode == 0 and "--replay" in proc.stdout


def test_rules_on_every_command_that_runs_trials():
    parser = build_parser()
    for argv in (["benchmark", "--rules", "2020"], ["train", "policy", "--task", "grab_ball", "--out", "x", "--rules", "2021"],
                 ["demo", "--rules", "2022"], ["run", "--sim", "--rules", "2022", "--field", "lab.toml"]):
        assert parser.parse_args(argv).rules == argv[argv.index("--rules") + 1]
    with pytest.raises(SystemExit):
        parser.parse_args(["benchmark", "--rules", "2019"])


def test_demo_with_rules_runs_the_editions_tasks(tmp_path):
    from ssl_blackout_env.demo_cli import demo

    summaries = demo("all", str(tmp_path), controller="random", fmt="png", max_steps=3, rules="2022")
    assert [s["env_id"] for s in summaries][:2] == ["SSLBlackout/GrabBall-v0", "SSLBlackout/ScoreEmptyGoal-v0"]
    assert "SSLBlackout/ScoreDefendedGoal-v0" not in [s["env_id"] for s in summaries]
    assert all(s["rules"] == "2022" for s in summaries)
