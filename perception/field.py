"""Field, ball and robot geometry: the one source of truth for physics, rendering and perception.

Field frame: origin at the centre mark, x along the field towards the *positive* goal (the goal at
x = +length/2), y to the left, z up; metres. A half field (``goals=1``, the 2021 challenge's) is the positive
half of a ``length`` x ``width`` field: x from the halfway line (x = 0, the centre of the half arc) to the
one goal line at x = length/2. Values follow the SSL rules; a team's own lab field is a
``FieldGeometry(...)`` with its own numbers, or a TOML file of sizes (``load_field``, ``field_from_table``).
"""

from __future__ import annotations

import math
from dataclasses import dataclass, replace
from pathlib import Path
from typing import Any, Mapping

import numpy as np


def _require_positive(owner: str, **values: float) -> None:
    for name, value in values.items():
        if not (isinstance(value, (int, float)) and math.isfinite(value) and value > 0):
            raise ValueError(f"{owner}.{name} must be a positive finite number, got {value!r}")


@dataclass(frozen=True)
class BallSpec:
    """The SSL ball (an orange golf ball)."""

    diameter: float = 0.043
    mass: float = 0.046

    def __post_init__(self) -> None:
        _require_positive("BallSpec", diameter=self.diameter, mass=self.mass)

    @property
    def radius(self) -> float:
        return self.diameter / 2


@dataclass(frozen=True)
class RobotSpec:
    """An SSL robot: a cylinder with a flat front (the dribbler) cut off the circle."""

    diameter: float = 0.18
    height: float = 0.15
    dribbler_chord: float = 0.07
    mass: float = 2.5

    def __post_init__(self) -> None:
        _require_positive(
            "RobotSpec",
            diameter=self.diameter,
            height=self.height,
            dribbler_chord=self.dribbler_chord,
            mass=self.mass,
        )
        if self.dribbler_chord >= self.diameter:
            raise ValueError("RobotSpec.dribbler_chord must be shorter than the diameter")

    @property
    def radius(self) -> float:
        return self.diameter / 2

    @property
    def front_distance(self) -> float:
        """Distance from the robot centre to its flat front face."""
        half = self.dribbler_chord / 2
        return math.sqrt(self.radius**2 - half**2)

    def outline(self, n_arc: int = 24) -> np.ndarray:
        """Polygon of the robot's footprint in the robot frame (x forward, y left), shape (n, 2).

        The flat front spans angles (-a, a) with a = asin(chord / diameter); the rest is the circle.
        """
        a = math.asin(self.dribbler_chord / self.diameter)
        angles = np.linspace(a, 2 * math.pi - a, n_arc)
        return np.stack([self.radius * np.cos(angles), self.radius * np.sin(angles)], axis=1)


@dataclass(frozen=True)
class FieldGeometry:
    """A Small Size League field, with two goals or (``goals=1``) the positive half of one.

    ``length`` and ``width`` are the playing area inside the field lines of the whole field; a half field
    spans x in [0, length / 2] (halfway line to goal line) and y in [-width / 2, width / 2]. The defense
    area is a rectangle ``defense_width`` wide (along y) and ``defense_depth`` deep (along x) against each
    goal line. The boundary wall stands ``boundary_width`` outside the field lines (on a half field also
    behind the halfway line).
    """

    name: str = "division_b"
    length: float = 9.0
    width: float = 6.0
    goal_width: float = 1.0
    goal_depth: float = 0.18
    defense_width: float = 2.0
    defense_depth: float = 1.0
    boundary_width: float = 0.3
    wall_height: float = 0.16
    wall_thickness: float = 0.02
    line_width: float = 0.01
    centre_circle_radius: float = 0.5
    goals: int = 2

    def __post_init__(self) -> None:
        if self.goals not in (1, 2) or isinstance(self.goals, bool):
            raise ValueError(f"FieldGeometry.goals must be 1 (a half field) or 2, got {self.goals!r}")
        _require_positive(
            "FieldGeometry",
            length=self.length,
            width=self.width,
            goal_width=self.goal_width,
            goal_depth=self.goal_depth,
            defense_width=self.defense_width,
            defense_depth=self.defense_depth,
            boundary_width=self.boundary_width,
            wall_height=self.wall_height,
            wall_thickness=self.wall_thickness,
            line_width=self.line_width,
            centre_circle_radius=self.centre_circle_radius,
        )
        if self.goal_width >= self.width:
            raise ValueError("FieldGeometry.goal_width must be smaller than the field width")
        if self.defense_width >= self.width or self.defense_depth >= self.length / 2:
            raise ValueError("FieldGeometry defense area must fit inside one half of the field")
        if self.goal_width > self.defense_width:
            raise ValueError("FieldGeometry.goal_width must not exceed defense_width")
        if self.goal_depth + self.wall_thickness > self.boundary_width:
            raise ValueError("FieldGeometry goal (depth + wall) must fit inside the boundary margin")

    @property
    def half_length(self) -> float:
        return self.length / 2

    @property
    def half_width(self) -> float:
        return self.width / 2

    @property
    def goal_sides(self) -> tuple[int, ...]:
        """The sides that have a goal: (1, -1), or (1,) on a half field."""
        return (1, -1) if self.goals == 2 else (1,)

    @property
    def x_min(self) -> float:
        """The field lines' smallest x: the other goal line, or the halfway line (0) on a half field."""
        return -self.half_length if self.goals == 2 else 0.0

    @property
    def x_max(self) -> float:
        """The field lines' largest x: the positive goal line."""
        return self.half_length

    def centre_arc(self) -> tuple[float, float]:
        """Start and end angle (rad, CCW from +x) of the centre circle's drawn arc: the whole circle, or on a
        half field the half inside it."""
        return (0.0, 2 * math.pi) if self.goals == 2 else (-math.pi / 2, math.pi / 2)

    def goal_centre(self, side: int) -> np.ndarray:
        """Centre of the goal line of the goal at ``x = side * length / 2`` (``side`` is +1 or -1)."""
        self._check_side(side)
        return np.array([side * self.half_length, 0.0])

    def goal_posts(self, side: int) -> np.ndarray:
        """Inner front corners of the goal, shape (2, 2): the post on the left, then on the right,
        as seen by a robot facing that goal from the field."""
        self._check_side(side)
        x = side * self.half_length
        g = self.goal_width / 2
        # Facing +x the left post has +y; facing -x it has -y.
        return np.array([[x, side * g], [x, -side * g]])

    def in_defense_area(self, xy: np.ndarray, side: int, margin: float = 0.0) -> np.ndarray:
        """Whether points ``xy`` (..., 2) lie in the defense area of goal ``side`` grown by ``margin``."""
        self._check_side(side)
        xy = np.asarray(xy, dtype=float)
        x = xy[..., 0] * side
        inside_x = (x >= self.half_length - self.defense_depth - margin) & (x <= self.half_length + margin)
        inside_y = np.abs(xy[..., 1]) <= self.defense_width / 2 + margin
        return inside_x & inside_y

    def in_field(self, xy: np.ndarray, margin: float = 0.0) -> np.ndarray:
        """Whether points ``xy`` (..., 2) lie inside the field lines grown by ``margin``."""
        xy = np.asarray(xy, dtype=float)
        x = xy[..., 0]
        return (x >= self.x_min - margin) & (x <= self.x_max + margin) & (np.abs(xy[..., 1]) <= self.half_width + margin)

    def inside_walls(self, xy: np.ndarray, radius: float = 0.0) -> np.ndarray:
        """Whether discs of ``radius`` centred at ``xy`` (..., 2) lie inside the boundary wall's inner face."""
        return self.in_field(xy, self.boundary_width - radius)

    def in_goal(self, xy: np.ndarray, side: int) -> np.ndarray:
        """Whether points ``xy`` (..., 2) lie inside goal ``side`` (behind the goal line, between the walls)."""
        self._check_side(side)
        xy = np.asarray(xy, dtype=float)
        x = xy[..., 0] * side
        return (x > self.half_length) & (x <= self.half_length + self.goal_depth) & (
            np.abs(xy[..., 1]) < self.goal_width / 2
        )

    def landmarks(self) -> dict[str, np.ndarray]:
        """Named floor points (x, y, z=0) usable for extrinsic calibration, in the field frame.

        Names: ``centre_mark``; ``goal_{pos,neg}_centre``; ``goal_{pos,neg}_post_{left,right}``
        (left/right as seen facing that goal); ``defense_{pos,neg}_{front,back}_{left,right}``
        (front = the corner on the field side, back = on the goal line);
        ``field_corner_{pos,neg}_{left,right}``. A half field has the ``pos`` names only, and
        ``halfway_{left,right}`` (the ends of the halfway line, left/right as seen facing the goal).
        """
        points: dict[str, tuple[float, float]] = {"centre_mark": (0.0, 0.0)}
        if self.goals == 1:
            points["halfway_left"] = (0.0, self.half_width)
            points["halfway_right"] = (0.0, -self.half_width)
        for side, tag in ((1, "pos"), (-1, "neg"))[: self.goals]:
            points[f"goal_{tag}_centre"] = tuple(self.goal_centre(side))
            left, right = self.goal_posts(side)
            points[f"goal_{tag}_post_left"] = tuple(left)
            points[f"goal_{tag}_post_right"] = tuple(right)
            x_back = side * self.half_length
            x_front = side * (self.half_length - self.defense_depth)
            d = self.defense_width / 2
            for lr, sign in (("left", side), ("right", -side)):
                points[f"defense_{tag}_front_{lr}"] = (x_front, sign * d)
                points[f"defense_{tag}_back_{lr}"] = (x_back, sign * d)
                points[f"field_corner_{tag}_{lr}"] = (x_back, sign * self.half_width)
        return {k: np.array([v[0], v[1], 0.0]) for k, v in points.items()}

    def field_lines(self) -> list[tuple[np.ndarray, np.ndarray]]:
        """Straight field-line centre segments as (start, end) pairs of (x, y) points.

        The centre circle is given separately by ``centre_circle_radius`` and ``centre_arc``.
        """
        hl, hw, x0 = self.half_length, self.half_width, self.x_min
        segs = [
            ((x0, -hw), (hl, -hw)),
            ((x0, hw), (hl, hw)),
            ((hl, -hw), (hl, hw)),
            ((0.0, -hw), (0.0, hw)),
            ((x0, 0.0), (hl, 0.0)),
        ]
        if self.goals == 2:
            segs.insert(2, ((-hl, -hw), (-hl, hw)))
        for side in self.goal_sides:
            xb = side * hl
            xf = side * (hl - self.defense_depth)
            d = self.defense_width / 2
            segs += [((xb, d), (xf, d)), ((xf, d), (xf, -d)), ((xf, -d), (xb, -d))]
        return [(np.array(a, dtype=float), np.array(b, dtype=float)) for a, b in segs]

    def goal_walls(self, side: int) -> list[tuple[np.ndarray, np.ndarray]]:
        """Centre lines of the three goal walls of goal ``side`` as (start, end) (x, y) pairs:
        left side wall, back wall, right side wall. Walls are ``wall_thickness`` thick and stand
        just outside the goal's inner volume."""
        self._check_side(side)
        x0 = side * self.half_length
        x1 = side * (self.half_length + self.goal_depth + self.wall_thickness / 2)
        y = self.goal_width / 2 + self.wall_thickness / 2
        return [
            (np.array([x0, y]), np.array([x1, y])),
            (np.array([x1, y]), np.array([x1, -y])),
            (np.array([x1, -y]), np.array([x0, -y])),
        ]

    def disc_hits_goal_wall(self, xy: "tuple[float, float] | np.ndarray", radius: float) -> bool:
        """Whether a disc of ``radius`` centred at ``xy`` overlaps one of the goals' walls."""
        p = np.asarray(xy, dtype=float)
        reach = radius + self.wall_thickness / 2
        for side in self.goal_sides:
            for a, b in self.goal_walls(side):
                d = b - a
                t = float(np.clip(np.dot(p - a, d) / np.dot(d, d), 0.0, 1.0))
                if float(np.hypot(*(p - a - t * d))) < reach:
                    return True
        return False

    def boundary(self) -> np.ndarray:
        """Corners of the boundary wall's inner face, shape (4, 2), counter-clockwise."""
        x1 = self.x_max + self.boundary_width
        x0 = self.x_min - self.boundary_width
        hy = self.half_width + self.boundary_width
        return np.array([[x1, hy], [x0, hy], [x0, -hy], [x1, -hy]])

    def with_values(self, **changes: float) -> "FieldGeometry":
        """A copy with some values changed (validated again)."""
        return replace(self, **changes)

    def _check_side(self, side: int) -> None:
        if side not in self.goal_sides:
            if side in (1, -1):
                raise ValueError(f"field {self.name!r} is a half field: its one goal is on side +1, got side {side!r}")
            raise ValueError(f"goal side must be +1 or -1, got {side!r}")


DIVISION_B = FieldGeometry()
DIVISION_A = FieldGeometry(
    name="division_a", length=12.0, width=9.0, goal_width=1.8, defense_width=3.6, defense_depth=1.8,
    centre_circle_radius=0.5,
)
# The 2021 hardware-challenge field: a half field 3 m from the goal line to the halfway line and 4 m wide,
# one 0.7 m goal, a 2 m x 0.8 m defense area, the centre circle's half arc (0.5 m) on the halfway line.
CHALLENGE_2021 = FieldGeometry(
    name="challenge_2021", length=6.0, width=4.0, goal_width=0.7, defense_width=2.0, defense_depth=0.8,
    centre_circle_radius=0.5, goals=1,
)

FIELDS: dict[str, FieldGeometry] = {f.name: f for f in (DIVISION_B, DIVISION_A, CHALLENGE_2021)}
CHALLENGE_FIELD = CHALLENGE_2021.name
"""The Vision Blackout challenge's field: the default of the policy benchmark, policy training and ``run --sim``
(the env itself defaults to Division B)."""


FIELD_SIZES: tuple[str, ...] = ("length", "width", "goal_width", "goal_depth", "defense_width", "defense_depth",
                                "boundary_width", "centre_circle_radius", "wall_height", "wall_thickness", "line_width")
"""The sizes (m) a lab field's TOML table may set; ``name`` picks the named field it starts from, ``goals``
the number of goals (1: a half field)."""
FIELD_KEYS: tuple[str, ...] = ("name", "goals") + FIELD_SIZES


def field_from_table(table: Mapping[str, Any], where: str) -> FieldGeometry:
    """A field from a TOML table: ``name`` (a named field to start from, default ``division_b``), ``goals``
    (1 or 2) and any of ``FIELD_SIZES`` (m). With no change the named field itself; otherwise a copy named
    ``<name>_custom`` (or ``label`` if given). Bad keys or values: ``ValueError`` naming ``where`` and the key."""
    if not isinstance(table, Mapping):
        raise ValueError(f"{where}: the field must be a table, got {type(table).__name__}")
    allowed = FIELD_KEYS + ("label",)
    unknown = sorted(set(table) - set(allowed))
    if unknown:
        raise ValueError(f"{where}: unknown key(s) {', '.join(map(repr, unknown))}; expected any of {', '.join(allowed)}")
    name = table.get("name", DIVISION_B.name)
    if name not in FIELDS:
        raise ValueError(f"{where}: name: must be one of {', '.join(FIELDS)}, got {name!r}")
    base = FIELDS[name]
    changes: dict[str, Any] = {}
    for key in FIELD_SIZES:
        if key in table:
            v = table[key]
            if isinstance(v, bool) or not isinstance(v, (int, float)) or not math.isfinite(v) or not 0 < v <= 30:
                raise ValueError(f"{where}: {key}: must be a number in (0, 30] (m), got {v!r}")
            changes[key] = float(v)
    if "goals" in table:
        if table["goals"] not in (1, 2) or isinstance(table["goals"], bool):
            raise ValueError(f"{where}: goals: must be 1 (a half field) or 2, got {table['goals']!r}")
        changes["goals"] = int(table["goals"])
    label = table.get("label")
    if label is not None and not (isinstance(label, str) and label):
        raise ValueError(f"{where}: label: must be a non-empty string, got {label!r}")
    if not changes:
        return base
    try:
        return replace(base, name=label or f"{base.name}_custom", **changes)
    except ValueError as exc:
        raise ValueError(f"{where}: {exc}") from None


def load_field(path: "str | Path") -> FieldGeometry:
    """A lab field from a TOML file of ``FIELD_KEYS`` (see ``field_from_table``); named after the file
    unless it sets ``label``."""
    try:
        import tomllib
    except ModuleNotFoundError:  # Python < 3.11
        import tomli as tomllib

    path = Path(path)
    if not path.is_file():
        raise FileNotFoundError(f"field file not found: {path}")
    try:
        table = tomllib.loads(path.read_text(encoding="utf-8"))
    except tomllib.TOMLDecodeError as exc:
        raise ValueError(f"{path}: not valid TOML: {exc}") from None
    table = dict(table)
    table.setdefault("label", path.stem)
    return field_from_table(table, str(path))


def get_field(name_or_field: "str | Path | FieldGeometry") -> FieldGeometry:
    """A named field (``division_b``, ``division_a``, ``challenge_2021``), a lab field's ``.toml`` file
    (``load_field``), or a ``FieldGeometry`` passed through."""
    if isinstance(name_or_field, FieldGeometry):
        return name_or_field
    if isinstance(name_or_field, Path) or (isinstance(name_or_field, str) and name_or_field.endswith(".toml")):
        return load_field(name_or_field)
    try:
        return FIELDS[name_or_field]
    except (KeyError, TypeError):
        raise ValueError(
            f"unknown field {name_or_field!r}; choose one of {sorted(FIELDS)} or a lab field's .toml file"
        ) from None


BALL = BallSpec()
ROBOT = RobotSpec()

__all__ = [
    "CHALLENGE_FIELD",
    "BallSpec",
    "RobotSpec",
    "FieldGeometry",
    "DIVISION_A",
    "DIVISION_B",
    "CHALLENGE_2021",
    "FIELDS",
    "FIELD_KEYS",
    "FIELD_SIZES",
    "field_from_table",
    "get_field",
    "load_field",
    "BALL",
    "ROBOT",
]
