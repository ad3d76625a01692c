"""Physics properties of the pymunk world: deceleration, walls, dribbler, kick, acceleration, determinism."""

from __future__ import annotations

import math

import numpy as np
import pytest

from perception.action import RobotCommand
from perception.ball_model import BallModel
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


def path_crossings(path: np.ndarray, lines) -> list:
    """The walls (p, q) that the polyline ``path`` (n, 2) properly crosses; vectorised ``segments_cross``."""
    a, b = path[:-1], path[1:]
    hits = []
    for p, q in lines:
        p, q = np.asarray(p, float), np.asarray(q, float)
        def cross(o, u, v):
            return (u[..., 0] - o[..., 0]) * (v[..., 1] - o[..., 1]) - (u[..., 1] - o[..., 1]) * (v[..., 0] - o[..., 0])
        d1, d2 = cross(p, q, a), cross(p, q, b)
        d3, d4 = cross(a, b, p), cross(a, b, q)
        if np.any(((d1 > 0) != (d2 > 0)) & ((d3 > 0) != (d4 > 0)) & (d1 != 0) & (d2 != 0)):
            hits.append((tuple(p), tuple(q)))
    return hits


def wall_lines(field):
    lines = [(tuple(a), tuple(b)) for side in field.goal_sides for a, b in field.goal_walls(side)]
    c = field.boundary()
    lines += [(tuple(c[i]), tuple(c[(i + 1) % 4])) for i in range(4)]
    return lines


def _closed_form_x(model: BallModel, x0: float, v0: float, t: float, rolling: bool = False) -> float:
    return x0 + model.advance(v0, math.inf if rolling else model.k_switch * v0, t)[0]


@pytest.mark.parametrize("physics_hz", [30.0, 120.0, 240.0, 1000.0])
@pytest.mark.parametrize("model", [BallModel(), BallModel(-3.9, -0.35, 0.69), BallModel(-2.0, -0.5, 0.8)], ids=str)
def test_free_ball_follows_the_closed_form_at_any_substep_rate(physics_hz, model):
    w = World(DIVISION_B, PhysicsConfig(physics_hz=physics_hz, ball=model))
    w.reset(FAR, (-4.0, 0.0), ball_velocity=(4.0, 0.0))
    assert w.ball_sliding
    for i in range(1, 61):
        w.step(RobotCommand(), DT)
        assert w.ball_x == pytest.approx(_closed_form_x(model, -4.0, 4.0, i * DT), abs=1e-9)
        assert w.ball_speed == pytest.approx(model.advance(4.0, model.k_switch * 4.0, i * DT)[1], abs=1e-9)
        assert w.ball_y == 0.0
    assert not w.ball_sliding and w.ball_speed > 0


def test_rolling_ball_has_no_sliding_phase():
    w = World(DIVISION_B)
    w.reset(FAR, (-2.0, 0.0), ball_velocity=(1.0, 0.0), ball_rolling=True)
    for _ in range(30):
        w.step(RobotCommand(), DT)
    assert not w.ball_sliding
    assert w.ball_speed == pytest.approx(1.0 - 0.26, abs=1e-9)  # one second at a_roll
    assert w.ball_x == pytest.approx(-2.0 + 1.0 - 0.13, abs=1e-9)


def test_ball_stops_and_never_reverses():
    w = World(DIVISION_B)
    w.reset(FAR, (0.0, 0.0), ball_velocity=(0.4, 0.0), ball_rolling=True)
    xs = []
    for _ in range(120):
        w.step(RobotCommand(), DT)
        xs.append(w.ball_x)
        assert w.ball_vx >= 0.0
    assert w.ball_speed == 0.0
    assert np.all(np.diff(xs) >= 0)
    assert xs[-1] == pytest.approx(0.4**2 / (2 * 0.26), abs=1e-9)


@pytest.mark.parametrize("field", [DIVISION_B, CHALLENGE_2021], ids=lambda f: f.name)
def test_fast_ball_never_passes_through_walls(field):
    """Property test: 6.5 m/s balls from 1,000 random poses aimed at random wall points (goal walls and the
    boundary) never cross a wall."""
    rng = np.random.default_rng(0)
    lines = wall_lines(field)
    (hx, hy), (x0, _) = field.boundary()[:2].tolist()  # a half field: x0 = -0.3 behind the halfway line
    r = 0.0215
    w = World(field)
    tested = 0
    while tested < 1000:
        case = tested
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
        tested += 1
        path = [(w.ball_x, w.ball_y)]
        # Long enough to reach the target (and bounce) from anywhere on the field.
        for _ in range(int(np.linalg.norm(target - start) / 6.5 * 120) + 12):
            w.step(RobotCommand(), 1 / 120)
            path.append((w.ball_x, w.ball_y))
        path = np.array(path)
        assert not path_crossings(path, lines), f"case {case}: ball crossed walls {path_crossings(path, lines)}"
        # Contacts are found after at most one substep of travel (max_ball_travel = 0.02 m) of overlap.
        assert np.all((x0 + r - 0.025 <= path[:, 0]) & (path[:, 0] <= hx - r + 0.025))
        assert np.all(np.abs(path[:, 1]) <= hy - r + 0.025)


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


def _hold_ball(w: World, heading: float = 0.3, speed: float = 0.8) -> None:
    w.reset((0.0, 0.0, heading), (0.4 * math.cos(heading), 0.4 * math.sin(heading)))
    for _ in range(60):
        w.step(RobotCommand(speed, 0.0, 0.0, True), DT)
        if w.ball_held:
            break
    assert w.ball_held


@pytest.mark.parametrize("requested, expected", [(6.5, 6.5), (3.0, 3.8), (20.0, 6.5)])
def test_kick_adds_the_robot_velocity_and_is_capped(requested, expected):
    """The robot drives on at 0.8 m/s when it kicks: the ball leaves at 0.8 m/s + the kick, capped at 6.5."""
    w = World(DIVISION_B)
    _hold_ball(w)
    assert w.robot_speed == pytest.approx(0.8, abs=0.01)
    w.step(RobotCommand(0.8, 0.0, 0.0, True, requested), DT)
    assert w.kicked_step and not w.ball_held and w.ball_sliding
    # One control step of sliding deceleration has passed since the kick.
    assert w.ball_speed == pytest.approx(expected - 3.0 * DT, abs=0.01)
    assert math.atan2(w.ball_vy, w.ball_vx) == pytest.approx(0.3, abs=0.01)


def test_kick_while_moving_sideways_keeps_the_sideways_velocity():
    w = World(DIVISION_B)
    _hold_ball(w, heading=0.0, speed=0.3)
    for _ in range(20):
        w.step(RobotCommand(0.0, 0.5, 0.0, True), DT)  # sideways: lateral acceleration 3 m/s^2 at most
    assert w.ball_held and w.robot_vy == pytest.approx(0.5, abs=0.01)
    vx0, vy0 = w.robot_vx, w.robot_vy
    w.step(RobotCommand(0.0, 0.5, 0.0, True, 4.0), DT)
    assert w.kicked_step
    speed0 = math.hypot(vx0 + 4.0, vy0)
    k = (speed0 - 3.0 * DT) / speed0
    assert (w.ball_vx, w.ball_vy) == pytest.approx(((vx0 + 4.0) * k, vy0 * k), abs=0.01)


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
    [{"physics_hz": 0.0}, {"max_acceleration": -1.0}, {"ball": 0.5}, {"max_kick_speed": 8.0},
     {"iterations": 0}, {"ball_wall_restitution": 1.5}, {"dribbler_capture_speed": 0.0},
     {"ball_robot_friction": -0.1}, {"hard_hit_speed": float("nan")}],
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


def _bounce(w: World, start: tuple[float, float], velocity: tuple[float, float], normal: tuple[float, float]) -> tuple[float, float]:
    """Normal speed of the ball just before and just after it hits a surface with outward ``normal``
    (small steps; the sliding deceleration over one step is added back)."""
    w.set_ball(start, velocity)
    h = 1 / 600
    nx, ny = normal
    before = -(velocity[0] * nx + velocity[1] * ny)
    for _ in range(3000):
        w.step(RobotCommand(), h)
        vn = w.ball_vx * nx + w.ball_vy * ny
        if vn > 0:
            return before, vn
        before = -vn
    raise AssertionError("the ball never bounced")


@pytest.mark.parametrize("speed", [1.0, 3.0, 6.5])
def test_bounce_restitutions(speed):
    """Head-on bounces keep the documented restitution: boundary wall 0.3, goal back wall 0.1, robot 0.6."""
    f, cfg = DIVISION_B, PhysicsConfig()
    w = World(f)
    w.reset((0.0, 0.0, math.pi / 2), (0.0, 0.0), obstacles=((-2.0, 1.5, 0.0),))
    slack = 3.0 / 600 + 0.005 * speed  # sliding deceleration over one small step, solver
    wall_x = f.half_length + f.boundary_width
    before, after = _bounce(w, (wall_x - 0.2, 2.0), (speed, 0.0), (-1.0, 0.0))
    assert after == pytest.approx(cfg.ball_wall_restitution * before, abs=slack)
    before, after = _bounce(w, (f.half_length, 0.0), (speed, 0.0), (-1.0, 0.0))
    assert after == pytest.approx(cfg.ball_goal_restitution * before, abs=slack)
    # The static robot's flat front faces +x at x = -2 + front_distance.
    before, after = _bounce(w, (-1.7, 1.5), (-speed, 0.0), (1.0, 0.0))
    assert after == pytest.approx(cfg.ball_robot_restitution * before, abs=slack)


def _roll_at_robot(speed: float, dribbler: bool = True) -> World:
    w = World(DIVISION_B)
    w.reset((0.0, 0.0, 0.0), (0.6, 0.0), ball_velocity=(-speed, 0.0), ball_rolling=True)
    for _ in range(30):
        w.step(RobotCommand(dribbler=dribbler), DT)
        if w.ball_held or w.ball_vx > 0:
            break
    return w


def test_capture_speed_limit():
    cap = PhysicsConfig().dribbler_capture_speed
    slow = _roll_at_robot(cap - 0.3)
    assert slow.ball_held
    fast = _roll_at_robot(cap + 0.3)
    assert not fast.ball_held and fast.ball_vx > 0.5  # bounced off the front
    off = _roll_at_robot(cap - 0.3, dribbler=False)
    assert not off.ball_held and off.ball_vx > 0


def test_lateral_acceleration_loses_the_ball():
    """Accelerating sideways faster than the limit loses the ball; forwards at the same rate does not."""
    cfg = PhysicsConfig(dribbler_max_lateral_acceleration=2.0, max_acceleration=3.0)
    for command, lost in (((0.0, 1.0), True), ((1.0, 0.0), False)):
        w = World(DIVISION_B, cfg)
        w.reset((0.0, 0.0, 0.0), (0.3, 0.0))
        for _ in range(30):
            w.step(RobotCommand(0.3, 0.0, 0.0, True), DT)
            if w.ball_held:
                break
        assert w.ball_held
        for _ in range(10):
            w.step(RobotCommand(*command, 0.0, True), DT)
        assert w.ball_held is not lost
        if lost:
            assert not w.ball_sliding  # it rolls away


def test_pushed_ball_rolls_and_struck_ball_slides():
    for speed, sliding in ((0.2, False), (1.5, True)):
        w = World(DIVISION_B)
        w.reset((0.0, 0.0, 0.0), (0.13, 0.0))
        for _ in range(10):
            w.step(RobotCommand(speed, 0.0, 0.0, False), DT)
        for _ in range(30):
            w.step(RobotCommand(0.0, 0.0, 0.0, False), DT)  # stop; the ball leaves the robot
            if w.ball_x - w.robot_x > 0.2:
                break
        assert w.ball_speed > 0 and w.ball_held is False
        if sliding:
            assert w.ball_sliding or w._switch_speed < math.inf
        else:
            assert not w.ball_sliding and w._switch_speed == math.inf


def test_ball_released_from_the_dribbler_rolls():
    w = World(DIVISION_B)
    _hold_ball(w, heading=0.0, speed=1.0)
    w.step(RobotCommand(1.0, 0.0, 0.0, False), DT)  # dribbler off at 1 m/s
    assert not w.ball_held and not w.ball_sliding
    v0 = w.ball_speed
    for _ in range(30):
        w.step(RobotCommand(0.0, 0.0, 0.0, False), DT)  # the robot brakes, the ball rolls on
    assert w.ball_speed == pytest.approx(v0 - 0.26, abs=0.01)
