"""The simulated world: visibility by field of view and range, scenarios a-f as the text describes them."""

from __future__ import annotations

import cmath
import math

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from gazesel.assign import DEFAULT_THRESHOLD
from gazesel.scoring import score_rows
from gazesel.sim import Person, Scenario, paper_scenarios, visible
from gazesel.sim.world import NOT_LOOKING_OFFSET, PAPER_DETECTION_RANGE, PAPER_FOV

# ------------------------------------------------------------------ visibility


def test_visible_edges_of_the_field_of_view_and_range():
    robot = [0.0, 0.0, 0.0]
    half = PAPER_FOV / 2
    pts = [
        (1.0 * math.cos(half), 1.0 * math.sin(half)),  # on the left edge: inside
        (1.0 * math.cos(half + 1e-6), 1.0 * math.sin(half + 1e-6)),  # a hair beyond: outside
        (1.0 * math.cos(-half), 1.0 * math.sin(-half)),  # right edge: inside
        (2.0, 0.0),  # at the range: inside
        (2.0 + 1e-6, 0.0),  # beyond: outside
        (-1.0, 0.0),  # behind: outside
        (0.0, 0.0),  # at the camera: outside
    ]
    got = visible(robot, pts, PAPER_FOV, PAPER_DETECTION_RANGE)[0].tolist()
    assert got == [True, False, True, True, False, False, False]


def test_visible_follows_the_robot_heading_and_position():
    # a robot at (1, 1) facing -y sees (1, 0) but not (2, 1)
    got = visible([[1.0, 1.0, -math.pi / 2]], [[1.0, 0.0], [2.0, 1.0]], PAPER_FOV, 2.0)
    assert got.tolist() == [[True, False]]


@settings(max_examples=200, deadline=None)
@given(
    rx=st.floats(-3, 3), ry=st.floats(-3, 3), ryaw=st.floats(-math.pi, math.pi),
    px=st.floats(-3, 3), py=st.floats(-3, 3),
    fov=st.floats(0.1, 6.0), rng=st.floats(0.1, 5.0),
)
def test_visible_matches_a_complex_number_reference(rx, ry, ryaw, px, py, fov, rng):
    z = complex(px - rx, py - ry)
    if abs(z) < 1e-6:
        return
    rel = cmath.phase(z * cmath.exp(-1j * ryaw))  # angle of the point in the robot frame
    # stay away from the edges, where rounding may go either way
    if abs(abs(rel) - fov / 2) < 1e-7 or abs(abs(z) - rng) < 1e-7:
        return
    expected = abs(rel) <= fov / 2 and abs(z) <= rng
    assert visible([rx, ry, ryaw], [px, py], fov, rng)[0, 0] == expected


def test_visible_rejects_bad_input():
    with pytest.raises(ValueError, match="fov"):
        visible([0, 0, 0], [1, 0], 0.0, 2.0)
    with pytest.raises(ValueError, match="fov"):
        visible([0, 0, 0], [1, 0], 7.0, 2.0)
    with pytest.raises(ValueError, match="detection_range"):
        visible([0, 0, 0], [1, 0], 1.0, -1.0)
    with pytest.raises(ValueError, match="robot_poses"):
        visible([0, 0], [1, 0], 1.0, 2.0)
    with pytest.raises(ValueError, match="points"):
        visible([0, 0, 0], [1, 0, 0, 0], 1.0, 2.0)
    with pytest.raises(ValueError, match="points"):
        visible([0, 0, 0], [np.nan, 0], 1.0, 2.0)


# ------------------------------------------------------------------ Person and Scenario


def test_person_requires_a_heading_exactly_when_looking_at_no_robot():
    with pytest.raises(ValueError, match="explicit heading"):
        Person("Mary", (1, 0))
    with pytest.raises(ValueError, match="only with looks_at=None"):
        Person("Mary", (1, 0), looks_at=0, heading=0.0)
    with pytest.raises(TypeError, match="looks_at"):
        Person("Mary", (1, 0), looks_at=1.5)  # type: ignore[arg-type]  # the wrong type is the point of the test
    with pytest.raises(TypeError, match="looks_at"):
        Person("Mary", (1, 0), looks_at=True)
    with pytest.raises(ValueError, match="looks_at"):
        Person("Mary", (1, 0), looks_at=-1)
    with pytest.raises(ValueError, match="position"):
        Person("Mary", (1, 0, 0), looks_at=0)  # type: ignore[arg-type]  # the wrong type is the point of the test
    with pytest.raises(TypeError, match="name"):
        Person("", (1, 0), looks_at=0)
    p = Person("Mary", (1, 0), heading=3 * math.pi)
    assert p.heading == pytest.approx(math.pi)  # wrapped to (-pi, pi]


def test_scenario_validates_robots_people_and_targets():
    people = [Person("Mary", (1, 0), looks_at=0)]
    with pytest.raises(ValueError, match="robots"):
        Scenario(robots=[(0, 0)], people=people)
    with pytest.raises(ValueError, match="looks_at"):
        Scenario(robots=[(0, 0, 0)], people=[Person("Mary", (1, 0), looks_at=1)])
    with pytest.raises(ValueError, match="ambiguous"):
        Scenario(robots=[(0, 0, 0)], people=[Person("Mary", (1, 0), looks_at=0), Person("Andy", (1, 1), looks_at=0)])
    with pytest.raises(ValueError, match="distinct"):
        Scenario(robots=[(0, 0, 0), (0, 1, 0)],
                 people=[Person("Mary", (1, 0), looks_at=0), Person("Mary", (1, 1), looks_at=1)])
    with pytest.raises(ValueError, match="fov"):
        Scenario(robots=[(0, 0, 0)], people=people, fov=0)
    with pytest.raises(ValueError, match="detection_range"):
        Scenario(robots=[(0, 0, 0)], people=people, detection_range=0)
    with pytest.raises(ValueError, match="people"):
        Scenario(robots=[(0, 0, 0)], people=[])
    with pytest.raises(TypeError, match="people"):
        Scenario(robots=[(0, 0, 0)], people=[("Mary", (1, 0))])  # type: ignore[list-item]  # the wrong type is the point of the test


def test_scenario_does_not_keep_a_reference_to_the_callers_array():
    robots = np.array([[0.0, 0.0, 0.0]])
    sc = Scenario(robots=robots, people=[Person("Mary", (1, 0), looks_at=0)])
    robots[0, 0] = 5.0
    assert sc.robots[0, 0] == 0.0
    with pytest.raises(ValueError):
        sc.robots[0, 0] = 1.0  # read-only


def test_a_gazing_persons_heading_follows_the_robot():
    sc = Scenario(robots=[(0, 0, 0)], people=[Person("Mary", (1, 0), looks_at=0), Person("Andy", (1, 1), heading=0.5)])
    h = sc.people_headings([[0.0, 0.0, 0.0]])
    assert h[0] == pytest.approx(math.pi)
    assert h[1] == pytest.approx(0.5)
    h = sc.people_headings([[1.0, -1.0, 0.0]])  # the robot moved below her
    assert h[0] == pytest.approx(-math.pi / 2)


def test_a_walking_person_moves_at_constant_velocity():
    p = Person("Mary", (1.0, 0.0), looks_at=0, velocity=(0.1, -0.2))
    assert p.position_at(2.0).tolist() == pytest.approx([1.2, -0.4])


# ------------------------------------------------------------------ the paper's scenarios


@pytest.fixture(scope="module")
def scenarios():
    return paper_scenarios()


def test_the_outer_robot_sees_the_opposite_outer_person_at_29_4_degrees_and_1_84_m(scenarios):
    a = scenarios["a"]
    r0 = a.robots[0]
    bill = a.people[2].position
    d = math.hypot(bill[0] - r0[0], bill[1] - r0[1])
    ang = math.degrees(math.atan2(bill[1] - r0[1], bill[0] - r0[0]))
    assert d == pytest.approx(1.836, abs=1e-3)
    assert ang == pytest.approx(-29.36, abs=0.01)


def test_in_a_to_c_every_robot_sees_every_person(scenarios):
    for k in "abc":
        assert scenarios[k].visibility().all(), k
        assert scenarios[k].unseen_targets() == []


def test_in_d_to_f_some_robots_see_nobody_and_must_be_selected_through_the_others(scenarios):
    vis = {k: scenarios[k].visibility() for k in "def"}
    assert vis["d"].sum(axis=1).tolist() == [3, 3, 0]  # two robots see all, one sees nobody
    assert vis["e"].sum(axis=1).tolist() == [0, 3, 0]  # only one robot sees anyone
    assert vis["f"].sum(axis=1).tolist() == [0, 3, 0]
    for k in "def":
        assert scenarios[k].unseen_targets(), k  # at least one robot cannot see who selects it
    assert scenarios["f"].unseen_targets() == [(2, 1)]


def test_the_gaze_targets_follow_the_text(scenarios):
    exp = {k: scenarios[k].expected() for k in scenarios}
    assert exp["a"] == {0: 0, 1: 1, 2: 2} == exp["d"] == exp["e"]
    # b: two humans gaze at robots not in front of them, one at no robot
    assert exp["b"] == {0: None, 1: 0, 2: 1}
    # c: one at the robot in front, one at a robot not in front, one at no robot
    assert exp["c"] == {0: 0, 1: None, 2: 1}
    assert exp["f"] == exp["b"]
    for k, sc in scenarios.items():
        for j, p in enumerate(sc.people):
            if p.looks_at is not None and k in "ade":
                assert p.looks_at == j  # in front of them


def test_scores_of_the_paper_scenarios_without_noise(scenarios):
    # The person looking at a robot scores 100 for it; the one looking at no robot stays
    # NOT_LOOKING_OFFSET away from every robot: below the default threshold.
    for sc in scenarios.values():
        faces = sc.people_poses(sc.robots)
        s = score_rows(faces, sc.robots)  # (R, P)
        for j, p in enumerate(sc.people):
            if p.looks_at is None:
                assert s[:, j].max() == pytest.approx(100 - math.degrees(NOT_LOOKING_OFFSET))
                assert s[:, j].max() < DEFAULT_THRESHOLD
            else:
                assert s[p.looks_at, j] == pytest.approx(100.0)
                others = np.delete(s[:, j], p.looks_at)
                assert others.max() < 100 - 13  # adjacent robots are at least 13.7 degrees away
