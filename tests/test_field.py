import math

import numpy as np
import pytest

from perception.field import BALL, CHALLENGE_2021, DIVISION_A, DIVISION_B, ROBOT, FieldGeometry, RobotSpec, get_field


def test_rule_dimensions():
    assert (DIVISION_B.length, DIVISION_B.width, DIVISION_B.goal_width) == (9.0, 6.0, 1.0)
    assert (DIVISION_B.defense_width, DIVISION_B.defense_depth) == (2.0, 1.0)
    assert (DIVISION_A.length, DIVISION_A.width, DIVISION_A.goal_width) == (12.0, 9.0, 1.8)
    assert (DIVISION_A.defense_width, DIVISION_A.defense_depth) == (3.6, 1.8)
    assert (CHALLENGE_2021.length, CHALLENGE_2021.width, CHALLENGE_2021.goal_width) == (4.0, 3.0, 0.7)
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
    assert np.allclose(f.goal_center(-1), [-4.5, 0])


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
    assert lab.goal_center(1)[0] == 2.5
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
        DIVISION_B.goal_center(0)
