"""Pick the shipped residual policy of a training run on more held-out starts than training evaluates.

    python scripts/select_residual.py runs/res3_empty_goal --episodes 400 --workers 2 \
        --out models/policies/residual/empty_goal.onnx

Candidates: the run's ``best/best_model.zip`` and every ``checkpoints/*.zip``; the reference is the zero
residual (the scripted policy). Each runs the same ``--episodes`` starts (seeds from 3,000,000: neither the
benchmark's, from 0, nor training's, from 2,000,000), ``--workers`` candidates at a time. The winner is the
candidate with the least median time to success among those with at least the reference's successes (none:
the reference itself, and nothing is written). Prints one row per candidate; writes the winner's ONNX export
and ``<out>.selection.json``.
"""

from __future__ import annotations

import argparse
import json
import sys
from dataclasses import asdict
from pathlib import Path

ROOT = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(ROOT))


def _score(config, candidate: Path, seeds: list[int], zero: bool):
    """The seeded score of one candidate of a run of ``config`` (``zero``: its actor's output zeroed, i.e.
    the script)."""
    import torch

    from policies.sb3_policy import load_model
    from policies.seeded_eval import evaluate_on_seeds
    from policies.train import config_env_factory, zero_actor_output

    torch.set_num_threads(1)
    model = load_model(candidate)
    if zero:
        zero_actor_output(model)
    return evaluate_on_seeds(model, config_env_factory(config), seeds)


def main(argv: list[str] | None = None) -> int:
    parser = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    parser.add_argument("run", type=Path, help="training output folder (ssl-blackout train policy --residual)")
    parser.add_argument("--episodes", type=int, default=200)
    parser.add_argument("--seed", type=int, default=3_000_000)
    parser.add_argument("--workers", type=int, default=1, help="candidates evaluated at a time (processes)")
    parser.add_argument("--out", type=Path, default=None, help="write the winner's ONNX here")
    args = parser.parse_args(argv)
    if args.episodes < 1:
        parser.error("--episodes must be >= 1")
    if args.workers < 1:
        parser.error("--workers must be >= 1")

    import multiprocessing
    from concurrent.futures import ProcessPoolExecutor

    from tqdm import tqdm

    from policies.sb3_policy import load_model
    from policies.train import TrainConfig, export_trained

    config = TrainConfig(**json.loads((args.run / "train.json").read_text())["config"])
    if not config.residual:
        parser.error(f"{args.run} is not a residual run")
    seeds = [args.seed + i for i in range(args.episodes)]
    candidates = [args.run / "best" / "best_model.zip", *sorted((args.run / "checkpoints").glob("*.zip"))]
    candidates = [c for c in candidates if c.is_file()]
    if not candidates:
        parser.error(f"{args.run} has no best/best_model.zip or checkpoints/*.zip")

    jobs = [(candidates[0], True), *((c, False) for c in candidates)]
    if args.workers == 1:
        scores = [_score(config, path, seeds, zero) for path, zero in tqdm(jobs, desc="candidates")]
    else:
        with ProcessPoolExecutor(args.workers, mp_context=multiprocessing.get_context("spawn")) as pool:
            futures = [pool.submit(_score, config, path, seeds, zero) for path, zero in jobs]
            scores = [f.result() for f in tqdm(futures, desc="candidates")]
    reference, rows = scores[0], []
    winner, best = None, reference
    for (path, zero), score in zip(jobs, scores):
        name = "zero residual" if zero else str(path)
        rows.append({"model": name, **asdict(score)})
        print(f"{name}: {score.successes}/{score.trials}, median time {score.median_time_s:.3f} s, "
              f"mean {score.mean_time_s:.3f} s")
        if not zero and score.beats(best, floor=reference.successes):
            winner, best = path, score
    print(f"winner: {winner or 'the zero residual (nothing written)'}")
    if winner is not None and args.out is not None:
        export_trained(load_model(winner), args.out, config, source=f"{args.run.name}/{winner.relative_to(args.run)}")
        selection = {"run": str(args.run), "seeds": [seeds[0], seeds[-1]], "winner": str(winner), "rows": rows}
        args.out.with_suffix(".selection.json").write_text(json.dumps(selection, indent=2) + "\n")
        print(f"wrote {args.out}")
    return 0


if __name__ == "__main__":
    sys.exit(main())
