"""The scripted policies' states and task names."""

from __future__ import annotations

from enum import Enum

TASK_NAMES: tuple[str, ...] = ("grab_ball", "empty_goal", "defended_goal", "move_to_point")
_TASK_ALIASES: dict[str, str] = {
    "grab_ball": "grab_ball",
    "grabball": "grab_ball",
    "sslblackout/grabball_v0": "grab_ball",
    "empty_goal": "empty_goal",
    "score_empty_goal": "empty_goal",
    "scoreemptygoal": "empty_goal",
    "sslblackout/scoreemptygoal_v0": "empty_goal",
    "defended_goal": "defended_goal",
    "score_defended_goal": "defended_goal",
    "scoredefendedgoal": "defended_goal",
    "sslblackout/scoredefendedgoal_v0": "defended_goal",
    "move_to_point": "move_to_point",
    "movetopoint": "move_to_point",
    "sslblackout/movetopoint_v0": "move_to_point",
}
BALL_TASKS: tuple[str, ...] = ("grab_ball", "empty_goal", "defended_goal")
"""The tasks of the ball state machine (``policies.scripted.machine``); move_to_point has its own policy."""


def canonical_task(name: str) -> str:
    """``grab_ball`` / ``empty_goal`` / ``defended_goal`` / ``move_to_point`` from a task name, the env's task
    name or an env id."""
    key = str(name).strip().lower().replace("-", "_")
    try:
        return _TASK_ALIASES[key]
    except KeyError:
        raise ValueError(f"unknown task {name!r}; choose one of {list(TASK_NAMES)}") from None


class State(str, Enum):
    """The state machine's states (``policies.scripted.machine`` describes each)."""

    SEARCH = "search"
    EXPLORE = "explore"
    APPROACH = "approach"
    CAPTURE = "capture"
    HOLD = "hold"
    CARRY = "carry"
    KICK = "kick"
    FOLLOW = "follow"
    LOCALISE = "localise"
