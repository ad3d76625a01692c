"""Where the compute of from-scratch training goes: env steps/s of ``ssl-blackout train policy``'s PPO and
RecurrentPPO on this machine, with 1 env and with N envs, and the share of the wall time spent in env
steps, in policy inference (the rest of rollout collection: the forward pass, the rollout buffer) and in
the gradient updates.

    python scripts/train_profile.py                      # grab_ball, state mode, ppo + recurrent-ppo, 1 and 8 envs
    python scripts/train_profile.py --algo ppo --n-envs 1 4 16 --steps 8192
    python scripts/train_profile.py --obs-mode perception --algo ppo --n-envs 1 --steps 256 --n-steps 128

Each configuration trains ``--steps`` env steps from scratch (a few thousand: the numbers are rates, no
policy is meant to learn) in one process (``DummyVecEnv``, one torch thread, as ``train policy`` without
``--subproc``), with the recipe's settings (``policies.train.build_model``: rollouts of about 2,048 steps,
5 epochs of minibatches of 256). docs/learning.md quotes its output.
"""

from __future__ import annotations

import argparse
import sys
import time
from pathlib import Path

sys.path.insert(0, str(Path(__file__).resolve().parents[1]))

import gymnasium as gym  # noqa: E402


class TimedEnv(gym.Wrapper):
    """Adds the seconds spent in ``step`` and ``reset`` to ``clock[0]``."""

    def __init__(self, env: gym.Env, clock: list[float]) -> None:
        super().__init__(env)
        self.clock = clock

    def step(self, action):
        t = time.perf_counter()
        try:
            return self.env.step(action)
        finally:
            self.clock[0] += time.perf_counter() - t

    def reset(self, **kwargs):
        t = time.perf_counter()
        try:
            return self.env.reset(**kwargs)
        finally:
            self.clock[0] += time.perf_counter() - t


def profile(algo: str, n_envs: int, steps: int, task: str, obs_mode: str, normalize_obs: bool,
            n_steps: int | None = None) -> dict:
    import torch
    from stable_baselines3.common.callbacks import BaseCallback
    from stable_baselines3.common.env_util import make_vec_env
    from stable_baselines3.common.vec_env import DummyVecEnv

    from policies.obs_norm import ObsNormalizationCallback
    from policies.train import TrainConfig, build_model, config_env_factory, ppo_rollout_steps

    torch.set_num_threads(1)
    config = TrainConfig(task=task, algo=algo, n_envs=n_envs, obs_mode=obs_mode, normalize_obs=normalize_obs,
                         n_steps=n_steps, progress_bar=False)
    env_clock = [0.0]
    factory = config_env_factory(config, training=True)
    env = make_vec_env(lambda: TimedEnv(factory(), env_clock), n_envs=n_envs, seed=0, vec_env_cls=DummyVecEnv)
    model = build_model(config, env)

    class Phases(BaseCallback):
        def __init__(self) -> None:
            super().__init__()
            self.collect = 0.0
            self._t = 0.0

        def _on_rollout_start(self) -> None:
            self._t = time.perf_counter()

        def _on_rollout_end(self) -> None:
            self.collect += time.perf_counter() - self._t

        def _on_step(self) -> bool:
            return True

    phases = Phases()
    callbacks = [phases, *([ObsNormalizationCallback()] if normalize_obs else [])]
    t0 = time.perf_counter()
    model.learn(total_timesteps=steps, callback=callbacks, progress_bar=False)
    wall = time.perf_counter() - t0
    env.close()
    trained = int(model.num_timesteps)
    env_s = env_clock[0]
    inference = max(0.0, phases.collect - env_s)
    updates = max(0.0, wall - phases.collect)
    return {"algo": algo, "n_envs": n_envs, "rollout": ppo_rollout_steps(n_envs, n_steps) * n_envs, "steps": trained,
            "wall_s": wall, "steps_per_s": trained / wall, "env": env_s / wall, "inference": inference / wall,
            "updates": updates / wall, "env_steps_per_s": trained / env_s if env_s else float("inf")}


def main(argv: list[str] | None = None) -> int:
    p = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    p.add_argument("--task", default="grab_ball")
    p.add_argument("--obs-mode", default="state", choices=["state", "perception"])
    p.add_argument("--algo", nargs="+", default=["ppo", "recurrent-ppo"], choices=["ppo", "recurrent-ppo"])
    p.add_argument("--n-envs", type=int, nargs="+", default=[1, 8])
    p.add_argument("--steps", type=int, default=4096, help="env steps per configuration (default %(default)s)")
    p.add_argument("--normalize-obs", action="store_true")
    p.add_argument("--n-steps", type=int, default=None,
                   help="rollout length per env (default: the recipe's, 2048 / envs; shorter for a quick look at "
                   "perception mode)")
    args = p.parse_args(argv)
    print(f"{args.task}, {args.obs_mode} mode, {args.steps} steps per configuration, one process, 1 torch thread")
    print("| algo | envs | rollout | steps | wall (s) | steps/s | env | inference | updates | env alone (steps/s) |")
    print("|---|---:|---:|---:|---:|---:|---:|---:|---:|---:|")
    for algo in args.algo:
        for n in args.n_envs:
            r = profile(algo, n, args.steps, args.task, args.obs_mode, args.normalize_obs, args.n_steps)
            print(f"| {r['algo']} | {r['n_envs']} | {r['rollout']} | {r['steps']} | {r['wall_s']:.1f} | "
                  f"{r['steps_per_s']:.0f} | {100 * r['env']:.0f} % | {100 * r['inference']:.0f} % | "
                  f"{100 * r['updates']:.0f} % | {r['env_steps_per_s']:.0f} |", flush=True)
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
