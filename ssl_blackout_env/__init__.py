"""The SSL Vision Blackout simulator: Gymnasium environments of the technical-challenge tasks.

``import ssl_blackout_env`` registers ``SSLBlackout/GrabBall-v0``, ``SSLBlackout/ScoreEmptyGoal-v0``,
``SSLBlackout/ScoreDefendedGoal-v0`` and ``SSLBlackout/MoveToPoint-v0`` (keyword arguments of ``gymnasium.make`` go to ``SSLBlackoutEnv``).
"""

from __future__ import annotations

from gymnasium.envs.registration import register, registry

TRIAL_TIME = 60.0
CONTROL_HZ = 30.0
MAX_EPISODE_STEPS = round(TRIAL_TIME * CONTROL_HZ)

ENV_IDS: dict[str, str] = {
    "SSLBlackout/GrabBall-v0": "grab_ball",
    "SSLBlackout/ScoreEmptyGoal-v0": "score_empty_goal",
    "SSLBlackout/ScoreDefendedGoal-v0": "score_defended_goal",
    "SSLBlackout/MoveToPoint-v0": "move_to_point",
}

for _env_id, _task in ENV_IDS.items():
    if _env_id not in registry:
        register(
            id=_env_id,
            entry_point="ssl_blackout_env.env:SSLBlackoutEnv",
            max_episode_steps=MAX_EPISODE_STEPS,
            kwargs={"task": _task},
        )

__all__ = ["ENV_IDS", "MAX_EPISODE_STEPS", "TRIAL_TIME", "CONTROL_HZ"]
