"""Scripted state-machine policies for the Vision Blackout tasks: the ball tasks' (``policies.scripted.machine``
describes it; each module of the package does one job) and MoveToPoint's (``policies.scripted.move_to_point``)."""

from policies.scripted.machine import ScriptedPolicy, Snapshot, make_scripted_policy
from policies.scripted.params import ScriptedParams
from policies.scripted.move_to_point import MoveState, MoveToPointPolicy
from policies.scripted.states import BALL_TASKS, TASK_NAMES, State, canonical_task

__all__ = ["BALL_TASKS", "MoveState", "MoveToPointPolicy", "TASK_NAMES", "ScriptedParams", "ScriptedPolicy",
           "Snapshot", "State", "canonical_task", "make_scripted_policy"]
