"""Physics properties of the pymunk world: deceleration, walls, dribbler, kick, acceleration, determinism."""

from __future__ import annotations

import math

import numpy as np
import pytest

from perception.action import RobotCommand
from perception.field import CHALLENGE_2021, DIVISION_B, ROBOT
from ssl_blackout_env.physics import PhysicsConfig, World

DT = 1 / 30
FAR = (-4.0, -2.8, 0.0)  # a robot pose out of the way


def _cross(o, a, b):
    return (a[0] - o[0]) * (b[1] - o[1]) - (a[1] - o[1]) * (b[0] - o[0])


def segments_cross(p, q, a, b) -> bool:
    """Whether segment p-q properly crosses segment a-b."""
    d1, d2 = _cross(a, b, p), _cross(a, b, q)
    d3, d4 = _cross(p, q, a), _cross(p, q, b)
    return (d1 > 0) != (d2 > 0) and (d3 > 0) != (d4 > 0) and d1 != 0 and d2 != 0


def wall_lines(field):
    lines = [(tuple(a), tuple(b)) for side in field.goal_sides for a, b in field.goal_walls(side)]
    c = field.boundary()
    lines += [(tuple(c[i]), tuple(c[(i + 1) % 4])) for i in range(4)]
    return lines


@pytest.mark.parametrize("decel", [0.3, 0.5, 1.0])
def test_ball_deceleration_matches_config(decel):
    w = World(DIVISION_B, PhysicsConfig(ball_deceleration=decel))
    w.reset(FAR, (-2.0, 0.0), ball_velocity=(3.0, 0.5))
    v0 = w.ball_speed
    x0 = np.array([w.ball_x, w.ball_y])
    for _ in range(30):
        w.step(RobotCommand(), DT)
    measured = (v0 - w.ball_speed) / 1.0
    assert measured == pytest.approx(decel, rel=0.05)
    travelled = np.linalg.norm(np.array([w.ball_x, w.ball_y]) - x0)
    assert travelled == pytest.approx(v0 - decel / 2, rel=0.05)


def test_ball_stops_and_never_reverses():
    w = World(DIVISION_B)
    w.reset(FAR, (0.0, 0.0), ball_velocity=(0.4, 0.0))
    xs = []
    for _ in range(60):
        w.step(RobotCommand(), DT)
        xs.append(w.ball_x)
        assert w.ball_vx >= 0.0
    assert w.ball_speed == 0.0
    assert np.all(np.diff(xs) >= 0)
    assert xs[-1] == pytest.approx(0.4**2 / (2 * 0.5), rel=0.05)


@pytest.mark.parametrize("field", [DIVISION_B, CHALLENGE_2021], ids=lambda f: f.name)
def test_fast_ball_never_passes_through_walls(field):
    """Property test: 6.5 m/s balls from random poses aimed at random wall points never cross a wall."""
    rng = np.random.default_rng(0)
    lines = wall_lines(field)
    (hx, hy), (x0, _) = field.boundary()[:2].tolist()  # a half field: x0 = -0.3 behind the halfway line
    r = 0.0215
    w = World(field)
    for case in range(120):
        a, b = lines[rng.integers(len(lines))]
        target = np.array(a) + rng.uniform(0, 1) * (np.array(b) - np.array(a))
        start = np.array([rng.uniform(x0 + 0.1, hx - 0.1), rng.uniform(-hy + 0.1, hy - 0.1)])
        if any(field.in_goal(start, side) for side in field.goal_sides) or np.linalg.norm(target - start) < 0.2:
            continue
        if any(abs(_cross(p, q, start)) / math.dist(p, q) < 0.06
               and np.dot(start - np.array(p), np.array(q) - np.array(p)) > 0
               and np.dot(start - np.array(q), np.array(p) - np.array(q)) > 0 for p, q in lines):
            continue  # starting on a wall
        v = (target - start) / np.linalg.norm(target - start) * 6.5
        xr = (x0 + hx) / 2
        w.reset((xr, -hy + 0.12, 0.0) if start[1] > 0 else (xr, hy - 0.12, 0.0), tuple(start), ball_velocity=tuple(v))
        prev = (w.ball_x, w.ball_y)
        for _ in range(60):
            w.step(RobotCommand(), 1 / 120)
            now = (w.ball_x, w.ball_y)
            for p, q in lines:
                assert not segments_cross(prev, now, p, q), f"case {case}: ball crossed wall {p}-{q}"
            # Contacts are found after at most one substep of travel (max_ball_travel = 0.02 m) of overlap.
            assert x0 + r - 0.025 <= now[0] <= hx - r + 0.025 and abs(now[1]) <= hy - r + 0.025
            prev = now


def test_ball_kicked_by_the_robot_never_passes_through_walls():
    """Property test with real kicks: the robot catches the ball at random poses facing a random wall
    point (goal walls included) and kicks at 6.5 m/s."""
    f = DIVISION_B
    rng = np.random.default_rng(2)
    lines = wall_lines(f)
    goal_lines = lines[:6]
    w = World(f)
    kicks = 0
    for _ in range(40):
        a, b = goal_lines[rng.integers(len(goal_lines))] if rng.random() < 0.6 else lines[rng.integers(len(lines))]
        target = np.array(a) + rng.uniform(0.1, 0.9) * (np.array(b) - np.array(a))
        start = np.array([rng.uniform(-f.half_length + 0.3, f.half_length - 0.3), rng.uniform(-f.half_width + 0.3, f.half_width - 0.3)])
        d = target - start
        if np.linalg.norm(d) < 0.5:
            continue
        th = math.atan2(d[1], d[0])
        front = ROBOT.front_distance + 0.0215 + 0.002
        w.reset((start[0], start[1], th), (start[0] + front * math.cos(th), start[1] + front * math.sin(th)))
        for _ in range(10):
            w.step(RobotCommand(0.2, 0.0, 0.0, True), DT)
            if w.ball_held:
                break
        assert w.ball_held
        w.step(RobotCommand(0.0, 0.0, 0.0, True, 6.5), 1 / 120)
        assert w.kicked_step
        kicks += 1
        prev = (w.ball_x, w.ball_y)
        for _ in range(120):
            w.step(RobotCommand(), 1 / 120)
            now = (w.ball_x, w.ball_y)
            for p, q in lines:
                assert not segments_cross(prev, now, p, q), f"ball crossed wall {p}-{q}"
            prev = now
    assert kicks >= 30


def test_kicked_ball_bounces_off_the_goal_back_wall():
    w = World(DIVISION_B)
    w.reset((3.9, 0.0, 0.0), (4.2, 0.0))
    for _ in range(30):
        w.step(RobotCommand(0.5, 0.0, 0.0, True), DT)
        if w.ball_held:
            break
    assert w.ball_held
    w.step(RobotCommand(0.0, 0.0, 0.0, True, 6.5), DT)
    assert w.kicked_step
    xs = []
    for _ in range(240):
        w.step(RobotCommand(), 1 / 240)
        xs.append(w.ball_x)
    # It reached the goal and bounced off the back wall's inner face, never beyond it.
    assert max(xs) > DIVISION_B.half_length + 0.1
    assert max(xs) < DIVISION_B.half_length + DIVISION_B.goal_depth - 0.0215 + 0.02


@pytest.mark.parametrize("heading", [0.0, 0.7, math.pi / 2, 2.5, -math.pi / 2, math.pi])
def test_robot_cannot_drive_through_the_boundary(heading):
    f = DIVISION_B
    w = World(f)
    # y = 1.5: along x the robot meets the boundary beside the goal, not the goal's back wall.
    w.reset((0.0, 1.5, heading), (0.0, 2.5) if abs(math.sin(heading)) < 0.5 else (3.0, 0.0))
    hx, hy = f.half_length + f.boundary_width, f.half_width + f.boundary_width
    r = 0.083  # the flat front is the closest part of the footprint
    for _ in range(150):
        w.step(RobotCommand(2.5, 0.0, 0.0), DT)
        assert abs(w.robot_x) <= hx - r + 0.01 and abs(w.robot_y) <= hy - r + 0.01  # < 1 cm overlap in corners
    assert max(abs(w.robot_x) - (hx - r), abs(w.robot_y) - (hy - r)) > -0.02  # it did reach the wall


def test_robot_cannot_drive_through_goal_walls():
    f = DIVISION_B
    lines = [(tuple(a), tuple(b)) for a, b in f.goal_walls(1)]
    rng = np.random.default_rng(1)
    w = World(f)
    for _ in range(10):
        # Behind the goal line beside the goal, driving sideways into the side wall, or from inside the field
        # into the back wall through the goal mouth.
        y0 = float(rng.uniform(0.7, 0.9)) * rng.choice([-1, 1])
        w.reset((f.half_length + 0.12, y0, 0.0), (0.0, 0.0))
        prev = (w.robot_x, w.robot_y)
        for _ in range(60):
            w.step(RobotCommand(0.0, -2.5 * np.sign(y0), 0.0), DT)
            now = (w.robot_x, w.robot_y)
            for p, q in lines:
                assert not segments_cross(prev, now, p, q)
            prev = now
        assert abs(w.robot_y) >= f.goal_width / 2 + 0.09


def test_dribbler_captures_holds_and_releases():
    w = World(DIVISION_B)
    w.reset((0.0, 0.0, 0.0), (0.5, 0.01))
    for _ in range(60):
        w.step(RobotCommand(0.8, 0.0, 0.0, True), DT)
        if w.ball_held:
            break
    assert w.ball_held and w.ball_in_dribbler_zone()
    # Drive and turn slowly: the ball stays at the front.
    for _ in range(30):
        w.step(RobotCommand(0.5, 0.0, 1.0, True), DT)
        assert w.ball_held
        xr = math.cos(w.robot_theta) * (w.ball_x - w.robot_x) + math.sin(w.robot_theta) * (w.ball_y - w.robot_y)
        assert xr == pytest.approx(ROBOT.front_distance + 0.0215, abs=0.005)
    # Dribbler off: released, the ball rolls freely.
    w.step(RobotCommand(0.0, 0.0, 0.0, False), DT)
    assert not w.ball_held
    # Recapture a ball placed in front, then spin too fast: released.
    for _ in range(30):
        w.step(RobotCommand(0.0, 0.0, 0.0, False), DT)
    th = w.robot_theta
    w.set_ball((w.robot_x + 0.2 * math.cos(th), w.robot_y + 0.2 * math.sin(th)))
    for _ in range(30):
        w.step(RobotCommand(0.4, 0.0, 0.0, True), DT)
        if w.ball_held:
            break
    assert w.ball_held
    for _ in range(15):
        w.step(RobotCommand(0.0, 0.0, 6.0, True), DT)
    assert not w.ball_held


def test_dribbler_needs_the_flat_front_and_being_on():
    w = World(DIVISION_B)
    w.reset((0.0, 0.0, math.pi), (0.4, 0.0))  # ball behind the robot
    for _ in range(30):
        w.step(RobotCommand(-0.8, 0.0, 0.0, True), DT)  # back into it
    assert w.touched_step or w.ball_x > 0.4
    assert not w.ball_held
    w.reset((0.0, 0.0, 0.0), (0.4, 0.0))
    touched = False
    for _ in range(30):
        w.step(RobotCommand(0.8, 0.0, 0.0, False), DT)
        touched |= w.touched_step
    assert touched and not w.ball_held


@pytest.mark.parametrize("requested, expected", [(6.5, 6.5), (3.0, 3.0), (20.0, 6.5)])
def test_kick_speed_and_cap(requested, expected):
    w = World(DIVISION_B)
    w.reset((0.0, 0.0, 0.3), (0.4 * math.cos(0.3), 0.4 * math.sin(0.3)))
    for _ in range(60):
        w.step(RobotCommand(0.8, 0.0, 0.0, True), DT)
        if w.ball_held:
            break
    assert w.ball_held
    w.step(RobotCommand(0.0, 0.0, 0.0, True, requested), DT)
    assert w.kicked_step and not w.ball_held
    # One control step of rolling deceleration has passed since the kick.
    assert w.ball_speed <= 6.5
    assert w.ball_speed == pytest.approx(expected - 0.5 * DT, abs=0.02)
    assert math.atan2(w.ball_vy, w.ball_vx) == pytest.approx(0.3, abs=0.02)


def test_kick_without_ball_does_nothing():
    w = World(DIVISION_B)
    w.reset((0.0, 0.0, 0.0), (1.0, 0.0))
    w.step(RobotCommand(0.0, 0.0, 0.0, True, 6.5), DT)
    assert not w.kicked_step and w.ball_speed == 0.0


def test_acceleration_and_speed_limits():
    w = World(DIVISION_B, PhysicsConfig(max_acceleration=3.0))
    w.reset((-3.0, 0.0, 0.0), (3.0, 2.5))
    for _ in range(15):
        w.step(RobotCommand(2.5, 0.0, 0.0), DT)
    assert w.robot_speed == pytest.approx(1.5, abs=0.05)
    for _ in range(30):
        w.step(RobotCommand(2.5, 0.0, 0.0), DT)
    assert w.robot_speed == pytest.approx(2.5, abs=0.02)
    # Robot-frame command: sideways while facing +y moves along -x.
    w.reset((0.0, 0.0, math.pi / 2), (3.0, 2.5))
    for _ in range(30):
        w.step(RobotCommand(0.0, -1.0, 0.0), DT)
    assert w.robot_vx == pytest.approx(1.0, abs=0.02) and abs(w.robot_vy) < 0.02


def test_world_is_deterministic():
    def run():
        w = World(DIVISION_B)
        w.reset((0.0, 0.0, 0.2), (0.6, 0.1), obstacles=((1.5, 0.3, math.pi),))
        rng = np.random.default_rng(3)
        out = []
        for _ in range(200):
            a = rng.uniform(-1, 1, 5)
            w.step(RobotCommand(2 * a[0], 2 * a[1], 4 * a[2], a[3] > -0.5, 6.5 * max(a[4], 0)), DT)
            out.append((w.robot_x, w.robot_y, w.robot_theta, w.ball_x, w.ball_y, w.ball_held))
        return out

    assert run() == run()


def test_static_defender_does_not_move():
    w = World(DIVISION_B)
    w.reset((3.0, 0.0, 0.0), (2.0, 0.0), obstacles=((3.6, 0.0, math.pi),))
    for _ in range(60):
        w.step(RobotCommand(2.5, 0.0, 0.0), DT)
    # Flat front against the defender's flat front (it faces the robot).
    assert w.robot_x == pytest.approx(3.6 - 2 * ROBOT.front_distance, abs=0.01)
    assert w.obstacles == ((3.6, 0.0, math.pi),)


@pytest.mark.parametrize(
    "kwargs",
    [{"physics_hz": 0.0}, {"max_acceleration": -1.0}, {"ball_deceleration": float("nan")}, {"max_kick_speed": 8.0},
     {"iterations": 0}, {"ball_elasticity": 1.5}],
)
def test_physics_config_validation(kwargs):
    with pytest.raises(ValueError):
        PhysicsConfig(**kwargs)


def test_reset_validates_input():
    with pytest.raises(ValueError, match="finite"):
        World(DIVISION_B).reset((0.0, float("nan"), 0.0), (1.0, 0.0))


def test_world_pickles_with_the_ball_held():
    import pickle

    w = World(DIVISION_B)
    w.reset((0.0, 0.0, 0.0), (0.3, 0.0))
    for _ in range(20):
        w.step(RobotCommand(0.5, 0.0, 0.0, True), DT)
    assert w.ball_held
    clone = pickle.loads(pickle.dumps(w))
    assert clone.ball_held
    for cmd in [RobotCommand(0.5, 0.2, 1.0, True)] * 10 + [RobotCommand(0.0, 0.0, 0.0, True, 4.0)] + [RobotCommand()] * 10:
        w.step(cmd, DT)
        clone.step(cmd, DT)
        assert (clone.robot_x, clone.robot_y, clone.ball_x, clone.ball_y, clone.ball_held) == pytest.approx(
            (w.robot_x, w.robot_y, w.ball_x, w.ball_y, w.ball_held), abs=1e-9)
    assert not w.ball_held and w.ball_speed > 3.0
