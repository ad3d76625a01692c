"""The Vision Blackout tasks (scored by the 2020-2022 technical-challenge rules, ``ssl_blackout_env.rules``), by name."""

from __future__ import annotations

from ssl_blackout_env.tasks.base import (
    FAIL_BALL_LEFT_FIELD,
    FAIL_GOAL_NOT_KICKED,
    FAIL_IDLE,
    FAIL_ROBOT_IN_DEFENSE_AREA,
    FAIL_ROBOT_LEFT_FIELD,
    RewardConfig,
    StartState,
    Task,
    TaskStep,
)
from ssl_blackout_env.tasks.grab_ball import GrabBall
from ssl_blackout_env.tasks.move_to_point import FAIL_OFF_TARGET, MoveToPoint
from ssl_blackout_env.tasks.score_defended_goal import ScoreDefendedGoal
from ssl_blackout_env.tasks.score_empty_goal import ScoreEmptyGoal

TASKS: dict[str, type[Task]] = {cls.name: cls for cls in (GrabBall, ScoreEmptyGoal, ScoreDefendedGoal, MoveToPoint)}


def make_task(task: "str | Task") -> Task:
    """A task object from its name (``grab_ball``, ``score_empty_goal``, ``score_defended_goal``,
    ``move_to_point``) or as given."""
    if isinstance(task, Task):
        return task
    try:
        return TASKS[task]()
    except (KeyError, TypeError):
        raise ValueError(f"unknown task {task!r}; choose one of {sorted(TASKS)} or pass a Task object") from None


__all__ = [
    "TASKS",
    "make_task",
    "Task",
    "TaskStep",
    "StartState",
    "RewardConfig",
    "GrabBall",
    "ScoreEmptyGoal",
    "ScoreDefendedGoal",
    "MoveToPoint",
    "FAIL_OFF_TARGET",
    "FAIL_BALL_LEFT_FIELD",
    "FAIL_ROBOT_LEFT_FIELD",
    "FAIL_ROBOT_IN_DEFENSE_AREA",
    "FAIL_GOAL_NOT_KICKED",
    "FAIL_IDLE",
]
