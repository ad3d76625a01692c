"""Scripted state-machine policies for the three Vision Blackout tasks (``policies.scripted.machine``
describes them; each module of the package does one job)."""

from policies.scripted.machine import ScriptedPolicy, Snapshot, make_scripted_policy
from policies.scripted.params import ScriptedParams
from policies.scripted.states import TASK_NAMES, State, canonical_task

__all__ = ["TASK_NAMES", "ScriptedParams", "ScriptedPolicy", "Snapshot", "State", "canonical_task",
           "make_scripted_policy"]
