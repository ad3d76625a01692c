"""Train a policy for one task with stable-baselines3 (PPO or SAC) or sb3-contrib (RecurrentPPO).

``ssl-blackout train policy --task T --algo ppo|recurrent-ppo|sac --timesteps N --seed S --out DIR``

* Vectorised envs (``DummyVecEnv``, or ``SubprocVecEnv`` with ``--subproc``), each wrapped in ``Monitor``;
  SB3's progress bar; ``policies.seeded_eval.SeededEvaluation`` (deterministic, the same held-out starts
  at every evaluation, best model kept: more successes, then less time) and ``CheckpointCallback``;
  TensorBoard logs with ``--tensorboard DIR``; everything seeded from ``--seed``.
* Observations enter the network raw; ``policies.features.ScaledObservation`` scales them inside it, so
  the ONNX export takes the same vector the robot builds. ``--normalize-obs`` uses running statistics
  instead (``policies.obs_norm``, also inside the network and its export).
* From scratch (docs/learning.md): ``--algo recurrent-ppo`` (an LSTM actor and critic, ``--lstm-hidden``;
  exported with its state as explicit ONNX inputs/outputs, ``policies.recurrent_export``), ``--shaping W``
  (the weight of the env's potential-based reward terms) and ``--curriculum STEPS`` (easier starts at first,
  ``policies.curriculum``); every run logs ``logs/progress.csv`` and plots ``learning_curve.png``.
* The env's dense shaped reward is used as is (its terms are documented in the env). The long-horizon
  search-and-score tasks are hard to discover from scratch in a CPU budget, so an optional warm start
  (``--bc-episodes K``, a curriculum by demonstration) first fits the actor (and the value function, to the
  demonstrations' discounted returns) to K trials of the scripted policy, then lets RL improve on it.

Outputs in ``--out``: ``<task>.zip`` (final), ``best/best_model.zip``, ``checkpoints/``, ``eval/``, ``logs/``,
``learning_curve.png``,
``<task>.onnx`` (the exported deterministic actor of this run's best model, or of its final model when
nothing was evaluated), ``train.json`` (config and timings). A non-empty ``--out`` is refused unless
``--resume`` (continue the run there from its final model; its best model must be beaten) or
``--overwrite`` (its outputs are removed first) is given.

PPO collects whole rollouts of ``n_steps`` x ``n_envs`` steps (``ppo_rollout_steps``), so it
trains ``timesteps`` rounded up to a whole rollout; the trained count is printed and kept in ``train.json``
(``timesteps_trained``) and in the ONNX metadata.
"""

from __future__ import annotations

import json
import math
import time
from dataclasses import asdict, dataclass
from pathlib import Path
from typing import Any

import numpy as np

from perception.field import CHALLENGE_FIELD
from policies.curriculum import CURRICULUM_AIMS
from policies.residual import DEFAULT_SCALE
from policies.scripted import TASK_NAMES, canonical_task
from ssl_blackout_env import TRIAL_TIME
from ssl_blackout_env.tasks import RewardConfig

ALGOS = ("ppo", "recurrent-ppo", "sac")
DEFAULT_LOG_STD = -1.0
"""PPO's initial log std of a new model (std 0.37 in action units)."""
RUN_OUTPUTS: tuple[str, ...] = ("*.zip", "*.onnx", "train.json", "best", "checkpoints", "eval", "logs",
                                "learning_curve.png")
"""What a run writes into ``--out`` (``--overwrite`` removes these and nothing else)."""
RESUME_KEYS: tuple[str, ...] = ("task", "algo", "obs_mode", "field_name", "seed", "eval_seed", "eval_episodes", "residual",
                                "residual_scale", "residual_gate", "gamma", "failure_reward", "normalize_obs", "lstm_hidden")
"""Settings a ``--resume`` must share with the run it continues (its evaluations must stay comparable)."""


@dataclass(frozen=True)
class TrainConfig:
    """Training settings; ``timesteps`` counts env steps over all envs."""

    task: str
    algo: str = "ppo"
    timesteps: int = 1_000_000
    seed: int = 0
    out: str = "runs/policy"
    n_envs: int = 8
    tensorboard: str | None = None
    obs_mode: str = "state"
    field_name: str = CHALLENGE_FIELD
    rules: str | None = None
    """The rules edition the trials are scored by (None: the field's, ``ssl_blackout_env.rules``)."""
    early_end: bool = False
    """The old early ends (ball or robot past the field lines, robot in a defense area) as a training option:
    shorter, more informative failures; not the rules. The shipped learned policies were trained with them."""
    eval_freq: int = 50_000
    """Env steps (all envs together) between evaluations."""
    eval_episodes: int = 20
    eval_seed: int | None = None
    """Picks the evaluation starts (None: ``seed``); runs with the same ``eval_seed`` are compared on the
    same starts."""
    checkpoint_freq: int = 100_000
    bc_episodes: int = 0
    """Scripted demonstrations for the warm start (0: learn from scratch)."""
    bc_epochs: int = 30
    dagger_rounds: int = 0
    """After behaviour cloning, rounds of DAgger: the learner acts, the scripted policy labels."""
    dagger_max_steps: int = 300
    """Length cap of a DAgger rollout (control steps): a lost learner would otherwise fill the data."""
    init_log_std: float | None = None
    """Initial log std of PPO's Gaussian (after a warm start a small value keeps the demonstrated skill). None:
    ``DEFAULT_LOG_STD`` for a new model, the earlier model's own with ``init_from``; a value with ``init_from``
    replaces the loaded one (PPO, RecurrentPPO), e.g. to explore less once a run has learned to get there."""
    learning_rate: float = 3e-4
    ent_coef: float = 0.0
    """PPO's entropy coefficient."""
    subproc: bool = False
    init_from: str | None = None
    """An SB3 zip of the same algorithm to start from, or an exported ``.onnx`` actor of this project
    (``policies.onnx_warm_start``: PPO or RecurrentPPO; critic and std fresh); skips the warm start."""
    critic_warmup: int = 0
    """With ``init_from``: env steps at the start of the run during which the actor is frozen and only the critic
    learns (``policies.scratch.CriticWarmup``; an ONNX actor brings no critic). 0: none."""
    progress_bar: bool = True
    residual: bool = False
    """Learn a correction of the scripted policy's motion (``policies.residual``) instead of a whole policy;
    the network starts at zero, i.e. at the scripted policy."""
    residual_scale: float = DEFAULT_SCALE
    residual_gate: bool = False
    """With ``residual``: a fourth output decides when to stop localising and trust the pose
    (``policies.residual``, gated)."""
    gamma: float = 0.99
    failure_reward: float = RewardConfig.failure
    """The reward of a failed trial (``ssl_blackout_env.tasks.RewardConfig.failure``; the other weights
    stay the defaults)."""
    normalize_obs: bool = False
    """Scale the observation by running statistics (``policies.obs_norm``) instead of the fixed scale."""
    target_frame: bool = False
    """MoveToPoint, with ``normalize_obs``: the network also gets the target in the robot's own frame, computed
    from the observation inside it (``policies.obs_norm.TargetFrameNormalization``)."""
    shaping: float = 1.0
    """Weight of the env's potential-based reward terms (``policies.scratch.shaped_reward``; 0: none)."""
    hold_reward: float = 0.0
    """MoveToPoint: weight of the penalty on motion near the target (``RewardConfig.hold``; 0: none)."""
    still_bonus: float = 0.0
    """MoveToPoint: weight of the bonus for being within the tolerance, the more the slower
    (``RewardConfig.still``; 0: none)."""
    close_reward: float = 0.0
    """MoveToPoint: weight of the per-second reward for being near the target (``RewardConfig.close``; 0: none)."""
    curriculum_steps: int = 0
    """Env steps over which the training starts go from easy to the task's own (0: no curriculum)."""
    curriculum_aim: str = "ball"
    """Where the curriculum's easy starts face (``policies.curriculum.CURRICULUM_AIMS``): the ball, or the target
    goal from behind the ball (scoring tasks: a kick made at random goes goalwards)."""
    max_hours: float | None = None
    """Wall-clock budget of ``learn`` (hours): the run then stops at the next step and saves, exports and plots
    as after its whole budget (as on SIGINT / SIGTERM); None: no limit."""
    train_horizon: float | None = None
    """Seconds after which a training trial is cut (truncated, so PPO bootstraps its value: more starts per
    env step); None: the rules' whole trial. Evaluation and the benchmark always run the whole trial."""
    lstm_hidden: int = 128
    """``recurrent-ppo``: the LSTM's hidden size (actor and critic each have one)."""
    n_steps: int | None = None
    """PPO's rollout length per env (None: ``ppo_rollout_steps(n_envs)``, about 2,048 steps in all)."""

    def __post_init__(self) -> None:
        object.__setattr__(self, "task", canonical_task(self.task))
        if self.algo not in ALGOS:
            raise ValueError(f"unknown algo {self.algo!r}; choose one of {list(ALGOS)}")
        if not (isinstance(self.dagger_rounds, int) and self.dagger_rounds >= 0):
            raise ValueError(f"TrainConfig.dagger_rounds must be a non-negative integer, got {self.dagger_rounds!r}")
        for name in ("timesteps", "n_envs", "eval_freq", "eval_episodes", "checkpoint_freq", "bc_epochs"):
            v = getattr(self, name)
            if not (isinstance(v, int) and v >= 1):
                raise ValueError(f"TrainConfig.{name} must be a positive integer, got {v!r}")
        if not (isinstance(self.bc_episodes, int) and self.bc_episodes >= 0):
            raise ValueError(f"TrainConfig.bc_episodes must be a non-negative integer, got {self.bc_episodes!r}")
        if not (isinstance(self.seed, int) and self.seed >= 0):
            raise ValueError(f"TrainConfig.seed must be a non-negative integer, got {self.seed!r}")
        if not (math.isfinite(self.learning_rate) and self.learning_rate > 0):
            raise ValueError(f"TrainConfig.learning_rate must be positive, got {self.learning_rate!r}")
        if not (math.isfinite(self.ent_coef) and self.ent_coef >= 0):
            raise ValueError(f"TrainConfig.ent_coef must be >= 0, got {self.ent_coef!r}")
        if self.eval_seed is not None and not (isinstance(self.eval_seed, int) and self.eval_seed >= 0):
            raise ValueError(f"TrainConfig.eval_seed must be a non-negative integer, got {self.eval_seed!r}")
        if self.init_log_std is not None and not math.isfinite(self.init_log_std):
            raise ValueError("TrainConfig.init_log_std must be finite")
        if not (isinstance(self.critic_warmup, int) and not isinstance(self.critic_warmup, bool)
                and self.critic_warmup >= 0):
            raise ValueError(f"TrainConfig.critic_warmup must be an integer >= 0, got {self.critic_warmup!r}")
        if self.critic_warmup and not self.init_from:
            raise ValueError("TrainConfig.critic_warmup needs init_from: a new actor has nothing to keep")
        if self.init_from and str(self.init_from).endswith(".onnx") and self.algo not in ("ppo", "recurrent-ppo"):
            raise ValueError(f"TrainConfig.init_from: an ONNX actor seeds ppo or recurrent-ppo, not {self.algo}")
        if self.init_log_std is not None and self.init_from and self.algo == "sac":
            raise ValueError("TrainConfig.init_log_std with init_from: SAC's std is a network output, not a "
                             "parameter to set (PPO and RecurrentPPO only)")
        if not (math.isfinite(self.gamma) and 0 < self.gamma < 1):
            raise ValueError(f"TrainConfig.gamma must be in (0, 1), got {self.gamma!r}")
        if not (math.isfinite(self.residual_scale) and 0 < self.residual_scale <= 2):
            raise ValueError(f"TrainConfig.residual_scale must be in (0, 2], got {self.residual_scale!r}")
        if self.residual and self.task == "move_to_point":
            raise ValueError("residual policies correct the ball tasks' state machine; move_to_point has none")
        if self.residual and self.algo != "ppo":
            raise ValueError("residual policies are trained with PPO (--algo ppo)")
        if not (math.isfinite(self.failure_reward) and self.failure_reward <= 0):
            raise ValueError(f"TrainConfig.failure_reward must be <= 0, got {self.failure_reward!r}")
        if self.rules is not None:
            from ssl_blackout_env.rules import check_edition

            check_edition(self.rules)
        if not isinstance(self.early_end, bool):
            raise ValueError(f"TrainConfig.early_end must be True or False, got {self.early_end!r}")
        for name in ("normalize_obs", "target_frame"):
            if not isinstance(getattr(self, name), bool):
                raise ValueError(f"TrainConfig.{name} must be True or False, got {getattr(self, name)!r}")
        if self.target_frame and not self.normalize_obs:
            raise ValueError("TrainConfig.target_frame extends the running normalisation: it needs normalize_obs "
                             "(--target-frame with --normalize-obs)")
        if self.target_frame and self.task != "move_to_point":
            raise ValueError(f"TrainConfig.target_frame is for move_to_point only, not {self.task!r}")
        if not (math.isfinite(self.shaping) and self.shaping >= 0):
            raise ValueError(f"TrainConfig.shaping must be a number >= 0, got {self.shaping!r}")
        for name in ("hold_reward", "still_bonus", "close_reward"):  # MoveToPoint's reward weights
            v = getattr(self, name)
            if not (_finite_number(v) and v >= 0):
                raise ValueError(f"TrainConfig.{name} must be a number >= 0, got {v!r}")
            if v and self.task != "move_to_point":
                raise ValueError(f"TrainConfig.{name} is for move_to_point only, not {self.task!r}")
        if self.max_hours is not None and not (_finite_number(self.max_hours) and self.max_hours > 0):
            raise ValueError(f"TrainConfig.max_hours must be a number of hours > 0, got {self.max_hours!r}")
        if self.train_horizon is not None and not (
                _finite_number(self.train_horizon) and 0 < self.train_horizon <= TRIAL_TIME):
            raise ValueError(f"TrainConfig.train_horizon must be seconds in (0, {TRIAL_TIME:g}], got {self.train_horizon!r}")
        if not (isinstance(self.curriculum_steps, int) and self.curriculum_steps >= 0):
            raise ValueError(f"TrainConfig.curriculum_steps must be a non-negative integer, got {self.curriculum_steps!r}")
        if self.curriculum_aim not in CURRICULUM_AIMS:
            raise ValueError(f"TrainConfig.curriculum_aim must be one of {CURRICULUM_AIMS}, got {self.curriculum_aim!r}")
        if self.n_steps is not None and not (isinstance(self.n_steps, int) and self.n_steps >= 2):
            raise ValueError(f"TrainConfig.n_steps must be None or an integer >= 2, got {self.n_steps!r}")
        if not (isinstance(self.lstm_hidden, int) and self.lstm_hidden >= 1):
            raise ValueError(f"TrainConfig.lstm_hidden must be a positive integer, got {self.lstm_hidden!r}")
        if self.algo == "recurrent-ppo" and (self.bc_episodes or self.dagger_rounds):
            raise ValueError("--algo recurrent-ppo learns from scratch: it takes no --bc-episodes or --dagger-rounds")
        if self.residual_gate and not self.residual:
            raise ValueError("residual_gate needs residual (--residual-gate with --residual)")
        if self.residual and (self.bc_episodes or self.dagger_rounds):
            raise ValueError("a residual policy starts at the scripted policy: it takes no --bc-episodes or "
                             "--dagger-rounds")


def _finite_number(v: Any) -> bool:
    return isinstance(v, (int, float)) and not isinstance(v, bool) and math.isfinite(v)


def config_env_factory(config: TrainConfig, training: bool = False):
    """The env constructor (for SB3) a run of ``config`` trains and evaluates in: the task env with
    ``config.failure_reward`` and ``config.shaping``, a ``ResidualEnv`` around it for a residual run; with
    ``training`` and ``config.curriculum_steps`` the curriculum's starts (``policies.curriculum``), with
    ``training`` and ``config.train_horizon`` trials cut (truncated) after that many seconds."""
    import gymnasium as gym

    from perception.field import get_field
    from policies.benchmark import make_env
    from policies.residual_env import ResidualEnv
    from policies.curriculum import StartCurriculum
    from policies.scratch import shaped_reward

    class SuccessInfo(gym.Wrapper):
        """Copies the env's ``success`` to ``is_success`` (what SB3's Monitor logs)."""

        def step(self, action):
            obs, reward, terminated, truncated, info = self.env.step(action)
            if terminated or truncated:
                info["is_success"] = bool(info.get("success", False))
            return obs, reward, terminated, truncated, info

    def make():
        env = make_env(config.task, config.obs_mode, config.field_name,
                       reward=shaped_reward(config.shaping, config.failure_reward, config.hold_reward,
                                           config.still_bonus, config.close_reward), rules=config.rules,
                       early_end=config.early_end)
        if config.residual:
            env = ResidualEnv(env, config.task, get_field(config.field_name), config.residual_scale,
                              config.residual_gate)
        if training and config.curriculum_steps:
            env = StartCurriculum(env, aim=config.curriculum_aim)
        if training and config.train_horizon is not None:
            env = gym.wrappers.TimeLimit(env, max_episode_steps=max(1, round(config.train_horizon * env.unwrapped.control_hz)))
        return SuccessInfo(env)

    return make


def collect_demonstrations(config: TrainConfig, gamma: float, learner=None, episodes: int | None = None,
                           seed_offset: int = 0, max_steps: int | None = None) -> dict[str, np.ndarray]:
    """Run trials (seeds far from the benchmark's) labelled by the scripted policy: observations, the
    scripted actions, rewards, dones and discounted returns, as float32 arrays.

    Without ``learner`` the scripted policy acts (behaviour cloning data). With ``learner`` (obs -> action)
    the learner acts and the scripted policy only shadows it, labelling the states the learner visits
    (DAgger): its state machine follows the same observation stream, so its labels fit those states."""
    from policies.benchmark import make_env
    from policies.scripted import ScriptedParams, make_scripted_policy
    from perception.field import get_field

    env = make_env(config.task, config.obs_mode, config.field_name, rules=config.rules, early_end=config.early_end)
    policy = make_scripted_policy(config.task, ScriptedParams(field=get_field(config.field_name)))
    obs_l, act_l, rew_l, done_l, ret_l, next_l = [], [], [], [], [], []
    for ep in range(config.bc_episodes if episodes is None else episodes):
        obs, _ = env.reset(seed=1_000_000 + config.seed * 10_000 + seed_offset + ep)
        policy.reset()
        rewards = []
        while True:
            action = policy(obs)
            executed = action if learner is None else learner(obs)
            next_obs, reward, terminated, truncated, _ = env.step(executed)
            obs_l.append(obs)
            act_l.append(action)
            next_l.append(next_obs)
            rewards.append(float(reward))
            done_l.append(bool(terminated))
            obs = next_obs
            if terminated or truncated or (max_steps is not None and len(rewards) >= max_steps):
                break
        g = 0.0
        returns = np.zeros(len(rewards))
        for i in range(len(rewards) - 1, -1, -1):
            g = rewards[i] + gamma * g
            returns[i] = g
        rew_l.extend(rewards)
        ret_l.extend(returns.tolist())
    env.close()
    return {
        "obs": np.asarray(obs_l, dtype=np.float32),
        "actions": np.clip(np.asarray(act_l, dtype=np.float32), -1, 1),
        "rewards": np.asarray(rew_l, dtype=np.float32),
        "dones": np.asarray(done_l, dtype=np.float32),
        "returns": np.asarray(ret_l, dtype=np.float32),
        "next_obs": np.asarray(next_l, dtype=np.float32),
    }


def pretrain(model, demos: dict[str, np.ndarray], config: TrainConfig) -> dict[str, float]:
    """Fit the actor to the demonstrated actions (MSE of the deterministic action) and, for PPO, the value
    function to the discounted returns; SAC also gets the demonstrations in its replay buffer."""
    import torch
    from stable_baselines3.common.policies import ActorCriticPolicy

    from policies.export import _actor_module

    policy = model.policy
    policy.set_training_mode(True)
    rng = np.random.default_rng(config.seed)
    obs = torch.as_tensor(demos["obs"])
    act = torch.as_tensor(demos["actions"])
    ret = torch.as_tensor(demos["returns"])
    actor = _actor_module(model)
    is_ppo = isinstance(policy, ActorCriticPolicy)
    params = list(policy.parameters()) if is_ppo else list(policy.actor.parameters())
    opt = torch.optim.Adam(params, lr=1e-3)
    n = len(obs)
    batch = 512
    # The kick and dribbler switches are rare events; weight the steps where they change.
    weight = torch.ones(n)
    weight[act[:, 4] > 0] = 20.0
    last = {}
    for _ in range(config.bc_epochs):
        perm = torch.as_tensor(rng.permutation(n))
        for start in range(0, n, batch):
            idx = perm[start : start + batch]
            pred = actor(obs[idx])
            loss_pi = ((pred - act[idx]) ** 2).sum(dim=1).mul(weight[idx]).mean()
            loss = loss_pi
            if is_ppo:
                values = policy.predict_values(obs[idx]).squeeze(-1)
                loss_v = torch.nn.functional.mse_loss(values, ret[idx])
                loss = loss + 0.5 * loss_v
                last["value_loss"] = float(loss_v.item())
            opt.zero_grad()
            loss.backward()
            opt.step()
            last["actor_loss"] = float(loss_pi.item())
    policy.set_training_mode(False)
    if is_ppo:
        with torch.no_grad():
            policy.log_std.fill_(start_log_std(config))
    else:
        buffer = model.replay_buffer
        for i in range(n):
            buffer.add(
                demos["obs"][i : i + 1],
                demos["next_obs"][i : i + 1],
                demos["actions"][i : i + 1],
                demos["rewards"][i : i + 1],
                demos["dones"][i : i + 1],
                [{}],
            )
    last["samples"] = float(n)
    return last


def export_trained(model, path: str | Path, config: TrainConfig, **extra: Any) -> Path:
    """Export a model trained with ``config`` to ONNX (a residual one as ``kind="residual"``), its metadata
    recording the task, obs mode, field, budget and seed, plus ``extra``."""
    from policies.export import export_onnx
    from policies.residual import STATE_NAMES

    meta: dict[str, Any] = {
        "task": config.task,
        "obs_mode": config.obs_mode,
        "field": config.field_name,
        "timesteps": config.timesteps,
        "seed": config.seed,
        "bc_episodes": config.bc_episodes,
    }
    if config.residual:
        meta.update(residual_scale=config.residual_scale, states=list(STATE_NAMES), gate=config.residual_gate)
    if config.algo == "recurrent-ppo":
        from policies.recurrent_export import export_recurrent_onnx

        return export_recurrent_onnx(model, path, {**meta, **extra})
    return export_onnx(model, path, {**meta, **extra}, kind="residual" if config.residual else "policy")


def zero_actor_output(model) -> None:
    """Zero a PPO model's action layer: its mean action is 0 everywhere (for a residual: the scripted policy)."""
    import torch

    with torch.no_grad():
        model.policy.action_net.weight.zero_()
        model.policy.action_net.bias.zero_()


def ppo_rollout_steps(n_envs: int, n_steps: int | None = None) -> int:
    """PPO's ``n_steps`` (per env) for ``n_envs`` envs: ``n_steps`` if given, else rollouts of about 2,048
    steps in all."""
    return n_steps if n_steps is not None else max(64, 2048 // n_envs)


RECURRENT_NET_ARCH = [128, 128]
"""``recurrent-ppo``: the MLP after each LSTM (the feed-forward policies use [256, 256])."""


def build_model(config: TrainConfig, env):
    import torch
    from stable_baselines3 import PPO, SAC

    from policies.features import ScaledObservation
    from policies.obs_norm import RunningNormalization, TargetFrameNormalization

    extractor = ScaledObservation
    if config.normalize_obs:
        extractor = TargetFrameNormalization if config.target_frame else RunningNormalization
    policy_kwargs: dict[str, Any] = {"features_extractor_class": extractor, "net_arch": [256, 256]}
    common = {
        "seed": config.seed,
        "device": "cpu",
        "verbose": 0,
        "tensorboard_log": config.tensorboard,
        "learning_rate": config.learning_rate,
    }
    if config.algo == "recurrent-ppo":
        from sb3_contrib import RecurrentPPO

        policy_kwargs.update(log_std_init=start_log_std(config), activation_fn=torch.nn.Tanh,
                             net_arch=RECURRENT_NET_ARCH, lstm_hidden_size=config.lstm_hidden, n_lstm_layers=1)
        return RecurrentPPO("MlpLstmPolicy", env, n_steps=ppo_rollout_steps(config.n_envs, config.n_steps),
                            batch_size=min(256, ppo_rollout_steps(config.n_envs, config.n_steps) * config.n_envs),
                            n_epochs=5, gamma=config.gamma, gae_lambda=0.95, clip_range=0.2,
                            ent_coef=config.ent_coef, policy_kwargs=policy_kwargs, **common)
    if config.algo == "ppo":
        policy_kwargs["log_std_init"] = start_log_std(config)
        policy_kwargs["activation_fn"] = torch.nn.Tanh
        n_steps = ppo_rollout_steps(config.n_envs, config.n_steps)
        careful = bool(config.bc_episodes or config.residual)
        model = PPO(
            "MlpPolicy",
            env,
            n_steps=n_steps,
            batch_size=min(256, n_steps * config.n_envs),
            n_epochs=5,
            gamma=config.gamma,
            gae_lambda=0.95,
            clip_range=0.1 if careful else 0.2,
            target_kl=0.02 if careful else None,
            ent_coef=config.ent_coef,
            policy_kwargs=policy_kwargs,
            **common,
        )
        if config.residual:
            zero_actor_output(model)
        return model
    return SAC(
        "MlpPolicy",
        env,
        buffer_size=300_000,
        batch_size=256,
        learning_starts=1_000 if config.bc_episodes else 5_000,
        train_freq=(1, "step"),
        gradient_steps=1,
        gamma=config.gamma,
        policy_kwargs=policy_kwargs,
        **common,
    )


def start_log_std(config: TrainConfig) -> float:
    """The log std a new model of ``config`` starts with."""
    return DEFAULT_LOG_STD if config.init_log_std is None else config.init_log_std


def _resume_state(config: TrainConfig, out: Path) -> tuple[TrainConfig, int, list[dict[str, Any]]]:
    """For ``--resume``: ``config`` continuing from the run in ``out`` (its final model), the steps that run
    trained and its evaluation rows. Refuses a run with other ``RESUME_KEYS`` settings."""
    from dataclasses import replace

    meta, final = out / "train.json", out / f"{config.task}.zip"
    if not meta.is_file() or not final.is_file():
        raise FileNotFoundError(f"--resume: {out} holds no finished {config.task} run (no train.json or {final.name})")
    try:
        previous = json.loads(meta.read_text())
        before = previous["config"]
    except (json.JSONDecodeError, KeyError, TypeError) as exc:
        raise ValueError(f"--resume: {meta} is not a train.json of this program: {exc}") from None
    for key in RESUME_KEYS:
        if key in before and before[key] != getattr(config, key):
            raise ValueError(f"--resume: {meta} has {key}={before[key]!r}, this run {key}={getattr(config, key)!r}")
    trained = int(previous.get("timesteps_trained", before.get("timesteps", 0)))
    rows = []
    log = out / "eval" / "evaluations.jsonl"
    if log.is_file():
        rows = [json.loads(line) for line in log.read_text().splitlines() if line.strip()]
    return replace(config, init_from=str(final)), trained, rows


def train(config: TrainConfig, *, on_evaluation=None, resume: bool = False, overwrite: bool = False) -> dict[str, Any]:
    """Train, keep the best evaluated model, export it to ONNX; returns the run summary (also train.json).
    ``on_evaluation`` (see ``SeededEvaluation``) sees every evaluation. ``config.out`` must be empty or absent
    unless ``resume`` (continue the run there) or ``overwrite``."""
    from perception.run_outputs import prepare_output_dir

    out = prepare_output_dir(config.out, RUN_OUTPUTS, resume=resume, overwrite=overwrite)
    import torch
    from stable_baselines3.common.callbacks import CallbackList, CheckpointCallback

    from policies.seeded_eval import SeededEvaluation
    from stable_baselines3.common.env_util import make_vec_env
    from stable_baselines3.common.vec_env import DummyVecEnv, SubprocVecEnv

    from policies.obs_norm import ObsNormalizationCallback, extra_features, extra_features_mismatch
    from policies.sb3_policy import detect_algo, load_model
    from policies.scratch import CriticWarmup, CurriculumCallback, StopTraining, plot_learning_curve, run_logger

    trained_before, eval_rows = 0, []
    if resume:
        config, trained_before, eval_rows = _resume_state(config, out)
    torch.set_num_threads(1)
    t_start = time.time()
    factory = config_env_factory(config)
    vec_cls = SubprocVecEnv if config.subproc else DummyVecEnv
    env = make_vec_env(config_env_factory(config, training=True), n_envs=config.n_envs, seed=config.seed,
                       vec_env_cls=vec_cls)
    model = build_model(config, env)
    if config.init_from and str(config.init_from).endswith(".onnx"):
        # A shipped actor (policies.onnx_warm_start): its weights and normalisation; critic and std fresh.
        from policies.onnx_warm_start import load_actor

        load_actor(model, config.init_from, config.algo)
    elif config.init_from:
        # Continue from an earlier run: its weights (and its feature scaling or normalisation statistics).
        previous = load_model(config.init_from)
        if detect_algo(config.init_from) != config.algo:
            raise ValueError(f"--init-from {config.init_from} is a {type(previous).__name__} model, not {config.algo}")
        if previous.observation_space.shape != model.observation_space.shape:
            raise ValueError(f"--init-from {config.init_from} takes inputs of shape {previous.observation_space.shape}, "
                             f"this run's are {model.observation_space.shape} (an older observation layout: retrain)")
        why = extra_features_mismatch(f"--init-from {config.init_from}", extra_features(previous), model)
        if why:
            raise ValueError(why)
        model.policy.load_state_dict(previous.policy.state_dict())
        if config.init_log_std is not None and not resume:
            with torch.no_grad():
                model.policy.log_std.fill_(config.init_log_std)

    summary: dict[str, Any] = {"config": asdict(config)}
    if config.bc_episodes and not config.init_from:
        t0 = time.time()
        demos = collect_demonstrations(config, gamma=float(model.gamma))
        summary["pretrain"] = pretrain(model, demos, config)
        for i in range(config.dagger_rounds):
            learner = lambda o: model.predict(o, deterministic=True)[0]  # noqa: E731
            more = collect_demonstrations(config, float(model.gamma), learner=learner,
                                          episodes=max(1, config.bc_episodes // 2), seed_offset=5_000 * (i + 1),
                                          max_steps=config.dagger_max_steps)
            demos = {k: np.concatenate([demos[k], more[k]]) for k in demos}
            summary["pretrain"] = pretrain(model, demos, config)
        summary["pretrain"]["seconds"] = time.time() - t0
        summary["pretrain"]["dagger_rounds"] = config.dagger_rounds

    per_env = lambda steps: max(1, steps // config.n_envs)  # noqa: E731
    # Fixed evaluation starts (far from the benchmark's seeds from 0 and the demonstrations' from 1e6).
    eval_seed = config.seed if config.eval_seed is None else config.eval_seed
    eval_seeds = [2_000_000 + eval_seed * 10_000 + i for i in range(config.eval_episodes)]
    evaluation = SeededEvaluation(factory, eval_seeds, per_env(config.eval_freq), out / "best", out / "eval",
                                  success_floor=config.residual, on_evaluation=on_evaluation)
    if eval_rows:
        evaluation.continue_from(eval_rows)
    extra_callbacks = []
    if config.normalize_obs:
        extra_callbacks.append(ObsNormalizationCallback())
    if config.curriculum_steps:
        extra_callbacks.append(CurriculumCallback(config.curriculum_steps))
    if config.critic_warmup:
        from policies.onnx_warm_start import actor_parameters

        extra_callbacks.append(CriticWarmup(config.critic_warmup, actor_parameters(model)))
    stop = StopTraining(config.max_hours)
    callbacks = CallbackList(
        [
            stop,
            *extra_callbacks,
            evaluation,
            CheckpointCallback(save_freq=per_env(config.checkpoint_freq), save_path=str(out / "checkpoints"),
                               name_prefix=config.task),
        ]
    )
    tb_log_name = f"{config.task}_{config.algo}"
    model.set_logger(run_logger(out, config.tensorboard, tb_log_name, resume))
    if config.bc_episodes or config.init_from or config.residual:
        # The warm-started model (a zero residual: the scripted policy) is the first candidate for the best
        # model: RL has to beat it.
        score = evaluation.evaluate_and_keep(model, trained_before)
        summary.setdefault("pretrain", {}).update(eval=asdict(score), eval_mean_reward=score.mean_return)
    t_learn = time.time()
    model.num_timesteps = trained_before  # resumed: checkpoints and evaluation rows count on
    model.learn(total_timesteps=config.timesteps, callback=callbacks, progress_bar=config.progress_bar,
                tb_log_name=tb_log_name, reset_num_timesteps=not resume)
    summary["learn_seconds"] = time.time() - t_learn
    final = out / f"{config.task}.zip"
    model.save(str(final))
    # Only a best model this run's evaluation kept (or, resumed, the one it has to beat) is exported: a
    # best_model.zip of another run must never ship under this run's metadata.
    best_path = out / "best" / "best_model.zip"
    use_best = evaluation.best is not None and best_path.is_file()
    best = load_model(best_path) if use_best else model
    trained = model.num_timesteps - trained_before
    onnx_path = export_trained(best, out / f"{config.task}.onnx", config, timesteps_trained=trained_before + trained,
                               exported="best" if use_best else "final",
                               model_timesteps=evaluation.best_timesteps if use_best else model.num_timesteps)
    summary.update(
        final_model=str(final),
        best_model=str(best_path) if use_best else None,
        onnx=str(onnx_path),
        timesteps_trained=trained_before + trained,
        timesteps_this_run=trained,
        stopped=stop.reason,
        best_eval=asdict(evaluation.best) if evaluation.best is not None else None,
        learning_curve=str(plot_learning_curve(out, f"{config.task} {config.algo} seed {config.seed} "
                                                    f"({config.obs_mode}, {config.field_name})")),
        wall_seconds=time.time() - t_start,
    )
    (out / "train.json").write_text(json.dumps(summary, indent=2) + "\n")
    env.close()
    return summary


def config_from_args(args) -> TrainConfig:
    """The ``TrainConfig`` of ``ssl-blackout train policy``'s arguments."""
    return TrainConfig(
        task=args.task,
        algo=args.algo,
        timesteps=args.timesteps,
        seed=args.seed,
        out=args.out,
        n_envs=args.n_envs,
        tensorboard=args.tensorboard,
        obs_mode=args.obs_mode,
        field_name=args.field,
        rules=args.rules,
        early_end=args.early_end,
        eval_freq=args.eval_freq,
        eval_episodes=args.eval_episodes,
        checkpoint_freq=args.checkpoint_freq,
        bc_episodes=args.bc_episodes,
        bc_epochs=args.bc_epochs,
        dagger_rounds=args.dagger_rounds,
        init_log_std=args.init_log_std,
        learning_rate=args.learning_rate,
        subproc=args.subproc,
        init_from=args.init_from,
        critic_warmup=args.critic_warmup,
        progress_bar=not args.no_progress,
        residual=args.residual,
        residual_scale=args.residual_scale,
        residual_gate=args.residual_gate,
        gamma=args.gamma,
        failure_reward=args.failure_reward,
        ent_coef=args.ent_coef,
        eval_seed=args.eval_seed,
        normalize_obs=args.normalize_obs,
        target_frame=args.target_frame,
        shaping=args.shaping,
        hold_reward=args.hold_reward,
        still_bonus=args.still_bonus,
        close_reward=args.close_reward,
        curriculum_steps=args.curriculum,
        curriculum_aim=args.curriculum_aim,
        train_horizon=args.train_horizon,
        max_hours=args.max_hours,
        lstm_hidden=args.lstm_hidden,
        n_steps=args.n_steps,
    )


def main_train_policy(args) -> int:
    config = config_from_args(args)
    summary = train(config, resume=args.resume, overwrite=args.overwrite)
    trained = summary["timesteps_this_run"]
    why = ""
    if trained != config.timesteps:
        why = (f" (asked {config.timesteps}; PPO trains whole rollouts of "
               f"{ppo_rollout_steps(config.n_envs, config.n_steps)} steps x "
               f"{config.n_envs} envs)" if config.algo in ("ppo", "recurrent-ppo") else f" (asked {config.timesteps})")
    if summary["stopped"]:
        why = f" (stopped early: {summary['stopped']}; --resume continues)"
    total = f", {summary['timesteps_trained']} in all" if args.resume else ""
    print(f"trained {config.task} with {config.algo} for {trained} steps{why}{total} in {summary['wall_seconds']:.0f} s")
    print(f"model: {summary['final_model']}  best: {summary['best_model']}  onnx: {summary['onnx']}")
    return 0


def add_arguments(parser) -> None:
    parser.add_argument("--task", required=True, choices=list(TASK_NAMES))
    parser.add_argument("--algo", default="ppo", choices=list(ALGOS))
    parser.add_argument("--timesteps", type=int, default=1_000_000)
    parser.add_argument("--seed", type=int, default=0)
    parser.add_argument("--out", required=True, help="output directory")
    parser.add_argument("--n-envs", type=int, default=8)
    parser.add_argument("--tensorboard", default=None, help="TensorBoard log directory")
    parser.add_argument("--obs-mode", default="state", choices=["state", "perception"])
    parser.add_argument("--field", default=CHALLENGE_FIELD,
                        help="field name or a lab field's .toml (default %(default)s)")
    parser.add_argument("--rules", default=None, choices=["2020", "2021", "2022"],
                        help="rules edition scoring the trials (default: the field's)")
    parser.add_argument("--early-end", action="store_true",
                        help="end trials at the field lines and defense areas as before the rules (a training "
                             "option, not the rules)")
    parser.add_argument("--eval-freq", type=int, default=50_000)
    parser.add_argument("--eval-episodes", type=int, default=20, help="fixed-seed trials per evaluation")
    parser.add_argument("--eval-seed", type=int, default=None,
                        help="picks the evaluation starts (default: --seed); equal for runs compared on the same starts")
    parser.add_argument("--checkpoint-freq", type=int, default=100_000)
    parser.add_argument("--bc-episodes", type=int, default=0,
                        help="warm start from this many scripted demonstrations (0: from scratch)")
    parser.add_argument("--bc-epochs", type=int, default=30)
    parser.add_argument("--dagger-rounds", type=int, default=0,
                        help="after the warm start, DAgger rounds (the learner acts, the scripted policy labels)")
    parser.add_argument("--init-log-std", type=float, default=None,
                        help="initial log std of PPO's Gaussian (default %s; with --init-from a zip: the earlier "
                             "model's, unless given)" % DEFAULT_LOG_STD)
    parser.add_argument("--learning-rate", type=float, default=3e-4)
    parser.add_argument("--ent-coef", type=float, default=0.0, help="PPO's entropy coefficient (default %(default)s)")
    parser.add_argument("--subproc", action="store_true", help="one process per env (SubprocVecEnv)")
    parser.add_argument("--init-from", default=None, metavar="MODEL",
                        help="SB3 zip to continue from, or an exported .onnx actor of this project (ppo and "
                        "recurrent-ppo with --normalize-obs: its actor and normalisation; critic and std start "
                        "fresh); skips the warm start")
    parser.add_argument("--critic-warmup", type=int, default=0, metavar="STEPS",
                        help="with --init-from: freeze the actor for the run's first STEPS env steps while the "
                        "critic learns (default 0: off)")
    parser.add_argument("--residual", action="store_true",
                        help="learn a correction of the scripted policy's motion (starts at the scripted policy)")
    parser.add_argument("--residual-scale", type=float, default=DEFAULT_SCALE,
                        help="with --residual: the correction's full scale, in action units (default %(default)s)")
    parser.add_argument("--residual-gate", action="store_true",
                        help="with --residual: also learn when to stop localising and trust the pose")
    parser.add_argument("--failure-reward", type=float, default=RewardConfig.failure,
                        help="reward of a failed trial (default %(default)s)")
    parser.add_argument("--gamma", type=float, default=0.99, help="discount factor (default %(default)s)")
    scratch = parser.add_argument_group("from-scratch recipes (docs/learning.md)")
    scratch.add_argument("--normalize-obs", action="store_true",
                         help="scale observations by running statistics inside the network (exported with it) "
                         "instead of the fixed scale")
    scratch.add_argument("--target-frame", action="store_true",
                         help="move_to_point, with --normalize-obs: also feed the network the target in the robot's own "
                         "frame (forward, left, distance), computed from the observation inside the exported network")
    scratch.add_argument("--shaping", type=float, default=1.0,
                         help="weight of the env's potential-based reward terms (approach, face, ball progress); "
                         "0: only points, time, success and failure (default %(default)s; training only)")
    scratch.add_argument("--hold-reward", type=float, default=0.0, metavar="W",
                         help="move_to_point: per second within twice the tolerance of the target, minus W times the "
                         "speed over the rules' still speed plus the turn rate over the still turn rate (at most 20), "
                         "so that the policy learns to stop there (default 0: off; training only)")
    scratch.add_argument("--still-bonus", type=float, default=0.0, metavar="W",
                         help="move_to_point: per second within the tolerance of the target, plus W over one plus "
                         "the speed over the rules' still speed plus the turn rate over the still turn rate, so that "
                         "being there and slow pays (default 0: off; training only)")
    scratch.add_argument("--close-reward", type=float, default=0.0, metavar="W",
                         help="move_to_point: per second, W over one plus the distance to the target in tolerances "
                         "(W on the target, W/2 at the tolerance), so that staying near pays every second "
                         "(default 0: off; training only)")
    scratch.add_argument("--curriculum", type=int, default=0, metavar="STEPS",
                         help="start trials near the ball (or the target) and widen to the task's own starts over "
                         "the first STEPS env steps (default 0: off; evaluation always uses the task's starts)")
    scratch.add_argument("--curriculum-aim", choices=CURRICULUM_AIMS, default="ball",
                         help="where the curriculum's easy starts face: the ball from where the robot was "
                         "(default), or the target goal from behind the ball, so that an early random kick "
                         "goes goalwards (scoring tasks)")
    parser.add_argument("--max-hours", type=float, default=None, metavar="H",
                        help="stop learning after H hours of wall time and finish the run as after its whole "
                        "budget (save, export, plot; Ctrl-C or SIGTERM does the same); --resume continues it")
    scratch.add_argument("--train-horizon", type=float, default=None, metavar="SECONDS",
                         help="cut training trials after SECONDS (truncated: PPO bootstraps the value), for more "
                         "starts per env step (default: the whole 60 s trial; evaluation always runs it whole)")
    scratch.add_argument("--n-steps", type=int, default=None,
                         help="PPO/RecurrentPPO rollout length per env (default: 2048 / --n-envs, at least 64)")
    scratch.add_argument("--lstm-hidden", type=int, default=128,
                         help="--algo recurrent-ppo: LSTM hidden size (default %(default)s)")
    parser.add_argument("--no-progress", action="store_true")
    parser.add_argument("--resume", action="store_true",
                        help="continue the run in --out from its final model (same task and settings; the steps "
                             "count on from where it stopped; its best model has to be beaten)")
    parser.add_argument("--overwrite", action="store_true",
                        help="replace the outputs of an earlier run in --out (without it a non-empty --out is refused)")
