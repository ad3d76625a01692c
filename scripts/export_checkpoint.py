"""Export a saved model of a training run (``best/best_model.zip`` or a checkpoint) to ONNX with the run's
metadata, and plot the run's learning curve: for a run that ended without finishing (killed, out of memory,
or started before ``--max-hours`` / the clean stop on SIGINT existed).

    python scripts/export_checkpoint.py runs/scratch/grab_ball_ppo/best/best_model.zip \
        --onnx models/policies/scratch/grab_ball.onnx -- <the run's `ssl-blackout train policy` arguments>

The arguments after ``--`` are the run's own (``--out`` names the run folder, whose logs give the plot); the
ONNX metadata records them as the run's end would, with ``exported="checkpoint"`` and the model's steps.
"""

from __future__ import annotations

import argparse
import sys
from pathlib import Path

ROOT = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(ROOT))

from policies.sb3_policy import load_model  # noqa: E402
from policies.scratch import plot_learning_curve  # noqa: E402
from policies.train import add_arguments, config_from_args, export_trained  # noqa: E402


def main(argv: list[str] | None = None) -> int:
    argv = sys.argv[1:] if argv is None else argv
    if "--" not in argv:
        print("export_checkpoint.py: give the run's train policy arguments after --", file=sys.stderr)
        return 2
    split = argv.index("--")
    parser = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    parser.add_argument("model", help="an SB3 .zip of the run")
    parser.add_argument("--onnx", required=True, help="where to write the ONNX policy")
    args = parser.parse_args(argv[:split])
    run_parser = argparse.ArgumentParser(prog="ssl-blackout train policy")
    add_arguments(run_parser)
    config = config_from_args(run_parser.parse_args(argv[split + 1:]))
    try:
        model = load_model(args.model)
    except (FileNotFoundError, ValueError) as exc:
        print(f"export_checkpoint.py: {exc}", file=sys.stderr)
        return 2
    Path(args.onnx).parent.mkdir(parents=True, exist_ok=True)
    onnx = export_trained(model, args.onnx, config, exported="checkpoint", model_timesteps=int(model.num_timesteps))
    run = Path(config.out)
    if run.is_dir():
        curve = plot_learning_curve(run, f"{config.task} {config.algo} seed {config.seed} "
                                         f"({config.obs_mode}, {config.field_name})")
    else:
        curve = f"not drawn (no run folder {run})"
    print(f"onnx: {onnx} (model at {model.num_timesteps} steps)  learning curve: {curve}")
    return 0


if __name__ == "__main__":
    sys.exit(main())
