import math

import numpy as np
import pytest

from perception.field import (
    BALL,
    CHALLENGE_2021,
    DIVISION_A,
    DIVISION_B,
    ROBOT,
    FieldGeometry,
    RobotSpec,
    field_from_table,
    get_field,
    load_field,
)


def test_rule_dimensions():
    assert (DIVISION_B.length, DIVISION_B.width, DIVISION_B.goal_width) == (9.0, 6.0, 1.0)
    assert (DIVISION_B.defense_width, DIVISION_B.defense_depth) == (2.0, 1.0)
    assert (DIVISION_A.length, DIVISION_A.width, DIVISION_A.goal_width) == (12.0, 9.0, 1.8)
    assert (DIVISION_A.defense_width, DIVISION_A.defense_depth) == (3.6, 1.8)
    # the 2021 half field: 3 m goal line to halfway line, 4 m wide, one 0.7 m goal, 2 x 0.8 m defense area
    c = CHALLENGE_2021
    assert (c.goals, c.x_min, c.x_max, c.width, c.goal_width) == (1, 0.0, 3.0, 4.0, 0.7)
    assert (c.defense_width, c.defense_depth, c.centre_circle_radius) == (2.0, 0.8, 0.5)
    assert (c.width - c.defense_width) / 2 == 1.0  # 1 m beside the defense area
    for f in (DIVISION_A, DIVISION_B, CHALLENGE_2021):
        assert (f.goal_depth, f.wall_height, f.wall_thickness, f.line_width, f.boundary_width) == (0.18, 0.16, 0.02, 0.01, 0.3)
    assert BALL.diameter == 0.043 and BALL.mass == 0.046
    assert ROBOT.diameter == 0.18 and ROBOT.height == 0.15


def test_robot_outline_has_flat_front_of_the_chord():
    poly = ROBOT.outline()
    front = poly[[0, -1]]
    assert np.allclose(front[:, 0], ROBOT.front_distance)
    assert math.isclose(abs(front[0, 1] - front[1, 1]), ROBOT.dribbler_chord, rel_tol=1e-9)
    assert np.allclose(np.hypot(poly[:, 0], poly[:, 1]), ROBOT.radius)


def test_goal_posts_left_right_as_seen_facing_the_goal():
    f = DIVISION_B
    left, right = f.goal_posts(1)
    assert left[1] > 0 > right[1]  # facing +x, left is +y
    left, right = f.goal_posts(-1)
    assert left[1] < 0 < right[1]  # facing -x, left is -y
    assert np.allclose(f.goal_centre(-1), [-4.5, 0])


def test_regions():
    f = DIVISION_B
    assert f.in_defense_area(np.array([4.0, 0.5]), 1)
    assert not f.in_defense_area(np.array([3.4, 0.5]), 1)
    assert not f.in_defense_area(np.array([4.0, 1.1]), 1)
    assert f.in_defense_area(np.array([-4.4, -0.9]), -1)
    assert f.in_goal(np.array([4.6, 0.0]), 1) and not f.in_goal(np.array([4.6, 0.0]), -1)
    assert not f.in_goal(np.array([4.6, 0.6]), 1)
    assert f.in_field(np.array([4.5, 3.0])) and not f.in_field(np.array([4.6, 0.0]))


def test_landmarks_are_on_the_floor_and_named():
    lm = DIVISION_B.landmarks()
    assert np.allclose(lm["centre_mark"], 0)
    assert np.allclose(lm["goal_pos_centre"], [4.5, 0, 0])
    assert np.allclose(lm["defense_pos_front_left"], [3.5, 1.0, 0])
    assert np.allclose(lm["field_corner_neg_left"], [-4.5, -3.0, 0])
    assert all(v[2] == 0 for v in lm.values())


def test_custom_field_and_validation():
    lab = FieldGeometry(name="lab", length=5.0, width=4.0, goal_width=0.8, defense_width=1.6, defense_depth=0.6)
    assert lab.goal_centre(1)[0] == 2.5
    assert get_field(lab) is lab and get_field("division_a") is DIVISION_A
    with pytest.raises(ValueError, match="unknown field"):
        get_field("division_c")
    with pytest.raises(ValueError, match="length"):
        FieldGeometry(length=float("nan"))
    with pytest.raises(ValueError, match="goal_width"):
        FieldGeometry(goal_width=7.0)
    with pytest.raises(ValueError, match="dribbler_chord"):
        RobotSpec(dribbler_chord=0.2)
    with pytest.raises(ValueError, match="side"):
        DIVISION_B.goal_centre(0)


def test_half_field_has_one_goal_and_its_walls():
    f = CHALLENGE_2021
    assert f.goal_sides == (1,)
    assert np.allclose(f.goal_centre(1), [3.0, 0.0])
    with pytest.raises(ValueError, match="half field"):
        f.goal_centre(-1)
    assert np.allclose(f.boundary(), [[3.3, 2.3], [-0.3, 2.3], [-0.3, -2.3], [3.3, -2.3]])
    assert f.in_field(np.array([0.0, 2.0])) and not f.in_field(np.array([-0.05, 0.0]))
    assert f.inside_walls(np.array([-0.2, 0.0]), 0.09) and not f.inside_walls(np.array([-0.25, 0.0]), 0.09)
    assert f.centre_arc() == (-math.pi / 2, math.pi / 2)
    # the lines: the goal line, both side lines, the halfway line, the centre line, the defense area's three
    lines = f.field_lines()
    assert len(lines) == 5 + 3
    assert all(min(a[0], b[0]) >= 0.0 for a, b in lines)
    lm = f.landmarks()
    assert "goal_neg_centre" not in lm and np.allclose(lm["halfway_left"], [0.0, 2.0, 0.0])
    assert np.allclose(lm["defense_pos_front_left"], [2.2, 1.0, 0.0])
    assert not f.in_defense_area(np.array([2.1, 0.0]), 1) and f.in_defense_area(np.array([2.3, 0.9]), 1)
    with pytest.raises(ValueError, match="goals"):
        FieldGeometry(goals=3)


def test_disc_against_goal_walls():
    f = CHALLENGE_2021
    r = ROBOT.radius
    assert not f.disc_hits_goal_wall((2.97, -0.25), r)  # partly in the goal mouth, clear of the walls
    assert f.disc_hits_goal_wall((2.98, 0.40), r)       # on the post
    assert f.disc_hits_goal_wall((3.10, 0.0), r)        # in the goal, against the back wall
    assert not f.disc_hits_goal_wall((1.0, 0.0), r)


def test_lab_field_from_toml(tmp_path):
    path = tmp_path / "lab.toml"
    path.write_text('name = "challenge_2021"\nlength = 5.0\nwidth = 3.0\n')
    lab = load_field(path)
    assert (lab.name, lab.goals, lab.x_max, lab.width, lab.goal_width) == ("lab", 1, 2.5, 3.0, 0.7)
    assert get_field(str(path)) == lab
    two = field_from_table({"length": 6.0, "width": 4.0, "goal_width": 0.8, "label": "hall"}, "hall")
    assert (two.name, two.goals, two.x_min) == ("hall", 2, -3.0)
    assert field_from_table({"name": "division_a"}, "x") is DIVISION_A
    for table, match in (({"goals": 0}, "hall: goals: must be 1"), ({"width": "4"}, "hall: width: must be a number"),
                         ({"lines": 1}, "hall: unknown key"), ({"name": "moon"}, "hall: name: must be one of"),
                         ({"goal_width": 7.0}, "hall: FieldGeometry.goal_width")):
        with pytest.raises(ValueError, match=match):
            field_from_table(table, "hall")
    bad = tmp_path / "bad.toml"
    bad.write_text("length = [")
    with pytest.raises(ValueError, match="bad.toml: not valid TOML"):
        load_field(bad)
    with pytest.raises(FileNotFoundError, match="field file not found"):
        get_field(str(tmp_path / "none.toml"))
