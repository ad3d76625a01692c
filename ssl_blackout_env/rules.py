"""The technical challenge's rules, edition by edition (``../shared/RULES.md``; docs/env.md has the choices).

A ``Rules`` object holds what one edition says about one task: which goals and defense zones count, whether
the goal must come from a flat kick, whether the trial also ends after a time without moving, and the most
points a trial can earn. ``rules_for(edition, task)`` builds it; ``default_edition(field, task)`` is the
edition a field plays by when none is given.
"""

from __future__ import annotations

from dataclasses import dataclass

from perception.field import FieldGeometry

EDITIONS: tuple[str, ...] = ("2020", "2021", "2022")

STAGES: dict[str, dict[str, int]] = {
    "2020": {"grab_ball": 1, "score_empty_goal": 2, "score_defended_goal": 3, "move_to_point": 4},
    "2021": {"grab_ball": 1, "score_empty_goal": 2, "score_defended_goal": 3},
    "2022": {"grab_ball": 1, "score_empty_goal": 2, "move_to_point": 3},
}
"""The stage number of each task in each edition (a task missing from an edition is not played in it)."""

MAX_POINTS: dict[str, int] = {"grab_ball": 3, "score_empty_goal": 4, "score_defended_goal": 4}
"""The most rule points a trial can earn (the same in every edition); move_to_point has a score, no points."""

STILL_SPEED = 0.05
"""Below this speed (m/s) and ``STILL_OMEGA`` the robot counts as not moving (2022 stage 1's 10 s end)."""
STILL_OMEGA = 0.2
"""rad/s; see ``STILL_SPEED``."""


@dataclass(frozen=True)
class Rules:
    """One edition's rules for one task.

    ``either_goal``: a ball fully in either goal counts (2020, 2022), else only the target goal (2021).
    ``any_defense_zone``: the ball entering any defense zone earns its point and the robot entering any
    defense zone costs its point (2020, 2022), else only the target goal's zone (2021). ``kick_required``:
    the goal counts only from a flat kick (2021 stage 3). ``idle_end``: the trial also ends after this many
    seconds without moving once the robot has moved (2022 stage 1), or None.
    """

    edition: str
    task: str
    stage: int
    either_goal: bool
    any_defense_zone: bool
    kick_required: bool
    idle_end: float | None
    max_points: int | None

    def goal_sides(self, field: FieldGeometry, target_side: int) -> tuple[int, ...]:
        """The goals (sides) whose goal counts."""
        return field.goal_sides if self.either_goal else (target_side,)

    def zone_sides(self, field: FieldGeometry, target_side: int) -> tuple[int, ...]:
        """The defense zones (sides) that earn the ball's point and cost the robot's."""
        return field.goal_sides if self.any_defense_zone else (target_side,)


def check_edition(edition: str) -> str:
    if edition not in EDITIONS:
        raise ValueError(f"unknown rules edition {edition!r}; choose one of {', '.join(EDITIONS)}")
    return edition


def rules_for(edition: str, task: str) -> Rules:
    """The rules of ``edition`` for ``task`` (a task name of ``ssl_blackout_env.tasks``)."""
    check_edition(edition)
    stages = STAGES[edition]
    if task not in stages:
        played = ", ".join(e for e in EDITIONS if task in STAGES[e])
        raise ValueError(f"the {edition} rules have no {task} stage; use rules = {played or 'none'}")
    either = edition in ("2020", "2022")
    return Rules(
        edition=edition,
        task=task,
        stage=stages[task],
        either_goal=either,
        any_defense_zone=either,
        kick_required=edition == "2021" and task == "score_defended_goal",
        idle_end=10.0 if edition == "2022" and task == "grab_ball" else None,
        max_points=MAX_POINTS.get(task),
    )


_PREFERENCE: dict[int, tuple[str, ...]] = {1: ("2021", "2022", "2020"), 2: ("2022", "2020", "2021")}
"""Per number of goals, the editions in the order a field prefers them: the half field was 2021's field,
Division B that of 2022 and 2020."""


def field_edition(field: FieldGeometry) -> str:
    """The edition a field is played under: the half field (``challenge_2021`` and any one-goal lab field)
    under 2021, a two-goal field (``division_b`` and two-goal lab fields) under 2022."""
    return _PREFERENCE[field.goals][0]


def default_edition(field: FieldGeometry, task: str) -> str:
    """``field_edition(field)``, or where that edition has no stage of ``task`` the next one that has it:
    on a two-goal field 2020 (the defended goal), on the half field 2022 (move to point)."""
    for edition in _PREFERENCE[field.goals]:
        if task in STAGES[edition]:
            return edition
    raise ValueError(f"no rules edition has a {task} stage")


__all__ = ["EDITIONS", "STAGES", "MAX_POINTS", "Rules", "rules_for", "check_edition", "field_edition",
           "default_edition", "STILL_SPEED", "STILL_OMEGA"]
