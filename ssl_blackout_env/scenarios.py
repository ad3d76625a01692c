"""Scenario files: given starts (the technical committee's start diagrams) to run many times.

A file is JSON::

    {"field": "challenge_2021", "rules": "2021",
     "scenarios": [
       {"name": "e1", "task": "empty_goal",
        "robot": {"x": 1.2, "y": 1.1, "heading_deg": -120.0}, "ball": {"x": 0.3, "y": -0.8}},
       {"name": "d1", "task": "defended_goal", "robot": {...}, "ball": {...},
        "defender": {"x": 2.97, "y": -0.25, "heading_deg": 170.0}},
       {"name": "p1", "task": "move_to_point", "robot": {...}, "target": {"x": 2.0, "y": -1.0}}]}

Tasks: ``grab_ball``, ``empty_goal``, ``defended_goal``, ``move_to_point``; ``defender`` only (and always)
for ``defended_goal``, ``target`` only (and always) for ``move_to_point``, which has no ``ball``. Positions in
the field frame (m; x towards the target goal, y left, headings in degrees counter-clockwise from +x).
``field`` is a field name or a lab field's ``.toml`` (relative to the file); ``rules`` is optional (default:
the field's edition). Robot, defender and ball (as discs) must lie inside the walls, clear of the goal walls
and of each other; a robot may overlap the goal line or stand partly in the goal mouth. Every problem is one
``ValueError`` line naming the file, the scenario and the key or object; a file is checked whole before
anything runs.
"""

from __future__ import annotations

import json
import math
from dataclasses import dataclass
from pathlib import Path
from typing import Any, Mapping

from perception.field import BALL, ROBOT, BallSpec, FieldGeometry, RobotSpec, get_field
from ssl_blackout_env.rules import check_edition, default_edition
from ssl_blackout_env.tasks.base import StartState

SCENARIO_TASKS: dict[str, str] = {
    "grab_ball": "grab_ball",
    "empty_goal": "score_empty_goal",
    "defended_goal": "score_defended_goal",
    "move_to_point": "move_to_point",
}
"""A scenario's task name -> the env's task name (``ssl_blackout_env.tasks.TASKS``)."""

_POSE_KEYS = ("x", "y", "heading_deg")
_POINT_KEYS = ("x", "y")


@dataclass(frozen=True)
class Scenario:
    """One validated scenario: its name, task (a scenario task name) and the start it gives."""

    name: str
    task: str
    start: StartState

    @property
    def env_task(self) -> str:
        return SCENARIO_TASKS[self.task]


@dataclass(frozen=True)
class ScenarioFile:
    """A validated scenario file: the field, the rules edition and the scenarios in file order."""

    path: str
    field: FieldGeometry
    field_spec: str
    """The field as the file names it (a named field, or the absolute path of a lab field's .toml)."""
    rules: str | None
    scenarios: tuple[Scenario, ...]
    entries: tuple[dict, ...]
    """The scenarios' JSON objects, as read (what ``env.reset(options={"scenario": entry})`` takes)."""

    def edition(self, task: str) -> str:
        """The rules edition the scenarios of ``task`` (a scenario task name) run under."""
        return self.rules or default_edition(self.field, SCENARIO_TASKS[task])

    def tasks(self) -> tuple[str, ...]:
        """The scenario tasks present, in first-appearance order."""
        return tuple(dict.fromkeys(s.task for s in self.scenarios))


class _Where:
    def __init__(self, origin: str, name: Any, index: int) -> None:
        self.prefix = f"{origin}: scenario {name!r}" if isinstance(name, str) and name else f"{origin}: scenario #{index}"

    def error(self, key: str, msg: str) -> ValueError:
        return ValueError(f"{self.prefix}: {key}: {msg}")


def _number(where: _Where, key: str, value: Any) -> float:
    if isinstance(value, bool) or not isinstance(value, (int, float)) or not math.isfinite(value):
        raise where.error(key, f"must be a finite number, got {value!r}")
    return float(value)


def _object(where: _Where, key: str, value: Any, keys: tuple[str, ...]) -> tuple[float, ...]:
    if not isinstance(value, Mapping):
        raise where.error(key, f"must be an object with {', '.join(keys)}, got {value!r}")
    missing = [k for k in keys if k not in value]
    if missing:
        raise where.error(f"{key}.{missing[0]}", "is missing")
    unknown = sorted(set(value) - set(keys))
    if unknown:
        raise where.error(f"{key}.{unknown[0]}", f"unknown key; expected {', '.join(keys)}")
    return tuple(_number(where, f"{key}.{k}", value[k]) for k in keys)


def parse_scenario(entry: Any, field: FieldGeometry, origin: str = "scenario", index: int = 0,
                   robot_spec: RobotSpec = ROBOT, ball_spec: BallSpec = BALL) -> Scenario:
    """Validate one scenario's JSON object against ``field``; ``origin`` and ``index`` name it in errors."""
    if not isinstance(entry, Mapping):
        raise ValueError(f"{origin}: scenario #{index}: must be an object, got {type(entry).__name__}")
    name = entry.get("name")
    where = _Where(origin, name, index)
    if not (isinstance(name, str) and name):
        raise where.error("name", f"must be a non-empty string, got {name!r}")
    task = entry.get("task")
    if task not in SCENARIO_TASKS:
        raise where.error("task", f"must be one of {', '.join(SCENARIO_TASKS)}, got {task!r}")
    required = ["name", "task", "robot"]
    required += ["target"] if task == "move_to_point" else ["ball"]
    if task == "defended_goal":
        required.append("defender")
    for key in required:
        if key not in entry:
            raise where.error(key, f"is missing (a {task} scenario needs {', '.join(required)})")
    unknown = sorted(set(entry) - set(required))
    if unknown:
        raise where.error(unknown[0], f"not allowed in a {task} scenario (keys: {', '.join(required)})")
    rx, ry, rh = _object(where, "robot", entry["robot"], _POSE_KEYS)
    robot = (rx, ry, math.radians(rh))
    defenders: tuple[tuple[float, float, float], ...] = ()
    if "defender" in entry:
        dx, dy, dh = _object(where, "defender", entry["defender"], _POSE_KEYS)
        defenders = ((dx, dy, math.radians(dh)),)
    r, rb = robot_spec.radius, ball_spec.radius
    discs = [("robot", (rx, ry), r)] + [("defender", d[:2], r) for d in defenders]
    if task == "move_to_point":
        target = _object(where, "target", entry["target"], _POINT_KEYS)
        if not bool(field.inside_walls(target)):
            raise where.error("target", f"{target} lies outside the walls of field {field.name!r}")
        start = _move_to_point_start(robot, target)
    else:
        ball = _object(where, "ball", entry["ball"], _POINT_KEYS)
        discs.append(("ball", ball, rb))
        start = StartState(robot=robot, ball=ball, target_side=1, defenders=defenders)
    for obj, xy, radius in discs:
        if not bool(field.inside_walls(xy, radius)):
            raise where.error(obj, f"at {tuple(xy)} lies outside the walls of field {field.name!r} (or overlaps one)")
        if field.disc_hits_goal_wall(xy, radius):
            raise where.error(obj, f"at {tuple(xy)} overlaps a goal wall")
    for i, (a, pa, ra) in enumerate(discs):
        for b, pb, rb_ in discs[i + 1:]:
            if math.hypot(pa[0] - pb[0], pa[1] - pb[1]) < ra + rb_:
                raise where.error(a, f"overlaps the {b}")
    return Scenario(name=name, task=task, start=start)


def _move_to_point_start(robot: tuple[float, float, float], target: tuple[float, ...]) -> StartState:
    from ssl_blackout_env.tasks import TASKS

    if "move_to_point" not in TASKS:
        raise ValueError("this version has no move_to_point task")
    from ssl_blackout_env.tasks.move_to_point import PARKED_BALL

    return StartState(robot=robot, ball=PARKED_BALL, target_side=1, target=target)


def scenario_start(scenario: "Mapping | Scenario", task: str, field: FieldGeometry, robot_spec: RobotSpec = ROBOT,
                   ball_spec: BallSpec = BALL) -> StartState:
    """The start of a scenario (its JSON object, or a ``Scenario``) for an env of ``task`` on ``field``."""
    if not isinstance(scenario, Scenario):
        scenario = parse_scenario(scenario, field, "options['scenario']", 0, robot_spec, ball_spec)
    if scenario.env_task != task:
        raise ValueError(f"scenario {scenario.name!r} is a {scenario.task} scenario; this env runs {task}")
    return scenario.start


def load_scenarios(path: "str | Path") -> ScenarioFile:
    """Read and validate a whole scenario file (see the module docstring)."""
    path = Path(path)
    if not path.is_file():
        raise FileNotFoundError(f"scenario file not found: {path}")
    origin = str(path)
    try:
        data = json.loads(path.read_text(encoding="utf-8"))
    except json.JSONDecodeError as exc:
        raise ValueError(f"{origin}: not valid JSON: {exc}") from None
    except UnicodeDecodeError as exc:
        raise ValueError(f"{origin}: not a UTF-8 text file: {exc}") from None
    if not isinstance(data, dict):
        raise ValueError(f"{origin}: must be a JSON object with field, rules and scenarios")
    unknown = sorted(set(data) - {"field", "rules", "scenarios"})
    if unknown:
        raise ValueError(f"{origin}: {unknown[0]}: unknown key; expected field, rules, scenarios")
    spec = data.get("field")
    if not (isinstance(spec, str) and spec):
        raise ValueError(f"{origin}: field: must be a field name or a .toml file, got {spec!r}")
    if spec.endswith(".toml") and not Path(spec).is_absolute():
        spec = str((path.parent / spec).resolve())
    try:
        field = get_field(spec)
    except (ValueError, FileNotFoundError) as exc:
        raise ValueError(f"{origin}: field: {exc}") from None
    rules = data.get("rules")
    if rules is not None:
        try:
            check_edition(rules)
        except ValueError as exc:
            raise ValueError(f"{origin}: rules: {exc}") from None
    entries = data.get("scenarios")
    if not isinstance(entries, list) or not entries:
        raise ValueError(f"{origin}: scenarios: must be a non-empty list of scenario objects")
    scenarios = tuple(parse_scenario(e, field, origin, i) for i, e in enumerate(entries))
    seen: set[str] = set()
    for s in scenarios:
        if s.name in seen:
            raise ValueError(f"{origin}: scenario {s.name!r}: name: used twice")
        seen.add(s.name)
    if rules is not None:
        from ssl_blackout_env.rules import rules_for

        for s in scenarios:
            try:
                rules_for(rules, s.env_task)
            except ValueError as exc:
                raise ValueError(f"{origin}: scenario {s.name!r}: task: {exc}") from None
    return ScenarioFile(path=origin, field=field, field_spec=spec, rules=rules, scenarios=scenarios,
                        entries=tuple(dict(e) for e in entries))


__all__ = ["SCENARIO_TASKS", "Scenario", "ScenarioFile", "parse_scenario", "scenario_start", "load_scenarios"]
